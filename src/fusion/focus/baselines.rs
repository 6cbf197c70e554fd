//! The three baselines RF-Focus is compared with in the thesis' Sec. 3.5.4, as the thesis
//! characterises them, each behind [`MatchScorer`] and fed to the same trajectory search
//! ("the possible ROI tag trajectory is recovered by our proposed method"), each with the
//! `|cos(·)|` the thesis applied to remove the π ambiguity:
//!
//! - **TagVision** [25]: "subtracting the measured RF phase difference from the theoretical RF
//!   phase difference between the current and initial motion blobs". Per antenna, the change of
//!   the cleaned phase since the tag's first sample of its track against the change of
//!   `4πfd/c` from an initial blob to the current proposal:
//!   `½ Σ_k |cos((a_k(P) − a_k⁰(P⁰)))|` with `a = φ − 4πfd/c − φ_h*` (hardware offsets removed
//!   so that channel hops between the two samples cancel). The initial blob P⁰ is not known
//!   either, so the score of P is its best over the first frame's proposals. It assumes the
//!   multipath phase has not changed since the initial position, the weakness the thesis names.
//! - **"Tell me what I see"** [107]: "subtracting the measured RF phase difference from the
//!   theoretical RF phase difference between two reader antennas":
//!   `|cos((φ₁ − φ₂) − 4π(f₁d₁ − f₂d₂)/c)|`, by default *without* the per-antenna offset table
//!   (the antenna difference cancels only the part of the hardware phase the ports share; the
//!   table is the thesis' own contribution). With the table it is `2Γ² − 1` of Eq. 3.38, the
//!   same ranking of proposals within one sample as RF-Focus' Γ (see `score.rs`).
//! - **RSSI differencing**, Eq. 3.42, from the RSSI model Eq. 3.4: `γ_m(A₁)/γ_m(A₂) =
//!   10^{(rssi₁ − rssi₂)/20}·(d₀(A₁)/d₀(A₂))²`, which the dual-antenna hypothesis puts near 1 at
//!   the right proposal. **The thesis prints the distance ratio the other way up**
//!   (`(d₀(A₂)/d₀(A₁))²`); Eq. 3.4 (`γ_m ∝ d₀²·10^{rssi/20}`) gives this one, and a test checks it
//!   against RSSI generated from Eq. 3.4. The ratio r becomes the score `min(r, 1/r) = e^{−|ln r|}`
//!   in `(0, 1]`. Per-antenna gain differences (μ_l, g_A) are assumed equal, as in the thesis.

use super::observation::DualSample;
use super::phase::round_trip_phase;
use super::score::phase_residual;
use super::scorer::{unit_score, MatchScorer, Method, ScoreInput, ScoreSkip};

/// Distances below this (m) make Eq. 3.42's ratio undefined: the score is then 0.
pub const MIN_RSSI_DISTANCE_M: f64 = 1.0e-6;

/// TagVision-style per-antenna temporal difference score for one pair of residuals
/// (`current = [a₁, a₂]` at the proposal, `initial = [a₁⁰, a₂⁰]` at an initial blob):
/// `½ Σ_k |cos(a_k − a_k⁰)|`.
pub fn temporal_difference_score(current: [f64; 2], initial: [f64; 2]) -> f64 {
    unit_score(
        0.5 * ((current[0] - initial[0]).cos().abs() + (current[1] - initial[1]).cos().abs()),
    )
}

/// "Tell me what I see"-style antenna difference score:
/// `|cos((φ₁ − φ₂) − 4π(f₁d₁ − f₂d₂)/c − (h₁ − h₂))|`, `h` the offsets when `offsets` is
/// `Some`, else 0.
pub fn antenna_difference_score(
    sample: &DualSample,
    distances: [f64; 2],
    offsets: Option<[f64; 2]>,
) -> f64 {
    let [s1, s2] = &sample.antennas;
    let [h1, h2] = offsets.unwrap_or([0.0, 0.0]);
    let measured = s1.phase_rad - s2.phase_rad;
    let theory = round_trip_phase(s1.frequency_hz, distances[0])
        - round_trip_phase(s2.frequency_hz, distances[1]);
    unit_score((measured - theory - (h1 - h2)).cos().abs())
}

