//! The `mvo` task (RF-MVO, thesis ch. 4), a thin actor around [`crate::fusion::mvo`]: every
//! synced read of its tags becomes an element of a virtual array (Sec. 4.3.1) placed by the
//! task's [`PoseSource`]: a session's `poses.csv` (metric, γ = 1), or monocular visual
//! odometry ([`VisualOdometry`], `pose_source = "vo"`, or `"auto"` without a `poses.csv`) run
//! on every frame, whose camera poses go into a [`PoseSource::Camera`] with the calibrated
//! antenna-camera offsets ΔX_{A,C} and `metric: false`, so that the locator searches the scale
//! γ (Eq. 4.7-4.12). With VO, a read waits until the frame after it has a pose (it is placed
//! between the two poses around it); reads outside a tracked span are skipped and counted
//! (`pose_before_start`, `pose_gap`, `pose_after_end`); a tracking loss is counted by reason
//! (`vo_lost`) and, when VO starts a new map (another frame and scale), the reads placed in
//! the old one are dropped (`vo_map_changed`) and the tags start afresh. The VO frame is
//! re-anchored at each map's first tracked frame: positions are in that camera's frame
//! (x right, y down, z forward, origin at its centre), metres at γ*; the path's unit is put
//! at the map's median depth there (ORB-SLAM's convention, Sec. 4.2), so γ ≈ the scene depth
//! in metres and Eq. 4.12's Δγ = 0.1 grid is as coarse as in the thesis; its positions are
//! smoothed over ±`vo_smoothing_s`. As a tag's arrays complete, [`Locator::locate_tag`] runs
//! again over all of them, and a [`Position`] is published whenever the tag's estimate
//! improves (more array groups behind it, or as many with a lower HDOP). A last run per tag
//! when the input ends ([`Task::finish`]). Reads that cannot be placed, array groups skipped
//! and runs that fail are counted by reason ([`MvoTaskCounters`]); no NaN or infinite value
//! is ever published (the payload encoder refuses them too).

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use nalgebra::{Unit, UnitQuaternion, Vector3};

use crate::config::{
    MvoParams, MvoPoseSource, MvoSelection, ReaderMode, Task as TaskConfig, TaskSpec,
};
use crate::fusion::focus::calibration::antenna_file::{AntennaFile, ANTENNA_FILE_CAMERA_FRAME};
use crate::fusion::mvo::pose::{PoseSource, PoseTrack, TimedPose};
use crate::fusion::mvo::{
    virtual_arrays, ArraySample, Geometry, Locator, MvoError, MvoSettings, PhaseModulus, Selection,
    TagEstimate,
};
use crate::model::Epc;
use crate::results::{Position, PositionFamily, TaskId, TaskResult, VoState};
use crate::source::replay::poses::{read_session_poses, PosesError};
use crate::sync::{MatchedRead, SyncedSample};
use crate::vision::plane::CameraIntrinsics;
use crate::vision::vo::{LostReason, TrackingState, VisualOdometry, VoConfig};

use super::task::Task;
use crate::source::replay::Clock as _;

/// Most arrays per antenna one run of the locator takes; more are thinned to every k-th
/// (k ≤ L keeps every read in some array). Ours: bounds a run's cost (4 ms per array at the
/// thesis' defaults, docs/BENCHMARKS.md) while the whole track is still used.
pub const MAX_ARRAYS_PER_ANTENNA: usize = 48;

/// Most tags a task keeps reads for (the oldest-read tag is forgotten past it).
pub const MAX_TAGS: usize = 4096;

/// Most reads kept per (tag, antenna); older ones are dropped first (counted).
pub const MAX_READS_PER_ANTENNA: usize = 20_000;

/// Most reads waiting for the camera pose after them (visual odometry); past it the oldest
/// is placed with the poses at hand (counted as it fares).
pub const MAX_PENDING_READS: usize = 100_000;

/// Most camera poses kept for the path the task reports at the end (the current map's;
/// past it, every second one is dropped).
pub const MAX_PATH_POSES: usize = 200_000;

/// Why an `mvo` task cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum MvoTaskError {
    /// The task is not an `mvo` task.
    #[error("task `{0}` is not an mvo task")]
    NotMvo(String),
    /// Its parameters are refused by the estimator.
    #[error("{0}")]
    Settings(#[from] MvoError),
    /// The session's `poses.csv` is malformed.
    #[error("{0}")]
    Poses(#[from] PosesError),
    /// No pose source for the task.
    #[error(
        "an mvo task needs the antennas' path: a session with poses.csv (tagsight replay \
         DIR --config, tagsight locate){0}, or visual odometry (calibration.camera and \
         calibration.antennas: the camera intrinsics and the antennas' offsets from the camera)"
    )]
    NoPoses(String),
    /// The antenna file is not in the camera frame, or lacks a port of the task.
    #[error("{}: {why}", path.display())]
    Offsets {
        /// The file.
        path: PathBuf,
        /// Why.
        why: String,
    },
    /// Visual odometry cannot start with the camera calibration.
    #[error("visual odometry: {0}")]
    Vo(String),
    /// The pose source cannot place one of the task's antennas.
    #[error("{}: no rows for antenna port {port} (the task's antennas: {ports:?})", path.display())]
    MissingAntenna {
        /// The poses file.
        path: PathBuf,
        /// The port.
        port: u16,
        /// The task's ports.
        ports: Vec<u16>,
    },
    /// A calibration file named by the task cannot be read.
    #[error("calibration {}: {why}", path.display())]
    Calibration {
        /// The file.
        path: PathBuf,
        /// Why.
        why: String,
    },
}

