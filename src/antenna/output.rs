//! nec2c's output file, parsed into typed values.
//!
//! A *solution* starts at each "ANTENNA INPUT PARAMETERS" block (one per executed run of the
//! deck, see [`super::deck::Run`]); the currents, power budget and radiation patterns printed
//! after it belong to it. Read from each solution:
//!
//! - the input parameters of every source: voltage, current, impedance, admittance, power;
//! - the segment currents (segment, tag, centre and length in wavelengths, complex current);
//! - the power budget (input, radiated, structure loss, network loss, efficiency);
//! - every radiation pattern table: θ, φ, the two polarisation gains and the total (dB, power or
//!   directive), axial ratio, tilt, sense, and E_θ and E_φ as magnitude and phase. NEC prints
//!   the far field with the factor `e^{−jkr}/r` removed, so "VOLTS/M" is `r·E` in volts; its
//!   gains have two decimals and a floor of −999.99 dB (a zero field); its fields 5
//!   significant digits.
//!
//! Everything else is skipped. The parser never panics: bad or truncated output is an
//! [`OutputError`] naming the 1-based line. Truncation is always caught, since every table must
//! end with a blank line, a pattern table must have the rows its RP card asked for, and a
//! complete output ends with nec2c's "TOTAL RUN TIME" line.

use num_complex::Complex64;
use serde::{Deserialize, Serialize};

use super::deck::GainKind;

/// A whole output file.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct NecOutput {
    /// The solutions, in the order the runs were executed.
    pub solutions: Vec<Solution>,
}

/// One solved excitation and what was printed from it.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// Line of its "ANTENNA INPUT PARAMETERS" heading.
    pub line: usize,
    /// The frequency printed last before it, MHz (5 significant digits).
    pub frequency_mhz: Option<f64>,
    /// One entry per source.
    pub inputs: Vec<InputParameters>,
    /// Segment currents (empty if not printed).
    pub currents: Vec<SegmentCurrent>,
    /// The power budget, if printed.
    pub power: Option<PowerBudget>,
    /// The radiation pattern tables, in the order of the RP cards.
    pub patterns: Vec<PatternTable>,
}

/// A source's row of "ANTENNA INPUT PARAMETERS".
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputParameters {
    /// NEC tag.
    pub tag: u32,
    /// Absolute segment number (over the whole structure).
    pub segment: u32,
    /// V.
    pub voltage: Complex64,
    /// A.
    pub current: Complex64,
    /// Ω.
    pub impedance: Complex64,
    /// S.
    pub admittance: Complex64,
    /// Input power, W.
    pub power_w: f64,
}

/// A row of "CURRENTS AND LOCATION".
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentCurrent {
    /// Absolute segment number.
    pub segment: u32,
    /// NEC tag.
    pub tag: u32,
    /// Segment centre, wavelengths.
    pub centre_wavelengths: [f64; 3],
    /// Segment length, wavelengths.
    pub length_wavelengths: f64,
    /// Current, A.
    pub current: Complex64,
}

/// The "POWER BUDGET" block.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PowerBudget {
    /// W.
    pub input_w: f64,
    /// W.
    pub radiated_w: f64,
    /// Power lost in loads and finite conductivity, W.
    pub structure_loss_w: f64,
    /// Power lost in networks, W.
    pub network_loss_w: f64,
    /// Percent.
    pub efficiency_percent: f64,
}

/// Which pair of polarisation gains a table has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Polarisation {
    /// "VERTC HORIZ": the θ and φ components.
    VerticalHorizontal,
    /// "MAJOR MINOR": the polarisation ellipse's axes.
    MajorMinor,
}

/// Polarisation sense of a direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sense {
    /// Axial ratio below 1e-5.
    Linear,
    /// Right-hand elliptical.
    Right,
    /// Left-hand elliptical.
    Left,
}

/// A complex number as NEC prints a field: magnitude and phase in degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Polar {
    /// Magnitude.
    pub magnitude: f64,
    /// Phase, degrees.
    pub phase_deg: f64,
}

