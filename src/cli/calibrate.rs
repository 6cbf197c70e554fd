//! `tagsight calibrate ...`: the calibration tools, whose results are files the task
//! configuration points at (issue 5). Today:
//!
//! - `calibrate camera --images DIR | --session DIR --board COLSxROWS --square-mm S --out FILE`:
//!   intrinsics and distortion by Zhang's method ([`crate::vision::calibrate::CameraCalibrator`]),
//!   from every image file in DIR (`.png`, `.jpg`, `.jpeg`, `.bmp`, `.tif`, `.tiff`, in name
//!   order) or from every `--every`-th frame of a session's `video.avi`.
//! - `calibrate belt --image F --intrinsics FILE --board COLSxROWS --square-mm S --out FILE`:
//!   the belt plane from one image of a checkerboard lying on it
//!   ([`crate::vision::calibrate::calibrate_belt`]).
//!
//! - `calibrate orien3d --apart DIR --together DIR --config FILE --out FILE`: φ_T and ε²ρ_T^Δ
//!   of a tag pair ([`super::calibrate_orien3d`], thesis Sec. 5.5).
//! - `calibrate all --out DIR [--seed N]`: every example file from simulated calibration
//!   sessions ([`super::calibrate_all`]).
//!
//! `--example` marks a file `example = true` (made from a simulated session); `--note TEXT`
//! adds a line to its comment header, which also gives the command line.
//!
//! `COLSxROWS` counts **inner corners** (a 10 x 7-square board is `9x6`). Each writes its file
//! (TOML, layout in [`crate::vision::calibrate`]) and prints a JSON summary on stdout (the
//! reprojection error, the views used and rejected). The RF calibrations (antenna positions,
//! Eq. 3.36; hardware phase offsets, Eq. 3.16-3.35) are in [`super::calibrate_rf`].

use std::path::{Path, PathBuf};

use serde_json::json;

use super::CliError;
use crate::source::replay::video::VideoReader;
use crate::vision::calibrate::{
    calibrate_belt, read_image, BeltCalibration, Board, CalibrationError, CameraCalibration,
    CameraCalibrator,
};

/// Image file extensions read from `--images DIR` (case-insensitive).
pub const IMAGE_EXTENSIONS: [&str; 6] = ["png", "jpg", "jpeg", "bmp", "tif", "tiff"];

/// Arguments of `tagsight calibrate`.
#[derive(Debug, Clone, clap::Args)]
pub struct CalibrateArgs {
    /// What to calibrate.
    #[command(subcommand)]
    pub target: CalibrateTarget,
}

/// The calibrations.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum CalibrateTarget {
    /// Camera intrinsics and lens distortion from checkerboard views (Zhang's method).
    Camera(CameraArgs),
    /// The belt plane's pose from one image of a checkerboard lying on the belt.
    Belt(BeltArgs),
    /// Antenna positions from tape-measured distances to belt-plane corners (thesis Eq. 3.36).
    Antennas(super::calibrate_rf::AntennasArgs),
    /// The hardware phase offset per antenna and channel (thesis Eq. 3.34-3.35) from
    /// calibration sessions.
    PhaseOffsets(super::calibrate_rf::PhaseOffsetsArgs),
    /// The tag phase shift and scaled modulation factor of an orien3d task's tag pair (thesis
    /// Eq. 5.15-5.28) from recordings with the tags apart and side by side.
    Orien3d(super::calibrate_orien3d::Orien3dCalibrateArgs),
    /// Every example calibration file, from simulated calibration sessions of the conveyor
    /// scene with an installer's errors; prints each calibration's error against the truth.
    All(super::calibrate_all::AllArgs),
}

/// The checkerboard, as both calibrations take it.
#[derive(Debug, Clone, clap::Args)]
pub struct BoardArgs {
    /// Inner corners per row x per column, e.g. 9x6 for a board of 10 x 7 squares.
    #[arg(long, value_name = "COLSxROWS")]
    pub board: String,
    /// Side of one square, millimetres.
    #[arg(long = "square-mm", value_name = "S")]
    pub square_mm: f64,
}

