//! The monocular VO (`vision::vo`) on frames the simulator renders of the cart scene (thesis
//! Sec. 4.7.1: a cart moving past a wood wall with checkerboards): the path it recovers,
//! aligned to the true camera path by a similarity (Umeyama), is within a few centimetres, the
//! scale drifts little, and the intrinsics it uses come from Zhang's calibration of rendered
//! checkerboard views (as `tagsight calibrate all` makes them), not from the scene.

use nalgebra::Vector3;
use opencv::core::{Mat, Scalar, CV_8UC3};
use opencv::prelude::*;

use tagsight::sim::install::{camera_views, CAMERA_BOARD};
use tagsight::sim::render::Renderer;
use tagsight::sim::scene::Scene;
use tagsight::sim::truth::Truth;
use tagsight::vision::calibrate::{Board, CameraCalibrator};
use tagsight::vision::plane::CameraIntrinsics;
use tagsight::vision::vo::align::score_path;
use tagsight::vision::vo::features::{ExtractorConfig, FeatureExtractor};
use tagsight::vision::vo::{LostReason, TrackingState, VisualOdometry, VoConfig};

/// One thread for OpenCV and for apex-solver's rayon pool, before either starts one: the
/// bundle adjustment's sums then come in one order and the run is the same on every machine
/// and load (with threads, a CI run under load once lost track at frame 86 of 90).
fn single_threaded() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        std::env::set_var("RAYON_NUM_THREADS", "1");
        opencv::core::set_num_threads(1).expect("cv::setNumThreads");
    });
}

fn calibrated(scene: &Scene) -> CameraIntrinsics {
    let camera = scene.state_at(0.0).world_snapshot(scene).camera;
    let views = camera_views(&camera, scene.noise.image_sigma_dn, 1).unwrap();
    let (cols, rows, square) = CAMERA_BOARD;
    let mut cal =
        CameraCalibrator::new(Board::parse(&format!("{cols}x{rows}"), square * 1000.0).unwrap())
            .unwrap();
    for (i, v) in views.iter().enumerate() {
        cal.add_view(&format!("view {i}"), v).unwrap();
    }
    let c = cal.calibrate(true).unwrap();
    assert!(
        c.rms_reprojection_px < 0.5,
        "calibration rms {}",
        c.rms_reprojection_px
    );
    c.intrinsics
}

/// Frame instants of the first `seconds` at the scene's frame rate, and the frames.
fn render(scene: &Scene, seconds: f64) -> (Vec<i64>, Vec<Mat>) {
    let n = (seconds * scene.camera.fps).round() as i64;
    let times: Vec<i64> = (0..n)
        .map(|i| scene.start_utc_ns + (i as f64 * 1e9 / scene.camera.fps).round() as i64)
        .collect();
    let mut r = Renderer::new();
    let frames = times
        .iter()
        .map(|&t| {
            r.render(&scene.state_at(scene.t_s_at(t)).world_snapshot(scene))
                .unwrap()
        })
        .collect();
    (times, frames)
}

#[test]
fn vo_recovers_the_rendered_cart_path_up_to_scale() {
    single_threaded();
    let scene = Scene::shipped("cart").unwrap();
    let intrinsics = calibrated(&scene);
    let (times, frames) = render(&scene, 3.0);
    // Enough texture: the wall's wood grain and the floor give ORB features all over.
    let mut ex = FeatureExtractor::new(ExtractorConfig::default(), intrinsics).unwrap();
    let f0 = ex.extract(&frames[0]).unwrap();
    assert!(
        f0.len() >= 500,
        "only {} features in the first frame",
        f0.len()
    );

    let truth = Truth::build(&scene, &times);
    let mut vo = VisualOdometry::new(intrinsics, VoConfig::default()).unwrap();
    let (mut est, mut tru) = (Vec::new(), Vec::new());
    let mut first_pose = None;
    for (i, (t, f)) in times.iter().zip(&frames).enumerate() {
        let out = vo.process(f, *t);
        assert_eq!(out.utc_ns, *t);
        if out.state != TrackingState::Tracking || out.map_id != 1 {
            eprintln!("frame {i}: map {} {:?}", out.map_id, out.state);
        }
        if let Some(p) = out.pose {
            assert!(p.position.iter().all(|v| v.is_finite()));
            assert_eq!(out.state, TrackingState::Tracking);
            assert_eq!(out.map_id, 1, "frame {i}: re-initialised ({:?})", out.state);
            first_pose.get_or_insert(i);
            est.push(p.position);
            tru.push(Vector3::from(truth.camera_path[i].position));
        }
    }
    let first = first_pose.expect("never initialised");
    assert!(first < 30, "initialised only at frame {first}");
    // At least 95 % of the frames after initialisation tracked on the first map: a frame
    // whose PnP fails now and then is kept out of the path, not a reason to drop the map.
    let after = times.len() - first;
    assert!(
        est.len() as f64 >= 0.95 * after as f64,
        "{} of the {after} frames after initialisation tracked",
        est.len(),
    );
    let s = score_path(&est, &tru).unwrap();
    eprintln!("vo on the rendered cart: {s:?}");
    assert!(
        s.ate_rmse_m < 0.02,
        "ATE {} m over {} m",
        s.ate_rmse_m,
        s.true_length_m
    );
    assert!(s.scale_drift.abs() < 0.1, "scale drift {}", s.scale_drift);
}

