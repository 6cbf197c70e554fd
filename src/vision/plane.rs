//! Pixel -> world on the belt plane (thesis Sec. 3.4.2: "each pixel in the 2D ROI image can be
//! transformed into the 3D world coordinate in the camera-centered coordinate system. In
//! particular, we specify the centroid of each object proposal as its location").
//!
//! The camera is the pinhole with Brown-Conrady distortion that OpenCV's `calibrateCamera`
//! estimates ([`CameraIntrinsics`]); the belt plane is the pose of a checkerboard lying on it
//! ([`PlanePose`], from `solvePnP`: plane frame -> camera frame, X_c = R X_p + t, the board's
//! corners at z_p = 0). A pixel u is mapped by
//!
//! 1. undistortion: (x, y) = the normalised image point whose distorted projection is u
//!    (OpenCV `undistortPointsIter`, iterated to 1e-12), so the ray is d = (x, y, 1) in the
//!    camera frame;
//! 2. the plane lifted to the object's height: objects are seen by their top, `height_m` above
//!    the belt, on the camera's side of it. With n = R e_z (the plane normal in the camera
//!    frame) and σ = the side of the plane the camera is on (the sign of the z_p of the camera
//!    centre −Rᵀt), the lifted plane is n · X = n · (t + σ h n);
//! 3. intersection: X_c = s d with s = n · (t + σ h n) / (n · d), which must be positive (in
//!    front of the camera) and finite (the ray not parallel to the plane); then
//!    X_p = Rᵀ (X_c − t).
//!
//! Step 1 calls OpenCV; steps 2-3 are plain functions over nalgebra ([`ray_to_plane`]).

use nalgebra::{Matrix3, Rotation3, Vector3};
use opencv::core::{self, Mat, Point2d, TermCriteria, Vector as CvVector};
use opencv::prelude::*;

/// Largest image side accepted, pixels.
pub const MAX_IMAGE_SIDE: u32 = 16384;

/// Camera intrinsics and distortion, OpenCV conventions (pixels; x right, y down, z forward),
/// for one image size.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraIntrinsics {
    /// Image width the calibration holds for, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Distortion (k1, k2, p1, p2, k3), OpenCV's order.
    pub distortion: [f64; 5],
}

/// The pose of a plane relative to the camera: X_c = R X_p + t.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanePose {
    /// R, plane frame -> camera frame, rows.
    pub rotation: [[f64; 3]; 3],
    /// t: the plane frame's origin in the camera frame, metres.
    pub translation_m: [f64; 3],
}

/// A pixel mapped onto the (lifted) plane.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PlanePoint {
    /// The point in the camera frame (the thesis' camera-centred world), metres.
    pub camera_m: [f64; 3],
    /// The same point in the plane frame, metres (z_p = ±height: the lifted plane).
    pub plane_m: [f64; 3],
}

/// Why a pixel could not be mapped, or the camera or plane is unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeometryError {
    /// An intrinsics field is out of range.
    #[error("camera intrinsics: {field} = {value}: {problem}")]
    Intrinsics {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What is wrong.
        problem: &'static str,
    },
    /// The plane pose is unusable.
    #[error("plane pose: {0}")]
    Pose(&'static str),
    /// A height that is not finite.
    #[error("object height {0} m is not finite")]
    Height(f64),
    /// A pixel that is not finite.
    #[error("pixel ({u}, {v}) is not finite")]
    Pixel {
        /// u.
        u: f64,
        /// v.
        v: f64,
    },
    /// The ray through the pixel does not meet the plane in front of the camera.
    #[error("pixel ({u:.2}, {v:.2}): its ray {reason}")]
    NoIntersection {
        /// u.
        u: f64,
        /// v.
        v: f64,
        /// Parallel to the plane, or meeting it behind the camera.
        reason: &'static str,
    },
    /// OpenCV's undistortion failed.
    #[error("OpenCV {op} failed: {message}")]
    OpenCv {
        /// Which operation.
        op: &'static str,
        /// OpenCV's message.
        message: String,
    },
}