/// The estimator's settings for an `mvo` task: the config's parameters (same names), the
/// phases' period from the reader mode (mode 0, Max Throughput, is DSB-ASK: phases mod 2π as
/// Eq. 4.3 has them, the thesis' Table 4.2 mode; the others are PR-ASK: mod π and
/// sign-reversed, R420 notes), γ = 1 for a metric pose source, and `vo_boresight`/`vo_up`
/// in place of `boresight`/`up` with visual odometry (`vo`).
pub fn mvo_settings(
    p: &MvoParams,
    mode: ReaderMode,
    known_scale: Option<f64>,
    vo: bool,
) -> MvoSettings {
    let (boresight, up) = if vo {
        (p.vo_boresight, p.vo_up)
    } else {
        (p.boresight, p.up)
    };
    let unit = |v: [f64; 3], fallback: Unit<Vector3<f64>>| {
        Unit::try_new(Vector3::from(v), 1e-12).unwrap_or(fallback)
    };
    MvoSettings {
        array_len: p.array_len as usize,
        doa_step_deg: p.doa_step_deg,
        scale_step: p.scale_step,
        scale_min: p.scale_min,
        scale_max: p.scale_max,
        refine_step_deg: p.refine_step_deg,
        refine_window_deg: p.refine_window_deg,
        max_iterations: p.max_iterations,
        stop_threshold_m: p.stop_threshold_m,
        initial_damping: p.initial_damping,
        known_scale,
        max_step_m: p.max_step_m,
        phase_modulus: if pr_ask(mode) {
            PhaseModulus::Pi
        } else {
            PhaseModulus::TwoPi
        },
        boresight: unit(boresight, Vector3::z_axis()),
        up: unit(up, -Vector3::y_axis()),
        selection: match p.selection {
            MvoSelection::LowestHdop => Selection::LowestHdop,
            MvoSelection::WholeTrack => Selection::WholeTrack,
        },
        ..MvoSettings::default()
    }
}

/// Whether the reader mode is PR-ASK (reported phase sign-reversed, known mod π).
pub fn pr_ask(mode: ReaderMode) -> bool {
    mode.0 != 0
}

/// The pose source of an `mvo` task replaying the session in `dir`: its `poses.csv`, with a
/// track for each of `ports`.
///
/// # Errors
/// [`MvoTaskError::Poses`] for a malformed file, [`MvoTaskError::NoPoses`] without one,
/// [`MvoTaskError::MissingAntenna`] when a port has no rows.
pub fn session_pose_source(dir: &Path, ports: &[u16]) -> Result<PoseSource, MvoTaskError> {
    let path = dir.join(crate::source::replay::poses::POSES_CSV);
    let poses = read_session_poses(dir)?
        .ok_or_else(|| MvoTaskError::NoPoses(format!(": {} has none", dir.display())))?;
    for p in ports {
        if !poses.antennas.contains_key(p) {
            return Err(MvoTaskError::MissingAntenna {
                path,
                port: *p,
                ports: ports.to_vec(),
            });
        }
    }
    let mut tracks = poses.antennas;
    tracks.retain(|p, _| ports.contains(p));
    Ok(PoseSource::Antennas(tracks))
}

/// What visual odometry needs: the camera's intrinsics and each antenna's offset from the
/// camera in the camera frame (ΔX_{A,C}, Sec. 4.3.1), from the task's calibration files.
#[derive(Debug, Clone, PartialEq)]
pub struct VoSetup {
    /// From `calibration.camera`.
    pub intrinsics: CameraIntrinsics,
    /// From `calibration.antennas` (frame `"camera"`), per task port, metres.
    pub offsets_m: BTreeMap<u16, Vector3<f64>>,
    /// Those of the two files marked `example = true`.
    pub example_files: Vec<PathBuf>,
}

/// How the task places its reads.
#[derive(Debug, Clone, PartialEq)]
pub enum TaskPoses {
    /// A known path (poses.csv).
    Known(PoseSource),
    /// Visual odometry on the frames.
    Vo(VoSetup),
}

impl TaskPoses {
    /// `"poses"` or `"vo"`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Known(_) => "poses",
            Self::Vo(_) => "vo",
        }
    }
}

/// The visual-odometry setup of task `t` from its calibration files.
///
/// # Errors
/// [`MvoTaskError::NoPoses`] when a file is not named, [`MvoTaskError::Calibration`] when one
/// does not load, [`MvoTaskError::Offsets`] for an antenna file not in the camera frame or
/// without one of the task's ports.
pub fn vo_setup(t: &TaskConfig) -> Result<VoSetup, MvoTaskError> {
    let TaskSpec::Mvo { calibration, .. } = &t.spec else {
        return Err(MvoTaskError::NotMvo(t.name.clone()));
    };
    let (Some(cam), Some(ants)) = (&calibration.camera, &calibration.antennas) else {
        return Err(MvoTaskError::NoPoses(
            " (visual odometry: calibration.camera and calibration.antennas are not both given)"
                .into(),
        ));
    };
    let camera = crate::vision::calibrate::CameraCalibration::load(cam).map_err(|e| {
        MvoTaskError::Calibration {
            path: cam.clone(),
            why: e.to_string(),
        }
    })?;
    let (offsets_m, offsets_example) = camera_offsets(t)?;
    let mut example_files = Vec::new();
    if camera.example {
        example_files.push(cam.clone());
    }
    if offsets_example {
        example_files.push(ants.clone());
    }
    Ok(VoSetup {
        intrinsics: camera.intrinsics,
        offsets_m,
        example_files,
    })
}

