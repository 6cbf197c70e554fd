//! The thesis' reflector method for the hardware phase offset (Sec. 3.3.2–3.3.6): a tag's
//! distance to the antenna is measured from how a strong reflector W₁, put at a sequence of
//! positions X₁, X₂, … in front of two or more tags, changes their RSSI and phase; the
//! distances then give φ_h*(f) by Eq. 3.34 ([`super::known_distance`]).
//!
//! Steps, per channel f (one antenna):
//! 1. Eq. 3.19: multipath terms `γ_m = 10^{(rssi(X) − rssi)/20}`, `φ_m = φ(X) − φ` of each tag at
//!    each position against the reflector-free reference.
//! 2. Eq. 3.16–3.17 inverted: with one dominant reflector `γ_m e^{jφ_m} = 1 + z e^{jψ}`,
//!    `z = 2μ_W d₀/d₁`, `ψ = (2πf/c)(d₁ − d₀) + φ_W`. Eq. 3.20–3.21 are the first-order form of
//!    this inversion ([`dominant_reflection_first_order`]); the code uses the exact one
//!    ([`dominant_reflection`]), which is the same model without the `z ≪ 1` approximation.
//!    Because Eq. 3.6 phases are mod π, `φ_m` is taken in `(−π/2, π/2]`, which is right whenever
//!    `z < 1` (then `|φ_m| < π/2`): a reflector so strong that `z ≥ 1` breaks the method (as
//!    the thesis saw below 3 cm, Sec. 3.5.2).
//! 3. Eq. 3.25–3.28: between successive positions `|Δd₁| ≤ 2D(Xₖ, Xₖ₊₁)`, which fixes the
//!    integer ambiguity of `Δψ = (2πf/c)Δd₁` when the admissible interval is shorter than 2π:
//!    ψ is unwrapped along the positions ([`unwrap_reflection_phase`]).
//! 4. Eq. 3.22 over all positions: `d₁(Xₖ) = c₀/zₖ` (`c₀ = 2μ_W d₀`, Eq. 3.20's ratio) and
//!    `ψₖ = (2πf/c)c₀/zₖ + const`; the slope of ψ against 1/z gives c₀ and every d₁
//!    ([`reflected_path_lengths`]). With two positions this is Eq. 3.22 exactly; more positions
//!    make it a least-squares fit, which the thesis' pairwise form needs badly: `1/(1 − α)` blows
//!    up for nearby positions.
//! 5. Eq. 3.29–3.33 for each tag pair (Tₐ, T_b): `d₀(Tₐ)/d₀(T_b) = c₀(Tₐ)/c₀(T_b)` and
//!    `(2πf/c)[d₀(T_b) − d₀(Tₐ) + Δd₁] ≡ β (mod 2π)` (averaged over the positions), the
//!    ambiguity fixed by `|d₀(Tₐ) − d₀(T_b)| ≤ D(Tₐ, T_b)` ([`pair_distances`]). The division by `ρ − 1` makes this
//!    ill-conditioned when two tags are nearly equidistant from the antenna; the conditioning
//!    `1/|ρ − 1|` is reported, and tags at clearly different distances are advised.
//! 6. The estimates of each tag (over pairs, positions' median, channels) are pooled by median:
//!    d₀ does not depend on the channel (the thesis' Fig. 3.14 found the same). Then Eq. 3.34.
//!
//! Where this departs from the thesis' letter, it says so above; the model (Eq. 3.15) is the
//! thesis' own.

use std::collections::{BTreeMap, BTreeSet};
use std::f64::consts::{PI, TAU};

use num_complex::Complex64;

use super::super::phase::{
    clean_reported_phase, is_valid_frequency, mean_phase_mod_pi, wrap_half_pi, wrap_signed_pi,
    SPEED_OF_LIGHT_MPS,
};
use super::known_distance::{
    hardware_offsets_from_known_distances, KnownDistanceSample, OffsetCalibration,
};
use super::CalibrationError;

/// One read of a calibration session.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReflectorRead {
    /// Which tag (0-based index into the session's tags).
    pub tag: usize,
    /// Hop-table channel, 1-based.
    pub channel: u16,
    /// Carrier frequency, Hz.
    pub frequency_hz: f64,
    /// `None`: the reflector is absent (the reference of Eq. 3.19); `Some(k)`: at position Xₖ.
    pub position: Option<usize>,
    /// The phase as reported (radians); Eq. 3.6 is applied here.
    pub phase_report_rad: f64,
    /// Peak RSSI, dBm.
    pub rssi_dbm: f64,
}

/// How the reflected path d₁ changes from one position to the next (Eq. 3.27's cases).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StepDirection {
    /// Not known: `|Δd₁| ≤ 2D`; each step must be shorter than λ/4.
    #[default]
    Unknown,
    /// The reflector moves away, d₁ grows: `0 ≤ Δd₁ ≤ 2D`; steps shorter than λ/2.
    Increasing,
    /// The reflector moves closer, d₁ shrinks.
    Decreasing,
}

