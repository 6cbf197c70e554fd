//! Self-calibration from conveyor traffic (ours, beyond the thesis): the hardware phase offsets
//! φ_h*(A, f) of Eq. 3.34–3.35 and the antenna positions of Eq. 3.36, estimated online from
//! tags the focus task has matched to boxes.
//!
//! The camera gives each matched box's centroid on the belt plane lifted to the tags' height
//! (Sec. 3.4.2), so a matched tag is a tag at a known distance `d = |X − A|` from each antenna,
//! and Eq. 3.34–3.35 applies to ordinary traffic: per (antenna port, channel),
//!
//! ```text
//! xᵢ = φ(Tᵢ, f) − 4πf·|Xᵢ − A|/c          (mod π: cleaned phases, Eq. 3.6)
//! φ_h*(A, f) = argmax_φ Σᵢ |cos(xᵢ − φ)|  (Eq. 3.34), then a trimmed circular mean mod π
//! ```
//!
//! Everything is mod π, as the thesis' cleaned phases are: an offset wrong by π/2 (the most a
//! mod-π offset can be wrong) is as recoverable as one wrong by 0.01 rad, and no π ambiguity is
//! ever resolved (none needs to be: Eq. 3.38 uses the table mod π).
//!
//! Robustness, in three layers:
//! 1. **Per trajectory, an offset-free consensus test** ([`trajectory_coherence_per_antenna`]):
//!    within one channel and one antenna, a right match's residuals xᵢ along its trajectory are
//!    one constant (the offset plus slowly changing multipath) whatever the offset is; a wrong
//!    match's drift as the wrong box's distances change unlike the tag's. A trajectory whose
//!    per-antenna runs are not coherent is refused whole.
//! 2. **Per channel, trimming**: the exact |cos| maximiser (heavy-tailed by construction: a term
//!    contributes at most 1) starts a circular mean mod π over the samples within
//!    `inlier_rad` of it, iterated twice; a channel whose inliers are fewer than
//!    `min_inlier_fraction` of its samples has no consensus and is not ready.
//! 3. **Over time, a convergence rule** ([`SelfCalibration::update`]): an estimate is offered
//!    only when every expected channel is ready, its inlier RMS is below
//!    `max_residual_rms_rad`, and no channel moved more than `stable_rad` since the previous
//!    update; a move beyond `drift_rad` after convergence is drift, and
//!    `max_unconverged_updates` updates with every channel sampled and no convergence is
//!    non-convergence. Both keep the
//!    old calibration. An offered estimate replaces the loaded one only when its robust
//!    residual ([`truncated_rms`]) over the same samples is lower by `min_improvement_rad`.
//!
//! Antenna positions ([`refine_antenna_position`]): Gauss–Newton with the per-channel offsets
//! projected out (variable projection: each residual's Jacobian is centred on its channel's
//! mean), a bounded step, and only along the directions the samples determine: the normal
//! matrix is eigen-decomposed and a direction whose standard error `σ / √λ` exceeds
//! `max_position_sigma_m` is left as loaded. Tags crossing a belt 1.7 m below a ceiling antenna
//! fix its position along and across the belt to millimetres but not its height (every
//! distance changes alike: the offsets absorb it), so the height is usually left alone; a
//! geometry that determines no direction (all samples at one point) is refused.

use std::collections::{BTreeMap, VecDeque};

use nalgebra::{Matrix3, Point3, SymmetricEigen, Vector3};

use super::super::abs_cos::maximise_abs_cos_sum;
use super::super::offsets::{OffsetEntry, PhaseOffsetTable, FREQUENCY_MATCH_TOLERANCE_HZ};
use super::super::phase::{
    is_valid_frequency, mean_phase_mod_pi, round_trip_phase, wrap_half_pi, wrap_pi,
    SPEED_OF_LIGHT_MPS,
};

/// Fewest samples of one (antenna, channel) along a trajectory that the consensus test uses
/// (as `coherence::MIN_RUN`: one or two values are always explained exactly).
pub const MIN_RUN: usize = 3;

