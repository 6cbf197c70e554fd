//! Ours, not the thesis': the tag from every one of its reads at once.
//!
//! Sec. 4.5 keeps one array group's estimate, the one with the lowest HDOP. Each group sees
//! L reads per antenna over a short stretch of path, and there the scale γ trades against the
//! tag's range: with the R420's phase noise one group's estimate scatters by a decimetre
//! (the synthetic carts of `tests.rs`). HDOP is computed at each group's own estimate, so the
//! groups whose estimate came out too close to the path have the lowest HDOP and are the ones
//! kept: the selection is biased towards the worst range errors.
//!
//! Visual odometry that tracks with PnP keeps one scale through a run (issue 13, item 1), so
//! all the groups share γ up to drift. Eq. 4.22 is then minimised over every usable pair of
//! every read of the tag (each antenna's reads once, not once per overlapping array), at one γ,
//! in the frame of the first group (Eq. 4.19's chain gives the start: the median of the groups'
//! estimates there, and of their scales); the answer is then taken from the VO frame's origin
//! at that γ, as [`TagEstimate::position_m`] says. The baseline is the whole pass instead of one array, which is what fixes range and
//! scale. HDOP (Eq. 4.24-4.31) is then that of all the positions.

use std::collections::BTreeMap;

use nalgebra::{Point3, Unit, Vector3};

use super::array::{ArraySample, VirtualArray};
use super::error::MvoError;
use super::geometry::{fit_plane, in_front, resolve_family};
use super::hdop::hdop_eq_4_31;
use super::locate::{ArrayEstimates, TagEstimate};
use super::optimize::{minimise, Descent, JointProblem};
use super::phase::{phase_differences, PhaseDifference};
use super::settings::{MvoSettings, Selection};
use crate::stats::median;

