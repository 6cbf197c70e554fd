//! A typed NEC2 input deck and its writer: GW wires, GE (free space), FR (one frequency), then
//! one or more *runs*, each LD loads, EX voltage sources and RP radiation patterns (or XQ when
//! no pattern is asked for), and EN.
//!
//! What nec2c 1.3 does with the cards, and how the writer accounts for it (read off nec2c's
//! `main.c`, checked by the tests in `tests/antenna_nec2.rs`):
//!
//! - Cards are read free-format, one per line of at most 132 characters (`LINE_LEN`): the writer
//!   refuses longer lines instead of letting nec2c cut them.
//! - A set of EX cards replaces the previous set when it follows any other card, and so does a
//!   set of LD cards; `LD -1` clears the loads. The writer emits `LD -1` when a run has no loads
//!   after one that had. Every run therefore gets exactly the sources and loads it lists.
//! - A source of 0 V is silently replaced by 1 V (`if |v| < 1e-20: v = 1`), so a shorted port
//!   cannot be written as a 0 V source: the writer refuses it ([`DeckError::ZeroVoltage`]) and
//!   two-port measurements use two independent non-zero excitations instead.
//! - A load on the source segment is in series with the source: the printed input impedance
//!   includes it.

use std::fmt::Write as _;

use num_complex::Complex64;

use super::geometry::{wavelength_m, Structure};

/// Longest input line nec2c reads (`LINE_LEN` in its `misc.h`).
pub const NEC2C_LINE_LEN: usize = 132;

/// Most segments a deck may have: NEC2's matrix is N² complex long doubles (2,000 segments:
/// 128 MB) and its fill and factorisation grow as N² and N³.
pub const MAX_SEGMENTS: u64 = 2000;

/// A lumped load on segments `first_segment..=last_segment` of wire `tag` (NEC's LD card).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Load {
    /// NEC tag of the wire.
    pub tag: u32,
    /// First loaded segment, 1-based.
    pub first_segment: u32,
    /// Last loaded segment (= `first_segment` for one).
    pub last_segment: u32,
    /// What the load is.
    pub kind: LoadKind,
}

/// The kinds of NEC2 load this writer emits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LoadKind {
    /// Series R-L-C (LD type 0): `Z = R + jωL + 1/(jωC)`; `capacitance_f: None` is no
    /// capacitor (NEC's C = 0, a short), `inductance_h` 0 is no inductor.
    SeriesRlc {
        /// Ω.
        resistance_ohm: f64,
        /// H.
        inductance_h: f64,
        /// F; `None`: no capacitor.
        capacitance_f: Option<f64>,
    },
    /// Parallel R-L-C (LD type 1); `None` leaves the element out.
    ParallelRlc {
        /// Ω; `None`: no resistor.
        resistance_ohm: Option<f64>,
        /// H; `None`: no inductor.
        inductance_h: Option<f64>,
        /// F; `None`: no capacitor.
        capacitance_f: Option<f64>,
    },
    /// A fixed impedance at the deck's frequency (LD type 4): a chip's `R + jX`.
    Impedance {
        /// Ω.
        resistance_ohm: f64,
        /// Ω.
        reactance_ohm: f64,
    },
    /// Finite wire conductivity over the segments (LD type 5), S/m.
    Conductivity {
        /// S/m.
        siemens_per_m: f64,
    },
}

impl LoadKind {
    /// The series R-C (reactance < 0) or R-L (reactance ≥ 0) with impedance `z` at
    /// `frequency_hz`: a chip's datasheet impedance as a circuit that also holds off its one
    /// frequency.
    pub fn series_for(z: Complex64, frequency_hz: f64) -> Self {
        let w = std::f64::consts::TAU * frequency_hz;
        if z.im < 0.0 {
            LoadKind::SeriesRlc {
                resistance_ohm: z.re,
                inductance_h: 0.0,
                capacitance_f: Some(-1.0 / (w * z.im)),
            }
        } else {
            LoadKind::SeriesRlc {
                resistance_ohm: z.re,
                inductance_h: z.im / w,
                capacitance_f: None,
            }
        }
    }