/// Eq. 3.42 (with the distance ratio Eq. 3.4 implies, module doc):
/// `γ_m(A₁)/γ_m(A₂) = 10^{(rssi₁ − rssi₂)/20}·(d₁/d₂)²`, as its natural logarithm (finite for
/// finite input). `None` when a distance is below [`MIN_RSSI_DISTANCE_M`] or an input is not
/// finite.
pub fn rssi_difference_log_ratio(rssi_dbm: [f64; 2], distances: [f64; 2]) -> Option<f64> {
    let [r1, r2] = rssi_dbm;
    let [d1, d2] = distances;
    if !(r1.is_finite() && r2.is_finite() && d1.is_finite() && d2.is_finite()) {
        return None;
    }
    if d1 < MIN_RSSI_DISTANCE_M || d2 < MIN_RSSI_DISTANCE_M {
        return None;
    }
    let ln = (r1 - r2) * std::f64::consts::LN_10 / 20.0 + 2.0 * (d1.ln() - d2.ln());
    ln.is_finite().then_some(ln)
}

/// The RSSI-differencing score `e^{−|ln r|} = min(r, 1/r)` of Eq. 3.42's ratio r; 0 where the
/// ratio is undefined.
pub fn rssi_difference_score(rssi_dbm: [f64; 2], distances: [f64; 2]) -> f64 {
    rssi_difference_log_ratio(rssi_dbm, distances).map_or(0.0, |ln| unit_score((-ln.abs()).exp()))
}

/// TagVision-style scorer (module doc).
#[derive(Debug, Clone, Copy, Default)]
pub struct TagVision;

impl MatchScorer for TagVision {
    fn method(&self) -> Method {
        Method::TagVision
    }

    fn needs_offsets(&self) -> bool {
        true
    }

    fn score(&self, input: &ScoreInput<'_>, out: &mut Vec<f64>) -> Result<(), ScoreSkip> {
        out.clear();
        let start = input.track_start;
        let [s1, s2] = &input.sample.antennas;
        let [r1, r2] = &start.sample.antennas;
        let (Some(h1), Some(h2), Some(g1), Some(g2)) =
            (s1.offset_rad, s2.offset_rad, r1.offset_rad, r2.offset_rad)
        else {
            return Err(ScoreSkip::MissingOffset);
        };
        let initial: Vec<[f64; 2]> = start
            .distances
            .iter()
            .map(|d| [phase_residual(r1, d[0], g1), phase_residual(r2, d[1], g2)])
            .collect();
        out.extend(input.distances.iter().map(|d| {
            let cur = [phase_residual(s1, d[0], h1), phase_residual(s2, d[1], h2)];
            initial
                .iter()
                .map(|&ini| temporal_difference_score(cur, ini))
                .fold(0.0, f64::max)
        }));
        Ok(())
    }
}

/// "Tell me what I see"-style scorer (module doc).
#[derive(Debug, Clone, Copy, Default)]
pub struct TellMeWhatISee {
    /// Remove the per-antenna offsets too (off by default: module doc).
    pub use_offset_table: bool,
}

impl MatchScorer for TellMeWhatISee {
    fn method(&self) -> Method {
        Method::TellMeWhatISee
    }

    fn needs_offsets(&self) -> bool {
        self.use_offset_table
    }

    fn score(&self, input: &ScoreInput<'_>, out: &mut Vec<f64>) -> Result<(), ScoreSkip> {
        out.clear();
        let offsets = if self.use_offset_table {
            let [s1, s2] = &input.sample.antennas;
            match (s1.offset_rad, s2.offset_rad) {
                (Some(a), Some(b)) => Some([a, b]),
                _ => return Err(ScoreSkip::MissingOffset),
            }
        } else {
            None
        };
        out.extend(
            input
                .distances
                .iter()
                .map(|&d| antenna_difference_score(input.sample, d, offsets)),
        );
        Ok(())
    }
}

/// RSSI-differencing scorer, Eq. 3.42 (module doc).
#[derive(Debug, Clone, Copy, Default)]
pub struct RssiDifference;

