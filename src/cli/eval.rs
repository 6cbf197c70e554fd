//! `tagsight eval SESSION --out DIR [--config FILE] [--task NAME] [--method M]`: runs a
//! configuration's RF-Focus task over a simulated session by replay and compares its results
//! with the session's `truth.json` (thesis Sec. 3.5.4: ROC as Fig. 3.18, localisation error as
//! Fig. 3.19; the measures are [`crate::eval`]'s).
//!
//! The configuration (default `config/demo.toml`, the simulated conveyor's hardware and
//! calibration) names the focus task: the first one, or `--task NAME`. `--method` replaces its
//! `params.method` (rf-focus | tagvision | tellme | rssi-diff). Only that task is run (the
//! others would only cost time); the replay is lossless and unpaced
//! ([`crate::daemon::collect::replay_results`]). There is no threshold to give: the ROC sweeps
//! δ_ROI, and the report says which δ_ROI reaches its TPR at FPR ≤ 0.1.
//!
//! Writes `DIR/report.json`, `DIR/roc.png`, `DIR/error_cdf.png`; prints a one-line JSON summary
//! on stdout. A configuration error exits 78, like every command.
//!
//! An `mvo` task (`--task` naming one, or a configuration with no focus task, such as
//! `config/cart.toml`) is scored instead by RF-MVO's measures ([`crate::eval::mvo`]): each
//! tag's final position against the truth, `report.json` with `mean_error_m`,
//! `median_error_m`, `per_axis_error_m`, `scale_error`, `latency_ms_per_array` and `tags`.
//! An `orien3d` task (`--task`, or a configuration with only orien3d tasks, such as
//! `config/orien3d.toml`) by RF-Orien3D's ([`crate::eval::orien3d`]): every published
//! orientation against the truth, `report.json` with `median_azimuth_deg`,
//! `median_elevation_deg`, `samples`, and the plots `orientation.png` (estimated and true
//! azimuth and elevation over time) and `orientation_error_cdf.png`.

use std::io::Write;
use std::path::PathBuf;

use serde::Serialize;

use super::CliError;
use crate::config::{Config, TaskKind, TaskSpec};
use crate::daemon::collect::replay_results;
use crate::eval::files::{read_truth, write_outputs};
use crate::eval::{evaluate, EvalSettings, SegmentCounts};
use crate::fusion::focus::Method;

/// Arguments of `tagsight eval`.
#[derive(Debug, Clone, clap::Args)]
pub struct EvalArgs {
    /// The session directory; it must hold a `truth.json` (`tagsight simulate` writes one).
    #[arg(value_name = "SESSION")]
    pub session: PathBuf,
    /// The daemon configuration whose focus task is evaluated (required: no path relative to
    /// where the binary runs is assumed; the repository's `config/demo.toml` describes the
    /// simulated conveyor session).
    #[arg(long, value_name = "FILE", required = true)]
    pub config: PathBuf,
    /// The focus task to evaluate, by name (default: the first focus task).
    #[arg(long, value_name = "NAME")]
    pub task: Option<String>,
    /// The matching score to run the task with, replacing its `params.method`.
    #[arg(long, value_name = "METHOD", value_parser = parse_method)]
    pub method: Option<Method>,
    /// Where report.json, roc.png and error_cdf.png go (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// An mvo task's pose source, replacing its `pose_source`: `poses`, `vo` (visual
    /// odometry even when the session has a poses.csv, so both can be compared), `auto`.
    #[arg(long, value_name = "SOURCE", value_parser = super::locate::parse_pose_source)]
    pub pose_source: Option<crate::config::MvoPoseSource>,
    /// Also write the session's video with what the task decided drawn on it (boxes, EPC
    /// labels, green in the ROI / red not, trajectory trails), MJPG AVI.
    #[arg(long, value_name = "FILE")]
    pub video: Option<PathBuf>,
}

