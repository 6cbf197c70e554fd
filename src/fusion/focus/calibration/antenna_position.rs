//! Reader antenna positions in the camera (world) frame from tape-measured distances to known
//! points, e.g. checkerboard corners on the belt (thesis Sec. 3.4.3, Eq. 3.36): the point closest,
//! in least squares, to all spheres `|Cᵢ − A|² = d(Cᵢ, A)²`.
//!
//! Two stages. A linearised closed form: subtracting the mean sphere equation removes `|A|²`
//! and leaves `2(Cᵢ − C̄)·A = |Cᵢ|² − mean|C|² − (dᵢ² − mean d²)`, solved by SVD. When the points
//! are coplanar (always, for corners of one checkerboard) that system has rank 2: it fixes A's
//! projection onto the plane, and the height above it follows from the spheres up to a mirror
//! image; `near` (any rough guess of where the antenna is, e.g. on the camera's side of the
//! belt) picks the side. Then Levenberg–Marquardt (`levenberg-marquardt` crate) on the true
//! residuals `dᵢ − |Cᵢ − A|`, whose values at the optimum are reported.

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::storage::Owned;
use nalgebra::{DMatrix, DVector, Dyn, Matrix3, Point3, Vector3, U3};

/// Coordinates beyond this (m) are treated as corrupt input.
pub const MAX_COORDINATE_M: f64 = 1.0e4;

/// A located antenna.
#[derive(Debug, Clone, PartialEq)]
pub struct AntennaFit {
    /// The antenna's position, in the frame of the points.
    pub position: Point3<f64>,
    /// `dᵢ − |Cᵢ − A|` per point, m (positive: the tape said farther than the fit).
    pub residuals_m: Vec<f64>,
    /// RMS of the residuals, m.
    pub rms_m: f64,
    /// Whether the points were coplanar (height from the mirror choice, see the module doc).
    pub coplanar: bool,
}

/// Why an antenna could not be located.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LocateError {
    /// `points` and `distances_m` differ in length.
    #[error("{points} points but {distances} distances")]
    LengthMismatch {
        /// Number of points.
        points: usize,
        /// Number of distances.
        distances: usize,
    },
    /// Fewer than three points (coplanar) or four (general) cannot fix a position.
    #[error("{0} points are too few (need at least 3)")]
    TooFewPoints(usize),
    /// A value is non-finite, a distance is negative, or a coordinate is absurd.
    #[error("point {0}: non-finite or out-of-range coordinate or distance")]
    InvalidInput(usize),
    /// The points are (nearly) collinear or coincident: the position is not determined.
    #[error("the points are collinear or coincident: the antenna position is not determined")]
    Degenerate,
    /// The optimiser returned a non-finite result.
    #[error("the least-squares refinement diverged")]
    Diverged,
}

/// Eq. 3.36: the antenna position closest to all spheres centred at `points` with radii
/// `distances_m` (module doc). `near` chooses between mirror solutions for coplanar points.
///
/// # Errors
/// [`LocateError`]: mismatched lengths, fewer than 3 points, invalid values, a degenerate
/// (collinear) point set, or a diverged refinement.
pub fn locate_antenna(
    points: &[Point3<f64>],
    distances_m: &[f64],
    near: Point3<f64>,
) -> Result<AntennaFit, LocateError> {
    if points.len() != distances_m.len() {
        return Err(LocateError::LengthMismatch {
            points: points.len(),
            distances: distances_m.len(),
        });
    }
    let n = points.len();
    if n < 3 {
        return Err(LocateError::TooFewPoints(n));
    }
    for (i, (p, &d)) in points.iter().zip(distances_m).enumerate() {
        let ok = p
            .iter()
            .all(|c| c.is_finite() && c.abs() <= MAX_COORDINATE_M)
            && d.is_finite()
            && (0.0..=MAX_COORDINATE_M).contains(&d);
        if !ok {
            return Err(LocateError::InvalidInput(i));
        }
    }
    if !near.iter().all(|c| c.is_finite()) {
        return Err(LocateError::InvalidInput(n));
    }
    let (start, coplanar) = linear_start(points, distances_m, &near)?;
    let problem = Spheres {
        points: points.to_vec(),
        distances: distances_m.to_vec(),
        x: start.coords,
    };
    let (solved, _report) = LevenbergMarquardt::new().minimize(problem);
    let position = Point3::from(solved.x);
    if !position.iter().all(|c| c.is_finite()) {
        return Err(LocateError::Diverged);
    }
    let residuals_m: Vec<f64> = points
        .iter()
        .zip(distances_m)
        .map(|(p, &d)| d - (p - position).norm())
        .collect();
    let rms_m = (residuals_m.iter().map(|r| r * r).sum::<f64>() / n as f64).sqrt();
    Ok(AntennaFit {
        position,
        residuals_m,
        rms_m,
        coplanar,
    })
}

