//! Simulated calibration sessions: what an installer with a printed checkerboard, a tape
//! measure and a tag rig hands `tagsight calibrate ...`, with the errors an installer makes
//! (issue 12). Each error constant gives its source; "assumed" says why where there is none.
//!
//! - [`camera_views`]: checkerboard views held in front of the camera at varied poses (tilt,
//!   distance, image corners), drawn by the simulator's own renderer (pinhole + Brown–Conrady,
//!   [`super::camera`]), then blurred and given sensor noise ([`degrade`]).
//! - [`belt_photo`]: the belt with a checkerboard lying on it where the installer put it: the
//!   board **defines** the belt frame (origin at its first inner corner, x along its rows, y
//!   along its columns, `vision::calibrate`), so the installer lays its origin corner on a mark
//!   at the ROI centre with its rows along the belt, a few mm and about a degree off
//!   ([`board_placement`]). The frame every other calibration is expressed in is that board's.
//! - [`tape_distances`]: tape-measured distances from marks on the belt to an antenna's casing
//!   centre, with the tape's error.
//! - [`measured_rig_positions`]: where the installer says the phase-calibration rig's tags are,
//!   off by the error of placing a rig by hand.
//!
//! The truth (the scene) is used here to *make* the measurements, as the world makes a real
//! installer's; the CLI (`tagsight calibrate all`) uses it otherwise only to print each
//! calibration's error ([`true_phase_offset_rad`], [`distortion_difference_px`]).

use std::f64::consts::PI;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector2, Vector3};
use opencv::core::{self, Mat, Size};
use opencv::imgproc;
use opencv::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::camera::{Camera, Intrinsics};
use super::channel::{hardware_phase_rad, tag_phase_rad, AntennaPort, TagElectrical};
use super::render::{RenderError, Renderer};
use super::scene::Scene;
use super::world::{Quad, Texture, WorldSnapshot};

/// The intrinsics board: 9 x 6 inner corners (10 x 7 squares, the thesis' asymmetric kind,
/// Sec. 4.5.1), 25 mm squares (assumed: an A3 print).
pub const CAMERA_BOARD: (u32, u32, f64) = (9, 6, 0.025);
/// The belt board: 9 x 6 inner corners, 40 mm squares (assumed: an A2 print, large enough to
/// span a good part of the view from 1.8 m).
pub const BELT_BOARD: (u32, u32, f64) = (9, 6, 0.040);

/// Where the installer aims the intrinsics board, camera frame: centre (x, y, z) in metres and
/// tilt about x and y in degrees; 0.55 to 1 m away, tilted up to ±35°, reaching every part of
/// the image (where the distortion shows). Zhang's method needs tilted views (Sec. 3.4.2).
pub const VIEW_AIMS: [([f64; 3], [f64; 2]); 19] = [
    ([0.0, 0.0, 0.7], [0.0, 0.0]),
    ([-0.11, -0.08, 0.75], [20.0, -25.0]),
    ([0.11, -0.08, 0.75], [20.0, 25.0]),
    ([-0.11, 0.08, 0.75], [-20.0, -25.0]),
    ([0.11, 0.08, 0.75], [-20.0, 25.0]),
    ([0.0, 0.0, 0.65], [35.0, 0.0]),
    ([0.0, 0.0, 0.65], [-35.0, 0.0]),
    ([0.0, 0.0, 0.65], [0.0, 35.0]),
    ([0.0, 0.0, 0.65], [0.0, -35.0]),
    ([-0.15, 0.0, 1.0], [0.0, 30.0]),
    ([0.15, 0.0, 1.0], [0.0, -30.0]),
    ([0.0, -0.12, 1.0], [-30.0, 0.0]),
    ([0.0, 0.12, 1.0], [30.0, 0.0]),
    ([0.05, 0.03, 0.55], [15.0, 15.0]),
    ([-0.05, -0.03, 0.55], [-15.0, -15.0]),
    ([-0.2, -0.15, 0.9], [10.0, -10.0]),
    ([0.2, -0.15, 0.9], [10.0, 10.0]),
    ([-0.2, 0.15, 0.9], [-10.0, -10.0]),
    ([0.2, 0.15, 0.9], [-10.0, 10.0]),
];
/// How far a hand-held board lands from where it was aimed, metres, per axis (σ). Assumed: a
/// board held at arm's length by eye, no source.
pub const VIEW_POSITION_SIGMA_M: f64 = 0.01;
/// How far its tilt lands from the aimed tilt, degrees (σ). Assumed, as the position.
pub const VIEW_TILT_SIGMA_DEG: f64 = 3.0;
/// Its roll about the board normal, degrees (uniform ±). Assumed: held roughly level.
pub const VIEW_ROLL_MAX_DEG: f64 = 10.0;
/// Lens blur, Gaussian σ in pixels. Assumed: a fixed-focus webcam lens (Sec. 3.5.1: a ~70 USD
/// USB camera) slightly soft, more so at 0.5-1 m than at the belt; no source.
pub const BLUR_SIGMA_PX: f64 = 0.7;

