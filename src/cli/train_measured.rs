//! Measured fine-tuning samples for `tagsight train orien3d` (thesis Sec. 5.3.2, 5.7.2: the
//! CNN fine-tuned on a few measured, camera-labelled samples): the window fingerprints an
//! orien3d task would make from a recorded session, each labelled with the nearest camera label
//! of `tagsight label orien3d` (Eq. 5.29–5.30), imaged with the estimator's model (Eq. 5.14).
//! Never the session's `truth.json`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context as _};

use crate::config::{Config, TaskKind, TaskSpec};
use crate::daemon::orien3d::Orien3dSetup;
use crate::fusion::orien3d::fingerprint::window_fingerprint;
use crate::fusion::orien3d::model::PairModel;
use crate::fusion::orien3d::multipath::feature_image_eq_5_14;
use crate::fusion::orien3d::train::Sample;
use crate::source::replay::Session;

/// Largest distance in time from a window's fingerprint to the label it takes, ns (two frames
/// at 30 fps).
pub const MAX_LABEL_GAP_NS: i64 = 67_000_000;

/// One camera label: time, α, β (degrees).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraLabel {
    /// UTC, ns.
    pub utc_ns: i64,
    /// α, degrees.
    pub azimuth_deg: f64,
    /// β, degrees.
    pub elevation_deg: f64,
}

/// The labelled rows of a `tagsight label orien3d` CSV, in time order.
///
/// # Errors
/// The file cannot be read; a row that is not the label tool's, naming the file and line.
pub fn parse_labels(path: &Path, text: &str) -> anyhow::Result<Vec<CameraLabel>> {
    let mut lines = text.lines().enumerate();
    let Some((_, header)) = lines.next() else {
        bail!(
            "{}: empty (expected the CSV of `tagsight label orien3d`)",
            path.display()
        );
    };
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let col = |name: &str| {
        cols.iter()
            .position(|c| *c == name)
            .with_context(|| format!("{}:1: no column {name:?}", path.display()))
    };
    let (ct, cs, ca, ce) = (
        col("utc_ns")?,
        col("status")?,
        col("azimuth_deg")?,
        col("elevation_deg")?,
    );
    let mut out = Vec::new();
    for (i, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let at = || format!("{}:{}", path.display(), i + 1);
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let get = |c: usize| {
            f.get(c)
                .copied()
                .with_context(|| format!("{}: too few fields", at()))
        };
        if get(cs)? != "labelled" {
            continue;
        }
        let utc_ns: i64 = get(ct)?
            .parse()
            .with_context(|| format!("{}: utc_ns", at()))?;
        let num = |c: usize, what: &str| -> anyhow::Result<f64> {
            let v: f64 = get(c)?
                .parse()
                .with_context(|| format!("{}: {what}", at()))?;
            anyhow::ensure!(v.is_finite(), "{}: {what} is not finite", at());
            Ok(v)
        };
        let azimuth_deg = num(ca, "azimuth_deg")?;
        let elevation_deg = num(ce, "elevation_deg")?;
        anyhow::ensure!(
            (0.0..=180.0).contains(&azimuth_deg) && (0.0..=90.0).contains(&elevation_deg),
            "{}: azimuth {azimuth_deg} / elevation {elevation_deg} outside 0..=180 / 0..=90",
            at()
        );
        out.push(CameraLabel {
            utc_ns,
            azimuth_deg,
            elevation_deg,
        });
    }
    out.sort_by_key(|l| l.utc_ns);
    Ok(out)
}