impl Polar {
    /// As a complex number.
    pub fn to_complex(self) -> Complex64 {
        Complex64::from_polar(self.magnitude, self.phase_deg.to_radians())
    }
}

/// One direction of a radiation pattern table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PatternPoint {
    /// θ, degrees from +z.
    pub theta_deg: f64,
    /// φ, degrees from +x.
    pub phi_deg: f64,
    /// Vertical (or major-axis) gain, dB.
    pub gain_a_db: f64,
    /// Horizontal (or minor-axis) gain, dB.
    pub gain_b_db: f64,
    /// Total gain, dB (dBi).
    pub gain_total_db: f64,
    /// Axial ratio.
    pub axial_ratio: f64,
    /// Tilt of the ellipse, degrees.
    pub tilt_deg: f64,
    /// Sense (none when the field is zero).
    pub sense: Option<Sense>,
    /// `r·E_θ`, V.
    pub e_theta: Polar,
    /// `r·E_φ`, V.
    pub e_phi: Polar,
}

/// One "RADIATION PATTERNS" table.
#[derive(Debug, Clone, PartialEq)]
pub struct PatternTable {
    /// Line of its heading.
    pub line: usize,
    /// Power or directive gains.
    pub gain: GainKind,
    /// Which polarisation gains.
    pub polarisation: Polarisation,
    /// The directions, in NEC's order (φ outer, θ inner).
    pub points: Vec<PatternPoint>,
}

/// Bad or truncated output, at a line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("nec2c output line {line}: {kind}")]
pub struct OutputError {
    /// 1-based line number (one past the last line when the output ends too early).
    pub line: usize,
    /// What is wrong.
    pub kind: OutputErrorKind,
}

/// What is wrong with the output.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OutputErrorKind {
    /// The output ends inside a table or block: truncated.
    #[error("the output ends inside the {0} (truncated)")]
    Truncated(&'static str),
    /// No "TOTAL RUN TIME" line: nec2c did not finish writing.
    #[error("no closing \"TOTAL RUN TIME\" line: nec2c did not finish (truncated output)")]
    Unfinished,
    /// A table heading is not what nec2c prints.
    #[error("unexpected heading in the {table}: {found:?}")]
    BadHeading {
        /// Which table.
        table: &'static str,
        /// The line.
        found: String,
    },
    /// A row has the wrong fields.
    #[error("bad row in the {table} (expected {expected}): {found:?}")]
    BadRow {
        /// Which table.
        table: &'static str,
        /// What a row holds.
        expected: &'static str,
        /// The line.
        found: String,
    },
    /// A number is not finite (nec2c prints `nan` when a solution fails).
    #[error("{field} in the {table} is not a finite number: {token:?}")]
    NotFinite {
        /// Which table.
        table: &'static str,
        /// Which field.
        field: &'static str,
        /// The text.
        token: String,
    },
    /// A pattern table with fewer or more rows than its RP card asked for.
    #[error("the pattern table has {rows} rows, its RP card asked for {expected}")]
    RowCount {
        /// Rows found.
        rows: usize,
        /// θ count × φ count of the card.
        expected: u64,
    },
    /// Currents, a power budget or a pattern before any solution.
    #[error("{0} before any ANTENNA INPUT PARAMETERS")]
    Orphan(&'static str),
}

const INPUTS: &str = "ANTENNA INPUT PARAMETERS table";
const CURRENTS: &str = "CURRENTS AND LOCATION table";
const POWER: &str = "POWER BUDGET block";
const PATTERN: &str = "RADIATION PATTERNS table";

struct Cursor<'a> {
    lines: Vec<&'a str>,
    /// Index of the next line to read (0-based).
    next: usize,
}

impl<'a> Cursor<'a> {
    fn line_no(&self) -> usize {
        self.next
    }

    fn err(&self, kind: OutputErrorKind) -> OutputError {
        OutputError {
            line: self.line_no(),
            kind,
        }
    }