impl CameraIntrinsics {
    /// Checks every field; the first problem found.
    ///
    /// # Errors
    /// [`GeometryError::Intrinsics`] naming the field.
    pub fn validate(&self) -> Result<(), GeometryError> {
        let bad = |field, value: f64, problem| {
            Err(GeometryError::Intrinsics {
                field,
                value,
                problem,
            })
        };
        for (field, v) in [("width", self.width), ("height", self.height)] {
            if v == 0 || v > MAX_IMAGE_SIDE {
                return bad(field, f64::from(v), "must be in 1..=16384");
            }
        }
        for (field, v) in [("fx", self.fx), ("fy", self.fy)] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, v, "must be finite and positive");
            }
        }
        for (field, v) in [("cx", self.cx), ("cy", self.cy)] {
            if !v.is_finite() {
                return bad(field, v, "must be finite");
            }
        }
        for (i, v) in self.distortion.iter().enumerate() {
            if !v.is_finite() {
                let field = ["k1", "k2", "p1", "p2", "k3"][i.min(4)];
                return bad(field, *v, "must be finite");
            }
        }
        Ok(())
    }

    /// The 3x3 camera matrix K as an OpenCV `CV_64F` Mat.
    ///
    /// # Errors
    /// OpenCV's, if it cannot allocate.
    pub fn camera_matrix(&self) -> opencv::Result<Mat> {
        Mat::from_slice_2d(&[
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ])
    }

    /// The distortion coefficients as a 1x5 `CV_64F` Mat.
    ///
    /// # Errors
    /// OpenCV's, if it cannot allocate.
    pub fn distortion_mat(&self) -> opencv::Result<Mat> {
        Mat::from_slice(&self.distortion).and_then(|m| m.try_clone())
    }
}

impl PlanePose {
    /// R and t as nalgebra values, R re-orthonormalised; checks that R is a rotation (to 1e-6)
    /// and t finite.
    ///
    /// # Errors
    /// [`GeometryError::Pose`].
    pub fn rt(&self) -> Result<(Rotation3<f64>, Vector3<f64>), GeometryError> {
        let r = &self.rotation;
        let m = Matrix3::new(
            r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
        );
        if !m.iter().all(|v| v.is_finite()) {
            return Err(GeometryError::Pose("rotation is not finite"));
        }
        if (m.transpose() * m - Matrix3::identity()).abs().max() > 1e-6
            || (m.determinant() - 1.0).abs() > 1e-6
        {
            return Err(GeometryError::Pose("rotation is not a rotation matrix"));
        }
        let t = Vector3::from(self.translation_m);
        if !t.iter().all(|v| v.is_finite()) {
            return Err(GeometryError::Pose("translation is not finite"));
        }
        Ok((Rotation3::from_matrix(&m), t))
    }