/// One antenna's read of a matched tag at one frame: plain data.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseSample {
    /// Reader antenna port, 1-based.
    pub antenna: u16,
    /// Hop-table channel, 1-based.
    pub channel: u16,
    /// Carrier, Hz.
    pub frequency_hz: f64,
    /// Cleaned phase (Eq. 3.6), `[0, π)`.
    pub phase_rad: f64,
    /// Where the camera puts the tag (the matched box's centroid at the tags' height), in the
    /// antennas' frame, m.
    pub tag_m: Point3<f64>,
}

/// The constants of the self-calibration (defaults: ours, chosen on training seeds; see
/// docs/RESULTS.md, "Self-calibration").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SelfCalParams {
    /// Samples kept per (antenna, channel), newest: older ones drop out, so the estimate
    /// follows a slow change of the hardware.
    pub window: usize,
    /// Fewest samples for a channel to be estimated.
    pub min_samples: usize,
    /// Half-width of the inlier band around a channel's offset, rad.
    pub inlier_rad: f64,
    /// Fewest inliers, as a fraction of a channel's samples, for a consensus.
    pub min_inlier_fraction: f64,
    /// Largest inlier RMS of a converged channel, rad.
    pub max_residual_rms_rad: f64,
    /// Largest move of any channel between two updates for the estimate to count as stable, rad.
    pub stable_rad: f64,
    /// A move larger than this after convergence is drift, rad.
    pub drift_rad: f64,
    /// Updates in a row with every channel sampled but no convergence before the state is
    /// [`SelfCalState::NotConverging`].
    pub max_unconverged_updates: u32,
    /// How much lower the new estimate's robust residual must be than the loaded
    /// calibration's for it to be offered, rad.
    pub min_improvement_rad: f64,
    /// Fewest per-antenna coherence ([`trajectory_coherence_per_antenna`]) of a trajectory
    /// for its samples to be used, in `[0, 1]`.
    pub min_trajectory_coherence: f64,
    /// Refine the antenna positions too.
    pub refine_antennas: bool,
    /// Largest total move of an antenna from its loaded position, m; beyond it the
    /// refinement is refused.
    pub max_antenna_shift_m: f64,
    /// Largest standard error of a refined direction, m; directions worse than it are kept
    /// as loaded.
    pub max_position_sigma_m: f64,
}

impl Default for SelfCalParams {
    fn default() -> Self {
        Self {
            window: 600,
            min_samples: 40,
            inlier_rad: 0.5,
            min_inlier_fraction: 0.5,
            max_residual_rms_rad: 0.35,
            stable_rad: 0.05,
            drift_rad: 0.3,
            max_unconverged_updates: 30,
            min_improvement_rad: 0.005,
            min_trajectory_coherence: 0.9,
            refine_antennas: true,
            max_antenna_shift_m: 0.05,
            max_position_sigma_m: 0.002,
        }
    }
}

impl SelfCalParams {
    /// Every problem with the values, each naming its field.
    pub fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        if self.window == 0 || self.min_samples == 0 || self.min_samples > self.window {
            p.push(format!(
                "min_samples = {}, window = {}: need 1 <= min_samples <= window",
                self.min_samples, self.window
            ));
        }
        let rad = |name: &str, v: f64, hi: f64, p: &mut Vec<String>| {
            if !(v.is_finite() && v > 0.0 && v <= hi) {
                p.push(format!("{name} = {v}: must be in (0, {hi}]"));
            }
        };
        rad(
            "inlier_rad",
            self.inlier_rad,
            std::f64::consts::FRAC_PI_2,
            &mut p,
        );
        rad(
            "max_residual_rms_rad",
            self.max_residual_rms_rad,
            1.0,
            &mut p,
        );
        rad("stable_rad", self.stable_rad, 1.0, &mut p);
        rad(
            "drift_rad",
            self.drift_rad,
            std::f64::consts::FRAC_PI_2,
            &mut p,
        );
        rad("max_antenna_shift_m", self.max_antenna_shift_m, 1.0, &mut p);
        rad(
            "max_position_sigma_m",
            self.max_position_sigma_m,
            0.1,
            &mut p,
        );
        for (name, v) in [
            ("min_inlier_fraction", self.min_inlier_fraction),
            ("min_trajectory_coherence", self.min_trajectory_coherence),
        ] {
            if !(0.0..=1.0).contains(&v) {
                p.push(format!("{name} = {v}: must be in [0, 1]"));
            }
        }
        if !(self.min_improvement_rad.is_finite() && self.min_improvement_rad >= 0.0) {
            p.push(format!(
                "min_improvement_rad = {}: must be >= 0",
                self.min_improvement_rad
            ));
        }
        if self.stable_rad >= self.drift_rad {
            p.push(format!(
                "stable_rad = {} must be below drift_rad = {}",
                self.stable_rad, self.drift_rad
            ));
        }
        p
    }
}

