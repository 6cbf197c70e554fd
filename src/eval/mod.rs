//! The RF-Focus evaluation (`tagsight eval`; thesis Sec. 3.5.4, "Metrics", Fig. 3.18 and
//! 3.19): a focus task's results on a simulated session against its `truth.json`.
//!
//! - Recognition: the ROC of the ROI decision, TPR against FPR as δ_ROI (Eq. 3.41) varies
//!   ([`roc`]), its TPR at FPR ≤ 0.1 (the thesis' reading point) and its AUC.
//! - Localisation: per positive trial `Error_P = 1 − |{IoU(P*) ≥ 0.5}| / (N − 2)` over the
//!   trajectory of Eq. 3.40 ([`localization`]), its mean and CDF.
//! - Trials: each tag's decisions cut into non-overlapping segments of N samples, labelled
//!   from the truth ([`segments`], where every choice is spelled out).
//!
//! Everything here is plain functions over plain data ([`evaluate`]); the files (truth in,
//! `report.json` and the PNG plots out) are in [`files`] and [`plot`]. Tags the task never
//! decided about are listed, and an ROI tag without a positive trial is counted as a miss in
//! its own field ([`Report::missed_roi_tags`], [`Report::tpr_at_fpr_0_1_with_misses`]): the
//! headline numbers cannot hide them.

pub mod decisions;
pub mod events;
pub mod experiment;
pub mod files;
pub mod fit;
pub mod localization;
pub mod mvo;
pub mod orien3d;
pub mod plot;
pub mod roc;
pub mod segments;
pub mod truth_index;

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::results::{TaskId, TaskResult};
use crate::sim::truth::Truth;

pub use decisions::{decisions_from_results, DecisionRecord, ResultCounts};
pub use roc::{auc, roc, tpr_at_fpr, Roc, RocPoint, Trial};
pub use segments::Segment;
pub use truth_index::{TagClass, TruthIndex};

/// The FPR at which the headline TPR is read (the thesis: "given a FPR of about 0.1").
pub const REPORT_FPR: f64 = 0.1;

/// How to evaluate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalSettings {
    /// The method the results came from (`rf-focus`, `tagvision`, `tellme`, `rssi-diff`): a
    /// label for the report and the plots, not used in the computation.
    pub method: String,
    /// The task whose results are evaluated; `None`: every identity and trajectory given.
    pub task: Option<TaskId>,
    /// N, samples per decision (the task's `samples_n`): the segment length and the N − 2 of
    /// `Error_P`.
    pub samples_n: usize,
    /// IoU at or above which an output box is correct (thesis: 0.5).
    pub iou_threshold: f64,
    /// A result's frame time is matched to the nearest truth frame within this many ns
    /// (default 20 ms: within a frame period at 30 fps; the times agree exactly on simulated
    /// sessions).
    pub max_frame_gap_ns: i64,
    /// Hex EPC prefixes of the tags the task looks at (its `epcs`); truth tags outside them are
    /// not expected to get decisions. Empty: every tag.
    pub epc_prefixes: Vec<String>,
    /// The task's configured δ_ROI (what its published `in_roi` flags were decided with), for
    /// [`Report::operating_point`]; `None`: unknown (the point is still computed from the
    /// flags, without the threshold).
    pub delta_roi: Option<f64>,
}

impl Default for EvalSettings {
    fn default() -> Self {
        Self {
            method: "rf-focus".into(),
            task: None,
            samples_n: 30,
            iou_threshold: 0.5,
            max_frame_gap_ns: 20_000_000,
            epc_prefixes: Vec::new(),
            delta_roi: None,
        }
    }
}

impl EvalSettings {
    /// Whether the task looks at `epc` (a prefix match on the hex, either case).
    pub fn selects(&self, epc: &str) -> bool {
        self.epc_prefixes.is_empty()
            || self.epc_prefixes.iter().any(|p| {
                epc.len() >= p.len()
                    && epc
                        .get(..p.len())
                        .is_some_and(|head| head.eq_ignore_ascii_case(p))
            })
    }
}

/// Trial counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct SegmentCounts {
    /// Trials (segments).
    pub total: usize,
    /// Positive trials (tag in the ROI).
    pub positive: usize,
    /// Negative trials.
    pub negative: usize,
}

/// One tag in the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TagReport {
    /// Lower-case hex.
    pub epc: String,
    /// What the truth says it is.
    pub truth: TagClass,
    /// Decisions the task published about it.
    pub decisions: usize,
    /// Trials cut from them.
    pub segments: usize,
    /// Of those, positive.
    pub positive_segments: usize,
    /// Mean Γ̄ over its trials.
    pub mean_score: Option<f64>,
    /// Mean `Error_P` over its positive trials.
    pub mean_localization_error: Option<f64>,
}

