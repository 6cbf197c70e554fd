//! Timestamp synchronisation: tag reads and camera frames on one host timeline, and per frame
//! the reads nearest to it (thesis Sec. 3.4.4, **Eq. 3.37**; `shared/docs/DESIGN.md`, "Time"
//! and "Matching"). Pure logic over plain data: no clock, no channel, no thread. The sync
//! actor feeds it samples and "now" and forwards what it emits.
//!
//! - [`offset`]: [`ClockOffsetEstimator`], the reader-minus-host clock offset by
//!   minimum-delay filtering.
//! - [`matching`]: Eq. 3.37 itself, nearest read and the same-channel rule.
//! - [`filter`]: [`EpcFilter`], which EPCs a subscription wants.
//! - this module: [`Synchronizer`], which keeps per-stream read histories, holds frames until
//!   they can be matched, and releases them.
//!
//! # The timeline
//! One instant type, [`Timestamp`] (UTC ns, host clock). A read's time is its reader
//! `FirstSeenTimestampUTC` minus the estimated reader-minus-host offset at its arrival
//! ([`Synchronizer::host_time`]); a read without a FirstSeen timestamp (or one past the year
//! 2262) is placed at its arrival time. The offset is fixed for a read when it is pushed: later
//! refinements of the estimate do not move reads already placed. Frames come already on the
//! host timeline ([`Frame::utc_ns`]).
//!
//! # Streams and subscriptions
//! A *stream* is one (EPC, antenna) pair; a read without an AntennaID is on antenna 0 (LLRP
//! antennas are 1-based). Each task subscribes with a [`Subscription`]: an [`EpcFilter`], an
//! optional antenna list, and a [`SyncMode`]:
//! - [`SyncMode::EveryRead`]: every matching read, at once, as a [`SyncedSample`] without a
//!   frame (`reads` holds that one read, `utc_ns` its host time), in push order.
//! - [`SyncMode::ReadsAndFrames`]: as EveryRead, and every frame at once too, as a
//!   [`SyncedSample`] with the frame and no reads (the `mvo` task's visual odometry: it
//!   places each read itself, between the camera poses around it).
//! - [`SyncMode::PerFrame`]: one [`SyncedSample`] per frame at `t_c = frame.utc_ns`: for each
//!   stream in the subscription's scope with a read within [`SyncSettings::horizon_ns`] of
//!   `t_c`, its nearest read (Eq. 3.37, rules in [`matching`]), ordered by (EPC, antenna);
//!   with `same_channel`, the reads of one EPC share one channel (`f(A_1) = f(A_2)`). A frame
//!   with no stream in range is still released, with no reads.
//!
//! # Release rule
//! A frame waits in its task's queue until it can be matched well or has waited long enough:
//! - A stream in scope is **awaited** by a frame at `t_c` when its newest read lies in
//!   `[t_c − horizon, t_c]`: it was active recently and has not yet shown a read past `t_c`.
//!   A stream silent for longer than the horizon (a tag that left, an antenna unplugged) is
//!   no longer awaited; a stream whose newest read is past `t_c` is done (the reader reports
//!   each stream in time order, so no nearer read can still come).
//! - Under `same_channel`, an EPC's pairing can still improve after every stream has read
//!   past `t_c`: a later read on the shared channel may be nearer than the chosen one. So
//!   the EPC's streams stay awaited until each has read past `t_c + W`, `W` the current
//!   pairing's worst distance (a later read, farther than `W`, cannot improve it), or past
//!   `t_c + horizon` while no channel covers all of its antennas with reads in range (a
//!   later read could complete one). A frame released complete thus has exactly the
//!   matches it would have had with all the data.
//! - **Complete**: no stream in scope is awaited. The frame is released at once.
//! - **Timeout**: `now ≥ t_c + max_wait_ns`, where "now" is what the caller last passed to
//!   [`Synchronizer::advance`] (replay: the newest sample's time; live: the host clock), so
//!   a replay is deterministic. The frame is matched with the reads at hand.
//! - **Overflow**: more than [`SyncSettings::max_pending_frames`] frames waiting: the oldest
//!   is released as it stands (counted).
//! - **Flush**: [`Synchronizer::flush`] at the end of the stream releases everything.
//!
//! Frames are released in time order per task. A frame pushed with a time before one its task
//! already released is released at once (counted as out of order). Every frame goes out
//! exactly once per PerFrame task (property-tested on arbitrary input).
//!
//! The cost of completeness grows with the number of streams: a frame waits for the slowest
//! of them. With 40 tags on two antennas at ~10 reads/s, nearly every frame waits out a
//! 250 ms bound, and about 500 ms makes matches final (`docs/BENCHMARKS.md`).
//!
//! A read is **late** when a frame its stream could have served was already released without
//! it: some PerFrame task covering the stream has released a frame past the midpoint between
//! this read and the stream's previous one (so this read was nearer to it) and within the
//! horizon of it. Late reads are counted once each, never dropped silently; they still serve
//! frames that are pending. A stream's first read (or first after it was forgotten) is never
//! late: no frame could have waited for a stream not seen yet. The rule looks at each stream
//! alone; under the same-channel rule a read can also matter to a released frame through
//! the pairing, which this count does not see.
//!
//! # Memory
//! Per stream, only reads a pending or future frame can still use are kept: from the oldest
//! frame time still to be matched (the front of the queues, else the newest frame pushed, and
//! never before `now − horizon − max_wait`) minus the horizon, and always the newest read;
//! at most [`SyncSettings::max_reads_per_stream`] (the oldest go first, counted). Streams
//! unused for longer than that are forgotten; at most [`SyncSettings::max_streams`] exist at
//! once (reads of further streams still pass to EveryRead tasks, but are not kept; counted).
//! Reads are only kept for streams some PerFrame task covers.