/// Where the self-calibration stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SelfCalState {
    /// Not enabled.
    #[default]
    Off,
    /// Some expected channel has fewer than `min_samples` samples.
    Collecting,
    /// Every channel has its samples, but some has no consensus yet, or the estimate still
    /// moves more than `stable_rad`, or its residual is too high.
    Converging,
    /// Stable, residual within bounds.
    Converged,
    /// Moved more than `drift_rad` after having converged: the old calibration is kept.
    Drifting,
    /// `max_unconverged_updates` updates in a row with every channel sampled and no
    /// convergence.
    NotConverging,
}

impl SelfCalState {
    /// The state as a number (status payload): Off 0, Collecting 1, Converging 2, Converged
    /// 3, Drifting 4, NotConverging 5.
    pub fn code(self) -> u8 {
        match self {
            Self::Off => 0,
            Self::Collecting => 1,
            Self::Converging => 2,
            Self::Converged => 3,
            Self::Drifting => 4,
            Self::NotConverging => 5,
        }
    }

    /// The inverse of [`Self::code`]; `None` for an unknown code.
    pub fn from_code(c: u8) -> Option<Self> {
        Some(match c {
            0 => Self::Off,
            1 => Self::Collecting,
            2 => Self::Converging,
            3 => Self::Converged,
            4 => Self::Drifting,
            5 => Self::NotConverging,
            _ => return None,
        })
    }

    /// The state's name, as the status JSON spells it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Off => "off",
            Self::Collecting => "collecting",
            Self::Converging => "converging",
            Self::Converged => "converged",
            Self::Drifting => "drifting",
            Self::NotConverging => "not_converging",
        }
    }
}

/// Why a self-calibration cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SelfCalError {
    /// Parameters out of range (every problem listed).
    #[error("self-calibration parameters: {}", .0.join("; "))]
    InvalidParams(Vec<String>),
    /// An antenna position is not finite, or two antennas share a port.
    #[error("self-calibration: antenna port {0}: position not finite or port given twice")]
    InvalidAntenna(u16),
}

/// The per-antenna consensus of one trajectory: per (antenna, channel) run of at least
/// [`MIN_RUN`] samples, `max_φ Σ |cos(xᵢ − φ)|` (Eq. 3.34's objective, each antenna and
/// channel with its own constant, so the offsets do not enter), summed and divided by the
/// samples in those runs: in `[0, 1]`, 1 when every run's residuals are one constant. `None`
/// when no run is long enough, or a sample's antenna is not in `antennas`.
pub fn trajectory_coherence_per_antenna(
    samples: &[PhaseSample],
    antennas: &BTreeMap<u16, Point3<f64>>,
) -> Option<f64> {
    let mut runs: BTreeMap<(u16, u16), Vec<f64>> = BTreeMap::new();
    for s in samples {
        let a = antennas.get(&s.antenna)?;
        let d = (s.tag_m - a).norm();
        runs.entry((s.antenna, s.channel))
            .or_default()
            .push(s.phase_rad - round_trip_phase(s.frequency_hz, d));
    }
    let (mut value, mut n) = (0.0, 0usize);
    for xs in runs.values().filter(|xs| xs.len() >= MIN_RUN) {
        value += maximise_abs_cos_sum(xs)?.value;
        n += xs.len();
    }
    (n > 0).then(|| (value / n as f64).clamp(0.0, 1.0))
}

