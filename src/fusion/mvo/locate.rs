//! RF-MVO for one tag, end to end (thesis Sec. 4.3-4.5, Algorithm 1): virtual arrays in, the
//! tag's position, scale and HDOP out.
//!
//! 1. **Groups.** Eq. 4.12 shares one γ between the M antennas' arrays over the same stretch
//!    of path. The antenna with the most arrays is the reference; each of its arrays is
//!    grouped with, for every other antenna, the array whose middle read is nearest in time
//!    (and whose time span overlaps). A group's local frame has its origin at the camera
//!    position of the reference array's first read.
//! 2. **Initialisation** (Sec. 4.4 step 1, Algorithm 1 line 1), every group: the pairs
//!    (Eq. 4.4-4.6), the scale range (Eq. 4.7-4.9), the coarse spectrum search over
//!    (α, β, γ) (Eq. 4.10-4.12) and the DOA refinement at that γ (Eq. 4.20), stored per array
//!    so that every array's neighbours have a DOA for the averaging.
//! 3. **Algorithm 1**, every group: averaged DOAs per element (Eq. 4.13-4.14), lines and their
//!    intersection (Eq. 4.15-4.18, 4.21), then the damped Gauss-Newton step on Eq. 4.22 with
//!    ρ¹, ×10 on a rejected step and ÷10 on an accepted one. After an accepted step the DOAs
//!    are refined again at the new γ (Eq. 4.20) and the intersection recomputed, as Sec. 4.4
//!    says ("we repeat the optimization from step 2 until it converges"), once γ has moved by
//!    [`REFINE_AGAIN_RELATIVE_SCALE`] since the last refinement (less leaves the 1° DOAs
//!    where they were). The pseudo-code's lines 23-28 would undo an accepted step and restart
//!    from the intersection every time; we keep whichever of the two, the optimiser's point or the new intersection, has the
//!    lower Eq. 4.22 cost, so e never grows. Stop: e ≤ ξ, an accepted step gaining less than
//!    ξ, or 𝕃 loops. Antenna positions that nearly lie in one plane (two antenna tracks along
//!    a gently curving path) leave a second minimum near the mirror image of the tag across
//!    that plane, behind the antennas, and the DOA lines sometimes start the descent in it;
//!    an answer behind the antennas (against the boresight) is moved to its mirror image and
//!    descended again, and a group still behind them is skipped
//!    ([`MvoError::BehindAntennas`]): the antennas cannot read a tag there.
//! 4. **Selection** (Sec. 4.5): each group's HDOP (Eq. 4.24-4.31); the tag's estimate is the
//!    group with the lowest, taken to the global frame by Eq. 4.19. The thesis' global origin
//!    is "the initial reference antenna position when the cart starts moving"; here it is the
//!    VO frame's origin, which every tag of a run shares ([`TagEstimate::position_m`]).
//!
//! A group that fails (too few pairs, an empty scale range, parallel lines, a singular HDOP,
//! …) is skipped and its reason kept; the tag fails only when every group does.

use std::collections::BTreeMap;

use nalgebra::{Point3, Unit, Vector3};

use super::array::{check_reads, VirtualArray};
use super::doa::{average_doas_eq_4_13, SearchFrame};
use super::error::MvoError;
use super::geometry::{fit_plane, in_front, resolve_family, Geometry};
use super::global::global_origins_eq_4_19;
use super::hdop::hdop_eq_4_31;
use super::lines::{intersect_lines_eq_4_21, Line};
use super::optimize::{minimise, try_step, Descent, JointProblem, MAX_DAMPING, MIN_DAMPING};
use super::phase::{phase_differences, PhaseDifference};
use super::scale::{scale_grid, scale_range};
use super::settings::{MvoSettings, Selection};
use super::spectrum::{
    coarse_grid, refine_eq_4_20, search_eq_4_12, Directions, RefinementPatch, SpectrumArray,
};
use super::track::{locate_known_path, refine_over_track};

/// Relative change of γ after which Algorithm 1 refines the DOAs (Eq. 4.20) and intersects
/// the lines again.
pub const REFINE_AGAIN_RELATIVE_SCALE: f64 = 0.01;