fn parse_method(s: &str) -> Result<Method, String> {
    s.parse::<Method>().map_err(|e| e.to_string())
}

/// `--video`: where it went and what was drawn.
#[derive(Debug, Serialize)]
struct VideoSummary {
    path: String,
    #[serde(flatten)]
    stats: crate::vision::annotate::AnnotateStats,
}

/// The line printed on stdout.
#[derive(Debug, Serialize)]
struct Summary<'a> {
    /// The annotated video and what was written into it, when asked for.
    #[serde(skip_serializing_if = "Option::is_none")]
    video: Option<VideoSummary>,
    method: &'a str,
    task: &'a str,
    tpr_at_fpr_0_1: Option<f64>,
    threshold_at_fpr_0_1: Option<f64>,
    localization_error: Option<f64>,
    auc: Option<f64>,
    operating_point: crate::eval::OperatingPoint,
    events: crate::eval::events::EventScores,
    segments: SegmentCounts,
    frames: usize,
    undecided: usize,
    missed_roi_tags: usize,
    report: String,
}

/// Runs `tagsight eval`.
///
/// # Errors
/// [`CliError::Config`] for a bad configuration (exit 78), [`CliError::Eval`] when there is no
/// such focus task, the session has no truth, the replay fails or a file cannot be written.
pub fn run(args: &EvalArgs) -> Result<(), CliError> {
    let mut cfg = Config::load(&args.config)?;
    if is_mvo_eval(&cfg, args.task.as_deref()) {
        return run_mvo(args, cfg);
    }
    if is_orien3d_eval(&cfg, args.task.as_deref()) {
        return run_orien3d(args, cfg);
    }
    let index = pick_task(&cfg, args.task.as_deref())
        .map_err(|why| CliError::Eval(format!("{}: {why}", args.config.display())))?;
    // Only the evaluated task runs; it keeps its id (the id its results carry).
    let mut task = cfg.tasks.swap_remove(index);
    let TaskSpec::Focus { params, .. } = &mut task.spec else {
        return Err(CliError::Eval(
            "internal: picked a task that is not focus".into(),
        ));
    };
    if let Some(m) = args.method {
        params.method = m;
    }
    let method = params.method;
    let samples_n = params.samples_n as usize;
    let delta_roi = params.delta_roi;
    cfg.tasks = vec![task.clone()];
    let truth = read_truth(&args.session).map_err(|e| CliError::Eval(e.to_string()))?;
    let prefixes: Vec<String> = task.epcs.iter().map(|p| p.as_str().to_owned()).collect();
    crate::eval::fit::check_fits_focus(&truth, &prefixes, crate::eval::fit::Need::InView)
        .map_err(|e| CliError::Eval(format!("{}: {e}", args.session.display())))?;
    tracing::info!(
        session = %args.session.display(), task = %task.name, %method,
        "replaying the session through the focus task"
    );
    let collected = replay_results(&args.session, &cfg)
        .map_err(|e| CliError::Eval(format!("replaying {}: {e}", args.session.display())))?;
    let settings = EvalSettings {
        method: method.name().to_owned(),
        task: Some(task.id),
        samples_n,
        epc_prefixes: task.epcs.iter().map(|p| p.as_str().to_owned()).collect(),
        delta_roi: Some(delta_roi),
        ..EvalSettings::default()
    };
    let mut report = evaluate(&truth, &collected.results, &settings);
    report.config = serde_json::json!({
        "file": args.config.display().to_string(),
        "task": task.to_file(),
    });
    report.run = serde_json::json!({
        "session": args.session.display().to_string(),
        "reads_fed": collected.fed.reads,
        "frames_fed": collected.fed.frames,
        "late_reads": collected.late_reads,
        "focus": collected.focus.iter().find(|(id, _)| *id == task.id).map(|(_, c)| c),
    });
    let out = write_outputs(&args.out, &report).map_err(|e| CliError::Eval(e.to_string()))?;
    let video = match &args.video {
        Some(path) => Some(
            crate::vision::annotate::write_annotated_video(&args.session, &collected.results, path)
                .map_err(|e| CliError::Eval(format!("annotated video: {e}")))?,
        ),
        None => None,
    };
    let summary = Summary {
        method: &report.method,
        task: &task.name,
        tpr_at_fpr_0_1: report.tpr_at_fpr_0_1,
        threshold_at_fpr_0_1: report.threshold_at_fpr_0_1,
        localization_error: report.localization_error,
        auc: report.auc,
        operating_point: report.operating_point,
        events: report.events,
        segments: report.segments,
        frames: report.frames,
        undecided: report.undecided.len(),
        missed_roi_tags: report.missed_roi_tags.len(),
        report: out.report.display().to_string(),
        video: video
            .zip(args.video.as_ref())
            .map(|(stats, p)| VideoSummary {
                path: p.display().to_string(),
                stats,
            }),
    };
    let line =
        serde_json::to_string(&summary).map_err(|e| CliError::Eval(format!("summary: {e}")))?;
    let mut stdout = std::io::stdout().lock();
    writeln!(stdout, "{line}").map_err(CliError::Output)?;
    Ok(())
}

