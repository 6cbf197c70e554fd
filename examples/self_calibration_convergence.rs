//! How many minutes of conveyor traffic the focus task's self-calibration needs from a wrong
//! start (docs/RESULTS.md, "Self-calibration").
//!
//! ```text
//! cargo run --example self_calibration_convergence -- TRAFFIC_SESSION HELDOUT_SESSION OUT [SEED]
//! ```
//!
//! 1. Starts from a wrong calibration made from the tool-made files' formats: every (port,
//!    channel) offset of the oracle table moved by a seeded uniform error in (−π/2, π/2) (a
//!    mod-π offset can be no further wrong), each antenna moved 2 cm in a seeded direction.
//! 2. Replays TRAFFIC_SESSION through the daemon's graph with `self_calibration = true`, and
//!    records every table the task puts in use (the file it writes, with the stream time in its
//!    header): its error against the simulator's true offsets (the truth is read here to score
//!    only, as `calibrate all` does: `sim::install::true_phase_offset_rad`).
//! 3. Replays HELDOUT_SESSION with the oracle RF calibration, the tool-made one
//!    (config/calibration/), the wrong start, and the self-calibrated result, and prints
//!    TPR at FPR 0.1 and the localisation error of each (`eval::evaluate`).
//!
//! The oracle (true offsets, true antenna positions in the belt frame the installer meant) is
//! written under OUT only to score against; nothing here goes into the repository.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tagsight::config::Config;
use tagsight::daemon::collect::replay_results;
use tagsight::eval::{evaluate, files::read_truth, EvalSettings};
use tagsight::fusion::focus::calibration::{AntennaEntry, AntennaFile};
use tagsight::fusion::focus::{OffsetEntry, PhaseOffsetTable};
use tagsight::sim::install;
use tagsight::sim::scene::Scene;

type Res<T> = Result<T, Box<dyn std::error::Error>>;

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// One table the task put in use.
#[derive(Debug, Clone)]
struct Applied {
    t_ns: i64,
    median_rad: f64,
    worst_rad: f64,
    antennas: Vec<(u16, [f64; 3])>,
}

fn offset_errors(scene: &Scene, t: &PhaseOffsetTable) -> (f64, f64) {
    let mut errs: Vec<f64> = t
        .entries()
        .filter_map(|e| {
            let a = scene.reader.antennas.iter().find(|a| a.port == e.antenna)?;
            Some(install::mod_pi_distance(
                e.offset_rad,
                install::true_phase_offset_rad(a.tau_ns, a.c_rad, e.frequency_hz),
            ))
        })
        .collect();
    errs.sort_by(f64::total_cmp);
    (
        errs.get(errs.len() / 2).copied().unwrap_or(f64::NAN),
        errs.last().copied().unwrap_or(f64::NAN),
    )
}

/// The header's stream time and antenna positions (written by the focus task).
fn parse_header(text: &str) -> (i64, Vec<(u16, [f64; 3])>) {
    let mut t = 0;
    let mut ants = Vec::new();
    for line in text.lines().take_while(|l| l.starts_with('#')) {
        if let Some(i) = line.find("at stream time ") {
            let rest = &line[i + 15..];
            t = rest
                .split_whitespace()
                .next()
                .and_then(|v| v.parse().ok())
                .unwrap_or(0);
        }
        if let Some(rest) = line.trim_start_matches('#').trim().strip_prefix("port ") {
            let (port, xyz) = rest.split_once(':').unwrap_or(("", ""));
            let v: Vec<f64> = xyz
                .trim()
                .trim_matches(|c| c == '[' || c == ']')
                .split(',')
                .filter_map(|s| s.trim().parse().ok())
                .collect();
            if let (Ok(p), [x, y, z]) = (port.trim().parse(), v.as_slice()) {
                ants.push((p, [*x, *y, *z]));
            }
        }
    }
    (t, ants)
}

fn config_with(
    base: &str,
    dir: &Path,
    antennas: &Path,
    offsets: &Path,
    extra: &str,
) -> Res<PathBuf> {
    let cal = repo("config/calibration");
    let text = base
        .replace(
            "camera = \"calibration/camera.toml\"",
            &format!("camera = \"{}\"", cal.join("camera.toml").display()),
        )
        .replace(
            "belt_plane = \"calibration/belt_plane.toml\"",
            &format!("belt_plane = \"{}\"", cal.join("belt_plane.toml").display()),
        )
        .replace(
            "antennas = \"calibration/antennas.toml\"",
            &format!("antennas = \"{}\"", antennas.display()),
        )
        .replace(
            "phase_offsets = \"calibration/phase_offsets.toml\"",
            &format!("phase_offsets = \"{}\"", offsets.display()),
        );
    let path = dir.join("config.toml");
    std::fs::write(&path, format!("{text}{extra}"))?;
    Ok(path)
}

