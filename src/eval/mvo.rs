//! RF-MVO's evaluation (thesis Sec. 4.7.2-4.7.3, Fig. 4.9-4.12): each tag's final estimate
//! against the truth's position (the mean of its track: the tags are stationary), the 3-D
//! error and the error per axis (Fig. 4.11), the scale error |γ* − γ| (Eq. 4.32-4.34 compare
//! the recovered scale with the true one; with a metric pose source the true γ is 1), and the
//! locator's time per array. Plain functions over [`Position`]s and a [`Truth`]; measured,
//! never asserted.

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::daemon::mvo::VoPathPose;

use crate::results::Position;
use crate::sim::truth::Truth;

/// One tag's outcome.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TagOutcome {
    /// EPC, lower-case hex.
    pub epc: String,
    /// The estimate, metres (`None`: no estimate).
    pub estimate_m: Option<[f64; 3]>,
    /// Where the tag is (the truth), metres.
    pub truth_m: [f64; 3],
    /// ‖estimate − truth‖, metres.
    pub error_m: Option<f64>,
    /// |estimate − truth| per axis, metres.
    pub axis_error_m: Option<[f64; 3]>,
    /// Eq. 4.31 of the estimate.
    pub hdop: Option<f64>,
    /// γ* of the estimate.
    pub scale: Option<f64>,
    /// Array groups behind it.
    pub arrays: Option<u32>,
    /// `determined`, `mirror` or `circle`.
    pub family: Option<&'static str>,
}

/// report.json of an RF-MVO evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MvoReport {
    /// Mean 3-D error over the tags with an estimate, metres.
    pub mean_error_m: Option<f64>,
    /// Median 3-D error, metres.
    pub median_error_m: Option<f64>,
    /// Mean absolute error per axis (x, y, z of the world frame), metres.
    pub per_axis_error_m: Option<[f64; 3]>,
    /// Mean |γ* − γ_true| over the tags with an estimate (γ_true = 1 for a metric path).
    pub scale_error: Option<f64>,
    /// Locator time per array, ms (host clock, this run).
    pub latency_ms_per_array: Option<f64>,
    /// Tags of the truth without an estimate.
    pub missed: usize,
    /// Estimates of EPCs the truth does not have.
    pub not_in_truth: usize,
    /// Tags whose estimate is one member of a family.
    pub family_estimates: usize,
    /// Every truth tag.
    pub tags: Vec<TagOutcome>,
    /// The configuration and run (filled by the caller).
    pub config: serde_json::Value,
    /// See `config`.
    pub run: serde_json::Value,
}

/// The mean of a tag's track positions, where present.
pub fn truth_position(track: &[crate::sim::truth::TagSample]) -> Option<[f64; 3]> {
    let present: Vec<_> = track.iter().filter(|s| s.present).collect();
    if present.is_empty() {
        return None;
    }
    let n = present.len() as f64;
    let mut m = [0.0; 3];
    for s in present {
        for (a, v) in m.iter_mut().zip(s.position) {
            *a += v / n;
        }
    }
    Some(m)
}

