//! `[[tasks]]`: the fusion tasks the daemon runs, each with a `kind`, an optional `name`, the
//! EPCs it looks at (hex prefixes), its antennas (a subset of `reader.antennas`), the
//! calibration files its kind needs and a kind-specific `params` table, validated per kind
//! into [`Task`].
//!
//! Kinds and the thesis parameters they carry (defaults from the thesis where it gives one):
//! - `reads`: synced reads passed through; no parameters.
//! - `focus` (RF-Focus, ch. 3): δ_ROI of Eq. 3.41, N of Eq. 3.40-3.41, δ_P of Eq. 3.39, the
//!   f(A_1) = f(A_2) constraint of Eq. 3.37, the φ_m search of Eq. 3.38, proposals per frame
//!   (Sec. 3.4.1) and the tag plane's height (Sec. 3.4.2).
//! - `mvo` (RF-MVO, ch. 4): L (Sec. 4.3.1), Δα = Δβ and Δγ of the spatial power spectrum
//!   (Eq. 4.10-4.12), optional bounds on γ (Eq. 4.8-4.9), Δα_opt = Δβ_opt and μ of the DOA
//!   refinement (Eq. 4.20), and the loop count 𝕃, stopping threshold ξ and damping ρ¹ of
//!   Algorithm 1 (Eq. 4.22).
//! - `orien3d` (RF-Orien3D, ch. 5): the two-tag arrays, their spacing, ε²ρ_T^Δ and φ_T
//!   (Sec. 5.5, Table 5.1), the angle grid of the feature image (Sec. 5.3.2).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{path_string, schema_problem, Check};
use crate::model::Epc;
use crate::results::TaskId;

/// Most tasks one configuration may hold.
pub const MAX_TASKS: usize = 64;
/// Longest task name, characters.
pub const MAX_NAME_LEN: usize = 64;

/// What a task does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TaskKind {
    /// Synced reads, passed through to the publisher.
    Reads,
    /// RF-Focus (thesis ch. 3): which camera object carries which EPC, inside the ROI or not.
    Focus,
    /// RF-MVO (thesis ch. 4): 3-D positions of stationary tags from a moving antenna + camera.
    Mvo,
    /// RF-Orien3D (thesis ch. 5): orientation of objects labelled with two-tag arrays.
    Orien3d,
}

impl TaskKind {
    /// The name as written in the file.
    pub fn name(self) -> &'static str {
        match self {
            TaskKind::Reads => "reads",
            TaskKind::Focus => "focus",
            TaskKind::Mvo => "mvo",
            TaskKind::Orien3d => "orien3d",
        }
    }

    /// Whether the kind needs the `[camera]`.
    pub fn needs_camera(self) -> bool {
        matches!(self, TaskKind::Focus | TaskKind::Mvo)
    }

    /// The calibration files the kind takes: key, whether required, what it holds.
    fn calibration(self) -> &'static [(&'static str, bool, &'static str)] {
        const CAMERA: &str = "camera intrinsics: camera matrix and distortion (Sec. 3.4.2)";
        match self {
            TaskKind::Reads => &[],
            TaskKind::Focus => &[
                ("camera", true, CAMERA),
                (
                    "belt_plane",
                    true,
                    "the camera's pose relative to the plane the objects move in (Sec. 3.4.2)",
                ),
                (
                    "antennas",
                    true,
                    "antenna positions in the belt frame (Eq. 3.36)",
                ),
                (
                    "phase_offsets",
                    true,
                    "hardware phase offset per antenna port and frequency (Sec. 3.3)",
                ),
            ],
            TaskKind::Mvo => &[
                ("camera", false, CAMERA),
                (
                    "antennas",
                    false,
                    "antenna displacements from the camera and the reference antenna (Eq. 4.23)",
                ),
                (
                    "phase_offsets",
                    false,
                    "hardware phase offset per antenna port and frequency (Sec. 3.3)",
                ),
            ],
            TaskKind::Orien3d => &[
                (
                    "patterns",
                    true,
                    "the tag pair's radiation patterns and mutual terms (Sec. 5.4; \
                     tagsight pattern pair)",
                ),
                (
                    "orientation_model",
                    false,
                    "the fine-tuned orientation CNN (Sec. 5.3.2); absent: the multipath-free \
                     orientation spectrum (Sec. 5.3.1)",
                ),
                (
                    "coupling",
                    false,
                    "the tag phase shift and scaled modulation factor (Sec. 5.5; tagsight \
                     calibrate orien3d); absent: the params' values",
                ),
                (
                    "camera",
                    false,
                    "camera intrinsics (tagsight calibrate camera) for the camera's orientation \
                     labels (Sec. 5.6, tagsight label orien3d); the task itself needs no camera",
                ),
            ],
        }
    }
}

/// One `[[tasks]]` entry as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskFile {
    /// `kind`: `"reads"`, `"focus"`, `"mvo"` or `"orien3d"`. Required.
    pub kind: TaskKind,
    /// `name`: unique among the tasks, letters, digits, `-` and `_`, 1..=64 characters
    /// (default: the kind's name).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// `epcs`: hex EPC prefixes the task looks at (`["E280", "3008"]`), up to 124 digits each;
    /// empty or absent: every EPC.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub epcs: Vec<String>,
    /// `antennas`: the antenna ports the task uses, each in `reader.antennas` (absent: all of
    /// them). A `focus` task uses exactly two.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub antennas: Vec<u16>,
    /// `calibration`: files the kind needs, paths relative to the config file's directory.
    #[serde(default, skip_serializing_if = "CalibrationFile::is_empty")]
    pub calibration: CalibrationFile,
    /// `params`: the kind's parameters ([`FocusParams`], [`MvoParams`], [`Orien3dParams`];
    /// `reads` takes none). Unknown keys are errors.
    #[serde(default, skip_serializing_if = "toml::Table::is_empty")]
    pub params: toml::Table,
}

/// `tasks[i].calibration` as written: paths, relative to the config file's directory. Which
/// are required depends on the kind; a file the kind does not use is an error.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationFile {
    /// `camera`: camera intrinsics (focus: required; mvo: optional, for visual odometry;
    /// orien3d: optional, for `tagsight label orien3d`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<PathBuf>,
    /// `belt_plane`: camera pose relative to the belt plane (focus: required).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub belt_plane: Option<PathBuf>,
    /// `antennas`: antenna positions (focus: required; mvo: optional, the antenna-camera
    /// offsets visual odometry needs; a session's `poses.csv` places the antennas itself).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub antennas: Option<PathBuf>,
    /// `phase_offsets`: hardware phase offsets (focus: required; mvo: optional).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phase_offsets: Option<PathBuf>,
    /// `orientation_model`: the orientation CNN (orien3d: optional).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub orientation_model: Option<PathBuf>,
    /// `patterns`: a tag pair's radiation patterns (orien3d: required).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub patterns: Option<PathBuf>,
    /// `coupling`: φ_T and ε²ρ_T^Δ from `tagsight calibrate orien3d` (orien3d: optional).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coupling: Option<PathBuf>,
}

