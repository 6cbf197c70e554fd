//! `tagsight train orien3d --out FILE`: pre-trains the RF-Orien3D CNN on fingerprints simulated
//! from the fingerprint model and fine-tunes it on a few labelled samples from another world
//! ([`crate::fusion::orien3d::train`]); writes the weights file, the loss curve (PNG) and a JSON
//! summary on stdout with held-out errors.
//!
//! The "measured" samples are stand-ins: the same fingerprint equations with another NEC2 tag
//! geometry (`--world-patterns`, default the E51-like tag 5 % longer), another scaled modulation
//! factor and tag phase shift, off-grid directions, multipath up to `--world-rho-max` and reader
//! noise. Not the simulator (`src/sim`), and not a measurement.
//!
//! Seeded: the same arguments give the same weights on the same machine (burn's `flex` backend,
//! seeded through `Device::seed`).

use std::path::PathBuf;

use anyhow::Context;
use burn::module::Module;
use burn::tensor::Device;
use indicatif::{ProgressBar, ProgressStyle};
use llrp::clock::{Clock, SystemClock};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::io::IsTerminal;

use crate::antenna::file;
use crate::fusion::orien3d::cnn::{self, OrientationNet, Provenance};
use crate::fusion::orien3d::model::PairModel;
use crate::fusion::orien3d::train::{
    self, case_order, errors_deg, simulated_sample, thesis_case, world_sample, FitSettings, Noise,
    Sample, FINETUNE, PRETRAIN, THESIS_CASES,
};

/// Arguments of `tagsight train`.
#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    /// What to train.
    #[command(subcommand)]
    pub what: TrainCommand,
}

/// The trainable networks.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum TrainCommand {
    /// The RF-Orien3D CNN (thesis Sec. 5.3.2).
    Orien3d(Orien3dTrainArgs),
}

/// Arguments of `tagsight train orien3d`.
#[derive(Debug, Clone, clap::Args)]
pub struct Orien3dTrainArgs {
    /// The weights file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of everything random (initial weights, sample order, noise, dropout).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Pre-training passes over the pre-training samples.
    #[arg(long, default_value_t = 1)]
    pub epochs: usize,
    /// Pre-training samples, from a seeded permutation of the thesis' 422,142 cases.
    #[arg(long, default_value_t = 25_600)]
    pub pretrain_samples: usize,
    /// Fine-tuning samples from the stand-in world (the thesis: about 250 measured).
    #[arg(long, default_value_t = 256)]
    pub finetune_samples: usize,
    /// Fine-tuning passes.
    #[arg(long, default_value_t = FINETUNE.epochs)]
    pub finetune_epochs: usize,
    /// The estimator's pattern file (tagsight pattern pair).
    #[arg(long, default_value = "config/orien3d/e51_pair_4cm.patterns.json")]
    pub patterns: PathBuf,
    /// The stand-in world's pattern file.
    #[arg(long, default_value = "config/orien3d/world_e51_long5.patterns.json")]
    pub world_patterns: PathBuf,
    /// The estimator's ε²ρ_T^Δ (the thesis' 1.027 at 4 cm).
    #[arg(long, default_value_t = 1.027)]
    pub scaled_modulation: f64,
    /// The estimator's φ_T, rad (the thesis' π).
    #[arg(long, default_value_t = std::f64::consts::PI)]
    pub tag_phase_shift: f64,
    /// The world's ε²ρ_T^Δ.
    #[arg(long, default_value_t = 0.9)]
    pub world_scaled_modulation: f64,
    /// The world's φ_T, rad.
    #[arg(long, default_value_t = 3.05)]
    pub world_tag_phase_shift: f64,
    /// Largest multipath ρ_m of the world's samples.
    #[arg(long, default_value_t = 0.6)]
    pub world_rho_max: f64,
    /// Held-out samples for the summary's errors (each kind).
    #[arg(long, default_value_t = 1000)]
    pub holdout: usize,
    /// The loss curve (PNG); default: next to --out with extension .loss.png.
    #[arg(long)]
    pub loss_png: Option<PathBuf>,
    /// A recorded session whose window fingerprints, labelled by the camera, are the
    /// fine-tuning samples (repeatable; with one --finetune-labels each, in order). Given,
    /// they replace the stand-in world's fine-tuning samples (thesis Sec. 5.7.2: ~250 measured).
    #[arg(long, value_name = "DIR")]
    pub finetune_session: Vec<PathBuf>,
    /// The labels of each --finetune-session (`tagsight label orien3d ... --out FILE`).
    #[arg(long, value_name = "FILE")]
    pub finetune_labels: Vec<PathBuf>,
    /// The orien3d configuration that reads the fine-tuning sessions (arrays, antennas,
    /// window, reader mode).
    #[arg(long, value_name = "FILE", default_value = "config/orien3d.toml")]
    pub finetune_config: PathBuf,
    /// Keep every Nth measured sample (1: all).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    pub finetune_every: u64,
}