/// One array group's estimate, in its local frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ArrayEstimate {
    /// The reference antenna's array index (k − 1 of the thesis).
    pub array_index: usize,
    /// (antenna port, array index) of every array in the group, the reference first.
    pub members: Vec<(u16, usize)>,
    /// X_C,ref: the local frame's origin, VO units.
    pub reference_camera: Vector3<f64>,
    /// X*_T, metres, relative to the origin (VO axes).
    pub local_position_m: Point3<f64>,
    /// γ*.
    pub scale: f64,
    /// Eq. 4.31.
    pub hdop: f64,
    /// √(e²/𝕅) at the answer, metres.
    pub residual_rms_m: f64,
    /// Eq. 4.12's mean peak power at the initial γ, in [−1, 1].
    pub spectrum_power: f64,
    /// Algorithm 1 loops run.
    pub iterations: u32,
    /// Whether the positions determine the tag, in the local frame.
    pub geometry: Geometry,
}

/// Every group's outcome for one tag.
#[derive(Debug, Clone, PartialEq)]
pub struct ArrayEstimates {
    /// The groups that gave an estimate, in reference array order.
    pub estimates: Vec<ArrayEstimate>,
    /// Eq. 4.19: each estimate's local origin relative to the first estimate's, metres (the
    /// first is zero).
    pub origins_m: Vec<Vector3<f64>>,
    /// Where the first estimate's origin lies from the VO frame's origin, metres: its
    /// reference camera position times its γ (the path before the tag's first array group,
    /// scaled by that group's γ).
    pub anchor_m: Vector3<f64>,
    /// (reference array index, reason) of every group skipped.
    pub skipped: Vec<(usize, MvoError)>,
}

/// One tag's answer (Sec. 4.5).
#[derive(Debug, Clone, PartialEq)]
pub struct TagEstimate {
    /// X̂*_T (Eq. 4.19): metres along the VO axes from the VO frame's origin (the camera at
    /// X_C = 0), so that every tag of a run is in one frame: the groups chained by Eq. 4.19
    /// from the tag's first group with an estimate, the path before it scaled by that group's
    /// γ ([`ArrayEstimates::anchor_m`]). A caller holding Eq. 4.19's chain over the whole path
    /// re-anchors with `local_position_m` and `reference_camera`.
    pub position_m: Point3<f64>,
    /// Eq. 4.31 of the chosen group, the lowest ([`Selection::WholeTrack`]: of every read's
    /// position).
    pub hdop: f64,
    /// γ* of the chosen group.
    pub scale: f64,
    /// The chosen group's reference array index ([`Selection::WholeTrack`]: the first group's,
    /// whose frame the track was solved in).
    pub array_index: usize,
    /// Groups with an estimate.
    pub arrays: usize,
    /// The chosen group's family of equally good positions, in the global frame.
    pub geometry: Geometry,
    /// The chosen group's residual, metres.
    pub residual_rms_m: f64,
    /// X*_T in the chosen group's frame and that frame's origin X_C,ref (VO units), for a caller
    /// that chains Eq. 4.19 over the whole path itself.
    pub local_position_m: Point3<f64>,
    /// See `local_position_m`.
    pub reference_camera: Vector3<f64>,
    /// Groups skipped, by [`MvoError::kind`].
    pub skipped: BTreeMap<&'static str, usize>,
    /// How the answer was made.
    pub method: Selection,
}

/// One antenna's arrays, prepared.
struct AntennaArrays<'a> {
    port: u16,
    arrays: Vec<Prepared<'a>>,
    /// DOA per array position (Eq. 4.12 / 4.20), filled by the initialisation.
    doas: Vec<Option<Unit<Vector3<f64>>>>,
}

struct Prepared<'a> {
    array: &'a VirtualArray<'a>,
    pairs: Vec<PhaseDifference>,
    spectrum: SpectrumArray,
    first_us: i64,
    last_us: i64,
}

