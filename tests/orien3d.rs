//! RF-Orien3D (thesis ch. 5) on the committed pattern files, and its untrusted inputs: the
//! pattern file and the CNN's weights file give typed errors naming the file (and the field),
//! never a panic; `tagsight train orien3d` end to end on a tiny budget (the weights it writes
//! load back).

use std::path::{Path, PathBuf};
use std::process::Command;

use burn::tensor::Device;
use num_complex::Complex64;
use tagsight::antenna::file::{self, PatternFileError};
use tagsight::fusion::orien3d::cnn::{self, infer, WeightsError};
use tagsight::fusion::orien3d::model::PairModel;
use tagsight::fusion::orien3d::multipath::feature_image_eq_5_14;
use tagsight::fusion::orien3d::spectrum::{estimate_eq_5_11, orientation_spectrum_eq_5_6};

const BIN: &str = env!("CARGO_BIN_EXE_tagsight");
const PATTERNS: &str = "config/orien3d/e51_pair_4cm.patterns.json";
const WORLD: &str = "config/orien3d/world_e51_long5.patterns.json";

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

fn model() -> PairModel {
    let set = file::load(&repo(PATTERNS)).expect("committed pattern file");
    PairModel::from_pattern_set(&set, 1.027, std::f64::consts::PI).expect("a pair's patterns")
}

#[test]
fn committed_patterns_give_the_thesis_grid_and_a_spectrum_that_vanishes_at_the_truth() {
    let m = model();
    assert_eq!((m.n_azimuth(), m.n_elevation()), (46, 23));
    assert!((m.spacing_m - 0.04).abs() < 1e-12);
    // Both files are pairs of the same grid (the world is the estimator's stand-in).
    let w = file::load(&repo(WORLD)).expect("committed world pattern file");
    let w = PairModel::from_pattern_set(&w, 0.9, 3.05).expect("world pair");
    assert_eq!((w.n_azimuth(), w.n_elevation()), (46, 23));

    // The model's own noiseless fingerprints without multipath: Eq. 5.6 is 0 at the truth, and
    // Eq. 5.11's argmin is a cell the coupling model cannot tell from it (ℙ ≈ 0 there too);
    // most of the time it is the truth itself.
    let (mut exact, mut n) = (0, 0);
    for a in (2..46).step_by(5) {
        for e in (1..23).step_by(4) {
            let fp = m.fingerprint(a, e, Complex64::new(0.0, 0.0));
            let spec = orientation_spectrum_eq_5_6(&m, &fp);
            assert!(spec[a * 23 + e] < 1e-9, "ℙ at the truth ({a}, {e})");
            let p = estimate_eq_5_11(&m, &fp).expect("a finite spectrum");
            assert!(p.value < 1e-6, "{p:?}");
            exact += usize::from(p.cell == (a, e));
            n += 1;
        }
    }
    assert!(2 * exact > n, "{exact} of {n} recovered exactly");

    // Eq. 5.13–5.14 at the truth with a multipath term: it is found, ρ channel = ρ_m.
    let hm = Complex64::from_polar(0.3, 1.0);
    let fp = m.fingerprint(13, 7, hm);
    let img = feature_image_eq_5_14(&m, &fp).expect("image");
    assert!((img.at(2, 13, 7) - 0.3).abs() < 1e-5);
    assert!((img.at(0, 13, 7) - ((1f32.cos() + 1.0) / 2.0)).abs() < 1e-5);
}