pub mod filter;
pub mod matching;
pub mod offset;

#[cfg(test)]
mod tests;

use std::collections::{HashMap, VecDeque};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

pub use filter::{EpcFilter, EpcFilterError, EpcPrefixProblem};
use matching::{nearest, same_channel_picks, Candidate, Stored};
pub use offset::{ClockOffsetEstimator, OffsetSettings};

use crate::model::{Epc, Frame, TagRead, Timestamp};

// Frames are shared between tasks and threads as `Arc<Frame>`: that needs `Frame: Send + Sync`,
// which holds because opencv's `Mat` implements both (opencv 0.101).
const _: fn() = || {
    fn shared_across_threads<T: Send + Sync>() {}
    shared_across_threads::<Arc<Frame>>();
    shared_across_threads::<SyncedSample>();
};

/// How a subscription is fed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum SyncMode {
    /// Every matching read at once, on the host timeline (the pass-through `reads` task).
    EveryRead,
    /// Every matching read at once, and every frame at once (without reads): the `mvo` task
    /// with visual odometry.
    ReadsAndFrames,
    /// One sample per frame with the nearest read of each stream (Eq. 3.37).
    PerFrame {
        /// Reads of one EPC across antennas share a channel (`f(A_1) = f(A_2)`, as RF-Focus
        /// needs).
        same_channel: bool,
    },
}

impl SyncMode {
    /// Whether each read goes out at once, alone (EveryRead, ReadsAndFrames).
    pub fn every_read(self) -> bool {
        matches!(self, Self::EveryRead | Self::ReadsAndFrames)
    }
}

/// What one task wants from the synchroniser.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Subscription {
    /// Which EPCs (hex prefixes; empty: all).
    #[serde(default)]
    pub epcs: EpcFilter,
    /// Which antenna ports (1-based); `None`: all. A read without an AntennaID matches only
    /// `None`.
    #[serde(default)]
    pub antennas: Option<Vec<u16>>,
    /// How it is fed.
    pub mode: SyncMode,
}

impl Subscription {
    /// Whether a read of `epc` on `antenna` is in this subscription's scope.
    pub fn covers(&self, epc: &Epc, antenna: Option<u16>) -> bool {
        let antenna_ok = match (&self.antennas, antenna) {
            (None, _) => true,
            (Some(list), Some(a)) => list.contains(&a),
            (Some(_), None) => false,
        };
        antenna_ok && self.epcs.matches(epc)
    }
}

/// A read as it went out: the read and its place on the host timeline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchedRead {
    /// The read as the reader reported it.
    pub read: TagRead,
    /// Its host time, ns (FirstSeen minus the estimated offset, or the arrival time).
    pub utc_ns: Timestamp,
}

/// What a task receives: one frame with its matched reads (PerFrame), or one read (EveryRead).
#[derive(Debug, Clone)]
pub struct SyncedSample {
    /// The frame (PerFrame), `None` for EveryRead.
    pub frame: Option<Arc<Frame>>,
    /// The frame's time (PerFrame) or the read's (EveryRead), host timeline.
    pub utc_ns: Timestamp,
    /// PerFrame: the nearest read of each stream within the horizon, ordered by (EPC,
    /// antenna); EveryRead: the one read.
    pub reads: Vec<MatchedRead>,
}

