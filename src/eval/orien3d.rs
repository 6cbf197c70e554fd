//! RF-Orien3D's evaluation (thesis Sec. 5.7.2, Table 5.3, Fig. 5.8): each published
//! orientation against the truth's orientation of its array at the nearest frame time (the
//! truth is sampled per frame, 33 ms apart at 30 fps: at the scene's 12°/s sweep, at most 0.2°
//! from the instant), the azimuth and elevation errors `|α̂ − α|`, `|β̂ − β|` in degrees, their
//! median, mean, 90th percentile and CDF. Plain functions over [`Orientation`]s and a
//! [`Truth`]; measured, never asserted.

use serde::Serialize;

use crate::results::Orientation;
use crate::sim::truth::{OrientationSample, Truth};

/// Estimates further than this from every truth sample are not scored, ns (two frames at
/// 30 fps).
pub const MAX_TRUTH_GAP_NS: i64 = 67_000_000;

/// One scored estimate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OrientationError {
    /// The estimate's time, UTC ns.
    pub utc_ns: i64,
    /// α̂, degrees.
    pub azimuth_deg: f64,
    /// β̂, degrees.
    pub elevation_deg: f64,
    /// α at that time, degrees.
    pub true_azimuth_deg: f64,
    /// β, degrees.
    pub true_elevation_deg: f64,
    /// |α̂ − α|, degrees.
    pub azimuth_error_deg: f64,
    /// |β̂ − β|, degrees.
    pub elevation_error_deg: f64,
    /// The estimate's confidence.
    pub confidence: f64,
}

/// Summary statistics of one error column.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorStats {
    /// Median, degrees.
    pub median_deg: f64,
    /// Mean, degrees.
    pub mean_deg: f64,
    /// 90th percentile, degrees.
    pub p90_deg: f64,
}

/// report.json of an RF-Orien3D evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Orien3dReport {
    /// Median azimuth error, degrees (`None`: no scored estimate).
    pub median_azimuth_deg: Option<f64>,
    /// Median elevation error, degrees.
    pub median_elevation_deg: Option<f64>,
    /// Scored estimates.
    pub samples: usize,
    /// Azimuth error statistics.
    pub azimuth: Option<ErrorStats>,
    /// Elevation error statistics.
    pub elevation: Option<ErrorStats>,
    /// Estimates of arrays the truth does not have.
    pub not_in_truth: usize,
    /// Estimates outside the truth's time span.
    pub outside_truth: usize,
    /// Estimates per second of the truth's span, per array.
    pub estimates_per_s: Option<f64>,
    /// Every scored estimate.
    pub errors: Vec<OrientationError>,
    /// The configuration (filled by the caller).
    pub config: serde_json::Value,
    /// The run (filled by the caller).
    pub run: serde_json::Value,
}

/// The truth sample nearest `utc_ns` (samples in time order); `None` when none lies within
/// [`MAX_TRUTH_GAP_NS`].
pub fn nearest_orientation(
    samples: &[OrientationSample],
    utc_ns: i64,
) -> Option<&OrientationSample> {
    let i = samples.partition_point(|s| s.t_utc_ns < utc_ns);
    let before = i.checked_sub(1).and_then(|j| samples.get(j));
    let after = samples.get(i);
    let best = match (before, after) {
        (Some(b), Some(a)) => {
            if utc_ns - b.t_utc_ns <= a.t_utc_ns - utc_ns {
                b
            } else {
                a
            }
        }
        (Some(b), None) => b,
        (None, Some(a)) => a,
        (None, None) => return None,
    };
    ((best.t_utc_ns - utc_ns).abs() <= MAX_TRUTH_GAP_NS).then_some(best)
}

