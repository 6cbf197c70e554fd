//! The `focus` task actor: RF-Focus (thesis ch. 3) on the synced stream. Per frame:
//! GMM foreground (MOG2, Sec. 3.4.1) → Edge Boxes proposals on the foreground, top K by
//! objectness → each box's centroid back-projected onto the belt plane lifted to the tags'
//! height (Sec. 3.4.2) → a world point; per tag, the two antennas' reads the sync actor matched
//! to the frame (Eq. 3.37) → [`FocusTracker`] (Eq. 3.6, 3.38–3.41) → an [`Identity`] and a
//! [`Trajectory`] for every decision, published as they become available.
//!
//! This file is glue only: the vision lives in [`crate::vision`], the math in
//! [`crate::fusion::focus`]. What can go wrong per frame (a frame without pixels, an OpenCV
//! failure, a centroid whose ray misses the plane) is skipped and counted in
//! [`FocusTaskCounters`]; what can go wrong at start (a missing or malformed calibration file,
//! antennas not in the file, parameters out of range) is a [`FocusTaskError`] before the graph
//! starts. Nothing here publishes a NaN: the tracker never yields one, and boxes and world
//! points are checked before they are handed on.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use crate::config::{FocusCalibration, FocusParams, Task as TaskConfig, TaskSpec};
use crate::fusion::focus::calibration::self_calibration::{
    PhaseSample, SelfCalError, SelfCalParams, SelfCalReport, SelfCalState, SelfCalibration,
};
use crate::fusion::focus::calibration::{AntennaFile, AntennaFileError};
use crate::fusion::focus::events::{DecisionPoint, PassEvent, RoiEventParams, RoiEvents};
use crate::fusion::focus::observation::{Antenna, AntennaPair, Proposal, TagObservation};
use crate::fusion::focus::offsets::{OffsetTableError, PhaseOffsetTable};
use crate::fusion::focus::tracker::{
    Decision, FocusCounters, FocusError, FocusParams as TrackerParams, FocusSetup, FocusTracker,
};
use crate::model::{Epc, TagRead, Timestamp};
use crate::results::{
    Identity, PixelBox, RoiEvent, SelfCalibrationHealth, TaskId, TaskResult, Trajectory,
    TrajectoryPoint,
};
use crate::sync::SyncedSample;
use crate::vision::calibrate::{BeltCalibration, CalibrationError, CameraCalibration};
use crate::vision::foreground::{Foreground, ForegroundParams};
use crate::vision::plane::{pixel_to_plane, CameraIntrinsics, PlanePose};
use crate::vision::proposals::{ProposalParams, Proposer};
use crate::vision::VisionError;

use super::task::Task;