/// Each antenna's reads, once each, as runs of consecutive reads (an array covers reads
/// `index .. index + L`).
fn runs(arrays: &[VirtualArray<'_>]) -> Vec<Vec<ArraySample>> {
    let mut by_port: BTreeMap<u16, BTreeMap<usize, ArraySample>> = BTreeMap::new();
    for a in arrays {
        let reads = by_port.entry(a.antenna).or_default();
        for (i, s) in a.samples.iter().enumerate() {
            reads.entry(a.index + i).or_insert(*s);
        }
    }
    let mut out = Vec::new();
    for reads in by_port.into_values() {
        let mut run: Vec<ArraySample> = Vec::new();
        let mut last: Option<usize> = None;
        for (i, s) in reads {
            if last.is_some_and(|l| l + 1 != i) && !run.is_empty() {
                out.push(std::mem::take(&mut run));
            }
            run.push(s);
            last = Some(i);
        }
        if !run.is_empty() {
            out.push(run);
        }
    }
    out
}

/// Eq. 4.22 over the whole track at one γ (module doc), from `estimates` (of the same
/// `arrays`).
///
/// # Errors
/// [`MvoError::NoArrays`] without estimates, [`MvoError::BehindAntennas`],
/// [`MvoError::SingularHdop`], [`MvoError::Diverged`] and Eq. 4.22's.
pub fn refine_over_track(
    arrays: &[VirtualArray<'_>],
    estimates: &ArrayEstimates,
    settings: &MvoSettings,
) -> Result<TagEstimate, MvoError> {
    let first = estimates.estimates.first().ok_or(MvoError::NoArrays)?;
    let origin = first.reference_camera;
    let in_first: Vec<Point3<f64>> = estimates
        .estimates
        .iter()
        .zip(&estimates.origins_m)
        .map(|(e, o)| e.local_position_m + o)
        .collect();
    let coord = |k: usize| median(&mut in_first.iter().map(|p| p[k]).collect::<Vec<_>>());
    let start = match (coord(0), coord(1), coord(2)) {
        (Some(x), Some(y), Some(z)) => Point3::new(x, y, z),
        _ => return Err(MvoError::NoArrays),
    };
    let gamma0 = match settings.known_scale {
        Some(g) => g,
        None => median(
            &mut estimates
                .estimates
                .iter()
                .map(|e| e.scale)
                .collect::<Vec<_>>(),
        )
        .ok_or(MvoError::NoArrays)?,
    };
    let runs = runs(arrays);
    solve_track(
        &runs,
        &origin,
        start,
        gamma0,
        settings,
        first.array_index,
        estimates.estimates.len(),
    )
}

/// Eq. 4.22 over `runs` from `start` (in the frame with its origin at the camera position
/// `origin`), the mirror and family checks, HDOP of every position.
fn solve_track(
    runs: &[Vec<ArraySample>],
    origin: &Vector3<f64>,
    start: Point3<f64>,
    gamma0: f64,
    settings: &MvoSettings,
    array_index: usize,
    arrays: usize,
) -> Result<TagEstimate, MvoError> {
    let origin = *origin;
    let pairs: Vec<Vec<PhaseDifference>> = runs
        .iter()
        .map(|r| phase_differences(r, settings.phase_modulus))
        .collect();
    let inputs: Vec<(&[ArraySample], &[PhaseDifference])> = runs
        .iter()
        .zip(&pairs)
        .map(|(r, p)| (r.as_slice(), p.as_slice()))
        .collect();
    let problem = JointProblem::new(&inputs, &origin);
    let descent = Descent {
        initial_damping: settings.initial_damping,
        max_loops: settings.max_iterations,
        threshold_m: settings.stop_threshold_m,
        fixed_scale: settings.known_scale.is_some(),
    };
    let (mut x, mut gamma, _, _) = minimise(&problem, start, gamma0, &descent)?;
    let positions = |gamma: f64| -> Vec<Point3<f64>> {
        runs.iter()
            .flatten()
            .map(|s| Point3::from((s.camera - origin) * gamma + s.offset_m))
            .collect()
    };
    let mut at = positions(gamma);
    if !in_front(&at, &x, &settings.boresight) {
        let (c, n) = fit_plane(&at).ok_or(MvoError::BehindAntennas)?;
        let mirrored = x - n.into_inner() * (2.0 * (x - c).dot(&n));
        let (x2, g2, _, _) = minimise(&problem, mirrored, gamma, &descent)?;
        at = positions(g2);
        if !in_front(&at, &x2, &settings.boresight) {
            return Err(MvoError::BehindAntennas);
        }
        (x, gamma) = (x2, g2);
    }
    let (geometry, x) = resolve_family(&at, &x, &settings.boresight, settings.degenerate_extent_m);
    let hdop = hdop_eq_4_31(&at, &x, &settings.up)?;
    let e2 = problem.cost_eq_4_22(&x, gamma)?;
    let residual_rms_m = (e2 / problem.len().max(1) as f64).sqrt();
    if !(x.iter().all(|v| v.is_finite())
        && gamma.is_finite()
        && gamma > 0.0
        && residual_rms_m.is_finite())
    {
        return Err(MvoError::Diverged {
            what: "track estimate",
        });
    }
    let position_m = x + origin * gamma;
    if !position_m.iter().all(|v| v.is_finite()) {
        return Err(MvoError::Diverged {
            what: "track estimate",
        });
    }
    Ok(TagEstimate {
        position_m,
        hdop,
        scale: gamma,
        array_index,
        arrays,
        geometry: geometry.shifted(&(origin * gamma)),
        residual_rms_m,
        local_position_m: x,
        reference_camera: origin,
        skipped: BTreeMap::new(),
        method: Selection::WholeTrack,
    })
}

/// Grid step of [`locate_known_path`]'s start search, metres (ours: Eq. 4.22's residuals are
/// path differences between neighbouring reads, smooth in the tag's position, so a coarse grid
/// lands in the right basin).
pub const START_GRID_STEP_M: f64 = 0.15;
/// Farthest range in front of the antennas the start search covers, metres (ours: beyond the
/// R420's read range at 30 dBm with an 8 dBi antenna for an H47, a few metres).
pub const START_GRID_RANGE_M: f64 = 3.0;
/// Every how many phase differences the start search scores (ours: cost, not accuracy: the
/// descent that follows uses them all).
pub const START_GRID_PAIR_STRIDE: usize = 4;

/// Ours: RF-MVO with a known metric path (`known_scale`), without Sec. 4.4's initialisation.
/// Along a straight path every virtual array is a line array, whose spectrum (Eq. 4.10) peaks
/// on a cone around the path rather than at one direction, so the DOA lines of Eq. 4.15-4.21
/// start Algorithm 1 anywhere on it (the simulated straight cart: metres off). With the path
/// known, Eq. 4.22 over the whole track at γ is evaluated on a coarse grid in front of the
/// antennas ([`START_GRID_STEP_M`], up to [`START_GRID_RANGE_M`]) and descended from the two
/// lowest points; the lowest answer is kept, mirrored to the front if needed, and its family
/// reported as in [`refine_over_track`].
///
/// # Errors
/// [`MvoError::InvalidSettings`] without `known_scale`, [`MvoError::NoArrays`], and
/// [`refine_over_track`]'s.
pub fn locate_known_path(
    arrays: &[VirtualArray<'_>],
    settings: &MvoSettings,
) -> Result<TagEstimate, MvoError> {
    let gamma = settings.known_scale.ok_or(MvoError::InvalidSettings {
        field: "known_scale",
        reason: "locate_known_path needs a known scale".into(),
    })?;
    let runs = runs(arrays);
    let origin = runs
        .first()
        .and_then(|r| r.first())
        .map(|s| s.camera)
        .ok_or(MvoError::NoArrays)?;
    let at: Vec<Vector3<f64>> = runs
        .iter()
        .flatten()
        .map(|s| (s.camera - origin) * gamma + s.offset_m)
        .collect();
    let n = at.len() as f64;
    let centroid = at.iter().fold(Vector3::zeros(), |a, p| a + p) / n;
    let b = settings.boresight.into_inner();
    // The path's main direction across the boresight: the farthest position from the first.
    let along = at
        .iter()
        .map(|p| (p - at[0]) - b * (p - at[0]).dot(&b))
        .max_by(|x, y| x.norm().total_cmp(&y.norm()))
        .and_then(|v| Unit::try_new(v, 1e-6))
        .unwrap_or_else(|| Unit::new_normalize(b.cross(&settings.up.into_inner())));
    let side = Unit::try_new(b.cross(&along), 1e-9).ok_or(MvoError::NoArrays)?;
    let extent = at
        .iter()
        .map(|p| (p - centroid).dot(&along).abs())
        .fold(0.0, f64::max);
    let pairs: Vec<Vec<PhaseDifference>> = runs
        .iter()
        .map(|r| phase_differences(r, settings.phase_modulus))
        .collect();
    // The grid scores every START_GRID_PAIR_STRIDE-th pair: it only has to find the basin.
    let thinned: Vec<Vec<PhaseDifference>> = pairs
        .iter()
        .map(|p| p.iter().step_by(START_GRID_PAIR_STRIDE).copied().collect())
        .collect();
    let inputs: Vec<(&[ArraySample], &[PhaseDifference])> = runs
        .iter()
        .zip(&thinned)
        .map(|(r, p)| (r.as_slice(), p.as_slice()))
        .collect();
    let problem = JointProblem::new(&inputs, &origin);
    let step = START_GRID_STEP_M;
    let half_along = extent + 1.0;
    let steps = |lo: f64, hi: f64| {
        let k = ((hi - lo) / step).floor() as i64;
        (0..=k).map(move |i| lo + i as f64 * step)
    };
    let mut scored: Vec<(f64, Point3<f64>)> = Vec::new();
    for r in steps(step, START_GRID_RANGE_M) {
        for a in steps(-half_along, half_along) {
            for c in steps(-1.05, 1.05) {
                let p =
                    Point3::from(centroid + b * r + along.into_inner() * a + side.into_inner() * c);
                if let Ok(e2) = problem.cost_eq_4_22(&p, gamma) {
                    scored.push((e2, p));
                }
            }
        }
    }
    scored.sort_by(|x, y| x.0.total_cmp(&y.0));
    let mut best: Option<(f64, TagEstimate)> = None;
    let mut last_err = MvoError::NoArrays;
    for (_, start) in scored.iter().take(2) {
        match solve_track(&runs, &origin, *start, gamma, settings, 0, arrays.len()) {
            Ok(t) => {
                let cost = t.residual_rms_m;
                if best.as_ref().is_none_or(|(c, _)| cost < *c) {
                    best = Some((cost, t));
                }
            }
            Err(e) => last_err = e,
        }
    }
    best.map(|(_, t)| t).ok_or(last_err)
}

#[cfg(test)]
mod tests {

    use super::*;

    #[test]
    fn runs_take_each_read_once_and_split_at_gaps() {
        let reads: Vec<ArraySample> = (0..10)
            .map(|i| ArraySample {
                time_us: i,
                camera: Vector3::new(i as f64, 0.0, 0.0),
                offset_m: Vector3::zeros(),
                phase_rad: 0.0,
                channel: 1,
                frequency_hz: 920e6,
                hardware_offset_rad: None,
            })
            .collect();
        let arrays = [
            VirtualArray {
                antenna: 1,
                index: 0,
                samples: &reads[0..3],
            },
            VirtualArray {
                antenna: 1,
                index: 1,
                samples: &reads[1..4],
            },
            VirtualArray {
                antenna: 1,
                index: 6,
                samples: &reads[6..9],
            },
            VirtualArray {
                antenna: 2,
                index: 0,
                samples: &reads[0..3],
            },
        ];
        let r = runs(&arrays);
        let lens: Vec<usize> = r.iter().map(Vec::len).collect();
        assert_eq!(lens, [4, 3, 3]);
        assert_eq!(r[1][0].time_us, 6);
        assert_eq!(median(&mut [3.0, 1.0, 2.0, 10.0]), Some(2.5));
    }
}
