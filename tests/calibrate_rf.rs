//! `tagsight calibrate antennas` and `calibrate phase-offsets` through the binary, against
//! the simulator's truth: antenna positions from the scene file, hardware phase offsets from
//! the simulator's own model (`sim::channel::hardware_phase_rad` + `tag_phase_rad` of the
//! scene's ports, reduced mod π as Eq. 3.6 leaves a reported phase), tag positions from
//! `truth.json`. Nothing here is compared with numbers the calibration code produced.

mod common;

use std::f64::consts::PI;
use std::path::{Path, PathBuf};
use std::process::Command;

use nalgebra::{Point3, Unit, Vector3};
use num_complex::Complex64;
use serde_json::Value;

use tagsight::fusion::focus::calibration::{
    calibrate_with_reflector, AntennaFile, ReflectorRead, ReflectorSession, StepDirection, TagPair,
};
use tagsight::fusion::focus::offsets::PhaseOffsetTable;
use tagsight::sim::channel::{
    backscatter_channel, hardware_phase_rad, rssi_dbm_from_channel, tag_phase_rad, Antenna,
    AntennaPort, Reflector, Tag, TagElectrical,
};
use tagsight::sim::scene::Scene;

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

const CAL_SCENE: &str = "config/scenes/phase-calibration.toml";

/// Runs the binary; returns stdout as JSON, or panics with stderr.
fn run_json(args: &[&str]) -> Value {
    let out = Command::new(common::BIN).args(args).output().unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    serde_json::from_str(text.lines().last().unwrap_or("")).unwrap()
}

/// |a − b| mod π, in [0, π/2].
fn mod_pi_err(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(PI);
    d.min(PI - d)
}

/// The offset the simulator applies on `port` at `f`, as Eq. 3.6 leaves it: mod π of the
/// hardware phase plus the (H47's default) tag phase.
fn true_offset(scene: &Scene, port: u16, f: f64) -> f64 {
    let a = scene
        .reader
        .antennas
        .iter()
        .find(|a| a.port == port)
        .unwrap_or_else(|| panic!("no port {port} in the scene"));
    let hw = AntennaPort {
        delay_s: a.tau_ns * 1e-9,
        phase_offset_rad: a.c_rad,
        ..AntennaPort::default()
    };
    (hardware_phase_rad(f, &hw) + tag_phase_rad(f, &TagElectrical::default())).rem_euclid(PI)
}

/// China channel `ch` (1-based): thesis Sec. 3.3.1, 920.625 MHz + 250 kHz steps.
fn china_hz(ch: u16) -> f64 {
    920.625e6 + 250e3 * f64::from(ch - 1)
}

/// Every number in two TOML values, in document order, with the key path: the files the
/// tools write compared number by number (comments, strings and key order aside).
fn numbers(v: &toml::Value, path: &str, out: &mut Vec<(String, f64)>) {
    match v {
        toml::Value::Float(f) => out.push((path.to_owned(), *f)),
        toml::Value::Integer(i) => out.push((path.to_owned(), *i as f64)),
        toml::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                numbers(x, &format!("{path}[{i}]"), out);
            }
        }
        toml::Value::Table(t) => {
            for (k, x) in t {
                numbers(x, &format!("{path}.{k}"), out);
            }
        }
        _ => {}
    }
}

/// Asserts that two TOML files hold the same keys with the same numbers within `tol`.
fn assert_same_numbers(a: &Path, b: &Path, tol: f64) {
    let parse =
        |p: &Path| -> toml::Value { toml::from_str(&std::fs::read_to_string(p).unwrap()).unwrap() };
    let (mut x, mut y) = (Vec::new(), Vec::new());
    numbers(&parse(a), "", &mut x);
    numbers(&parse(b), "", &mut y);
    assert_eq!(
        x.iter().map(|(k, _)| k).collect::<Vec<_>>(),
        y.iter().map(|(k, _)| k).collect::<Vec<_>>(),
        "{} vs {}",
        a.display(),
        b.display()
    );
    for ((k, u), (_, v)) in x.iter().zip(&y) {
        assert!(
            (u - v).abs() <= tol * (1.0 + u.abs()),
            "{} vs {}: {k} = {u} vs {v}",
            a.display(),
            b.display()
        );
    }
}

