//! How good proposals are against truth boxes: intersection over union, and recall@K (the
//! fraction of truth boxes that at least one of the top K proposals covers with IoU >= a
//! threshold, the usual object-proposal measure and the one the thesis' localisation error
//! rests on: a proposal is correct when IoU >= 0.5, Sec. 3.5.4). Plain functions over plain
//! data; the truth comes from the caller (tests, benches, the `proposal_recall` example), never
//! from the proposal code.

use serde::Serialize;

use super::proposals::Proposal;
use super::PixelBox;

/// Intersection over union of two half-open boxes; 0 when either is empty.
pub fn iou(a: &PixelBox, b: &PixelBox) -> f64 {
    let w = (a.x1.min(b.x1) - a.x0.max(b.x0)).max(0.0);
    let h = (a.y1.min(b.y1) - a.y0.max(b.y0)).max(0.0);
    let inter = w * h;
    let union = a.area() + b.area() - inter;
    if union > 0.0 && inter.is_finite() {
        inter / union
    } else {
        0.0
    }
}

/// Whether any of the first `k` proposals covers `truth` with IoU >= `threshold`.
pub fn covered(truth: &PixelBox, proposals: &[Proposal], k: usize, threshold: f64) -> bool {
    proposals
        .iter()
        .take(k)
        .any(|p| iou(&p.bbox, truth) >= threshold)
}

/// Recall@K counts over many frames, for several K and IoU thresholds at once.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecallCounter {
    /// The K values.
    pub ks: Vec<usize>,
    /// The IoU thresholds.
    pub thresholds: Vec<f64>,
    /// Truth boxes counted.
    pub truths: u64,
    /// Frames counted.
    pub frames: u64,
    /// `hits[i][j]`: truth boxes covered at `ks[i]`, `thresholds[j]`.
    pub hits: Vec<Vec<u64>>,
    /// Proposals made, summed over frames.
    pub proposals: u64,
}

/// One row of a recall table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Recall {
    /// K.
    pub k: usize,
    /// IoU threshold.
    pub iou: f64,
    /// Fraction of truth boxes covered (0 when there were none).
    pub recall: f64,
}

impl RecallCounter {
    /// An empty counter for these K values and thresholds.
    pub fn new(ks: &[usize], thresholds: &[f64]) -> Self {
        Self {
            ks: ks.to_vec(),
            thresholds: thresholds.to_vec(),
            truths: 0,
            frames: 0,
            hits: vec![vec![0; thresholds.len()]; ks.len()],
            proposals: 0,
        }
    }

    /// Counts one frame: its truth boxes and its proposals, best first.
    pub fn add(&mut self, truth: &[PixelBox], proposals: &[Proposal]) {
        self.frames += 1;
        self.proposals += proposals.len() as u64;
        for t in truth {
            self.truths += 1;
            for (row, &k) in self.hits.iter_mut().zip(&self.ks) {
                for (hit, &thr) in row.iter_mut().zip(&self.thresholds) {
                    if covered(t, proposals, k, thr) {
                        *hit += 1;
                    }
                }
            }
        }
    }

    /// Recall for every (K, threshold).
    pub fn table(&self) -> Vec<Recall> {
        let mut out = Vec::new();
        for (row, &k) in self.hits.iter().zip(&self.ks) {
            for (&hit, &thr) in row.iter().zip(&self.thresholds) {
                out.push(Recall {
                    k,
                    iou: thr,
                    recall: if self.truths == 0 {
                        0.0
                    } else {
                        hit as f64 / self.truths as f64
                    },
                });
            }
        }
        out
    }

    /// Recall at one (K, threshold) if it is counted.
    pub fn recall(&self, k: usize, threshold: f64) -> Option<f64> {
        self.table()
            .into_iter()
            .find(|r| r.k == k && (r.iou - threshold).abs() < 1e-12)
            .map(|r| r.recall)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b(x0: f64, y0: f64, x1: f64, y1: f64) -> PixelBox {
        PixelBox { x0, y0, x1, y1 }
    }

    #[test]
    fn iou_of_hand_computed_cases() {
        // Two 10 x 10 boxes offset by 5 in x: intersection 50, union 150.
        assert!(
            (iou(&b(0.0, 0.0, 10.0, 10.0), &b(5.0, 0.0, 15.0, 10.0)) - 1.0 / 3.0).abs() < 1e-12
        );
        assert_eq!(iou(&b(0.0, 0.0, 10.0, 10.0), &b(0.0, 0.0, 10.0, 10.0)), 1.0);
        assert_eq!(
            iou(&b(0.0, 0.0, 10.0, 10.0), &b(20.0, 0.0, 30.0, 10.0)),
            0.0
        );
        // Touching edges share no area; empty and inverted boxes give 0.
        assert_eq!(
            iou(&b(0.0, 0.0, 10.0, 10.0), &b(10.0, 0.0, 20.0, 10.0)),
            0.0
        );
        assert_eq!(iou(&b(0.0, 0.0, 0.0, 0.0), &b(0.0, 0.0, 0.0, 0.0)), 0.0);
        assert_eq!(iou(&b(5.0, 5.0, 0.0, 0.0), &b(0.0, 0.0, 10.0, 10.0)), 0.0);
        // Nested: 4 x 4 inside 10 x 10.
        assert!((iou(&b(0.0, 0.0, 10.0, 10.0), &b(2.0, 2.0, 6.0, 6.0)) - 0.16).abs() < 1e-12);
    }

    #[test]
    fn recall_counts_only_the_top_k() {
        let p = |bb: PixelBox, score| Proposal { bbox: bb, score };
        let truth = [b(0.0, 0.0, 10.0, 10.0), b(100.0, 100.0, 110.0, 110.0)];
        // The first truth box is matched by the first proposal exactly (IoU 1); the second
        // only by the third proposal, at IoU 0.6 (10 x 6 inside 10 x 10).
        let props = [
            p(b(0.0, 0.0, 10.0, 10.0), 0.9),
            p(b(50.0, 50.0, 60.0, 60.0), 0.8),
            p(b(100.0, 100.0, 110.0, 106.0), 0.7),
        ];
        let mut c = RecallCounter::new(&[1, 2, 3], &[0.5, 0.7]);
        c.add(&truth, &props);
        assert_eq!(c.recall(1, 0.5), Some(0.5));
        assert_eq!(c.recall(2, 0.5), Some(0.5));
        assert_eq!(c.recall(3, 0.5), Some(1.0));
        assert_eq!(c.recall(3, 0.7), Some(0.5));
        assert_eq!(c.recall(4, 0.5), None);
        c.add(&truth, &[]);
        assert_eq!(c.recall(3, 0.5), Some(0.5));
        assert_eq!((c.frames, c.truths, c.proposals), (2, 4, 3));
    }
}
