//! `tagsight run --config FILE` (live: the reader over LLRP and the camera over V4L2) and
//! `tagsight replay DIR --config FILE` (the same graph fed from a session directory): the
//! daemon. Both start the publisher, the graph and the sources, publish a status about once a
//! second, talk to systemd (READY, watchdog, STOPPING) and stop cleanly on SIGINT/SIGTERM:
//! ROSpec stopped, connection closed, the graph drained, services dropped. SIGHUP re-reads
//! the configuration and hands each task its new parameters where that is safe.
//!
//! A replay ends by itself when the session is exhausted and prints a JSON summary on stdout.

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

use serde::Serialize;

use super::signal::Shutdown;
use super::CliError;
use crate::config::Config;
use crate::daemon::app::{self, PublishSink};
use crate::daemon::graph::{Delivery, Graph, GraphSpec};
use crate::daemon::notify;
use crate::daemon::source::{self, CameraIntoGraph, ReplayFed};
use crate::daemon::status::{status, Snapshot};
use crate::publish::{PublishSettings, PublisherThread};
use crate::source::camera::{
    self, v4l::V4lDevice, v4l::DEFAULT_TIMEOUT, CameraHandle, CameraSource,
};
use crate::source::replay::{ReplayError, ReplayOptions, Session, StopSignal, VideoMode};

/// Arguments of `tagsight run`.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    /// The configuration file (see config/tagsight.toml).
    #[arg(long, value_name = "FILE")]
    pub config: PathBuf,
}

/// How often the status service is published.
pub const STATUS_INTERVAL: Duration = Duration::from_secs(1);

/// Capacity of the sync actor's inbox: about a second of a busy reader plus frames.
pub const SOURCE_INBOX: usize = 4096;
/// Capacity of each task's inbox, samples.
pub const TASK_INBOX: usize = 256;

/// Where the graph's input comes from.
pub enum Input {
    /// The reader (and camera) of the configuration.
    Live,
    /// A session directory.
    Replay {
        /// The opened session.
        session: Box<Session>,
        /// Video handling and frame timing.
        opts: ReplayOptions,
        /// `None`: as fast as the graph takes it.
        speed: Option<f64>,
    },
}

/// What a daemon run did, printed as JSON by `replay --config`.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RunSummary {
    /// Reads fed into the graph (replay).
    pub reads_fed: u64,
    /// Frames fed into the graph (replay).
    pub frames_fed: u64,
    /// The run ended on a signal rather than at the end of the data.
    pub interrupted: bool,
    /// Results per task, in task order.
    pub results: Vec<u64>,
    /// Result samples sent on the iceoryx2 services (reads, identities, trajectories, ...).
    pub published: u64,
    /// Status samples sent on the status service.
    pub published_status: u64,
    /// Results the publisher dropped (queue full) or refused (NaN).
    pub publish_dropped: u64,
    /// Reads that came after their frame was released.
    pub late_reads: u64,
    /// Reads no task subscribes to (an antenna or EPC outside every task's scope).
    pub reads_out_of_scope: u64,
    /// The final reader-minus-host clock offset estimate, ns.
    pub clock_offset_ns: Option<i64>,
    /// Replay: what the session's capture lost (damaged records, gaps, bad headers, ...);
    /// empty when nothing was. `tagsight replay --config` exits 1 after its summary when
    /// there is anything here.
    pub capture_losses: Vec<String>,
}

/// `tagsight run`.
///
/// # Errors
/// A bad configuration ([`CliError::Config`], exit 78), a publisher that cannot start, a task
/// kind this build lacks.
pub async fn run(args: RunArgs) -> Result<(), CliError> {
    let cfg = Config::load(&args.config)?;
    serve(cfg, &args.config, Input::Live).await.map(|_| ())
}

