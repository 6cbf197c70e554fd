//! RF-Focus' matching score Γ (thesis Eq. 3.38) between one tag's cleaned dual-antenna phase
//! and a proposal's distances to the two antennas:
//!
//! `Γ(P) = max_{φ_m} ½ Σ_{k=1,2} |cos Δϑ_k|`, `Δϑ_k = φ(A_k) − 4πf·d₀(A_k, P)/c − φ_m − φ_h*(A_k, f)`
//!
//! with φ_m the multipath phase both antennas share (the dual-antenna hypothesis, Sec. 3.2.5).
//!
//! **Closed form.** With the residuals `a_k = φ(A_k) − 4πf d₀(A_k)/c − φ_h*(A_k)` and
//! `δ = a₁ − a₂`, `|x| + |y| = max(|x + y|, |x − y|)` gives
//! `|cos(a₁ − φ)| + |cos(a₂ − φ)| = max(2|cos(δ/2)||cos(ā − φ)|, 2|sin(δ/2)||sin(ā − φ)|)`,
//! `ā = (a₁ + a₂)/2`, so `Γ = max(|cos(δ/2)|, |sin(δ/2)|)`, reached at `φ_m = ā` or `ā + π/2`
//! (mod π). No search is needed.
//!
//! **What follows from it** (worth knowing when reading the evaluation): Γ depends on the
//! proposal only through the antenna-differential residual δ; the common-mode part is absorbed
//! by φ_m. Γ ranges over `[cos(π/4), 1] ≈ [0.707, 1]`, not `[0, 1]` as the thesis' analysis
//! suggests ("otherwise … close to 0"), and a wrong proposal scores low only if it shifts
//! `d₀(A₁) − d₀(A₂)` by about λ/8 (mod λ/4). A proposal moved by a distance s shifts that
//! difference by at most `s·|u₁ − u₂| = 2s·sin(θ/2)`, θ the angle the antennas subtend at
//! it: in the thesis' setup (35 cm apart, 1.8 m up, θ ≈ 11°) a λ/8 move changes Γ by about 1%;
//! the discrimination comes from the 1/|u₁ − u₂| ≈ 42 cm stripes of Γ across the belt and from
//! the object's motion over the N samples.

use std::f64::consts::FRAC_PI_2;

use super::observation::{AntennaSample, DualSample};
use super::phase::{round_trip_phase, wrap_half_pi};
use super::scorer::{unit_score, MatchScorer, Method, ScoreInput, ScoreSkip};

/// Eq. 3.38's per-antenna residual before φ_m: `a = φ − 4πf·d/c − φ_h*` (rad, not wrapped).
pub fn phase_residual(s: &AntennaSample, distance_m: f64, offset_rad: f64) -> f64 {
    s.phase_rad - round_trip_phase(s.frequency_hz, distance_m) - offset_rad
}

/// Γ and the maximising shared multipath phase.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchingScore {
    /// Γ, in `[cos(π/4), 1]`.
    pub gamma: f64,
    /// The φ_m reaching it, in `(−π/2, π/2]` (it is defined mod π).
    pub multipath_phase_rad: f64,
}

/// Eq. 3.38 from the two residuals `[a₁, a₂]` ([`phase_residual`]), in closed form (module
/// doc). Non-finite residuals give Γ = cos(π/4) (the minimum) and φ_m = 0, never NaN.
pub fn matching_score(residuals: [f64; 2]) -> MatchingScore {
    let [a1, a2] = residuals;
    if !a1.is_finite() || !a2.is_finite() {
        return MatchingScore {
            gamma: std::f64::consts::FRAC_1_SQRT_2,
            multipath_phase_rad: 0.0,
        };
    }
    // Work with δ mod π in (−π/2, π/2]: |cos| makes each term π-periodic in its residual.
    let delta = wrap_half_pi(a1 - a2);
    // φ = a₂ + δ/2 is (a₁ + a₂)/2 up to a multiple of π/2 that keeps a₁ − φ ≡ δ/2 and
    // a₂ − φ = −δ/2 (mod π). With |δ| ≤ π/2 the cosine branch always wins; the sine branch is
    // kept for the tie at δ = π/2.
    let mean = a2 + 0.5 * delta;
    let (c, s) = ((0.5 * delta).cos().abs(), (0.5 * delta).sin().abs());
    let (gamma, phi) = if c >= s {
        (c, mean)
    } else {
        (s, mean + FRAC_PI_2)
    };
    MatchingScore {
        gamma,
        multipath_phase_rad: wrap_half_pi(phi),
    }
}

/// Eq. 3.38 for a sample and a proposal's distances `[d(A₁), d(A₂)]`; `None` when an antenna's
/// channel has no offset in the table.
pub fn matching_score_at(sample: &DualSample, distances: [f64; 2]) -> Option<MatchingScore> {
    let [s1, s2] = &sample.antennas;
    let a1 = phase_residual(s1, distances[0], s1.offset_rad?);
    let a2 = phase_residual(s2, distances[1], s2.offset_rad?);
    Some(matching_score([a1, a2]))
}

