//! Pattern sets: what the RF-Orien3D fingerprint model needs from the solver, computed with
//! nec2c for one antenna or one tag pair at one frequency over an azimuth × elevation grid.
//!
//! For a pair ([`Geometry::Pair`]), one nec2c run of the isolated tag and one of the pair:
//!
//! 1. **The tag alone**, centred on the origin: its input impedance `Z_ant` and its pattern
//!    (the thesis' Fig. 5.4h). A [`ChipImpedance::ConjugateMatch`] chip becomes `Z_ant*` here.
//! 2. **The two-port** of the pair's feeds, chips removed: two solutions with both ports
//!    driven, even `(V₁, V₂) = (1, 1)` V and odd `(1, −1)` V, give the port currents `I`
//!    (2×2, one column per solution); the admittance matrix is `Y = I·V⁻¹` and the impedance
//!    matrix `Z = Y⁻¹ = V·I⁻¹`. These are the open-circuit Z-parameters (`Z₁₂ = V₁/I₂` with
//!    port 1 open) of the wire structure as NEC2 solves it, from two excitations rather than
//!    from an open-circuit solution (a 0 V source, the "shorted" port of the textbook
//!    short-circuit method, cannot be written for nec2c: see [`super::deck`]). Not the
//!    induced-EMF approximation, which assumes sinusoidal currents on infinitely thin wires.
//! 3. **Each tag's embedded element pattern**: the tag excited by an ideal 1 V source at its
//!    feed, the other tag terminated in its chip impedance (the thesis' Sec. 5.4: "We excite
//!    each tag in the array while terminating another one"). Gains are *directive* gains
//!    (directivity, the thesis' ε = 1): the power lost in the terminating chip's resistance
//!    does not count against them, and an impedance in series with the excited source would
//!    only scale every current by one complex factor, leaving them unchanged. The fields `r·E`
//!    are per 1 V at the excited feed, phase referred to the array centre. The same solution
//!    gives each tag's directivity toward the other (`g_T12`: tag 1 toward +x, `g_T21`: tag 2
//!    toward −x, Eq. 5.2) and the active input impedance at the excited feed.
//!
//! A single antenna ([`Geometry::Single`]) is step 1 only.
//!
//! Angles are the array frame's (see [`super::geometry`]): azimuth α = NEC's φ, elevation
//! β = 90° − θ. Tables are indexed `[azimuth][elevation]`.

use num_complex::Complex64;
use serde::{Deserialize, Serialize};

use super::deck::{
    AngleSteps, Deck, DeckError, Excitation, GainKind, Load, LoadKind, PatternRequest, Run,
};
use super::geometry::{ChipImpedance, GeometryError, Port, Structure, TagModel, TagPair};
use super::output::{self, NecOutput, OutputError, PatternTable, Polar};
use super::run::{Nec2c, RunError};

/// What a pattern set is computed for: the geometry, the frequency and the grid. A pattern file
/// is loaded for a spec and refused if its own differs ([`super::file`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PatternSpec {
    /// The antenna or tag pair.
    pub geometry: Geometry,
    /// Frequency, Hz.
    pub frequency_hz: f64,
    /// The directions.
    pub grid: PatternGrid,
}

/// One antenna or a pair of tags.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Geometry {
    /// One antenna alone, centred on the origin, dipole along y.
    Single {
        /// The antenna.
        antenna: TagModel,
    },
    /// Two tags side by side along x.
    Pair {
        /// The pair.
        pair: TagPair,
    },
}

/// The azimuth × elevation grid of a pattern, degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PatternGrid {
    /// Azimuth α (NEC's φ).
    pub azimuth: AngleSteps,
    /// Elevation β, within −90..=90 (NEC's θ = 90° − β).
    pub elevation: AngleSteps,
}

impl PatternGrid {
    /// The thesis' 46 × 23 grid (Sec. 5.3.2, Eq. 5.14's feature image): α = 0, 4, …, 180°
    /// and β = 0, 4, …, 88° (the thesis gives the sizes and the ranges α ∈ [0°, 180°],
    /// β ∈ [0°, 90°]; a 4° step in both is assumed).
    pub fn thesis() -> Self {
        Self {
            azimuth: AngleSteps {
                start_deg: 0.0,
                step_deg: 4.0,
                count: 46,
            },
            elevation: AngleSteps {
                start_deg: 0.0,
                step_deg: 4.0,
                count: 23,
            },
        }
    }

