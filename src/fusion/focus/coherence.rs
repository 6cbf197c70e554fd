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

/// How C models the multipath phase φ_m (ours). The default is the module documentation's:
/// one φ_m per channel over the whole window, shared by both antennas.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct CoherenceModel {
    /// One φ_m per antenna and channel instead of one shared by both (drops the thesis'
    /// dual-antenna hypothesis, Sec. 3.4.5: two antennas 20-50 cm apart see different room
    /// reflections).
    pub per_antenna: bool,
    /// φ_m is held over at most this many consecutive steps of the window (blocks of `k`
    /// steps, each channel's residuals in a block explained by their own φ_m); 0: over the
    /// whole window. A room's multipath phase changes with the tag's position, so a true
    /// tag's residuals drift over a long window.
    pub run_samples: usize,
}

/// C of the module documentation, in [0, 1]; 0 when no run has [`MIN_RUN`] samples. A sample
/// lacking an offset counts as a step without a proposal.
pub fn trajectory_coherence(steps: &[CoherenceStep]) -> f64 {
    trajectory_coherence_with(steps, CoherenceModel::default())
}

/// C with the multipath phase modelled as `model` says: the residuals are grouped by
/// (channel, antenna when `per_antenna`, block of `run_samples` steps when non-zero), each
/// group explained by its own constant, `C = Σ_groups max_φ Σ |cos(r − φ)| / (residuals +
/// missing)`. Groups of fewer than [`MIN_RUN`] steps are left out. The default model is
/// [`trajectory_coherence`].
pub fn trajectory_coherence_with(steps: &[CoherenceStep], model: CoherenceModel) -> f64 {
    // (channel, antenna or 0, block) -> residuals; few groups, so a small vector.
    let mut runs: Vec<((u16, usize, usize), Vec<f64>)> = Vec::new();
    let mut missing = 0usize;
    for (l, s) in steps.iter().enumerate() {
        let Some(d) = s.distances_m else {
            missing += 2;
            continue;
        };
        let block = l.checked_div(model.run_samples).unwrap_or(0);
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
            let key = (a.channel, if model.per_antenna { k } else { 0 }, block);
            match runs.iter_mut().find(|(g, _)| *g == key) {
                Some((_, v)) => v.push(r),
                None => runs.push((key, vec![r])),
            }
        }
    }
    // A shared group of n steps holds 2n residuals (one per antenna), a per-antenna one n.
    let min_len = if model.per_antenna {
        MIN_RUN
    } else {
        2 * MIN_RUN
    };
    let (mut sum, mut count) = (0.0, missing);
    for (_, v) in runs.iter().filter(|(_, v)| v.len() >= min_len) {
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
    fn per_antenna_and_blocked_models_explain_what_the_shared_one_cannot() {
        let dist = |i: usize| [1.7 + 0.004 * i as f64, 1.7 - 0.003 * i as f64];
        let steps = |mp: &dyn Fn(usize) -> [f64; 2]| -> Vec<CoherenceStep> {
            (0..20)
                .map(|i| CoherenceStep {
                    sample: sample(dist(i), mp(i), 5),
                    distances_m: Some(dist(i)),
                })
                .collect()
        };
        let shared = CoherenceModel::default();
        let per_antenna = CoherenceModel {
            per_antenna: true,
            run_samples: 0,
        };
        let blocks_of_10 = CoherenceModel {
            per_antenna: false,
            run_samples: 10,
        };
        // Antennas 0.6 rad apart: cos(0.3) shared (hand-worked above), 1 per antenna.
        let split = steps(&|_| [0.7, 0.1]);
        assert!((trajectory_coherence_with(&split, shared) - 0.3f64.cos()).abs() < 1e-9);
        assert!((trajectory_coherence_with(&split, per_antenna) - 1.0).abs() < 1e-9);
        // The default model is trajectory_coherence.
        assert_eq!(
            trajectory_coherence_with(&split, shared),
            trajectory_coherence(&split)
        );
        // φ_m jumps by 1.0 rad halfway (the tag moved into another part of the room's
        // multipath): one constant over 20 steps leaves cos(0.5); blocks of 10 explain each
        // half with its own.
        let jump = steps(&|i| if i < 10 { [0.2, 0.2] } else { [1.2, 1.2] });
        assert!((trajectory_coherence_with(&jump, shared) - 0.5f64.cos()).abs() < 1e-9);
        assert!((trajectory_coherence_with(&jump, blocks_of_10) - 1.0).abs() < 1e-9);
        // Blocks shorter than MIN_RUN steps say nothing: with blocks of 2 nothing is left.
        let tiny = CoherenceModel {
            per_antenna: false,
            run_samples: 2,
        };
        assert_eq!(trajectory_coherence_with(&jump, tiny), 0.0);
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
