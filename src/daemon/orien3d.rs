//! The `orien3d` task (RF-Orien3D, thesis ch. 5), a thin actor around
//! [`crate::fusion::orien3d`]: every synced read of an array's tags goes into that tag's window
//! (per antenna); after each read, the window's fingerprint of the pair
//! ([`window_fingerprint`], `params.window_s`) is turned into the azimuth and elevation of the
//! antenna seen from the array by the CNN of Sec. 5.3.2 when the task has weights
//! (`calibration.orientation_model`), else by the orientation spectrum (Eq. 5.11), over the
//! pair's radiation patterns (`calibration.patterns`, `tagsight pattern pair`), and published on
//! `orientations` (dated at the mean time of the reads behind it). A read without phase or
//! RSSI, a window where one tag is unread, a fingerprint whose RSSI difference lies outside
//! what the model can produce, a feature image with no valid cell: skipped and counted by
//! reason ([`Orien3dTaskCounters`]); never a NaN published.

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use burn::tensor::Device;
use serde::Serialize;

use crate::antenna::file::{self as pattern_file, PatternFileError};
use crate::antenna::Geometry;
use crate::config::{Orien3dParams, ReaderMode, Task as TaskConfig, TaskSpec};
use crate::fusion::focus::calibration::input_file::InputFileError;
use crate::fusion::orien3d::cnn::{self, OrientationNet, WeightsError};
use crate::fusion::orien3d::coupling_file;
use crate::fusion::orien3d::estimate::{estimate_orientation, EstimateMethod, EstimateSkip};
use crate::fusion::orien3d::fingerprint::{
    model_phase_eq_5_4, window_fingerprint, FingerprintSkip, TagSample,
};
use crate::fusion::orien3d::model::{ModelError, PairModel};
use crate::fusion::orien3d::multipath::{IMAGE_AZIMUTHS, IMAGE_ELEVATIONS};
use crate::model::Epc;
use crate::results::{Orientation, TaskId, TaskResult};
use crate::sync::{MatchedRead, SyncedSample};

use super::task::Task;
use crate::source::replay::Clock as _;

/// Most reads kept per (tag, antenna) window; older ones go first.
pub const MAX_WINDOW_READS: usize = 4096;

/// RSSI difference beyond the model's largest, dB, still accepted (reader noise and the
/// multipath the model leaves out; ours).
pub const RSSI_RANGE_MARGIN_DB: f64 = 6.0;

/// Why an `orien3d` task cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum Orien3dTaskError {
    /// The task is not an `orien3d` task.
    #[error("task `{0}` is not an orien3d task")]
    NotOrien3d(String),
    /// No pattern file configured.
    #[error(
        "calibration.patterns is missing: the tag pair's radiation patterns \
         (tagsight pattern pair --out FILE)"
    )]
    NoPatterns,
    /// The pattern file cannot be read.
    #[error("calibration.patterns: {0}")]
    Patterns(#[from] PatternFileError),
    /// The pattern file does not fit the task.
    #[error("calibration.patterns {}: {why}", path.display())]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// What differs.
        why: String,
    },
    /// The model cannot be made from the pattern file.
    #[error("calibration.patterns {}: {source}", path.display())]
    Model {
        /// The file.
        path: PathBuf,
        /// Why.
        source: ModelError,
    },
    /// The weights file cannot be used.
    #[error("calibration.orientation_model: {0}")]
    Weights(#[from] WeightsError),
    /// The coupling file cannot be used.
    #[error("calibration.coupling: {0}")]
    Coupling(#[from] InputFileError),
}

/// What an `orien3d` task reads once at the start: its model and, if any, the CNN's weights.
#[derive(Debug, Clone)]
pub struct Orien3dSetup {
    /// The pair model (Eq. 5.7 over the patterns, with the task's ε²ρ_T^Δ and φ_T).
    pub model: Arc<PairModel>,
    /// The weights file and its bytes (parsed again by each task built).
    pub weights: Option<(PathBuf, Arc<Vec<u8>>)>,
    /// Largest |𝓡₁ − 𝓡₂| the model gives over its grid, dB.
    pub model_rssi_range_db: f64,
    /// Whether the reader's mode is PR-ASK (the phase convention, Eq. 5.4).
    pub pr_ask: bool,
    /// φ_T and ε²ρ_T^Δ in use, and where they come from (`params` or the coupling file).
    pub coupling: CouplingInUse,
    /// Calibration files marked `example = true`.
    pub example_files: Vec<PathBuf>,
}

/// The coupling constants a task runs with.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CouplingInUse {
    /// φ_T, rad.
    pub tag_phase_shift_rad: f64,
    /// ε²ρ_T^Δ.
    pub modulation_factor: f64,
    /// `params`, or the coupling file's path.
    pub source: String,
}

