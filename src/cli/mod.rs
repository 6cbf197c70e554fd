//! The subcommands of the `tagsight` binary: each module holds one command's arguments (clap)
//! and its implementation, so that `src/main.rs` only parses and dispatches.
//!
//! - [`check_config`]: a daemon configuration validated, summarised, nothing started.
//! - [`emulate`]: an emulated Impinj R420 on a TCP port, until SIGINT/SIGTERM.
//! - [`inventory`]: one LLRP session against a reader, one output line per tag read.
//! - [`decode`]: a raw LLRP byte stream or a pcap/pcapng of LLRP traffic, as JSON lines.
//! - [`simulate`]: a scene turned into a session directory (pcap, video, truth).
//! - [`replay`]: a session directory replayed on virtual time, summarised as JSON.
//! - [`record`]: a live reader and camera into a session directory.
//! - [`subscribe`]: one of the daemon's iceoryx2 services, one JSON line per sample.
//! - [`calibrate`]: camera intrinsics and the belt plane from checkerboard images;
//!   [`calibrate_rf`]: antenna positions and hardware phase offsets.
//! - [`eval`]: a focus task run over a simulated session, scored against its truth.
//! - [`experiment`]: the thesis' RF-Focus experiments (Fig. 3.18-3.22) on simulated sessions.
//! - [`import`]: a reads log (CSV) turned into a session directory with a genuine LLRP capture.
//! - [`locate`]: an `mvo` task over a session by replay, each tag's position to positions.json.
//! - [`pattern`]: a dipole's or a tag pair's radiation patterns and mutual terms from NEC2,
//!   written as a pattern file.
//! - [`train`]: the RF-Orien3D CNN pre-trained and fine-tuned, written as a weights file.
//! - [`label`]: the camera's orientation labels of an orien3d task's two-tag array per video
//!   frame (Sec. 5.6, Eq. 5.29-5.30), as CSV.
//!
//! Data goes to stdout, one record a line; logs and diagnostics go to stderr.

pub mod calibrate;
pub mod calibrate_all;
pub mod calibrate_orien3d;
pub mod calibrate_rf;
pub mod check_config;
pub mod decode;
pub mod emulate;
pub mod eval;
pub mod experiment;
pub mod experiment_family;
pub mod import;
pub mod inventory;
pub mod label;
pub mod locate;
pub mod output;
pub mod pattern;
pub mod record;
pub mod replay;
pub mod run;
mod signal;
pub mod simulate;
pub mod subscribe;
pub mod tls_args;
pub mod train;
pub mod train_measured;

use std::path::PathBuf;

