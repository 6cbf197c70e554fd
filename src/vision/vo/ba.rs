//! Windowed bundle adjustment: the poses of the last keyframes and the points they see,
//! refined by minimising the Huber-robustified reprojection error (ORB-SLAM2's local BA,
//! thesis Sec. 4.2), with apex-solver's sparse Levenberg-Marquardt and the points eliminated
//! by the Schur complement. The oldest `fixed` keyframes are held, which fixes the gauge and
//! the scale (two fixed poses fix the unit).

use std::collections::HashMap;

use apex_solver::apex_camera_models::PinholeCamera;
use apex_solver::apex_manifolds::se3::SE3;
use apex_solver::apex_manifolds::{LieGroup, ManifoldType};
use apex_solver::core::loss_functions::HuberLoss;
use apex_solver::core::problem::Problem;
use apex_solver::factors::visual::ProjectionFactor;
use apex_solver::factors::BundleAdjustment;
use apex_solver::optimizer::levenberg_marquardt::{LevenbergMarquardt, LevenbergMarquardtConfig};
use apex_solver::JacobianMode;
use nalgebra::{DVector, Matrix2xX, Quaternion, Rotation3, UnitQuaternion, Vector2, Vector3};

use super::geometry::{Pinhole, Pose};

/// One observation: keyframe `kf` (index into the window's poses) saw point `point` (index
/// into its points) at `pixel` (ideal pixels).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Keyframe index.
    pub kf: usize,
    /// Point index.
    pub point: usize,
    /// Where, ideal pixels.
    pub pixel: [f64; 2],
}

/// Settings of [`adjust_window`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaConfig {
    /// Iteration cap.
    pub max_iterations: usize,
    /// Huber threshold, pixels (ORB-SLAM2: sqrt(5.991) for a 1-px σ).
    pub huber_px: f64,
}

impl Default for BaConfig {
    fn default() -> Self {
        Self {
            max_iterations: 10, // ORB-SLAM2's local BA runs 5 + 10
            huber_px: 5.991f64.sqrt(),
        }
    }
}

/// What [`adjust_window`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaReport {
    /// Cost before (sum of robustified squared residuals, the solver's).
    pub initial_cost: f64,
    /// Cost after.
    pub final_cost: f64,
    /// Iterations run.
    pub iterations: usize,
}

/// Why [`adjust_window`] changed nothing.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BaError {
    /// Nothing to adjust.
    #[error("nothing to adjust ({0})")]
    Empty(&'static str),
    /// The solver failed.
    #[error("bundle adjustment failed: {0}")]
    Solver(String),
    /// The solver returned non-finite values.
    #[error("bundle adjustment returned non-finite values")]
    NonFinite,
}

fn to_se3(p: &Pose) -> SE3 {
    let q = UnitQuaternion::from_rotation_matrix(&p.r);
    SE3::from_translation_quaternion(p.t, *q.quaternion())
}

fn from_se3(s: &[f64]) -> Option<Pose> {
    if s.len() != 7 || !s.iter().all(|v| v.is_finite()) {
        return None;
    }
    let q = Quaternion::new(s[3], s[4], s[5], s[6]);
    if q.norm() < 1e-9 {
        return None;
    }
    let q = UnitQuaternion::from_quaternion(q);
    Some(Pose {
        r: Rotation3::from(q),
        t: Vector3::new(s[0], s[1], s[2]),
    })
}