/// The belt board's top above the belt surface, metres. Assumed: a print on 2 mm card.
pub const BOARD_THICKNESS_M: f64 = 0.002;
/// How far the board's origin corner lands from the mark, metres, per in-plane axis (σ).
/// Assumed: a corner laid on a pen mark by eye, no source.
pub const BOARD_PLACEMENT_SIGMA_M: f64 = 0.003;
/// How far its rows turn from the belt direction, degrees (σ). Assumed: squared by eye
/// against the belt's edge, about a degree, no source.
pub const BOARD_YAW_SIGMA_DEG: f64 = 1.0;

/// Mean absolute error of a tape-measured distance to an antenna's casing centre, metres:
/// thesis Sec. 3.5.3, Fig. 3.15 (ten persons with a tape): the RF method's 0.764 cm
/// "outperforming manual measurement ... by 2.54 times", i.e. 1.94 cm (the "±2 cm" of the
/// tape, Sec. 3.3). It includes the phase centre lying inside the casing (Sec. 3.3.1).
pub const TAPE_MEAN_ABS_ERROR_M: f64 = 0.00764 * 2.54;
/// The tape's error as a Gaussian σ with that mean absolute value (E|e| = σ √(2/π)).
pub fn tape_sigma_m() -> f64 {
    TAPE_MEAN_ABS_ERROR_M / (2.0 / PI).sqrt()
}
/// A tape reads to the millimetre.
pub const TAPE_RESOLUTION_M: f64 = 0.001;

/// `v` metres read to the millimetre (an integer number of mm over 1000, so that it prints as
/// the three decimals a tape gives).
pub fn round_to_mm(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}
/// The marks on the belt the installer measures from, belt frame (z = 0), metres: the corners
/// of a 1.4 x 1.0 m rectangle off the ROI centre (assumed: as wide as the belt, longer along
/// it; off-centre so that the four spheres of Eq. 3.36 are not symmetric about the antennas).
pub const TAPE_MARKS_M: [[f64; 3]; 4] = [
    [0.90, 0.55, 0.0],
    [-0.50, 0.55, 0.0],
    [-0.50, -0.45, 0.0],
    [0.90, -0.45, 0.0],
];

/// RMS 3-D error of a hand-placed phase-calibration tag, metres (σ = this / √3 per axis).
/// Assumed: about 1 cm, as issue 12 puts it (the rig hung by hand below the antennas and
/// measured with the tape from the same marks); the thesis gives no figure for placing tags.
pub const RIG_PLACEMENT_RMS_M: f64 = 0.01;

/// Streams of the seeded generator, one per calibration, so that changing one session does
/// not change the others' errors.
#[derive(Debug, Clone, Copy)]
pub enum Stream {
    /// Camera views.
    Views = 1,
    /// Belt board placement.
    Board = 2,
    /// Tape measurements.
    Tape = 3,
    /// Rig placement.
    Rig = 4,
    /// The cart's antenna-camera offsets.
    CartOffsets = 5,
}