/// Runs the daemon on `input` until the data ends (replay) or a signal arrives.
///
/// # Errors
/// See [`run`].
pub async fn serve(cfg: Config, config_path: &Path, input: Input) -> Result<RunSummary, CliError> {
    // Every task checked before anything (shared memory, sockets) exists: a configuration
    // the daemon cannot run exits 78, as `check-config` does.
    let setup = |source| CliError::Setup {
        file: config_path.to_owned(),
        source,
    };
    let session_dir = match &input {
        Input::Replay { session, .. } => Some(session.dir().to_path_buf()),
        Input::Live => None,
    };
    let example_files =
        app::check_tasks_for_session(&cfg, session_dir.as_deref()).map_err(setup)?;
    let mut shutdown = Shutdown::new().map_err(CliError::Signal)?;
    let mut hangup = hangup().map_err(CliError::Signal)?;
    let clock: Arc<dyn llrp::clock::Clock> = Arc::new(llrp::clock::SystemClock);
    let lossless = matches!(input, Input::Replay { .. });

    let (publish, publisher) = PublisherThread::spawn(publish_settings(&cfg))
        .map_err(|e| CliError::Daemon(format!("starting the publisher: {e}")))?;
    let built = app::build_tasks_for_session(
        &cfg,
        |_| Box::new(PublishSink::new(publish.clone(), lossless)),
        session_dir.as_deref(),
    )
    .map_err(setup)?;
    let focus_counters = built.focus;
    let mvo_counters = built.mvo;
    let tasks = built.specs;
    let graph = Graph::start(GraphSpec {
        delivery: if lossless {
            Delivery::Lossless
        } else {
            Delivery::Live
        },
        sync: app::sync_settings(&cfg),
        tasks,
        source_inbox: SOURCE_INBOX,
        task_inbox: TASK_INBOX,
        clock: Arc::clone(&clock),
    })
    .map_err(|e| CliError::Daemon(format!("starting the graph: {e}")))?;
    let counters = graph.counters();
    if !example_files.is_empty() {
        tracing::warn!(
            files = ?example_files,
            "running on EXAMPLE calibration (made from a simulated session, not of this site's \
             camera, belt and antennas): results are not calibrated here; calibrate with \
             `tagsight calibrate` and replace these files (config/calibration/README.md)"
        );
        counters.example_calibration.store(true, Ordering::Relaxed);
    }

    // Sources.
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let replay_stop = StopSignal::new();
    let (done_tx, mut done_rx) = tokio::sync::oneshot::channel::<Result<ReplayFed, ReplayError>>();
    let mut reader = None;
    let mut camera: Option<CameraHandle> = None;
    let mut replay_thread = None;
    match input {
        Input::Live => {
            let expected = cfg.reader.clone();
            reader = Some(tokio::spawn(source::run_reader(
                cfg.reader.client_config(),
                Box::new(move |caps| expected.check_capabilities(caps)),
                graph.source_inbox(),
                Arc::clone(&counters),
                stop_rx,
                Arc::clone(&clock),
            )));
            if let Some(c) = &cfg.camera {
                camera = Some(start_camera(c, &graph)?);
            }
            drop(done_tx);
        }
        Input::Replay {
            session,
            opts,
            speed,
        } => {
            let inbox = graph.source_inbox();
            let stop = Arc::clone(&replay_stop);
            counters.reader_connected.store(true, Ordering::Relaxed);
            counters
                .camera_up
                .store(session.video().is_some(), Ordering::Relaxed);
            replay_thread = Some(
                std::thread::Builder::new()
                    .name("replay".into())
                    .spawn(move || {
                        let fed = source::feed_replay(&session, &opts, speed, stop, &inbox);
                        let _ = done_tx.send(fed);
                    })
                    .map_err(|e| CliError::Daemon(format!("starting the replay: {e}")))?,
            );
        }
    }

    notify::ready();
    let started = now_ns(&*clock);
    let mut snap = Snapshot::take(&counters, started);
    let mut ticker = tokio::time::interval(status_interval());
    let mut last_heartbeat = u64::MAX;
    let mut summary = RunSummary::default();
    let mut replay_result = None;
    let mut camera_delivered = 0;
    loop {
        tokio::select! {
            name = shutdown.recv() => {
                tracing::info!(signal = name, "stopping");
                summary.interrupted = true;
                break;
            }
            _ = hangup.recv() => reload(config_path, &cfg, &graph),
            fed = &mut done_rx, if replay_thread.is_some() => {
                replay_result = Some(fed.map_err(|_| CliError::Daemon("the replay thread ended without a result".into())).and_then(|r| r.map_err(CliError::Replay)));
                break;
            }
            _ = ticker.tick() => {
                let now = now_ns(&*clock);
                let (mut s, next) = status(&counters, graph.tasks(), started, &snap, now, cfg.reader.antennas.len());
                snap = next;
                app::add_self_calibration(&mut s, &focus_counters);
                app::add_vo_health(&mut s, &mvo_counters);
                if let Some(c) = &camera {
                    let n = c.counts();
                    s.camera_up = n.delivered > camera_delivered;
                    camera_delivered = n.delivered;
                    s.frames_dropped += n.dropped_sequence + n.dropped_full;
                    s.source_restarts += n.device_failures;
                }
                let line = format!(
                    "reader {}, {:.0} reads/s, {:.1} frames/s",
                    if s.reader_connected { "up" } else { "down" },
                    s.reads_per_s.iter().sum::<f64>(),
                    s.frames_per_s
                );
                let _ = publish.try_send_status(s);
                if notify::alive(&mut last_heartbeat, counters.heartbeat.load(Ordering::Relaxed)) {
                    notify::watchdog_ping();
                }
                notify::status_line(&line);
            }
        }
    }
    notify::stopping();

    // Stop the sources, then drain the graph.
    let _ = stop_tx.send(true);
    replay_stop.raise();
    if let Some(r) = reader {
        let _ = r.await;
    }
    if let Some(c) = camera.take() {
        let _ = tokio::task::spawn_blocking(move || c.stop()).await;
    }
    if let Some(t) = replay_thread {
        let _ = tokio::task::spawn_blocking(move || t.join()).await;
    }
    if replay_result.is_none() {
        if let Ok(fed) = done_rx.try_recv() {
            replay_result = Some(fed.map_err(CliError::Replay));
        }
    }
    let task_counters: Vec<_> = graph
        .tasks()
        .iter()
        .map(|(_, _, c)| Arc::clone(c))
        .collect();
    let _ = tokio::task::spawn_blocking(move || graph.shutdown()).await;

    // A last status with the final counters.
    let now = now_ns(&*clock);
    let (final_status, _) = status(&counters, &[], started, &snap, now, 0);
    let _ = publish.try_send_status(final_status);
    let stats = publish.counters();
    summary.publish_dropped = stats.dropped() + stats.rejected();
    drop(publish);
    let sent = tokio::task::spawn_blocking(move || publisher.join())
        .await
        .ok()
        .and_then(Result::ok)
        .unwrap_or_default();
    summary.published = sent.published.saturating_sub(sent.statuses);
    summary.published_status = sent.statuses;
    summary.results = task_counters
        .iter()
        .map(|c| c.results.load(Ordering::Relaxed))
        .collect();
    summary.late_reads = counters.late_reads.load(Ordering::Relaxed);
    summary.reads_out_of_scope = counters.reads_out_of_scope.load(Ordering::Relaxed);
    summary.clock_offset_ns = counters.clock_offset();
    match replay_result {
        Some(Ok(fed)) => {
            summary.reads_fed = fed.reads;
            summary.frames_fed = fed.frames;
            summary.interrupted |= fed.stopped;
        }
        Some(Err(e)) => return Err(e),
        None => {}
    }
    Ok(summary)
}

