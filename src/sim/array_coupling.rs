//! The world's two-tag mutual coupling, from its own NEC2 run of the pair (issue 14, item 5):
//! never from the thesis' Eq. 5.1–5.7 (the estimator's model) nor from the estimator's
//! pattern files, so that the estimator meets a gap between its model and the world.
//!
//! **The physics.** A tag's modulated backscatter is what changes when its chip switches
//! between the absorbing state `z_A` and the reflecting state `z_B`. For a linear antenna seen
//! from its port (here: the pair with the other tag terminated in its chip, a one-port by
//! Thévenin), with `Z` the impedance at the port and `F(û)` the far field per ampere at the
//! port, reciprocity gives the received open-circuit voltage `V ∝ F(û)·ê` and the load current
//! `V/(Z + z)`; the field the current re-radiates is `∝ F(û)·(current)`, and the structural
//! part (the same for both states) cancels in the difference:
//!
//! `Δ(û) ∝ (F(û)·ê)² · [1/(Z + z_B) − 1/(Z + z_A)]`, `F = E·Z` for `E` the field per volt
//! at the feed (what NEC2 prints for a 1 V source).
//!
//! The same for the tag alone gives `Δ₀`. The simulator's channel of an array tag is its
//! channel alone (the analytic dipole of [`super::channel`]) times `Δ/Δ₀`, the coupling
//! factor, evaluated toward the antenna with the antenna's polarisation. `z_A − z_B` cancels
//! in the ratio; what remains is
//! `Δ/Δ₀ = (F·ê)²/((Z + z_A)(Z + z_B)) · ((Z₀ + z_A)(Z₀ + z_B))/(F₀·ê)²`.
//!
//! **The world's tags** are not the estimator's nominal tag: each of the two gets its own
//! length and width (uniform within ±5 %, the manufacturing spread; assumed uniform) and
//! its own chip impedance (the conjugate match of the *nominal* tag alone, resistance and
//! reactance each within ±10 %, assumed: chip datasheets give typical values only), and the arms
//! are cut finer than the estimator's ([`WORLD_MAX_SEGMENT_M`]). The chip's reflecting state is
//! a short (`z_B = 0`, thesis Sec. 5.5.2's example). Not modelled: the cardboard face behind the
//! tags (NEC2 models wires, not dielectric slabs), placement error of the spacing, and the
//! coupling factor's variation between the direct path and multipath rays (every ray of a tag
//! uses the direct path's factor).
//!
//! **Conventions.** NEC2 writes time as `e^{jωt}` (a field `∝ e^{−jkr}`); the simulator's
//! channels are `e^{+jkd}` ([`super::channel::one_way_link`]), the conjugate convention. The
//! factor is formed in NEC's convention and conjugated. Each tag's pattern in the pair is
//! referred to its own centre (NEC refers it to the array centre: `e^{+jk û·r_i}` removed at
//! the grid points, before interpolation), since the channel alone already carries the path to
//! the tag's own place.

use nalgebra::Vector3;
use num_complex::Complex64;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::antenna::deck::{AngleSteps, Deck, Run};
use crate::antenna::geometry::{wavelength_m, ChipImpedance, MeanderDipole, Structure};
use crate::antenna::pattern::{self, ElementPattern, PatternError, PatternGrid, PatternSpec};
use crate::antenna::run::Nec2c;

/// The world's arms are cut into segments of at most this, m: finer than the estimator's
/// nominal tag ([`MeanderDipole::e51_like`]'s 1.5 mm; docs/BENCHMARKS.md measured 1–2 mm to
/// agree within 4 % in reactance).
pub const WORLD_MAX_SEGMENT_M: f64 = 0.001;

/// Manufacturing spread of a tag's outline (each of length and width), relative: the issue's
/// "dimensions ±5 %".
pub const DIMENSION_SPREAD: f64 = 0.05;

/// Spread of the chip's resistance and reactance, relative (assumed).
pub const CHIP_SPREAD: f64 = 0.10;

/// Grid of the world's patterns: every direction, 5° apart (azimuth 0–360° inclusive, so
/// that interpolation needs no wrap; elevation −90–90°).
pub fn world_grid() -> PatternGrid {
    PatternGrid {
        azimuth: AngleSteps {
            start_deg: 0.0,
            step_deg: 5.0,
            count: 73,
        },
        elevation: AngleSteps {
            start_deg: -90.0,
            step_deg: 5.0,
            count: 37,
        },
    }
}

