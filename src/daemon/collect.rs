//! A session replayed through the daemon's graph, with the results kept in memory instead of
//! published: what `tagsight eval`, the experiment runner and the accuracy tests run. The
//! graph is the daemon's own (sync actor, task threads, lossless edges); only the publisher
//! is replaced by a [`ResultSink`] that appends to a vector. The replay runs as fast as the
//! graph takes it (no pacing), frames decoded when a task needs them.

use std::path::Path;
use std::sync::{Arc, Mutex};

use crate::config::Config;
use crate::results::{TaskId, TaskResult};
use crate::source::replay::{ReplayError, ReplayOptions, Session, StopSignal, VideoMode};

use super::app::{self, AppError};
use super::focus::FocusTaskCounters;
use super::graph::{Delivery, Graph, GraphSpec};
use super::source::{self, ReplayFed};
use super::task::ResultSink;

/// Why a collected replay failed.
#[derive(Debug, thiserror::Error)]
pub enum CollectError {
    /// The session cannot be opened or read.
    #[error(transparent)]
    Replay(#[from] ReplayError),
    /// The configuration's tasks cannot be built.
    #[error(transparent)]
    App(#[from] AppError),
    /// A thread could not be started.
    #[error("starting the graph: {0}")]
    Spawn(std::io::Error),
}

/// What a collected replay gives back.
#[derive(Debug, Clone, Default)]
pub struct Collected {
    /// Every result of every task, in the order each task produced them (tasks interleaved).
    pub results: Vec<TaskResult>,
    /// What the replay fed.
    pub fed: ReplayFed,
    /// Each focus task's counters at the end.
    pub focus: Vec<(TaskId, FocusTaskCounters)>,
    /// Each mvo task's counters at the end.
    pub mvo: Vec<(TaskId, super::mvo::MvoTaskCounters)>,
    /// Each orien3d task's counters at the end.
    pub orien3d: Vec<(TaskId, super::orien3d::Orien3dTaskCounters)>,
    /// Reads the synchroniser counted late (none are expected in a lossless replay).
    pub late_reads: u64,
}

/// Appends to a shared vector.
struct VecSink(Arc<Mutex<Vec<TaskResult>>>);

impl ResultSink for VecSink {
    fn put(&mut self, result: TaskResult) -> bool {
        match self.0.lock() {
            Ok(mut v) => {
                v.push(result);
                true
            }
            Err(_) => false,
        }
    }
}

/// Replays the session in `dir` through the graph `cfg` describes and returns every result.
///
/// # Errors
/// [`CollectError`]: the session, the tasks, or a thread.
pub fn replay_results(dir: &Path, cfg: &Config) -> Result<Collected, CollectError> {
    let session = Session::open(dir)?;
    let video = if app::needs_frames_for_session(cfg, Some(dir)) {
        VideoMode::Decode
    } else {
        VideoMode::TimesOnly
    };
    let opts = ReplayOptions { video, fps: None };
    let store = Arc::new(Mutex::new(Vec::new()));
    let tasks =
        app::build_tasks_for_session(cfg, |_| Box::new(VecSink(Arc::clone(&store))), Some(dir))?;
    let clock: Arc<dyn llrp::clock::Clock> = Arc::new(llrp::clock::SystemClock);
    let graph = Graph::start(GraphSpec {
        delivery: Delivery::Lossless,
        sync: app::sync_settings(cfg),
        tasks: tasks.specs,
        source_inbox: crate::cli::run::SOURCE_INBOX,
        task_inbox: crate::cli::run::TASK_INBOX,
        clock,
    })
    .map_err(CollectError::Spawn)?;
    let counters = graph.counters();
    let inbox = graph.source_inbox();
    // Fed from this thread; feed_replay closes the inbox when done, so the graph drains.
    let fed = source::feed_replay(&session, &opts, None, StopSignal::new(), &inbox);
    graph.join();
    let fed = fed?;
    let results = std::mem::take(&mut *store.lock().unwrap_or_else(|p| p.into_inner()));
    let focus = tasks
        .focus
        .iter()
        .map(|(id, c)| (*id, *c.lock().unwrap_or_else(|p| p.into_inner())))
        .collect();
    let mvo = tasks
        .mvo
        .iter()
        .map(|(id, c)| (*id, c.lock().unwrap_or_else(|p| p.into_inner()).clone()))
        .collect();
    let orien3d = tasks
        .orien3d
        .iter()
        .map(|(id, c)| (*id, c.lock().unwrap_or_else(|p| p.into_inner()).clone()))
        .collect();
    Ok(Collected {
        results,
        orien3d,
        fed,
        focus,
        mvo,
        late_reads: counters
            .late_reads
            .load(std::sync::atomic::Ordering::Relaxed),
    })
}
