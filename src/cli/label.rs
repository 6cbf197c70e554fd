//! `tagsight label orien3d SESSION --config FILE [--task NAME] [--out FILE]`: the azimuth α and
//! elevation β of the reader antenna seen from an orien3d task's two-tag array, per video frame
//! of a session, from the camera alone (thesis Sec. 5.6, Eq. 5.29–5.30;
//! `vision::orien3d_label`): the checkerboard on the array's face found and its pose solved
//! with the intrinsics of the task's `calibration.camera`, the antenna placed by
//! `params.label.antenna_in_camera_m` (an installer's tape), the array behind the board by
//! `params.label.array_in_board_m`. Never reads the session's `truth.json`.
//!
//! Output: CSV, one line per frame (`--out FILE`, else stdout),
//!
//! ```text
//! utc_ns,frame_index,status,azimuth_deg,elevation_deg,reprojection_error_px,antenna_x_m,antenna_y_m,antenna_z_m,run
//! 1700000000000000000,0,no_board,,,,,,,
//! 1700000000033333333,1,labelled,93.412,41.007,0.081,-0.0451,0.6124,0.5331,0
//! ```
//!
//! `status` is `labelled` or `no_board` (the board not found, or a pose that is not finite);
//! the antenna columns are its place in the array frame before Eq. 5.30's absolute values;
//! `run` numbers the runs of consecutive views the 180° turn of a symmetric board was carried
//! through. With `--out`, a JSON summary goes to stdout.

use std::io::Write;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use serde_json::json;

use super::CliError;
use crate::config::{Config, TaskKind, TaskSpec};
use crate::model::Timestamp;
use crate::source::replay::video::{FrameTimes, Frames, VideoReader};
use crate::source::replay::{Session, FRAMES_CSV, VIDEO_NAME};
use crate::vision::calibrate::{Board, CalibrationError, CameraCalibration};
use crate::vision::orien3d_label::{board_view, label_views, BoardView, LabelGeometry};

/// Arguments of `tagsight label`.
#[derive(Debug, Clone, clap::Args)]
pub struct LabelArgs {
    /// What to label.
    #[command(subcommand)]
    pub target: LabelTarget,
}

/// The labels.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum LabelTarget {
    /// The antenna's azimuth and elevation seen from an orien3d task's two-tag array, per
    /// video frame, from the checkerboard on the array's face (thesis Sec. 5.6).
    Orien3d(Orien3dLabelArgs),
}