/// Why a `focus` task cannot start.
#[derive(Debug, thiserror::Error)]
pub enum FocusTaskError {
    /// The task is not a `focus` task.
    #[error("task `{0}` is not a focus task")]
    NotFocus(String),
    /// A camera or belt-plane file is missing or wrong.
    #[error("calibration: {0}")]
    Camera(#[from] CalibrationError),
    /// The antenna file is missing or wrong.
    #[error("calibration: {0}")]
    Antennas(#[from] AntennaFileError),
    /// The antenna file lacks one of the task's antennas, or their geometry is unusable.
    #[error("calibration {}: {why}", path.display())]
    AntennaPair {
        /// The antenna file.
        path: PathBuf,
        /// What is wrong.
        why: String,
    },
    /// The phase-offset table is missing or wrong.
    #[error("calibration: {0}")]
    Offsets(#[from] OffsetTableError),
    /// The camera file and the belt-plane file disagree on the image size.
    #[error(
        "calibration: {} is for {}x{} images, {} for {}x{}",
        camera.display(), cw, ch, belt.display(), bw, bh
    )]
    SizeMismatch {
        /// The camera file.
        camera: PathBuf,
        /// Its image size.
        cw: u32,
        /// Its image size.
        ch: u32,
        /// The belt-plane file.
        belt: PathBuf,
        /// Its image size.
        bw: u32,
        /// Its image size.
        bh: u32,
    },
    /// The tracker refuses the parameters or the calibration.
    #[error("{0}")]
    Tracker(#[from] FocusError),
    /// The vision side refuses its parameters.
    #[error("vision: {0}")]
    Vision(#[from] VisionError),
    /// The self-calibration refuses its parameters or the antennas.
    #[error("{0}")]
    SelfCalibration(#[from] SelfCalError),
}

/// Everything a `focus` task is built from, loaded and checked once at start.
#[derive(Debug, Clone, PartialEq)]
pub struct FocusSetupFiles {
    /// The camera (from the camera file).
    pub intrinsics: CameraIntrinsics,
    /// The belt plane's pose in the camera frame (from the belt-plane file).
    pub plane: PlanePose,
    /// The task's two antennas, positions in the belt frame (from the antenna file).
    pub antennas: AntennaPair,
    /// φ_h*(A, f) (from the phase-offset file).
    pub offsets: PhaseOffsetTable,
    /// The files marked `example = true` (made from a simulated session, not of this site's
    /// hardware): the daemon warns, in the log and on the status service, while it runs on them.
    pub example_files: Vec<PathBuf>,
}

impl FocusSetupFiles {
    /// Loads the four files of a focus task for its antennas `ports` (two, the config checks).
    ///
    /// # Errors
    /// [`FocusTaskError`] naming the file and what is wrong with it.
    pub fn load(cal: &FocusCalibration, ports: &[u16]) -> Result<Self, FocusTaskError> {
        let camera = CameraCalibration::load(&cal.camera)?;
        let belt = BeltCalibration::load(&cal.belt_plane)?;
        let (ci, bi) = (camera.intrinsics, belt.intrinsics);
        if (ci.width, ci.height) != (bi.width, bi.height) {
            return Err(FocusTaskError::SizeMismatch {
                camera: cal.camera.clone(),
                cw: ci.width,
                ch: ci.height,
                belt: cal.belt_plane.clone(),
                bw: bi.width,
                bh: bi.height,
            });
        }
        if ci != bi {
            tracing::warn!(
                camera = %cal.camera.display(),
                belt = %cal.belt_plane.display(),
                "the belt-plane calibration was made with other intrinsics than the camera file's; \
                 using the camera file's"
            );
        }
        let file = AntennaFile::load(&cal.antennas)?;
        let pair_err = |why: String| FocusTaskError::AntennaPair {
            path: cal.antennas.clone(),
            why,
        };
        if file.frame != crate::fusion::focus::calibration::antenna_file::ANTENNA_FILE_FRAME {
            return Err(pair_err(format!(
                "positions in the {:?} frame; a focus task needs them in the belt frame",
                file.frame
            )));
        }
        let (first, second) = match ports {
            [a, b] => (*a, *b),
            _ => {
                return Err(pair_err(format!(
                    "a focus task needs two antennas, got {ports:?}"
                )))
            }
        };
        let antennas = file.pair(first, second).map_err(pair_err)?;
        let offsets = PhaseOffsetTable::load(&cal.phase_offsets)?;
        let example_files = [
            (camera.example(), &cal.camera),
            (belt.example(), &cal.belt_plane),
            (file.example(), &cal.antennas),
            (offsets.example(), &cal.phase_offsets),
        ]
        .into_iter()
        .filter(|(example, _)| *example)
        .map(|(_, p)| p.clone())
        .collect();
        Ok(Self {
            intrinsics: ci,
            plane: belt.plane,
            antennas,
            offsets,
            example_files,
        })
    }
}

/// What the vision side is asked to do, from the task's parameters.
fn proposal_params(p: &FocusParams) -> ProposalParams {
    ProposalParams {
        top_k: p.top_k as usize,
        ..ProposalParams::default()
    }
}

/// The tracker's parameters from the task's (`forget_after_s` to ns, saturating).
pub fn tracker_params(p: &FocusParams) -> TrackerParams {
    TrackerParams {
        samples: p.samples_n as usize,
        reach_m: p.reach_bound_m,
        max_speed_mps: p.max_speed_mps,
        roi_threshold: p.delta_roi,
        forget_after_ns: (p.forget_after_s * 1e9).min(i64::MAX as f64) as i64,
        max_tags: p.max_tags as usize,
        roi_m: p.roi_m,
        roi_rule: p.roi_rule,
        proposals_in_roi: p.proposals_in_roi,
        snap_output_box: p.snap_output_box,
        chain_samples: p.chain_samples as usize,
        coherence: crate::fusion::focus::coherence::CoherenceModel {
            per_antenna: p.coherence_per_antenna,
            run_samples: p.coherence_run_samples as usize,
        },
    }
}

/// Frames and proposals skipped, cumulative (beside the tracker's own [`FocusCounters`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct FocusTaskCounters {
    /// Samples received.
    pub samples: u64,
    /// Samples whose frame had no pixels (replay without video): nothing to see, skipped.
    pub frames_without_image: u64,
    /// Frames the vision side failed on (OpenCV error, wrong size): skipped.
    pub vision_errors: u64,
    /// Proposals whose centroid did not map onto the belt plane: dropped.
    pub unmappable_proposals: u64,
    /// Proposals handed to the tracker.
    pub proposals: u64,
    /// The tracker's counters.
    pub tracker: FocusCounters,
    /// The self-calibration's state, `None` when it is off.
    pub self_calibration: Option<SelfCalibrationHealth>,
}

/// A shared view of a focus task's counters (for status, evaluation and tests).
pub type SharedFocusCounters = Arc<Mutex<FocusTaskCounters>>;

/// What the vision side makes of one frame for the tracker ([`FocusTask::frame_inputs`]).
#[derive(Debug, Clone, PartialEq)]
pub struct FrameInputs {
    /// The frame's proposals inside `roi_m`, each with its belt-plane point, best first.
    pub proposals: Vec<Proposal>,
    /// One observation per EPC read at the frame (both antennas' matched reads, Eq. 3.37).
    pub tags: Vec<TagObservation>,
}

/// The `focus` task (module documentation).
pub struct FocusTask {
    id: TaskId,
    config: TaskConfig,
    params: FocusParams,
    setup: FocusSetupFiles,
    foreground: Foreground,
    proposer: Proposer,
    tracker: FocusTracker,
    counters: FocusTaskCounters,
    shared: SharedFocusCounters,
    self_cal: Option<SelfCalRunner>,
    /// The counts of trackers replaced by the self-calibration.
    tracker_before: FocusCounters,
    /// Once-per-pass ROI events from the decisions.
    events: RoiEvents,
    // Scratch, reused per frame.
    by_epc: BTreeMap<Epc, Vec<TagRead>>,
}

/// The self-calibration beside the tracker: decisions in, a better calibration out now and
/// then (the math is [`SelfCalibration`]'s).
struct SelfCalRunner {
    cal: SelfCalibration,
    min_score: f64,
    interval_ns: i64,
    file: Option<PathBuf>,
    next_update: Option<Timestamp>,
    /// Per EPC, the newest trajectory step already given to the self-calibration.
    last_used: HashMap<Epc, Timestamp>,
    health: SelfCalibrationHealth,
    scratch: Vec<PhaseSample>,
}

impl SelfCalRunner {
    fn new(params: &FocusParams, antennas: &AntennaPair) -> Result<Option<Self>, SelfCalError> {
        if !params.self_calibration {
            return Ok(None);
        }
        let cal = SelfCalibration::new(
            SelfCalParams {
                refine_antennas: params.self_calibration_antennas,
                ..SelfCalParams::default()
            },
            &[
                (antennas.first.port, antennas.first.position),
                (antennas.second.port, antennas.second.position),
            ],
        )?;
        Ok(Some(Self {
            cal,
            min_score: params.self_calibration_min_score,
            interval_ns: (params.self_calibration_interval_s * 1e9) as i64,
            file: params.self_calibration_file.clone(),
            next_update: None,
            last_used: HashMap::new(),
            health: SelfCalibrationHealth {
                state: SelfCalState::Collecting,
                ..SelfCalibrationHealth::default()
            },
            scratch: Vec::new(),
        }))
    }

    /// Offers a decision's trajectory: when its score is at least `min_score`, its steps with
    /// a proposal become samples (both antennas, the proposal's world point); the whole
    /// trajectory is tested, the steps not given before are added.
    fn offer(&mut self, d: &Decision, pair: &AntennaPair, max_tags: usize) {
        if d.score < self.min_score {
            return;
        }
        let since = self.last_used.get(&d.epc).copied().unwrap_or(i64::MIN);
        self.scratch.clear();
        let mut first_new = None;
        for step in &d.trajectory {
            let Some(p) = step.proposal else { continue };
            if step.t > since && first_new.is_none() {
                first_new = Some(self.scratch.len());
            }
            for (a, s) in [pair.first, pair.second].iter().zip(step.sample.antennas) {
                self.scratch.push(PhaseSample {
                    antenna: a.port,
                    channel: s.channel,
                    frequency_hz: s.frequency_hz,
                    phase_rad: s.phase_rad,
                    tag_m: p.world,
                });
            }
        }
        let Some(first_new) = first_new else { return };
        if self.cal.add_trajectory(&self.scratch, first_new) {
            if let Some(t) = d.trajectory.iter().map(|s| s.t).max() {
                if self.last_used.len() > 4 * max_tags.max(1) {
                    self.last_used.clear();
                }
                self.last_used.insert(d.epc, t);
            }
        }
    }

    /// Re-estimates when the interval has passed (stream time `t`); returns the report.
    fn maybe_update(
        &mut self,
        t: Timestamp,
        offsets: &PhaseOffsetTable,
        pair: &AntennaPair,
    ) -> Option<SelfCalReport> {
        let next = *self
            .next_update
            .get_or_insert(t.saturating_add(self.interval_ns));
        if t < next {
            return None;
        }
        self.next_update = Some(t.saturating_add(self.interval_ns));
        let loaded: BTreeMap<u16, nalgebra::Point3<f64>> = [pair.first, pair.second]
            .iter()
            .map(|a| (a.port, a.position))
            .collect();
        let before = self.health.state;
        let r = self.cal.update(offsets, &loaded);
        let (used, refused) = self.cal.trajectories();
        self.health = SelfCalibrationHealth {
            state: r.state,
            channels_ready: u16::try_from(r.channels_ready).unwrap_or(u16::MAX),
            channels: u16::try_from(r.channels).unwrap_or(u16::MAX),
            samples: r.samples as u64,
            residual_rms_rad: r.residual_rms_rad,
            loaded_residual_rms_rad: r.loaded_residual_rms_rad,
            applied: self.health.applied,
        };
        tracing::debug!(
            state = r.state.name(),
            channels_ready = r.channels_ready,
            channels = r.channels,
            samples = r.samples,
            residual_rad = r.residual_rms_rad,
            loaded_residual_rad = r.loaded_residual_rms_rad,
            max_change_rad = r.max_change_rad,
            trajectories_used = used,
            trajectories_refused = refused,
            antennas = ?r.antennas,
            "self-calibration update"
        );
        if r.state != before {
            let msg = "self-calibration state changed";
            match r.state {
                SelfCalState::Drifting | SelfCalState::NotConverging => tracing::warn!(
                    state = r.state.name(),
                    max_change_rad = r.max_change_rad,
                    residual_rad = r.residual_rms_rad,
                    channels_ready = r.channels_ready,
                    channels = r.channels,
                    "{msg}: the calibration in use is kept"
                ),
                _ => tracing::info!(
                    state = r.state.name(),
                    residual_rad = r.residual_rms_rad,
                    loaded_residual_rad = r.loaded_residual_rms_rad,
                    channels_ready = r.channels_ready,
                    channels = r.channels,
                    trajectories_used = used,
                    trajectories_refused = refused,
                    "{msg}"
                ),
            }
        }
        Some(r)
    }
}

/// The file header of a self-calibrated offset table: how it was made.
fn self_calibration_header(
    task: &str,
    t: Timestamp,
    r: &SelfCalReport,
    antennas: &[(u16, nalgebra::Point3<f64>)],
) -> String {
    let mut h = format!(
        "# Hardware phase offsets (thesis Eq. 3.34-3.35, mod pi) estimated by tagsight's\n\
         # self-calibration from conveyor traffic (ours: src/fusion/focus/calibration/\n\
         # self_calibration.rs), task `{task}`, at stream time {t} ns since the Unix epoch,\n\
         # from {} matched samples on {} of {} (antenna, channel); robust residual {:.4} rad\n\
         # (the calibration it replaced: {:.4} rad).\n\
         # Antenna positions the offsets were estimated with (the antenna file's frame, m):\n",
        r.samples, r.channels_ready, r.channels, r.residual_rms_rad, r.loaded_residual_rms_rad
    );
    for (port, p) in antennas {
        h.push_str(&format!(
            "#   port {port}: [{:.4}, {:.4}, {:.4}]\n",
            p.x, p.y, p.z
        ));
    }
    h
}

/// Writes `text` to `path` atomically: a temporary file in the same directory, synced, then
/// renamed over it.
fn write_atomically(path: &Path, text: &str) -> std::io::Result<()> {
    use std::io::Write;
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
    let name = path
        .file_name()
        .ok_or_else(|| std::io::Error::other("no file name"))?;
    let tmp = dir
        .unwrap_or(Path::new("."))
        .join(format!(".{}.tmp", name.to_string_lossy()));
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)
}

impl std::fmt::Debug for FocusTask {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FocusTask")
            .field("id", &self.id)
            .field("params", &self.params)
            .field("counters", &self.counters)
            .finish()
    }
}

impl FocusTask {
    /// Builds the task `config` (a `focus` task) with id `id` from already loaded calibration.
    ///
    /// # Errors
    /// [`FocusTaskError`] when the parameters or calibration are unusable.
    pub fn new(
        id: TaskId,
        config: TaskConfig,
        setup: FocusSetupFiles,
        shared: SharedFocusCounters,
    ) -> Result<Self, FocusTaskError> {
        let TaskSpec::Focus { params, .. } = &config.spec else {
            return Err(FocusTaskError::NotFocus(config.name.clone()));
        };
        let params = params.clone();
        let tracker = FocusTracker::new(FocusSetup {
            params: tracker_params(&params),
            antennas: setup.antennas,
            offsets: setup.offsets.clone(),
            method: params.method,
        })?;
        let self_cal = SelfCalRunner::new(&params, &setup.antennas)?;
        let self_cal_health = self_cal.as_ref().map(|s| s.health);
        Ok(Self {
            id,
            self_cal,
            tracker_before: FocusCounters::default(),
            events: RoiEvents::new(RoiEventParams::default()),
            foreground: Foreground::new(ForegroundParams::default())?,
            proposer: Proposer::new(proposal_params(&params))?,
            tracker,
            params,
            config,
            setup,
            counters: FocusTaskCounters {
                self_calibration: self_cal_health,
                ..FocusTaskCounters::default()
            },
            shared,
            by_epc: BTreeMap::new(),
        })
    }

