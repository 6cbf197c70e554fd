//! `tagsight experiment family --out DIR --config FILE [--train K] [--held-out K]
//! [--variant-seeds K] [--duration S] [--doc FILE]` (issue 12 items 3-4): RF-Focus on
//! randomised gantries ([`crate::eval::experiment::family`]) as a site would see it.
//!
//! For every session: the scene is drawn, simulated, and the installer tape-measures its
//! antennas (`calibrate antennas` on [`super::calibrate_all::write_antenna_measurements`],
//! seeded per site); the camera, belt plane and hardware phase offsets are the configuration's
//! (same camera, same reader and cables). The configuration's focus task is run with
//! `rf-focus-coherent` and the thesis' `rf-focus`, each with the session's antennas and ROI,
//! and scored ([`crate::eval::evaluate`]). Per method, δ_ROI is chosen on the training
//! sessions' pooled trials (FPR ≤ 0.1) and the held-out sessions and the named variants are
//! reported at it and at the configuration's shipped δ_ROI, with bootstrap intervals over
//! sessions ([`crate::eval::experiment::heldout`]). Files: `DIR/family.json`, `DIR/family.md`;
//! with `--doc`, the table is spliced into that file between the family marks.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::calibrate_all::write_antenna_measurements;
use super::calibrate_rf::AntennasArgs;
use super::CliError;
use crate::config::{Config, TaskKind, TaskSpec};
use crate::daemon::collect::replay_results;
use crate::eval::experiment::family::{self, FamilyDraw, NamedVariant, HELD_OUT_FIRST_SEED};
use crate::eval::experiment::heldout::{
    mean_with_interval, rates_with_intervals, threshold_for_fpr, Interval, RatesWithIntervals,
    SessionTrials,
};
use crate::eval::experiment::markdown::splice_between;
use crate::eval::files::read_truth;
use crate::eval::{evaluate, EvalSettings};
use crate::fusion::focus::Method;
use crate::sim::install;
use crate::sim::scene::Scene;
use llrp::clock::{Clock, SystemClock};

/// Arguments of `tagsight experiment family`.
#[derive(Debug, Clone, clap::Args)]
pub struct FamilyExperimentArgs {
    /// Output directory: sessions, per-site calibration, family.json, family.md.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// The daemon configuration whose focus task (calibration, parameters, shipped δ_ROI) is
    /// evaluated.
    #[arg(long, value_name = "FILE", required = true)]
    pub config: PathBuf,
    /// Training sessions (seeds 1..=K): δ_ROI is chosen on them.
    #[arg(long, value_name = "K", default_value_t = 8, value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub train: u64,
    /// Held-out sessions (seeds 1000001..): reported only.
    #[arg(long, value_name = "K", default_value_t = 8, value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub held_out: u64,
    /// Sessions per named variant (held out; 0: none).
    #[arg(long, value_name = "K", default_value_t = 2, value_parser = clap::value_parser!(u64).range(0..=100))]
    pub variant_seeds: u64,
    /// Session length, seconds.
    #[arg(long, value_name = "S", default_value_t = 30.0)]
    pub duration: f64,
    /// The seed `calibrate all` made the configuration's belt plane with (the board's
    /// placement defines the belt frame the tape marks are in; `make calibrate` uses 1).
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub calibration_seed: u64,
    /// A Markdown file to splice the table into (between the family marks).
    #[arg(long, value_name = "FILE")]
    pub doc: Option<PathBuf>,
    /// Diagnosis only: give the tasks the antennas' true positions (the simulator's, in the
    /// belt frame of the shipped calibration) instead of the installer's tape, to tell how much
    /// of the shortfall is the antenna calibration's. No site has this; the figures made with
    /// it are not a site's and are never spliced into a document.
    #[arg(long, conflicts_with = "doc")]
    pub oracle_antennas: bool,
    /// Diagnosis only, as `--oracle-antennas`: the simulator's true hardware phase offsets
    /// (τ, c of each port at the shipped table's channels) instead of the shipped table.
    #[arg(long, conflicts_with = "doc")]
    pub oracle_offsets: bool,
}