/// The fit of one (antenna, channel).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelFit {
    /// Port.
    pub antenna: u16,
    /// Channel.
    pub channel: u16,
    /// Carrier, Hz.
    pub frequency_hz: f64,
    /// φ_h*, `[0, π)`.
    pub offset_rad: f64,
    /// Samples in the window.
    pub samples: usize,
    /// Of which within `inlier_rad` of the offset.
    pub inliers: usize,
    /// RMS of the inliers' residuals, rad.
    pub inlier_rms_rad: f64,
}

/// Eq. 3.34 on `xs` (residuals before the offset), then a circular mean mod π over the
/// samples within `inlier_rad` of it, twice: `(offset, inliers, inlier RMS)`. `None` when
/// `xs` is empty or not finite.
pub fn trimmed_offset_mod_pi(xs: &[f64], inlier_rad: f64) -> Option<(f64, usize, f64)> {
    let mut phi = maximise_abs_cos_sum(xs)?.phi;
    let mut inliers: Vec<f64> = Vec::with_capacity(xs.len());
    for _ in 0..2 {
        inliers.clear();
        inliers.extend(
            xs.iter()
                .copied()
                .filter(|&x| wrap_half_pi(x - phi).abs() <= inlier_rad),
        );
        match mean_phase_mod_pi(&inliers) {
            Some((m, _)) => phi = m,
            None => break,
        }
    }
    let n = xs
        .iter()
        .filter(|&&x| wrap_half_pi(x - phi).abs() <= inlier_rad)
        .count();
    let ss: f64 = xs
        .iter()
        .map(|&x| wrap_half_pi(x - phi))
        .filter(|r| r.abs() <= inlier_rad)
        .map(|r| r * r)
        .sum();
    let rms = if n > 0 { (ss / n as f64).sqrt() } else { 0.0 };
    Some((wrap_pi(phi), n, rms))
}

/// The robust residual of residuals `r` (already wrapped into `(−π/2, π/2]`):
/// `√(mean(min(r², τ²)))`, rad: an RMS in which a wrong match counts at most `τ`. 0 for none.
pub fn truncated_rms(r: impl Iterator<Item = f64>, tau: f64) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in r {
        s += (x * x).min(tau * tau);
        n += 1;
    }
    if n == 0 {
        0.0
    } else {
        (s / n as f64).sqrt()
    }
}

/// What [`refine_antenna_position`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Refinement {
    /// The refined position, the directions (of 3) that were refined, and the largest
    /// standard error among them, m.
    Refined {
        /// New position.
        position: Point3<f64>,
        /// Directions determined by the samples (0 of 3 is [`Refinement::IllConditioned`]).
        directions: usize,
        /// Largest standard error of a refined direction, m.
        sigma_m: f64,
    },
    /// No direction is determined to `max_position_sigma_m`: the geometry is singular.
    IllConditioned,
    /// The refinement would move the antenna more than `max_antenna_shift_m` from where it
    /// was loaded: refused.
    TooFar {
        /// How far, m.
        shift_m: f64,
    },
    /// Fewer than `min_samples` inliers.
    TooFewSamples,
}

/// One antenna's samples, as the refinement takes them: per channel, its carrier and
/// `(cleaned phase, tag position)`.
pub type ChannelSamples<'a> = Vec<(f64, &'a [(f64, Point3<f64>)])>;

