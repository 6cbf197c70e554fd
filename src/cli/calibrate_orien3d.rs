//! `tagsight calibrate orien3d --apart DIR --together DIR --config FILE --out FILE`: the tag
//! phase shift φ_T (Eq. 5.15–5.24) and the scaled modulation factor ε²ρ_T^Δ (Eq. 5.25–5.28)
//! of an orien3d task's tag pair from two recordings made at the same places (thesis Sec. 5.5,
//! Fig. 5.5a): one with the two tags apart (each read as if alone: the non-coupling
//! readings), one with them side by side `D` apart (the coupling readings), without moving the
//! antenna. Each window of `params.window_s` both cover is one recording; φ_T* and ε²ρ are the
//! medians over them (Fig. 5.5d, Table 5.1). Writes the coupling file the task takes as
//! `calibration.coupling` and prints a JSON summary.
//!
//! With the simulator the two recordings are the same scene and seed, the second with
//! `--set 'objects[0].array.coupled=false'` (config/scenes/orien3d.toml).

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde_json::json;

use super::CliError;
use crate::config::{Config, TaskKind, TaskSpec};
use crate::daemon::app::AppError;
use crate::daemon::orien3d::Orien3dSetup;
use crate::fusion::orien3d::calibration::{calibrate, constants_of, coupling_recordings};
use crate::fusion::orien3d::coupling_file::{
    to_toml, CouplingFile, COUPLING_FILE_FORMAT, COUPLING_FILE_VERSION,
};
use crate::fusion::orien3d::fingerprint::{model_phase_eq_5_4, TagSample};
use crate::model::Epc;
use crate::source::replay::Session;