/// The synchroniser's settings (`[sync]` in the config). Every field has a default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SyncSettings {
    /// Longest a frame waits for its awaited streams, ns of data time (default 250 ms).
    pub max_wait_ns: i64,
    /// How far from a frame a read may be matched, and how recently a stream must have been
    /// read to be awaited, ns (default 1 s).
    pub horizon_ns: i64,
    /// Most frames waiting per PerFrame task (default 64); the oldest goes out on overflow.
    pub max_pending_frames: usize,
    /// Most reads kept per stream (default 1024).
    pub max_reads_per_stream: usize,
    /// Most (EPC, antenna) streams tracked at once (default 8192).
    pub max_streams: usize,
    /// Offset alarm bound, ns (default 100 ms): see [`OffsetSettings::alarm_bound_ns`].
    pub offset_alarm_ns: i64,
    /// Offset estimation window, ns (default 20 s): see [`OffsetSettings::window_ns`].
    pub offset_window_ns: i64,
    /// Offset estimation bin, ns (default 1 s): see [`OffsetSettings::bin_ns`].
    pub offset_bin_ns: i64,
    /// Largest believed clock drift, ppm (default 500): see [`OffsetSettings::max_drift_ppm`].
    pub max_drift_ppm: f64,
}

impl Default for SyncSettings {
    fn default() -> Self {
        let o = OffsetSettings::default();
        Self {
            max_wait_ns: 250_000_000,
            horizon_ns: 1_000_000_000,
            max_pending_frames: 64,
            max_reads_per_stream: 1024,
            max_streams: 8192,
            offset_alarm_ns: o.alarm_bound_ns,
            offset_window_ns: o.window_ns,
            offset_bin_ns: o.bin_ns,
            max_drift_ppm: o.max_drift_ppm,
        }
    }
}

/// One setting out of range: its key and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("sync.{key}: {problem}")]
pub struct SettingError {
    /// The key, as in the config's `[sync]` table.
    pub key: &'static str,
    /// What is wrong.
    pub problem: String,
}

impl SyncSettings {
    /// The offset estimator's part of the settings.
    pub fn offset_settings(&self) -> OffsetSettings {
        OffsetSettings {
            window_ns: self.offset_window_ns,
            bin_ns: self.offset_bin_ns,
            max_drift_ppm: self.max_drift_ppm,
            alarm_bound_ns: self.offset_alarm_ns,
        }
    }

    /// Checks every setting.
    ///
    /// # Errors
    /// Every setting out of range, each with its key ([`Synchronizer::new`] would bring them
    /// into range instead).
    pub fn validate(&self) -> Result<(), Vec<SettingError>> {
        let mut e = Vec::new();
        let mut bad = |key, problem: String| e.push(SettingError { key, problem });
        if self.max_wait_ns < 0 {
            bad(
                "max_wait_ns",
                format!("{} ns; must be >= 0", self.max_wait_ns),
            );
        }
        if self.horizon_ns <= 0 {
            bad("horizon_ns", format!("{} ns; must be > 0", self.horizon_ns));
        }
        if self.max_pending_frames == 0 {
            bad("max_pending_frames", "0; must be >= 1".into());
        }
        if self.max_reads_per_stream < 2 {
            bad(
                "max_reads_per_stream",
                format!("{}; must be >= 2", self.max_reads_per_stream),
            );
        }
        if self.max_streams == 0 {
            bad("max_streams", "0; must be >= 1".into());
        }
        for (key, problem) in self.offset_settings().problems() {
            let key = match key {
                "window_ns" => "offset_window_ns",
                "bin_ns" => "offset_bin_ns",
                "alarm_bound_ns" => "offset_alarm_ns",
                other => other,
            };
            bad(key, problem);
        }
        if e.is_empty() {
            Ok(())
        } else {
            Err(e)
        }
    }

    /// The settings brought into range (what [`Synchronizer::new`] runs with).
    fn sanitized(mut self) -> Self {
        self.max_wait_ns = self.max_wait_ns.max(0);
        self.horizon_ns = self.horizon_ns.max(1);
        self.max_pending_frames = self.max_pending_frames.max(1);
        self.max_reads_per_stream = self.max_reads_per_stream.max(2);
        self.max_streams = self.max_streams.max(1);
        self
    }
}

