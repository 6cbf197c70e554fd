//! `tagsight label orien3d` through the binary (thesis Sec. 5.6, Eq. 5.29–5.30): a short
//! simulated orien3d session labelled from its video alone, with a camera calibration made by
//! `tagsight calibrate camera` over checkerboard views the simulator renders with the scene's
//! camera (never the scene's intrinsics), the antenna-camera offset as a tape gives it; the
//! labels scored against the session's truth.json (here only). And its refusals: exit 78 for a
//! missing camera calibration, offset or bad calibration file, a typed error for a session
//! without video.

use std::path::{Path, PathBuf};
use std::process::Command;

use tagsight::sim::truth::Truth;

const BIN: &str = env!("CARGO_BIN_EXE_tagsight");

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

fn ok(out: &std::process::Output) {
    assert!(
        out.status.success(),
        "exit {:?}: {}",
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The camera's intrinsics by `tagsight calibrate camera` over the checkerboard views that
/// `tagsight simulate orien3d --camera-views` renders with the scene's camera (hand-held
/// poses, blur, noise: `sim::install::camera_views`).
fn calibrate_camera(dir: &Path) -> PathBuf {
    let views = dir.join("views");
    let r = Command::new(BIN)
        .args(["simulate", "orien3d", "--camera-views", "--out"])
        .arg(&views)
        .output()
        .unwrap();
    ok(&r);
    let v: serde_json::Value = serde_json::from_slice(&r.stdout).unwrap();
    assert!(v["views"].as_u64().unwrap() >= 10, "{v}");
    let (cols, rows, square) = tagsight::sim::install::CAMERA_BOARD;
    let out = dir.join("camera.toml");
    let r = Command::new(BIN)
        .args(["calibrate", "camera", "--fix-k3", "--images"])
        .arg(&views)
        .args(["--board", &format!("{cols}x{rows}")])
        .args(["--square-mm", &format!("{}", square * 1000.0)])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    ok(&r);
    out
}

/// The orien3d configuration with a camera calibration and the label geometry. The offset is
/// what an installer's tape along the camera's axes gives for a camera 18 cm above the
/// radome centre, tilted 12.7 deg down at the box (rounded to 5 mm, as read off a tape).
fn write_config(dir: &Path, camera: Option<&Path>, offset: bool) -> PathBuf {
    let base = std::fs::read_to_string(repo("config/orien3d.toml")).unwrap();
    let patterns = repo("config/orien3d/e51_pair_4cm.patterns.json");
    let weights = repo("config/orien3d/cnn.weights");
    let mut text = base
        .replace(
            "patterns = \"orien3d/e51_pair_4cm.patterns.json\"",
            &format!("patterns = {:?}", patterns.display().to_string()),
        )
        .replace(
            "orientation_model = \"orien3d/cnn.weights\"",
            &format!("orientation_model = {:?}", weights.display().to_string()),
        );
    if let Some(c) = camera {
        text = text.replace(
            "[tasks.calibration]\n",
            &format!(
                "[tasks.calibration]\ncamera = {:?}\n",
                c.display().to_string()
            ),
        );
    }
    if offset {
        text.push_str("\n[tasks.params.label]\nantenna_in_camera_m = [0.0, 0.175, 0.04]\n");
    }
    let path = dir.join("orien3d.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn simulate(dir: &Path) {
    // 4 s: an azimuth pass 0 -> 180 deg at elevation 30, back at 60 (the shipped sweep's
    // rows, faster), so the labels cover the range the board can be seen at.
    let out = Command::new(BIN)
        .args(["simulate", "orien3d", "--duration", "4"])
        .args(["--set", "objects[0].array.sweep.elevation_deg=[30.0, 60.0]"])
        .args(["--set", "objects[0].array.sweep.elevation_step_deg=30.0"])
        .args(["--set", "objects[0].array.sweep.azimuth_rate_dps=90.0"])
        .arg("--out")
        .arg(dir)
        .output()
        .unwrap();
    ok(&out);
}

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    let i = ((v.len() as f64 - 1.0) * q).round() as usize;
    v[i.min(v.len() - 1)]
}

#[test]
fn labels_of_a_simulated_session_match_its_truth() {
    let tmp = tempfile::tempdir().unwrap();
    let session = tmp.path().join("session");
    simulate(&session);
    let camera = calibrate_camera(tmp.path());
    let config = write_config(tmp.path(), Some(&camera), true);
    let labels = tmp.path().join("labels.csv");
    let out = Command::new(BIN)
        .args(["label", "orien3d"])
        .arg(&session)
        .arg("--config")
        .arg(&config)
        .arg("--out")
        .arg(&labels)
        .output()
        .unwrap();
    ok(&out);
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();

    // Score against the simulator's truth (the test's business only).
    let truth: Truth =
        serde_json::from_str(&std::fs::read_to_string(session.join("truth.json")).unwrap())
            .unwrap();
    let orientation = &truth.arrays[0].orientation;
    let text = std::fs::read_to_string(&labels).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some(
            "utc_ns,frame_index,status,azimuth_deg,elevation_deg,reprojection_error_px,\
             antenna_x_m,antenna_y_m,antenna_z_m,run"
        )
    );
    let (mut da, mut db, mut frames, mut labelled) = (Vec::new(), Vec::new(), 0usize, 0usize);
    for line in lines {
        frames += 1;
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), 10, "{line}");
        assert_eq!(f[1].parse::<usize>().unwrap(), frames - 1, "{line}");
        if f[2] != "labelled" {
            assert_eq!(f[2], "no_board", "{line}");
            continue;
        }
        labelled += 1;
        let t: i64 = f[0].parse().unwrap();
        let (a, b): (f64, f64) = (f[3].parse().unwrap(), f[4].parse().unwrap());
        let truth = orientation
            .iter()
            .min_by_key(|s| (s.t_utc_ns - t).abs())
            .unwrap();
        assert!((truth.t_utc_ns - t).abs() < 20_000_000, "no truth near {t}");
        da.push((a - truth.azimuth_deg).abs());
        db.push((b - truth.elevation_deg).abs());
    }
    assert_eq!(Some(frames as u64), summary["frames"].as_u64());
    let fraction = labelled as f64 / frames as f64;
    let (a50, a90) = (percentile(&mut da, 0.5), percentile(&mut da, 0.9));
    let (b50, b90) = (percentile(&mut db, 0.5), percentile(&mut db, 0.9));
    eprintln!(
        "labels: {labelled}/{frames} frames ({fraction:.3}); |alpha err| median {a50:.2} p90 \
         {a90:.2} deg; |beta err| median {b50:.2} p90 {b90:.2} deg"
    );
    assert!(fraction > 0.5, "labelled {fraction}");
    assert!(a50 < 2.0 && a90 < 5.0, "alpha {a50} {a90}");
    assert!(b50 < 2.0 && b90 < 5.0, "beta {b50} {b90}");

    // The labelled session fine-tunes the CNN (tiny budget): its windows are the samples.
    let weights = tmp.path().join("cnn.weights");
    let out = Command::new(BIN)
        .args([
            "train",
            "orien3d",
            "--pretrain-samples",
            "128",
            "--finetune-epochs",
            "2",
        ])
        .args(["--holdout", "8", "--patterns"])
        .arg(repo("config/orien3d/e51_pair_4cm.patterns.json"))
        .arg("--world-patterns")
        .arg(repo("config/orien3d/world_e51_long5.patterns.json"))
        .arg("--finetune-session")
        .arg(&session)
        .arg("--finetune-labels")
        .arg(&labels)
        .arg("--finetune-config")
        .arg(&config)
        .arg("--out")
        .arg(&weights)
        .output()
        .unwrap();
    ok(&out);
    let t: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        t["finetune_source"], "camera-labelled sessions (--finetune-session)",
        "{t}"
    );
    assert!(t["finetune_samples"].as_u64().unwrap() >= 2, "{t}");
    assert!(weights.is_file());
}