/// Arguments of `tagsight calibrate camera`.
#[derive(Debug, Clone, clap::Args)]
pub struct CameraArgs {
    /// A directory of checkerboard images.
    #[arg(
        long,
        value_name = "DIR",
        conflicts_with = "session",
        required_unless_present = "session"
    )]
    pub images: Option<PathBuf>,
    /// A session directory: frames of its video.avi are the views.
    #[arg(long, value_name = "DIR")]
    pub session: Option<PathBuf>,
    /// With --session: use every N-th frame.
    #[arg(long, value_name = "N", default_value_t = 15)]
    pub every: u64,
    /// With --session: use at most this many frames with the board found.
    #[arg(long, value_name = "N", default_value_t = 60)]
    pub max_views: usize,
    /// Hold k3 at 0 (advisable with few views or a mild lens).
    #[arg(long)]
    pub fix_k3: bool,
    /// The board.
    #[command(flatten)]
    pub board: BoardArgs,
    /// Mark the file as an example calibration (`example = true`): made from a simulated
    /// session, to be replaced with one's own.
    #[arg(long)]
    pub example: bool,
    /// A line for the file's comment header (repeatable), e.g. how the views were made.
    #[arg(long, value_name = "TEXT")]
    pub note: Vec<String>,
    /// The calibration file to write (TOML).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

/// Arguments of `tagsight calibrate belt`.
#[derive(Debug, Clone, clap::Args)]
pub struct BeltArgs {
    /// The image of the checkerboard lying on the belt.
    #[arg(long, value_name = "FILE")]
    pub image: PathBuf,
    /// The camera calibration file (from `tagsight calibrate camera`).
    #[arg(long, value_name = "FILE")]
    pub intrinsics: PathBuf,
    /// The board.
    #[command(flatten)]
    pub board: BoardArgs,
    /// Mark the file as an example calibration (`example = true`): made from a simulated
    /// session, to be replaced with one's own.
    #[arg(long)]
    pub example: bool,
    /// A line for the file's comment header (repeatable), e.g. how the views were made.
    #[arg(long, value_name = "TEXT")]
    pub note: Vec<String>,
    /// The belt calibration file to write (TOML).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

/// Runs `tagsight calibrate`; the summary goes to stdout.
///
/// # Errors
/// [`CliError::Calibrate`] naming the file or image and what is wrong;
/// [`CliError::Replay`] for an unreadable session video; [`CliError::RfCalibrate`] for the RF
/// calibrations; [`CliError::Output`].
pub fn run(args: &CalibrateArgs) -> Result<(), CliError> {
    let summary = match &args.target {
        CalibrateTarget::Camera(a) => camera(a)?,
        CalibrateTarget::Belt(a) => belt(a)?,
        CalibrateTarget::Antennas(a) => super::calibrate_rf::antennas(a)?,
        CalibrateTarget::PhaseOffsets(a) => super::calibrate_rf::phase_offsets(a)?,
        CalibrateTarget::All(a) => super::calibrate_all::run(a)?,
        CalibrateTarget::Orien3d(a) => super::calibrate_orien3d::run(a)?,
    };
    println!("{summary}");
    Ok(())
}

/// The image files of `dir`, in name order.
///
/// # Errors
/// [`CalibrationError::Read`] if the directory cannot be listed.
pub fn image_files(dir: &Path) -> Result<Vec<PathBuf>, CalibrationError> {
    let read = |source| CalibrationError::Read {
        path: dir.to_path_buf(),
        source,
    };
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(read)? {
        let path = entry.map_err(read)?.path();
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        if path.is_file() && ext.is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.as_str())) {
            files.push(path);
        }
    }
    files.sort();
    Ok(files)
}

/// The header of a file written by `calibrate camera|belt`: the example note when `example`,
/// the notes, the command line.
pub fn file_header(example: bool, notes: &[String], command: &str) -> Vec<String> {
    let mut h = Vec::new();
    if example {
        h.push(EXAMPLE_NOTE.to_string());
    }
    h.extend(notes.iter().cloned());
    h.push(format!("Command: {command}"));
    h
}

/// The note an example calibration file carries beside `example = true`.
pub const EXAMPLE_NOTE: &str =
    "Example calibration made from a simulated session; replace it with your own.";

fn board_flags(b: &BoardArgs) -> String {
    format!("--board {} --square-mm {}", b.board, b.square_mm)
}

