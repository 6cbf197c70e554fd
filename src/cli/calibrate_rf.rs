//! The RF calibrations of `tagsight calibrate` (issue 5), registered in
//! [`super::calibrate::CalibrateTarget`]:
//!
//! - `calibrate antennas --measurements FILE --out antennas.toml`: each antenna's position from
//!   tape-measured distances to belt-plane corners by least squares on spheres (thesis Eq.
//!   3.36; [`crate::fusion::focus::calibration::measurements`]), residuals reported.
//! - `calibrate phase-offsets SESSION... --known-distances FILE [--antennas FILE] --out FILE`:
//!   the hardware phase offset φ_h*(A, f) per antenna and channel (thesis Eq. 3.34–3.35) from
//!   sessions with tags at known places ([`crate::fusion::focus::calibration::known_placements`]).
//! - `calibrate phase-offsets SESSION... --reflector PLAN --out FILE`: the thesis' reflector
//!   method (Eq. 3.16–3.33, then Eq. 3.34–3.35) from a reflector-free reference session and one
//!   session per reflector position ([`crate::fusion::focus::calibration::reflector_plan`]).
//!
//! Sessions are read with the replay source ([`crate::source::replay::Session`]); the table is
//! written in [`PhaseOffsetTable`]'s format with a comment header saying how it was made, and a
//! JSON summary (per entry: samples, fit quality) goes to stdout.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde_json::json;

use crate::fusion::focus::calibration::measurements::{self, LocatePortError, MeasurementFile};
use crate::fusion::focus::calibration::reflector_plan::{PlanError, PlanSkips, ReflectorPlan};
use crate::fusion::focus::calibration::{
    calibrate_with_reflector, hardware_offsets_from_known_distances, AntennaFile, AntennaFileError,
    CalibrationError, InputFileError, KnownDistancesFile, OffsetCalibration, PlacementError,
    PlacementSkips,
};
use crate::fusion::focus::offsets::{OffsetTableError, PhaseOffsetTable};
use crate::model::TagRead;
use crate::source::replay::{ReplayError, Session};