/// RF-Focus' scorer: Γ of Eq. 3.38 per proposal.
#[derive(Debug, Clone, Copy, Default)]
pub struct RfFocus;

impl MatchScorer for RfFocus {
    fn method(&self) -> Method {
        Method::RfFocus
    }

    fn needs_offsets(&self) -> bool {
        true
    }

    fn score(&self, input: &ScoreInput<'_>, out: &mut Vec<f64>) -> Result<(), ScoreSkip> {
        out.clear();
        let [s1, s2] = &input.sample.antennas;
        let (Some(h1), Some(h2)) = (s1.offset_rad, s2.offset_rad) else {
            return Err(ScoreSkip::MissingOffset);
        };
        out.extend(input.distances.iter().map(|d| {
            let a1 = phase_residual(s1, d[0], h1);
            let a2 = phase_residual(s2, d[1], h2);
            unit_score(matching_score([a1, a2]).gamma)
        }));
        Ok(())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::fusion::focus::observation::{Antenna, AntennaPair};
    use crate::fusion::focus::phase::{phase_period_distance_m, wrap_pi};
    use nalgebra::{Point3, Vector3};
    use proptest::prelude::*;
    use std::f64::consts::{FRAC_1_SQRT_2, PI};

    /// Γ by brute force: Eq. 3.38 maximised over φ_m on a grid of `steps` points in [−π, π].
    pub(crate) fn gamma_by_search(residuals: [f64; 2], steps: usize) -> f64 {
        (0..=steps)
            .map(|i| {
                let phi = -PI + 2.0 * PI * i as f64 / steps as f64;
                0.5 * ((residuals[0] - phi).cos().abs() + (residuals[1] - phi).cos().abs())
            })
            .fold(0.0, f64::max)
    }

    /// A synthetic tag at `x`: both antennas' cleaned phases from the thesis' working model
    /// (Eq. 3.7 with a shared multipath phase and per-antenna hardware offsets), the offsets
    /// then given to the estimator as calibrated.
    pub(crate) fn sample_at(
        pair: &AntennaPair,
        x: &Point3<f64>,
        f: f64,
        phi_m: f64,
        hw: [f64; 2],
    ) -> DualSample {
        let d = pair.distances(x);
        let s = |k: usize| AntennaSample {
            channel: 5,
            frequency_hz: f,
            phase_rad: wrap_pi(round_trip_phase(f, d[k]) + hw[k] + phi_m),
            offset_rad: Some(wrap_pi(hw[k])),
            rssi_dbm: Some(-50.0),
        };
        DualSample {
            t: 0,
            antennas: [s(0), s(1)],
        }
    }

    pub(crate) fn pair_at(height: f64, spacing: f64) -> AntennaPair {
        AntennaPair {
            first: Antenna {
                port: 1,
                position: Point3::new(-spacing / 2.0, 0.0, height),
            },
            second: Antenna {
                port: 2,
                position: Point3::new(spacing / 2.0, 0.0, height),
            },
        }
    }

    #[test]
    fn closed_form_by_hand() {
        // Equal residuals: Γ = 1 at φ_m = a.
        let m = matching_score([0.7, 0.7]);
        assert!((m.gamma - 1.0).abs() < 1e-15 && (m.multipath_phase_rad - 0.7).abs() < 1e-12);
        // Residuals π apart are equal mod π: Γ = 1.
        assert!((matching_score([0.2, 0.2 + PI]).gamma - 1.0).abs() < 1e-12);
        // π/2 apart (λ/8 of differential path): the minimum, cos(π/4).
        assert!((matching_score([0.0, FRAC_PI_2]).gamma - FRAC_1_SQRT_2).abs() < 1e-12);
        // δ = 0.6: cos(0.3).
        assert!((matching_score([1.0, 0.4]).gamma - 0.3f64.cos()).abs() < 1e-12);
        // Non-finite residuals: the minimum, not NaN.
        assert_eq!(matching_score([f64::NAN, 0.0]).gamma, FRAC_1_SQRT_2);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]
        #[test]
        fn closed_form_equals_the_search_and_its_phi_attains_it(a1 in -50.0f64..50.0, a2 in -50.0f64..50.0) {
            let m = matching_score([a1, a2]);
            // Grid step 2π/20 000: the grid's best is at most (step/2)·|Γ'| ≤ 1.6·10⁻⁴ below.
            let g = gamma_by_search([a1, a2], 20_000);
            prop_assert!(m.gamma >= g - 1e-12 && m.gamma <= g + 2e-4, "closed {} search {}", m.gamma, g);
            let at = 0.5 * ((a1 - m.multipath_phase_rad).cos().abs() + (a2 - m.multipath_phase_rad).cos().abs());
            prop_assert!((at - m.gamma).abs() < 1e-9);
            prop_assert!(m.gamma >= FRAC_1_SQRT_2 - 1e-15 && m.gamma <= 1.0);
        }
    }

