//! From a validated [`Config`] to the pieces of the graph: which task runs where, what it
//! subscribes to, where its results go. The CLI (`tagsight run`, `tagsight replay --config`)
//! starts what this builds; nothing here touches sockets, devices or signals.

use crate::config::{Config, Task as TaskConfig, TaskSpec as TaskKindSpec};
use crate::publish::{PublishHandle, SendOutcome};
use crate::results::{TaskId, TaskResult};
use crate::sync::{EpcFilter, Subscription, SyncMode, SyncSettings};

use super::focus::{FocusSetupFiles, FocusTask, SharedFocusCounters};
use super::graph::TaskSpec;
use super::mvo::{MvoTask, SharedMvoCounters};
use super::orien3d::{Orien3dSetup, Orien3dTask, SharedOrien3dCounters};
use super::task::{ReadsTask, ResultSink, Task};

/// Why the graph cannot be built from a configuration.
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    /// An mvo task's calibration, parameters or pose source are unusable.
    #[error("tasks[{index}] ({name}): {source}")]
    Mvo {
        /// Its place in the list.
        index: usize,
        /// Its name.
        name: String,
        /// Why.
        source: Box<super::mvo::MvoTaskError>,
    },
    /// An orien3d task's pattern file, weights or parameters are unusable.
    #[error("tasks[{index}] ({name}): {source}")]
    Orien3d {
        /// Its place in the list.
        index: usize,
        /// Its name.
        name: String,
        /// Why.
        source: Box<super::orien3d::Orien3dTaskError>,
    },
    /// A focus task's calibration or parameters are unusable.
    #[error("tasks[{index}] ({name}): {source}")]
    Focus {
        /// Its place in the list.
        index: usize,
        /// Its name.
        name: String,
        /// Why.
        source: Box<super::focus::FocusTaskError>,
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
    subscription_with_frames(index, t, false)
}