    /// The impedance at `frequency_hz`, Ω (conductivity: `None`, it is distributed).
    pub fn impedance_at(&self, frequency_hz: f64) -> Option<Complex64> {
        let jw = Complex64::new(0.0, std::f64::consts::TAU * frequency_hz);
        match *self {
            LoadKind::SeriesRlc {
                resistance_ohm,
                inductance_h,
                capacitance_f,
            } => Some(
                resistance_ohm
                    + jw * inductance_h
                    + capacitance_f.map_or(0.0.into(), |c| 1.0 / (jw * c)),
            ),
            LoadKind::ParallelRlc {
                resistance_ohm,
                inductance_h,
                capacitance_f,
            } => {
                let y = resistance_ohm.map_or(Complex64::new(0.0, 0.0), |r| (1.0 / r).into())
                    + inductance_h.map_or(0.0.into(), |l| 1.0 / (jw * l))
                    + capacitance_f.map_or(0.0.into(), |c| jw * c);
                Some(1.0 / y)
            }
            LoadKind::Impedance {
                resistance_ohm,
                reactance_ohm,
            } => Some(Complex64::new(resistance_ohm, reactance_ohm)),
            LoadKind::Conductivity { .. } => None,
        }
    }
}

/// An applied-field voltage source on one segment (EX type 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Excitation {
    /// NEC tag of the wire.
    pub tag: u32,
    /// Segment, 1-based.
    pub segment: u32,
    /// Source voltage, V (not 0: see the module documentation).
    pub voltage: Complex64,
}

/// A range of angles: `start_deg`, `start_deg + step_deg`, … (`count` values).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AngleSteps {
    /// First angle, degrees.
    pub start_deg: f64,
    /// Increment, degrees (may be negative; 0 only with `count` 1).
    pub step_deg: f64,
    /// Number of angles (≥ 1).
    pub count: u32,
}

impl AngleSteps {
    /// A single angle.
    pub fn single(deg: f64) -> Self {
        Self {
            start_deg: deg,
            step_deg: 0.0,
            count: 1,
        }
    }

    /// The `i`-th angle, degrees.
    pub fn at(&self, i: u32) -> f64 {
        self.start_deg + self.step_deg * f64::from(i)
    }

    /// The last angle, degrees.
    pub fn last(&self) -> f64 {
        self.at(self.count.saturating_sub(1))
    }
}

/// Which gain NEC prints in a pattern table (RP's XNDA, digit D).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GainKind {
    /// Power gain: 4πU / P_input (losses in loads count against it).
    Power,
    /// Directive gain (directivity): 4πU / P_radiated.
    Directive,
}

/// A far-field pattern over θ × φ (RP type 0, free space): NEC's polar angles, θ from +z, φ
/// from +x. Printed with vertical/horizontal polarisation gains (XNDA X = 1), not normalised,
/// not averaged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PatternRequest {
    /// θ, degrees, within 0..=180.
    pub theta: AngleSteps,
    /// φ, degrees.
    pub phi: AngleSteps,
    /// Power or directive gain.
    pub gain: GainKind,
}

impl PatternRequest {
    /// Number of directions.
    pub fn points(&self) -> u64 {
        u64::from(self.theta.count) * u64::from(self.phi.count)
    }
}

/// One solution: its loads and sources, then the patterns computed from it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Run {
    /// Loads (all of them: the previous run's are not kept).
    pub loads: Vec<Load>,
    /// Sources (at least one).
    pub excitations: Vec<Excitation>,
    /// Patterns to print (none: the run is executed with XQ).
    pub patterns: Vec<PatternRequest>,
}

/// A whole deck: a structure in free space at one frequency and the runs to solve on it.
#[derive(Debug, Clone, PartialEq)]
pub struct Deck {
    /// CM lines (printable ASCII, each at most 120 characters).
    pub comments: Vec<String>,
    /// The wires.
    pub structure: Structure,
    /// Frequency, Hz.
    pub frequency_hz: f64,
    /// The runs, in order (at least one).
    pub runs: Vec<Run>,
}

