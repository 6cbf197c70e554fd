//! The tag as the point nearest to the DOA lines (thesis Eq. 4.15-4.18, solved "using SVD",
//! Eq. 4.21).
//!
//! Each antenna element X_A[k, i] (Eq. 4.16-4.17) with its averaged DOA (Eq. 4.18) defines a
//! line ℓ (Eq. 4.15) through X_A with direction u. The point X minimising
//! Σ ‖(I − u uᵀ)(X − X_A)‖², the squared distances to all lines, solves
//! `Σ(I − u uᵀ) X = Σ(I − u uᵀ) X_A`; the 3 × 3 matrix is decomposed by SVD and inverted on
//! its singular values. When the lines are parallel (or nearly) its smallest singular value
//! vanishes (σ_min/σ_max ≈ θ²/4 for directions θ radians apart), the point along them is
//! undetermined, and that is a typed error, not a far-away answer.

use nalgebra::{Matrix3, Point3, Unit, Vector3};

use super::error::MvoError;

/// Smallest σ_min/σ_max of Σ(I − uuᵀ) accepted. For directions spread over θ radians about a
/// common one the ratio is about θ²/4, so lines within ~0.1° of one another are parallel.
pub const MIN_LINE_CONDITION: f64 = 1e-6;

/// A line through `point` along `direction` (Eq. 4.15).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Line {
    /// X_A.
    pub point: Point3<f64>,
    /// (u, v, w) of Eq. 4.18.
    pub direction: Unit<Vector3<f64>>,
}

/// Eq. 4.21: the least-squares point nearest to every line.
///
/// # Errors
/// [`MvoError::TooFewLines`] (< 2), [`MvoError::ParallelLines`] (σ_min/σ_max below
/// [`MIN_LINE_CONDITION`]), [`MvoError::NonFinite`] for a non-finite line or answer.
pub fn intersect_lines_eq_4_21(lines: &[Line]) -> Result<Point3<f64>, MvoError> {
    if lines.len() < 2 {
        return Err(MvoError::TooFewLines { lines: lines.len() });
    }
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for (index, l) in lines.iter().enumerate() {
        let u = l.direction.into_inner();
        if !(l.point.coords.iter().chain(u.iter()).all(|c| c.is_finite())) {
            return Err(MvoError::NonFinite {
                what: "line",
                index,
            });
        }
        let p = Matrix3::identity() - u * u.transpose();
        a += p;
        b += p * l.point.coords;
    }
    let svd = a.svd(true, true);
    let (max, min) = svd
        .singular_values
        .iter()
        .fold((0.0f64, f64::INFINITY), |(hi, lo), s| {
            (hi.max(*s), lo.min(*s))
        });
    let condition = if max > 0.0 { min / max } else { 0.0 };
    if !condition.is_finite() || condition < MIN_LINE_CONDITION {
        return Err(MvoError::ParallelLines {
            condition: if condition.is_finite() {
                condition
            } else {
                0.0
            },
        });
    }
    let x = svd
        .solve(&b, min * 0.5)
        .map_err(|_| MvoError::ParallelLines { condition })?;
    if x.iter().all(|c| c.is_finite()) {
        Ok(Point3::from(x))
    } else {
        Err(MvoError::NonFinite {
            what: "line intersection",
            index: 0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(p: [f64; 3], d: [f64; 3]) -> Line {
        Line {
            point: Point3::from(p),
            direction: Unit::new_normalize(Vector3::from(d)),
        }
    }

    #[test]
    fn lines_through_a_point_recover_it() {
        let x = Point3::new(0.4, -0.3, 1.2);
        let starts = [
            [0.0, 0.0, 0.0],
            [0.3, 0.1, 0.0],
            [-0.5, 0.2, 0.1],
            [1.0, -0.4, 0.05],
            [0.2, 0.9, -0.3],
        ];
        let lines: Vec<Line> = starts
            .iter()
            .map(|s| {
                let p = Point3::from(*s);
                let d = x - p;
                // Direction either way along the line.
                line(*s, if s[0] > 0.25 { (-d).into() } else { d.into() })
            })
            .collect();
        let got = intersect_lines_eq_4_21(&lines).unwrap();
        assert!((got - x).norm() < 1e-12, "{got}");
    }

    #[test]
    fn skew_lines_give_the_midpoint_of_their_common_perpendicular() {
        // x-axis, and the line through (0, 0, 2) along y: nearest points (0,0,0) and (0,0,2).
        let got = intersect_lines_eq_4_21(&[
            line([5.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
            line([0.0, -3.0, 2.0], [0.0, 1.0, 0.0]),
        ])
        .unwrap();
        assert!((got - Point3::new(0.0, 0.0, 1.0)).norm() < 1e-12, "{got}");
    }

    #[test]
    fn parallel_and_too_few_lines_are_typed_errors() {
        assert_eq!(
            intersect_lines_eq_4_21(&[line([0.0; 3], [1.0, 0.0, 0.0])]),
            Err(MvoError::TooFewLines { lines: 1 })
        );
        let parallel = [
            line([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
            line([0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]),
            line([0.0, 0.0, 1.0], [1.0, 0.0, 0.0]),
        ];
        assert!(matches!(
            intersect_lines_eq_4_21(&parallel),
            Err(MvoError::ParallelLines { .. })
        ));
        // 0.01° apart: nearly parallel.
        let t = 0.01f64.to_radians();
        let nearly = [
            line([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
            line([0.0, 1.0, 0.0], [t.cos(), t.sin(), 0.0]),
        ];
        assert!(matches!(
            intersect_lines_eq_4_21(&nearly),
            Err(MvoError::ParallelLines { .. })
        ));
        let nan = [
            line([f64::NAN, 0.0, 0.0], [1.0, 0.0, 0.0]),
            line([0.0; 3], [0.0, 1.0, 0.0]),
        ];
        assert!(matches!(
            intersect_lines_eq_4_21(&nan),
            Err(MvoError::NonFinite { .. })
        ));
    }
}
