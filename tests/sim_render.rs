//! The renderer and the video files, checked against the shared projection and OpenCV's own
//! detectors: a rendered checkerboard is found where `Camera::project` puts its corners, a box's
//! silhouette spans its projected corners, frames are deterministic, the MJPG round trip is
//! faithful, and damaged files give typed errors.

use nalgebra::{
    Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3,
};
use opencv::core::{self, Mat, Point2f, Rect, Scalar, Size, TermCriteria, Vector as CvVector};
use opencv::prelude::*;
use opencv::{calib3d, features2d, imgproc};

use tagsight::sim::camera::{Camera, Intrinsics};
use tagsight::sim::render::{render, RenderError, Renderer};
use tagsight::sim::video::{read_frames_csv, save_png, VideoError, VideoSink, VideoSource};
use tagsight::sim::world::{Cuboid, Quad, Texture, WorldSnapshot};

/// World-to-camera pose of a camera at `eye` looking at `target` (OpenCV axes: x right,
/// y down, z forward), with `up` pointing up in the image.
fn look_at(eye: Point3<f64>, target: Point3<f64>, up: Vector3<f64>) -> Isometry3<f64> {
    let z = (target - eye).normalize();
    let down = -up;
    let y = (down - z * down.dot(&z)).normalize();
    let x = y.cross(&z);
    let r = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let t = -(rot * eye.coords);
    Isometry3::from_parts(Translation3::from(t), rot)
}

fn camera(eye: Point3<f64>, target: Point3<f64>, up: Vector3<f64>, k1: f64) -> Camera {
    Camera {
        intrinsics: Intrinsics {
            fx: 600.0,
            fy: 600.0,
            cx: 319.5,
            cy: 239.5,
            distortion: [k1, 0.0, 0.0, 0.0, 0.0],
        },
        width: 640,
        height: 480,
        world_to_camera: look_at(eye, target, up),
    }
}

fn snapshot(camera: Camera, quads: Vec<Quad>, cuboids: Vec<Cuboid>) -> WorldSnapshot {
    WorldSnapshot {
        camera,
        quads,
        cuboids,
        illumination: 1.0,
        noise_sigma: 0.0,
        noise_seed: 1,
    }
}

fn pattern(seed: u64) -> Texture {
    Texture::Pattern {
        seed,
        rgb: [150, 140, 120],
        contrast: 0.8,
    }
}

/// A belt seen from above and to the side, five boxes on it, sensor noise: what the conveyor
/// scenes will render.
fn conveyor(t: f64, k1: f64) -> WorldSnapshot {
    let cam = camera(
        Point3::new(-0.4, -1.0, 1.1),
        Point3::new(0.0, 0.0, 0.0),
        Vector3::z(),
        k1,
    );
    let belt = Quad {
        pose: Isometry3::identity(),
        size: Vector2::new(3.0, 0.6),
        texture: pattern(7),
    };
    let cuboids = (0..5)
        .map(|i| {
            let x = -1.0 + 0.45 * f64::from(i) + 0.3 * t;
            let size = Vector3::new(0.25, 0.2, 0.1 + 0.04 * f64::from(i));
            Cuboid {
                id: i,
                pose: Isometry3::new(
                    Vector3::new(x, 0.05 * f64::from(i % 2), size.z / 2.0),
                    Vector3::z() * (0.3 * f64::from(i)),
                ),
                size,
                texture: if i % 2 == 0 {
                    pattern(100 + u64::from(i))
                } else {
                    Texture::Solid {
                        rgb: [180, 120, 60],
                    }
                },
                top: None,
            }
        })
        .collect();
    WorldSnapshot {
        noise_sigma: 2.0,
        noise_seed: 42,
        ..snapshot(cam, vec![belt], cuboids)
    }
}

fn grey(img: &Mat) -> Mat {
    let mut g = Mat::default();
    imgproc::cvt_color_def(img, &mut g, imgproc::COLOR_BGR2GRAY).unwrap();
    g
}