/// One array's two tags as built: each tag's antenna with its own chip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldPair {
    /// Tag 1 (at −D/2 on the array's x) and tag 2 (at +D/2, mirrored, as the thesis' "two
    /// mirror-symmetric tag elements", Sec. 5.4). Each chip is [`ChipImpedance::Ohms`].
    pub tags: [MeanderDipole; 2],
    /// Each tag's chip impedance in its absorbing state, Ω (the `Ohms` of `tags`).
    pub chips: [Complex64; 2],
    /// Centre-to-centre spacing D, m.
    pub spacing_m: f64,
    /// The one frequency the coupling is computed at, Hz.
    pub frequency_hz: f64,
}

/// Complex far field as a Cartesian vector (array frame), per volt at the feed.
type Field = [Complex64; 3];

/// One tag's terms: its pattern alone and in the pair, both referred to its own centre.
#[derive(Debug, Clone, PartialEq)]
struct TagTerms {
    alone: Vec<Vec<Field>>,
    in_pair: Vec<Vec<Field>>,
    /// `Z²/((Z + z_A)(Z + z_B))` alone and in the pair.
    alone_port: Complex64,
    pair_port: Complex64,
    /// The largest field component alone (for the null test).
    alone_max: f64,
}

/// The coupling factors of one array, ready to evaluate in any direction.
#[derive(Debug, Clone, PartialEq)]
pub struct ArrayCoupling {
    grid: PatternGrid,
    tags: [TagTerms; 2],
}

/// The world's pair for a nominal tag at `frequency_hz`: each tag's outline and chip drawn
/// with [`DIMENSION_SPREAD`] and [`CHIP_SPREAD`] from `seed`, the chips around the conjugate
/// match of the nominal tag alone (computed with `nec`).
///
/// # Errors
/// NEC2 missing or failing; a geometry the spread makes invalid.
pub fn world_pair(
    nominal: &MeanderDipole,
    spacing_m: f64,
    frequency_hz: f64,
    seed: u64,
    nec: &Nec2c,
) -> Result<WorldPair, PatternError> {
    let z_nominal = alone_impedance(nominal, frequency_hz, nec)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut draw = |spread: f64| 1.0 + rng.gen_range(-spread..=spread);
    let mut tag = || {
        let mut t = *nominal;
        t.length_m *= draw(DIMENSION_SPREAD);
        t.width_m *= draw(DIMENSION_SPREAD);
        t.max_segment_m = WORLD_MAX_SEGMENT_M;
        let chip = Complex64::new(
            z_nominal.re * draw(CHIP_SPREAD),
            -z_nominal.im * draw(CHIP_SPREAD),
        );
        t.chip = ChipImpedance::Ohms {
            resistance_ohm: chip.re,
            reactance_ohm: chip.im,
        };
        (t, chip)
    };
    let ((t1, c1), (t2, c2)) = (tag(), tag());
    let (tags, chips) = ([t1, t2], [c1, c2]);
    Ok(WorldPair {
        tags,
        chips,
        spacing_m,
        frequency_hz,
    })
}

fn spec_for(frequency_hz: f64, grid: PatternGrid) -> PatternSpec {
    PatternSpec {
        geometry: pattern::Geometry::Single {
            antenna: crate::antenna::geometry::TagModel::MeanderDipole(MeanderDipole::e51_like()),
        },
        frequency_hz,
        grid,
    }
}

/// A tag's input impedance alone in free space (one direction of pattern: the deck needs one).
fn alone_impedance(
    tag: &MeanderDipole,
    frequency_hz: f64,
    nec: &Nec2c,
) -> Result<Complex64, PatternError> {
    let grid = PatternGrid {
        azimuth: AngleSteps::single(0.0),
        elevation: AngleSteps::single(0.0),
    };
    let s = tag.structure()?;
    let out = pattern::solve(
        &pattern::isolated_deck(&s, &spec_for(frequency_hz, grid)),
        nec,
        1,
    )?;
    Ok(out.solutions[0].inputs[0].impedance)
}