/// Eq. 3.36-style refinement of one antenna's position from matched samples (module doc):
/// Gauss–Newton on `rᵢ = wrap(xᵢ(A) − φ_c(A))` with `φ_c` projected out (the Jacobian row
/// `−(gᵢ − ḡ_c)`, `gᵢ = (4πfᵢ/c)·(A − Xᵢ)/|A − Xᵢ|`), inliers fixed at the start, steps
/// bounded to 5 mm, only along the eigen-directions of `JᵀJ` whose standard error
/// `σ/√λ ≤ max_position_sigma_m` (σ the inlier RMS), at most 20 iterations.
pub fn refine_antenna_position(
    channels: &ChannelSamples<'_>,
    start: Point3<f64>,
    loaded: Point3<f64>,
    p: &SelfCalParams,
) -> Refinement {
    const MAX_STEP_M: f64 = 0.005;
    // Inliers at the start, per channel.
    let residuals = |a: &Point3<f64>, f: f64, s: &[(f64, Point3<f64>)]| -> Vec<f64> {
        s.iter()
            .map(|(ph, x)| ph - round_trip_phase(f, (x - a).norm()))
            .collect()
    };
    let mut sets: Vec<(f64, Vec<Point3<f64>>, Vec<f64>)> = Vec::new();
    let mut count = 0;
    for &(f, s) in channels {
        let xs = residuals(&start, f, s);
        let Some((phi, _, _)) = trimmed_offset_mod_pi(&xs, p.inlier_rad) else {
            continue;
        };
        let (pts, phs): (Vec<_>, Vec<_>) = s
            .iter()
            .zip(&xs)
            .filter(|(_, &x)| wrap_half_pi(x - phi).abs() <= p.inlier_rad)
            .map(|((ph, x), _)| (*x, *ph))
            .unzip();
        count += pts.len();
        if pts.len() >= 2 {
            sets.push((f, pts, phs));
        }
    }
    if count < p.min_samples {
        return Refinement::TooFewSamples;
    }
    // Cost, normal matrix and gradient at `a`.
    let linearise = |a: &Point3<f64>| -> (f64, Matrix3<f64>, Vector3<f64>, usize) {
        let (mut cost, mut h, mut b, mut n) = (0.0, Matrix3::zeros(), Vector3::zeros(), 0);
        for (f, pts, phs) in &sets {
            let k = 4.0 * std::f64::consts::PI * f / SPEED_OF_LIGHT_MPS;
            let xs: Vec<f64> = pts
                .iter()
                .zip(phs)
                .map(|(x, ph)| ph - round_trip_phase(*f, (x - a).norm()))
                .collect();
            let Some((phi, _)) = mean_phase_mod_pi(&xs) else {
                continue;
            };
            let gs: Vec<Vector3<f64>> = pts
                .iter()
                .map(|x| {
                    let v = a - x;
                    v * (k / v.norm().max(1e-9))
                })
                .collect();
            let mean_g = gs.iter().sum::<Vector3<f64>>() / gs.len() as f64;
            for (x, g) in xs.iter().zip(&gs) {
                let r = wrap_half_pi(x - phi);
                let j = -(g - mean_g);
                cost += r * r;
                h += j * j.transpose();
                b += j * r;
                n += 1;
            }
        }
        (cost, h, b, n)
    };
    let mut a = start;
    let (mut cost, mut h, mut b, n) = linearise(&a);
    let dof = n.saturating_sub(sets.len() + 3).max(1) as f64;
    let mut sigma_max = 0.0;
    let mut directions = 0;
    for _ in 0..20 {
        let sigma = (cost / dof).sqrt().max(1e-3);
        let eig = SymmetricEigen::new(h);
        let mut step = Vector3::zeros();
        directions = 0;
        sigma_max = 0.0f64;
        for i in 0..3 {
            let lambda = eig.eigenvalues[i];
            if lambda <= 0.0 {
                continue;
            }
            let se = sigma / lambda.sqrt();
            if se > p.max_position_sigma_m {
                continue;
            }
            directions += 1;
            sigma_max = sigma_max.max(se);
            let v = eig.eigenvectors.column(i);
            step -= v * (v.dot(&b) / lambda);
        }
        if directions == 0 {
            return Refinement::IllConditioned;
        }
        if step.norm() > MAX_STEP_M {
            step *= MAX_STEP_M / step.norm();
        }
        // Backtrack until the cost does not increase.
        let mut accepted = false;
        for _ in 0..6 {
            let cand = a + step;
            let (c2, h2, b2, _) = linearise(&cand);
            if c2 <= cost {
                a = cand;
                (cost, h, b) = (c2, h2, b2);
                accepted = true;
                break;
            }
            step *= 0.5;
        }
        if !accepted || step.norm() < 1e-6 {
            break;
        }
    }
    let shift_m = (a - loaded).norm();
    if shift_m > p.max_antenna_shift_m {
        return Refinement::TooFar { shift_m };
    }
    Refinement::Refined {
        position: a,
        directions,
        sigma_m: sigma_max,
    }
}

