//! The spatial power spectrum (thesis Eq. 4.10-4.12) and the DOA refinement (Eq. 4.20).
//!
//! ```text
//! P(α, β, γ) = 1/(L−1) Σ_i cos(Δφ_A\[i\] − 4π/λ · Δd_A\[i\])                        (4.10)
//! Δd_A\[i\] ≈ γ·ΔX_C\[i\] · u(α, β)                                             (4.1, 4.2, 4.11)
//! ```
//!
//! is 1 where (α, β, γ) explain every phase difference; the cosine makes the ambiguity ΔN
//! irrelevant. Eq. 4.12 takes, for every γ, each antenna's best direction, averages those
//! maxima over the M antennas, and keeps the γ with the largest average. Two generalisations,
//! the thesis' form in its setting: a turning cart moves the antenna by `γ·ΔX_C + ΔO` (the
//! offset from the camera turns, metres), and only the usable pairs are summed (frequency
//! hops, [`super::phase`]), each with its own λ; under [`PhaseModulus::Pi`] the cosine takes
//! twice the angle. A pair across a hop (hardware offsets known) measures
//! `d[i+1] − (f_i/f_{i+1})·d[i]`, which the far-field model cannot hold (it has no d): it is
//! scored as if on one carrier, off by `(1 − f_i/f_{i+1})·d` (≤ 1 cm at 1.5 m across the China
//! band), which Eq. 4.22 then models exactly.
//!
//! Cost: Eq. 4.12 evaluates (180/Δα + 1)² directions × the γ grid × M·(L−1) cosines (5°, 14 γ,
//! M = 2, L = 60: 2.3 million). The kernel keeps the directions innermost in f32
//! structure-of-arrays so the compiler vectorises it, and uses a polynomial cosine accurate to
//! ~5e-6 (enough to rank grid cells; [`power_eq_4_10`] is the exact f64 form the tests compare
//! it with).
//!
//! Eq. 4.20 refines each antenna's DOA at a fixed γ over `±μ` in α and β in steps of Δα_opt.
//! Taken literally in the thesis' (α, β) the window degenerates: near β = 90° a band of α is a
//! sliver of the sphere, and across the seam α = 0°/180° it is cut off. The same ±μ × ±μ
//! window is laid here in a chart centred on the coarse peak (its local α = 90°, β = 0°),
//! where degrees are degrees of arc in both directions, clipped to the hemisphere in front of
//! the antennas as the thesis clips to [0°, 180°].

use std::f64::consts::PI;

use nalgebra::{Matrix3, Unit, Vector3};

use super::array::ArraySample;
use super::doa::{Doa, SearchFrame};
use super::phase::PhaseDifference;
use super::settings::PhaseModulus;

/// One array as the spectrum sees it: per usable pair, f32, structure of arrays.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SpectrumArray {
    /// h·Δφ_A\[i\] (h = 2π / period).
    phase: Vec<f32>,
    /// h·4π/λ_i.
    wavenumber: Vec<f32>,
    /// ΔX_C\[i\], VO units.
    camera_step: Vec<[f32; 3]>,
    /// ΔO\[i\], metres.
    offset_step: Vec<[f32; 3]>,
    /// The same, f64, for [`power_eq_4_10`].
    exact: Vec<(f64, f64, Vector3<f64>, Vector3<f64>)>,
}

impl SpectrumArray {
    /// From an array's elements and its usable pairs ([`super::phase::phase_differences`]).
    pub fn new(samples: &[ArraySample], pairs: &[PhaseDifference], modulus: PhaseModulus) -> Self {
        let h = modulus.harmonic();
        let mut s = Self::default();
        for p in pairs {
            let (Some(a), Some(b)) = (samples.get(p.index), samples.get(p.index + 1)) else {
                continue;
            };
            let k = 4.0 * PI / p.wavelength_m;
            let dc = b.camera - a.camera;
            let d_o = b.offset_m - a.offset_m;
            s.phase.push((h * p.delta_phi) as f32);
            s.wavenumber.push((h * k) as f32);
            s.camera_step.push([dc.x as f32, dc.y as f32, dc.z as f32]);
            s.offset_step
                .push([d_o.x as f32, d_o.y as f32, d_o.z as f32]);
            s.exact.push((h * p.delta_phi, h * k, dc, d_o));
        }
        s
    }