impl Orien3dSetup {
    /// Loads and checks the task's files: the pattern file must be a pair's, of the task's
    /// spacing and grid step; weights must be a network this build runs, on a 46 × 23 grid.
    ///
    /// # Errors
    /// [`Orien3dTaskError`] naming the file and what is wrong.
    pub fn load(t: &TaskConfig, mode: ReaderMode) -> Result<Self, Orien3dTaskError> {
        let TaskSpec::Orien3d {
            params,
            calibration,
        } = &t.spec
        else {
            return Err(Orien3dTaskError::NotOrien3d(t.name.clone()));
        };
        let path = calibration
            .patterns
            .as_ref()
            .ok_or(Orien3dTaskError::NoPatterns)?;
        let set = pattern_file::load(path)?;
        let mismatch = |why: String| Orien3dTaskError::Mismatch {
            path: path.clone(),
            why,
        };
        let Geometry::Pair { pair } = &set.spec.geometry else {
            return Err(mismatch(
                "the patterns of a single tag; RF-Orien3D needs a pair's (tagsight pattern pair)"
                    .into(),
            ));
        };
        if (pair.spacing_m - params.tag_spacing_m).abs() > 1e-6 {
            return Err(mismatch(format!(
                "tag spacing {} m, the task's params.tag_spacing_m is {} m",
                pair.spacing_m, params.tag_spacing_m
            )));
        }
        let grid = set.spec.grid;
        for (what, step) in [
            ("azimuth", grid.azimuth.step_deg),
            ("elevation", grid.elevation.step_deg),
        ] {
            if (step - params.angle_step_deg).abs() > 1e-9 {
                return Err(mismatch(format!(
                    "{what} step {step} deg, the task's params.angle_step_deg is {} deg",
                    params.angle_step_deg
                )));
            }
        }
        let mut example_files = Vec::new();
        let coupling = match &calibration.coupling {
            None => CouplingInUse {
                tag_phase_shift_rad: params.tag_phase_shift_rad,
                modulation_factor: params.modulation_factor,
                source: "params".into(),
            },
            Some(c) => {
                let f = coupling_file::load(c)?;
                if (f.tag_spacing_m - params.tag_spacing_m).abs() > 1e-6 {
                    return Err(InputFileError::invalid(
                        c,
                        vec![format!(
                            "tag_spacing_m = {} m, the task's params.tag_spacing_m is {} m",
                            f.tag_spacing_m, params.tag_spacing_m
                        )],
                    )
                    .into());
                }
                if f.example {
                    example_files.push(c.clone());
                }
                CouplingInUse {
                    tag_phase_shift_rad: f.tag_phase_shift_rad,
                    modulation_factor: f.modulation_factor,
                    source: c.display().to_string(),
                }
            }
        };
        let model = match params.model {
            crate::config::task::Orien3dModel::Thesis => PairModel::from_pattern_set(
                &set,
                coupling.modulation_factor,
                coupling.tag_phase_shift_rad,
            ),
            crate::config::task::Orien3dModel::FullWave => {
                PairModel::full_wave_from_pattern_set(&set)
            }
        }
        .map_err(|source| Orien3dTaskError::Model {
            path: path.clone(),
            source,
        })?;
        let weights = match &calibration.orientation_model {
            None => None,
            Some(w) => {
                let on_grid = model.n_azimuth() == IMAGE_AZIMUTHS
                    && model.n_elevation() == IMAGE_ELEVATIONS
                    && grid.azimuth.start_deg.abs() < 1e-9
                    && grid.elevation.start_deg.abs() < 1e-9;
                if !on_grid {
                    return Err(mismatch(format!(
                        "a {} x {} grid; the CNN takes {IMAGE_AZIMUTHS} x {IMAGE_ELEVATIONS} from 0 deg \
                         (angle_step_deg = 4)",
                        model.n_azimuth(),
                        model.n_elevation()
                    )));
                }
                let bytes = match crate::bounded_read::read_capped(w, cnn::MAX_WEIGHTS_BYTES) {
                    Err(source) => {
                        return Err(WeightsError::Io {
                            path: w.clone(),
                            source,
                        }
                        .into())
                    }
                    Ok(Err(tl)) => {
                        return Err(WeightsError::TooLarge {
                            path: w.clone(),
                            size: tl.size,
                        }
                        .into())
                    }
                    Ok(Ok(b)) => b,
                };
                // Parsed once here so that a bad file stops the start.
                cnn::parse_weights(w, &bytes, &Device::default())?;
                Some((w.clone(), Arc::new(bytes)))
            }
        };
        Ok(Self {
            model_rssi_range_db: model_rssi_range_db(&model),
            model: Arc::new(model),
            weights,
            pr_ask: super::mvo::pr_ask(mode),
            coupling,
            example_files,
        })
    }
}

