//! Figures at a fixed operating point with confidence intervals (issue 12 items 3-4): the
//! threshold δ_ROI is chosen on training sessions only, then the held-out sessions are scored
//! at it, and the interval of each figure comes from a bootstrap over sessions (trials of one
//! session are not independent: they share a scene, so whole sessions are resampled).
//!
//! The decision rule is the tracker's and the ROC's: a trial is declared inside the ROI when
//! its mean score Γ̄ > δ (thesis Eq. 3.41; [`crate::eval::roc`]).

use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::eval::roc::{self, Trial};

/// Trials of one session: (Γ̄, inside the ROI).
pub type SessionTrials = Vec<(f64, bool)>;

/// Rates of a set of trials at one threshold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Rates {
    /// Positive trials.
    pub positives: usize,
    /// Negative trials.
    pub negatives: usize,
    /// True positives / positives; `None` without positives.
    pub tpr: Option<f64>,
    /// False positives / negatives; `None` without negatives.
    pub fpr: Option<f64>,
    /// True positives / declared positives; `None` when nothing was declared.
    pub precision: Option<f64>,
}

/// The rates of `trials` when every trial with Γ̄ > `delta` is declared inside (non-finite
/// scores are never declared).
pub fn rates_at(trials: &[(f64, bool)], delta: f64) -> Rates {
    let (mut tp, mut fp, mut pos, mut neg) = (0usize, 0usize, 0usize, 0usize);
    for &(score, positive) in trials {
        let declared = score.is_finite() && score > delta;
        if positive {
            pos += 1;
            tp += usize::from(declared);
        } else {
            neg += 1;
            fp += usize::from(declared);
        }
    }
    let ratio = |a: usize, b: usize| (b > 0).then(|| a as f64 / b as f64);
    Rates {
        positives: pos,
        negatives: neg,
        tpr: ratio(tp, pos),
        fpr: ratio(fp, neg),
        precision: ratio(tp, tp + fp),
    }
}

/// The threshold at which the pooled `trials` reach the highest TPR with FPR ≤ `max_fpr`
/// (the ROC point the thesis reads its figure at), to be used on other sessions; `None`
/// without both classes.
pub fn threshold_for_fpr(trials: &[(f64, bool)], max_fpr: f64) -> Option<f64> {
    let t: Vec<Trial> = trials
        .iter()
        .map(|&(score, positive)| Trial { score, positive })
        .collect();
    let r = roc::roc(&t);
    roc::threshold_at_fpr(&r, max_fpr).filter(|d| d.is_finite())
}

/// A 95 % interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Interval {
    /// 2.5th percentile.
    pub low: f64,
    /// 97.5th percentile.
    pub high: f64,
}

/// Rates with their bootstrap intervals.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RatesWithIntervals {
    /// The threshold.
    pub delta_roi: f64,
    /// The point estimates over every trial.
    pub rates: Rates,
    /// TPR's interval.
    pub tpr_ci: Option<Interval>,
    /// FPR's interval.
    pub fpr_ci: Option<Interval>,
    /// Precision's interval.
    pub precision_ci: Option<Interval>,
}

/// The percentile interval of `values` (sorted in place); `None` when empty.
fn percentile_interval(values: &mut [f64]) -> Option<Interval> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let at = |q: f64| {
        let i = (q * (values.len() - 1) as f64).round() as usize;
        values[i.min(values.len() - 1)]
    };
    Some(Interval {
        low: at(0.025),
        high: at(0.975),
    })
}

/// The rates of every session's trials at `delta`, with 95 % percentile intervals from
/// `resamples` bootstrap draws of whole sessions (with replacement), seeded.
pub fn rates_with_intervals(
    sessions: &[SessionTrials],
    delta: f64,
    resamples: usize,
    seed: u64,
) -> RatesWithIntervals {
    let all: Vec<(f64, bool)> = sessions.iter().flatten().copied().collect();
    let rates = rates_at(&all, delta);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut tprs, mut fprs, mut precs) = (Vec::new(), Vec::new(), Vec::new());
    if !sessions.is_empty() {
        for _ in 0..resamples {
            let mut pooled = Vec::with_capacity(all.len());
            for _ in 0..sessions.len() {
                pooled.extend_from_slice(&sessions[rng.gen_range(0..sessions.len())]);
            }
            let r = rates_at(&pooled, delta);
            tprs.extend(r.tpr);
            fprs.extend(r.fpr);
            precs.extend(r.precision);
        }
    }
    RatesWithIntervals {
        delta_roi: delta,
        rates,
        tpr_ci: percentile_interval(&mut tprs),
        fpr_ci: percentile_interval(&mut fprs),
        precision_ci: percentile_interval(&mut precs),
    }
}

