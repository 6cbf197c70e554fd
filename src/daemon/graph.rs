//! Wiring the actors together: one sync thread, one thread per task, bounded inboxes between
//! them (`shared/docs/DESIGN.md`, "The flow"). Sources are started by the caller
//! ([`super::source`]) and push [`SourceEvent`]s into [`Graph::source_inbox`]; closing that
//! inbox ends the graph: the sync actor flushes and closes the task inboxes, each task drains
//! its inbox and ends, and [`Graph::join`] returns.
//!
//! Edge policies ([`Delivery`]): live, a full inbox drops its oldest item and counts it (a
//! source never blocks its socket or device, a lagging task loses old samples, not new ones);
//! replay, every edge waits (the data is a file; a replay is lossless and deterministic).

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use super::counters::{Counters, TaskCounters};
use super::inbox::{Inbox, Recv};
use super::task::{run_task, ResultSink, TaskFactory, TaskInput};
use crate::model::{Frame, TagRead, Timestamp};
use crate::results::TaskId;
use crate::sync::{Subscription, SyncSettings, SyncedSample, Synchronizer};

/// What a source hands the sync actor.
#[derive(Debug)]
pub enum SourceEvent {
    /// One tag read and when it arrived on the host (ns since the epoch, host clock).
    Read {
        /// The read.
        read: TagRead,
        /// Its arrival time.
        arrival_ns: Timestamp,
    },
    /// One camera frame, already on the host timeline.
    Frame(Arc<Frame>),
}

impl Counters {
    /// Counts an event a full inbox dropped, by its kind.
    pub fn count_dropped(&self, lost: &SourceEvent) {
        let counter = match lost {
            SourceEvent::Read { .. } => &self.reads_dropped,
            SourceEvent::Frame(_) => &self.frames_dropped,
        };
        counter.fetch_add(1, Ordering::Relaxed);
    }
}

/// How full inboxes behave (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// Drop the oldest and count it; the sync actor's "now" is the host clock.
    Live,
    /// Wait for room; the sync actor's "now" is the newest sample's time.
    Lossless,
}

/// One task to run.
pub struct TaskSpec {
    /// Its id (its place in the config's task list).
    pub id: TaskId,
    /// Its kind, for the status service.
    pub kind: String,
    /// What it receives from the sync actor.
    pub subscription: Subscription,
    /// Builds it (again after a panic).
    pub factory: TaskFactory,
    /// Where its results go.
    pub sink: Box<dyn ResultSink>,
}

/// Everything [`Graph::start`] needs.
pub struct GraphSpec {
    /// Edge policy.
    pub delivery: Delivery,
    /// The sync actor's settings.
    pub sync: SyncSettings,
    /// The tasks.
    pub tasks: Vec<TaskSpec>,
    /// Capacity of the sync actor's inbox (items).
    pub source_inbox: usize,
    /// Capacity of each task's inbox (samples).
    pub task_inbox: usize,
    /// The host clock (live "now" for the sync actor's bounded wait).
    pub clock: Arc<dyn llrp::clock::Clock>,
}

/// How long the sync actor waits for input before it checks its bounded waits again.
pub const SYNC_TICK: Duration = Duration::from_millis(10);

/// Most bytes of frames (and reads) the sync actor's inbox holds: 128 MiB, about 140 frames
/// of 640×480 BGR (0.9 MB each) or 21 of 1920×1080 (6.2 MB). Live, the oldest go first
/// (counted as dropped frames); replay waits for room, so its memory no longer grows with the
/// session's length.
pub const SOURCE_INBOX_BYTES: usize = 128 << 20;

/// Most bytes of frames each task's inbox holds: 64 MiB (70 frames of 640×480, 10 of
/// 1080p). A task that lags loses its oldest samples (lag drops) instead of holding
/// gigabytes. The frames are shared (`Arc`) with the sync actor, so this bounds what a task
/// keeps alive, not a copy.
pub const TASK_INBOX_BYTES: usize = 64 << 20;