    /// Checks the grid.
    pub fn validate(&self) -> Result<(), PatternError> {
        for (name, s) in [("azimuth", self.azimuth), ("elevation", self.elevation)] {
            let bad = |why: &str| PatternError::Grid(format!("grid.{name}: {why}"));
            if !s.start_deg.is_finite() || !s.step_deg.is_finite() {
                return Err(bad("angles must be finite"));
            }
            if s.count == 0 || s.count > 3601 {
                return Err(bad("count must be 1..=3601"));
            }
            if s.count > 1 && s.step_deg == 0.0 {
                return Err(bad("step must not be 0 with more than one angle"));
            }
        }
        let (a, b) = (self.elevation.start_deg, self.elevation.last());
        if !(-90.0..=90.0).contains(&a) || !(-90.0..=90.0).contains(&b) {
            return Err(PatternError::Grid(
                "grid.elevation: must stay within -90..=90 degrees".into(),
            ));
        }
        Ok(())
    }

    /// The RP card for this grid.
    pub fn request(&self) -> PatternRequest {
        PatternRequest {
            theta: AngleSteps {
                start_deg: 90.0 - self.elevation.start_deg,
                step_deg: -self.elevation.step_deg,
                count: self.elevation.count,
            },
            phi: self.azimuth,
            gain: GainKind::Directive,
        }
    }

    /// Number of directions.
    pub fn len(&self) -> usize {
        self.azimuth.count as usize * self.elevation.count as usize
    }

    /// True when the grid has no direction (never, once validated).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A complex impedance, Ω.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Impedance {
    /// Ω.
    pub resistance_ohm: f64,
    /// Ω.
    pub reactance_ohm: f64,
}

impl From<Complex64> for Impedance {
    fn from(z: Complex64) -> Self {
        Self {
            resistance_ohm: z.re,
            reactance_ohm: z.im,
        }
    }
}

impl From<Impedance> for Complex64 {
    fn from(z: Impedance) -> Self {
        Complex64::new(z.resistance_ohm, z.reactance_ohm)
    }
}

/// One element's pattern over the grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ElementPattern {
    /// Input impedance at the excited feed (for a pair element, with the other tag terminated
    /// in its chip: the active impedance), Ω.
    pub input_impedance: Impedance,
    /// Power delivered by the 1 V source, W.
    pub input_power_w: f64,
    /// Power radiated, W.
    pub radiated_power_w: f64,
    /// Directive gain, dBi, `[azimuth][elevation]` (two decimals; −999.99 for a zero field).
    pub directivity_dbi: Vec<Vec<f64>>,
    /// `r·E_θ` per 1 V at the feed, V, `[azimuth][elevation]`.
    pub e_theta: Vec<Vec<Polar>>,
    /// `r·E_φ` per 1 V at the feed, V, `[azimuth][elevation]`.
    pub e_phi: Vec<Vec<Polar>>,
}

impl ElementPattern {
    /// Directive gain at grid indices, dBi.
    pub fn directivity_dbi_at(&self, azimuth: usize, elevation: usize) -> Option<f64> {
        self.directivity_dbi.get(azimuth)?.get(elevation).copied()
    }

    /// Voltage directivity `10^{G/20}` at grid indices (the thesis' `g`, Sec. 5.4).
    pub fn voltage_gain_at(&self, azimuth: usize, elevation: usize) -> Option<f64> {
        self.directivity_dbi_at(azimuth, elevation)
            .map(|g| 10f64.powf(g / 20.0))
    }

    /// The largest voltage directivity over the grid (the thesis' `max(g_T)`, Eq. 5.21b).
    pub fn max_voltage_gain(&self) -> f64 {
        let g = self
            .directivity_dbi
            .iter()
            .flatten()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        10f64.powf(g / 20.0)
    }

    /// Voltage directivity at (α, β), degrees, bilinear between the grid's directions; `None`
    /// outside the grid.
    pub fn voltage_gain(
        &self,
        grid: &PatternGrid,
        azimuth_deg: f64,
        elevation_deg: f64,
    ) -> Option<f64> {
        let (ia, fa) = locate(&grid.azimuth, azimuth_deg)?;
        let (ie, fe) = locate(&grid.elevation, elevation_deg)?;
        let g = |a: usize, e: usize| self.voltage_gain_at(a, e);
        let a1 = (ia + 1).min(grid.azimuth.count as usize - 1);
        let e1 = (ie + 1).min(grid.elevation.count as usize - 1);
        let lo = g(ia, ie)? * (1.0 - fe) + g(ia, e1)? * fe;
        let hi = g(a1, ie)? * (1.0 - fe) + g(a1, e1)? * fe;
        Some(lo * (1.0 - fa) + hi * fa)
    }
}

