//! The focus task's self-calibration through the daemon's graph (`replay_results`) on a
//! simulated traffic session: from offsets wrong by up to π/2 on every (port, channel), the
//! task puts a converged estimate in use, writes it, and the estimate fits the traffic better
//! than the wrong start. The session is simulated here (90 s of `conveyor-traffic`): minutes
//! of CPU in a debug build, so the test is ignored by default
//! (`cargo test --test self_calibration -- --ignored`). The short test of the same wiring is
//! `daemon::focus::tests::a_wrong_offset_start_self_calibrates_from_traffic` (hand-made
//! frames, no vision); the figures are the example `self_calibration_convergence`'s
//! (docs/RESULTS.md, "Self-calibration").

use std::path::{Path, PathBuf};
use std::process::Command;

use tagsight::config::Config;
use tagsight::daemon::collect::replay_results;
use tagsight::fusion::focus::calibration::self_calibration::SelfCalState;
use tagsight::fusion::focus::{OffsetEntry, PhaseOffsetTable};
use tagsight::sim::install;
use tagsight::sim::scene::Scene;

const BIN: &str = env!("CARGO_BIN_EXE_tagsight");

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

#[test]
#[ignore = "simulates and replays 90 s of traffic: minutes in a debug build"]
fn a_wrong_offset_start_converges_on_simulated_traffic() {
    let dir = tempfile::tempdir().unwrap();
    let session = dir.path().join("traffic");
    let st = Command::new(BIN)
        .args(["simulate", "config/scenes/conveyor-traffic.toml", "--out"])
        .arg(&session)
        .args(["--duration", "90", "--seed", "301"])
        .current_dir(repo(""))
        .status()
        .unwrap();
    assert!(st.success());

    // The wrong start: the tool-made table with every entry moved by a spread of errors in
    // (−π/2, π/2).
    let tools = PhaseOffsetTable::load(&repo("config/calibration/phase_offsets.toml")).unwrap();
    let mut wrong = PhaseOffsetTable::new();
    for (i, e) in tools.entries().enumerate() {
        let err = ((i as f64 * 0.618) % 1.0 - 0.5) * std::f64::consts::PI * 0.98;
        wrong
            .insert(OffsetEntry {
                offset_rad: e.offset_rad + err,
                ..*e
            })
            .unwrap();
    }
    let wrong_path = dir.path().join("wrong.toml");
    wrong.save(&wrong_path).unwrap();
    let out = dir.path().join("self.toml");
    let cal = repo("config/calibration");
    let cfg_text = std::fs::read_to_string(repo("config/demo.toml"))
        .unwrap()
        .replace("\"calibration/", &format!("\"{}/", cal.display()))
        .replace(
            &format!("\"{}/phase_offsets.toml\"", cal.display()),
            &format!("\"{}\"", wrong_path.display()),
        );
    let cfg_path = dir.path().join("config.toml");
    std::fs::write(
        &cfg_path,
        format!(
            "{cfg_text}self_calibration = true\nself_calibration_file = \"{}\"\n",
            out.display()
        ),
    )
    .unwrap();
    let cfg = Config::load(&cfg_path).unwrap();
    let collected = replay_results(&session, &cfg).unwrap();
    let health = collected
        .focus
        .first()
        .and_then(|(_, c)| c.self_calibration)
        .expect("self-calibration on");
    assert!(health.applied >= 1, "{health:?}");
    assert!(
        matches!(
            health.state,
            SelfCalState::Converged | SelfCalState::Converging
        ),
        "{health:?}"
    );
    assert!(health.residual_rms_rad <= health.loaded_residual_rms_rad + 1e-9);
    let written = std::fs::read_to_string(&out).unwrap();
    assert!(written.starts_with("# Hardware phase offsets"));
    let table = PhaseOffsetTable::from_toml_str(&written).unwrap();
    // Closer to the simulator's offsets than the wrong start (the truth scores only).
    let scene = Scene::load(repo("config/scenes/conveyor.toml")).unwrap();
    let median_error = |t: &PhaseOffsetTable| {
        let mut e: Vec<f64> = t
            .entries()
            .map(|e| {
                let a = scene
                    .reader
                    .antennas
                    .iter()
                    .find(|a| a.port == e.antenna)
                    .unwrap();
                install::mod_pi_distance(
                    e.offset_rad,
                    install::true_phase_offset_rad(a.tau_ns, a.c_rad, e.frequency_hz),
                )
            })
            .collect();
        e.sort_by(f64::total_cmp);
        e[e.len() / 2]
    };
    assert!(
        median_error(&table) < median_error(&wrong),
        "{} vs {}",
        median_error(&table),
        median_error(&wrong)
    );
}
