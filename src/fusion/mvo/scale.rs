//! The range of the scale factor γ (thesis Eq. 4.7-4.9) and the grid Eq. 4.12 searches.
//!
//! Eq. 4.7: by the triangle rule |Δd_A\[i\]| ≤ ‖ΔX_A\[i\]‖ = γ‖ΔX_C\[i\]‖, so
//! `γ > λ/(4π) · |Δφ_A[i] + ΔN_A[i]| / ‖ΔX_C[i]‖` for every pair, and Eq. 4.8's γ_min is the
//! largest of these. Eq. 4.9: the antenna moves at most `max_step_m` between reads (the
//! thesis: 40 cm/s at 10 reads/s, 4 cm), so `γ_max = min_i max_step / ‖ΔX_C[i]‖`.
//!
//! Two generalisations, both reducing to the thesis' form in its setting: a cart that turns
//! moves the antenna by `γ·ΔX_C + ΔO` (the offset from the camera turns with it, metres), and
//! the triangle rule then gives `γ‖ΔX_C‖ ≥ |Δd| − ‖ΔO‖` and `γ‖ΔX_C‖ ≤ max_step + ‖ΔO‖`; and a
//! phase-noise margin (settings `scale_bound_margin_rad`, 0 = Eq. 4.8 as written) is taken off
//! |Δφ + ΔN| before Eq. 4.8's maximum.

use std::f64::consts::PI;

use super::array::ArraySample;
use super::error::MvoError;
use super::phase::PhaseDifference;

/// Most γ values Eq. 4.12 is evaluated at.
pub const MAX_SCALE_STEPS: usize = 10_000;

/// Camera steps at or below this (VO units) count as no motion.
pub const MIN_CAMERA_STEP: f64 = 1e-12;

/// γ ∈ [min, max].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScaleRange {
    /// γ_min.
    pub min: f64,
    /// γ_max.
    pub max: f64,
}

/// Eq. 4.7-4.8: the largest lower bound on γ over one array's phase differences (0 when none
/// bounds it).
///
/// # Errors
/// [`MvoError::EmptyScaleRange`] (with `min = f64::MAX`) when the phase moved beyond the
/// margin while the camera did not: no γ explains it.
pub fn scale_lower_bound_eq_4_8(
    samples: &[ArraySample],
    pairs: &[PhaseDifference],
    margin_rad: f64,
) -> Result<f64, MvoError> {
    let mut lo = 0.0f64;
    for p in pairs {
        let (Some(a), Some(b)) = (samples.get(p.index), samples.get(p.index + 1)) else {
            continue;
        };
        let path = p.wavelength_m / (4.0 * PI) * (p.unwrapped().abs() - margin_rad).max(0.0);
        let need = path - (b.offset_m - a.offset_m).norm();
        if need <= 0.0 {
            continue;
        }
        let step = (b.camera - a.camera).norm();
        if step <= MIN_CAMERA_STEP {
            return Err(MvoError::EmptyScaleRange {
                min: f64::MAX,
                max: 0.0,
            });
        }
        lo = lo.max(need / step);
    }
    Ok(lo)
}

/// Eq. 4.9: the smallest upper bound on γ over one array's consecutive elements.
///
/// # Errors
/// [`MvoError::NoMotion`] when the camera never moves between two elements.
pub fn scale_upper_bound_eq_4_9(samples: &[ArraySample], max_step_m: f64) -> Result<f64, MvoError> {
    let mut hi = f64::INFINITY;
    for w in samples.windows(2) {
        let step = (w[1].camera - w[0].camera).norm();
        if step <= MIN_CAMERA_STEP {
            continue;
        }
        hi = hi.min((max_step_m + (w[1].offset_m - w[0].offset_m).norm()) / step);
    }
    if hi.is_finite() {
        Ok(hi)
    } else {
        Err(MvoError::NoMotion)
    }
}

/// Eq. 4.8-4.9 over every array of a group (they share γ, Eq. 4.12), intersected with the
/// configured bounds.
///
/// # Errors
/// [`MvoError::NoMotion`], [`MvoError::EmptyScaleRange`].
pub fn scale_range(
    arrays: &[(&[ArraySample], &[PhaseDifference])],
    margin_rad: f64,
    max_step_m: f64,
    configured_min: Option<f64>,
    configured_max: Option<f64>,
) -> Result<ScaleRange, MvoError> {
    let mut min = configured_min.unwrap_or(0.0);
    let mut max = configured_max.unwrap_or(f64::INFINITY);
    for (samples, pairs) in arrays {
        min = min.max(scale_lower_bound_eq_4_8(samples, pairs, margin_rad)?);
        max = max.min(scale_upper_bound_eq_4_9(samples, max_step_m)?);
    }
    if !min.is_finite() || !max.is_finite() || min >= max {
        return Err(MvoError::EmptyScaleRange {
            min,
            max: if max.is_finite() { max } else { f64::MAX },
        });
    }
    Ok(ScaleRange { min, max })
}