impl CalibrationFile {
    /// No path given.
    pub fn is_empty(&self) -> bool {
        self.entries().iter().all(|(_, p)| p.is_none())
    }

    fn entries(&self) -> [(&'static str, Option<&PathBuf>); 7] {
        [
            ("camera", self.camera.as_ref()),
            ("belt_plane", self.belt_plane.as_ref()),
            ("antennas", self.antennas.as_ref()),
            ("phase_offsets", self.phase_offsets.as_ref()),
            ("orientation_model", self.orientation_model.as_ref()),
            ("patterns", self.patterns.as_ref()),
            ("coupling", self.coupling.as_ref()),
        ]
    }
}

/// `params` of a `focus` task (RF-Focus, thesis ch. 3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FocusParams {
    /// `method`: the matching score: `rf-focus` (Eq. 3.38), or one of the thesis' baselines
    /// (Sec. 3.5.4) `tagvision`, `tellme`, `rssi-diff` (Eq. 3.42) (default `rf-focus`).
    pub method: crate::fusion::focus::Method,
    /// `delta_roi`: δ_ROI of Eq. 3.41, the average matching score above which a tag is inside
    /// the ROI, 0..=1 (default 0.95: assumed; RF-Focus' Γ spans 0.707-1, see
    /// docs/ARCHITECTURE.md; set it from the ROC of `tagsight eval`, as the thesis does from
    /// Fig. 3.18).
    pub delta_roi: f64,
    /// `samples_n`: N of Eq. 3.40-3.41, fusion samples per decision, 3..=10000 (default 30;
    /// Sec. 3.5.4 compares 10, 30 and 50).
    pub samples_n: u32,
    /// `top_k`: object proposals kept per frame, highest objectness first (Sec. 3.4.1),
    /// 1..=1000 (default 10: recall@10 of the foreground route is 0.99 on the simulated
    /// conveyor, docs/BENCHMARKS.md; the thesis worked with 50 for 5 tags).
    pub top_k: u32,
    /// `object_height_m`: height of the tag plane above the belt plane, metres: proposal
    /// centroids are back-projected onto it (Sec. 3.4.2), 0..=5 (default 0).
    pub object_height_m: f64,
    /// `reach_bound_m`: δ_P of Eq. 3.39, the largest centroid move between successive fusion
    /// samples, metres, > 0 and <= 10 (default 0.08: λ/4, the thesis' value).
    pub reach_bound_m: f64,
    /// `roi_m`: the region of interest on the belt plane, `[x_min, y_min, x_max, y_max]` in
    /// the belt frame of the belt-plane calibration, metres: only tags on objects inside it
    /// pass δ_ROI (Sec. 3.4.5: "tags read from outside the ROI"); objects are tracked across
    /// its border. Absent: the whole camera view is the region.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub roi_m: Option<[f64; 4]>,
    /// `roi_rule`: how a trajectory partly outside `roi_m` scores: `"outside-is-missing"` (a
    /// step outside counts 0, as a missing one in Eq. 3.41) or `"majority"` (the score over
    /// all steps, in full when at least half are inside, proportionally less below). Absent:
    /// the method's default, `majority` for `rf-focus-coherent`, `outside-is-missing` for the
    /// others.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub roi_rule: Option<crate::fusion::focus::RoiRule>,
    /// `proposals_in_roi`: Eq. 3.39 chooses among the proposals inside `roi_m` only, the
    /// thesis' pipeline as issue 12 item 5 reads it (default false: among all; methods with
    /// the per-frame choice only, not `rf-focus-coherent`).
    pub proposals_in_roi: bool,
    /// `snap_output_box`: methods with Eq. 3.39's per-frame choice report the most
    /// object-like proposal near the chosen one as the trajectory's box, as
    /// `rf-focus-coherent` does (default false: the chosen proposal, Eq. 3.40 as written).
    pub snap_output_box: bool,
    /// `chain_samples`: `rf-focus-coherent` chooses the object a tag rides over this many
    /// samples (when more than `samples_n`) and scores it over the last `samples_n`; ours,
    /// 0..=1000 (default 0: the score's window).
    pub chain_samples: u32,
    /// `coherence_run_samples`: `rf-focus-coherent` holds the multipath phase φ_m of its score
    /// over at most this many consecutive samples (a room's multipath changes with the tag's
    /// position), 0..=1000 (default 0: over the whole window; ours).
    pub coherence_run_samples: u32,
    /// `coherence_per_antenna`: `rf-focus-coherent` gives each antenna its own φ_m instead of
    /// one shared by both (the thesis' dual-antenna hypothesis, Sec. 3.4.5, dropped; default
    /// false; ours).
    pub coherence_per_antenna: bool,
    /// `max_speed_mps`: when positive, the bound between two samples Δt apart is
    /// max(δ_P, v Δt), for tags read less often than the thesis' 0.08 s; 0 keeps the fixed
    /// δ_P, 0..=100 m/s (default 0).
    pub max_speed_mps: f64,
    /// `same_channel`: pair the two antennas' reads only on the same frequency, the
    /// f(A_1) = f(A_2) constraint of Eq. 3.37 (default true).
    pub same_channel: bool,
    /// `forget_after_s`: a tag unseen this long starts a new track, seconds, > 0 and <= 3600
    /// (default 2).
    pub forget_after_s: f64,
    /// `max_tags`: most tags tracked at once; beyond it the longest-unseen is dropped
    /// (counted), 1..=100000 (default 1024).
    pub max_tags: u32,
    /// `self_calibration`: estimate the hardware phase offsets (and refine the antenna
    /// positions) online from matched traffic (ours; `fusion::focus::calibration::
    /// self_calibration`), and use the estimate once it converges and fits the traffic better
    /// than the loaded calibration (default false).
    pub self_calibration: bool,
    /// `self_calibration_min_score`: a decision's Γ̄ (Eq. 3.41) at least this offers its
    /// trajectory to the self-calibration, 0..=1 (default 0.8: below δ_ROI, so a wrong start,
    /// which lowers every score, still finds matches; the offset-free consensus test refuses
    /// the wrong ones).
    pub self_calibration_min_score: f64,
    /// `self_calibration_interval_s`: stream time between two re-estimates, seconds, 1..=3600
    /// (default 10).
    pub self_calibration_interval_s: f64,
    /// `self_calibration_antennas`: refine the antenna positions too (only along the
    /// directions the traffic determines), default true.
    pub self_calibration_antennas: bool,
    /// `self_calibration_file`: where an accepted estimate is written (atomically, as a phase
    /// offset table, with a header saying how it was made), relative to the config file; its
    /// directory must exist. Absent: not written.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub self_calibration_file: Option<PathBuf>,
}

