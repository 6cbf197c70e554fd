//! The best proposal over three successive fusion samples (thesis Eq. 3.39) and the trajectory
//! score over N samples (Eq. 3.40–3.41).
//!
//! Eq. 3.39 picks, for the centre sample ℓ, the triple `(i, j, k)` of proposals in frames
//! ℓ−1, ℓ, ℓ+1 with the highest `(Γᵢ + Γⱼ + Γₖ)/3` such that `‖X(Pᵢ) − X(Pⱼ)‖ ≤ δ_P` and
//! `‖X(Pⱼ) − X(Pₖ)‖ ≤ δ_P`; the answer is `Pⱼ`. Both constraints involve j, and given j the
//! objective splits: `max_i Γᵢ` over i reachable from j, plus `Γⱼ`, plus `max_k Γₖ` over k
//! reachable from j. So [`best_centre_proposal`] is O(M²) per centre, O(M²·N) for a trajectory,
//! and computes exactly the optimum the O(M³) enumeration does (tested against it).

use nalgebra::Point3;

use super::observation::Proposal;

/// One frame's proposals and one tag's scores for them (equal lengths; extra entries of the
/// longer slice are ignored).
#[derive(Debug, Clone, Copy)]
pub struct FrameScores<'a> {
    /// The proposals (their world points are used).
    pub proposals: &'a [Proposal],
    /// The tag's score for each.
    pub scores: &'a [f64],
}

impl FrameScores<'_> {
    fn iter(&self) -> impl Iterator<Item = (&Point3<f64>, f64)> + '_ {
        self.proposals
            .iter()
            .map(|p| &p.world)
            .zip(self.scores.iter().copied())
    }
}

/// Eq. 3.39's answer for one centre sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CentreChoice {
    /// Index of Pⱼ among the centre frame's proposals.
    pub index: usize,
    /// The maximised `(Γᵢ + Γⱼ + Γₖ)/3`.
    pub triple_score: f64,
    /// Γⱼ, the chosen proposal's own score (the term Eq. 3.41 averages).
    pub centre_score: f64,
}

/// Eq. 3.39 (module doc): the best centre proposal, with `reach_before` the bound between the
/// previous and centre frame and `reach_after` between centre and next (δ_P; they differ only
/// when the bound grows with the time step). `None` when no triple meets the bounds (or a frame
/// has no proposal). Ties keep the lowest centre index.
pub fn best_centre_proposal(
    before: FrameScores<'_>,
    centre: FrameScores<'_>,
    after: FrameScores<'_>,
    reach_before: f64,
    reach_after: f64,
) -> Option<CentreChoice> {
    best_centre_proposal_among(before, centre, after, reach_before, reach_after, |_| true)
}

/// [`best_centre_proposal`] over the proposals `eligible` accepts only, in all three frames
/// (e.g. those inside the ROI: [`FocusParams::proposals_in_roi`](super::tracker::FocusParams));
/// indices stay those of the full frame.
pub fn best_centre_proposal_among(
    before: FrameScores<'_>,
    centre: FrameScores<'_>,
    after: FrameScores<'_>,
    reach_before: f64,
    reach_after: f64,
    eligible: impl Fn(&Point3<f64>) -> bool,
) -> Option<CentreChoice> {
    let best_within = |frame: &FrameScores<'_>, x: &Point3<f64>, reach: f64| -> Option<f64> {
        frame
            .iter()
            .filter(|(p, _)| eligible(p))
            .filter(|(p, _)| (*p - x).norm() <= reach)
            .map(|(_, s)| s)
            .fold(None, |acc: Option<f64>, s| {
                Some(acc.map_or(s, |a| a.max(s)))
            })
    };
    let mut best: Option<CentreChoice> = None;
    for (j, (x, sj)) in centre.iter().enumerate() {
        if !eligible(x) {
            continue;
        }
        let Some(si) = best_within(&before, x, reach_before) else {
            continue;
        };
        let Some(sk) = best_within(&after, x, reach_after) else {
            continue;
        };
        let total = (si + sj + sk) / 3.0;
        if best.is_none_or(|b| total > b.triple_score) {
            best = Some(CentreChoice {
                index: j,
                triple_score: total,
                centre_score: sj,
            });
        }
    }
    best
}