/// Two tags whose distances are solved together (Eq. 3.29), with their measured separation
/// `D(Tₐ, T_b)` (m), the bound on `|d₀(Tₐ) − d₀(T_b)|` (Eq. 3.31). It must be below λ/2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagPair {
    /// First tag.
    pub a: usize,
    /// Second tag.
    pub b: usize,
    /// Measured tag-to-tag distance, m.
    pub separation_m: f64,
}

/// One antenna's reflector calibration session.
#[derive(Debug, Clone, PartialEq)]
pub struct ReflectorSession {
    /// Reader antenna port.
    pub antenna: u16,
    /// Measured distances between successive reflector positions `D(Xₖ, Xₖ₊₁)`, m
    /// (one fewer than positions).
    pub steps_m: Vec<f64>,
    /// How d₁ changes along the positions.
    pub step_direction: StepDirection,
    /// The tag pairs to solve (each tag in at least one).
    pub pairs: Vec<TagPair>,
    /// Every read, reflector absent and at each position.
    pub reads: Vec<ReflectorRead>,
}

/// A tag's measured distance to the antenna.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagDistance {
    /// The tag.
    pub tag: usize,
    /// Median of its estimates, m.
    pub distance_m: f64,
    /// Median absolute deviation of the estimates, m.
    pub spread_m: f64,
    /// How many estimates (pairs × channels).
    pub estimates: usize,
    /// The worst conditioning `1/|ρ − 1|` among its pairs: the factor by which phase and
    /// ratio errors grow into distance errors (module doc, step 5).
    pub conditioning: f64,
}

/// What the method skipped, and why (nothing is dropped silently).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ReflectorSkips {
    /// (tag, channel) series skipped: a position or the reference was missing, the phases
    /// cancelled, or `z` did not vary (no slope).
    pub series: usize,
    /// Series whose fit gave a non-positive c₀ (inconsistent with the model).
    pub inconsistent_series: usize,
    /// (pair, channel) solves skipped as ill-conditioned (`|ρ − 1| < 10⁻³`) or giving a
    /// non-positive distance.
    pub pairs: usize,
}

/// The session's result: the distances, then the offsets of Eq. 3.34 from them.
#[derive(Debug, Clone, PartialEq)]
pub struct ReflectorCalibration {
    /// One per tag that got an estimate.
    pub distances: Vec<TagDistance>,
    /// φ_h* per channel of this antenna, from the reflector-free reads at those distances.
    pub offsets: OffsetCalibration,
    /// What was skipped.
    pub skipped: ReflectorSkips,
}

/// Multipath terms of Eq. 3.19: `γ_m` (ratio) and `φ_m` (rad, in `(−π/2, π/2]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MultipathTerms {
    /// Multipath RSSI γ_m (amplitude ratio).
    pub gamma_m: f64,
    /// Multipath phase φ_m, rad.
    pub phi_m: f64,
}

/// The dominant reflection `z e^{jψ}` of Eq. 3.15–3.17.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReflectionVector {
    /// `z = 2μ_W d₀/d₁`.
    pub z: f64,
    /// `ψ = (2πf/c)(d₁ − d₀) + φ_W`, in `(−π, π]`.
    pub psi: f64,
}

/// Eq. 3.19 from the reflector-free `⟨rssi, φ⟩` and the `⟨rssi(X), φ(X)⟩` with it, phases
/// cleaned by Eq. 3.6. `φ_m`'s π ambiguity (`πk_m`) is resolved to `(−π/2, π/2]` (module doc).
pub fn multipath_terms(
    rssi_dbm: f64,
    phase_rad: f64,
    rssi_x_dbm: f64,
    phase_x_rad: f64,
) -> MultipathTerms {
    MultipathTerms {
        gamma_m: 10f64.powf((rssi_x_dbm - rssi_dbm) / 20.0),
        phi_m: wrap_half_pi(phase_x_rad - phase_rad),
    }
}

/// Eq. 3.16 inverted exactly: `z e^{jψ} = γ_m e^{jφ_m} − 1`.
pub fn dominant_reflection(t: MultipathTerms) -> ReflectionVector {
    let w = Complex64::from_polar(t.gamma_m, t.phi_m) - 1.0;
    ReflectionVector {
        z: w.norm(),
        psi: wrap_signed_pi(w.arg()),
    }
}

/// Eq. 3.20–3.21 as the thesis writes them (first order in z, Eq. 3.18):
/// `z ≈ √((γ_m − 1)² + φ_m²)`, `ψ ≈ atan2(φ_m, γ_m − 1)`.
pub fn dominant_reflection_first_order(t: MultipathTerms) -> ReflectionVector {
    let (x, y) = (t.gamma_m - 1.0, t.phi_m);
    ReflectionVector {
        z: x.hypot(y),
        psi: wrap_signed_pi(y.atan2(x)),
    }
}