    /// The next line, or a truncation error naming the block.
    fn take(&mut self, inside: &'static str) -> Result<&'a str, OutputError> {
        match self.lines.get(self.next) {
            Some(l) => {
                self.next += 1;
                Ok(l)
            }
            None => Err(OutputError {
                line: self.lines.len() + 1,
                kind: OutputErrorKind::Truncated(inside),
            }),
        }
    }

    /// The next non-blank line.
    fn take_nonblank(&mut self, inside: &'static str) -> Result<&'a str, OutputError> {
        loop {
            let l = self.take(inside)?;
            if !l.trim().is_empty() {
                return Ok(l);
            }
        }
    }

    /// The next line, which must contain every one of `words`.
    fn heading(&mut self, table: &'static str, words: &[&str]) -> Result<&'a str, OutputError> {
        let l = self.take_nonblank(table)?;
        if words.iter().all(|w| l.contains(w)) {
            Ok(l)
        } else {
            Err(self.err(OutputErrorKind::BadHeading {
                table,
                found: clip(l),
            }))
        }
    }
}

fn clip(l: &str) -> String {
    let t = l.trim();
    if t.chars().count() > 160 {
        let mut s: String = t.chars().take(160).collect();
        s.push('…');
        s
    } else {
        t.to_owned()
    }
}

fn number(
    c: &Cursor,
    table: &'static str,
    field: &'static str,
    token: &str,
    expected: &'static str,
    line: &str,
) -> Result<f64, OutputError> {
    match token.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(c.err(OutputErrorKind::NotFinite {
            table,
            field,
            token: clip(token),
        })),
        Err(_) => Err(c.err(OutputErrorKind::BadRow {
            table,
            expected,
            found: clip(line),
        })),
    }
}

fn integer(
    c: &Cursor,
    table: &'static str,
    token: &str,
    expected: &'static str,
    line: &str,
) -> Result<u32, OutputError> {
    token.parse::<u32>().map_err(|_| {
        c.err(OutputErrorKind::BadRow {
            table,
            expected,
            found: clip(line),
        })
    })
}

/// Parses a whole nec2c output file.
pub fn parse(text: &str) -> Result<NecOutput, OutputError> {
    let mut c = Cursor {
        lines: text.lines().collect(),
        next: 0,
    };
    let mut out = NecOutput::default();
    let mut frequency_mhz = None;
    let mut free_space = true;
    let mut rp_points: Option<u64> = None;
    let mut finished = false;
    while let Some(&line) = c.lines.get(c.next) {
        c.next += 1;
        if line.contains("TOTAL RUN TIME") {
            finished = true;
            continue;
        }
        if let Some(rest) = line.trim_start().strip_prefix("DATA CARD No:") {
            // "DATA CARD No:   3 RP   0     3     4  1000  0.00000E+00 ...": the echo of a card.
            let t: Vec<&str> = rest.split_whitespace().collect();
            if t.get(1) == Some(&"RP") {
                let n = |i: usize| t.get(i).and_then(|v| v.parse::<u64>().ok());
                rp_points = match (n(3), n(4)) {
                    (Some(nth), Some(nph)) => Some(nth.max(1) * nph.max(1)),
                    _ => None,
                };
            }
            continue;
        }
        let trimmed = line.trim();
        if trimmed.starts_with("FREQUENCY :") {
            // "FREQUENCY : 2.9979E+02 MHz"
            let v = trimmed
                .trim_start_matches("FREQUENCY :")
                .split_whitespace()
                .next()
                .and_then(|v| v.parse::<f64>().ok())
                .filter(|v| v.is_finite());
            match v {
                Some(v) => frequency_mhz = Some(v),
                None => {
                    return Err(c.err(OutputErrorKind::BadRow {
                        table: "FREQUENCY block",
                        expected: "FREQUENCY : <MHz> MHz",
                        found: clip(line),
                    }))
                }
            }
        } else if trimmed.contains("ANTENNA ENVIRONMENT") {
            let env = c.take_nonblank("ANTENNA ENVIRONMENT block")?;
            free_space = env.trim() == "FREE SPACE";
        } else if trimmed.contains("ANTENNA INPUT PARAMETERS") {
            let at = c.line_no();
            let inputs = input_table(&mut c)?;
            out.solutions.push(Solution {
                line: at,
                frequency_mhz,
                inputs,
                currents: Vec::new(),
                power: None,
                patterns: Vec::new(),
            });
        } else if trimmed.contains("CURRENTS AND LOCATION") {
            let at = c.line_no();
            let currents = current_table(&mut c)?;
            last(&mut out, at, "the CURRENTS AND LOCATION table")?.currents = currents;
        } else if trimmed.contains("POWER BUDGET") {
            let at = c.line_no();
            let power = power_block(&mut c)?;
            last(&mut out, at, "the POWER BUDGET block")?.power = Some(power);
        } else if trimmed.contains("RADIATION PATTERNS") {
            let at = c.line_no();
            let table = pattern_table(&mut c, at)?;
            if free_space {
                if let Some(expected) = rp_points {
                    if table.points.len() as u64 != expected {
                        return Err(OutputError {
                            line: c.line_no(),
                            kind: OutputErrorKind::RowCount {
                                rows: table.points.len(),
                                expected,
                            },
                        });
                    }
                }
            }
            last(&mut out, at, "a RADIATION PATTERNS table")?
                .patterns
                .push(table);
        }
    }
    if !finished {
        return Err(OutputError {
            line: c.lines.len() + 1,
            kind: OutputErrorKind::Unfinished,
        });
    }
    Ok(out)
}

fn last<'o>(
    out: &'o mut NecOutput,
    line: usize,
    what: &'static str,
) -> Result<&'o mut Solution, OutputError> {
    out.solutions.last_mut().ok_or(OutputError {
        line,
        kind: OutputErrorKind::Orphan(what),
    })
}