/// The methods compared: ours and the thesis'.
const METHODS: [Method; 2] = [Method::RfFocusCoherent, Method::RfFocus];
/// The FPR the training threshold is chosen at (thesis Fig. 3.18's operating point).
const TARGET_FPR: f64 = 0.1;
/// Bootstrap resamples.
const RESAMPLES: usize = 2000;
/// Marks of the generated block in `--doc`.
const BEGIN: &str = "<!-- experiment family: generated, do not edit -->";
const END: &str = "<!-- end experiment family -->";

fn err(what: impl std::fmt::Display) -> CliError {
    CliError::Experiment(what.to_string())
}

/// Which group a session reports into.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
enum Group {
    Train,
    HeldOut,
    Variant(NamedVariant),
}

impl Group {
    fn name(self) -> String {
        match self {
            Group::Train => "training".into(),
            Group::HeldOut => "held-out".into(),
            Group::Variant(v) => v.name().into(),
        }
    }
}

/// One session of the run.
#[derive(Debug, Clone, Serialize)]
struct SessionRecord {
    name: String,
    group: Group,
    seed: u64,
    draw: Option<FamilyDraw>,
    reads: u64,
    frames: u64,
    /// Per method: trials (Γ̄, positive) and localisation errors.
    #[serde(skip)]
    trials: Vec<SessionTrials>,
    #[serde(skip)]
    errors: Vec<Vec<f64>>,
    positives: Vec<usize>,
}

/// One method's figures on one group.
#[derive(Debug, Clone, Serialize)]
struct GroupFigures {
    group: String,
    method: String,
    sessions: usize,
    /// At the threshold chosen on the training sessions.
    at_training_threshold: Option<RatesWithIntervals>,
    /// At the configuration's δ_ROI.
    at_shipped_threshold: RatesWithIntervals,
    /// The best TPR at FPR ≤ 0.1 of this group's own ROC (not a site figure: for comparison
    /// with the thesis' way of reading Fig. 3.18).
    own_roc_tpr_at_fpr_0_1: Option<f64>,
    localization_error: Option<f64>,
    localization_error_ci: Option<Interval>,
}

#[derive(Debug, Clone, Serialize)]
struct FamilyResults {
    command: String,
    date_utc: String,
    machine: String,
    wall_s: f64,
    duration_s: f64,
    shipped_delta_roi: f64,
    training_threshold: Vec<(String, Option<f64>)>,
    figures: Vec<GroupFigures>,
    sessions: Vec<SessionRecord>,
}

/// One planned session: name, group, seed, scene, what was drawn.
type Planned = (String, Group, u64, Scene, Option<FamilyDraw>);

/// The sessions of the run.
fn plan(a: &FamilyExperimentArgs, base: &Scene) -> Result<Vec<Planned>, CliError> {
    let mut out = Vec::new();
    let d = a.duration;
    for seed in 1..=a.train {
        let (s, draw) = family::draw(base, seed, d).map_err(err)?;
        out.push((
            format!("family-s{seed}-{d}s"),
            Group::Train,
            seed,
            s,
            Some(draw),
        ));
    }
    for k in 1..=a.held_out {
        let seed = HELD_OUT_FIRST_SEED + k;
        let (s, draw) = family::draw(base, seed, d).map_err(err)?;
        out.push((
            format!("family-s{seed}-{d}s"),
            Group::HeldOut,
            seed,
            s,
            Some(draw),
        ));
    }
    for v in NamedVariant::ALL {
        for k in 1..=a.variant_seeds {
            let seed = HELD_OUT_FIRST_SEED + k;
            let s = family::named_variant(base, v, seed, d).map_err(err)?;
            out.push((
                format!("{}-s{seed}-{d}s", v.name()),
                Group::Variant(v),
                seed,
                s,
                None,
            ));
        }
    }
    Ok(out)
}

