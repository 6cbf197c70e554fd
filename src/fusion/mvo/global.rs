//! From each array's local frame to one global frame (thesis Eq. 4.19).
//!
//! Every array group has its own frame, with its origin at the camera position of its first
//! element and its own scale γ (Sec. 4.3.1: VO may scale each array differently). Eq. 4.19
//! chains the groups: the origin of group k + 1 lies `Σ_{l ≤ k} γ[l]·ΔX_C[l, 1]` from the
//! first group's, ΔX_C[l, 1] being group l's step to the next group's origin. The global
//! frame has the VO frame's axes, metres, and its origin at the camera's position at the first
//! group's first element.

use nalgebra::Vector3;

use super::error::MvoError;

/// Eq. 4.19: the origin of each group in the global frame, from the groups' reference camera
/// positions (VO units, in order) and their scales. The first origin is zero.
///
/// # Errors
/// [`MvoError::NonFinite`] for a non-finite input or result, [`MvoError::InvalidSettings`]
/// (`scales`) when the lengths differ or a scale is not positive.
pub fn global_origins_eq_4_19(
    reference_cameras: &[Vector3<f64>],
    scales: &[f64],
) -> Result<Vec<Vector3<f64>>, MvoError> {
    if reference_cameras.len() != scales.len() {
        return Err(MvoError::InvalidSettings {
            field: "scales",
            reason: format!(
                "{} scales for {} arrays",
                scales.len(),
                reference_cameras.len()
            ),
        });
    }
    let mut out = Vec::with_capacity(scales.len());
    let mut origin = Vector3::zeros();
    for (k, (c, g)) in reference_cameras.iter().zip(scales).enumerate() {
        if !(g.is_finite() && *g > 0.0) {
            return Err(MvoError::InvalidSettings {
                field: "scales",
                reason: format!("scale #{k} is {g}"),
            });
        }
        if k > 0 {
            origin += (c - reference_cameras[k - 1]) * scales[k - 1];
        }
        if !origin.iter().all(|v| v.is_finite()) {
            return Err(MvoError::NonFinite {
                what: "reference camera",
                index: k,
            });
        }
        out.push(origin);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq_4_19_by_hand() {
        let c = [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(1.0, 2.0, 0.0),
            Vector3::new(1.0, 2.0, 4.0),
        ];
        let o = global_origins_eq_4_19(&c, &[0.5, 0.25, 2.0, 9.0]).unwrap();
        assert_eq!(o[0], Vector3::zeros());
        assert_eq!(o[1], Vector3::new(0.5, 0.0, 0.0));
        assert_eq!(o[2], Vector3::new(0.5, 0.5, 0.0));
        assert_eq!(o[3], Vector3::new(0.5, 0.5, 8.0));
        // One scale for all: γ·(X_C − X_C[0]).
        let o = global_origins_eq_4_19(&c, &[0.3; 4]).unwrap();
        assert!((o[3] - (c[3] - c[0]) * 0.3).norm() < 1e-15);
        assert!(global_origins_eq_4_19(&c, &[0.3; 3]).is_err());
        assert!(global_origins_eq_4_19(&c, &[0.3, 0.0, 1.0, 1.0]).is_err());
    }
}
