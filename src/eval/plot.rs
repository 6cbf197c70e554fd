//! The evaluation's PNG plots, drawn like the thesis' figures: the ROC of several methods on
//! one chart (Fig. 3.18: TPR against FPR, the chance diagonal, the FPR = 0.1 reading line) and
//! the CDF of localisation errors (Fig. 3.19). No thesis equation is computed here.
//!
//! Drawing is plotters' bitmap backend with its `ab_glyph` text renderer: no fontconfig or
//! FreeType. The font is a TrueType file read once, the first found of `$TAGSIGHT_FONT` and
//! the usual Debian paths of DejaVu Sans and Liberation Sans (`make deps` installs
//! `fonts-dejavu-core`); without one, plotting fails with [`PlotError::NoFont`] naming the
//! paths tried, and nothing else is affected.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::prelude::*;
use plotters::style::FontStyle;

use super::localization::cdf;
use super::roc::Roc;

/// Chart size, pixels.
const SIZE: (u32, u32) = (800, 600);
/// Largest font file read, bytes (DejaVu Sans is 0.7 MB).
const MAX_FONT_BYTES: u64 = 32 << 20;
/// Where fonts are looked for after `$TAGSIGHT_FONT`.
const FONT_PATHS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/truetype/liberation2/LiberationSans-Regular.ttf",
];
/// The family name the charts ask for.
const FAMILY: &str = "sans-serif";

/// Why a plot was not written.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PlotError {
    /// No usable font file.
    #[error("no font for the plots: tried {tried} (install fonts-dejavu-core: make deps, or set TAGSIGHT_FONT to a .ttf)")]
    NoFont {
        /// The paths tried and why each failed.
        tried: String,
    },
    /// Drawing or writing the PNG failed.
    #[error("{}: {message}", path.display())]
    Draw {
        /// The PNG being written.
        path: PathBuf,
        /// plotters' message.
        message: String,
    },
}

/// Colours of the methods, in order (the thesis' figures use about this many).
const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

fn colour(i: usize) -> RGBColor {
    COLOURS.get(i % COLOURS.len()).copied().unwrap_or(BLACK)
}

/// Registers the font once per process; the outcome is remembered.
fn ensure_font() -> Result<(), PlotError> {
    static FONT: OnceLock<Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        let mut tried = Vec::new();
        let env = std::env::var_os("TAGSIGHT_FONT").map(PathBuf::from);
        for path in env.into_iter().chain(FONT_PATHS.iter().map(PathBuf::from)) {
            match load_font(&path) {
                Ok(bytes) => {
                    // The registry wants 'static bytes: one font, leaked once per process.
                    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                    if plotters::style::register_font(FAMILY, FontStyle::Normal, bytes).is_ok() {
                        return Ok(());
                    }
                    tried.push(format!("{}: not a TrueType/OpenType font", path.display()));
                }
                Err(why) => tried.push(format!("{}: {why}", path.display())),
            }
        }
        Err(tried.join("; "))
    })
    .clone()
    .map_err(|tried| PlotError::NoFont { tried })
}

fn load_font(path: &Path) -> Result<Vec<u8>, String> {
    crate::bounded_read::read_capped(path, MAX_FONT_BYTES)
        .map_err(|e| e.to_string())?
        .map_err(|t| format!("{} bytes is over {MAX_FONT_BYTES}", t.size))
}

fn draw_err(path: &Path) -> impl Fn(String) -> PlotError + '_ {
    move |message| PlotError::Draw {
        path: path.to_path_buf(),
        message,
    }
}

/// Writes the ROC curves of `curves` (label, curve) on one chart to `path` (PNG), like
/// Fig. 3.18: TPR against FPR, the diagonal of a chance scorer and the FPR = 0.1 line the
/// report reads its TPR at. A curve without points (one class empty) is listed in the legend
/// as "no ROC".
///
/// # Errors
/// [`PlotError`]: no font, or drawing/writing failed.
pub fn roc_png(path: &Path, curves: &[(&str, &Roc)]) -> Result<(), PlotError> {
    roc_png_titled(path, "ROI tag recognition (ROC)", curves)
}