/// Eq. 3.41: `Γ̄ = (1/(N−2)) Σ Γ(P^{ℓ+k})` over the trajectory's centre choices (Eq. 3.40);
/// a centre with no feasible triple counts as 0, so missing evidence lowers the score. 0 for
/// an empty trajectory.
pub fn trajectory_score(centres: &[Option<CentreChoice>]) -> f64 {
    if centres.is_empty() {
        return 0.0;
    }
    let sum: f64 = centres
        .iter()
        .map(|c| c.map_or(0.0, |c| c.centre_score))
        .sum();
    let mean = sum / centres.len() as f64;
    if mean.is_finite() {
        mean
    } else {
        0.0
    }
}

/// How a trajectory that is partly outside the ROI is scored (`roi_rule` in a focus task).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RoiRule {
    /// A step whose object lies outside the ROI counts 0, as a step without a proposal does
    /// in Eq. 3.41: the thesis' reading, where proposals exist only inside the ROI.
    OutsideIsMissing,
    /// The score over all steps, weighted by [`roi_weight`] of the share inside: a window
    /// is in the ROI when most of it is.
    Majority,
}

impl RoiRule {
    /// The name in the configuration and in reports.
    pub fn name(self) -> &'static str {
        match self {
            RoiRule::OutsideIsMissing => "outside-is-missing",
            RoiRule::Majority => "majority",
        }
    }
}

/// The weight a trajectory's score gets for the share of its steps whose object lies in the
/// ROI: 1 from half of them up, proportionally less below (0 for none). Our rule, not the
/// thesis': its objects circled inside the ROI and never left it, so Eq. 3.41 did not have to
/// say what a window that straddles the border is. Here a window is in the ROI when most of
/// it is (the evaluation labels it so, `src/eval/segments.rs`), and the score then says how
/// well the tag matches its trajectory, not how much of it was inside. `share` outside
/// [0, 1] is clamped.
pub fn roi_weight(share: f64) -> f64 {
    if share.is_finite() {
        (2.0 * share).clamp(0.0, 1.0)
    } else {
        0.0
    }
}