/// The samples of one (antenna, channel).
#[derive(Debug, Clone)]
struct Window {
    frequency_hz: f64,
    samples: VecDeque<(f64, Point3<f64>)>,
}

/// A calibration the self-calibration offers: the offset table and the antenna positions
/// (port, position) it was estimated with.
pub type Candidate = (PhaseOffsetTable, Vec<(u16, Point3<f64>)>);

/// One antenna's samples as owned data: per channel, its carrier and `(phase, position)`.
type OwnedChannels = Vec<(f64, Vec<(f64, Point3<f64>)>)>;

/// What one [`SelfCalibration::update`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct SelfCalReport {
    /// The state after this update.
    pub state: SelfCalState,
    /// Channels (of every port) estimated with a consensus.
    pub channels_ready: usize,
    /// Channels expected: the loaded table's for these ports, and any seen.
    pub channels: usize,
    /// Samples in the windows.
    pub samples: usize,
    /// The new estimate's robust residual ([`truncated_rms`] at `inlier_rad`) over the
    /// windows, rad (0 before any channel is ready).
    pub residual_rms_rad: f64,
    /// The loaded calibration's, over the same samples, rad.
    pub loaded_residual_rms_rad: f64,
    /// Largest move of a channel's offset since the previous update, rad (π/2 for a channel
    /// estimated for the first time).
    pub max_change_rad: f64,
    /// Per channel.
    pub fits: Vec<ChannelFit>,
    /// Per port: the refinement's outcome (empty when refinement is off).
    pub antennas: Vec<(u16, Refinement)>,
    /// Offered when [`SelfCalState::Converged`] and better than the loaded calibration by
    /// `min_improvement_rad`: the table and the antenna positions to use.
    pub candidate: Option<Candidate>,
}

/// The accumulator and its state (module doc).
#[derive(Debug, Clone)]
pub struct SelfCalibration {
    params: SelfCalParams,
    /// Positions as loaded (the refinement's bound is from these).
    loaded_antennas: BTreeMap<u16, Point3<f64>>,
    /// Current estimate of the positions (the samples' distances are from these).
    antennas: BTreeMap<u16, Point3<f64>>,
    windows: BTreeMap<(u16, u16), Window>,
    previous: BTreeMap<(u16, u16), f64>,
    state: SelfCalState,
    converged_once: bool,
    unconverged: u32,
    /// Trajectories used and refused by the consensus test.
    trajectories_used: u64,
    trajectories_refused: u64,
    /// Samples dropped: unknown antenna, invalid value, another frequency on a channel.
    samples_dropped: u64,
}

