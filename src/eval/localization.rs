//! Localisation error of a recovered trajectory (thesis Sec. 3.5.4, "Localization
//! performance", Fig. 3.19): an output proposal P* is correct when its IoU with the ground-truth
//! box P_GT is at least 0.5, and a trajectory of N − 2 outputs (Eq. 3.40) has
//! `Error_P = 1 − |{IoU(P*) ≥ 0.5}| / (N − 2)`.
//!
//! Boxes: the results' [`crate::results::PixelBox`] is `x, y, w, h`; the truth's box is
//! `[x0, y0, x1, y1]`. Both become [`crate::vision::PixelBox`] corners here, and IoU is
//! [`crate::vision::metrics::iou`] (half-open boxes, 0 when either is empty).

use crate::results::PixelBox as ResultBox;
use crate::vision::metrics::iou as corner_iou;
use crate::vision::PixelBox as Corners;

/// A result's `x, y, w, h` box as corners. A negative or non-finite size gives an empty box
/// (IoU 0), never a flipped one.
pub fn result_box_corners(b: &ResultBox) -> Corners {
    Corners::from_result_box(b)
}

/// IoU of a result's box with a truth box `[x0, y0, x1, y1]`; 0 for a non-finite or inverted
/// truth box.
pub fn iou_with_truth(output: &ResultBox, truth: [f64; 4]) -> f64 {
    if !truth.iter().all(|v| v.is_finite()) || truth[2] < truth[0] || truth[3] < truth[1] {
        return 0.0;
    }
    corner_iou(&result_box_corners(output), &Corners::from_array(truth))
}

/// `Error_P = 1 − correct / (N − 2)` for a trajectory of `points` outputs of which `correct`
/// had IoU ≥ 0.5. The denominator is N − 2, or the number of points if a trajectory has more
/// (so the error stays in `[0, 1]`); missing points therefore count as wrong.
pub fn localization_error(correct: usize, points: usize, samples_n: usize) -> f64 {
    let denominator = samples_n.saturating_sub(2).max(points).max(1);
    1.0 - correct.min(denominator) as f64 / denominator as f64
}

/// The empirical CDF of `values` (non-finite ones left out): `(x, fraction ≤ x)` at each
/// distinct value, increasing.
pub fn cdf(values: &[f64]) -> Vec<(f64, f64)> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    let n = v.len() as f64;
    let mut out: Vec<(f64, f64)> = Vec::new();
    for (i, &x) in v.iter().enumerate() {
        let frac = (i + 1) as f64 / n;
        match out.last_mut() {
            Some(last) if last.0 == x => last.1 = frac,
            _ => out.push((x, frac)),
        }
    }
    out
}

/// The mean of the finite values; `None` when there is none.
pub fn mean(values: &[f64]) -> Option<f64> {
    let finite: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    (!finite.is_empty()).then(|| finite.iter().sum::<f64>() / finite.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rb(x: f32, y: f32, w: f32, h: f32) -> ResultBox {
        ResultBox { x, y, w, h }
    }

    #[test]
    fn a_box_shifted_by_a_quarter_of_its_width_has_iou_three_fifths() {
        // Truth 100x50 at (100, 100); output shifted 25 px right: overlap 75x50 = 3750,
        // union 5000 + 5000 - 3750 = 6250, IoU 0.6.
        let truth = [100.0, 100.0, 200.0, 150.0];
        let got = iou_with_truth(&rb(125.0, 100.0, 100.0, 50.0), truth);
        assert!((got - 0.6).abs() < 1e-12, "{got}");
        // Shifted by half the width: overlap 2500, union 7500, IoU 1/3.
        let got = iou_with_truth(&rb(150.0, 100.0, 100.0, 50.0), truth);
        assert!((got - 1.0 / 3.0).abs() < 1e-12, "{got}");
    }

    #[test]
    fn width_and_height_are_not_read_as_corners() {
        // As corners, (100, 100, 100, 50) would be empty; as x, y, w, h it is the truth box.
        let got = iou_with_truth(&rb(100.0, 100.0, 100.0, 50.0), [100.0, 100.0, 200.0, 150.0]);
        assert_eq!(got, 1.0);
    }

    #[test]
    fn broken_boxes_give_iou_0_not_nan() {
        let truth = [0.0, 0.0, 10.0, 10.0];
        assert_eq!(iou_with_truth(&rb(f32::NAN, 0.0, 10.0, 10.0), truth), 0.0);
        assert_eq!(iou_with_truth(&rb(0.0, 0.0, -10.0, 10.0), truth), 0.0);
        assert_eq!(
            iou_with_truth(&rb(0.0, 0.0, 10.0, 10.0), [10.0, 0.0, 0.0, 10.0]),
            0.0
        );
        assert_eq!(
            iou_with_truth(&rb(0.0, 0.0, 10.0, 10.0), [0.0, 0.0, f64::INFINITY, 10.0]),
            0.0
        );
    }

    #[test]
    fn the_error_is_one_minus_the_correct_fraction_of_n_minus_2() {
        assert_eq!(localization_error(28, 28, 30), 0.0);
        assert_eq!(localization_error(21, 28, 30), 0.25);
        // Two of 28 points missing and counted wrong.
        assert_eq!(localization_error(26, 26, 30), 1.0 - 26.0 / 28.0);
        assert_eq!(localization_error(0, 0, 30), 1.0);
        // More points than N - 2: the points are the denominator.
        assert_eq!(localization_error(10, 40, 30), 0.75);
    }

    #[test]
    fn the_cdf_steps_at_each_distinct_value() {
        let c = cdf(&[0.5, 0.0, 0.5, 1.0, f64::NAN]);
        assert_eq!(c, vec![(0.0, 0.25), (0.5, 0.75), (1.0, 1.0)]);
        assert!(cdf(&[]).is_empty());
        assert_eq!(mean(&[0.0, 1.0, f64::NAN]), Some(0.5));
        assert_eq!(mean(&[]), None);
    }
}
