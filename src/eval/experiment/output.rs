//! The experiment's files: `DIR/results.json` (every number), one PNG per figure
//! (Fig. 3.18-3.22, [`super::Figure::file_name`]) and `DIR/RESULTS.md`
//! ([`super::markdown::results_markdown`]). The thin I/O layer over [`ExperimentResults`];
//! no thesis equation.

use std::path::{Path, PathBuf};

use super::markdown::results_markdown;
use super::{figures, ExperimentResults, Figure, FigurePlan, Pooled, Setting};
use crate::eval::files::EvalFileError;
use crate::eval::plot::{
    compact_png, error_cdf_png, metric_panels_png, roc_png, roc_png_titled, MetricPanel,
    MetricPoint, MetricSeries,
};
use crate::eval::roc::Roc;

/// `DIR/results.json`.
pub const RESULTS_JSON: &str = "results.json";
/// `DIR/RESULTS.md`.
pub const RESULTS_MD: &str = "RESULTS.md";

fn write(path: &Path, text: &str) -> Result<(), EvalFileError> {
    std::fs::write(path, text).map_err(|source| EvalFileError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// Writes `results.json`, the five figures and `RESULTS.md` (its figure links relative to
/// `DIR`) into `dir`, creating it; returns the paths written.
///
/// # Errors
/// [`EvalFileError`] naming the file that could not be written.
pub fn write_results(dir: &Path, r: &ExperimentResults) -> Result<Vec<PathBuf>, EvalFileError> {
    std::fs::create_dir_all(dir).map_err(|source| EvalFileError::Write {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut written = Vec::new();
    let json = dir.join(RESULTS_JSON);
    let text = serde_json::to_string_pretty(r).map_err(|source| EvalFileError::Json {
        path: json.clone(),
        source,
    })?;
    write(&json, &(text + "\n"))?;
    written.push(json);
    for plan in figures() {
        let path = dir.join(plan.figure.file_name());
        write_figure(&path, &plan, r)?;
        compact_png(&path)?;
        written.push(path);
    }
    let md = dir.join(RESULTS_MD);
    write(&md, &results_markdown(r, "."))?;
    written.push(md);
    Ok(written)
}

fn cells<'a>(plan: &FigurePlan, r: &'a ExperimentResults) -> Vec<(&'a Setting, &'a Pooled)> {
    let mut v = Vec::new();
    for st in &plan.settings {
        for m in &plan.methods {
            if let Some(p) = r.cell(st, *m) {
                v.push((&p.cell.setting, p));
            }
        }
    }
    v
}

/// Draws one figure of `r` to `path`.
///
/// # Errors
/// [`EvalFileError::Plot`].
pub fn write_figure(
    path: &Path,
    plan: &FigurePlan,
    r: &ExperimentResults,
) -> Result<(), EvalFileError> {
    let cells = cells(plan, r);
    match plan.figure {
        Figure::Fig3_18 => {
            let curves: Vec<(String, &Roc)> = cells
                .iter()
                .map(|(_, p)| (p.cell.method.name().to_owned(), &p.roc))
                .collect();
            let refs: Vec<(&str, &Roc)> = curves.iter().map(|(l, c)| (l.as_str(), *c)).collect();
            roc_png(path, &refs)?;
        }
        Figure::Fig3_19 => {
            let series: Vec<(&str, &[f64])> = cells
                .iter()
                .map(|(_, p)| (p.cell.method.name(), p.localization_errors.as_slice()))
                .collect();
            error_cdf_png(path, &series)?;
        }
        Figure::Fig3_20 => {
            let ticks: Vec<f64> = plan
                .settings
                .iter()
                .map(|s| s.variant.roi_objects as f64)
                .collect();
            let line = |m: crate::fusion::focus::Method, tpr: bool| MetricSeries {
                label: m.name().to_owned(),
                points: cells
                    .iter()
                    .filter(|(_, p)| p.cell.method == m)
                    .filter_map(|(st, p)| {
                        let x = st.variant.roi_objects as f64;
                        let (y, range) = if tpr {
                            (p.tpr_at_fpr_0_1, p.tpr_spread)
                        } else {
                            (p.localization_error, p.localization_error_spread)
                        };
                        y.map(|y| MetricPoint {
                            x,
                            y,
                            range: range.map(|s| (s.min, s.max)),
                        })
                    })
                    .collect(),
            };
            let panels = [
                MetricPanel {
                    y_desc: "TPR at FPR 0.1 (bars: seeds min-max)".into(),
                    y_max: 1.02,
                    series: plan.methods.iter().map(|m| line(*m, true)).collect(),
                },
                MetricPanel {
                    y_desc: "mean localisation error".into(),
                    y_max: 1.02,
                    series: plan.methods.iter().map(|m| line(*m, false)).collect(),
                },
            ];
            metric_panels_png(
                path,
                "Impact of the number of ROI tags (N = 10)",
                "ROI tags",
                &ticks,
                &panels,
            )?;
        }
        Figure::Fig3_21 | Figure::Fig3_22 => {
            let (title, label): (&str, fn(&Setting) -> String) = if plan.figure == Figure::Fig3_21 {
                ("Impact of the fusion sample number N", |s| {
                    format!("N = {}", s.samples_n)
                })
            } else {
                ("Impact of the false-positive tag number", |s| {
                    format!("{} FP tags", s.variant.false_positive_tags)
                })
            };
            let curves: Vec<(String, &Roc)> = cells
                .iter()
                .map(|(st, p)| (format!("{} {}", p.cell.method.name(), label(st)), &p.roc))
                .collect();
            let refs: Vec<(&str, &Roc)> = curves.iter().map(|(l, c)| (l.as_str(), *c)).collect();
            roc_png_titled(path, title, &refs)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::experiment::{cells_by_variant, pool_all, Cell, Plan, RunInfo, SeedOutcome};

    /// Made-up outcomes for every cell of the plan: two seeds, positives scoring above the
    /// negatives by an amount that depends on the cell, so every curve differs.
    fn synthetic() -> ExperimentResults {
        let plans = figures();
        let cells: Vec<Cell> = cells_by_variant(&plans)
            .into_iter()
            .flat_map(|(_, c)| c)
            .collect();
        let mut outcomes = Vec::new();
        for (i, c) in cells.iter().enumerate() {
            for seed in [1, 2] {
                let lift = 0.02 * (i as f64 + seed as f64);
                let mut trials: Vec<(f64, bool)> =
                    (0..20).map(|k| (0.3 + 0.02 * k as f64, false)).collect();
                trials.extend((0..5).map(|k| (0.4 + lift + 0.05 * k as f64, true)));
                outcomes.push((
                    *c,
                    SeedOutcome {
                        seed,
                        tpr_at_fpr_0_1: Some(0.5),
                        tpr_at_fpr_0_1_with_misses: Some(0.5),
                        auc: Some(0.8),
                        localization_error: Some(0.2),
                        positives: 5,
                        negatives: 20,
                        missed_roi_tags: 0,
                        undecided_tags: 0,
                        trials,
                        localization_errors: vec![0.0, 0.1, 0.2, 0.3, 0.4],
                    },
                ));
            }
        }
        ExperimentResults {
            plan: Plan::quick(),
            run: RunInfo::default(),
            sessions: Vec::new(),
            cells: pool_all(&cells, outcomes),
        }
    }

    #[test]
    fn every_file_is_written_and_the_tables_name_every_figure() {
        let dir = tempfile::tempdir().unwrap();
        let r = synthetic();
        let written = write_results(dir.path(), &r).unwrap();
        assert_eq!(written.len(), 7);
        for p in &written {
            assert!(p.is_file(), "{}", p.display());
        }
        for f in Figure::ALL {
            let p = dir.path().join(f.file_name());
            let bytes = std::fs::read(&p).unwrap();
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", p.display());
            assert!(
                bytes.len() < 150_000,
                "{}: {} bytes",
                p.display(),
                bytes.len()
            );
        }
        let md = std::fs::read_to_string(dir.path().join(RESULTS_MD)).unwrap();
        for f in Figure::ALL {
            assert!(
                md.contains(&format!("### Fig. {}", f.number())),
                "{}",
                f.number()
            );
            assert!(md.contains(f.file_name()));
        }
        assert!(md.contains("| rf-focus | 0.9167") || md.contains("0.9167 |"));
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join(RESULTS_JSON)).unwrap())
                .unwrap();
        assert_eq!(json["cells"].as_array().unwrap().len(), r.cells.len());
        // Pooled: 10 positives, 40 negatives per cell.
        assert_eq!(json["cells"][0]["positives"], 10);
        assert_eq!(json["cells"][0]["negatives"], 40);
    }
}
