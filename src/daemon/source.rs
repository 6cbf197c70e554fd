//! The sources' side of the graph: what turns a session directory, a reader or a camera into
//! [`SourceEvent`]s in the sync actor's inbox. Sources know nothing of fusion
//! (`shared/docs/DESIGN.md`, "The flow"); replay and live differ only in which of these runs.

use std::sync::atomic::Ordering;
use std::sync::Arc;

use tokio::sync::{mpsc, watch};

use super::counters::Counters;
use super::graph::SourceEvent;
use super::inbox::Inbox;
use crate::source::replay::{
    MonotonicClock, Paced, ReplayError, ReplayOptions, Sample, Session, StopSignal,
};

/// What a replay fed into the graph.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplayFed {
    /// Reads handed over.
    pub reads: u64,
    /// Frames handed over.
    pub frames: u64,
    /// The replay ended early (stop signal).
    pub stopped: bool,
}

/// Feeds `session` into `inbox` losslessly, in timestamp order, at `speed` times real time
/// (`None`: as fast as the graph takes it), then closes the inbox. Blocking: run it on its own
/// thread. A read's arrival time is its capture time in the pcap.
///
/// # Errors
/// The replay source's errors (the video, frame timing); the inbox is closed either way.
pub fn feed_replay(
    session: &Session,
    opts: &ReplayOptions,
    speed: Option<f64>,
    stop: Arc<StopSignal>,
    inbox: &Inbox<SourceEvent>,
) -> Result<ReplayFed, ReplayError> {
    let result = feed_samples(session, opts, speed, stop, inbox);
    inbox.close();
    result
}

fn feed_samples(
    session: &Session,
    opts: &ReplayOptions,
    speed: Option<f64>,
    stop: Arc<StopSignal>,
    inbox: &Inbox<SourceEvent>,
) -> Result<ReplayFed, ReplayError> {
    let samples = session.samples(opts)?;
    let mut paced = Paced::new(samples, speed, Arc::new(MonotonicClock::new()), stop);
    let mut fed = ReplayFed::default();
    for sample in paced.by_ref() {
        let event = match sample? {
            Sample::Read(r) => {
                fed.reads += 1;
                SourceEvent::Read {
                    read: r.read,
                    arrival_ns: r.arrival_ns,
                }
            }
            Sample::Frame(f) => {
                fed.frames += 1;
                SourceEvent::Frame(Arc::new(f))
            }
        };
        if inbox.send(event).is_err() {
            break; // the graph is gone
        }
    }
    fed.stopped = paced.was_stopped();
    Ok(fed)
}

/// Checks a connected reader's capabilities against the configuration (e.g. its region).
pub type ReaderCheck =
    Box<dyn Fn(&llrp::params::capabilities::ReaderCapabilities) -> Result<(), String> + Send>;

/// Runs the LLRP client (reconnecting with backoff, [`llrp::client::run`]) until `stop`
/// turns true, pushing every read into `inbox` stamped with its arrival time on the host
/// clock. Never waits for the graph: a full inbox drops its oldest item (counted in
/// `counters.reads_dropped`). Connections and reconnects are counted.
pub async fn run_reader(
    cfg: llrp::client::ClientConfig,
    check: ReaderCheck,
    inbox: Inbox<SourceEvent>,
    counters: Arc<Counters>,
    stop: watch::Receiver<bool>,
    clock: Arc<dyn llrp::clock::Clock>,
) {
    let (tx, mut rx) = mpsc::channel(64);
    let transport = match &cfg.tls {
        Some(t) => format!("LLRP over TLS (reader trusted by {})", t.trust()),
        None => "plain LLRP over TCP (no authentication: docs/SECURITY.md)".to_owned(),
    };
    tracing::info!(reader = %cfg.addr, %transport, "connecting to the reader");
    let client = tokio::spawn(llrp::client::run(cfg, tx, stop, || None));
    let mut connected_once = false;
    while let Some(event) = rx.recv().await {
        match event {
            llrp::client::ClientEvent::Connected(info) => {
                if connected_once {
                    counters.source_restarts.fetch_add(1, Ordering::Relaxed);
                }
                connected_once = true;
                counters.reader_connected.store(true, Ordering::Relaxed);
                if let Err(why) = check(&info.capabilities) {
                    tracing::error!(%why, "the reader is not what the configuration expects");
                }
                tracing::info!(
                    channels = info.hop_table_khz.len(),
                    "reader connected and inventorying"
                );
            }
            llrp::client::ClientEvent::Reads(reads) => {
                let arrival_ns = clock.now_utc_us() as i64 * 1000;
                for read in reads {
                    match inbox.push_drop_oldest(SourceEvent::Read { read, arrival_ns }) {
                        Ok(lost) => lost.iter().for_each(|l| counters.count_dropped(l)),
                        Err(_) => break,
                    }
                }
            }
            llrp::client::ClientEvent::Disconnected { reason, retry_in } => {
                counters.reader_connected.store(false, Ordering::Relaxed);
                tracing::warn!(%reason, ?retry_in, "reader down; retrying");
            }
            llrp::client::ClientEvent::Stopped => break,
        }
    }
    counters.reader_connected.store(false, Ordering::Relaxed);
    let _ = client.await;
}

/// The camera's frames into the sync actor's inbox: never waits (a full inbox drops its oldest
/// item, counted by kind). The camera's own drops (sequence gaps, decode errors) are counted
/// by the camera source and reported by the status loop.
pub struct CameraIntoGraph {
    inbox: Inbox<SourceEvent>,
    counters: Arc<Counters>,
}

impl CameraIntoGraph {
    /// A sink into `inbox`.
    pub fn new(inbox: Inbox<SourceEvent>, counters: Arc<Counters>) -> Self {
        Self { inbox, counters }
    }
}

impl crate::source::camera::FrameSink for CameraIntoGraph {
    fn offer(
        &mut self,
        captured: crate::source::camera::CapturedFrame,
    ) -> crate::source::camera::Offered {
        match self
            .inbox
            .push_drop_oldest(SourceEvent::Frame(Arc::new(captured.frame)))
        {
            Ok(lost) => {
                lost.iter().for_each(|l| self.counters.count_dropped(l));
                crate::source::camera::Offered::Taken
            }
            Err(_) => crate::source::camera::Offered::Closed,
        }
    }
}