fn checkerboard_corners_match_projection(k1: f64) {
    let (cols, rows, sq) = (9u32, 6u32, 0.025);
    let board = Quad {
        pose: Isometry3::identity(),
        size: Vector2::new(f64::from(cols + 2) * sq, f64::from(rows + 2) * sq),
        texture: Texture::Checkerboard {
            cols,
            rows,
            square_m: sq,
        },
    };
    // Oblique: about 40° off the board's normal, board a little off-centre.
    let cam = camera(
        Point3::new(0.25, -0.2, 0.4),
        Point3::new(0.03, 0.02, 0.0),
        Vector3::y(),
        k1,
    );
    let snap = WorldSnapshot {
        noise_sigma: 2.0,
        ..snapshot(cam, vec![board.clone()], vec![])
    };
    let img = Renderer::new().render(&snap).unwrap();
    let g = grey(&img);
    let pattern = Size::new(cols as i32 - 1, rows as i32 - 1);
    let mut found = CvVector::<Point2f>::new();
    let ok = calib3d::find_chessboard_corners(
        &g,
        pattern,
        &mut found,
        calib3d::CALIB_CB_ADAPTIVE_THRESH | calib3d::CALIB_CB_NORMALIZE_IMAGE,
    )
    .unwrap();
    assert!(ok, "checkerboard not found (k1 = {k1})");
    let criteria =
        TermCriteria::new(core::TermCriteria_EPS + core::TermCriteria_COUNT, 50, 1e-3).unwrap();
    imgproc::corner_sub_pix(&g, &mut found, Size::new(5, 5), Size::new(-1, -1), criteria).unwrap();
    let expected: Vec<_> = (1..rows)
        .flat_map(|j| (1..cols).map(move |i| (i, j)))
        .map(|(i, j)| {
            let local = Point3::new(
                -f64::from(cols) * sq / 2.0 + f64::from(i) * sq,
                -f64::from(rows) * sq / 2.0 + f64::from(j) * sq,
                0.0,
            );
            cam.project(&(board.pose * local)).unwrap()
        })
        .collect();
    assert_eq!(found.len(), expected.len());
    let mut used = vec![false; expected.len()];
    let mut worst: f64 = 0.0;
    for f in found.iter() {
        let (best, d) = expected
            .iter()
            .enumerate()
            .map(|(n, e)| {
                (
                    n,
                    ((e.x - f64::from(f.x)).powi(2) + (e.y - f64::from(f.y)).powi(2)).sqrt(),
                )
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        assert!(!used[best], "two corners matched the same projected corner");
        used[best] = true;
        worst = worst.max(d);
    }
    eprintln!("k1 {k1}: worst corner error {worst:.3} px");
    assert!(worst < 1.0, "worst corner error {worst:.3} px (k1 = {k1})");
}

#[test]
fn checkerboard_is_found_at_the_projected_corners_without_distortion() {
    checkerboard_corners_match_projection(0.0);
}

#[test]
fn checkerboard_is_found_at_the_projected_corners_with_barrel_distortion() {
    checkerboard_corners_match_projection(-0.2);
}

#[test]
fn cuboid_silhouette_spans_its_projected_corners() {
    let cam = camera(
        Point3::new(0.5, -0.8, 0.9),
        Point3::new(0.0, 0.0, 0.1),
        Vector3::z(),
        0.0,
    );
    let background = Quad {
        pose: Isometry3::identity(),
        size: Vector2::new(10.0, 10.0),
        texture: Texture::Solid { rgb: [90, 90, 90] },
    };
    let cuboid = Cuboid {
        id: 1,
        pose: Isometry3::new(Vector3::new(0.02, 0.03, 0.1), Vector3::z() * 0.5),
        size: Vector3::new(0.3, 0.2, 0.2),
        texture: Texture::Solid { rgb: [200, 40, 30] },
        top: Some(Texture::Solid { rgb: [40, 200, 30] }),
    };
    let snap = snapshot(cam, vec![background.clone()], vec![cuboid.clone()]);
    let img = render(&snap).unwrap();
    let bg = render(&snapshot(cam, vec![background], vec![])).unwrap();
    let mut diff = Mat::default();
    core::absdiff(&img, &bg, &mut diff).unwrap();
    let mut mask = Mat::default();
    imgproc::cvt_color_def(&diff, &mut mask, imgproc::COLOR_BGR2GRAY).unwrap();
    let mut points = Mat::default();
    core::find_non_zero(&mask, &mut points).unwrap();
    let got = imgproc::bounding_rect(&points).unwrap();

    let h = cuboid.size / 2.0;
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for sx in [-1.0, 1.0] {
        for sy in [-1.0, 1.0] {
            for sz in [-1.0, 1.0] {
                let p = cuboid.pose * Point3::new(sx * h.x, sy * h.y, sz * h.z);
                let q = cam.project(&p).unwrap();
                (x0, y0, x1, y1) = (x0.min(q.x), y0.min(q.y), x1.max(q.x), y1.max(q.y));
            }
        }
    }
    let (gx0, gy0) = (f64::from(got.x), f64::from(got.y));
    let (gx1, gy1) = (
        gx0 + f64::from(got.width - 1),
        gy0 + f64::from(got.height - 1),
    );
    for (g, e) in [(gx0, x0), (gy0, y0), (gx1, x1), (gy1, y1)] {
        assert!(
            (g - e).abs() <= 2.0,
            "silhouette {got:?} vs corners ({x0:.1},{y0:.1})-({x1:.1},{y1:.1})"
        );
    }
}

#[test]
fn nearer_box_covers_farther_box_whatever_the_list_order() {
    let cam = camera(
        Point3::new(0.0, -1.5, 0.8),
        Point3::new(0.0, 0.0, 0.1),
        Vector3::z(),
        -0.1,
    );
    let near = Cuboid {
        id: 1,
        pose: Isometry3::translation(0.0, -0.3, 0.1),
        size: Vector3::new(0.2, 0.2, 0.2),
        texture: Texture::Solid { rgb: [255, 0, 0] },
        top: None,
    };
    let far = Cuboid {
        id: 2,
        pose: Isometry3::translation(0.05, 0.1, 0.15),
        size: Vector3::new(0.3, 0.3, 0.3),
        texture: Texture::Solid { rgb: [0, 0, 255] },
        top: None,
    };
    let a = render(&snapshot(cam, vec![], vec![near.clone(), far.clone()])).unwrap();
    let b = render(&snapshot(cam, vec![], vec![far, near.clone()])).unwrap();
    assert_eq!(a.data_bytes().unwrap(), b.data_bytes().unwrap());
    // The centre of the near box's face towards the camera shows the near box's red.
    let p = cam.project(&Point3::new(0.0, -0.4, 0.1)).unwrap();
    let px = a.at_2d::<core::Vec3b>(p.y as i32, p.x as i32).unwrap();
    assert!(
        px[2] > 100 && px[0] == 0,
        "pixel {px:?} is not the near box's red"
    );
}

#[test]
fn floor_reaching_behind_the_camera_is_clipped_not_mirrored() {
    for k1 in [0.0, -0.2] {
        // Camera 1 m above a 20 m floor, looking level: the floor fills the lower half only.
        let cam = camera(
            Point3::new(0.0, 0.0, 1.0),
            Point3::new(5.0, 0.0, 1.0),
            Vector3::z(),
            k1,
        );
        let floor = Quad {
            pose: Isometry3::identity(),
            size: Vector2::new(20.0, 20.0),
            texture: Texture::Solid { rgb: [0, 200, 0] },
        };
        let img = render(&snapshot(cam, vec![floor], vec![])).unwrap();
        let g = grey(&img);
        let row_mean = |r: i32| {
            core::mean(&g.roi(Rect::new(0, r, 640, 1)).unwrap(), &core::no_array()).unwrap()[0]
        };
        assert_eq!(row_mean(0), 0.0, "sky not black (k1 = {k1})");
        assert_eq!(
            row_mean(200),
            0.0,
            "above the horizon not black (k1 = {k1})"
        );
        assert!(
            row_mean(300) > 50.0 && row_mean(479) > 50.0,
            "floor missing (k1 = {k1})"
        );
    }
}

#[test]
fn same_snapshot_gives_same_bytes_and_noise_seed_changes_them() {
    let snap = conveyor(0.2, -0.15);
    let a = Renderer::new().render(&snap).unwrap();
    let b = Renderer::new().render(&snap).unwrap();
    let c = render(&snap).unwrap();
    assert_eq!(a.data_bytes().unwrap(), b.data_bytes().unwrap());
    assert_eq!(a.data_bytes().unwrap(), c.data_bytes().unwrap());
    let other = WorldSnapshot {
        noise_seed: 43,
        ..snap.clone()
    };
    let d = render(&other).unwrap();
    assert_ne!(a.data_bytes().unwrap(), d.data_bytes().unwrap());
    // Only the noise differs: the mean absolute difference is about that of two N(0, 2²).
    let mut diff = Mat::default();
    core::absdiff(&a, &d, &mut diff).unwrap();
    let mad = core::mean(&diff, &core::no_array()).unwrap();
    assert!(mad[0] > 1.0 && mad[0] < 4.0, "{mad:?}");
}

#[test]
fn pattern_texture_has_orb_features() {
    let cam = camera(
        Point3::new(0.1, 0.05, 1.2),
        Point3::new(0.0, 0.0, 0.0),
        Vector3::y(),
        0.0,
    );
    let quad = Quad {
        pose: Isometry3::identity(),
        size: Vector2::new(2.0, 1.6),
        texture: pattern(3),
    };
    let snap = WorldSnapshot {
        noise_sigma: 2.0,
        ..snapshot(cam, vec![quad], vec![])
    };
    let img = render(&snap).unwrap();
    let g = grey(&img);
    // The quad fills the frame.
    let mut dark = Mat::default();
    imgproc::threshold(&g, &mut dark, 1.0, 255.0, imgproc::THRESH_BINARY_INV).unwrap();
    assert_eq!(core::count_non_zero(&dark).unwrap(), 0, "frame not filled");
    let mut orb = features2d::ORB::create_def().unwrap();
    let mut keypoints = CvVector::<core::KeyPoint>::new();
    orb.detect(&g, &mut keypoints, &core::no_array()).unwrap();
    eprintln!("ORB {}", keypoints.len());
    assert!(
        keypoints.len() >= 100,
        "ORB found {} keypoints",
        keypoints.len()
    );
}

#[test]
fn invalid_snapshot_names_the_field() {
    let mut snap = conveyor(0.0, 0.0);
    snap.cuboids[2].size.y = f64::NAN;
    match render(&snap) {
        Err(RenderError::InvalidSnapshot { field, .. }) => assert_eq!(field, "cuboids[2].size"),
        other => panic!("expected InvalidSnapshot, got {other:?}"),
    }
}

fn mean_abs_diff(a: &Mat, b: &Mat) -> f64 {
    let mut diff = Mat::default();
    core::absdiff(a, b, &mut diff).unwrap();
    let m = core::mean(&diff, &core::no_array()).unwrap();
    (m[0] + m[1] + m[2]) / 3.0
}

#[test]
fn mjpg_round_trip_keeps_frames_and_stamps() {
    let dir = tempfile::tempdir().unwrap();
    let (avi, csv) = (dir.path().join("video.avi"), dir.path().join("frames.csv"));
    let mut sink = VideoSink::create(&avi, &csv, 30.0, 640, 480).unwrap();
    let t0: i64 = 1_700_000_000_000_000_000;
    let mut frames = Vec::new();
    for i in 0..30 {
        let mut snap = conveyor(f64::from(i) / 30.0, -0.1);
        snap.noise_seed = i as u64;
        let img = render(&snap).unwrap();
        sink.write(&img, t0 + i64::from(i) * 33_333_333).unwrap();
        frames.push(img);
    }
    assert_eq!(sink.finish().unwrap(), 30);

    let mut source = VideoSource::open(&avi).unwrap();
    assert_eq!(source.frame_count(), 30);
    assert!((source.fps().unwrap() - 30.0).abs() < 1e-6);
    for (i, original) in frames.iter().enumerate() {
        let decoded = source.frame(i as u64).unwrap();
        let mad = mean_abs_diff(original, &decoded);
        assert!(mad < 3.0, "frame {i}: mean absolute difference {mad:.2}");
    }
    // Random access: a seek back gives the same frame.
    let again = source.frame(3).unwrap();
    assert!(mean_abs_diff(&frames[3], &again) < 3.0);
    assert!(matches!(
        source.frame(30),
        Err(VideoError::OutOfRange {
            frame: 30,
            count: 30,
            ..
        })
    ));

    let stamps = read_frames_csv(&csv).unwrap();
    assert_eq!(stamps.len(), 30);
    for (i, s) in stamps.iter().enumerate() {
        assert_eq!(s.index, i as u64);
        assert_eq!(s.utc_ns, t0 + i as i64 * 33_333_333);
    }

    // A truncated copy: typed errors that name the file, never a panic.
    let bytes = std::fs::read(&avi).unwrap();
    let cut = dir.path().join("cut.avi");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let err = match VideoSource::open(&cut) {
        Err(e) => e,
        Ok(mut s) => (0..s.frame_count())
            .find_map(|i| s.frame(i).err())
            .expect("a truncated file must fail somewhere"),
    };
    assert!(
        matches!(err, VideoError::Read { .. } | VideoError::Open { .. }),
        "{err:?}"
    );
    assert!(err.to_string().contains("cut.avi"), "{err}");
    if let VideoError::Read { frame, .. } = err {
        assert!((10..30).contains(&frame), "failed at frame {frame}");
        assert!(err.to_string().contains(&format!("frame {frame}")));
    }
}

#[test]
fn missing_or_garbage_video_and_bad_csv_are_typed_errors() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.avi");
    let err = VideoSource::open(&missing).err().unwrap();
    assert!(matches!(err, VideoError::Io { .. }) && err.to_string().contains("nope.avi"));

    let garbage = dir.path().join("garbage.avi");
    std::fs::write(&garbage, b"RIFF\x10\0\0\0AVI not a video at all").unwrap();
    let err = VideoSource::open(&garbage).err().unwrap();
    assert!(matches!(err, VideoError::Open { .. }) && err.to_string().contains("garbage.avi"));

    let err = VideoSink::create(
        dir.path().join("no/such/dir/v.avi"),
        dir.path().join("f.csv"),
        30.0,
        64,
        48,
    )
    .err()
    .unwrap();
    assert!(
        matches!(err, VideoError::Create { .. }) && err.to_string().contains("v.avi"),
        "{err}"
    );

    let csv = dir.path().join("frames.csv");
    std::fs::write(&csv, "frame_index,utc_ns\n0,100\n2,200\n").unwrap();
    let err = read_frames_csv(&csv).unwrap_err();
    assert!(matches!(err, VideoError::Csv { line: 3, .. }), "{err}");
    std::fs::write(&csv, "frame_index,utc_ns\n0,abc\n").unwrap();
    assert!(matches!(
        read_frames_csv(&csv),
        Err(VideoError::Csv { line: 2, .. })
    ));
    std::fs::write(&csv, "").unwrap();
    assert!(matches!(
        read_frames_csv(&csv),
        Err(VideoError::Csv { line: 1, .. })
    ));
}

#[test]
fn wrong_frame_size_is_rejected_and_png_saves() {
    let dir = tempfile::tempdir().unwrap();
    let mut sink = VideoSink::create(
        dir.path().join("v.avi"),
        dir.path().join("f.csv"),
        30.0,
        64,
        48,
    )
    .unwrap();
    let small = Mat::new_rows_cols_with_default(10, 10, core::CV_8UC3, Scalar::all(0.0)).unwrap();
    assert!(matches!(
        sink.write(&small, 0),
        Err(VideoError::FrameFormat { frame: 0, .. })
    ));
    assert_eq!(sink.finish().unwrap(), 0);

    let img = render(&conveyor(0.0, 0.0)).unwrap();
    let png = dir.path().join("frame.png");
    save_png(&png, &img).unwrap();
    let back =
        opencv::imgcodecs::imread(png.to_str().unwrap(), opencv::imgcodecs::IMREAD_COLOR).unwrap();
    assert_eq!(back.data_bytes().unwrap(), img.data_bytes().unwrap());
    let err = save_png(dir.path().join("missing/frame.png"), &img).unwrap_err();
    assert!(err.to_string().contains("frame.png"));
}

#[test]
fn renderer_and_video_handles_can_move_to_a_worker_thread() {
    fn assert_send<T: Send>() {}
    assert_send::<Renderer>();
    assert_send::<VideoSink>();
    assert_send::<VideoSource>();
}

#[test]
fn reused_background_gives_the_same_bytes_as_a_fresh_draw() {
    let mut warm = Renderer::new();
    warm.render(&conveyor(0.0, -0.1)).unwrap();
    let later = conveyor(0.5, -0.1);
    let reused = warm.render(&later).unwrap();
    let fresh = Renderer::new().render(&later).unwrap();
    assert_eq!(reused.data_bytes().unwrap(), fresh.data_bytes().unwrap());
    // The boxes did move: the frames differ.
    let first = Renderer::new().render(&conveyor(0.0, -0.1)).unwrap();
    assert!(mean_abs_diff(&first, &reused) > 1.0);
    // Illumination drifts between frames: the reused layer is scaled like a fresh draw.
    let dimmer = WorldSnapshot {
        illumination: 0.93,
        ..conveyor(0.7, -0.1)
    };
    let reused = warm.render(&dimmer).unwrap();
    let fresh = Renderer::new().render(&dimmer).unwrap();
    assert_eq!(reused.data_bytes().unwrap(), fresh.data_bytes().unwrap());
    let g = |img: &Mat| core::mean(img, &core::no_array()).unwrap()[1];
    let unit = Renderer::new()
        .render(&WorldSnapshot {
            illumination: 1.0,
            ..dimmer.clone()
        })
        .unwrap();
    let ratio = g(&reused) / g(&unit);
    assert!((ratio - 0.93).abs() < 0.01, "brightness ratio {ratio}");
}

#[test]
fn a_large_surface_drawn_in_parts_does_not_depend_on_what_was_drawn_before() {
    // A 3 x 2.4 m patterned desk (drawn tile by tile as it comes into view) seen from two
    // places: the second view is the same bytes from a renderer that drew the first view
    // before as from a fresh one.
    let desk = Quad {
        pose: Isometry3::identity(),
        size: Vector2::new(3.0, 2.4),
        texture: pattern(12),
    };
    let view = |x: f64| {
        let mut s = snapshot(
            camera(
                Point3::new(x, -0.3, 1.0),
                Point3::new(x, 0.0, 0.0),
                Vector3::y(),
                -0.05,
            ),
            vec![desk.clone()],
            vec![],
        );
        s.noise_sigma = 2.0;
        s
    };
    let mut warm = Renderer::new();
    warm.render(&view(-0.8)).unwrap();
    let later = warm.render(&view(0.6)).unwrap();
    let fresh = Renderer::new().render(&view(0.6)).unwrap();
    assert_eq!(later.data_bytes().unwrap(), fresh.data_bytes().unwrap());
    // And the desk fills the view: no undrawn (black) texels show.
    let mut dark = Mat::default();
    imgproc::threshold(
        &grey(&fresh),
        &mut dark,
        10.0,
        255.0,
        imgproc::THRESH_BINARY_INV,
    )
    .unwrap();
    assert_eq!(
        core::count_non_zero(&dark).unwrap(),
        0,
        "black texels in view"
    );
}