/// An inbox item's weight: its pixels, plus the item itself.
fn source_event_bytes(e: &SourceEvent) -> usize {
    std::mem::size_of::<SourceEvent>()
        + match e {
            SourceEvent::Read { .. } => 0,
            SourceEvent::Frame(f) => f.image_bytes(),
        }
}

/// A task inbox item's weight: its frame's pixels, its reads, the item itself.
fn task_input_bytes(t: &TaskInput) -> usize {
    std::mem::size_of::<TaskInput>()
        + match t {
            TaskInput::Sample(s) => {
                s.frame.as_ref().map_or(0, |f| f.image_bytes())
                    + s.reads.len() * std::mem::size_of::<crate::sync::MatchedRead>()
            }
            TaskInput::Reload(_) => 0,
        }
}

/// A running graph.
pub struct Graph {
    source_inbox: Inbox<SourceEvent>,
    task_inboxes: Vec<Inbox<TaskInput>>,
    counters: Arc<Counters>,
    tasks: Vec<(TaskId, String, Arc<TaskCounters>)>,
    threads: Vec<JoinHandle<()>>,
}

impl Graph {
    /// Starts the sync thread and one thread per task.
    ///
    /// # Errors
    /// When a thread cannot be spawned.
    pub fn start(spec: GraphSpec) -> std::io::Result<Self> {
        let counters = Arc::new(Counters::new());
        let source_inbox =
            Inbox::with_byte_limit(spec.source_inbox, SOURCE_INBOX_BYTES, source_event_bytes);
        let mut threads = Vec::new();
        let mut task_inboxes = Vec::new();
        let mut tasks = Vec::new();
        let mut subscriptions = Vec::new();
        for t in spec.tasks {
            let inbox = Inbox::with_byte_limit(spec.task_inbox, TASK_INBOX_BYTES, task_input_bytes);
            let tc = Arc::new(TaskCounters::default());
            tasks.push((t.id, t.kind.clone(), Arc::clone(&tc)));
            subscriptions.push(t.subscription);
            let (factory, sink, task_inbox) = (t.factory, t.sink, inbox.clone());
            threads.push(
                std::thread::Builder::new()
                    .name(format!("task-{}", t.id))
                    .spawn(move || run_task(factory, task_inbox, tc, sink))?,
            );
            task_inboxes.push(inbox);
        }
        let sync = SyncActor {
            sync: Synchronizer::new(spec.sync, subscriptions),
            inbox: source_inbox.clone(),
            outputs: task_inboxes.clone(),
            task_counters: tasks.iter().map(|(_, _, c)| Arc::clone(c)).collect(),
            counters: Arc::clone(&counters),
            delivery: spec.delivery,
            clock: spec.clock,
        };
        threads.push(
            std::thread::Builder::new()
                .name("sync".into())
                .spawn(move || sync.run())?,
        );
        Ok(Self {
            source_inbox,
            task_inboxes,
            counters,
            tasks,
            threads,
        })
    }

    /// Where sources push their events. Close it to end the graph.
    pub fn source_inbox(&self) -> Inbox<SourceEvent> {
        self.source_inbox.clone()
    }

    /// The graph's counters.
    pub fn counters(&self) -> Arc<Counters> {
        Arc::clone(&self.counters)
    }

    /// Each task's id, kind and counters.
    pub fn tasks(&self) -> &[(TaskId, String, Arc<TaskCounters>)] {
        &self.tasks
    }

    /// Hands task `index` its new configuration (applied between two samples). Never waits:
    /// on a full inbox the oldest sample makes room (counted as a lag drop).
    pub fn reload(&self, index: usize, task: crate::config::Task) {
        let (Some(inbox), Some((_, _, tc))) = (self.task_inboxes.get(index), self.tasks.get(index))
        else {
            return;
        };
        if let Ok(lost) = inbox.push_drop_oldest(TaskInput::Reload(Box::new(task))) {
            tc.lag_drops.fetch_add(lost.len() as u64, Ordering::Relaxed);
        }
    }

