//! Calibration against the simulator's known camera: checkerboard views rendered by the
//! simulator's renderer (which projects with `sim::camera`, code separate from the calibration)
//! from the conveyor scene's camera (`config/scenes/conveyor.toml`: fx = fy = 800, principal
//! point (320, 240), k1 = −0.05, k2 = 0.01) must give back those intrinsics, and a board lying
//! on the rendered belt must give back the belt plane, so that pixel -> world lands where the
//! scene put the point. Through the library and through the `tagsight calibrate` binary.

mod common;

use std::path::Path;
use std::process::Command;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector2, Vector3};
use opencv::core::{Mat, Vector as CvVector};
use opencv::imgcodecs;

use tagsight::sim::camera::Camera;
use tagsight::sim::render::Renderer;
use tagsight::sim::scene::Scene;
use tagsight::sim::video::VideoSink;
use tagsight::sim::world::{Quad, Texture, WorldSnapshot};
use tagsight::vision::calibrate::{
    calibrate_belt, BeltCalibration, Board, CalibrationError, CameraCalibration, CameraCalibrator,
};
use tagsight::vision::plane::{pixel_to_plane, CameraIntrinsics};

/// 9 x 6 inner corners (10 x 7 squares, the thesis' asymmetric kind), 2.5 cm squares.
const COLS: u32 = 9;
const ROWS: u32 = 6;
const SQUARE_M: f64 = 0.025;

fn conveyor_camera() -> (Scene, Camera) {
    let scene = Scene::shipped("conveyor").unwrap();
    let camera = scene.state_at(0.0).world_snapshot(&scene).camera;
    (scene, camera)
}

fn truth_intrinsics(c: &Camera) -> CameraIntrinsics {
    CameraIntrinsics {
        width: c.width,
        height: c.height,
        fx: c.intrinsics.fx,
        fy: c.intrinsics.fy,
        cx: c.intrinsics.cx,
        cy: c.intrinsics.cy,
        distortion: c.intrinsics.distortion,
    }
}

fn board_quad(pose: Isometry3<f64>, cols: u32, rows: u32, square_m: f64) -> Quad {
    // Squares = inner corners + 1; a one-square white margin around them.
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

/// Views of a board held in front of a camera at the origin (world = camera frame): 0.55 to
/// 1 m away, tilted up to ±35° about both axes, placed so that the corners reach every part
/// of the image (where the distortion shows).
fn calibration_views(camera: &Camera) -> Vec<Mat> {
    let cam = Camera {
        world_to_camera: Isometry3::identity(),
        ..*camera
    };
    // (x, y, z) of the board centre, metres, camera frame; tilt about x and y, degrees.
    let poses: [([f64; 3], [f64; 2]); 19] = [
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
        // Towards the image corners, where the distortion is largest.
        ([-0.2, -0.15, 0.9], [10.0, -10.0]),
        ([0.2, -0.15, 0.9], [10.0, 10.0]),
        ([-0.2, 0.15, 0.9], [-10.0, -10.0]),
        ([0.2, 0.15, 0.9], [-10.0, 10.0]),
    ];
    let mut renderer = Renderer::new();
    let background = Quad {
        pose: Isometry3::from_parts(
            Translation3::new(0.0, 0.0, 3.0),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        ),
        size: Vector2::new(8.0, 8.0),
        texture: Texture::Pattern {
            seed: 5,
            rgb: [110, 100, 90],
            contrast: 0.3,
        },
    };
    poses
        .iter()
        .enumerate()
        .map(|(i, (p, [ax, ay]))| {
            // Face the camera (local +z towards −z), then tilt.
            let facing = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
            let tilt = UnitQuaternion::from_euler_angles(ax.to_radians(), ay.to_radians(), 0.1);
            let pose = Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), tilt * facing);
            let snap = WorldSnapshot {
                camera: cam,
                quads: vec![background.clone(), board_quad(pose, COLS, ROWS, SQUARE_M)],
                cuboids: vec![],
                illumination: 1.0,
                noise_sigma: 2.0,
                noise_seed: i as u64 + 1,
            };
            renderer.render(&snap).unwrap()
        })
        .collect()
}

