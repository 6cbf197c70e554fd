//! The RF-Focus task's state machine, without I/O: frames in, decisions out (thesis
//! Sec. 3.4.5, Eq. 3.38–3.41). The actor around it only feeds frames.
//!
//! ```text
//! let mut tracker = FocusTracker::new(FocusSetup { params, antennas, offsets, method })?;
//! for each synced frame:
//!     let decisions = tracker.push_frame(t, &proposals, &tag_observations);
//!     // publish each decision: identity (epc, in_roi, score, latest box) and trajectory
//! tracker.counters()   // skipped and counted inputs, for the status service
//! ```
//!
//! Per tag, the tracker keeps its last N fusion samples (frames at which both antennas read
//! it on one channel, Eq. 3.37), each with the frame's proposals and the tag's score for each
//! (Eq. 3.38 or a baseline). When a sample arrives, the centre choice (Eq. 3.39) of the sample
//! before it becomes computable and is computed once, O(M²); the trajectory (Eq. 3.40) is the
//! centre choices of the window's N − 2 interior samples, and its score Γ̄ (Eq. 3.41) their
//! mean. Once a tag has N samples, every new sample of it yields a [`Decision`]: results are
//! published as they become available, the window sliding by one. Per frame the cost is
//! O(T·M²) for T tags and M proposals, independent of N apart from copying the trajectory out.
//!
//! Nothing panics or yields NaN on outside input: proposals with non-finite or absurd world
//! points are dropped, observations that cannot be used (one antenna only, a channel missing
//! from the offset table, mismatched channels, non-finite values, time going backwards) are
//! skipped, and every such event is counted in [`FocusCounters`].

use std::collections::{HashMap, HashSet, VecDeque};
use std::sync::Arc;

use crate::model::{Epc, Timestamp};

use super::coherence::{trajectory_coherence_with, CoherenceModel, CoherenceStep};
use super::observation::{
    dual_sample, AntennaPair, DualSample, GeometryError, Proposal, SampleSkip, TagObservation,
};
use super::offsets::PhaseOffsetTable;
use super::phase::phase_period_distance_m;
use super::scorer::{MatchScorer, Method, ScoreInput, ScoreSkip, TrackStart};
use super::search::{
    best_centre_proposal_among, is_in_roi, roi_weight, trajectory_score, CentreChoice, FrameScores,
    RoiRule,
};

/// The mid-band frequency of the China band (920.625–924.375 MHz), Hz, for the default δ_P.
const DEFAULT_BAND_CENTRE_HZ: f64 = 922.5e6;

/// The tunable constants of RF-Focus.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FocusParams {
    /// N, fusion samples per trajectory (Eq. 3.40–3.41); ≥ 3. Thesis default 30.
    pub samples: usize,
    /// δ_P, the reachability bound between successive samples (Eq. 3.39), m. Thesis: λ/4,
    /// "about 8 cm".
    pub reach_m: f64,
    /// When positive, the bound between two samples Δt apart is `max(δ_P, v·Δt)`, for tags
    /// read less often than the thesis' 0.08 s; 0 keeps the thesis' fixed δ_P.
    pub max_speed_mps: f64,
    /// δ_ROI: a trajectory score above it puts the tag inside the ROI (Sec. 3.4.5). Set it from
    /// the ROC of an evaluation; the default is a placeholder for RF-Focus' Γ (range 0.707–1).
    pub roi_threshold: f64,
    /// A tag unseen for longer than this (or seen with a timestamp this far in the past) starts
    /// a new track, ns.
    pub forget_after_ns: i64,
    /// Most tags tracked at once; beyond it the longest-unseen track is dropped (counted).
    pub max_tags: usize,
    /// The region of interest on the belt plane, `[x_min, y_min, x_max, y_max]` in the world
    /// frame, metres (Sec. 3.4.5: a tag is in the ROI when its trajectory is); how a
    /// trajectory partly outside it scores is `roi_rule`'s. `None`: everywhere. Tracking
    /// itself uses every proposal, so an object crossing the border is followed across it.
    pub roi_m: Option<[f64; 4]>,
    /// `rf-focus-coherent` only: the chain is chosen over the last `max(N, chain_samples)`
    /// samples and scored over the last N (ours; 0 or N: the window of the score). More
    /// samples tell parallel objects apart, whose distances change alike over N alone.
    pub chain_samples: usize,
    /// `rf-focus-coherent` only: how C models the multipath phase (default: one per channel
    /// over the window, shared by both antennas).
    pub coherence: CoherenceModel,
    /// How steps outside `roi_m` count; `None`: the method's
    /// [`default_roi_rule`](Method::default_roi_rule).
    pub roi_rule: Option<RoiRule>,
    /// Eq. 3.39 chooses among the proposals inside `roi_m` only (issue 12 item 5 reads the
    /// thesis' pipeline so: "proposals inside the ROI before the best one is chosen"); false:
    /// among every proposal, a step on one outside counting as `roi_rule` says. Methods with
    /// Eq. 3.39's per-frame choice only (not `rf-focus-coherent`, whose chain follows an
    /// object across the ROI's border).
    pub proposals_in_roi: bool,
    /// The methods with Eq. 3.39's per-frame choice report, as the trajectory's box, the most
    /// object-like proposal centred within δ_P/2 of the chosen one (the rule
    /// `rf-focus-coherent` always applies), instead of the chosen proposal itself: one
    /// output-box rule for every method when comparing their localisation (issue 12 item 5).
    /// Default false (the thesis' Eq. 3.40 as written).
    pub snap_output_box: bool,
}