impl Default for FocusParams {
    fn default() -> Self {
        Self {
            method: crate::fusion::focus::Method::RfFocus,
            delta_roi: 0.95,
            samples_n: 30,
            top_k: 10,
            object_height_m: 0.0,
            reach_bound_m: 0.08,
            roi_m: None,
            roi_rule: None,
            proposals_in_roi: false,
            snap_output_box: false,
            chain_samples: 0,
            coherence_run_samples: 0,
            coherence_per_antenna: false,
            max_speed_mps: 0.0,
            same_channel: true,
            forget_after_s: 2.0,
            max_tags: 1024,
            self_calibration: false,
            self_calibration_min_score: 0.6,
            self_calibration_interval_s: 10.0,
            self_calibration_antennas: true,
            self_calibration_file: None,
        }
    }
}

/// `params` of an `mvo` task (RF-MVO, thesis ch. 4; defaults from Sec. 4.7.1 and Algorithm 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MvoParams {
    /// `array_len`: L, antenna positions per virtual antenna array (Sec. 4.3.1), 2..=10000
    /// (default 60).
    pub array_len: u32,
    /// `doa_step_deg`: Δα = Δβ, the coarse azimuth/elevation step of the spatial power spectrum
    /// (Eq. 4.10-4.12), degrees, > 0 and <= 45 (default 5).
    pub doa_step_deg: f64,
    /// `scale_step`: Δγ, the scale-factor step (Eq. 4.12), > 0 and <= 10 (default 0.1).
    pub scale_step: f64,
    /// `scale_min`: lower bound on γ, intersected with Eq. 4.8's γ_min (absent: Eq. 4.8 alone).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scale_min: Option<f64>,
    /// `scale_max`: upper bound on γ, intersected with Eq. 4.9's γ_max (absent: Eq. 4.9 alone).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scale_max: Option<f64>,
    /// `refine_step_deg`: Δα_opt = Δβ_opt, the DOA refinement step (Eq. 4.20), degrees,
    /// > 0 and <= doa_step_deg (default 1).
    pub refine_step_deg: f64,
    /// `refine_window_deg`: μ, the half-width of the refinement window (Eq. 4.20), degrees,
    /// refine_step_deg..=90 (default 20).
    pub refine_window_deg: f64,
    /// `max_iterations`: 𝕃, the loop count of Algorithm 1, 1..=1000 (default 30).
    pub max_iterations: u32,
    /// `stop_threshold_m`: ξ, Algorithm 1's stopping threshold on the distance error of
    /// Eq. 4.22, metres, > 0 and <= 1 (default 1e-6).
    pub stop_threshold_m: f64,
    /// `initial_damping`: ρ¹, Algorithm 1's initial Levenberg-Marquardt damping, > 0 and
    /// <= 1e6 (default 0.01).
    pub initial_damping: f64,
    /// `selection`: how a tag's answer is made from its array groups: `"lowest-hdop"` (the
    /// thesis' Sec. 4.5) or `"whole-track"` (ours: Eq. 4.22 over every read at one γ; 4.4 cm
    /// against 20 cm on the synthetic carts of `src/fusion/mvo/tests.rs`). Default
    /// `"whole-track"`.
    pub selection: MvoSelection,
    /// `boresight`: where the antennas look, in the pose source's world frame (tags are
    /// searched for in front of them), a non-zero vector (default [0, 0, 1]: the optical axis
    /// of the first camera frame, antennas parallel to the camera as in Sec. 4.6).
    pub boresight: [f64; 3],
    /// `up`: up in the pose source's world frame (HDOP's horizontal plane is perpendicular to
    /// it, Eq. 4.28), a non-zero vector not parallel to `boresight` (default [0, -1, 0]: the
    /// OpenCV camera frame's y points down).
    pub up: [f64; 3],
    /// `max_step_m`: the farthest an antenna moves between two consecutive reads of a tag,
    /// metres, Eq. 4.9's bound on γ (used only when γ is searched: visual odometry), > 0 and
    /// <= 10 (default 0.04: the thesis' 40 cm/s at 10 reads/s). The bound is taken over the
    /// VO path's own steps, so a path whose frame-to-frame error reaches a few centimetres
    /// needs that much more.
    pub max_step_m: f64,
    /// `vo_smoothing_s`: half-width of the window over which the visual-odometry camera
    /// positions are smoothed (a least-squares line through the poses within it, at each
    /// pose's instant), seconds, 0..=2 (default 0.2; 0: the poses as VO gives them). Reads then
    /// wait that much longer for their positions.
    pub vo_smoothing_s: f64,
    /// `pose_source`: where each read's antenna position comes from: `"auto"` (a replayed
    /// session's `poses.csv` when it has one, else visual odometry), `"poses"` (the session's
    /// `poses.csv`, required), `"vo"` (monocular visual odometry on the camera frames, even
    /// when a `poses.csv` exists; needs `calibration.camera` and `calibration.antennas`),
    /// `"camera-path"` (diagnosis: poses.csv's camera rows with `calibration.antennas`' offsets,
    /// γ searched as with VO).
    /// Default `"auto"`. With visual odometry the scale γ is searched (Eq. 4.7-4.12).
    pub pose_source: MvoPoseSource,
    /// `vo_boresight`: `boresight` for visual odometry, whose world frame is the camera frame
    /// at the map's first tracked frame (x right, y down, z forward), a non-zero vector
    /// (default [0, 0, 1]: antennas parallel to the camera's optical axis, Sec. 4.6).
    pub vo_boresight: [f64; 3],
    /// `vo_up`: `up` for visual odometry, in that camera frame, not parallel to
    /// `vo_boresight` (default [0, -1, 0]).
    pub vo_up: [f64; 3],
}

/// `pose_source` of an `mvo` task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum MvoPoseSource {
    /// The session's poses.csv when there is one, else visual odometry.
    #[default]
    Auto,
    /// The session's poses.csv (a known metric path).
    Poses,
    /// Monocular visual odometry (`vision::vo`) on the camera frames.
    Vo,
    /// Diagnosis: the `camera` rows of the session's poses.csv (a metric camera path) with the
    /// antenna-camera offsets of `calibration.antennas`, γ searched as with VO: RF-MVO's scale
    /// search on a perfect camera path, apart from VO's own errors.
    CameraPath,
}

impl MvoPoseSource {
    /// The name as written.
    pub fn name(self) -> &'static str {
        match self {
            Self::Auto => "auto",
            Self::Poses => "poses",
            Self::Vo => "vo",
            Self::CameraPath => "camera-path",
        }
    }
}

