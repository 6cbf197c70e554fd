//! `tagsight pattern dipole|pair --out FILE ...`: computes a pattern set with NEC2 (`nec2c`,
//! Debian package `nec2c`) and writes it as a pattern file ([`crate::antenna::file`]).
//!
//! - `pattern dipole`: a straight centre-fed dipole (default: a half-wave dipole of radius
//!   1e-4 λ, 21 segments), its input impedance and pattern.
//! - `pattern pair`: two tags side by side at `--spacing-m` (default the thesis' 4 cm), each a
//!   meandered dipole (default: [`MeanderDipole::e51_like`], the thesis' Impinj E51 outline) or
//!   a straight one (`--tag straight`); the isolated tag, the pair's two-port Z-matrix and each
//!   tag's embedded element pattern with the other terminated in its chip.
//!
//! The grid is azimuth × elevation in the array frame (x from tag 1 to tag 2, y along the
//! dipoles, z the board normal), `START:STEP:COUNT` in degrees, default the thesis' 46 × 23
//! (0:4:46 × 0:4:23). Prints a one-line JSON summary on stdout.

use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use serde::Serialize;

use crate::antenna::deck::AngleSteps;
use crate::antenna::geometry::{
    strip_equivalent_radius, wavelength_m, ChipImpedance, MeanderDipole, StraightDipole, TagModel,
    TagPair, THESIS_FREQUENCY_HZ, THESIS_SPACING_M,
};
use crate::antenna::pattern::{self, Geometry, Impedance, PatternGrid, PatternSpec};
use crate::antenna::{file, Nec2c};

/// Arguments of `tagsight pattern`.
#[derive(Debug, Clone, clap::Args)]
pub struct PatternArgs {
    /// What to compute.
    #[command(subcommand)]
    pub what: PatternCommand,
}

/// `dipole` or `pair`.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum PatternCommand {
    /// One straight dipole along y: impedance and pattern.
    Dipole {
        /// Length, m (default: half the wavelength).
        #[arg(long, value_name = "M")]
        length_m: Option<f64>,
        /// Wire radius, m (default: 1e-4 wavelengths).
        #[arg(long, value_name = "M")]
        wire_radius_m: Option<f64>,
        /// Segments (odd).
        #[arg(long, default_value_t = 21)]
        segments: u32,
        /// Options shared with `pair`.
        #[command(flatten)]
        common: Common,
    },
    /// Two tags side by side: two-port and embedded element patterns.
    Pair {
        /// Centre-to-centre spacing D, m.
        #[arg(long, value_name = "M", default_value_t = THESIS_SPACING_M)]
        spacing_m: f64,
        /// Each tag's antenna: `meander` (the parameters below) or `straight` (a half-wave
        /// dipole of --wire-radius-m, or 1e-4 wavelengths, 21 segments).
        #[arg(long, value_name = "KIND", default_value = "meander")]
        tag: TagKind,
        /// Meander: overall length, m.
        #[arg(long, value_name = "M")]
        length_m: Option<f64>,
        /// Meander: overall width, m.
        #[arg(long, value_name = "M")]
        width_m: Option<f64>,
        /// Meander: turns per arm.
        #[arg(long)]
        turns: Option<u32>,
        /// Printed trace width, m: the wire radius is a quarter of it.
        #[arg(long, value_name = "M", conflicts_with = "wire_radius_m")]
        trace_width_m: Option<f64>,
        /// Wire radius, m.
        #[arg(long, value_name = "M")]
        wire_radius_m: Option<f64>,
        /// Meander: feed section length, m.
        #[arg(long, value_name = "M")]
        feed_gap_m: Option<f64>,
        /// Meander: longest segment, m.
        #[arg(long, value_name = "M")]
        max_segment_m: Option<f64>,
        /// The chip terminating the other tag: `matched` (conjugate of the tag's own
        /// impedance), `short`, or `R,X` in ohms (e.g. `9.04,-182.23`).
        #[arg(long, value_name = "CHIP", default_value = "matched", value_parser = parse_chip)]
        chip: ChipImpedance,
        /// Options shared with `dipole`.
        #[command(flatten)]
        common: Common,
    },
}