fn intrinsics_640() -> CameraIntrinsics {
    CameraIntrinsics {
        width: 640,
        height: 480,
        fx: 500.0,
        fy: 500.0,
        cx: 320.0,
        cy: 240.0,
        distortion: [0.0; 5],
    }
}

/// Random texture, so the same image twice has features but no parallax.
fn noise_image(seed: u64) -> Mat {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut m = Mat::new_rows_cols_with_default(480, 640, CV_8UC3, Scalar::all(0.0)).unwrap();
    // 8x8 blocks of random grey.
    let bytes = m.data_bytes_mut().unwrap();
    let block: Vec<u8> = (0..80 * 60).map(|_| rng.gen()).collect();
    for y in 0..480 {
        for x in 0..640 {
            let v = block[(y / 8) * 80 + x / 8];
            let i = (y * 640 + x) * 3;
            bytes[i..i + 3].copy_from_slice(&[v, v, v]);
        }
    }
    m
}

#[test]
fn bad_input_is_lost_with_a_reason_and_never_a_nan_pose() {
    single_threaded();
    let mut vo = VisualOdometry::new(intrinsics_640(), VoConfig::default()).unwrap();
    // A blank frame: no features.
    let blank = Mat::new_rows_cols_with_default(480, 640, CV_8UC3, Scalar::all(128.0)).unwrap();
    let out = vo.process(&blank, 1);
    assert!(
        matches!(
            out.state,
            TrackingState::Lost(LostReason::TooFewFeatures { .. })
        ),
        "{:?}",
        out.state
    );
    assert!(out.pose.is_none());
    // A frame of the wrong size, and an empty one.
    let small = Mat::new_rows_cols_with_default(100, 100, CV_8UC3, Scalar::all(0.0)).unwrap();
    assert!(matches!(
        vo.process(&small, 2).state,
        TrackingState::Lost(LostReason::BadImage(_))
    ));
    assert!(matches!(
        vo.process(&Mat::default(), 3).state,
        TrackingState::Lost(LostReason::BadImage(_))
    ));
    // The same textured frame over and over: no parallax; after the timeout, Lost(NoParallax).
    let img = noise_image(4);
    let cfg = VoConfig::default();
    let mut saw_no_parallax = false;
    for i in 0..(cfg.init_timeout_frames + 2) {
        let out = vo.process(&img, 10 + i64::from(i));
        assert!(out.pose.is_none(), "a stationary camera initialised");
        match out.state {
            TrackingState::Initialising => {}
            TrackingState::Lost(LostReason::NoParallax { .. }) => saw_no_parallax = true,
            other => panic!("frame {i}: {other:?}"),
        }
    }
    assert!(saw_no_parallax);
    // A different image altogether: every match rejected.
    let out = vo.process(&noise_image(5), 100);
    assert!(
        matches!(
            out.state,
            TrackingState::Lost(LostReason::TooFewMatches { .. }) | TrackingState::Initialising
        ),
        "{:?}",
        out.state
    );
    assert_eq!(out.map_id, 0);
}