/// As [`roc_png`], with the chart's caption `title` (the experiment's Fig. 3.21 and 3.22).
///
/// # Errors
/// [`PlotError`]: no font, or drawing/writing failed.
pub fn roc_png_titled(path: &Path, title: &str, curves: &[(&str, &Roc)]) -> Result<(), PlotError> {
    ensure_font()?;
    let e = draw_err(path);
    let s = |x: &dyn std::fmt::Display| x.to_string();
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(s(&x)))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FAMILY, 24))
        .margin(20)
        .x_label_area_size(50)
        .y_label_area_size(60)
        .build_cartesian_2d(0f64..1f64, 0f64..1.02f64)
        .map_err(|x| e(s(&x)))?;
    chart
        .configure_mesh()
        .x_desc("False positive rate")
        .y_desc("True positive rate")
        .label_style((FAMILY, 16))
        .axis_desc_style((FAMILY, 18))
        .light_line_style(RGBColor(238, 238, 238))
        .draw()
        .map_err(|x| e(s(&x)))?;
    chart
        .draw_series(DashedLineSeries::new(
            [(0.0, 0.0), (1.0, 1.0)],
            6,
            6,
            RGBColor(150, 150, 150).stroke_width(1),
        ))
        .map_err(|x| e(s(&x)))?
        .label("chance")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], RGBColor(150, 150, 150)));
    chart
        .draw_series(DashedLineSeries::new(
            [(0.1, 0.0), (0.1, 1.0)],
            3,
            4,
            BLACK.stroke_width(1),
        ))
        .map_err(|x| e(s(&x)))?
        .label("FPR = 0.1")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], BLACK));
    for (i, (name, curve)) in curves.iter().enumerate() {
        let c = colour(i);
        let style = c.stroke_width(2);
        let pts: Vec<(f64, f64)> = curve.points.iter().map(|p| (p.fpr, p.tpr)).collect();
        let label = if pts.is_empty() {
            format!(
                "{name} (no ROC: {} pos, {} neg)",
                curve.positives, curve.negatives
            )
        } else {
            (*name).to_string()
        };
        chart
            .draw_series(LineSeries::new(pts, style))
            .map_err(|x| e(s(&x)))?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .label_font((FAMILY, 16))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|x| e(s(&x)))?;
    root.present().map_err(|x| e(s(&x)))
}

/// Writes the CDFs of localisation errors of `series` (label, per-trial `Error_P` in 0..1) on
/// one chart to `path` (PNG), like Fig. 3.19: the fraction of trials with an error at most x,
/// a step function per method.
///
/// # Errors
/// [`PlotError`]: no font, or drawing/writing failed.
pub fn error_cdf_png(path: &Path, series: &[(&str, &[f64])]) -> Result<(), PlotError> {
    let labelled: Vec<(String, &[f64])> = series
        .iter()
        .map(|(name, errors)| {
            let label = if cdf(errors).is_empty() {
                format!("{name} (no positive trial)")
            } else {
                format!("{name} ({} trials)", errors.len())
            };
            (label, *errors)
        })
        .collect();
    cdf_png(
        path,
        "ROI tag localisation (CDF of Error_P)",
        "Localisation error (1 - fraction of outputs with IoU >= 0.5)",
        1.0,
        &labelled,
    )
}

/// One chart of step-function CDFs, one per labelled series, x from 0 to `x_max`.
fn cdf_png(
    path: &Path,
    caption: &str,
    x_desc: &str,
    x_max: f64,
    series: &[(String, &[f64])],
) -> Result<(), PlotError> {
    ensure_font()?;
    let e = draw_err(path);
    let s = |x: &dyn std::fmt::Display| x.to_string();
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(s(&x)))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(caption, (FAMILY, 24))
        .margin(20)
        .x_label_area_size(50)
        .y_label_area_size(60)
        .build_cartesian_2d(0f64..x_max, 0f64..1.02f64)
        .map_err(|x| e(s(&x)))?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc("CDF")
        .label_style((FAMILY, 16))
        .axis_desc_style((FAMILY, 18))
        .light_line_style(RGBColor(238, 238, 238))
        .draw()
        .map_err(|x| e(s(&x)))?;
    for (i, (label, values)) in series.iter().enumerate() {
        let c = colour(i);
        let steps = cdf(values);
        chart
            .draw_series(LineSeries::new(step_path(&steps), c.stroke_width(2)))
            .map_err(|x| e(s(&x)))?
            .label(label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .label_font((FAMILY, 16))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|x| e(s(&x)))?;
    root.present().map_err(|x| e(s(&x)))
}