/// Rows until a blank line; `f` parses one (its tokens and the line).
fn rows<T>(
    c: &mut Cursor,
    table: &'static str,
    mut f: impl FnMut(&Cursor, &[&str], &str) -> Result<T, OutputError>,
) -> Result<Vec<T>, OutputError> {
    let mut out = Vec::new();
    loop {
        let l = c.take(table)?;
        if l.trim().is_empty() {
            return Ok(out);
        }
        let t: Vec<&str> = l.split_whitespace().collect();
        out.push(f(c, &t, l)?);
    }
}

fn input_table(c: &mut Cursor) -> Result<Vec<InputParameters>, OutputError> {
    c.heading(INPUTS, &["TAG", "SEG", "VOLTAGE", "CURRENT", "IMPEDANCE"])?;
    c.heading(INPUTS, &["No:", "REAL", "IMAGINARY"])?;
    const ROW: &str = "tag, segment and 9 numbers";
    rows(c, INPUTS, |c, t, l| {
        if t.len() != 11 {
            return Err(c.err(OutputErrorKind::BadRow {
                table: INPUTS,
                expected: ROW,
                found: clip(l),
            }));
        }
        let n = |i: usize, field| number(c, INPUTS, field, t[i], ROW, l);
        Ok(InputParameters {
            tag: integer(c, INPUTS, t[0], ROW, l)?,
            segment: integer(c, INPUTS, t[1], ROW, l)?,
            voltage: Complex64::new(n(2, "voltage")?, n(3, "voltage")?),
            current: Complex64::new(n(4, "current")?, n(5, "current")?),
            impedance: Complex64::new(n(6, "impedance")?, n(7, "impedance")?),
            admittance: Complex64::new(n(8, "admittance")?, n(9, "admittance")?),
            power_w: n(10, "power")?,
        })
    })
}