    /// Pairs summed.
    pub fn len(&self) -> usize {
        self.phase.len()
    }

    /// No pair.
    pub fn is_empty(&self) -> bool {
        self.phase.is_empty()
    }
}

/// Eq. 4.10 with Eq. 4.11, exactly (f64): P for the direction `u` (tag towards antenna, VO
/// frame) and scale γ. 0 for an array without pairs.
pub fn power_eq_4_10(array: &SpectrumArray, u: &Unit<Vector3<f64>>, gamma: f64) -> f64 {
    if array.exact.is_empty() {
        return 0.0;
    }
    let s: f64 = array
        .exact
        .iter()
        .map(|(phase, k, dc, d_o)| (phase - k * (dc * gamma + d_o).dot(u)).cos())
        .sum();
    s / array.exact.len() as f64
}

/// A set of directions, f32 structure of arrays for the kernel, f64 for the answer.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Directions {
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
    exact: Vec<Unit<Vector3<f64>>>,
}

impl Directions {
    fn push(&mut self, u: Unit<Vector3<f64>>) {
        self.x.push(u.x as f32);
        self.y.push(u.y as f32);
        self.z.push(u.z as f32);
        self.exact.push(u);
    }

    /// How many.
    pub fn len(&self) -> usize {
        self.exact.len()
    }

    /// None.
    pub fn is_empty(&self) -> bool {
        self.exact.is_empty()
    }

    /// Direction `i`.
    pub fn get(&self, i: usize) -> Option<&Unit<Vector3<f64>>> {
        self.exact.get(i)
    }
}

/// Angles `0, step, 2·step, … ≤ 180°`.
fn angle_steps(step_deg: f64) -> impl Iterator<Item = f64> {
    let n = (180.0 / step_deg + 1e-9).floor() as usize;
    (0..=n).map(move |i| i as f64 * step_deg)
}

/// Eq. 4.12's grid: α, β ∈ {0, Δα, 2Δα, …} ∩ [0°, 180°] in the search frame.
pub fn coarse_grid(frame: &SearchFrame, step_deg: f64) -> Directions {
    let mut d = Directions::default();
    for beta in angle_steps(step_deg) {
        for alpha in angle_steps(step_deg) {
            d.push(frame.direction(Doa {
                azimuth_deg: alpha,
                elevation_deg: beta,
            }));
        }
    }
    d
}

/// Eq. 4.20's window as unit vectors of a chart whose centre is +y: local α ∈ 90° ± μ,
/// β ∈ ±μ, in steps of Δα_opt (module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct RefinementPatch {
    offsets: Vec<Vector3<f64>>,
}

impl RefinementPatch {
    /// The window for `step_deg` = Δα_opt and `window_deg` = μ.
    pub fn new(step_deg: f64, window_deg: f64) -> Self {
        let n = (window_deg / step_deg + 1e-9).floor() as i64;
        let mut offsets = Vec::with_capacity(((2 * n + 1) * (2 * n + 1)) as usize);
        for j in -n..=n {
            for i in -n..=n {
                let (sa, ca) = (90.0 + i as f64 * step_deg).to_radians().sin_cos();
                let (sb, cb) = (j as f64 * step_deg).to_radians().sin_cos();
                offsets.push(Vector3::new(ca * cb, sa * cb, sb));
            }
        }
        Self { offsets }
    }

