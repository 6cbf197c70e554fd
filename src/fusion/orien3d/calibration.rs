//! The tag phase shift φ_T and the scaled modulation factor ε²ρ_T^Δ from recordings of the two
//! tags apart (non-coupling) and side by side (coupling) at the same places (thesis Sec. 5.5,
//! Eq. 5.15–5.28), and the modulation factor from impedances (Eq. 5.25–5.27).

use num_complex::Complex64;

use super::model::{wrap_pm_pi, Reading};
use crate::stats::median;
use std::f64::consts::PI;

/// One calibration recording: both tags read apart and then side by side (`D` apart), without
/// moving the antenna, with negligible multipath (the thesis' Fig. 5.5a).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CouplingRecording {
    /// Tag 1 and tag 2 apart: `⟨𝓡̄, 𝓟̄'⟩`.
    pub apart: [Reading; 2],
    /// Tag 1 and tag 2 side by side: `⟨𝓡, 𝓟'⟩`.
    pub together: [Reading; 2],
}

/// What the search needs besides the recordings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationConstants {
    /// λ, m.
    pub wavelength_m: f64,
    /// D, m (≤ λ/4).
    pub spacing_m: f64,
    /// Eq. 5.21b's bounds: `max(g_{T2}) g₁₂ g₂₁` for `U_{T1}` and `max(g_{T1}) g₁₂ g₂₁` for
    /// `U_{T2}`, from the pattern set.
    pub u_max: [f64; 2],
    /// 𝔻₁₂·𝔻₂₁ (Eq. 5.28's denominator).
    pub mutual_directivity: f64,
}

/// `d_{T1} − d_{T2}` from the non-coupling phases (Eq. 5.5: `𝓟̄'₁ − 𝓟̄'₂ = −4π(d₁ − d₂)/λ mod
/// π`), taking the difference within `±λ/8` (the phases fix it only modulo λ/4).
pub fn distance_difference_from_phases(apart: &[Reading; 2], wavelength_m: f64) -> f64 {
    let dp = apart[0].phase_rad - apart[1].phase_rad;
    let w = (dp + PI / 2.0).rem_euclid(PI) - PI / 2.0;
    -w * wavelength_m / (4.0 * PI)
}

/// Eq. 5.19: `Θ_{Ti} = (𝓟'_{Ti} − 𝓟̄'_{Ti}) mod [−π, π]`.
pub fn coupling_phase_eq_5_19(together: &Reading, apart: &Reading) -> f64 {
    wrap_pm_pi(together.phase_rad - apart.phase_rad)
}

/// Eq. 5.20: `V_{T1} = 2π/λ (D − Δd) + φ_T`, `V_{T2} = 2π/λ (D + Δd) + φ_T` with
/// `Δd = d_{T1} − d_{T2}`.
pub fn v_eq_5_20(wavelength_m: f64, spacing_m: f64, delta_d_m: f64, phi_t: f64) -> [f64; 2] {
    let k = 2.0 * PI / wavelength_m;
    [
        k * (spacing_m - delta_d_m) + phi_t,
        k * (spacing_m + delta_d_m) + phi_t,
    ]
}

/// Eq. 5.21a: `U = −tan Θ / (sin V + cos V tan Θ)` (the inversion of Eq. 5.15b).
pub fn u_eq_5_21(theta: f64, v: f64) -> f64 {
    let t = theta.tan();
    -t / (v.sin() + v.cos() * t)
}

/// Eq. 5.15a / 5.23: `Γ = √(1 + 2U cos V + U²)`.
pub fn gamma_eq_5_23(u: f64, v: f64) -> f64 {
    (1.0 + 2.0 * u * v.cos() + u * u).sqrt()
}

/// Eq. 5.15b: `Θ = arctan(−U sin V / (1 + U cos V))`, as the angle of `1 + U e^{−JV}`.
pub fn theta_eq_5_15(u: f64, v: f64) -> f64 {
    (1.0 + u * Complex64::from_polar(1.0, -v)).arg()
}