/// Largest `|20 log₁₀ |Δh^dir Δh^ref||` over the model's grid (Eq. 5.7, no multipath), dB.
pub fn model_rssi_range_db(model: &PairModel) -> f64 {
    let mut worst = 0.0f64;
    for a in 0..model.n_azimuth() {
        for e in 0..model.n_elevation() {
            let t = model.terms(a, e);
            let r = t.delta_h_dir * (1.0 + t.h1) / (1.0 + t.h2);
            let db = 20.0 * r.norm().log10();
            if db.is_finite() {
                worst = worst.max(db.abs());
            }
        }
    }
    worst
}

/// An `orien3d` task's counters, for `status` and `eval`.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Orien3dTaskCounters {
    /// Reads of the task's arrays received.
    pub reads: u64,
    /// Reads without phase or RSSI (skipped).
    pub reads_without_phase_or_rssi: u64,
    /// Reads of EPCs in no array of the task.
    pub reads_not_in_an_array: u64,
    /// Windows where one tag of the pair was unread (no fingerprint).
    pub skipped_tag_unread: u64,
    /// Fingerprints or estimates with a non-finite value.
    pub skipped_non_finite: u64,
    /// Fingerprints whose RSSI difference lies outside the model's range.
    pub skipped_rssi_out_of_range: u64,
    /// Fingerprints whose spectrum or feature image had no valid cell.
    pub skipped_no_valid_cell: u64,
    /// Fingerprints the CNN refused.
    pub skipped_cnn: u64,
    /// Orientations estimated and published.
    pub estimates: u64,
    /// Host time spent estimating, ns (fingerprint + spectrum or feature image + CNN).
    pub estimate_ns: u64,
    /// `cnn` or `spectrum`.
    pub estimator: &'static str,
    /// φ_T and ε²ρ_T^Δ in use.
    pub coupling: Option<CouplingInUse>,
}

impl Orien3dTaskCounters {
    /// Every sample skipped, whatever the reason.
    pub fn skipped(&self) -> u64 {
        self.reads_without_phase_or_rssi
            + self.skipped_tag_unread
            + self.skipped_non_finite
            + self.skipped_rssi_out_of_range
            + self.skipped_no_valid_cell
            + self.skipped_cnn
    }
}

/// The counters, shared with the status loop.
pub type SharedOrien3dCounters = Arc<Mutex<Orien3dTaskCounters>>;

/// One array's reads per antenna: `[tag 1, tag 2]`.
#[derive(Debug, Default)]
struct ArrayReads {
    by_port: BTreeMap<u16, [VecDeque<TagSample>; 2]>,
}

/// The task.
pub struct Orien3dTask {
    id: TaskId,
    params: Orien3dParams,
    setup: Orien3dSetup,
    net: Option<(OrientationNet, Device)>,
    /// EPC → (array index, tag index 0/1).
    members: BTreeMap<Epc, (usize, usize)>,
    arrays: Vec<ArrayReads>,
    counters: Orien3dTaskCounters,
    shared: SharedOrien3dCounters,
    clock: crate::source::replay::MonotonicClock,
}

impl Orien3dTask {
    /// The task for `t` with its loaded `setup`.
    ///
    /// # Errors
    /// [`Orien3dTaskError::NotOrien3d`], or a weights file that no longer parses.
    pub fn new(
        id: TaskId,
        t: TaskConfig,
        setup: Orien3dSetup,
        shared: SharedOrien3dCounters,
    ) -> Result<Self, Orien3dTaskError> {
        let TaskSpec::Orien3d { params, .. } = &t.spec else {
            return Err(Orien3dTaskError::NotOrien3d(t.name.clone()));
        };
        let net = match &setup.weights {
            None => None,
            Some((path, bytes)) => {
                let device = Device::default();
                let (net, _) = cnn::parse_weights(path, bytes, &device)?;
                Some((net, device))
            }
        };
        let mut members = BTreeMap::new();
        for (i, pair) in params.arrays.iter().enumerate() {
            members.insert(pair[0], (i, 0));
            members.insert(pair[1], (i, 1));
        }
        let counters = Orien3dTaskCounters {
            estimator: if net.is_some() { "cnn" } else { "spectrum" },
            coupling: Some(setup.coupling.clone()),
            ..Orien3dTaskCounters::default()
        };
        Ok(Self {
            id,
            arrays: params
                .arrays
                .iter()
                .map(|_| ArrayReads::default())
                .collect(),
            params: params.clone(),
            setup,
            net,
            members,
            counters,
            shared,
            clock: crate::source::replay::MonotonicClock::default(),
        })
    }