fn eval_on(session: &Path, cfg_path: &Path) -> Res<serde_json::Value> {
    let cfg = Config::load(cfg_path)?;
    let task = cfg
        .tasks
        .iter()
        .find(|t| t.kind().name() == "focus")
        .ok_or("no focus task")?;
    let samples_n = match &task.spec {
        tagsight::config::TaskSpec::Focus { params, .. } => params.samples_n as usize,
        _ => 30,
    };
    let collected = replay_results(session, &cfg)?;
    let truth = read_truth(session)?;
    let settings = EvalSettings {
        method: "rf-focus-coherent".into(),
        task: Some(task.id),
        samples_n,
        epc_prefixes: task.epcs.iter().map(|p| p.as_str().to_owned()).collect(),
        ..EvalSettings::default()
    };
    let r = evaluate(&truth, &collected.results, &settings);
    Ok(serde_json::json!({
        "tpr_at_fpr_0_1": r.tpr_at_fpr_0_1,
        "auc": r.auc,
        "localization_error": r.localization_error,
        "segments": r.segments,
    }))
}

fn main() -> Res<()> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 4 {
        return Err("usage: self_calibration_convergence TRAFFIC HELDOUT OUT [SEED]".into());
    }
    let (traffic, heldout, out) = (
        PathBuf::from(&args[1]),
        PathBuf::from(&args[2]),
        PathBuf::from(&args[3]),
    );
    let seed: u64 = args.get(4).map_or(Ok(1), |s| s.parse())?;
    let scene = Scene::load(repo("config/scenes/conveyor.toml"))?;
    let shipped = PhaseOffsetTable::load(&repo("config/calibration/phase_offsets.toml"))?;
    let mark = scene
        .roi
        .as_ref()
        .and_then(|r| r.center_m)
        .unwrap_or([0.0, 0.0]);
    let to_belt = install::nominal_belt_frame(mark).inverse();

    // Oracle (to score against) and the wrong start.
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut oracle_t, mut wrong_t) = (PhaseOffsetTable::new(), PhaseOffsetTable::new());
    for e in shipped.entries() {
        let a = scene
            .reader
            .antennas
            .iter()
            .find(|a| a.port == e.antenna)
            .ok_or("port")?;
        let truth = install::true_phase_offset_rad(a.tau_ns, a.c_rad, e.frequency_hz);
        let err = rng.gen_range(-std::f64::consts::FRAC_PI_2..std::f64::consts::FRAC_PI_2);
        oracle_t.insert(OffsetEntry {
            offset_rad: truth,
            ..*e
        })?;
        wrong_t.insert(OffsetEntry {
            offset_rad: truth + err,
            ..*e
        })?;
    }
    let mut oracle_a = Vec::new();
    let mut wrong_a = Vec::new();
    for a in &scene.reader.antennas {
        let p = to_belt * Point3::from(a.position_m);
        oracle_a.push(AntennaEntry {
            port: a.port,
            position_m: [p.x, p.y, p.z],
            residual_rms_m: None,
        });
        let dir = Vector3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        )
        .normalize();
        let q = p + dir * 0.02;
        wrong_a.push(AntennaEntry {
            port: a.port,
            position_m: [q.x, q.y, q.z],
            residual_rms_m: None,
        });
    }
    let dirs = ["oracle", "wrong", "selfcal", "tools", "result"].map(|d| out.join(d));
    for d in &dirs {
        std::fs::create_dir_all(d)?;
    }
    let [oracle_d, wrong_d, selfcal_d, tools_d, result_d] = &dirs;
    oracle_t.save(&oracle_d.join("phase_offsets.toml"))?;
    AntennaFile::new(oracle_a).save(&oracle_d.join("antennas.toml"))?;
    wrong_t.save(&wrong_d.join("phase_offsets.toml"))?;
    AntennaFile::new(wrong_a).save(&wrong_d.join("antennas.toml"))?;
    let (m, w) = offset_errors(&scene, &wrong_t);
    println!("wrong start: offsets median {m:.3} rad, worst {w:.3} rad off; antennas 2 cm off");

    // 2. Self-calibration on the traffic session.
    let base = std::fs::read_to_string(repo("config/demo.toml"))?;
    let file = selfcal_d.join("phase_offsets.self.toml");
    let _ = std::fs::remove_file(&file);
    let extra = format!(
        "self_calibration = true\nself_calibration_file = \"{}\"\n",
        file.display()
    );
    let cfg_path = config_with(
        &base,
        selfcal_d,
        &wrong_d.join("antennas.toml"),
        &wrong_d.join("phase_offsets.toml"),
        &extra,
    )?;
    let cfg = Config::load(&cfg_path)?;
    let applied: Arc<Mutex<Vec<Applied>>> = Arc::default();
    let stop = Arc::new(AtomicBool::new(false));
    let watcher = {
        let (applied, stop, file, scene) =
            (applied.clone(), stop.clone(), file.clone(), scene.clone());
        std::thread::spawn(move || {
            let mut last = String::new();
            loop {
                let done = stop.load(Ordering::Relaxed);
                if let Ok(text) = std::fs::read_to_string(&file) {
                    if text != last {
                        if let Ok(t) = PhaseOffsetTable::from_toml_str(&text) {
                            let (median_rad, worst_rad) = offset_errors(&scene, &t);
                            let (t_ns, antennas) = parse_header(&text);
                            if let Ok(mut v) = applied.lock() {
                                v.push(Applied {
                                    t_ns,
                                    median_rad,
                                    worst_rad,
                                    antennas,
                                });
                            }
                            last = text;
                        }
                    }
                }
                if done {
                    break;
                }
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
        })
    };
    let collected = replay_results(&traffic, &cfg)?;
    stop.store(true, Ordering::Relaxed);
    let _ = watcher.join();
    println!(
        "traffic replay done; final self-calibration: {:?}",
        collected
            .focus
            .first()
            .and_then(|(_, c)| c.self_calibration)
    );
    let start_ns = scene.start_utc_ns;
    let applied = applied.lock().map(|v| v.clone()).unwrap_or_default();
    let truth_ants: BTreeMap<u16, Point3<f64>> = scene
        .reader
        .antennas
        .iter()
        .map(|a| (a.port, to_belt * Point3::from(a.position_m)))
        .collect();
    for a in &applied {
        let ant: Vec<String> = a
            .antennas
            .iter()
            .map(|(p, x)| {
                let d = Point3::from(*x) - truth_ants[p];
                format!(
                    "port {p} {:.1} cm off (xy {:.1}, z {:+.1})",
                    d.norm() * 100.0,
                    d.x.hypot(d.y) * 100.0,
                    d.z * 100.0
                )
            })
            .collect();
        println!(
            "applied at {:6.1} s of traffic: offsets median {:.3} rad, worst {:.3} rad from the truth; {}",
            (a.t_ns - start_ns) as f64 / 1e9,
            a.median_rad,
            a.worst_rad,
            ant.join(", ")
        );
    }
    if let Some(a) = applied.iter().find(|a| a.worst_rad < 0.1) {
        println!(
            "within 0.1 rad on every channel after {:.2} min of traffic",
            (a.t_ns - start_ns) as f64 / 60e9
        );
    } else {
        println!("never within 0.1 rad on every channel");
    }

    // 3. Held-out evaluation.
    let Some(last) = applied.last() else {
        println!("nothing applied: no held-out comparison");
        return Ok(());
    };
    std::fs::copy(&file, result_d.join("phase_offsets.toml"))?;
    AntennaFile::from_positions(last.antennas.iter().copied())
        .save(&result_d.join("antennas.toml"))?;
    let cal = repo("config/calibration");
    for (name, d, ants, offs) in [
        (
            "oracle RF calibration",
            oracle_d,
            oracle_d.join("antennas.toml"),
            oracle_d.join("phase_offsets.toml"),
        ),
        (
            "tool-made (config/calibration)",
            tools_d,
            cal.join("antennas.toml"),
            cal.join("phase_offsets.toml"),
        ),
        (
            "wrong start",
            wrong_d,
            wrong_d.join("antennas.toml"),
            wrong_d.join("phase_offsets.toml"),
        ),
        (
            "self-calibrated",
            result_d,
            result_d.join("antennas.toml"),
            result_d.join("phase_offsets.toml"),
        ),
    ] {
        let p = config_with(&base, d, &ants, &offs, "")?;
        let r = eval_on(&heldout, &p)?;
        println!("held-out, {name}: {r}");
    }
    Ok(())
}
