//! `tagsight replay DIR`: replays a session directory ([`crate::source::replay`]) and prints
//! a summary of it as JSON on stdout: reads per EPC and antenna, frames, the time span, and
//! what the capture lost (reconnects, gaps, skipped bytes, undecodable reports).
//!
//! Samples are merged in timestamp order on virtual time; by default as fast as possible,
//! with `--speed X` at X times real time. Frames are walked, counted against `frames.csv` and
//! timed, but no image is retrieved (a summary needs no pixels); `--no-video` leaves the video
//! out. SIGINT/SIGTERM stop the replay
//! between two samples; the summary then covers what was replayed and says `"complete":
//! false`. A progress bar is drawn on stderr when stderr is a terminal, never otherwise.
//!
//! The summary holds nothing from the wall clock: replaying a session twice prints the same
//! bytes.

use std::collections::BTreeMap;
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::sync::Arc;

use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;

use super::signal::Shutdown;
use super::CliError;
use crate::model::Timestamp;
use crate::source::replay::{
    Clock, Manifest, MonotonicClock, Paced, ReplayError, ReplayOptions, RfidStats, Sample, Session,
    StopSignal, VideoInfo, VideoMode,
};

/// Arguments of `tagsight replay`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReplayArgs {
    /// The session directory (manifest.toml, reader.pcap, optional video.avi and frames.csv).
    #[arg(value_name = "DIR")]
    pub dir: PathBuf,
    /// Play at X times real time (default: as fast as possible).
    #[arg(long, value_name = "X", value_parser = parse_positive)]
    pub speed: Option<f64>,
    /// Leave the video out: tag reads only.
    #[arg(long)]
    pub no_video: bool,
    /// Frame rate to time frames by when the session has no frames.csv (default: the video's).
    #[arg(long, value_name = "FPS", value_parser = parse_positive)]
    pub fps: Option<f64>,
    /// Run the session through the daemon graph of this configuration (tasks, publishing on
    /// iceoryx2) instead of summarising it; prints what the daemon did as JSON.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

fn parse_positive(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        Ok(_) => Err(format!("{s} is not a positive number")),
        Err(e) => Err(format!("{s:?} is not a number: {e}")),
    }
}

/// Reads of one EPC.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct EpcCounts {
    /// All its reads.
    pub reads: u64,
    /// Its reads per antenna port.
    pub by_antenna: BTreeMap<u16, u64>,
    /// Its reads without an antenna.
    #[serde(skip_serializing_if = "is_zero")]
    pub without_antenna: u64,
}

fn is_zero(n: &u64) -> bool {
    *n == 0
}

/// First and last sample on the timeline.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TimeSpan {
    /// Earliest sample, ns since the Unix epoch.
    pub first_ns: Timestamp,
    /// Latest sample.
    pub last_ns: Timestamp,
    /// Between the two, seconds.
    pub duration_s: f64,
}

/// The video part of the summary.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VideoSummary {
    /// The video file.
    pub file: PathBuf,
    /// Whether frames were timed by frames.csv (else by the frame rate).
    pub frames_csv: bool,
    /// What the container says.
    #[serde(flatten)]
    pub info: VideoInfo,
}

/// What `tagsight replay` prints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// The session directory.
    pub session: PathBuf,
    /// False when a signal stopped the replay early or the capture lost data (`losses`).
    pub complete: bool,
    /// What the capture lost (damaged records, gaps, bad headers, undecodable reports, a cut
    /// final record); empty when nothing was. Anything here makes the command exit 1 after
    /// printing the summary.
    pub losses: Vec<String>,
    /// The session's manifest.
    pub manifest: Manifest,
    /// Tag reads replayed.
    pub reads: u64,
    /// Frames replayed.
    pub frames: u64,
    /// First and last sample replayed; absent when there was none.
    pub time_span: Option<TimeSpan>,
    /// Reads per EPC (hex) and antenna.
    pub reads_by_epc: BTreeMap<String, EpcCounts>,
    /// What decoding the capture found: connections, reconnects, gaps, skipped bytes, ...
    pub rfid: RfidStats,
    /// The video, when one was replayed.
    pub video: Option<VideoSummary>,
}

