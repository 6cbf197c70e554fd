//! `tagsight record --reader HOST[:PORT] --camera /dev/videoN --out DIR`: a live reader and a
//! live camera into a session directory ([`crate::record`]) that `tagsight replay` reads:
//! `reader.pcap`, `video.avi`, `frames.csv`, `manifest.toml`. Runs until `--duration` or
//! SIGINT/SIGTERM, then stops cleanly (ROSpec stopped, connection closed, files finalised); a
//! second signal during the stop exits at once. Prints what was written as JSON on stdout.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use llrp::client::{ClientConfig, InventorySettings};
use tokio::sync::oneshot;

use super::inventory::{parse_seconds, reader_address_or_port};
use super::signal::Shutdown;
use super::tls_args::ReaderTlsArgs;
use super::CliError;
use crate::record::{self, RecordOptions, DEFAULT_QUEUE};
use crate::source::camera::v4l::{V4lDevice, DEFAULT_TIMEOUT};
use crate::source::camera::{CameraSettings, PixelFormat, SourceOptions};

/// Arguments of `tagsight record`.
#[derive(Debug, Clone, clap::Args)]
pub struct RecordArgs {
    /// The reader: HOST or HOST:PORT (port 5084 when omitted, 5085 with --tls-*; IPv6 as
    /// [ADDR]:PORT).
    #[arg(long, value_name = "HOST[:PORT]")]
    pub reader: String,
    /// The camera's V4L2 device node.
    #[arg(long, value_name = "DEVICE")]
    pub camera: PathBuf,
    /// The session directory to write (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Stop after this many seconds (fractions allowed); else at SIGINT/SIGTERM.
    #[arg(long, value_name = "SECS", value_parser = parse_seconds)]
    pub duration: Option<Duration>,
    /// The camera's pixel format.
    #[arg(long, value_enum, default_value_t = PixelFormat::Mjpg)]
    pub pixel_format: PixelFormat,
    /// Frame width, pixels.
    #[arg(long, value_name = "PX", default_value_t = 640,
          value_parser = clap::value_parser!(u32).range(1..=8192))]
    pub width: u32,
    /// Frame height, pixels.
    #[arg(long, value_name = "PX", default_value_t = 480,
          value_parser = clap::value_parser!(u32).range(1..=8192))]
    pub height: u32,
    /// Frames per second.
    #[arg(long, value_name = "FPS", default_value_t = 30,
          value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub fps: u32,
    /// Antenna ports to use, comma-separated (default: all the reader has).
    #[arg(long, value_name = "N,...", value_delimiter = ',')]
    pub antennas: Vec<u16>,
    /// Reader mode by its ModeIdentifier (1000 = AutoSet Dense Reader).
    #[arg(long, value_name = "ID", default_value_t = 1000)]
    pub mode_id: u32,
    /// Transmit power, dBm (default: the reader's maximum).
    #[arg(long, value_name = "DBM", allow_negative_numbers = true)]
    pub power_dbm: Option<f64>,
    /// LLRP over TLS.
    #[command(flatten)]
    pub tls: ReaderTlsArgs,
}

impl RecordArgs {
    /// The camera settings asked for.
    pub fn camera_settings(&self) -> CameraSettings {
        CameraSettings {
            device: self.camera.clone(),
            pixel_format: self.pixel_format,
            width: self.width,
            height: self.height,
            fps: self.fps,
        }
    }

    /// The reader's client configuration (session 2, dual target, as `inventory`'s defaults).
    ///
    /// # Errors
    /// [`CliError::TlsOptions`] when a `--tls-*` option is wrong.
    pub fn client_config(&self) -> Result<ClientConfig, CliError> {
        let mut cfg = ClientConfig::new(reader_address_or_port(
            &self.reader,
            self.tls.default_port(),
        ));
        cfg.tls = self.tls.client(&self.reader)?;
        cfg.inventory = InventorySettings {
            antennas: self.antennas.clone(),
            power_dbm: self.power_dbm,
            mode_identifier: self.mode_id,
            session: 2,
            search_mode: Some(2),
            ..InventorySettings::default()
        };
        Ok(cfg)
    }
}

/// Runs `tagsight record`.
///
/// # Errors
/// What [`record::record`] reports (a camera that cannot be opened, a reader that refuses or
/// fails, a file that cannot be written), [`CliError::Signal`], [`CliError::Interrupted`].
pub async fn run(args: RecordArgs) -> Result<(), CliError> {
    let mut shutdown = Shutdown::new().map_err(CliError::Signal)?;
    let source = SourceOptions::default();
    let camera = args.camera_settings();
    let opener = V4lDevice::opener(camera.clone(), DEFAULT_TIMEOUT, Arc::clone(&source.clocks));
    let opts = RecordOptions {
        client: args.client_config()?,
        camera,
        out: args.out.clone(),
        source,
        queue: DEFAULT_QUEUE,
    };
    let (stop_tx, stop_rx) = oneshot::channel::<()>();
    let duration = args.duration;
    let stop = async move {
        tokio::select! {
            _ = stop_rx => {}
            () = async {
                match duration {
                    Some(d) => tokio::time::sleep(d).await,
                    None => std::future::pending().await,
                }
            } => {}
        }
    };
    let rec = record::record(opts, opener, stop);
    tokio::pin!(rec);
    let result = tokio::select! {
        r = &mut rec => r,
        signal = shutdown.recv() => {
            tracing::info!(signal, "stopping on signal");
            let _ = stop_tx.send(());
            tokio::select! {
                r = &mut rec => r,
                _ = shutdown.recv() => return Err(CliError::Interrupted),
            }
        }
    };
    let summary = result?;
    let line = serde_json::to_string(&summary).map_err(|e| CliError::Output(e.into()))?;
    println!("{line}");
    Ok(())
}