/// Unit vectors θ̂, φ̂ at grid direction (azimuth α, elevation β), degrees (NEC's θ = 90° − β).
fn spherical_basis(azimuth_deg: f64, elevation_deg: f64) -> (Vector3<f64>, Vector3<f64>) {
    let (th, ph) = (
        (90.0 - elevation_deg).to_radians(),
        azimuth_deg.to_radians(),
    );
    (
        Vector3::new(th.cos() * ph.cos(), th.cos() * ph.sin(), -th.sin()),
        Vector3::new(-ph.sin(), ph.cos(), 0.0),
    )
}

fn direction(azimuth_deg: f64, elevation_deg: f64) -> Vector3<f64> {
    let (a, b) = (azimuth_deg.to_radians(), elevation_deg.to_radians());
    Vector3::new(b.cos() * a.cos(), b.cos() * a.sin(), b.sin())
}

/// The element's field at every grid direction as a Cartesian vector, its phase moved from
/// the origin to `centre` (NEC convention: `× e^{−jk û·r}`).
fn cartesian(e: &ElementPattern, grid: &PatternGrid, k: f64, centre: [f64; 3]) -> Vec<Vec<Field>> {
    let r = Vector3::from(centre);
    (0..grid.azimuth.count)
        .map(|ia| {
            (0..grid.elevation.count)
                .map(|ie| {
                    let (az, el) = (grid.azimuth.at(ia), grid.elevation.at(ie));
                    let (t, p) = spherical_basis(az, el);
                    let shift = Complex64::from_polar(1.0, -k * direction(az, el).dot(&r));
                    let (et, ep) = (
                        e.e_theta[ia as usize][ie as usize].to_complex(),
                        e.e_phi[ia as usize][ie as usize].to_complex(),
                    );
                    [0, 1, 2].map(|c| (et * t[c] + ep * p[c]) * shift)
                })
                .collect()
        })
        .collect()
}

/// `Z²/((Z + z_A)(Z + z_B))` with `z_B = 0`: `Z/(Z + z_A)`.
fn port_term(z: Complex64, z_chip: Complex64) -> Complex64 {
    z / (z + z_chip)
}

/// Runs NEC2 for the pair: each tag alone (1 V at its feed) and each in the pair (1 V at its
/// feed, the other terminated in its own chip), over [`world_grid`].
///
/// # Errors
/// NEC2 missing or failing, or output not as asked.
pub fn compute(pair: &WorldPair, nec: &Nec2c) -> Result<ArrayCoupling, PatternError> {
    let grid = world_grid();
    let spec = spec_for(pair.frequency_hz, grid);
    let k = std::f64::consts::TAU / wavelength_m(pair.frequency_hz);
    let h = pair.spacing_m / 2.0;
    let centres = [[-h, 0.0, 0.0], [h, 0.0, 0.0]];
    let structures = [
        pair.tags[0].structure()?,
        pair.tags[1].structure()?.mirrored_x(),
    ];
    let mut alone = Vec::with_capacity(2);
    for s in &structures {
        let out = pattern::solve(&pattern::isolated_deck(s, &spec), nec, 1)?;
        alone.push(pattern::element(&out.solutions[0], 0, &grid)?);
    }
    let joined: Structure = structures[0]
        .translated(centres[0])
        .joined(&structures[1].translated(centres[1]));
    let (p1, p2) = (joined.ports[0], joined.ports[1]);
    let chips = pair.chips;
    let deck = Deck {
        comments: vec![format!(
            "tagsight simulator: the world's tag pair, spacing {} m",
            pair.spacing_m
        )],
        structure: joined,
        frequency_hz: pair.frequency_hz,
        runs: vec![
            Run {
                loads: vec![pattern::chip_load(p2, chips[1])],
                excitations: vec![pattern::source(p1, 1.0)],
                patterns: vec![grid.request()],
            },
            Run {
                loads: vec![pattern::chip_load(p1, chips[0])],
                excitations: vec![pattern::source(p2, 1.0)],
                patterns: vec![grid.request()],
            },
        ],
    };
    let out = pattern::solve(&deck, nec, 2)?;
    let in_pair = [
        pattern::element(&out.solutions[0], 0, &grid)?,
        pattern::element(&out.solutions[1], 0, &grid)?,
    ];
    let terms = |i: usize| {
        let a = cartesian(&alone[i], &grid, k, [0.0; 3]);
        let alone_max = a
            .iter()
            .flatten()
            .flatten()
            .map(|c| c.norm())
            .fold(0.0, f64::max);
        TagTerms {
            alone: a,
            in_pair: cartesian(&in_pair[i], &grid, k, centres[i]),
            alone_port: port_term(alone[i].input_impedance.into(), chips[i]),
            pair_port: port_term(in_pair[i].input_impedance.into(), chips[i]),
            alone_max,
        }
    };
    Ok(ArrayCoupling {
        grid,
        tags: [terms(0), terms(1)],
    })
}