/// A tag that got no decision at all.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct UndecidedTag {
    /// Lower-case hex.
    pub epc: String,
    /// What the truth says it is (`roi_object`: a positive that was missed).
    pub truth: TagClass,
}

/// The stream as a subscriber gets it: every published identity's own `in_roi` flag (decided by
/// the task at its configured δ_ROI, Eq. 3.41) against the truth at that identity's frame. Not
/// trials and not a threshold chosen afterwards: what an integrator acting on each message sees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OperatingPoint {
    /// The configured δ_ROI, when known.
    pub delta_roi: Option<f64>,
    /// Identities scored (those with a truth frame within `max_frame_gap_ns`).
    pub identities: usize,
    /// Of those, the tag rode an object inside the ROI at that frame.
    pub positives: usize,
    /// Published `in_roi: true` among the positives / positives; `None` without positives.
    pub tpr: Option<f64>,
    /// Published `in_roi: true` among the negatives / negatives; `None` without negatives.
    pub fpr: Option<f64>,
    /// Correct among the published `in_roi: true`; `None` when none was published.
    pub precision: Option<f64>,
}

/// The [`OperatingPoint`] of the decisions in `by_epc`: each decision's `in_roi` against
/// whether its tag's carrier is inside the ROI at the nearest truth frame (no carrier, or a
/// carrier outside: negative). Decisions without a truth frame within `max_gap_ns` are skipped.
pub fn operating_point(
    index: &TruthIndex<'_>,
    by_epc: &BTreeMap<String, Vec<DecisionRecord>>,
    delta_roi: Option<f64>,
    max_gap_ns: i64,
) -> OperatingPoint {
    let (mut tp, mut fp, mut pos, mut neg) = (0usize, 0usize, 0usize, 0usize);
    for (epc, decisions) in by_epc {
        for d in decisions {
            let Some(frame) = index.nearest_frame(d.t, max_gap_ns) else {
                continue;
            };
            let positive = TruthIndex::carrier_object(frame, epc).is_some_and(|o| o.in_roi);
            if positive {
                pos += 1;
                tp += usize::from(d.in_roi);
            } else {
                neg += 1;
                fp += usize::from(d.in_roi);
            }
        }
    }
    let ratio = |a: usize, b: usize| (b > 0).then(|| a as f64 / b as f64);
    OperatingPoint {
        delta_roi,
        identities: pos + neg,
        positives: pos,
        tpr: ratio(tp, pos),
        fpr: ratio(fp, neg),
        precision: ratio(tp, tp + fp),
    }
}

/// The evaluation's outcome, written as `report.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// The method evaluated.
    pub method: String,
    /// Best TPR with FPR ≤ 0.1 ([`roc::tpr_at_fpr`]); `null` without both classes.
    pub tpr_at_fpr_0_1: Option<f64>,
    /// The δ_ROI that achieves it; `null` also when only "call nothing positive" (δ_ROI = +∞)
    /// does.
    pub threshold_at_fpr_0_1: Option<f64>,
    /// As `tpr_at_fpr_0_1`, with one more positive trial, never detected, for each
    /// [`Report::missed_roi_tags`] entry.
    pub tpr_at_fpr_0_1_with_misses: Option<f64>,
    /// Mean `Error_P` over the positive trials; `null` without any.
    pub localization_error: Option<f64>,
    /// Area under the ROC.
    pub auc: Option<f64>,
    /// The stream as published, at the task's configured δ_ROI ([`operating_point`]).
    pub operating_point: OperatingPoint,
    /// The task's ROI events per object pass ([`events`]).
    pub events: events::EventScores,
    /// Each pass the task reported (entered, left), judged against the truth.
    pub roi_events: Vec<events::EventRow>,
    /// The ROC points, threshold decreasing.
    pub roc: Vec<RocPoint>,
    /// Frames in the session (truth frames).
    pub frames: usize,
    /// The session's start (truth), UTC ns: times in the tables count from it.
    pub start_utc_ns: i64,
    /// N.
    pub samples_n: usize,
    /// Trial counts.
    pub segments: SegmentCounts,
    /// Per tag: every truth tag the task looks at, and every tag it decided about.
    pub tags: Vec<TagReport>,
    /// Tags (the task looks at) without any decision.
    pub undecided: Vec<UndecidedTag>,
    /// ROI tags (on an object inside the ROI at some time) without a positive trial: not
    /// decided at all, or only while outside the ROI. Misses the ROC cannot show.
    pub missed_roi_tags: Vec<String>,
    /// `Error_P` of each positive trial, in trial order (the CDF of Fig. 3.19).
    pub localization_errors: Vec<f64>,
    /// Every trial.
    pub trials: Vec<Segment>,
    /// What the results held and how they were used.
    pub results: ResultCounts,
    /// The evaluation's settings.
    pub settings: EvalSettings,
    /// The configuration the task ran with (filled in by the caller; `null` here).
    pub config: serde_json::Value,
    /// What the run did: the replay's and the task's counters (filled in by the caller;
    /// `null` here).
    pub run: serde_json::Value,
}