/// ΔX_{A,C} per task port from `calibration.antennas` (frame `"camera"`), and whether the file
/// is an example.
///
/// # Errors
/// [`MvoTaskError::NoPoses`] without the file, [`MvoTaskError::Calibration`],
/// [`MvoTaskError::Offsets`].
pub fn camera_offsets(t: &TaskConfig) -> Result<(BTreeMap<u16, Vector3<f64>>, bool), MvoTaskError> {
    let TaskSpec::Mvo { calibration, .. } = &t.spec else {
        return Err(MvoTaskError::NotMvo(t.name.clone()));
    };
    let Some(ants) = &calibration.antennas else {
        return Err(MvoTaskError::NoPoses(
            " (calibration.antennas, the antennas' offsets from the camera, is not given)".into(),
        ));
    };
    let file = AntennaFile::load(ants).map_err(|e| MvoTaskError::Calibration {
        path: ants.clone(),
        why: e.to_string(),
    })?;
    if file.frame != ANTENNA_FILE_CAMERA_FRAME {
        return Err(MvoTaskError::Offsets {
            path: ants.clone(),
            why: format!(
                "positions in the {:?} frame; visual odometry needs the antennas' offsets from \
                 the camera (frame = {ANTENNA_FILE_CAMERA_FRAME:?})",
                file.frame
            ),
        });
    }
    let mut offsets_m = BTreeMap::new();
    for port in &t.antennas {
        let e = file.get(*port).ok_or_else(|| MvoTaskError::Offsets {
            path: ants.clone(),
            why: format!(
                "no entry for antenna port {port} (the task's: {:?})",
                t.antennas
            ),
        })?;
        offsets_m.insert(*port, Vector3::from(e.position_m));
    }
    Ok((offsets_m, file.example()))
}

/// The pose source of task `t` (`pose_source`): a replayed session's `poses.csv`, or visual
/// odometry; `auto` takes the file when the session has one.
///
/// # Errors
/// As [`session_pose_source`] and [`vo_setup`]; live (`session = None`) with `poses`:
/// [`MvoTaskError::NoPoses`].
pub fn task_poses(t: &TaskConfig, session: Option<&Path>) -> Result<TaskPoses, MvoTaskError> {
    let TaskSpec::Mvo { params, .. } = &t.spec else {
        return Err(MvoTaskError::NotMvo(t.name.clone()));
    };
    let has_file =
        session.is_some_and(|d| d.join(crate::source::replay::poses::POSES_CSV).is_file());
    match (params.pose_source, session) {
        (MvoPoseSource::Vo, _) => vo_setup(t).map(TaskPoses::Vo),
        (MvoPoseSource::Poses, Some(dir)) => {
            session_pose_source(dir, &t.antennas).map(TaskPoses::Known)
        }
        (MvoPoseSource::Poses, None) => Err(MvoTaskError::NoPoses(
            " (pose_source = \"poses\" and no session)".into(),
        )),
        (MvoPoseSource::Auto, Some(dir)) if has_file => {
            session_pose_source(dir, &t.antennas).map(TaskPoses::Known)
        }
        (MvoPoseSource::Auto, _) => vo_setup(t).map(TaskPoses::Vo),
        (MvoPoseSource::CameraPath, None) => Err(MvoTaskError::NoPoses(
            " (pose_source = \"camera-path\" and no session)".into(),
        )),
        (MvoPoseSource::CameraPath, Some(dir)) => {
            let path = dir.join(crate::source::replay::poses::POSES_CSV);
            let track = read_session_poses(dir)?
                .and_then(|p| p.camera)
                .filter(PoseTrack::has_rotations)
                .ok_or_else(|| {
                    MvoTaskError::NoPoses(format!(
                        ": {} has no camera rows with rotations",
                        path.display()
                    ))
                })?;
            let offsets_m = camera_offsets(t)?.0;
            Ok(TaskPoses::Known(PoseSource::Camera {
                track,
                offsets_m,
                metric: false,
            }))
        }
    }
}

/// Checks the optional calibration files of an `mvo` task (they must exist and be readable
/// when named; with a known path they are not used).
///
/// # Errors
/// [`MvoTaskError::Calibration`].
pub fn check_calibration(t: &TaskConfig) -> Result<(), MvoTaskError> {
    let TaskSpec::Mvo { calibration, .. } = &t.spec else {
        return Err(MvoTaskError::NotMvo(t.name.clone()));
    };
    if let Some(p) = &calibration.camera {
        crate::vision::calibrate::CameraCalibration::load(p).map_err(|e| {
            MvoTaskError::Calibration {
                path: p.clone(),
                why: e.to_string(),
            }
        })?;
    }
    if let Some(p) = &calibration.antennas {
        crate::fusion::focus::calibration::antenna_file::AntennaFile::load(p).map_err(|e| {
            MvoTaskError::Calibration {
                path: p.clone(),
                why: e.to_string(),
            }
        })?;
    }
    if let Some(p) = &calibration.phase_offsets {
        crate::fusion::focus::offsets::PhaseOffsetTable::load(p).map_err(|e| {
            MvoTaskError::Calibration {
                path: p.clone(),
                why: e.to_string(),
            }
        })?;
    }
    Ok(())
}

