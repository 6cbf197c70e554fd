//! The RF-Focus experiments of the thesis' Sec. 3.5.4 (Fig. 3.18-3.22) on simulated sessions
//! (`tagsight experiment focus`): which sessions to simulate, which focus tasks to run over
//! each, and how the per-seed evaluations ([`crate::eval::evaluate`], the Sec. 3.5.4 metrics)
//! are pooled into one number per figure point. No thesis equation is computed here; the
//! measures are [`crate::eval`]'s and the estimators [`crate::fusion::focus`]'s.
//!
//! The protocol (Sec. 3.5.4, "Multiple ROI RFID Tag Data Simulation"): one session per seed
//! (different starting points, [`scenes::start_offset_s`]; the thesis repeats 30 times), each
//! tag's fusion data cut into non-overlapping N-sample trials ([`crate::eval::segments`]).
//! The ROC of a setting pools the trials of all its seeds ([`pool`]); the spread across seeds
//! is the min-max of the per-seed TPRs and errors.
//!
//! The figure plan ([`figures`]):
//! - Fig. 3.18 (ROC) and 3.19 (error CDF): the default setup, K = 5 boxes, ten false-positive
//!   tags, N = 30, all five methods.
//! - Fig. 3.20: K = 5, 10, 20 ROI boxes at N = 10 (the thesis' setting for it).
//! - Fig. 3.21: N = 10, 30, 50 on the default scene.
//! - Fig. 3.22: 10, 20, 30 false-positive tags at N = 30.
//!
//! The last three show RF-Focus alone in the thesis; here RF-Focus and ours
//! (`rf-focus-coherent`). Proposals per frame: 10 per 5 ROI boxes ([`top_k_for`]), the demo
//! configuration's 10 for the default setup scaled with K as the thesis scales its 50 / 100 /
//! 200; our proposals come from the moving foreground only (`crate::vision::proposals`), whose
//! recall@10 on the conveyor is 0.99 (`docs/BENCHMARKS.md`), so 50 would mostly add
//! near-duplicates.

pub mod family;
pub mod heldout;
pub mod markdown;
pub mod output;
pub mod scenes;

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::roc::{self, Roc, Trial};
use super::{localization, Report, REPORT_FPR};
use crate::fusion::focus::Method;
pub use scenes::{variant_scene, SceneVariant, VariantError};

/// Seeds and session length.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// One session per seed and scene variant.
    pub seeds: Vec<u64>,
    /// Session length, seconds.
    pub duration_s: f64,
}

impl Plan {
    /// The default: 5 seeds of 30 s (Sec. 3.5.4: "about 30 seconds of data" per experiment;
    /// the thesis repeats 30 times, here 5 to keep a run within ~10 minutes on two cores).
    pub fn full() -> Plan {
        Plan {
            seeds: (1..=5).collect(),
            duration_s: 30.0,
        }
    }

    /// `--quick`: 2 seeds of 20 s (the 20-box variant's last boxes do not reach the ROI).
    pub fn quick() -> Plan {
        Plan {
            seeds: (1..=2).collect(),
            duration_s: 20.0,
        }
    }
}

/// The figures, by the thesis' numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Figure {
    /// ROC of every method, default setup.
    #[serde(rename = "3.18")]
    Fig3_18,
    /// Localisation error CDF of every method, default setup.
    #[serde(rename = "3.19")]
    Fig3_19,
    /// ROI tags 5 / 10 / 20 at N = 10.
    #[serde(rename = "3.20")]
    Fig3_20,
    /// N = 10 / 30 / 50.
    #[serde(rename = "3.21")]
    Fig3_21,
    /// False-positive tags 10 / 20 / 30.
    #[serde(rename = "3.22")]
    Fig3_22,
}

impl Figure {
    /// All five, in order.
    pub const ALL: [Figure; 5] = [
        Figure::Fig3_18,
        Figure::Fig3_19,
        Figure::Fig3_20,
        Figure::Fig3_21,
        Figure::Fig3_22,
    ];

    /// "3.18" ...
    pub fn number(self) -> &'static str {
        match self {
            Figure::Fig3_18 => "3.18",
            Figure::Fig3_19 => "3.19",
            Figure::Fig3_20 => "3.20",
            Figure::Fig3_21 => "3.21",
            Figure::Fig3_22 => "3.22",
        }
    }

    /// The PNG's file name.
    pub fn file_name(self) -> &'static str {
        match self {
            Figure::Fig3_18 => "fig3_18_roc.png",
            Figure::Fig3_19 => "fig3_19_error_cdf.png",
            Figure::Fig3_20 => "fig3_20_roi_tags.png",
            Figure::Fig3_21 => "fig3_21_samples.png",
            Figure::Fig3_22 => "fig3_22_fp_tags.png",
        }
    }
}