    #[test]
    fn right_proposal_scores_one_and_a_lambda_8_offset_scores_clearly_less() {
        // Antennas 35 cm apart, tag 30 cm below their midpoint: they subtend θ ≈ 60° there, so a
        // λ/8 move along the baseline shifts d(A₁) − d(A₂) by ≈ λ/8 (module doc): the worst case
        // for the wrong proposal. Unknown multipath φ_m = 1.3 rad and different hardware offsets.
        let f = 922.375e6;
        let pair = pair_at(0.3, 0.35);
        let truth = Point3::new(0.0, 0.0, 0.0);
        let s = sample_at(&pair, &truth, f, 1.3, [0.4, 2.9]);
        let right = matching_score_at(&s, pair.distances(&truth)).unwrap();
        assert!(right.gamma > 0.999_999, "{right:?}");
        // And φ_m is recovered (mod π).
        assert!(wrap_half_pi(right.multipath_phase_rad - 1.3).abs() < 1e-9);

        let lambda = crate::fusion::focus::phase::wavelength_m(f);
        let moved = truth + Vector3::new(lambda / 8.0, 0.0, 0.0);
        let wrong = matching_score_at(&s, pair.distances(&moved)).unwrap();
        // Independent: the brute-force search over φ_m on the same residuals.
        let d = pair.distances(&moved);
        let [s1, s2] = &s.antennas;
        let res = [
            phase_residual(s1, d[0], s1.offset_rad.unwrap()),
            phase_residual(s2, d[1], s2.offset_rad.unwrap()),
        ];
        assert!((wrong.gamma - gamma_by_search(res, 100_000)).abs() < 1e-4);
        assert!(wrong.gamma < 0.75, "λ/8 off: Γ = {}", wrong.gamma);
    }

    #[test]
    fn in_the_thesis_geometry_a_lambda_8_move_is_nearly_invisible_to_one_sample() {
        // Sec. 3.5.4: antennas 35 cm apart, 1.8 m above the ROI. Moving λ/8 along the
        // baseline shifts d(A₁) − d(A₂) by ≈ 0.19·λ/8, i.e. 0.3 rad of δ: Γ = cos(0.15).
        let f = 922.375e6;
        let pair = pair_at(1.8, 0.35);
        let truth = Point3::new(0.05, 0.1, 0.0);
        let s = sample_at(&pair, &truth, f, -0.4, [1.0, 0.2]);
        let lambda = crate::fusion::focus::phase::wavelength_m(f);
        let moved = truth + Vector3::new(lambda / 8.0, 0.0, 0.0);
        let g = matching_score_at(&s, pair.distances(&moved)).unwrap().gamma;
        // Independent: the differential path change, by hand from the geometry.
        let (d0, d1) = (pair.distances(&truth), pair.distances(&moved));
        let ddiff = (d1[0] - d1[1]) - (d0[0] - d0[1]);
        let expected = (0.5
            * wrap_half_pi(4.0 * PI * f * ddiff / crate::fusion::focus::phase::SPEED_OF_LIGHT_MPS))
        .cos();
        assert!((g - expected).abs() < 1e-9, "{g} vs {expected}");
        assert!(g > 0.98, "{g}");
        // The stripe width: the move along the baseline that shifts d(A₁) − d(A₂) by one λ/4
        // period (Γ back to 1); about 42 cm here, with the minimum half-way.
        let h = 1e-5;
        let diff = |x: &Point3<f64>| {
            let d = pair.distances(x);
            d[0] - d[1]
        };
        let slope = (diff(&(truth + Vector3::new(h, 0.0, 0.0))) - diff(&truth)).abs() / h;
        let stripe = phase_period_distance_m(f) / slope;
        assert!(stripe > 0.38 && stripe < 0.46, "stripe {stripe} m");
    }

    #[test]
    fn missing_offset_is_none_and_a_skip() {
        let pair = pair_at(1.0, 0.35);
        let mut s = sample_at(&pair, &Point3::origin(), 921e6, 0.0, [0.0, 0.0]);
        s.antennas[1].offset_rad = None;
        assert!(matching_score_at(&s, [1.0, 1.0]).is_none());
        let start = crate::fusion::focus::scorer::TrackStart {
            sample: s,
            distances: vec![[1.0, 1.0]].into(),
        };
        let input = ScoreInput {
            sample: &s,
            distances: &[[1.0, 1.0]],
            track_start: &start,
        };
        let mut out = vec![9.0];
        assert_eq!(
            RfFocus.score(&input, &mut out),
            Err(ScoreSkip::MissingOffset)
        );
        assert!(out.is_empty());
    }
}