/// What an `mvo` task counted.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct MvoTaskCounters {
    /// Reads received.
    pub reads: u64,
    /// Reads placed into arrays.
    pub reads_used: u64,
    /// Reads not used, by reason (`no_phase`, `no_frequency`, `no_antenna`, `out_of_order`,
    /// `antenna_not_in_task`, `pose_before_start`, `pose_after_end`, `pose_gap`,
    /// `pose_missing`, `dropped_oldest`).
    pub reads_skipped: BTreeMap<String, u64>,
    /// Locator runs.
    pub runs: u64,
    /// Runs that gave no estimate, by [`MvoError::kind`] (of the most frequent reason).
    pub runs_failed: BTreeMap<String, u64>,
    /// Array groups skipped in each tag's latest run, summed over tags, by reason.
    pub arrays_skipped: BTreeMap<String, u64>,
    /// Positions published.
    pub published: u64,
    /// Tags whose latest estimate is one member of a family (circle or mirror pair).
    pub family_estimates: u64,
    /// Arrays given to the locator, summed over runs.
    pub arrays_located: u64,
    /// Time spent in the locator, summed over runs, ns (host monotonic clock).
    pub locate_ns: u64,
    /// `"poses"` (a known path) or `"vo"` (visual odometry).
    pub pose_source: String,
    /// Frames received (visual odometry).
    pub frames: u64,
    /// Frames without pixels (not given to VO).
    pub frames_without_image: u64,
    /// Frames VO tracked (a pose).
    pub vo_tracked: u64,
    /// Frames VO spent initialising a map.
    pub vo_initialising: u64,
    /// Frames VO lost, by reason (`bad_image`, `too_few_features`, `too_few_matches`,
    /// `too_few_inliers`, `no_parallax`, `non_finite`, `out_of_order`).
    pub vo_lost: BTreeMap<String, u64>,
    /// Maps VO started (1 without a loss; each further one is a re-initialisation).
    pub vo_maps: u64,
    /// Where VO stands after the last frame (`None`: no VO, a known path).
    pub vo_state: Option<crate::results::VoState>,
    /// Time spent in VO, summed over frames, ns (host monotonic clock).
    pub vo_ns: u64,
    /// The current map's anchor: the first tracked frame's time, UTC ns (the frame the
    /// positions are in).
    pub vo_anchor_utc_ns: Option<i64>,
    /// The current map's camera path in the anchored VO frame (VO units), filled at the end
    /// of input (not serialised).
    #[serde(skip)]
    pub vo_path: Vec<VoPathPose>,
}

/// One camera pose of the VO path (the anchored frame, VO units).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct VoPathPose {
    /// The frame's time, UTC ns.
    pub utc_ns: i64,
    /// The camera centre.
    pub position: [f64; 3],
}

/// A stable counter name for a VO loss.
fn lost_kind(r: &LostReason) -> &'static str {
    match r {
        LostReason::BadImage(_) => "bad_image",
        LostReason::TooFewFeatures { .. } => "too_few_features",
        LostReason::TooFewMatches { .. } => "too_few_matches",
        LostReason::TooFewInliers { .. } => "too_few_inliers",
        LostReason::NoParallax { .. } => "no_parallax",
        LostReason::NonFinite => "non_finite",
    }
}

/// Visual odometry inside the task: the tracker, the current map and its anchor, the reads
/// waiting for the pose after them.
struct VoRun {
    vo: VisualOdometry,
    /// The map the camera track is in (0: none yet).
    map_id: u32,
    /// The map's first tracked pose (camera-to-VO rotation, centre) and the unit the path is
    /// put in (the map's median depth there, VO units): the anchor.
    anchor: Option<(UnitQuaternion<f64>, Vector3<f64>, f64)>,
    pending: VecDeque<MatchedRead>,
    path: Vec<VoPathPose>,
    /// The anchored VO poses of the smoothing window, oldest first; the last `unemitted` not
    /// yet in the camera track.
    raw: VecDeque<TimedPose>,
    unemitted: usize,
    /// Half-width of the smoothing window, µs (0: none).
    smoothing_us: i64,
}

/// The least-squares line p(t) = a + b·t through `poses`, at `t_us` (`None` for fewer than two
/// distinct instants).
fn line_fit_at(poses: &[&TimedPose], t_us: i64) -> Option<Vector3<f64>> {
    let n = poses.len() as f64;
    if poses.len() < 2 {
        return None;
    }
    let t = |p: &TimedPose| (p.time_us - t_us) as f64 * 1e-6;
    let tm = poses.iter().map(|p| t(p)).sum::<f64>() / n;
    let pm = poses.iter().map(|p| p.position).sum::<Vector3<f64>>() / n;
    let stt: f64 = poses.iter().map(|p| (t(p) - tm).powi(2)).sum();
    if stt <= 1e-18 {
        return None;
    }
    let b = poses
        .iter()
        .map(|p| (p.position - pm) * (t(p) - tm))
        .sum::<Vector3<f64>>()
        / stt;
    let v = pm + b * (0.0 - tm);
    v.iter().all(|x| x.is_finite()).then_some(v)
}

impl MvoTaskCounters {
    /// The VO part of the task's `status` entry; `None` without VO.
    pub fn vo_health(&self) -> Option<crate::results::VoHealth> {
        let state = self.vo_state?;
        Some(crate::results::VoHealth {
            state,
            maps: u32::try_from(self.vo_maps).unwrap_or(u32::MAX),
            tracked: self.vo_tracked,
            lost: self.vo_lost.values().sum(),
        })
    }
}

/// The counters, shared with whoever reports them.
pub type SharedMvoCounters = Arc<Mutex<MvoTaskCounters>>;

/// One tag's state.
#[derive(Debug, Default)]
struct TagReads {
    by_port: BTreeMap<u16, Vec<ArraySample>>,
    new_reads: usize,
    last_utc_ns: i64,
    best: Option<(usize, f64)>,
    estimate: Option<TagEstimate>,
    skipped: BTreeMap<&'static str, usize>,
}

/// The `mvo` task.
pub struct MvoTask {
    id: TaskId,
    config: TaskConfig,
    locator: Locator,
    poses: PoseSource,
    reverse_phase: bool,
    tags: BTreeMap<Epc, TagReads>,
    counters: MvoTaskCounters,
    shared: SharedMvoCounters,
    vo: Option<VoRun>,
    /// Times the locator (counters only; nothing is decided on it).
    clock: crate::source::replay::MonotonicClock,
}

