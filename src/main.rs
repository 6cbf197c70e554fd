//! The `tagsight` binary: parses the command line, sets up logging (stderr) and dispatches to
//! [`tagsight::cli`]. Nothing else lives here.

use std::io::IsTerminal;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use tagsight::cli::{calibrate, decode, emulate, inventory, replay, simulate};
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
    /// Run an emulated Impinj R420 over a field of static tags, until SIGINT/SIGTERM.
    Emulate(emulate::EmulateArgs),
    /// Inventory a reader and print one line per tag read (JSON or CSV) on stdout.
    Inventory(inventory::InventoryArgs),
    /// Print every LLRP message of a raw byte stream or a pcap/pcapng as JSON lines.
    Decode(decode::DecodeArgs),
    /// Replay a session directory (pcap, video, frames.csv) in timestamp order; print a summary
    /// as JSON.
    Replay(replay::ReplayArgs),
    /// Simulate a scene into a session directory: reader.pcap, video.avi, frames.csv,
    /// truth.json, manifest.toml.
    Simulate(simulate::SimulateArgs),
    /// Calibrate the camera (intrinsics) or the belt plane from checkerboard images; writes a
    /// TOML file and prints a JSON summary.
    Calibrate(calibrate::CalibrateArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // Logs go to stderr: stdout carries data. RUST_LOG overrides the default level.
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .init();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("tagsight: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Decode(args) => decode::run(&args)?,
        Command::Emulate(args) => runtime()?.block_on(emulate::run(args))?,
        Command::Inventory(args) => runtime()?.block_on(inventory::run(args))?,
        Command::Replay(args) => runtime()?.block_on(replay::run(args))?,
        Command::Simulate(args) => runtime()?.block_on(simulate::run(args))?,
        Command::Calibrate(args) => calibrate::run(&args)?,
    }
    Ok(())
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")
}