impl MatchScorer for RssiDifference {
    fn method(&self) -> Method {
        Method::RssiDiff
    }

    fn needs_offsets(&self) -> bool {
        false
    }

    fn score(&self, input: &ScoreInput<'_>, out: &mut Vec<f64>) -> Result<(), ScoreSkip> {
        out.clear();
        let [s1, s2] = &input.sample.antennas;
        let (Some(r1), Some(r2)) = (s1.rssi_dbm, s2.rssi_dbm) else {
            return Err(ScoreSkip::MissingRssi);
        };
        out.extend(
            input
                .distances
                .iter()
                .map(|&d| rssi_difference_score([r1, r2], d)),
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fusion::focus::score::tests::{pair_at, sample_at};
    use crate::fusion::focus::score::{matching_score, RfFocus};
    use crate::fusion::focus::scorer::TrackStart;
    use nalgebra::{Point3, Vector3};
    use std::f64::consts::PI;

    #[test]
    fn rssi_ratio_from_eq_3_4_is_one_at_the_right_proposal() {
        // Eq. 3.4: amplitude = μ_l μ_T (g_A/d₀)² γ_m ∝ 10^{rssi/20}. Same γ_m at both antennas,
        // tag 1.2 m from A₁ and 1.5 m from A₂: A₁'s RSSI is 40·log10(1.5/1.2) = 3.876 dB higher.
        let (d1, d2) = (1.2, 1.5);
        let gamma = 0.93;
        let rssi = |d: f64| 20.0 * (gamma / (d * d)).log10() - 40.0;
        let r = [rssi(d1), rssi(d2)];
        assert!((r[0] - r[1] - 40.0 * (1.5f64 / 1.2).log10()).abs() < 1e-12);
        let ln = rssi_difference_log_ratio(r, [d1, d2]).unwrap();
        assert!(ln.abs() < 1e-12, "{ln}");
        assert!((rssi_difference_score(r, [d1, d2]) - 1.0).abs() < 1e-12);
        // The thesis' printed form, (d₂/d₁)², would give (1.5/1.2)⁴ = 2.44 here instead of 1.
        let printed = 10f64.powf((r[0] - r[1]) / 20.0) * (d2 / d1).powi(2);
        assert!((printed - (1.5f64 / 1.2).powi(4)).abs() < 1e-9);
        // A wrong proposal (distances swapped) scores (1.2/1.5)⁴.
        let s = rssi_difference_score(r, [d2, d1]);
        assert!((s - (1.2f64 / 1.5).powi(4)).abs() < 1e-12, "{s}");
    }

    #[test]
    fn rssi_degenerate_inputs_score_zero() {
        assert_eq!(rssi_difference_score([-50.0, -50.0], [0.0, 1.0]), 0.0);
        assert_eq!(rssi_difference_score([f64::NAN, -50.0], [1.0, 1.0]), 0.0);
        assert_eq!(rssi_difference_score([1e308, -1e308], [1.0, 1.0]), 0.0);
        assert!(rssi_difference_score([-50.0, -50.0], [1e300, 1e-300]) >= 0.0);
    }

    #[test]
    fn tell_me_with_the_table_is_two_gamma_squared_minus_one() {
        let pair = pair_at(1.0, 0.35);
        let f = 921.375e6;
        let s = sample_at(&pair, &Point3::new(0.1, 0.0, 0.0), f, 0.8, [0.3, 1.9]);
        for x in [-0.2, -0.05, 0.0, 0.07, 0.3] {
            let d = pair.distances(&Point3::new(x, 0.02, 0.0));
            let [a, b] = &s.antennas;
            let g = matching_score([
                phase_residual(a, d[0], a.offset_rad.unwrap()),
                phase_residual(b, d[1], b.offset_rad.unwrap()),
            ])
            .gamma;
            let t = antenna_difference_score(
                &s,
                d,
                Some([a.offset_rad.unwrap(), b.offset_rad.unwrap()]),
            );
            assert!(
                (t - (2.0 * g * g - 1.0)).abs() < 1e-9,
                "x {x}: {t} vs Γ {g}"
            );
        }
    }

    #[test]
    fn tell_me_without_the_table_is_off_by_the_ports_offset_difference() {
        // Right proposal, hardware offsets 0.3 and 0.3 + π/2: without the table the score at the
        // truth is |cos(π/2)| = 0; with equal offsets it would be 1.
        let pair = pair_at(1.0, 0.35);
        let x = Point3::new(0.1, 0.0, 0.0);
        let s = sample_at(&pair, &x, 921e6, 0.8, [0.3, 0.3 + PI / 2.0]);
        let d = pair.distances(&x);
        assert!(antenna_difference_score(&s, d, None) < 1e-9);
        let s = sample_at(&pair, &x, 921e6, 0.8, [0.7, 0.7]);
        assert!((antenna_difference_score(&s, d, None) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn tagvision_scores_one_along_the_true_track_when_multipath_holds() {
        let pair = pair_at(1.8, 0.35);
        let f = 920.625e6;
        let start_x = Point3::new(-0.2, 0.0, 0.0);
        let now_x = start_x + Vector3::new(0.13, 0.02, 0.0);
        let blobs0 = [start_x];
        let start = TrackStart {
            sample: sample_at(&pair, &start_x, f, 0.5, [0.1, 0.9]),
            distances: blobs0
                .iter()
                .map(|b| pair.distances(b))
                .collect::<Vec<_>>()
                .into(),
        };
        // Same multipath phase, hopped channel (other offsets) — the table removes the hop.
        let now = sample_at(&pair, &now_x, 923.125e6, 0.5, [1.4, 0.2]);
        // The second proposal is 4 cm nearer the antennas (a taller box): both round trips
        // shrink by ≈ λ/8, a common-mode change of ≈ π/2.
        let props = [now_x, now_x + Vector3::new(0.0, 0.0, 0.04)];
        let d: Vec<[f64; 2]> = props.iter().map(|p| pair.distances(p)).collect();
        let input = ScoreInput {
            sample: &now,
            distances: &d,
            track_start: &start,
        };
        let mut out = Vec::new();
        TagVision.score(&input, &mut out).unwrap();
        assert!((out[0] - 1.0).abs() < 1e-9, "{out:?}");
        // Clearly lower, because TagVision keeps the common-mode phase that RF-Focus' φ_m absorbs.
        assert!(out[1] < 0.5, "{out:?}");
        let mut rf = Vec::new();
        RfFocus.score(&input, &mut rf).unwrap();
        assert!(
            rf[1] > 0.95,
            "RF-Focus barely sees a common-mode move: {rf:?}"
        );
        // A change of multipath between the samples costs TagVision, not RF-Focus.
        let now = sample_at(&pair, &now_x, 923.125e6, 0.5 + 1.0, [1.4, 0.2]);
        let input = ScoreInput {
            sample: &now,
            distances: &d,
            track_start: &start,
        };
        TagVision.score(&input, &mut out).unwrap();
        RfFocus.score(&input, &mut rf).unwrap();
        assert!(
            out[0] < 0.6 && rf[0] > 0.999_999,
            "TagVision {out:?} RF-Focus {rf:?}"
        );
    }

    #[test]
    fn skips_are_typed() {
        let pair = pair_at(1.0, 0.35);
        let mut s = sample_at(&pair, &Point3::origin(), 921e6, 0.0, [0.0, 0.0]);
        s.antennas[0].rssi_dbm = None;
        s.antennas[1].offset_rad = None;
        let start = TrackStart {
            sample: s,
            distances: vec![[1.0, 1.0]].into(),
        };
        let input = ScoreInput {
            sample: &s,
            distances: &[[1.0, 1.1]],
            track_start: &start,
        };
        let mut out = Vec::new();
        assert_eq!(
            RssiDifference.score(&input, &mut out),
            Err(ScoreSkip::MissingRssi)
        );
        assert_eq!(
            TagVision.score(&input, &mut out),
            Err(ScoreSkip::MissingOffset)
        );
        assert_eq!(
            TellMeWhatISee {
                use_offset_table: true
            }
            .score(&input, &mut out),
            Err(ScoreSkip::MissingOffset)
        );
        TellMeWhatISee::default().score(&input, &mut out).unwrap();
        assert_eq!(out.len(), 1);
    }
}
