//! `tagsight simulate`: a scene becomes a session directory whose capture is a genuine LLRP
//! conversation; replaying it returns exactly the reads the simulated client received; the same
//! scene and seed give the same bytes; tshark dissects the capture.

mod common;

use std::path::Path;
use std::process::Command;

use common::{assert_success, tagsight};
use tagsight::sim::scene::Scene;
use tagsight::source::replay::Session;

fn conveyor(seconds: f64) -> Scene {
    Scene::shipped_with_overrides("conveyor", &[format!("duration_s={seconds}")]).unwrap()
}

async fn simulate(dir: &Path, seconds: f64) -> tagsight::sim::session::SimSummary {
    tagsight::sim::session::simulate(conveyor(seconds), "conveyor", dir)
        .await
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn replay_returns_exactly_the_reads_the_simulation_produced() {
    let dir = tempfile::tempdir().unwrap();
    let summary = simulate(dir.path(), 3.0).await;
    assert_eq!(summary.frames, 90, "3 s at 30 fps");
    assert!(summary.reads > 100, "{} reads", summary.reads);
    let session = Session::open(dir.path()).unwrap();
    let replayed: Vec<llrp::TagRead> = session.reads().iter().map(|r| r.read).collect();
    let mut simulated = summary.tag_reads.clone();
    // Replay orders by the reader's first-seen time; the client received them in report order,
    // which is the same order for one report per read.
    simulated.sort_by_key(|r| r.first_seen_utc_us);
    assert_eq!(replayed.len(), simulated.len());
    assert_eq!(replayed, simulated);
    // Every read carries a frequency from the China table and a virtual-time stamp inside
    // the scene's 3 s.
    let start_us = (conveyor(3.0).start_utc_ns / 1000) as u64;
    for r in &replayed {
        let f = r.frequency_hz.unwrap();
        assert!((920_625_000..=924_375_000).contains(&f) && (f - 920_625_000) % 250_000 == 0);
        let t = r.first_seen_utc_us.unwrap();
        assert!(t >= start_us && t <= start_us + 3_000_000);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn same_scene_and_seed_same_bytes() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    simulate(a.path(), 1.0).await;
    simulate(b.path(), 1.0).await;
    for f in [
        "reader.pcap",
        "video.avi",
        "frames.csv",
        "truth.json",
        "manifest.toml",
        "scene.toml",
    ] {
        let x = std::fs::read(a.path().join(f)).unwrap();
        let y = std::fs::read(b.path().join(f)).unwrap();
        assert!(
            x == y,
            "{f} differs between two runs of the same scene and seed"
        );
    }
    // And another seed changes the RF noise, hence the capture.
    let c = tempfile::tempdir().unwrap();
    let scene = Scene::shipped_with_overrides("conveyor", &["duration_s=1.0", "seed=2"]).unwrap();
    tagsight::sim::session::simulate(scene, "conveyor", c.path())
        .await
        .unwrap();
    let x = std::fs::read(a.path().join("reader.pcap")).unwrap();
    let z = std::fs::read(c.path().join("reader.pcap")).unwrap();
    assert!(x != z, "a different seed gave the same capture");
}

#[test]
fn simulated_capture_dissects_cleanly_in_tshark() {
    if !common::tshark_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(common::BIN)
        .args(["simulate", "conveyor", "--duration", "2", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let reads = summary["reads"].as_u64().unwrap();
    let t = Command::new("tshark")
        .arg("-r")
        .arg(dir.path().join("reader.pcap"))
        .args([
            "-d",
            "tcp.port==5084,llrp",
            "-T",
            "fields",
            "-E",
            "occurrence=a",
        ])
        .args([
            "-E",
            "aggregator=|",
            "-e",
            "llrp.param.epc",
            "-e",
            "_ws.expert.message",
        ])
        .output()
        .unwrap();
    assert!(t.status.success(), "{}", String::from_utf8_lossy(&t.stderr));
    let text = String::from_utf8_lossy(&t.stdout);
    let mut epcs = 0;
    for line in text.lines() {
        let (epc, expert) = line.split_once('\t').unwrap_or((line, ""));
        epcs += epc.split('|').filter(|e| !e.is_empty()).count() as u64;
        for m in expert.split('|').filter(|m| !m.is_empty()) {
            // The known Doppler quirk of tshark 4.0 (R420 notes) and TCP connection notes.
            let known = m.contains("12 bytes decoded, but 14 bytes claimed")
                || m.starts_with("Connection establish")
                || m.starts_with("Connection finish")
                || m.contains("connection closing")
                || m.contains("Connection reset");
            assert!(known, "tshark: {m}");
        }
    }
    assert_eq!(epcs, reads, "tshark saw a different number of tag reports");
}

#[test]
fn a_bad_scene_or_override_fails_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let run = |args: &[&str]| {
        Command::new(common::BIN)
            .arg("simulate")
            .args(args)
            .arg("--out")
            .arg(dir.path())
            .output()
            .unwrap()
    };
    // A misspelt override path.
    let out = run(&["conveyor", "--set", "world.belt.sped_mps=0.2"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("world.belt.sped_mps"), "{err}");
    // An impossible value.
    let out = run(&["conveyor", "--set", "camera.fps=0"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("camera.fps"), "{err}");
    // An unknown key in a scene file.
    let bad = dir.path().join("bad.toml");
    let text = tagsight::sim::scene::shipped_text("cart")
        .unwrap()
        .replace("[camera]", "[camera]\nzoom = 2");
    std::fs::write(&bad, text).unwrap();
    let out = run(&[bad.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("zoom") && err.contains("bad.toml"), "{err}");
    assert_ne!(out.status.code(), Some(101), "no panic");
}

/// `simulate --out DIR` never silently writes over a session: a simulated one needs `--force`,
/// a recorded one (manifest `origin = "recorded"`) is refused even with it. It says on stderr
/// how long the session will be when `--duration` is not given.
#[test]
fn simulate_refuses_to_overwrite_a_session_without_force_and_a_recorded_one_always() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("s");
    let d = dir.to_str().unwrap();
    let args = ["simulate", "conveyor", "--out", d, "--duration", "0.2"];
    let first = tagsight(&args);
    assert_success(&first, "simulate");
    let again = tagsight(&args);
    let err = String::from_utf8_lossy(&again.stderr);
    assert_eq!(again.status.code(), Some(1), "{err}");
    assert!(err.contains("--force"), "{err}");
    let mut forced = args.to_vec();
    forced.push("--force");
    assert_success(&tagsight(&forced), "simulate --force");
    let manifest = dir.join("manifest.toml");
    let text = std::fs::read_to_string(&manifest).unwrap();
    std::fs::write(&manifest, format!("origin = \"recorded\"\n{text}")).unwrap();
    let out = tagsight(&forced);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("recorded"), "{err}");
    // Without --duration it says how long it will be.
    let out = tagsight(&[
        "simulate",
        "conveyor",
        "--out",
        tmp.path().join("t").to_str().unwrap(),
        "--set",
        "duration_s=0.2",
    ]);
    assert_success(&out, "simulate");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("0.2 s (the scene's duration_s"), "{err}");
}

/// A session says how it was made: the manifest lists every override in the order applied
/// (`--seed` and `--duration` as the `--set`s they stand for), and `scene.toml` is the
/// effective scene, which reads back to the same world.
#[test]
fn a_session_records_its_overrides_and_its_effective_scene() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("s");
    let out = tagsight(&[
        "simulate",
        "conveyor",
        "--out",
        dir.to_str().unwrap(),
        "--seed",
        "4",
        "--duration",
        "0.2",
        "--set",
        "world.belt.speed_mps=0.3",
    ]);
    assert_success(&out, "simulate");
    let manifest = std::fs::read_to_string(dir.join("manifest.toml")).unwrap();
    assert!(
        manifest.contains(
            "overrides = [\"seed=4\", \"duration_s=0.2\", \"world.belt.speed_mps=0.3\"]\n"
        ),
        "{manifest}"
    );
    let written = Scene::load(dir.join("scene.toml")).unwrap();
    let expected = Scene::shipped_with_overrides(
        "conveyor",
        &["seed=4", "duration_s=0.2", "world.belt.speed_mps=0.3"],
    )
    .unwrap();
    assert_eq!(written, expected);
    // The session still replays (scene.toml is beside it, not in its way).
    assert_success(&tagsight(&["replay", dir.to_str().unwrap()]), "replay");
}

/// The manifest binds the session to its capture (length and CRC-32): a `reader.pcap` copied
/// in from another session is refused, naming it.
#[test]
fn a_capture_from_another_session_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    for (dir, seed) in [(&a, "1"), (&b, "2")] {
        let out = tagsight(&[
            "simulate",
            "conveyor",
            "--out",
            dir.to_str().unwrap(),
            "--duration",
            "0.5",
            "--seed",
            seed,
        ]);
        assert_success(&out, "simulate");
    }
    let manifest = std::fs::read_to_string(a.join("manifest.toml")).unwrap();
    assert!(manifest.contains("capture_crc32 = "), "{manifest}");
    assert_success(&tagsight(&["replay", a.to_str().unwrap()]), "replay a");
    std::fs::copy(b.join("reader.pcap"), a.join("reader.pcap")).unwrap();
    let out = tagsight(&["replay", a.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("reader.pcap") && err.contains("another session"),
        "{err}"
    );
}