/// Refines `poses` (world to camera) and `points` in place from `observations`, holding the
/// first `fixed` poses. Inputs are left unchanged on error.
///
/// # Errors
/// [`BaError`].
pub fn adjust_window(
    cam: &Pinhole,
    poses: &mut [Pose],
    fixed: usize,
    points: &mut [Vector3<f64>],
    observations: &[Observation],
    config: &BaConfig,
) -> Result<BaReport, BaError> {
    if poses.is_empty() || points.is_empty() || observations.is_empty() {
        return Err(BaError::Empty("no poses, points or observations"));
    }
    let mut problem = Problem::new(JacobianMode::Sparse);
    let pose_keys: Vec<_> = poses
        .iter()
        .map(|p| {
            problem.add_variable(
                ManifoldType::SE3,
                DVector::from_column_slice(to_se3(p).as_param_slice()),
            )
        })
        .collect();
    for key in pose_keys.iter().take(fixed) {
        for dof in 0..6 {
            problem.fix_variable(*key, dof);
        }
    }
    let mut point_keys = HashMap::new();
    let camera = PinholeCamera::from([cam.fx, cam.fy, cam.cx, cam.cy]);
    let loss = HuberLoss::new(config.huber_px).map_err(|e| BaError::Solver(e.to_string()))?;
    let mut used = 0;
    for o in observations {
        let (Some(pk), Some(x)) = (pose_keys.get(o.kf), points.get(o.point)) else {
            continue;
        };
        let key = *point_keys.entry(o.point).or_insert_with(|| {
            let k =
                problem.add_variable(ManifoldType::RN, DVector::from_column_slice(x.as_slice()));
            problem.mark_for_elimination(k);
            k
        });
        let factor: ProjectionFactor<PinholeCamera, BundleAdjustment> = ProjectionFactor::new(
            Matrix2xX::from_columns(&[Vector2::new(o.pixel[0], o.pixel[1])]),
            camera,
        );
        problem.add_residual_block(&[*pk, key], Box::new(factor), Some(Box::new(loss.clone())));
        used += 1;
    }
    if used == 0 {
        return Err(BaError::Empty("no observation names a pose and a point"));
    }
    let lm_config = LevenbergMarquardtConfig::for_bundle_adjustment()
        .with_max_iterations(config.max_iterations);
    let mut solver = LevenbergMarquardt::with_config(lm_config);
    let result = solver
        .optimize(&mut problem)
        .map_err(|e| BaError::Solver(e.to_string()))?;
    let mut new_poses = Vec::with_capacity(poses.len());
    for k in &pose_keys {
        let v = result.parameters.get(*k).ok_or(BaError::NonFinite)?;
        new_poses.push(from_se3(v.as_param_slice()).ok_or(BaError::NonFinite)?);
    }
    let mut new_points = Vec::with_capacity(point_keys.len());
    for (&i, k) in &point_keys {
        let v = result.parameters.get(*k).ok_or(BaError::NonFinite)?;
        let s = v.as_param_slice();
        if s.len() != 3 || !s.iter().all(|v| v.is_finite()) {
            return Err(BaError::NonFinite);
        }
        new_points.push((i, Vector3::new(s[0], s[1], s[2])));
    }
    poses.copy_from_slice(&new_poses);
    for (i, x) in new_points {
        points[i] = x;
    }
    Ok(BaReport {
        initial_cost: result.initial_cost,
        final_cost: result.final_cost,
        iterations: result.iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Five cameras along x looking at points 2 m away; poses 2-4 and all points perturbed;
    /// BA with the first two held brings them back (the gauge and the scale are fixed by
    /// the two held poses).
    #[test]
    fn window_adjustment_recovers_perturbed_poses_and_points() {
        let cam = Pinhole {
            fx: 530.0,
            fy: 530.0,
            cx: 480.0,
            cy: 270.0,
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let truth_poses: Vec<Pose> = (0..5)
            .map(|i| {
                Pose::from_camera_to_world(
                    &Rotation3::from_euler_angles(0.0, 0.02 * i as f64, 0.0),
                    &Vector3::new(0.1 * i as f64, 0.0, 0.0),
                )
            })
            .collect();
        let truth_points: Vec<Vector3<f64>> = (0..150)
            .map(|_| {
                Vector3::new(
                    rng.gen_range(-1.0..1.5),
                    rng.gen_range(-0.6..0.6),
                    rng.gen_range(1.8..2.6),
                )
            })
            .collect();
        let mut obs = Vec::new();
        for (k, p) in truth_poses.iter().enumerate() {
            for (j, x) in truth_points.iter().enumerate() {
                if let Some(px) = cam.project(&p.transform(x)) {
                    obs.push(Observation {
                        kf: k,
                        point: j,
                        pixel: px,
                    });
                }
            }
        }
        let mut poses = truth_poses.clone();
        for p in poses.iter_mut().skip(2) {
            p.t += Vector3::new(
                rng.gen_range(-0.02..0.02),
                rng.gen_range(-0.02..0.02),
                rng.gen_range(-0.02..0.02),
            );
            p.r = Rotation3::from_euler_angles(0.01, -0.01, 0.005) * p.r;
        }
        let mut points: Vec<Vector3<f64>> = truth_points
            .iter()
            .map(|x| {
                x + Vector3::new(
                    rng.gen_range(-0.03..0.03),
                    rng.gen_range(-0.03..0.03),
                    rng.gen_range(-0.05..0.05),
                )
            })
            .collect();
        let report = adjust_window(
            &cam,
            &mut poses,
            2,
            &mut points,
            &obs,
            &BaConfig {
                max_iterations: 30,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(report.final_cost < report.initial_cost * 1e-3, "{report:?}");
        for (p, t) in poses.iter().zip(&truth_poses) {
            assert!(
                (p.centre() - t.centre()).norm() < 1e-3,
                "{} vs {}",
                p.centre(),
                t.centre()
            );
        }
        let worst = points
            .iter()
            .zip(&truth_points)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        assert!(worst < 5e-3, "worst point error {worst}");
    }
}