/// Where an array of a group lives: (antenna position in the list, array position).
type Member = (usize, usize);

/// A group after the initialisation.
struct Started {
    members: Vec<Member>,
    gamma: f64,
    power: f64,
}

/// RF-MVO with its grids built once for a set of settings.
#[derive(Debug, Clone)]
pub struct Locator {
    settings: MvoSettings,
    frame: SearchFrame,
    coarse: Directions,
    patch: RefinementPatch,
}

impl Locator {
    /// Checks the settings and builds the search grids.
    ///
    /// # Errors
    /// [`MvoError::InvalidSettings`].
    pub fn new(settings: &MvoSettings) -> Result<Self, MvoError> {
        settings.validate()?;
        let frame = SearchFrame::from_boresight(&settings.boresight);
        Ok(Self {
            coarse: coarse_grid(&frame, settings.doa_step_deg),
            patch: RefinementPatch::new(settings.refine_step_deg, settings.refine_window_deg),
            frame,
            settings: settings.clone(),
        })
    }

    /// The settings.
    pub fn settings(&self) -> &MvoSettings {
        &self.settings
    }

    /// Algorithm 1's ρ¹, 𝕃, ξ and whether γ is known.
    pub fn descent(&self) -> Descent {
        Descent {
            initial_damping: self.settings.initial_damping,
            max_loops: self.settings.max_iterations,
            threshold_m: self.settings.stop_threshold_m,
            fixed_scale: self.settings.known_scale.is_some(),
        }
    }

