//! `tagsight experiment focus --out DIR [--quick] [--seeds K] [--duration S] [--config FILE]
//! [--doc FILE]`: the thesis' RF-Focus experiments (Sec. 3.5.4, Fig. 3.18-3.22) on simulated
//! sessions; the plan, the scene variants and the pooling are [`crate::eval::experiment`]'s.
//!
//! For every scene variant and seed, a session is simulated into `DIR/sessions/<name>` (as
//! `tagsight simulate` does), or reused when an earlier run finished it (`<name>.done` beside
//! it, holding [`crate::sim::session::scene_fingerprint`]: a session of another scene or of an
//! older simulated world is simulated again). Each session is replayed once through a configuration holding every focus task that
//! variant needs (one per method, N and top_k; built from `--config`'s first focus task,
//! e.g. `config/demo.toml`), and each task's results are evaluated against the truth
//! ([`crate::eval::evaluate`]). Writes `DIR/results.json`, the five figures and
//! `DIR/RESULTS.md`; with `--doc FILE`, the generated tables also replace the marked block of
//! FILE and the figures are copied to `results/` beside it. Progress goes to stderr; one JSON
//! summary line to stdout.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::CliError;
use crate::config::{Config, TaskKind, TaskSpec};
use crate::daemon::collect::replay_results;
use crate::eval::experiment::markdown::{results_markdown, splice_generated};
use crate::eval::experiment::output::write_results;
use crate::eval::experiment::{
    cells_by_variant, figures, pool_all, variant_scene, Cell, ExperimentResults, Figure, Plan,
    RunInfo, SceneVariant, SeedOutcome, SessionInfo,
};
use crate::eval::files::read_truth;
use crate::eval::{evaluate, EvalSettings};
use crate::fusion::focus::Method;
use crate::sim::scene::Scene;
use llrp::clock::{Clock, SystemClock};

/// Arguments of `tagsight experiment`.
#[derive(Debug, Clone, clap::Args)]
pub struct ExperimentArgs {
    /// Which experiment.
    #[command(subcommand)]
    pub kind: ExperimentKind,
}

/// The experiments.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum ExperimentKind {
    /// RF-Focus, thesis Sec. 3.5.4: Fig. 3.18 (ROC), 3.19 (error CDF), 3.20 (ROI tags),
    /// 3.21 (N), 3.22 (false-positive tags), every method.
    Focus(FocusExperimentArgs),
    /// RF-Focus on randomised gantries (issue 12): δ_ROI chosen on training scenes, figures on
    /// held-out scenes and named variants at that threshold and the shipped one, with
    /// bootstrap intervals.
    Family(super::experiment_family::FamilyExperimentArgs),
}

/// Arguments of `tagsight experiment focus`.
#[derive(Debug, Clone, clap::Args)]
pub struct FocusExperimentArgs {
    /// Output directory: sessions/, results.json, the figures, RESULTS.md.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// 2 seeds of 20 s instead of 5 of 30 s.
    #[arg(long)]
    pub quick: bool,
    /// Seeds 1..=K (overrides --quick's and the default's).
    #[arg(long, value_name = "K", value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub seeds: Option<u64>,
    /// Session length, seconds (overrides --quick's and the default's).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// The configuration whose first focus task (calibration, parameters) every task copies
    /// (required; the repository's `config/demo.toml` describes the simulated conveyor).
    #[arg(long, value_name = "FILE", required = true)]
    pub config: PathBuf,
    /// Also write the tables into this markdown file (between its experiment marks) and copy
    /// the figures to `results/` beside it (e.g. docs/RESULTS.md).
    #[arg(long, value_name = "FILE")]
    pub doc: Option<PathBuf>,
}

/// Runs `tagsight experiment`.
///
/// # Errors
/// [`CliError::Config`] for a bad configuration (exit 78); [`CliError::Experiment`] for
/// anything else, naming the session or file.
pub fn run(args: &ExperimentArgs) -> Result<(), CliError> {
    match &args.kind {
        ExperimentKind::Focus(a) => run_focus(a),
        ExperimentKind::Family(a) => super::experiment_family::run(a),
    }
}

fn err(what: impl std::fmt::Display) -> CliError {
    CliError::Experiment(what.to_string())
}

fn plan_of(a: &FocusExperimentArgs) -> Result<Plan, CliError> {
    let mut plan = if a.quick { Plan::quick() } else { Plan::full() };
    if let Some(k) = a.seeds {
        plan.seeds = (1..=k).collect();
    }
    if let Some(d) = a.duration {
        if !(d.is_finite() && d > 0.0 && d <= 3600.0) {
            return Err(err(format!(
                "--duration {d}: must be within (0, 3600] seconds"
            )));
        }
        plan.duration_s = d;
    }
    Ok(plan)
}

/// The session directory's name: `roi5-fp10-s1-30s`.
fn session_name(v: SceneVariant, seed: u64, duration_s: f64) -> String {
    format!("{}-s{seed}-{duration_s}s", v.name())
}

