//! `tagsight locate SESSION --out DIR [--config FILE]`: runs an `mvo` task (RF-MVO, thesis
//! ch. 4) over a session by replay, through the daemon's graph
//! ([`crate::daemon::collect::replay_results`]), and writes each tag's final position to
//! `DIR/positions.json`:
//!
//! ```json
//! {"tags": [{"epc": "E280...", "position_m": [x, y, z], "hdop": 0.4, "arrays": 12,
//!            "scale": 1.0, "family": "circle", "family_note": "..."}], "counters": {...}}
//! ```
//!
//! `family` is present only when the antenna positions leave a family of equally good
//! positions (all on a line: a circle around it; all in a plane: the mirror pair); the
//! position is then the member in front of the antennas. With a session that carries
//! `poses.csv` no camera and no configuration file are needed: the task's antennas are the
//! ports the file places, the reader mode is Max Throughput (mode 0, the thesis' Table 4.2;
//! `--pr-ask` for the others), and `--boresight` / `--up` give the world frame's directions.
//! With `--config`, its first `mvo` task is run (or `--task NAME`), alone; `--pose-source vo`
//! runs it on monocular visual odometry (the session's video, the config's camera and
//! antenna-offset calibration) even when the session has a `poses.csv`, `--pose-source poses`
//! insists on the file (default: the task's `pose_source`). With visual odometry the positions
//! are in the camera frame of the VO map's first tracked frame (`frame` in positions.json:
//! x right, y down, z forward, metres at the searched scale γ*).

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::CliError;
use crate::config::{Config, MvoPoseSource, TaskKind, TaskSpec};
use crate::daemon::collect::replay_results;
use crate::daemon::mvo::MvoTaskCounters;
use crate::results::{Position, PositionFamily, TaskResult};

/// Arguments of `tagsight locate`.
#[derive(Debug, Clone, clap::Args)]
pub struct LocateArgs {
    /// The session directory (with `poses.csv` unless visual odometry is available).
    #[arg(value_name = "SESSION")]
    pub session: PathBuf,
    /// Where positions.json goes (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// A daemon configuration whose mvo task is run (default: one made from the session).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// With --config: the mvo task to run, by name (default: the first).
    #[arg(long, value_name = "NAME")]
    pub task: Option<String>,
    /// Without --config: where the antennas look in the poses' world frame, `x,y,z`.
    #[arg(long, value_name = "X,Y,Z", default_value = "0,0,1", value_parser = parse_vector)]
    pub boresight: [f64; 3],
    /// Without --config: up in the poses' world frame, `x,y,z`.
    #[arg(long, value_name = "X,Y,Z", default_value = "0,-1,0", value_parser = parse_vector)]
    pub up: [f64; 3],
    /// With --config: where the antenna positions come from, replacing the task's
    /// `pose_source`: `poses` (the session's poses.csv), `vo` (visual odometry on its video,
    /// even when it has a poses.csv), `auto` (poses.csv when present).
    #[arg(long, value_name = "SOURCE", value_parser = parse_pose_source)]
    pub pose_source: Option<MvoPoseSource>,
    /// Without --config: the thesis' lowest-HDOP choice (Sec. 4.5) instead of the whole track.
    #[arg(long)]
    pub lowest_hdop: bool,
    /// Without --config: the reader ran a PR-ASK mode (phases mod π, sign-reversed).
    #[arg(long)]
    pub pr_ask: bool,
}

/// `--pose-source`.
///
/// # Errors
/// A word other than `auto`, `poses`, `vo`.
pub fn parse_pose_source(s: &str) -> Result<MvoPoseSource, String> {
    match s {
        "auto" => Ok(MvoPoseSource::Auto),
        "poses" => Ok(MvoPoseSource::Poses),
        "vo" => Ok(MvoPoseSource::Vo),
        "camera-path" => Ok(MvoPoseSource::CameraPath),
        _ => Err(format!(
            "expected auto, poses, vo or camera-path, got `{s}`"
        )),
    }
}