/// `selection` of an `mvo` task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum MvoSelection {
    /// Sec. 4.5: the array group with the lowest HDOP.
    LowestHdop,
    /// Ours: Eq. 4.22 over the whole track at one γ.
    #[default]
    WholeTrack,
}

impl Default for MvoParams {
    fn default() -> Self {
        Self {
            array_len: 60,
            doa_step_deg: 5.0,
            scale_step: 0.1,
            scale_min: None,
            scale_max: None,
            refine_step_deg: 1.0,
            refine_window_deg: 20.0,
            max_iterations: 30,
            stop_threshold_m: 1e-6,
            initial_damping: 0.01,
            selection: MvoSelection::WholeTrack,
            boresight: [0.0, 0.0, 1.0],
            up: [0.0, -1.0, 0.0],
            max_step_m: 0.04,
            vo_smoothing_s: 0.2,
            pose_source: MvoPoseSource::Auto,
            vo_boresight: [0.0, 0.0, 1.0],
            vo_up: [0.0, -1.0, 0.0],
        }
    }
}

/// `params` of an `orien3d` task as written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Orien3dParamsFile {
    /// `arrays`: the two-tag arrays, each a pair of full EPCs in hex
    /// (`[["E2801170...01", "E2801170...02"]]`), the first tag first (the array's x axis runs
    /// from it to the second, Sec. 5.3.1). Required, at least one.
    pub arrays: Vec<[String; 2]>,
    /// `tag_spacing_m`: D, the distance between the two tags, metres, 0.01..=0.2 (default
    /// 0.04, Sec. 5.7; Table 5.1 covers 0.03..0.08).
    pub tag_spacing_m: f64,
    /// `modulation_factor`: ε²ρ_T^Δ, the scaled modulation factor at that spacing (Sec. 5.5,
    /// Table 5.1), > 0 and <= 100 (default 1.027, measured at 4 cm, Sec. 5.7).
    pub modulation_factor: f64,
    /// `tag_phase_shift_rad`: φ_T, the tag's phase shift (Sec. 5.5), 0..=2π (default π).
    pub tag_phase_shift_rad: f64,
    /// `angle_step_deg`: the azimuth/elevation grid step of the orientation spectrum and CNN
    /// feature image (Sec. 5.3.2), degrees, > 0 and <= 45 (default 4: 0..180 by 4 and 0..90 by
    /// 4, a 46 x 23 image).
    pub angle_step_deg: f64,
    /// `window_s`: reads of one array combined into one fingerprint, seconds, > 0 and <= 60
    /// (default 1: assumed).
    pub window_s: f64,
    /// `model`: the pair model the estimators compare a fingerprint with: `"thesis"` (Eq.
    /// 5.7, default) or `"full-wave"` (ours: the pattern file's full-wave embedded patterns,
    /// [`crate::fusion::orien3d::model::full_wave_delta_h`]).
    pub model: Orien3dModel,
    /// `label`: how the camera sees the array, for `tagsight label orien3d` (Sec. 5.6,
    /// Eq. 5.29-5.30); the task itself does not use it.
    pub label: Orien3dLabelFile,
}

/// `params.label` of an `orien3d` task as written: the checkerboard in front of the array, the
/// array's place behind it and the antenna's place from the camera (thesis Sec. 5.6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Orien3dLabelFile {
    /// `board`: the checkerboard's inner corners `[along the array's x, along its y]`, each
    /// 2..=100 (default `[7, 5]`: the 8 x 6 squares of the simulated orien3d scene, assumed).
    /// The board's squares run along the array's axes, the board centred on them.
    pub board: [u32; 2],
    /// `square_m`: the side of one square, metres, > 0 and <= 1 (default 0.029, the 2.9 cm of
    /// Sec. 4.7.1).
    pub square_m: f64,
    /// `antenna_in_camera_m`: ΔX of Eq. 5.29, the antenna's radome centre from the camera's
    /// optical centre along the camera's axes (x right, y down, z forward in the image),
    /// metres, each within ±5 (measured by tape). No default: labelling refuses without it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub antenna_in_camera_m: Option<[f64; 3]>,
    /// `array_in_board_m`: the array's centre (midway between the two tags) from the board's
    /// centre, along the array's axes (x from the first tag to the second, y along the
    /// dipoles, z out of the board towards the camera), metres, each within ±1 (default
    /// `[0, 0, 0]`: Sec. 5.6's array centred behind the board, its tags on corner points).
    pub array_in_board_m: [f64; 3],
    /// `antenna_side`: `"+y"` or `"-y"`, the side of the array's x-z plane the antenna is on
    /// (default `"+y"`: the thesis' α of 0..180 deg). A checkerboard of an even number of
    /// squares both ways looks the same turned by 180 deg about its normal, which turns α
    /// into 180 - α; the labels take the turn that puts the antenna on this side, the same
    /// through each run of frames (Sec. 5.6 leaves it to the board's printed order).
    pub antenna_side: AntennaSide,
}

/// Which side of the array's x-z plane the antenna is on ([`Orien3dLabelFile::antenna_side`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum AntennaSide {
    /// y > 0 in the array frame.
    #[serde(rename = "+y")]
    PlusY,
    /// y < 0 in the array frame.
    #[serde(rename = "-y")]
    MinusY,
}

impl Default for Orien3dLabelFile {
    fn default() -> Self {
        Self {
            board: [7, 5],
            square_m: 0.029,
            antenna_in_camera_m: None,
            array_in_board_m: [0.0; 3],
            antenna_side: AntennaSide::PlusY,
        }
    }
}

/// The pair model of an orien3d task.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Orien3dModel {
    /// Eq. 5.7 (the thesis).
    #[default]
    Thesis,
    /// Ours: Δh from the full-wave embedded patterns.
    FullWave,
}

impl Default for Orien3dParamsFile {
    fn default() -> Self {
        Self {
            arrays: Vec::new(),
            tag_spacing_m: 0.04,
            modulation_factor: 1.027,
            tag_phase_shift_rad: std::f64::consts::PI,
            angle_step_deg: 4.0,
            window_s: 1.0,
            model: Orien3dModel::Thesis,
            label: Orien3dLabelFile::default(),
        }
    }
}

/// `params` of an `orien3d` task, validated (see [`Orien3dParamsFile`] for each field).
#[derive(Debug, Clone, PartialEq)]
pub struct Orien3dParams {
    /// The two-tag arrays, first tag first.
    pub arrays: Vec<[Epc; 2]>,
    /// D, metres.
    pub tag_spacing_m: f64,
    /// ε²ρ_T^Δ.
    pub modulation_factor: f64,
    /// φ_T, radians.
    pub tag_phase_shift_rad: f64,
    /// Grid step, degrees.
    pub angle_step_deg: f64,
    /// Fingerprint window, seconds.
    pub window_s: f64,
    /// The pair model.
    pub model: Orien3dModel,
    /// The camera labels' geometry (checked: every field in range).
    pub label: Orien3dLabelFile,
}