/// The in-ROI decision of Sec. 3.4.5: `Γ̄ > δ_ROI`.
pub fn is_in_roi(trajectory_score: f64, roi_threshold: f64) -> bool {
    trajectory_score > roi_threshold
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::results::PixelBox;
    use proptest::prelude::*;

    /// Eq. 3.39 by enumeration of every triple, O(M³): the reference the DP is checked against.
    pub(crate) fn brute_force(
        before: FrameScores<'_>,
        centre: FrameScores<'_>,
        after: FrameScores<'_>,
        reach_before: f64,
        reach_after: f64,
    ) -> Option<f64> {
        let mut best: Option<f64> = None;
        for (xi, si) in before.iter() {
            for (xj, sj) in centre.iter() {
                if (xi - xj).norm() > reach_before {
                    continue;
                }
                for (xk, sk) in after.iter() {
                    if (xj - xk).norm() > reach_after {
                        continue;
                    }
                    let t = (si + sj + sk) / 3.0;
                    best = Some(best.map_or(t, |b: f64| b.max(t)));
                }
            }
        }
        best
    }

    pub(crate) fn proposal(x: f64, y: f64) -> Proposal {
        Proposal {
            bbox: PixelBox::default(),
            world: Point3::new(x, y, 0.0),
        }
    }

    #[test]
    fn picks_the_reachable_triple_not_the_best_single_score() {
        // Centre proposal 1 scores highest alone (0.99) but nothing is reachable from it;
        // proposal 0 has reachable neighbours.
        let b = [proposal(0.0, 0.0), proposal(1.0, 0.0)];
        let c = [proposal(0.02, 0.0), proposal(0.5, 0.5)];
        let a = [proposal(0.04, 0.0)];
        let choice = best_centre_proposal(
            FrameScores {
                proposals: &b,
                scores: &[0.8, 0.95],
            },
            FrameScores {
                proposals: &c,
                scores: &[0.9, 0.99],
            },
            FrameScores {
                proposals: &a,
                scores: &[0.85],
            },
            0.08,
            0.08,
        )
        .unwrap();
        assert_eq!(choice.index, 0);
        assert!((choice.triple_score - (0.8 + 0.9 + 0.85) / 3.0).abs() < 1e-15);
        assert_eq!(choice.centre_score, 0.9);
    }

    #[test]
    fn among_the_eligible_proposals_only_with_the_frame_s_own_indices() {
        // Two objects moving side by side, at x ≈ 0 (inside x < 0.3) and x ≈ 0.5 (outside);
        // the outside one matches better.
        let frame = |dy: f64| [proposal(0.5, dy), proposal(0.0, dy)];
        let (b, c, a) = (frame(0.0), frame(0.01), frame(0.02));
        let scores = [0.99, 0.9];
        let fs = |p| FrameScores {
            proposals: p,
            scores: &scores,
        };
        let all = best_centre_proposal(fs(&b), fs(&c), fs(&a), 0.08, 0.08).unwrap();
        assert_eq!(all.index, 0);
        let inside = |p: &Point3<f64>| p.x < 0.3;
        let gated = best_centre_proposal_among(fs(&b), fs(&c), fs(&a), 0.08, 0.08, inside).unwrap();
        assert_eq!((gated.index, gated.centre_score), (1, 0.9));
        // No eligible proposal in a neighbouring frame: no triple.
        let out = [proposal(0.5, 0.0)];
        let one = [0.99];
        let fo = FrameScores {
            proposals: &out,
            scores: &one,
        };
        assert!(best_centre_proposal_among(fo, fs(&c), fs(&a), 0.08, 0.08, inside).is_none());
    }

    #[test]
    fn no_feasible_triple_or_no_proposal_is_none() {
        let far = [proposal(5.0, 5.0)];
        let c = [proposal(0.0, 0.0)];
        let s = [1.0];
        assert!(best_centre_proposal(
            FrameScores {
                proposals: &far,
                scores: &s
            },
            FrameScores {
                proposals: &c,
                scores: &s
            },
            FrameScores {
                proposals: &c,
                scores: &s
            },
            0.08,
            0.08
        )
        .is_none());
        assert!(best_centre_proposal(
            FrameScores {
                proposals: &[],
                scores: &[]
            },
            FrameScores {
                proposals: &c,
                scores: &s
            },
            FrameScores {
                proposals: &c,
                scores: &s
            },
            0.08,
            0.08
        )
        .is_none());
    }

    #[test]
    fn trajectory_score_and_roi() {
        let c = |s: f64| {
            Some(CentreChoice {
                index: 0,
                triple_score: s,
                centre_score: s,
            })
        };
        assert!((trajectory_score(&[c(0.9), c(0.8), None, c(1.0)]) - 2.7 / 4.0).abs() < 1e-15);
        assert_eq!(trajectory_score(&[]), 0.0);
        assert!(is_in_roi(0.95, 0.9) && !is_in_roi(0.9, 0.9));
    }

    fn frame(max: usize) -> impl Strategy<Value = Vec<(f64, f64, f64)>> {
        proptest::collection::vec((-0.3f64..0.3, -0.3f64..0.3, 0.0f64..1.0), 0..max)
    }

    proptest! {
        #[test]
        fn dp_equals_brute_force(b in frame(7), c in frame(7), a in frame(7), r1 in 0.0f64..0.4, r2 in 0.0f64..0.4) {
            let mk = |v: &Vec<(f64, f64, f64)>| -> (Vec<Proposal>, Vec<f64>) {
                (v.iter().map(|&(x, y, _)| proposal(x, y)).collect(), v.iter().map(|&(_, _, s)| s).collect())
            };
            let (bp, bs) = mk(&b);
            let (cp, cs) = mk(&c);
            let (ap, as_) = mk(&a);
            let fb = FrameScores { proposals: &bp, scores: &bs };
            let fc = FrameScores { proposals: &cp, scores: &cs };
            let fa = FrameScores { proposals: &ap, scores: &as_ };
            let dp = best_centre_proposal(fb, fc, fa, r1, r2);
            let bf = brute_force(fb, fc, fa, r1, r2);
            match (dp, bf) {
                (None, None) => {}
                (Some(d), Some(v)) => {
                    prop_assert!((d.triple_score - v).abs() < 1e-12, "dp {} brute {}", d.triple_score, v);
                    prop_assert_eq!(d.centre_score, cs[d.index]);
                }
                other => prop_assert!(false, "dp and brute force disagree on feasibility: {:?}", other),
            }
        }
    }
}