/// The configuration for one session: one focus task per method, each with the session's
/// tape-measured antennas and its ROI (a square or rectangle about the belt frame's origin,
/// which the tape marks and the ROI centre share).
fn config_for(cfg: &Config, scene: &Scene, antennas: &Path) -> Result<(Config, f64), CliError> {
    let template = cfg
        .tasks
        .iter()
        .find(|t| t.kind() == TaskKind::Focus)
        .ok_or_else(|| err("the configuration has no focus task to copy"))?;
    let shipped = match &template.spec {
        TaskSpec::Focus { params, .. } => params.delta_roi,
        _ => return Err(err("internal: not a focus task")),
    };
    let size = scene
        .roi
        .as_ref()
        .and_then(|r| r.size_m)
        .ok_or_else(|| err("a family scene without a rectangular ROI"))?;
    let mut out = cfg.clone();
    out.reader.tag_population =
        u16::try_from(scene.objects.len() + scene.false_positive_tags.len()).unwrap_or(u16::MAX);
    out.tasks = Vec::new();
    for (i, m) in METHODS.iter().enumerate() {
        let mut t = template.clone();
        t.id = u16::try_from(i).map_err(|_| err("too many tasks"))?;
        t.name = m.name().to_owned();
        if let TaskSpec::Focus {
            params,
            calibration,
        } = &mut t.spec
        {
            params.method = *m;
            params.roi_m = Some([-size[0] / 2.0, -size[1] / 2.0, size[0] / 2.0, size[1] / 2.0]);
            calibration.antennas = antennas.to_owned();
        }
        out.tasks.push(t);
    }
    Ok((out, shipped))
}

fn secs(clock: &SystemClock, since_us: u64) -> f64 {
    clock.now_utc_us().saturating_sub(since_us) as f64 / 1e6
}