/// A hex EPC prefix, lower case: selects every EPC whose hex starts with it.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct EpcPrefix(String);

impl EpcPrefix {
    /// Parses hex digits (either case), 1..=124 of them.
    ///
    /// # Errors
    /// What is wrong with it.
    pub fn parse(s: &str) -> Result<Self, String> {
        let t = s.trim();
        if t.is_empty() || t.len() > 2 * llrp::tagread::MAX_EPC_BYTES {
            return Err(format!(
                "{s:?} must be 1..={} hex digits",
                2 * llrp::tagread::MAX_EPC_BYTES
            ));
        }
        if let Some(c) = t.chars().find(|c| !c.is_ascii_hexdigit()) {
            return Err(format!("{s:?} is not hex: {c:?}"));
        }
        Ok(Self(t.to_ascii_lowercase()))
    }

    /// Whether `epc` starts with this prefix.
    pub fn matches(&self, epc: &Epc) -> bool {
        epc.to_hex().starts_with(&self.0)
    }

    /// The prefix, lower-case hex.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl std::fmt::Display for EpcPrefix {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// A `focus` task's calibration files (resolved paths).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FocusCalibration {
    /// Camera intrinsics.
    pub camera: PathBuf,
    /// Camera pose relative to the belt plane.
    pub belt_plane: PathBuf,
    /// Antenna positions.
    pub antennas: PathBuf,
    /// Hardware phase offsets.
    pub phase_offsets: PathBuf,
}

/// An `mvo` task's calibration files (resolved paths).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MvoCalibration {
    /// Camera intrinsics, if given (visual odometry; unused with a known path).
    pub camera: Option<PathBuf>,
    /// Antenna displacements, if given (visual odometry; unused with a known path).
    pub antennas: Option<PathBuf>,
    /// Hardware phase offsets, if measured.
    pub phase_offsets: Option<PathBuf>,
}

/// An `orien3d` task's calibration files (resolved paths).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Orien3dCalibration {
    /// The tag pair's radiation patterns (`tagsight pattern pair`); always given once
    /// validated.
    pub patterns: Option<PathBuf>,
    /// The fine-tuned CNN, if any.
    pub orientation_model: Option<PathBuf>,
    /// The coupling calibration, if any.
    pub coupling: Option<PathBuf>,
    /// Camera intrinsics, if given (only `tagsight label orien3d` reads them).
    pub camera: Option<PathBuf>,
}

/// What a task is, with its kind's parameters and calibration.
#[derive(Debug, Clone, PartialEq)]
pub enum TaskSpec {
    /// Synced reads passed through.
    Reads,
    /// RF-Focus.
    Focus {
        /// Parameters.
        params: FocusParams,
        /// Calibration files.
        calibration: FocusCalibration,
    },
    /// RF-MVO.
    Mvo {
        /// Parameters.
        params: MvoParams,
        /// Calibration files.
        calibration: MvoCalibration,
    },
    /// RF-Orien3D.
    Orien3d {
        /// Parameters.
        params: Orien3dParams,
        /// Calibration files.
        calibration: Orien3dCalibration,
    },
}

/// One validated task.
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    /// Its position in the task list: the id its results carry.
    pub id: TaskId,
    /// Its unique name.
    pub name: String,
    /// EPC prefixes it looks at; empty: every EPC.
    pub epcs: Vec<EpcPrefix>,
    /// Antenna ports it uses (resolved: `reader.antennas` when the file gives none).
    pub antennas: Vec<u16>,
    /// Kind, parameters, calibration.
    pub spec: TaskSpec,
}

impl Task {
    /// Its kind.
    pub fn kind(&self) -> TaskKind {
        match self.spec {
            TaskSpec::Reads => TaskKind::Reads,
            TaskSpec::Focus { .. } => TaskKind::Focus,
            TaskSpec::Mvo { .. } => TaskKind::Mvo,
            TaskSpec::Orien3d { .. } => TaskKind::Orien3d,
        }
    }

    /// Whether the task looks at `epc`.
    pub fn selects(&self, epc: &Epc) -> bool {
        self.epcs.is_empty() || self.epcs.iter().any(|p| p.matches(epc))
    }

    /// The task as written in the file (every default filled in).
    pub fn to_file(&self) -> TaskFile {
        let table = |v: Result<toml::Value, toml::ser::Error>| match v {
            Ok(toml::Value::Table(t)) => t,
            _ => toml::Table::new(),
        };
        let (calibration, params) = match &self.spec {
            TaskSpec::Reads => (CalibrationFile::default(), toml::Table::new()),
            TaskSpec::Focus {
                params,
                calibration: c,
            } => (
                CalibrationFile {
                    camera: Some(c.camera.clone()),
                    belt_plane: Some(c.belt_plane.clone()),
                    antennas: Some(c.antennas.clone()),
                    phase_offsets: Some(c.phase_offsets.clone()),
                    orientation_model: None,
                    patterns: None,
                    coupling: None,
                },
                table(toml::Value::try_from(params)),
            ),
            TaskSpec::Mvo {
                params,
                calibration: c,
            } => (
                CalibrationFile {
                    camera: c.camera.clone(),
                    antennas: c.antennas.clone(),
                    phase_offsets: c.phase_offsets.clone(),
                    ..CalibrationFile::default()
                },
                table(toml::Value::try_from(params)),
            ),
            TaskSpec::Orien3d {
                params: p,
                calibration: c,
            } => (
                CalibrationFile {
                    orientation_model: c.orientation_model.clone(),
                    patterns: c.patterns.clone(),
                    coupling: c.coupling.clone(),
                    camera: c.camera.clone(),
                    ..CalibrationFile::default()
                },
                table(toml::Value::try_from(Orien3dParamsFile {
                    arrays: p
                        .arrays
                        .iter()
                        .map(|[a, b]| [a.to_hex(), b.to_hex()])
                        .collect(),
                    tag_spacing_m: p.tag_spacing_m,
                    modulation_factor: p.modulation_factor,
                    tag_phase_shift_rad: p.tag_phase_shift_rad,
                    angle_step_deg: p.angle_step_deg,
                    window_s: p.window_s,
                    model: p.model,
                    label: p.label.clone(),
                })),
            ),
        };
        TaskFile {
            kind: self.kind(),
            name: Some(self.name.clone()),
            epcs: self.epcs.iter().map(|p| p.0.clone()).collect(),
            antennas: self.antennas.clone(),
            calibration,
            params,
        }
    }
}

/// What task validation needs from the rest of the configuration.
pub(crate) struct Context<'a> {
    /// `reader.antennas`.
    pub reader_antennas: &'a [u16],
    /// Whether a `[camera]` is configured.
    pub has_camera: bool,
    /// Where relative calibration paths start.
    pub base_dir: &'a Path,
}