#[derive(Serialize)]
struct Errors {
    samples: usize,
    median_azimuth_deg: f64,
    median_elevation_deg: f64,
}

fn summarise(e: &[(f64, f64)]) -> Errors {
    let med = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        if v.is_empty() {
            f64::NAN
        } else {
            v[v.len() / 2]
        }
    };
    Errors {
        samples: e.len(),
        median_azimuth_deg: med(e.iter().map(|x| x.0).collect()),
        median_elevation_deg: med(e.iter().map(|x| x.1).collect()),
    }
}

#[derive(Serialize)]
struct Summary {
    out: PathBuf,
    weights_bytes: u64,
    loss_png: PathBuf,
    seed: u64,
    pretrain_samples: usize,
    pretrain_steps: usize,
    pretrain_s: f64,
    ms_per_pretrain_step: f64,
    finetune_samples: usize,
    finetune_source: &'static str,
    finetune_windows_without_label: usize,
    finetune_steps: usize,
    finetune_s: f64,
    simulated_holdout_pretrained: Errors,
    world_holdout_pretrained: Errors,
    world_holdout_finetuned: Errors,
}

fn bar(total: u64, what: &str) -> ProgressBar {
    if !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(total);
    if let Ok(s) = ProgressStyle::with_template(&format!(
        "{{spinner}} {what} [{{bar:40}}] {{pos}}/{{len}} steps, loss {{msg}} ({{eta}})"
    )) {
        b.set_style(s.progress_chars("=> "));
    }
    b
}

fn secs(clock: &SystemClock, since_us: u64) -> f64 {
    clock.now_utc_us().saturating_sub(since_us) as f64 / 1e6
}

/// Runs `tagsight train`.
pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    match &args.what {
        TrainCommand::Orien3d(a) => run_orien3d(a),
    }
}