impl ArrayCoupling {
    /// The factor that multiplies tag `i`'s channel alone (simulator convention) when its
    /// neighbour is beside it: `conj(Δ/Δ₀)` toward the unit direction `toward_antenna` (array
    /// frame), for the field `polarisation` the antenna sends (array frame, simulator
    /// convention). `None` for a bad index or direction, or where the tag alone has a null
    /// (there the channel alone is nought anyway).
    pub fn channel_factor(
        &self,
        i: usize,
        toward_antenna: &Vector3<f64>,
        polarisation: &Vector3<Complex64>,
    ) -> Option<Complex64> {
        let t = self.tags.get(i)?;
        let u = toward_antenna.try_normalize(1e-12)?;
        let az = u.y.atan2(u.x).to_degrees().rem_euclid(360.0);
        let el = u.z.clamp(-1.0, 1.0).asin().to_degrees();
        // NEC's convention is the conjugate one.
        let e = polarisation.map(|c| c.conj());
        let project = |f: &[Vec<Field>]| {
            let v = self.interpolate(f, az, el)?;
            Some(v[0] * e[0] + v[1] * e[1] + v[2] * e[2])
        };
        let (fa, fp) = (project(&t.alone)?, project(&t.in_pair)?);
        let n = fa.norm();
        if n.is_nan() || n <= 1e-6 * t.alone_max {
            return None;
        }
        let r = (fp * fp * t.pair_port) / (fa * fa * t.alone_port);
        r.is_finite().then(|| r.conj())
    }