/// What the synchroniser has done, for the status service. Counts since [`Synchronizer::new`].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct SyncCounters {
    /// Reads pushed.
    pub reads: u64,
    /// Of those, placed at their arrival time (no usable FirstSeen timestamp).
    pub reads_without_first_seen: u64,
    /// Frames pushed.
    pub frames: u64,
    /// Frame samples released complete (every awaited stream had a read past the frame).
    pub released_complete: u64,
    /// Frame samples released because the bounded wait expired.
    pub released_by_timeout: u64,
    /// Frame samples released by [`Synchronizer::flush`].
    pub released_at_flush: u64,
    /// Frame samples released early because a task had too many frames waiting.
    pub pending_overflow: u64,
    /// Frame samples released at once because the frame was older than one already released.
    pub frames_out_of_order: u64,
    /// Reads that came after a frame they would have served was released (see module docs).
    pub late_reads: u64,
    /// Reads dropped from a stream's history by the per-stream cap.
    pub history_overflow: u64,
    /// Reads no task subscribes to (an antenna or EPC outside every task's scope): counted,
    /// then let go.
    pub reads_out_of_scope: u64,
    /// Reads of streams beyond [`SyncSettings::max_streams`] (passed on, not kept).
    pub streams_overflow: u64,
    /// Streams tracked now.
    pub streams: u64,
    /// Reads kept now, over all streams.
    pub stored_reads: u64,
    /// Frames waiting now, over all PerFrame tasks.
    pub pending_frames: u64,
    /// The reader-minus-host offset estimate, ns.
    pub offset_ns: Option<i64>,
    /// The fitted reader clock drift, ppm.
    pub drift_ppm: Option<f64>,
    /// Whether the offset's magnitude is past [`SyncSettings::offset_alarm_ns`].
    pub offset_alarm: bool,
}

/// Why a frame went out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Release {
    Complete,
    Timeout,
    Flush,
    Overflow,
    OutOfOrder,
}

/// One (EPC, antenna) stream.
#[derive(Debug)]
struct Stream {
    key: (Epc, u16),
    /// Kept reads, ordered by host time.
    reads: VecDeque<Stored>,
    /// Newest host time of any read of this stream (kept or not).
    newest_ns: Timestamp,
    /// EveryRead subscriptions covering it.
    every: Vec<usize>,
    /// PerFrame tasks (indices into `Synchronizer::tasks`) covering it.
    tasks: Vec<usize>,
}

/// A frame waiting in one task's queue.
#[derive(Debug)]
struct Pending {
    frame: Arc<Frame>,
    t_c: Timestamp,
    /// A stream this frame awaits, and the newest-read time that ends the wait for it
    /// (`None`: not known; check).
    blocker: Option<(usize, Timestamp)>,
    /// How far into the task's scope the EPC groups are final for this frame: no read still
    /// to come can change their match.
    verified: usize,
}

/// One PerFrame subscription's state.
#[derive(Debug)]
struct FrameTask {
    sub: usize,
    same_channel: bool,
    /// Streams in scope, ordered by (EPC, antenna).
    scope: Vec<usize>,
    queue: VecDeque<Pending>,
    last_released: Option<Timestamp>,
    last_pushed: Option<Timestamp>,
}

/// The synchroniser: see the module docs.
#[derive(Debug)]
pub struct Synchronizer {
    settings: SyncSettings,
    subs: Vec<Subscription>,
    tasks: Vec<FrameTask>,
    streams: Vec<Stream>,
    index: HashMap<(Epc, u16), usize>,
    estimator: ClockOffsetEstimator,
    now: Option<Timestamp>,
    last_gc: Option<Timestamp>,
    counters: SyncCounters,
    /// Working memory for the same-channel rule, kept to avoid allocating per frame.
    scratch: Scratch,
}

/// Working memory for [`same_channel_picks`].
#[derive(Debug, Default)]
struct Scratch {
    candidates: Vec<Candidate>,
    picks: Vec<(usize, usize)>,
}

impl Synchronizer {
    /// A synchroniser for `subscriptions` (task `i` is `subscriptions[i]`: the index in every
    /// output pair). Settings out of range are brought into range ([`SyncSettings::validate`]
    /// reports them; the config loader should call it).
    pub fn new(settings: SyncSettings, subscriptions: Vec<Subscription>) -> Self {
        let settings = settings.sanitized();
        let tasks = subscriptions
            .iter()
            .enumerate()
            .filter_map(|(sub, s)| match s.mode {
                SyncMode::PerFrame { same_channel } => Some(FrameTask {
                    sub,
                    same_channel,
                    scope: Vec::new(),
                    queue: VecDeque::new(),
                    last_released: None,
                    last_pushed: None,
                }),
                SyncMode::EveryRead | SyncMode::ReadsAndFrames => None,
            })
            .collect();
        Self {
            estimator: ClockOffsetEstimator::new(settings.offset_settings()),
            settings,
            subs: subscriptions,
            tasks,
            streams: Vec::new(),
            index: HashMap::new(),
            now: None,
            last_gc: None,
            counters: SyncCounters::default(),
            scratch: Scratch::default(),
        }
    }

    /// The settings in use.
    pub fn settings(&self) -> &SyncSettings {
        &self.settings
    }

    /// The read's FirstSeen timestamp in ns, when it has one that fits a [`Timestamp`].
    fn first_seen_ns(read: &TagRead) -> Option<Timestamp> {
        read.first_seen_utc_us
            .and_then(|us| us.checked_mul(1000))
            .and_then(|ns| Timestamp::try_from(ns).ok())
    }

