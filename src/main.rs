//! The `tagsight` binary: parses the command line, sets up logging (stderr) and dispatches to
//! [`tagsight::cli`]. Nothing else lives here.

use std::io::IsTerminal;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use tagsight::cli::{
    calibrate, check_config, decode, emulate, eval, experiment, import, inventory, label, locate,
    pattern, record, replay, run as daemon, simulate, subscribe, train,
};
use tracing_subscriber::EnvFilter;

/// Fuses an Impinj R420 RFID reader (LLRP) with a camera.
#[derive(Debug, Parser)]
#[command(name = "tagsight", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Validate a daemon configuration file and print a summary; exit 78 if it is bad.
    CheckConfig(check_config::CheckConfigArgs),
    /// Run an emulated Impinj R420 over a field of static tags, until SIGINT/SIGTERM.
    Emulate(emulate::EmulateArgs),
    /// Inventory a reader and print one line per tag read (JSON or CSV) on stdout.
    Inventory(inventory::InventoryArgs),
    /// Print every LLRP message of a raw byte stream or a pcap/pcapng as JSON lines.
    Decode(decode::DecodeArgs),
    /// Replay a session directory (pcap, video, frames.csv) in timestamp order; print a summary
    /// as JSON.
    Replay(replay::ReplayArgs),
    /// Run the daemon: the reader (and camera) of the configuration through the tasks to the
    /// iceoryx2 services, until SIGINT/SIGTERM; SIGHUP reloads task parameters.
    Run(daemon::RunArgs),
    /// Simulate a scene into a session directory: reader.pcap, video.avi, frames.csv,
    /// truth.json, manifest.toml.
    Simulate(simulate::SimulateArgs),
    /// Record a live reader and camera into a session directory: reader.pcap, video.avi,
    /// frames.csv, manifest.toml (what `replay` reads).
    Record(record::RecordArgs),
    /// Print one JSON line per sample of one of the daemon's iceoryx2 services, until
    /// --count samples, --timeout, or SIGINT/SIGTERM.
    Subscribe(subscribe::SubscribeArgs),
    /// Calibrate the camera (intrinsics) or the belt plane from checkerboard images, the
    /// antenna positions from tape measurements (Eq. 3.36) or the hardware phase offsets from
    /// a calibration session (Eq. 3.34-3.35); writes a TOML file and prints a JSON summary.
    Calibrate(calibrate::CalibrateArgs),
    /// Run a focus task over a simulated session and score it against the session's
    /// truth.json: ROC, localisation error, plots (DIR/report.json, roc.png, error_cdf.png).
    Eval(eval::EvalArgs),
    /// Run the thesis' experiments on simulated sessions: `experiment focus` reproduces
    /// Fig. 3.18-3.22 (DIR/results.json, the figures, DIR/RESULTS.md).
    Experiment(experiment::ExperimentArgs),
    /// Compute a dipole's or a tag pair's radiation patterns and mutual terms with NEC2
    /// (nec2c) and write them as a pattern file (JSON); print a summary as JSON.
    Pattern(pattern::PatternArgs),
    /// Train a network: `train orien3d` pre-trains the RF-Orien3D CNN on simulated
    /// fingerprints and fine-tunes it; writes the weights file and the loss curve (PNG).
    Train(train::TrainArgs),
    /// Locate stationary tags in 3-D (RF-MVO) over a session with a known path (poses.csv):
    /// DIR/positions.json.
    Locate(locate::LocateArgs),
    /// Import a reads log (`import reads-csv READS.csv [--poses POSES.csv] --out SESSION`) as a
    /// session directory whose reader.pcap is a genuine LLRP conversation.
    Import(import::ImportArgs),
    /// Label a session's video frames: `label orien3d SESSION --config FILE [--out FILE]`
    /// writes the antenna's azimuth and elevation seen from an orien3d task's two-tag array,
    /// from the checkerboard on the array's face (thesis Sec. 5.6, Eq. 5.29-5.30), as CSV.
    Label(label::LabelArgs),
}

impl Command {
    /// The daemon configuration the command runs with, if any (its `[logging]` applies).
    fn config_path(&self) -> Option<&std::path::Path> {
        match self {
            Command::Run(a) => Some(&a.config),
            Command::Replay(a) => a.config.as_deref(),
            Command::Eval(a) => Some(&a.config),
            Command::Locate(a) => a.config.as_deref(),
            Command::Label(a) => match &a.target {
                label::LabelTarget::Orien3d(a) => Some(&a.config),
            },
            _ => None,
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // A bad file is reported (exit 78) when the command loads it; here it only means the
    // default logging.
    let logging = cli
        .command
        .config_path()
        .and_then(|p| tagsight::config::Config::load(p).ok())
        .map(|c| c.logging);
    init_logging(logging.as_ref());
    // iceoryx2 warns "No config file was loaded" on every start (its defaults are what we
    // use) and logs a subscriber's retries: noise that reads like errors. Its errors still show;
    // IOX2_LOG_LEVEL=Warn (or Info, Debug) brings the rest back.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("tagsight: error: {}", tagsight::cli::error_text(&e));
            // A configuration error, wherever it is met, exits 78 (EX_CONFIG).
            ExitCode::from(tagsight::cli::exit_code(&e))
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::CheckConfig(args) => check_config::run(&args)?,
        Command::Decode(args) => decode::run(&args)?,
        Command::Emulate(args) => runtime()?.block_on(emulate::run(args))?,
        Command::Inventory(args) => runtime()?.block_on(inventory::run(args))?,
        Command::Replay(args) => runtime()?.block_on(replay::run(args))?,
        Command::Run(args) => runtime()?.block_on(daemon::run(args))?,
        Command::Simulate(args) => runtime()?.block_on(simulate::run(args))?,
        Command::Record(args) => runtime()?.block_on(record::run(args))?,
        Command::Subscribe(args) => subscribe::run(&args)?,
        Command::Calibrate(args) => calibrate::run(&args)?,
        Command::Eval(args) => eval::run(&args)?,
        Command::Experiment(args) => experiment::run(&args)?,
        Command::Pattern(args) => pattern::run(&args)?,
        Command::Train(args) => train::run(&args)?,
        Command::Locate(args) => locate::run(&args)?,
        Command::Import(args) => import::run(&args)?,
        Command::Label(args) => label::run(&args)?,
    }
    Ok(())
}

/// Logs go to stderr (the journal under systemd): stdout carries data. `RUST_LOG` overrides
/// the configuration's `[logging] level`, which overrides the default `info`.
fn init_logging(cfg: Option<&tagsight::config::LoggingSettings>) {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| {
        cfg.and_then(|c| EnvFilter::try_new(&c.level).ok())
            .unwrap_or_else(|| EnvFilter::new("info"))
    });
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    match cfg.map(|c| c.format) {
        Some(tagsight::config::LogFormat::Json) => builder.json().init(),
        _ => builder.with_ansi(std::io::stderr().is_terminal()).init(),
    }
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")
}
