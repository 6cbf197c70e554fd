//! The camera's orientation labels of a two-tag array (thesis Sec. 5.6, Eq. 5.29–5.30): the
//! checkerboard in front of the array found in a frame (`calibrate::find_corners`), its pose
//! in the camera frame by solvePnP (`calibrate::calibrate_belt`: IPPE + LM), the antenna moved
//! from the camera frame into the board's (Eq. 5.29), then into the array's, and its azimuth α
//! and elevation β (Eq. 5.30). Only the camera, the intrinsics and an installer's measurements
//! go in; never a simulator's truth.
//!
//! Frames. OpenCV's board frame `b` has its origin at the first detected inner corner, x along
//! a row of corners, y down the columns, z = x × y. The face frame `F` has its origin at the
//! board's centre, x along the board's `board[0]` corners (the array's x: first tag to second),
//! y along the other corners (along the dipoles), z out of the board towards the camera. Then
//! X_b = S·X_F + o with o the grid's centre in `b` and S = diag(s_x, s_y, s_x·s_y): s_x·s_y is
//! fixed by the camera being in front of the board (z_F > 0); (s_x, s_y) against (−s_x, −s_y)
//! is the board turned 180° about its normal. A board of an even number of squares both ways
//! looks the same either way (α becomes 180° − α), so that turn is chosen by continuity of the
//! face's rotation from frame to frame, and per run of frames by the side of the array's x-z
//! plane the antenna is known to be on ([`AntennaSide`]). The array frame is `F` moved by the
//! mounting offset `array_in_board_m` (axes as `F`'s).

use nalgebra::{Matrix3, Rotation3, Vector3};
use opencv::core::Mat;

use super::calibrate::{calibrate_belt, Board, CalibrationError};
use super::plane::CameraIntrinsics;
use crate::config::AntennaSide;
use crate::model::Timestamp;

/// Consecutive board views further apart than this start a new run (the turn is carried from
/// view to view only within a run), ns (assumed: 1 s).
pub const MAX_RUN_GAP_NS: i64 = 1_000_000_000;
/// A face rotation that moves more than this between consecutive views starts a new run,
/// degrees (assumed: far above any motion in 1/30 s, far below the 180° of the turn).
pub const MAX_RUN_TURN_DEG: f64 = 60.0;

/// What the camera knows of the array (validated configuration values).
#[derive(Debug, Clone, PartialEq)]
pub struct LabelGeometry {
    /// The checkerboard: `cols` inner corners along the array's x, `rows` along its y.
    pub board: Board,
    /// ΔX of Eq. 5.29: the antenna from the camera, camera axes, metres.
    pub antenna_in_camera_m: Vector3<f64>,
    /// The array's centre from the board's centre, array axes, metres.
    pub array_in_board_m: Vector3<f64>,
    /// The side of the array's x-z plane the antenna is on.
    pub antenna_side: AntennaSide,
}

/// The board's pose in one frame, as solvePnP gives it (OpenCV's board frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardView {
    /// R: board frame -> camera frame.
    pub rotation: Rotation3<f64>,
    /// t: the board frame's origin in the camera frame, metres.
    pub translation_m: Vector3<f64>,
    /// RMS distance between the detected and the reprojected corners, pixels.
    pub reprojection_px: f64,
}

/// One frame's label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Label {
    /// α, degrees, 0..=180 (Eq. 5.30).
    pub azimuth_deg: f64,
    /// β, degrees, 0..=90 (Eq. 5.30).
    pub elevation_deg: f64,
    /// The antenna in the array frame, metres (before Eq. 5.30's absolute values).
    pub antenna_in_array_m: Vector3<f64>,
    /// The board view's reprojection error, pixels.
    pub reprojection_px: f64,
    /// The run of consecutive views it belongs to (0, 1, ...).
    pub run: usize,
}

