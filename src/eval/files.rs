//! The evaluation's files: a session's `truth.json` in, `report.json`, `roc.png` and
//! `error_cdf.png` out. The thin I/O layer around [`super::evaluate`]; no thesis equation.

use std::path::{Path, PathBuf};

use super::plot::{error_cdf_png, roc_png, PlotError};
use super::Report;
use crate::sim::truth::{Truth, TruthError};

/// The truth file in a session directory.
pub const TRUTH_FILE: &str = "truth.json";
/// The report in the output directory.
pub const REPORT_FILE: &str = "report.json";
/// The ROC plot (Fig. 3.18).
pub const ROC_PNG: &str = "roc.png";
/// The localisation error CDF plot (Fig. 3.19).
pub const ERROR_CDF_PNG: &str = "error_cdf.png";
/// The ROI events table in the output directory.
pub const ROI_EVENTS_FILE: &str = "roi_events.txt";

/// Why the evaluation's files could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum EvalFileError {
    /// The session has no truth (a recorded session, say: there is nothing to compare with).
    #[error("{}: no {TRUTH_FILE}: only simulated sessions have a ground truth to evaluate against", dir.display())]
    NoTruth {
        /// The session directory.
        dir: PathBuf,
    },
    /// `truth.json` cannot be read or parsed (the message names the file, line and column).
    #[error(transparent)]
    Truth(#[from] TruthError),
    /// The output directory or a file in it cannot be written.
    #[error("{}: {source}", path.display())]
    Write {
        /// The path.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The report cannot be serialised (a non-finite number where JSON needs one).
    #[error("{}: {source}", path.display())]
    Json {
        /// The report's path.
        path: PathBuf,
        /// Why.
        #[source]
        source: serde_json::Error,
    },
    /// A plot could not be drawn.
    #[error(transparent)]
    Plot(#[from] PlotError),
}

/// Reads `SESSION/truth.json`.
///
/// # Errors
/// [`EvalFileError::NoTruth`] when the file is absent, [`EvalFileError::Truth`] when it
/// cannot be read or parsed.
pub fn read_truth(session_dir: &Path) -> Result<Truth, EvalFileError> {
    let path = session_dir.join(TRUTH_FILE);
    if !path.exists() {
        return Err(EvalFileError::NoTruth {
            dir: session_dir.to_path_buf(),
        });
    }
    Ok(Truth::read(&path)?)
}

/// The paths written by [`write_outputs`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Outputs {
    /// `report.json`.
    pub report: PathBuf,
    /// `roc.png`.
    pub roc_png: PathBuf,
    /// `error_cdf.png`.
    pub error_cdf_png: PathBuf,
    /// `roi_events.txt`: the ROI events as a table, judged.
    pub roi_events: PathBuf,
}

/// Writes `DIR/report.json` (pretty JSON), `DIR/roc.png` and `DIR/error_cdf.png` for one
/// report, creating `DIR`. The report is written first, so a plotting failure leaves it.
///
/// # Errors
/// [`EvalFileError`] naming the file that could not be written.
pub fn write_outputs(dir: &Path, report: &Report) -> Result<Outputs, EvalFileError> {
    std::fs::create_dir_all(dir).map_err(|source| EvalFileError::Write {
        path: dir.to_path_buf(),
        source,
    })?;
    let out = Outputs {
        report: dir.join(REPORT_FILE),
        roc_png: dir.join(ROC_PNG),
        error_cdf_png: dir.join(ERROR_CDF_PNG),
        roi_events: dir.join(ROI_EVENTS_FILE),
    };
    let text = serde_json::to_string_pretty(report).map_err(|source| EvalFileError::Json {
        path: out.report.clone(),
        source,
    })?;
    std::fs::write(&out.report, text + "\n").map_err(|source| EvalFileError::Write {
        path: out.report.clone(),
        source,
    })?;
    let table = super::events::table_text(&report.roi_events, &report.events, report.start_utc_ns);
    std::fs::write(&out.roi_events, table).map_err(|source| EvalFileError::Write {
        path: out.roi_events.clone(),
        source,
    })?;
    let curve = report.roc_curve();
    roc_png(&out.roc_png, &[(report.method.as_str(), &curve)])?;
    error_cdf_png(
        &out.error_cdf_png,
        &[(
            report.method.as_str(),
            report.localization_errors.as_slice(),
        )],
    )?;
    Ok(out)
}