    /// Sec. 4.5: the estimate of the group with the lowest HDOP; or, with
    /// [`Selection::WholeTrack`], [`refine_over_track`] from the groups' estimates (the
    /// lowest-HDOP answer when that fails).
    ///
    /// # Errors
    /// As [`Self::estimate_arrays`].
    pub fn locate_tag(&self, arrays: &[VirtualArray<'_>]) -> Result<TagEstimate, MvoError> {
        if self.settings.selection == Selection::WholeTrack && self.settings.known_scale.is_some() {
            // A metric path: the whole track from a grid start ([`locate_known_path`]); Sec.
            // 4.4's initialisation only when that fails.
            if let Ok(t) = locate_known_path(arrays, &self.settings) {
                return Ok(t);
            }
        }
        let all = self.estimate_arrays(arrays)?;
        let lowest = self.lowest_hdop(&all)?;
        if self.settings.selection == Selection::WholeTrack {
            if let Ok(t) = refine_over_track(arrays, &all, &self.settings) {
                return Ok(TagEstimate {
                    skipped: lowest.skipped,
                    ..t
                });
            }
        }
        Ok(lowest)
    }

    /// Sec. 4.5 over groups already estimated: the lowest HDOP, in the global frame.
    ///
    /// # Errors
    /// [`MvoError::NoEstimate`] when `all` holds none, [`MvoError::Diverged`].
    pub fn lowest_hdop(&self, all: &ArrayEstimates) -> Result<TagEstimate, MvoError> {
        let mut skipped = BTreeMap::new();
        for (_, e) in &all.skipped {
            *skipped.entry(e.kind()).or_insert(0) += 1;
        }
        let best = all
            .estimates
            .iter()
            .zip(&all.origins_m)
            .min_by(|(a, _), (b, _)| a.hdop.total_cmp(&b.hdop));
        let Some((e, origin)) = best else {
            return Err(no_estimate(all.skipped.clone()));
        };
        let shift = origin + all.anchor_m;
        let position_m = e.local_position_m + shift;
        if !position_m.iter().all(|v| v.is_finite()) {
            return Err(MvoError::Diverged { what: "position" });
        }
        Ok(TagEstimate {
            position_m,
            hdop: e.hdop,
            scale: e.scale,
            array_index: e.array_index,
            arrays: all.estimates.len(),
            geometry: e.geometry.shifted(&shift),
            residual_rms_m: e.residual_rms_m,
            local_position_m: e.local_position_m,
            reference_camera: e.reference_camera,
            skipped,
            method: Selection::LowestHdop,
        })
    }

    /// Steps 1-4 of the module doc for every group; the groups that fail are listed with
    /// their reasons.
    ///
    /// # Errors
    /// Input errors that concern every group: [`MvoError::NoArrays`],
    /// [`MvoError::ArrayLength`], [`MvoError::DuplicateArray`], [`MvoError::TooFewAntennas`]
    /// and [`check_reads`]'s; [`MvoError::NoEstimate`] when no group gives one.
    pub fn estimate_arrays(&self, arrays: &[VirtualArray<'_>]) -> Result<ArrayEstimates, MvoError> {
        let mut antennas = self.prepare(arrays)?;
        let groups = self.groups(&antennas);
        let mut skipped = Vec::new();
        let mut started = Vec::new();
        let mut scratch = Vec::new();
        for (ref_index, members) in groups {
            match self.initialise(&mut antennas, members, &mut scratch) {
                Ok(s) => started.push((ref_index, s)),
                Err(e) => skipped.push((ref_index, e)),
            }
        }
        let mut estimates = Vec::new();
        for (ref_index, s) in started {
            match self.algorithm_1(&mut antennas, &s, &mut scratch) {
                Ok(e) => estimates.push(e),
                Err(e) => skipped.push((ref_index, e)),
            }
        }
        skipped.sort_by_key(|(i, _)| *i);
        if estimates.is_empty() {
            return Err(no_estimate(skipped));
        }
        let cameras: Vec<_> = estimates.iter().map(|e| e.reference_camera).collect();
        let scales: Vec<_> = estimates.iter().map(|e| e.scale).collect();
        let origins_m = global_origins_eq_4_19(&cameras, &scales)?;
        let anchor_m = estimates[0].reference_camera * estimates[0].scale;
        Ok(ArrayEstimates {
            estimates,
            origins_m,
            anchor_m,
            skipped,
        })
    }

    fn prepare<'a>(
        &self,
        arrays: &'a [VirtualArray<'a>],
    ) -> Result<Vec<AntennaArrays<'a>>, MvoError> {
        if arrays.is_empty() {
            return Err(MvoError::NoArrays);
        }
        let l = self.settings.array_len;
        let modulus = self.settings.phase_modulus;
        let mut by_port: BTreeMap<u16, Vec<&'a VirtualArray<'a>>> = BTreeMap::new();
        for a in arrays {
            if a.samples.len() != l {
                return Err(MvoError::ArrayLength {
                    antenna: a.antenna,
                    len: a.samples.len(),
                    expected: l,
                });
            }
            check_reads(a.antenna, a.samples)?;
            by_port.entry(a.antenna).or_default().push(a);
        }
        if by_port.len() < self.settings.min_antennas {
            return Err(MvoError::TooFewAntennas {
                found: by_port.len(),
                needed: self.settings.min_antennas,
            });
        }
        let mut out = Vec::with_capacity(by_port.len());
        for (port, mut list) in by_port {
            list.sort_by_key(|a| a.index);
            if let Some(w) = list.windows(2).find(|w| w[0].index == w[1].index) {
                return Err(MvoError::DuplicateArray {
                    antenna: port,
                    index: w[0].index,
                });
            }
            let prepared: Vec<Prepared<'a>> = list
                .into_iter()
                .map(|array| {
                    let pairs = phase_differences(array.samples, modulus);
                    let spectrum = SpectrumArray::new(array.samples, &pairs, modulus);
                    Prepared {
                        array,
                        pairs,
                        spectrum,
                        first_us: array.samples.first().map_or(0, |s| s.time_us),
                        last_us: array.samples.last().map_or(0, |s| s.time_us),
                    }
                })
                .collect();
            out.push(AntennaArrays {
                port,
                doas: vec![None; prepared.len()],
                arrays: prepared,
            });
        }
        Ok(out)
    }

    /// Step 1: (reference array index, members), the reference array first.
    fn groups(&self, antennas: &[AntennaArrays<'_>]) -> Vec<(usize, Vec<Member>)> {
        let Some(reference) = (0..antennas.len()).max_by_key(|i| {
            (
                antennas[*i].arrays.len(),
                std::cmp::Reverse(antennas[*i].port),
            )
        }) else {
            return Vec::new();
        };
        let mut groups = Vec::with_capacity(antennas[reference].arrays.len());
        for (ri, r) in antennas[reference].arrays.iter().enumerate() {
            let mid = r.array.mid_time_us();
            let mut members = vec![(reference, ri)];
            for (ai, other) in antennas.iter().enumerate() {
                if ai == reference {
                    continue;
                }
                let pick = other
                    .arrays
                    .iter()
                    .enumerate()
                    .filter(|(_, o)| o.first_us <= r.last_us && o.last_us >= r.first_us)
                    .min_by_key(|(_, o)| (o.array.mid_time_us() - mid).unsigned_abs());
                if let Some((oi, _)) = pick {
                    members.push((ai, oi));
                }
            }
            groups.push((r.array.index, members));
        }
        groups
    }

    /// Step 2 for one group.
    fn initialise(
        &self,
        antennas: &mut [AntennaArrays<'_>],
        members: Vec<Member>,
        scratch: &mut Vec<f32>,
    ) -> Result<Started, MvoError> {
        let s = &self.settings;
        if members.len() < s.min_antennas {
            return Err(MvoError::TooFewAntennas {
                found: members.len(),
                needed: s.min_antennas,
            });
        }
        let need = s.min_pairs();
        for (ai, pi) in &members {
            let p = &antennas[*ai].arrays[*pi];
            if p.pairs.len() < need || p.spectrum.len() < need {
                return Err(MvoError::TooFewPairs {
                    antenna: antennas[*ai].port,
                    usable: p.pairs.len(),
                    needed: need,
                });
            }
        }
        let gammas = match s.known_scale {
            Some(g) => vec![g],
            None => {
                let inputs: Vec<_> = members
                    .iter()
                    .map(|(ai, pi)| {
                        let p = &antennas[*ai].arrays[*pi];
                        (p.array.samples, p.pairs.as_slice())
                    })
                    .collect();
                let range = scale_range(
                    &inputs,
                    s.scale_bound_margin_rad,
                    s.max_step_m,
                    s.scale_min,
                    s.scale_max,
                )?;
                scale_grid(range, s.scale_step)?
            }
        };
        let spectra: Vec<&SpectrumArray> = members
            .iter()
            .map(|(ai, pi)| &antennas[*ai].arrays[*pi].spectrum)
            .collect();
        let peak = search_eq_4_12(&spectra, &self.coarse, &gammas, scratch).ok_or(
            MvoError::TooFewPairs {
                antenna: antennas[members[0].0].port,
                usable: 0,
                needed: need,
            },
        )?;
        let mut refined = Vec::with_capacity(members.len());
        for ((ai, pi), u) in members.iter().zip(&peak.directions) {
            let p = &antennas[*ai].arrays[*pi];
            let (r, _) = refine_eq_4_20(
                &p.spectrum,
                u,
                peak.scale,
                &self.patch,
                &self.frame,
                scratch,
            )
            .unwrap_or((*u, 0.0));
            refined.push(r);
        }
        for ((ai, pi), r) in members.iter().zip(refined) {
            let slot = &mut antennas[*ai].doas[*pi];
            if slot.is_none() {
                *slot = Some(r);
            }
        }
        Ok(Started {
            members,
            gamma: peak.scale,
            power: peak.mean_power,
        })
    }

    /// Eq. 4.13-4.14 for the L elements of the array at position `pi` of `a`: each element's
    /// DOA averaged over the arrays containing it ([`average_doas_eq_4_13`] over the arrays
    /// `index − L + 1 ..= index + L − 1`, the only ones that can).
    fn averaged_doas(&self, a: &AntennaArrays<'_>, pi: usize) -> Vec<Option<Unit<Vector3<f64>>>> {
        let l = self.settings.array_len;
        let index = a.arrays[pi].array.index;
        let lo = index.saturating_sub(l - 1);
        let hi = index + l - 1;
        let mut per_array = vec![None; hi - lo + 1];
        let first = a.arrays.partition_point(|p| p.array.index < lo);
        for (p, doa) in a.arrays[first..].iter().zip(&a.doas[first..]) {
            if p.array.index > hi {
                break;
            }
            per_array[p.array.index - lo] = *doa;
        }
        let elements = average_doas_eq_4_13(&per_array, l);
        elements.into_iter().skip(index - lo).take(l).collect()
    }

    /// Eq. 4.15-4.18: one line per element of the group's arrays, at scale γ.
    fn lines(
        &self,
        antennas: &[AntennaArrays<'_>],
        members: &[Member],
        origin: &Vector3<f64>,
        gamma: f64,
    ) -> Vec<Line> {
        let mut lines = Vec::with_capacity(members.len() * self.settings.array_len);
        for (ai, pi) in members {
            let a = &antennas[*ai];
            let doas = self.averaged_doas(a, *pi);
            for (s, doa) in a.arrays[*pi].array.samples.iter().zip(doas) {
                if let Some(direction) = doa {
                    lines.push(Line {
                        point: Point3::from((s.camera - origin) * gamma + s.offset_m),
                        direction,
                    });
                }
            }
        }
        lines
    }

    /// Eq. 4.20 for every array of the group at γ, around its stored DOA.
    fn refine(
        &self,
        antennas: &mut [AntennaArrays<'_>],
        members: &[Member],
        gamma: f64,
        scratch: &mut Vec<f32>,
    ) {
        for (ai, pi) in members {
            let a = &mut antennas[*ai];
            let Some(centre) = a.doas[*pi] else {
                continue;
            };
            if let Some((u, _)) = refine_eq_4_20(
                &a.arrays[*pi].spectrum,
                &centre,
                gamma,
                &self.patch,
                &self.frame,
                scratch,
            ) {
                a.doas[*pi] = Some(u);
            }
        }
    }

    /// Step 3 and the group's HDOP.
    fn algorithm_1(
        &self,
        antennas: &mut [AntennaArrays<'_>],
        g: &Started,
        scratch: &mut Vec<f32>,
    ) -> Result<ArrayEstimate, MvoError> {
        let s = &self.settings;
        let (rai, rpi) = g.members[0];
        let reference = &antennas[rai].arrays[rpi];
        let origin = reference.array.samples[0].camera;
        let array_index = reference.array.index;
        let inputs: Vec<_> = g
            .members
            .iter()
            .map(|(ai, pi)| {
                let p = &antennas[*ai].arrays[*pi];
                (p.array.samples, p.pairs.as_slice())
            })
            .collect();
        let problem = JointProblem::new(&inputs, &origin);
        let fixed = s.known_scale.is_some();
        let xi = s.stop_threshold_m;

        let mut gamma = g.gamma;
        let mut x: Option<Point3<f64>> = None;
        let mut e2 = f64::INFINITY;
        let mut rho = s.initial_damping;
        let mut relinearize = true;
        let mut gamma_refined = gamma;
        let mut iterations = 0;
        for l in 0..s.max_iterations {
            iterations = l + 1;
            // Steps 2-3 again only once γ has moved enough to move a DOA: cos θ ∝ 1/γ, so a
            // 1 % change of γ turns a 60° DOA by ~0.3°, a third of Δα_opt.
            let moved =
                (gamma - gamma_refined).abs() >= REFINE_AGAIN_RELATIVE_SCALE * gamma_refined;
            if relinearize && (l == 0 || moved) {
                if l > 0 {
                    self.refine(antennas, &g.members, gamma, scratch);
                    gamma_refined = gamma;
                }
                let lines = self.lines(antennas, &g.members, &origin, gamma);
                match (intersect_lines_eq_4_21(&lines), x) {
                    (Ok(p), None) => {
                        x = Some(p);
                        e2 = problem.cost_eq_4_22(&p, gamma)?;
                    }
                    (Ok(p), Some(_)) => {
                        if let Ok(c) = problem.cost_eq_4_22(&p, gamma) {
                            if c < e2 {
                                x = Some(p);
                                e2 = c;
                            }
                        }
                    }
                    (Err(e), None) => return Err(e),
                    (Err(_), Some(_)) => {}
                }
            }
            let Some(current) = x else {
                return Err(MvoError::TooFewLines { lines: 0 });
            };
            if let Some((x1, g1, c)) = try_step(&problem, &current, gamma, rho, fixed, e2) {
                let gain = e2.sqrt() - c.sqrt();
                x = Some(x1);
                gamma = g1;
                e2 = c;
                rho = (rho / 10.0).max(MIN_DAMPING);
                relinearize = true;
                if c.sqrt() <= xi || gain <= xi {
                    break;
                }
            } else {
                rho *= 10.0;
                relinearize = false;
                if rho > MAX_DAMPING {
                    break;
                }
            }
        }
        let mut x = x.ok_or(MvoError::TooFewLines { lines: 0 })?;
        if !(gamma.is_finite() && gamma > 0.0) {
            return Err(MvoError::Diverged { what: "scale" });
        }
        let positions = |gamma: f64| -> Vec<Point3<f64>> {
            g.members
                .iter()
                .flat_map(|(ai, pi)| antennas[*ai].arrays[*pi].array.samples.iter())
                .map(|p| Point3::from((p.camera - origin) * gamma + p.offset_m))
                .collect()
        };
        let mut at = positions(gamma);
        if !in_front(&at, &x, &s.boresight) {
            // The near-mirror minimum behind the antennas (module doc): start again from the
            // mirror image across the antennas' plane.
            let (c, n) = fit_plane(&at).ok_or(MvoError::BehindAntennas)?;
            let mirrored = x - n.into_inner() * (2.0 * (x - c).dot(&n));
            let (x2, g2, _, more) = minimise(&problem, mirrored, gamma, &self.descent())?;
            iterations += more;
            let at2 = positions(g2);
            if !in_front(&at2, &x2, &s.boresight) {
                return Err(MvoError::BehindAntennas);
            }
            (x, gamma, at) = (x2, g2, at2);
        }
        let positions = at;
        let (geometry, x) = resolve_family(&positions, &x, &s.boresight, s.degenerate_extent_m);
        let hdop = hdop_eq_4_31(&positions, &x, &s.up)?;
        let e2 = problem.cost_eq_4_22(&x, gamma)?;
        let residual_rms_m = (e2 / problem.len().max(1) as f64).sqrt();
        if !(x.iter().all(|v| v.is_finite()) && residual_rms_m.is_finite()) {
            return Err(MvoError::Diverged { what: "position" });
        }
        Ok(ArrayEstimate {
            array_index,
            members: g
                .members
                .iter()
                .map(|(ai, pi)| (antennas[*ai].port, antennas[*ai].arrays[*pi].array.index))
                .collect(),
            reference_camera: origin,
            local_position_m: x,
            scale: gamma,
            hdop,
            residual_rms_m,
            spectrum_power: g.power,
            iterations,
            geometry,
        })
    }
}

fn no_estimate(skipped: Vec<(usize, MvoError)>) -> MvoError {
    let arrays = skipped.len();
    let mut counts: BTreeMap<&'static str, (usize, usize)> = BTreeMap::new();
    for (i, (_, e)) in skipped.iter().enumerate() {
        counts.entry(e.kind()).or_insert((0, i)).0 += 1;
    }
    let reason = counts
        .values()
        .max_by_key(|(n, first)| (*n, std::cmp::Reverse(*first)))
        .and_then(|(_, i)| skipped.get(*i))
        .map_or(MvoError::NoArrays, |(_, e)| e.clone());
    MvoError::NoEstimate {
        arrays,
        reason: Box::new(reason),
    }
}

/// [`Locator::locate_tag`] with grids built for this call.
///
/// # Errors
/// As [`Locator::new`] and [`Locator::locate_tag`].
pub fn locate_tag(
    arrays: &[VirtualArray<'_>],
    settings: &MvoSettings,
) -> Result<TagEstimate, MvoError> {
    Locator::new(settings)?.locate_tag(arrays)
}