    /// The counters so far.
    pub fn counters(&self) -> FocusTaskCounters {
        self.counters
    }

    /// This frame's proposals with their world points (Sec. 3.4.1–3.4.2), or `None` when the
    /// frame cannot be looked at (counted).
    fn proposals(&mut self, sample: &SyncedSample) -> Option<Vec<Proposal>> {
        let Some(image) = sample.frame.as_ref().and_then(|f| f.image.as_ref()) else {
            self.counters.frames_without_image += 1;
            return None;
        };
        let what = sample
            .frame
            .as_ref()
            .map_or_else(|| "frame".to_owned(), |f| format!("frame {}", f.index));
        let boxes = self
            .foreground
            .apply(image, &what)
            .and_then(|fg| self.proposer.in_foreground(image, &fg, &what));
        let boxes = match boxes {
            Ok(b) => b,
            Err(e) => {
                self.counters.vision_errors += 1;
                tracing::debug!(error = %e, "frame skipped");
                return None;
            }
        };
        let mut out = Vec::with_capacity(boxes.len());
        for b in boxes {
            let centre = b.bbox.centre();
            match pixel_to_plane(
                &self.setup.intrinsics,
                &self.setup.plane,
                centre,
                self.params.object_height_m,
            ) {
                Ok(p) => out.push(Proposal {
                    bbox: result_box(&b.bbox),
                    world: p.plane_m.into(),
                }),
                Err(_) => self.counters.unmappable_proposals += 1,
            }
        }
        self.counters.proposals += out.len() as u64;
        Some(out)
    }