/// Eq. 3.25–3.28: ψ along the reflector positions, unwrapped. Between positions k and k+1
/// `Δψ = (2πf/c)Δd₁` lies in an interval set by `D = steps_m[k]` and `direction`; the
/// representative of `ψₖ₊₁ − ψₖ (mod 2π)` nearest that interval's centre is the true one when
/// the interval is shorter than 2π.
///
/// # Errors
/// [`CalibrationError::StepTooLong`] when a step is too long for that, or
/// [`CalibrationError::InvalidSession`] when `steps_m` does not have `psi.len() − 1` entries.
pub fn unwrap_reflection_phase(
    psi: &[f64],
    steps_m: &[f64],
    direction: StepDirection,
    frequency_hz: f64,
) -> Result<Vec<f64>, CalibrationError> {
    if steps_m.len() + 1 != psi.len() {
        return Err(CalibrationError::InvalidSession(format!(
            "{} positions need {} steps, got {}",
            psi.len(),
            psi.len().saturating_sub(1),
            steps_m.len()
        )));
    }
    let k = TAU * frequency_hz / SPEED_OF_LIGHT_MPS;
    let mut out = Vec::with_capacity(psi.len());
    let mut acc = match psi.first() {
        Some(&p) => p,
        None => return Ok(out),
    };
    out.push(acc);
    for (step, (pair, &d)) in psi.windows(2).zip(steps_m).enumerate() {
        let span = 2.0 * k * d; // |Δψ| ≤ span
        let (centre, half) = match direction {
            StepDirection::Unknown => (0.0, span),
            StepDirection::Increasing => (0.5 * span, 0.5 * span),
            StepDirection::Decreasing => (-0.5 * span, 0.5 * span),
        };
        if half.is_nan() || half >= PI {
            let limit = match direction {
                StepDirection::Unknown => PI / (2.0 * k),
                _ => PI / k,
            };
            return Err(CalibrationError::StepTooLong {
                step,
                step_m: d,
                frequency_hz,
                limit_m: limit,
            });
        }
        let (p0, p1) = (pair[0], pair[1]);
        let dpsi = centre + wrap_signed_pi(p1 - p0 - centre);
        acc += dpsi;
        out.push(acc);
    }
    Ok(out)
}

/// Eq. 3.22 by least squares: from unwrapped ψₖ and zₖ, `ψ = (2πf/c)·c₀/z + const`, so
/// `c₀ = 1/((2πf/c)·slope(1/z on ψ))` and `d₁(Xₖ) = c₀/zₖ`. Returns `(c₀, d₁)`, or `None` when the zₖ do not vary (no slope), a z is
/// not positive, or c₀ comes out non-positive.
pub fn reflected_path_lengths(
    psi_unwrapped: &[f64],
    z: &[f64],
    frequency_hz: f64,
) -> Option<(f64, Vec<f64>)> {
    if psi_unwrapped.len() != z.len()
        || z.len() < 2
        || z.iter().any(|&v| !v.is_finite() || v <= 0.0)
    {
        return None;
    }
    let u: Vec<f64> = z.iter().map(|&v| 1.0 / v).collect();
    let n = u.len() as f64;
    let mu = u.iter().sum::<f64>() / n;
    let mp = psi_unwrapped.iter().sum::<f64>() / n;
    let (sxy, sxx) = u
        .iter()
        .zip(psi_unwrapped)
        .fold((0.0, 0.0), |(sxy, sxx), (&x, &y)| {
            (sxy + (x - mu) * (y - mp), sxx + (x - mu) * (x - mu))
        });
    if sxx.is_nan() || sxx <= 1e-12 * mu * mu {
        return None;
    }
    let k = TAU * frequency_hz / SPEED_OF_LIGHT_MPS;
    // Regress 1/z on ψ, not ψ on 1/z: ψ comes from phase and is precise, 1/z from the RSSI
    // ratio and the multipath phase and is not; with the noisy variable on the left the slope
    // is unbiased (no errors-in-variables attenuation of c₀).
    let syy = psi_unwrapped
        .iter()
        .map(|&y| (y - mp) * (y - mp))
        .sum::<f64>();
    if !syy.is_finite() || syy <= 0.0 || !sxy.is_finite() || sxy == 0.0 {
        return None;
    }
    let c0 = syy / sxy / k;
    Some((c0, u.iter().map(|&x| c0 * x).collect()))
}

/// One tag's reflection series on one channel, the input of Eq. 3.29.
#[derive(Debug, Clone, PartialEq)]
pub struct ReflectionSeries {
    /// `c₀ = 2μ_W d₀` (m).
    pub c0: f64,
    /// ψ at each position, unwrapped along the positions (rad).
    pub psi: Vec<f64>,
    /// d₁ at each position, `c₀/zₖ` (m).
    pub d1: Vec<f64>,
}