    fn on_read(&mut self, m: &MatchedRead, out: &mut Vec<TaskResult>) {
        let Some(&(ai, ti)) = self.members.get(&m.read.epc) else {
            self.counters.reads_not_in_an_array += 1;
            return;
        };
        self.counters.reads += 1;
        let (Some(phase), Some(rssi)) = (m.read.phase_rad, m.read.rssi_dbm) else {
            self.counters.reads_without_phase_or_rssi += 1;
            return;
        };
        let port = m.read.antenna.unwrap_or(0);
        let window_ns = (self.params.window_s * 1e9).round() as i64;
        let sample = TagSample {
            utc_ns: m.utc_ns,
            rssi_dbm: rssi,
            phase_rad: model_phase_eq_5_4(phase, self.setup.pr_ask),
            channel: m.read.channel_index.unwrap_or(0),
        };
        let Some(array) = self.arrays.get_mut(ai) else {
            return;
        };
        let tags = array.by_port.entry(port).or_default();
        let Some(reads) = tags.get_mut(ti) else {
            return;
        };
        reads.push_back(sample);
        if reads.len() > MAX_WINDOW_READS {
            reads.pop_front();
        }
        let start = m.utc_ns.saturating_sub(window_ns);
        for r in tags.iter_mut() {
            while r.front().is_some_and(|s| s.utc_ns <= start) {
                r.pop_front();
            }
        }
        let t0 = self.clock.now_ns();
        let [w1, w2] = tags;
        let fp = match window_fingerprint(
            w1.make_contiguous(),
            w2.make_contiguous(),
            m.utc_ns,
            window_ns,
        ) {
            Ok(fp) => fp,
            Err(FingerprintSkip::TagUnread(_)) => {
                self.counters.skipped_tag_unread += 1;
                return;
            }
            Err(FingerprintSkip::NonFinite) => {
                self.counters.skipped_non_finite += 1;
                return;
            }
        };
        let d_rssi = (fp.fingerprint.tag1.rssi_dbm - fp.fingerprint.tag2.rssi_dbm).abs();
        if d_rssi > self.setup.model_rssi_range_db + RSSI_RANGE_MARGIN_DB {
            self.counters.skipped_rssi_out_of_range += 1;
            return;
        }
        let net = self.net.as_ref().map(|(n, d)| (n, d));
        let est = estimate_orientation(&self.setup.model, net, &fp.fingerprint);
        self.counters.estimate_ns += self.clock.now_ns().saturating_sub(t0);
        let est = match est {
            Ok(e) => e,
            Err(EstimateSkip::NonFinite) => {
                self.counters.skipped_non_finite += 1;
                return;
            }
            Err(EstimateSkip::NoValidCell) => {
                self.counters.skipped_no_valid_cell += 1;
                return;
            }
            Err(EstimateSkip::Cnn(_)) => {
                self.counters.skipped_cnn += 1;
                return;
            }
        };
        debug_assert!(matches!(
            est.method,
            EstimateMethod::Cnn | EstimateMethod::Spectrum
        ));
        let Some(pair) = self.params.arrays.get(ai) else {
            return;
        };
        self.counters.estimates += 1;
        out.push(TaskResult::Orientation(Orientation {
            task: self.id,
            utc_ns: fp.utc_ns,
            epc_a: pair[0],
            epc_b: pair[1],
            azimuth_rad: est.azimuth_deg.to_radians(),
            elevation_rad: est.elevation_deg.to_radians(),
            confidence: est.confidence,
        }));
    }

    fn publish_counters(&self) {
        if let Ok(mut c) = self.shared.lock() {
            c.clone_from(&self.counters);
        }
    }
}

impl Task for Orien3dTask {
    fn on_sample(&mut self, sample: &SyncedSample, out: &mut Vec<TaskResult>) {
        for m in &sample.reads {
            self.on_read(m, out);
        }
        self.publish_counters();
    }

    fn reload(&mut self, new: &TaskConfig) -> Result<(), String> {
        match &new.spec {
            TaskSpec::Orien3d { params, .. } if *params == self.params => Ok(()),
            TaskSpec::Orien3d { params, .. } => {
                // Only the window may change on a running task; the model depends on the rest.
                let mut same = params.clone();
                same.window_s = self.params.window_s;
                if same == self.params {
                    self.params.window_s = params.window_s;
                    Ok(())
                } else {
                    Err(
                        "only params.window_s of an orien3d task can change without a restart"
                            .into(),
                    )
                }
            }
            _ => Err("the task is no longer an orien3d task".into()),
        }
    }
}

/// The path of a task's pattern file, for messages.
pub fn patterns_path(t: &TaskConfig) -> Option<&Path> {
    match &t.spec {
        TaskSpec::Orien3d { calibration, .. } => calibration.patterns.as_deref(),
        _ => None,
    }
}