/// The board's pose in `image` (8-bit, the intrinsics' size), `Ok(None)` when the board is not
/// found. `name` names the image in errors.
///
/// # Errors
/// [`CalibrationError::ImageSize`] when the image is not the intrinsics' size,
/// [`CalibrationError::Image`], [`CalibrationError::Degenerate`], [`CalibrationError::OpenCv`].
pub fn board_view(
    image: &Mat,
    name: &str,
    intrinsics: &CameraIntrinsics,
    board: &Board,
) -> Result<Option<BoardView>, CalibrationError> {
    match calibrate_belt(image, name, intrinsics, board) {
        Ok(b) => {
            let (rotation, t) = b.plane.rt().map_err(|e| CalibrationError::Degenerate {
                what: name.into(),
                problem: e.to_string(),
            })?;
            Ok(Some(BoardView {
                rotation,
                translation_m: t,
                reprojection_px: b.reprojection_rms_px,
            }))
        }
        Err(CalibrationError::NoBoard { .. }) => Ok(None),
        Err(e) => Err(e),
    }
}

/// Eq. 5.29: the antenna in the board frame, X_A^w = (ΔX − t)·R′ (row vectors), i.e.
/// Rᵀ(ΔX − t).
pub fn antenna_in_board_eq_5_29(
    rotation: &Rotation3<f64>,
    translation_m: &Vector3<f64>,
    antenna_in_camera_m: &Vector3<f64>,
) -> Vector3<f64> {
    rotation.inverse() * (antenna_in_camera_m - translation_m)
}

/// Eq. 5.30: α = arctan(|y|/x) over 0..=180° (atan2), β = arctan(|z|/√(x²+y²)), degrees.
pub fn angles_eq_5_30(p: &Vector3<f64>) -> (f64, f64) {
    let azimuth = p.y.abs().atan2(p.x).to_degrees();
    let elevation = p.z.abs().atan2(p.x.hypot(p.y)).to_degrees();
    (azimuth, elevation)
}

/// S of the module documentation for a view: s_x·s_y from the camera's side of the board,
/// `turned` flips both.
fn face_signs(view: &BoardView, turned: bool) -> Matrix3<f64> {
    let camera_in_board = -(view.rotation.inverse() * view.translation_m);
    let product = if camera_in_board.z < 0.0 { -1.0 } else { 1.0 };
    let sx = if turned { -1.0 } else { 1.0 };
    let sy = sx * product;
    Matrix3::from_diagonal(&Vector3::new(sx, sy, sx * sy))
}

/// The grid's centre in OpenCV's board frame.
fn grid_centre(board: &Board) -> Vector3<f64> {
    Vector3::new(
        f64::from(board.cols.saturating_sub(1)) * board.square_m / 2.0,
        f64::from(board.rows.saturating_sub(1)) * board.square_m / 2.0,
        0.0,
    )
}

/// The face frame's rotation into the camera frame for a view and a turn.
fn face_rotation(view: &BoardView, turned: bool) -> Matrix3<f64> {
    view.rotation.matrix() * face_signs(view, turned)
}

/// The antenna in the array frame for a view and a turn (Eq. 5.29, then the board's centre and
/// the mounting offset).
pub fn antenna_in_array(view: &BoardView, geometry: &LabelGeometry, turned: bool) -> Vector3<f64> {
    let in_board = antenna_in_board_eq_5_29(
        &view.rotation,
        &view.translation_m,
        &geometry.antenna_in_camera_m,
    );
    face_signs(view, turned) * (in_board - grid_centre(&geometry.board)) - geometry.array_in_board_m
}

fn rotation_angle_deg(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let c = ((a.transpose() * b).trace() - 1.0) / 2.0;
    c.clamp(-1.0, 1.0).acos().to_degrees()
}