/// The largest disagreement, in pixels, between the lens distortion of `a` and that of the true
/// camera `b` over a grid of rays spanning the image: both distortion models applied with b's
/// focal length and no principal point, so that K's small errors (tested on their own) do not
/// mix in. Distortion is compared by what it does, since k1, k2 and k3 trade off.
fn worst_distortion_difference(a: &CameraIntrinsics, b: &Camera) -> f64 {
    let t = b.intrinsics;
    let with = |distortion| tagsight::sim::camera::Intrinsics {
        fx: t.fx,
        fy: t.fy,
        cx: 0.0,
        cy: 0.0,
        distortion,
    };
    let (est, truth) = (with(a.distortion), with(t.distortion));
    let mut worst: f64 = 0.0;
    for i in 0..=16 {
        for j in 0..=12 {
            let (u, v) = (f64::from(i) * 40.0, f64::from(j) * 40.0);
            let p = Point3::new((u - t.cx) / t.fx, (v - t.cy) / t.fy, 1.0);
            let (Some(x), Some(y)) = (est.project(&p), truth.project(&p)) else {
                continue;
            };
            worst = worst.max((x - y).norm());
        }
    }
    worst
}

#[test]
fn camera_calibration_recovers_the_conveyor_scene_intrinsics() {
    let (_, camera) = conveyor_camera();
    let board = Board {
        cols: COLS,
        rows: ROWS,
        square_m: SQUARE_M,
    };
    let mut cal = CameraCalibrator::new(board).unwrap();
    for (i, view) in calibration_views(&camera).iter().enumerate() {
        if std::env::var_os("TAGSIGHT_DUMP_VIEWS").is_some() {
            write_png(Path::new(&format!("/tmp/view_{i:02}.png")), view);
        }
        assert!(
            cal.add_view(&format!("view {i}"), view).unwrap(),
            "board not found in view {i}"
        );
    }
    let result = cal.calibrate(true).unwrap();
    let k = result.intrinsics;
    eprintln!(
        "rms {:.3} px; fx {:.2} fy {:.2} cx {:.2} cy {:.2} d {:?}",
        result.rms_reprojection_px, k.fx, k.fy, k.cx, k.cy, k.distortion
    );
    // Tolerances: focal lengths within 0.5 %, principal point within 2 px, and the lens
    // distortion within 0.5 px everywhere in the image (k3 held at 0, as the scene's lens
    // has it; with k3 free the corners of the image, where no view reaches, run away); the
    // rendered corners carry sensor noise and 8-bit quantisation, so the RMS stays under
    // 0.3 px.
    let t = camera.intrinsics;
    assert!(
        (k.fx - t.fx).abs() / t.fx < 0.005,
        "fx {} vs {}",
        k.fx,
        t.fx
    );
    assert!(
        (k.fy - t.fy).abs() / t.fy < 0.005,
        "fy {} vs {}",
        k.fy,
        t.fy
    );
    assert!((k.cx - t.cx).abs() < 2.0, "cx {} vs {}", k.cx, t.cx);
    assert!((k.cy - t.cy).abs() < 2.0, "cy {} vs {}", k.cy, t.cy);
    let worst = worst_distortion_difference(&k, &camera);
    eprintln!("distortion differs by up to {worst:.3} px");
    assert!(worst < 0.5, "distortion differs by up to {worst:.3} px");
    assert!(
        result.rms_reprojection_px < 0.3,
        "rms {}",
        result.rms_reprojection_px
    );
    assert_eq!(result.views.len(), 19);
    assert!(result
        .views
        .iter()
        .all(|v| v.rms_px.is_finite() && v.rms_px < 0.5));
    // View 0 faces the camera (tilt ~0); views 5-8 are tilted by 35° about one axis.
    assert!(result.views[0].tilt_deg < 3.0, "{:?}", result.views[0]);
    for v in &result.views[5..9] {
        assert!((v.tilt_deg - 35.0).abs() < 3.0, "{v:?}");
    }
    assert!(!result.weak_geometry());
}

/// The conveyor belt at scene time 0 (no box in view yet) with a board lying on it, its
/// centre at `centre` (world, metres), turned by `yaw` radians; 4 cm squares.
fn belt_with_board(scene: &Scene, centre: [f64; 3], yaw: f64) -> (Mat, Camera) {
    let mut snap = scene.state_at(0.0).world_snapshot(scene);
    let pose = Isometry3::from_parts(
        Translation3::new(centre[0], centre[1], centre[2]),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    );
    snap.quads.push(board_quad(pose, COLS, ROWS, 0.04));
    let camera = snap.camera;
    (Renderer::new().render(&snap).unwrap(), camera)
}