    /// Where `read`, arrived at `arrival_ns`, sits on the host timeline with the current
    /// offset estimate: FirstSeen minus the offset at its arrival, or the arrival time when
    /// it has no usable FirstSeen timestamp (or there is no estimate yet).
    pub fn host_time(&self, read: &TagRead, arrival_ns: Timestamp) -> Timestamp {
        match (
            Self::first_seen_ns(read),
            self.estimator.offset_at(arrival_ns),
        ) {
            (Some(fs), Some(off)) => fs.saturating_sub(off),
            _ => arrival_ns,
        }
    }

    /// Takes one read that arrived on the host at `arrival_ns`: updates the offset estimate,
    /// places the read on the host timeline, emits it to every EveryRead subscription covering
    /// it, keeps it for PerFrame tasks, and releases frames it completes. Outputs go to `out`
    /// as (subscription index, sample).
    pub fn push_read(
        &mut self,
        read: &TagRead,
        arrival_ns: Timestamp,
        out: &mut Vec<(usize, SyncedSample)>,
    ) {
        self.counters.reads += 1;
        match Self::first_seen_ns(read) {
            Some(fs) => self.estimator.observe(fs, arrival_ns),
            None => self.counters.reads_without_first_seen += 1,
        }
        let t = self.host_time(read, arrival_ns);
        let keep = self.keep_from();
        let key = (read.epc, read.antenna.unwrap_or(0));
        let Some(sid) = self.stream_id(key, read) else {
            // Past the stream cap: EveryRead still gets it, nothing is kept.
            self.counters.streams_overflow += 1;
            let before = out.len();
            for (i, s) in self.subs.iter().enumerate() {
                if s.mode.every_read() && s.covers(&read.epc, read.antenna) {
                    out.push((i, one_read_sample(read, t)));
                }
            }
            if out.len() == before && !self.subs.iter().any(|s| s.covers(&read.epc, read.antenna)) {
                self.counters.reads_out_of_scope += 1;
            }
            return;
        };
        let Some(stream) = self.streams.get_mut(sid) else {
            return;
        };
        for &i in &stream.every {
            out.push((i, one_read_sample(read, t)));
        }
        if stream.tasks.is_empty() {
            if stream.every.is_empty() {
                self.counters.reads_out_of_scope += 1;
            }
            stream.newest_ns = stream.newest_ns.max(t);
            return;
        }
        // Late: a released frame past the midpoint to the previous read (and within the
        // horizon) would have had this read instead (see the module docs).
        let pos = stream.reads.partition_point(|r| r.utc_ns <= t);
        let prev = pos
            .checked_sub(1)
            .and_then(|p| stream.reads.get(p))
            .map(|r| r.utc_ns);
        let horizon = self.settings.horizon_ns;
        let late = stream.tasks.iter().any(|&k| {
            self.tasks
                .get(k)
                .and_then(|task| task.last_released)
                .is_some_and(|lr| {
                    // A stream's first read is never late: no frame could wait for a stream
                    // nobody had seen yet.
                    let past_mid =
                        prev.is_some_and(|p| 2 * i128::from(lr) > i128::from(p) + i128::from(t));
                    past_mid && lr.abs_diff(t) <= horizon.unsigned_abs()
                })
        });
        if late {
            self.counters.late_reads += 1;
        }
        stream.reads.insert(
            pos,
            Stored {
                utc_ns: t,
                read: *read,
            },
        );
        self.counters.stored_reads += 1;
        stream.newest_ns = stream.newest_ns.max(t);
        if stream.reads.len() > self.settings.max_reads_per_stream {
            stream.reads.pop_front();
            self.counters.stored_reads = self.counters.stored_reads.saturating_sub(1);
            self.counters.history_overflow += 1;
        }
        if let Some(keep) = keep {
            let gone = prune(&mut stream.reads, keep) as u64;
            self.counters.stored_reads = self.counters.stored_reads.saturating_sub(gone);
        }
        // Frames blocked on this stream may be complete now.
        let newest = stream.newest_ns;
        let tasks = std::mem::take(&mut stream.tasks);
        for &k in &tasks {
            let unblocked = self
                .tasks
                .get(k)
                .and_then(|task| task.queue.front())
                .and_then(|p| p.blocker)
                .is_some_and(|(b, until)| b == sid && newest >= until);
            if unblocked {
                self.drain(k, out);
            }
        }
        if let Some(stream) = self.streams.get_mut(sid) {
            stream.tasks = tasks;
        }
    }