/// Index and fraction of `x` in `steps`; `None` outside.
fn locate(steps: &AngleSteps, x: f64) -> Option<(usize, f64)> {
    if steps.count == 1 {
        return ((x - steps.start_deg).abs() < 1e-9).then_some((0, 0.0));
    }
    let u = (x - steps.start_deg) / steps.step_deg;
    let n = f64::from(steps.count - 1);
    if !(-1e-9..=n + 1e-9).contains(&u) {
        return None;
    }
    let u = u.clamp(0.0, n);
    let i = (u.floor() as usize).min(steps.count as usize - 2);
    Some((i, u - i as f64))
}

/// The pair's circuit terms and embedded element patterns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PairTerms {
    /// The chip impedance that terminated the non-excited tag (the resolved
    /// [`ChipImpedance`]; 0 for [`ChipImpedance::Short`]), Ω.
    pub chip_impedance: Impedance,
    /// The two-port impedance matrix of the feeds, chips removed.
    pub two_port: TwoPort,
    /// Directive gain of tag 1 toward tag 2 (+x) and of tag 2 toward tag 1 (−x), dBi: the
    /// thesis' `g_T12`, `g_T21` (Eq. 5.2) in dB, from the embedded patterns.
    pub toward_neighbour_dbi: [f64; 2],
    /// Embedded element patterns: `[0]` tag 1 excited, `[1]` tag 2 excited.
    pub elements: [ElementPattern; 2],
}

/// Open-circuit Z-parameters of the pair's feeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TwoPort {
    /// How they were obtained.
    pub method: String,
    /// Z₁₁, Ω.
    pub z11: Impedance,
    /// Z₁₂, Ω.
    pub z12: Impedance,
    /// Z₂₁, Ω (= Z₁₂ by reciprocity, to NEC's precision).
    pub z21: Impedance,
    /// Z₂₂, Ω.
    pub z22: Impedance,
}

/// The method string of [`TwoPort`].
pub const TWO_PORT_METHOD: &str =
    "two excitations: even (1 V, 1 V) and odd (1 V, -1 V) at the feeds, Z = V * inverse(I)";

/// A computed pattern set: what a pattern file holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PatternSet {
    /// The file format version ([`super::file::FORMAT_VERSION`]).
    pub format_version: u32,
    /// What computed it: `tagsight <version>, <nec2c -v>`.
    pub computed_with: String,
    /// What it was computed for.
    pub spec: PatternSpec,
    /// The antenna alone (for a pair: one tag, centred on the origin).
    pub isolated: ElementPattern,
    /// The pair's terms (`Some` exactly when the geometry is a pair).
    pub pair: Option<PairTerms>,
}