/// Runs `tagsight experiment family`.
///
/// # Errors
/// A configuration error (exit 78), a bad `--duration`, or what a session, calibration or
/// replay reports.
pub fn run(a: &FamilyExperimentArgs) -> Result<(), CliError> {
    let clock = SystemClock;
    let t0 = clock.now_utc_us();
    if !(a.duration.is_finite() && a.duration > 0.0 && a.duration <= 3600.0) {
        return Err(err(format!(
            "--duration {}: must be within (0, 3600] seconds",
            a.duration
        )));
    }
    let cfg = Config::load(&a.config)?;
    let base = Scene::shipped("conveyor").map_err(err)?;
    let sessions = plan(a, &base)?;
    // Checked before anything is simulated: the configuration has a focus task.
    let probe = a.out.join("calibration").join("probe.toml");
    config_for(&cfg, &sessions[0].3, &probe)?;
    let mark = base
        .roi
        .as_ref()
        .and_then(|r| r.center_m)
        .unwrap_or([0.0, 0.0]);
    let placement = install::board_placement(mark, a.calibration_seed);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| err(format!("starting the async runtime: {e}")))?;
    let mut records = Vec::new();
    let mut shipped_delta = f64::NAN;
    for (name, group, seed, scene, draw) in sessions {
        let dir = a.out.join("sessions").join(&name);
        let done = a.out.join("sessions").join(format!("{name}.done"));
        if !crate::sim::session::finished_as(&done, &scene) {
            if dir.exists() {
                std::fs::remove_dir_all(&dir)
                    .map_err(|e| err(format!("{}: {e}", dir.display())))?;
            }
            tracing::info!(session = %name, "simulating");
            runtime
                .block_on(crate::sim::session::simulate(scene.clone(), &name, &dir))
                .map_err(|e| err(format!("simulating {}: {e}", dir.display())))?;
            std::fs::write(&done, crate::sim::session::scene_fingerprint(&scene))
                .map_err(|e| err(format!("{}: {e}", done.display())))?;
        }
        // The site's installer with their own tape errors (seeded by the site).
        let cal = a.out.join("calibration").join(&name);
        std::fs::create_dir_all(&cal).map_err(|e| err(format!("{}: {e}", cal.display())))?;
        let meas = cal.join("antenna_measurements.toml");
        let made_by =
            format!("Made by `tagsight experiment family` for session {name} from a simulated");
        write_antenna_measurements(&scene, &placement, seed ^ 0xA11C_E5ED, &made_by, &meas)?;
        let antennas = cal.join("antennas.toml");
        if a.oracle_antennas {
            let positions = scene.reader.antennas.iter().map(|ant| {
                let p = placement.inverse_transform_point(&nalgebra::Point3::from(ant.position_m));
                (ant.port, [p.x, p.y, p.z])
            });
            crate::fusion::focus::calibration::AntennaFile::from_positions(positions)
                .save(&antennas)
                .map_err(err)?;
        } else {
            super::calibrate_rf::antennas(&AntennasArgs {
                measurements: meas,
                example: true,
                note: vec![made_by],
                out: antennas.clone(),
            })?;
        }
        let (mut task_cfg, shipped) = config_for(&cfg, &scene, &antennas)?;
        if a.oracle_offsets {
            let oracle = cal.join("phase_offsets.toml");
            for t in &mut task_cfg.tasks {
                if let TaskSpec::Focus { calibration, .. } = &mut t.spec {
                    let shipped_table =
                        crate::fusion::focus::PhaseOffsetTable::load(&calibration.phase_offsets)
                            .map_err(err)?;
                    let mut table = crate::fusion::focus::PhaseOffsetTable::new();
                    for e in shipped_table.entries() {
                        let Some(ant) = scene.reader.antennas.iter().find(|x| x.port == e.antenna)
                        else {
                            continue;
                        };
                        table
                            .insert(crate::fusion::focus::OffsetEntry {
                                offset_rad: install::true_phase_offset_rad(
                                    ant.tau_ns,
                                    ant.c_rad,
                                    e.frequency_hz,
                                ),
                                ..*e
                            })
                            .map_err(err)?;
                    }
                    table.save(&oracle).map_err(err)?;
                    calibration.phase_offsets = oracle.clone();
                }
            }
        }
        shipped_delta = shipped;
        tracing::info!(session = %name, "replaying through the focus tasks");
        let truth = read_truth(&dir).map_err(err)?;
        let collected = replay_results(&dir, &task_cfg)
            .map_err(|e| err(format!("replaying {}: {e}", dir.display())))?;
        let (mut trials, mut errors, mut positives) = (Vec::new(), Vec::new(), Vec::new());
        for task in &task_cfg.tasks {
            let method = match &task.spec {
                TaskSpec::Focus { params, .. } => params.method,
                _ => continue,
            };
            let samples_n = match &task.spec {
                TaskSpec::Focus { params, .. } => params.samples_n as usize,
                _ => 0,
            };
            let settings = EvalSettings {
                method: method.name().to_owned(),
                task: Some(task.id),
                samples_n,
                epc_prefixes: task.epcs.iter().map(|p| p.as_str().to_owned()).collect(),
                ..EvalSettings::default()
            };
            let report = evaluate(&truth, &collected.results, &settings);
            positives.push(report.segments.positive);
            trials.push(
                report
                    .trials
                    .iter()
                    .map(|s| (s.score, s.positive))
                    .collect::<SessionTrials>(),
            );
            errors.push(report.localization_errors.clone());
        }
        tracing::info!(session = %name, positives = ?positives, "evaluated");
        records.push(SessionRecord {
            name,
            group,
            seed,
            draw,
            reads: collected.fed.reads,
            frames: collected.fed.frames,
            trials,
            errors,
            positives,
        });
    }

    let mut figures = Vec::new();
    let mut training_threshold = Vec::new();
    for (mi, m) in METHODS.iter().enumerate() {
        let of = |g: Group| -> (Vec<SessionTrials>, Vec<Vec<f64>>) {
            records
                .iter()
                .filter(|r| r.group == g)
                .map(|r| {
                    (
                        r.trials.get(mi).cloned().unwrap_or_default(),
                        r.errors.get(mi).cloned().unwrap_or_default(),
                    )
                })
                .unzip()
        };
        let (train, _) = of(Group::Train);
        let pooled: SessionTrials = train.iter().flatten().copied().collect();
        let chosen = threshold_for_fpr(&pooled, TARGET_FPR);
        training_threshold.push((m.name().to_owned(), chosen));
        let mut groups = vec![Group::Train, Group::HeldOut];
        groups.extend(NamedVariant::ALL.map(Group::Variant));
        for g in groups {
            let (trials, errs) = of(g);
            if trials.is_empty() {
                continue;
            }
            let seed = 7 + mi as u64;
            let pooled: SessionTrials = trials.iter().flatten().copied().collect();
            let own = {
                let t: Vec<crate::eval::roc::Trial> = pooled
                    .iter()
                    .map(|&(score, positive)| crate::eval::roc::Trial { score, positive })
                    .collect();
                crate::eval::roc::tpr_at_fpr(&crate::eval::roc::roc(&t), TARGET_FPR)
            };
            let loc = mean_with_interval(&errs, RESAMPLES, seed);
            figures.push(GroupFigures {
                group: g.name(),
                method: m.name().to_owned(),
                sessions: trials.len(),
                at_training_threshold: chosen
                    .map(|d| rates_with_intervals(&trials, d, RESAMPLES, seed)),
                at_shipped_threshold: rates_with_intervals(&trials, shipped_delta, RESAMPLES, seed),
                own_roc_tpr_at_fpr_0_1: own,
                localization_error: loc.map(|(m, _)| m),
                localization_error_ci: loc.and_then(|(_, c)| c),
            });
        }
    }
    let results = FamilyResults {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        date_utc: super::experiment::utc_date(t0 / 1_000_000),
        machine: super::experiment::machine(),
        wall_s: secs(&clock, t0),
        duration_s: a.duration,
        shipped_delta_roi: shipped_delta,
        training_threshold,
        figures,
        sessions: records,
    };
    let json = serde_json::to_string_pretty(&results).map_err(err)?;
    let json_path = a.out.join("family.json");
    std::fs::write(&json_path, json).map_err(|e| err(format!("{}: {e}", json_path.display())))?;
    let md = markdown(&results);
    let md_path = a.out.join("family.md");
    std::fs::write(&md_path, &md).map_err(|e| err(format!("{}: {e}", md_path.display())))?;
    if let Some(doc) = &a.doc {
        let old = match std::fs::read_to_string(doc) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
            Err(e) => return Err(err(format!("{}: {e}", doc.display()))),
        };
        std::fs::write(doc, splice_between(&old, BEGIN, END, &md))
            .map_err(|e| err(format!("{}: {e}", doc.display())))?;
    }
    #[derive(Serialize)]
    struct Summary<'a> {
        out: String,
        wall_s: f64,
        training_threshold: &'a [(String, Option<f64>)],
    }
    let line = serde_json::to_string(&Summary {
        out: a.out.display().to_string(),
        wall_s: results.wall_s,
        training_threshold: &results.training_threshold,
    })
    .map_err(err)?;
    writeln!(std::io::stdout().lock(), "{line}").map_err(CliError::Output)?;
    Ok(())
}

