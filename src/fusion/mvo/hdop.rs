//! Horizontal dilution of precision (thesis Eq. 4.24-4.31): how much the tag-antenna geometry
//! of one array group magnifies ranging errors into horizontal position error. RF-MVO keeps,
//! for each tag, the estimate of the group with the lowest HDOP (Sec. 4.5).
//!
//! ```text
//! d_A\[i\] ≈ ∂d/∂x Δx_T + ∂d/∂y Δy_T + ∂d/∂z Δz_T + d*_A\[i\]                             (4.24)
//! d*_A\[i\] = ‖X_A\[i\] − X*_T‖,  ∂d/∂x = (x_A\[i\] − x*_T) / d*_A\[i\], …                   (4.25-4.26)
//! G = [G_{A_1} … G_{A_M}]ᵀ, rows (∂d/∂x, ∂d/∂y) for all M × L elements                (4.27-4.29)
//! Q = (GᵀG)⁻¹,  HDOP = √(σ_x² + σ_y²) = √(Q₁₁ + Q₂₂)                                  (4.30-4.31)
//! ```
//!
//! "Horizontal" is the plane the cart moves in (the thesis' x-y plane); here the two axes
//! perpendicular to the settings' `up`, since the VO frame's axes are the camera's.

use nalgebra::{Matrix2, Point3, Unit, Vector2, Vector3};

use super::error::MvoError;
use super::optimize::MIN_DISTANCE_M;

/// det(GᵀG) relative to trace² below this counts as singular.
pub const MIN_RELATIVE_DETERMINANT: f64 = 1e-12;

/// Two orthonormal axes perpendicular to `up` (right-handed with it).
pub fn horizontal_axes(up: &Unit<Vector3<f64>>) -> [Vector3<f64>; 2] {
    let u = up.into_inner();
    let seed = if u.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = (seed - u * seed.dot(&u)).normalize();
    let e2 = u.cross(&e1);
    [e1, e2]
}