/// [`subscription`], with every frame too for an `mvo` task running visual odometry
/// (`vo_frames`).
///
/// # Errors
/// As [`subscription`].
pub fn subscription_with_frames(
    index: usize,
    t: &TaskConfig,
    vo_frames: bool,
) -> Result<Subscription, AppError> {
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
        // RF-MVO takes every read (Sec. 4.3.1: an array is L consecutive reads), and with
        // visual odometry every frame too.
        TaskKindSpec::Mvo { .. } => SyncMode::EveryRead,
        // RF-Orien3D takes every read: a fingerprint is a window of both tags' reads.
        TaskKindSpec::Orien3d { .. } => SyncMode::EveryRead,
    };
    let mode = if vo_frames && mode == SyncMode::EveryRead {
        SyncMode::ReadsAndFrames
    } else {
        mode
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
/// As [`build_tasks`].
pub fn task_specs(
    cfg: &Config,
    sink: impl FnMut(TaskId) -> Box<dyn ResultSink>,
    session: Option<&std::path::Path>,
) -> Result<Vec<TaskSpec>, AppError> {
    build_tasks_for_session(cfg, sink, session).map(|t| t.specs)
}

/// The graph's tasks, and a view of each focus task's counters.
pub struct Tasks {
    /// For [`super::graph::GraphSpec::tasks`].
    pub specs: Vec<TaskSpec>,
    /// Each focus task's id and counters (updated after every sample).
    pub focus: Vec<(TaskId, SharedFocusCounters)>,
    /// Each mvo task's id and counters (updated after every sample).
    pub mvo: Vec<(TaskId, SharedMvoCounters)>,
    /// Each orien3d task's id and counters (updated after every sample).
    pub orien3d: Vec<(TaskId, SharedOrien3dCounters)>,
    /// Calibration files marked `example = true` that some task runs on.
    pub example_files: Vec<std::path::PathBuf>,
}

/// The graph's tasks for `cfg`, each sending its results through `sink(id)`. A focus task's
/// calibration files are read and checked here, once, and the task is built once to check
/// its parameters, so that a bad file stops the start with a clear error.
///
/// # Errors
/// [`AppError::Focus`] for a focus task whose files or parameters are unusable,
/// [`AppError::Mvo`] / [`AppError::Orien3d`] for an mvo or orien3d task that cannot be built,
/// [`AppError::Epcs`] for an EPC filter the synchroniser refuses.
pub fn build_tasks(
    cfg: &Config,
    sink: impl FnMut(TaskId) -> Box<dyn ResultSink>,
) -> Result<Tasks, AppError> {
    build_tasks_for_session(cfg, sink, None)
}

/// [`build_tasks`] for a replay of the session in `session` (`None`: live): an `mvo` task
/// takes its pose source as its `pose_source` says ([`super::mvo::task_poses`]: the session's
/// `poses.csv`, or visual odometry on the frames, which needs its camera and antenna-offset
/// calibration).
///
/// # Errors
/// As [`build_tasks`], and [`AppError::Mvo`].
pub fn build_tasks_for_session(
    cfg: &Config,
    mut sink: impl FnMut(TaskId) -> Box<dyn ResultSink>,
    session: Option<&std::path::Path>,
) -> Result<Tasks, AppError> {
    let mut specs = Vec::new();
    let mut focus = Vec::new();
    let mut mvo = Vec::new();
    let mut orien3d = Vec::new();
    let mut example_files = Vec::new();
    for (index, t) in cfg.tasks.iter().enumerate() {
        let id = t.id;
        let mut vo_frames = false;
        let factory: super::task::TaskFactory = match &t.spec {
            TaskKindSpec::Reads => {
                let task = t.clone();
                Box::new(move || Ok(Box::new(ReadsTask::new(id, task.clone())) as Box<dyn Task>))
            }
            TaskKindSpec::Focus { calibration, .. } => {
                let err = |source| AppError::Focus {
                    index,
                    name: t.name.clone(),
                    source: Box::new(source),
                };
                let files = FocusSetupFiles::load(calibration, &t.antennas).map_err(err)?;
                example_files.extend(files.example_files.iter().cloned());
                let shared = SharedFocusCounters::default();
                // Built once here so that bad parameters stop the start.
                FocusTask::new(id, t.clone(), files.clone(), shared.clone()).map_err(err)?;
                focus.push((id, shared.clone()));
                let task = t.clone();
                Box::new(move || {
                    FocusTask::new(id, task.clone(), files.clone(), shared.clone())
                        .map(|f| Box::new(f) as Box<dyn Task>)
                        .map_err(|e| e.to_string())
                })
            }
            TaskKindSpec::Mvo { .. } => {
                let err = |source| AppError::Mvo {
                    index,
                    name: t.name.clone(),
                    source: Box::new(source),
                };
                super::mvo::check_calibration(t).map_err(err)?;
                let poses = super::mvo::task_poses(t, session).map_err(err)?;
                if let super::mvo::TaskPoses::Vo(setup) = &poses {
                    example_files.extend(setup.example_files.iter().cloned());
                    vo_frames = true;
                }
                let shared = SharedMvoCounters::default();
                let mode = cfg.reader.mode;
                // Built once here so that bad parameters stop the start.
                MvoTask::new(id, t.clone(), mode, poses.clone(), shared.clone()).map_err(err)?;
                mvo.push((id, shared.clone()));
                let task = t.clone();
                Box::new(move || {
                    MvoTask::new(id, task.clone(), mode, poses.clone(), shared.clone())
                        .map(|f| Box::new(f) as Box<dyn Task>)
                        .map_err(|e| e.to_string())
                })
            }
            TaskKindSpec::Orien3d { .. } => {
                let err = |source| AppError::Orien3d {
                    index,
                    name: t.name.clone(),
                    source: Box::new(source),
                };
                let setup = Orien3dSetup::load(t, cfg.reader.mode).map_err(err)?;
                example_files.extend(setup.example_files.iter().cloned());
                let shared = SharedOrien3dCounters::default();
                // Built once here so that bad weights stop the start.
                Orien3dTask::new(id, t.clone(), setup.clone(), shared.clone()).map_err(err)?;
                orien3d.push((id, shared.clone()));
                let task = t.clone();
                Box::new(move || {
                    Orien3dTask::new(id, task.clone(), setup.clone(), shared.clone())
                        .map(|f| Box::new(f) as Box<dyn Task>)
                        .map_err(|e| e.to_string())
                })
            }
        };
        specs.push(TaskSpec {
            id,
            kind: t.kind().name().to_owned(),
            subscription: subscription_with_frames(index, t, vo_frames)?,
            factory,
            sink: sink(id),
        });
    }
    example_files.sort();
    example_files.dedup();
    Ok(Tasks {
        specs,
        focus,
        mvo,
        orien3d,
        example_files,
    })
}

/// Checks that every task of `cfg` can be built as `run` builds it (its kind exists in this
/// build, its calibration files load and agree, its parameters are accepted), without
/// starting anything; returns the calibration files marked as examples (`example = true`),
/// which the daemon warns about. `check-config`, `run` (before any shared memory exists) and SIGHUP use
/// it, so that whatever the daemon would refuse, `check-config` refuses too.
///
/// # Errors
/// As [`build_tasks`].
pub fn check_tasks(cfg: &Config) -> Result<Vec<std::path::PathBuf>, AppError> {
    check_tasks_for_session(cfg, None)
}

/// [`check_tasks`] for a replay of the session in `session` (`None`: live, as `run` and
/// `check-config`).
///
/// # Errors
/// As [`build_tasks_for_session`].
pub fn check_tasks_for_session(
    cfg: &Config,
    session: Option<&std::path::Path>,
) -> Result<Vec<std::path::PathBuf>, AppError> {
    build_tasks_for_session(cfg, |_| Box::new(DiscardSink), session).map(|t| t.example_files)
}

/// Puts each focus task's self-calibration (from its shared counters) into its entry of
/// `status` (the status loop's counters know nothing of it).
pub fn add_self_calibration(
    status: &mut crate::results::Status,
    focus: &[(TaskId, SharedFocusCounters)],
) {
    for (id, shared) in focus {
        let Ok(c) = shared.lock() else { continue };
        let Some(cal) = c.self_calibration else {
            continue;
        };
        for h in status.tasks.iter_mut().filter(|h| h.task == *id) {
            h.self_calibration = Some(cal);
        }
    }
}

/// Puts each mvo task's visual odometry state (from its shared counters) into its entry of
/// `status`.
pub fn add_vo_health(status: &mut crate::results::Status, mvo: &[(TaskId, SharedMvoCounters)]) {
    for (id, shared) in mvo {
        let Ok(c) = shared.lock() else { continue };
        let Some(vo) = c.vo_health() else { continue };
        for h in status.tasks.iter_mut().filter(|h| h.task == *id) {
            h.vo = Some(vo);
        }
    }
}

/// A sink that keeps nothing: the tasks [`check_tasks`] builds never run.
struct DiscardSink;

impl ResultSink for DiscardSink {
    fn put(&mut self, _result: TaskResult) -> bool {
        true
    }
}

/// Whether any task needs camera frames (with pixels), live.
pub fn needs_frames(cfg: &Config) -> bool {
    needs_frames_for_session(cfg, None)
}

/// Whether any task needs camera frames (with pixels) in a replay of `session` (`None`:
/// live): a focus task always, an mvo task when it runs visual odometry (not with the
/// session's poses.csv).
pub fn needs_frames_for_session(cfg: &Config, session: Option<&std::path::Path>) -> bool {
    cfg.tasks.iter().any(|t| match t.kind() {
        crate::config::TaskKind::Mvo => matches!(
            super::mvo::task_poses(t, session),
            Ok(super::mvo::TaskPoses::Vo(_))
        ),
        k => k.needs_camera(),
    })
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