    /// The window around `centre`, without the directions behind the antennas (those with a
    /// negative component along the frame's z axis).
    pub fn around(&self, centre: &Unit<Vector3<f64>>, frame: &SearchFrame) -> Directions {
        let c = centre.into_inner();
        let back = frame.axes().column(2).into_owned();
        // A chart frame: y = centre, z ⊥ centre (from the search frame's z, or x if parallel).
        let seed = if c.cross(&back).norm() > 1e-6 {
            back
        } else {
            frame.axes().column(0).into_owned()
        };
        let z = (seed - c * seed.dot(&c)).normalize();
        let x = c.cross(&z);
        let r = Matrix3::from_columns(&[x, c, z]);
        let mut d = Directions::default();
        for o in &self.offsets {
            let u = r * o;
            if u.dot(&back) >= -1e-12 {
                d.push(Unit::new_normalize(u));
            }
        }
        d
    }
}

/// cos x to ~5e-6 for |x| ≤ 30 (the kernel's arguments stay within ±4π·2 + a few radians;
/// the reduction adds ~|x|·2e-8 beyond): x reduced to [−π, π] (round-to-nearest by the
/// 1.5·2²³ trick, no branch), cos(x/2) by its Taylor series to x¹⁰, then 2c² − 1.
#[inline(always)]
fn cos_f32(x: f32) -> f32 {
    const TAU: f32 = std::f32::consts::TAU;
    const INV_TAU: f32 = 1.0 / std::f32::consts::TAU;
    const ROUND: f32 = 12_582_912.0;
    let k = (x * INV_TAU + ROUND) - ROUND;
    let h = 0.5 * (x - k * TAU);
    let z = h * h;
    let c = 1.0
        + z * (-1.0 / 2.0
            + z * (1.0 / 24.0
                + z * (-1.0 / 720.0 + z * (1.0 / 40_320.0 + z * (-1.0 / 3_628_800.0)))));
    2.0 * c * c - 1.0
}

/// Σ_i cos(Δφ_i − k_i (γ ΔX_C\[i\] + ΔO\[i\]) · u_d) for every direction d, into `acc`
/// (overwritten). The directions are the inner loop (vectorised).
fn accumulate(array: &SpectrumArray, dirs: &Directions, gamma: f32, acc: &mut Vec<f32>) {
    acc.clear();
    acc.resize(dirs.len(), 0.0);
    for i in 0..array.len() {
        let (a, k, c, o) = (
            array.phase[i],
            array.wavenumber[i],
            array.camera_step[i],
            array.offset_step[i],
        );
        let w = [
            k * (gamma * c[0] + o[0]),
            k * (gamma * c[1] + o[1]),
            k * (gamma * c[2] + o[2]),
        ];
        for (((s, x), y), z) in acc.iter_mut().zip(&dirs.x).zip(&dirs.y).zip(&dirs.z) {
            *s += cos_f32(a - (w[0] * x + w[1] * y + w[2] * z));
        }
    }
}

/// The largest entry and its index (first of equals); `None` when empty.
fn argmax(values: &[f32]) -> Option<(usize, f32)> {
    let mut best: Option<(usize, f32)> = None;
    for (i, v) in values.iter().enumerate() {
        if best.is_none_or(|(_, b)| *v > b) {
            best = Some((i, *v));
        }
    }
    best
}

/// Eq. 4.12's answer.
#[derive(Debug, Clone, PartialEq)]
pub struct SpectrumPeak {
    /// γ.
    pub scale: f64,
    /// (α_{A_j}, β_{A_j}) per array, as directions (tag towards antenna).
    pub directions: Vec<Unit<Vector3<f64>>>,
    /// P at each array's peak (Eq. 4.10, S of Eq. 4.12).
    pub powers: Vec<f64>,
    /// (1/M) Σ_j S_j at the chosen γ.
    pub mean_power: f64,
}