/// The belt frame the shipped calibration means (src/sim/install.rs nominal_belt_frame): the
/// board's, origin on the ROI centre, x along the belt, z down into it.
fn scene_in_belt_frame(p: [f64; 3]) -> Point3<f64> {
    tagsight::sim::install::nominal_belt_frame([0.0, 0.0]).inverse() * Point3::from(p)
}

#[test]
fn the_shipped_antennas_are_the_tools_output_on_the_shipped_tape_measurements() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("antennas.toml");
    let meas = repo("config/calibration/antenna_measurements.toml");
    let summary = run_json(&[
        "calibrate",
        "antennas",
        "--measurements",
        meas.to_str().unwrap(),
        "--example",
        "--out",
        out.to_str().unwrap(),
    ]);
    // The shipped file is what the tool makes of the shipped measurements.
    let shipped = repo("config/calibration/antennas.toml");
    assert_same_numbers(&out, &shipped, 1e-9);
    let got = AntennaFile::load(&out).unwrap();
    assert!(got.example() && AntennaFile::load(&shipped).unwrap().example());
    let scene = Scene::shipped("conveyor").unwrap();
    assert_eq!(got.antennas.len(), scene.reader.antennas.len());
    for a in &scene.reader.antennas {
        // Within an installer's error of the scene (seeds 1-8 of `calibrate all`: 3-11 cm;
        // the tape's 2.4 cm sigma grows through the geometry of Eq. 3.36), and the fit's
        // residual says the spheres do not quite meet.
        let want = scene_in_belt_frame(a.position_m);
        let e = got.get(a.port).unwrap();
        let err = (Point3::from(e.position_m) - want).norm();
        assert!(err < 0.15, "port {}: {err} m off", a.port);
        let r = e.residual_rms_m.unwrap();
        assert!((0.0..0.05).contains(&r), "port {}: residual {r}", a.port);
    }
    let ports = summary["antennas"].as_array().unwrap();
    assert_eq!(ports.len(), 2);
    assert!(ports.iter().all(|p| p["distances"] == 4));

    // The measurements are what they say they are: the scene's distances plus a tape's error
    // (σ 2.43 cm: within 5 σ here), read to the millimetre; never the exact distances.
    let text = std::fs::read_to_string(&meas).unwrap();
    let file: toml::Table = toml::from_str(&text).unwrap();
    assert_eq!(file["example"].as_bool(), Some(true));
    let mut off_by_more_than_a_mm = 0;
    for ant in file["antenna"].as_array().unwrap() {
        let port = ant["port"].as_integer().unwrap() as u16;
        let pos = scene_in_belt_frame(
            scene
                .reader
                .antennas
                .iter()
                .find(|a| a.port == port)
                .unwrap()
                .position_m,
        );
        for m in ant["measurements"].as_array().unwrap() {
            let c: Vec<f64> = m["corner"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_float().unwrap())
                .collect();
            assert_eq!(c[2], 0.0, "a belt-plane corner");
            let d = m["distance_m"].as_float().unwrap();
            let exact = (pos - Point3::new(c[0], c[1], c[2])).norm();
            assert!((d - exact).abs() <= 0.12, "{d} vs {exact}");
            if (d - exact).abs() > 0.001 {
                off_by_more_than_a_mm += 1;
            }
            assert!(((d * 1000.0).round() - d * 1000.0).abs() < 1e-6, "{d}: mm");
        }
    }
    assert!(off_by_more_than_a_mm >= 6, "the tape has no error?");
}

