//! The Receiver Operating Characteristic of the ROI decision (thesis Sec. 3.5.4, "Recognition
//! performance", Fig. 3.18): TPR against FPR as the recognition threshold δ_ROI of Eq. 3.41
//! varies over the trials' scores Γ̄.
//!
//! The decision rule is the tracker's: a trial is called inside the ROI when its score is
//! strictly greater than the threshold (`Γ̄ > δ_ROI`). The threshold is swept over +∞, every
//! distinct trial score in decreasing order, and −∞; each point therefore says what a task run
//! with `δ_ROI = threshold` would have scored. (+∞ and the highest score both give (0, 0);
//! −∞ gives (1, 1).)

use serde::{Deserialize, Serialize};

/// One scored trial with its truth label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trial {
    /// The score Γ̄.
    pub score: f64,
    /// The truth: inside the ROI.
    pub positive: bool,
}

/// One point of the curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RocPoint {
    /// δ_ROI: trials with a score strictly above it are called positive. ±∞ at the ends are
    /// written as ±1e308 in JSON (which has no infinity).
    #[serde(with = "finite_in_json")]
    pub threshold: f64,
    /// True positive rate: positives called positive / positives.
    pub tpr: f64,
    /// False positive rate: negatives called positive / negatives.
    pub fpr: f64,
}

/// A ROC curve: its points by decreasing threshold (so FPR and TPR never decrease), and the
/// class sizes behind it.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Roc {
    /// Points, threshold decreasing. Empty when either class is empty (rates undefined).
    pub points: Vec<RocPoint>,
    /// Positive trials.
    pub positives: usize,
    /// Negative trials.
    pub negatives: usize,
}

/// The ROC of `trials` (module doc). Trials with a non-finite score are ignored (the caller
/// counts them); with no positive or no negative trial the curve has no points.
pub fn roc(trials: &[Trial]) -> Roc {
    let finite: Vec<Trial> = trials
        .iter()
        .copied()
        .filter(|t| t.score.is_finite())
        .collect();
    let positives = finite.iter().filter(|t| t.positive).count();
    let negatives = finite.len() - positives;
    if positives == 0 || negatives == 0 {
        return Roc {
            points: Vec::new(),
            positives,
            negatives,
        };
    }
    let mut sorted = finite;
    sorted.sort_by(|a, b| b.score.total_cmp(&a.score));
    let rate = |k: usize, of: usize| k as f64 / of as f64;
    let mut points = vec![RocPoint {
        threshold: f64::INFINITY,
        tpr: 0.0,
        fpr: 0.0,
    }];
    // Walking down the distinct scores: at threshold s, everything strictly above s is called
    // positive, i.e. everything before s's group in the sorted list.
    let (mut tp, mut fp) = (0usize, 0usize);
    let mut i = 0;
    while let Some(first) = sorted.get(i) {
        let s = first.score;
        points.push(RocPoint {
            threshold: s,
            tpr: rate(tp, positives),
            fpr: rate(fp, negatives),
        });
        while let Some(t) = sorted.get(i).filter(|t| t.score == s) {
            if t.positive {
                tp += 1;
            } else {
                fp += 1;
            }
            i += 1;
        }
    }
    points.push(RocPoint {
        threshold: f64::NEG_INFINITY,
        tpr: 1.0,
        fpr: 1.0,
    });
    Roc {
        points,
        positives,
        negatives,
    }
}

/// The best TPR among the points whose FPR is at most `max_fpr` (the thesis reads its curves
/// "given a FPR of about 0.1"); `None` when the curve is empty.
pub fn tpr_at_fpr(roc: &Roc, max_fpr: f64) -> Option<f64> {
    roc.points
        .iter()
        .filter(|p| p.fpr <= max_fpr)
        .map(|p| p.tpr)
        .reduce(f64::max)
}

/// The threshold that achieves [`tpr_at_fpr`] (the highest such, if several): the δ_ROI to
/// configure for that operating point.
pub fn threshold_at_fpr(roc: &Roc, max_fpr: f64) -> Option<f64> {
    let best = tpr_at_fpr(roc, max_fpr)?;
    roc.points
        .iter()
        .find(|p| p.fpr <= max_fpr && p.tpr == best)
        .map(|p| p.threshold)
}

/// The area under the curve (trapezoids between successive points): the probability that a
/// random positive trial scores above a random negative one, ties counting one half. `None`
/// when the curve is empty.
pub fn auc(roc: &Roc) -> Option<f64> {
    if roc.points.is_empty() {
        return None;
    }
    Some(
        roc.points
            .windows(2)
            .map(|w| match w {
                [a, b] => (b.fpr - a.fpr) * (a.tpr + b.tpr) / 2.0,
                _ => 0.0,
            })
            .sum(),
    )
}

/// `threshold` in JSON: ±∞ become ±1e308 (and back), finite values are kept.
mod finite_in_json {
    use serde::{Deserialize, Deserializer, Serializer};