/// Why a deck cannot be written.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeckError {
    /// A number is not finite or out of its range.
    #[error("{what}: {why}")]
    Invalid {
        /// Which card and field (`wire 3 (tag 3): radius`).
        what: String,
        /// What is wrong.
        why: String,
    },
    /// A source or load names a (tag, segment) the structure does not have.
    #[error("{card} on tag {tag} segment {segment}: the structure has no such segment")]
    NoSuchSegment {
        /// `EX` or `LD`.
        card: &'static str,
        /// Tag.
        tag: u32,
        /// Segment.
        segment: u32,
    },
    /// A 0 V source, which nec2c would silently turn into 1 V.
    #[error("EX on tag {tag} segment {segment}: a 0 V source (nec2c would apply 1 V instead)")]
    ZeroVoltage {
        /// Tag.
        tag: u32,
        /// Segment.
        segment: u32,
    },
    /// A card line would be longer than nec2c reads.
    #[error("deck line {line} is {len} characters, longer than nec2c's {NEC2C_LINE_LEN}")]
    LineTooLong {
        /// 1-based line number.
        line: usize,
        /// Its length.
        len: usize,
    },
}

fn invalid(what: impl Into<String>, why: impl Into<String>) -> DeckError {
    DeckError::Invalid {
        what: what.into(),
        why: why.into(),
    }
}

fn finite(what: &str, v: f64) -> Result<f64, DeckError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(invalid(what, format!("{v} is not a finite number")))
    }
}

impl Deck {
    /// Checks everything nec2c would get wrong or silently change: finite numbers, radii and
    /// segment lengths NEC2's thin-wire kernel handles (segment ≤ λ/10, segment ≥ 2 radii,
    /// radius < λ/30), tags numbered once, sources and loads on existing segments, non-zero
    /// source voltages, θ within 0..=180, at most [`MAX_SEGMENTS`].
    pub fn validate(&self) -> Result<(), DeckError> {
        let f = finite("FR: frequency", self.frequency_hz)?;
        if f <= 0.0 {
            return Err(invalid("FR: frequency", "must be > 0"));
        }
        let lambda = wavelength_m(f);
        if self.structure.wires.is_empty() {
            return Err(invalid("structure", "has no wires"));
        }
        if self.structure.segments() > MAX_SEGMENTS {
            return Err(invalid(
                "structure",
                format!(
                    "{} segments, more than the {MAX_SEGMENTS} this writer allows",
                    self.structure.segments()
                ),
            ));
        }
        let mut tags = std::collections::BTreeSet::new();
        for (i, w) in self.structure.wires.iter().enumerate() {
            let what = |k: &str| format!("wire {} (tag {}): {k}", i + 1, w.tag);
            if w.tag == 0 || !tags.insert(w.tag) {
                return Err(invalid(
                    what("tag"),
                    "must be >= 1 and used by one wire only",
                ));
            }
            for c in w.start.iter().chain(&w.end) {
                finite(&what("coordinates"), *c)?;
            }
            let a = finite(&what("radius"), w.radius_m)?;
            if a <= 0.0 || a >= lambda / 30.0 {
                return Err(invalid(
                    what("radius"),
                    format!("{a} m must be > 0 and < λ/30 (thin-wire kernel)"),
                ));
            }
            if w.segments == 0 {
                return Err(invalid(what("segments"), "must be >= 1"));
            }
            let s = w.segment_length_m();
            if s > lambda / 10.0 {
                return Err(invalid(
                    what("segments"),
                    format!(
                        "segments of {s} m are longer than λ/10 = {} m",
                        lambda / 10.0
                    ),
                ));
            }
            if s < 2.0 * a {
                return Err(invalid(
                    what("segments"),
                    format!("segments of {s} m are shorter than 2 wire radii (thin-wire kernel)"),
                ));
            }
        }
        let has = |tag: u32, seg: u32| {
            self.structure
                .wires
                .iter()
                .any(|w| w.tag == tag && seg >= 1 && seg <= w.segments)
        };
        if self.runs.is_empty() {
            return Err(invalid("runs", "a deck needs at least one run"));
        }
        for (r, run) in self.runs.iter().enumerate() {
            let what = |k: &str| format!("run {}: {k}", r + 1);
            if run.excitations.is_empty() {
                return Err(invalid(what("EX"), "a run needs at least one source"));
            }
            for e in &run.excitations {
                if !has(e.tag, e.segment) {
                    return Err(DeckError::NoSuchSegment {
                        card: "EX",
                        tag: e.tag,
                        segment: e.segment,
                    });
                }
                finite(&what("EX voltage"), e.voltage.re)?;
                finite(&what("EX voltage"), e.voltage.im)?;
                if e.voltage.norm() < 1e-12 {
                    return Err(DeckError::ZeroVoltage {
                        tag: e.tag,
                        segment: e.segment,
                    });
                }
            }
            for l in &run.loads {
                if l.last_segment < l.first_segment
                    || !has(l.tag, l.first_segment)
                    || !has(l.tag, l.last_segment)
                {
                    return Err(DeckError::NoSuchSegment {
                        card: "LD",
                        tag: l.tag,
                        segment: l.first_segment,
                    });
                }
                check_load(&what("LD"), &l.kind)?;
            }
            for p in &run.patterns {
                for (name, s) in [("RP theta", p.theta), ("RP phi", p.phi)] {
                    finite(&what(name), s.start_deg)?;
                    finite(&what(name), s.step_deg)?;
                    if s.count == 0 || s.count > 100_000 {
                        return Err(invalid(what(name), "count must be 1..=100000"));
                    }
                }
                let (t0, t1) = (p.theta.start_deg, p.theta.last());
                if !(0.0..=180.0).contains(&t0) || !(0.0..=180.0).contains(&t1) {
                    return Err(invalid(
                        what("RP theta"),
                        "must stay within 0..=180 degrees",
                    ));
                }
                if p.points() > 1_000_000 {
                    return Err(invalid(what("RP"), "more than 1,000,000 directions"));
                }
            }
        }
        for c in &self.comments {
            if c.len() > 120 || !c.bytes().all(|b| (b' '..=b'~').contains(&b)) {
                return Err(invalid(
                    "CM",
                    "comments must be printable ASCII of at most 120 characters",
                ));
            }
        }
        Ok(())
    }