/// A pair's tag antenna.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TagKind {
    /// A meandered dipole.
    Meander,
    /// A straight half-wave dipole.
    Straight,
}

/// Options of both commands.
#[derive(Debug, Clone, clap::Args)]
pub struct Common {
    /// The pattern file to write (JSON).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Frequency, MHz.
    #[arg(long, value_name = "MHZ", default_value_t = THESIS_FREQUENCY_HZ / 1e6)]
    pub frequency_mhz: f64,
    /// Azimuth angles, degrees: START:STEP:COUNT.
    #[arg(
        long,
        value_name = "START:STEP:COUNT",
        default_value = "0:4:46",
        value_parser = parse_steps,
        allow_hyphen_values = true
    )]
    pub azimuth: AngleSteps,
    /// Elevation angles, degrees, within -90..=90: START:STEP:COUNT.
    #[arg(
        long,
        value_name = "START:STEP:COUNT",
        default_value = "0:4:23",
        value_parser = parse_steps,
        allow_hyphen_values = true
    )]
    pub elevation: AngleSteps,
    /// Time limit for each nec2c run, s.
    #[arg(long, value_name = "S", default_value_t = 60.0)]
    pub timeout_s: f64,
    /// The solver program.
    #[arg(long, value_name = "PROGRAM", default_value = "nec2c")]
    pub nec2c: PathBuf,
}

fn parse_steps(s: &str) -> Result<AngleSteps, String> {
    let parts: Vec<&str> = s.split(':').collect();
    let [a, b, c] = parts.as_slice() else {
        return Err(format!("{s:?}: expected START:STEP:COUNT"));
    };
    let f = |t: &str| t.trim().parse::<f64>().map_err(|e| format!("{t:?}: {e}"));
    Ok(AngleSteps {
        start_deg: f(a)?,
        step_deg: f(b)?,
        count: c.trim().parse::<u32>().map_err(|e| format!("{c:?}: {e}"))?,
    })
}

fn parse_chip(s: &str) -> Result<ChipImpedance, String> {
    match s.trim() {
        "matched" => Ok(ChipImpedance::ConjugateMatch),
        "short" => Ok(ChipImpedance::Short),
        other => {
            let (r, x) = other
                .split_once(',')
                .ok_or_else(|| format!("{s:?}: expected matched, short or R,X"))?;
            let f = |t: &str| t.trim().parse::<f64>().map_err(|e| format!("{t:?}: {e}"));
            Ok(ChipImpedance::Ohms {
                resistance_ohm: f(r)?,
                reactance_ohm: f(x)?,
            })
        }
    }
}

/// The line printed on stdout.
#[derive(Debug, Serialize)]
struct Summary {
    out: String,
    geometry: &'static str,
    frequency_hz: f64,
    directions: usize,
    input_impedance: Impedance,
    peak_directivity_dbi: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pair: Option<PairSummary>,
    elapsed_s: f64,
}

#[derive(Debug, Serialize)]
struct PairSummary {
    chip_impedance: Impedance,
    z11: Impedance,
    z12: Impedance,
    toward_neighbour_dbi: [f64; 2],
    peak_directivity_dbi: [f64; 2],
}

fn peak_dbi(e: &pattern::ElementPattern) -> f64 {
    20.0 * e.max_voltage_gain().log10()
}

