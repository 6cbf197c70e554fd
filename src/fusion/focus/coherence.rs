//! Trajectory phase coherence: our extension of RF-Focus' trajectory score (Eq. 3.41), method
//! `rf-focus-coherent`. Not in the thesis.
//!
//! Eq. 3.38 frees the multipath phase φ_m at every fusion sample and only asks both antennas
//! to share it, so each sample tests one number: the two antennas' phase difference, mod π.
//! Γ maximised over φ_m is cos(δ/2) and spans 0.707–1 (score.rs), and a tag outside the ROI
//! finds, among the frame's proposals, one whose difference is close often enough that the
//! two score distributions overlap (docs/RESULTS.md). The multipath phase is not free from
//! sample to sample, though: it is the phase of the reflections' sum, which changes with the
//! carrier and slowly with the tag's position. Within one channel (the R420 hops every ~2 s in
//! China, 0.2 s under FCC: R420 notes "Frequencies") and over the ~1 s a trajectory spans, each
//! antenna's residual
//!
//! ```text
//! r_k(ℓ) = φ(A_k^ℓ) − 4πf d(A_k, P^ℓ)/c − φ_h*(A_k, f)          (Eq. 3.38's Δϑ without φ_m)
//! ```
//!
//! along the chosen trajectory P^ℓ should be nearly one constant, and by the thesis'
//! dual-antenna hypothesis (Sec. 3.4.5, "Matching Principle") the same for both antennas:
//! φ_m(f). The score is how well one constant per channel explains both antennas' residuals
//! over the window:
//!
//! ```text
//! C = Σ_f max_φ Σ_{k, ℓ∈run(f)} |cos(r_k(ℓ) − φ)|  /  Σ_f 2·|run(f)|
//! ```
//!
//! (exactly maximised by [`maximise_abs_cos_sum`], the maximiser of Eq. 3.34), in [0, 1]. A tag
//! whose reads do not come from the trajectory's object has residuals that drift as the
//! object's distances change, and scores low. Runs of fewer than [`MIN_RUN`] samples say
//! nothing (one value is always explained exactly) and are left out; steps without a chosen
//! proposal count as 0, as in Eq. 3.41. The trajectory itself is still the thesis' (Eq.
//! 3.39–3.40); only its score changes.

use super::abs_cos::maximise_abs_cos_sum;
use super::observation::DualSample;
use super::score::phase_residual;

/// Fewest samples of one (antenna, channel) that take part in [`trajectory_coherence`].
pub const MIN_RUN: usize = 3;

/// One step of a trajectory: the tag's sample and the chosen proposal's distances to the two
/// antennas (`None`: no proposal met δ_P at this step).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoherenceStep {
    /// The sample (cleaned phases, offsets looked up).
    pub sample: DualSample,
    /// d(A₁, P^ℓ), d(A₂, P^ℓ), metres.
    pub distances_m: Option<[f64; 2]>,
}