/// `cfg` with its first focus task copied once per cell (id = position, name = the cell's,
/// method, N and top_k set) and nothing else.
fn config_for(cfg: &Config, cells: &[Cell], variant: SceneVariant) -> Result<Config, CliError> {
    let template = cfg
        .tasks
        .iter()
        .find(|t| t.kind() == TaskKind::Focus)
        .ok_or_else(|| err("the configuration has no focus task to copy"))?;
    let mut out = cfg.clone();
    out.reader.tag_population =
        u16::try_from(variant.roi_objects + variant.false_positive_tags).unwrap_or(u16::MAX);
    out.tasks = Vec::with_capacity(cells.len());
    for (i, c) in cells.iter().enumerate() {
        let mut t = template.clone();
        t.id = u16::try_from(i).map_err(|_| err("too many tasks"))?;
        t.name = c.task_name();
        if let TaskSpec::Focus { params, .. } = &mut t.spec {
            params.method = c.method;
            params.samples_n = c.setting.samples_n;
            params.top_k = c.setting.top_k;
        }
        out.tasks.push(t);
    }
    Ok(out)
}

fn secs(clock: &SystemClock, since_us: u64) -> f64 {
    clock.now_utc_us().saturating_sub(since_us) as f64 / 1e6
}

fn run_focus(a: &FocusExperimentArgs) -> Result<(), CliError> {
    let clock = SystemClock;
    let t0 = clock.now_utc_us();
    let plan = plan_of(a)?;
    let cfg = Config::load(&a.config)?;
    let base = Scene::shipped("conveyor").map_err(err)?;
    let plans = figures();
    let groups = cells_by_variant(&plans);
    // Every configuration is built before anything is simulated: a bad one stops the run here.
    let configs = groups
        .iter()
        .map(|(v, cells)| config_for(&cfg, cells, *v))
        .collect::<Result<Vec<Config>, CliError>>()?;
    let sessions_dir = a.out.join("sessions");
    std::fs::create_dir_all(&sessions_dir)
        .map_err(|e| err(format!("{}: {e}", sessions_dir.display())))?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| err(format!("starting the async runtime: {e}")))?;
    let all_cells: Vec<Cell> = groups.iter().flat_map(|(_, c)| c.iter().copied()).collect();
    let mut outcomes: Vec<(Cell, SeedOutcome)> = Vec::new();
    let mut sessions = Vec::new();
    let (mut simulate_s, mut evaluate_s) = (0.0, 0.0);
    for ((variant, cells), task_cfg) in groups.iter().zip(&configs) {
        for &seed in &plan.seeds {
            let name = session_name(*variant, seed, plan.duration_s);
            let dir = sessions_dir.join(&name);
            let done = sessions_dir.join(format!("{name}.done"));
            let scene = variant_scene(&base, *variant, seed, plan.duration_s).map_err(err)?;
            let simulated = !crate::sim::session::finished_as(&done, &scene);
            if simulated {
                let ts = clock.now_utc_us();
                let fingerprint = crate::sim::session::scene_fingerprint(&scene);
                if dir.exists() {
                    std::fs::remove_dir_all(&dir)
                        .map_err(|e| err(format!("{}: {e}", dir.display())))?;
                }
                tracing::info!(session = %name, "simulating");
                runtime
                    .block_on(crate::sim::session::simulate(scene, &name, &dir))
                    .map_err(|e| err(format!("simulating {}: {e}", dir.display())))?;
                std::fs::write(&done, fingerprint)
                    .map_err(|e| err(format!("{}: {e}", done.display())))?;
                simulate_s += secs(&clock, ts);
            }
            let te = clock.now_utc_us();
            tracing::info!(session = %name, tasks = cells.len(), "replaying through the focus tasks");
            let truth = read_truth(&dir).map_err(err)?;
            let collected = replay_results(&dir, task_cfg)
                .map_err(|e| err(format!("replaying {}: {e}", dir.display())))?;
            for (i, c) in cells.iter().enumerate() {
                let task = task_cfg
                    .tasks
                    .get(i)
                    .ok_or_else(|| err("internal: task list"))?;
                let settings = EvalSettings {
                    method: c.method.name().to_owned(),
                    task: Some(task.id),
                    samples_n: c.setting.samples_n as usize,
                    epc_prefixes: task.epcs.iter().map(|p| p.as_str().to_owned()).collect(),
                    ..EvalSettings::default()
                };
                let report = evaluate(&truth, &collected.results, &settings);
                let shown =
                    |v: Option<f64>| v.map_or_else(|| "none".to_owned(), |v| format!("{v:.3}"));
                tracing::info!(
                    session = %name, task = %task.name,
                    tpr = %shown(report.tpr_at_fpr_0_1), error = %shown(report.localization_error),
                    positives = report.segments.positive, negatives = report.segments.negative,
                    "evaluated"
                );
                outcomes.push((*c, SeedOutcome::from_report(seed, &report)));
            }
            evaluate_s += secs(&clock, te);
            sessions.push(SessionInfo {
                name,
                variant: *variant,
                seed,
                reads: collected.fed.reads,
                frames: collected.fed.frames,
                simulated,
            });
        }
    }
    let cells = pool_all(&all_cells, outcomes);
    let results = ExperimentResults {
        plan,
        run: RunInfo {
            command: std::env::args().collect::<Vec<_>>().join(" "),
            date_utc: utc_date(t0 / 1_000_000),
            machine: machine(),
            wall_s: secs(&clock, t0),
            simulate_s,
            evaluate_s,
            profile: if cfg!(debug_assertions) {
                "debug"
            } else {
                "release"
            }
            .into(),
        },
        sessions,
        cells,
    };
    let written = write_results(&a.out, &results).map_err(err)?;
    if let Some(doc) = &a.doc {
        write_doc(doc, &a.out, &results)?;
    }
    let headline = |m: Method| {
        plans
            .first()
            .and_then(|p| p.settings.first())
            .and_then(|s| results.cell(s, m))
            .map(|p| (m.name(), p.tpr_at_fpr_0_1, p.localization_error))
    };
    #[derive(Serialize)]
    struct Summary<'a> {
        out: String,
        files: Vec<String>,
        wall_s: f64,
        default_setup: Vec<(&'a str, Option<f64>, Option<f64>)>,
    }
    let summary = Summary {
        out: a.out.display().to_string(),
        files: written.iter().map(|p| p.display().to_string()).collect(),
        wall_s: results.run.wall_s,
        default_setup: Method::ALL.into_iter().filter_map(headline).collect(),
    };
    let line = serde_json::to_string(&summary).map_err(err)?;
    writeln!(std::io::stdout().lock(), "{line}").map_err(CliError::Output)?;
    Ok(())
}