impl Default for FocusParams {
    fn default() -> Self {
        Self {
            samples: 30,
            reach_m: phase_period_distance_m(DEFAULT_BAND_CENTRE_HZ),
            max_speed_mps: 0.0,
            roi_threshold: 0.95,
            forget_after_ns: 2_000_000_000,
            max_tags: 1024,
            roi_m: None,
            roi_rule: None,
            proposals_in_roi: false,
            snap_output_box: false,
            chain_samples: 0,
            coherence: CoherenceModel::default(),
        }
    }
}

impl FocusParams {
    /// Every problem with the values, each naming its field.
    pub fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        if self.samples < 3 {
            p.push(format!(
                "samples = {}: must be at least 3 (Eq. 3.39 needs three)",
                self.samples
            ));
        }
        if !self.reach_m.is_finite() || self.reach_m <= 0.0 {
            p.push(format!(
                "reach_m = {}: must be a positive length",
                self.reach_m
            ));
        }
        if !self.max_speed_mps.is_finite() || self.max_speed_mps < 0.0 {
            p.push(format!(
                "max_speed_mps = {}: must be ≥ 0",
                self.max_speed_mps
            ));
        }
        if !self.roi_threshold.is_finite() {
            p.push("roi_threshold: must be finite".into());
        }
        if self.forget_after_ns <= 0 {
            p.push(format!(
                "forget_after_ns = {}: must be positive",
                self.forget_after_ns
            ));
        }
        if let Some([x0, y0, x1, y1]) = self.roi_m {
            if ![x0, y0, x1, y1].iter().all(|v| v.is_finite()) || x0 >= x1 || y0 >= y1 {
                p.push(format!(
                    "roi_m = [{x0}, {y0}, {x1}, {y1}]: must be finite with min < max"
                ));
            }
        }
        if self.max_tags == 0 {
            p.push("max_tags: must be at least 1".into());
        }
        p
    }
}

/// Everything a tracker is built from.
#[derive(Debug, Clone, PartialEq)]
pub struct FocusSetup {
    /// Constants.
    pub params: FocusParams,
    /// The antenna pair in the world frame (Eq. 3.36).
    pub antennas: AntennaPair,
    /// φ_h*(A, f) (Eq. 3.34).
    pub offsets: PhaseOffsetTable,
    /// Which score to use.
    pub method: Method,
}

/// Why a tracker cannot start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FocusError {
    /// Parameters out of range (every problem listed).
    #[error("focus parameters: {}", .0.join("; "))]
    InvalidParams(Vec<String>),
    /// The antenna pair is unusable.
    #[error("antenna geometry: {0}")]
    Geometry(#[from] GeometryError),
    /// The method needs phase offsets and the table has none for this antenna.
    #[error("method {method} needs the phase offset calibration, and the table has no entry for antenna {antenna}")]
    MissingCalibration {
        /// The method.
        method: Method,
        /// The antenna without entries.
        antenna: u16,
    },
}

