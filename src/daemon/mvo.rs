//! The `mvo` task (RF-MVO, thesis ch. 4), a thin actor around [`crate::fusion::mvo`]: every
//! synced read of its tags becomes an element of a virtual array (Sec. 4.3.1) placed by the
//! task's [`PoseSource`] (a session's `poses.csv` today; visual odometry pushes camera poses
//! into a [`PoseSource::Camera`]); as a tag's arrays complete, [`Locator::locate_tag`] runs
//! again over all of them, and a [`Position`] is published whenever the tag's estimate
//! improves (more array groups behind it, or as many with a lower HDOP). A last run per tag
//! when the input ends ([`Task::finish`]). Reads that cannot be placed, array groups skipped
//! and runs that fail are counted by reason ([`MvoTaskCounters`]); no NaN or infinite value
//! is ever published (the payload encoder refuses them too).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use nalgebra::{Unit, Vector3};

use crate::config::{MvoParams, MvoSelection, ReaderMode, Task as TaskConfig, TaskSpec};
use crate::fusion::mvo::pose::PoseSource;
use crate::fusion::mvo::{
    virtual_arrays, ArraySample, Geometry, Locator, MvoError, MvoSettings, PhaseModulus, Selection,
    TagEstimate,
};
use crate::model::Epc;
use crate::results::{Position, PositionFamily, TaskId, TaskResult};
use crate::source::replay::poses::{read_session_poses, PosesError};
use crate::sync::{MatchedRead, SyncedSample};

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
         DIR --config, tagsight locate){0}; visual odometry is not in this build"
    )]
    NoPoses(String),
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
/// sign-reversed, R420 notes), and γ = 1 for a metric pose source.
pub fn mvo_settings(p: &MvoParams, mode: ReaderMode, known_scale: Option<f64>) -> MvoSettings {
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
        phase_modulus: if pr_ask(mode) {
            PhaseModulus::Pi
        } else {
            PhaseModulus::TwoPi
        },
        boresight: unit(p.boresight, Vector3::z_axis()),
        up: unit(p.up, -Vector3::y_axis()),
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
    /// `poses`.
    ///
    /// # Errors
    /// [`MvoTaskError::NotMvo`], [`MvoTaskError::Settings`].
    pub fn new(
        id: TaskId,
        config: TaskConfig,
        mode: ReaderMode,
        poses: PoseSource,
        shared: SharedMvoCounters,
    ) -> Result<Self, MvoTaskError> {
        let TaskSpec::Mvo { params, .. } = &config.spec else {
            return Err(MvoTaskError::NotMvo(config.name.clone()));
        };
        let settings = mvo_settings(params, mode, poses.known_scale());
        Ok(Self {
            id,
            locator: Locator::new(&settings)?,
            config,
            poses,
            reverse_phase: pr_ask(mode),
            tags: BTreeMap::new(),
            counters: MvoTaskCounters::default(),
            shared,
            clock: crate::source::replay::MonotonicClock::default(),
        })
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
        let l = self.locator.settings().array_len;
        for m in &sample.reads {
            let Some(epc) = self.add_read(m) else {
                continue;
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
        self.publish_counters();
    }

    fn finish(&mut self, out: &mut Vec<TaskResult>) {
        let due: Vec<Epc> = self
            .tags
            .iter()
            .filter(|(_, t)| t.new_reads > 0)
            .map(|(e, _)| *e)
            .collect();
        for epc in due {
            self.run_tag(epc, out);
        }
        self.publish_counters();
        tracing::info!(counters = ?self.counters, "mvo task finished");
    }

    fn reload(&mut self, new: &TaskConfig) -> Result<(), String> {
        if new != &self.config {
            return Err("an mvo task's settings take effect at the next start".into());
        }
        Ok(())
    }
}
