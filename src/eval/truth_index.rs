//! Look-ups into a session's ground truth (`truth.json`, [`crate::sim::truth::Truth`]) for the
//! evaluation: the truth frame nearest to a result's frame time, the object carrying an EPC in
//! that frame, and what the tag is over the whole session. No thesis equation; this is the
//! "ground truth P_GT" side of Sec. 3.5.4's metrics.
//!
//! The truth is outside input: frames are indexed by time after sorting (the file's order is
//! not trusted), EPCs are compared case-insensitively, and nothing here indexes unchecked.

use std::collections::HashMap;

use serde::{Deserialize, Serialize};

use crate::model::Timestamp;
use crate::sim::scene::Carrier;
use crate::sim::truth::{FrameTruth, ObjectTruth, Truth};

/// What a tag is, over the whole session, according to the truth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TagClass {
    /// On an object that is inside the ROI in at least one truth frame.
    RoiObject,
    /// On an object that is never inside the ROI.
    OutsideObject,
    /// One of the scene's false-positive tags (never on a camera object).
    FalsePositive,
    /// On a checkerboard.
    Board,
    /// Not in the truth at all (the system decided about an EPC the scene does not have).
    NotInTruth,
}

/// The truth, indexed for the evaluation's look-ups.
#[derive(Debug)]
pub struct TruthIndex<'a> {
    truth: &'a Truth,
    /// (frame time, index into `truth.frames`), sorted by time.
    by_time: Vec<(Timestamp, usize)>,
    /// Upper-case EPC -> carrier, from `truth.tags`.
    carriers: HashMap<String, Carrier>,
    /// Upper-case EPC -> in the ROI in some frame (from the frames' objects).
    in_roi_somewhere: HashMap<String, bool>,
}

impl<'a> TruthIndex<'a> {
    /// Indexes `truth`.
    pub fn new(truth: &'a Truth) -> Self {
        let mut by_time: Vec<(Timestamp, usize)> = truth
            .frames
            .iter()
            .enumerate()
            .map(|(i, f)| (f.t_utc_ns, i))
            .collect();
        by_time.sort_unstable();
        let carriers = truth
            .tags
            .iter()
            .map(|t| (t.epc.to_ascii_lowercase(), t.carrier))
            .collect();
        let mut in_roi_somewhere: HashMap<String, bool> = HashMap::new();
        for o in truth.frames.iter().flat_map(|f| &f.objects) {
            for e in &o.epcs {
                *in_roi_somewhere.entry(e.to_ascii_lowercase()).or_default() |= o.in_roi;
            }
        }
        Self {
            truth,
            by_time,
            carriers,
            in_roi_somewhere,
        }
    }

    /// The truth being indexed.
    pub fn truth(&self) -> &'a Truth {
        self.truth
    }

    /// The truth frame whose time is nearest to `t` (the earlier on a tie), if it is within
    /// `max_gap_ns` of it.
    pub fn nearest_frame(&self, t: Timestamp, max_gap_ns: i64) -> Option<&'a FrameTruth> {
        let after = self.by_time.partition_point(|(ft, _)| *ft < t);
        let candidates = [after.checked_sub(1), Some(after)];
        let (gap, idx) = candidates
            .into_iter()
            .flatten()
            .filter_map(|i| self.by_time.get(i))
            .map(|&(ft, i)| (ft.abs_diff(t), i))
            .min_by_key(|&(gap, _)| gap)?;
        if gap > max_gap_ns.unsigned_abs() {
            return None;
        }
        self.truth.frames.get(idx)
    }

    /// The object in `frame` whose EPCs include `epc` (case-insensitive).
    pub fn carrier_object<'f>(frame: &'f FrameTruth, epc: &str) -> Option<&'f ObjectTruth> {
        frame
            .objects
            .iter()
            .find(|o| o.epcs.iter().any(|e| e.eq_ignore_ascii_case(epc)))
    }

    /// What the tag `epc` is over the session.
    pub fn class(&self, epc: &str) -> TagClass {
        let key = epc.to_ascii_lowercase();
        match self.carriers.get(&key) {
            Some(Carrier::FalsePositive(_)) => TagClass::FalsePositive,
            Some(Carrier::Board(_)) => TagClass::Board,
            Some(Carrier::Object(_)) => {
                if self.in_roi_somewhere.get(&key).copied().unwrap_or(false) {
                    TagClass::RoiObject
                } else {
                    TagClass::OutsideObject
                }
            }
            // An array tag on an object appears in the frames' objects but maybe not in
            // `tags`: go by the frames.
            None => match self.in_roi_somewhere.get(&key) {
                Some(true) => TagClass::RoiObject,
                Some(false) => TagClass::OutsideObject,
                None => TagClass::NotInTruth,
            },
        }
    }

    /// Every EPC the truth knows (its tags and the frames' objects), lower case, sorted.
    pub fn epcs(&self) -> Vec<String> {
        let mut v: Vec<String> = self
            .carriers
            .keys()
            .chain(self.in_roi_somewhere.keys())
            .cloned()
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    }
}