    /// The deck as nec2c reads it (validated first).
    pub fn to_nec(&self) -> Result<String, DeckError> {
        self.validate()?;
        let mut out = String::new();
        for c in &self.comments {
            let _ = writeln!(out, "CM {c}");
        }
        let _ = writeln!(out, "CE");
        for w in &self.structure.wires {
            let _ = writeln!(
                out,
                "GW {} {} {} {} {} {} {} {} {}",
                w.tag,
                w.segments,
                num(w.start[0]),
                num(w.start[1]),
                num(w.start[2]),
                num(w.end[0]),
                num(w.end[1]),
                num(w.end[2]),
                num(w.radius_m)
            );
        }
        // GE 0: no ground plane, no symmetry.
        let _ = writeln!(out, "GE 0");
        let _ = writeln!(out, "FR 0 1 0 0 {} 0", num(self.frequency_hz / 1e6));
        let mut had_loads = false;
        for run in &self.runs {
            if run.loads.is_empty() && had_loads {
                let _ = writeln!(out, "LD -1 0 0 0 0 0 0");
            }
            had_loads = !run.loads.is_empty();
            for l in &run.loads {
                let (ty, a, b, c) = match l.kind {
                    LoadKind::SeriesRlc {
                        resistance_ohm,
                        inductance_h,
                        capacitance_f,
                    } => (
                        0,
                        resistance_ohm,
                        inductance_h,
                        capacitance_f.unwrap_or(0.0),
                    ),
                    LoadKind::ParallelRlc {
                        resistance_ohm,
                        inductance_h,
                        capacitance_f,
                    } => (
                        1,
                        resistance_ohm.unwrap_or(0.0),
                        inductance_h.unwrap_or(0.0),
                        capacitance_f.unwrap_or(0.0),
                    ),
                    LoadKind::Impedance {
                        resistance_ohm,
                        reactance_ohm,
                    } => (4, resistance_ohm, reactance_ohm, 0.0),
                    LoadKind::Conductivity { siemens_per_m } => (5, siemens_per_m, 0.0, 0.0),
                };
                let _ = writeln!(
                    out,
                    "LD {ty} {} {} {} {} {} {}",
                    l.tag,
                    l.first_segment,
                    l.last_segment,
                    num(a),
                    num(b),
                    num(c)
                );
            }
            for e in &run.excitations {
                let _ = writeln!(
                    out,
                    "EX 0 {} {} 0 {} {}",
                    e.tag,
                    e.segment,
                    num(e.voltage.re),
                    num(e.voltage.im)
                );
            }
            if run.patterns.is_empty() {
                let _ = writeln!(out, "XQ 0");
            }
            for p in &run.patterns {
                // XNDA = 1 0 D 0: vertical/horizontal gains, no normalisation, D = gain kind,
                // no averaging.
                let xnda = match p.gain {
                    GainKind::Power => 1000,
                    GainKind::Directive => 1010,
                };
                let _ = writeln!(
                    out,
                    "RP 0 {} {} {xnda} {} {} {} {}",
                    p.theta.count,
                    p.phi.count,
                    num(p.theta.start_deg),
                    num(p.phi.start_deg),
                    num(p.theta.step_deg),
                    num(p.phi.step_deg)
                );
            }
        }
        let _ = writeln!(out, "EN");
        for (i, line) in out.lines().enumerate() {
            if line.len() > NEC2C_LINE_LEN {
                return Err(DeckError::LineTooLong {
                    line: i + 1,
                    len: line.len(),
                });
            }
        }
        Ok(out)
    }
}