/// Inputs skipped and other events, cumulative since the tracker started.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct FocusCounters {
    /// Frames pushed.
    pub frames: u64,
    /// Frames with no usable proposal (their observations are not used).
    pub frames_without_proposals: u64,
    /// Proposals dropped for a non-finite or absurd world point.
    pub proposals_rejected: u64,
    /// Tag observations received.
    pub observations: u64,
    /// Observations with one antenna's read (or none).
    pub one_antenna_only: u64,
    /// Observations whose reads came from ports other than the pair's.
    pub wrong_antenna: u64,
    /// Observations whose two reads were on different channels.
    pub channel_mismatch: u64,
    /// Observations with a non-finite phase or an invalid frequency.
    pub invalid_value: u64,
    /// Observations on a channel the offset table lacks (for methods that need it).
    pub missing_offset: u64,
    /// Observations without RSSI (for RSSI differencing).
    pub missing_rssi: u64,
    /// A second observation of an EPC already seen in the same frame.
    pub duplicate_observations: u64,
    /// Observations not newer than the tag's last sample.
    pub out_of_order: u64,
    /// Tracks dropped for being unseen longer than `forget_after_ns`.
    pub tracks_expired: u64,
    /// Tracks dropped because `max_tags` was reached.
    pub tracks_evicted: u64,
    /// Centre samples for which no triple met δ_P (they count 0 in Eq. 3.41).
    pub infeasible_centres: u64,
    /// Decisions emitted.
    pub decisions: u64,
}

impl FocusCounters {
    /// Field by field, `self + other`: the counts of two trackers one after the other (the
    /// focus task replaces its tracker when the self-calibration installs a calibration).
    pub fn plus(&self, other: &Self) -> Self {
        Self {
            frames: self.frames + other.frames,
            frames_without_proposals: self.frames_without_proposals
                + other.frames_without_proposals,
            proposals_rejected: self.proposals_rejected + other.proposals_rejected,
            observations: self.observations + other.observations,
            one_antenna_only: self.one_antenna_only + other.one_antenna_only,
            wrong_antenna: self.wrong_antenna + other.wrong_antenna,
            channel_mismatch: self.channel_mismatch + other.channel_mismatch,
            invalid_value: self.invalid_value + other.invalid_value,
            missing_offset: self.missing_offset + other.missing_offset,
            missing_rssi: self.missing_rssi + other.missing_rssi,
            duplicate_observations: self.duplicate_observations + other.duplicate_observations,
            out_of_order: self.out_of_order + other.out_of_order,
            tracks_expired: self.tracks_expired + other.tracks_expired,
            tracks_evicted: self.tracks_evicted + other.tracks_evicted,
            infeasible_centres: self.infeasible_centres + other.infeasible_centres,
            decisions: self.decisions + other.decisions,
        }
    }
}

/// One point of a tag's trajectory (Eq. 3.40).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryStep {
    /// The frame time.
    pub t: Timestamp,
    /// The chosen proposal P^ℓ, `None` when no triple met δ_P.
    pub proposal: Option<Proposal>,
    /// Its score Γ(P^ℓ) (0 when none).
    pub score: f64,
    /// The tag's RF half at this frame (both antennas' cleaned reads): what the
    /// self-calibration pairs with the proposal's position.
    pub sample: DualSample,
}

/// The decision about one tag after a new sample of it (Sec. 3.4.5).
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// The tag.
    pub epc: Epc,
    /// The newest sample's frame time.
    pub t: Timestamp,
    /// `score > δ_ROI`.
    pub in_roi: bool,
    /// Γ̄ of Eq. 3.41, in `[0, 1]`.
    pub score: f64,
    /// Eq. 3.40: N − 2 steps, oldest first. The newest step is one sample behind `t`: a
    /// centre choice needs the sample after it.
    pub trajectory: Vec<TrajectoryStep>,
}