/// Median, mean and 90th percentile (nearest rank) of `v`; `None` when empty.
pub fn error_stats(v: &[f64]) -> Option<ErrorStats> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let rank = |q: f64| s[((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1];
    Some(ErrorStats {
        median_deg: crate::stats::median(&mut s.clone()).unwrap_or(f64::NAN),
        mean_deg: s.iter().sum::<f64>() / s.len() as f64,
        p90_deg: rank(0.9),
    })
}

/// Scores every orientation in `results` against `truth`.
pub fn evaluate_orientations(truth: &Truth, results: &[Orientation]) -> Orien3dReport {
    let mut errors = Vec::new();
    let (mut not_in_truth, mut outside) = (0, 0);
    for o in results {
        let (a, b) = (o.epc_a.to_hex(), o.epc_b.to_hex());
        let Some(arr) = truth
            .arrays
            .iter()
            .find(|t| t.epcs[0].eq_ignore_ascii_case(&a) && t.epcs[1].eq_ignore_ascii_case(&b))
        else {
            not_in_truth += 1;
            continue;
        };
        let Some(t) = nearest_orientation(&arr.orientation, o.utc_ns) else {
            outside += 1;
            continue;
        };
        let (az, el) = (o.azimuth_rad.to_degrees(), o.elevation_rad.to_degrees());
        errors.push(OrientationError {
            utc_ns: o.utc_ns,
            azimuth_deg: az,
            elevation_deg: el,
            true_azimuth_deg: t.azimuth_deg,
            true_elevation_deg: t.elevation_deg,
            azimuth_error_deg: (az - t.azimuth_deg).abs(),
            elevation_error_deg: (el - t.elevation_deg).abs(),
            confidence: o.confidence,
        });
    }
    let az: Vec<f64> = errors.iter().map(|e| e.azimuth_error_deg).collect();
    let el: Vec<f64> = errors.iter().map(|e| e.elevation_error_deg).collect();
    let (azimuth, elevation) = (error_stats(&az), error_stats(&el));
    let span_s = truth
        .arrays
        .iter()
        .filter_map(|a| {
            Some((
                a.orientation.first()?.t_utc_ns,
                a.orientation.last()?.t_utc_ns,
            ))
        })
        .map(|(s, e)| (e - s) as f64 / 1e9)
        .sum::<f64>();
    Orien3dReport {
        median_azimuth_deg: azimuth.map(|s| s.median_deg),
        median_elevation_deg: elevation.map(|s| s.median_deg),
        samples: errors.len(),
        azimuth,
        elevation,
        not_in_truth,
        outside_truth: outside,
        estimates_per_s: (span_s > 0.0).then(|| errors.len() as f64 / span_s),
        errors,
        config: serde_json::Value::Null,
        run: serde_json::Value::Null,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(t: i64, az: f64, el: f64) -> OrientationSample {
        OrientationSample {
            t_utc_ns: t,
            azimuth_deg: az,
            elevation_deg: el,
        }
    }

    #[test]
    fn the_nearest_truth_sample_is_found_within_the_gap() {
        let v = [
            s(0, 0.0, 0.0),
            s(33_000_000, 1.0, 0.0),
            s(66_000_000, 2.0, 0.0),
        ];
        assert_eq!(
            nearest_orientation(&v, 20_000_000).unwrap().azimuth_deg,
            1.0
        );
        assert_eq!(
            nearest_orientation(&v, 10_000_000).unwrap().azimuth_deg,
            0.0
        );
        assert_eq!(
            nearest_orientation(&v, -60_000_000).unwrap().azimuth_deg,
            0.0
        );
        assert!(nearest_orientation(&v, -80_000_000).is_none());
        assert!(nearest_orientation(&v, 200_000_000).is_none());
        assert!(nearest_orientation(&[], 0).is_none());
    }

    #[test]
    fn statistics_are_hand_computed() {
        let st = error_stats(&[4.0, 1.0, 3.0, 2.0, 10.0]).unwrap();
        assert_eq!(st.median_deg, 3.0);
        assert_eq!(st.mean_deg, 4.0);
        // Nearest rank: ceil(0.9 · 5) = 5th value.
        assert_eq!(st.p90_deg, 10.0);
        assert!(error_stats(&[]).is_none());
    }
}
