//! Scoring a VO path against a true one: the similarity transform (scale s, rotation R,
//! translation t) that best maps the estimated positions onto the true ones in the least-squares
//! sense (Umeyama 1991, "Least-squares estimation of transformation parameters between two
//! point patterns", Eq. 40-42), the absolute trajectory error (ATE, RMS of the aligned
//! position errors; Sturm et al. 2012), and the relative scale drift (the scale fitted over the
//! first and the last part of the path, compared).

use nalgebra::{Matrix3, Rotation3, Vector3};

/// y ≈ s R x + t.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Similarity {
    /// Scale s.
    pub scale: f64,
    /// Rotation R.
    pub rotation: Rotation3<f64>,
    /// Translation t.
    pub translation: Vector3<f64>,
}

impl Similarity {
    /// s R x + t.
    pub fn apply(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.scale * (self.rotation * x) + self.translation
    }
}

/// Why no similarity could be fitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum AlignError {
    /// Fewer than 3 pairs, or the two lists differ in length.
    #[error("{0} point pairs: at least 3 needed, lists of equal length")]
    TooFew(usize),
    /// The estimated points are all (nearly) at one place, or not finite.
    #[error("the estimated points are degenerate (coincident or not finite)")]
    Degenerate,
}

/// Umeyama's similarity from `x` (estimated) to `y` (true): with the means μ, the covariance
/// Σ = (1/n) Σ (y−μy)(x−μx)ᵀ = U D Vᵀ and S = diag(1, 1, det(U)det(V)),
/// R = U S Vᵀ, s = tr(D S) / σx², t = μy − s R μx (Umeyama Eq. 40-42).
///
/// # Errors
/// [`AlignError`].
pub fn umeyama(x: &[Vector3<f64>], y: &[Vector3<f64>]) -> Result<Similarity, AlignError> {
    let n = x.len();
    if n < 3 || y.len() != n {
        return Err(AlignError::TooFew(n.min(y.len())));
    }
    if !x.iter().chain(y).all(|v| v.iter().all(|c| c.is_finite())) {
        return Err(AlignError::Degenerate);
    }
    let nf = n as f64;
    let mx = x.iter().sum::<Vector3<f64>>() / nf;
    let my = y.iter().sum::<Vector3<f64>>() / nf;
    let var_x = x.iter().map(|v| (v - mx).norm_squared()).sum::<f64>() / nf;
    if var_x.is_nan() || var_x <= 1e-18 {
        return Err(AlignError::Degenerate);
    }
    let mut cov = Matrix3::zeros();
    for (a, b) in x.iter().zip(y) {
        cov += (b - my) * (a - mx).transpose();
    }
    cov /= nf;
    let svd = cov.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(AlignError::Degenerate);
    };
    let mut s = Matrix3::identity();
    if u.determinant() * v_t.determinant() < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let r = u * s * v_t;
    let d = svd.singular_values;
    let scale = (d[0] * s[(0, 0)] + d[1] * s[(1, 1)] + d[2] * s[(2, 2)]) / var_x;
    let rotation = Rotation3::from_matrix_unchecked(r);
    let translation = my - scale * (rotation * mx);
    Ok(Similarity {
        scale,
        rotation,
        translation,
    })
}

/// Absolute trajectory error after [`umeyama`]: the RMS of |s R x_i + t − y_i|, in `y`'s units.
///
/// # Errors
/// As [`umeyama`].
pub fn ate_rmse(x: &[Vector3<f64>], y: &[Vector3<f64>]) -> Result<(Similarity, f64), AlignError> {
    let sim = umeyama(x, y)?;
    let sq: f64 = x
        .iter()
        .zip(y)
        .map(|(a, b)| (sim.apply(a) - b).norm_squared())
        .sum();
    Ok((sim, (sq / x.len() as f64).sqrt()))
}

/// Relative scale drift: the scale of [`umeyama`] fitted over the last `fraction` of the pairs
/// divided by the scale over the first `fraction`, minus 1 (0 = no drift).
///
/// # Errors
/// As [`umeyama`] for either part.
pub fn scale_drift(
    x: &[Vector3<f64>],
    y: &[Vector3<f64>],
    fraction: f64,
) -> Result<f64, AlignError> {
    let n = x.len().min(y.len());
    let m = ((n as f64 * fraction.clamp(0.0, 1.0)).round() as usize).max(3);
    if n < m {
        return Err(AlignError::TooFew(n));
    }
    let first = umeyama(&x[..m], &y[..m])?;
    let last = umeyama(&x[n - m..n], &y[n - m..n])?;
    Ok(last.scale / first.scale - 1.0)
}