/// The mean of `values` with a 95 % bootstrap interval over sessions (each session's values
/// resampled as a whole); `None` without values.
pub fn mean_with_interval(
    sessions: &[Vec<f64>],
    resamples: usize,
    seed: u64,
) -> Option<(f64, Option<Interval>)> {
    let all: Vec<f64> = sessions.iter().flatten().copied().collect();
    if all.is_empty() {
        return None;
    }
    let mean = all.iter().sum::<f64>() / all.len() as f64;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut means = Vec::new();
    for _ in 0..resamples {
        let (mut sum, mut n) = (0.0, 0usize);
        for _ in 0..sessions.len() {
            let s = &sessions[rng.gen_range(0..sessions.len())];
            sum += s.iter().sum::<f64>();
            n += s.len();
        }
        if n > 0 {
            means.push(sum / n as f64);
        }
    }
    Some((mean, percentile_interval(&mut means)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_at_a_threshold_count_by_hand() {
        // Positives 0.9, 0.8, 0.6; negatives 0.85, 0.5, 0.4, 0.3. At δ = 0.7: TP 2 of 3, FP 1
        // of 4, precision 2 / 3.
        let t = [
            (0.9, true),
            (0.8, true),
            (0.6, true),
            (0.85, false),
            (0.5, false),
            (0.4, false),
            (0.3, false),
            (f64::NAN, true),
        ];
        let r = rates_at(&t, 0.7);
        assert_eq!((r.positives, r.negatives), (4, 4));
        assert_eq!(r.tpr, Some(0.5));
        assert_eq!(r.fpr, Some(0.25));
        assert!((r.precision.unwrap() - 2.0 / 3.0).abs() < 1e-12);
        // Strictly above: a score equal to δ is not declared.
        assert_eq!(rates_at(&[(0.7, true)], 0.7).tpr, Some(0.0));
        assert_eq!(rates_at(&[], 0.7).tpr, None);
    }

    #[test]
    fn the_threshold_chosen_on_training_trials_reaches_their_fpr_bound() {
        let t: Vec<(f64, bool)> = (0..100)
            .map(|i| (f64::from(i) / 100.0, i >= 50))
            .chain((0..20).map(|i| (0.55 + f64::from(i) / 100.0, false)))
            .collect();
        let d = threshold_for_fpr(&t, 0.1).unwrap();
        let r = rates_at(&t, d);
        assert!(r.fpr.unwrap() <= 0.1, "{r:?} at {d}");
        // A lower threshold would exceed it, or gain nothing.
        let lower = rates_at(&t, d - 0.011);
        assert!(lower.fpr.unwrap() > 0.1 || lower.tpr == r.tpr, "{lower:?}");
        assert_eq!(threshold_for_fpr(&[(0.5, true)], 0.1), None);
    }

    #[test]
    fn bootstrap_intervals_hold_the_estimate_and_shrink_with_more_sessions() {
        // Sessions with TPR 0.6..1.0: the interval holds the pooled 0.8.
        let session = |k: usize| -> SessionTrials {
            (0..10)
                .map(|i| (if i < 6 + k % 5 { 0.9 } else { 0.1 }, true))
                .chain((0..10).map(|i| (if i == 0 { 0.9 } else { 0.1 }, false)))
                .collect()
        };
        let few: Vec<SessionTrials> = (0..5).map(session).collect();
        let many: Vec<SessionTrials> = (0..50).map(session).collect();
        let a = rates_with_intervals(&few, 0.5, 500, 1);
        let b = rates_with_intervals(&many, 0.5, 500, 1);
        assert!((a.rates.tpr.unwrap() - 0.8).abs() < 1e-12);
        let (ia, ib) = (a.tpr_ci.unwrap(), b.tpr_ci.unwrap());
        assert!(ia.low <= 0.8 && 0.8 <= ia.high, "{ia:?}");
        assert!(ib.high - ib.low < ia.high - ia.low, "{ia:?} {ib:?}");
        // FPR is 0.1 in every session: the interval is the point.
        let f = b.fpr_ci.unwrap();
        assert!((f.low - 0.1).abs() < 1e-12 && (f.high - 0.1).abs() < 1e-12);
        // Seeded: the same draws twice.
        assert_eq!(
            rates_with_intervals(&few, 0.5, 200, 3),
            rates_with_intervals(&few, 0.5, 200, 3)
        );
    }

    #[test]
    fn the_mean_interval_resamples_whole_sessions() {
        let s = vec![vec![1.0, 1.0], vec![3.0], vec![]];
        let (m, ci) = mean_with_interval(&s, 300, 2).unwrap();
        assert!((m - 5.0 / 3.0).abs() < 1e-12);
        let ci = ci.unwrap();
        assert!(ci.low >= 1.0 && ci.high <= 3.0 && ci.low <= m && m <= ci.high);
        assert!(mean_with_interval(&[vec![]], 10, 1).is_none());
    }
}