    /// Takes one frame (already on the host timeline) into every PerFrame task's queue and
    /// releases what can be released.
    pub fn push_frame(&mut self, frame: Arc<Frame>, out: &mut Vec<(usize, SyncedSample)>) {
        self.counters.frames += 1;
        let t_c = frame.utc_ns;
        for (i, s) in self.subs.iter().enumerate() {
            if s.mode == SyncMode::ReadsAndFrames {
                out.push((
                    i,
                    SyncedSample {
                        frame: Some(Arc::clone(&frame)),
                        utc_ns: t_c,
                        reads: Vec::new(),
                    },
                ));
            }
        }
        for k in 0..self.tasks.len() {
            let Some(task) = self.tasks.get_mut(k) else {
                continue;
            };
            task.last_pushed = Some(task.last_pushed.map_or(t_c, |p| p.max(t_c)));
            let pending = Pending {
                frame: Arc::clone(&frame),
                t_c,
                blocker: None,
                verified: 0,
            };
            if task.last_released.is_some_and(|lr| t_c < lr) {
                self.release(k, pending, Release::OutOfOrder, out);
                continue;
            }
            let pos = task.queue.partition_point(|p| p.t_c <= t_c);
            task.queue.insert(pos, pending);
            self.counters.pending_frames += 1;
            // One frame in, at most one out: the queue never holds more than the cap.
            let overflow = if task.queue.len() > self.settings.max_pending_frames {
                task.queue.pop_front()
            } else {
                None
            };
            if let Some(oldest) = overflow {
                self.counters.pending_frames = self.counters.pending_frames.saturating_sub(1);
                self.release(k, oldest, Release::Overflow, out);
            }
            self.drain(k, out);
        }
    }

    /// Moves "now" (data time: the newest sample's time in replay, the host clock live) to
    /// `now_ns` (it never goes back) and releases every frame whose bounded wait has expired.
    pub fn advance(&mut self, now_ns: Timestamp, out: &mut Vec<(usize, SyncedSample)>) {
        self.now = Some(self.now.map_or(now_ns, |n| n.max(now_ns)));
        for k in 0..self.tasks.len() {
            self.drain(k, out);
        }
        self.maybe_gc(out);
    }

    /// End of the stream: releases every waiting frame, oldest first per task.
    pub fn flush(&mut self, out: &mut Vec<(usize, SyncedSample)>) {
        for k in 0..self.tasks.len() {
            while let Some(p) = self.tasks.get_mut(k).and_then(|t| t.queue.pop_front()) {
                self.counters.pending_frames = self.counters.pending_frames.saturating_sub(1);
                self.release(k, p, Release::Flush, out);
            }
        }
    }

    /// The reader-minus-host clock offset estimate, ns.
    pub fn offset(&self) -> Option<i64> {
        self.estimator.offset()
    }

    /// The offset estimator.
    pub fn estimator(&self) -> &ClockOffsetEstimator {
        &self.estimator
    }

    /// The counters, with the current gauges (streams, stored reads, offset).
    pub fn counters(&self) -> SyncCounters {
        SyncCounters {
            streams: self.streams.len() as u64,
            offset_ns: self.estimator.offset(),
            drift_ppm: self.estimator.drift_ppm(),
            offset_alarm: self.estimator.alarm(),
            ..self.counters
        }
    }

    /// The stream's index, created (and put in every covering task's scope) on first sight;
    /// `None` past the stream cap.
    fn stream_id(&mut self, key: (Epc, u16), read: &TagRead) -> Option<usize> {
        if let Some(&id) = self.index.get(&key) {
            return Some(id);
        }
        if self.streams.len() >= self.settings.max_streams {
            return None;
        }
        let id = self.streams.len();
        let mut every = Vec::new();
        let mut tasks = Vec::new();
        for (i, s) in self.subs.iter().enumerate() {
            if s.covers(&read.epc, read.antenna) {
                match s.mode {
                    SyncMode::EveryRead | SyncMode::ReadsAndFrames => every.push(i),
                    SyncMode::PerFrame { .. } => {
                        if let Some(k) = self.tasks.iter().position(|t| t.sub == i) {
                            tasks.push(k);
                        }
                    }
                }
            }
        }
        for &k in &tasks {
            if let Some(task) = self.tasks.get_mut(k) {
                let streams = &self.streams;
                let pos = task
                    .scope
                    .partition_point(|&s| streams.get(s).is_some_and(|st| st.key < key));
                task.scope.insert(pos, id);
                // Positions past `pos` moved: check those frames' groups again.
                for p in &mut task.queue {
                    if p.verified > pos {
                        p.verified = 0;
                    }
                }
            }
        }
        self.streams.push(Stream {
            key,
            reads: VecDeque::new(),
            newest_ns: Timestamp::MIN,
            every,
            tasks,
        });
        self.index.insert(key, id);
        Some(id)
    }

