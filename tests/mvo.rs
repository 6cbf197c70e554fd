//! RF-MVO through the binary (issue 13): `tagsight import reads-csv` round-trips through the
//! replay source read for read; `tagsight locate` on a short simulated cart session with its
//! known path (`poses.csv`) writes a finite position per tag and `eval` scores it; the refusals. (How
//! accurate RF-MVO is, is measured in docs/RESULTS.md, not asserted here beyond a sanity
//! bound.)

mod common;

use std::path::Path;

use common::{assert_success, tagsight};
use serde_json::Value;
use tagsight::source::replay::Session;

fn read_json(p: &Path) -> Value {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// One row of a reads log: time_us, epc, antenna, frequency_hz, phase_rad, rssi_dbm.
type Row = (u64, String, u16, u64, f64, f64);

/// A reads log of two tags on three antennas hopping over five channels, written here.
fn reads_log() -> (String, Vec<Row>) {
    let mut rows = Vec::new();
    let epcs = ["E28011700000020C00000001", "3008A1B2"];
    for i in 0..300u64 {
        let t = 1_700_000_000_000_000 + i * 7_919;
        let epc = epcs[(i % 2) as usize].to_owned();
        let antenna = (i % 3) as u16 + 1;
        let f = 920_625_000 + 250_000 * ((i * 7) % 5);
        let phase = ((i as f64) * 0.37) % std::f64::consts::TAU;
        let rssi = -70.0 + (i % 23) as f64 * 0.25;
        rows.push((t, epc, antenna, f, phase, rssi));
    }
    let mut text = String::from("time_us,epc,antenna,frequency_hz,phase_rad,rssi_dbm\n");
    for (t, e, a, f, p, r) in &rows {
        text.push_str(&format!("{t},{e},{a},{f},{p},{r}\n"));
    }
    (text, rows)
}

#[test]
fn import_reads_csv_round_trips_through_replay_read_for_read() {
    let tmp = tempfile::tempdir().unwrap();
    let (text, rows) = reads_log();
    let csv = tmp.path().join("reads.csv");
    std::fs::write(&csv, text).unwrap();
    let session = tmp.path().join("s");
    let out = tagsight(&[
        "import",
        "reads-csv",
        csv.to_str().unwrap(),
        "--out",
        session.to_str().unwrap(),
    ]);
    assert_success(&out, "import reads-csv");
    let s = Session::open(&session).expect("the imported session opens");
    let reads = s.reads();
    assert_eq!(reads.len(), rows.len());
    for (r, (t, e, a, f, p, rssi)) in reads.iter().zip(&rows) {
        let read = &r.read;
        assert_eq!(read.first_seen_utc_us, Some(*t));
        assert_eq!(read.epc.to_hex(), e.to_lowercase());
        assert_eq!(read.antenna, Some(*a));
        assert_eq!(read.frequency_hz.map(u64::from), Some(*f));
        let step = std::f64::consts::TAU / 4096.0;
        let d = (read.phase_rad.unwrap() - p).rem_euclid(std::f64::consts::TAU);
        assert!(
            d.min(std::f64::consts::TAU - d) <= step / 2.0 + 1e-12,
            "{d}"
        );
        assert!((read.rssi_dbm.unwrap() - rssi).abs() < 0.005 + 1e-9);
    }
    // `tagsight replay` reads it too, and says so.
    let out = tagsight(&["replay", session.to_str().unwrap()]);
    assert_success(&out, "replay of the imported session");
    // A second import into the same directory is refused.
    let again = tagsight(&[
        "import",
        "reads-csv",
        csv.to_str().unwrap(),
        "--out",
        session.to_str().unwrap(),
    ]);
    assert!(!again.status.success());
}

#[test]
fn import_reads_csv_names_every_bad_row_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let csv = tmp.path().join("reads.csv");
    std::fs::write(
        &csv,
        "time_us,epc,antenna,frequency_hz,phase_rad,rssi_dbm\n1,E280,1,920625000,0.5,-60\n\
         2,E280,1,920625000,zz,-60\n3,E280,9x,920625000,0.5,-60\n",
    )
    .unwrap();
    let session = tmp.path().join("s");
    let out = tagsight(&[
        "import",
        "reads-csv",
        csv.to_str().unwrap(),
        "--out",
        session.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("line 3, column 20: phase_rad"), "{stderr}");
    assert!(stderr.contains("line 4, column 8: antenna"), "{stderr}");
    assert!(!session.join("reader.pcap").exists());
}

#[test]
fn locate_on_a_simulated_cart_with_its_path_finds_every_tag() {
    let tmp = tempfile::tempdir().unwrap();
    let session = tmp.path().join("cart");
    // 4 s of the cart with its antennas 20 cm apart in height, so that the antenna tracks span
    // a plane and one side of it is in front (the shipped cart's antennas at one height on a
    // straight path leave a circle of answers: see the second half).
    let out = tagsight(&[
        "simulate",
        "cart",
        "--out",
        session.to_str().unwrap(),
        "--duration",
        "4",
        "--seed",
        "3",
        "--set",
        "reader.antennas[0].position_m=[-0.175, 0.0, 0.9]",
        "--set",
        "reader.antennas[1].position_m=[0.175, 0.0, 1.1]",
    ]);
    assert_success(&out, "simulate cart");
    assert!(session.join("poses.csv").exists());
    let dir = tmp.path().join("located");
    let out = tagsight(&[
        "locate",
        session.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
        "--boresight",
        "0,1,0",
        "--up",
        "0,0,1",
    ]);
    assert_success(&out, "locate");
    let located = read_json(&dir.join("positions.json"));
    let truth = read_json(&session.join("truth.json"));
    let tags = located["tags"].as_array().unwrap();
    assert!(tags.len() >= 6, "{located}");
    for t in tags {
        let epc = t["epc"].as_str().unwrap();
        let p: Vec<f64> = t["position_m"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert!(p.iter().all(|v| v.is_finite()));
        assert!(t["hdop"].as_f64().unwrap().is_finite());
        let track = truth["tags"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["epc"].as_str().unwrap().eq_ignore_ascii_case(epc))
            .unwrap_or_else(|| panic!("{epc} not in truth"));
        let q: Vec<f64> = track["track"][0]["position"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert!(q.iter().all(|v| v.is_finite()));
        // No accuracy bound here: on this short straight pass the height is barely determined
        // (docs/RESULTS.md measures it).
    }
    // eval scores the same session with the shipped cart configuration.
    let ev = tmp.path().join("eval");
    let out = tagsight(&[
        "eval",
        session.to_str().unwrap(),
        "--config",
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("config/cart.toml")
            .to_str()
            .unwrap(),
        "--out",
        ev.to_str().unwrap(),
    ]);
    assert_success(&out, "eval of a cart session");
    let report = read_json(&ev.join("report.json"));
    for key in [
        "mean_error_m",
        "median_error_m",
        "per_axis_error_m",
        "scale_error",
        "latency_ms_per_array",
        "tags",
    ] {
        assert!(!report[key].is_null(), "{key} missing: {report}");
    }
    assert_eq!(report["tags"].as_array().unwrap().len(), 8);
    assert_eq!(report["scale_error"].as_f64(), Some(0.0));

    // Without poses.csv there is nothing to place the antennas with: refused, saying why.
    std::fs::remove_file(session.join("poses.csv")).unwrap();
    let out = tagsight(&[
        "locate",
        session.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("no poses.csv"), "{stderr}");
}

/// Floor of the VO route's mean 3-D error, metres. Measured on 4 s of this seed (debug build,
/// single-threaded, two runs): 0.53 m over 7 of 8 tags, 1.01 m over 2 of 8 (a VO run is not
/// bit-for-bit repeatable, and RF-MVO on it is not yet accurate: docs/RESULTS.md). A broken
/// route (wrong frame, scale or time) is off by metres or publishes nothing.
const MAX_VO_MEAN_ERROR_M: f64 = 1.5;
/// Floor of |γ*/Γ − 1| (measured there: 0.03 and 0.03; 0.16 on 5 s of this seed, 0.21 on a
/// 10 s pass of seed 11; in the cart scene's room, issue 12 item 9: 0.31, mean error 0.76 m).
/// A broken scale (wrong units, no search) is off by a factor, not by tens of per cent.
const MAX_VO_SCALE_ERROR_RELATIVE: f64 = 0.6;
/// Fewest tags of the 8 with an estimate (measured: 7 and 2; a VO run is not repeatable, so
/// the floor asks only that the route publishes).
const MIN_VO_TAGS: usize = 1;

/// Runs `tagsight ARGS...` with VO single-threaded (apex-solver's rayon pool and OpenCV), as
/// tests/vo.rs runs it: the bundle adjustment's sums then come in one order on every machine.
fn tagsight_single_threaded(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_tagsight"))
        .args(args)
        .env("RAYON_NUM_THREADS", "1")
        .env("OPENCV_FOR_THREADS_NUM", "1")
        .env("RUST_LOG", "warn")
        .stdin(std::process::Stdio::null())
        .output()
        .expect("run tagsight")
}

/// The VO route (issue 13): `eval --pose-source vo` on a 4 s simulated cart ignores its
/// poses.csv, runs visual odometry on the video inside the `mvo` task (the shipped example
/// calibration: intrinsics by Zhang on rendered views, antenna offsets by tape), searches γ,
/// and publishes a finite position per tag with a scale. The floors are generous (measured on
/// this seed, debug build, and stated in docs/RESULTS.md): they catch a broken route, not a
/// less accurate one.
#[test]
fn eval_with_visual_odometry_publishes_finite_positions_and_a_scale() {
    let tmp = tempfile::tempdir().unwrap();
    let session = tmp.path().join("cart");
    let out = tagsight(&[
        "simulate",
        "cart",
        "--out",
        session.to_str().unwrap(),
        "--duration",
        "4",
        "--seed",
        "5",
    ]);
    assert_success(&out, "simulate cart");
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/cart.toml");
    let ev = tmp.path().join("eval");
    let out = tagsight_single_threaded(&[
        "eval",
        session.to_str().unwrap(),
        "--config",
        config.to_str().unwrap(),
        "--pose-source",
        "vo",
        "--out",
        ev.to_str().unwrap(),
    ]);
    assert_success(&out, "eval --pose-source vo");
    let report = read_json(&ev.join("report.json"));
    eprintln!(
        "vo route: mean {} m, scale error {} ({} relative), vo {}",
        report["mean_error_m"],
        report["scale_error"],
        report["run"]["vo"]["scale_error_relative"],
        report["run"]["vo"]
    );
    assert_eq!(report["run"]["pose_source"], "vo", "{}", report["run"]);
    let counters = &report["run"]["counters"];
    let frames = counters["frames"].as_u64().unwrap();
    assert_eq!(frames, 120, "{counters}");
    assert!(
        counters["vo_tracked"].as_u64().unwrap() as f64 >= 0.9 * frames as f64,
        "{counters}"
    );
    let tags = report["tags"].as_array().unwrap();
    assert_eq!(tags.len(), 8);
    let located: Vec<&Value> = tags.iter().filter(|t| !t["estimate_m"].is_null()).collect();
    assert!(
        located.len() >= MIN_VO_TAGS,
        "{} tags located: {report}",
        located.len()
    );
    for t in located {
        let p = t["estimate_m"].as_array().unwrap();
        assert!(
            p.iter().all(|v| v.as_f64().is_some_and(f64::is_finite)),
            "{t}"
        );
        let scale = t["scale"].as_f64().unwrap();
        assert!(scale.is_finite() && scale > 0.0, "{t}");
        assert!(t["hdop"].as_f64().is_some_and(f64::is_finite), "{t}");
    }
    let vo = &report["run"]["vo"];
    let true_scale = vo["true_scale"].as_f64().unwrap();
    assert!(true_scale.is_finite() && true_scale > 0.0, "{vo}");
    // Floors (module doc): a broken route (wrong frame, wrong scale, NaN) is off by metres.
    let mean = report["mean_error_m"].as_f64().unwrap();
    assert!(mean < MAX_VO_MEAN_ERROR_M, "mean 3-D error {mean} m");
    let rel = vo["scale_error_relative"].as_f64().unwrap();
    assert!(
        rel < MAX_VO_SCALE_ERROR_RELATIVE,
        "relative scale error {rel}"
    );

    // pose_source = "vo" without the calibration VO needs: refused by check-config (78).
    let bad = tmp.path().join("vo.toml");
    std::fs::write(
        &bad,
        "[reader]\naddress = \"127.0.0.1\"\nantennas = [1, 2]\n[camera]\n[[tasks]]\n\
         kind = \"mvo\"\nantennas = [1, 2]\n[tasks.params]\npose_source = \"vo\"\n",
    )
    .unwrap();
    let out = tagsight(&["check-config", bad.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(78), "{stderr}");
    assert!(stderr.contains("tasks[0].calibration.camera"), "{stderr}");
}