    /// The frame's reads, one observation per EPC (the sync actor matched at most one read per
    /// EPC and antenna, Eq. 3.37).
    fn observations(&mut self, sample: &SyncedSample) -> Vec<TagObservation> {
        for v in self.by_epc.values_mut() {
            v.clear();
        }
        for m in &sample.reads {
            self.by_epc.entry(m.read.epc).or_default().push(m.read);
        }
        let pair = self.setup.antennas;
        let obs = self
            .by_epc
            .iter()
            .filter(|(_, reads)| !reads.is_empty())
            .map(|(epc, reads)| TagObservation::from_reads(*epc, reads, &pair))
            .collect();
        // Keep the map from growing with every EPC ever seen.
        if self.by_epc.len() > 4 * self.tracker.params().max_tags.max(1) {
            self.by_epc.clear();
        }
        obs
    }

    /// The first half of [`Task::on_sample`], the vision side: the frame through the foreground
    /// model and Edge Boxes, the proposals' centroids onto the belt plane, and the frame's
    /// reads grouped into one observation per EPC. `None` when the frame cannot be looked at
    /// (no pixels, a vision error: counted). Every frame must come through here, even one
    /// without reads: MOG2 learns the background from all of them.
    ///
    /// `on_sample` is `frame_inputs` then [`decide`](Self::decide); the two are public so
    /// that the per-frame cost of each can be measured apart (`benches/focus_task.rs`).
    pub fn frame_inputs(&mut self, sample: &SyncedSample) -> Option<FrameInputs> {
        let proposals = self.proposals(sample)?;
        let tags = self.observations(sample);
        Some(FrameInputs { proposals, tags })
    }