/// One evaluated configuration: a scene variant and the task's N and K.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Setting {
    /// The scene.
    pub variant: SceneVariant,
    /// N (`samples_n`).
    pub samples_n: u32,
    /// Proposals per frame (`top_k`).
    pub top_k: u32,
}

impl Setting {
    /// The setting for a variant and N, with [`top_k_for`] its ROI boxes.
    pub fn new(variant: SceneVariant, samples_n: u32) -> Setting {
        Setting {
            variant,
            samples_n,
            top_k: top_k_for(variant.roi_objects),
        }
    }

    /// `roi5-fp10-n30-k10`.
    pub fn name(&self) -> String {
        format!(
            "{}-n{}-k{}",
            self.variant.name(),
            self.samples_n,
            self.top_k
        )
    }
}

/// Proposals per frame for `roi_objects` boxes: 10 per 5, rounded up (10, 20, 40 for 5, 10,
/// 20; the thesis used 50, 100, 200: module doc).
pub fn top_k_for(roi_objects: usize) -> u32 {
    let fives = roi_objects.div_ceil(5).max(1);
    u32::try_from(10 * fives).unwrap_or(u32::MAX)
}

/// The methods shown where the thesis shows RF-Focus alone.
pub const RF_FOCUS_PAIR: [Method; 2] = [Method::RfFocus, Method::RfFocusCoherent];

/// What one figure needs: its settings, in the order of its x axis or legend, and the methods
/// run at each.
#[derive(Debug, Clone, PartialEq)]
pub struct FigurePlan {
    /// Which figure.
    pub figure: Figure,
    /// Its settings.
    pub settings: Vec<Setting>,
    /// Its methods.
    pub methods: Vec<Method>,
}

/// The plan of every figure (module doc).
pub fn figures() -> Vec<FigurePlan> {
    let d = SceneVariant::DEFAULT;
    let roi = |k| SceneVariant {
        roi_objects: k,
        false_positive_tags: d.false_positive_tags,
    };
    let fp = |f| SceneVariant {
        roi_objects: d.roi_objects,
        false_positive_tags: f,
    };
    let all = Method::ALL.to_vec();
    vec![
        FigurePlan {
            figure: Figure::Fig3_18,
            settings: vec![Setting::new(d, 30)],
            methods: all.clone(),
        },
        FigurePlan {
            figure: Figure::Fig3_19,
            settings: vec![Setting::new(d, 30)],
            methods: all,
        },
        FigurePlan {
            figure: Figure::Fig3_20,
            settings: [5, 10, 20].map(|k| Setting::new(roi(k), 10)).to_vec(),
            methods: RF_FOCUS_PAIR.to_vec(),
        },
        FigurePlan {
            figure: Figure::Fig3_21,
            settings: [10, 30, 50].map(|n| Setting::new(d, n)).to_vec(),
            methods: RF_FOCUS_PAIR.to_vec(),
        },
        FigurePlan {
            figure: Figure::Fig3_22,
            settings: [10, 20, 30].map(|f| Setting::new(fp(f), 30)).to_vec(),
            methods: RF_FOCUS_PAIR.to_vec(),
        },
    ]
}

/// One focus task to run: a setting and a method.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// The setting.
    pub setting: Setting,
    /// The method.
    pub method: Method,
}

impl Cell {
    /// The task's name in the generated configuration: `rf-focus-n30-k10`.
    pub fn task_name(&self) -> String {
        format!(
            "{}-n{}-k{}",
            self.method.name(),
            self.setting.samples_n,
            self.setting.top_k
        )
    }
}

/// Every distinct cell of `plans`, grouped by scene variant (one session per variant and
/// seed serves all its cells), variants and cells in first-use order.
pub fn cells_by_variant(plans: &[FigurePlan]) -> Vec<(SceneVariant, Vec<Cell>)> {
    let mut out: Vec<(SceneVariant, Vec<Cell>)> = Vec::new();
    for p in plans {
        for s in &p.settings {
            for m in &p.methods {
                let cell = Cell {
                    setting: *s,
                    method: *m,
                };
                match out.iter_mut().find(|(v, _)| *v == s.variant) {
                    Some((_, cells)) => {
                        if !cells.contains(&cell) {
                            cells.push(cell);
                        }
                    }
                    None => out.push((s.variant, vec![cell])),
                }
            }
        }
    }
    out
}