/// The index of the task to evaluate: `name`'s, which must be a focus task, or the first
/// focus task.
fn pick_task(cfg: &Config, name: Option<&str>) -> Result<usize, String> {
    let focus: Vec<&str> = cfg
        .tasks
        .iter()
        .filter(|t| t.kind() == TaskKind::Focus)
        .map(|t| t.name.as_str())
        .collect();
    match name {
        Some(n) => {
            let (i, t) = cfg
                .tasks
                .iter()
                .enumerate()
                .find(|(_, t)| t.name == n)
                .ok_or_else(|| format!("no task named {n:?} (focus tasks: {focus:?})"))?;
            if t.kind() == TaskKind::Focus {
                Ok(i)
            } else {
                Err(format!(
                    "task {n:?} is a {} task; eval runs focus tasks ({focus:?})",
                    t.kind().name()
                ))
            }
        }
        None => cfg
            .tasks
            .iter()
            .position(|t| t.kind() == TaskKind::Focus)
            .ok_or_else(|| "no focus task to evaluate".to_owned()),
    }
}

/// Whether `eval` scores an `mvo` task: `--task` names one, or the configuration has no focus
/// task and an mvo task.
fn is_mvo_eval(cfg: &Config, name: Option<&str>) -> bool {
    match name {
        Some(n) => cfg
            .tasks
            .iter()
            .any(|t| t.name == n && t.kind() == TaskKind::Mvo),
        None => {
            !cfg.tasks.iter().any(|t| t.kind() == TaskKind::Focus)
                && cfg.tasks.iter().any(|t| t.kind() == TaskKind::Mvo)
        }
    }
}

/// Whether `eval` scores an `orien3d` task: `--task` names one, or the configuration has
/// neither a focus nor an mvo task and has an orien3d task.
fn is_orien3d_eval(cfg: &Config, name: Option<&str>) -> bool {
    match name {
        Some(n) => cfg
            .tasks
            .iter()
            .any(|t| t.name == n && t.kind() == TaskKind::Orien3d),
        None => {
            !cfg.tasks
                .iter()
                .any(|t| matches!(t.kind(), TaskKind::Focus | TaskKind::Mvo))
                && cfg.tasks.iter().any(|t| t.kind() == TaskKind::Orien3d)
        }
    }
}