/// One point of a [`MetricSeries`]: the value at `x` and, when known, the range it spans
/// (drawn as an error bar: the experiment's min-max across seeds).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetricPoint {
    /// The setting (ROI tags, N, ...).
    pub x: f64,
    /// The value.
    pub y: f64,
    /// Its range, if any.
    pub range: Option<(f64, f64)>,
}

/// A labelled line of [`MetricPoint`]s.
#[derive(Debug, Clone, PartialEq)]
pub struct MetricSeries {
    /// Legend label.
    pub label: String,
    /// Points, x increasing.
    pub points: Vec<MetricPoint>,
}

/// One chart of [`metric_panels_png`]: its y axis and its lines.
#[derive(Debug, Clone, PartialEq)]
pub struct MetricPanel {
    /// The y axis' description.
    pub y_desc: String,
    /// Upper end of the y axis (the lower is 0).
    pub y_max: f64,
    /// The lines.
    pub series: Vec<MetricSeries>,
}

/// Writes `panels` side by side to `path` (PNG): per panel, a value against a setting (the
/// experiment's Fig. 3.20: TPR and localisation error against the number of ROI tags), each
/// series a line with markers and its range as a vertical bar. `x_ticks` are the settings.
///
/// # Errors
/// [`PlotError`]: no font, or drawing/writing failed.
pub fn metric_panels_png(
    path: &Path,
    title: &str,
    x_desc: &str,
    x_ticks: &[f64],
    panels: &[MetricPanel],
) -> Result<(), PlotError> {
    ensure_font()?;
    let e = draw_err(path);
    let s = |x: &dyn std::fmt::Display| x.to_string();
    let width = 520 * u32::try_from(panels.len().max(1)).unwrap_or(1);
    let root = BitMapBackend::new(path, (width, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(s(&x)))?;
    let root = root.titled(title, (FAMILY, 24)).map_err(|x| e(s(&x)))?;
    let areas = root.split_evenly((1, panels.len().max(1)));
    // The settings are categories (5, 10, 20 tags): evenly spaced, labelled by value.
    let n = x_ticks.len().max(1);
    let (lo, hi) = (-0.5, n as f64 - 0.5);
    let position = |x: f64| {
        x_ticks
            .iter()
            .enumerate()
            .min_by(|a, b| (a.1 - x).abs().total_cmp(&(b.1 - x).abs()))
            .map_or(0.0, |(i, _)| i as f64)
    };
    let tick_fmt = |v: &f64| {
        let i = v.round();
        if (v - i).abs() < 1e-6 && i >= 0.0 {
            x_ticks
                .get(i as usize)
                .map(|t| format!("{t}"))
                .unwrap_or_default()
        } else {
            String::new()
        }
    };
    for (area, panel) in areas.iter().zip(panels) {
        let y_max = if panel.y_max > 0.0 { panel.y_max } else { 1.0 };
        let mut chart = ChartBuilder::on(area)
            .margin(20)
            .x_label_area_size(50)
            .y_label_area_size(60)
            .build_cartesian_2d(lo..hi, 0f64..y_max)
            .map_err(|x| e(s(&x)))?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_desc(x_desc)
            .y_desc(panel.y_desc.as_str())
            .x_labels(n)
            .x_label_formatter(&tick_fmt)
            .label_style((FAMILY, 16))
            .axis_desc_style((FAMILY, 18))
            .light_line_style(RGBColor(238, 238, 238))
            .draw()
            .map_err(|x| e(s(&x)))?;
        for (i, series) in panel.series.iter().enumerate() {
            let c = colour(i);
            let pts: Vec<(f64, f64)> = series.points.iter().map(|p| (position(p.x), p.y)).collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
                .map_err(|x| e(s(&x)))?
                .label(series.label.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))
                .map_err(|x| e(s(&x)))?;
            chart
                .draw_series(series.points.iter().filter_map(|p| {
                    let x = position(p.x);
                    p.range
                        .map(|(a, b)| PathElement::new(vec![(x, a), (x, b)], c.stroke_width(1)))
                }))
                .map_err(|x| e(s(&x)))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font((FAMILY, 16))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(s(&x)))?;
    }
    root.present().map_err(|x| e(s(&x)))
}

