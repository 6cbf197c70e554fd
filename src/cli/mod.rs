//! The subcommands of the `tagsight` binary: each module holds one command's arguments (clap)
//! and its implementation, so that `src/main.rs` only parses and dispatches.
//!
//! - [`emulate`]: an emulated Impinj R420 on a TCP port, until SIGINT/SIGTERM.
//! - [`inventory`]: one LLRP session against a reader, one output line per tag read.
//! - [`decode`]: a raw LLRP byte stream or a pcap/pcapng of LLRP traffic, as JSON lines.
//! - [`simulate`]: a scene turned into a session directory (pcap, video, truth).
//! - [`replay`]: a session directory replayed on virtual time, summarised as JSON.
//! - [`calibrate`]: camera intrinsics and the belt plane from checkerboard images.
//!
//! Data goes to stdout, one record a line; logs and diagnostics go to stderr.

pub mod calibrate;
pub mod decode;
pub mod emulate;
pub mod inventory;
pub mod output;
pub mod replay;
mod signal;
pub mod simulate;

use std::path::PathBuf;

/// Why a command failed. Each message is complete on its own (it names the file, address or
/// request), so `main` prints it as it is.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// Talking to the reader failed: the client's own message (refused, rejected, timeout...).
    #[error(transparent)]
    Client(#[from] llrp::client::ClientError),
    /// The scene file or an override is wrong (the message names the key).
    #[error("{0}")]
    Scene(String),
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
    /// A calibration failed: the calibration's own message (it names the file or image).
    #[error(transparent)]
    Calibrate(#[from] crate::vision::calibrate::CalibrationError),
    /// Writing to stdout failed (other than the consumer going away, which ends quietly).
    #[error("writing output: {0}")]
    Output(std::io::Error),
    /// The signal handlers could not be installed.
    #[error("installing signal handlers: {0}")]
    Signal(std::io::Error),
    /// A second SIGINT/SIGTERM arrived during the clean stop.
    #[error("interrupted again during the clean stop; exiting at once")]
    Interrupted,
}