fn bump(map: &mut BTreeMap<String, u64>, key: &str) {
    *map.entry(key.to_owned()).or_insert(0) += 1;
}

fn family(g: &Geometry) -> PositionFamily {
    match g {
        Geometry::Determined => PositionFamily::Determined,
        Geometry::Mirror { .. } => PositionFamily::Mirror,
        Geometry::Circle { .. } => PositionFamily::Circle,
    }
}

impl MvoTask {
    /// The task `config` (an `mvo` task) with the reader in `mode`, placing reads with
    /// `poses` (a known path, or visual odometry started here).
    ///
    /// # Errors
    /// [`MvoTaskError::NotMvo`], [`MvoTaskError::Settings`], [`MvoTaskError::Vo`].
    pub fn new(
        id: TaskId,
        config: TaskConfig,
        mode: ReaderMode,
        poses: TaskPoses,
        shared: SharedMvoCounters,
    ) -> Result<Self, MvoTaskError> {
        let TaskSpec::Mvo { params, .. } = &config.spec else {
            return Err(MvoTaskError::NotMvo(config.name.clone()));
        };
        let counters = MvoTaskCounters {
            pose_source: poses.name().to_owned(),
            // Initialising until the first frame says otherwise (VO only).
            vo_state: matches!(poses, TaskPoses::Vo(_)).then_some(VoState::Initialising),
            ..MvoTaskCounters::default()
        };
        let (poses, vo) = match poses {
            TaskPoses::Known(p) => (p, None),
            TaskPoses::Vo(setup) => {
                let vo = VisualOdometry::new(setup.intrinsics, VoConfig::default())
                    .map_err(|e| MvoTaskError::Vo(e.to_string()))?;
                let source = PoseSource::Camera {
                    track: PoseTrack::new(),
                    offsets_m: setup.offsets_m,
                    metric: false,
                };
                let run = VoRun {
                    vo,
                    map_id: 0,
                    anchor: None,
                    pending: VecDeque::new(),
                    path: Vec::new(),
                    raw: VecDeque::new(),
                    unemitted: 0,
                    smoothing_us: (params.vo_smoothing_s * 1e6).round() as i64,
                };
                (source, Some(run))
            }
        };
        let settings = mvo_settings(params, mode, poses.known_scale(), vo.is_some());
        Ok(Self {
            id,
            locator: Locator::new(&settings)?,
            config,
            poses,
            reverse_phase: pr_ask(mode),
            tags: BTreeMap::new(),
            counters,
            shared,
            vo,
            clock: crate::source::replay::MonotonicClock::default(),
        })
    }

    /// Visual odometry on one frame: its pose (re-anchored at the map's first tracked frame)
    /// into the camera track, a new map handled, the waiting reads placed that the new pose
    /// covers.
    fn on_frame(&mut self, frame: &crate::model::Frame, out: &mut Vec<TaskResult>) {
        let Some(run) = self.vo.as_mut() else {
            return;
        };
        let c = &mut self.counters;
        c.frames += 1;
        let Some(image) = frame.image.as_ref() else {
            c.frames_without_image += 1;
            return;
        };
        let started = self.clock.now_ns();
        let f = run.vo.process(image, frame.utc_ns);
        c.vo_ns += self.clock.now_ns().saturating_sub(started);
        let pose = match (&f.state, f.pose) {
            (TrackingState::Tracking, Some(p)) => p,
            (TrackingState::Lost(r), _) => {
                c.vo_state = Some(VoState::Lost);
                bump(&mut c.vo_lost, lost_kind(r));
                tracing::debug!(frame = frame.index, reason = %r, "visual odometry lost the frame");
                return;
            }
            _ => {
                c.vo_state = Some(VoState::Initialising);
                c.vo_initialising += 1;
                return;
            }
        };
        if f.map_id != run.map_id {
            // A new map: a new frame and scale. The old map's reads cannot be mixed in.
            run.map_id = f.map_id;
            let unit = run
                .vo
                .median_depth(&pose)
                .filter(|d| d.is_finite() && *d > 1e-9)
                .unwrap_or(1.0);
            run.anchor = Some((pose.rotation, pose.position, unit));
            run.path.clear();
            run.raw.clear();
            run.unemitted = 0;
            c.vo_maps += 1;
            c.vo_anchor_utc_ns = Some(frame.utc_ns);
            if c.vo_maps > 1 {
                tracing::warn!(
                    map = f.map_id,
                    "visual odometry re-initialised: tags start afresh"
                );
            }
            let dropped: usize = self
                .tags
                .values()
                .map(|t| t.by_port.values().map(Vec::len).sum::<usize>())
                .sum();
            if dropped > 0 {
                *c.reads_skipped.entry("vo_map_changed".into()).or_insert(0) += dropped as u64;
            }
            self.tags.clear();
            self.poses.restart_camera_track();
        }
        let Some((r1, c1, unit)) = run.anchor else {
            return;
        };
        let inv = r1.inverse();
        let rotation = inv * pose.rotation;
        let position = inv * (pose.position - c1) / unit;
        if !(position.iter().all(|v| v.is_finite())
            && rotation.coords.iter().all(|v| v.is_finite()))
        {
            c.vo_state = Some(VoState::Lost);
            bump(&mut c.vo_lost, "non_finite");
            return;
        }
        let time_us = frame.utc_ns.div_euclid(1000);
        if run.raw.back().is_some_and(|r| r.time_us >= time_us) {
            c.vo_state = Some(VoState::Lost);
            bump(&mut c.vo_lost, "out_of_order");
            return;
        }
        run.raw.push_back(TimedPose {
            time_us,
            position,
            rotation: Some(rotation),
        });
        run.unemitted += 1;
        c.vo_state = Some(VoState::Tracking);
        c.vo_tracked += 1;
        self.emit_smoothed(false, out);
    }