impl Decision {
    /// The newest trajectory step that has a proposal: the object's box for an identity.
    pub fn latest(&self) -> Option<&TrajectoryStep> {
        self.trajectory.iter().rev().find(|s| s.proposal.is_some())
    }
}

struct StoredSample {
    t: Timestamp,
    sample: DualSample,
    proposals: Arc<[Proposal]>,
    distances: Arc<[[f64; 2]]>,
    scores: Vec<f64>,
    centre: Option<CentreChoice>,
}

struct Track {
    start: TrackStart,
    last_t: Timestamp,
    samples: VecDeque<StoredSample>,
}

/// RF-Focus over a stream of frames (module doc).
pub struct FocusTracker {
    params: FocusParams,
    antennas: AntennaPair,
    offsets: PhaseOffsetTable,
    scorer: Box<dyn MatchScorer>,
    /// The method: the scorer's, or `RfFocusCoherent` over the `RfFocus` scorer.
    method: Method,
    tracks: HashMap<Epc, Track>,
    counters: FocusCounters,
    scratch: Vec<f64>,
    seen: HashSet<Epc>,
}

impl std::fmt::Debug for FocusTracker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FocusTracker")
            .field("params", &self.params)
            .field("method", &self.scorer.method())
            .field("tracks", &self.tracks.len())
            .field("counters", &self.counters)
            .finish()
    }
}

impl FocusTracker {
    /// A tracker for `setup`'s method.
    ///
    /// # Errors
    /// [`FocusError`]: invalid parameters, an unusable antenna pair, or a method that needs
    /// the offset table with no entry for one of the antennas.
    pub fn new(setup: FocusSetup) -> Result<Self, FocusError> {
        let scorer = setup.method.scorer();
        let mut t = Self::with_scorer(setup.params, setup.antennas, setup.offsets, scorer)?;
        t.method = setup.method;
        Ok(t)
    }

    /// A tracker with any scorer (an evaluation's own variant, say).
    ///
    /// # Errors
    /// Replaces the parameters on a running tracker (SIGHUP): δ_ROI, δ_P, the speed bound,
    /// forgetting and the track limit apply from the next frame; centre choices already made
    /// keep the δ_P they were made with; a new `chain_samples` applies from the next sample.
    /// N cannot change here (the windows would no longer be
    /// N long): build a new tracker for that.
    ///
    /// # Errors
    /// [`FocusError::InvalidParams`] for values out of range or a different N.
    pub fn set_params(&mut self, params: FocusParams) -> Result<(), FocusError> {
        let mut problems = params.problems();
        if params.samples != self.params.samples {
            problems.push(format!(
                "samples = {}: N of a running tracker is {} and cannot change",
                params.samples, self.params.samples
            ));
        }
        if !problems.is_empty() {
            return Err(FocusError::InvalidParams(problems));
        }
        self.params = params;
        Ok(())
    }

    /// As [`FocusTracker::new`].
    pub fn with_scorer(
        params: FocusParams,
        antennas: AntennaPair,
        offsets: PhaseOffsetTable,
        scorer: Box<dyn MatchScorer>,
    ) -> Result<Self, FocusError> {
        let problems = params.problems();
        if !problems.is_empty() {
            return Err(FocusError::InvalidParams(problems));
        }
        antennas.validate()?;
        if scorer.needs_offsets() {
            for a in [antennas.first.port, antennas.second.port] {
                if !offsets.has_antenna(a) {
                    return Err(FocusError::MissingCalibration {
                        method: scorer.method(),
                        antenna: a,
                    });
                }
            }
        }
        Ok(Self {
            params,
            antennas,
            offsets,
            method: scorer.method(),
            scorer,
            tracks: HashMap::new(),
            counters: FocusCounters::default(),
            scratch: Vec::new(),
            seen: HashSet::new(),
        })
    }

    /// The counters so far.
    pub fn counters(&self) -> FocusCounters {
        self.counters
    }

    /// Tags currently tracked.
    pub fn tracked_tags(&self) -> usize {
        self.tracks.len()
    }

    /// The parameters.
    pub fn params(&self) -> &FocusParams {
        &self.params
    }