/// Validates every task, pushing problems; returns the tasks built from what was valid (used
/// only when there are no problems).
pub(crate) fn validate_tasks(tasks: &[TaskFile], cx: &Context<'_>, c: &mut Check) -> Vec<Task> {
    if tasks.is_empty() {
        c.push(
            "tasks",
            "at least one [[tasks]] entry is required (kinds: reads, focus, mvo, orien3d)",
        );
    }
    if tasks.len() > MAX_TASKS {
        c.push(
            "tasks",
            format!("at most {MAX_TASKS} tasks, got {}", tasks.len()),
        );
    }
    let mut names: Vec<String> = Vec::new();
    let mut out = Vec::with_capacity(tasks.len());
    for (i, t) in tasks.iter().enumerate().take(MAX_TASKS) {
        let key = format!("tasks[{i}]");
        let name = t.name.clone().unwrap_or_else(|| t.kind.name().to_owned());
        let name_ok = !name.is_empty()
            && name.chars().count() <= MAX_NAME_LEN
            && name
                .chars()
                .all(|ch| ch.is_ascii_alphanumeric() || ch == '-' || ch == '_');
        if !name_ok {
            c.push(
                format!("{key}.name"),
                format!("{name:?} must be 1..={MAX_NAME_LEN} letters, digits, '-' or '_'"),
            );
        } else if let Some(j) = names.iter().position(|n| *n == name) {
            let how = if t.name.is_some() {
                ""
            } else {
                " (the kind's name, the default)"
            };
            c.push(
                format!("{key}.name"),
                format!(
                    "duplicate task name {name:?}{how}: tasks[{j}] has it too; give each task \
                     a distinct name"
                ),
            );
        }
        names.push(name.clone());
        if t.kind.needs_camera() && !cx.has_camera {
            c.push(
                format!("{key}.kind"),
                format!(
                    "a {} task needs the camera, and there is no [camera] section",
                    t.kind.name()
                ),
            );
        }
        let mut epcs = Vec::with_capacity(t.epcs.len());
        for (j, e) in t.epcs.iter().enumerate() {
            match EpcPrefix::parse(e) {
                Ok(p) if epcs.contains(&p) => c.push(
                    format!("{key}.epcs[{j}]"),
                    format!("prefix {e:?} is listed twice"),
                ),
                Ok(p) => epcs.push(p),
                Err(m) => c.push(format!("{key}.epcs[{j}]"), m),
            }
        }
        let antennas = validate_antennas(t, &key, cx, c);
        let spec = validate_spec(t, &key, &epcs, cx, c);
        out.push(Task {
            id: TaskId::try_from(i).unwrap_or(TaskId::MAX),
            name,
            epcs,
            antennas,
            spec,
        });
    }
    out
}

fn validate_antennas(t: &TaskFile, key: &str, cx: &Context<'_>, c: &mut Check) -> Vec<u16> {
    let key = format!("{key}.antennas");
    for (j, a) in t.antennas.iter().enumerate() {
        if !cx.reader_antennas.contains(a) {
            c.push(
                format!("{key}[{j}]"),
                format!(
                    "antenna {a} is not in reader.antennas {:?}",
                    cx.reader_antennas
                ),
            );
        } else if let Some(k) = t.antennas.iter().take(j).position(|b| b == a) {
            c.push(
                format!("{key}[{j}]"),
                format!("antenna {a} is listed twice (also {key}[{k}])"),
            );
        }
    }
    let resolved = if t.antennas.is_empty() {
        cx.reader_antennas.to_vec()
    } else {
        t.antennas.clone()
    };
    if t.kind == TaskKind::Focus && resolved.len() != 2 {
        let given = if t.antennas.is_empty() {
            format!(
                "not given, and reader.antennas has {} port(s)",
                cx.reader_antennas.len()
            )
        } else {
            format!("got {} port(s)", t.antennas.len())
        };
        c.push(
            key,
            format!(
                "{given}: a focus task pairs exactly two antennas (thesis Eq. 3.37-3.38); list \
                 the two"
            ),
        );
    }
    resolved
}

/// The kind's parameters from the `params` table: the first schema error (unknown key, wrong
/// type) as a problem naming `tasks[i].params.KEY`.
fn params<T: serde::de::DeserializeOwned + Default>(t: &TaskFile, key: &str, c: &mut Check) -> T {
    match serde_path_to_error::deserialize(toml::Value::Table(t.params.clone())) {
        Ok(p) => p,
        Err(e) => {
            let inner = path_string(e.path());
            let full = if inner.is_empty() {
                format!("{key}.params")
            } else if inner.starts_with('[') {
                format!("{key}.params{inner}")
            } else {
                format!("{key}.params.{inner}")
            };
            let p = schema_problem(
                full,
                &format!("{} (kind {})", e.inner().message().trim(), t.kind.name()),
                &[],
            );
            c.problems.push(p);
            T::default()
        }
    }
}

/// Parameters of `reads`: none.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct NoParams {}

