//! The geometry of monocular VO as plain functions: poses (world-to-camera, x_c = R x_w + t,
//! OpenCV's and the bundle adjuster's convention), pinhole projection, linear (DLT)
//! triangulation with its parallax and reprojection checks, and the two-view initialisation
//! (essential matrix by RANSAC, `recoverPose`, triangulation; thesis Sec. 4.2: ORB-SLAM2's
//! monocular initialisation, relative pose up to one unknown scale).

use nalgebra::{Matrix3, Matrix4, Rotation3, UnitQuaternion, Vector3};
use opencv::calib3d;
use opencv::core::{self, Mat, Point2d, Vector as CvVector};
use opencv::prelude::*;

/// A rigid transform world -> camera: x_c = R x_w + t.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// R, world to camera.
    pub r: Rotation3<f64>,
    /// t: the world origin in the camera frame.
    pub t: Vector3<f64>,
}

impl Pose {
    /// The identity (camera at the world origin, axes aligned).
    pub fn identity() -> Self {
        Self {
            r: Rotation3::identity(),
            t: Vector3::zeros(),
        }
    }

    /// From a camera-to-world rotation and the camera centre in the world.
    pub fn from_camera_to_world(r_wc: &Rotation3<f64>, centre: &Vector3<f64>) -> Self {
        let r = r_wc.inverse();
        Self {
            r,
            t: -(r * centre),
        }
    }

    /// A point of the world in the camera frame.
    pub fn transform(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.r * x + self.t
    }

    /// The camera centre in the world: C = -R^T t.
    pub fn centre(&self) -> Vector3<f64> {
        -(self.r.inverse() * self.t)
    }

    /// The camera-to-world rotation R^T.
    pub fn camera_to_world(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_rotation_matrix(&self.r.inverse())
    }

    /// `self` after `other`: x -> self(other(x)).
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            r: self.r * other.r,
            t: self.r * other.t + self.t,
        }
    }

    /// The inverse transform.
    pub fn inverse(&self) -> Pose {
        let ri = self.r.inverse();
        Pose {
            r: ri,
            t: -(ri * self.t),
        }
    }

    /// Whether every entry is finite.
    pub fn is_finite(&self) -> bool {
        self.r.matrix().iter().all(|v| v.is_finite()) && self.t.iter().all(|v| v.is_finite())
    }
}

/// A pinhole camera (ideal, undistorted pixels).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
}

impl Pinhole {
    /// The camera matrix K.
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Pixel of a camera-frame point, `None` behind or on the camera plane.
    pub fn project(&self, xc: &Vector3<f64>) -> Option<[f64; 2]> {
        if xc.z.is_nan() || xc.z <= 1e-9 {
            return None;
        }
        Some([
            self.fx * xc.x / xc.z + self.cx,
            self.fy * xc.y / xc.z + self.cy,
        ])
    }

    /// Normalised image coordinates of a pixel (z = 1 ray).
    pub fn normalise(&self, p: &[f64; 2]) -> Vector3<f64> {
        Vector3::new((p[0] - self.cx) / self.fx, (p[1] - self.cy) / self.fy, 1.0)
    }
}