    /// The method in use.
    pub fn method(&self) -> Method {
        self.method
    }

    /// One frame at time `t`: its proposals (world points on the belt plane) and each tag's
    /// reads matched to it (Eq. 3.37). Returns a decision for each tag that got a new sample
    /// and has N of them (module doc). Frames should come in time order; a tag's sample that is
    /// not newer than its last one is skipped and counted.
    pub fn push_frame(
        &mut self,
        t: Timestamp,
        proposals: &[Proposal],
        tags: &[TagObservation],
    ) -> Vec<Decision> {
        let c = &mut self.counters;
        c.frames += 1;
        self.expire(t);
        let valid: Arc<[Proposal]> = proposals.iter().filter(|p| p.is_valid()).copied().collect();
        let c = &mut self.counters;
        c.proposals_rejected += (proposals.len() - valid.len()) as u64;
        c.observations += tags.len() as u64;
        if valid.is_empty() {
            c.frames_without_proposals += 1;
            return Vec::new();
        }
        let distances: Arc<[[f64; 2]]> = valid
            .iter()
            .map(|p| self.antennas.distances(&p.world))
            .collect();
        let mut decisions = Vec::new();
        self.seen.clear();
        for obs in tags {
            if !self.seen.insert(obs.epc) {
                self.counters.duplicate_observations += 1;
                continue;
            }
            if let Some(d) = self.push_observation(t, obs, &valid, &distances) {
                decisions.push(d);
            }
        }
        self.counters.decisions += decisions.len() as u64;
        decisions
    }

    fn expire(&mut self, t: Timestamp) {
        let forget = self.params.forget_after_ns;
        let before = self.tracks.len();
        self.tracks
            .retain(|_, tr| t.saturating_sub(tr.last_t).saturating_abs() <= forget);
        self.counters.tracks_expired += (before - self.tracks.len()) as u64;
    }