/// C of the module documentation, in [0, 1]; 0 when no run has [`MIN_RUN`] samples. A sample
/// lacking an offset counts as a step without a proposal.
pub fn trajectory_coherence(steps: &[CoherenceStep]) -> f64 {
    // channel -> both antennas' residuals; few distinct channels, so a small vector.
    let mut runs: Vec<(u16, Vec<f64>)> = Vec::new();
    let mut missing = 0usize;
    for s in steps {
        let Some(d) = s.distances_m else {
            missing += 2;
            continue;
        };
        for (k, a) in s.sample.antennas.iter().enumerate() {
            let Some(offset) = a.offset_rad else {
                missing += 1;
                continue;
            };
            let r = phase_residual(a, d[k], offset);
            if !r.is_finite() {
                missing += 1;
                continue;
            }
            match runs.iter_mut().find(|(ch, _)| *ch == a.channel) {
                Some((_, v)) => v.push(r),
                None => runs.push((a.channel, vec![r])),
            }
        }
    }
    let (mut sum, mut count) = (0.0, missing);
    // A run of n steps holds 2n residuals (one per antenna).
    for (_, v) in runs.iter().filter(|(_, v)| v.len() >= 2 * MIN_RUN) {
        if let Some(m) = maximise_abs_cos_sum(v) {
            sum += m.value;
            count += v.len();
        }
    }
    if count == missing || count == 0 {
        return 0.0;
    }
    let c = sum / count as f64;
    if c.is_finite() {
        c.clamp(0.0, 1.0)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fusion::focus::observation::AntennaSample;
    use crate::fusion::focus::phase::{round_trip_phase, wrap_pi};

    const F: f64 = 920.625e6;

    /// A sample whose phases are those of a tag at distances `d` plus a constant multipath
    /// phase per antenna and the hardware offsets.
    fn sample(d: [f64; 2], multipath: [f64; 2], channel: u16) -> DualSample {
        let offs = [0.4, 1.9];
        let a = |k: usize| AntennaSample {
            channel,
            frequency_hz: F,
            phase_rad: wrap_pi(round_trip_phase(F, d[k]) + multipath[k] + offs[k]),
            offset_rad: Some(offs[k]),
            rssi_dbm: None,
        };
        DualSample {
            t: 0,
            antennas: [a(0), a(1)],
        }
    }

    #[test]
    fn a_tag_on_the_trajectory_scores_one_and_a_still_tag_scores_less() {
        // The object moves 1 cm a step, so its distances change; the tag on it follows.
        let dist = |i: usize| [1.7 + 0.004 * i as f64, 1.7 - 0.003 * i as f64];
        let on: Vec<CoherenceStep> = (0..20)
            .map(|i| CoherenceStep {
                sample: sample(dist(i), [0.7, 0.7], 5),
                distances_m: Some(dist(i)),
            })
            .collect();
        assert!((trajectory_coherence(&on) - 1.0).abs() < 1e-9);
        // The dual-antenna hypothesis broken by 0.6 rad: both antennas' residuals are constant
        // but 0.6 apart; the best shared φ sits between them: cos(0.3) ≈ 0.955.
        let split: Vec<CoherenceStep> = (0..20)
            .map(|i| CoherenceStep {
                sample: sample(dist(i), [0.7, 0.1], 5),
                distances_m: Some(dist(i)),
            })
            .collect();
        assert!((trajectory_coherence(&split) - 0.3f64.cos()).abs() < 1e-9);
        // A tag that stays put: its phase does not follow the object's distances.
        let still: Vec<CoherenceStep> = (0..20)
            .map(|i| CoherenceStep {
                sample: sample(dist(0), [0.7, 0.7], 5),
                distances_m: Some(dist(i)),
            })
            .collect();
        let c = trajectory_coherence(&still);
        // Hand-worked: over 20 steps the residual of antenna 1 sweeps 4π·f·0.076/c ≈ 2.9 rad,
        // antenna 2's 2.2 rad: far from constant.
        assert!(c < 0.85, "{c}");
    }

    #[test]
    fn each_channel_has_its_own_multipath_phase_and_short_runs_say_nothing() {
        let d = [1.75, 1.72];
        let mut steps: Vec<CoherenceStep> = (0..6)
            .map(|i| CoherenceStep {
                sample: sample(d, if i < 3 { [0.1, 0.1] } else { [2.0, 2.0] }, 1 + i / 3),
                distances_m: Some(d),
            })
            .collect();
        assert!((trajectory_coherence(&steps) - 1.0).abs() < 1e-9);
        // Two steps on a third channel are left out, not counted as perfect or as zero.
        for _ in 0..2 {
            steps.push(CoherenceStep {
                sample: sample(d, [0.0, 0.0], 9),
                distances_m: Some([2.5, 0.3]),
            });
        }
        assert!((trajectory_coherence(&steps) - 1.0).abs() < 1e-9);
        // A step without a proposal counts 0.
        steps.push(CoherenceStep {
            sample: sample(d, [0.0, 0.0], 1),
            distances_m: None,
        });
        let c = trajectory_coherence(&steps);
        assert!((c - 12.0 / 14.0).abs() < 1e-9, "{c}");
        assert_eq!(trajectory_coherence(&[]), 0.0);
        assert_eq!(trajectory_coherence(&steps[..2]), 0.0);
    }
}