/// Re-encodes the PNG at `path` with zlib's best compression (OpenCV `imwrite`, level 9): the
/// bitmap backend writes fast, loosely compressed files (about 4 times larger), which matters
/// for figures kept in the repository. Pixels are unchanged (8-bit colour, lossless).
///
/// # Errors
/// [`PlotError::Draw`] naming the file when it cannot be read back or written.
pub fn compact_png(path: &Path) -> Result<(), PlotError> {
    use opencv::core::{Mat, Vector};
    use opencv::imgcodecs;
    use opencv::prelude::*;
    let e = draw_err(path);
    let name = path
        .to_str()
        .ok_or_else(|| e("the path is not UTF-8".into()))?;
    let img: Mat =
        imgcodecs::imread(name, imgcodecs::IMREAD_COLOR).map_err(|x| e(x.to_string()))?;
    if img.empty() {
        return Err(e("cannot be read back as an image".into()));
    }
    let params = Vector::<i32>::from_slice(&[imgcodecs::IMWRITE_PNG_COMPRESSION, 9]);
    match imgcodecs::imwrite(name, &img, &params) {
        Ok(true) => Ok(()),
        Ok(false) => Err(e("OpenCV did not write it".into())),
        Err(x) => Err(e(x.to_string())),
    }
}

/// The polyline of an empirical CDF given as `(x, F(x))` steps: flat at 0 from x = 0, a
/// vertical rise at each step, flat to x = 1 after the last.
fn step_path(steps: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(2 * steps.len() + 2);
    let mut level = 0.0;
    out.push((0.0, 0.0));
    for &(x, f) in steps {
        out.push((x, level));
        out.push((x, f));
        level = f;
    }
    if !steps.is_empty() {
        out.push((1.0, level));
    }
    out
}

/// Writes training loss curves to `path` (PNG): per series (label, `(step, loss)` points), the
/// loss against the step on a log-scaled y axis (`tagsight train orien3d`).
///
/// # Errors
/// [`PlotError`]: no font, or drawing/writing failed.
pub fn loss_curve_png(
    path: &Path,
    title: &str,
    series: &[(&str, &[(f64, f64)])],
) -> Result<(), PlotError> {
    ensure_font()?;
    let e = draw_err(path);
    let s = |x: &dyn std::fmt::Display| x.to_string();
    let pts = || {
        series
            .iter()
            .flat_map(|(_, p)| p.iter())
            .filter(|p| p.1 > 0.0 && p.1.is_finite())
    };
    let x_max = pts().map(|p| p.0).fold(1.0, f64::max);
    let y_max = pts().map(|p| p.1).fold(1e-6, f64::max) * 1.5;
    let y_min = pts().map(|p| p.1).fold(y_max, f64::min).max(1e-9) / 1.5;
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(s(&x)))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FAMILY, 24))
        .margin(20)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(0f64..x_max, (y_min..y_max).log_scale())
        .map_err(|x| e(s(&x)))?;
    chart
        .configure_mesh()
        .x_desc("training step")
        .y_desc("loss (mean squared error)")
        .label_style((FAMILY, 16))
        .axis_desc_style((FAMILY, 18))
        .light_line_style(RGBColor(238, 238, 238))
        .draw()
        .map_err(|x| e(s(&x)))?;
    for (i, (name, points)) in series.iter().enumerate() {
        let c = colour(i);
        let p: Vec<(f64, f64)> = points
            .iter()
            .copied()
            .filter(|p| p.1 > 0.0 && p.1.is_finite())
            .collect();
        chart
            .draw_series(LineSeries::new(p, c.stroke_width(2)))
            .map_err(|x| e(s(&x)))?
            .label(name.to_string())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font((FAMILY, 16))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|x| e(s(&x)))?;
    root.present().map_err(|x| e(s(&x)))
}