/// Replays `session` and summarises it; `progress` is advanced once per sample.
///
/// # Errors
/// The [`ReplayError`] of a frame that cannot be read or timed.
pub fn summarize(
    session: &Session,
    opts: &ReplayOptions,
    speed: Option<f64>,
    clock: Arc<dyn Clock>,
    stop: Arc<StopSignal>,
    progress: &ProgressBar,
) -> Result<Summary, ReplayError> {
    let mut samples = Paced::new(session.samples(opts)?, speed, clock, stop);
    let mut reads = 0u64;
    let mut frames = 0u64;
    let mut span: Option<(Timestamp, Timestamp)> = None;
    let mut by_epc: BTreeMap<String, EpcCounts> = BTreeMap::new();
    for sample in samples.by_ref() {
        let sample = sample?;
        let t = sample.utc_ns();
        span = Some(span.map_or((t, t), |(a, b)| (a.min(t), b.max(t))));
        match sample {
            Sample::Read(r) => {
                reads += 1;
                let c = by_epc.entry(r.read.epc.to_hex()).or_default();
                c.reads += 1;
                match r.read.antenna {
                    Some(a) => *c.by_antenna.entry(a).or_default() += 1,
                    None => c.without_antenna += 1,
                }
            }
            Sample::Frame(_) => frames += 1,
        }
        progress.inc(1);
    }
    let video = match (session.video(), opts.video) {
        (Some((file, info)), VideoMode::Decode | VideoMode::TimesOnly) => Some(VideoSummary {
            file: file.to_path_buf(),
            frames_csv: session.frame_times().is_some(),
            info: info.clone(),
        }),
        _ => None,
    };
    Ok(Summary {
        session: session.dir().to_path_buf(),
        complete: !samples.was_stopped() && session.rfid_stats().losses().is_empty(),
        losses: session.rfid_stats().losses(),
        manifest: session.manifest().clone(),
        reads,
        frames,
        time_span: span.map(|(first_ns, last_ns)| TimeSpan {
            first_ns,
            last_ns,
            // Exact to the ns for spans below 104 days; seconds are for reading.
            duration_s: last_ns.saturating_sub(first_ns) as f64 / 1e9,
        }),
        reads_by_epc: by_epc,
        rfid: session.rfid_stats().clone(),
        video,
    })
}

/// A bar on stderr when it is a terminal; a hidden one otherwise.
fn progress_bar(total: Option<u64>) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = match total {
        Some(n) => ProgressBar::new(n),
        None => ProgressBar::new_spinner(),
    };
    if let Ok(style) =
        ProgressStyle::with_template("{spinner} replay [{bar:40}] {pos}/{len} samples ({eta})")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar
}

fn replay_blocking(args: &ReplayArgs, stop: Arc<StopSignal>) -> Result<Summary, ReplayError> {
    let session = Session::open(&args.dir)?;
    let st = session.rfid_stats();
    tracing::info!(
        reads = session.reads().len(),
        connections = st.connections.len(),
        gaps = st.gaps,
        skipped_bytes = st.skipped_bytes,
        video = session.video().is_some(),
        "session opened"
    );
    let opts = ReplayOptions {
        video: if args.no_video {
            VideoMode::Skip
        } else {
            VideoMode::TimesOnly
        },
        fps: args.fps,
    };
    let frames = match opts.video {
        VideoMode::Skip => Some(0),
        _ => session.expected_frames(),
    };
    let total = frames.map(|f| f.saturating_add(session.reads().len() as u64));
    let progress = progress_bar(total);
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
    let summary = summarize(&session, &opts, args.speed, clock, stop, &progress);
    progress.finish_and_clear();
    summary
}

/// Runs the command (see the module docs).
///
/// # Errors
/// [`CliError::Replay`] when the session cannot be opened or replayed (naming the file and
/// place), [`CliError::Output`], [`CliError::Signal`], [`CliError::Interrupted`] on a second
/// signal while stopping.
pub async fn run(args: ReplayArgs) -> Result<(), CliError> {
    if let Some(config) = &args.config {
        let summary =
            super::run::replay(&args.dir, config, args.speed, args.fps, args.no_video).await?;
        print_json(&summary)?;
        return if summary.capture_losses.is_empty() {
            Ok(())
        } else {
            Err(CliError::Incomplete {
                file: args.dir.clone(),
                losses: summary.capture_losses.join("; "),
            })
        };
    }
    let mut shutdown = Shutdown::new().map_err(CliError::Signal)?;
    let stop = StopSignal::new();
    let task_stop = Arc::clone(&stop);
    // OpenCV and file reading are blocking: off the async threads.
    let mut task = tokio::task::spawn_blocking(move || replay_blocking(&args, task_stop));
    let joined = tokio::select! {
        r = &mut task => r,
        signal = shutdown.recv() => {
            tracing::info!(signal, "stopping the replay");
            stop.raise();
            tokio::select! {
                r = &mut task => r,
                _ = shutdown.recv() => return Err(CliError::Interrupted),
            }
        }
    };
    let summary = match joined {
        Ok(r) => r?,
        // The replay thread panicked: carry the panic on rather than hide it.
        Err(e) if e.is_panic() => std::panic::resume_unwind(e.into_panic()),
        // Cancelled: the runtime is shutting down.
        Err(_) => return Err(CliError::Interrupted),
    };
    print_json(&summary)?;
    if summary.losses.is_empty() {
        Ok(())
    } else {
        Err(CliError::Incomplete {
            file: summary.session.clone(),
            losses: summary.losses.join("; "),
        })
    }
}

/// Prints `value` as pretty JSON on stdout (a consumer that went away ends quietly).
fn print_json(value: &impl Serialize) -> Result<(), CliError> {
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| CliError::Output(std::io::Error::other(e)))?;
    let mut out = std::io::stdout().lock();
    match writeln!(out, "{text}").and_then(|()| out.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(CliError::Output(e)),
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speed_and_fps_must_be_positive_numbers() {
        assert_eq!(parse_positive("2"), Ok(2.0));
        assert_eq!(parse_positive("0.25"), Ok(0.25));
        for bad in ["0", "-1", "nan", "inf", "fast"] {
            assert!(parse_positive(bad).is_err(), "{bad}");
        }
    }
}