/// `eval` of an `orien3d` task (RF-Orien3D, thesis Sec. 5.7.2): the task alone over the
/// session by lossless replay, every published orientation against the truth
/// ([`crate::eval::orien3d::evaluate_orientations`]); DIR/report.json, DIR/orientation.png,
/// DIR/orientation_error_cdf.png, one JSON line on stdout. A session whose truth has none of
/// the task's arrays is refused.
fn run_orien3d(args: &EvalArgs, mut cfg: Config) -> Result<(), CliError> {
    let index = cfg
        .tasks
        .iter()
        .position(|t| {
            t.kind() == TaskKind::Orien3d && args.task.as_deref().is_none_or(|n| t.name == n)
        })
        .ok_or_else(|| CliError::Eval("internal: no orien3d task".into()))?;
    let task = cfg.tasks.swap_remove(index);
    let TaskSpec::Orien3d { params, .. } = &task.spec else {
        return Err(CliError::Eval("internal: not an orien3d task".into()));
    };
    let truth = read_truth(&args.session).map_err(|e| CliError::Eval(e.to_string()))?;
    let known = |e: &crate::model::Epc| {
        let h = e.to_hex();
        truth
            .arrays
            .iter()
            .any(|a| a.epcs.iter().any(|t| t.eq_ignore_ascii_case(&h)))
    };
    if !params.arrays.iter().any(|[a, b]| known(a) && known(b)) {
        return Err(CliError::Eval(format!(
            "{}: the session's truth has none of the task's two-tag arrays ({} in the truth):              not an orien3d session for this configuration",
            args.session.display(),
            truth.arrays.len()
        )));
    }
    cfg.tasks = vec![task.clone()];
    tracing::info!(session = %args.session.display(), task = %task.name, "replaying the session through the orien3d task");
    let collected = replay_results(&args.session, &cfg)
        .map_err(|e| CliError::Eval(format!("replaying {}: {e}", args.session.display())))?;
    let orientations: Vec<crate::results::Orientation> = collected
        .results
        .iter()
        .filter_map(|r| match r {
            crate::results::TaskResult::Orientation(o) if o.task == task.id => Some(*o),
            _ => None,
        })
        .collect();
    let mut report = crate::eval::orien3d::evaluate_orientations(&truth, &orientations);
    let counters = collected
        .orien3d
        .iter()
        .find(|(id, _)| *id == task.id)
        .map(|(_, c)| c.clone());
    report.config = serde_json::json!({
        "file": args.config.display().to_string(),
        "task": task.to_file(),
    });
    report.run = serde_json::json!({
        "session": args.session.display().to_string(),
        "reads_fed": collected.fed.reads,
        "late_reads": collected.late_reads,
        "counters": counters,
        "ms_per_estimate": counters.as_ref().filter(|c| c.estimates > 0)
            .map(|c| c.estimate_ns as f64 / 1e6 / c.estimates as f64),
    });
    std::fs::create_dir_all(&args.out).map_err(CliError::Output)?;
    let path = args.out.join("report.json");
    let text = serde_json::to_string_pretty(&report)
        .map_err(|e| CliError::Eval(format!("report: {e}")))?;
    std::fs::write(&path, text + "\n").map_err(CliError::Output)?;
    let plots = crate::eval::plot::orientation_pngs(&args.out, &report.errors);
    if let Err(e) = &plots {
        tracing::warn!(error = %e, "no orientation plots");
    }
    let line = serde_json::json!({
        "task": task.name,
        "estimator": counters.as_ref().map(|c| c.estimator),
        "median_azimuth_deg": report.median_azimuth_deg,
        "median_elevation_deg": report.median_elevation_deg,
        "samples": report.samples,
        "estimates_per_s": report.estimates_per_s,
        "skipped": counters.as_ref().map(|c| c.skipped()),
        "report": path.display().to_string(),
    });
    let mut stdout = std::io::stdout().lock();
    writeln!(stdout, "{line}").map_err(CliError::Output)?;
    Ok(())
}