/// One seed's evaluation of a cell, kept small: the headline numbers and what pooling needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeedOutcome {
    /// The seed.
    pub seed: u64,
    /// TPR at FPR ≤ 0.1 of this seed alone.
    pub tpr_at_fpr_0_1: Option<f64>,
    /// The same with every missed ROI tag counted as an undetected positive.
    pub tpr_at_fpr_0_1_with_misses: Option<f64>,
    /// AUC of this seed alone.
    pub auc: Option<f64>,
    /// Mean `Error_P` over its positive trials.
    pub localization_error: Option<f64>,
    /// Positive trials.
    pub positives: usize,
    /// Negative trials.
    pub negatives: usize,
    /// ROI tags without a positive trial.
    pub missed_roi_tags: usize,
    /// Tags without any decision.
    pub undecided_tags: usize,
    /// Every trial's Γ̄ and label (pooled into the setting's ROC; not written to the JSON).
    #[serde(skip)]
    pub trials: Vec<(f64, bool)>,
    /// Every positive trial's `Error_P` (pooled into the CDF).
    pub localization_errors: Vec<f64>,
}

impl SeedOutcome {
    /// The outcome of `report` (one seed, one cell).
    pub fn from_report(seed: u64, report: &Report) -> SeedOutcome {
        SeedOutcome {
            seed,
            tpr_at_fpr_0_1: report.tpr_at_fpr_0_1,
            tpr_at_fpr_0_1_with_misses: report.tpr_at_fpr_0_1_with_misses,
            auc: report.auc,
            localization_error: report.localization_error,
            positives: report.segments.positive,
            negatives: report.segments.negative,
            missed_roi_tags: report.missed_roi_tags.len(),
            undecided_tags: report.undecided.len(),
            trials: report
                .trials
                .iter()
                .map(|s| (s.score, s.positive))
                .collect(),
            localization_errors: report.localization_errors.clone(),
        }
    }
}

/// Smallest and largest of the values present, `None` without any.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    /// Smallest.
    pub min: f64,
    /// Largest.
    pub max: f64,
}

/// The min-max of the `Some` values.
pub fn spread(values: impl IntoIterator<Item = Option<f64>>) -> Option<Spread> {
    values
        .into_iter()
        .flatten()
        .filter(|v| v.is_finite())
        .fold(None, |acc: Option<Spread>, v| {
            Some(match acc {
                None => Spread { min: v, max: v },
                Some(s) => Spread {
                    min: s.min.min(v),
                    max: s.max.max(v),
                },
            })
        })
}

/// A cell over all its seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pooled {
    /// What was run.
    pub cell: Cell,
    /// TPR at FPR ≤ 0.1 of the ROC over every seed's trials.
    pub tpr_at_fpr_0_1: Option<f64>,
    /// The same, every missed ROI tag (of every seed) an undetected positive.
    pub tpr_at_fpr_0_1_with_misses: Option<f64>,
    /// Min-max of the per-seed TPRs at FPR ≤ 0.1.
    pub tpr_spread: Option<Spread>,
    /// AUC of the pooled ROC.
    pub auc: Option<f64>,
    /// Mean `Error_P` over every seed's positive trials.
    pub localization_error: Option<f64>,
    /// Min-max of the per-seed mean errors.
    pub localization_error_spread: Option<Spread>,
    /// Positive trials, all seeds.
    pub positives: usize,
    /// Negative trials, all seeds.
    pub negatives: usize,
    /// Missed ROI tags, summed over seeds.
    pub missed_roi_tags: usize,
    /// The pooled ROC's points, threshold decreasing.
    pub roc: Roc,
    /// Every seed's positive trials' `Error_P`, in seed order.
    pub localization_errors: Vec<f64>,
    /// Per seed.
    pub seeds: Vec<SeedOutcome>,
}