impl SelfCalibration {
    /// A self-calibration of the antennas `antennas` (port, loaded position).
    ///
    /// # Errors
    /// [`SelfCalError`] for parameters out of range or a bad antenna.
    pub fn new(
        params: SelfCalParams,
        antennas: &[(u16, Point3<f64>)],
    ) -> Result<Self, SelfCalError> {
        let problems = params.problems();
        if !problems.is_empty() {
            return Err(SelfCalError::InvalidParams(problems));
        }
        let mut map = BTreeMap::new();
        for &(port, pos) in antennas {
            if !pos.iter().all(|c| c.is_finite()) || map.insert(port, pos).is_some() {
                return Err(SelfCalError::InvalidAntenna(port));
            }
        }
        Ok(Self {
            params,
            loaded_antennas: map.clone(),
            antennas: map,
            windows: BTreeMap::new(),
            previous: BTreeMap::new(),
            state: SelfCalState::Collecting,
            converged_once: false,
            unconverged: 0,
            trajectories_used: 0,
            trajectories_refused: 0,
            samples_dropped: 0,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &SelfCalParams {
        &self.params
    }

    /// The state after the last update.
    pub fn state(&self) -> SelfCalState {
        self.state
    }

    /// `(used, refused)` trajectories so far.
    pub fn trajectories(&self) -> (u64, u64) {
        (self.trajectories_used, self.trajectories_refused)
    }

    /// The current antenna position estimates.
    pub fn antennas(&self) -> &BTreeMap<u16, Point3<f64>> {
        &self.antennas
    }

    /// Offers one matched trajectory's samples: used when its per-antenna coherence
    /// ([`trajectory_coherence_per_antenna`]) is at least `min_trajectory_coherence`, refused
    /// (counted) otherwise; the whole trajectory is tested, `samples[keep_from..]` added (a
    /// trajectory that slides by one sample per decision adds each sample once). Returns
    /// whether it was used.
    pub fn add_trajectory(&mut self, samples: &[PhaseSample], keep_from: usize) -> bool {
        let ok = trajectory_coherence_per_antenna(samples, &self.antennas)
            .is_some_and(|c| c >= self.params.min_trajectory_coherence);
        if !ok {
            self.trajectories_refused += 1;
            return false;
        }
        self.trajectories_used += 1;
        for s in samples.get(keep_from..).unwrap_or_default() {
            self.add_sample(s);
        }
        true
    }

    /// Adds one sample without the consensus test (the caller vouches for the match).
    /// Dropped (counted) when its antenna is unknown, a value is not finite or the channel
    /// was seen at another frequency.
    pub fn add_sample(&mut self, s: &PhaseSample) {
        let valid = self.antennas.contains_key(&s.antenna)
            && s.phase_rad.is_finite()
            && is_valid_frequency(s.frequency_hz)
            && s.tag_m.iter().all(|c| c.is_finite());
        if !valid {
            self.samples_dropped += 1;
            return;
        }
        let w = self
            .windows
            .entry((s.antenna, s.channel))
            .or_insert_with(|| Window {
                frequency_hz: s.frequency_hz,
                samples: VecDeque::new(),
            });
        if (w.frequency_hz - s.frequency_hz).abs() > FREQUENCY_MATCH_TOLERANCE_HZ {
            self.samples_dropped += 1;
            return;
        }
        if w.samples.len() == self.params.window {
            w.samples.pop_front();
        }
        w.samples.push_back((wrap_pi(s.phase_rad), s.tag_m));
    }

    fn residuals<'a>(
        &'a self,
        antennas: &'a BTreeMap<u16, Point3<f64>>,
        key: (u16, u16),
    ) -> impl Iterator<Item = f64> + 'a {
        let a = antennas.get(&key.0).copied();
        let w = self.windows.get(&key);
        w.into_iter().flat_map(move |w| {
            w.samples.iter().filter_map(move |(ph, x)| {
                a.map(|a| ph - round_trip_phase(w.frequency_hz, (x - a).norm()))
            })
        })
    }

    /// The robust residual of a calibration (`table` with antenna positions `antennas`) over
    /// the windows' samples: [`truncated_rms`] at `inlier_rad` of `wrap(xᵢ − φ_h)`; a channel
    /// the table lacks counts every sample at `inlier_rad`.
    pub fn residual_of(
        &self,
        table: &PhaseOffsetTable,
        antennas: &BTreeMap<u16, Point3<f64>>,
    ) -> f64 {
        let tau = self.params.inlier_rad;
        let all = self.windows.iter().flat_map(|(&key, w)| {
            let off = table.offset(key.0, key.1, w.frequency_hz);
            self.residuals(antennas, key).map(move |x| match off {
                Some(o) => wrap_half_pi(x - o),
                None => tau,
            })
        });
        truncated_rms(all, tau)
    }

    /// Re-estimates from the windows (module doc), against the calibration in use (`loaded`,
    /// with antenna positions `loaded_antennas`), and moves the state. A candidate is offered
    /// only when converged and better than the loaded calibration.
    pub fn update(
        &mut self,
        loaded: &PhaseOffsetTable,
        loaded_antennas: &BTreeMap<u16, Point3<f64>>,
    ) -> SelfCalReport {
        let p = self.params;
        // 1. Antenna positions.
        let mut refinements = Vec::new();
        if p.refine_antennas {
            let ports: Vec<u16> = self.antennas.keys().copied().collect();
            for port in ports {
                let slices: OwnedChannels = self
                    .windows
                    .iter()
                    .filter(|((a, _), _)| *a == port)
                    .map(|(_, w)| (w.frequency_hz, w.samples.iter().copied().collect()))
                    .collect();
                let channels: ChannelSamples<'_> =
                    slices.iter().map(|(f, s)| (*f, s.as_slice())).collect();
                let start = self.antennas[&port];
                let loaded_pos = self.loaded_antennas[&port];
                let r = refine_antenna_position(&channels, start, loaded_pos, &p);
                if let Refinement::Refined { position, .. } = r {
                    self.antennas.insert(port, position);
                }
                refinements.push((port, r));
            }
        }
        // 2. Offsets per channel.
        let mut expected: Vec<(u16, u16)> = loaded
            .entries()
            .filter(|e| self.antennas.contains_key(&e.antenna))
            .map(|e| (e.antenna, e.channel))
            .collect();
        expected.extend(self.windows.keys().copied());
        expected.sort_unstable();
        expected.dedup();
        let mut fits = Vec::new();
        let mut table = PhaseOffsetTable::new();
        let mut ready = 0;
        let mut max_change: f64 = 0.0;
        let mut rms_ok = true;
        let mut samples = 0;
        let mut sampled = 0;
        for &key in &expected {
            let Some(w) = self.windows.get(&key) else {
                continue;
            };
            samples += w.samples.len();
            if w.samples.len() < p.min_samples {
                continue;
            }
            sampled += 1;
            let xs: Vec<f64> = self.residuals(&self.antennas, key).collect();
            let Some((offset, inliers, rms)) = trimmed_offset_mod_pi(&xs, p.inlier_rad) else {
                continue;
            };
            let fit = ChannelFit {
                antenna: key.0,
                channel: key.1,
                frequency_hz: w.frequency_hz,
                offset_rad: offset,
                samples: xs.len(),
                inliers,
                inlier_rms_rad: rms,
            };
            fits.push(fit);
            if (inliers as f64) < p.min_inlier_fraction * xs.len() as f64 {
                continue;
            }
            ready += 1;
            rms_ok &= rms <= p.max_residual_rms_rad;
            let change = self
                .previous
                .get(&key)
                .map_or(std::f64::consts::FRAC_PI_2, |&o| {
                    wrap_half_pi(offset - o).abs()
                });
            max_change = max_change.max(change);
            self.previous.insert(key, offset);
            // A fitted offset is finite and its frequency valid: insert cannot fail.
            let _ = table.insert(OffsetEntry {
                antenna: key.0,
                channel: key.1,
                frequency_hz: w.frequency_hz,
                offset_rad: offset,
            });
        }
        let all_ready = ready == expected.len() && !expected.is_empty();
        let residual = if table.is_empty() {
            0.0
        } else {
            self.residual_of(&table, &self.antennas)
        };
        let loaded_residual = self.residual_of(loaded, loaded_antennas);
        let stable = max_change <= p.stable_rad;
        let all_sampled = sampled == expected.len() && !expected.is_empty();
        self.state = if !all_sampled {
            SelfCalState::Collecting
        } else if all_ready && stable && rms_ok {
            self.converged_once = true;
            self.unconverged = 0;
            SelfCalState::Converged
        } else if self.converged_once && max_change > p.drift_rad {
            SelfCalState::Drifting
        } else {
            self.unconverged = self.unconverged.saturating_add(1);
            if self.unconverged >= p.max_unconverged_updates {
                SelfCalState::NotConverging
            } else {
                SelfCalState::Converging
            }
        };
        let candidate = (self.state == SelfCalState::Converged
            && residual + p.min_improvement_rad < loaded_residual)
            .then(|| (table, self.antennas.iter().map(|(&k, &v)| (k, v)).collect()));
        SelfCalReport {
            state: self.state,
            channels_ready: ready,
            channels: expected.len(),
            samples,
            residual_rms_rad: residual,
            loaded_residual_rms_rad: loaded_residual,
            max_change_rad: max_change,
            fits,
            antennas: refinements,
            candidate,
        }
    }
}

#[cfg(test)]
mod tests;