/// `calibrate camera`: the views, Zhang's method, the file written, the summary returned.
///
/// # Errors
/// As [`run`].
pub fn camera(a: &CameraArgs) -> Result<serde_json::Value, CliError> {
    let board = Board::parse(&a.board.board, a.board.square_mm)?;
    let mut cal = CameraCalibrator::new(board)?;
    let source;
    if let Some(dir) = &a.images {
        source = dir.display().to_string();
        let files = image_files(dir)?;
        if files.is_empty() {
            return Err(CliError::Calibrate(CalibrationError::TooFewViews {
                found: 0,
                needed: crate::vision::calibrate::MIN_VIEWS,
                rejected: 0,
            }));
        }
        for f in &files {
            let img = read_image(f)?;
            let name = f.file_name().map_or_else(
                || f.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            );
            cal.add_view(&name, &img)?;
        }
    } else if let Some(dir) = &a.session {
        source = dir.display().to_string();
        if a.every == 0 {
            return Err(CliError::Calibrate(CalibrationError::Board(
                "--every must be at least 1".into(),
            )));
        }
        let mut video = VideoReader::open(&dir.join("video.avi"), true)?;
        let mut index = 0u64;
        while let Some(frame) = video.next_image()? {
            if index.is_multiple_of(a.every) {
                if let Some(img) = frame {
                    cal.add_view(&format!("frame {index}"), &img)?;
                }
            }
            if cal.views() >= a.max_views {
                break;
            }
            index += 1;
        }
    } else {
        return Err(CliError::Calibrate(CalibrationError::Board(
            "give --images DIR or --session DIR".into(),
        )));
    }
    let mut result = cal.calibrate(a.fix_k3)?;
    result.example = a.example;
    let input = match (&a.images, &a.session) {
        (Some(d), _) => format!("--images {}", d.display()),
        (None, Some(d)) => format!(
            "--session {} --every {} --max-views {}",
            d.display(),
            a.every,
            a.max_views
        ),
        (None, None) => String::new(),
    };
    let command = format!(
        "tagsight calibrate camera {input} {}{}{} --out {}",
        board_flags(&a.board),
        if a.fix_k3 { " --fix-k3" } else { "" },
        if a.example { " --example" } else { "" },
        a.out.display()
    );
    result.save_with_header(&a.out, &file_header(a.example, &a.note, &command))?;
    let max_tilt = result.views.iter().map(|v| v.tilt_deg).fold(0.0, f64::max);
    if result.weak_geometry() {
        tracing::warn!(
            "every view shows the board within {max_tilt:.1} deg of face-on: the focal length \
             is poorly determined; add views with the board tilted by 20-45 deg"
        );
    }
    Ok(json!({
        "calibration": "camera",
        "source": source,
        "out": a.out,
        "views_used": result.views.len(),
        "views_rejected": result.rejected.len(),
        "rms_reprojection_px": result.rms_reprojection_px,
        "worst_view_rms_px": result.views.iter().map(|v| v.rms_px).fold(0.0, f64::max),
        "max_view_tilt_deg": max_tilt,
        "weak_geometry": result.weak_geometry(),
        "intrinsics": result.intrinsics,
    }))
}

/// `calibrate belt`: the board found, solvePnP, the file written, the summary returned.
///
/// # Errors
/// As [`run`].
pub fn belt(a: &BeltArgs) -> Result<serde_json::Value, CliError> {
    let board = Board::parse(&a.board.board, a.board.square_mm)?;
    let camera = CameraCalibration::load(&a.intrinsics)?;
    let img = read_image(&a.image)?;
    let name = a.image.display().to_string();
    let mut result: BeltCalibration = calibrate_belt(&img, &name, &camera.intrinsics, &board)?;
    result.example = a.example;
    let command = format!(
        "tagsight calibrate belt --image {} --intrinsics {} {}{} --out {}",
        a.image.display(),
        a.intrinsics.display(),
        board_flags(&a.board),
        if a.example { " --example" } else { "" },
        a.out.display()
    );
    result.save_with_header(&a.out, &file_header(a.example, &a.note, &command))?;
    let c = result.camera_in_plane_m;
    Ok(json!({
        "calibration": "belt",
        "image": name,
        "out": a.out,
        "reprojection_rms_px": result.reprojection_rms_px,
        "camera_height_above_plane_m": c[2].abs(),
        "camera_in_plane_m": c,
        "plane": result.plane,
    }))
}