    /// The JSON stand-in for +∞.
    const BIG: f64 = 1e308;

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        let w = if v.is_infinite() {
            BIG.copysign(*v)
        } else {
            *v
        };
        s.serialize_f64(w)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        let v = f64::deserialize(d)?;
        Ok(if v.abs() >= BIG {
            f64::INFINITY.copysign(v)
        } else {
            v
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trials(v: &[(f64, bool)]) -> Vec<Trial> {
        v.iter()
            .map(|&(score, positive)| Trial { score, positive })
            .collect()
    }

    /// P(positive > negative) + ½ P(tie), over every pair: an independent AUC.
    fn pairwise_auc(t: &[Trial]) -> f64 {
        let (mut wins, mut pairs) = (0.0, 0.0);
        for p in t.iter().filter(|t| t.positive) {
            for n in t.iter().filter(|t| !t.positive) {
                pairs += 1.0;
                if p.score > n.score {
                    wins += 1.0;
                } else if p.score == n.score {
                    wins += 0.5;
                }
            }
        }
        wins / pairs
    }

    #[test]
    fn a_perfect_scorer_reaches_tpr_1_at_fpr_0() {
        let t = trials(&[
            (0.9, true),
            (0.95, true),
            (0.8, true),
            (0.3, false),
            (0.5, false),
        ]);
        let r = roc(&t);
        assert_eq!(tpr_at_fpr(&r, 0.0), Some(1.0));
        assert_eq!(auc(&r), Some(1.0));
        // δ_ROI anywhere in [0.5, 0.8) separates them; the sweep's is the highest negative.
        assert_eq!(threshold_at_fpr(&r, 0.0), Some(0.5));
    }

    #[test]
    fn an_inverted_scorer_has_auc_0() {
        let t = trials(&[(0.1, true), (0.2, true), (0.8, false), (0.9, false)]);
        let r = roc(&t);
        assert_eq!(auc(&r), Some(0.0));
        assert_eq!(tpr_at_fpr(&r, 0.1), Some(0.0));
    }

    #[test]
    fn a_half_wrong_case_gives_the_hand_computed_points() {
        // Positives 0.9, 0.7, 0.4, 0.2; negatives 0.8, 0.6, 0.3, 0.1 (interleaved).
        let t = trials(&[
            (0.9, true),
            (0.8, false),
            (0.7, true),
            (0.6, false),
            (0.4, true),
            (0.3, false),
            (0.2, true),
            (0.1, false),
        ]);
        let r = roc(&t);
        let got: Vec<(f64, f64, f64)> = r
            .points
            .iter()
            .map(|p| (p.threshold, p.tpr, p.fpr))
            .collect();
        let want = vec![
            (f64::INFINITY, 0.0, 0.0),
            (0.9, 0.0, 0.0),
            (0.8, 0.25, 0.0),
            (0.7, 0.25, 0.25),
            (0.6, 0.5, 0.25),
            (0.4, 0.5, 0.5),
            (0.3, 0.75, 0.5),
            (0.2, 0.75, 0.75),
            (0.1, 1.0, 0.75),
            (f64::NEG_INFINITY, 1.0, 1.0),
        ];
        assert_eq!(got, want);
        // FPR ≤ 0.1 admits only FPR 0: best TPR 0.25 (threshold 0.8).
        assert_eq!(tpr_at_fpr(&r, 0.1), Some(0.25));
        assert_eq!(threshold_at_fpr(&r, 0.1), Some(0.8));
        // Pairs won: 0.9 beats 4, 0.7 beats 3, 0.4 beats 2, 0.2 beats 1 = 10 of 16.
        assert_eq!(auc(&r), Some(10.0 / 16.0));
    }

    #[test]
    fn ties_between_classes_count_one_half() {
        let t = trials(&[(0.5, true), (0.5, false), (0.7, true), (0.2, false)]);
        let r = roc(&t);
        assert_eq!(auc(&r), Some(pairwise_auc(&t)));
        assert_eq!(auc(&r), Some(0.875));
    }

    #[test]
    fn auc_equals_the_pairwise_probability_on_random_trials() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for _ in 0..50 {
            let n = rng.gen_range(2..40);
            let mut t: Vec<Trial> = (0..n)
                .map(|_| Trial {
                    // Coarse scores, so that ties happen.
                    score: f64::from(rng.gen_range(0..10u8)) / 10.0,
                    positive: rng.gen_bool(0.5),
                })
                .collect();
            t.push(Trial {
                score: 0.5,
                positive: true,
            });
            t.push(Trial {
                score: 0.5,
                positive: false,
            });
            let r = roc(&t);
            let a = auc(&r).unwrap();
            assert!(
                (a - pairwise_auc(&t)).abs() < 1e-12,
                "{a} vs {}",
                pairwise_auc(&t)
            );
            for w in r.points.windows(2) {
                assert!(w[0].tpr <= w[1].tpr && w[0].fpr <= w[1].fpr);
            }
        }
    }

    #[test]
    fn one_class_only_gives_an_empty_curve_and_no_rates() {
        let r = roc(&trials(&[(0.9, true), (0.1, true)]));
        assert!(r.points.is_empty());
        assert_eq!((r.positives, r.negatives), (2, 0));
        assert_eq!(tpr_at_fpr(&r, 0.1), None);
        assert_eq!(auc(&r), None);
    }

    #[test]
    fn non_finite_scores_are_left_out() {
        let r = roc(&trials(&[(f64::NAN, true), (0.9, true), (0.1, false)]));
        assert_eq!((r.positives, r.negatives), (1, 1));
        assert_eq!(auc(&r), Some(1.0));
    }

    #[test]
    fn infinite_thresholds_survive_json() {
        let r = roc(&trials(&[(0.9, true), (0.1, false)]));
        let text = serde_json::to_string(&r).unwrap();
        let back: Roc = serde_json::from_str(&text).unwrap();
        assert_eq!(back, r);
    }
}