    fn push_observation(
        &mut self,
        t: Timestamp,
        obs: &TagObservation,
        proposals: &Arc<[Proposal]>,
        distances: &Arc<[[f64; 2]]>,
    ) -> Option<Decision> {
        let sample = match dual_sample(t, obs, &self.antennas, &self.offsets) {
            Ok(s) => s,
            Err(skip) => {
                let c = &mut self.counters;
                match skip {
                    SampleSkip::OneAntennaOnly => c.one_antenna_only += 1,
                    SampleSkip::WrongAntenna => c.wrong_antenna += 1,
                    SampleSkip::ChannelMismatch => c.channel_mismatch += 1,
                    SampleSkip::InvalidValue => c.invalid_value += 1,
                }
                return None;
            }
        };
        if let Some(tr) = self.tracks.get(&obs.epc) {
            if t <= tr.last_t {
                self.counters.out_of_order += 1;
                return None;
            }
        }
        // Score against this frame's proposals. A new track starts with this sample.
        let new_start;
        let start = match self.tracks.get(&obs.epc) {
            Some(tr) => &tr.start,
            None => {
                new_start = TrackStart {
                    sample,
                    distances: Arc::clone(distances),
                };
                &new_start
            }
        };
        let mut scores = std::mem::take(&mut self.scratch);
        let input = ScoreInput {
            sample: &sample,
            distances,
            track_start: start,
        };
        if let Err(skip) = self.scorer.score(&input, &mut scores) {
            match skip {
                ScoreSkip::MissingOffset => self.counters.missing_offset += 1,
                ScoreSkip::MissingRssi => self.counters.missing_rssi += 1,
            }
            self.scratch = scores;
            return None;
        }
        if !self.tracks.contains_key(&obs.epc) {
            if self.tracks.len() >= self.params.max_tags {
                self.evict_longest_unseen();
            }
            self.tracks.insert(
                obs.epc,
                Track {
                    start: TrackStart {
                        sample,
                        distances: Arc::clone(distances),
                    },
                    last_t: t,
                    samples: VecDeque::with_capacity(self.params.samples + 1),
                },
            );
        }
        let n = self.params.samples;
        let (reach_m, speed) = (self.params.reach_m, self.params.max_speed_mps);
        let reach = |a: &StoredSample, b: &StoredSample| {
            reach_bound(reach_m, speed, b.t.saturating_sub(a.t))
        };
        let roi_rule = self.roi_rule();
        let kept = self.kept_samples();
        let track = self.tracks.get_mut(&obs.epc)?;
        track.last_t = t;
        track.samples.push_back(StoredSample {
            t,
            sample,
            proposals: Arc::clone(proposals),
            distances: Arc::clone(distances),
            scores,
            centre: None,
        });
        let len = track.samples.len();
        if len >= 3 {
            if let (Some(b), Some(c), Some(a)) = (
                track.samples.get(len - 3),
                track.samples.get(len - 2),
                track.samples.get(len - 1),
            ) {
                let gate = self.params.proposals_in_roi.then_some(self.params.roi_m);
                let choice = best_centre_proposal_among(
                    FrameScores {
                        proposals: &b.proposals,
                        scores: &b.scores,
                    },
                    FrameScores {
                        proposals: &c.proposals,
                        scores: &c.scores,
                    },
                    FrameScores {
                        proposals: &a.proposals,
                        scores: &a.scores,
                    },
                    reach(b, c),
                    reach(c, a),
                    |p| gate.is_none_or(|roi| in_region(roi, p)),
                );
                if choice.is_none() {
                    self.counters.infeasible_centres += 1;
                }
                if let Some(c) = track.samples.get_mut(len - 2) {
                    c.centre = choice;
                }
            }
        }
        // A while, not an if: a reload may have shortened the window.
        while track.samples.len() > kept {
            if let Some(old) = track.samples.pop_front() {
                self.scratch = old.scores;
            }
        }
        let len = track.samples.len();
        if len < n {
            return None;
        }
        if self.method == Method::RfFocusCoherent {
            let all: Vec<&StoredSample> = track.samples.iter().collect();
            // The chain is chosen over up to `chain_samples` samples, scored over the last N.
            let model = self.params.coherence;
            let (window_coherence, chain) = best_coherent_chain(&all, reach_m, speed, model);
            let samples = all.get(len - n..).unwrap_or_default();
            let chain = chain.get(len - n..).unwrap_or_default();
            let roi = self.params.roi_m;
            let inside = |s: &&StoredSample, c: &Option<usize>| proposal_in_roi(s, *c, roi);
            // C over the last N: the search's own value when it looked at N samples only.
            let coherence_of = |chain: &[Option<usize>]| {
                let mut steps = Vec::with_capacity(n);
                fill_steps(&mut steps, samples, chain);
                trajectory_coherence_with(&steps, model)
            };
            let last_n = || {
                if len == n || window_coherence <= 0.0 {
                    window_coherence
                } else {
                    coherence_of(chain)
                }
            };
            let score = match roi_rule {
                _ if roi.is_none() => last_n(),
                RoiRule::Majority => {
                    let k = samples
                        .iter()
                        .zip(chain)
                        .filter(|(s, c)| inside(s, c))
                        .count();
                    last_n() * roi_weight(k as f64 / n as f64)
                }
                RoiRule::OutsideIsMissing => {
                    let gated: Vec<Option<usize>> = samples
                        .iter()
                        .zip(chain)
                        .map(|(s, c)| c.filter(|_| inside(s, c)))
                        .collect();
                    coherence_of(&gated)
                }
            };
            let trajectory = samples
                .iter()
                .zip(chain)
                .take(n - 1)
                .skip(1)
                .map(|(s, c)| {
                    // The object is the chain's; its box, the most object-like proposal
                    // (proposals come best objectness first) centred on the same spot.
                    let j = c.map(|j| most_objectlike_near(&s.proposals, j, reach_m / 2.0));
                    TrajectoryStep {
                        t: s.t,
                        proposal: j.and_then(|j| s.proposals.get(j).copied()),
                        score: j.and_then(|j| s.scores.get(j).copied()).unwrap_or(0.0),
                        sample: s.sample,
                    }
                })
                .collect();
            return Some(Decision {
                epc: obs.epc,
                t,
                in_roi: is_in_roi(score, self.params.roi_threshold),
                score,
                trajectory,
            });
        }
        let roi = self.params.roi_m;
        let interior = track.samples.range(len - n + 1..len - 1);
        let inside = |s: &StoredSample| proposal_in_roi(s, s.centre.map(|c| c.index), roi);
        let score = match roi_rule {
            RoiRule::Majority => {
                let centres: Vec<Option<CentreChoice>> =
                    interior.clone().map(|s| s.centre).collect();
                let k = interior.clone().filter(|s| inside(s)).count();
                trajectory_score(&centres) * roi_weight(k as f64 / (n - 2) as f64)
            }
            RoiRule::OutsideIsMissing => {
                let centres: Vec<Option<CentreChoice>> = interior
                    .clone()
                    .map(|s| s.centre.filter(|_| inside(s)))
                    .collect();
                trajectory_score(&centres)
            }
        };
        let snap = self.params.snap_output_box;
        let trajectory = interior
            .map(|s| {
                // The chosen proposal's box, or (`snap_output_box`) the most object-like
                // proposal centred on the same spot, as rf-focus-coherent reports.
                let j = s.centre.map(|c| {
                    if snap {
                        most_objectlike_near(&s.proposals, c.index, reach_m / 2.0)
                    } else {
                        c.index
                    }
                });
                TrajectoryStep {
                    t: s.t,
                    proposal: j.and_then(|j| s.proposals.get(j).copied()),
                    score: s.centre.map_or(0.0, |c| c.centre_score),
                    sample: s.sample,
                }
            })
            .collect();
        Some(Decision {
            epc: obs.epc,
            t,
            in_roi: is_in_roi(score, self.params.roi_threshold),
            score,
            trajectory,
        })
    }