    /// Moves the VO poses whose smoothing window is complete (every pose within
    /// `vo_smoothing_s` after them has come; all of them with `flush`) into the camera track,
    /// each position replaced by the least-squares line through the poses within
    /// `vo_smoothing_s` of it evaluated at its instant (ours: a cart moves smoothly, while
    /// monocular PnP poses jitter along the optical axis by centimetres from frame to frame,
    /// which Eq. 4.8-4.9's per-step bounds on γ would take at face value); rotations as VO gave
    /// them. Then places the reads the track now covers.
    fn emit_smoothed(&mut self, flush: bool, out: &mut Vec<TaskResult>) {
        loop {
            let Some(run) = self.vo.as_mut() else {
                return;
            };
            if run.unemitted == 0 {
                return;
            }
            let radius = run.smoothing_us;
            let centre = run.raw.len() - run.unemitted;
            let (Some(c), Some(newest)) = (run.raw.get(centre).copied(), run.raw.back()) else {
                return;
            };
            if !flush && newest.time_us - c.time_us < radius {
                return;
            }
            let window: Vec<&TimedPose> = run
                .raw
                .iter()
                .filter(|p| (p.time_us - c.time_us).abs() <= radius)
                .collect();
            let position = line_fit_at(&window, c.time_us).unwrap_or(c.position);
            run.unemitted -= 1;
            let keep_from = c.time_us - radius;
            while run.raw.front().is_some_and(|p| p.time_us < keep_from)
                && run.raw.len() > run.unemitted + 1
            {
                run.raw.pop_front();
            }
            let pose = TimedPose { position, ..c };
            if self.poses.push_camera_pose(pose).is_err() {
                continue;
            }
            if run.path.len() >= MAX_PATH_POSES {
                let mut i = 0;
                run.path.retain(|_| {
                    i += 1;
                    i % 2 == 0
                });
            }
            run.path.push(VoPathPose {
                utc_ns: c.time_us.saturating_mul(1000),
                position: [position.x, position.y, position.z],
            });
            self.drain_pending(Some(c.time_us), out);
        }
    }

    /// Places the waiting reads at or before `until_us` (all of them with `None`).
    fn drain_pending(&mut self, until_us: Option<i64>, out: &mut Vec<TaskResult>) {
        loop {
            let Some(run) = self.vo.as_mut() else {
                return;
            };
            let ready = run
                .pending
                .front()
                .is_some_and(|m| until_us.is_none_or(|u| m.utc_ns.div_euclid(1000) <= u));
            if !ready {
                return;
            }
            let Some(m) = run.pending.pop_front() else {
                return;
            };
            self.place(&m, out);
        }
    }

    /// One read into its tag's arrays, and the locator when the tag is due.
    fn place(&mut self, m: &MatchedRead, out: &mut Vec<TaskResult>) {
        let l = self.locator.settings().array_len;
        let Some(epc) = self.add_read(m) else {
            return;
        };
        // Again after L new reads, and no sooner than half as many as the last run had
        // (the runs' cost grows with the track; their number stays logarithmic).
        let due = self.tags.get(&epc).is_some_and(|t| {
            let total: usize = t.by_port.values().map(Vec::len).sum();
            t.new_reads >= l.max((total - t.new_reads) / 2)
                && t.by_port.len() >= self.locator.settings().min_antennas
                && t.by_port.values().all(|r| r.len() >= l)
        });
        if due {
            self.run_tag(epc, out);
        }
    }

    /// The pose source (visual odometry pushes camera poses into it).
    pub fn poses_mut(&mut self) -> &mut PoseSource {
        &mut self.poses
    }

    /// Each tag's latest estimate.
    pub fn estimates(&self) -> impl Iterator<Item = (&Epc, &TagEstimate)> {
        self.tags
            .iter()
            .filter_map(|(e, t)| t.estimate.as_ref().map(|x| (e, x)))
    }

    /// The counters so far.
    pub fn counters(&self) -> &MvoTaskCounters {
        &self.counters
    }

    fn add_read(&mut self, m: &MatchedRead) -> Option<Epc> {
        let c = &mut self.counters;
        c.reads += 1;
        let r = &m.read;
        let Some(port) = r.antenna else {
            bump(&mut c.reads_skipped, "no_antenna");
            return None;
        };
        if !self.config.antennas.contains(&port) {
            bump(&mut c.reads_skipped, "antenna_not_in_task");
            return None;
        }
        let Some(phase) = r.phase_rad.filter(|p| p.is_finite()) else {
            bump(&mut c.reads_skipped, "no_phase");
            return None;
        };
        let Some(f) = r.frequency_hz.filter(|f| *f > 0) else {
            bump(&mut c.reads_skipped, "no_frequency");
            return None;
        };
        let time_us = m.utc_ns.div_euclid(1000);
        let (camera, offset_m) = match self.poses.element(port, time_us) {
            Ok(e) => e,
            Err(gap) => {
                bump(&mut c.reads_skipped, gap.kind());
                return None;
            }
        };
        if !self.tags.contains_key(&r.epc) && self.tags.len() >= MAX_TAGS {
            let oldest = self
                .tags
                .iter()
                .min_by_key(|(_, t)| t.last_utc_ns)
                .map(|(e, _)| *e);
            if let Some(e) = oldest {
                self.tags.remove(&e);
            }
        }
        let tag = self.tags.entry(r.epc).or_default();
        let reads = tag.by_port.entry(port).or_default();
        if reads.last().is_some_and(|l| l.time_us >= time_us) {
            bump(&mut c.reads_skipped, "out_of_order");
            return None;
        }
        if reads.len() >= MAX_READS_PER_ANTENNA {
            reads.remove(0);
            bump(&mut c.reads_skipped, "dropped_oldest");
        }
        reads.push(ArraySample {
            time_us,
            camera,
            offset_m,
            phase_rad: if self.reverse_phase { -phase } else { phase },
            channel: r.channel_index.unwrap_or(0),
            frequency_hz: f64::from(f),
            hardware_offset_rad: None,
        });
        c.reads_used += 1;
        tag.new_reads += 1;
        tag.last_utc_ns = tag.last_utc_ns.max(m.utc_ns);
        Some(r.epc)
    }