/// Eq. 3.29–3.33 for one tag pair on one channel: `(d₀(Tₐ), d₀(T_b), conditioning)`, where
/// conditioning is `1/|ρ − 1|`, `ρ = c₀(Tₐ)/c₀(T_b) = d₀(Tₐ)/d₀(T_b)`.
///
/// Eq. 3.29's second line, `(2πf/c)[d₀(T_b) − d₀(Tₐ) + Δd₁(Xₖ)] ≡ βₖ (mod 2π)`, holds at every
/// position; it is used averaged over the positions (means of d₁ and of the unwrapped ψ), so
/// that the noise of each position's amplitude-derived d₁ averages out instead of entering
/// each equation whole. Its ambiguity is fixed by `|d₀(Tₐ) − d₀(T_b)| ≤ D(Tₐ, T_b)` (Eq. 3.31:
/// the representative in `[−D, D]`, unique for `D < λ/2`). `None` when ill-conditioned
/// (`|ρ − 1| < 10⁻³`), `D` is too long, the series differ in length, or a distance is not
/// positive.
pub fn pair_distances(
    a: &ReflectionSeries,
    b: &ReflectionSeries,
    separation_m: f64,
    frequency_hz: f64,
) -> Option<(f64, f64, f64)> {
    let k = TAU * frequency_hz / SPEED_OF_LIGHT_MPS;
    let n = a.psi.len();
    if (k * separation_m).is_nan()
        || k * separation_m >= PI
        || n == 0
        || b.psi.len() != n
        || a.d1.len() != n
        || b.d1.len() != n
    {
        return None;
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let dd1 = mean(&a.d1) - mean(&b.d1);
    let beta = mean(&a.psi) - mean(&b.psi);
    let e = wrap_signed_pi(k * dd1 - beta) / k; // d₀(Tₐ) − d₀(T_b)
    let rho = a.c0 / b.c0;
    if rho.is_nan() || (rho - 1.0).abs() < 1e-3 {
        return None;
    }
    let d0b = e / (rho - 1.0);
    let d0a = rho * d0b;
    (d0a > 0.0 && d0b > 0.0 && d0a.is_finite() && d0b.is_finite())
        .then(|| (d0a, d0b, 1.0 / (rho - 1.0).abs()))
}

/// [`crate::stats::median`], `None` when any value is non-finite.
fn median(v: &mut [f64]) -> Option<f64> {
    if v.iter().any(|x| !x.is_finite()) {
        return None;
    }
    crate::stats::median(v)
}

/// Mean cleaned phase and mean amplitude (as dBm) of a group of reads.
fn summarise(reads: &[(f64, f64)]) -> Option<(f64, f64)> {
    let phases: Vec<f64> = reads.iter().map(|&(p, _)| p).collect();
    let (phase, _) = mean_phase_mod_pi(&phases)?;
    let amp = reads
        .iter()
        .map(|&(_, r)| 10f64.powf(r / 20.0))
        .sum::<f64>()
        / reads.len() as f64;
    let rssi = 20.0 * amp.log10();
    rssi.is_finite().then_some((phase, rssi))
}

/// The whole method for one antenna (module doc, steps 1–6).
///
/// # Errors
/// [`CalibrationError::NoSamples`], [`CalibrationError::InvalidSample`] (non-finite values, a
/// tag or position index out of range, an invalid frequency), [`CalibrationError::InvalidSession`]
/// (no pairs, a pair naming a missing tag, steps not matching the positions, a non-positive
/// step), [`CalibrationError::InconsistentFrequency`], [`CalibrationError::StepTooLong`], or
/// [`CalibrationError::NoDistances`] when every solve was skipped.
pub fn calibrate_with_reflector(
    s: &ReflectorSession,
) -> Result<ReflectorCalibration, CalibrationError> {
    if s.reads.is_empty() {
        return Err(CalibrationError::NoSamples);
    }
    if s.pairs.is_empty() {
        return Err(CalibrationError::InvalidSession("no tag pairs".into()));
    }
    let positions = s.steps_m.len() + 1;
    if positions < 2 {
        return Err(CalibrationError::InvalidSession(
            "at least two reflector positions (one step) are needed".into(),
        ));
    }
    if let Some((i, d)) = s
        .steps_m
        .iter()
        .enumerate()
        .find(|(_, d)| !d.is_finite() || **d <= 0.0)
    {
        return Err(CalibrationError::InvalidSession(format!(
            "steps_m[{i}] = {d} is not a positive length"
        )));
    }
    // Group reads: (channel, tag, position) -> [(cleaned phase, rssi)]; channel -> frequency.
    type Key = (u16, usize, Option<usize>);
    let mut groups: BTreeMap<Key, Vec<(f64, f64)>> = BTreeMap::new();
    let mut freq: BTreeMap<u16, f64> = BTreeMap::new();
    for (i, r) in s.reads.iter().enumerate() {
        if !r.phase_report_rad.is_finite() || !r.rssi_dbm.is_finite() {
            return Err(CalibrationError::InvalidSample {
                index: i,
                what: "phase and RSSI must be finite",
            });
        }
        if !is_valid_frequency(r.frequency_hz) {
            return Err(CalibrationError::InvalidSample {
                index: i,
                what: "frequency_hz is not a carrier frequency",
            });
        }
        if r.position.is_some_and(|p| p >= positions) {
            return Err(CalibrationError::InvalidSample {
                index: i,
                what: "position index beyond steps_m",
            });
        }
        let f = *freq.entry(r.channel).or_insert(r.frequency_hz);
        if (f - r.frequency_hz).abs() > super::super::offsets::FREQUENCY_MATCH_TOLERANCE_HZ {
            return Err(CalibrationError::InconsistentFrequency {
                antenna: s.antenna,
                channel: r.channel,
            });
        }
        groups
            .entry((r.channel, r.tag, r.position))
            .or_default()
            .push((clean_reported_phase(r.phase_report_rad), r.rssi_dbm));
    }

    let tags: BTreeSet<usize> = s.reads.iter().map(|r| r.tag).collect();
    for (i, p) in s.pairs.iter().enumerate() {
        if p.a == p.b || !tags.contains(&p.a) || !tags.contains(&p.b) {
            return Err(CalibrationError::InvalidSession(format!(
                "pairs[{i}]: tags {} and {} must be two different tags that have reads",
                p.a, p.b
            )));
        }
        if !p.separation_m.is_finite() || p.separation_m <= 0.0 {
            return Err(CalibrationError::InvalidSession(format!(
                "pairs[{i}]: separation_m must be positive"
            )));
        }
    }

    let mut skipped = ReflectorSkips::default();
    // tag -> (estimates, worst conditioning)
    let mut estimates: BTreeMap<usize, (Vec<f64>, f64)> = BTreeMap::new();
    for (&channel, &f) in &freq {
        // Steps 1–4 per tag.
        let mut series: BTreeMap<usize, ReflectionSeries> = BTreeMap::new();
        for &tag in &tags {
            let Some(reference) = groups.get(&(channel, tag, None)).and_then(|g| summarise(g))
            else {
                skipped.series += 1;
                continue;
            };
            let mut z = Vec::with_capacity(positions);
            let mut psi = Vec::with_capacity(positions);
            for k in 0..positions {
                let Some(at) = groups
                    .get(&(channel, tag, Some(k)))
                    .and_then(|g| summarise(g))
                else {
                    break;
                };
                let v = dominant_reflection(multipath_terms(reference.1, reference.0, at.1, at.0));
                z.push(v.z);
                psi.push(v.psi);
            }
            if z.len() != positions {
                skipped.series += 1;
                continue;
            }
            let unwrapped = unwrap_reflection_phase(&psi, &s.steps_m, s.step_direction, f)?;
            match reflected_path_lengths(&unwrapped, &z, f) {
                Some((c0, d1)) => {
                    series.insert(
                        tag,
                        ReflectionSeries {
                            c0,
                            psi: unwrapped,
                            d1,
                        },
                    );
                }
                None => skipped.inconsistent_series += 1,
            }
        }
        // Step 5 per pair.
        for p in &s.pairs {
            let (Some(a), Some(b)) = (series.get(&p.a), series.get(&p.b)) else {
                skipped.pairs += 1;
                continue;
            };
            match pair_distances(a, b, p.separation_m, f) {
                Some((da, db, cond)) => {
                    for (tag, d) in [(p.a, da), (p.b, db)] {
                        let e = estimates.entry(tag).or_insert((Vec::new(), 0.0));
                        e.0.push(d);
                        e.1 = e.1.max(cond);
                    }
                }
                None => skipped.pairs += 1,
            }
        }
    }

    // Step 6: pool, then Eq. 3.34.
    let mut distances = Vec::new();
    for (tag, (mut v, conditioning)) in estimates {
        let Some(m) = median(&mut v) else { continue };
        let mut dev: Vec<f64> = v.iter().map(|x| (x - m).abs()).collect();
        let spread = median(&mut dev).unwrap_or(0.0);
        distances.push(TagDistance {
            tag,
            distance_m: m,
            spread_m: spread,
            estimates: v.len(),
            conditioning,
        });
    }
    if distances.is_empty() {
        return Err(CalibrationError::NoDistances(format!("{skipped:?}")));
    }
    let d_of: BTreeMap<usize, f64> = distances.iter().map(|d| (d.tag, d.distance_m)).collect();
    let samples: Vec<KnownDistanceSample> = s
        .reads
        .iter()
        .filter(|r| r.position.is_none())
        .filter_map(|r| {
            d_of.get(&r.tag).map(|&d| KnownDistanceSample {
                antenna: s.antenna,
                channel: r.channel,
                frequency_hz: r.frequency_hz,
                phase_report_rad: r.phase_report_rad,
                distance_m: d,
            })
        })
        .collect();
    let offsets = hardware_offsets_from_known_distances(&samples)?;
    Ok(ReflectorCalibration {
        distances,
        offsets,
        skipped,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fusion::focus::phase::{round_trip_phase, wrap_pi};
    use nalgebra::{Point3, Vector3};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// The thesis' one-reflector model (Eq. 3.15) run forwards, with the R420's reporting
    /// (Eq. 3.5–3.6 forwards: sign reversal, random π, noise, 0.5 dB RSSI steps).
    struct Bench {
        tags: Vec<Point3<f64>>,
        reflectors: Vec<Point3<f64>>,
        mu_w: f64,
        phi_w: f64,
        hw: Box<dyn Fn(f64) -> f64>,
        phase_sigma: f64,
        rssi_sigma: f64,
        /// Round RSSI to the R420's 0.5 dB steps.
        quantise: bool,
        reads: usize,
    }

    impl Bench {
        fn channel(
            &self,
            &(ch, f): &(u16, f64),
            rng: &mut ChaCha8Rng,
            out: &mut Vec<ReflectorRead>,
        ) {
            let k = TAU * f / SPEED_OF_LIGHT_MPS;
            let pn = Normal::new(0.0, self.phase_sigma.max(1e-300)).unwrap();
            let rn = Normal::new(0.0, self.rssi_sigma.max(1e-300)).unwrap();
            for (tag, t) in self.tags.iter().enumerate() {
                let d0 = t.coords.norm();
                let direct = Complex64::from_polar(1.0 / (d0 * d0), 2.0 * k * d0 + (self.hw)(f));
                let mut emit = |h: Complex64, position: Option<usize>, rng: &mut ChaCha8Rng| {
                    for _ in 0..self.reads {
                        let noisy_phase = h.arg()
                            + if self.phase_sigma > 0.0 {
                                pn.sample(rng)
                            } else {
                                0.0
                            };
                        let pi = if rng.gen_bool(0.5) { PI } else { 0.0 };
                        let mut rssi = 20.0 * h.norm().log10() - 30.0;
                        if self.rssi_sigma > 0.0 {
                            rssi += rn.sample(rng);
                        }
                        if self.quantise {
                            rssi = (rssi / 0.5).round() * 0.5;
                        }
                        out.push(ReflectorRead {
                            tag,
                            channel: ch,
                            frequency_hz: f,
                            position,
                            phase_report_rad: (-noisy_phase + pi).rem_euclid(TAU),
                            rssi_dbm: rssi,
                        });
                    }
                };
                emit(direct, None, rng);
                for (x, w) in self.reflectors.iter().enumerate() {
                    let d1 = w.coords.norm() + (w - t).norm();
                    let z = 2.0 * self.mu_w * d0 / d1;
                    let h = direct * (1.0 + Complex64::from_polar(z, k * (d1 - d0) + self.phi_w));
                    emit(h, Some(x), rng);
                }
            }
        }
    }

    const POSITIONS: usize = 31;
    const STEP: f64 = 0.03;

    fn china() -> Vec<(u16, f64)> {
        (1..=16u16)
            .map(|c| (c, 920.625e6 + 250e3 * f64::from(c - 1)))
            .collect()
    }

    /// Tags 0.45–0.69 m in front of the antenna (Sec. 3.5.3: outside the 42 cm near field,
    /// ≥ 16 cm apart, but at clearly different distances so ρ is far from 1), a metal
    /// reflector moved away along the boresight in 5 cm steps from 1.0 m.
    fn bench(
        phase_sigma: f64,
        rssi_sigma: f64,
        quantise: bool,
        reads: usize,
    ) -> (Bench, ReflectorSession) {
        let tags = vec![
            Point3::new(0.0, 0.0, 0.45),
            Point3::new(0.05, 0.0, 0.57),
            Point3::new(-0.03, 0.04, 0.69),
        ];
        let reflectors: Vec<Point3<f64>> = (0..POSITIONS)
            .map(|i| Point3::new(0.02, -0.01, 1.0 + STEP * i as f64))
            .collect();
        let steps_m = reflectors
            .windows(2)
            .map(|w| (w[1] - w[0]).norm())
            .collect();
        // Neighbours only: Eq. 3.31 needs D(Tₐ, T_b) < λ/2 (16.2 cm at 924 MHz).
        let pairs = vec![
            TagPair {
                a: 0,
                b: 1,
                separation_m: (tags[0] - tags[1]).norm(),
            },
            TagPair {
                a: 1,
                b: 2,
                separation_m: (tags[1] - tags[2]).norm(),
            },
        ];
        let b = Bench {
            tags,
            reflectors,
            mu_w: 0.6,
            phi_w: 2.5,
            hw: Box::new(|f| TAU * f * 40.6e-9 + 0.9),
            phase_sigma,
            rssi_sigma,
            quantise,
            reads,
        };
        let s = ReflectorSession {
            antenna: 1,
            steps_m,
            step_direction: StepDirection::Increasing,
            pairs,
            reads: Vec::new(),
        };
        (b, s)
    }

    fn run(
        phase_sigma: f64,
        rssi_sigma: f64,
        quantise: bool,
        reads: usize,
        seed: u64,
    ) -> (Bench, ReflectorCalibration) {
        let (b, mut s) = bench(phase_sigma, rssi_sigma, quantise, reads);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for ch in china() {
            b.channel(&ch, &mut rng, &mut s.reads);
        }
        let cal = calibrate_with_reflector(&s).unwrap();
        (b, cal)
    }

    #[test]
    fn exact_inversion_of_eq_3_16_and_its_first_order_form() {
        for (z, psi) in [(0.05, 0.3), (0.2, -2.0), (0.6, 3.0)] {
            let w = 1.0 + Complex64::from_polar(z, psi);
            // Eq. 3.16's γ_m and φ_m (the polar form of 1 + z e^{jψ}), written out.
            let (x, y) = (psi.cos(), psi.sin());
            let gamma = (1.0 + 2.0 * x * z + z * z).sqrt();
            let phi = 2.0
                * (y * z / (((1.0 + x * z).powi(2) + (y * z).powi(2)).sqrt() + 1.0 + x * z)).atan();
            assert!((gamma - w.norm()).abs() < 1e-12 && (phi - w.arg()).abs() < 1e-12);
            let t = MultipathTerms {
                gamma_m: gamma,
                phi_m: phi,
            };
            let exact = dominant_reflection(t);
            assert!((exact.z - z).abs() < 1e-12 && wrap_signed_pi(exact.psi - psi).abs() < 1e-12);
            // Eq. 3.20–3.21 are right to first order in z.
            let approx = dominant_reflection_first_order(t);
            assert!((approx.z - z).abs() < z * z, "z {z}: {}", approx.z);
            assert!(
                wrap_signed_pi(approx.psi - psi).abs() < 2.0 * z,
                "z {z}: {}",
                approx.psi
            );
        }
    }

    #[test]
    fn eq_3_19_cancels_the_unknowns() {
        // Same tag, same channel: the reference's phase and amplitude cancel, only 1 + z e^{jψ} is left.
        let (z, psi) = (0.3, 1.1);
        let base = Complex64::from_polar(2e-3, 0.77);
        let with = base * (1.0 + Complex64::from_polar(z, psi));
        let db = |h: Complex64| 20.0 * h.norm().log10();
        let t = multipath_terms(db(base), wrap_pi(base.arg()), db(with), wrap_pi(with.arg()));
        let v = dominant_reflection(t);
        assert!(
            (v.z - z).abs() < 1e-12 && (v.psi - psi).abs() < 1e-12,
            "{v:?}"
        );
    }

    #[test]
    fn unwrapping_follows_the_step_bound_and_refuses_long_steps() {
        let f = 922.5e6;
        let k = TAU * f / SPEED_OF_LIGHT_MPS;
        // A collinear reflector moving away 9 cm per step: d₁ grows by 18 cm, Δψ = 2k·0.09 ≈ 3.5 rad
        // per step, more than π: only the known direction (Eq. 3.27's Δd₁ ≥ 0 cases) resolves it.
        let truth: Vec<f64> = (0..5).map(|i| 0.4 + 2.0 * k * 0.09 * i as f64).collect();
        let wrapped: Vec<f64> = truth.iter().map(|&p| wrap_signed_pi(p)).collect();
        let steps = [0.09; 4];
        let got = unwrap_reflection_phase(&wrapped, &steps, StepDirection::Increasing, f).unwrap();
        for (g, t) in got.iter().zip(&truth) {
            assert!((g - t).abs() < 1e-9, "{got:?}");
        }
        // Without the direction, 9 cm is beyond the λ/4 = 8.1 cm that |Δd₁| ≤ 2D can resolve.
        let e = unwrap_reflection_phase(&wrapped, &steps, StepDirection::Unknown, f).unwrap_err();
        match e {
            CalibrationError::StepTooLong {
                step: 0, limit_m, ..
            } => {
                assert!((limit_m - SPEED_OF_LIGHT_MPS / f / 4.0).abs() < 1e-12)
            }
            other => panic!("{other}"),
        }
        // Moving closer, the mirror image.
        let back: Vec<f64> = wrapped.iter().rev().copied().collect();
        let got = unwrap_reflection_phase(&back, &steps, StepDirection::Decreasing, f).unwrap();
        assert!((got[4] - got[0] + (truth[4] - truth[0])).abs() < 1e-9);
        // Short steps need no direction.
        let truth: Vec<f64> = (0..5).map(|i| -3.0 + 2.0 * k * 0.03 * i as f64).collect();
        let wrapped: Vec<f64> = truth.iter().map(|&p| wrap_signed_pi(p)).collect();
        let got = unwrap_reflection_phase(&wrapped, &[0.03; 4], StepDirection::Unknown, f).unwrap();
        assert!(got.iter().zip(&truth).all(|(g, t)| (g - t).abs() < 1e-9));
        assert!(unwrap_reflection_phase(&wrapped, &[0.03; 2], StepDirection::Unknown, f).is_err());
    }

    #[test]
    fn noise_free_session_recovers_distances_and_offsets_exactly() {
        let (b, cal) = run(0.0, 0.0, false, 1, 1);
        assert_eq!(cal.skipped, ReflectorSkips::default());
        assert_eq!(cal.distances.len(), 3);
        for d in &cal.distances {
            let truth = b.tags[d.tag].coords.norm();
            assert!((d.distance_m - truth).abs() < 1e-6, "{d:?} vs {truth}");
            let pairs = if d.tag == 1 { 2 } else { 1 };
            assert_eq!(d.estimates, pairs * 16);
        }
        assert_eq!(cal.offsets.table.len(), 16);
        for fit in &cal.offsets.fits {
            let e = fit.entry;
            let want = wrap_pi((b.hw)(e.frequency_hz));
            assert!(
                wrap_half_pi(e.offset_rad - want).abs() < 1e-5,
                "{e:?} vs {want}"
            );
        }
    }

    #[test]
    fn noisy_session_recovers_distances_and_offsets_within_stated_tolerances() {
        // The R420 notes' noise, phase σ 0.033 rad and RSSI σ 0.44 dB, on group means of n reads
        // per (tag, channel, position). To keep the test fast each group is one read carrying
        // the mean's noise (σ/√n); the 0.5 dB quantisation is left out because at 0.44 dB of
        // noise it averages away over that many reads (residual bias < 10⁻⁶ dB).
        //
        // The method is sensitive (module doc, steps 4–5: amplitudes set the scale of d₁, and
        // 1/|ρ − 1| ≈ 5–6 here multiplies it). Stated tolerances, measured over seeds 2–6:
        // - n = 2000 (30 s per position, 15 min per session): d₀ within 3 cm (seen: 0.2–2.7 cm);
        // - n = 100 000: d₀ within 5 mm (the thesis reports 7.6 mm mean error).
        // φ_h* is then off by what the distance errors imply (0.385 rad per cm, Sec. 3.3.1),
        // plus at most 0.05 rad from Eq. 3.34 itself.
        for (n, tol) in [(2000f64, 0.03), (100_000f64, 0.005)] {
            for seed in [2, 3] {
                let (b, cal) = run(0.033 / n.sqrt(), 0.44 / n.sqrt(), false, 1, seed);
                let mut worst_phase = 0.0f64;
                for d in &cal.distances {
                    let err = d.distance_m - b.tags[d.tag].coords.norm();
                    assert!(err.abs() < tol, "n {n} seed {seed}: {d:?}: error {err}");
                    worst_phase = worst_phase.max(round_trip_phase(924.375e6, err.abs()));
                }
                for fit in &cal.offsets.fits {
                    let e = fit.entry;
                    let want = wrap_pi((b.hw)(e.frequency_hz));
                    let err = wrap_half_pi(e.offset_rad - want).abs();
                    assert!(
                        err <= worst_phase + 0.05,
                        "n {n} seed {seed}: {e:?} vs {want}: {err} > {worst_phase}"
                    );
                }
            }
        }
    }

    #[test]
    fn quantised_rssi_without_dither_biases_the_distances() {
        // RSSI in 0.5 dB steps with little noise (0.1 dB) is not dithered: γ_m is off by up to
        // 3 % per position and d₀ by centimetres. A property of the method (amplitudes set the
        // scale of d₁), pinned here so that a change that hides it is noticed.
        let (b, cal) = run(0.01, 0.1, true, 50, 4);
        let worst = cal
            .distances
            .iter()
            .map(|d| (d.distance_m - b.tags[d.tag].coords.norm()).abs())
            .fold(0.0, f64::max);
        assert!(worst > 0.02, "worst d₀ error {worst}");
    }

    #[test]
    fn session_errors_are_typed() {
        let (_, mut s) = bench(0.0, 0.0, false, 1);
        assert!(matches!(
            calibrate_with_reflector(&s),
            Err(CalibrationError::NoSamples)
        ));
        s.reads.push(ReflectorRead {
            tag: 0,
            channel: 1,
            frequency_hz: 920.625e6,
            position: Some(99),
            phase_report_rad: 0.1,
            rssi_dbm: -50.0,
        });
        assert!(matches!(
            calibrate_with_reflector(&s),
            Err(CalibrationError::InvalidSample { index: 0, .. })
        ));
        s.reads[0].position = None;
        // Only tag 0 has reads: pairs name missing tags.
        assert!(matches!(
            calibrate_with_reflector(&s),
            Err(CalibrationError::InvalidSession(_))
        ));
        let _ = Vector3::<f64>::zeros();
    }

    #[test]
    fn round_trip_phase_is_the_model_used_here() {
        // The generator's direct term carries 2·(2πf/c)·d₀ = 4πfd₀/c (Eq. 3.7).
        let f = 921.0e6;
        assert!(
            (2.0 * TAU * f / SPEED_OF_LIGHT_MPS * 0.5 - round_trip_phase(f, 0.5)).abs() < 1e-12
        );
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(48))]
        #[test]
        fn no_nan_for_finite_inputs(
            reads in proptest::collection::vec(
                (0usize..3, 1u16..3, proptest::option::of(0usize..3), -10.0f64..10.0, -1e3f64..1e3),
                1..60,
            ),
            step in 0.001f64..0.05,
        ) {
            let s = ReflectorSession {
                antenna: 1,
                steps_m: vec![step, step],
                step_direction: StepDirection::Unknown,
                pairs: vec![TagPair { a: 0, b: 1, separation_m: 0.1 }, TagPair { a: 1, b: 2, separation_m: 0.1 }],
                reads: reads
                    .iter()
                    .map(|&(tag, channel, position, phase, rssi)| ReflectorRead {
                        tag,
                        channel,
                        frequency_hz: 920e6 + f64::from(channel) * 250e3,
                        position,
                        phase_report_rad: phase,
                        rssi_dbm: rssi,
                    })
                    .collect(),
            };
            if let Ok(cal) = calibrate_with_reflector(&s) {
                for d in &cal.distances {
                    proptest::prop_assert!(d.distance_m.is_finite() && d.spread_m.is_finite() && d.conditioning.is_finite());
                }
                for f in &cal.offsets.fits {
                    proptest::prop_assert!(f.entry.offset_rad.is_finite());
                }
            }
        }
    }
}