    /// Samples kept per track: N, or `chain_samples` when it is longer (rf-focus-coherent).
    fn kept_samples(&self) -> usize {
        if self.method == Method::RfFocusCoherent {
            self.params.samples.max(self.params.chain_samples)
        } else {
            self.params.samples
        }
    }

    /// The ROI rule in force: the parameter's, or the method's default.
    pub fn roi_rule(&self) -> RoiRule {
        self.params
            .roi_rule
            .unwrap_or_else(|| self.method.default_roi_rule())
    }

    fn evict_longest_unseen(&mut self) {
        if let Some(epc) = self
            .tracks
            .iter()
            .min_by_key(|(_, tr)| tr.last_t)
            .map(|(e, _)| *e)
        {
            self.tracks.remove(&epc);
            self.counters.tracks_evicted += 1;
        }
    }
}

/// `rf-focus-coherent`'s trajectory over a tag's window (coherence.rs): from each proposal of
/// the middle sample, the chain that follows the nearest proposal within the reachability
/// bound into the samples before and after it (a sample without one keeps the chain where it
/// was, and the bound grows with the time since); the chain whose phase residuals are the
/// most coherent wins. Returns its C and, per sample, its proposal index. O(M² N).
///
/// The chain is chosen over all its steps, inside the ROI or not; the caller weights its score
/// by the ROI. Choosing it by a score with the ROI in it would prefer, for a tag on an object
/// that is leaving the ROI, another object that stays inside.
fn best_coherent_chain(
    samples: &[&StoredSample],
    reach_m: f64,
    max_speed_mps: f64,
    model: CoherenceModel,
) -> (f64, Vec<Option<usize>>) {
    let n = samples.len();
    let mid = n / 2;
    let mut best: (f64, Vec<Option<usize>>) = (0.0, vec![None; n]);
    let Some(centre) = samples.get(mid) else {
        return best;
    };
    let mut chain = vec![None; n];
    let mut steps = Vec::with_capacity(n);
    for (j0, start) in centre.proposals.iter().enumerate() {
        chain.iter_mut().for_each(|c| *c = None);
        if let Some(c) = chain.get_mut(mid) {
            *c = Some(j0);
        }
        follow_chain(
            samples,
            mid + 1..n,
            start,
            centre.t,
            reach_m,
            max_speed_mps,
            &mut chain,
        );
        follow_chain(
            samples,
            (0..mid).rev(),
            start,
            centre.t,
            reach_m,
            max_speed_mps,
            &mut chain,
        );
        fill_steps(&mut steps, samples, &chain);
        let c = trajectory_coherence_with(&steps, model);
        if c > best.0 {
            best = (c, chain.clone());
        }
    }
    best
}