fn validate_spec(
    t: &TaskFile,
    key: &str,
    epcs: &[EpcPrefix],
    cx: &Context<'_>,
    c: &mut Check,
) -> TaskSpec {
    let files = calibration(t, key, cx, c);
    let file = |name: &str| -> Option<PathBuf> {
        files
            .iter()
            .find(|(k, _)| *k == name)
            .map(|(_, p)| p.clone())
    };
    let pkey = format!("{key}.params");
    match t.kind {
        TaskKind::Reads => {
            let _: NoParams = params(t, key, c);
            TaskSpec::Reads
        }
        TaskKind::Focus => {
            let p: FocusParams = params(t, key, c);
            c.range_f64(&format!("{pkey}.delta_roi"), p.delta_roi, 0.0, 1.0, "");
            c.range_u64(
                &format!("{pkey}.samples_n"),
                u64::from(p.samples_n),
                3,
                10_000,
            );
            c.range_u64(
                &format!("{pkey}.chain_samples"),
                u64::from(p.chain_samples),
                0,
                1000,
            );
            c.range_u64(
                &format!("{pkey}.coherence_run_samples"),
                u64::from(p.coherence_run_samples),
                0,
                1000,
            );
            c.range_u64(&format!("{pkey}.top_k"), u64::from(p.top_k), 1, 1000);
            c.range_f64(
                &format!("{pkey}.object_height_m"),
                p.object_height_m,
                0.0,
                5.0,
                " m",
            );
            c.positive_f64(
                &format!("{pkey}.reach_bound_m"),
                p.reach_bound_m,
                10.0,
                " m",
            );
            if let Some([x0, y0, x1, y1]) = p.roi_m {
                let ok = [x0, y0, x1, y1]
                    .iter()
                    .all(|v| v.is_finite() && v.abs() <= 1000.0)
                    && x0 < x1
                    && y0 < y1;
                if !ok {
                    c.push(
                        format!("{pkey}.roi_m"),
                        format!(
                            "must be [x_min, y_min, x_max, y_max] in metres (finite, within \
                             ±1000, min < max), got [{x0}, {y0}, {x1}, {y1}]"
                        ),
                    );
                }
            }
            c.range_f64(
                &format!("{pkey}.max_speed_mps"),
                p.max_speed_mps,
                0.0,
                100.0,
                " m/s",
            );
            c.positive_f64(
                &format!("{pkey}.forget_after_s"),
                p.forget_after_s,
                3600.0,
                " s",
            );
            c.range_u64(
                &format!("{pkey}.max_tags"),
                u64::from(p.max_tags),
                1,
                100_000,
            );
            let mut p = p;
            validate_self_calibration(&mut p, &pkey, cx, c);
            TaskSpec::Focus {
                params: p,
                calibration: FocusCalibration {
                    camera: file("camera").unwrap_or_default(),
                    belt_plane: file("belt_plane").unwrap_or_default(),
                    antennas: file("antennas").unwrap_or_default(),
                    phase_offsets: file("phase_offsets").unwrap_or_default(),
                },
            }
        }
        TaskKind::Mvo => {
            let p: MvoParams = params(t, key, c);
            validate_mvo(&p, &pkey, c);
            let needed: &[&str] = match p.pose_source {
                MvoPoseSource::Vo => &["camera", "antennas"],
                MvoPoseSource::CameraPath => &["antennas"],
                _ => &[],
            };
            {
                for name in needed.iter().copied() {
                    if t.calibration
                        .entries()
                        .iter()
                        .all(|(k, v)| *k != name || v.is_none())
                    {
                        c.push(
                            format!("{key}.calibration.{name}"),
                            format!(
                                "is required with pose_source = \"{}\" (visual odometry needs \
                                 the camera intrinsics and the antennas' offsets from the camera)",
                                p.pose_source.name()
                            ),
                        );
                    }
                }
            }
            TaskSpec::Mvo {
                params: p,
                calibration: MvoCalibration {
                    camera: file("camera"),
                    antennas: file("antennas"),
                    phase_offsets: file("phase_offsets"),
                },
            }
        }
        TaskKind::Orien3d => {
            let p: Orien3dParamsFile = params(t, key, c);
            TaskSpec::Orien3d {
                params: validate_orien3d(&p, &pkey, epcs, key, c),
                calibration: Orien3dCalibration {
                    orientation_model: file("orientation_model"),
                    patterns: file("patterns"),
                    coupling: file("coupling"),
                    camera: file("camera"),
                },
            }
        }
    }
}

/// The `self_calibration*` keys of a focus task; the file is resolved against the config's
/// directory.
fn validate_self_calibration(p: &mut FocusParams, pkey: &str, cx: &Context<'_>, c: &mut Check) {
    c.range_f64(
        &format!("{pkey}.self_calibration_min_score"),
        p.self_calibration_min_score,
        0.0,
        1.0,
        "",
    );
    c.range_f64(
        &format!("{pkey}.self_calibration_interval_s"),
        p.self_calibration_interval_s,
        1.0,
        3600.0,
        " s",
    );
    let Some(file) = p.self_calibration_file.take() else {
        return;
    };
    let key = format!("{pkey}.self_calibration_file");
    if !p.self_calibration {
        c.push(
            key,
            "is set but self_calibration = false: set self_calibration = true or remove it",
        );
        return;
    }
    let path = cx.base_dir.join(&file);
    let dir_ok = path
        .parent()
        .map(|d| d.as_os_str().is_empty() || d.is_dir())
        .unwrap_or(false);
    if file.as_os_str().is_empty() || path.file_name().is_none() {
        c.push(key, "must name a file");
    } else if !dir_ok {
        c.push(
            key,
            format!("{}: its directory does not exist", path.display()),
        );
    } else if path.exists() && !path.is_file() {
        c.push(
            key,
            format!("{}: exists and is not a regular file", path.display()),
        );
    }
    p.self_calibration_file = Some(path);
}

fn validate_mvo(p: &MvoParams, pkey: &str, c: &mut Check) {
    c.range_u64(
        &format!("{pkey}.array_len"),
        u64::from(p.array_len),
        2,
        10_000,
    );
    let doa_ok = c.positive_f64(
        &format!("{pkey}.doa_step_deg"),
        p.doa_step_deg,
        45.0,
        " deg",
    );
    c.positive_f64(&format!("{pkey}.scale_step"), p.scale_step, 10.0, "");
    c.positive_f64(&format!("{pkey}.max_step_m"), p.max_step_m, 10.0, " m");
    c.range_f64(
        &format!("{pkey}.vo_smoothing_s"),
        p.vo_smoothing_s,
        0.0,
        2.0,
        " s",
    );
    for (k, v) in [("scale_min", p.scale_min), ("scale_max", p.scale_max)] {
        if let Some(v) = v {
            c.positive_f64(&format!("{pkey}.{k}"), v, 1000.0, "");
        }
    }
    if let (Some(lo), Some(hi)) = (p.scale_min, p.scale_max) {
        if lo >= hi {
            c.push(
                format!("{pkey}.scale_max"),
                format!("must be greater than scale_min ({lo}), got {hi}"),
            );
        }
    }
    let hi = if doa_ok { p.doa_step_deg } else { 45.0 };
    let refine_ok = c.positive_f64(
        &format!("{pkey}.refine_step_deg"),
        p.refine_step_deg,
        hi,
        " deg (at most doa_step_deg)",
    );
    let lo = if refine_ok { p.refine_step_deg } else { 0.0 };
    c.range_f64(
        &format!("{pkey}.refine_window_deg"),
        p.refine_window_deg,
        lo,
        90.0,
        " deg",
    );
    c.range_u64(
        &format!("{pkey}.max_iterations"),
        u64::from(p.max_iterations),
        1,
        1000,
    );
    c.positive_f64(
        &format!("{pkey}.stop_threshold_m"),
        p.stop_threshold_m,
        1.0,
        " m",
    );
    c.positive_f64(
        &format!("{pkey}.initial_damping"),
        p.initial_damping,
        1e6,
        "",
    );
    let norm = |v: &[f64; 3]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    for (k, v) in [("boresight", &p.boresight), ("up", &p.up)] {
        let n = norm(v);
        if !(n.is_finite() && n > 1e-9) {
            c.push(
                format!("{pkey}.{k}"),
                format!("must be a finite non-zero vector, got {v:?}"),
            );
        }
    }
    for (bk, uk, b, u) in [
        ("boresight", "up", p.boresight, p.up),
        ("vo_boresight", "vo_up", p.vo_boresight, p.vo_up),
    ] {
        for (k, v) in [(bk, &b), (uk, &u)] {
            let n = norm(v);
            if k.starts_with("vo_") && !(n.is_finite() && n > 1e-9) {
                c.push(
                    format!("{pkey}.{k}"),
                    format!("must be a finite non-zero vector, got {v:?}"),
                );
            }
        }
        let cross = [
            b[1] * u[2] - b[2] * u[1],
            b[2] * u[0] - b[0] * u[2],
            b[0] * u[1] - b[1] * u[0],
        ];
        let (nb, nu) = (norm(&b), norm(&u));
        if nb > 1e-9 && nu > 1e-9 && norm(&cross) / (nb * nu) < 1e-3 {
            c.push(
                format!("{pkey}.{uk}"),
                format!("must not be parallel to {bk}"),
            );
        }
    }
}