/// `tagsight replay DIR --config FILE`: the session through the daemon graph; prints the
/// [`RunSummary`] as JSON.
///
/// # Errors
/// As [`serve`], plus the session's own errors.
pub async fn replay(
    dir: &Path,
    config_path: &Path,
    speed: Option<f64>,
    fps: Option<f64>,
    no_video: bool,
) -> Result<RunSummary, CliError> {
    let cfg = Config::load(config_path)?;
    let session = Session::open(dir)?;
    refuse_unfit_session(dir, &cfg)?;
    let capture_losses = session.rfid_stats().losses();
    let video = if no_video {
        VideoMode::Skip
    } else if app::needs_frames_for_session(&cfg, Some(dir)) {
        VideoMode::Decode
    } else {
        VideoMode::TimesOnly
    };
    let opts = ReplayOptions { video, fps };
    let mut summary = serve(
        cfg,
        config_path,
        Input::Replay {
            session: Box::new(session),
            opts,
            speed,
        },
    )
    .await?;
    summary.capture_losses = capture_losses;
    Ok(summary)
}

/// A simulated session (one with a `truth.json`) whose scene has no tagged object in view for
/// one of the configuration's focus tasks is refused before anything runs: replayed, it
/// would publish identities of score 0 (a cart session through the conveyor's config).
/// A recorded session has no truth and is not judged here.
fn refuse_unfit_session(dir: &Path, cfg: &Config) -> Result<(), CliError> {
    let focus: Vec<_> = cfg
        .tasks
        .iter()
        .filter(|t| matches!(t.spec, crate::config::TaskSpec::Focus { .. }))
        .collect();
    if focus.is_empty() || !dir.join(crate::eval::files::TRUTH_FILE).exists() {
        return Ok(());
    }
    let truth = crate::eval::files::read_truth(dir)
        .map_err(|e| CliError::Unfit(format!("{}: {e}", dir.display())))?;
    for t in focus {
        let prefixes: Vec<String> = t.epcs.iter().map(|p| p.as_str().to_owned()).collect();
        crate::eval::fit::check_fits_focus(&truth, &prefixes, crate::eval::fit::Need::Present)
            .map_err(|e| {
                CliError::Unfit(format!("{}: task `{}` (focus): {e}", dir.display(), t.name))
            })?;
    }
    Ok(())
}