/// The linearised solution (module doc) and whether the points were coplanar.
fn linear_start(
    points: &[Point3<f64>],
    d: &[f64],
    near: &Point3<f64>,
) -> Result<(Point3<f64>, bool), LocateError> {
    let n = points.len();
    let nf = n as f64;
    let mean = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / nf;
    let mean_sq = points.iter().map(|p| p.coords.norm_squared()).sum::<f64>() / nf;
    let mean_d2 = d.iter().map(|x| x * x).sum::<f64>() / nf;
    let mut m = DMatrix::<f64>::zeros(n, 3);
    let mut rhs = DVector::<f64>::zeros(n);
    for (i, (p, &di)) in points.iter().zip(d).enumerate() {
        let row = 2.0 * (p.coords - mean);
        m.set_row(i, &row.transpose());
        rhs[i] = p.coords.norm_squared() - mean_sq - (di * di - mean_d2);
    }
    let svd = m.clone().svd(true, true);
    let s = &svd.singular_values;
    let smax = s.max();
    if smax.is_nan() || smax <= 1e-9 {
        return Err(LocateError::Degenerate);
    }
    let rank = s.iter().filter(|&&v| v > 1e-6 * smax).count();
    if rank < 2 {
        return Err(LocateError::Degenerate);
    }
    let v_t = svd.v_t.as_ref().ok_or(LocateError::Degenerate)?;
    let u = svd.u.as_ref().ok_or(LocateError::Degenerate)?;
    // Least-squares solution restricted to the well-determined directions.
    let mut x = Vector3::zeros();
    let mut null = None;
    for k in 0..3 {
        let vk: Vector3<f64> = v_t.row(k).transpose().fixed_rows::<3>(0).into();
        if s[k] > 1e-6 * smax {
            let coef = u.column(k).dot(&rhs) / s[k];
            x += coef * vk;
        } else {
            null = Some(vk);
        }
    }
    let Some(normal) = null else {
        // Full rank; a tiny third singular value still leaves the height ill-defined, so use
        // the mirror choice too if the points are nearly coplanar (ratio below 1e-3).
        if s.min() < 1e-3 * smax {
            let normal = smallest_direction(&m);
            return Ok((lift(points, d, x, normal, near), true));
        }
        return Ok((Point3::from(x), false));
    };
    Ok((lift(points, d, x, normal, near), true))
}

fn smallest_direction(m: &DMatrix<f64>) -> Vector3<f64> {
    let mtm: Matrix3<f64> = (m.transpose() * m).fixed_view::<3, 3>(0, 0).into();
    let eig = mtm.symmetric_eigen();
    let imin = eig.eigenvalues.imin();
    eig.eigenvectors.column(imin).into()
}