#[test]
fn labelling_refuses_a_configuration_it_cannot_use() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |config: &Path, session: &Path| {
        Command::new(BIN)
            .args(["label", "orien3d"])
            .arg(session)
            .arg("--config")
            .arg(config)
            .output()
            .unwrap()
    };
    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    // No camera calibration: 78, naming the key.
    let c = write_config(tmp.path(), None, true);
    let out = run(&c, &empty);
    assert_eq!(out.status.code(), Some(78));
    assert!(String::from_utf8_lossy(&out.stderr).contains("calibration.camera"));
    // A camera file that is not a calibration: 78, naming the file.
    let bad = tmp.path().join("camera.toml");
    std::fs::write(&bad, "format = \"something else\"\nversion = 1\n").unwrap();
    let c = write_config(tmp.path(), Some(&bad), true);
    let out = run(&c, &empty);
    assert_eq!(out.status.code(), Some(78));
    assert!(String::from_utf8_lossy(&out.stderr).contains("camera.toml"));
    // No antenna offset: 78, naming the key.
    let c = write_config(tmp.path(), Some(&bad), false);
    let out = run(&c, &empty);
    assert_eq!(out.status.code(), Some(78));
    assert!(String::from_utf8_lossy(&out.stderr).contains("antenna_in_camera_m"));
    // An out-of-range label key: 78 from the configuration's own check.
    let c = write_config(tmp.path(), Some(&bad), true);
    let text = std::fs::read_to_string(&c).unwrap() + "square_m = -1.0\n";
    std::fs::write(&c, text).unwrap();
    let out = run(&c, &empty);
    assert_eq!(out.status.code(), Some(78));
    assert!(String::from_utf8_lossy(&out.stderr).contains("label.square_m"));
}