#[test]
fn a_bad_pattern_file_is_a_typed_error_naming_the_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(repo(PATTERNS)).unwrap();
    let path = dir.path().join("bad.patterns.json");
    // A field of the wrong type.
    let bad = text.replacen(
        "\"frequency_hz\": 920625000.0",
        "\"frequency_hz\": \"x\"",
        1,
    );
    assert_ne!(bad, text, "the pattern file has a frequency_hz field");
    std::fs::write(&path, bad).unwrap();
    let e = file::load(&path).unwrap_err();
    assert!(matches!(e, PatternFileError::Syntax { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(
        msg.contains("bad.patterns.json") && msg.contains("frequency_hz"),
        "{msg}"
    );
    // Truncated.
    std::fs::write(&path, &text.as_bytes()[..text.len() / 2]).unwrap();
    let e = file::load(&path).unwrap_err();
    assert!(matches!(e, PatternFileError::Syntax { .. }), "{e:?}");
    // Missing.
    let e = file::load(&dir.path().join("none.json")).unwrap_err();
    assert!(e.to_string().contains("none.json"), "{e}");
}

#[test]
fn a_bad_weights_file_is_a_typed_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let dev = Device::flex();
    let path = dir.path().join("w.weights");
    let load = |bytes: &[u8]| {
        std::fs::write(&path, bytes).unwrap();
        cnn::load_weights(&path, &dev).map(|_| ()).unwrap_err()
    };
    let e = cnn::load_weights(&dir.path().join("absent.weights"), &dev)
        .map(|_| ())
        .unwrap_err();
    assert!(matches!(e, WeightsError::Io { .. }) && e.to_string().contains("absent.weights"));
    let e = load(b"");
    assert!(matches!(e, WeightsError::BadMagic { .. }) && e.to_string().contains("w.weights"));
    let mut no_eol = cnn::MAGIC.to_vec();
    no_eol.extend_from_slice(b"{\"format_version\":1");
    assert!(matches!(load(&no_eol), WeightsError::Header { .. }));
    let mut not_json = cnn::MAGIC.to_vec();
    not_json.extend_from_slice(b"\xff\xfe\n\x00");
    assert!(matches!(load(&not_json), WeightsError::Header { .. }));
    let mut missing = cnn::MAGIC.to_vec();
    missing.extend_from_slice(b"{\"format_version\":1,\"architecture\":\"x\"}\n");
    let e = load(&missing);
    assert!(matches!(e, WeightsError::Header { .. }), "{e:?}");
    assert!(e.to_string().contains("payload_bytes"), "{e}");
    // Larger than the cap: refused before it is read whole.
    let big = std::fs::File::create(&path).unwrap();
    big.set_len(cnn::MAX_WEIGHTS_BYTES + 1).unwrap();
    drop(big);
    let e = cnn::load_weights(&path, &dev).map(|_| ()).unwrap_err();
    assert!(matches!(e, WeightsError::TooLarge { .. }), "{e:?}");
}

#[test]
fn train_orien3d_writes_weights_that_load_and_infer() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("cnn.weights");
    let run = Command::new(BIN)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["train", "orien3d", "--out"])
        .arg(&out)
        .args([
            "--pretrain-samples",
            "128",
            "--finetune-samples",
            "32",
            "--finetune-epochs",
            "1",
            "--holdout",
            "16",
            "--seed",
            "3",
        ])
        .output()
        .expect("run tagsight");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let summary: serde_json::Value = serde_json::from_slice(&run.stdout).expect("JSON summary");
    assert_eq!(summary["pretrain_steps"], 2);
    assert_eq!(summary["finetune_steps"], 2);
    assert!(dir.path().join("cnn.loss.png").is_file());

    let dev = Device::flex();
    let (net, header) = cnn::load_weights(&out, &dev).expect("the weights it wrote");
    assert_eq!(header.provenance.seed, 3);
    assert_eq!(header.provenance.pretrain_samples, 128);
    let m = model();
    let img = feature_image_eq_5_14(&m, &m.fingerprint(20, 10, Complex64::new(0.0, 0.0))).unwrap();
    let o = infer(&net, &[&img], &dev).expect("inference");
    assert_eq!(o.len(), 1);
    assert!((0.0..=180.0).contains(&o[0].azimuth_deg));
    assert!((0.0..=90.0).contains(&o[0].elevation_deg));
    assert!((0.0..=1.0).contains(&o[0].confidence));

    // A bad pattern file: the command fails, naming it.
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{").unwrap();
    let run = Command::new(BIN)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["train", "orien3d", "--out"])
        .arg(dir.path().join("x.weights"))
        .arg("--patterns")
        .arg(&bad)
        .output()
        .expect("run tagsight");
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("bad.json"));

    // A valid pattern file on another grid than the network's: refused, naming file and field.
    let text = std::fs::read_to_string(repo(PATTERNS)).unwrap();
    let shifted = text.replacen("\"start_deg\": 0.0", "\"start_deg\": 2.0", 1);
    assert_ne!(shifted, text);
    let other = dir.path().join("shifted.patterns.json");
    std::fs::write(&other, shifted).unwrap();
    let run = Command::new(BIN)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["train", "orien3d", "--out"])
        .arg(dir.path().join("y.weights"))
        .arg("--patterns")
        .arg(&other)
        .output()
        .expect("run tagsight");
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("shifted.patterns.json") && err.contains("spec.grid"),
        "{err}"
    );
    assert!(!dir.path().join("y.weights").exists());
}