/// The γ values of Eq. 4.12: the multiples of Δγ inside the range (the thesis' example:
/// 0.2, 0.3, … 1.5), or the range's middle when no multiple falls inside it.
///
/// # Errors
/// [`MvoError::ScaleGridTooLarge`] beyond [`MAX_SCALE_STEPS`] values.
pub fn scale_grid(range: ScaleRange, step: f64) -> Result<Vec<f64>, MvoError> {
    // A multiple within 1e-9 steps of a bound counts as inside (0.4 / 0.1 is 4.000000000000001).
    let first = (range.min / step - 1e-9).ceil().max(1.0);
    let last = (range.max / step + 1e-9).floor();
    let steps = last - first + 1.0;
    if !steps.is_finite() || steps > MAX_SCALE_STEPS as f64 {
        return Err(MvoError::ScaleGridTooLarge {
            steps: if steps.is_finite() { steps } else { f64::MAX },
        });
    }
    if steps < 1.0 {
        return Ok(vec![0.5 * (range.min + range.max)]);
    }
    Ok((0..steps as usize)
        .map(|m| (first + m as f64) * step)
        .collect())
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;

    fn el(x: f64) -> ArraySample {
        ArraySample {
            time_us: 0,
            camera: Vector3::new(x, 0.0, 0.0),
            offset_m: Vector3::zeros(),
            phase_rad: 0.0,
            channel: 1,
            frequency_hz: 920e6,
            hardware_offset_rad: None,
        }
    }

    fn pair(index: usize, unwrapped: f64, wavelength_m: f64) -> PhaseDifference {
        PhaseDifference {
            index,
            delta_phi: unwrapped,
            ambiguity: 0.0,
            wavelength_m,
            frequency_ratio: 1.0,
        }
    }

    #[test]
    fn eq_4_8_and_4_9_by_hand() {
        // Camera steps 0.02 and 0.05 VO units; λ = 4π/100 m so λ/(4π)·Δφ = Δφ/100 m.
        let samples = [el(0.0), el(0.02), el(0.07)];
        let lambda = 4.0 * PI / 100.0;
        let pairs = [pair(0, 0.5, lambda), pair(1, -2.0, lambda)];
        // Eq. 4.8: max(0.005 / 0.02, 0.02 / 0.05) = max(0.25, 0.4) = 0.4.
        let lo = scale_lower_bound_eq_4_8(&samples, &pairs, 0.0).unwrap();
        assert!((lo - 0.4).abs() < 1e-12, "{lo}");
        // With a 0.5 rad margin: max(0, 0.015 / 0.05) = 0.3.
        let lo = scale_lower_bound_eq_4_8(&samples, &pairs, 0.5).unwrap();
        assert!((lo - 0.3).abs() < 1e-12, "{lo}");
        // Eq. 4.9 at 4 cm: min(0.04 / 0.02, 0.04 / 0.05) = 0.8.
        let hi = scale_upper_bound_eq_4_9(&samples, 0.04).unwrap();
        assert!((hi - 0.8).abs() < 1e-12, "{hi}");
        let r = scale_range(&[(&samples, &pairs)], 0.0, 0.04, None, Some(0.75)).unwrap();
        assert!((r.min - 0.4).abs() < 1e-12 && r.max == 0.75, "{r:?}");
        let g = scale_grid(r, 0.1).unwrap();
        assert_eq!(g.len(), 4, "{g:?}");
        for (a, b) in g.iter().zip([0.4, 0.5, 0.6, 0.7]) {
            assert!((a - b).abs() < 1e-12, "{g:?}");
        }
    }

    #[test]
    fn grid_is_the_multiples_of_the_step() {
        let g = scale_grid(ScaleRange { min: 0.2, max: 1.5 }, 0.1).unwrap();
        assert_eq!(g.len(), 14);
        assert!((g[0] - 0.2).abs() < 1e-12 && (g[13] - 1.5).abs() < 1e-12);
        // No multiple inside: the middle.
        assert_eq!(
            scale_grid(
                ScaleRange {
                    min: 0.51,
                    max: 0.55
                },
                0.1
            )
            .unwrap(),
            vec![0.53]
        );
        assert!(matches!(
            scale_grid(ScaleRange { min: 0.0, max: 1e9 }, 0.1),
            Err(MvoError::ScaleGridTooLarge { .. })
        ));
    }

    #[test]
    fn no_motion_and_contradictions_are_typed() {
        let still = [el(0.0), el(0.0), el(0.0)];
        assert_eq!(
            scale_upper_bound_eq_4_9(&still, 0.04),
            Err(MvoError::NoMotion)
        );
        let pairs = [pair(0, 1.0, 0.3)];
        assert!(matches!(
            scale_lower_bound_eq_4_8(&still, &pairs, 0.0),
            Err(MvoError::EmptyScaleRange { .. })
        ));
        let samples = [el(0.0), el(0.01)];
        // γ_min = (0.3/(4π))·3.0/0.01 = 7.16 > γ_max = 4.
        let pairs = [pair(0, 3.0, 0.3)];
        assert!(matches!(
            scale_range(&[(&samples, &pairs)], 0.0, 0.04, None, None),
            Err(MvoError::EmptyScaleRange { .. })
        ));
    }
}