impl Report {
    /// The ROC as a curve (for [`plot::roc_png`]).
    pub fn roc_curve(&self) -> Roc {
        Roc {
            points: self.roc.clone(),
            positives: self.segments.positive,
            negatives: self.segments.negative,
        }
    }
}

/// Evaluates `results` (a focus task's, see [`EvalSettings::task`]) against `truth`.
pub fn evaluate(truth: &Truth, results: &[TaskResult], settings: &EvalSettings) -> Report {
    let index = TruthIndex::new(truth);
    let (by_epc, counts) = decisions_from_results(results, settings.task);
    let mut trials: Vec<Segment> = Vec::new();
    let mut per_tag: BTreeMap<String, TagReport> = BTreeMap::new();
    for epc in index.epcs().into_iter().filter(|e| settings.selects(e)) {
        per_tag.insert(epc.clone(), empty_tag(&index, epc));
    }
    for (epc, decisions) in &by_epc {
        let tag = per_tag
            .entry(epc.clone())
            .or_insert_with(|| empty_tag(&index, epc.clone()));
        tag.decisions = decisions.len();
        let segs: Vec<Segment> = segments::segment_decisions(decisions, settings.samples_n)
            .into_iter()
            .map(|d| segments::trial(&index, d, settings))
            .collect();
        tag.segments = segs.len();
        tag.positive_segments = segs.iter().filter(|s| s.positive).count();
        tag.mean_score = localization::mean(&segs.iter().map(|s| s.score).collect::<Vec<_>>());
        tag.mean_localization_error = localization::mean(
            &segs
                .iter()
                .filter_map(|s| s.localization_error)
                .collect::<Vec<_>>(),
        );
        trials.extend(segs);
    }
    let curve = roc::roc(
        &trials
            .iter()
            .map(|s| Trial {
                score: s.score,
                positive: s.positive,
            })
            .collect::<Vec<_>>(),
    );
    let localization_errors: Vec<f64> =
        trials.iter().filter_map(|s| s.localization_error).collect();
    let undecided: Vec<UndecidedTag> = per_tag
        .values()
        .filter(|t| t.decisions == 0)
        .map(|t| UndecidedTag {
            epc: t.epc.clone(),
            truth: t.truth,
        })
        .collect();
    let missed_roi_tags: Vec<String> = per_tag
        .values()
        .filter(|t| t.truth == TagClass::RoiObject && t.positive_segments == 0)
        .map(|t| t.epc.clone())
        .collect();
    let point = operating_point(
        &index,
        &by_epc,
        settings.delta_roi,
        settings.max_frame_gap_ns,
    );
    let roi_events: Vec<crate::results::RoiEvent> = results
        .iter()
        .filter_map(|r| match r {
            TaskResult::RoiEvent(e) if settings.task.is_none_or(|t| t == e.task) => Some(*e),
            _ => None,
        })
        .collect();
    let window_ns = events::median_frame_interval_ns(truth)
        .map_or(0, |dt| dt.saturating_mul(settings.samples_n as i64));
    let passes = events::truth_passes(truth, |e| settings.selects(e));
    let event_rows = events::event_rows(&passes, &roi_events, window_ns);
    let event_scores = events::scores_of(&event_rows, &passes, &roi_events, window_ns);
    let tpr = tpr_at_fpr(&curve, REPORT_FPR);
    let with_misses = tpr.map(|r| {
        let p = curve.positives as f64;
        r * p / (p + missed_roi_tags.len() as f64)
    });
    let segments = SegmentCounts {
        total: trials.len(),
        positive: curve.positives,
        negative: curve.negatives,
    };
    Report {
        method: settings.method.clone(),
        tpr_at_fpr_0_1: tpr,
        threshold_at_fpr_0_1: roc::threshold_at_fpr(&curve, REPORT_FPR).filter(|t| t.is_finite()),
        tpr_at_fpr_0_1_with_misses: with_misses,
        localization_error: localization::mean(&localization_errors),
        auc: auc(&curve),
        operating_point: point,
        events: event_scores,
        roi_events: event_rows,
        roc: curve.points,
        frames: truth.frames.len(),
        start_utc_ns: truth.start_utc_ns,
        samples_n: settings.samples_n,
        segments,
        tags: per_tag.into_values().collect(),
        undecided,
        missed_roi_tags,
        localization_errors,
        trials,
        results: counts,
        settings: settings.clone(),
        config: serde_json::Value::Null,
        run: serde_json::Value::Null,
    }
}

fn empty_tag(index: &TruthIndex<'_>, epc: String) -> TagReport {
    TagReport {
        truth: index.class(&epc),
        epc,
        decisions: 0,
        segments: 0,
        positive_segments: 0,
        mean_score: None,
        mean_localization_error: None,
    }
}

#[cfg(test)]
mod tests;
