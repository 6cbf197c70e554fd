//! The task actors: each runs on its own OS thread (fusion is CPU work and may call OpenCV,
//! which must stay off the async threads), takes [`SyncedSample`]s from its inbox, and hands
//! [`TaskResult`]s to the publisher. A task that panics is rebuilt from its factory and goes
//! on with the next sample; the other tasks never notice (`shared/docs/DESIGN.md`, "Actors").
//!
//! The one task kind implemented here is the pass-through [`ReadsTask`]; the fusion tasks
//! (`focus`, `mvo`, `orien3d`) plug in through the same [`Task`] trait.

use std::panic::AssertUnwindSafe;
use std::sync::atomic::Ordering;
use std::sync::Arc;

use super::counters::TaskCounters;
use super::inbox::Inbox;
use crate::config::Task as TaskConfig;
use crate::results::{SyncedRead, TaskId, TaskResult, TaskState};
use crate::sync::SyncedSample;

/// One fusion (or pass-through) task: the thesis' math behind a thin per-sample interface.
pub trait Task: Send {
    /// Handles one sample, appending results to `out`.
    fn on_sample(&mut self, sample: &SyncedSample, out: &mut Vec<TaskResult>);

    /// Applies the task's new configuration (SIGHUP) where that is safe; `Err` says why not
    /// (the task keeps its old parameters).
    ///
    /// # Errors
    /// When the change cannot be applied to a running task.
    fn reload(&mut self, new: &TaskConfig) -> Result<(), String>;

    /// The input has ended (the inbox closed: a replay's end, a stop): last results, if the
    /// task holds any back (the `mvo` task's final estimates). Default: nothing.
    fn finish(&mut self, _out: &mut Vec<TaskResult>) {}
}

/// Builds a task; called again to restart it after a panic. `Err` (why) gives the task up.
pub type TaskFactory = Box<dyn Fn() -> Result<Box<dyn Task>, String> + Send>;

/// What a task's inbox carries.
pub enum TaskInput {
    /// A sample from the sync actor.
    Sample(SyncedSample),
    /// New configuration of this task (SIGHUP).
    Reload(Box<TaskConfig>),
}

/// Where a task's results go: the publisher, losslessly (replay) or dropping when full (live).
pub trait ResultSink: Send {
    /// Hands one result over; `false` when it was dropped.
    fn put(&mut self, result: TaskResult) -> bool;
}

/// Most restarts of one task before it is given up for good.
pub const MAX_RESTARTS: u64 = 20;

/// Runs one task until its inbox closes. Returns when the inbox is closed and drained or the
/// task failed [`MAX_RESTARTS`] times.
pub fn run_task(
    factory: TaskFactory,
    inbox: Inbox<TaskInput>,
    counters: Arc<TaskCounters>,
    mut sink: Box<dyn ResultSink>,
) {
    let give_up = |why: String| {
        tracing::error!(%why, "the task cannot be built; giving it up");
        counters.set_state(TaskState::Stopped);
        inbox.close();
    };
    let mut task = match factory() {
        Ok(t) => t,
        Err(why) => return give_up(why),
    };
    let mut out = Vec::new();
    counters.set_state(TaskState::Running);
    while let Some(input) = inbox.recv() {
        match input {
            TaskInput::Sample(sample) => {
                counters.samples.fetch_add(1, Ordering::Relaxed);
                out.clear();
                let ok = std::panic::catch_unwind(AssertUnwindSafe(|| {
                    task.on_sample(&sample, &mut out);
                }))
                .is_ok();
                if !ok {
                    let restarts = counters.restarts.fetch_add(1, Ordering::Relaxed) + 1;
                    tracing::error!(restarts, "task panicked; restarting it");
                    if restarts >= MAX_RESTARTS {
                        tracing::error!("task failed {MAX_RESTARTS} times; giving it up");
                        counters.set_state(TaskState::Stopped);
                        inbox.close();
                        return;
                    }
                    counters.set_state(TaskState::Restarting);
                    task = match factory() {
                        Ok(t) => t,
                        Err(why) => return give_up(why),
                    };
                    counters.set_state(TaskState::Running);
                    continue;
                }
                for r in out.drain(..) {
                    if sink.put(r) {
                        counters.results.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
            TaskInput::Reload(params) => match task.reload(&params) {
                Ok(()) => tracing::info!("task parameters reloaded"),
                Err(why) => tracing::warn!(%why, "task parameters not reloaded"),
            },
        }
    }
    out.clear();
    let finished = std::panic::catch_unwind(AssertUnwindSafe(|| task.finish(&mut out))).is_ok();
    if finished {
        for r in out.drain(..) {
            if sink.put(r) {
                counters.results.fetch_add(1, Ordering::Relaxed);
            }
        }
    } else {
        tracing::error!("task panicked while finishing");
    }
    counters.set_state(TaskState::Stopped);
}

/// The pass-through task: every synced read, as it is, on the `reads` service.
#[derive(Debug, Clone)]
pub struct ReadsTask {
    id: TaskId,
    config: TaskConfig,
}

impl ReadsTask {
    /// The task with id `id`, configured by `config`.
    pub fn new(id: TaskId, config: TaskConfig) -> Self {
        Self { id, config }
    }
}

impl Task for ReadsTask {
    fn on_sample(&mut self, sample: &SyncedSample, out: &mut Vec<TaskResult>) {
        out.extend(sample.reads.iter().map(|m| {
            TaskResult::Read(SyncedRead {
                task: self.id,
                read: m.read,
                utc_ns: m.utc_ns,
            })
        }));
    }

    fn reload(&mut self, new: &TaskConfig) -> Result<(), String> {
        // Its EPC filter and antennas shape the sync actor's subscription, which is fixed
        // while the graph runs; the name is only a label.
        if new.epcs != self.config.epcs || new.antennas != self.config.antennas {
            return Err("epcs and antennas of a `reads` task take effect at the next start".into());
        }
        self.config = new.clone();
        Ok(())
    }
}