/// Why a command failed. Each message is complete on its own (it names the file, address or
/// request), so `main` prints it as it is.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// Talking to the reader failed: the client's own message (refused, rejected, timeout...).
    #[error(transparent)]
    Client(#[from] llrp::client::ClientError),
    /// The daemon configuration cannot be read or is not valid (the message names each key,
    /// line and column). Exits with [`crate::config::EX_CONFIG`].
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// The scene file or an override is wrong (the message names the key).
    #[error("{0}")]
    Scene(String),
    /// A task of a valid configuration cannot be set up: a kind this build lacks, calibration
    /// files that are missing, wrong or disagree, parameters a task refuses. A configuration
    /// error: exits with [`crate::config::EX_CONFIG`].
    #[error("{file}: {source}")]
    Setup {
        /// The configuration file.
        file: PathBuf,
        /// What is wrong, naming the task.
        source: crate::daemon::app::AppError,
    },
    /// A capture that lost data: what was read was delivered (and summarised), the rest is
    /// named here. Exit status 1.
    #[error("{}: the capture lost data: {losses}; the summary on stdout covers what was replayed", file.display())]
    Incomplete {
        /// The session directory.
        file: PathBuf,
        /// What was lost.
        losses: String,
    },
    /// A session that does not fit the configuration's tasks (the message says why).
    #[error("{0}")]
    Unfit(String),
    /// The daemon could not start or run (the message says which part).
    #[error("daemon: {0}")]
    Daemon(String),
    /// The simulation failed.
    #[error("simulate: {0}")]
    Simulate(String),
    /// The emulator could not bind its address.
    #[error("cannot listen on {addr}: {error}")]
    Listen {
        /// The address asked for.
        addr: String,
        /// Why.
        error: std::io::Error,
    },
    /// Writing the `--pcap` capture failed.
    #[error("pcap capture {}: {error}", path.display())]
    Pcap {
        /// The capture file.
        path: PathBuf,
        /// Why.
        error: llrp::capture::CaptureError,
    },
    /// The input file could not be read.
    #[error("cannot read {}: {error}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        error: std::io::Error,
    },
    /// The input file is larger than the decoder accepts.
    #[error("{}: {size} bytes is larger than the limit of {limit} bytes", path.display())]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Its size.
        size: u64,
        /// The limit.
        limit: u64,
    },
    /// The input has a pcap or pcapng magic number but cannot be read as a capture.
    #[error("{}: {error}", path.display())]
    Capture {
        /// The file.
        path: PathBuf,
        /// Why.
        error: llrp::capture::CaptureError,
    },
    /// A session directory cannot be replayed: the replay source's own message (it names the
    /// file and the place in it).
    #[error(transparent)]
    Replay(#[from] crate::source::replay::ReplayError),
    /// A recording failed: the recorder's own message (it names the camera, the reader or
    /// the file).
    #[error(transparent)]
    Record(#[from] crate::record::RecordError),
    /// A calibration failed: the calibration's own message (it names the file or image).
    #[error(transparent)]
    Calibrate(#[from] crate::vision::calibrate::CalibrationError),
    /// An RF calibration failed (antenna positions, phase offsets): the message names the
    /// file, session or port.
    #[error(transparent)]
    RfCalibrate(#[from] calibrate_rf::RfCalibrateError),
    /// Writing to stdout failed (other than the consumer going away, which ends quietly).
    #[error("writing output: {0}")]
    Output(std::io::Error),
    /// The signal handlers could not be installed.
    #[error("installing signal handlers: {0}")]
    Signal(std::io::Error),
    /// Publishing or subscribing over iceoryx2 failed (the message names the service).
    #[error(transparent)]
    Publish(#[from] crate::publish::PublishError),
    /// `subscribe --count N --timeout SECS` saw fewer than N samples in time.
    #[error("{service}: {received} of {wanted} samples within {secs} s")]
    SubscribeTimeout {
        /// The full service name.
        service: String,
        /// Samples received.
        received: u64,
        /// `--count`.
        wanted: u64,
        /// `--timeout`.
        secs: f64,
    },
    /// `subscribe --count N` was stopped by SIGINT/SIGTERM with fewer than N samples.
    #[error("{service}: stopped by a signal after {received} of {wanted} samples")]
    SubscribeStopped {
        /// The full service name.
        service: String,
        /// Samples received.
        received: u64,
        /// `--count`.
        wanted: u64,
    },
    /// `tagsight calibrate orien3d` found no usable recording (the message names the
    /// sessions).
    #[error("calibrate orien3d: {0}")]
    Orien3dCalibrate(String),
    /// `tagsight eval` could not evaluate (the message names the task, session or file).
    #[error("eval: {0}")]
    Eval(String),
    /// `tagsight import`: a bad input file (every bad row named) or an unusable output.
    #[error("import: {0}")]
    Import(String),
    /// `tagsight experiment` failed (the message names the session or file).
    #[error("experiment: {0}")]
    Experiment(String),
    /// A `--tls-*` option is wrong: a file that cannot be read or parsed, a certificate and key
    /// that do not match, a bad server name (each named with the option and the file). A
    /// configuration error: exits with [`crate::config::EX_CONFIG`].
    #[error("{0}")]
    TlsOptions(String),
    /// `tagsight label`: the configuration, its camera calibration file or the labels'
    /// geometry are unusable (the message names the file and key). A configuration error:
    /// exits with [`crate::config::EX_CONFIG`].
    #[error("label: {0}")]
    LabelConfig(String),
    /// `tagsight label`: a session that cannot be labelled (the message names it and why).
    #[error("label: {0}")]
    Label(String),
    /// An output file could not be written.
    #[error("cannot write {}: {error}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        error: std::io::Error,
    },
    /// A second SIGINT/SIGTERM arrived during the clean stop.
    #[error("interrupted again during the clean stop; exiting at once")]
    Interrupted,
}

impl CliError {
    /// The process exit status for this error: [`crate::config::EX_CONFIG`] (78) for a bad
    /// configuration, 1 for everything else.
    pub fn exit_code(&self) -> u8 {
        match self {
            CliError::Config(_)
            | CliError::Setup { .. }
            | CliError::TlsOptions(_)
            | CliError::LabelConfig(_) => crate::config::EX_CONFIG,
            _ => 1,
        }
    }
}

/// The message of an error that ended a command: the error and each cause in its chain,
/// joined by ": ", leaving out a cause whose text the message already holds (most of our
/// errors name their source in their own text, so `{:#}` would print an OS error twice).
pub fn error_text(e: &anyhow::Error) -> String {
    let mut out = e.to_string();
    for cause in e.chain().skip(1) {
        let text = cause.to_string();
        if !out.contains(&text) {
            out.push_str(": ");
            out.push_str(&text);
        }
    }
    out
}

/// The process exit status for an error that ended a command: 78 (`EX_CONFIG`) when a
/// configuration error is behind it, wherever it was met (a [`CliError::Config`] or a bare
/// [`crate::config::ConfigError`], also deep in a context chain), 1 otherwise.
pub fn exit_code(e: &anyhow::Error) -> u8 {
    let config = e.chain().any(|c| {
        c.is::<crate::config::ConfigError>()
            || c.downcast_ref::<CliError>()
                .is_some_and(|c| c.exit_code() == crate::config::EX_CONFIG)
    });
    if config {
        crate::config::EX_CONFIG
    } else {
        1
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{ConfigError, EX_CONFIG};
    use std::path::PathBuf;

    fn config_error() -> ConfigError {
        ConfigError::Io {
            file: PathBuf::from("x.toml"),
            source: std::io::Error::other("gone"),
        }
    }

    #[test]
    fn config_errors_exit_78_wherever_they_are_met() {
        let direct = anyhow::Error::from(CliError::Config(config_error()));
        assert_eq!(exit_code(&direct), EX_CONFIG);
        let bare = anyhow::Error::from(config_error()).context("starting the daemon");
        assert_eq!(exit_code(&bare), EX_CONFIG);
        let wrapped = anyhow::Error::from(CliError::Config(config_error())).context("run");
        assert_eq!(exit_code(&wrapped), EX_CONFIG);
    }

    #[test]
    fn a_cause_already_in_the_message_is_printed_once() {
        let once = anyhow::Error::from(config_error());
        assert_eq!(error_text(&once), "x.toml: cannot read: gone");
        let context = anyhow::Error::from(config_error()).context("starting the daemon");
        assert_eq!(
            error_text(&context),
            "starting the daemon: x.toml: cannot read: gone"
        );
    }

    #[test]
    fn other_errors_exit_1() {
        let e = anyhow::Error::from(CliError::Interrupted);
        assert_eq!(exit_code(&e), 1);
        assert_eq!(exit_code(&anyhow::anyhow!("anything")), 1);
    }
}