/// Writes RF-Orien3D's two plots into `dir`: `orientation.png`, the estimated (dots) and true
/// (line) azimuth and elevation against time, one panel each, and
/// `orientation_error_cdf.png`, the CDFs of the azimuth and elevation errors (like the
/// thesis' Fig. 5.8).
///
/// # Errors
/// [`PlotError`]: no font, or drawing/writing failed.
pub fn orientation_pngs(
    dir: &Path,
    errors: &[super::orien3d::OrientationError],
) -> Result<(), PlotError> {
    ensure_font()?;
    let s = |x: &dyn std::fmt::Display| x.to_string();
    let path = dir.join("orientation.png");
    let e = draw_err(&path);
    let t0 = errors.iter().map(|x| x.utc_ns).min().unwrap_or(0);
    let secs = |t: i64| (t - t0) as f64 / 1e9;
    let t_max = errors.iter().map(|x| secs(x.utc_ns)).fold(1.0, f64::max);
    let root = BitMapBackend::new(&path, (1000, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(s(&x)))?;
    let panels = root.split_evenly((2, 1));
    type Pick = fn(&super::orien3d::OrientationError) -> (f64, f64);
    let rows: [(&str, f64, Pick); 2] = [
        ("azimuth, deg", 180.0, |x| {
            (x.azimuth_deg, x.true_azimuth_deg)
        }),
        ("elevation, deg", 90.0, |x| {
            (x.elevation_deg, x.true_elevation_deg)
        }),
    ];
    for (area, (desc, y_max, pick)) in panels.iter().zip(rows) {
        let mut chart = ChartBuilder::on(area)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..t_max, 0f64..y_max)
            .map_err(|x| e(s(&x)))?;
        chart
            .configure_mesh()
            .x_desc("time, s")
            .y_desc(desc)
            .label_style((FAMILY, 15))
            .axis_desc_style((FAMILY, 16))
            .light_line_style(RGBColor(238, 238, 238))
            .draw()
            .map_err(|x| e(s(&x)))?;
        let est = colour(0);
        chart
            .draw_series(
                errors
                    .iter()
                    .map(|x| Circle::new((secs(x.utc_ns), pick(x).0), 2, est.mix(0.5).filled())),
            )
            .map_err(|x| e(s(&x)))?
            .label("estimated")
            .legend(move |(x, y)| Circle::new((x + 12, y), 3, est.filled()));
        let truth = BLACK;
        chart
            .draw_series(LineSeries::new(
                errors.iter().map(|x| (secs(x.utc_ns), pick(x).1)),
                truth.stroke_width(2),
            ))
            .map_err(|x| e(s(&x)))?
            .label("true")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], truth.stroke_width(2))
            });
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .label_font((FAMILY, 15))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|x| e(s(&x)))?;
    }
    root.present().map_err(|x| e(s(&x)))?;

    let az: Vec<f64> = errors.iter().map(|x| x.azimuth_error_deg).collect();
    let el: Vec<f64> = errors.iter().map(|x| x.elevation_error_deg).collect();
    let x_max = az
        .iter()
        .chain(&el)
        .copied()
        .fold(10.0, f64::max)
        .min(180.0);
    cdf_png(
        &dir.join("orientation_error_cdf.png"),
        "RF-Orien3D orientation error (CDF)",
        "error, degrees",
        x_max,
        &[
            (format!("azimuth ({} samples)", az.len()), &az),
            (format!("elevation ({} samples)", el.len()), &el),
        ],
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::roc::{roc, Trial};

    #[test]
    fn the_cdf_path_rises_at_each_value_and_stays_flat_between() {
        let p = step_path(&[(0.0, 0.5), (0.25, 1.0)]);
        assert_eq!(
            p,
            vec![
                (0.0, 0.0),
                (0.0, 0.0),
                (0.0, 0.5),
                (0.25, 0.5),
                (0.25, 1.0),
                (1.0, 1.0)
            ]
        );
    }

    #[test]
    fn both_plots_are_written_as_png_files() {
        let dir = tempfile::tempdir().unwrap();
        let a = roc(&[
            Trial {
                score: 0.9,
                positive: true,
            },
            Trial {
                score: 0.2,
                positive: false,
            },
            Trial {
                score: 0.6,
                positive: true,
            },
            Trial {
                score: 0.7,
                positive: false,
            },
        ]);
        let empty = roc(&[Trial {
            score: 0.9,
            positive: true,
        }]);
        let roc_path = dir.path().join("roc.png");
        roc_png(&roc_path, &[("rf-focus", &a), ("tagvision", &empty)]).unwrap();
        let cdf_path = dir.path().join("cdf.png");
        error_cdf_png(&cdf_path, &[("rf-focus", &[0.0, 0.1, 0.5]), ("none", &[])]).unwrap();
        for p in [roc_path, cdf_path] {
            let bytes = std::fs::read(&p).unwrap();
            assert_eq!(
                &bytes[..8],
                b"\x89PNG\r\n\x1a\n",
                "{} is not a PNG",
                p.display()
            );
            // Decoded back by an independent decoder (OpenCV), at the chart's size, and not
            // blank: the curves and text drew pixels other than the white background.
            let img =
                opencv::imgcodecs::imread(p.to_str().unwrap(), opencv::imgcodecs::IMREAD_GRAYSCALE)
                    .unwrap();
            use opencv::prelude::*;
            assert_eq!((img.cols(), img.rows()), (SIZE.0 as i32, SIZE.1 as i32));
            let mut non_white = 0;
            for y in 0..img.rows() {
                for x in 0..img.cols() {
                    if *img.at_2d::<u8>(y, x).unwrap() < 200 {
                        non_white += 1;
                    }
                }
            }
            assert!(
                non_white > 2000,
                "{}: only {non_white} dark pixels",
                p.display()
            );
        }
    }

    #[test]
    fn metric_panels_are_drawn_and_compaction_keeps_the_pixels() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("panels.png");
        let line = |label: &str, ys: [f64; 3]| MetricSeries {
            label: label.into(),
            points: [5.0, 10.0, 20.0]
                .iter()
                .zip(ys)
                .map(|(&x, y)| MetricPoint {
                    x,
                    y,
                    range: Some((y - 0.1, y + 0.1)),
                })
                .collect(),
        };
        let panel = |d: &str| MetricPanel {
            y_desc: d.into(),
            y_max: 1.0,
            series: vec![line("a", [0.9, 0.6, 0.3]), line("b", [0.2, 0.4, 0.6])],
        };
        metric_panels_png(
            &path,
            "t",
            "tags",
            &[5.0, 10.0, 20.0],
            &[panel("tpr"), panel("err")],
        )
        .unwrap();
        use opencv::prelude::*;
        let read = |p: &Path| {
            opencv::imgcodecs::imread(p.to_str().unwrap(), opencv::imgcodecs::IMREAD_COLOR).unwrap()
        };
        let before = read(&path);
        assert_eq!((before.cols(), before.rows()), (1040, 480));
        let size_before = std::fs::metadata(&path).unwrap().len();
        compact_png(&path).unwrap();
        let after = read(&path);
        let size_after = std::fs::metadata(&path).unwrap().len();
        assert!(size_after <= size_before, "{size_after} > {size_before}");
        let mut diff = opencv::core::Mat::default();
        opencv::core::absdiff(&before, &after, &mut diff).unwrap();
        let grey = diff.reshape(1, 0).unwrap();
        assert_eq!(
            opencv::core::count_non_zero(&grey).unwrap(),
            0,
            "pixels changed"
        );
        // Both lines' colours drew something (blue and red of the palette).
        let mut blue = 0;
        for y in 0..after.rows() {
            for x in 0..after.cols() {
                let p = after.at_2d::<opencv::core::Vec3b>(y, x).unwrap();
                if p[0] > 150 && p[2] < 60 {
                    blue += 1;
                }
            }
        }
        assert!(blue > 200, "only {blue} blue pixels");
        assert!(compact_png(&dir.path().join("missing.png")).is_err());
    }

    #[test]
    fn an_unwritable_path_is_an_error_naming_it() {
        let a = roc(&[
            Trial {
                score: 0.9,
                positive: true,
            },
            Trial {
                score: 0.2,
                positive: false,
            },
        ]);
        let path = Path::new("/nonexistent-dir/roc.png");
        let err = roc_png(path, &[("x", &a)]).unwrap_err();
        assert!(
            err.to_string().contains("/nonexistent-dir/roc.png"),
            "{err}"
        );
    }
}