fn pct(v: Option<f64>) -> String {
    v.map_or_else(|| "–".into(), |v| format!("{:.2}", v))
}

fn ci(i: Option<Interval>) -> String {
    i.map_or_else(String::new, |i| format!(" [{:.2}, {:.2}]", i.low, i.high))
}

/// The results as a Markdown section.
fn markdown(r: &FamilyResults) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "Generated by `{}` on {} ({}; {:.0} s wall). {} s sessions; δ_ROI chosen on the \
         training sessions at FPR ≤ {TARGET_FPR}: {}; shipped δ_ROI {}. Intervals: 95 % \
         bootstrap over sessions ({RESAMPLES} resamples). Trials: non-overlapping N-sample \
         segments (Sec. 3.5.4).\n\n",
        r.command,
        r.date_utc,
        r.machine,
        r.wall_s,
        r.duration_s,
        r.training_threshold
            .iter()
            .map(|(m, d)| format!(
                "{m} {}",
                d.map_or_else(|| "none".into(), |d| format!("{d:.4}"))
            ))
            .collect::<Vec<_>>()
            .join(", "),
        r.shipped_delta_roi
    ));
    s.push_str(
        "| scenes | method | sessions | positives / negatives | TPR at training δ | FPR at training δ | \
         precision at training δ | TPR at shipped δ | FPR at shipped δ | own-ROC TPR@0.1 | Error_P |\n",
    );
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|\n");
    for f in &r.figures {
        let t = f.at_training_threshold.as_ref();
        let sh = &f.at_shipped_threshold;
        s.push_str(&format!(
            "| {} | {} | {} | {} / {} | {}{} | {}{} | {}{} | {}{} | {}{} | {} | {}{} |\n",
            f.group,
            f.method,
            f.sessions,
            sh.rates.positives,
            sh.rates.negatives,
            pct(t.and_then(|t| t.rates.tpr)),
            ci(t.and_then(|t| t.tpr_ci)),
            pct(t.and_then(|t| t.rates.fpr)),
            ci(t.and_then(|t| t.fpr_ci)),
            pct(t.and_then(|t| t.rates.precision)),
            ci(t.and_then(|t| t.precision_ci)),
            pct(sh.rates.tpr),
            ci(sh.tpr_ci),
            pct(sh.rates.fpr),
            ci(sh.fpr_ci),
            pct(f.own_roc_tpr_at_fpr_0_1),
            pct(f.localization_error),
            ci(f.localization_error_ci),
        ));
    }
    s
}