/// Moves the in-plane solution `x` along `normal` to the height the spheres imply, on the side
/// of `near`.
fn lift(
    points: &[Point3<f64>],
    d: &[f64],
    x: Vector3<f64>,
    normal: Vector3<f64>,
    near: &Point3<f64>,
) -> Point3<f64> {
    let nrm = normal.normalize();
    // Project x onto the points' plane first (x may have an out-of-plane part from noise).
    let mean = points.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / points.len() as f64;
    let x_plane = x - nrm * nrm.dot(&(x - mean));
    let h2 = points
        .iter()
        .zip(d)
        .map(|(p, &di)| di * di - (p.coords - x_plane).norm_squared())
        .sum::<f64>()
        / points.len() as f64;
    let h = h2.max(0.0).sqrt();
    let side = if nrm.dot(&(near.coords - x_plane)) >= 0.0 {
        1.0
    } else {
        -1.0
    };
    Point3::from(x_plane + side * h * nrm)
}

struct Spheres {
    points: Vec<Point3<f64>>,
    distances: Vec<f64>,
    x: Vector3<f64>,
}

impl LeastSquaresProblem<f64, Dyn, U3> for Spheres {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, U3>;
    type ParameterStorage = Owned<f64, U3>;

    fn set_params(&mut self, x: &Vector3<f64>) {
        self.x = *x;
    }

    fn params(&self) -> Vector3<f64> {
        self.x
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        Some(DVector::from_iterator(
            self.points.len(),
            self.points
                .iter()
                .zip(&self.distances)
                .map(|(p, &d)| (self.x - p.coords).norm() - d),
        ))
    }

    fn jacobian(&self) -> Option<nalgebra::OMatrix<f64, Dyn, U3>> {
        let mut j = nalgebra::OMatrix::<f64, Dyn, U3>::zeros(self.points.len());
        for (i, p) in self.points.iter().enumerate() {
            let v = self.x - p.coords;
            let r = v.norm();
            // At the centre of a sphere the gradient is undefined; any unit vector is a valid
            // subgradient, and LM moves off it.
            let g = if r > 1e-12 { v / r } else { Vector3::z() };
            j.set_row(i, &g.transpose());
        }
        Some(j)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    /// A 7×5 checkerboard with 9 cm squares on the belt plane z = 0 (camera frame rotated so
    /// the belt is a plane; which frame does not matter to Eq. 3.36).
    fn corners() -> Vec<Point3<f64>> {
        let mut v = Vec::new();
        for i in 0..7 {
            for j in 0..5 {
                v.push(Point3::new(
                    -0.27 + 0.09 * i as f64,
                    -0.18 + 0.09 * j as f64,
                    0.0,
                ));
            }
        }
        v
    }

    #[test]
    fn exact_distances_give_the_antenna_and_zero_residuals() {
        let a = Point3::new(0.175, -0.05, 1.8);
        let pts = corners();
        let d: Vec<f64> = pts.iter().map(|p| (p - a).norm()).collect();
        let fit = locate_antenna(&pts, &d, Point3::new(0.0, 0.0, 1.0)).unwrap();
        assert!(fit.coplanar);
        assert!((fit.position - a).norm() < 1e-7, "{:?}", fit.position);
        assert!(fit.rms_m < 1e-8);
        // The mirror image below the belt, when the hint says so.
        let fit = locate_antenna(&pts, &d, Point3::new(0.0, 0.0, -1.0)).unwrap();
        assert!((fit.position - Point3::new(a.x, a.y, -a.z)).norm() < 1e-7);
    }

    #[test]
    fn non_coplanar_points_need_no_hint() {
        let a = Point3::new(-0.3, 0.4, 1.2);
        let pts = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(1.0, 0.0, 0.1),
            Point3::new(0.0, 1.0, 0.3),
            Point3::new(0.5, 0.5, 0.9),
            Point3::new(0.2, -0.4, 0.5),
        ];
        let d: Vec<f64> = pts.iter().map(|p| (p - a).norm()).collect();
        let fit = locate_antenna(&pts, &d, Point3::origin()).unwrap();
        assert!(!fit.coplanar);
        assert!((fit.position - a).norm() < 1e-8);
    }