/// Eq. 4.24-4.31: HDOP of the antenna positions `antennas` (every element of every antenna of
/// the group, Eq. 4.25's γ*(X_C\[i\] − X_C\[1\]) + offset) about the tag estimate `tag`.
///
/// # Errors
/// [`MvoError::TagAtAntenna`] (d* = 0 in Eq. 4.26), [`MvoError::SingularHdop`] when GᵀG is
/// singular (fewer than two elements, or all in one vertical plane through the tag),
/// [`MvoError::NonFinite`] for a non-finite position.
pub fn hdop_eq_4_31(
    antennas: &[Point3<f64>],
    tag: &Point3<f64>,
    up: &Unit<Vector3<f64>>,
) -> Result<f64, MvoError> {
    let [e1, e2] = horizontal_axes(up);
    let mut gtg = Matrix2::zeros();
    for (index, a) in antennas.iter().enumerate() {
        let v = a - tag;
        let d = v.norm();
        if !d.is_finite() {
            return Err(MvoError::NonFinite {
                what: "antenna position",
                index,
            });
        }
        if d <= MIN_DISTANCE_M {
            return Err(MvoError::TagAtAntenna);
        }
        let row = Vector2::new(v.dot(&e1), v.dot(&e2)) / d;
        gtg += row * row.transpose();
    }
    let det = gtg.determinant();
    let scale = gtg.trace().powi(2);
    if !det.is_finite() || det <= MIN_RELATIVE_DETERMINANT * scale {
        return Err(MvoError::SingularHdop {
            determinant: if det.is_finite() { det } else { 0.0 },
        });
    }
    // Q = (GᵀG)⁻¹ of a 2 × 2: trace(Q) = trace(GᵀG) / det(GᵀG).
    let hdop = (gtg.trace() / det).sqrt();
    if hdop.is_finite() {
        Ok(hdop)
    } else {
        Err(MvoError::SingularHdop { determinant: det })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hdop_of_a_hand_computed_geometry() {
        // Up = z; tag at the origin; antennas at (1,0,0), (0,1,0), (-1,0,0), (0,-1,0).
        // Rows ±(1,0), ±(0,1): GᵀG = diag(2, 2), Q = diag(1/2, 1/2), HDOP = 1.
        let up = Vector3::z_axis();
        let a = [
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(0.0, 1.0, 0.0),
            Point3::new(-1.0, 0.0, 0.0),
            Point3::new(0.0, -1.0, 0.0),
        ];
        let h = hdop_eq_4_31(&a, &Point3::origin(), &up).unwrap();
        assert!((h - 1.0).abs() < 1e-12, "{h}");

        // Antennas at (3,0,4) and (0,3,4) over a tag at the origin: rows (0.6, 0), (0, 0.6);
        // GᵀG = diag(0.36, 0.36), HDOP = √(2/0.36) = 2.357.
        let a = [Point3::new(3.0, 0.0, 4.0), Point3::new(0.0, 3.0, 4.0)];
        let h = hdop_eq_4_31(&a, &Point3::origin(), &up).unwrap();
        assert!((h - (2.0f64 / 0.36).sqrt()).abs() < 1e-12, "{h}");

        // A cart passing a tag 1 m away at x = -1, 0, 1: rows (−1,−1)/√2, (0,−1), (1,−1)/√2;
        // GᵀG = [[1, 0], [0, 2]], Q = diag(1, 1/2), HDOP = √1.5.
        let a = [
            Point3::new(-1.0, 0.0, 0.0),
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.0),
        ];
        let h = hdop_eq_4_31(&a, &Point3::new(0.0, 1.0, 0.0), &up).unwrap();
        assert!((h - 1.5f64.sqrt()).abs() < 1e-12, "{h}");
        // The same in the OpenCV camera frame (up = −y: horizontal is x-z).
        let a: Vec<_> = a.iter().map(|p| Point3::new(p.x, 0.0, p.y)).collect();
        let h2 = hdop_eq_4_31(&a, &Point3::new(0.0, 0.0, 1.0), &-Vector3::y_axis()).unwrap();
        assert!((h2 - h).abs() < 1e-12);
    }

    #[test]
    fn farther_and_closer_spaced_arrays_have_higher_hdop() {
        let up = Vector3::z_axis();
        let arr = |spacing: f64| -> Vec<Point3<f64>> {
            (0..60)
                .map(|i| Point3::new((i as f64 - 30.0) * spacing, 0.0, 0.0))
                .collect()
        };
        let near = hdop_eq_4_31(&arr(0.01), &Point3::new(0.0, 0.8, 0.0), &up).unwrap();
        let far = hdop_eq_4_31(&arr(0.01), &Point3::new(0.0, 1.6, 0.0), &up).unwrap();
        let tight = hdop_eq_4_31(&arr(0.005), &Point3::new(0.0, 0.8, 0.0), &up).unwrap();
        assert!(far > near && tight > near, "{near} {far} {tight}");
    }

    #[test]
    fn singular_geometry_and_tag_on_antenna_are_typed_errors() {
        let up = Vector3::z_axis();
        // All on the x axis through the tag: every row is (±1, 0).
        let a = [
            Point3::new(1.0, 0.0, 0.0),
            Point3::new(2.0, 0.0, 0.0),
            Point3::new(-1.0, 0.0, 0.0),
        ];
        assert!(matches!(
            hdop_eq_4_31(&a, &Point3::origin(), &up),
            Err(MvoError::SingularHdop { .. })
        ));
        assert!(matches!(
            hdop_eq_4_31(&[Point3::new(1.0, 1.0, 0.0)], &Point3::origin(), &up),
            Err(MvoError::SingularHdop { .. })
        ));
        assert_eq!(
            hdop_eq_4_31(&a, &Point3::new(2.0, 0.0, 0.0), &up),
            Err(MvoError::TagAtAntenna)
        );
    }
}