/// `cfg`'s mvo tasks with `pose_source` replaced (`--pose-source`).
pub fn with_pose_source(mut cfg: Config, source: Option<MvoPoseSource>) -> Config {
    if let Some(src) = source {
        for t in &mut cfg.tasks {
            if let TaskSpec::Mvo { params, .. } = &mut t.spec {
                params.pose_source = src;
            }
        }
    }
    cfg
}

fn parse_vector(s: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("expected x,y,z: {e}"))?;
    match v.as_slice() {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok([*x, *y, *z]),
        _ => Err(format!("expected three finite numbers x,y,z, got `{s}`")),
    }
}

/// One tag in positions.json.
#[derive(Debug, Clone, Serialize)]
pub struct LocatedTag {
    /// EPC, lower-case hex.
    pub epc: String,
    /// Metres, the pose source's world frame.
    pub position_m: [f64; 3],
    /// Eq. 4.31.
    pub hdop: f64,
    /// Array groups behind the estimate.
    pub arrays: u32,
    /// γ* (1 with a known path).
    pub scale: f64,
    /// `circle` or `mirror` when the geometry leaves a family.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub family: Option<&'static str>,
    /// What the family means.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub family_note: Option<&'static str>,
}

/// positions.json.
#[derive(Debug, Clone, Serialize)]
pub struct Located {
    /// `"poses"` (the poses' world frame) or `"vo"`.
    pub pose_source: String,
    /// The frame the positions are in.
    pub frame: String,
    /// Each tag's final position, by EPC.
    pub tags: Vec<LocatedTag>,
    /// What the task counted.
    pub counters: MvoTaskCounters,
}

/// The configuration `locate` runs without `--config`: the session's pose ports, one mvo task.
///
/// # Errors
/// [`CliError::Config`] if the made-up file does not validate (a bug), poses errors.
pub fn session_config(dir: &Path, args: &LocateArgs) -> Result<Config, CliError> {
    let poses = crate::source::replay::poses::read_session_poses(dir)
        .map_err(|e| CliError::Unfit(e.to_string()))?
        .ok_or_else(|| {
            CliError::Unfit(format!(
                "{}: no poses.csv; without one, give --config with an mvo task whose \
                 calibration names the camera and the antennas' offsets (visual odometry)",
                dir.display()
            ))
        })?;
    let ports: Vec<u16> = poses.antennas.keys().copied().collect();
    if ports.is_empty() {
        return Err(CliError::Unfit(format!(
            "{}: poses.csv places no antenna (only `camera` rows)",
            dir.display()
        )));
    }
    let list = ports
        .iter()
        .map(u16::to_string)
        .collect::<Vec<_>>()
        .join(", ");
    let v = |a: [f64; 3]| format!("[{:?}, {:?}, {:?}]", a[0], a[1], a[2]);
    let text = format!(
        "[reader]\naddress = \"127.0.0.1\"\nantennas = [{list}]\nreader_mode = \"{mode}\"\n\
         [camera]\n[[tasks]]\nkind = \"mvo\"\nname = \"locate\"\nantennas = [{list}]\n\
         [tasks.params]\nselection = \"{sel}\"\nboresight = {b}\nup = {u}\n",
        mode = if args.pr_ask {
            "autoset-dense"
        } else {
            "max-throughput"
        },
        sel = if args.lowest_hdop {
            "lowest-hdop"
        } else {
            "whole-track"
        },
        b = v(args.boresight),
        u = v(args.up),
    );
    Ok(Config::from_toml_str(&text, Path::new("(locate)"), dir)?)
}

/// `cfg` with only its mvo task named `task` (or the first).
///
/// # Errors
/// [`CliError::Unfit`] when there is none.
pub fn only_mvo_task(mut cfg: Config, task: Option<&str>) -> Result<Config, CliError> {
    let pick = cfg
        .tasks
        .iter()
        .position(|t| t.kind() == TaskKind::Mvo && task.is_none_or(|n| t.name == n))
        .ok_or_else(|| {
            CliError::Unfit(match task {
                Some(n) => format!("the configuration has no mvo task named `{n}`"),
                None => "the configuration has no mvo task".into(),
            })
        })?;
    let mut t = cfg.tasks.swap_remove(pick);
    t.id = 0;
    cfg.tasks = vec![t];
    Ok(cfg)
}