    /// Runs the locator over the tag's arrays; publishes when the estimate improved.
    fn run_tag(&mut self, epc: Epc, out: &mut Vec<TaskResult>) {
        let l = self.locator.settings().array_len;
        let Some(tag) = self.tags.get_mut(&epc) else {
            return;
        };
        tag.new_reads = 0;
        let mut arrays = Vec::new();
        for (port, reads) in &tag.by_port {
            if let Ok(all) = virtual_arrays(*port, reads, l) {
                let stride = all.len().div_ceil(MAX_ARRAYS_PER_ANTENNA).clamp(1, l);
                let last = all.len() - 1;
                arrays.extend(
                    all.into_iter()
                        .enumerate()
                        .filter(|(i, _)| i % stride == 0 || *i == last)
                        .map(|(_, a)| a),
                );
            }
        }
        let c = &mut self.counters;
        c.runs += 1;
        let started = self.clock.now_ns();
        let result = self.locator.locate_tag(&arrays);
        c.locate_ns += self.clock.now_ns().saturating_sub(started);
        c.arrays_located += arrays.len() as u64;
        drop(arrays);
        let estimate = match result {
            Ok(e) => e,
            Err(e) => {
                let kind = match &e {
                    MvoError::NoEstimate { reason, .. } => reason.kind(),
                    other => other.kind(),
                };
                bump(&mut c.runs_failed, kind);
                return;
            }
        };
        let p = &estimate.position_m;
        if !(p.iter().all(|v| v.is_finite())
            && estimate.hdop.is_finite()
            && estimate.scale.is_finite())
        {
            bump(&mut c.runs_failed, "non_finite");
            return;
        }
        tag.skipped = estimate.skipped.clone();
        let better = match tag.best {
            None => true,
            Some((arrays, hdop)) => {
                estimate.arrays > arrays || (estimate.arrays == arrays && estimate.hdop < hdop)
            }
        };
        let fam = family(&estimate.geometry);
        if better {
            tag.best = Some((estimate.arrays, estimate.hdop));
            out.push(TaskResult::Position(Position {
                task: self.id,
                utc_ns: tag.last_utc_ns,
                epc,
                position_m: [p.x, p.y, p.z],
                hdop: estimate.hdop,
                scale: estimate.scale,
                array_index: u32::try_from(estimate.array_index).unwrap_or(u32::MAX),
                arrays: u32::try_from(estimate.arrays).unwrap_or(u32::MAX),
                family: fam,
            }));
            c.published += 1;
        }
        tag.estimate = Some(estimate);
        self.refresh_totals();
    }

    fn refresh_totals(&mut self) {
        let mut arrays = BTreeMap::new();
        let mut families = 0;
        for t in self.tags.values() {
            for (k, n) in &t.skipped {
                *arrays.entry((*k).to_owned()).or_insert(0) += *n as u64;
            }
            if t.estimate
                .as_ref()
                .is_some_and(|e| e.geometry != Geometry::Determined)
            {
                families += 1;
            }
        }
        self.counters.arrays_skipped = arrays;
        self.counters.family_estimates = families;
    }

    fn publish_counters(&self) {
        if let Ok(mut s) = self.shared.lock() {
            *s = self.counters.clone();
        }
    }
}

impl Task for MvoTask {
    fn on_sample(&mut self, sample: &SyncedSample, out: &mut Vec<TaskResult>) {
        if let Some(frame) = &sample.frame {
            self.on_frame(frame, out);
        }
        for m in &sample.reads {
            if self.vo.is_none() {
                self.place(m, out);
                continue;
            }
            // With VO a read waits for the pose after it (in arrival order behind the others).
            let end = self.poses.camera_track_end_us();
            let covered = end.is_some_and(|e| m.utc_ns.div_euclid(1000) <= e);
            let waiting = self.vo.as_ref().is_some_and(|r| !r.pending.is_empty());
            if covered && !waiting {
                self.place(m, out);
                continue;
            }
            let overflow = self.vo.as_mut().and_then(|run| {
                run.pending.push_back(*m);
                if run.pending.len() > MAX_PENDING_READS {
                    run.pending.pop_front()
                } else {
                    None
                }
            });
            if let Some(oldest) = overflow {
                self.place(&oldest, out);
            }
        }
        self.publish_counters();
    }

    fn finish(&mut self, out: &mut Vec<TaskResult>) {
        // The last VO poses, then the reads after the last pose: placed now, so skipped and
        // counted (pose_after_end).
        self.emit_smoothed(true, out);
        self.drain_pending(None, out);

        let due: Vec<Epc> = self
            .tags
            .iter()
            .filter(|(_, t)| t.new_reads > 0)
            .map(|(e, _)| *e)
            .collect();
        for epc in due {
            self.run_tag(epc, out);
        }
        tracing::info!(counters = ?self.counters, "mvo task finished");
        if let Some(run) = &self.vo {
            self.counters.vo_path = run.path.clone();
        }
        self.publish_counters();
    }