fn validate_orien3d(
    p: &Orien3dParamsFile,
    pkey: &str,
    epcs: &[EpcPrefix],
    key: &str,
    c: &mut Check,
) -> Orien3dParams {
    if p.arrays.is_empty() {
        c.push(
            format!("{pkey}.arrays"),
            "missing: list the two-tag arrays as pairs of EPCs, e.g. arrays = [[\"E280...01\", \
             \"E280...02\"]]",
        );
    }
    let mut arrays = Vec::with_capacity(p.arrays.len());
    let mut seen: Vec<(Epc, String)> = Vec::new();
    for (j, pair) in p.arrays.iter().enumerate() {
        let mut parsed = [Epc::EMPTY; 2];
        let mut ok = true;
        for (k, hex) in pair.iter().enumerate() {
            let akey = format!("{pkey}.arrays[{j}][{k}]");
            match Epc::from_hex(hex.trim()).filter(|e| !e.as_bytes().is_empty()) {
                None => {
                    ok = false;
                    c.push(
                        &akey,
                        format!(
                            "{hex:?} is not an EPC: an even number of hex digits, 2..={}",
                            2 * llrp::tagread::MAX_EPC_BYTES
                        ),
                    );
                }
                Some(e) => {
                    if let Some((_, other)) = seen.iter().find(|(s, _)| *s == e) {
                        ok = false;
                        c.push(
                            &akey,
                            format!("EPC {hex:?} is already in an array ({other})"),
                        );
                    } else if !epcs.is_empty() && !epcs.iter().any(|pre| pre.matches(&e)) {
                        ok = false;
                        c.push(&akey, format!("EPC {hex:?} is not selected by {key}.epcs"));
                    }
                    seen.push((e, akey));
                    if let Some(slot) = parsed.get_mut(k) {
                        *slot = e;
                    }
                }
            }
        }
        if ok {
            arrays.push(parsed);
        }
    }
    c.range_f64(
        &format!("{pkey}.tag_spacing_m"),
        p.tag_spacing_m,
        0.01,
        0.2,
        " m",
    );
    c.positive_f64(
        &format!("{pkey}.modulation_factor"),
        p.modulation_factor,
        100.0,
        "",
    );
    c.range_f64(
        &format!("{pkey}.tag_phase_shift_rad"),
        p.tag_phase_shift_rad,
        0.0,
        std::f64::consts::TAU,
        " rad",
    );
    c.positive_f64(
        &format!("{pkey}.angle_step_deg"),
        p.angle_step_deg,
        45.0,
        " deg",
    );
    c.positive_f64(&format!("{pkey}.window_s"), p.window_s, 60.0, " s");
    validate_orien3d_label(&p.label, &format!("{pkey}.label"), c);
    Orien3dParams {
        arrays,
        tag_spacing_m: p.tag_spacing_m,
        modulation_factor: p.modulation_factor,
        tag_phase_shift_rad: p.tag_phase_shift_rad,
        angle_step_deg: p.angle_step_deg,
        window_s: p.window_s,
        model: p.model,
        label: p.label.clone(),
    }
}

fn validate_orien3d_label(l: &Orien3dLabelFile, lkey: &str, c: &mut Check) {
    for (k, n) in l.board.iter().enumerate() {
        if !(2..=100).contains(n) {
            c.push(
                format!("{lkey}.board[{k}]"),
                format!("{n} inner corners: must be 2..=100"),
            );
        }
    }
    c.positive_f64(&format!("{lkey}.square_m"), l.square_m, 1.0, " m");
    if let Some(d) = l.antenna_in_camera_m {
        for (k, v) in d.iter().enumerate() {
            c.range_f64(
                &format!("{lkey}.antenna_in_camera_m[{k}]"),
                *v,
                -5.0,
                5.0,
                " m",
            );
        }
    }
    for (k, v) in l.array_in_board_m.iter().enumerate() {
        c.range_f64(
            &format!("{lkey}.array_in_board_m[{k}]"),
            *v,
            -1.0,
            1.0,
            " m",
        );
    }
}

/// The calibration files of a task: each required one present, none the kind does not use,
/// each a readable regular file. Returns (key, resolved path) for those given.
fn calibration(
    t: &TaskFile,
    key: &str,
    cx: &Context<'_>,
    c: &mut Check,
) -> Vec<(&'static str, PathBuf)> {
    let wanted = t.kind.calibration();
    let mut out = Vec::new();
    for (name, given) in t.calibration.entries() {
        let ckey = format!("{key}.calibration.{name}");
        let spec = wanted.iter().find(|(k, _, _)| *k == name);
        match (spec, given) {
            (None, Some(_)) => {
                let takes = if wanted.is_empty() {
                    "none".to_owned()
                } else {
                    wanted
                        .iter()
                        .map(|(k, _, _)| *k)
                        .collect::<Vec<_>>()
                        .join(", ")
                };
                c.push(
                    ckey,
                    format!(
                        "a {} task does not use this file (it takes: {takes})",
                        t.kind.name()
                    ),
                );
            }
            (Some((_, true, what)), None) => c.push(
                ckey,
                format!("missing: a {} task needs this file: {what}", t.kind.name()),
            ),
            (Some(_), Some(p)) => {
                let resolved = cx.base_dir.join(p);
                if let Err(e) = check_file(&resolved) {
                    let rel = if p.is_relative() {
                        format!(
                            " (relative paths start at the config file's directory, {})",
                            cx.base_dir.display()
                        )
                    } else {
                        String::new()
                    };
                    c.push(ckey, format!("{}: {e}{rel}", resolved.display()));
                }
                out.push((name, resolved));
            }
            (_, None) => {}
        }
    }
    out
}

/// A readable regular file.
fn check_file(p: &Path) -> Result<(), String> {
    let m = std::fs::metadata(p).map_err(|e| e.to_string())?;
    if !m.is_file() {
        return Err("not a regular file".to_owned());
    }
    std::fs::File::open(p)
        .map(|_| ())
        .map_err(|e| e.to_string())
}