/// Linear triangulation (DLT, Hartley & Zisserman Sec. 12.2) of one point seen at normalised
/// coordinates `x1` by camera `p1` and `x2` by `p2`; `None` if the solution is at infinity or
/// not finite.
pub fn triangulate(
    p1: &Pose,
    x1: &Vector3<f64>,
    p2: &Pose,
    x2: &Vector3<f64>,
) -> Option<Vector3<f64>> {
    let rows = |p: &Pose, x: &Vector3<f64>| {
        let r = p.r.matrix();
        let m = |i: usize| [r[(i, 0)], r[(i, 1)], r[(i, 2)], p.t[i]];
        let (m0, m1, m2) = (m(0), m(1), m(2));
        let a = [
            x.x * m2[0] - m0[0],
            x.x * m2[1] - m0[1],
            x.x * m2[2] - m0[2],
            x.x * m2[3] - m0[3],
        ];
        let b = [
            x.y * m2[0] - m1[0],
            x.y * m2[1] - m1[1],
            x.y * m2[2] - m1[2],
            x.y * m2[3] - m1[3],
        ];
        (a, b)
    };
    let (a0, a1) = rows(p1, x1);
    let (b0, b1) = rows(p2, x2);
    let a = Matrix4::from_row_slice(&[
        a0[0], a0[1], a0[2], a0[3], a1[0], a1[1], a1[2], a1[3], b0[0], b0[1], b0[2], b0[3], b1[0],
        b1[1], b1[2], b1[3],
    ]);
    let svd = a.svd(false, true);
    let v_t = svd.v_t?;
    // Smallest singular value's right vector.
    let (imin, _) = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let h = v_t.row(imin);
    if h[3].abs() < 1e-12 {
        return None;
    }
    let x = Vector3::new(h[0] / h[3], h[1] / h[3], h[2] / h[3]);
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// Cosine of the parallax angle at `x` between the rays to camera centres `c1` and `c2`.
pub fn parallax_cos(x: &Vector3<f64>, c1: &Vector3<f64>, c2: &Vector3<f64>) -> f64 {
    let (a, b) = (x - c1, x - c2);
    let n = a.norm() * b.norm();
    if n > 0.0 {
        a.dot(&b) / n
    } else {
        1.0
    }
}

/// Squared reprojection error (pixels²) of world point `x` seen at `pixel` by `pose`;
/// `None` behind the camera.
pub fn reprojection_sq(
    cam: &Pinhole,
    pose: &Pose,
    x: &Vector3<f64>,
    pixel: &[f64; 2],
) -> Option<f64> {
    let p = cam.project(&pose.transform(x))?;
    Some((p[0] - pixel[0]).powi(2) + (p[1] - pixel[1]).powi(2))
}

/// A triangulated point that passes [`check_point`]: in front of both cameras, reprojected
/// within `max_sq` pixels² in both, and parallax at least `max_parallax_cos`'s angle (a
/// cosine *below* it).
#[allow(clippy::too_many_arguments)]
pub fn check_point(
    cam: &Pinhole,
    p1: &Pose,
    px1: &[f64; 2],
    p2: &Pose,
    px2: &[f64; 2],
    max_sq: f64,
    max_parallax_cos: f64,
) -> Option<Vector3<f64>> {
    let x = triangulate(p1, &cam.normalise(px1), p2, &cam.normalise(px2))?;
    if parallax_cos(&x, &p1.centre(), &p2.centre()) > max_parallax_cos {
        return None;
    }
    if reprojection_sq(cam, p1, &x, px1)? > max_sq || reprojection_sq(cam, p2, &x, px2)? > max_sq {
        return None;
    }
    Some(x)
}

/// Why two views did not initialise a map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum InitFailure {
    /// Too few matches to try.
    #[error("{found} matches, {needed} needed")]
    TooFewMatches {
        /// Matches found.
        found: usize,
        /// Needed.
        needed: usize,
    },
    /// RANSAC found no essential matrix, or too few inliers to it.
    #[error("essential matrix: {inliers} inliers, {needed} needed")]
    NoEssential {
        /// Inliers.
        inliers: usize,
        /// Needed.
        needed: usize,
    },
    /// Too few points triangulate with enough parallax: the motion is (nearly) a pure rotation
    /// or too small.
    #[error("{points} points with parallax, {needed} needed (pure rotation or too little motion)")]
    LowParallax {
        /// Points that passed.
        points: usize,
        /// Needed.
        needed: usize,
    },
    /// An OpenCV call failed or gave non-finite numbers.
    #[error("OpenCV failed in the two-view initialisation")]
    Numerical,
}

/// Settings of [`initialise_two_view`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InitConfig {
    /// Fewest matches to try.
    pub min_matches: usize,
    /// RANSAC threshold, pixels.
    pub ransac_px: f64,
    /// Fewest triangulated points with parallax.
    pub min_points: usize,
    /// Smallest parallax, degrees (ORB-SLAM2: 1°).
    pub min_parallax_deg: f64,
    /// Largest reprojection error, pixels (ORB-SLAM2: sqrt(5.991 · σ²)).
    pub max_reproj_px: f64,
}

impl Default for InitConfig {
    fn default() -> Self {
        Self {
            min_matches: 100,
            ransac_px: 1.0,
            min_points: 60,
            min_parallax_deg: 1.0,
            max_reproj_px: 2.0,
        }
    }
}

/// The result of a two-view initialisation: the second camera's pose with the first at the
/// identity and the baseline |t| = 1 (the run's VO unit), and the points, one per match
/// (`None` for rejected ones).
#[derive(Debug, Clone)]
pub struct TwoView {
    /// Second camera, world (= first camera) to camera.
    pub pose2: Pose,
    /// Triangulated points in the first camera's frame.
    pub points: Vec<Option<Vector3<f64>>>,
}