/// sin x and cos x to ~5e-6 for |x| ≤ 30, as [`cos_f32`]: sin and cos of x/2 by their Taylor
/// series to x¹¹ and x¹⁰, then the double-angle formulas.
#[inline(always)]
fn sin_cos_f32(x: f32) -> (f32, f32) {
    const TAU: f32 = std::f32::consts::TAU;
    const INV_TAU: f32 = 1.0 / std::f32::consts::TAU;
    const ROUND: f32 = 12_582_912.0;
    let k = (x * INV_TAU + ROUND) - ROUND;
    let h = 0.5 * (x - k * TAU);
    let z = h * h;
    let s = h
        * (1.0
            + z * (-1.0 / 6.0
                + z * (1.0 / 120.0
                    + z * (-1.0 / 5040.0 + z * (1.0 / 362_880.0 + z * (-1.0 / 39_916_800.0))))));
    let c = 1.0
        + z * (-1.0 / 2.0
            + z * (1.0 / 24.0
                + z * (-1.0 / 720.0 + z * (1.0 / 40_320.0 + z * (-1.0 / 3_628_800.0)))));
    (2.0 * s * c, 1.0 - 2.0 * s * s)
}

/// Directions per block of the recurrence kernel.
const BLOCK: usize = 16;

/// For γ_m = γ₀ + m·Δγ, m < `count`: the largest Σ_i cos(Δφ_i − k_i(γ_m ΔX_C\[i\] + ΔO\[i\])·u)
/// over the directions, and where (first of equals). Along the γ grid the angle falls by
/// k_i Δγ ΔX_C\[i\]·u each step, so one sine and cosine per (pair, direction) and a complex
/// rotation per γ replace a cosine per (pair, direction, γ): ~2.5× fewer operations on
/// Eq. 4.12's 30-value grids. Directions are processed 16 at a time (vectorised), with the
/// block's sums for every γ kept in `work`.
fn best_per_gamma(
    array: &SpectrumArray,
    dirs: &Directions,
    gamma0: f32,
    step: f32,
    count: usize,
    work: &mut Vec<f32>,
) -> Vec<(f32, usize)> {
    let mut best = vec![(f32::NEG_INFINITY, 0usize); count];
    work.clear();
    work.resize(count * BLOCK, 0.0);
    for start in (0..dirs.len()).step_by(BLOCK) {
        let len = BLOCK.min(dirs.len() - start);
        let (mut ux, mut uy, mut uz) = ([0f32; BLOCK], [0f32; BLOCK], [0f32; BLOCK]);
        ux[..len].copy_from_slice(&dirs.x[start..start + len]);
        uy[..len].copy_from_slice(&dirs.y[start..start + len]);
        uz[..len].copy_from_slice(&dirs.z[start..start + len]);
        work.fill(0.0);
        for i in 0..array.len() {
            let (a, k, c, o) = (
                array.phase[i],
                array.wavenumber[i],
                array.camera_step[i],
                array.offset_step[i],
            );
            let w0 = [
                k * (gamma0 * c[0] + o[0]),
                k * (gamma0 * c[1] + o[1]),
                k * (gamma0 * c[2] + o[2]),
            ];
            let ws = [k * step * c[0], k * step * c[1], k * step * c[2]];
            let (mut zr, mut zi, mut rr, mut ri) =
                ([0f32; BLOCK], [0f32; BLOCK], [0f32; BLOCK], [0f32; BLOCK]);
            for l in 0..BLOCK {
                let theta = a - (w0[0] * ux[l] + w0[1] * uy[l] + w0[2] * uz[l]);
                let delta = ws[0] * ux[l] + ws[1] * uy[l] + ws[2] * uz[l];
                let (s0, c0) = sin_cos_f32(theta);
                let (sd, cd) = sin_cos_f32(delta);
                zr[l] = c0;
                zi[l] = s0;
                rr[l] = cd;
                ri[l] = -sd;
            }
            for row in work.chunks_exact_mut(BLOCK) {
                for l in 0..BLOCK {
                    row[l] += zr[l];
                    let r = zr[l] * rr[l] - zi[l] * ri[l];
                    zi[l] = zr[l] * ri[l] + zi[l] * rr[l];
                    zr[l] = r;
                }
            }
        }
        for (m, row) in work.chunks_exact(BLOCK).enumerate() {
            for (l, v) in row[..len].iter().enumerate() {
                if *v > best[m].0 {
                    best[m] = (*v, start + l);
                }
            }
        }
    }
    best
}