fn run_orien3d(a: &Orien3dTrainArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.pretrain_samples <= THESIS_CASES,
        "--pretrain-samples is at most {THESIS_CASES}"
    );
    let set = file::load(&a.patterns)?;
    let model = PairModel::from_pattern_set(&set, a.scaled_modulation, a.tag_phase_shift)
        .with_context(|| a.patterns.display().to_string())?;
    train::check_thesis_grid(&model).with_context(|| a.patterns.display().to_string())?;
    let wset = file::load(&a.world_patterns)?;
    let world =
        PairModel::from_pattern_set(&wset, a.world_scaled_modulation, a.world_tag_phase_shift)
            .with_context(|| a.world_patterns.display().to_string())?;

    // Wall-clock time of the training phases, reported in the summary (the codebase's clock).
    let clock = SystemClock;
    let device = Device::flex().autodiff();
    device.seed(a.seed);
    let infer_device = Device::flex();
    let mut rng = ChaCha8Rng::seed_from_u64(a.seed);
    let order = case_order(a.seed);
    let (train_cases, rest) = order.split_at(a.pretrain_samples);
    let noise = Noise::DEFAULT;

    // Held-out sets: simulated cases outside the pre-training ones; world samples on their own
    // stream.
    let mut hrng = ChaCha8Rng::seed_from_u64(a.seed.wrapping_add(1_000_003));
    let sim_holdout: Vec<Sample> = rest
        .iter()
        .take(a.holdout)
        .filter_map(|&i| simulated_sample(&model, thesis_case(i as usize), noise, &mut hrng))
        .collect();
    let world_holdout: Vec<Sample> = (0..a.holdout)
        .filter_map(|_| world_sample(&world, &model, a.world_rho_max, noise, &mut hrng))
        .collect();
    let mut frng = ChaCha8Rng::seed_from_u64(a.seed.wrapping_add(2_000_003));
    let measured = super::train_measured::pairs(&a.finetune_session, &a.finetune_labels)?;
    let mut measured_unlabelled = 0;
    let finetune_set: Vec<Sample> = if measured.is_empty() {
        (0..a.finetune_samples)
            .filter_map(|_| world_sample(&world, &model, a.world_rho_max, noise, &mut frng))
            .collect()
    } else {
        let mut v = Vec::new();
        for (session, labels) in &measured {
            let (s, u) = super::train_measured::measured_samples(
                &a.finetune_config,
                session,
                labels,
                &model,
            )?;
            v.extend(s);
            measured_unlabelled += u;
        }
        let v: Vec<Sample> = v.into_iter().step_by(a.finetune_every as usize).collect();
        anyhow::ensure!(
            !v.is_empty(),
            "no labelled window in the fine-tuning sessions ({measured_unlabelled} windows without a camera label)"
        );
        v
    };

    // Pre-training.
    let settings = FitSettings {
        epochs: a.epochs,
        ..PRETRAIN
    };
    let steps = a.epochs * a.pretrain_samples.div_ceil(settings.batch);
    let pb = bar(steps as u64, "pre-training");
    let t0 = clock.now_utc_us();
    let sample = |i: usize, r: &mut ChaCha8Rng| {
        simulated_sample(&model, thesis_case(train_cases[i] as usize), noise, r)
    };
    let (net, pre_losses) = train::fit(
        OrientationNet::new(&device),
        train_cases.len(),
        &sample,
        settings,
        &mut rng,
        &device,
        &mut |_, l| {
            pb.inc(1);
            pb.set_message(format!("{l:.4}"));
        },
    );
    pb.finish_and_clear();
    let pretrain_s = secs(&clock, t0);
    let pre_valid = net.valid();
    let sim_pre = summarise(&errors_deg(&pre_valid, &sim_holdout, &infer_device));
    let world_pre = summarise(&errors_deg(&pre_valid, &world_holdout, &infer_device));

    // Fine-tuning with the early layers frozen.
    let ft = FitSettings {
        epochs: a.finetune_epochs,
        ..FINETUNE
    };
    let ft_steps = a.finetune_epochs * finetune_set.len().div_ceil(ft.batch);
    let pb = bar(ft_steps as u64, "fine-tuning");
    let t1 = clock.now_utc_us();
    let fsample = |i: usize, _: &mut ChaCha8Rng| Some(finetune_set[i].clone());
    let (net, ft_losses) = train::fit(
        net.freeze_early(),
        finetune_set.len(),
        &fsample,
        ft,
        &mut rng,
        &device,
        &mut |_, l| {
            pb.inc(1);
            pb.set_message(format!("{l:.4}"));
        },
    );
    pb.finish_and_clear();
    let finetune_s = secs(&clock, t1);
    let net = net.valid();
    let world_ft = summarise(&errors_deg(&net, &world_holdout, &infer_device));

    let provenance = Provenance {
        made_by: format!(
            "tagsight {} train orien3d --seed {} --epochs {} --pretrain-samples {} --finetune-samples {} --finetune-epochs {}",
            env!("CARGO_PKG_VERSION"),
            a.seed,
            a.epochs,
            a.pretrain_samples,
            a.finetune_samples,
            a.finetune_epochs
        ),
        seed: a.seed,
        pretrain_samples: a.pretrain_samples as u64,
        finetune_samples: finetune_set.len() as u64,
        pattern_file: a.patterns.display().to_string(),
    };
    cnn::save_weights(&a.out, &net, provenance)?;
    let loss_png = a
        .loss_png
        .clone()
        .unwrap_or_else(|| a.out.with_extension("loss.png"));
    let pre: Vec<(f64, f64)> = pre_losses
        .iter()
        .enumerate()
        .map(|(i, &l)| (i as f64, f64::from(l)))
        .collect();
    let n0 = pre.len() as f64;
    let fin: Vec<(f64, f64)> = ft_losses
        .iter()
        .enumerate()
        .map(|(i, &l)| (n0 + i as f64, f64::from(l)))
        .collect();
    crate::eval::plot::loss_curve_png(
        &loss_png,
        "RF-Orien3D CNN training loss",
        &[
            ("pre-training (simulated, batch 64)", &pre),
            ("fine-tuning (world, batch 16)", &fin),
        ],
    )?;
    let summary = Summary {
        weights_bytes: std::fs::metadata(&a.out).map(|m| m.len()).unwrap_or(0),
        out: a.out.clone(),
        loss_png,
        seed: a.seed,
        pretrain_samples: a.pretrain_samples,
        pretrain_steps: pre_losses.len(),
        pretrain_s,
        ms_per_pretrain_step: 1e3 * pretrain_s / pre_losses.len().max(1) as f64,
        finetune_samples: finetune_set.len(),
        finetune_source: if measured.is_empty() {
            "stand-in world (--world-patterns)"
        } else {
            "camera-labelled sessions (--finetune-session)"
        },
        finetune_windows_without_label: measured_unlabelled,
        finetune_steps: ft_losses.len(),
        finetune_s,
        simulated_holdout_pretrained: sim_pre,
        world_holdout_pretrained: world_pre,
        world_holdout_finetuned: world_ft,
    };
    println!("{}", serde_json::to_string(&summary)?);
    Ok(())
}