/// Arguments of `tagsight calibrate orien3d`.
#[derive(Debug, Clone, clap::Args)]
pub struct Orien3dCalibrateArgs {
    /// The recording with the tags apart (non-coupling).
    #[arg(long, value_name = "DIR")]
    pub apart: PathBuf,
    /// The recording with the tags side by side (coupling), at the same places.
    #[arg(long, value_name = "DIR")]
    pub together: PathBuf,
    /// The configuration whose orien3d task is calibrated (its pattern file, arrays, antennas,
    /// window and reader mode).
    #[arg(long, value_name = "FILE")]
    pub config: PathBuf,
    /// The orien3d task, by name (default: the first).
    #[arg(long, value_name = "NAME")]
    pub task: Option<String>,
    /// Mark the file as an example (made from simulated sessions).
    #[arg(long)]
    pub example: bool,
    /// A line for the file's comment header (repeatable).
    #[arg(long, value_name = "TEXT")]
    pub note: Vec<String>,
    /// The coupling file to write (TOML).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

/// Each array tag's reads on the task's antennas, `[tag 1, tag 2]` per array, in time order.
pub(crate) fn array_samples(
    session: &Session,
    arrays: &[[Epc; 2]],
    antennas: &[u16],
    pr_ask: bool,
) -> Vec<[Vec<TagSample>; 2]> {
    let mut index = BTreeMap::new();
    for (i, [a, b]) in arrays.iter().enumerate() {
        index.insert(*a, (i, 0usize));
        index.insert(*b, (i, 1usize));
    }
    let mut out: Vec<[Vec<TagSample>; 2]> = arrays.iter().map(|_| Default::default()).collect();
    for r in session.reads() {
        let Some(&(i, t)) = index.get(&r.read.epc) else {
            continue;
        };
        if !r.read.antenna.is_some_and(|a| antennas.contains(&a)) {
            continue;
        }
        let (Some(phase), Some(rssi)) = (r.read.phase_rad, r.read.rssi_dbm) else {
            continue;
        };
        if let Some(v) = out.get_mut(i).and_then(|a| a.get_mut(t)) {
            v.push(TagSample {
                utc_ns: r.utc_ns(),
                rssi_dbm: rssi,
                phase_rad: model_phase_eq_5_4(phase, pr_ask),
                channel: r.read.channel_index.unwrap_or(0),
            });
        }
    }
    for a in &mut out {
        for v in a.iter_mut() {
            v.sort_by_key(|s| s.utc_ns);
        }
    }
    out
}

/// Runs `calibrate orien3d`; returns the summary.
///
/// # Errors
/// [`CliError::Config`] / [`CliError::Setup`] for the configuration (exit 78),
/// [`CliError::Replay`] for a session that cannot be read, [`CliError::Orien3dCalibrate`]
/// when no recording is usable.
pub fn run(a: &Orien3dCalibrateArgs) -> Result<serde_json::Value, CliError> {
    let cfg = Config::load(&a.config)?;
    let (index, task) = cfg
        .tasks
        .iter()
        .enumerate()
        .find(|(_, t)| {
            t.kind() == TaskKind::Orien3d && a.task.as_deref().is_none_or(|n| t.name == n)
        })
        .ok_or_else(|| {
            CliError::Orien3dCalibrate(format!(
                "{}: no orien3d task{}",
                a.config.display(),
                a.task
                    .as_ref()
                    .map_or(String::new(), |n| format!(" named {n:?}"))
            ))
        })?;
    let TaskSpec::Orien3d { params, .. } = &task.spec else {
        return Err(CliError::Orien3dCalibrate(
            "internal: not an orien3d task".into(),
        ));
    };
    let setup = Orien3dSetup::load(task, cfg.reader.mode).map_err(|e| CliError::Setup {
        file: a.config.clone(),
        source: AppError::Orien3d {
            index,
            name: task.name.clone(),
            source: Box::new(e),
        },
    })?;
    let constants = constants_of(&setup.model);
    let window_ns = (params.window_s * 1e9).round() as i64;
    let apart = Session::open(&a.apart)?;
    let together = Session::open(&a.together)?;
    let sa = array_samples(&apart, &params.arrays, &task.antennas, setup.pr_ask);
    let st = array_samples(&together, &params.arrays, &task.antennas, setup.pr_ask);
    let mut recs = Vec::new();
    for (x, y) in sa.iter().zip(&st) {
        recs.extend(coupling_recordings(
            [&x[0], &x[1]],
            [&y[0], &y[1]],
            window_ns,
        ));
    }
    let reads = |s: &[[Vec<TagSample>; 2]]| s.iter().flatten().map(Vec::len).sum::<usize>();
    let cal = calibrate(&recs, &constants).ok_or_else(|| {
        CliError::Orien3dCalibrate(format!(
            "no usable recording: {} windows of {} s paired from {} ({} array reads) and {} ({} \
             array reads); each needs both tags read in both sessions, and Eq. 5.21b's bounds \
             met",
            recs.len(),
            params.window_s,
            a.apart.display(),
            reads(&sa),
            a.together.display(),
            reads(&st)
        ))
    })?;
    let file = CouplingFile {
        format: COUPLING_FILE_FORMAT.into(),
        version: COUPLING_FILE_VERSION,
        example: a.example,
        tag_spacing_m: params.tag_spacing_m,
        tag_phase_shift_rad: cal.tag_phase_shift_rad,
        modulation_factor: cal.scaled_modulation,
        recordings: recs.len(),
        used_for_phase: cal.used_for_phase,
        used_for_modulation: cal.used_for_modulation,
    };
    let mut header = Vec::new();
    if a.example {
        header.push(super::calibrate::EXAMPLE_NOTE.to_string());
    }
    header.extend(a.note.iter().cloned());
    header.push(format!(
        "Command: tagsight calibrate orien3d --apart {} --together {} --config {}{} --out {}",
        a.apart.display(),
        a.together.display(),
        a.config.display(),
        if a.example { " --example" } else { "" },
        a.out.display()
    ));
    header.push(
        "φ_T (Eq. 5.24) and ε²ρ_T^Δ (Eq. 5.28): medians over the recordings (thesis Sec. 5.5)"
            .into(),
    );
    let text = to_toml(&file, &header)
        .map_err(|e| CliError::Orien3dCalibrate(format!("writing the file: {e}")))?;
    std::fs::write(&a.out, text).map_err(CliError::Output)?;
    Ok(json!({
        "out": a.out.display().to_string(),
        "tag_phase_shift_rad": file.tag_phase_shift_rad,
        "modulation_factor": file.modulation_factor,
        "recordings": file.recordings,
        "used_for_phase": file.used_for_phase,
        "used_for_modulation": file.used_for_modulation,
        "window_s": params.window_s,
    }))
}