/// Arguments of `tagsight label orien3d`.
#[derive(Debug, Clone, clap::Args)]
pub struct Orien3dLabelArgs {
    /// The session directory (video.avi and frames.csv).
    #[arg(value_name = "SESSION")]
    pub session: PathBuf,
    /// The configuration whose orien3d task describes the array (calibration.camera,
    /// params.label).
    #[arg(long, value_name = "FILE")]
    pub config: PathBuf,
    /// The orien3d task, by name (default: the first).
    #[arg(long, value_name = "NAME")]
    pub task: Option<String>,
    /// The CSV file to write (default: stdout).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// Runs `tagsight label`.
///
/// # Errors
/// What [`orien3d`] reports.
pub fn run(a: &LabelArgs) -> Result<(), CliError> {
    match &a.target {
        LabelTarget::Orien3d(a) => orien3d(a),
    }
}

/// What the labelling takes from the configuration.
struct Setup {
    geometry: LabelGeometry,
    calibration: CameraCalibration,
    camera_file: PathBuf,
    task: String,
}

fn setup(a: &Orien3dLabelArgs) -> Result<Setup, CliError> {
    let cfg = Config::load(&a.config)?;
    let config = a.config.display();
    let bad = |m: String| CliError::LabelConfig(format!("{config}: {m}"));
    let (index, task) = cfg
        .tasks
        .iter()
        .enumerate()
        .find(|(_, t)| {
            t.kind() == TaskKind::Orien3d && a.task.as_deref().is_none_or(|n| t.name == n)
        })
        .ok_or_else(|| {
            bad(format!(
                "no orien3d task{}",
                a.task
                    .as_ref()
                    .map_or(String::new(), |n| format!(" named {n:?}"))
            ))
        })?;
    let TaskSpec::Orien3d {
        params,
        calibration,
    } = &task.spec
    else {
        return Err(bad("internal: not an orien3d task".into()));
    };
    let key = format!("tasks[{index}] ({})", task.name);
    let camera_file = calibration.camera.clone().ok_or_else(|| {
        bad(format!(
            "{key}: calibration.camera is missing: the labels need the camera's intrinsics \
             (tagsight calibrate camera)"
        ))
    })?;
    let label = &params.label;
    let dx = label.antenna_in_camera_m.ok_or_else(|| {
        bad(format!(
            "{key}: params.label.antenna_in_camera_m is missing: the antenna's place from the \
             camera along the camera's axes (x right, y down, z forward), metres, by tape"
        ))
    })?;
    let calibration = CameraCalibration::load(&camera_file)
        .map_err(|e| bad(format!("{key}: calibration.camera: {e}")))?;
    let board = Board {
        cols: label.board[0],
        rows: label.board[1],
        square_m: label.square_m,
    };
    board
        .validate()
        .map_err(|e| bad(format!("{key}: params.label: {e}")))?;
    Ok(Setup {
        geometry: LabelGeometry {
            board,
            antenna_in_camera_m: Vector3::from(dx),
            array_in_board_m: Vector3::from(label.array_in_board_m),
            antenna_side: label.antenna_side,
        },
        calibration,
        camera_file,
        task: task.name.clone(),
    })
}

/// The session's frames, decoded, with their `frames.csv` times.
fn frames(session: &Path) -> Result<Frames, CliError> {
    let s = Session::open(session)?;
    let (video, _) = s.video().ok_or_else(|| {
        CliError::Label(format!(
            "{}: no video (video.avi): the labels come from the camera",
            session.display()
        ))
    })?;
    let times = s.frame_times().ok_or_else(|| {
        CliError::Label(format!(
            "{}: no {FRAMES_CSV}: the labels are dated by it",
            session.display()
        ))
    })?;
    let reader = VideoReader::open(video, true)?;
    Ok(Frames::new(
        reader,
        FrameTimes::Csv {
            path: session.join(FRAMES_CSV),
            times: times.to_vec(),
        },
    ))
}

/// `tagsight label orien3d`.
///
/// # Errors
/// [`CliError::Config`] / [`CliError::LabelConfig`] for the configuration, the camera
/// calibration file and a video of another size than the intrinsics' (exit 78);
/// [`CliError::Replay`] for a session that cannot be read (naming the file and frame or
/// line); [`CliError::Label`] for a session without video or frames.csv;
/// [`CliError::Calibrate`] for an unusable frame; [`CliError::Write`] for the output.
pub fn orien3d(a: &Orien3dLabelArgs) -> Result<(), CliError> {
    let setup = setup(a)?;
    let intrinsics = setup.calibration.intrinsics;
    let video_name = a.session.join(VIDEO_NAME);
    let mut frames_seen: Vec<(u64, Timestamp)> = Vec::new();
    let mut views: Vec<(Timestamp, Option<BoardView>)> = Vec::new();
    for frame in frames(&a.session)? {
        let frame = frame?;
        let name = format!("{} frame {}", video_name.display(), frame.index);
        let view = match &frame.image {
            None => None,
            Some(image) => match board_view(image, &name, &intrinsics, &setup.geometry.board) {
                Ok(v) => v,
                Err(e @ CalibrationError::ImageSize { .. }) => {
                    return Err(CliError::LabelConfig(format!(
                        "{}: {e}: the camera calibration is for another camera",
                        setup.camera_file.display()
                    )))
                }
                // A pose solvePnP cannot make sense of is a frame without a label.
                Err(CalibrationError::Degenerate { .. }) => None,
                Err(e) => return Err(e.into()),
            },
        };
        frames_seen.push((frame.index, frame.utc_ns));
        views.push((frame.utc_ns, view));
    }
    let labels = label_views(&views, &setup.geometry);

    let mut text = String::from(
        "utc_ns,frame_index,status,azimuth_deg,elevation_deg,reprojection_error_px,antenna_x_m,\
         antenna_y_m,antenna_z_m,run\n",
    );
    let mut labelled = 0usize;
    let mut runs = 0usize;
    for ((index, t), label) in frames_seen.iter().zip(&labels) {
        match label {
            Some(l) => {
                labelled += 1;
                runs = runs.max(l.run + 1);
                let p = l.antenna_in_array_m;
                text.push_str(&format!(
                    "{t},{index},labelled,{:.4},{:.4},{:.4},{:.5},{:.5},{:.5},{}\n",
                    l.azimuth_deg, l.elevation_deg, l.reprojection_px, p.x, p.y, p.z, l.run
                ));
            }
            None => text.push_str(&format!("{t},{index},no_board,,,,,,,\n")),
        }
    }
    let frames = frames_seen.len();
    let summary = json!({
        "task": setup.task,
        "session": a.session.display().to_string(),
        "camera": setup.camera_file.display().to_string(),
        "frames": frames,
        "labelled": labelled,
        "labelled_fraction": if frames == 0 { 0.0 } else { labelled as f64 / frames as f64 },
        "runs": runs,
        "out": a.out.as_ref().map(|p| p.display().to_string()),
    });
    match &a.out {
        Some(path) => {
            std::fs::write(path, text).map_err(|error| CliError::Write {
                path: path.clone(),
                error,
            })?;
            println!("{summary}");
        }
        None => {
            let mut out = std::io::stdout().lock();
            match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
                Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {}
                r => r.map_err(CliError::Output)?,
            }
            tracing::info!(%summary, "labels written");
        }
    }
    Ok(())
}