/// The generator of `stream` under `seed`.
pub fn rng(seed: u64, stream: Stream) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ stream as u64)
}

/// A zero-mean Gaussian draw of standard deviation `sigma`.
fn gauss(r: &mut ChaCha8Rng, sigma: f64) -> f64 {
    let z: f64 = StandardNormal.sample(r);
    z * sigma
}

/// A checkerboard quad of `cols` x `rows` inner corners and `square_m` squares at `pose`, with
/// a one-square white margin. Its inner corners span local x ∈ ±(cols−1)/2 squares and
/// y ∈ ±(rows−1)/2 squares about the pose's origin.
pub fn board_quad(pose: Isometry3<f64>, (cols, rows, square_m): (u32, u32, f64)) -> Quad {
    Quad {
        pose,
        size: Vector2::new(
            f64::from(cols + 3) * square_m,
            f64::from(rows + 3) * square_m,
        ),
        texture: Texture::Checkerboard {
            cols: cols + 1,
            rows: rows + 1,
            square_m,
        },
    }
}

/// The poses (board -> camera frame) of the intrinsics views: [`VIEW_AIMS`] with the
/// hand's errors, seeded.
pub fn view_poses(seed: u64) -> Vec<Isometry3<f64>> {
    let mut r = rng(seed, Stream::Views);
    let (pos, tilt) = (VIEW_POSITION_SIGMA_M, VIEW_TILT_SIGMA_DEG.to_radians());
    VIEW_AIMS
        .iter()
        .map(|(p, [ax, ay])| {
            let centre = Vector3::new(
                p[0] + gauss(&mut r, pos),
                p[1] + gauss(&mut r, pos),
                p[2] + gauss(&mut r, pos),
            );
            let roll = r
                .gen_range(-VIEW_ROLL_MAX_DEG..=VIEW_ROLL_MAX_DEG)
                .to_radians();
            // Face the camera (local +z towards −z), then tilt.
            let facing = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI);
            let tilt = UnitQuaternion::from_euler_angles(
                ax.to_radians() + gauss(&mut r, tilt),
                ay.to_radians() + gauss(&mut r, tilt),
                roll,
            );
            Isometry3::from_parts(Translation3::from(centre), tilt * facing)
        })
        .collect()
}

/// Blurs `image` (Gaussian, σ = `blur_sigma_px`: the lens) and adds Gaussian sensor noise of
/// σ = `noise_dn` grey levels, seeded, saturating at 0 and 255 (the sensor, after the lens).
///
/// # Errors
/// [`RenderError::OpenCv`] when the blur fails or the image is not 8-bit.
pub fn degrade(
    image: &Mat,
    blur_sigma_px: f64,
    noise_dn: f64,
    seed: u64,
) -> Result<Mat, RenderError> {
    let cv = |op: &'static str| move |source| RenderError::OpenCv { op, source };
    let mut out = Mat::default();
    if blur_sigma_px > 0.0 {
        imgproc::gaussian_blur(
            image,
            &mut out,
            Size::new(0, 0),
            blur_sigma_px,
            blur_sigma_px,
            core::BORDER_REPLICATE,
        )
        .map_err(cv("GaussianBlur"))?;
    } else {
        out = image.try_clone().map_err(cv("Mat::clone"))?;
    }
    if out.depth() != core::CV_8U {
        return Err(RenderError::InvalidSnapshot {
            field: "image".into(),
            problem: "must be 8-bit",
        });
    }
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    for b in out.data_bytes_mut().map_err(cv("Mat::data_bytes_mut"))? {
        let v = f64::from(*b) + gauss(&mut r, noise_dn);
        *b = v.round().clamp(0.0, 255.0) as u8;
    }
    Ok(out)
}

