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

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use crate::config::{FocusCalibration, FocusParams, Task as TaskConfig, TaskSpec};
use crate::fusion::focus::calibration::{AntennaFile, AntennaFileError};
use crate::fusion::focus::observation::{AntennaPair, Proposal, TagObservation};
use crate::fusion::focus::offsets::{OffsetTableError, PhaseOffsetTable};
use crate::fusion::focus::tracker::{
    Decision, FocusCounters, FocusError, FocusParams as TrackerParams, FocusSetup, FocusTracker,
};
use crate::model::{Epc, TagRead, Timestamp};
use crate::results::{Identity, PixelBox, TaskId, TaskResult, Trajectory, TrajectoryPoint};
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
        chain_samples: p.chain_samples as usize,
    }
}

/// Frames and proposals skipped, cumulative (beside the tracker's own [`FocusCounters`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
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
    // Scratch, reused per frame.
    by_epc: BTreeMap<Epc, Vec<TagRead>>,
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
        Ok(Self {
            id,
            foreground: Foreground::new(ForegroundParams::default())?,
            proposer: Proposer::new(proposal_params(&params))?,
            tracker,
            params,
            config,
            setup,
            counters: FocusTaskCounters::default(),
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
    /// [`Trajectory`] into `out` for every decision.
    pub fn decide(&mut self, t: Timestamp, inputs: &FrameInputs, out: &mut Vec<TaskResult>) {
        for d in self.tracker.push_frame(t, &inputs.proposals, &inputs.tags) {
            self.publish(&d, out);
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
        self.counters.tracker = self.tracker.counters();
        if let Ok(mut s) = self.shared.lock() {
            *s = self.counters;
        }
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