/// Why an RF calibration failed; each message names the file, session or port.
#[derive(Debug, thiserror::Error)]
pub enum RfCalibrateError {
    /// An input file (measurements, placements, reflector plan) is unreadable or wrong.
    #[error(transparent)]
    Input(#[from] InputFileError),
    /// The antenna-position file is unreadable or wrong.
    #[error("antenna file {0}")]
    Antennas(#[from] AntennaFileError),
    /// A session directory cannot be read.
    #[error("session {}: {source}", dir.display())]
    Session {
        /// The session directory.
        dir: PathBuf,
        /// Why.
        source: Box<ReplayError>,
    },
    /// An antenna could not be located (too few or degenerate corners), naming its port.
    #[error(transparent)]
    Locate(#[from] LocatePortError),
    /// Reads and placements do not fit together.
    #[error(transparent)]
    Placement(#[from] PlacementError),
    /// The reflector method failed for one antenna.
    #[error("reflector method, antenna port {antenna}: {source}")]
    Reflector {
        /// The port.
        antenna: u16,
        /// Why.
        source: CalibrationError,
    },
    /// Reads and the reflector plan do not fit together.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// The estimation itself failed (no samples, inconsistent frequencies...).
    #[error("phase-offset calibration: {0}")]
    Calibration(#[from] CalibrationError),
    /// Writing the table failed.
    #[error(transparent)]
    Table(#[from] OffsetTableError),
    /// Writing an output file failed.
    #[error("{}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// Arguments of `tagsight calibrate antennas`.
#[derive(Debug, Clone, clap::Args)]
pub struct AntennasArgs {
    /// The tape measurements: per port, corners (belt frame) and their distances.
    #[arg(long, value_name = "FILE")]
    pub measurements: PathBuf,
    /// Mark the file as an example calibration (`example = true`): made from a simulated
    /// session, to be replaced with one's own.
    #[arg(long)]
    pub example: bool,
    /// A line for the file's comment header (repeatable), e.g. how the distances were taken.
    #[arg(long, value_name = "TEXT")]
    pub note: Vec<String>,
    /// The antenna-position file to write (`antennas.toml`).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

/// `calibrate antennas`: Eq. 3.36 per antenna, the file written, the summary returned.
///
/// # Errors
/// [`RfCalibrateError::Input`] for a bad measurement file, [`RfCalibrateError::Locate`]
/// naming the port that cannot be located, [`RfCalibrateError::Antennas`] when writing fails.
pub fn antennas(a: &AntennasArgs) -> Result<serde_json::Value, RfCalibrateError> {
    let file = MeasurementFile::load(&a.measurements)?;
    let located = file.locate()?;
    let mut positions = measurements::antenna_file(&located);
    positions.example = a.example;
    let command = format!(
        "tagsight calibrate antennas --measurements {}{} --out {}",
        a.measurements.display(),
        if a.example { " --example" } else { "" },
        a.out.display()
    );
    let mut header = vec![
        "Reader antenna positions (thesis Sec. 3.4.3, Eq. 3.36: each antenna's casing centre by"
            .to_string(),
        "least squares on spheres from tape-measured distances), metres, in the belt frame of"
            .to_string(),
        "belt_plane.toml.".to_string(),
    ];
    header.extend(super::calibrate::file_header(a.example, &a.note, &command));
    positions.save_with_header(&a.out, &crate::vision::calibrate::comment_block(&header))?;
    let ports: Vec<_> = located
        .iter()
        .map(|l| {
            json!({
                "port": l.port,
                "position_m": [l.fit.position.x, l.fit.position.y, l.fit.position.z],
                "residual_rms_m": l.fit.rms_m,
                "residuals_m": l.fit.residuals_m,
                "distances": l.distances,
                "coplanar": l.fit.coplanar,
            })
        })
        .collect();
    Ok(json!({
        "calibration": "antennas",
        "measurements": a.measurements,
        "out": a.out,
        "antennas": ports,
    }))
}

/// Arguments of `tagsight calibrate phase-offsets`.
#[derive(Debug, Clone, clap::Args)]
pub struct PhaseOffsetsArgs {
    /// The calibration session directories (from `tagsight record` or `simulate`).
    #[arg(value_name = "SESSION", required = true)]
    pub sessions: Vec<PathBuf>,
    /// The simple route (Eq. 3.34–3.35): a file saying where each tag was (positions or
    /// per-antenna distances, per session and time window).
    #[arg(
        long,
        value_name = "FILE",
        conflicts_with = "reflector",
        required_unless_present = "reflector"
    )]
    pub known_distances: Option<PathBuf>,
    /// The thesis' reflector method (Eq. 3.16–3.35): a plan naming the reference session, the
    /// session of each reflector position, the steps, the tags and tag pairs.
    #[arg(long, value_name = "FILE")]
    pub reflector: Option<PathBuf>,
    /// The antenna positions (`antennas.toml`, from `calibrate antennas`), needed when the
    /// placements give tag positions.
    #[arg(long, value_name = "FILE")]
    pub antennas: Option<PathBuf>,
    /// A line for the table's comment header (repeatable), e.g. how the sessions were made.
    #[arg(long, value_name = "TEXT")]
    pub note: Vec<String>,
    /// Mark the table as an example calibration (`example = true`): made from a simulated
    /// session, to be replaced with one's own.
    #[arg(long)]
    pub example: bool,
    /// The table to write (TOML, PhaseOffsetTable format 1).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

/// The name a placement's `session` key matches: the directory's last component.
pub fn session_name(dir: &Path) -> String {
    dir.components()
        .next_back()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn open_session(dir: &Path) -> Result<Session, RfCalibrateError> {
    Session::open(dir).map_err(|e| RfCalibrateError::Session {
        dir: dir.to_path_buf(),
        source: Box::new(e),
    })
}

/// `calibrate phase-offsets`: `--known-distances` or `--reflector`.
///
/// # Errors
/// [`RfCalibrateError`] naming the file, session or what is missing.
pub fn phase_offsets(a: &PhaseOffsetsArgs) -> Result<serde_json::Value, RfCalibrateError> {
    match (&a.known_distances, &a.reflector) {
        (Some(k), _) => phase_offsets_known(a, k),
        (None, Some(r)) => phase_offsets_reflector(a, r),
        (None, None) => Err(RfCalibrateError::Input(InputFileError::invalid(
            Path::new("(command line)"),
            vec!["give --known-distances FILE or --reflector FILE".into()],
        ))),
    }
}

/// The command line that made a table, for its header (paths as given).
fn command_line(a: &PhaseOffsetsArgs) -> String {
    let mut command = String::from("tagsight calibrate phase-offsets");
    for s in &a.sessions {
        let _ = write!(command, " {}", s.display());
    }
    if let Some(k) = &a.known_distances {
        let _ = write!(command, " --known-distances {}", k.display());
    }
    if let Some(r) = &a.reflector {
        let _ = write!(command, " --reflector {}", r.display());
    }
    if let Some(p) = &a.antennas {
        let _ = write!(command, " --antennas {}", p.display());
    }
    if a.example {
        command.push_str(" --example");
    }
    let _ = write!(command, " --out {}", a.out.display());
    command
}

/// One line describing a session for the table's header.
fn describe(name: &str, session: &Session, used: Option<usize>) -> String {
    let m = session.manifest();
    let scene = m
        .scene
        .as_deref()
        .map_or(String::new(), |s| format!("scene {s}, "));
    let seed = m.seed.map_or(String::new(), |s| format!("seed {s}, "));
    let used = used.map_or(String::new(), |u| format!(", {u} used"));
    format!(
        "{name} ({scene}{seed}{} reads{used})",
        session.reads().len()
    )
}

/// `--reflector`: the reads of every session sorted by the plan into one
/// [`ReflectorSession`](crate::fusion::focus::calibration::ReflectorSession) per antenna,
/// [`calibrate_with_reflector`] on each, the tables merged.
fn phase_offsets_reflector(
    a: &PhaseOffsetsArgs,
    plan_path: &Path,
) -> Result<serde_json::Value, RfCalibrateError> {
    let plan = ReflectorPlan::load(plan_path)?;
    let mut opened = Vec::new();
    for dir in &a.sessions {
        opened.push((session_name(dir), open_session(dir)?));
    }
    let reads: Vec<(String, Vec<TagRead>)> = opened
        .iter()
        .map(|(n, s)| (n.clone(), s.reads().iter().map(|r| r.read).collect()))
        .collect();
    let given: Vec<(String, &[TagRead])> = reads
        .iter()
        .map(|(n, r)| (n.clone(), r.as_slice()))
        .collect();
    let mut skips = PlanSkips::default();
    let per_antenna = plan.sessions_per_antenna(&given, &mut skips)?;
    let mut table = PhaseOffsetTable::new();
    let mut fits = Vec::new();
    let mut antennas = Vec::new();
    for session in &per_antenna {
        let cal =
            calibrate_with_reflector(session).map_err(|source| RfCalibrateError::Reflector {
                antenna: session.antenna,
                source,
            })?;
        for f in &cal.offsets.fits {
            table.insert(f.entry)?;
        }
        fits.extend(cal.offsets.fits.iter().copied());
        antennas.push(json!({
            "antenna": session.antenna,
            "reads": session.reads.len(),
            "distances": cal.distances.iter().map(|d| json!({
                "epc": plan.tags.get(d.tag),
                "distance_m": d.distance_m,
                "spread_m": d.spread_m,
                "estimates": d.estimates,
                "conditioning": d.conditioning,
            })).collect::<Vec<_>>(),
            "skipped": {
                "series": cal.skipped.series,
                "inconsistent_series": cal.skipped.inconsistent_series,
                "pairs": cal.skipped.pairs,
            },
        }));
    }
    table.set_example(a.example);
    let cal = OffsetCalibration { table, fits };
    let described: Vec<String> = opened.iter().map(|(n, s)| describe(n, s, None)).collect();
    let header = table_header(
        "the reflector method (thesis Eq. 3.16-3.33, then Eq. 3.34-3.35)",
        &command_line(a),
        &described,
        &notes(a),
    );
    write_table(&a.out, &header, &cal.table)?;
    Ok(json!({
        "calibration": "phase-offsets",
        "method": "reflector",
        "out": a.out,
        "sessions": opened.iter().map(|(n, s)| json!({
            "dir": s.dir(), "name": n, "reads": s.reads().len(),
        })).collect::<Vec<_>>(),
        "skipped": skips,
        "antennas": antennas,
        "ports": port_summary(&cal),
        "entries": entries_json(&cal),
    }))
}

/// `--known-distances`: reads every session, matches its reads to the placements, fits
/// Eq. 3.34 per (antenna, channel), writes the table and returns the summary.
fn phase_offsets_known(
    a: &PhaseOffsetsArgs,
    placements: &Path,
) -> Result<serde_json::Value, RfCalibrateError> {
    let file = KnownDistancesFile::load(placements)?;
    let antennas = a.antennas.as_deref().map(AntennaFile::load).transpose()?;
    let mut samples = Vec::new();
    let mut skips = PlacementSkips::default();
    let mut sessions = Vec::new();
    let mut described = Vec::new();
    for dir in &a.sessions {
        let session = open_session(dir)?;
        let name = session_name(dir);
        let reads: Vec<_> = session.reads().iter().map(|r| r.read).collect();
        let start = session.manifest().created_utc;
        let before = samples.len();
        samples.extend(file.samples(&name, start, &reads, antennas.as_ref(), &mut skips)?);
        let used = samples.len() - before;
        let m = session.manifest();
        sessions.push(json!({
            "dir": dir,
            "name": name,
            "scene": m.scene,
            "seed": m.seed,
            "reads": reads.len(),
            "samples": used,
        }));
        described.push(describe(&name, &session, Some(used)));
    }
    let mut cal = hardware_offsets_from_known_distances(&samples)?;
    cal.table.set_example(a.example);
    let header = table_header(
        "known distances (thesis Eq. 3.34-3.35)",
        &command_line(a),
        &described,
        &notes(a),
    );
    write_table(&a.out, &header, &cal.table)?;
    Ok(json!({
        "calibration": "phase-offsets",
        "method": "known-distances",
        "out": a.out,
        "sessions": sessions,
        "samples": samples.len(),
        "skipped": skips,
        "ports": port_summary(&cal),
        "entries": entries_json(&cal),
    }))
}

/// The table header's notes: the example note first when `--example`.
fn notes(a: &PhaseOffsetsArgs) -> Vec<String> {
    let mut n = Vec::new();
    if a.example {
        n.push(super::calibrate::EXAMPLE_NOTE.to_string());
    }
    n.extend(a.note.iter().cloned());
    n
}

/// The comment block at the top of a written table.
fn table_header(method: &str, command: &str, sessions: &[String], notes: &[String]) -> String {
    let mut h = String::new();
    h.push_str(
        "# Hardware phase offsets phi_h*(A, f) = mod(phi_l + phi_T, pi) per antenna port and\n\
         # hop-table channel (thesis Eq. 3.34-3.35), PhaseOffsetTable format 1\n\
         # (src/fusion/focus/offsets.rs). Subtract from the cleaned phase (Eq. 3.6) of a read.\n",
    );
    let _ = writeln!(h, "# Method: {method}.");
    for n in notes {
        for line in n.lines() {
            let _ = writeln!(h, "# {line}");
        }
    }
    let _ = writeln!(h, "# Command: {command}");
    for s in sessions {
        let _ = writeln!(h, "# Session: {s}");
    }
    h.push('\n');
    h
}

fn write_table(
    path: &Path,
    header: &str,
    table: &PhaseOffsetTable,
) -> Result<(), RfCalibrateError> {
    let text = format!("{header}{}", table.to_toml_string()?);
    std::fs::write(path, text).map_err(|source| RfCalibrateError::Write {
        path: path.to_path_buf(),
        source,
    })
}

fn entries_json(cal: &OffsetCalibration) -> Vec<serde_json::Value> {
    cal.fits
        .iter()
        .map(|f| {
            json!({
                "antenna": f.entry.antenna,
                "channel": f.entry.channel,
                "frequency_hz": f.entry.frequency_hz,
                "offset_rad": f.entry.offset_rad,
                "samples": f.samples,
                "residual_rms_rad": f.residual_rms_rad,
                "mean_abs_cos": f.mean_abs_cos,
            })
        })
        .collect()
}

/// Per port: channels calibrated, fewest samples, worst residual and agreement.
fn port_summary(cal: &OffsetCalibration) -> BTreeMap<String, serde_json::Value> {
    let mut by_port: BTreeMap<u16, Vec<&crate::fusion::focus::calibration::OffsetFit>> =
        BTreeMap::new();
    for f in &cal.fits {
        by_port.entry(f.entry.antenna).or_default().push(f);
    }
    by_port
        .into_iter()
        .map(|(port, fits)| {
            let worst_rms = fits.iter().map(|f| f.residual_rms_rad).fold(0.0, f64::max);
            let min_cos = fits.iter().map(|f| f.mean_abs_cos).fold(1.0, f64::min);
            let min_samples = fits.iter().map(|f| f.samples).min().unwrap_or(0);
            (
                port.to_string(),
                json!({
                    "channels": fits.len(),
                    "min_samples": min_samples,
                    "worst_residual_rms_rad": worst_rms,
                    "min_mean_abs_cos": min_cos,
                }),
            )
        })
        .collect()
}