/// The intrinsics views of `camera` (its intrinsics and size; the pose is not used: the board
/// is held in front of it), poses from [`view_poses`], a textured background 3 m behind, each
/// view blurred and noised ([`degrade`], σ = `noise_dn`).
///
/// # Errors
/// What the renderer or [`degrade`] reports.
pub fn camera_views(camera: &Camera, noise_dn: f64, seed: u64) -> Result<Vec<Mat>, RenderError> {
    let cam = Camera {
        world_to_camera: Isometry3::identity(),
        ..*camera
    };
    let background = Quad {
        pose: Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 3.0),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI),
        ),
        size: Vector2::new(8.0, 8.0),
        texture: Texture::Pattern {
            seed: 5,
            rgb: [110, 100, 90],
            contrast: 0.3,
        },
    };
    let mut renderer = Renderer::new();
    view_poses(seed)
        .into_iter()
        .enumerate()
        .map(|(i, pose)| {
            let snap = WorldSnapshot {
                camera: cam,
                quads: vec![background.clone(), board_quad(pose, CAMERA_BOARD)],
                cuboids: vec![],
                illumination: 1.0,
                noise_sigma: 0.0,
                noise_seed: 0,
            };
            let clean = renderer.render(&snap)?;
            degrade(
                &clean,
                BLUR_SIGMA_PX,
                noise_dn,
                seed ^ ((i as u64 + 1) << 8),
            )
        })
        .collect()
}

/// The belt frame as the installer means it (belt frame -> world): `calibrate belt` takes the
/// frame of the board it sees (`vision::calibrate`: origin at OpenCV's first inner corner, x
/// along its rows, y along its columns, z = x × y), and OpenCV orders the corners of a board
/// seen from its face so that z points away from the camera (measured on this renderer: the
/// board lying face-up with its rows along the belt gives the corner at the image's top left
/// first, rows along image-right, columns along image-down, for every yaw tried: 0, ±90°,
/// 180°). A board lying face-up on the belt therefore defines a frame with **z down, into the
/// belt**: with its rows along world +x, belt x = world x, belt y = −world y, belt z = −world
/// z, the origin on the mark at `mark_m` on the belt surface. Every belt-frame file
/// (antennas, placements) is in this frame (antennas at z < 0: above the belt).
pub fn nominal_belt_frame(mark_m: [f64; 2]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(mark_m[0], mark_m[1], 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI),
    )
}

/// Where the board frame (the belt frame the tools will use) lands in the world: the frame of
/// [`nominal_belt_frame`] lifted to the board's top ([`BOARD_THICKNESS_M`] above the belt),
/// its origin corner off the mark by the installer's errors in the belt's plane and its rows
/// turned off the belt direction by a yaw error, seeded. Belt frame -> world.
pub fn board_placement(mark_m: [f64; 2], seed: u64) -> Isometry3<f64> {
    let mut r = rng(seed, Stream::Board);
    let (pos, yaw) = (BOARD_PLACEMENT_SIGMA_M, BOARD_YAW_SIGMA_DEG.to_radians());
    let (dx, dy, dyaw) = (gauss(&mut r, pos), gauss(&mut r, pos), gauss(&mut r, yaw));
    let off = Isometry3::from_parts(
        Translation3::new(dx, dy, BOARD_THICKNESS_M),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), dyaw),
    );
    off * nominal_belt_frame(mark_m)
}

/// The quad of the belt board for a board frame at `belt_to_world` (see [`board_placement`]).
/// The renderer's checkerboard has its inner corners at local x ∈ ±(cols−1)/2 and y ∈
/// ±(rows−1)/2 squares, its face up (+z); OpenCV's first corner is the one at local
/// (−(cols−1)/2, +(rows−1)/2) squares, rows along local +x, columns along local −y. So the quad
/// sits (cols−1)/2 and (rows−1)/2 squares from the origin along the frame's x and y, turned by
/// π about x (its face towards the frame's −z).
pub fn belt_board_quad(belt_to_world: &Isometry3<f64>) -> Quad {
    let (cols, rows, s) = BELT_BOARD;
    let local_to_belt = Isometry3::from_parts(
        Translation3::new(
            f64::from(cols - 1) / 2.0 * s,
            f64::from(rows - 1) / 2.0 * s,
            0.0,
        ),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI),
    );
    board_quad(belt_to_world * local_to_belt, BELT_BOARD)
}

