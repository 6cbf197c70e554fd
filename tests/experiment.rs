//! `tagsight experiment focus` through the binary: its refusals, before anything is simulated
//! (a full run takes minutes in release; the plan, scene variants, pooling and files are tested
//! in `src/eval/experiment/` and `src/cli/experiment.rs`, the results are in docs/RESULTS.md).

mod common;

use std::path::Path;

use common::tagsight;

fn run(args: &[&str]) -> (Option<i32>, String) {
    let out = tagsight(args);
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn bad_arguments_and_configurations_are_refused_before_any_session_is_made() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("exp");
    let o = out.to_str().unwrap();
    let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/demo.toml");
    let demo = demo.to_str().unwrap();
    // A session length that is no length.
    let (code, err) = run(&[
        "experiment",
        "focus",
        "--out",
        o,
        "--duration=0",
        "--config",
        demo,
    ]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("--duration"), "{err}");
    // No seeds.
    let (code, err) = run(&[
        "experiment",
        "focus",
        "--out",
        o,
        "--seeds",
        "0",
        "--config",
        demo,
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--seeds"), "{err}");
    // No configuration: required, nothing relative to the working directory assumed.
    let (code, err) = run(&["experiment", "focus", "--out", o]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--config"), "{err}");
    // A bad configuration exits 78, as everywhere, naming the key.
    let bad = tmp.path().join("bad.toml");
    std::fs::write(&bad, "[reader]\nfoo = 1\n").unwrap();
    let (code, err) = run(&[
        "experiment",
        "focus",
        "--out",
        o,
        "--config",
        bad.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(78), "{err}");
    assert!(err.contains("foo"), "{err}");
    // A configuration without a focus task.
    let reads_only = tmp.path().join("reads.toml");
    let text = std::fs::read_to_string(demo).unwrap();
    let head = text.split("# RF-Focus over the belt").next().unwrap();
    std::fs::write(&reads_only, head).unwrap();
    let (code, err) = run(&[
        "experiment",
        "focus",
        "--out",
        o,
        "--seeds",
        "1",
        "--duration",
        "1",
        "--config",
        reads_only.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("no focus task"), "{err}");
    assert!(
        !out.join("sessions")
            .read_dir()
            .is_ok_and(|mut d| d.next().is_some()),
        "no session simulated"
    );
}

/// `experiment family` refuses the same way, before anything is simulated.
#[test]
fn the_family_experiment_refuses_bad_arguments_and_configurations_first() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("fam");
    let o = out.to_str().unwrap();
    let demo = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/demo.toml");
    let demo = demo.to_str().unwrap();
    let (code, err) = run(&[
        "experiment",
        "family",
        "--out",
        o,
        "--duration=0",
        "--config",
        demo,
    ]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("--duration"), "{err}");
    let (code, err) = run(&[
        "experiment",
        "family",
        "--out",
        o,
        "--train",
        "0",
        "--config",
        demo,
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--train"), "{err}");
    let bad = tmp.path().join("bad.toml");
    std::fs::write(&bad, "[reader]\nfoo = 1\n").unwrap();
    let (code, err) = run(&[
        "experiment",
        "family",
        "--out",
        o,
        "--config",
        bad.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(78), "{err}");
    let reads_only = tmp.path().join("reads.toml");
    let text = std::fs::read_to_string(demo).unwrap();
    std::fs::write(
        &reads_only,
        text.split("# RF-Focus over the belt").next().unwrap(),
    )
    .unwrap();
    let (code, err) = run(&[
        "experiment",
        "family",
        "--out",
        o,
        "--config",
        reads_only.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("no focus task"), "{err}");
    assert!(!out.join("sessions").exists(), "no session simulated");
}