/// A VO path scored against the true one (pairs in time order).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PathScore {
    /// Pairs scored.
    pub frames: usize,
    /// ATE after similarity alignment, true units (metres).
    pub ate_rmse_m: f64,
    /// Length of the true path over the pairs, metres.
    pub true_length_m: f64,
    /// `ate_rmse_m / true_length_m`.
    pub ate_relative: f64,
    /// The fitted scale, metres per VO unit.
    pub scale_m_per_unit: f64,
    /// [`scale_drift`] over the first and last 30 % of the pairs.
    pub scale_drift: f64,
}

/// [`ate_rmse`] and [`scale_drift`] of `estimated` against `truth`.
///
/// # Errors
/// As [`umeyama`].
pub fn score_path(
    estimated: &[Vector3<f64>],
    truth: &[Vector3<f64>],
) -> Result<PathScore, AlignError> {
    let (sim, ate) = ate_rmse(estimated, truth)?;
    let length: f64 = truth.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    Ok(PathScore {
        frames: estimated.len(),
        ate_rmse_m: ate,
        true_length_m: length,
        ate_relative: if length > 0.0 {
            ate / length
        } else {
            f64::INFINITY
        },
        scale_m_per_unit: sim.scale,
        scale_drift: scale_drift(estimated, truth, 0.3)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A hand-made case: y = 2.5 · Rz(90°) x + (1, 2, 3). Rz(90°) maps (1,0,0) to (0,1,0);
    /// so (1,0,0) -> (1, 4.5, 3), (0,1,0) -> (-1.5, 2, 3), (0,0,1) -> (1, 2, 5.5),
    /// (0,0,0) -> (1, 2, 3).
    #[test]
    fn umeyama_recovers_a_hand_made_similarity() {
        let x = vec![
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(0.0, 0.0, 0.0),
        ];
        let y = vec![
            Vector3::new(1.0, 4.5, 3.0),
            Vector3::new(-1.5, 2.0, 3.0),
            Vector3::new(1.0, 2.0, 5.5),
            Vector3::new(1.0, 2.0, 3.0),
        ];
        let (sim, ate) = ate_rmse(&x, &y).unwrap();
        assert!((sim.scale - 2.5).abs() < 1e-12, "{}", sim.scale);
        assert!((sim.translation - Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-12);
        let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        assert!((sim.rotation.matrix() - rz.matrix()).norm() < 1e-12);
        assert!(ate < 1e-12);
        assert!(scale_drift(&x, &y, 1.0).unwrap().abs() < 1e-12);
    }

    #[test]
    fn reflection_is_not_returned_and_degenerate_input_is_refused() {
        // A mirror image of a planar set: the best *rotation* is not the mirror.
        let x = vec![
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
            Vector3::new(-1.0, 0.0, 0.0),
            Vector3::new(0.0, -2.0, 0.0),
        ];
        let y: Vec<_> = x.iter().map(|v| Vector3::new(-v.x, v.y, v.z)).collect();
        let sim = umeyama(&x, &y).unwrap();
        assert!((sim.rotation.matrix().determinant() - 1.0).abs() < 1e-9);
        let same = vec![Vector3::new(1.0, 1.0, 1.0); 4];
        assert_eq!(umeyama(&same, &y), Err(AlignError::Degenerate));
        assert_eq!(umeyama(&x[..2], &y[..2]), Err(AlignError::TooFew(2)));
    }

    #[test]
    fn scale_drift_measures_a_growing_scale() {
        // The estimate's scale shrinks 10 % from the first part to the last: the true path
        // over the last part is 1/0.9 times longer per estimated unit.
        let x: Vec<_> = (0..100)
            .map(|i| Vector3::new(i as f64, (i as f64 * 0.1).sin(), 0.0))
            .collect();
        let y: Vec<_> = x
            .iter()
            .enumerate()
            .map(|(i, v)| {
                if i < 50 {
                    *v
                } else {
                    Vector3::new(50.0 + (v.x - 50.0) / 0.9, v.y / 0.9, 0.0)
                }
            })
            .collect();
        let d = scale_drift(&x, &y, 0.3).unwrap();
        assert!((d - (1.0 / 0.9 - 1.0)).abs() < 1e-9, "{d}");
    }
}