    /// The oldest frame time any task may still match (see "Memory" in the module docs);
    /// `None` while nothing bounds it.
    fn keep_from(&self) -> Option<Timestamp> {
        let floor = self.now.map(|n| {
            n.saturating_sub(self.settings.horizon_ns)
                .saturating_sub(self.settings.max_wait_ns)
        });
        let mut keep: Option<Timestamp> = None;
        for t in &self.tasks {
            let c = t.queue.front().map(|p| p.t_c).or(t.last_pushed);
            let c = match (c, floor) {
                (Some(c), Some(f)) => c.max(f),
                (Some(c), None) => c,
                (None, f) => f?,
            };
            keep = Some(keep.map_or(c, |k| k.min(c)));
        }
        if self.tasks.is_empty() {
            // EveryRead only: nothing is matched, streams only cache who covers them.
            keep = floor;
        }
        keep.map(|k| k.saturating_sub(self.settings.horizon_ns))
    }

    /// Releases task `k`'s front frames while they are complete or expired.
    fn drain(&mut self, k: usize, out: &mut Vec<(usize, SyncedSample)>) {
        loop {
            let Some(task) = self.tasks.get_mut(k) else {
                return;
            };
            let horizon = self.settings.horizon_ns;
            let Some(t_c) = task.queue.front().map(|p| p.t_c) else {
                return;
            };
            let complete = settle_front(task, &self.streams, horizon, &mut self.scratch);
            let reason = if complete {
                Release::Complete
            } else if self
                .now
                .is_some_and(|n| n >= t_c.saturating_add(self.settings.max_wait_ns))
            {
                Release::Timeout
            } else {
                return;
            };
            if let Some(p) = task.queue.pop_front() {
                self.counters.pending_frames = self.counters.pending_frames.saturating_sub(1);
                self.release(k, p, reason, out);
            }
        }
    }

    /// Matches `p` for task `k` (Eq. 3.37) and emits it.
    fn release(
        &mut self,
        k: usize,
        p: Pending,
        reason: Release,
        out: &mut Vec<(usize, SyncedSample)>,
    ) {
        let c = &mut self.counters;
        match reason {
            Release::Complete => c.released_complete += 1,
            Release::Timeout => c.released_by_timeout += 1,
            Release::Flush => c.released_at_flush += 1,
            Release::Overflow => c.pending_overflow += 1,
            Release::OutOfOrder => c.frames_out_of_order += 1,
        }
        let Some(task) = self.tasks.get_mut(k) else {
            return;
        };
        task.last_released = Some(task.last_released.map_or(p.t_c, |l| l.max(p.t_c)));
        let horizon = self.settings.horizon_ns.unsigned_abs();
        let scope = &task.scope;
        let streams = &self.streams;
        let mut reads = Vec::with_capacity(scope.len());
        let mut i = 0;
        while let Some(group) = epc_group(scope, streams, i) {
            i += group.len();
            let history = |slot: usize| {
                group
                    .get(slot)
                    .and_then(|&s| streams.get(s))
                    .map(|st| &st.reads)
            };
            if task.same_channel && group.len() >= 2 {
                let sc = &mut self.scratch;
                same_channel_picks(
                    group.len(),
                    history,
                    p.t_c,
                    horizon,
                    &mut sc.candidates,
                    &mut sc.picks,
                );
                for &(slot, idx) in &sc.picks {
                    if let Some(r) = history(slot).and_then(|g| g.get(idx)) {
                        reads.push(matched(r));
                    }
                }
            } else {
                for slot in 0..group.len() {
                    let Some(h) = history(slot) else { continue };
                    if let Some(r) = nearest(h, p.t_c, horizon).and_then(|j| h.get(j)) {
                        reads.push(matched(r));
                    }
                }
            }
        }
        out.push((
            task.sub,
            SyncedSample {
                frame: Some(p.frame),
                utc_ns: p.t_c,
                reads,
            },
        ));
    }

    /// Once per horizon of data time: prunes every stream's history and forgets streams no
    /// pending or future frame can use.
    fn maybe_gc(&mut self, out: &mut Vec<(usize, SyncedSample)>) {
        let Some(now) = self.now else { return };
        if self
            .last_gc
            .is_some_and(|g| now.saturating_sub(g) < self.settings.horizon_ns)
        {
            return;
        }
        self.last_gc = Some(now);
        let Some(keep) = self.keep_from() else { return };
        let mut stored = 0u64;
        for s in &mut self.streams {
            prune(&mut s.reads, keep);
            stored += s.reads.len() as u64;
        }
        self.counters.stored_reads = stored;
        // A stream whose newest read is older than `keep` serves and blocks no frame.
        if self.streams.iter().all(|s| s.newest_ns >= keep) {
            return;
        }
        let mut remap = vec![usize::MAX; self.streams.len()];
        let mut next = 0;
        for (old, s) in self.streams.iter().enumerate() {
            if s.newest_ns >= keep {
                if let Some(m) = remap.get_mut(old) {
                    *m = next;
                }
                next += 1;
            }
        }
        self.streams.retain(|s| s.newest_ns >= keep);
        self.index.clear();
        for (id, s) in self.streams.iter().enumerate() {
            self.index.insert(s.key, id);
        }
        self.counters.stored_reads = self.streams.iter().map(|s| s.reads.len() as u64).sum();
        for task in &mut self.tasks {
            task.scope = task
                .scope
                .iter()
                .filter_map(|&s| remap.get(s).copied().filter(|&m| m != usize::MAX))
                .collect();
            for p in &mut task.queue {
                p.blocker = None;
                p.verified = 0;
            }
        }
        for k in 0..self.tasks.len() {
            self.drain(k, out);
        }
    }
}