/// Eq. 5.4's convention from what the R420 reports: in a PR-ASK mode (mode 2, the scene's
/// Dense Reader M4) the report is the sign-reversed channel phase plus an unknown π, so
/// `model_phase_eq_5_4` gives `−arg H mod π`, chapter 5's `∠h mod π`; in Max Throughput the
/// report is `arg H` and the same function gives the same answer. Checked through the
/// simulator's reader model (noise, π flips, quantisation), not against its own formula.
#[test]
fn the_reported_phase_in_the_models_convention_is_the_sign_reversed_channel_mod_pi() {
    use rand::{Rng, SeedableRng};
    use tagsight::fusion::orien3d::fingerprint::{model_phase_eq_5_4, phase_distance_mod_pi};
    use tagsight::sim::channel::{report_with_model, ReadTruth, ReaderMode, ReportModel};
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let model = ReportModel::r420_notes();
    for (mode, pr_ask) in [
        (ReaderMode::DenseReaderM4, true),
        (ReaderMode::MaxThroughput, false),
    ] {
        let mut worst = 0.0f64;
        for _ in 0..500 {
            let arg_h: f64 = rng.gen_range(-10.0..10.0);
            let truth = ReadTruth {
                phase_rad: arg_h,
                rssi_dbm: -40.0,
                radial_velocity_mps: 0.0,
                f_hz: 920.625e6,
            };
            let r = report_with_model(&truth, mode, &model, &mut rng).unwrap();
            let reported = f64::from(r.phase_raw) * std::f64::consts::TAU / 4096.0;
            let p = model_phase_eq_5_4(reported, pr_ask);
            worst = worst.max(phase_distance_mod_pi(p, -arg_h));
        }
        // Phase noise at −40 dBm (about 0.1 rad, R420 notes) and 2π/1024 steps.
        assert!(worst < 0.6, "{mode:?}: worst {worst} rad");
    }
}

/// The shipped config's pattern and weights files, copied into `orien` (a config's
/// `orien3d/` directory).
fn copy_model_files(orien: &Path) {
    std::fs::create_dir_all(orien).unwrap();
    std::fs::copy(repo(PATTERNS), orien.join("e51_pair_4cm.patterns.json")).unwrap();
    std::fs::copy(
        repo("config/orien3d/cnn.weights"),
        orien.join("cnn.weights"),
    )
    .unwrap();
}

