//! The thesis' trial protocol (Sec. 3.5.4, "Multiple ROI RFID Tag Data Simulation"): each
//! tag's fusion data is split into non-overlapping successive segments of N samples, and each
//! segment is one trial, scored by its trajectory's Γ̄ (Eq. 3.41) and, when its tag is in the
//! ROI, by its localisation error (the N − 2 outputs of Eq. 3.40).
//!
//! What is chosen here, and why:
//! - **Segments are decisions.** Once a track has N samples, the tracker emits one decision
//!   per new sample, about that sample and the N − 1 before it. Decision j of a continuous
//!   track covers samples j..j+N−1, so decisions 0, N, 2N, ... cover disjoint, successive
//!   windows of N samples: those are the segments, as the thesis cuts them. Between them the
//!   decisions are not trials (they re-use samples).
//! - **Tracks end.** A tag unseen for a while (or evicted) starts a new track, whose first
//!   decision comes N samples later; the count restarts there. A decision continues the
//!   previous one's track when its trajectory reaches back to the previous decision's time
//!   (in a continuous track every interior point of the next window is at or before it; the
//!   first decision of a new track has all its samples after the old track's last one). A
//!   decision without trajectory points is taken to continue.
//! - **Labels.** A segment is positive when the object carrying the tag (truth frames'
//!   `objects[]` whose `epcs` holds the EPC) is inside the ROI in a strict majority of the
//!   segment's frames: the frames of its trajectory points and of the decision itself, each the
//!   truth frame nearest in time (within [`crate::eval::EvalSettings::max_frame_gap_ns`]; a
//!   time with no truth frame that near, or a frame without the carrier object, counts as
//!   outside). The majority, not "any frame", because a segment that only grazes the ROI is
//!   mostly evidence about a tag outside it; a tie is negative. False-positive tags are never
//!   on a camera object, so every segment of theirs is negative, as are those of objects
//!   outside the ROI.
//! - **Localisation** is measured on positive segments only (the thesis measures the ROI
//!   tag's outputs): each trajectory point's box against the carrier object's truth box in the
//!   nearest truth frame; a point without a truth frame, object or box counts as wrong.

use serde::{Deserialize, Serialize};

use super::decisions::DecisionRecord;
use super::localization::{iou_with_truth, localization_error};
use super::truth_index::TruthIndex;
use super::EvalSettings;

/// One trial: a segment of N samples of one tag.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// The tag, lower-case hex.
    pub epc: String,
    /// The decision's time, UTC ns.
    pub t_utc_ns: i64,
    /// Γ̄ (Eq. 3.41).
    pub score: f64,
    /// What the task decided with its configured δ_ROI.
    pub decided_in_roi: bool,
    /// The truth label (module doc).
    pub positive: bool,
    /// Frame times the label was taken over.
    pub frames: usize,
    /// Of those, the ones with the carrier object inside the ROI.
    pub frames_in_roi: usize,
    /// Of those, the ones with no truth frame within the allowed gap.
    pub frames_unmatched: usize,
    /// Trajectory points the decision carried.
    pub points: usize,
    /// Positive segments: points whose box had IoU ≥ the threshold with the truth box.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub correct_points: Option<usize>,
    /// Positive segments: `Error_P` (Sec. 3.5.4).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub localization_error: Option<f64>,
}

/// Whether `next` belongs to the same track as `prev` (module doc): its oldest trajectory
/// point is at or before `prev`'s time, or it has no points.
pub fn continues(prev: &DecisionRecord, next: &DecisionRecord) -> bool {
    next.first_point_t().is_none_or(|t| t <= prev.t)
}

/// The segments among one tag's decisions (time order): in each run of decisions from one
/// track, decisions 0, N, 2N, ... (module doc).
pub fn segment_decisions(decisions: &[DecisionRecord], samples_n: usize) -> Vec<&DecisionRecord> {
    let n = samples_n.max(1);
    let mut out = Vec::new();
    let mut in_run = 0usize;
    let mut prev: Option<&DecisionRecord> = None;
    for d in decisions {
        if prev.is_some_and(|p| !continues(p, d)) {
            in_run = 0;
        }
        if in_run.is_multiple_of(n) {
            out.push(d);
        }
        in_run += 1;
        prev = Some(d);
    }
    out
}

/// The trial for decision `d`: its label from the truth and, when positive, its localisation
/// error (module doc).
pub fn trial(index: &TruthIndex<'_>, d: &DecisionRecord, settings: &EvalSettings) -> Segment {
    let gap = settings.max_frame_gap_ns;
    let mut times: Vec<i64> = d.points.iter().map(|p| p.utc_ns).collect();
    times.push(d.t);
    times.sort_unstable();
    times.dedup();
    let (mut in_roi, mut unmatched) = (0usize, 0usize);
    for &t in &times {
        match index.nearest_frame(t, gap) {
            None => unmatched += 1,
            Some(f) => {
                if TruthIndex::carrier_object(f, &d.epc).is_some_and(|o| o.in_roi) {
                    in_roi += 1;
                }
            }
        }
    }
    let positive = 2 * in_roi > times.len();
    let (correct_points, error) = if positive {
        let correct = d
            .points
            .iter()
            .filter(|p| {
                index
                    .nearest_frame(p.utc_ns, gap)
                    .and_then(|f| TruthIndex::carrier_object(f, &d.epc))
                    .and_then(|o| o.bbox)
                    .is_some_and(|b| iou_with_truth(&p.bbox, b) >= settings.iou_threshold)
            })
            .count();
        (
            Some(correct),
            Some(localization_error(
                correct,
                d.points.len(),
                settings.samples_n,
            )),
        )
    } else {
        (None, None)
    };
    Segment {
        epc: d.epc.clone(),
        t_utc_ns: d.t,
        score: d.score,
        decided_in_roi: d.in_roi,
        positive,
        frames: times.len(),
        frames_in_roi: in_roi,
        frames_unmatched: unmatched,
        points: d.points.len(),
        correct_points,
        localization_error: error,
    }
}