    /// Closes the source inbox (no more input) and waits for every actor to finish.
    pub fn shutdown(self) {
        self.source_inbox.close();
        self.join();
    }

    /// Waits for every actor to finish (after the sources closed the inbox).
    pub fn join(self) {
        for t in self.threads {
            if t.join().is_err() {
                tracing::error!("an actor thread panicked");
            }
        }
    }
}

/// The sync actor: the [`Synchronizer`] behind an inbox.
struct SyncActor {
    sync: Synchronizer,
    inbox: Inbox<SourceEvent>,
    outputs: Vec<Inbox<TaskInput>>,
    task_counters: Vec<Arc<TaskCounters>>,
    counters: Arc<Counters>,
    delivery: Delivery,
    clock: Arc<dyn llrp::clock::Clock>,
}

impl SyncActor {
    fn run(mut self) {
        let mut out: Vec<(usize, SyncedSample)> = Vec::new();
        let mut newest: Option<Timestamp> = None;
        loop {
            self.counters.heartbeat.fetch_add(1, Ordering::Relaxed);
            match self.inbox.recv_timeout(SYNC_TICK) {
                Recv::Item(SourceEvent::Read { read, arrival_ns }) => {
                    self.counters.count_read(read.antenna);
                    self.sync.push_read(&read, arrival_ns, &mut out);
                    if self.delivery == Delivery::Lossless {
                        let t = self.sync.host_time(&read, arrival_ns);
                        newest = Some(newest.map_or(t, |n| n.max(t)));
                    }
                }
                Recv::Item(SourceEvent::Frame(frame)) => {
                    self.counters.frames.fetch_add(1, Ordering::Relaxed);
                    if self.delivery == Delivery::Lossless {
                        newest = Some(newest.map_or(frame.utc_ns, |n| n.max(frame.utc_ns)));
                    }
                    self.sync.push_frame(frame, &mut out);
                }
                Recv::Timeout => {}
                Recv::Closed => {
                    self.sync.flush(&mut out);
                    self.dispatch(&mut out);
                    break;
                }
            }
            let now = match self.delivery {
                Delivery::Live => Some(self.clock.now_utc_us() as i64 * 1000),
                Delivery::Lossless => newest,
            };
            if let Some(now) = now {
                self.sync.advance(now, &mut out);
            }
            self.dispatch(&mut out);
        }
        for o in &self.outputs {
            o.close();
        }
    }

    fn dispatch(&mut self, out: &mut Vec<(usize, SyncedSample)>) {
        let c = self.sync.counters();
        self.counters
            .late_reads
            .store(c.late_reads, Ordering::Relaxed);
        self.counters
            .reads_out_of_scope
            .store(c.reads_out_of_scope, Ordering::Relaxed);
        if let Some(offset) = self.sync.offset() {
            self.counters
                .clock_offset_ns
                .store(offset, Ordering::Relaxed);
        }
        for (task, sample) in out.drain(..) {
            let (Some(inbox), Some(tc)) = (self.outputs.get(task), self.task_counters.get(task))
            else {
                continue;
            };
            match self.delivery {
                Delivery::Live => {
                    let Ok(lost) = inbox.push_drop_oldest(TaskInput::Sample(sample)) else {
                        continue;
                    };
                    for l in lost {
                        match l {
                            TaskInput::Sample(_) => {
                                tc.lag_drops.fetch_add(1, Ordering::Relaxed);
                            }
                            // A reload is never the one lost: queue it again (samples go).
                            reload @ TaskInput::Reload(_) => {
                                if let Ok(again) = inbox.push_drop_oldest(reload) {
                                    tc.lag_drops
                                        .fetch_add(again.len() as u64, Ordering::Relaxed);
                                }
                            }
                        }
                    }
                }
                Delivery::Lossless => {
                    // A task that gave up closed its inbox: its samples have nowhere to go.
                    let _ = inbox.send(TaskInput::Sample(sample));
                }
            }
        }
    }
}