#[test]
fn too_few_corners_fail_naming_the_port() {
    let dir = tempfile::tempdir().unwrap();
    let meas = dir.path().join("m.toml");
    std::fs::write(
        &meas,
        "format = \"tagsight-antenna-measurements\"\nversion = 1\nframe = \"belt\"\n\
         [[antenna]]\nport = 3\nmeasurements = [{ corner = [0.0, 0.0, 0.0], distance_m = 1.8 }, \
         { corner = [0.5, 0.0, 0.0], distance_m = 1.87 }]\n",
    )
    .unwrap();
    let out = Command::new(common::BIN)
        .args(["calibrate", "antennas", "--measurements"])
        .arg(&meas)
        .arg("--out")
        .arg(dir.path().join("a.toml"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("antenna port 3") && err.contains("too few"),
        "{err}"
    );
    assert!(!dir.path().join("a.toml").exists());
}

/// The override that empties the calibration scene's room (`[clutter]`): the method checks
/// below run in an anechoic room, where a method's own error shows alone. In the scene's room
/// (40 scatterers, src/sim/clutter.rs) the same sessions give: known distances with exact
/// inputs, worst entry 0.32 rad off mod π; the reflector method, distances up to 0.47 m off
/// and offsets a median 1.21 rad off (measured 2026-12-25; docs/RESULTS.md, "The room").
const ANECHOIC: &str = "clutter.scatterers=0";

/// Simulates the calibration scene into `dir` with `sets` overrides.
fn simulate(dir: &Path, sets: &[String]) {
    let mut args: Vec<String> = vec![
        "simulate".into(),
        repo(CAL_SCENE).to_string_lossy().into_owned(),
        "--out".into(),
        dir.to_string_lossy().into_owned(),
    ];
    for s in sets {
        args.push("--set".into());
        args.push(s.clone());
    }
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    run_json(&argv);
}

/// Each tag's (static) position in a session's truth.json.
fn truth_positions(session: &Path) -> Vec<(String, [f64; 3])> {
    let truth: Value =
        serde_json::from_str(&std::fs::read_to_string(session.join("truth.json")).unwrap())
            .unwrap();
    truth["tags"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            let track = t["track"].as_array().unwrap();
            let p = |i: usize| -> [f64; 3] {
                let v = track[i]["position"].as_array().unwrap();
                [0, 1, 2].map(|k| v[k].as_f64().unwrap())
            };
            assert_eq!(p(0), p(track.len() - 1), "the rig is static");
            (t["epc"].as_str().unwrap().to_owned(), p(0))
        })
        .collect()
}