fn current_table(c: &mut Cursor) -> Result<Vec<SegmentCurrent>, OutputError> {
    c.heading(CURRENTS, &["DISTANCES IN WAVELENGTHS"])?;
    c.heading(CURRENTS, &["SEG", "TAG", "CURRENT"])?;
    c.heading(CURRENTS, &["No:", "REAL", "IMAGINARY"])?;
    const ROW: &str = "segment, tag and 8 numbers";
    rows(c, CURRENTS, |c, t, l| {
        if t.len() != 10 {
            return Err(c.err(OutputErrorKind::BadRow {
                table: CURRENTS,
                expected: ROW,
                found: clip(l),
            }));
        }
        let n = |i: usize, field| number(c, CURRENTS, field, t[i], ROW, l);
        Ok(SegmentCurrent {
            segment: integer(c, CURRENTS, t[0], ROW, l)?,
            tag: integer(c, CURRENTS, t[1], ROW, l)?,
            centre_wavelengths: [n(2, "x")?, n(3, "y")?, n(4, "z")?],
            length_wavelengths: n(5, "segment length")?,
            current: Complex64::new(n(6, "current")?, n(7, "current")?),
        })
    })
}

fn power_block(c: &mut Cursor) -> Result<PowerBudget, OutputError> {
    let mut v = [0.0; 5];
    for (slot, key) in v.iter_mut().zip([
        "INPUT POWER",
        "RADIATED POWER",
        "STRUCTURE LOSS",
        "NETWORK LOSS",
        "EFFICIENCY",
    ]) {
        let l = c.take_nonblank(POWER)?;
        let value = l
            .trim()
            .strip_prefix(key)
            .and_then(|r| r.trim_start().strip_prefix('='))
            .and_then(|r| r.split_whitespace().next());
        let Some(token) = value else {
            return Err(c.err(OutputErrorKind::BadRow {
                table: POWER,
                expected: "NAME = value unit",
                found: clip(l),
            }));
        };
        *slot = number(c, POWER, "power", token, "NAME = value unit", l)?;
    }
    Ok(PowerBudget {
        input_w: v[0],
        radiated_w: v[1],
        structure_loss_w: v[2],
        network_loss_w: v[3],
        efficiency_percent: v[4],
    })
}