    /// The second half of [`Task::on_sample`], the fusion side: the frame at `t` with its
    /// `inputs` into the [`FocusTracker`] (Eq. 3.6, 3.38–3.41), an [`Identity`] and a
    /// [`Trajectory`] into `out` for every decision, and the ROI events they make
    /// ([`crate::fusion::focus::events`]).
    pub fn decide(&mut self, t: Timestamp, inputs: &FrameInputs, out: &mut Vec<TaskResult>) {
        let max_tags = self.tracker.params().max_tags;
        let mut passed = Vec::new();
        for d in self.tracker.push_frame(t, &inputs.proposals, &inputs.tags) {
            self.publish(&d, out);
            let position_m = d
                .latest()
                .and_then(|s| s.proposal)
                .map(|p| [p.world.x, p.world.y, p.world.z]);
            self.events.on_decision(
                &DecisionPoint {
                    epc: d.epc,
                    t: d.t,
                    in_roi: d.in_roi,
                    score: d.score,
                    position_m,
                },
                &mut passed,
            );
            if let Some(sc) = &mut self.self_cal {
                sc.offer(&d, &self.setup.antennas, max_tags);
            }
        }
        self.publish_events(&passed, out);
        self.self_calibrate(t);
    }

    fn publish_events(&self, events: &[PassEvent], out: &mut Vec<TaskResult>) {
        out.extend(events.iter().map(|e| {
            TaskResult::RoiEvent(RoiEvent {
                task: self.id,
                utc_ns: e.utc_ns,
                epc: e.epc,
                kind: e.kind,
                pass: e.pass,
                position_m: e.position_m,
                confidence: e.confidence,
                decisions: e.decisions,
            })
        }));
    }

    /// The self-calibration's turn (when on and its interval has passed): a converged
    /// estimate that fits the traffic better than the calibration in use replaces it (a new
    /// tracker: its tracks restart) and is written to `self_calibration_file`.
    fn self_calibrate(&mut self, t: Timestamp) {
        let Some(sc) = &mut self.self_cal else { return };
        let Some(report) = sc.maybe_update(t, &self.setup.offsets, &self.setup.antennas) else {
            return;
        };
        self.counters.self_calibration = Some(sc.health);
        let Some((table, positions)) = report.candidate.clone() else {
            return;
        };
        let mut pair = self.setup.antennas;
        for a in [&mut pair.first, &mut pair.second] {
            if let Some((_, p)) = positions.iter().find(|(port, _)| *port == a.port) {
                *a = Antenna {
                    port: a.port,
                    position: *p,
                };
            }
        }
        let tracker = match FocusTracker::new(FocusSetup {
            params: *self.tracker.params(),
            antennas: pair,
            offsets: table.clone(),
            method: self.params.method,
        }) {
            Ok(t) => t,
            Err(e) => {
                tracing::warn!(error = %e, "self-calibration estimate refused by the tracker; the calibration in use is kept");
                return;
            }
        };
        // The old tracker's counters carry on in the status.
        let old_counters = self.tracker.counters();
        self.tracker = tracker;
        self.tracker_before = self.tracker_before.plus(&old_counters);
        self.setup.offsets = table;
        self.setup.antennas = pair;
        sc.health.applied += 1;
        self.counters.self_calibration = Some(sc.health);
        tracing::info!(
            residual_rad = report.residual_rms_rad,
            replaced_residual_rad = report.loaded_residual_rms_rad,
            port_1 = ?pair.first.position,
            port_2 = ?pair.second.position,
            "self-calibration: the new estimate is in use"
        );
        if let Some(path) = &sc.file {
            let header = self_calibration_header(&self.config.name, t, &report, &positions);
            let written = self
                .setup
                .offsets
                .to_toml_string()
                .map_err(|e| std::io::Error::other(e.to_string()))
                .and_then(|body| write_atomically(path, &format!("{header}{body}")));
            match written {
                Ok(()) => tracing::info!(file = %path.display(), "self-calibration written"),
                Err(e) => {
                    tracing::warn!(file = %path.display(), error = %e, "self-calibration could not be written; it is in use but not saved")
                }
            }
        }
    }