/// The label nearest `utc_ns` within [`MAX_LABEL_GAP_NS`] (`labels` in time order).
pub fn nearest_label(labels: &[CameraLabel], utc_ns: i64) -> Option<CameraLabel> {
    let i = labels.partition_point(|l| l.utc_ns < utc_ns);
    [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter_map(|j| labels.get(j))
        .min_by_key(|l| l.utc_ns.abs_diff(utc_ns))
        .filter(|l| l.utc_ns.abs_diff(utc_ns) <= MAX_LABEL_GAP_NS.unsigned_abs())
        .copied()
}

/// The measured samples of one session: every `window_s` of the config's first orien3d task,
/// each array's window fingerprint with the nearest camera label, imaged with `model`;
/// `(samples, windows without a label)`.
///
/// # Errors
/// The configuration, the session or the labels cannot be read.
pub fn measured_samples(
    config: &Path,
    session: &Path,
    labels: &Path,
    model: &PairModel,
) -> anyhow::Result<(Vec<Sample>, usize)> {
    let cfg = Config::load(config).with_context(|| config.display().to_string())?;
    let task = cfg
        .tasks
        .iter()
        .find(|t| t.kind() == TaskKind::Orien3d)
        .with_context(|| format!("{}: no orien3d task", config.display()))?;
    let TaskSpec::Orien3d { params, .. } = &task.spec else {
        bail!("{}: not an orien3d task", config.display());
    };
    let setup =
        Orien3dSetup::load(task, cfg.reader.mode).with_context(|| config.display().to_string())?;
    let text = std::fs::read_to_string(labels).with_context(|| labels.display().to_string())?;
    let labels_v = parse_labels(labels, &text)?;
    let s = Session::open(session).with_context(|| session.display().to_string())?;
    let per_array =
        super::calibrate_orien3d::array_samples(&s, &params.arrays, &task.antennas, setup.pr_ask);
    let window_ns = (params.window_s * 1e9).round() as i64;
    let mut out = Vec::new();
    let mut unlabelled = 0;
    for [t1, t2] in &per_array {
        let (Some(first), Some(last)) = (
            t1.iter().chain(t2).map(|x| x.utc_ns).min(),
            t1.iter().chain(t2).map(|x| x.utc_ns).max(),
        ) else {
            continue;
        };
        let mut end = first.saturating_add(window_ns);
        while end <= last {
            if let Ok(w) = window_fingerprint(t1, t2, end, window_ns) {
                match nearest_label(&labels_v, w.utc_ns) {
                    None => unlabelled += 1,
                    Some(l) => {
                        if let Ok(image) = feature_image_eq_5_14(model, &w.fingerprint) {
                            out.push(Sample {
                                image,
                                azimuth_deg: l.azimuth_deg,
                                elevation_deg: l.elevation_deg,
                            });
                        }
                    }
                }
            }
            end = end.saturating_add(window_ns);
        }
    }
    Ok((out, unlabelled))
}

/// The sessions and their label files, paired in order.
///
/// # Errors
/// Different counts.
pub fn pairs(sessions: &[PathBuf], labels: &[PathBuf]) -> anyhow::Result<Vec<(PathBuf, PathBuf)>> {
    anyhow::ensure!(
        sessions.len() == labels.len(),
        "{} --finetune-session and {} --finetune-labels: give one label file per session",
        sessions.len(),
        labels.len()
    );
    Ok(sessions
        .iter()
        .cloned()
        .zip(labels.iter().cloned())
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_parse_and_the_nearest_is_taken_within_two_frames() {
        let text = "utc_ns,frame_index,status,azimuth_deg,elevation_deg,reprojection_error_px\n\
                    100000000,0,no_board,,,\n\
                    200000000,1,labelled,10.5,20.0,0.1\n\
                    233333333,2,labelled,11.0,20.0,0.1\n";
        let l = parse_labels(Path::new("l.csv"), text).unwrap();
        assert_eq!(l.len(), 2);
        assert_eq!(nearest_label(&l, 210_000_000).unwrap().azimuth_deg, 10.5);
        assert_eq!(nearest_label(&l, 230_000_000).unwrap().azimuth_deg, 11.0);
        assert!(nearest_label(&l, 400_000_000).is_none());
        assert!(nearest_label(&l, 100_000_000).is_none());
        let bad = "utc_ns,status,azimuth_deg,elevation_deg\n1,labelled,x,2\n";
        let e = parse_labels(Path::new("b.csv"), bad).unwrap_err();
        assert!(format!("{e:#}").contains("b.csv:2"), "{e:#}");
        let out = "utc_ns,status,azimuth_deg,elevation_deg\n1,labelled,200,2\n";
        assert!(parse_labels(Path::new("o.csv"), out).is_err());
        assert!(parse_labels(Path::new("h.csv"), "a,b\n").is_err());
    }
}