/// The scene's camera over the belt at scene time 0 (no box in view) with the belt board lying
/// at `belt_to_world`, rendered, blurred and noised with the scene's sensor noise.
///
/// # Errors
/// What the renderer or [`degrade`] reports.
pub fn belt_photo(
    scene: &Scene,
    belt_to_world: &Isometry3<f64>,
    seed: u64,
) -> Result<(Mat, Camera), RenderError> {
    let mut snap = scene.state_at(0.0).world_snapshot(scene);
    snap.quads.push(belt_board_quad(belt_to_world));
    snap.noise_sigma = 0.0;
    let camera = snap.camera;
    let clean = Renderer::new().render(&snap)?;
    let photo = degrade(&clean, BLUR_SIGMA_PX, scene.noise.image_sigma_dn, seed)?;
    Ok((photo, camera))
}

/// Tape-measured distances from each mark (belt frame, `marks_m`) to an antenna whose casing
/// centre is at `antenna_world` (world frame), the belt frame lying at `belt_to_world`: the
/// true distance plus the tape's Gaussian error (σ = [`tape_sigma_m`]), read to the millimetre.
pub fn tape_distances(
    antenna_world: &Point3<f64>,
    marks_m: &[[f64; 3]],
    belt_to_world: &Isometry3<f64>,
    rng: &mut ChaCha8Rng,
) -> Vec<f64> {
    let sigma = tape_sigma_m();
    marks_m
        .iter()
        .map(|m| {
            let mark = belt_to_world * Point3::from(*m);
            let d = (antenna_world - mark).norm() + gauss(rng, sigma);
            round_to_mm(d.max(TAPE_RESOLUTION_M))
        })
        .collect()
}

/// The antennas' offsets from the camera on a cart scene, camera frame (x right, y down, z
/// forward), metres, as an installer measures them with a tape along the camera's axes (RF-MVO's
/// ΔX_{A,C}, thesis Sec. 4.3.1): each component the true one (the cart at rest at t = 0) plus
/// the tape's Gaussian error (σ = [`tape_sigma_m`] per component: the thesis' 1.94 cm mean
/// tape error to a casing centre, phase centre inside the casing included), read to the
/// millimetre; seeded. `None` without a cart.
pub fn tape_cart_offsets(scene: &Scene, seed: u64) -> Option<Vec<(u16, [f64; 3])>> {
    scene.world.cart.as_ref()?;
    let state = scene.state_at(0.0);
    let world_to_camera = state.camera_to_world.inverse();
    let mut r = rng(seed, Stream::CartOffsets);
    let sigma = tape_sigma_m();
    Some(
        state
            .antennas
            .iter()
            .map(|a| {
                let o = world_to_camera * a.position_m;
                let m = |v: f64, r: &mut ChaCha8Rng| round_to_mm(v + gauss(r, sigma));
                (a.port, [m(o.x, &mut r), m(o.y, &mut r), m(o.z, &mut r)])
            })
            .collect(),
    )
}

/// Where the installer says each rig tag is, belt frame, metres: the true place (world frame,
/// `true_world`) taken into the belt frame, plus a Gaussian error of RMS
/// [`RIG_PLACEMENT_RMS_M`] in 3-D, read to the millimetre; seeded.
pub fn measured_rig_positions(
    true_world: &[[f64; 3]],
    belt_to_world: &Isometry3<f64>,
    seed: u64,
) -> Vec<[f64; 3]> {
    let mut r = rng(seed, Stream::Rig);
    let sigma = RIG_PLACEMENT_RMS_M / 3f64.sqrt();
    let to_belt = belt_to_world.inverse();
    true_world
        .iter()
        .map(|p| {
            let b = to_belt * Point3::from(*p);
            [b.x, b.y, b.z].map(|v| round_to_mm(v + gauss(&mut r, sigma)))
        })
        .collect()
}