/// Eq. 5.17–5.23 at one guess of φ_T: `𝕁(φ_T)`, or `None` when Eq. 5.21b's bounds fail.
pub fn j_eq_5_17(rec: &CouplingRecording, c: &CalibrationConstants, phi_t: f64) -> Option<f64> {
    let dd = distance_difference_from_phases(&rec.apart, c.wavelength_m);
    let v = v_eq_5_20(c.wavelength_m, c.spacing_m, dd, phi_t);
    let mut u = [0.0; 2];
    for i in 0..2 {
        let th = coupling_phase_eq_5_19(&rec.together[i], &rec.apart[i]);
        u[i] = u_eq_5_21(th, v[i]);
        if !(u[i].is_finite() && u[i] > 0.0 && u[i] < c.u_max[i]) {
            return None;
        }
    }
    // Eq. 5.18: (d₂/d₁)² from the non-coupling RSSI; Eq. 5.22: (g₁/g₂)² ≈ U₂/U₁ (d₁/d₂)².
    let d2_over_d1_sq = 10f64.powf((rec.apart[0].rssi_dbm - rec.apart[1].rssi_dbm) / 20.0);
    let gain_ratio_sq = u[1] / u[0] / d2_over_d1_sq;
    let gamma = [gamma_eq_5_23(u[0], v[0]), gamma_eq_5_23(u[1], v[1])];
    let measured = 10f64.powf((rec.together[0].rssi_dbm - rec.together[1].rssi_dbm) / 20.0);
    Some((gain_ratio_sq * d2_over_d1_sq * gamma[0] / gamma[1] - measured).abs())
}

/// Steps of the φ_T search over `(0, 2π)`.
pub const PHASE_SEARCH_STEPS: u32 = 6283;

/// Eq. 5.24: `φ_T* = argmin 𝕁(φ_T)` over `(0, 2π)` (a 1 mrad grid); `None` when no guess meets
/// Eq. 5.21b. 𝕁 is the modulus of one real function of φ_T, which can have more than one root:
/// a single recording may answer a wrong root; [`calibrate`]'s median over recordings is the
/// estimate (as the thesis reports, Fig. 5.5d).
pub fn tag_phase_shift_eq_5_24(rec: &CouplingRecording, c: &CalibrationConstants) -> Option<f64> {
    let mut best: Option<(f64, f64)> = None;
    for i in 1..PHASE_SEARCH_STEPS {
        let phi = 2.0 * PI * f64::from(i) / f64::from(PHASE_SEARCH_STEPS);
        if let Some(j) = j_eq_5_17(rec, c, phi) {
            if best.is_none_or(|(_, b)| j < b) {
                best = Some((phi, j));
            }
        }
    }
    best.map(|(p, _)| p)
}

/// Eq. 5.28 (its `D ≪ d` form): `ε²ρ_T^Δ = √(U₁U₂) / (𝔻₁₂𝔻₂₁)` with `U` from Eq. 5.21 at φ_T.
pub fn scaled_modulation_eq_5_28(
    rec: &CouplingRecording,
    c: &CalibrationConstants,
    phi_t: f64,
) -> Option<f64> {
    let dd = distance_difference_from_phases(&rec.apart, c.wavelength_m);
    let v = v_eq_5_20(c.wavelength_m, c.spacing_m, dd, phi_t);
    let mut u = [0.0; 2];
    for i in 0..2 {
        let th = coupling_phase_eq_5_19(&rec.together[i], &rec.apart[i]);
        u[i] = u_eq_5_21(th, v[i]);
        if !(u[i].is_finite() && u[i] > 0.0) {
            return None;
        }
    }
    Some((u[0] * u[1]).sqrt() / c.mutual_directivity)
}

/// The calibration of a set of recordings: the medians the thesis reports (Fig. 5.5d,
/// Table 5.1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Orien3dCalibration {
    /// Median φ_T*, rad.
    pub tag_phase_shift_rad: f64,
    /// Median ε²ρ_T^Δ at that φ_T.
    pub scaled_modulation: f64,
    /// Recordings used for φ_T (those meeting Eq. 5.21b).
    pub used_for_phase: usize,
    /// Recordings used for ε²ρ_T^Δ.
    pub used_for_modulation: usize,
}