/// The streams of one EPC starting at `scope[i]` (adjacent, as the scope is ordered by
/// (EPC, antenna)); `None` past the end.
fn epc_group<'a>(scope: &'a [usize], streams: &[Stream], i: usize) -> Option<&'a [usize]> {
    let rest = scope.get(i..).filter(|r| !r.is_empty())?;
    let epc = rest.first().and_then(|&s| streams.get(s)).map(|s| s.key.0);
    let n = rest
        .iter()
        .take_while(|&&s| streams.get(s).map(|st| st.key.0) == epc)
        .count()
        .max(1);
    rest.get(..n)
}

/// Decides whether `task`'s front frame is complete: no read still to come could change its
/// match. Groups found final are skipped next time (`verified`); otherwise the stream that
/// blocks it is remembered with the newest-read time that would end the wait.
///
/// A stream whose newest read lies in `[t_c − horizon, t_c]` is awaited until it has a read
/// past `t_c`. Under the same-channel rule an EPC group is final only when every one of its
/// streams with reads in range has read past `t_c + W`, `W` the current pairing's worst
/// distance (a later read farther than `W` cannot improve it; the reader reports each stream
/// in time order), or past `t_c + horizon` while no pairing covers all of them yet (a later
/// read could still complete one).
fn settle_front(
    task: &mut FrameTask,
    streams: &[Stream],
    horizon: i64,
    scratch: &mut Scratch,
) -> bool {
    let FrameTask {
        scope,
        queue,
        same_channel,
        ..
    } = task;
    let Some(front) = queue.front_mut() else {
        return true;
    };
    let t_c = front.t_c;
    if let Some((b, until)) = front.blocker {
        if streams.get(b).is_some_and(|s| s.newest_ns < until) {
            return false;
        }
        front.blocker = None;
    }
    let lo = t_c.saturating_sub(horizon);
    while let Some(group) = epc_group(scope, streams, front.verified) {
        for &s in group {
            let Some(st) = streams.get(s) else { continue };
            if st.newest_ns >= lo && st.newest_ns <= t_c {
                front.blocker = Some((s, t_c.saturating_add(1)));
                return false;
            }
        }
        if *same_channel && group.len() >= 2 {
            let history = |slot: usize| {
                group
                    .get(slot)
                    .and_then(|&s| streams.get(s))
                    .map(|st| &st.reads)
            };
            let pairing = same_channel_picks(
                group.len(),
                history,
                t_c,
                horizon.unsigned_abs(),
                &mut scratch.candidates,
                &mut scratch.picks,
            );
            let need = if pairing.covered >= 2 && pairing.covered == pairing.eligible {
                Some(pairing.worst)
            } else if pairing.eligible >= 2 {
                Some(horizon.unsigned_abs())
            } else {
                None
            };
            if let Some(need) = need {
                let until = t_c.saturating_add_unsigned(need);
                for &s in group {
                    let Some(st) = streams.get(s) else { continue };
                    if st.newest_ns >= lo && st.newest_ns < until {
                        front.blocker = Some((s, until));
                        return false;
                    }
                }
            }
        }
        front.verified += group.len();
    }
    true
}

/// Drops reads older than `keep`, always leaving the newest; returns how many went.
fn prune(reads: &mut VecDeque<Stored>, keep: Timestamp) -> usize {
    let mut n = 0;
    while reads.len() > 1 && reads.front().is_some_and(|r| r.utc_ns < keep) {
        reads.pop_front();
        n += 1;
    }
    n
}

fn matched(r: &Stored) -> MatchedRead {
    MatchedRead {
        read: r.read,
        utc_ns: r.utc_ns,
    }
}

fn one_read_sample(read: &TagRead, t: Timestamp) -> SyncedSample {
    SyncedSample {
        frame: None,
        utc_ns: t,
        reads: vec![MatchedRead {
            read: *read,
            utc_ns: t,
        }],
    }
}