/// Pools the seeds of `cell`: one ROC over all trials (the thesis' ROC is over all its
/// repetitions' trials), errors concatenated, spreads across seeds.
pub fn pool(cell: Cell, seeds: Vec<SeedOutcome>) -> Pooled {
    let trials: Vec<Trial> = seeds
        .iter()
        .flat_map(|s| {
            s.trials
                .iter()
                .map(|&(score, positive)| Trial { score, positive })
        })
        .collect();
    let curve = roc::roc(&trials);
    let tpr = roc::tpr_at_fpr(&curve, REPORT_FPR);
    let missed: usize = seeds.iter().map(|s| s.missed_roi_tags).sum();
    let with_misses = tpr.map(|r| {
        let p = curve.positives as f64;
        if p + missed as f64 > 0.0 {
            r * p / (p + missed as f64)
        } else {
            r
        }
    });
    let errors: Vec<f64> = seeds
        .iter()
        .flat_map(|s| s.localization_errors.iter().copied())
        .collect();
    Pooled {
        cell,
        tpr_at_fpr_0_1: tpr,
        tpr_at_fpr_0_1_with_misses: with_misses,
        tpr_spread: spread(seeds.iter().map(|s| s.tpr_at_fpr_0_1)),
        auc: roc::auc(&curve),
        localization_error: localization::mean(&errors),
        localization_error_spread: spread(seeds.iter().map(|s| s.localization_error)),
        positives: curve.positives,
        negatives: curve.negatives,
        missed_roi_tags: missed,
        roc: curve,
        localization_errors: errors,
        seeds,
    }
}

/// One simulated session as the results list it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionInfo {
    /// Directory name under `DIR/sessions/`.
    pub name: String,
    /// The variant.
    pub variant: SceneVariant,
    /// The seed.
    pub seed: u64,
    /// Reads fed to the tasks.
    pub reads: u64,
    /// Frames fed.
    pub frames: u64,
    /// Whether it was simulated in this run (false: reused from an earlier run).
    pub simulated: bool,
}

/// How, where and when the experiment ran.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct RunInfo {
    /// The command line.
    pub command: String,
    /// Start, UTC, `YYYY-MM-DD HH:MM`.
    pub date_utc: String,
    /// CPU model, cores, OS.
    pub machine: String,
    /// Wall time of the whole run, seconds.
    pub wall_s: f64,
    /// Of it, simulating sessions.
    pub simulate_s: f64,
    /// Of it, replaying them through the focus tasks and evaluating.
    pub evaluate_s: f64,
    /// Build profile of the binary (`release` or `debug`).
    pub profile: String,
}

/// Everything `results.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExperimentResults {
    /// Seeds and length.
    pub plan: Plan,
    /// How it ran.
    pub run: RunInfo,
    /// The sessions.
    pub sessions: Vec<SessionInfo>,
    /// Every cell over its seeds.
    pub cells: Vec<Pooled>,
}

impl ExperimentResults {
    /// The pooled cell of `setting` and `method`.
    pub fn cell(&self, setting: &Setting, method: Method) -> Option<&Pooled> {
        self.cells
            .iter()
            .find(|p| p.cell.setting == *setting && p.cell.method == method)
    }
}