/// Why a pattern set could not be computed.
#[derive(Debug, thiserror::Error)]
pub enum PatternError {
    /// A geometry parameter is wrong.
    #[error(transparent)]
    Geometry(#[from] GeometryError),
    /// The grid is wrong.
    #[error("{0}")]
    Grid(String),
    /// The deck could not be written.
    #[error("NEC deck: {0}")]
    Deck(#[from] DeckError),
    /// nec2c could not be run or failed.
    #[error(transparent)]
    Run(#[from] RunError),
    /// nec2c's output could not be read.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// The output is well-formed but not what the deck asked for.
    #[error("nec2c output: {0}")]
    Unexpected(String),
}

fn unexpected(s: impl Into<String>) -> PatternError {
    PatternError::Unexpected(s.into())
}

/// Computes the pattern set of `spec` with `nec`.
pub fn compute(spec: &PatternSpec, nec: &Nec2c) -> Result<PatternSet, PatternError> {
    if !(spec.frequency_hz.is_finite() && spec.frequency_hz > 0.0) {
        return Err(PatternError::Grid(format!(
            "frequency_hz = {}: must be > 0",
            spec.frequency_hz
        )));
    }
    spec.grid.validate()?;
    let antenna = match &spec.geometry {
        Geometry::Single { antenna } => *antenna,
        Geometry::Pair { pair } => {
            pair.validate()?;
            pair.tag
        }
    };
    let solver = nec.version()?;
    let isolated_structure = antenna.structure()?;
    let isolated = isolated_run(&isolated_structure, spec, nec)?;
    let pair = match &spec.geometry {
        Geometry::Single { .. } => None,
        Geometry::Pair { pair } => {
            let z_ant: Complex64 = isolated.input_impedance.into();
            let chip = match antenna.chip() {
                ChipImpedance::Short => None,
                ChipImpedance::Ohms {
                    resistance_ohm,
                    reactance_ohm,
                } => Some(Complex64::new(resistance_ohm, reactance_ohm)),
                ChipImpedance::ConjugateMatch => Some(z_ant.conj()),
            };
            Some(pair_run(pair, chip, spec, nec)?)
        }
    };
    Ok(PatternSet {
        format_version: super::file::FORMAT_VERSION,
        computed_with: format!("tagsight {}, {solver}", env!("CARGO_PKG_VERSION")),
        spec: spec.clone(),
        isolated,
        pair,
    })
}

pub(crate) fn source(port: Port, v: f64) -> Excitation {
    Excitation {
        tag: port.tag,
        segment: port.segment,
        voltage: Complex64::new(v, 0.0),
    }
}

pub(crate) fn chip_load(port: Port, z: Complex64) -> Load {
    Load {
        tag: port.tag,
        first_segment: port.segment,
        last_segment: port.segment,
        kind: LoadKind::Impedance {
            resistance_ohm: z.re,
            reactance_ohm: z.im,
        },
    }
}

pub(crate) fn solve(deck: &Deck, nec: &Nec2c, solutions: usize) -> Result<NecOutput, PatternError> {
    let text = deck.to_nec()?;
    let out = output::parse(&nec.run(&text)?)?;
    if out.solutions.len() != solutions {
        return Err(unexpected(format!(
            "{} solutions, the deck has {solutions} runs",
            out.solutions.len()
        )));
    }
    for (i, (s, r)) in out.solutions.iter().zip(&deck.runs).enumerate() {
        if s.inputs.len() != r.excitations.len() || s.patterns.len() != r.patterns.len() {
            return Err(unexpected(format!(
                "solution {} (line {}) has {} sources and {} patterns, its run {} and {}",
                i + 1,
                s.line,
                s.inputs.len(),
                s.patterns.len(),
                r.excitations.len(),
                r.patterns.len()
            )));
        }
    }
    Ok(out)
}

/// The deck of step 1: the antenna alone, 1 V at its feed, the grid's pattern.
pub fn isolated_deck(structure: &Structure, spec: &PatternSpec) -> Deck {
    let port = structure.ports[0];
    Deck {
        comments: vec!["tagsight: one antenna alone".into()],
        structure: structure.clone(),
        frequency_hz: spec.frequency_hz,
        runs: vec![Run {
            loads: vec![],
            excitations: vec![source(port, 1.0)],
            patterns: vec![spec.grid.request()],
        }],
    }
}

fn isolated_run(
    structure: &Structure,
    spec: &PatternSpec,
    nec: &Nec2c,
) -> Result<ElementPattern, PatternError> {
    let out = solve(&isolated_deck(structure, spec), nec, 1)?;
    element(&out.solutions[0], 0, &spec.grid)
}

/// The element pattern of a solution whose pattern `[0]` is the grid.
pub(crate) fn element(
    s: &output::Solution,
    input: usize,
    grid: &PatternGrid,
) -> Result<ElementPattern, PatternError> {
    let power = s
        .power
        .ok_or_else(|| unexpected(format!("no POWER BUDGET after line {}", s.line)))?;
    let table = &s.patterns[0];
    let (na, ne) = (grid.azimuth.count as usize, grid.elevation.count as usize);
    if table.points.len() != na * ne {
        return Err(unexpected(format!(
            "pattern table at line {} has {} directions, the grid {}",
            table.line,
            table.points.len(),
            na * ne
        )));
    }
    let mut directivity = vec![vec![0.0; ne]; na];
    let zero = Polar {
        magnitude: 0.0,
        phase_deg: 0.0,
    };
    let mut e_theta = vec![vec![zero; ne]; na];
    let mut e_phi = vec![vec![zero; ne]; na];
    // NEC prints φ (azimuth) outer, θ (elevation) inner, angles to two decimals.
    for (k, p) in table.points.iter().enumerate() {
        let (ia, ie) = (k / ne, k % ne);
        let (az, el) = (grid.azimuth.at(ia as u32), grid.elevation.at(ie as u32));
        if (p.phi_deg - az).abs() > 0.006 || (p.theta_deg - (90.0 - el)).abs() > 0.006 {
            return Err(unexpected(format!(
                "pattern table at line {}: direction {} is θ {} φ {}, expected θ {} φ {}",
                table.line,
                k + 1,
                p.theta_deg,
                p.phi_deg,
                90.0 - el,
                az
            )));
        }
        directivity[ia][ie] = p.gain_total_db;
        e_theta[ia][ie] = p.e_theta;
        e_phi[ia][ie] = p.e_phi;
    }
    let input = s.inputs[input];
    Ok(ElementPattern {
        input_impedance: input.impedance.into(),
        input_power_w: power.input_w,
        radiated_power_w: power.radiated_w,
        directivity_dbi: directivity,
        e_theta,
        e_phi,
    })
}

fn single_direction(table: &PatternTable) -> Result<f64, PatternError> {
    match table.points.as_slice() {
        [p] => Ok(p.gain_total_db),
        _ => Err(unexpected(format!(
            "pattern table at line {}: {} directions, expected 1",
            table.line,
            table.points.len()
        ))),
    }
}

/// The deck of steps 2 and 3 (four runs: even, odd, tag 1 excited with tag 2 terminated in
/// `chip`, tag 2 excited with tag 1 terminated; `None`: no load, a short).
pub fn pair_deck(
    pair: &TagPair,
    chip: Option<Complex64>,
    spec: &PatternSpec,
) -> Result<Deck, PatternError> {
    let structure = pair.structure()?;
    let (p1, p2) = (structure.ports[0], structure.ports[1]);
    let toward = |phi: f64| PatternRequest {
        theta: AngleSteps::single(90.0),
        phi: AngleSteps::single(phi),
        gain: GainKind::Directive,
    };
    let loads = |p: Port| chip.map(|z| vec![chip_load(p, z)]).unwrap_or_default();
    Ok(Deck {
        comments: vec![format!("tagsight: tag pair, spacing {} m", pair.spacing_m)],
        structure,
        frequency_hz: spec.frequency_hz,
        runs: vec![
            Run {
                loads: vec![],
                excitations: vec![source(p1, 1.0), source(p2, 1.0)],
                patterns: vec![],
            },
            Run {
                loads: vec![],
                excitations: vec![source(p1, 1.0), source(p2, -1.0)],
                patterns: vec![],
            },
            Run {
                loads: loads(p2),
                excitations: vec![source(p1, 1.0)],
                patterns: vec![spec.grid.request(), toward(0.0)],
            },
            Run {
                loads: loads(p1),
                excitations: vec![source(p2, 1.0)],
                patterns: vec![spec.grid.request(), toward(180.0)],
            },
        ],
    })
}

fn pair_run(
    pair: &TagPair,
    chip: Option<Complex64>,
    spec: &PatternSpec,
    nec: &Nec2c,
) -> Result<PairTerms, PatternError> {
    let deck = pair_deck(pair, chip, spec)?;
    let (p1, p2) = (deck.structure.ports[0], deck.structure.ports[1]);
    let out = solve(&deck, nec, 4)?;
    let current = |s: &output::Solution, p: Port| -> Result<Complex64, PatternError> {
        s.inputs
            .iter()
            .find(|i| i.tag == p.tag)
            .map(|i| i.current)
            .ok_or_else(|| unexpected(format!("no source on tag {} at line {}", p.tag, s.line)))
    };
    let (even, odd) = (&out.solutions[0], &out.solutions[1]);
    let i = [
        [current(even, p1)?, current(odd, p1)?],
        [current(even, p2)?, current(odd, p2)?],
    ];
    let one = Complex64::new(1.0, 0.0);
    let v = [[one, one], [one, -one]];
    let z = mat_mul(
        &v,
        &inverse(&i).ok_or_else(|| unexpected("singular port currents"))?,
    );
    let e1 = element(&out.solutions[2], 0, &spec.grid)?;
    let e2 = element(&out.solutions[3], 0, &spec.grid)?;
    Ok(PairTerms {
        chip_impedance: chip.unwrap_or_default().into(),
        two_port: TwoPort {
            method: TWO_PORT_METHOD.into(),
            z11: z[0][0].into(),
            z12: z[0][1].into(),
            z21: z[1][0].into(),
            z22: z[1][1].into(),
        },
        toward_neighbour_dbi: [
            single_direction(&out.solutions[2].patterns[1])?,
            single_direction(&out.solutions[3].patterns[1])?,
        ],
        elements: [e1, e2],
    })
}

type M2 = [[Complex64; 2]; 2];

fn inverse(m: &M2) -> Option<M2> {
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    if det.norm() == 0.0 || !det.is_finite() {
        return None;
    }
    Some([
        [m[1][1] / det, -m[0][1] / det],
        [-m[1][0] / det, m[0][0] / det],
    ])
}

fn mat_mul(a: &M2, b: &M2) -> M2 {
    let mut c = [[Complex64::new(0.0, 0.0); 2]; 2];
    for (r, row) in c.iter_mut().enumerate() {
        for (k, cell) in row.iter_mut().enumerate() {
            *cell = a[r][0] * b[0][k] + a[r][1] * b[1][k];
        }
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_excitations_recover_a_known_z_matrix() {
        // Port currents of a known symmetric Z under the even and odd excitations.
        let z: M2 = [
            [Complex64::new(78.0, 45.0), Complex64::new(40.0, -30.0)],
            [Complex64::new(40.0, -30.0), Complex64::new(78.0, 45.0)],
        ];
        let one = Complex64::new(1.0, 0.0);
        let v = [[one, one], [one, -one]];
        let i = mat_mul(&inverse(&z).unwrap(), &v);
        let back = mat_mul(&v, &inverse(&i).unwrap());
        for r in 0..2 {
            for c in 0..2 {
                assert!((back[r][c] - z[r][c]).norm() < 1e-9);
            }
        }
        assert!(inverse(&[[one, one], [one, one]]).is_none());
    }

    #[test]
    fn the_thesis_grid_is_46_by_23_and_maps_to_nec_angles() {
        let g = PatternGrid::thesis();
        g.validate().unwrap();
        assert_eq!(g.len(), 46 * 23);
        assert_eq!(g.azimuth.last(), 180.0);
        assert_eq!(g.elevation.last(), 88.0);
        let rp = g.request();
        assert_eq!((rp.theta.start_deg, rp.theta.step_deg), (90.0, -4.0));
        assert_eq!(rp.theta.last(), 2.0);
    }

    #[test]
    fn grids_outside_the_sphere_are_refused() {
        let mut g = PatternGrid::thesis();
        g.elevation.count = 30; // up to 116 degrees
        assert!(matches!(g.validate(), Err(PatternError::Grid(_))));
    }

    #[test]
    fn bilinear_lookup_between_grid_directions() {
        let grid = PatternGrid {
            azimuth: AngleSteps {
                start_deg: 0.0,
                step_deg: 10.0,
                count: 2,
            },
            elevation: AngleSteps {
                start_deg: 0.0,
                step_deg: 10.0,
                count: 2,
            },
        };
        let zero = Polar {
            magnitude: 0.0,
            phase_deg: 0.0,
        };
        // voltage gains 1, 2 / 3, 4
        let db = |g: f64| 20.0 * g.log10();
        let p = ElementPattern {
            input_impedance: Impedance {
                resistance_ohm: 0.0,
                reactance_ohm: 0.0,
            },
            input_power_w: 0.0,
            radiated_power_w: 0.0,
            directivity_dbi: vec![vec![db(1.0), db(2.0)], vec![db(3.0), db(4.0)]],
            e_theta: vec![vec![zero; 2]; 2],
            e_phi: vec![vec![zero; 2]; 2],
        };
        let g = p.voltage_gain(&grid, 5.0, 5.0).unwrap();
        assert!((g - 2.5).abs() < 1e-12, "{g}");
        assert!((p.voltage_gain(&grid, 10.0, 0.0).unwrap() - 3.0).abs() < 1e-12);
        assert!(p.voltage_gain(&grid, 11.0, 0.0).is_none());
        assert!((p.max_voltage_gain() - 4.0).abs() < 1e-12);
    }
}
