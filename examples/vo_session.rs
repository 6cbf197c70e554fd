//! Runs the monocular VO (`tagsight::vision::vo`) over a session's video and writes the poses:
//!
//! ```text
//! cargo run --release --example vo_session -- SESSION_DIR --out POSES.csv \
//!     (--calibration CAMERA.toml | --calibrate-scene SCENE) [--frames N]
//! ```
//!
//! `--calibration` takes a camera calibration file (`tagsight calibrate camera`);
//! `--calibrate-scene` makes one the way `tagsight calibrate all` does for the conveyor: the
//! simulator renders checkerboard views with that scene's camera (`sim::install::camera_views`)
//! and Zhang's method calibrates them (`vision::calibrate::CameraCalibrator`), so the VO never
//! sees the scene's true intrinsics. POSES.csv has one line per frame:
//! `utc_ns,state,reason,map_id,x,y,z,qw,qx,qy,qz,tracked,features,keyframe` (position and
//! camera-to-world rotation in the VO frame, empty without a pose). When the session has a
//! `truth.json`, a JSON summary on stdout scores the longest map's path against the camera path
//! (Umeyama similarity alignment, ATE, scale drift).

use std::io::Write;
use std::path::PathBuf;

use nalgebra::Vector3;
use tagsight::sim::install::{camera_views, CAMERA_BOARD};
use tagsight::sim::scene::Scene;
use tagsight::sim::truth::Truth;
use tagsight::sim::video::{read_frames_csv, VideoSource};
use tagsight::vision::calibrate::{Board, CameraCalibrator};
use tagsight::vision::plane::CameraIntrinsics;
use tagsight::vision::vo::align::score_path;
use tagsight::vision::vo::{TrackingState, VisualOdometry, VoConfig};

type Error = Box<dyn std::error::Error>;

/// Intrinsics from checkerboard views rendered with `scene`'s camera (seed 1), by Zhang.
fn calibrate_scene(scene: &str) -> Result<(CameraIntrinsics, f64), Error> {
    let scene = Scene::load(scene).or_else(|_| Scene::shipped(scene))?;
    let camera = scene.state_at(0.0).world_snapshot(&scene).camera;
    let views = camera_views(&camera, scene.noise.image_sigma_dn, 1)?;
    let (cols, rows, square) = CAMERA_BOARD;
    let mut cal = CameraCalibrator::new(Board::parse(&format!("{cols}x{rows}"), square * 1000.0)?)?;
    for (i, v) in views.iter().enumerate() {
        cal.add_view(&format!("view {i}"), v)?;
    }
    let c = cal.calibrate(true)?;
    Ok((c.intrinsics, c.rms_reprojection_px))
}

fn main() -> Result<(), Error> {
    let mut args = std::env::args().skip(1);
    let (mut dir, mut out, mut calib, mut scene, mut frames) = (None, None, None, None, u64::MAX);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--out" => out = args.next().map(PathBuf::from),
            "--calibration" => calib = args.next().map(PathBuf::from),
            "--calibrate-scene" => scene = args.next(),
            "--frames" => frames = args.next().ok_or("--frames N")?.parse()?,
            _ if dir.is_none() => dir = Some(PathBuf::from(a)),
            _ => return Err(format!("unexpected argument {a}").into()),
        }
    }
    let usage = "usage: vo_session SESSION_DIR --out POSES.csv (--calibration CAMERA.toml | --calibrate-scene SCENE) [--frames N]";
    let (Some(dir), Some(out)) = (dir, out) else {
        return Err(usage.into());
    };
    let (intrinsics, calib_rms) = match (calib, scene) {
        (Some(c), None) => {
            let c = tagsight::vision::calibrate::CameraCalibration::load(&c)?;
            (c.intrinsics, c.rms_reprojection_px)
        }
        (None, Some(s)) => calibrate_scene(&s)?,
        _ => return Err(usage.into()),
    };
    let stamps = read_frames_csv(dir.join("frames.csv"))?;
    let mut video = VideoSource::open(dir.join("video.avi"))?;
    let mut vo = VisualOdometry::new(intrinsics, VoConfig::default())?;
    let mut csv = std::io::BufWriter::new(std::fs::File::create(&out)?);
    writeln!(
        csv,
        "utc_ns,state,reason,map_id,x,y,z,qw,qx,qy,qz,tracked,features,keyframe"
    )?;
    let mut results = Vec::new();
    #[allow(clippy::disallowed_methods)] // the example reports its wall time; nothing is replayed
    let started = std::time::Instant::now();
    for s in stamps.iter().take(frames.min(video.frame_count()) as usize) {
        let image = video.frame(s.index)?;
        let f = vo.process(&image, s.utc_ns);
        let (state, reason) = match &f.state {
            TrackingState::Initialising => ("initialising", String::new()),
            TrackingState::Tracking => ("tracking", String::new()),
            TrackingState::Lost(r) => ("lost", r.to_string().replace(',', ";")),
        };
        let pose = f.pose.map_or_else(
            || ",,,,,,".to_string(),
            |p| {
                let q = p.rotation.quaternion();
                format!(
                    "{},{},{},{},{},{},{}",
                    p.position.x, p.position.y, p.position.z, q.w, q.i, q.j, q.k
                )
            },
        );
        writeln!(
            csv,
            "{},{state},{reason},{},{pose},{},{},{}",
            f.utc_ns,
            f.map_id,
            f.tracked,
            f.features,
            u8::from(f.keyframe)
        )?;
        results.push(f);
    }
    csv.flush()?;
    let wall_s = started.elapsed().as_secs_f64();
    let n = results.len();
    let tracking = results.iter().filter(|f| f.pose.is_some()).count();
    let mut summary = serde_json::json!({
        "frames": n,
        "tracking_frames": tracking,
        "maps": results.iter().map(|f| f.map_id).max().unwrap_or(0),
        "keyframes": results.iter().filter(|f| f.keyframe).count(),
        "calibration_rms_px": calib_rms,
        "wall_s_including_decode": wall_s,
    });
    let truth_path = dir.join("truth.json");
    if truth_path.exists() {
        let truth = Truth::read(&truth_path)?;
        // The longest map; its poses paired with the camera path by frame instant.
        let mut best = (0u32, 0usize);
        for m in 1..=results.iter().map(|f| f.map_id).max().unwrap_or(0) {
            let c = results
                .iter()
                .filter(|f| f.map_id == m && f.pose.is_some())
                .count();
            if c > best.1 {
                best = (m, c);
            }
        }
        let by_t: std::collections::HashMap<i64, [f64; 3]> = truth
            .camera_path
            .iter()
            .map(|c| (c.t_utc_ns, c.position))
            .collect();
        let (mut est, mut tru) = (Vec::new(), Vec::new());
        for f in results.iter().filter(|f| f.map_id == best.0) {
            if let (Some(p), Some(t)) = (f.pose, by_t.get(&f.utc_ns)) {
                est.push(p.position);
                tru.push(Vector3::from(*t));
            }
        }
        summary["scored_map"] = best.0.into();
        match score_path(&est, &tru) {
            Ok(s) => summary["score"] = serde_json::to_value(s)?,
            Err(e) => summary["score_error"] = e.to_string().into(),
        }
    }
    println!("{}", serde_json::to_string_pretty(&summary)?);
    Ok(())
}