/// Whether sample `s`'s proposal `j` lies in `roi` (no proposal: no).
fn proposal_in_roi(s: &StoredSample, j: Option<usize>, roi: Option<[f64; 4]>) -> bool {
    j.and_then(|j| s.proposals.get(j))
        .is_some_and(|p| in_region(roi, &p.world))
}

/// The coherence steps of `chain` over `samples`.
fn fill_steps(steps: &mut Vec<CoherenceStep>, samples: &[&StoredSample], chain: &[Option<usize>]) {
    steps.clear();
    steps.extend(samples.iter().zip(chain).map(|(s, c)| CoherenceStep {
        sample: s.sample,
        distances_m: c.and_then(|j| s.distances.get(j).copied()),
    }));
}

/// The first proposal (best objectness: the vision side orders them so) whose centroid lies
/// within `radius_m` of proposal `j`'s; `j` itself when none comes before it.
fn most_objectlike_near(proposals: &[Proposal], j: usize, radius_m: f64) -> usize {
    let Some(at) = proposals.get(j) else { return j };
    proposals
        .iter()
        .take(j)
        .position(|p| (p.world - at.world).norm() <= radius_m)
        .unwrap_or(j)
}

/// Extends `chain` from `start` (the middle sample's proposal, at `start_t`) through the samples
/// `order` visits: in each, the proposal within the reachability bound that overlaps the last
/// linked box most (a nearer but smaller box is another part of the object); a sample without
/// one keeps the chain where it was, and the bound grows with the time since.
fn follow_chain(
    samples: &[&StoredSample],
    order: impl Iterator<Item = usize>,
    start: &Proposal,
    start_t: Timestamp,
    reach_m: f64,
    max_speed_mps: f64,
    chain: &mut [Option<usize>],
) {
    let (mut at, mut at_t) = (*start, start_t);
    for l in order {
        let Some(s) = samples.get(l) else { continue };
        let bound = reach_bound(reach_m, max_speed_mps, (s.t - at_t).abs());
        let next = s
            .proposals
            .iter()
            .enumerate()
            .filter(|(_, p)| (p.world - at.world).norm() <= bound)
            .map(|(j, p)| (j, p, box_iou(&p.bbox, &at.bbox)))
            .filter(|(_, _, iou)| *iou >= MIN_LINK_IOU)
            .max_by(|a, b| a.2.total_cmp(&b.2));
        if let Some((j, p, _)) = next {
            if let Some(c) = chain.get_mut(l) {
                *c = Some(j);
            }
            at = *p;
            at_t = s.t;
        }
    }
}

/// Least overlap of two boxes for `rf-focus-coherent`'s chain to take them for one object in
/// successive frames (assumed: half of what a detection counts as a hit, IoU 0.5).
const MIN_LINK_IOU: f64 = 0.25;

/// Intersection over union of two boxes (origin + size), 0 when either is empty.
fn box_iou(a: &crate::results::PixelBox, b: &crate::results::PixelBox) -> f64 {
    use crate::vision::{metrics::iou, PixelBox};
    iou(&PixelBox::from_result_box(a), &PixelBox::from_result_box(b))
}

/// Whether `p` lies in `roi` (`[x_min, y_min, x_max, y_max]`; `None`: everywhere).
pub fn in_region(roi: Option<[f64; 4]>, p: &nalgebra::Point3<f64>) -> bool {
    roi.is_none_or(|[x0, y0, x1, y1]| (x0..=x1).contains(&p.x) && (y0..=y1).contains(&p.y))
}

/// δ_P between two samples `dt_ns` apart: `max(δ_P, v·Δt)` (see [`FocusParams::max_speed_mps`]).
pub fn reach_bound(reach_m: f64, max_speed_mps: f64, dt_ns: i64) -> f64 {
    let dt_s = dt_ns.max(0) as f64 * 1e-9;
    reach_m.max(max_speed_mps * dt_s)
}

#[cfg(test)]
mod tests;