fn check_load(what: &str, kind: &LoadKind) -> Result<(), DeckError> {
    let nonneg = |name: &str, v: f64| -> Result<(), DeckError> {
        finite(&format!("{what} {name}"), v)?;
        if v < 0.0 {
            return Err(invalid(format!("{what} {name}"), "must be >= 0"));
        }
        Ok(())
    };
    let pos = |name: &str, v: Option<f64>| -> Result<(), DeckError> {
        if let Some(v) = v {
            finite(&format!("{what} {name}"), v)?;
            if v <= 0.0 {
                return Err(invalid(
                    format!("{what} {name}"),
                    "must be > 0 when present",
                ));
            }
        }
        Ok(())
    };
    match *kind {
        LoadKind::SeriesRlc {
            resistance_ohm,
            inductance_h,
            capacitance_f,
        } => {
            nonneg("resistance", resistance_ohm)?;
            nonneg("inductance", inductance_h)?;
            pos("capacitance", capacitance_f)
        }
        LoadKind::ParallelRlc {
            resistance_ohm,
            inductance_h,
            capacitance_f,
        } => {
            if resistance_ohm.is_none() && inductance_h.is_none() && capacitance_f.is_none() {
                return Err(invalid(what, "a parallel load needs at least one element"));
            }
            pos("resistance", resistance_ohm)?;
            pos("inductance", inductance_h)?;
            pos("capacitance", capacitance_f)
        }
        LoadKind::Impedance {
            resistance_ohm,
            reactance_ohm,
        } => {
            nonneg("resistance", resistance_ohm)?;
            finite(&format!("{what} reactance"), reactance_ohm).map(|_| ())
        }
        LoadKind::Conductivity { siemens_per_m } => pos("conductivity", Some(siemens_per_m)),
    }
}

/// A number as a deck field: as Rust prints it when that is short (`0`, `0.5`, `-0.04`,
/// `920.625`), else to 9 significant digits (`8.66666667e-3`: 5e-9 relative, far below any
/// tolerance of NEC2's, and the same f64 always gives the same text, so wire ends that meet
/// still meet). At most 16 characters, so a GW card (9 fields) stays within nec2c's 132.
fn num(v: f64) -> String {
    if v == 0.0 {
        return "0".to_owned();
    }
    let plain = format!("{v}");
    if plain.len() <= 12 {
        plain
    } else {
        format!("{v:.8e}")
    }
}

#[cfg(test)]
mod tests {
    use super::super::geometry::StraightDipole;
    use super::*;

    fn dipole_deck() -> Deck {
        let structure = StraightDipole::half_wave(299.792458e6).structure().unwrap();
        Deck {
            comments: vec!["half-wave dipole".into()],
            structure,
            frequency_hz: 299.792458e6,
            runs: vec![Run {
                loads: vec![],
                excitations: vec![Excitation {
                    tag: 1,
                    segment: 11,
                    voltage: Complex64::new(1.0, 0.0),
                }],
                patterns: vec![PatternRequest {
                    theta: AngleSteps {
                        start_deg: 0.0,
                        step_deg: 45.0,
                        count: 3,
                    },
                    phi: AngleSteps::single(0.0),
                    gain: GainKind::Directive,
                }],
            }],
        }
    }