/// Each tag's last published position (the task publishes a tag again only when it
/// improved, so the last is its best).
pub fn final_positions(results: &[TaskResult]) -> Vec<Position> {
    let mut by_epc = std::collections::BTreeMap::new();
    for r in results {
        if let TaskResult::Position(p) = r {
            by_epc.insert(p.epc, *p);
        }
    }
    by_epc.into_values().collect()
}

/// Runs the task over the session; the final positions and the counters.
///
/// # Errors
/// Configuration ([`CliError::Setup`], exit 78), session and replay errors.
pub fn locate(
    dir: &Path,
    cfg: &Config,
    config_path: &Path,
) -> Result<(Vec<Position>, MvoTaskCounters), CliError> {
    let collected = replay_results(dir, cfg).map_err(|e| match e {
        crate::daemon::collect::CollectError::App(source) => CliError::Setup {
            file: config_path.to_owned(),
            source,
        },
        crate::daemon::collect::CollectError::Replay(r) => CliError::Replay(r),
        other => CliError::Daemon(other.to_string()),
    })?;
    let counters = collected
        .mvo
        .first()
        .map(|(_, c)| c.clone())
        .unwrap_or_default();
    Ok((final_positions(&collected.results), counters))
}

/// positions.json's content.
pub fn located(positions: &[Position], counters: MvoTaskCounters) -> Located {
    let vo = counters.pose_source == "vo";
    Located {
        pose_source: counters.pose_source.clone(),
        frame: match (vo, counters.vo_anchor_utc_ns) {
            (true, Some(t)) => format!(
                "the camera frame of the visual-odometry map's first tracked frame (UTC ns \
                 {t}): x right, y down, z forward, origin at its centre, metres at the \
                 searched scale"
            ),
            (true, None) => "visual odometry never tracked: no frame".to_owned(),
            (false, _) => "the world frame of poses.csv, metres".to_owned(),
        },
        tags: positions
            .iter()
            .map(|p| LocatedTag {
                epc: p.epc.to_hex(),
                position_m: p.position_m,
                hdop: p.hdop,
                arrays: p.arrays,
                scale: p.scale,
                family: match p.family {
                    PositionFamily::Determined => None,
                    f => Some(f.name()),
                },
                family_note: match p.family {
                    PositionFamily::Determined => None,
                    PositionFamily::Circle => Some(
                        "the antenna positions lie on a line: every point of a circle around \
                         it fits equally; this is the member in front of the antennas",
                    ),
                    PositionFamily::Mirror => Some(
                        "the antenna positions lie in a plane: this point and its mirror image \
                         fit equally; this is the one in front of the antennas",
                    ),
                },
            })
            .collect(),
        counters,
    }
}

/// Runs `tagsight locate`.
///
/// # Errors
/// As [`locate`]; writing the file.
pub fn run(args: &LocateArgs) -> Result<(), CliError> {
    let (cfg, path) = match &args.config {
        Some(p) => (
            with_pose_source(
                only_mvo_task(Config::load(p)?, args.task.as_deref())?,
                args.pose_source,
            ),
            p.clone(),
        ),
        None => (
            session_config(&args.session, args)?,
            PathBuf::from("(locate)"),
        ),
    };
    let (positions, counters) = locate(&args.session, &cfg, &path)?;
    let out = located(&positions, counters);
    std::fs::create_dir_all(&args.out).map_err(CliError::Output)?;
    let file = args.out.join("positions.json");
    let text = serde_json::to_string_pretty(&out).map_err(|e| CliError::Output(e.into()))?;
    std::fs::write(&file, text + "\n").map_err(CliError::Output)?;
    println!(
        "{}",
        serde_json::json!({"positions": file, "tags": out.tags.len(),
            "reads": out.counters.reads, "reads_used": out.counters.reads_used,
            "published": out.counters.published, "pose_source": out.pose_source,
            "vo_tracked": out.counters.vo_tracked, "frames": out.counters.frames})
    );
    Ok(())
}