/// The hardware phase offset the simulator applies on a port (delay `tau_ns`, constant
/// `c_rad`) at `f_hz`, with the H47's tag phase, as Eq. 3.6 leaves a reported phase: mod π of
/// 2πf(τ + τ_T) + c (thesis Eq. 3.34-3.35's φ_h*). For printing a calibration's error only.
pub fn true_phase_offset_rad(tau_ns: f64, c_rad: f64, f_hz: f64) -> f64 {
    let hw = AntennaPort {
        delay_s: tau_ns * 1e-9,
        phase_offset_rad: c_rad,
        ..AntennaPort::default()
    };
    (hardware_phase_rad(f_hz, &hw) + tag_phase_rad(f_hz, &TagElectrical::default())).rem_euclid(PI)
}

/// |a − b| mod π, in [0, π/2].
pub fn mod_pi_distance(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(PI);
    d.min(PI - d)
}

/// The largest disagreement, pixels, between two lens distortions (k1, k2, p1, p2, k3) over a
/// grid of rays spanning a `width` x `height` image of `truth`'s focal length: both applied
/// with that focal length and no principal point, so K's own errors do not mix in (k1, k2 and
/// k3 trade off, so distortion is compared by what it does).
pub fn distortion_difference_px(
    estimate: [f64; 5],
    truth: &Intrinsics,
    width: u32,
    height: u32,
) -> f64 {
    let with = |distortion| Intrinsics {
        fx: truth.fx,
        fy: truth.fy,
        cx: 0.0,
        cy: 0.0,
        distortion,
    };
    let (est, tru) = (with(estimate), with(truth.distortion));
    let mut worst: f64 = 0.0;
    let (nx, ny) = (16u32, 12u32);
    for i in 0..=nx {
        for j in 0..=ny {
            let u = f64::from(i) * f64::from(width) / f64::from(nx);
            let v = f64::from(j) * f64::from(height) / f64::from(ny);
            let p = Point3::new((u - truth.cx) / truth.fx, (v - truth.cy) / truth.fy, 1.0);
            if let (Some(a), Some(b)) = (est.project(&p), tru.project(&p)) {
                worst = worst.max((a - b).norm());
            }
        }
    }
    worst
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tape_sigma_has_the_thesis_mean_absolute_error() {
        // 0.764 cm x 2.54 = 1.9406 cm; σ = 1.9406 / sqrt(2/π) = 1.9406 / 0.79788 = 2.4322 cm.
        assert!((TAPE_MEAN_ABS_ERROR_M - 0.019406).abs() < 1e-6);
        assert!(
            (tape_sigma_m() - 0.024322).abs() < 1e-5,
            "{}",
            tape_sigma_m()
        );
        // And empirically: the mean |error| of many draws is the thesis' 1.94 cm.
        let mut r = rng(7, Stream::Tape);
        let n = 200_000;
        let mean: f64 = (0..n)
            .map(|_| gauss(&mut r, tape_sigma_m()).abs())
            .sum::<f64>()
            / f64::from(n);
        assert!((mean - 0.0194).abs() < 2e-4, "{mean}");
    }

    #[test]
    fn tape_distances_are_true_distances_plus_millimetre_read_error() {
        // An antenna 2 m straight above a mark at the origin: 2.000 m plus the tape's error.
        let marks = [[0.0, 0.0, 0.0]];
        let ant = Point3::new(0.0, 0.0, 2.0);
        let mut r = rng(1, Stream::Tape);
        let mut errs = Vec::new();
        for _ in 0..2000 {
            let d = tape_distances(&ant, &marks, &Isometry3::identity(), &mut r)[0];
            assert!(((d * 1000.0).round() - d * 1000.0).abs() < 1e-9, "{d}: mm");
            errs.push(d - 2.0);
        }
        let mean_abs = errs.iter().map(|e| e.abs()).sum::<f64>() / errs.len() as f64;
        assert!((mean_abs - 0.0194).abs() < 0.002, "{mean_abs}");
        // The belt frame shifted 1 m along x: the mark is then 1 m off the antenna's foot.
        let moved = Isometry3::translation(1.0, 0.0, 0.0);
        let mut r = rng(2, Stream::Tape);
        let d: f64 = (0..2000)
            .map(|_| tape_distances(&ant, &marks, &moved, &mut r)[0])
            .sum::<f64>()
            / 2000.0;
        assert!((d - 5f64.sqrt()).abs() < 0.003, "{d}");
    }

    #[test]
    fn rig_positions_are_off_by_the_placement_error() {
        let truth = [[0.0, 0.0, 1.37]; 3000];
        let got = measured_rig_positions(&truth, &Isometry3::identity(), 3);
        let ms: f64 = got
            .iter()
            .map(|p| (Point3::from(*p) - Point3::new(0.0, 0.0, 1.37)).norm_squared())
            .sum::<f64>()
            / got.len() as f64;
        assert!(
            (ms.sqrt() - RIG_PLACEMENT_RMS_M).abs() < 0.0007,
            "{}",
            ms.sqrt()
        );
        // Seeded: the same seed, the same numbers.
        assert_eq!(
            got,
            measured_rig_positions(&truth, &Isometry3::identity(), 3)
        );
    }

    #[test]
    fn board_placement_is_near_the_mark_and_seeded() {
        let p = board_placement([0.0, 0.0], 1);
        assert_eq!(p, board_placement([0.0, 0.0], 1));
        assert!(p.translation.vector.xy().norm() < 6.0 * BOARD_PLACEMENT_SIGMA_M);
        assert!((p.translation.vector.z - BOARD_THICKNESS_M).abs() < 1e-15);
        // Against the nominal frame: a yaw about the vertical, nothing else.
        let off = p * nominal_belt_frame([0.0, 0.0]).inverse();
        assert!(off.rotation.angle() < 6.0 * BOARD_YAW_SIGMA_DEG.to_radians());
        let axis = off.rotation.axis().map_or(Vector3::z(), |a| a.into_inner());
        assert!(axis.z.abs() > 0.999, "{axis:?}");
        // The nominal frame: belt (1, 2, 3) is world (1, -2, -3) about the mark.
        let w = nominal_belt_frame([0.5, 0.25]) * Point3::new(1.0, 2.0, 3.0);
        assert!((w - Point3::new(1.5, -1.75, -3.0)).norm() < 1e-12, "{w}");
    }

    #[test]
    fn true_phase_offset_matches_a_hand_computed_case() {
        // τ = 0, c = 1.0, the H47's τ_T: 2πf τ_T + 1.0 mod π.
        let f = 920.625e6;
        let tag = TagElectrical::default();
        let want = (2.0 * PI * f * tag.delay_s + 1.0).rem_euclid(PI);
        assert!((true_phase_offset_rad(0.0, 1.0, f) - want).abs() < 1e-9);
        // τ = 1 ns adds 2π · 0.920625 = 5.78445 rad.
        let d = true_phase_offset_rad(1.0, 1.0, f) - want;
        assert!(mod_pi_distance(d, 2.0 * PI * 0.920625) < 1e-9);
        assert!((mod_pi_distance(0.1, PI - 0.1) - 0.2).abs() < 1e-12);
    }

    #[test]
    fn distortion_difference_is_zero_for_the_same_lens_and_grows_with_k1() {
        let k = Intrinsics {
            fx: 800.0,
            fy: 800.0,
            cx: 320.0,
            cy: 240.0,
            distortion: [-0.05, 0.01, 0.0, 0.0, 0.0],
        };
        assert!(distortion_difference_px(k.distortion, &k, 640, 480) < 1e-12);
        // The image corner (0, 0): x = -0.4, y = -0.3, r² = 0.25; a k1 larger by 0.01 moves it
        // by 800 · 0.01 · 0.25 · |(0.4, 0.3)| = 1.0 px (the other terms' change is second order).
        let d = distortion_difference_px([-0.04, 0.01, 0.0, 0.0, 0.0], &k, 640, 480);
        assert!((d - 1.0).abs() < 0.05, "{d}");
    }
}
