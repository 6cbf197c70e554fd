//! `tagsight check-config FILE`: loads and validates a daemon configuration
//! ([`crate::config::Config::load`]) without starting anything: no reader connection, no
//! camera, no shared memory. On success it prints a short summary on stdout (or, with
//! `--effective`, the whole configuration with every default written out, as TOML); on a bad
//! configuration the error names each problem's key, line and column, and the binary exits
//! with [`crate::config::EX_CONFIG`] (78). The systemd unit runs it as `ExecStartPre`.

use std::io::Write;
use std::path::PathBuf;

use super::CliError;
use crate::config::Config;

/// Arguments of `tagsight check-config`.
#[derive(Debug, Clone, clap::Args)]
pub struct CheckConfigArgs {
    /// The configuration file (e.g. /etc/tagsight/tagsight.toml).
    #[arg(value_name = "FILE")]
    pub file: PathBuf,
    /// Print the whole configuration with every default filled in, as TOML, instead of the
    /// summary.
    #[arg(long)]
    pub effective: bool,
}

/// Validates `args.file` and prints the summary (or the effective configuration).
///
/// # Errors
/// [`CliError::Config`] for a configuration that cannot be read or is not valid,
/// [`CliError::Setup`] for one whose tasks `run` would refuse;
/// [`CliError::Output`] when stdout fails.
pub fn run(args: &CheckConfigArgs) -> Result<(), CliError> {
    let config = Config::load(&args.file)?;
    // What `run` would refuse, refused here too (task kinds, calibration files, parameters).
    let examples = crate::daemon::app::check_tasks(&config).map_err(|source| CliError::Setup {
        file: args.file.clone(),
        source,
    })?;
    if !examples.is_empty() {
        let names: Vec<String> = examples.iter().map(|f| f.display().to_string()).collect();
        eprintln!(
            "tagsight: warning: example calibration (made from a simulated session, not of this \
             site's hardware): {}; the daemon runs on it and says so on its status \
             (example_calibration)",
            names.join(", ")
        );
    }
    let text = if args.effective {
        config
            .to_toml()
            .map_err(|e| CliError::Output(std::io::Error::other(e)))?
    } else {
        format!("{}: ok\n{config}\n", args.file.display())
    };
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Ok(()) => Ok(()),
        // The reader of our stdout went away (`| head`): nothing more to say.
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        Err(e) => Err(CliError::Output(e)),
    }
}