fn pattern_table(c: &mut Cursor, at: usize) -> Result<PatternTable, OutputError> {
    let head = c.heading(PATTERN, &["ANGLES", "GAINS", "POLARIZATION"])?;
    let gain = if head.contains("DIRECTIVE GAINS") {
        GainKind::Directive
    } else if head.contains("POWER GAINS") {
        GainKind::Power
    } else {
        return Err(c.err(OutputErrorKind::BadHeading {
            table: PATTERN,
            found: clip(head),
        }));
    };
    let cols = c.heading(PATTERN, &["THETA", "PHI", "TOTAL"])?;
    let polarisation = if cols.contains("VERTC") && cols.contains("HORIZ") {
        Polarisation::VerticalHorizontal
    } else if cols.contains("MAJOR") && cols.contains("MINOR") {
        Polarisation::MajorMinor
    } else {
        return Err(c.err(OutputErrorKind::BadHeading {
            table: PATTERN,
            found: clip(cols),
        }));
    };
    c.heading(PATTERN, &["DEGREES", "DB", "VOLTS/M"])?;
    const ROW: &str = "θ, φ, 3 gains, axial ratio, tilt, [sense,] E_θ and E_φ magnitude and phase";
    let points = rows(c, PATTERN, |c, t, l| {
        let (sense, f): (Option<Sense>, Vec<&str>) = match t.len() {
            11 => (None, t.to_vec()),
            12 => {
                let s = match t[7] {
                    "LINEAR" => Sense::Linear,
                    "RIGHT" => Sense::Right,
                    "LEFT" => Sense::Left,
                    _ => {
                        return Err(c.err(OutputErrorKind::BadRow {
                            table: PATTERN,
                            expected: ROW,
                            found: clip(l),
                        }))
                    }
                };
                let mut f = t[..7].to_vec();
                f.extend_from_slice(&t[8..]);
                (Some(s), f)
            }
            _ => {
                return Err(c.err(OutputErrorKind::BadRow {
                    table: PATTERN,
                    expected: ROW,
                    found: clip(l),
                }))
            }
        };
        let n = |i: usize, field| number(c, PATTERN, field, f[i], ROW, l);
        Ok(PatternPoint {
            theta_deg: n(0, "theta")?,
            phi_deg: n(1, "phi")?,
            gain_a_db: n(2, "gain")?,
            gain_b_db: n(3, "gain")?,
            gain_total_db: n(4, "total gain")?,
            axial_ratio: n(5, "axial ratio")?,
            tilt_deg: n(6, "tilt")?,
            sense,
            e_theta: Polar {
                magnitude: n(7, "E(theta) magnitude")?,
                phase_deg: n(8, "E(theta) phase")?,
            },
            e_phi: Polar {
                magnitude: n(9, "E(phi) magnitude")?,
                phase_deg: n(10, "E(phi) phase")?,
            },
        })
    })?;
    Ok(PatternTable {
        line: at,
        gain,
        polarisation,
        points,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Real nec2c 1.3 outputs (Debian 1.3-4), captured from decks this module writes.
    const DIPOLE: &str = include_str!("testdata/dipole.out");
    const PAIR: &str = include_str!("testdata/pair.out");

    #[test]
    fn reads_the_half_wave_dipole() {
        let out = parse(DIPOLE).unwrap();
        assert_eq!(out.solutions.len(), 1);
        let s = &out.solutions[0];
        assert_eq!(s.frequency_mhz, Some(299.79));
        assert_eq!(s.inputs.len(), 1);
        let i = s.inputs[0];
        assert_eq!((i.tag, i.segment), (1, 11));
        assert_eq!(i.impedance, Complex64::new(79.656, 45.116));
        assert_eq!(s.currents.len(), 21);
        assert_eq!(
            s.currents[10].current,
            Complex64::new(9.5049e-3, -5.3834e-3)
        );
        let p = s.power.unwrap();
        assert_eq!((p.input_w, p.radiated_w), (4.7525e-3, 4.7525e-3));
        assert_eq!(p.efficiency_percent, 100.0);
        assert_eq!(s.patterns.len(), 1);
        let t = &s.patterns[0];
        assert_eq!(t.gain, GainKind::Directive);
        assert_eq!(t.polarisation, Polarisation::VerticalHorizontal);
        let broadside = t
            .points
            .iter()
            .find(|p| p.theta_deg == 0.0 && p.phi_deg == 90.0)
            .unwrap();
        assert_eq!(broadside.gain_total_db, 2.16);
        assert_eq!(broadside.sense, Some(Sense::Linear));
        let axis = t
            .points
            .iter()
            .find(|p| p.theta_deg == 90.0 && p.phi_deg == 90.0)
            .unwrap();
        assert_eq!(axis.gain_total_db, -999.99);
    }

    #[test]
    fn reads_every_run_of_the_pair() {
        let out = parse(PAIR).unwrap();
        // even, odd, tag 1 excited, tag 2 excited
        assert_eq!(out.solutions.len(), 4);
        assert_eq!(out.solutions[0].inputs.len(), 2);
        assert_eq!(
            out.solutions[1].inputs[1].voltage,
            Complex64::new(-1.0, 0.0)
        );
        assert_eq!(out.solutions[2].patterns.len(), 2);
        assert!(out.solutions[0].patterns.is_empty());
        let s = &out.solutions[2];
        assert!(s.power.unwrap().structure_loss_w > 0.0);
    }

    #[test]
    fn truncation_is_an_error_naming_the_line() {
        // Cut inside the pattern table: the table has no closing blank line.
        let at = DIPOLE.find("   90.00     90.00").unwrap();
        let cut = &DIPOLE[..at];
        let e = parse(cut).unwrap_err();
        assert_eq!(e.kind, OutputErrorKind::Truncated(PATTERN));
        assert_eq!(e.line, cut.lines().count() + 1);
        assert!(e
            .to_string()
            .starts_with(&format!("nec2c output line {}:", e.line)));
        // Cut in the middle of a number of an input row.
        let at = DIPOLE.find("7.9656E+01").unwrap() + 4;
        let e = parse(&DIPOLE[..at]).unwrap_err();
        assert!(
            matches!(e.kind, OutputErrorKind::BadRow { table: INPUTS, .. }),
            "{e}"
        );
        assert_eq!(e.line, DIPOLE[..at].lines().count());
        // Cut after a whole table: only the missing end says so.
        let at = DIPOLE.find("  DATA CARD No:   4 EN").unwrap();
        let e = parse(&DIPOLE[..at]).unwrap_err();
        assert_eq!(e.kind, OutputErrorKind::Unfinished);
    }

    #[test]
    fn a_short_pattern_table_is_an_error() {
        // Drop one row of the pattern table (and keep everything else).
        let row = DIPOLE
            .lines()
            .position(|l| l.starts_with("   45.00      0.00"))
            .unwrap();
        let text: String = DIPOLE
            .lines()
            .enumerate()
            .filter(|(i, _)| *i != row)
            .map(|(_, l)| format!("{l}\n"))
            .collect();
        let e = parse(&text).unwrap_err();
        assert!(matches!(e.kind, OutputErrorKind::RowCount { .. }), "{e}");
    }

    #[test]
    fn nan_is_an_error() {
        let text = DIPOLE.replacen("7.9656E+01", "nan", 1);
        let e = parse(&text).unwrap_err();
        assert!(matches!(e.kind, OutputErrorKind::NotFinite { .. }), "{e}");
    }

    #[test]
    fn empty_and_foreign_text_are_errors() {
        assert_eq!(parse("").unwrap_err().kind, OutputErrorKind::Unfinished);
        assert_eq!(parse("hello\n").unwrap_err().line, 2);
        let e = parse("  RADIATION PATTERNS\n ---- ANGLES ---- POWER GAINS POLARIZATION\n")
            .unwrap_err();
        assert_eq!(e.kind, OutputErrorKind::Truncated(PATTERN));
    }

    fn lines_of(text: &str) -> Vec<String> {
        text.lines().map(str::to_owned).collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..4096)) {
            let text = String::from_utf8_lossy(&bytes);
            let _ = parse(&text);
        }

        #[test]
        fn truncated_real_outputs_are_errors(cut in 0usize..100_000, pair in any::<bool>()) {
            let full = if pair { PAIR } else { DIPOLE };
            let mut cut = cut % full.len();
            while !full.is_char_boundary(cut) {
                cut -= 1;
            }
            let head = &full[..cut];
            // It parses only once the closing "TOTAL RUN TIME" line is in.
            match parse(head) {
                Ok(_) => prop_assert!(head.contains("TOTAL RUN TIME")),
                Err(e) => prop_assert!(e.line >= 1 && e.line <= head.lines().count() + 1),
            }
        }

        #[test]
        fn mangled_real_outputs_never_panic(
            edits in proptest::collection::vec((any::<u16>(), any::<u16>(), 0u8..4), 0..12),
            pair in any::<bool>(),
        ) {
            let mut lines = lines_of(if pair { PAIR } else { DIPOLE });
            for (a, b, op) in edits {
                if lines.is_empty() {
                    break;
                }
                let i = usize::from(a) % lines.len();
                let j = usize::from(b) % lines.len();
                match op {
                    0 => { lines.remove(i); }
                    1 => { let l = lines[j].clone(); lines.insert(i, l); }
                    2 => lines.swap(i, j),
                    _ => {
                        let l = &mut lines[i];
                        let k = usize::from(b) % (l.len() + 1);
                        if l.is_char_boundary(k) {
                            l.truncate(k);
                        }
                    }
                }
            }
            let _ = parse(&lines.join("\n"));
        }
    }
}