/// Eq. 5.24 and 5.28 over recordings, medians; `None` when no recording is usable.
pub fn calibrate(
    recs: &[CouplingRecording],
    c: &CalibrationConstants,
) -> Option<Orien3dCalibration> {
    let mut phis: Vec<f64> = recs
        .iter()
        .filter_map(|r| tag_phase_shift_eq_5_24(r, c))
        .collect();
    let used_for_phase = phis.len();
    let phi = median(&mut phis)?;
    let mut rhos: Vec<f64> = recs
        .iter()
        .filter_map(|r| scaled_modulation_eq_5_28(r, c, phi))
        .collect();
    let used_for_modulation = rhos.len();
    Some(Orien3dCalibration {
        tag_phase_shift_rad: phi,
        scaled_modulation: median(&mut rhos)?,
        used_for_phase,
        used_for_modulation,
    })
}

/// Largest ε²ρ_T^Δ Eq. 5.21b's bounds admit (ours: twice Table 5.1's largest, 1.027; the
/// thesis' bound `max(g) g₁₂ g₂₁` alone would refuse any ε²ρ above 1, and its own 4 cm value is
/// 1.027).
pub const MAX_SCALED_MODULATION: f64 = 2.0;

/// The constants of Eq. 5.15–5.28 for a pair model: λ, D, Eq. 5.21b's bounds
/// `MAX_SCALED_MODULATION · max(g_{T2}) 𝔻₁₂𝔻₂₁` (for `U_{T1}`) and `… max(g_{T1}) …` (for
/// `U_{T2}`) from its pattern set, and 𝔻₁₂𝔻₂₁.
pub fn constants_of(model: &super::model::PairModel) -> CalibrationConstants {
    let m = model.coupling.mutual_directivity;
    CalibrationConstants {
        wavelength_m: model.wavelength_m,
        spacing_m: model.spacing_m,
        u_max: [
            MAX_SCALED_MODULATION * model.max_gain(1) * m,
            MAX_SCALED_MODULATION * model.max_gain(0) * m,
        ],
        mutual_directivity: m,
    }
}

/// The recordings of two sessions made at the same places, one with the tags apart
/// (non-coupling: each read as if alone) and one side by side (coupling), as the thesis records
/// them (Sec. 5.5, Fig. 5.5a): for every window of `window_ns` over the span both cover, the
/// window fingerprint of each ([`super::fingerprint::window_fingerprint`]); windows where
/// either lacks a tag are left out. Times are the readers' (both sessions on one timeline).
pub fn coupling_recordings(
    apart: [&[super::fingerprint::TagSample]; 2],
    together: [&[super::fingerprint::TagSample]; 2],
    window_ns: i64,
) -> Vec<CouplingRecording> {
    use super::fingerprint::window_fingerprint;
    let span = |v: [&[super::fingerprint::TagSample]; 2]| {
        let first = v.iter().filter_map(|s| s.first()).map(|s| s.utc_ns).max();
        let last = v.iter().filter_map(|s| s.last()).map(|s| s.utc_ns).min();
        first.zip(last)
    };
    let (Some((a0, a1)), Some((t0, t1))) = (span(apart), span(together)) else {
        return Vec::new();
    };
    let (start, end) = (a0.max(t0), a1.min(t1));
    if window_ns <= 0 || end <= start {
        return Vec::new();
    }
    let mut out = Vec::new();
    let mut t = start.saturating_add(window_ns);
    while t <= end {
        if let (Ok(a), Ok(g)) = (
            window_fingerprint(apart[0], apart[1], t, window_ns),
            window_fingerprint(together[0], together[1], t, window_ns),
        ) {
            out.push(CouplingRecording {
                apart: [a.fingerprint.tag1, a.fingerprint.tag2],
                together: [g.fingerprint.tag1, g.fingerprint.tag2],
            });
        }
        t = t.saturating_add(window_ns);
    }
    out
}

/// Eq. 5.26: `ρ = (Z_chip − Z_ant*) / (Z_chip + Z_ant)`.
pub fn reflection_coefficient_eq_5_26(z_chip: Complex64, z_ant: Complex64) -> Complex64 {
    (z_chip - z_ant.conj()) / (z_chip + z_ant)
}

/// Eq. 5.25: `ρ̄_T^Δ = |ρ^A − ρ^B|²` for the absorbing chip state A and reflecting state B.
pub fn modulation_factor_eq_5_25(
    z_chip_a: Complex64,
    z_chip_b: Complex64,
    z_ant: Complex64,
) -> f64 {
    (reflection_coefficient_eq_5_26(z_chip_a, z_ant)
        - reflection_coefficient_eq_5_26(z_chip_b, z_ant))
    .norm_sqr()
}