    fn publish(&self, d: &Decision, out: &mut Vec<TaskResult>) {
        let bbox = d
            .latest()
            .and_then(|s| s.proposal)
            .map(|p| p.bbox)
            .unwrap_or_default();
        out.push(TaskResult::Identity(Identity {
            task: self.id,
            utc_ns: d.t,
            epc: d.epc,
            in_roi: d.in_roi,
            score: d.score,
            bbox,
        }));
        let points: Vec<TrajectoryPoint> = d
            .trajectory
            .iter()
            .filter_map(|s| {
                s.proposal.map(|p| TrajectoryPoint {
                    utc_ns: s.t,
                    position_m: [p.world.x, p.world.y, p.world.z],
                    bbox: p.bbox,
                })
            })
            .collect();
        if !points.is_empty() {
            out.push(TaskResult::Trajectory(Trajectory {
                task: self.id,
                utc_ns: d.t,
                epc: d.epc,
                points,
            }));
        }
    }
}

/// A vision box (corners, f64) as a result box (origin and size, f32).
fn result_box(b: &crate::vision::PixelBox) -> PixelBox {
    PixelBox {
        x: b.x0 as f32,
        y: b.y0 as f32,
        w: b.width() as f32,
        h: b.height() as f32,
    }
}

impl Task for FocusTask {
    fn on_sample(&mut self, sample: &SyncedSample, out: &mut Vec<TaskResult>) {
        self.counters.samples += 1;
        if let Some(inputs) = self.frame_inputs(sample) {
            self.decide(sample.utc_ns, &inputs, out);
        }
        let mut ended = Vec::new();
        self.events.on_time(sample.utc_ns, &mut ended);
        self.publish_events(&ended, out);
        self.counters.tracker = self.tracker_before.plus(&self.tracker.counters());
        if let Ok(mut s) = self.shared.lock() {
            *s = self.counters;
        }
    }

    fn finish(&mut self, out: &mut Vec<TaskResult>) {
        let mut ended = Vec::new();
        self.events.finish(&mut ended);
        self.publish_events(&ended, out);
    }

