//! `tagsight eval` through the binary: a short simulated conveyor session, the demo
//! configuration's focus task run over it by replay, the files it writes and their sanity.
//! (How accurate RF-Focus is, is not asserted here; the evaluation's arithmetic is tested on
//! hand-made cases in `src/eval/tests.rs`.)

mod common;

use std::path::{Path, PathBuf};

use common::{assert_success, json_lines, tagsight};
use serde_json::Value;

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

fn read_json(p: &Path) -> Value {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn is_rate_or_null(v: &Value) -> bool {
    v.is_null() || v.as_f64().is_some_and(|x| (0.0..=1.0).contains(&x))
}

#[test]
fn eval_on_a_simulated_session_writes_a_sane_report_and_both_plots() {
    let tmp = tempfile::tempdir().unwrap();
    let session = tmp.path().join("session");
    // 5 s of the conveyor with the belt starting 0.75 m before the ROI centre (not 1.5 m), so
    // that boxes cross the ROI within the session and there are positive trials.
    let out = tagsight(&[
        "simulate",
        "conveyor",
        "--out",
        session.to_str().unwrap(),
        "--duration",
        "5",
        "--set",
        "world.belt.origin_m=[-0.75, 0.0, 0.0]",
    ]);
    assert_success(&out, "simulate");
    let out_dir = tmp.path().join("eval");
    let out = tagsight(&[
        "eval",
        session.to_str().unwrap(),
        "--config",
        repo("config/demo.toml").to_str().unwrap(),
        "--method",
        "tagvision",
        "--out",
        out_dir.to_str().unwrap(),
        "--video",
        tmp.path().join("annotated.avi").to_str().unwrap(),
    ]);
    assert_success(&out, "eval");
    let summary = json_lines(&out);
    assert_eq!(summary.len(), 1, "one summary line");
    // --video: every frame of the session written, some with boxes drawn.
    let video = &summary[0]["video"];
    assert_eq!(video["frames_written"], video["frames_read"], "{video}");
    assert_eq!(video["undecodable"], 0, "{video}");
    assert!(video["annotated"].as_u64().unwrap() > 0, "{video}");
    assert!(
        std::fs::metadata(tmp.path().join("annotated.avi"))
            .unwrap()
            .len()
            > 0
    );

    let truth = read_json(&session.join("truth.json"));
    let report = read_json(&out_dir.join("report.json"));
    for key in [
        "method",
        "tpr_at_fpr_0_1",
        "localization_error",
        "roc",
        "frames",
        "tags",
        "auc",
        "segments",
        "samples_n",
        "config",
    ] {
        assert!(report.get(key).is_some(), "report.json has no {key:?}");
    }
    // --method reached the task that ran, and the report says so.
    assert_eq!(report["method"], "tagvision");
    assert_eq!(report["config"]["task"]["params"]["method"], "tagvision");
    assert_eq!(summary[0]["method"], "tagvision");
    // Frames: every truth frame.
    let truth_frames = truth["frames"].as_array().unwrap().len();
    assert_eq!(report["frames"].as_u64(), Some(truth_frames as u64));
    assert_eq!(report["samples_n"], 30, "demo.toml's samples_n");
    // Rates within [0, 1]; with boxes in the ROI and false-positive tags outside it there
    // are both classes, so the headline numbers exist.
    let segs = &report["segments"];
    assert!(
        segs["positive"].as_u64().unwrap() > 0,
        "no positive trial: {segs}"
    );
    assert!(
        segs["negative"].as_u64().unwrap() > 0,
        "no negative trial: {segs}"
    );
    for key in ["tpr_at_fpr_0_1", "localization_error", "auc"] {
        assert!(report[key].is_number(), "{key} = {}", report[key]);
        assert!(is_rate_or_null(&report[key]), "{key} = {}", report[key]);
    }
    let roc = report["roc"].as_array().unwrap();
    assert!(
        roc.len() >= 3,
        "an ROC has at least its two ends and one score"
    );
    for p in roc {
        assert!(p["threshold"].is_number(), "{p}");
        assert!(
            is_rate_or_null(&p["tpr"]) && is_rate_or_null(&p["fpr"]),
            "{p}"
        );
    }
    assert_eq!(
        (roc[0]["tpr"].as_f64(), roc[0]["fpr"].as_f64()),
        (Some(0.0), Some(0.0))
    );
    let last = roc.last().unwrap();
    assert_eq!(
        (last["tpr"].as_f64(), last["fpr"].as_f64()),
        (Some(1.0), Some(1.0))
    );
    // Every truth tag the task looks at (the demo task takes E2801170000002...: all 15) is in
    // the report, decided or listed as undecided.
    let tags: Vec<&str> = report["tags"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["epc"].as_str().unwrap())
        .collect();
    for t in truth["tags"].as_array().unwrap() {
        let epc = t["epc"].as_str().unwrap();
        assert!(tags.contains(&epc), "{epc} missing from the report's tags");
    }
    // Both plots are PNG files.
    for png in ["roc.png", "error_cdf.png"] {
        let bytes = std::fs::read(out_dir.join(png)).unwrap();
        assert!(
            bytes.starts_with(b"\x89PNG\r\n\x1a\n"),
            "{png} is not a PNG"
        );
    }
}

#[test]
fn eval_refuses_what_it_cannot_evaluate_naming_why() {
    let tmp = tempfile::tempdir().unwrap();
    let empty = tmp.path().join("no-truth");
    std::fs::create_dir(&empty).unwrap();
    let out_dir = tmp.path().join("out");
    let demo = repo("config/demo.toml");
    let run = |extra: &[&str], config: &Path| {
        let mut args = vec![
            "eval",
            empty.to_str().unwrap(),
            "--out",
            out_dir.to_str().unwrap(),
            "--config",
            config.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let out = tagsight(&args);
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    // A session without truth.json (a recorded one, say).
    let (code, err) = run(&[], &demo);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("truth.json"), "{err}");
    // A task that is not a focus task, and one that does not exist.
    let (code, err) = run(&["--task", "reads"], &demo);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("reads") && err.contains("conveyor-focus"),
        "{err}"
    );
    let (code, err) = run(&["--task", "nope"], &demo);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("nope"), "{err}");
    // A bad configuration exits 78, as everywhere.
    let bad = tmp.path().join("bad.toml");
    std::fs::write(&bad, "[reader]\nfoo = 1\n").unwrap();
    let (code, err) = run(&[], &bad);
    assert_eq!(code, Some(78), "{err}");
    // An unknown method is refused by the argument parser, listing the known ones.
    let (code, err) = run(&["--method", "magic"], &demo);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("rf-focus") && err.contains("rssi-diff"),
        "{err}"
    );
    assert!(
        !out_dir.exists(),
        "nothing written when nothing was evaluated"
    );
}

/// A session whose scene has no tagged object in view (a cart session) is refused by `eval`
/// and by `replay --config` with a focus task, saying why, before anything runs.
#[test]
fn a_cart_session_is_refused_by_eval_and_by_a_focus_replay() {
    let tmp = tempfile::tempdir().unwrap();
    let session = tmp.path().join("cart");
    let out = tagsight(&[
        "simulate",
        "cart",
        "--out",
        session.to_str().unwrap(),
        "--duration",
        "1",
    ]);
    assert_success(&out, "simulate cart");
    let demo = repo("config/demo.toml");
    let out = tagsight(&[
        "eval",
        session.to_str().unwrap(),
        "--config",
        demo.to_str().unwrap(),
        "--out",
        tmp.path().join("ev").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("`cart`") && err.contains("mvo"), "{err}");
    assert!(!tmp.path().join("ev/report.json").exists());
    let out = tagsight(&[
        "replay",
        session.to_str().unwrap(),
        "--config",
        demo.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("conveyor-focus") && err.contains("`cart`"),
        "{err}"
    );
    assert!(out.stdout.is_empty(), "nothing replayed");
}