/// Splices the tables into `doc` and copies the figures to `results/` beside it.
fn write_doc(doc: &Path, out: &Path, r: &ExperimentResults) -> Result<(), CliError> {
    let fig_dir = doc
        .parent()
        .unwrap_or_else(|| Path::new("."))
        .join("results");
    std::fs::create_dir_all(&fig_dir).map_err(|e| err(format!("{}: {e}", fig_dir.display())))?;
    for f in Figure::ALL {
        let from = out.join(f.file_name());
        let to = fig_dir.join(f.file_name());
        std::fs::copy(&from, &to).map_err(|e| {
            err(format!(
                "copying {} to {}: {e}",
                from.display(),
                to.display()
            ))
        })?;
    }
    let old = match std::fs::read_to_string(doc) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(err(format!("{}: {e}", doc.display()))),
    };
    let new = splice_generated(&old, &results_markdown(r, "results"));
    std::fs::write(doc, new).map_err(|e| err(format!("{}: {e}", doc.display())))
}

/// `YYYY-MM-DD HH:MM` of a Unix time, UTC (days to civil date: H. Hinnant's algorithm).
pub fn utc_date(unix_s: u64) -> String {
    let days = (unix_s / 86_400) as i64;
    let rem = unix_s % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}",
        rem / 3600,
        (rem % 3600) / 60
    )
}

/// CPU model, core count and OS, from /proc/cpuinfo and /etc/os-release (what is missing is
/// left out).
pub fn machine() -> String {
    let read = |p: &str| std::fs::read_to_string(p).unwrap_or_default();
    let cpu = read("/proc/cpuinfo")
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split_once(':'))
        .map(|(_, v)| v.trim().to_owned())
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    let os = read("/etc/os-release")
        .lines()
        .find_map(|l| l.strip_prefix("PRETTY_NAME="))
        .map(|v| v.trim_matches('"').to_owned())
        .unwrap_or_else(|| std::env::consts::OS.into());
    format!("{cpu}, {cores} cores, {os}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates_are_the_civil_utc_dates() {
        assert_eq!(utc_date(0), "1970-01-01 00:00");
        // 1700000000 s: 2023-11-14T22:13:20Z (the scenes' start instant).
        assert_eq!(utc_date(1_700_000_000), "2023-11-14 22:13");
        // A leap day: 2024-02-29T12:00:00Z = 1709208000.
        assert_eq!(utc_date(1_709_208_000), "2024-02-29 12:00");
    }

    #[test]
    fn the_generated_configuration_has_one_task_per_cell_with_its_parameters() {
        let cfg =
            Config::load(Path::new(env!("CARGO_MANIFEST_DIR")).join("config/demo.toml")).unwrap();
        let plans = figures();
        let groups = cells_by_variant(&plans);
        let (variant, cells) = &groups[2];
        let out = config_for(&cfg, cells, *variant).unwrap();
        assert_eq!(out.tasks.len(), cells.len());
        for (i, (t, c)) in out.tasks.iter().zip(cells).enumerate() {
            assert_eq!(usize::from(t.id), i);
            let TaskSpec::Focus { params, .. } = &t.spec else {
                panic!("not focus")
            };
            assert_eq!(params.method, c.method);
            assert_eq!(params.samples_n, c.setting.samples_n);
            assert_eq!(params.top_k, c.setting.top_k);
        }
        assert_eq!(
            usize::from(out.reader.tag_population),
            variant.roi_objects + variant.false_positive_tags
        );
    }
}