    fn reload(&mut self, new: &TaskConfig) -> Result<(), String> {
        if new != &self.config {
            return Err("an mvo task's settings take effect at the next start".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;
    use std::sync::Arc;

    use super::*;
    use crate::config::Config;
    use crate::model::Frame;

    fn pose(t_us: i64, x: f64) -> TimedPose {
        TimedPose {
            time_us: t_us,
            position: Vector3::new(x, 2.0 * x, -x),
            rotation: None,
        }
    }

    #[test]
    fn the_smoothing_line_is_the_least_squares_line() {
        // Hand-worked: x = 0, 1, 5 at t = 0, 1, 2 µs·1e6 → slope 2.5 per s, mean 2 at t = 1 s:
        // at t = 1 s the line gives 2.
        let ps = [pose(0, 0.0), pose(1_000_000, 1.0), pose(2_000_000, 5.0)];
        let refs: Vec<&TimedPose> = ps.iter().collect();
        let v = line_fit_at(&refs, 1_000_000).unwrap();
        assert!((v - Vector3::new(2.0, 4.0, -2.0)).norm() < 1e-12, "{v}");
        // At t = 2 s: 2 + 2.5 = 4.5.
        let v = line_fit_at(&refs, 2_000_000).unwrap();
        assert!((v.x - 4.5).abs() < 1e-12, "{v}");
        assert!(line_fit_at(&refs[..1], 0).is_none());
    }

    fn vo_task() -> MvoTask {
        let text = "[reader]\naddress = \"127.0.0.1\"\nantennas = [1, 2]\n[camera]\n\
                    [[tasks]]\nkind = \"mvo\"\nantennas = [1, 2]\n";
        let cfg = Config::from_toml_str(text, Path::new("t.toml"), Path::new("/")).unwrap();
        let setup = VoSetup {
            intrinsics: CameraIntrinsics {
                width: 640,
                height: 480,
                fx: 500.0,
                fy: 500.0,
                cx: 320.0,
                cy: 240.0,
                distortion: [0.0; 5],
            },
            offsets_m: BTreeMap::from([
                (1, Vector3::new(-0.175, 0.25, 0.0)),
                (2, Vector3::new(0.175, 0.25, 0.0)),
            ]),
            example_files: Vec::new(),
        };
        let t = cfg.tasks[0].clone();
        MvoTask::new(
            t.id,
            t,
            cfg.reader.mode,
            TaskPoses::Vo(setup),
            SharedMvoCounters::default(),
        )
        .unwrap()
    }

    #[test]
    fn vo_losses_and_reads_outside_a_tracked_span_are_counted_never_published() {
        let mut task = vo_task();
        let mut out = Vec::new();
        let frame = |image, utc_ns| SyncedSample {
            frame: Some(Arc::new(Frame {
                index: 0,
                utc_ns,
                image,
            })),
            utc_ns,
            reads: Vec::new(),
        };
        // A frame without pixels, a blank one (no features), one of the wrong size.
        task.on_sample(&frame(None, 1_000), &mut out);
        let blank = opencv::core::Mat::new_rows_cols_with_default(
            480,
            640,
            opencv::core::CV_8UC3,
            opencv::core::Scalar::all(128.0),
        )
        .unwrap();
        task.on_sample(&frame(Some(blank), 2_000), &mut out);
        let tiny = opencv::core::Mat::new_rows_cols_with_default(
            4,
            4,
            opencv::core::CV_8UC3,
            opencv::core::Scalar::all(0.0),
        )
        .unwrap();
        task.on_sample(&frame(Some(tiny), 3_000), &mut out);
        // Reads while nothing is tracked wait, then are skipped at the end.
        let epc = Epc::from_hex("E28011700000020C00000001").unwrap();
        for i in 0..100u32 {
            let read = crate::model::TagRead {
                epc,
                antenna: Some(1 + (i % 2) as u16),
                channel_index: Some(1),
                frequency_hz: Some(920_625_000),
                phase_rad: Some(f64::from(i) * 0.1),
                rssi_dbm: Some(-60.0),
                doppler_hz: None,
                first_seen_utc_us: Some(u64::from(i) * 10),
                rospec_id: None,
                tag_seen_count: None,
            };
            let utc_ns = i64::from(i) * 10_000;
            task.on_sample(
                &SyncedSample {
                    frame: None,
                    utc_ns,
                    reads: vec![MatchedRead { read, utc_ns }],
                },
                &mut out,
            );
        }
        task.finish(&mut out);
        let c = task.counters();
        assert_eq!(c.pose_source, "vo");
        assert_eq!((c.frames, c.frames_without_image, c.vo_tracked), (3, 1, 0));
        assert_eq!(c.vo_lost.get("too_few_features"), Some(&1), "{c:?}");
        assert_eq!(c.vo_lost.get("bad_image"), Some(&1), "{c:?}");
        assert_eq!(c.reads, 100);
        assert_eq!(c.reads_used, 0);
        assert_eq!(c.reads_skipped.get("pose_missing"), Some(&100), "{c:?}");
        assert!(out.is_empty(), "{out:?}");
        assert_eq!(c.vo_anchor_utc_ns, None);
        // What `status` gets: lost after the last frame, no map, two frames lost.
        let vo = c.vo_health().expect("a VO task reports its VO");
        assert_eq!(
            (vo.state, vo.maps, vo.tracked, vo.lost),
            (crate::results::VoState::Lost, 0, 0, 2)
        );
    }
}