#[test]
fn known_distances_recover_the_offsets_the_simulator_applied() {
    // One 32 s session (every China channel once, 2 s dwell) of the conveyor's reader with the
    // thesis' three-tag rig; the placements file is written from truth.json.
    let dir = tempfile::tempdir().unwrap();
    let session = dir.path().join("kd");
    simulate(&session, &[ANECHOIC.to_owned()]);
    let mut placements = String::from("format = \"tagsight-known-distances\"\nversion = 1\n");
    for (epc, p) in truth_positions(&session) {
        placements.push_str(&format!(
            "[[placement]]\nepc = \"{epc}\"\nposition_m = [{}, {}, {}]\n",
            p[0], p[1], p[2]
        ));
    }
    let pfile = dir.path().join("placements.toml");
    std::fs::write(&pfile, placements).unwrap();
    // The antennas where the scene has them (world frame, as truth.json's positions): this
    // checks the method with exact inputs; the shipped files carry an installer's errors.
    let scene = Scene::load(repo(CAL_SCENE)).unwrap();
    let mut antennas =
        String::from("format = \"tagsight-antenna-positions\"\nversion = 1\nframe = \"belt\"\n");
    for a in &scene.reader.antennas {
        let p = a.position_m;
        antennas.push_str(&format!(
            "[[antenna]]\nport = {}\nposition_m = [{}, {}, {}]\n",
            a.port, p[0], p[1], p[2]
        ));
    }
    let afile = dir.path().join("antennas.toml");
    std::fs::write(&afile, antennas).unwrap();
    let out = dir.path().join("phase_offsets.toml");
    let summary = run_json(&[
        "calibrate",
        "phase-offsets",
        session.to_str().unwrap(),
        "--known-distances",
        pfile.to_str().unwrap(),
        "--antennas",
        afile.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let table = PhaseOffsetTable::load(&out).unwrap();
    assert!(!table.example(), "not asked for --example");
    assert_eq!(table.len(), 32, "2 ports x 16 channels");
    let mut worst: f64 = 0.0;
    for port in [1u16, 2] {
        for ch in 1..=16u16 {
            let f = china_hz(ch);
            let got = table
                .offset(port, ch, f)
                .unwrap_or_else(|| panic!("port {port} channel {ch} missing"));
            worst = worst.max(mod_pi_err(got, true_offset(&scene, port, f)));
        }
    }
    // Tolerance: 0.15 rad mod π for every entry. ≈ 90 reads per entry at σ ≈ 0.013 rad give a
    // standard error of ~0.002 rad, but the session visits each channel once, and each visit
    // shifts the channel's phase by its own offset (R420 notes: a median 0.04 rad between two
    // visits, σ = 0.042 rad per visit; src/sim/field.rs): the worst of 32 entries is then
    // about 2.5σ (measured 0.107 rad; 0.0025 rad before the shift was simulated).
    assert!(worst < 0.15, "worst entry {worst} rad off");
    println!("known distances: worst entry {worst:.4} rad off mod pi");
    assert_eq!(summary["method"], "known-distances");
    assert_eq!(summary["skipped"]["unplaced"], 0);
    assert_eq!(summary["ports"]["1"]["channels"], 16);
    // The header says how the table was made.
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.starts_with("# Hardware phase offsets"), "{text}");
    assert!(text.contains("# Command: tagsight calibrate phase-offsets"));
}

#[test]
fn the_shipped_phase_offsets_are_the_tools_output_on_the_shipped_placements() {
    // The calibration scene's reader is the conveyor's, key for key...
    let conveyor = Scene::shipped("conveyor").unwrap();
    let cal = Scene::load(repo(CAL_SCENE)).unwrap();
    assert_eq!(cal.reader, conveyor.reader);
    // ... the shipped table is what the tool makes of the calibration scene's session with
    // the shipped placements and antennas (as `calibrate all` made it) ...
    let dir = tempfile::tempdir().unwrap();
    let session = dir.path().join("known-distances");
    simulate(&session, &[]);
    let out = dir.path().join("phase_offsets.toml");
    run_json(&[
        "calibrate",
        "phase-offsets",
        session.to_str().unwrap(),
        "--known-distances",
        repo("config/calibration/phase_calibration_placements.toml")
            .to_str()
            .unwrap(),
        "--antennas",
        repo("config/calibration/antennas.toml").to_str().unwrap(),
        "--example",
        "--out",
        out.to_str().unwrap(),
    ]);
    let shipped = repo("config/calibration/phase_offsets.toml");
    assert_same_numbers(&out, &shipped, 1e-9);
    let table = PhaseOffsetTable::load(&shipped).unwrap();
    assert!(table.example());
    assert_eq!(table.len(), 32);
    // ... and it is off the simulator's offsets by what the installer's errors make of it: a
    // distance error δ (antennas up to ~10 cm, the rig ~1 cm) shifts every channel of a port
    // by about 4πfδ/c alike (4π · 3.75 MHz · 0.1 m / c = 0.016 rad across the band), and the
    // room's multipath adds a part that differs per channel (measured: spread 0.16 rad on
    // port 1 in the scene's room; below 0.004 rad in an anechoic one). Bound: 0.35 rad.
    for port in [1u16, 2] {
        let errs: Vec<f64> = (1..=16u16)
            .map(|ch| {
                let f = china_hz(ch);
                table.offset(port, ch, f).unwrap() - true_offset(&conveyor, port, f)
            })
            .collect();
        let first = errs[0];
        let spread = errs
            .iter()
            .map(|e| {
                let d = (e - first).rem_euclid(PI);
                d.min(PI - d)
            })
            .fold(0.0, f64::max);
        println!(
            "shipped offsets, port {port}: error {:.3} rad mod pi, spread over channels {spread:.4} rad",
            mod_pi_err(first, 0.0)
        );
        assert!(spread < 0.35, "port {port}: spread {spread} rad");
    }
    let text = std::fs::read_to_string(&shipped).unwrap();
    assert!(text.contains("calibrate all") && text.contains("# Command: "));
}

#[test]
fn calibrate_all_regenerates_the_shipped_files_and_prints_their_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("calibration");
    let work = dir.path().join("work");
    let phase_scene = repo(CAL_SCENE);
    let summary = run_json(&[
        "calibrate",
        "all",
        "--out",
        out.to_str().unwrap(),
        "--work",
        work.to_str().unwrap(),
        "--seed",
        "1",
        "--phase-scene",
        phase_scene.to_str().unwrap(),
    ]);
    for f in [
        "camera.toml",
        "belt_plane.toml",
        "antenna_measurements.toml",
        "antennas.toml",
        "phase_calibration_placements.toml",
        "phase_offsets.toml",
    ] {
        let made = out.join(f);
        let text = std::fs::read_to_string(&made).unwrap();
        assert!(
            text.contains("Example calibration made from a simulated session; replace it"),
            "{f}"
        );
        assert!(text.contains("example = true"), "{f}");
        // The same numbers as the shipped file (OpenCV's and our arithmetic, same inputs).
        assert_same_numbers(&made, &repo("config/calibration").join(f), 1e-6);
    }
    let e = &summary["error_vs_truth"];
    for key in [
        &e["camera"]["fx_px"],
        &e["camera"]["distortion_worst_px"],
        &e["belt_plane"]["camera_position_m"],
        &e["belt_plane"]["box_top_on_belt_worst_m"],
        &e["antennas"]["1"]["error_m"],
        &e["antennas"]["2"]["error_m"],
        &e["phase_offsets"]["1"]["median_rad"],
        &e["phase_offsets"]["2"]["median_rad"],
    ] {
        assert!(key.as_f64().is_some_and(f64::is_finite), "{e}");
    }
    // Bad input: a seed that is not a number, a phase scene that is not there.
    let bad = Command::new(common::BIN)
        .args(["calibrate", "all", "--out"])
        .arg(dir.path().join("x"))
        .args(["--work"])
        .arg(dir.path().join("w"))
        .args(["--phase-scene", "/nonexistent/scene.toml"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("/nonexistent/scene.toml"));
}

/// The reflector plan of the calibration scene: the reference, then `positions` sessions with
/// the reflector 5 cm further from the antennas each time (Sec. 3.5.3: from 70 cm, moved away).
fn reflector_plan(positions: usize) -> String {
    let steps = vec!["0.05"; positions - 1].join(", ");
    let mut p = format!(
        "format = \"tagsight-reflector-calibration\"\nversion = 1\nstep_direction = \"increasing\"\n\
         steps_m = [{steps}]\n\
         tags = [\"E28011700000020C00000001\", \"E28011700000020C00000002\", \"E28011700000020C00000003\"]\n\
         [[pair]]\na = \"E28011700000020C00000001\"\nb = \"E28011700000020C00000002\"\nseparation_m = 0.16\n\
         [[pair]]\na = \"E28011700000020C00000002\"\nb = \"E28011700000020C00000003\"\nseparation_m = 0.16\n\
         [[session]]\nname = \"ref\"\n"
    );
    for k in 0..positions {
        p.push_str(&format!("[[session]]\nname = \"x{k}\"\nposition = {k}\n"));
    }
    p
}

/// Reflector height at position `k`: 70 cm below the antennas (z = 1.8), then 5 cm lower each.
fn reflector_z(k: usize) -> f64 {
    1.10 - 0.05 * k as f64
}

#[test]
fn the_reflector_method_at_the_r420_notes_noise() {
    // The thesis' setup (Sec. 3.5.3) in the simulator: reference session plus six reflector
    // positions, 8 s each (4 channels: keeps the test short). The finding, pinned: distances come
    // out within 10 cm, far from the ~1 cm the thesis reports, and the offsets they give are
    // no better than a guess. See docs/ARCHITECTURE.md ("The reflector method is
    // ill-conditioned") and config/calibration/README.md for the measured numbers.
    let positions = 6;
    let dir = tempfile::tempdir().unwrap();
    let dur = "duration_s=8.0".to_owned();
    simulate(&dir.path().join("ref"), &[dur.clone(), ANECHOIC.to_owned()]);
    for k in 0..positions {
        simulate(
            &dir.path().join(format!("x{k}")),
            &[
                dur.clone(),
                ANECHOIC.to_owned(),
                "reflectors[0].mu=0.8".into(),
                format!("reflectors[0].position_m=[0.0, 0.0, {}]", reflector_z(k)),
            ],
        );
    }
    let plan = dir.path().join("plan.toml");
    std::fs::write(&plan, reflector_plan(positions)).unwrap();
    let out = dir.path().join("refl.toml");
    let mut args: Vec<String> = vec!["calibrate".into(), "phase-offsets".into()];
    args.push(dir.path().join("ref").to_string_lossy().into_owned());
    for k in 0..positions {
        args.push(
            dir.path()
                .join(format!("x{k}"))
                .to_string_lossy()
                .into_owned(),
        );
    }
    for a in [
        "--reflector",
        plan.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ] {
        args.push(a.into());
    }
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let summary = run_json(&argv);

    let scene = Scene::load(repo(CAL_SCENE)).unwrap();
    let truth = truth_positions(&dir.path().join("ref"));
    let mut worst_d: f64 = 0.0;
    for ant in summary["antennas"].as_array().unwrap() {
        let port = ant["antenna"].as_u64().unwrap() as u16;
        let a = Point3::from(
            scene
                .reader
                .antennas
                .iter()
                .find(|x| x.port == port)
                .unwrap()
                .position_m,
        );
        for d in ant["distances"].as_array().unwrap() {
            let epc = d["epc"].as_str().unwrap();
            let (_, p) = truth
                .iter()
                .find(|(e, _)| e.eq_ignore_ascii_case(epc))
                .unwrap();
            let want = (a - Point3::from(*p)).norm();
            let got = d["distance_m"].as_f64().unwrap();
            println!("reflector: port {port} tag {epc}: d0 {got:.4} m, truth {want:.4} m");
            worst_d = worst_d.max((got - want).abs());
        }
    }
    let table = PhaseOffsetTable::load(&out).unwrap();
    let mut errs: Vec<f64> = table
        .entries()
        .map(|e| mod_pi_err(e.offset_rad, true_offset(&scene, e.antenna, e.frequency_hz)))
        .collect();
    errs.sort_by(f64::total_cmp);
    println!(
        "reflector: worst d0 error {worst_d:.3} m; offsets: {} entries, median error {:.3} rad, worst {:.3} rad",
        errs.len(),
        errs[errs.len() / 2],
        errs[errs.len() - 1]
    );
    assert_eq!(table.len(), 8, "2 ports x 4 channels");
    assert!(worst_d < 0.10, "worst d0 error {worst_d} m");
}

/// Port 1's reflector session of the rig: six positions 5 cm apart, adjacent tags paired.
fn rig_session(reads: Vec<ReflectorRead>) -> ReflectorSession {
    ReflectorSession {
        antenna: 1,
        steps_m: vec![0.05; 5],
        step_direction: StepDirection::Increasing,
        pairs: vec![
            TagPair {
                a: 0,
                b: 1,
                separation_m: 0.16,
            },
            TagPair {
                a: 1,
                b: 2,
                separation_m: 0.16,
            },
        ],
        reads,
    }
}

/// The reflector method on the simulator's noise-free channel for the rig under one antenna:
/// the worst d0 error, m.
fn noise_free_reflector_error(mu: f64, isotropic: bool) -> f64 {
    let mut antenna = Antenna::thesis(
        Point3::new(-0.175, 0.0, 1.8),
        Unit::new_normalize(Vector3::new(0.0, 0.0, -1.0)),
    );
    if isotropic {
        antenna.pattern = tagsight::sim::channel::AntennaPattern::Isotropic;
    }
    let tags: Vec<Tag> = [-0.16, 0.0, 0.16]
        .iter()
        .map(|&y| {
            Tag::h47(
                Point3::new(0.0, y, 1.37),
                Unit::new_normalize(Vector3::new(1.0, 0.0, 0.0)),
            )
        })
        .collect();
    let positions = 6;
    let mut reads = Vec::new();
    for ch in 1..=4u16 {
        let f = china_hz(ch);
        for (i, tag) in tags.iter().enumerate() {
            for k in std::iter::once(None).chain((0..positions).map(Some)) {
                let refl: Vec<Reflector> = k
                    .map(|k| Reflector {
                        position: Point3::new(0.0, 0.0, reflector_z(k)),
                        mu,
                        phi: PI,
                    })
                    .into_iter()
                    .collect();
                let h = backscatter_channel(f, &antenna, tag, &refl, &[]).unwrap();
                reads.push(ReflectorRead {
                    tag: i,
                    channel: ch,
                    frequency_hz: f,
                    position: k,
                    // PR-ASK sign reversal (Eq. 3.6 undoes it), no π flip, no noise.
                    phase_report_rad: (-h.arg()).rem_euclid(2.0 * PI),
                    rssi_dbm: rssi_dbm_from_channel(h, f, 30.0),
                });
            }
        }
    }
    let cal = calibrate_with_reflector(&rig_session(reads)).unwrap();
    let mut worst: f64 = 0.0;
    for d in &cal.distances {
        let want = (antenna.position - tags[d.tag].position).norm();
        println!(
            "noise-free reflector: tag {}: d0 {:.4} m, truth {want:.4} m",
            d.tag, d.distance_m
        );
        worst = worst.max((d.distance_m - want).abs());
    }
    println!("noise-free reflector (mu {mu}, isotropic {isotropic}): worst d0 error {worst:.4} m");
    assert_eq!(cal.distances.len(), 3);
    worst
}

#[test]
fn the_reflector_method_without_noise_on_the_simulators_channel() {
    // The same geometry through the simulator's channel (Eq. 3.1, product form: the reflected
    // path squared is in it; the antenna's cos^q pattern) with no reader noise or quantisation.
    // The finding, pinned (deterministic): the method is off by centimetres before any noise,
    // because Eq. 3.15 drops the second-order term (|w|² with w = μ d0/d1 ≈ 0.4 at μ = 0.8)
    // and assumes one antenna gain for the direct and the reflected path (here they leave the
    // antenna 10-29° apart: the rig's end and middle tags see gain ratios 6.6 % apart), and the
    // pair solve multiplies such errors by 1/|ρ − 1| ≈ 15 (d0 45.8 vs 43 cm, the thesis' rig).
    let with_pattern = noise_free_reflector_error(0.8, false);
    assert!((0.05..0.15).contains(&with_pattern), "{with_pattern}");
    // Without the pattern and with a weak reflector (|w|² ≈ 0.002), still centimetres.
    let weak_isotropic = noise_free_reflector_error(0.1, true);
    assert!((0.03..0.12).contains(&weak_isotropic), "{weak_isotropic}");
}

#[test]
fn the_reflector_method_is_exact_on_the_thesis_first_order_model() {
    // The same rig and reflector positions, the channel written from the thesis' Eq. 3.15
    // (one dominant reflection, first order, same antenna gain on both paths), no noise: the
    // method and the plan's geometry are right, to 0.1 mm.
    let a = Point3::new(-0.175, 0.0, 1.8);
    let tags: Vec<Point3<f64>> = [-0.16, 0.0, 0.16]
        .iter()
        .map(|&y| Point3::new(0.0, y, 1.37))
        .collect();
    let mut reads = Vec::new();
    for ch in 1..=4u16 {
        let f = china_hz(ch);
        let k = 2.0 * PI * f / 299_792_458.0;
        for (i, t) in tags.iter().enumerate() {
            let d0 = (a - t).norm();
            for x in std::iter::once(None).chain((0..6).map(Some)) {
                let mut h = Complex64::from_polar(1.0 / (d0 * d0), 2.0 * k * d0 + 1.0);
                if let Some(x) = x {
                    let w = Point3::new(0.0, 0.0, reflector_z(x));
                    let d1 = (a - w).norm() + (w - t).norm();
                    h *= Complex64::new(1.0, 0.0)
                        + Complex64::from_polar(2.0 * 0.8 * d0 / d1, k * (d1 - d0) + PI);
                }
                reads.push(ReflectorRead {
                    tag: i,
                    channel: ch,
                    frequency_hz: f,
                    position: x,
                    phase_report_rad: (-h.arg()).rem_euclid(2.0 * PI),
                    rssi_dbm: 20.0 * h.norm().log10(),
                });
            }
        }
    }
    let cal = calibrate_with_reflector(&rig_session(reads)).unwrap();
    assert_eq!(cal.distances.len(), 3);
    for d in &cal.distances {
        let want = (a - tags[d.tag]).norm();
        assert!((d.distance_m - want).abs() < 1e-4, "{d:?} vs {want}");
    }
}