/// `eval` of an `mvo` task (RF-MVO, thesis Sec. 4.7): the task over the session by replay
/// ([`super::locate::locate`]), each tag's final position against the truth
/// ([`crate::eval::mvo::evaluate_positions`]); DIR/report.json, one JSON line on stdout.
fn run_mvo(args: &EvalArgs, cfg: Config) -> Result<(), CliError> {
    let cfg = super::locate::with_pose_source(
        super::locate::only_mvo_task(cfg, args.task.as_deref())?,
        args.pose_source,
    );
    let task = cfg.tasks[0].clone();
    let truth = read_truth(&args.session).map_err(|e| CliError::Eval(e.to_string()))?;
    if truth.tags.is_empty() {
        return Err(CliError::Eval(format!(
            "{}: the truth has no tags to score positions against",
            args.session.display()
        )));
    }
    let (positions, counters) = super::locate::locate(&args.session, &cfg, &args.config)?;
    let latency = (counters.arrays_located > 0)
        .then(|| counters.locate_ns as f64 / 1e6 / counters.arrays_located as f64);
    let mut vo_run = serde_json::Value::Null;
    let mut report = if counters.pose_source == "vo" {
        // Positions in the VO map's anchor camera frame: into the world through the true
        // camera pose at the anchor; γ_true from the VO path against the true one (Eq. 4.33).
        use crate::eval::mvo::{positions_in_world, true_vo_scale, vo_frame_to_world};
        let anchor = counters.vo_anchor_utc_ns;
        let to_world = anchor.and_then(|a| vo_frame_to_world(&truth, a));
        let scale = true_vo_scale(&truth, &counters.vo_path);
        let (world, stale) = match (anchor, &to_world) {
            (Some(a), Some(t)) => positions_in_world(&positions, t, a),
            _ => (Vec::new(), positions.len()),
        };
        vo_run = serde_json::json!({
            "anchor_utc_ns": anchor,
            "true_scale": scale.map(|s| s.0),
            "path_ate_m": scale.map(|s| s.1),
            "path_poses": counters.vo_path.len(),
            "positions_of_older_maps": stale,
            "vo_ms_per_frame": (counters.frames > 0)
                .then(|| counters.vo_ns as f64 / 1e6 / counters.frames as f64),
        });
        // No true scale (no path): scale_error is then against γ = NaN, left out below.
        let mut r = crate::eval::mvo::evaluate_positions(
            &truth,
            &world,
            scale.map_or(f64::NAN, |s| s.0),
            latency,
        );
        if r.scale_error.is_some_and(|e| !e.is_finite()) {
            r.scale_error = None;
        }
        // |γ*/Γ − 1|, free of the VO unit's size.
        vo_run["scale_error_relative"] =
            serde_json::json!(r.scale_error.zip(scale).map(|(e, s)| e / s.0));
        r
    } else {
        // The pose source is the session's metric poses.csv: γ = 1.
        crate::eval::mvo::evaluate_positions(&truth, &positions, 1.0, latency)
    };
    report.config = serde_json::json!({
        "file": args.config.display().to_string(),
        "task": task.to_file(),
    });
    report.run = serde_json::json!({
        "session": args.session.display().to_string(),
        "pose_source": if counters.pose_source == "vo" { "vo" } else { "poses.csv" },
        "vo": vo_run,
        "counters": counters,
    });
    std::fs::create_dir_all(&args.out).map_err(CliError::Output)?;
    let path = args.out.join("report.json");
    let text = serde_json::to_string_pretty(&report)
        .map_err(|e| CliError::Eval(format!("report: {e}")))?;
    std::fs::write(&path, text + "\n").map_err(CliError::Output)?;
    let line = serde_json::json!({
        "task": task.name,
        "mean_error_m": report.mean_error_m,
        "median_error_m": report.median_error_m,
        "per_axis_error_m": report.per_axis_error_m,
        "scale_error": report.scale_error,
        "pose_source": report.run["pose_source"],
        "latency_ms_per_array": report.latency_ms_per_array,
        "tags": report.tags.len(),
        "missed": report.missed,
        "family_estimates": report.family_estimates,
        "report": path.display().to_string(),
    });
    let mut stdout = std::io::stdout().lock();
    writeln!(stdout, "{line}").map_err(CliError::Output)?;
    Ok(())
}