fn simulate_orien3d(dir: &Path, seconds: &str, set: &[&str]) {
    let out = Command::new(BIN)
        .args(["simulate", "orien3d", "--duration", seconds])
        .args(set.iter().flat_map(|kv| ["--set", kv]))
        .arg("--out")
        .arg(dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `tagsight eval` of an orien3d session through the binary: the task publishes orientations,
/// the report has the keys, finite values, both plots.
#[test]
fn eval_of_an_orien3d_session_scores_the_published_orientations() {
    let dir = tempfile::tempdir().unwrap();
    let session = dir.path().join("s");
    simulate_orien3d(&session, "3", &[]);
    let out_dir = dir.path().join("eval");
    let out = Command::new(BIN)
        .arg("eval")
        .arg(&session)
        .arg("--config")
        .arg(repo("config/orien3d.toml"))
        .arg("--out")
        .arg(&out_dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let line: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(line["task"], "orien3d", "{line}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("report.json")).unwrap())
            .unwrap();
    let samples = report["samples"].as_u64().unwrap();
    assert!(samples > 50, "{samples} orientations scored in 3 s");
    for key in ["median_azimuth_deg", "median_elevation_deg"] {
        let v = report[key].as_f64().unwrap_or(f64::NAN);
        assert!(v.is_finite() && (0.0..=180.0).contains(&v), "{key}: {v}");
    }
    assert_eq!(
        report["run"]["counters"]["estimates"].as_u64(),
        Some(samples)
    );
    for png in ["orientation.png", "orientation_error_cdf.png"] {
        assert!(out_dir.join(png).is_file(), "{png}");
    }
    // A conveyor session holds no two-tag array: refused, saying why.
    let conveyor = dir.path().join("c");
    let out = Command::new(BIN)
        .args(["simulate", "conveyor", "--duration", "1", "--out"])
        .arg(&conveyor)
        .output()
        .unwrap();
    assert!(out.status.success());
    let out = Command::new(BIN)
        .arg("eval")
        .arg(&conveyor)
        .arg("--config")
        .arg(repo("config/orien3d.toml"))
        .arg("--out")
        .arg(dir.path().join("e2"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("none of the task's two-tag arrays"),
        "{stderr}"
    );
}

/// The orien3d task refuses to start on a missing or mismatched pattern file, in
/// `check-config` as in `run`: exit 78 naming the key and the file.
#[test]
fn an_orien3d_task_without_a_fitting_pattern_file_exits_78() {
    let dir = tempfile::tempdir().unwrap();
    let cfg_text = std::fs::read_to_string(repo("config/orien3d.toml")).unwrap();
    let orien = dir.path().join("orien3d");
    copy_model_files(&orien);
    let path = dir.path().join("orien3d.toml");
    let check = |text: &str| {
        std::fs::write(&path, text).unwrap();
        Command::new(BIN)
            .arg("check-config")
            .arg(&path)
            .output()
            .unwrap()
    };
    let ok = check(&cfg_text);
    assert_eq!(
        ok.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let cases = [
        (
            cfg_text.replace(
                "patterns = \"orien3d/e51_pair_4cm.patterns.json\"",
                "# no patterns",
            ),
            "patterns",
        ),
        (
            cfg_text.replace("# tag_spacing_m = 0.04", "tag_spacing_m = 0.05 #"),
            "tag spacing 0.04 m, the task's params.tag_spacing_m is 0.05 m",
        ),
        (
            cfg_text.replace("e51_pair_4cm.patterns.json", "missing.patterns.json"),
            "missing.patterns.json",
        ),
    ];
    for (text, expected) in cases {
        assert_ne!(text, cfg_text);
        let out = check(&text);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(78), "{expected}: {stderr}");
        assert!(stderr.contains(expected), "{expected}: {stderr}");
    }
}

/// `tagsight calibrate orien3d` through the binary: an apart and a together session of the
/// same scene and seed give a coupling file (φ_T, ε²ρ_T^Δ) that the task's `coupling` key
/// loads; one made for another spacing is refused by check-config (exit 78, naming it).
#[test]
fn calibrate_orien3d_writes_a_coupling_file_the_task_loads() {
    let dir = tempfile::tempdir().unwrap();
    let (apart, together) = (dir.path().join("apart"), dir.path().join("together"));
    simulate_orien3d(&apart, "4", &["objects[0].array.coupled=false"]);
    simulate_orien3d(&together, "4", &[]);
    let orien = dir.path().join("orien3d");
    copy_model_files(&orien);
    let coupling = orien.join("coupling.toml");
    let out = Command::new(BIN)
        .args(["calibrate", "orien3d", "--example", "--apart"])
        .arg(&apart)
        .arg("--together")
        .arg(&together)
        .arg("--config")
        .arg(repo("config/orien3d.toml"))
        .arg("--out")
        .arg(&coupling)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(summary["recordings"].as_u64().unwrap() >= 4, "{summary}");
    let phi = summary["tag_phase_shift_rad"].as_f64().unwrap();
    let rho = summary["modulation_factor"].as_f64().unwrap();
    assert!((0.0..std::f64::consts::TAU).contains(&phi), "{summary}");
    assert!(rho > 0.0 && rho.is_finite(), "{summary}");
    // The task with the coupling key: accepted; the file for another spacing: refused.
    let cfg = std::fs::read_to_string(repo("config/orien3d.toml"))
        .unwrap()
        .replace(
            "patterns = \"orien3d/e51_pair_4cm.patterns.json\"",
            "patterns = \"orien3d/e51_pair_4cm.patterns.json\"\ncoupling = \"orien3d/coupling.toml\"",
        );
    let path = dir.path().join("orien3d.toml");
    std::fs::write(&path, &cfg).unwrap();
    let check = || {
        Command::new(BIN)
            .arg("check-config")
            .arg(&path)
            .output()
            .unwrap()
    };
    let ok = check();
    assert_eq!(
        ok.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let text = std::fs::read_to_string(&coupling).unwrap();
    assert!(text.contains("tag_spacing_m = 0.04"), "{text}");
    std::fs::write(
        &coupling,
        text.replace("tag_spacing_m = 0.04", "tag_spacing_m = 0.05"),
    )
    .unwrap();
    let bad = check();
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(bad.status.code(), Some(78), "{stderr}");
    assert!(
        stderr.contains("coupling.toml") && stderr.contains("tag_spacing_m"),
        "{stderr}"
    );
}