/// Maps the projections of known belt-frame points at `height` above the belt back onto the
/// belt and returns the worst camera-frame error, metres.
fn worst_world_error(belt: &BeltCalibration, camera: &Camera, height: f64) -> f64 {
    let mut worst: f64 = 0.0;
    for x in [-0.3, -0.1, 0.0, 0.15, 0.3] {
        for y in [-0.2, 0.0, 0.2] {
            let world = Point3::new(x, y, height);
            let pixel = camera.project(&world).unwrap();
            let got =
                pixel_to_plane(&belt.intrinsics, &belt.plane, [pixel.x, pixel.y], height).unwrap();
            let want = camera.world_to_camera * world;
            let err = (Vector3::from(got.camera_m) - want.coords).norm();
            worst = worst.max(err);
        }
    }
    worst
}

#[test]
fn belt_calibration_maps_pixels_to_where_the_scene_put_them() {
    let (scene, _) = conveyor_camera();
    // The board's surface is 1 mm above the belt (it lies on it).
    let (image, camera) = belt_with_board(&scene, [0.04, -0.03, 0.001], 0.2);
    let board = Board {
        cols: COLS,
        rows: ROWS,
        square_m: 0.04,
    };
    let belt = calibrate_belt(&image, "belt.png", &truth_intrinsics(&camera), &board).unwrap();
    eprintln!(
        "belt: rms {:.3} px, camera at {:?} in the board frame",
        belt.reprojection_rms_px, belt.camera_in_plane_m
    );
    assert!(belt.reprojection_rms_px < 0.3);
    // The camera is 1.8 m above the belt, 1.799 m above the board.
    assert!((belt.camera_in_plane_m[2].abs() - 1.799).abs() < 0.005);
    // Box tops 10 cm up and the belt itself: pixel -> world within 5 mm over the ROI.
    for h in [0.001, 0.10] {
        let worst = worst_world_error(&belt, &camera, h);
        assert!(
            worst < 0.005,
            "height {h}: worst error {:.1} mm",
            worst * 1e3
        );
    }
    // Every corner's camera-frame position is on the board, 4 cm from its row neighbour.
    let c = &belt.corners;
    assert_eq!(c.len(), 54);
    let d = (Vector3::from(c[1].camera_m) - Vector3::from(c[0].camera_m)).norm();
    assert!((d - 0.04).abs() < 1e-3, "{d}");

    // No board in the image: a typed error naming it.
    let empty = scene.state_at(0.0).world_snapshot(&scene);
    let plain = Renderer::new().render(&empty).unwrap();
    let err = calibrate_belt(&plain, "plain.png", &truth_intrinsics(&camera), &board).unwrap_err();
    assert!(
        matches!(err, CalibrationError::NoBoard { .. }) && err.to_string().contains("plain.png")
    );
    // An image of the wrong size for the intrinsics.
    let mut small = truth_intrinsics(&camera);
    small.width = 320;
    let err = calibrate_belt(&image, "belt.png", &small, &board).unwrap_err();
    assert!(matches!(err, CalibrationError::ImageSize { .. }), "{err}");
}

fn write_png(path: &Path, image: &Mat) {
    assert!(imgcodecs::imwrite(path.to_str().unwrap(), image, &CvVector::new()).unwrap());
}

fn run(args: &[&str]) -> std::process::Output {
    Command::new(common::BIN).args(args).output().unwrap()
}