/// Starts the V4L2 camera on its own thread, opening (and reopening, with backoff) the device
/// there: a camera that is missing or goes away never holds up the reader and its tasks.
fn start_camera(
    c: &crate::config::CameraSettings,
    graph: &Graph,
) -> Result<CameraHandle, CliError> {
    let settings = camera::CameraSettings {
        device: c.device.clone(),
        pixel_format: match c.pixel_format {
            crate::config::PixelFormat::Mjpg => camera::PixelFormat::Mjpg,
            crate::config::PixelFormat::Yuyv => camera::PixelFormat::Yuyv,
        },
        width: c.width,
        height: c.height,
        fps: c.fps,
    };
    let opts = camera::SourceOptions::default();
    let opener = V4lDevice::opener(settings, DEFAULT_TIMEOUT, Arc::clone(&opts.clocks));
    let sink = CameraIntoGraph::new(graph.source_inbox(), graph.counters());
    CameraSource::spawn(None, opener, sink, opts, StopSignal::new())
        .map_err(|e| CliError::Daemon(format!("starting the camera thread: {e}")))
}

fn publish_settings(cfg: &Config) -> PublishSettings {
    PublishSettings {
        prefix: cfg.publish.prefix.clone(),
        history: cfg.publish.history,
        max_subscribers: cfg.publish.max_subscribers,
        ..PublishSettings::default()
    }
}

/// Re-reads the configuration and hands every task whose place, kind and name are unchanged
/// its new settings; anything else takes effect at the next start (logged).
fn reload(path: &Path, running: &Config, graph: &Graph) {
    notify::reloading(false);
    match Config::load(path)
        .map_err(|e| e.to_string())
        .and_then(|new| {
            app::check_tasks(&new)
                .map(|_examples| new)
                .map_err(|e| format!("{}: {e}", path.display()))
        }) {
        Err(e) => {
            tracing::error!(error = %e, "SIGHUP: the configuration is not valid; keeping the running one")
        }
        Ok(new) => {
            if new.reader != running.reader
                || new.camera != running.camera
                || new.publish != running.publish
            {
                tracing::warn!(
                    "SIGHUP: reader, camera and publish settings take effect at the next start"
                );
            }
            if new.tasks.len() != running.tasks.len() {
                tracing::warn!("SIGHUP: adding or removing tasks takes effect at the next start");
            }
            for (i, (old, t)) in running.tasks.iter().zip(new.tasks).enumerate() {
                if old.kind() == t.kind() && old.name == t.name {
                    graph.reload(i, t);
                } else {
                    tracing::warn!(
                        task = i,
                        "SIGHUP: a task's kind or name changed; takes effect at the next start"
                    );
                }
            }
        }
    }
    notify::reloading(true);
}

/// The status interval: [`STATUS_INTERVAL`], or less when systemd's watchdog needs pings
/// more often (half its interval).
fn status_interval() -> Duration {
    match notify::watchdog_interval() {
        Some(w) => STATUS_INTERVAL.min(w / 2).max(Duration::from_millis(10)),
        None => STATUS_INTERVAL,
    }
}

fn now_ns(clock: &dyn llrp::clock::Clock) -> i64 {
    i64::try_from(clock.now_utc_us())
        .unwrap_or(i64::MAX)
        .saturating_mul(1000)
}

/// SIGHUP as a stream (never fires where there is no SIGHUP).
struct Hangup {
    #[cfg(unix)]
    hup: tokio::signal::unix::Signal,
}

impl Hangup {
    async fn recv(&mut self) {
        #[cfg(unix)]
        {
            if self.hup.recv().await.is_none() {
                std::future::pending::<()>().await;
            }
        }
        #[cfg(not(unix))]
        std::future::pending::<()>().await;
    }
}

fn hangup() -> std::io::Result<Hangup> {
    Ok(Hangup {
        #[cfg(unix)]
        hup: tokio::signal::unix::signal(tokio::signal::unix::SignalKind::hangup())?,
    })
}