/// Runs `tagsight pattern`.
///
/// # Errors
/// Bad parameters (named), nec2c missing ("install Debian package nec2c") or failing, the file
/// not writable.
pub fn run(args: &PatternArgs) -> anyhow::Result<()> {
    let (geometry, common, kind) = match &args.what {
        PatternCommand::Dipole {
            length_m,
            wire_radius_m,
            segments,
            common,
        } => {
            let mut d = StraightDipole::half_wave(common.frequency_mhz * 1e6);
            d.length_m = length_m.unwrap_or(d.length_m);
            d.wire_radius_m = wire_radius_m.unwrap_or(d.wire_radius_m);
            d.segments = *segments;
            (
                Geometry::Single {
                    antenna: TagModel::StraightDipole(d),
                },
                common,
                "dipole",
            )
        }
        PatternCommand::Pair {
            spacing_m,
            tag,
            length_m,
            width_m,
            turns,
            trace_width_m,
            wire_radius_m,
            feed_gap_m,
            max_segment_m,
            chip,
            common,
        } => {
            let radius = wire_radius_m.or(trace_width_m.map(strip_equivalent_radius));
            let model = match tag {
                TagKind::Meander => {
                    let mut m = MeanderDipole::e51_like();
                    m.length_m = length_m.unwrap_or(m.length_m);
                    m.width_m = width_m.unwrap_or(m.width_m);
                    m.turns = turns.unwrap_or(m.turns);
                    m.wire_radius_m = radius.unwrap_or(m.wire_radius_m);
                    m.feed_gap_m = feed_gap_m.unwrap_or(m.feed_gap_m);
                    m.max_segment_m = max_segment_m.unwrap_or(m.max_segment_m);
                    m.chip = *chip;
                    TagModel::MeanderDipole(m)
                }
                TagKind::Straight => {
                    let f = common.frequency_mhz * 1e6;
                    let mut d = StraightDipole::half_wave(f);
                    d.length_m = length_m.unwrap_or(wavelength_m(f) / 2.0);
                    d.wire_radius_m = radius.unwrap_or(d.wire_radius_m);
                    d.chip = *chip;
                    TagModel::StraightDipole(d)
                }
            };
            (
                Geometry::Pair {
                    pair: TagPair {
                        tag: model,
                        spacing_m: *spacing_m,
                    },
                },
                common,
                "pair",
            )
        }
    };
    if !(common.timeout_s.is_finite() && common.timeout_s > 0.0) {
        anyhow::bail!("--timeout-s {}: must be > 0", common.timeout_s);
    }
    let spec = PatternSpec {
        geometry,
        frequency_hz: common.frequency_mhz * 1e6,
        grid: PatternGrid {
            azimuth: common.azimuth,
            elevation: common.elevation,
        },
    };
    let nec = Nec2c {
        program: common.nec2c.clone(),
        timeout: Duration::from_secs_f64(common.timeout_s),
    };
    // Wall-clock time of the computation, reported to the user: the right clock here.
    #[allow(clippy::disallowed_methods)]
    let start = std::time::Instant::now();
    let set = pattern::compute(&spec, &nec).context("pattern")?;
    #[allow(clippy::disallowed_methods)]
    let elapsed_s = start.elapsed().as_secs_f64();
    file::save(&common.out, &set).context("pattern")?;
    let summary = Summary {
        out: common.out.display().to_string(),
        geometry: kind,
        frequency_hz: spec.frequency_hz,
        directions: spec.grid.len(),
        input_impedance: set.isolated.input_impedance,
        peak_directivity_dbi: peak_dbi(&set.isolated),
        pair: set.pair.as_ref().map(|p| PairSummary {
            chip_impedance: p.chip_impedance,
            z11: p.two_port.z11,
            z12: p.two_port.z12,
            toward_neighbour_dbi: p.toward_neighbour_dbi,
            peak_directivity_dbi: [peak_dbi(&p.elements[0]), peak_dbi(&p.elements[1])],
        }),
        elapsed_s,
    };
    let mut out = std::io::stdout().lock();
    serde_json::to_writer(&mut out, &summary).context("writing the summary")?;
    writeln!(out).context("writing the summary")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_and_chips_parse() {
        assert_eq!(
            parse_steps("0:4:46").unwrap(),
            AngleSteps {
                start_deg: 0.0,
                step_deg: 4.0,
                count: 46
            }
        );
        assert!(parse_steps("0:4").is_err());
        assert!(parse_steps("0:4:-1").is_err());
        assert_eq!(
            parse_chip("matched").unwrap(),
            ChipImpedance::ConjugateMatch
        );
        assert_eq!(parse_chip("short").unwrap(), ChipImpedance::Short);
        assert_eq!(
            parse_chip("9.04,-182.23").unwrap(),
            ChipImpedance::Ohms {
                resistance_ohm: 9.04,
                reactance_ohm: -182.23
            }
        );
        assert!(parse_chip("9.04").is_err());
    }
}