/// Groups per-seed outcomes by cell and pools each ([`pool`]), cells in the order given.
pub fn pool_all(cells: &[Cell], outcomes: Vec<(Cell, SeedOutcome)>) -> Vec<Pooled> {
    let mut by: BTreeMap<usize, Vec<SeedOutcome>> = BTreeMap::new();
    for (c, o) in outcomes {
        if let Some(i) = cells.iter().position(|x| *x == c) {
            by.entry(i).or_default().push(o);
        }
    }
    cells
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let mut v = by.remove(&i).unwrap_or_default();
            v.sort_by_key(|o| o.seed);
            pool(*c, v)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(seed: u64, trials: &[(f64, bool)], tpr: Option<f64>, missed: usize) -> SeedOutcome {
        SeedOutcome {
            seed,
            tpr_at_fpr_0_1: tpr,
            tpr_at_fpr_0_1_with_misses: tpr,
            auc: None,
            localization_error: Some(seed as f64 / 10.0),
            positives: trials.iter().filter(|t| t.1).count(),
            negatives: trials.iter().filter(|t| !t.1).count(),
            missed_roi_tags: missed,
            undecided_tags: 0,
            trials: trials.to_vec(),
            localization_errors: vec![seed as f64 / 10.0],
        }
    }

    fn cell() -> Cell {
        Cell {
            setting: Setting::new(SceneVariant::DEFAULT, 30),
            method: Method::RfFocus,
        }
    }

    #[test]
    fn pooling_builds_one_roc_over_every_seeds_trials() {
        // Seed 1 alone separates perfectly at 0.9 / 0.1; seed 2 has its positive below its
        // negative. Pooled, 10 negatives: FPR <= 0.1 allows one false positive (score 0.5
        // of seed 2 is above seed 2's positive 0.4), so the pooled TPR at 0.1 is 1/2 with
        // thresholds through 0.5: positives 0.9 (seed 1) and 0.4 (seed 2).
        let mut s1: Vec<(f64, bool)> = vec![(0.9, true)];
        s1.extend((0..5).map(|i| (0.1 + 0.01 * i as f64, false)));
        let mut s2: Vec<(f64, bool)> = vec![(0.4, true), (0.5, false)];
        s2.extend((0..4).map(|i| (0.2 + 0.01 * i as f64, false)));
        let p = pool(
            cell(),
            vec![outcome(1, &s1, Some(1.0), 0), outcome(2, &s2, Some(0.0), 1)],
        );
        assert_eq!((p.positives, p.negatives), (2, 10));
        // One false positive out of 10 (0.5) lets 0.4 through: TPR 1 at FPR 0.1.
        assert_eq!(p.tpr_at_fpr_0_1, Some(1.0));
        // One missed ROI tag: 2 of 3 positives found.
        assert!((p.tpr_at_fpr_0_1_with_misses.unwrap() - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(p.tpr_spread, Some(Spread { min: 0.0, max: 1.0 }));
        assert_eq!(p.localization_errors, vec![0.1, 0.2]);
        assert!((p.localization_error.unwrap() - 0.15).abs() < 1e-12);
        assert_eq!(p.missed_roi_tags, 1);
    }

    #[test]
    fn pooled_tpr_is_not_the_mean_of_the_seeds() {
        // Seed 2's negatives all score above seed 1's positive: pooled at FPR <= 0.1 only
        // seed 2's positive (0.99) clears, seed 1's 0.6 sits below 5 negatives of 10.
        let s1: Vec<(f64, bool)> = [(0.6, true)]
            .into_iter()
            .chain((0..5).map(|i| (0.1 + 0.01 * i as f64, false)))
            .collect();
        let s2: Vec<(f64, bool)> = [(0.99, true)]
            .into_iter()
            .chain((0..5).map(|i| (0.7 + 0.01 * i as f64, false)))
            .collect();
        let p = pool(
            cell(),
            vec![outcome(1, &s1, Some(1.0), 0), outcome(2, &s2, Some(1.0), 0)],
        );
        assert_eq!(p.tpr_at_fpr_0_1, Some(0.5));
    }

    #[test]
    fn the_plan_covers_every_figure_with_the_thesis_settings() {
        let plans = figures();
        assert_eq!(
            plans.iter().map(|p| p.figure).collect::<Vec<_>>(),
            Figure::ALL.to_vec()
        );
        let f20 = &plans[2];
        assert_eq!(
            f20.settings
                .iter()
                .map(|s| (s.variant.roi_objects, s.samples_n, s.top_k))
                .collect::<Vec<_>>(),
            vec![(5, 10, 10), (10, 10, 20), (20, 10, 40)]
        );
        assert_eq!(
            plans[3]
                .settings
                .iter()
                .map(|s| s.samples_n)
                .collect::<Vec<_>>(),
            vec![10, 30, 50]
        );
        assert_eq!(
            plans[4]
                .settings
                .iter()
                .map(|s| s.variant.false_positive_tags)
                .collect::<Vec<_>>(),
            vec![10, 20, 30]
        );
        assert_eq!(plans[0].methods.len(), 5);
        let by = cells_by_variant(&plans);
        // Five scenes: the default, 10 and 20 boxes, 20 and 30 false positives.
        assert_eq!(by.len(), 5);
        // The default scene: 5 methods at N = 30, the pair at N = 10 and N = 50.
        assert_eq!(by[0].1.len(), 9);
        let total: usize = by.iter().map(|(_, c)| c.len()).sum();
        assert_eq!(total, 9 + 2 * 4);
        let names: std::collections::BTreeSet<String> =
            by[0].1.iter().map(|c| c.task_name()).collect();
        assert_eq!(names.len(), 9, "task names unique within a session");
    }

    #[test]
    fn spreads_skip_missing_values() {
        assert_eq!(spread([None, None]), None);
        assert_eq!(
            spread([Some(0.3), None, Some(0.1), Some(f64::NAN)]),
            Some(Spread { min: 0.1, max: 0.3 })
        );
    }
}