/// Two-view initialisation from matched ideal pixels `px1[i]` <-> `px2[i]`: the essential
/// matrix by RANSAC (`findEssentialMat`, Nistér's five-point), `recoverPose` (the cheirality
/// test picks one of its four decompositions: x_2 = R x_1 + t), then [`check_point`] on every
/// RANSAC inlier.
///
/// # Errors
/// [`InitFailure`] saying why.
pub fn initialise_two_view(
    cam: &Pinhole,
    px1: &[[f64; 2]],
    px2: &[[f64; 2]],
    config: &InitConfig,
) -> Result<TwoView, InitFailure> {
    let n = px1.len().min(px2.len());
    if n < config.min_matches.max(5) {
        return Err(InitFailure::TooFewMatches {
            found: n,
            needed: config.min_matches.max(5),
        });
    }
    let to_cv = |p: &[[f64; 2]]| {
        p[..n]
            .iter()
            .map(|q| Point2d::new(q[0], q[1]))
            .collect::<CvVector<Point2d>>()
    };
    let (a, b) = (to_cv(px1), to_cv(px2));
    let k = cam.matrix();
    let kk = Mat::from_slice_2d(&[
        [k[(0, 0)], k[(0, 1)], k[(0, 2)]],
        [k[(1, 0)], k[(1, 1)], k[(1, 2)]],
        [k[(2, 0)], k[(2, 1)], k[(2, 2)]],
    ])
    .map_err(|_| InitFailure::Numerical)?;
    let mut mask = Mat::default();
    let e = calib3d::find_essential_mat(
        &a,
        &b,
        &kk,
        calib3d::RANSAC,
        0.999,
        config.ransac_px,
        1000,
        &mut mask,
    )
    .map_err(|_| InitFailure::Numerical)?;
    // findEssentialMat may return several 3x3 solutions stacked; take the first.
    if e.rows() < 3 || e.cols() != 3 {
        return Err(InitFailure::NoEssential {
            inliers: 0,
            needed: config.min_points,
        });
    }
    let e = Mat::roi(&e, core::Rect::new(0, 0, 3, 3))
        .and_then(|m| m.try_clone())
        .map_err(|_| InitFailure::Numerical)?;
    let inliers_before = core::count_non_zero(&mask).map_err(|_| InitFailure::Numerical)? as usize;
    if inliers_before < config.min_points {
        return Err(InitFailure::NoEssential {
            inliers: inliers_before,
            needed: config.min_points,
        });
    }
    let (mut r, mut t) = (Mat::default(), Mat::default());
    calib3d::recover_pose_estimated(&e, &a, &b, &kk, &mut r, &mut t, &mut mask)
        .map_err(|_| InitFailure::Numerical)?;
    let get = |m: &Mat, i: i32, j: i32| {
        m.at_2d::<f64>(i, j)
            .copied()
            .map_err(|_| InitFailure::Numerical)
    };
    let mut rm = Matrix3::zeros();
    for i in 0..3 {
        for j in 0..3 {
            rm[(i, j)] = get(&r, i as i32, j as i32)?;
        }
    }
    let tv = Vector3::new(get(&t, 0, 0)?, get(&t, 1, 0)?, get(&t, 2, 0)?);
    if !(rm.iter().all(|v| v.is_finite()) && tv.iter().all(|v| v.is_finite())) || tv.norm() < 1e-9 {
        return Err(InitFailure::Numerical);
    }
    let pose2 = Pose {
        r: Rotation3::from_matrix(&rm),
        t: tv / tv.norm(),
    };
    let pose1 = Pose::identity();
    let mask_bytes = mask.data_bytes().map_err(|_| InitFailure::Numerical)?;
    let max_sq = config.max_reproj_px.powi(2);
    let max_cos = config.min_parallax_deg.to_radians().cos();
    let mut points = vec![None; n];
    let mut good = 0;
    for i in 0..n {
        if mask_bytes.get(i).copied().unwrap_or(0) == 0 {
            continue;
        }
        if let Some(x) = check_point(cam, &pose1, &px1[i], &pose2, &px2[i], max_sq, max_cos) {
            points[i] = Some(x);
            good += 1;
        }
    }
    if good < config.min_points {
        return Err(InitFailure::LowParallax {
            points: good,
            needed: config.min_points,
        });
    }
    Ok(TwoView { pose2, points })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn cam() -> Pinhole {
        Pinhole {
            fx: 530.0,
            fy: 530.0,
            cx: 480.0,
            cy: 270.0,
        }
    }

    /// Random points 1.5-3 m in front of a camera at the origin looking along +z.
    fn scene(n: usize, seed: u64) -> Vec<Vector3<f64>> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let z = rng.gen_range(1.5..3.0);
                Vector3::new(
                    rng.gen_range(-0.8..0.8) * z,
                    rng.gen_range(-0.45..0.45) * z,
                    z,
                )
            })
            .collect()
    }

    #[test]
    fn pose_centre_and_inverse_agree() {
        let r_wc = Rotation3::from_euler_angles(0.1, -0.3, 0.7);
        let c = Vector3::new(1.0, -2.0, 0.5);
        let p = Pose::from_camera_to_world(&r_wc, &c);
        assert!((p.centre() - c).norm() < 1e-12);
        assert!(
            p.transform(&c).norm() < 1e-12,
            "the centre is the camera origin"
        );
        let id = p.compose(&p.inverse());
        assert!((id.r.matrix() - Matrix3::identity()).norm() < 1e-12 && id.t.norm() < 1e-12);
        let q = p.camera_to_world();
        assert!((q.to_rotation_matrix().matrix() - r_wc.matrix()).norm() < 1e-12);
    }

    #[test]
    fn triangulation_recovers_a_known_point() {
        let x = Vector3::new(0.3, -0.2, 2.5);
        let p1 = Pose::identity();
        let p2 = Pose::from_camera_to_world(
            &Rotation3::from_euler_angles(0.0, 0.05, 0.0),
            &Vector3::new(0.4, 0.0, 0.0),
        );
        let c = cam();
        let px1 = c.project(&p1.transform(&x)).unwrap();
        let px2 = c.project(&p2.transform(&x)).unwrap();
        let y = triangulate(&p1, &c.normalise(&px1), &p2, &c.normalise(&px2)).unwrap();
        assert!((x - y).norm() < 1e-9, "{y}");
        // Parallax: baseline 0.4 m at 2.5 m is about 9 degrees.
        let ang = parallax_cos(&x, &p1.centre(), &p2.centre())
            .acos()
            .to_degrees();
        assert!((ang - 9.2).abs() < 0.5, "{ang}");
    }

    /// The pose chain of the initialisation against a known motion: the second camera moved
    /// 0.3 m to its right (+x of camera 1) and 0.1 m forward, turned 3° about its y axis.
    /// recoverPose's (R, t) is world(=camera 1)-to-camera-2, t a unit vector: the recovered
    /// centre must be the true centre divided by the true baseline, the camera-to-world
    /// rotation the true one, and the triangulated points the true ones over the baseline.
    #[test]
    fn two_view_initialisation_recovers_pose_up_to_scale() {
        let c = cam();
        let r_wc = Rotation3::from_euler_angles(0.0, 3f64.to_radians(), 0.0);
        let centre = Vector3::new(0.3, 0.0, 0.1);
        let baseline = centre.norm();
        let p2 = Pose::from_camera_to_world(&r_wc, &centre);
        let pts = scene(300, 7);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(8);
        let (mut a, mut b, mut truth) = (Vec::new(), Vec::new(), Vec::new());
        for x in &pts {
            let (Some(u), Some(v)) = (c.project(x), c.project(&p2.transform(x))) else {
                continue;
            };
            let jitter = |p: [f64; 2], rng: &mut rand_chacha::ChaCha8Rng| {
                [
                    p[0] + rng.gen_range(-0.3..0.3),
                    p[1] + rng.gen_range(-0.3..0.3),
                ]
            };
            a.push(jitter(u, &mut rng));
            b.push(jitter(v, &mut rng));
            truth.push(*x);
        }
        let tv = initialise_two_view(&c, &a, &b, &InitConfig::default()).unwrap();
        let got_c = tv.pose2.centre();
        assert!(
            (got_c - centre / baseline).norm() < 0.02,
            "centre {got_c} vs {}",
            centre / baseline
        );
        let q = tv.pose2.camera_to_world();
        let ang = q.angle_to(&UnitQuaternion::from_rotation_matrix(&r_wc));
        assert!(ang < 0.2f64.to_radians(), "rotation off by {ang} rad");
        let mut n = 0;
        for (p, x) in tv.points.iter().zip(&truth) {
            if let Some(p) = p {
                assert!(
                    (p - x / baseline).norm() < 0.05 * (x.norm() / baseline),
                    "{p} vs {}",
                    x / baseline
                );
                n += 1;
            }
        }
        assert!(n > 200, "{n} points");
    }

    #[test]
    fn pure_rotation_fails_with_low_parallax() {
        let c = cam();
        let r_wc = Rotation3::from_euler_angles(0.0, 5f64.to_radians(), 0.0);
        let p2 = Pose::from_camera_to_world(&r_wc, &Vector3::zeros());
        let pts = scene(300, 9);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for x in &pts {
            if let (Some(u), Some(v)) = (c.project(x), c.project(&p2.transform(x))) {
                a.push(u);
                b.push(v);
            }
        }
        match initialise_two_view(&c, &a, &b, &InitConfig::default()) {
            Err(
                InitFailure::LowParallax { .. }
                | InitFailure::NoEssential { .. }
                | InitFailure::Numerical,
            ) => {}
            other => panic!("pure rotation initialised: {:?}", other.map(|t| t.pose2)),
        }
        // Too few matches.
        assert!(matches!(
            initialise_two_view(&c, &a[..10], &b[..10], &InitConfig::default()),
            Err(InitFailure::TooFewMatches { found: 10, .. })
        ));
    }
}