    #[test]
    fn writes_the_cards_in_order() {
        let text = dipole_deck().to_nec().unwrap();
        let cards: Vec<&str> = text.lines().map(|l| &l[..2]).collect();
        assert_eq!(cards, ["CM", "CE", "GW", "GE", "FR", "EX", "RP", "EN"]);
        assert!(
            text.contains("GW 1 21 0 -0.25 0 0 0.25 0 0.0001\n"),
            "{text}"
        );
        assert!(text.contains("FR 0 1 0 0 299.792458 0\n"), "{text}");
        assert!(text.contains("RP 0 3 1 1010 0 0 45 0\n"), "{text}");
    }

    #[test]
    fn numbers_are_short_and_close() {
        for v in [
            1.0 / 3.0,
            -0.04,
            1e-4 * 0.3256,
            920.625,
            123456789.123,
            -1.5e-300,
            7e300,
        ] {
            let s = num(v);
            assert!(s.len() <= 16, "{s}");
            let back = s.parse::<f64>().unwrap();
            assert!((back - v).abs() <= 5e-9 * v.abs(), "{s}");
        }
        assert_eq!(num(-0.04), "-0.04");
    }

    #[test]
    fn loads_are_cleared_when_a_run_has_none() {
        let mut deck = dipole_deck();
        let mut loaded = deck.runs[0].clone();
        loaded.loads.push(Load {
            tag: 1,
            first_segment: 11,
            last_segment: 11,
            kind: LoadKind::Impedance {
                resistance_ohm: 9.04,
                reactance_ohm: -182.23,
            },
        });
        deck.runs = vec![loaded, deck.runs[0].clone()];
        let text = deck.to_nec().unwrap();
        let cards: Vec<&str> = text.lines().map(|l| &l[..2]).collect();
        assert_eq!(
            cards,
            ["CM", "CE", "GW", "GE", "FR", "LD", "EX", "RP", "LD", "EX", "RP", "EN"]
        );
        assert!(text.contains("LD 4 1 11 11 9.04 -182.23 0\n"), "{text}");
        assert!(text.contains("LD -1 0 0 0 0 0 0\n"), "{text}");
    }

    #[test]
    fn refuses_what_nec2c_would_change_or_get_wrong() {
        let mut d = dipole_deck();
        d.runs[0].excitations[0].voltage = Complex64::new(0.0, 0.0);
        assert!(matches!(d.to_nec(), Err(DeckError::ZeroVoltage { .. })));
        let mut d = dipole_deck();
        d.runs[0].excitations[0].segment = 22;
        assert!(matches!(
            d.to_nec(),
            Err(DeckError::NoSuchSegment { card: "EX", .. })
        ));
        let mut d = dipole_deck();
        d.structure.wires[0].segments = 3;
        assert!(matches!(d.to_nec(), Err(DeckError::Invalid { .. })));
        let mut d = dipole_deck();
        d.structure.wires[0].radius_m = f64::NAN;
        assert!(matches!(d.to_nec(), Err(DeckError::Invalid { .. })));
        let mut d = dipole_deck();
        d.runs[0].patterns[0].theta.step_deg = 100.0;
        assert!(matches!(d.to_nec(), Err(DeckError::Invalid { .. })));
        let mut d = dipole_deck();
        d.comments = vec!["line\nbreak".into()];
        assert!(matches!(d.to_nec(), Err(DeckError::Invalid { .. })));
    }

    #[test]
    fn series_circuit_reproduces_the_impedance() {
        let f = 920.625e6;
        for z in [Complex64::new(9.04, -182.23), Complex64::new(20.0, 35.0)] {
            let back = LoadKind::series_for(z, f).impedance_at(f).unwrap();
            assert!((back - z).norm() < 1e-9, "{back} vs {z}");
        }
        let p = LoadKind::ParallelRlc {
            resistance_ohm: Some(100.0),
            inductance_h: None,
            capacitance_f: None,
        };
        assert!((p.impedance_at(f).unwrap() - Complex64::new(100.0, 0.0)).norm() < 1e-9);
    }
}
