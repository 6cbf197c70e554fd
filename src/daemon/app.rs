//! From a validated [`Config`] to the pieces of the graph: which task runs where, what it
//! subscribes to, where its results go. The CLI (`tagsight run`, `tagsight replay --config`)
//! starts what this builds; nothing here touches sockets, devices or signals.

use crate::config::{Config, Task as TaskConfig, TaskKind, TaskSpec as TaskKindSpec};
use crate::publish::{PublishHandle, SendOutcome};
use crate::results::{TaskId, TaskResult};
use crate::sync::{EpcFilter, Subscription, SyncMode, SyncSettings};

use super::graph::TaskSpec;
use super::task::{ReadsTask, ResultSink, Task};

/// Why the graph cannot be built from a configuration.
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    /// A task kind this build cannot run yet.
    #[error(
        "tasks[{index}] ({name}): the `{kind}` task is not implemented in this version of \
         tagsight; only `reads` runs today"
    )]
    NotImplemented {
        /// Its place in the list.
        index: usize,
        /// Its name.
        name: String,
        /// Its kind.
        kind: &'static str,
    },
    /// A task's EPC filter is not valid hex (the config validates it; this is a second line).
    #[error("tasks[{index}].epcs: {why}")]
    Epcs {
        /// Its place in the list.
        index: usize,
        /// Why.
        why: String,
    },
}

/// The synchroniser's settings from `[clock]` (the rest at their defaults).
pub fn sync_settings(cfg: &Config) -> SyncSettings {
    let ns = |d: std::time::Duration| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX);
    SyncSettings {
        max_wait_ns: ns(cfg.clock.max_wait),
        offset_alarm_ns: ns(cfg.clock.offset_alarm),
        ..SyncSettings::default()
    }
}

/// What task `t` asks of the sync actor.
///
/// # Errors
/// [`AppError::Epcs`] for an EPC prefix the filter refuses.
pub fn subscription(index: usize, t: &TaskConfig) -> Result<Subscription, AppError> {
    let epcs = EpcFilter::from_hex_prefixes(t.epcs.iter().map(|p| p.as_str())).map_err(|e| {
        AppError::Epcs {
            index,
            why: e.to_string(),
        }
    })?;
    let mode = match &t.spec {
        TaskKindSpec::Reads => SyncMode::EveryRead,
        TaskKindSpec::Focus { params, .. } => SyncMode::PerFrame {
            same_channel: params.same_channel,
        },
        TaskKindSpec::Mvo { .. } | TaskKindSpec::Orien3d { .. } => SyncMode::PerFrame {
            same_channel: false,
        },
    };
    Ok(Subscription {
        epcs,
        antennas: Some(t.antennas.clone()),
        mode,
    })
}

/// The graph's tasks for `cfg`, each sending its results through `sink(id)`.
///
/// # Errors
/// [`AppError::NotImplemented`] for a fusion task kind this build does not have yet.
pub fn task_specs(
    cfg: &Config,
    mut sink: impl FnMut(TaskId) -> Box<dyn ResultSink>,
) -> Result<Vec<TaskSpec>, AppError> {
    let mut specs = Vec::new();
    for (index, t) in cfg.tasks.iter().enumerate() {
        let id = t.id;
        let factory: super::task::TaskFactory = match t.kind() {
            TaskKind::Reads => {
                let task = t.clone();
                Box::new(move || Box::new(ReadsTask::new(id, task.clone())) as Box<dyn Task>)
            }
            kind => {
                return Err(AppError::NotImplemented {
                    index,
                    name: t.name.clone(),
                    kind: kind.name(),
                })
            }
        };
        specs.push(TaskSpec {
            id,
            kind: t.kind().name().to_owned(),
            subscription: subscription(index, t)?,
            factory,
            sink: sink(id),
        });
    }
    Ok(specs)
}

/// Whether any task needs camera frames (with pixels).
pub fn needs_frames(cfg: &Config) -> bool {
    cfg.tasks.iter().any(|t| t.kind().needs_camera())
}

/// Results into the publisher thread: live, dropped (and counted by the handle) when its
/// queue is full; lossless (replay), waiting for room.
#[derive(Debug, Clone)]
pub struct PublishSink {
    handle: PublishHandle,
    lossless: bool,
}

impl PublishSink {
    /// A sink into `handle`.
    pub fn new(handle: PublishHandle, lossless: bool) -> Self {
        Self { handle, lossless }
    }
}

impl ResultSink for PublishSink {
    fn put(&mut self, result: TaskResult) -> bool {
        let outcome = if self.lossless {
            self.handle.send(result)
        } else {
            self.handle.try_send(result)
        };
        outcome == SendOutcome::Queued
    }
}