    fn reload(&mut self, new: &TaskConfig) -> Result<(), String> {
        let TaskSpec::Focus {
            params,
            calibration,
        } = &new.spec
        else {
            return Err("the task is no longer a focus task".into());
        };
        let TaskSpec::Focus {
            calibration: old_cal,
            ..
        } = &self.config.spec
        else {
            return Err("not a focus task".into());
        };
        if new.epcs != self.config.epcs
            || new.antennas != self.config.antennas
            || params.same_channel != self.params.same_channel
        {
            return Err(
                "epcs, antennas and same_channel shape the sync actor's subscription; they take \
                 effect at the next start"
                    .into(),
            );
        }
        if calibration != old_cal {
            return Err("calibration files take effect at the next start".into());
        }
        let self_cal_keys = |p: &FocusParams| {
            (
                p.self_calibration,
                p.self_calibration_min_score,
                p.self_calibration_interval_s,
                p.self_calibration_antennas,
                p.self_calibration_file.clone(),
            )
        };
        if self_cal_keys(params) != self_cal_keys(&self.params) {
            return Err("self_calibration keys take effect at the next start".into());
        }
        if params.method != self.params.method
            || params.samples_n != self.params.samples_n
            || params.top_k != self.params.top_k
        {
            // The tracker's windows and scores would be inconsistent: start it afresh.
            let tracker = FocusTracker::new(FocusSetup {
                params: tracker_params(params),
                antennas: self.setup.antennas,
                offsets: self.setup.offsets.clone(),
                method: params.method,
            })
            .map_err(|e| e.to_string())?;
            let proposer = Proposer::new(proposal_params(params)).map_err(|e| e.to_string())?;
            self.tracker = tracker;
            self.proposer = proposer;
        } else {
            self.tracker
                .set_params(tracker_params(params))
                .map_err(|e| e.to_string())?;
        }
        self.params = params.clone();
        self.config = new.clone();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::model::Frame;
    use std::path::Path;

    fn demo() -> Config {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/demo.toml");
        Config::load(path).unwrap()
    }

    fn focus_of(cfg: &Config) -> (&TaskConfig, &FocusCalibration) {
        let t = cfg
            .tasks
            .iter()
            .find(|t| matches!(t.spec, TaskSpec::Focus { .. }))
            .unwrap();
        let TaskSpec::Focus { calibration, .. } = &t.spec else {
            unreachable!()
        };
        (t, calibration)
    }

    #[test]
    fn the_shipped_calibration_loads_and_problems_name_the_file() {
        let cfg = demo();
        let (_, cal) = focus_of(&cfg);
        let files = FocusSetupFiles::load(cal, &[1, 2]).unwrap();
        assert_eq!(files.intrinsics.width, 640);
        assert_eq!(files.antennas.second.port, 2);
        assert!(files.offsets.has_antenna(1) && files.offsets.has_antenna(2));

        let e = FocusSetupFiles::load(cal, &[1, 3]).unwrap_err().to_string();
        assert!(e.contains("port 3") && e.contains("antennas.toml"), "{e}");
        let e = FocusSetupFiles::load(cal, &[1]).unwrap_err().to_string();
        assert!(e.contains("two antennas"), "{e}");

        // A belt-plane file made for another image size.
        let dir = tempfile::tempdir().unwrap();
        let belt = std::fs::read_to_string(&cal.belt_plane)
            .unwrap()
            .replace("width = 640", "width = 1280");
        let path = dir.path().join("belt.toml");
        std::fs::write(&path, belt).unwrap();
        let mut other = cal.clone();
        other.belt_plane = path;
        let e = FocusSetupFiles::load(&other, &[1, 2])
            .unwrap_err()
            .to_string();
        assert!(e.contains("640x480") && e.contains("1280x480"), "{e}");

        // A phase table that is not one.
        let path = dir.path().join("phase.toml");
        std::fs::write(&path, "format = 1\n[[offset]]\nantenna = 1\n").unwrap();
        let mut other = cal.clone();
        other.phase_offsets = path;
        let e = FocusSetupFiles::load(&other, &[1, 2])
            .unwrap_err()
            .to_string();
        assert!(e.contains("phase.toml"), "{e}");
    }

    #[test]
    fn frames_without_pixels_or_of_the_wrong_size_are_counted_never_fatal() {
        let cfg = demo();
        let (t, cal) = focus_of(&cfg);
        let files = FocusSetupFiles::load(cal, &t.antennas).unwrap();
        let shared = SharedFocusCounters::default();
        let mut task = FocusTask::new(t.id, t.clone(), files, shared.clone()).unwrap();
        let mut out = Vec::new();
        let frame = |image| SyncedSample {
            frame: Some(Arc::new(Frame {
                index: 0,
                utc_ns: 1,
                image,
            })),
            utc_ns: 1,
            reads: Vec::new(),
        };
        task.on_sample(&frame(None), &mut out);
        let tiny = opencv::core::Mat::new_rows_cols_with_default(
            4,
            4,
            opencv::core::CV_8UC3,
            opencv::core::Scalar::all(0.0),
        )
        .unwrap();
        task.on_sample(&frame(Some(tiny.clone())), &mut out);
        // A 16-bit image is not one the vision side takes.
        let deep = opencv::core::Mat::new_rows_cols_with_default(
            48,
            64,
            opencv::core::CV_16UC1,
            opencv::core::Scalar::all(0.0),
        )
        .unwrap();
        task.on_sample(&frame(Some(deep)), &mut out);
        assert!(out.is_empty());
        let c = *shared.lock().unwrap();
        assert_eq!(c.samples, 3);
        assert_eq!(c.frames_without_image, 1);
        assert_eq!(c.vision_errors + c.tracker.frames, 2, "{c:?}");
        assert!(c.vision_errors >= 1, "{c:?}");
    }

    /// The actor's self-calibration wiring on hand-made frames (no vision): boxes crossing
    /// under the two antennas on two lanes, the reader hopping every 2 s over 16 channels,
    /// the loaded offsets wrong by up to π/2 per channel: within simulated minutes the task
    /// puts a converged estimate in use, writes it atomically with its header, and reports
    /// it in its counters (what `status` publishes).
    #[test]
    fn a_wrong_offset_start_self_calibrates_from_traffic() {
        use crate::fusion::focus::observation::AntennaPhase;
        use crate::fusion::focus::phase::{round_trip_phase, wrap_half_pi};
        use crate::fusion::focus::OffsetEntry;
        use nalgebra::Point3;
        use std::f64::consts::{PI, TAU};

        let cfg = demo();
        let (t, cal) = focus_of(&cfg);
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("phase_offsets.self.toml");
        let mut task_cfg = t.clone();
        if let TaskSpec::Focus { params, .. } = &mut task_cfg.spec {
            params.self_calibration = true;
            params.self_calibration_file = Some(out.clone());
            params.self_calibration_antennas = false;
            params.roi_m = None;
        }
        let mut files = FocusSetupFiles::load(cal, &t.antennas).unwrap();
        files.antennas.first.position = Point3::new(-0.175, 0.0, -1.8);
        files.antennas.second.position = Point3::new(0.175, 0.0, -1.8);
        let freq = |ch: u16| 920.625e6 + 250e3 * f64::from(ch - 1);
        let truth = |port: u16, ch: u16| {
            let (tau, c) = if port == 1 {
                (51e-9, 0.7)
            } else {
                (49e-9, 2.3)
            };
            (TAU * freq(ch) * tau + c).rem_euclid(PI)
        };
        let mut wrong = PhaseOffsetTable::new();
        for port in [1u16, 2] {
            for ch in 1..=16u16 {
                // Deterministic errors spread over (−π/2, π/2).
                let e = ((f64::from(ch) * 0.37 + f64::from(port)) % 1.0 - 0.5) * PI * 0.98;
                wrong
                    .insert(OffsetEntry {
                        antenna: port,
                        channel: ch,
                        frequency_hz: freq(ch),
                        offset_rad: truth(port, ch) + e,
                    })
                    .unwrap();
            }
        }
        files.offsets = wrong.clone();
        let shared = SharedFocusCounters::default();
        let mut task = FocusTask::new(t.id, task_cfg, files, shared.clone()).unwrap();
        let pair = task.setup.antennas;
        let (dt, speed) = (33_333_333i64, 0.18);
        let mut results = Vec::new();
        let t0 = 1_700_000_000_000_000_000i64;
        for frame in 0..(30 * 150) {
            let t = t0 + frame * dt;
            let ts = frame as f64 / 30.0;
            let ch = ((frame / 60) % 16) as u16 + 1; // 2 s per channel
            let mut proposals = Vec::new();
            let mut tags = Vec::new();
            // A box every 1.5 s on alternating lanes, visible over x in [-0.5, 0.5].
            for b in 0..120i64 {
                let x = -0.5 + speed * (ts - 1.5 * b as f64);
                if !(-0.5..=0.5).contains(&x) {
                    continue;
                }
                let y = if b % 2 == 0 { -0.12 } else { 0.12 };
                let world = Point3::new(x, y, -0.1);
                proposals.push(Proposal {
                    bbox: PixelBox {
                        x: 100.0,
                        y: 100.0,
                        w: 40.0,
                        h: 20.0,
                    },
                    world,
                });
                let epc = Epc::from_hex(&format!("E28011700000020A{:08X}", b + 1)).unwrap();
                let read = |a: &Antenna| {
                    let phase =
                        round_trip_phase(freq(ch), (world - a.position).norm()) + truth(a.port, ch);
                    AntennaPhase {
                        antenna: a.port,
                        channel: ch,
                        frequency_hz: freq(ch),
                        phase_report_rad: (-phase).rem_euclid(TAU),
                        rssi_dbm: Some(-50.0),
                    }
                };
                tags.push(TagObservation {
                    epc,
                    first: Some(read(&pair.first)),
                    second: Some(read(&pair.second)),
                });
            }
            task.decide(t, &FrameInputs { proposals, tags }, &mut results);
            task.counters.tracker = task.tracker.counters();
            if task
                .counters
                .self_calibration
                .is_some_and(|c| c.applied > 0)
            {
                break;
            }
        }
        let health = task
            .counters
            .self_calibration
            .expect("self-calibration ran");
        assert!(health.applied >= 1, "{health:?}");
        assert_eq!(health.state, SelfCalState::Converged);
        assert!(health.residual_rms_rad < health.loaded_residual_rms_rad);
        // The table in use, and the one written, are the truth to 0.05 rad.
        let written = std::fs::read_to_string(&out).unwrap();
        assert!(written.starts_with("# Hardware phase offsets"), "{written}");
        assert!(written.contains("self-calibration from conveyor traffic"));
        let table = PhaseOffsetTable::from_toml_str(&written).unwrap();
        assert_eq!(table, task.setup.offsets);
        for e in table.entries() {
            let err = wrap_half_pi(e.offset_rad - truth(e.antenna, e.channel)).abs();
            assert!(err < 0.05, "{e:?}: {err}");
        }
        assert!(!dir.path().join(".phase_offsets.self.toml.tmp").exists());
        assert!(!results.is_empty());
    }

    #[test]
    fn reload_applies_thresholds_and_refuses_what_needs_a_restart() {
        let cfg = demo();
        let (t, cal) = focus_of(&cfg);
        let files = FocusSetupFiles::load(cal, &t.antennas).unwrap();
        let mut task =
            FocusTask::new(t.id, t.clone(), files, SharedFocusCounters::default()).unwrap();
        let with = |f: &dyn Fn(&mut FocusParams)| {
            let mut n = t.clone();
            if let TaskSpec::Focus { params, .. } = &mut n.spec {
                f(params);
            }
            n
        };
        task.reload(&with(&|p| p.delta_roi = 0.5)).unwrap();
        assert_eq!(task.tracker.params().roi_threshold, 0.5);
        task.reload(&with(&|p| p.samples_n = 10)).unwrap();
        assert_eq!(task.tracker.params().samples, 10);
        let e = task.reload(&with(&|p| p.same_channel = false)).unwrap_err();
        assert!(e.contains("same_channel"), "{e}");
        let mut moved = t.clone();
        moved.antennas = vec![2, 1];
        assert!(task.reload(&moved).is_err());
    }
}