/// The true camera sample nearest `utc_ns`, within 1 ms.
fn camera_at(truth: &Truth, utc_ns: i64) -> Option<&crate::sim::truth::CameraSample> {
    let i = truth.camera_path.partition_point(|c| c.t_utc_ns < utc_ns);
    [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter_map(|k| truth.camera_path.get(k))
        .min_by_key(|c| c.t_utc_ns.abs_diff(utc_ns))
        .filter(|c| c.t_utc_ns.abs_diff(utc_ns) <= 1_000_000)
}

/// Where the visual-odometry frame lies in the world: the true camera pose at the VO map's
/// anchor (its first tracked frame, whose camera frame the task's positions are in), as
/// camera-to-world. Only the frame's origin and axes come from the truth; the positions keep
/// their own scale γ* and every error of the path after the anchor.
pub fn vo_frame_to_world(truth: &Truth, anchor_utc_ns: i64) -> Option<Isometry3<f64>> {
    let c = camera_at(truth, anchor_utc_ns)?;
    let [w, x, y, z] = c.rotation_wxyz;
    let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
    Some(Isometry3::from_parts(
        Translation3::from(Vector3::from(c.position)),
        q,
    ))
}

/// The true scale of a VO path, Eq. 4.33's Γ (true camera displacement over VO
/// displacement), taken over the whole path at once as the least-squares similarity's scale
/// (Umeyama; the whole-track selection uses one γ for the pass), and the path's ATE after
/// that alignment, metres. `None` with fewer than 3 poses matched to truth or a degenerate
/// path.
pub fn true_vo_scale(truth: &Truth, path: &[VoPathPose]) -> Option<(f64, f64)> {
    let (mut est, mut tru) = (Vec::new(), Vec::new());
    for p in path {
        if let Some(c) = camera_at(truth, p.utc_ns) {
            est.push(Vector3::from(p.position));
            tru.push(Vector3::from(c.position));
        }
    }
    let (sim, ate) = crate::vision::vo::align::ate_rmse(&est, &tru).ok()?;
    (sim.scale.is_finite() && sim.scale > 0.0).then_some((sim.scale, ate))
}

/// `positions` (in the VO frame anchored at `anchor_utc_ns`) in the world frame; those
/// published before the anchor (an older VO map's frame) are left out and counted.
pub fn positions_in_world(
    positions: &[Position],
    to_world: &Isometry3<f64>,
    anchor_utc_ns: i64,
) -> (Vec<Position>, usize) {
    let mut stale = 0;
    let mut out = Vec::new();
    for p in positions {
        if p.utc_ns < anchor_utc_ns {
            stale += 1;
            continue;
        }
        let w = to_world * Point3::from(p.position_m);
        out.push(Position {
            position_m: [w.x, w.y, w.z],
            ..*p
        });
    }
    (out, stale)
}

/// Scores `positions` (each tag's final one) against `truth`; `true_scale` is γ of the path
/// (1 for a metric path); `latency_ms_per_array` as measured by the task.
pub fn evaluate_positions(
    truth: &Truth,
    positions: &[Position],
    true_scale: f64,
    latency_ms_per_array: Option<f64>,
) -> MvoReport {
    let mut tags = Vec::new();
    let mut errors = Vec::new();
    let mut axis = [0.0; 3];
    let mut scale_errors = Vec::new();
    let mut families = 0;
    for t in &truth.tags {
        let Some(q) = truth_position(&t.track) else {
            continue;
        };
        let est = positions
            .iter()
            .find(|p| p.epc.to_hex().eq_ignore_ascii_case(&t.epc));
        let outcome = match est {
            Some(p) => {
                let d = [
                    p.position_m[0] - q[0],
                    p.position_m[1] - q[1],
                    p.position_m[2] - q[2],
                ];
                let e = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                errors.push(e);
                for (a, v) in axis.iter_mut().zip(d) {
                    *a += v.abs();
                }
                scale_errors.push((p.scale - true_scale).abs());
                if p.family != crate::results::PositionFamily::Determined {
                    families += 1;
                }
                TagOutcome {
                    epc: t.epc.to_ascii_lowercase(),
                    estimate_m: Some(p.position_m),
                    truth_m: q,
                    error_m: Some(e),
                    axis_error_m: Some(d.map(f64::abs)),
                    hdop: Some(p.hdop),
                    scale: Some(p.scale),
                    arrays: Some(p.arrays),
                    family: Some(p.family.name()),
                }
            }
            None => TagOutcome {
                epc: t.epc.to_ascii_lowercase(),
                estimate_m: None,
                truth_m: q,
                error_m: None,
                axis_error_m: None,
                hdop: None,
                scale: None,
                arrays: None,
                family: None,
            },
        };
        tags.push(outcome);
    }
    let n = errors.len();
    let not_in_truth = positions
        .iter()
        .filter(|p| {
            !truth
                .tags
                .iter()
                .any(|t| p.epc.to_hex().eq_ignore_ascii_case(&t.epc))
        })
        .count();
    MvoReport {
        mean_error_m: (n > 0).then(|| errors.iter().sum::<f64>() / n as f64),
        median_error_m: crate::stats::median(&mut errors),
        per_axis_error_m: (n > 0).then(|| axis.map(|a| a / n as f64)),
        scale_error: (n > 0).then(|| scale_errors.iter().sum::<f64>() / n as f64),
        latency_ms_per_array,
        missed: tags.iter().filter(|t| t.estimate_m.is_none()).count(),
        not_in_truth,
        family_estimates: families,
        tags,
        config: serde_json::Value::Null,
        run: serde_json::Value::Null,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Epc;
    use crate::results::PositionFamily;
    use crate::sim::truth::{TagSample, TagTruth};

    fn sample(p: [f64; 3]) -> TagSample {
        TagSample {
            t_utc_ns: 0,
            present: true,
            position: p,
            velocity: [0.0; 3],
        }
    }

    #[test]
    fn errors_are_hand_computed() {
        let mut truth: Truth = serde_json::from_str(
            r#"{"version":1,"scene":"t","seed":0,"start_utc_ns":0,"frames":[],"tags":[],
                "arrays":[],"camera_path":[]}"#,
        )
        .unwrap();
        let tag = |epc: &str, p| TagTruth {
            epc: epc.into(),
            kind: crate::sim::scene::TagKind::H47,
            carrier: crate::sim::scene::Carrier::Board(1),
            in_roi_ever: false,
            track: vec![sample(p), sample(p)],
        };
        truth.tags = vec![
            tag("AA", [1.0, 1.0, 1.0]),
            tag("BB", [0.0, 0.0, 0.0]),
            tag("CC", [0.0; 3]),
        ];
        let pos = |epc: &str, p, scale| Position {
            task: 0,
            utc_ns: 0,
            epc: Epc::from_hex(epc).unwrap(),
            position_m: p,
            hdop: 1.0,
            scale,
            array_index: 0,
            arrays: 1,
            family: PositionFamily::Determined,
        };
        // 3-4-0 → 0.05 m; 0-0-0.1 → 0.1 m.
        let ps = vec![
            pos("aa", [1.03, 0.96, 1.0], 1.0),
            pos("bb", [0.0, 0.0, -0.1], 1.02),
            pos("dd", [0.0; 3], 1.0),
        ];
        let r = evaluate_positions(&truth, &ps, 1.0, Some(2.0));
        assert!((r.mean_error_m.unwrap() - 0.075).abs() < 1e-12);
        assert!((r.median_error_m.unwrap() - 0.075).abs() < 1e-12);
        let a = r.per_axis_error_m.unwrap();
        assert!((a[0] - 0.015).abs() < 1e-12 && (a[1] - 0.02).abs() < 1e-12);
        assert!((a[2] - 0.05).abs() < 1e-12);
        assert!((r.scale_error.unwrap() - 0.01).abs() < 1e-12);
        assert_eq!((r.missed, r.not_in_truth), (1, 1));
    }
}