/// Eq. 5.27 into Eq. 5.25: the coupled modulation factor with `Z'_ant = Z_ant + Z₁₂`.
pub fn coupled_modulation_factor_eq_5_27(
    z_chip_a: Complex64,
    z_chip_b: Complex64,
    z_ant: Complex64,
    z12: Complex64,
) -> f64 {
    modulation_factor_eq_5_25(z_chip_a, z_chip_b, z_ant + z12)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::antenna::geometry::{wavelength_m, THESIS_FREQUENCY_HZ};

    #[test]
    fn modulation_factor_of_a_matched_chip_is_one() {
        // Sec. 5.5.2's example: Z_ant = 9.26 + j185.06 Ω, Z_A = Z_ant*, Z_B = 0: ρ^A = 0,
        // ρ^B = −Z*/Z of modulus 1, so ρ̄ = 1.
        let z = Complex64::new(9.26, 185.06);
        let m = modulation_factor_eq_5_25(z.conj(), Complex64::new(0.0, 0.0), z);
        assert!((m - 1.0).abs() < 1e-12);
        // By hand with a resistive mismatch: Z_ant = 50, Z_A = 150, Z_B = 0: ρ^A = 0.5,
        // ρ^B = −1, |1.5|² = 2.25.
        let m = modulation_factor_eq_5_25(
            Complex64::new(150.0, 0.0),
            Complex64::new(0.0, 0.0),
            Complex64::new(50.0, 0.0),
        );
        assert!((m - 2.25).abs() < 1e-12);
        // Coupled: Z' = 50 + 50 = 100 with Z_A = 150: ρ^A = 0.2, ρ^B = −1: 1.44.
        let m = coupled_modulation_factor_eq_5_27(
            Complex64::new(150.0, 0.0),
            Complex64::new(0.0, 0.0),
            Complex64::new(50.0, 0.0),
            Complex64::new(50.0, 0.0),
        );
        assert!((m - 1.44).abs() < 1e-12);
    }

    #[test]
    fn u_inverts_theta() {
        for (u, v) in [(0.3, 1.0), (0.9, 2.5), (1.4, -0.7), (0.05, 4.0)] {
            let th = theta_eq_5_15(u, v);
            assert!((u_eq_5_21(th, v) - u).abs() < 1e-9, "{u} {v}");
            // …also with Θ off by π (the reader's ambiguity): tan removes it.
            assert!((u_eq_5_21(th + PI, v) - u).abs() < 1e-9);
        }
        // By hand: U = 1, V = π/2: Θ = arg(1 − J) = −π/4, Γ = √2.
        assert!((theta_eq_5_15(1.0, PI / 2.0) + PI / 4.0).abs() < 1e-12);
        assert!((gamma_eq_5_23(1.0, PI / 2.0) - 2f64.sqrt()).abs() < 1e-12);
    }

    /// Recordings made with Eq. 5.3/5.5/5.16 forward from a known φ_T and ρ.
    fn recordings(
        phi_t: f64,
        rho: f64,
        mutual: f64,
    ) -> (Vec<CouplingRecording>, CalibrationConstants) {
        let lam = wavelength_m(THESIS_FREQUENCY_HZ);
        let dd = 0.04;
        let mut out = Vec::new();
        for (d0, cc, g1, g2) in [
            (1.5, 0.3, 1.3, 1.1),
            (2.0, -0.5, 1.0, 1.4),
            (2.5, 0.8, 1.2, 0.9),
            (1.2, -0.1, 1.5, 1.5),
            (3.0, 0.6, 0.8, 1.1),
        ] {
            let (d1, d2): (f64, f64) = (d0 + dd * cc / 2.0, d0 - dd * cc / 2.0);
            // Non-coupling: equal gains ḡ, phases −4πd/λ + const, RSSI ∝ 1/d².
            let common = 0.7;
            let apart = [
                Reading {
                    rssi_dbm: -40.0 - 40.0 * d1.log10(),
                    phase_rad: super::super::model::wrap_pi(-4.0 * PI * d1 / lam + common),
                },
                Reading {
                    rssi_dbm: -40.0 - 40.0 * d2.log10(),
                    phase_rad: super::super::model::wrap_pi(-4.0 * PI * d2 / lam + common),
                },
            ];
            // Coupling: U, V of Eq. 5.16 with the exact distances.
            let u1 = rho * g2 * mutual * d1 / (g1 * (d2 + dd));
            let u2 = rho * g1 * mutual * d2 / (g2 * (d1 + dd));
            let v1 = 2.0 * PI / lam * (d2 + dd - d1) + phi_t;
            let v2 = 2.0 * PI / lam * (d1 + dd - d2) + phi_t;
            let together = [
                Reading {
                    rssi_dbm: -40.0 - 40.0 * d1.log10()
                        + 40.0 * g1.log10()
                        + 20.0 * gamma_eq_5_23(u1, v1).log10(),
                    phase_rad: super::super::model::wrap_pi(
                        apart[0].phase_rad + theta_eq_5_15(u1, v1),
                    ),
                },
                Reading {
                    rssi_dbm: -40.0 - 40.0 * d2.log10()
                        + 40.0 * g2.log10()
                        + 20.0 * gamma_eq_5_23(u2, v2).log10(),
                    phase_rad: super::super::model::wrap_pi(
                        apart[1].phase_rad + theta_eq_5_15(u2, v2),
                    ),
                },
            ];
            out.push(CouplingRecording { apart, together });
        }
        let c = CalibrationConstants {
            wavelength_m: lam,
            spacing_m: dd,
            u_max: [1.6 * mutual * 2.0, 1.6 * mutual * 2.0],
            mutual_directivity: mutual,
        };
        (out, c)
    }

    #[test]
    fn distance_difference_by_hand() {
        let lam = 0.32;
        let apart = [
            Reading {
                rssi_dbm: 0.0,
                phase_rad: super::super::model::wrap_pi(-4.0 * PI * 1.01 / lam),
            },
            Reading {
                rssi_dbm: 0.0,
                phase_rad: super::super::model::wrap_pi(-4.0 * PI * 1.0 / lam),
            },
        ];
        assert!((distance_difference_from_phases(&apart, lam) - 0.01).abs() < 1e-9);
    }

    #[test]
    fn search_recovers_the_tag_phase_shift_and_modulation() {
        for phi_t in [3.0, PI, 2.2] {
            let (recs, c) = recordings(phi_t, 0.9, 1.1);
            let mut near = 0;
            for r in &recs {
                let p = tag_phase_shift_eq_5_24(r, &c).unwrap();
                // The truth is a root of 𝕁 (up to Eq. 5.22's D ≪ d approximation), and the
                // search's answer is at least as good a root
                let j_true = j_eq_5_17(r, &c, phi_t).unwrap();
                assert!(j_true < 0.02, "𝕁(φ_T) = {j_true}");
                // (the argmin over the grid is no worse than the grid points around φ_T).
                let step = 2.0 * PI / f64::from(PHASE_SEARCH_STEPS);
                let below = (phi_t / step).floor() * step;
                let around = [below, below + step]
                    .map(|g| j_eq_5_17(r, &c, g).unwrap_or(f64::INFINITY))
                    .into_iter()
                    .fold(f64::INFINITY, f64::min);
                assert!(
                    j_eq_5_17(r, &c, p).unwrap() <= around + 1e-12,
                    "{p} vs {phi_t}"
                );
                // 𝕁 is one real equation in φ_T: a recording may have a second root (with
                // φ_T = 3 one of these has another at 2.70), so one recording is not enough…
                near += usize::from(wrap_pm_pi(p - phi_t).abs() < 0.02);
            }
            // …most recordings agree, and the median (Sec. 5.5.1, Fig. 5.5d) is the truth.
            assert!(near >= 4, "{near} of 5 recordings at φ_T = {phi_t}");
            let cal = calibrate(&recs, &c).unwrap();
            assert_eq!(cal.used_for_phase, 5);
            assert!(wrap_pm_pi(cal.tag_phase_shift_rad - phi_t).abs() < 0.01);
            // Eq. 5.28 (D ≪ d form): √(U₁U₂)/𝔻₁₂𝔻₂₁ ≈ ρ.
            assert!((cal.scaled_modulation - 0.9).abs() < 0.03, "{cal:?}");
        }
    }
}