#[test]
fn calibrate_commands_write_files_that_map_pixels_to_the_belt() {
    let dir = tempfile::tempdir().unwrap();
    let (scene, camera) = conveyor_camera();
    let views = dir.path().join("views");
    std::fs::create_dir(&views).unwrap();
    for (i, v) in calibration_views(&camera).iter().enumerate() {
        write_png(&views.join(format!("view_{i:02}.png")), v);
    }
    // A view without the board and a file that is not an image: the first is listed as
    // rejected, the second ignored (not an image extension).
    let plain = Renderer::new()
        .render(&scene.state_at(0.0).world_snapshot(&scene))
        .unwrap();
    write_png(&views.join("zz_no_board.png"), &plain);
    std::fs::write(views.join("notes.txt"), "not an image").unwrap();

    let cam_file = dir.path().join("camera.toml");
    let out = run(&[
        "calibrate",
        "camera",
        "--images",
        views.to_str().unwrap(),
        "--board",
        "9x6",
        "--square-mm",
        "25",
        "--fix-k3",
        "--out",
        cam_file.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["views_used"], 19);
    assert_eq!(summary["views_rejected"], 1);
    assert_eq!(summary["weak_geometry"], false);
    assert!(summary["rms_reprojection_px"].as_f64().unwrap() < 0.3);
    let cam = CameraCalibration::load(&cam_file).unwrap();
    assert_eq!(cam.rejected, vec!["zz_no_board.png".to_string()]);
    assert!((cam.intrinsics.fx - 800.0).abs() < 4.0);

    // The same views as a session's video (MJPG through the session writer): --session.
    let session = dir.path().join("session");
    std::fs::create_dir(&session).unwrap();
    let mut sink = VideoSink::create(
        session.join("video.avi"),
        session.join("frames.csv"),
        30.0,
        camera.width,
        camera.height,
    )
    .unwrap();
    for (i, v) in calibration_views(&camera).iter().enumerate() {
        sink.write(v, 1_700_000_000_000_000_000 + i as i64 * 33_333_333)
            .unwrap();
    }
    sink.finish().unwrap();
    let session_file = dir.path().join("camera_session.toml");
    let out = run(&[
        "calibrate",
        "camera",
        "--session",
        session.to_str().unwrap(),
        "--every",
        "1",
        "--board",
        "9x6",
        "--square-mm",
        "25",
        "--fix-k3",
        "--out",
        session_file.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let from_video = CameraCalibration::load(&session_file).unwrap();
    assert_eq!(from_video.views.len(), 19);
    assert_eq!(from_video.views[3].name, "frame 3");
    assert!((from_video.intrinsics.fx - 800.0).abs() < 4.0);

    let (belt_img, camera) = belt_with_board(&scene, [-0.05, 0.02, 0.001], -0.3);
    let belt_png = dir.path().join("belt.png");
    write_png(&belt_png, &belt_img);
    let belt_file = dir.path().join("belt.toml");
    let out = run(&[
        "calibrate",
        "belt",
        "--image",
        belt_png.to_str().unwrap(),
        "--intrinsics",
        cam_file.to_str().unwrap(),
        "--board",
        "9x6",
        "--square-mm",
        "40",
        "--out",
        belt_file.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let height = summary["camera_height_above_plane_m"].as_f64().unwrap();
    assert!((height - 1.799).abs() < 0.01, "{height}");
    let belt = BeltCalibration::load(&belt_file).unwrap();
    // With estimated (not true) intrinsics: within 1 cm over the ROI at box-top height.
    let worst = worst_world_error(&belt, &camera, 0.10);
    assert!(worst < 0.01, "worst error {:.1} mm", worst * 1e3);

    // Bad input: a missing directory, a board spec that is not COLSxROWS, an image that does
    // not decode; each a non-zero exit naming the problem.
    let out = run(&[
        "calibrate",
        "camera",
        "--images",
        "/nonexistent/dir",
        "--board",
        "9x6",
        "--square-mm",
        "30",
        "--out",
        "/tmp/x.toml",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/dir"));
    let out = run(&[
        "calibrate",
        "belt",
        "--image",
        belt_png.to_str().unwrap(),
        "--intrinsics",
        cam_file.to_str().unwrap(),
        "--board",
        "9by6",
        "--square-mm",
        "40",
        "--out",
        "/tmp/x.toml",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("9by6"));
    let garbage = dir.path().join("garbage.png");
    std::fs::write(&garbage, b"\x89PNG\r\n\x1a\nnot really").unwrap();
    let out = run(&[
        "calibrate",
        "belt",
        "--image",
        garbage.to_str().unwrap(),
        "--intrinsics",
        cam_file.to_str().unwrap(),
        "--board",
        "9x6",
        "--square-mm",
        "40",
        "--out",
        "/tmp/x.toml",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("garbage.png"));
}