/// Labels every frame of a sequence of board views (time order; `None`: board not found): the
/// turn carried by continuity within each run (views at most [`MAX_RUN_GAP_NS`] apart whose
/// face turns less than [`MAX_RUN_TURN_DEG`]), each run turned as a whole so that the antenna
/// is on the configured side of the array's x-z plane on average (each view's unit y
/// component summed). Non-finite results are left unlabelled.
pub fn label_views(
    views: &[(Timestamp, Option<BoardView>)],
    geometry: &LabelGeometry,
) -> Vec<Option<Label>> {
    // Per view: (run, turned) by continuity.
    let mut turns: Vec<Option<(usize, bool)>> = vec![None; views.len()];
    let mut run = 0usize;
    let mut previous: Option<(Timestamp, Matrix3<f64>)> = None;
    for (i, (t, view)) in views.iter().enumerate() {
        let Some(view) = view else { continue };
        let (plain, turned) = (face_rotation(view, false), face_rotation(view, true));
        let choice = match previous {
            Some((pt, prev)) if t.saturating_sub(pt) <= MAX_RUN_GAP_NS => {
                let (a, b) = (
                    rotation_angle_deg(&prev, &plain),
                    rotation_angle_deg(&prev, &turned),
                );
                let turn = b < a;
                if a.min(b) <= MAX_RUN_TURN_DEG {
                    Some(turn)
                } else {
                    None
                }
            }
            _ => None,
        };
        let turn = match choice {
            Some(turn) => turn,
            None => {
                if previous.is_some() {
                    run += 1;
                }
                false
            }
        };
        previous = Some((*t, if turn { turned } else { plain }));
        if let Some(slot) = turns.get_mut(i) {
            *slot = Some((run, turn));
        }
    }
    // Per run: the side vote.
    let runs = turns
        .iter()
        .flatten()
        .map(|(r, _)| r + 1)
        .max()
        .unwrap_or(0);
    let mut vote = vec![0.0f64; runs];
    for ((_, view), turn) in views.iter().zip(&turns) {
        if let (Some(view), Some((r, turned))) = (view, turn) {
            let p = antenna_in_array(view, geometry, *turned);
            let n = p.norm();
            if n > 0.0 && n.is_finite() {
                if let Some(v) = vote.get_mut(*r) {
                    *v += p.y / n;
                }
            }
        }
    }
    let want = match geometry.antenna_side {
        AntennaSide::PlusY => 1.0,
        AntennaSide::MinusY => -1.0,
    };
    views
        .iter()
        .zip(&turns)
        .map(|((_, view), turn)| {
            let (view, (r, turned)) = ((*view)?, (*turn)?);
            let flip = vote.get(r).is_some_and(|v| v * want < 0.0);
            let p = antenna_in_array(&view, geometry, turned != flip);
            let (azimuth_deg, elevation_deg) = angles_eq_5_30(&p);
            (p.iter().all(|v| v.is_finite()) && azimuth_deg.is_finite()).then_some(Label {
                azimuth_deg,
                elevation_deg,
                antenna_in_array_m: p,
                reprojection_px: view.reprojection_px,
                run: r,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, UnitQuaternion};

    fn geometry() -> LabelGeometry {
        LabelGeometry {
            board: Board {
                cols: 7,
                rows: 5,
                square_m: 0.029,
            },
            antenna_in_camera_m: Vector3::new(0.0, 0.18, 0.04),
            array_in_board_m: Vector3::new(0.01, -0.02, -0.003),
            antenna_side: AntennaSide::PlusY,
        }
    }

    /// A view of the board whose face frame (array frame moved by the offset) has rotation
    /// `face` (face -> camera) and centre `centre` (camera frame), detected with signs `s`.
    fn view(
        face: &Rotation3<f64>,
        centre: Vector3<f64>,
        s: [f64; 2],
        g: &LabelGeometry,
    ) -> BoardView {
        let s_m = Matrix3::from_diagonal(&Vector3::new(s[0], s[1], s[0] * s[1]));
        // X_cam = R_F X_F + c, X_b = S X_F + o -> X_cam = R_F S (X_b - o) + c.
        let r = face.matrix() * s_m;
        let t = centre - r * grid_centre(&g.board);
        BoardView {
            rotation: Rotation3::from_matrix_unchecked(r),
            translation_m: t,
            reprojection_px: 0.1,
        }
    }

    #[test]
    fn eq_5_30_covers_the_half_spaces() {
        let (a, b) = angles_eq_5_30(&Vector3::new(1.0, 1.0, 0.0));
        assert!((a - 45.0).abs() < 1e-12 && b.abs() < 1e-12);
        let (a, b) = angles_eq_5_30(&Vector3::new(-1.0, -1.0, 2.0f64.sqrt()));
        assert!(
            (a - 135.0).abs() < 1e-12 && (b - 45.0).abs() < 1e-12,
            "{a} {b}"
        );
    }

    #[test]
    fn eq_5_29_is_the_camera_offset_in_the_board_frame() {
        let r = Rotation3::from_euler_angles(0.3, -0.2, 1.1);
        let t = Vector3::new(0.1, -0.05, 0.8);
        let dx = Vector3::new(0.0, 0.18, 0.04);
        let p = antenna_in_board_eq_5_29(&r, &t, &dx);
        assert!((r * p + t - dx).norm() < 1e-12);
    }

    /// A sweep of known poses, detected with either corner order: every label is the truth
    /// (the turn resolved by continuity and the side vote).
    #[test]
    fn labels_recover_the_array_angles_whatever_the_corner_order() {
        let g = geometry();
        // The antenna at the origin of a world frame; the camera 18 cm above it looking at
        // the array 0.8 m away; the array turned so that the antenna is at (α, β).
        let camera_to_world = nalgebra::Isometry3::face_towards(
            &Point3::new(0.0, 0.0, 0.18),
            &Point3::new(0.8, 0.0, 0.0),
            &Vector3::z(),
        );
        // face_towards gives z forward, y up: OpenCV's y is down.
        let flip = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI);
        let camera_to_world = camera_to_world * flip;
        let antenna_in_camera = camera_to_world.inverse() * Point3::origin();
        let g = LabelGeometry {
            antenna_in_camera_m: antenna_in_camera.coords,
            ..g
        };
        let mut views = Vec::new();
        let mut truth = Vec::new();
        for k in 0..200 {
            let (az, el) = (10.0 + 0.8 * f64::from(k), 40.0);
            let (a, b) = (f64::to_radians(az), f64::to_radians(el));
            let u = Vector3::new(b.cos() * a.cos(), b.cos() * a.sin(), b.sin());
            // Array frame with the antenna direction u: array-to-world rotation Q with
            // Q u = (antenna - array) / |...|.
            let array_centre = Point3::new(0.8, 0.0, 0.0);
            let d = (Point3::origin() - array_centre).normalize();
            let q = UnitQuaternion::rotation_between(&u, &d).unwrap();
            let array_to_camera = camera_to_world.rotation.inverse() * q;
            let face = array_to_camera.to_rotation_matrix();
            let board_centre_world = array_centre - q * g.array_in_board_m;
            let centre = camera_to_world.inverse() * board_centre_world;
            // OpenCV's order: flips at random between the two turns (mirror included).
            let s = match k % 4 {
                0 => [1.0, 1.0],
                1 => [-1.0, -1.0],
                2 => [1.0, -1.0],
                _ => [-1.0, 1.0],
            };
            let v = view(&face, centre.coords, s, &g);
            views.push((i64::from(k) * 33_333_333, Some(v)));
            truth.push((az, el));
        }
        let labels = label_views(&views, &g);
        for (l, (az, el)) in labels.iter().zip(&truth) {
            let l = l.expect("labelled");
            assert!(
                (l.azimuth_deg - az).abs() < 1e-6 && (l.elevation_deg - el).abs() < 1e-6,
                "{l:?} vs {az} {el}"
            );
        }
    }
}