/// Whether `gammas` is γ₀ + m·Δγ (Δγ > 0), as [`super::scale::scale_grid`] makes it.
fn uniform_step(gammas: &[f64]) -> Option<f64> {
    let (first, second) = (gammas.first()?, gammas.get(1)?);
    let step = second - first;
    let ok = step > 0.0
        && gammas
            .iter()
            .enumerate()
            .all(|(m, g)| (g - (first + m as f64 * step)).abs() <= 1e-9 * g.abs().max(1.0));
    ok.then_some(step)
}

/// Eq. 4.12: over `gammas` and `dirs`, the γ maximising the antennas' mean peak power, and each
/// array's best direction at it (first of equals, smallest γ of equals). `None` when
/// `arrays`, `dirs` or `gammas` is empty or an array has no pair. `scratch` is reused between
/// calls. A uniform γ grid goes through the recurrence kernel (`best_per_gamma`), any other
/// through one direct evaluation per γ.
pub fn search_eq_4_12(
    arrays: &[&SpectrumArray],
    dirs: &Directions,
    gammas: &[f64],
    scratch: &mut Vec<f32>,
) -> Option<SpectrumPeak> {
    if arrays.is_empty()
        || dirs.is_empty()
        || gammas.is_empty()
        || arrays.iter().any(|a| a.is_empty())
    {
        return None;
    }
    // per_array[j][m] = (Σ cos at the best direction, its index).
    let per_array: Vec<Vec<(f32, usize)>> = match uniform_step(gammas) {
        Some(step) => arrays
            .iter()
            .map(|a| {
                best_per_gamma(
                    a,
                    dirs,
                    gammas[0] as f32,
                    step as f32,
                    gammas.len(),
                    scratch,
                )
            })
            .collect(),
        None => arrays
            .iter()
            .map(|a| {
                gammas
                    .iter()
                    .filter_map(|g| {
                        accumulate(a, dirs, *g as f32, scratch);
                        argmax(scratch).map(|(i, v)| (v, i))
                    })
                    .collect()
            })
            .collect(),
    };
    let mut best: Option<(usize, f64)> = None;
    for m in 0..gammas.len() {
        let mut mean = 0.0;
        for (a, p) in arrays.iter().zip(&per_array) {
            mean += f64::from(p.get(m)?.0) / a.len() as f64;
        }
        mean /= arrays.len() as f64;
        if best.is_none_or(|(_, b)| mean > b) {
            best = Some((m, mean));
        }
    }
    let (m, mean_power) = best?;
    Some(SpectrumPeak {
        scale: gammas[m],
        directions: per_array
            .iter()
            .filter_map(|p| dirs.get(p[m].1).copied())
            .collect(),
        powers: arrays
            .iter()
            .zip(&per_array)
            .map(|(a, p)| f64::from(p[m].0) / a.len() as f64)
            .collect(),
        mean_power,
    })
}