    #[test]
    fn tape_noise_stays_within_its_propagated_uncertainty() {
        // σ = 5 mm per tape measurement. The expected error is σ²(JᵀJ)⁻¹ at the truth: assert
        // each axis within 4σ of it, over 20 seeds (an independent route to the tolerance).
        let a = Point3::new(0.175, -0.05, 1.8);
        let pts = corners();
        let sigma = 0.005;
        let mut jtj = Matrix3::zeros();
        for p in &pts {
            let g = (a - p).normalize();
            jtj += g * g.transpose();
        }
        let cov = jtj.try_inverse().unwrap() * sigma * sigma;
        let noise = Normal::new(0.0, sigma).unwrap();
        for seed in 0..20 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let d: Vec<f64> = pts
                .iter()
                .map(|p| (p - a).norm() + noise.sample(&mut rng))
                .collect();
            let fit = locate_antenna(&pts, &d, Point3::new(0.0, 0.0, 1.0)).unwrap();
            let err = fit.position - a;
            for k in 0..3 {
                let sd = cov[(k, k)].sqrt();
                assert!(
                    err[k].abs() < 4.0 * sd,
                    "seed {seed} axis {k}: {} vs σ {sd}",
                    err[k]
                );
            }
            // The residuals are the tape noise: RMS ≈ σ.
            assert!(
                fit.rms_m > 0.3 * sigma && fit.rms_m < 1.6 * sigma,
                "{}",
                fit.rms_m
            );
            assert_eq!(fit.residuals_m.len(), pts.len());
        }
    }

    #[test]
    fn degenerate_and_invalid_inputs_are_errors() {
        let o = Point3::origin();
        let line: Vec<Point3<f64>> = (0..5)
            .map(|i| Point3::new(i as f64 * 0.1, 0.0, 0.0))
            .collect();
        assert_eq!(
            locate_antenna(&line, &[1.0; 5], o),
            Err(LocateError::Degenerate)
        );
        let same = vec![Point3::new(0.1, 0.2, 0.3); 4];
        assert_eq!(
            locate_antenna(&same, &[1.0; 4], o),
            Err(LocateError::Degenerate)
        );
        assert_eq!(
            locate_antenna(&line[..2], &[1.0; 2], o),
            Err(LocateError::TooFewPoints(2))
        );
        assert!(matches!(
            locate_antenna(&line, &[1.0; 4], o),
            Err(LocateError::LengthMismatch { .. })
        ));
        let mut d = [1.0; 5];
        d[3] = f64::NAN;
        assert_eq!(
            locate_antenna(&line, &d, o),
            Err(LocateError::InvalidInput(3))
        );
        d[3] = -1.0;
        assert_eq!(
            locate_antenna(&line, &d, o),
            Err(LocateError::InvalidInput(3))
        );
    }

    #[test]
    fn an_antenna_on_the_plane_is_found_with_height_zero() {
        // The point-at-a-sphere-centre case for the Jacobian: the antenna sits on a corner.
        let pts = corners();
        let a = pts[17];
        let d: Vec<f64> = pts.iter().map(|p| (p - a).norm()).collect();
        let fit = locate_antenna(&pts, &d, Point3::new(0.0, 0.0, 1.0)).unwrap();
        assert!((fit.position - a).norm() < 1e-5, "{:?}", fit.position);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn no_nan_for_finite_inputs(
            pts in proptest::collection::vec((-1e4f64..1e4, -1e4f64..1e4, prop_oneof![Just(0.0), -1e4f64..1e4]), 0..8),
            d in proptest::collection::vec(prop_oneof![Just(0.0), 0.0f64..1e4], 0..8),
            near in (-10.0f64..10.0, -10.0f64..10.0, -10.0f64..10.0),
        ) {
            let pts: Vec<Point3<f64>> = pts.iter().map(|&(x, y, z)| Point3::new(x, y, z)).collect();
            let n = pts.len().min(d.len());
            if let Ok(fit) = locate_antenna(&pts[..n], &d[..n], Point3::new(near.0, near.1, near.2)) {
                prop_assert!(fit.position.iter().all(|c| c.is_finite()));
                prop_assert!(fit.residuals_m.iter().all(|r| r.is_finite()) && fit.rms_m.is_finite());
            }
        }
    }
}