    /// From a rotation and translation.
    pub fn from_rt(r: &Rotation3<f64>, t: &Vector3<f64>) -> Self {
        let m = r.matrix();
        Self {
            rotation: [
                [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
                [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
                [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
            ],
            translation_m: [t.x, t.y, t.z],
        }
    }

    /// The camera's optical centre in the plane frame, metres: −Rᵀt.
    ///
    /// # Errors
    /// As [`PlanePose::rt`].
    pub fn camera_in_plane(&self) -> Result<[f64; 3], GeometryError> {
        let (r, t) = self.rt()?;
        let c = -(r.inverse() * t);
        Ok([c.x, c.y, c.z])
    }
}

/// Normalised, undistorted image coordinates (x, y) of pixels: the camera-frame rays
/// (x, y, 1) (step 1 of the module documentation).
///
/// # Errors
/// [`GeometryError::Intrinsics`] for unusable intrinsics, [`GeometryError::Pixel`] for a pixel
/// that is not finite, [`GeometryError::OpenCv`] if OpenCV fails.
pub fn undistort(
    intrinsics: &CameraIntrinsics,
    pixels: &[[f64; 2]],
) -> Result<Vec<[f64; 2]>, GeometryError> {
    intrinsics.validate()?;
    if let Some(p) = pixels
        .iter()
        .find(|p| !(p[0].is_finite() && p[1].is_finite()))
    {
        return Err(GeometryError::Pixel { u: p[0], v: p[1] });
    }
    if pixels.is_empty() {
        return Ok(Vec::new());
    }
    let cv = |op: &'static str| {
        move |e: opencv::Error| GeometryError::OpenCv {
            op,
            message: e.message,
        }
    };
    let src: CvVector<Point2d> = pixels.iter().map(|p| Point2d::new(p[0], p[1])).collect();
    let k = intrinsics
        .camera_matrix()
        .map_err(cv("Mat::from_slice_2d"))?;
    let d = intrinsics.distortion_mat().map_err(cv("Mat::from_slice"))?;
    let criteria = TermCriteria::new(
        core::TermCriteria_COUNT + core::TermCriteria_EPS,
        100,
        1e-12,
    )
    .map_err(cv("TermCriteria"))?;
    let mut dst = CvVector::<Point2d>::new();
    opencv::calib3d::undistort_points_iter(
        &src,
        &mut dst,
        &k,
        &d,
        &core::no_array(),
        &core::no_array(),
        criteria,
    )
    .map_err(cv("undistortPointsIter"))?;
    Ok(dst.iter().map(|p| [p.x, p.y]).collect())
}

/// Steps 2-3 of the module documentation: the camera-frame ray `ray` (any length) meets the
/// plane of `pose` lifted by `height_m` towards the camera. `pixel` is only for the error.
///
/// # Errors
/// [`GeometryError::Pose`] for an unusable pose or a camera lying in the plane,
/// [`GeometryError::Height`], [`GeometryError::NoIntersection`].
pub fn ray_to_plane(
    ray: &Vector3<f64>,
    pose: &PlanePose,
    height_m: f64,
    pixel: [f64; 2],
) -> Result<PlanePoint, GeometryError> {
    if !height_m.is_finite() {
        return Err(GeometryError::Height(height_m));
    }
    let (r, t) = pose.rt()?;
    let n = r * Vector3::z();
    let camera_z = -(r.inverse() * t).z;
    if camera_z.abs() < 1e-9 {
        return Err(GeometryError::Pose("the camera lies in the plane"));
    }
    let side = camera_z.signum();
    let p0 = t + n * (side * height_m);
    let denom = n.dot(ray);
    let no = |reason| GeometryError::NoIntersection {
        u: pixel[0],
        v: pixel[1],
        reason,
    };
    if !denom.is_finite() || denom.abs() <= 1e-12 * ray.norm() {
        return Err(no("is parallel to the plane"));
    }
    let s = n.dot(&p0) / denom;
    if !(s.is_finite() && s > 0.0) {
        return Err(no("meets the plane behind the camera"));
    }
    let xc = ray * s;
    let xp = r.inverse() * (xc - t);
    Ok(PlanePoint {
        camera_m: [xc.x, xc.y, xc.z],
        plane_m: [xp.x, xp.y, xp.z],
    })
}

/// Maps pixels onto the belt plane lifted to `height_m` (module documentation): one result per
/// pixel, so one bad pixel does not lose the others.
///
/// # Errors
/// The outer error when the camera, the pose or the height is unusable or OpenCV fails; an
/// inner [`GeometryError::NoIntersection`] or [`GeometryError::Pixel`] for a pixel that cannot
/// be mapped.
#[allow(clippy::type_complexity)]
pub fn pixels_to_plane(
    intrinsics: &CameraIntrinsics,
    pose: &PlanePose,
    pixels: &[[f64; 2]],
    height_m: f64,
) -> Result<Vec<Result<PlanePoint, GeometryError>>, GeometryError> {
    intrinsics.validate()?;
    pose.rt()?;
    if !height_m.is_finite() {
        return Err(GeometryError::Height(height_m));
    }
    let finite: Vec<[f64; 2]> = pixels
        .iter()
        .copied()
        .filter(|p| p[0].is_finite() && p[1].is_finite())
        .collect();
    let mut rays = undistort(intrinsics, &finite)?.into_iter();
    Ok(pixels
        .iter()
        .map(|p| {
            if !(p[0].is_finite() && p[1].is_finite()) {
                return Err(GeometryError::Pixel { u: p[0], v: p[1] });
            }
            let xy = rays.next().ok_or(GeometryError::OpenCv {
                op: "undistortPointsIter",
                message: "returned fewer points than given".into(),
            })?;
            ray_to_plane(&Vector3::new(xy[0], xy[1], 1.0), pose, height_m, *p)
        })
        .collect())
}

/// One pixel onto the belt plane lifted to `height_m`.
///
/// # Errors
/// As [`pixels_to_plane`], inner and outer errors in one.
pub fn pixel_to_plane(
    intrinsics: &CameraIntrinsics,
    pose: &PlanePose,
    pixel: [f64; 2],
    height_m: f64,
) -> Result<PlanePoint, GeometryError> {
    pixels_to_plane(intrinsics, pose, &[pixel], height_m)?
        .into_iter()
        .next()
        .unwrap_or(Err(GeometryError::OpenCv {
            op: "undistortPointsIter",
            message: "returned no point".into(),
        }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::camera::Intrinsics as SimIntrinsics;
    use nalgebra::{Point3, UnitQuaternion};

    fn straight_down() -> (CameraIntrinsics, PlanePose) {
        let k = CameraIntrinsics {
            width: 640,
            height: 480,
            fx: 500.0,
            fy: 500.0,
            cx: 320.0,
            cy: 240.0,
            distortion: [0.0; 5],
        };
        // Plane 2 m in front of the camera, facing it: plane axes = camera axes.
        let pose = PlanePose::from_rt(&Rotation3::identity(), &Vector3::new(0.0, 0.0, 2.0));
        (k, pose)
    }

    #[test]
    fn hand_computed_pinhole_case() {
        let (k, pose) = straight_down();
        // u = 420: x/z = 100/500 = 0.2. On the plane (z = 2): x = 0.4.
        let p = pixel_to_plane(&k, &pose, [420.0, 240.0], 0.0).unwrap();
        for (got, want) in p.camera_m.iter().zip([0.4, 0.0, 2.0]) {
            assert!((got - want).abs() < 1e-12, "{p:?}");
        }
        // 0.5 m objects: the camera is at z_p = -2, so the lifted plane is z_p = -0.5, 1.5 m
        // from the camera: x = 0.2 * 1.5 = 0.3.
        let p = pixel_to_plane(&k, &pose, [420.0, 240.0], 0.5).unwrap();
        for (got, want) in p.camera_m.iter().zip([0.3, 0.0, 1.5]) {
            assert!((got - want).abs() < 1e-12, "{p:?}");
        }
        for (got, want) in p.plane_m.iter().zip([0.3, 0.0, -0.5]) {
            assert!((got - want).abs() < 1e-12, "{p:?}");
        }
    }

    #[test]
    fn back_projection_inverts_an_independent_distorted_projection() {
        // A tilted plane (35° about an oblique axis) 1.4 m away, strong distortion; points on
        // it 8 cm up, projected by the simulator's camera model (separate code).
        let k = CameraIntrinsics {
            width: 640,
            height: 480,
            fx: 710.0,
            fy: 695.0,
            cx: 331.0,
            cy: 236.0,
            distortion: [-0.21, 0.06, 0.0012, -0.0007, -0.004],
        };
        let sim = SimIntrinsics {
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            distortion: k.distortion,
        };
        let q = UnitQuaternion::from_scaled_axis(Vector3::new(0.4, -0.3, 0.2).normalize() * 0.61);
        let r = q.to_rotation_matrix();
        let t = Vector3::new(0.12, -0.07, 1.4);
        let pose = PlanePose::from_rt(&r, &t);
        let side = pose.camera_in_plane().unwrap()[2].signum();
        let h = 0.08;
        let mut pixels = Vec::new();
        let mut truth = Vec::new();
        for i in -3..=3 {
            for j in -2..=2 {
                let xp = Vector3::new(0.09 * f64::from(i), 0.08 * f64::from(j), side * h);
                let xc = r * xp + t;
                let px = sim.project(&Point3::from(xc)).unwrap();
                pixels.push([px.x, px.y]);
                truth.push((xc, xp));
            }
        }
        let out = pixels_to_plane(&k, &pose, &pixels, h).unwrap();
        for (got, (xc, xp)) in out.iter().zip(&truth) {
            let got = got.as_ref().unwrap();
            for (g, w) in got.camera_m.iter().zip(xc.iter()) {
                assert!((g - w).abs() < 1e-6, "{got:?} vs {xc:?}");
            }
            for (g, w) in got.plane_m.iter().zip(xp.iter()) {
                assert!((g - w).abs() < 1e-6, "{got:?} vs {xp:?}");
            }
        }
    }

    #[test]
    fn degenerate_geometry_and_bad_input_are_errors() {
        let (k, pose) = straight_down();
        // A ray parallel to the plane, and one meeting it behind the camera.
        assert!(matches!(
            ray_to_plane(&Vector3::new(1.0, 0.0, 0.0), &pose, 0.0, [0.0, 0.0]),
            Err(GeometryError::NoIntersection { .. })
        ));
        assert!(matches!(
            ray_to_plane(&Vector3::new(0.0, 0.0, -1.0), &pose, 0.0, [0.0, 0.0]),
            Err(GeometryError::NoIntersection { .. })
        ));
        // One bad pixel among good ones.
        let out =
            pixels_to_plane(&k, &pose, &[[1.0, 2.0], [f64::NAN, 0.0], [3.0, 4.0]], 0.0).unwrap();
        assert!(out[0].is_ok() && out[2].is_ok());
        assert!(matches!(out[1], Err(GeometryError::Pixel { .. })));
        let mut bad = k;
        bad.fx = 0.0;
        assert!(matches!(
            pixel_to_plane(&bad, &pose, [1.0, 1.0], 0.0),
            Err(GeometryError::Intrinsics { field: "fx", .. })
        ));
        let mut skew = pose;
        skew.rotation[0][0] = 2.0;
        assert!(matches!(
            pixel_to_plane(&k, &skew, [1.0, 1.0], 0.0),
            Err(GeometryError::Pose(_))
        ));
        let inplane = PlanePose::from_rt(&Rotation3::identity(), &Vector3::new(0.0, 0.0, 0.0));
        assert!(matches!(
            pixel_to_plane(&k, &inplane, [1.0, 1.0], 0.0),
            Err(GeometryError::Pose(_))
        ));
        assert!(matches!(
            pixel_to_plane(&k, &pose, [1.0, 1.0], f64::INFINITY),
            Err(GeometryError::Height(_))
        ));
    }
}