/// Eq. 4.20 for one array: the direction of largest P at scale γ within the refinement window
/// around `centre`, with its P. `None` when the window is empty or the array has no pair.
pub fn refine_eq_4_20(
    array: &SpectrumArray,
    centre: &Unit<Vector3<f64>>,
    gamma: f64,
    patch: &RefinementPatch,
    frame: &SearchFrame,
    scratch: &mut Vec<f32>,
) -> Option<(Unit<Vector3<f64>>, f64)> {
    if array.is_empty() {
        return None;
    }
    let dirs = patch.around(centre, frame);
    accumulate(array, &dirs, gamma as f32, scratch);
    let (i, s) = argmax(scratch)?;
    Some((*dirs.get(i)?, f64::from(s) / array.len() as f64))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polynomial_cosine_is_within_5e_6() {
        let mut worst = 0.0f64;
        for i in -300_000..=300_000 {
            let x = (i as f32) * 1e-4; // ±30 rad
            let e = (f64::from(cos_f32(x)) - f64::from(x).cos()).abs();
            worst = worst.max(e);
        }
        assert!(worst < 5e-6, "{worst}");
    }

    #[test]
    fn polynomial_sine_and_cosine_are_within_5e_6() {
        let mut worst = 0.0f64;
        for i in -300_000..=300_000 {
            let x = (i as f32) * 1e-4;
            let (s, c) = sin_cos_f32(x);
            let x = f64::from(x);
            worst = worst
                .max((f64::from(s) - x.sin()).abs())
                .max((f64::from(c) - x.cos()).abs());
        }
        assert!(worst < 5e-6, "{worst}");
    }

    #[test]
    fn recurrence_kernel_agrees_with_direct_evaluation() {
        use crate::fusion::mvo::array::ArraySample;
        use crate::fusion::mvo::phase::phase_differences;
        // Arbitrary phases on a wiggly path: the two kernels must rank alike.
        let samples: Vec<ArraySample> = (0..40)
            .map(|i| {
                let t = i as f64;
                ArraySample {
                    time_us: i,
                    camera: Vector3::new(
                        0.01 * t,
                        0.004 * (0.7 * t).sin(),
                        0.003 * (0.4 * t).cos(),
                    ),
                    offset_m: Vector3::new(0.001 * (0.3 * t).sin(), 0.0, 0.0),
                    phase_rad: (1.7 * t + 0.3 * t * t).rem_euclid(std::f64::consts::TAU),
                    channel: 1,
                    frequency_hz: 920.625e6,
                    hardware_offset_rad: None,
                }
            })
            .collect();
        let pairs = phase_differences(&samples, PhaseModulus::TwoPi);
        let a = SpectrumArray::new(&samples, &pairs, PhaseModulus::TwoPi);
        let f = SearchFrame::from_boresight(&Vector3::z_axis());
        let dirs = coarse_grid(&f, 5.0);
        let gammas: Vec<f64> = (1..=30).map(|m| 0.1 * m as f64).collect();
        let mut w = Vec::new();
        let fast = best_per_gamma(&a, &dirs, 0.1, 0.1, 30, &mut w);
        for (m, g) in gammas.iter().enumerate() {
            accumulate(&a, &dirs, *g as f32, &mut w);
            let (i, v) = argmax(&w).unwrap();
            let exact_best = power_eq_4_10(&a, dirs.get(i).unwrap(), *g);
            let exact_fast = power_eq_4_10(&a, dirs.get(fast[m].1).unwrap(), *g);
            assert!(
                (f64::from(fast[m].0 - v)).abs() < 1e-3,
                "γ {g}: {} vs {v}",
                fast[m].0
            );
            assert!((exact_best - exact_fast).abs() < 1e-4, "γ {g}");
        }
        assert!(uniform_step(&gammas).is_some());
        assert!(uniform_step(&[0.1, 0.2, 0.4]).is_none());
    }

    #[test]
    fn grids_have_the_expected_sizes() {
        let f = SearchFrame::from_boresight(&Vector3::z_axis());
        assert_eq!(coarse_grid(&f, 5.0).len(), 37 * 37);
        assert_eq!(coarse_grid(&f, 1.0).len(), 181 * 181);
        let p = RefinementPatch::new(1.0, 20.0);
        assert_eq!(p.offsets.len(), 41 * 41);
        // Around a direction well inside the hemisphere the window is whole, and its corners
        // lie 20° from the centre along both chart axes.
        let c = f.direction(Doa {
            azimuth_deg: 90.0,
            elevation_deg: 60.0,
        });
        let d = p.around(&c, &f);
        assert_eq!(d.len(), 41 * 41);
        let max_angle = d
            .exact
            .iter()
            .map(|u| u.dot(&c).clamp(-1.0, 1.0).acos().to_degrees())
            .fold(0.0, f64::max);
        assert!((max_angle - 28.0).abs() < 0.5, "{max_angle}"); // the corner, ≈ √2·20° on a sphere
                                                                // At the hemisphere's edge half the window is behind the antennas.
        let edge = f.direction(Doa {
            azimuth_deg: 90.0,
            elevation_deg: 0.0,
        });
        assert!(p.around(&edge, &f).len() < 41 * 41 * 6 / 10);
    }
}
