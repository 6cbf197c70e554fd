//! The accuracy floor of RF-Focus, end to end: a simulated conveyor session (the thesis' Sec.
//! 3.5.4 setup: five tagged boxes through the ROI, ten false-positive tags outside it), the
//! demo configuration's focus task run over it by replay through the daemon's graph, judged
//! against the simulator's `truth.json` by `tagsight eval`. The demo configuration uses the
//! tool-made example calibration (`config/calibration/`, `make calibrate`: an installer's
//! errors, issue 12), so the floors are set a margin under what that calibration measures here
//! (far below what the simulator's exact calibration gives, docs/RESULTS.md), so that they hold
//! for any honest change and fail when the pipeline breaks (a sign error, proposals off the
//! objects, the sync pairing the wrong reads). The headline numbers come from the runner, not
//! from here.

mod common;

use std::path::{Path, PathBuf};

use common::{assert_success, tagsight};
use serde_json::Value;

fn repo(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)
}

fn eval(session: &Path, method: &str, out: &Path) -> Value {
    let run = tagsight(&[
        "eval",
        session.to_str().unwrap(),
        "--config",
        repo("config/demo.toml").to_str().unwrap(),
        "--method",
        method,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_success(&run, "eval");
    let text = std::fs::read_to_string(out.join("report.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn number(report: &Value, key: &str) -> f64 {
    report[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} = {}", report[key]))
}

#[test]
fn rf_focus_recognises_and_localises_the_boxes_on_a_simulated_conveyor() {
    let tmp = tempfile::tempdir().unwrap();
    let session = tmp.path().join("session");
    // 15 s with the belt starting 0.75 m before the ROI centre (not 1.5 m): every box crosses
    // the ROI within the session. Seed 7 is not one the experiment runner reports.
    let out = tagsight(&[
        "simulate",
        "conveyor",
        "--out",
        session.to_str().unwrap(),
        "--duration",
        "15",
        "--seed",
        "7",
        "--set",
        "world.belt.origin_m=[-0.75, 0.0, 0.0]",
    ]);
    assert_success(&out, "simulate");

    let ours = eval(&session, "rf-focus-coherent", &tmp.path().join("coherent"));
    let thesis = eval(&session, "rf-focus", &tmp.path().join("rf-focus"));
    let summary = |r: &Value| {
        format!(
            "TPR@0.1 {:.3}, AUC {:.3}, localisation error {:.3}, segments {}",
            number(r, "tpr_at_fpr_0_1"),
            number(r, "auc"),
            number(r, "localization_error"),
            r["segments"]
        )
    };
    println!("rf-focus-coherent: {}", summary(&ours));
    println!("rf-focus:          {}", summary(&thesis));

    // Enough trials of both kinds for the rates to mean something.
    for r in [&ours, &thesis] {
        assert!(
            r["segments"]["positive"].as_u64().unwrap() >= 10,
            "{}",
            summary(r)
        );
        assert!(
            r["segments"]["negative"].as_u64().unwrap() >= 50,
            "{}",
            summary(r)
        );
        let missed = r["missed_roi_tags"].as_array().map_or(0, Vec::len);
        assert_eq!(missed, 0, "{}: {}", summary(r), r["missed_roi_tags"]);
    }
    // Measured when written (2026-12-14): TPR 0.78, AUC 0.87, error 0.26 (ours); AUC 0.76,
    // error 0.43 (the thesis' score). With the majority ROI rule and chain_samples = 60
    // (2026-12-15): ours TPR 0.889, AUC 0.959, error 0.115; the thesis' unchanged. Both with
    // the simulator's exact calibration. With the tool-made calibration of issue 12 (`make
    // calibrate`, seed 1: antennas 7.3 and 3.0 cm off, offsets 0.33 and 0.58 rad off;
    // 2026-12-18): ours TPR 0.500, AUC 0.715, error 0.538; the thesis' TPR 0.389, AUC 0.696,
    // error 0.853. The floors below are set from those, a margin under each; chance is AUC 0.5,
    // TPR 0.1 at FPR 0.1. (The check that ours beats the thesis' AUC is gone: with the
    // tool-made calibration the margin is 0.02, too small to be a floor.) With the room's
    // clutter (issue 12 item 9: 40 diffuse scatterers, src/sim/clutter.rs) and the
    // calibration remade in that room (2026-12-25): ours TPR 0.188, AUC 0.614, error 0.605;
    // the thesis' TPR 0.438, AUC 0.829, error 0.783. The same session in an anechoic room
    // (`--set clutter.scatterers=0`): ours 0.611 / 0.813 / 0.315, the thesis' 0.333 / 0.681 /
    // 0.774: the room's multipath, not its effect on the calibration, takes ours down
    // (docs/RESULTS.md, "The room"). Floors a margin under the room's figures.
    assert!(number(&ours, "auc") >= 0.55, "{}", summary(&ours));
    assert!(
        number(&ours, "localization_error") <= 0.8,
        "{}",
        summary(&ours)
    );
    assert!(number(&thesis, "auc") >= 0.7, "{}", summary(&thesis));
    assert!(
        number(&thesis, "localization_error") <= 0.95,
        "{}",
        summary(&thesis)
    );
}