    fn interpolate(&self, f: &[Vec<Field>], az: f64, el: f64) -> Option<Field> {
        let (ga, ge) = (self.grid.azimuth, self.grid.elevation);
        let cell = |s: AngleSteps, x: f64| {
            let u = ((x - s.start_deg) / s.step_deg).clamp(0.0, f64::from(s.count - 1));
            let i = (u.floor() as usize).min(s.count as usize - 2);
            (i, u - i as f64)
        };
        let (ia, fa) = cell(ga, az);
        let (ie, fe) = cell(ge, el);
        let at = |a: usize, e: usize| f.get(a)?.get(e).copied();
        let (p00, p01, p10, p11) = (
            at(ia, ie)?,
            at(ia, ie + 1)?,
            at(ia + 1, ie)?,
            at(ia + 1, ie + 1)?,
        );
        Some([0, 1, 2].map(|c| {
            (p00[c] * (1.0 - fe) + p01[c] * fe) * (1.0 - fa)
                + (p10[c] * (1.0 - fe) + p11[c] * fe) * fa
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::antenna::geometry::THESIS_FREQUENCY_HZ;

    fn nec() -> Option<Nec2c> {
        let n = Nec2c::default();
        match n.version() {
            Ok(_) => Some(n),
            Err(e) => {
                eprintln!("skipped: {e}");
                None
            }
        }
    }

    fn circular(prop: Vector3<f64>) -> Vector3<Complex64> {
        // Any basis perpendicular to the propagation direction.
        let x = prop
            .cross(&Vector3::z())
            .try_normalize(1e-9)
            .unwrap_or(Vector3::y());
        let y = prop.normalize().cross(&x);
        (x.map(Complex64::from) + y.map(|c| Complex64::new(0.0, c))) / Complex64::from(2f64.sqrt())
    }

    #[test]
    fn tags_far_apart_do_not_couple_and_close_ones_do() {
        let Some(nec) = nec() else { return };
        let f = THESIS_FREQUENCY_HZ;
        let mut factors = Vec::new();
        for spacing in [1.5, 0.04] {
            let pair = world_pair(&MeanderDipole::e51_like(), spacing, f, 7, &nec).unwrap();
            let c = compute(&pair, &nec).unwrap();
            let mut at = Vec::new();
            for (az, el) in [
                (90.0, 0.0),
                (45.0, 30.0),
                (270.0, -20.0),
                (0.0, 10.0),
                (180.0, 60.0),
            ] {
                let u = direction(az, el);
                let f1 = c.channel_factor(0, &u, &circular(-u)).unwrap();
                let f2 = c.channel_factor(1, &u, &circular(-u)).unwrap();
                at.push((f1, f2));
            }
            factors.push(at);
        }
        // 1.5 m apart (4.6 λ): within a few per cent of 1 in every direction. This also
        // checks the sign of the phase moved from the array centre to each tag (wrong, it
        // would be off by up to 2k·0.75 m).
        for (f1, f2) in &factors[0] {
            assert!((f1 - 1.0).norm() < 0.1, "{f1}");
            assert!((f2 - 1.0).norm() < 0.1, "{f2}");
        }
        // 4 cm apart: the coupling moves each tag's channel by tens of per cent, and not the
        // same in every direction.
        let moved = factors[1]
            .iter()
            .map(|(f1, _)| (f1 - 1.0).norm())
            .fold(0.0, f64::max);
        assert!(moved > 0.2, "{moved}");
        let spread = factors[1]
            .iter()
            .map(|(f1, _)| f1.arg())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), a| {
                (lo.min(a), hi.max(a))
            });
        assert!(spread.1 - spread.0 > 0.1, "{spread:?}");
    }

    #[test]
    fn nec_convention_conjugated_is_the_simulators() {
        // A dipole 5 cm toward +x of the origin: NEC's far field toward +x leads the one
        // toward −x by 2k·5 cm (e^{+jk û·r}); the simulator's channel of a tag moved toward
        // the antenna lags (e^{+jkd}, d shorter). Conjugating NEC's phase gives the simulator's.
        let Some(nec) = nec() else { return };
        let f = THESIS_FREQUENCY_HZ;
        let k = std::f64::consts::TAU / wavelength_m(f);
        // A straight dipole (symmetric under x → −x, unlike a meander).
        let s = crate::antenna::geometry::StraightDipole::half_wave(f)
            .structure()
            .unwrap()
            .translated([0.05, 0.0, 0.0]);
        let grid = PatternGrid {
            azimuth: AngleSteps {
                start_deg: 0.0,
                step_deg: 180.0,
                count: 2,
            },
            elevation: AngleSteps::single(0.0),
        };
        let out = pattern::solve(&pattern::isolated_deck(&s, &spec_for(f, grid)), &nec, 1).unwrap();
        let e = pattern::element(&out.solutions[0], 0, &grid).unwrap();
        // The dipole is along y: at φ = 0 and 180° (θ = 90°) its field is along y, which is
        // E_φ·φ̂ with φ̂ = +y at φ = 0 and −y at φ = 180°.
        let lead = (e.e_phi[0][0].to_complex() / -e.e_phi[1][0].to_complex()).arg();
        assert!((lead - 2.0 * k * 0.05).abs() < 0.02, "{lead}");
        // The simulator's one-way link to a tag 5 cm toward +x, from antennas 10 m away on
        // +x and on −x, each facing it (the dipole along y sees both with the same roll).
        use crate::sim::channel::{one_way_link, Antenna, Tag};
        use nalgebra::{Point3, Unit};
        let tag = Tag::single_dipole(
            Point3::new(0.05, 0.0, 0.0),
            Unit::new_normalize(Vector3::y()),
        );
        let link = |x: f64| {
            let a = Antenna::thesis(
                Point3::new(x, 0.0, 0.0),
                Unit::new_normalize(Vector3::new(-x, 0.0, 0.0)),
            );
            one_way_link(f, &a, &tag, &[], &[]).unwrap()
        };
        let sim_lead = (link(10.0) / link(-10.0)).arg();
        assert!(
            (sim_lead + lead).abs() < 0.02,
            "simulator {sim_lead}, NEC {lead}"
        );
    }
}
