//! RF channel model of the scene simulator: what an Impinj R420 would measure for a tag in a
//! scene of antennas, reflectors and obstacles, and how the reader reports it.
//!
//! The simulator computes the world from the *full* channel and never from the estimators'
//! working approximations (see `docs/DESIGN.md`, "Simulation and sessions"). Equations of the
//! thesis (`shared/seed/thesis.txt`) that live here:
//!
//! | what | thesis | item |
//! |---|---|---|
//! | full backscatter channel, product form (first line) | Eq. 3.1 | [`backscatter_channel`], [`one_way_link`] |
//! | path amplitude `μ = g_A / d`, phase `2πfd/c` | Sec. 3.2.2 | [`one_way_link`] |
//! | NLOS: every obstructed segment times `μ_WX e^{jφ_WX}` | Eq. 3.8 | [`Obstacle`] |
//! | leakage `μ_l e^{jφ_l}`, `φ_l = 2πfτ_l` (+ per-port constant) | Eq. 3.1, 3.5, 3.13 | [`hardware_phase_rad`], [`leakage_term`] |
//! | tag term `μ_T e^{jφ_T}`, `φ_T = 2πfτ_T` | Eq. 3.1, 3.5; Sec. 5.5.1 | [`tag_phase_rad`], [`tag_term`] |
//! | RSSI from `|H|` with `P = η V²` | Eq. 3.3–3.4 | [`rssi_dbm_from_channel`], [`eta_watts`] |
//! | multipath RSSI/phase as a ratio of channels | Eq. 3.19 (3.3, 3.5) | [`multipath_terms`] |
//! | reported phase: sign reversal and π ambiguity (inverse of Eq. 3.6) | Eq. 3.6 | [`report`] |
//! | two-tag mutual coupling | NEC2 of the world's pair, not Eq. 5.1–5.7 | [`super::array_coupling`] |
//!
//! Eq. 3.2 (first order in the reflections), Eq. 3.14–3.18 (one dominant reflector and its
//! small-z approximation) are *not* used here: the tests derive them from the product form and
//! state the neglected second-order term.
//!
//! Sources of constants are written beside each one: "thesis" is `shared/seed/thesis.txt`,
//! "notes" is `shared/docs/impinj-llrp-notes.md` (statistics of real R420 logs), "assumed"
//! marks a value neither gives, with the reason.
//!
//! Conventions: SI units; a path of length `d` contributes phase `+2πfd/c` (the thesis' ch. 3
//! sign; ch. 5 writes `e^{-J…}` because it writes what a PR-ASK reader *reports*, i.e. after
//! the sign reversal that [`report`] applies). All functions are pure; randomness only enters
//! through the caller's RNG.

#![warn(missing_docs)]

use std::f64::consts::{FRAC_1_SQRT_2, PI, TAU};
use std::fmt;

use nalgebra::{Isometry3, Point3, Unit, Vector3};
use num_complex::Complex64;
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

// ---------------------------------------------------------------------------------------------
// Constants
// ---------------------------------------------------------------------------------------------

/// Speed of light in vacuum, m/s (SI, exact). The thesis' `c` (Sec. 3.2.2).
pub const SPEED_OF_LIGHT_MPS: f64 = 299_792_458.0;

/// China band channel 1, Hz (thesis Sec. 3.3.1 and 3.5.2; notes "Frequencies").
pub const CHINA_CHANNEL_1_HZ: f64 = 920.625e6;
/// China band channel spacing, Hz (thesis Sec. 3.3.1: 250 kHz; notes "Frequencies").
pub const CHINA_CHANNEL_SPACING_HZ: f64 = 250e3;
/// Number of China band channels (thesis Sec. 3.3.1: 16, 920.625–924.375 MHz).
pub const CHINA_CHANNEL_COUNT: u32 = 16;

/// Reader antenna gain, dBi: "two circularly polarized 8dBi-gain reader antennas" (thesis
/// Sec. 3.5.1; again Sec. 5.7.1).
pub const THESIS_ANTENNA_GAIN_DBI: f64 = 8.0;
/// Back-lobe level of the analytic patch pattern, dB below the peak. Assumed: the thesis gives
/// no front-to-back ratio; −20 dB is a typical figure for a patch on a ground plane. It only
/// matters for tags behind the antenna.
pub const PATCH_BACK_LOBE_DB: f64 = -20.0;
/// Exponent `q` of the power pattern `max(cos^q θ, b)` (front), `b` (back) that makes its
/// directivity exactly [`THESIS_ANTENNA_GAIN_DBI`] with `b` = [`PATCH_BACK_LOBE_DB`]
/// (efficiency taken as 1, so gain = directivity). Solved from the closed form in
/// [`AntennaPattern::directivity`]; without a back lobe it would be `2·10^0.8/2 − 1 = 2.155`
/// (`D = 2(q+1)`). Half-power beamwidth 85°; a uniformly illuminated 26 × 26 cm aperture
/// (thesis Sec. 3.5.1) would have `4πA/λ² = 9.0 dBi`, so 8 dBi is a plausible 79 % aperture
/// efficiency. Checked by a test that integrates the pattern numerically.
pub const THESIS_PATCH_Q: f64 = 2.267_244_277_627;
/// Far-field limit of the 26 cm antenna, m: `2D²/λ ≈ 42.25 cm` (thesis Sec. 3.5.3). Below it
/// the model here is the far-field formula extrapolated (informational; not enforced).
pub const THESIS_FAR_FIELD_MIN_M: f64 = 0.4225;

/// Tag antenna peak gain, dBi. Assumed "about 2 dBi": between a short dipole (1.76 dBi) and a
/// half-wave dipole (2.15 dBi), with radiation efficiency 1 as the thesis' own simulation takes
/// it (Sec. 5.4, "this efficiency ε is assumed to be 1").
pub const TAG_GAIN_DBI: f64 = 2.0;
/// One-way loss of the antenna cable and reader front end, dB. Assumed: the thesis does not
/// give it; 1 dB is a few metres of low-loss coax at 920 MHz. It sets `μ_l = 10^{−2·L/20}`.
pub const CABLE_LOSS_DB: f64 = 1.0;
/// Reverse-link (tag backscatter) loss, dB, that sets `μ_T = 10^{−L/20}`. Calibration,
/// assumed: chosen so that an H47 on boresight at 1 m with 30 dBm transmit power reads
/// −45 dBm (the middle of the −40…−50 dBm that R420s report there). Ideal backscatter
/// modulation loss alone (≈ 6–10 dB) would give about −30 dBm; the remainder (tag realised
/// gain below 2 dBi, chip mismatch, the reader's RSSI reference plane) is lumped here. Cross
/// checks, not fits: the notes' tags at 0.3–2.1 m fell mostly in the −45…−65 dBm bands, and
/// the read range this gives on boresight, 9.5 m, lies in the thesis' "6~10m" (Sec. 3.5.1).
pub const REVERSE_LINK_LOSS_DB: f64 = 23.5;
/// Tag chip read sensitivity, dBm (Impinj Monza 4 in the H47). Assumed −17.4 dBm: the value
/// the project's brief quotes; Impinj's Monza 4 datasheet (rev. 8/10) advertises −19.5 dBm
/// single-port and −22 dBm True3D as *best-case tag* figures, which we do not take.
pub const TAG_CHIP_SENSITIVITY_DBM: f64 = -17.4;
/// Maximum chip input power, dBm, above which a Monza 4 "may not respond" (Impinj support
/// article on Monza tags: +14 dBm). Reported in [`LinkBudget::tag_overdriven`] only: it is a
/// soft limit and the far-field formula is unreliable at the distances where it bites.
pub const TAG_MAX_INPUT_DBM: f64 = 14.0;
/// R420 maximum receive sensitivity, dBm. Assumed −84 dBm (Impinj's R420 datasheet figure as
/// quoted in the brief; neither the thesis nor the notes give it). LLRP's
/// `ReceiveSensitivityTableEntry` values are "dB relative to the maximum sensitivity"
/// (LLRP 1.0.1 §9.2.1.1), so the captured table {0, 10..50} means −84 dBm or −74…−34 dBm;
/// see [`reader_sensitivity_dbm`].
pub const READER_MAX_SENSITIVITY_DBM: f64 = -84.0;

/// One-way electrical length of cables and reader, m (notes, "Phase vs frequency": "about
/// 11-12.5 m of one-way electrical length"; midpoint).
pub const NOTES_ELECTRICAL_LENGTH_M: f64 = 11.75;
/// Default hardware delay `τ` in `φ_hw(f) = 2πfτ + c`, s. The phase of a one-way length `L`
/// seen round trip is `4πfL/c` (as for the tag distance), so `τ = 2L/c = 78.4 ns`
/// (73–83 ns for 11–12.5 m). Note: reading "τ ≈ L/c ≈ 37–42 ns" would halve the slope.
pub const NOTES_HARDWARE_DELAY_S: f64 = 2.0 * NOTES_ELECTRICAL_LENGTH_M / SPEED_OF_LIGHT_MPS;
/// Hardware delay implied by the thesis: `2π(τ_l+τ_T)(f16 − f1) ≈ 1.2 rad` over 3.75 MHz
/// (thesis Sec. 3.3.1, Eq. 3.13) gives `τ_l + τ_T ≈ 50.9 ns`. It disagrees with the notes
/// (1.85 rad over the same channels); the notes are the default (see the report).
pub const THESIS_HARDWARE_DELAY_S: f64 = 1.2 / (TAU * 15.0 * CHINA_CHANNEL_SPACING_HZ);
/// Tag delay `τ_T` in `φ_T = 2πfτ_T` (thesis Sec. 3.2.2), s: the smallest delay for which
/// `φ_T(920.625 MHz) = π`, the tag phase shift the thesis measured ("all approaches π", Sec.
/// 5.5.1: 3.02–3.13 rad, adopted as π in Sec. 5.7.2). Across the China band it moves
/// `φ_T` by only 0.013 rad.
pub const THESIS_TAG_DELAY_S: f64 = 1.0 / (2.0 * CHINA_CHANNEL_1_HZ);

/// Shortest path segment accepted, m. Below it the `1/d` amplitude is meaningless (and at 0
/// infinite); such a scene is rejected with [`ChannelError::DegenerateGeometry`].
pub const MIN_SEGMENT_M: f64 = 1e-3;

/// Raw phase units per turn of `ImpinjRFPhaseAngle` (notes: "u16 0..4095; radians = value ×
/// 2π / 4096").
pub const PHASE_RAW_PER_TURN: u16 = 4096;
/// Effective phase levels per turn: values 0..4094 with "the low bits mostly zero: an
/// effective step of ~0.006 rad" (notes, "Measured"), i.e. 2π/1024 = 0.00614 rad, every
/// fourth raw value. (The real reader sometimes sets the low bits; we never do.)
pub const PHASE_EFFECTIVE_LEVELS: u16 = 1024;

/// Median circular σ of the phase of a static tag per RSSI band, `(band centre dBm, rad)`
/// (notes, "Phase noise": 0.022 above −45 dBm, 0.057 at −55..−45, 0.13 at −65..−55, 0.47 below
/// −65). Band centres −40/−70 for the open-ended bands are assumed. These are *observed*
/// medians of per-group estimates; [`ReportModel::r420_notes`] turns them into noise levels.
pub const NOTES_PHASE_SIGMA_BANDS: [(f64, f64); 4] =
    [(-40.0, 0.022), (-50.0, 0.057), (-60.0, 0.13), (-70.0, 0.47)];
/// Doppler σ of a static tag per RSSI band, `(band centre dBm, Hz)` (notes, "Doppler of a
/// static tag": "std ~7 Hz at good signal, ~11 Hz above −55 dBm, 44 Hz at −65..−55, 78 Hz
/// below −65 dBm"; read as bands >−45, −55..−45, −65..−55, <−65 like the phase bands).
pub const NOTES_DOPPLER_SIGMA_BANDS: [(f64, f64); 4] =
    [(-40.0, 7.0), (-50.0, 11.0), (-60.0, 44.0), (-70.0, 78.0)];
/// Mean Doppler of a static tag, Hz (notes: "mean +9.6 Hz"). Modelled as a bias: it is what
/// the real reader reports, an estimator that trusts Doppler must cope with it.
pub const NOTES_DOPPLER_BIAS_HZ: f64 = 9.6;
/// Fraction of reads about π away from their group's mean (notes, "π jumps": 0.23 %).
pub const NOTES_PI_JUMP_FRACTION: f64 = 0.0023;
/// Fraction of groups containing a π jump (notes: 2.9 %), used only as a cross check.
pub const NOTES_PI_JUMP_GROUP_FRACTION: f64 = 0.029;
/// Probability that a PR-ASK/PSK read reports the true phase plus π. Assumed 1/2: the thesis
/// (Sec. 3.2.2) and notes ("Reader modes") say only "the true phase or the true phase plus π";
/// with no rate given, 1/2 is the maximum-entropy choice and the worst case for an estimator
/// that does not apply Eq. 3.6.
pub const PR_ASK_PI_PROBABILITY: f64 = 0.5;
/// Median within-channel RSSI standard deviation, dB (notes, "RSSI": "std median 0.44 dB").
pub const NOTES_RSSI_SIGMA_DB: f64 = 0.44;
/// The reader's RSSI resolution, dB (notes, "RSSI": "the reader's own resolution is 0.5 dB").
pub const RSSI_RESOLUTION_DB: f64 = 0.5;
/// Reads in one of the notes' groups (one tag, antenna and channel visit): 0.204 s dwell
/// (notes, "Hopping") × 69.7 reads/s (notes, "Read rate") = 14.2. Consistent with the jump
/// figures: 1 − (1 − 0.0023)^14 = 3.2 % of groups, the notes saw 2.9 %.
pub const NOTES_GROUP_READS: usize = 14;
/// Median of a 14-read group's standard deviation (divisor n) over the true σ:
/// `sqrt(median χ²₁₃ / 14) = 0.939` (Wilson–Hilferty). The notes quote such medians, so the
/// simulator's noise is the quoted figure divided by this factor.
pub const GROUP_MEDIAN_STD_FACTOR: f64 = 0.939;
/// Median change of a channel's mean phase when it is revisited 10 s later, rad (notes,
/// "Phase vs frequency": "a median 0.04 rad").
pub const NOTES_REVISIT_MEDIAN_SHIFT_RAD: f64 = 0.04;

/// Tag spacing of the thesis' two-tag array, m (thesis Sec. 5.7.2: "set to 4 cm").
pub const THESIS_TAG_SPACING_M: f64 = 0.04;

// ---------------------------------------------------------------------------------------------
// Errors
// ---------------------------------------------------------------------------------------------

/// Why a channel quantity could not be computed from the scene given.
#[derive(Debug, Clone, PartialEq)]
pub enum ChannelError {
    /// A scene value was NaN or infinite.
    NonFinite {
        /// Which value.
        what: &'static str,
    },
    /// A frequency was not positive.
    InvalidFrequency {
        /// The frequency, Hz.
        f_hz: f64,
    },
    /// A parameter was outside its documented range.
    OutOfRange {
        /// Which parameter.
        what: &'static str,
        /// Its value.
        value: f64,
    },
    /// A direction vector had zero length.
    ZeroDirection {
        /// Which vector.
        what: &'static str,
    },
    /// Two points of a path were closer than [`MIN_SEGMENT_M`].
    DegenerateGeometry {
        /// Which segment.
        what: &'static str,
        /// Its length, m.
        distance_m: f64,
    },
    /// Eq. 5.2 divides by the responding tag's gain toward the reader, which is zero here.
    PatternNull,
    /// An LLRP `ModeIdentifier` this model does not know.
    UnknownModeIdentifier(u32),
}

impl fmt::Display for ChannelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFinite { what } => write!(f, "{what} is not finite"),
            Self::InvalidFrequency { f_hz } => write!(f, "frequency {f_hz} Hz is not positive"),
            Self::OutOfRange { what, value } => write!(f, "{what} = {value} is out of range"),
            Self::ZeroDirection { what } => write!(f, "{what} has zero length"),
            Self::DegenerateGeometry { what, distance_m } => write!(
                f,
                "{what} is {distance_m} m long, shorter than the {MIN_SEGMENT_M} m minimum"
            ),
            Self::PatternNull => write!(
                f,
                "the responding tag has a pattern null toward the reader (Eq. 5.2 undefined)"
            ),
            Self::UnknownModeIdentifier(id) => write!(f, "unknown reader ModeIdentifier {id}"),
        }
    }
}

impl std::error::Error for ChannelError {}

fn finite(value: f64, what: &'static str) -> Result<f64, ChannelError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(ChannelError::NonFinite { what })
    }
}

fn finite_point(p: &Point3<f64>, what: &'static str) -> Result<(), ChannelError> {
    if p.coords.iter().all(|c| c.is_finite()) {
        Ok(())
    } else {
        Err(ChannelError::NonFinite { what })
    }
}

/// Re-normalises a deserialised unit vector (serde does not), rejecting NaN and zero.
fn unit(v: &Unit<Vector3<f64>>, what: &'static str) -> Result<Vector3<f64>, ChannelError> {
    let inner = v.into_inner();
    if !inner.iter().all(|c| c.is_finite()) {
        return Err(ChannelError::NonFinite { what });
    }
    let n = inner.norm();
    if n < 1e-12 {
        return Err(ChannelError::ZeroDirection { what });
    }
    Ok(inner / n)
}

fn coefficient(mu: f64, what: &'static str) -> Result<f64, ChannelError> {
    let mu = finite(mu, what)?;
    if (0.0..=1.0).contains(&mu) {
        Ok(mu)
    } else {
        Err(ChannelError::OutOfRange { what, value: mu })
    }
}

fn frequency(f_hz: f64) -> Result<f64, ChannelError> {
    let f_hz = finite(f_hz, "frequency")?;
    if f_hz > 0.0 {
        Ok(f_hz)
    } else {
        Err(ChannelError::InvalidFrequency { f_hz })
    }
}

fn segment(
    a: &Point3<f64>,
    b: &Point3<f64>,
    what: &'static str,
) -> Result<(f64, Vector3<f64>), ChannelError> {
    let v = b - a;
    let d = v.norm();
    if d < MIN_SEGMENT_M {
        return Err(ChannelError::DegenerateGeometry {
            what,
            distance_m: d,
        });
    }
    Ok((d, v / d))
}

fn db_to_amplitude(db: f64) -> f64 {
    10f64.powf(db / 20.0)
}

/// Lowest power any function here returns, dBm: a zero channel gives this finite,
/// serialisable number instead of −∞ (anything below −200 dBm is unreadable anyway).
pub const POWER_FLOOR_DBM: f64 = -300.0;

/// `10·log10(x)`, −∞ for `x = 0` (callers clamp to [`POWER_FLOOR_DBM`]).
fn power_db(x: f64) -> f64 {
    10.0 * x.log10()
}

// ---------------------------------------------------------------------------------------------
// Scene inputs
// ---------------------------------------------------------------------------------------------

/// Normalised power pattern of a reader antenna (peak 1); its peak gain is
/// [`Antenna::gain_dbi`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum AntennaPattern {
    /// `max(cos^q θ, b)` in front (θ from boresight), `b = 10^{back_lobe_db/10}` behind.
    CosQ {
        /// Exponent of the power pattern.
        q: f64,
        /// Back-lobe level, dB (≤ 0).
        back_lobe_db: f64,
    },
    /// The same gain in every direction.
    Isotropic,
}

impl AntennaPattern {
    /// The thesis' 8 dBi, 26 × 26 cm circularly polarised patch (Sec. 3.5.1) as a cos^q
    /// pattern with `q` = [`THESIS_PATCH_Q`] and a [`PATCH_BACK_LOBE_DB`] back lobe.
    pub const fn thesis_patch() -> Self {
        Self::CosQ {
            q: THESIS_PATCH_Q,
            back_lobe_db: PATCH_BACK_LOBE_DB,
        }
    }

    /// A cos^q pattern whose directivity is `gain_dbi` (efficiency 1), `q` found by bisection
    /// on the closed form of [`Self::directivity`].
    ///
    /// # Errors
    /// [`ChannelError::OutOfRange`] if no `q` in [1e-3, 1e4] reaches the gain (a hemisphere
    /// pattern cannot go below ~3 dBi) or the back lobe is positive.
    pub fn cos_q_for_gain(gain_dbi: f64, back_lobe_db: f64) -> Result<Self, ChannelError> {
        let target = 10f64.powf(finite(gain_dbi, "gain_dbi")? / 10.0);
        let back_lobe_db = finite(back_lobe_db, "back_lobe_db")?;
        if back_lobe_db > 0.0 {
            return Err(ChannelError::OutOfRange {
                what: "back_lobe_db",
                value: back_lobe_db,
            });
        }
        let d = |q: f64| Self::CosQ { q, back_lobe_db }.directivity();
        let (mut lo, mut hi) = (1e-3, 1e4);
        if !(d(lo) <= target && target <= d(hi)) {
            return Err(ChannelError::OutOfRange {
                what: "gain_dbi",
                value: gain_dbi,
            });
        }
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if d(mid) < target {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Ok(Self::CosQ {
            q: 0.5 * (lo + hi),
            back_lobe_db,
        })
    }

    /// Normalised power pattern at angle θ from boresight, given `cos θ`.
    pub fn power(&self, cos_theta: f64) -> f64 {
        match *self {
            Self::Isotropic => 1.0,
            Self::CosQ { q, back_lobe_db } => {
                let b = 10f64.powf(back_lobe_db / 10.0);
                if cos_theta > 0.0 {
                    cos_theta.min(1.0).powf(q).max(b)
                } else {
                    b
                }
            }
        }
    }

    /// Directivity (linear) of the pattern: `4π / ∫P dΩ`. For cos^q with floor `b`, with
    /// `c_b = b^{1/q}` the cosine where `cos^q θ = b`:
    /// `∫P dΩ = 2π[(1 − b·c_b)/(q+1) + b(1 + c_b)]`, so `D = 2/[(1 − b·c_b)/(q+1) + b(1 + c_b)]`
    /// (`D = 2(q+1)` without a back lobe).
    pub fn directivity(&self) -> f64 {
        match *self {
            Self::Isotropic => 1.0,
            Self::CosQ { q, back_lobe_db } => {
                let b = 10f64.powf(back_lobe_db / 10.0);
                let cb = b.powf(1.0 / q);
                2.0 / ((1.0 - b * cb) / (q + 1.0) + b * (1.0 + cb))
            }
        }
    }

    fn validate(&self) -> Result<(), ChannelError> {
        if let Self::CosQ { q, back_lobe_db } = *self {
            let q = finite(q, "pattern q")?;
            if q <= 0.0 {
                return Err(ChannelError::OutOfRange {
                    what: "pattern q",
                    value: q,
                });
            }
            if finite(back_lobe_db, "back_lobe_db")? > 0.0 {
                return Err(ChannelError::OutOfRange {
                    what: "back_lobe_db",
                    value: back_lobe_db,
                });
            }
        }
        Ok(())
    }
}

/// What lies between the reader's transmitter and its receiver for one antenna port: cable and
/// reader circuits, the thesis' leakage path `A_T → A_R` (Eq. 3.1, `μ_l e^{jφ_l}`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AntennaPort {
    /// `τ` of `φ_hw(f) = 2πfτ + c`, s. Default [`NOTES_HARDWARE_DELAY_S`].
    pub delay_s: f64,
    /// `c` of `φ_hw(f) = 2πfτ + c`, rad: differs per port (notes "Frequencies"); a scene should
    /// draw it per port, default 0.
    pub phase_offset_rad: f64,
    /// One-way loss, dB. Default [`CABLE_LOSS_DB`].
    pub cable_loss_db: f64,
}

impl Default for AntennaPort {
    fn default() -> Self {
        Self {
            delay_s: NOTES_HARDWARE_DELAY_S,
            phase_offset_rad: 0.0,
            cable_loss_db: CABLE_LOSS_DB,
        }
    }
}

/// A monostatic reader antenna (thesis Fig. 3.2: `A_T` and `A_R` at one place).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Antenna {
    /// Phase centre, m.
    pub position: Point3<f64>,
    /// Direction of the main beam.
    pub boresight: Unit<Vector3<f64>>,
    /// Peak gain, dBi (thesis Sec. 3.5.1: 8 dBi).
    pub gain_dbi: f64,
    /// Normalised pattern.
    pub pattern: AntennaPattern,
    /// Cable and reader behind this port.
    pub port: AntennaPort,
}

impl Antenna {
    /// The thesis' antenna (8 dBi circularly polarised patch) with the default port.
    pub fn thesis(position: Point3<f64>, boresight: Unit<Vector3<f64>>) -> Self {
        Self {
            position,
            boresight,
            gain_dbi: THESIS_ANTENNA_GAIN_DBI,
            pattern: AntennaPattern::thesis_patch(),
            port: AntennaPort::default(),
        }
    }

    fn validate(&self) -> Result<Vector3<f64>, ChannelError> {
        finite_point(&self.position, "antenna position")?;
        finite(self.gain_dbi, "antenna gain_dbi")?;
        finite(self.port.delay_s, "port delay_s")?;
        finite(self.port.phase_offset_rad, "port phase_offset_rad")?;
        finite(self.port.cable_loss_db, "port cable_loss_db")?;
        self.pattern.validate()?;
        unit(&self.boresight, "antenna boresight")
    }
}

/// Voltage gain of the antenna toward unit direction `u`: `10^{G/20}·sqrt(P(θ))`.
fn antenna_voltage_gain(antenna: &Antenna, boresight: &Vector3<f64>, u: &Vector3<f64>) -> f64 {
    db_to_amplitude(antenna.gain_dbi) * antenna.pattern.power(boresight.dot(u)).sqrt()
}

/// The tag antenna types of the thesis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TagKind {
    /// Impinj H47 dual dipole: "almost isotropic with the same gain in all directions"
    /// (thesis Sec. 5.7.1; Sec. 3.5.4 "omni-directional"). Modelled isotropic with a fixed
    /// 3 dB circular-to-linear polarisation loss and no orientation-dependent phase (its
    /// polarisation behaviour is not documented); `orientation` is ignored.
    DualDipole,
    /// Single dipole (Impinj E51, Alien AZ-9640): voltage pattern `sin θ` from the dipole axis,
    /// plus the circular-polarisation phase of its roll about the line of sight (thesis Eq.
    /// 5.2's `μ_{A,T}`, `θ_{A,T}`).
    SingleDipole,
}

/// Electrical properties of a tag: the thesis' `μ_T`, `φ_T` (Eq. 3.1) and the link budget.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TagElectrical {
    /// Peak gain, dBi. Default [`TAG_GAIN_DBI`].
    pub gain_dbi: f64,
    /// Reverse-link loss, dB: `μ_T = 10^{−L/20}`. Default [`REVERSE_LINK_LOSS_DB`].
    pub reverse_link_loss_db: f64,
    /// `τ_T` of `φ_T = 2πfτ_T`, s. Default [`THESIS_TAG_DELAY_S`].
    pub delay_s: f64,
    /// Chip read sensitivity, dBm. Default [`TAG_CHIP_SENSITIVITY_DBM`].
    pub chip_sensitivity_dbm: f64,
}

impl Default for TagElectrical {
    fn default() -> Self {
        Self {
            gain_dbi: TAG_GAIN_DBI,
            reverse_link_loss_db: REVERSE_LINK_LOSS_DB,
            delay_s: THESIS_TAG_DELAY_S,
            chip_sensitivity_dbm: TAG_CHIP_SENSITIVITY_DBM,
        }
    }
}

/// A passive UHF tag.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Tag {
    /// Centre, m.
    pub position: Point3<f64>,
    /// Dipole axis (for [`TagKind::DualDipole`], one of its two dipoles; unused).
    pub orientation: Unit<Vector3<f64>>,
    /// Antenna type.
    pub kind: TagKind,
    /// Gains, losses, delay, sensitivity.
    pub electrical: TagElectrical,
}

impl Tag {
    /// An Impinj H47 (dual dipole, Monza 4) with default electrical properties.
    pub fn h47(position: Point3<f64>, orientation: Unit<Vector3<f64>>) -> Self {
        Self {
            position,
            orientation,
            kind: TagKind::DualDipole,
            electrical: TagElectrical::default(),
        }
    }

    /// A single-dipole tag (e.g. Impinj E51) with dipole axis `axis`.
    pub fn single_dipole(position: Point3<f64>, axis: Unit<Vector3<f64>>) -> Self {
        Self {
            position,
            orientation: axis,
            kind: TagKind::SingleDipole,
            electrical: TagElectrical::default(),
        }
    }

    fn validate(&self) -> Result<Vector3<f64>, ChannelError> {
        finite_point(&self.position, "tag position")?;
        finite(self.electrical.gain_dbi, "tag gain_dbi")?;
        finite(
            self.electrical.reverse_link_loss_db,
            "tag reverse_link_loss_db",
        )?;
        finite(self.electrical.delay_s, "tag delay_s")?;
        finite(
            self.electrical.chip_sensitivity_dbm,
            "tag chip_sensitivity_dbm",
        )?;
        unit(&self.orientation, "tag orientation")
    }
}

/// A point scatterer `W` (thesis Fig. 3.2): the path `A → W → T` has length `|A−W| + |W−T|`
/// and amplitude `μ_W·g_A/d` (Sec. 3.2.2: `μ_i = g_A/d_i` with `d_i` the whole path, the
/// spreading of a specular image source; a true point scatterer would fall as `1/(d₁d₂)`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reflector {
    /// Position, m.
    pub position: Point3<f64>,
    /// `μ_W` in [0, 1] (thesis Sec. 3.2.2).
    pub mu: f64,
    /// `φ_W`, rad.
    pub phi: f64,
}

/// A flat rectangular reflector (a wall, a floor, a desk top): by the image method its
/// contribution to thesis Eq. 3.1 is one [`Reflector`] at the *specular point* of each
/// antenna–tag pair ([`specular_point`]), the point where the path `A → wall → T` obeys the
/// law of reflection. Its length `|A−S| + |S−T|` equals the distance from the antenna's mirror
/// image to the tag, and the reflector path's `μ_W·g_A/d` spreading (Sec. 3.2.2) is exactly
/// that of an image source, so a wall needs no channel code of its own.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarReflector {
    /// Centre of the rectangle, m.
    pub center: Point3<f64>,
    /// Unit normal of the reflecting side.
    pub normal: Unit<Vector3<f64>>,
    /// Unit in-plane axes of the rectangle (orthogonal to `normal` and to each other).
    pub axes: [Unit<Vector3<f64>>; 2],
    /// Half extents along `axes`, m.
    pub half_size_m: [f64; 2],
    /// `μ_W` in [0, 1].
    pub mu: f64,
    /// `φ_W`, rad.
    pub phi: f64,
}

/// Closer than this to a wall's plane (m), a tag is taken to be *mounted* on it: its reflection
/// is not added. A dipole a few millimetres from a surface is in that surface's near field
/// (λ/2π ≈ 5 cm at 920 MHz), where the far-field image method does not hold; the effect of the
/// mounting surface is part of the tag's (unmodelled) detuning, as for the tags on the cart
/// scene's boards (Sec. 4.7.1).
pub const WALL_NEAR_FIELD_M: f64 = 0.05;

/// The specular point on `wall` of the path from `a` to `t` (image method): `None` when either
/// end is not in front of the reflecting side, the tag is within [`WALL_NEAR_FIELD_M`] of the
/// plane, or the point falls outside the rectangle (the wall is too small to reflect that
/// pair). With `d_a`, `d_t` the two ends' heights above the plane and `a'` the mirror image of
/// `a`, the point is `a' + (t − a')·d_a/(d_a + d_t)`.
pub fn specular_point(
    a: &Point3<f64>,
    t: &Point3<f64>,
    wall: &PlanarReflector,
) -> Option<Point3<f64>> {
    let n = wall.normal.into_inner();
    let d_a = (a - wall.center).dot(&n);
    let d_t = (t - wall.center).dot(&n);
    if !(d_a > 0.0 && d_t >= WALL_NEAR_FIELD_M) {
        return None;
    }
    let mirror = a - 2.0 * d_a * n;
    let p = mirror + (t - mirror) * (d_a / (d_a + d_t));
    let local = p - wall.center;
    let inside = wall
        .axes
        .iter()
        .zip(wall.half_size_m)
        .all(|(axis, half)| local.dot(axis).abs() <= half);
    (inside && p.coords.iter().all(|c| c.is_finite())).then_some(p)
}

/// A box that signals pass *through* (NLOS, thesis Sec. 3.2.3): every path segment that
/// crosses it (or starts or ends inside it) is multiplied by `μ_WX e^{jφ_WX}` (Eq. 3.8; a
/// round trip through it therefore by `μ_WX² e^{2jφ_WX}`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Obstacle {
    /// Local-to-world pose; the box is centred at its origin.
    pub pose: Isometry3<f64>,
    /// Edge lengths along the local x, y, z axes, m.
    pub size: Vector3<f64>,
    /// `μ_WX` in [0, 1].
    pub mu: f64,
    /// `φ_WX`, rad.
    pub phi: f64,
}

impl Obstacle {
    fn validate(&self) -> Result<(), ChannelError> {
        coefficient(self.mu, "obstacle mu")?;
        finite(self.phi, "obstacle phi")?;
        let t = self.pose.translation.vector;
        let r = self.pose.rotation.coords;
        if !t.iter().chain(r.iter()).all(|c| c.is_finite()) {
            return Err(ChannelError::NonFinite {
                what: "obstacle pose",
            });
        }
        for &s in self.size.iter() {
            if finite(s, "obstacle size")? < 0.0 {
                return Err(ChannelError::OutOfRange {
                    what: "obstacle size",
                    value: s,
                });
            }
        }
        Ok(())
    }

    /// Whether segment `a → b` meets the box (slab test in the box frame).
    fn crossed_by(&self, a: &Point3<f64>, b: &Point3<f64>) -> bool {
        let pa = self.pose.inverse_transform_point(a);
        let pb = self.pose.inverse_transform_point(b);
        let d = pb - pa;
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for i in 0..3 {
            let h = 0.5 * self.size[i];
            if d[i].abs() < 1e-15 {
                if pa[i] < -h || pa[i] > h {
                    return false;
                }
            } else {
                let (mut ta, mut tb) = ((-h - pa[i]) / d[i], (h - pa[i]) / d[i]);
                if ta > tb {
                    std::mem::swap(&mut ta, &mut tb);
                }
                t0 = t0.max(ta);
                t1 = t1.min(tb);
                if t0 > t1 {
                    return false;
                }
            }
        }
        true
    }
}

/// Product of `μ_WX e^{jφ_WX}` over the obstacles segment `a → b` crosses (thesis Eq. 3.8).
fn obstacle_factor(a: &Point3<f64>, b: &Point3<f64>, obstacles: &[Obstacle]) -> Complex64 {
    obstacles
        .iter()
        .filter(|o| o.crossed_by(a, b))
        .fold(Complex64::new(1.0, 0.0), |acc, o| {
            acc * Complex64::from_polar(o.mu, o.phi)
        })
}

// ---------------------------------------------------------------------------------------------
// Hardware and tag terms
// ---------------------------------------------------------------------------------------------

/// Hardware phase of an antenna port, `φ_hw(f) = φ_l(f) = 2πfτ + c` (thesis Sec. 3.2.2
/// "φ_l = 2πfτ_l", Eq. 3.13; notes "Phase vs frequency": linear in f per port).
pub fn hardware_phase_rad(f_hz: f64, port: &AntennaPort) -> f64 {
    TAU * f_hz * port.delay_s + port.phase_offset_rad
}

/// Tag phase, `φ_T(f) = 2πfτ_T` (thesis Sec. 3.2.2; ≈ π at 920.625 MHz per Sec. 5.5.1).
pub fn tag_phase_rad(f_hz: f64, tag: &TagElectrical) -> f64 {
    TAU * f_hz * tag.delay_s
}

/// Leakage term `h_{A_T→A_R} = μ_l e^{jφ_l}` of thesis Eq. 3.1: the round trip through cable
/// and reader, `μ_l = 10^{−2L/20}` for one-way loss `L`.
pub fn leakage_term(f_hz: f64, port: &AntennaPort) -> Complex64 {
    Complex64::from_polar(
        db_to_amplitude(-2.0 * port.cable_loss_db),
        hardware_phase_rad(f_hz, port),
    )
}

/// Tag term `h_T = μ_T e^{jφ_T}` of thesis Eq. 3.1, `μ_T = 10^{−L/20}` for the reverse-link
/// loss `L`.
pub fn tag_term(f_hz: f64, tag: &TagElectrical) -> Complex64 {
    Complex64::from_polar(
        db_to_amplitude(-tag.reverse_link_loss_db),
        tag_phase_rad(f_hz, tag),
    )
}

// ---------------------------------------------------------------------------------------------
// Polarisation and tag patterns
// ---------------------------------------------------------------------------------------------

/// A fixed unit vector perpendicular to the boresight: the antenna's polarisation reference.
/// Any choice only adds a constant to the phase, indistinguishable from the port's `c`.
fn polarisation_reference(boresight: &Vector3<f64>) -> Vector3<f64> {
    let axes = [Vector3::x(), Vector3::y(), Vector3::z()];
    let mut best = axes[0];
    for axis in axes {
        if axis.dot(boresight).abs() < best.dot(boresight).abs() {
            best = axis;
        }
    }
    (best - best.dot(boresight) * boresight).normalize()
}

/// The circularly polarised field `(x̂ + j·s·ŷ)/√2` of a wave travelling along `prop`, its
/// basis carried over from the antenna's reference. `s = +1` on paths leaving the antenna; a
/// single bounce reverses the sense (`s = −1`). Which sense a real antenna has is not
/// documented (the thesis says "circularly polarized"), so the sign of the roll phase is an
/// assumption.
fn circular_basis(boresight: &Vector3<f64>, prop: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let r = polarisation_reference(boresight);
    let mut x = r - r.dot(prop) * prop;
    if x.norm() < 1e-9 {
        x = boresight - boresight.dot(prop) * prop;
    }
    if x.norm() < 1e-9 {
        x = prop.cross(&Vector3::x());
        if x.norm() < 1e-9 {
            x = prop.cross(&Vector3::y());
        }
    }
    let x = x.normalize();
    (x, prop.cross(&x))
}

/// The field `(x̂ + j·ŷ)/√2` the antenna sends along `prop` on its direct path (sense +1,
/// [`circular_basis`]), world frame, this module's convention: what the array coupling of
/// [`super::array_coupling`] projects a pattern on.
pub fn direct_path_polarisation(antenna: &Antenna, prop: &Vector3<f64>) -> Vector3<Complex64> {
    let (x, y) = circular_basis(&antenna.boresight, prop);
    Vector3::from_fn(|i, _| Complex64::new(x[i], y[i]) * FRAC_1_SQRT_2)
}

/// Complex voltage the tag's port sees from a unit circularly polarised wave travelling
/// along `prop` with sense `sense` (±1): `g_T·(E·â)`. For a single dipole `|E·â| = sin θ/√2`
/// (the 3 dB circular-to-linear loss) and `arg = s·ψ`, ψ the dipole's roll about `prop`; a
/// round trip gives `sin²θ/2·e^{2jsψ}`, thesis Eq. 5.2's `μ²_{A,T} e^{2jθ_{A,T}}`.
fn tag_receive_factor(
    tag: &Tag,
    axis: &Vector3<f64>,
    boresight: &Vector3<f64>,
    prop: &Vector3<f64>,
    sense: f64,
) -> Complex64 {
    let g = db_to_amplitude(tag.electrical.gain_dbi);
    match tag.kind {
        TagKind::DualDipole => Complex64::new(g * FRAC_1_SQRT_2, 0.0),
        TagKind::SingleDipole => {
            let (x, y) = circular_basis(boresight, prop);
            Complex64::new(x.dot(axis), sense * y.dot(axis)) * (g * FRAC_1_SQRT_2)
        }
    }
}

/// Voltage *directivity* of a tag toward direction `u`, without polarisation: `sqrt(D)` for
/// the dual dipole, `sqrt(D)·sin θ` (θ from the dipole axis) for the single dipole,
/// `D = 10^{G/10}` (thesis Sec. 5.4: gains are directivities with ε = 1, `g = 10^{G_dBi/20}`).
///
/// # Errors
/// Bad tag values; a zero or non-finite `u`.
pub fn tag_voltage_directivity(tag: &Tag, u: &Vector3<f64>) -> Result<f64, ChannelError> {
    let axis = tag.validate()?;
    let u = unit(&Unit::new_unchecked(*u), "direction")?;
    Ok(voltage_directivity(tag, &axis, &u))
}

/// [`tag_voltage_directivity`] for a validated unit `axis` and unit `u`.
fn voltage_directivity(tag: &Tag, axis: &Vector3<f64>, u: &Vector3<f64>) -> f64 {
    let g = db_to_amplitude(tag.electrical.gain_dbi);
    match tag.kind {
        TagKind::DualDipole => g,
        TagKind::SingleDipole => g * axis.cross(u).norm(),
    }
}

// ---------------------------------------------------------------------------------------------
// The channel (thesis Eq. 3.1)
// ---------------------------------------------------------------------------------------------

/// One-way link from the antenna to the tag, the bracket `h_{A_T→T} + Σ_i h_{W_i} h_{A_T→W_i→T}`
/// of thesis Eq. 3.1: the direct path plus one path per reflector, each
/// `g_A(θ)·(tag factor)·(obstacles)·e^{j2πfd/c}/d` (amplitude `μ = g_A/d`, Sec. 3.2.2), with
/// the antenna pattern taken in the direction the path leaves the antenna, the tag factor in
/// the direction it arrives, and Eq. 3.8's factor for every obstacle a segment crosses. By
/// reciprocity it is also the reverse link `T → A_R`.
///
/// # Errors
/// Non-finite or out-of-range scene values, a non-positive frequency, or a segment shorter
/// than [`MIN_SEGMENT_M`].
pub fn one_way_link(
    f_hz: f64,
    antenna: &Antenna,
    tag: &Tag,
    reflectors: &[Reflector],
    obstacles: &[Obstacle],
) -> Result<Complex64, ChannelError> {
    let f_hz = frequency(f_hz)?;
    let boresight = antenna.validate()?;
    let axis = tag.validate()?;
    for o in obstacles {
        o.validate()?;
    }
    let k = TAU * f_hz / SPEED_OF_LIGHT_MPS;
    let phasor = |d: f64| Complex64::from_polar(1.0 / d, k * d);
    let (a, t) = (antenna.position, tag.position);

    let (d0, u0) = segment(&a, &t, "antenna-tag path")?;
    let mut link = phasor(d0)
        * antenna_voltage_gain(antenna, &boresight, &u0)
        * tag_receive_factor(tag, &axis, &boresight, &u0, 1.0)
        * obstacle_factor(&a, &t, obstacles);

    for w in reflectors {
        finite_point(&w.position, "reflector position")?;
        let mu = coefficient(w.mu, "reflector mu")?;
        let phi = finite(w.phi, "reflector phi")?;
        let (d_aw, u_aw) = segment(&a, &w.position, "antenna-reflector path")?;
        let (d_wt, u_wt) = segment(&w.position, &t, "reflector-tag path")?;
        link += phasor(d_aw + d_wt)
            * Complex64::from_polar(mu, phi)
            * antenna_voltage_gain(antenna, &boresight, &u_aw)
            * tag_receive_factor(tag, &axis, &boresight, &u_wt, -1.0)
            * obstacle_factor(&a, &w.position, obstacles)
            * obstacle_factor(&w.position, &t, obstacles);
    }
    Ok(link)
}

/// The full backscatter channel of thesis Eq. 3.1, first line (product form):
/// `H = h_l · F · h_T · F`, with `F` = [`one_way_link`] (forward; the reverse link is the same
/// number by reciprocity, as the thesis takes `h_{A_T→T} = h_{T→A_R}`), `h_l` =
/// [`leakage_term`], `h_T` = [`tag_term`]. Units: `|H|` is in m⁻² (voltage gains over
/// distances); [`rssi_dbm_from_channel`] turns it into dBm. Second-order paths
/// (`A → W → T → W → A`) are included, as the product implies; Eq. 3.2 is its first-order
/// expansion.
///
/// # Errors
/// As [`one_way_link`].
pub fn backscatter_channel(
    f_hz: f64,
    antenna: &Antenna,
    tag: &Tag,
    reflectors: &[Reflector],
    obstacles: &[Obstacle],
) -> Result<Complex64, ChannelError> {
    let forward = one_way_link(f_hz, antenna, tag, reflectors, obstacles)?;
    let reverse = forward; // reciprocity (thesis Eq. 3.1: h_{A_T→T} = h_{T→A_R})
    Ok(leakage_term(f_hz, &antenna.port) * forward * tag_term(f_hz, &tag.electrical) * reverse)
}

/// Multipath RSSI `γ_m` and multipath phase `φ_m`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MultipathTerms {
    /// `γ_m`, linear (thesis Eq. 3.3).
    pub gamma_m: f64,
    /// `φ_m` in (−π, π] (thesis Eq. 3.5).
    pub phi_m: f64,
}

/// Multipath terms as the ratio of the channel with and without the reflectors,
/// `γ_m = |H/H₀|`, `φ_m = arg(H/H₀)` (thesis Eq. 3.19, which measures exactly this ratio
/// through RSSI and phase).
///
/// # Errors
/// [`ChannelError::OutOfRange`] if `h_without` is zero; [`ChannelError::NonFinite`].
pub fn multipath_terms(
    h_with: Complex64,
    h_without: Complex64,
) -> Result<MultipathTerms, ChannelError> {
    finite(h_with.re + h_with.im, "h_with")?;
    finite(h_without.re + h_without.im, "h_without")?;
    if h_without.norm() < 1e-300 {
        return Err(ChannelError::OutOfRange {
            what: "h_without",
            value: 0.0,
        });
    }
    let r = h_with / h_without;
    Ok(MultipathTerms {
        gamma_m: r.norm(),
        phi_m: r.arg(),
    })
}

// ---------------------------------------------------------------------------------------------
// Power: RSSI and the link budget (thesis Eq. 3.3–3.4)
// ---------------------------------------------------------------------------------------------

/// The thesis' `η` of `P = η·V²` (Eq. 3.3–3.4), W·m⁴: `η = P_tx·(λ/4π)⁴`, which makes Eq. 3.4
/// the monostatic Friis backscatter equation
/// `P_rx = P_tx·G_A²·G_T²·(λ/4πd)⁴·μ_l²·μ_T²·(polarisation)`. `λ⁴` varies 0.07 dB across the
/// China band (the thesis, Sec. 3.3.1, calls RSSI frequency-independent).
pub fn eta_watts(f_hz: f64, tx_power_dbm: f64) -> f64 {
    let lambda = SPEED_OF_LIGHT_MPS / f_hz;
    10f64.powf(tx_power_dbm / 10.0 - 3.0) * (lambda / (4.0 * PI)).powi(4)
}

/// Mean reported RSSI, dBm, of channel `h` (thesis Eq. 3.3–3.4 solved for rssi:
/// `rssi = 20·log10(sqrt(η)·|H|) + 30`, the thesis' `W = 10^{dBm/10 − 3}`). At least
/// [`POWER_FLOOR_DBM`].
pub fn rssi_dbm_from_channel(h: Complex64, f_hz: f64, tx_power_dbm: f64) -> f64 {
    (power_db(eta_watts(f_hz, tx_power_dbm) * h.norm_sqr()) + 30.0).max(POWER_FLOOR_DBM)
}

/// Power delivered to the tag chip, dBm: `P_tx − L_cable + 20·log10(|F|·λ/4π)`, `F` the
/// [`one_way_link`] (Friis, with the tag gain and polarisation loss inside `F`). At least
/// [`POWER_FLOOR_DBM`].
pub fn forward_power_at_tag_dbm(
    forward_link: Complex64,
    f_hz: f64,
    tx_power_dbm: f64,
    port: &AntennaPort,
) -> f64 {
    let lambda = SPEED_OF_LIGHT_MPS / f_hz;
    (tx_power_dbm - port.cable_loss_db
        + power_db(forward_link.norm_sqr() * (lambda / (4.0 * PI)).powi(2)))
    .max(POWER_FLOOR_DBM)
}

/// Receiver threshold, dBm, for an LLRP `ReceiveSensitivityValue` (dB relative to the maximum
/// sensitivity, LLRP 1.0.1 §9.2.1.1, range 0–128): `−84 + value`. The captured R420 table
/// (index 1 → 0 dB, indices 2–42 → 10–50 dB) thus offers −84 dBm or −74…−34 dBm. (Impinj may
/// reference a different maximum, e.g. −80 dBm; the notes do not say.)
///
/// # Errors
/// [`ChannelError::OutOfRange`] outside 0–128.
pub fn reader_sensitivity_dbm(table_value_db: i32) -> Result<f64, ChannelError> {
    if (0..=128).contains(&table_value_db) {
        Ok(READER_MAX_SENSITIVITY_DBM + f64::from(table_value_db))
    } else {
        Err(ChannelError::OutOfRange {
            what: "receive sensitivity value",
            value: f64::from(table_value_db),
        })
    }
}

/// Whether, and how well, a tag is read.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LinkBudget {
    /// The channel `H` (thesis Eq. 3.1).
    pub channel: Complex64,
    /// Power at the tag chip, dBm.
    pub forward_power_at_tag_dbm: f64,
    /// Mean RSSI at the reader, dBm.
    pub rssi_dbm: f64,
    /// Forward power ≥ the chip sensitivity.
    pub tag_powered: bool,
    /// RSSI ≥ the reader's sensitivity.
    pub reader_hears_tag: bool,
    /// Forward power > [`TAG_MAX_INPUT_DBM`] (informational).
    pub tag_overdriven: bool,
    /// `tag_powered && reader_hears_tag`.
    pub readable: bool,
}

/// Link budget of one antenna–tag pair (thesis Eq. 3.1, 3.3–3.4; Friis): forward power at the
/// tag against its chip sensitivity, reverse RSSI against `reader_sensitivity_dbm` (e.g.
/// [`READER_MAX_SENSITIVITY_DBM`] or [`reader_sensitivity_dbm`]).
///
/// # Errors
/// As [`one_way_link`]; non-finite power or sensitivity.
pub fn link_budget(
    f_hz: f64,
    tx_power_dbm: f64,
    antenna: &Antenna,
    tag: &Tag,
    reflectors: &[Reflector],
    obstacles: &[Obstacle],
    reader_sensitivity_dbm: f64,
) -> Result<LinkBudget, ChannelError> {
    finite(tx_power_dbm, "tx_power_dbm")?;
    finite(reader_sensitivity_dbm, "reader_sensitivity_dbm")?;
    let forward = one_way_link(f_hz, antenna, tag, reflectors, obstacles)?;
    let channel =
        leakage_term(f_hz, &antenna.port) * forward * tag_term(f_hz, &tag.electrical) * forward;
    let forward_power_at_tag_dbm =
        forward_power_at_tag_dbm(forward, f_hz, tx_power_dbm, &antenna.port);
    let rssi_dbm = rssi_dbm_from_channel(channel, f_hz, tx_power_dbm);
    let tag_powered = forward_power_at_tag_dbm >= tag.electrical.chip_sensitivity_dbm;
    let reader_hears_tag = rssi_dbm >= reader_sensitivity_dbm;
    Ok(LinkBudget {
        channel,
        forward_power_at_tag_dbm,
        rssi_dbm,
        tag_powered,
        reader_hears_tag,
        tag_overdriven: forward_power_at_tag_dbm > TAG_MAX_INPUT_DBM,
        readable: tag_powered && reader_hears_tag,
    })
}

// ---------------------------------------------------------------------------------------------
// Doppler
// ---------------------------------------------------------------------------------------------

/// Doppler shift of the backscatter, Hz: `f_D = 2·v_r·f/c`, `v_r` positive when the tag
/// approaches the antenna (the physical sign; the notes do not state the reader's sign).
pub fn doppler_shift_hz(radial_velocity_mps: f64, f_hz: f64) -> f64 {
    2.0 * radial_velocity_mps * f_hz / SPEED_OF_LIGHT_MPS
}

/// Speed at which the tag approaches the antenna, m/s (positive approaching): `−v·(T−A)/|T−A|`.
/// Uses the direct path only; multipath paths would each have their own Doppler.
///
/// # Errors
/// Non-finite input, or tag within [`MIN_SEGMENT_M`] of the antenna.
pub fn radial_velocity_mps(
    antenna_position: &Point3<f64>,
    tag_position: &Point3<f64>,
    tag_velocity: &Vector3<f64>,
) -> Result<f64, ChannelError> {
    finite_point(antenna_position, "antenna position")?;
    finite_point(tag_position, "tag position")?;
    if !tag_velocity.iter().all(|c| c.is_finite()) {
        return Err(ChannelError::NonFinite {
            what: "tag velocity",
        });
    }
    let (_, u) = segment(antenna_position, tag_position, "antenna-tag path")?;
    Ok(-tag_velocity.dot(&u))
}

// ---------------------------------------------------------------------------------------------
// Reader modes and reporting
// ---------------------------------------------------------------------------------------------

/// Speedway `ModeIdentifier`s (notes, "Reader modes"; the capabilities are authoritative).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReaderMode {
    /// 0, DSB-ASK: no sign reversal, no π ambiguity.
    MaxThroughput,
    /// 1.
    Hybrid,
    /// 2 (the thesis' ch. 5 mode, Table 5.2).
    DenseReaderM4,
    /// 3.
    DenseReaderM8,
    /// 4.
    MaxMiller,
    /// 5.
    DenseReaderM4Two,
    /// 1000 (the thesis' ch. 3 mode, Sec. 3.5.1).
    AutoSetDenseReader,
    /// 1002.
    AutoSetStatic,
    /// 1003.
    AutoSetStaticFast,
    /// 1004.
    AutoSetStaticDrm,
}

impl ReaderMode {
    /// From an LLRP `ModeIdentifier`.
    ///
    /// # Errors
    /// [`ChannelError::UnknownModeIdentifier`].
    pub fn from_mode_identifier(id: u32) -> Result<Self, ChannelError> {
        Ok(match id {
            0 => Self::MaxThroughput,
            1 => Self::Hybrid,
            2 => Self::DenseReaderM4,
            3 => Self::DenseReaderM8,
            4 => Self::MaxMiller,
            5 => Self::DenseReaderM4Two,
            1000 => Self::AutoSetDenseReader,
            1002 => Self::AutoSetStatic,
            1003 => Self::AutoSetStaticFast,
            1004 => Self::AutoSetStaticDrm,
            other => return Err(ChannelError::UnknownModeIdentifier(other)),
        })
    }

    /// The LLRP `ModeIdentifier`.
    pub fn mode_identifier(self) -> u32 {
        match self {
            Self::MaxThroughput => 0,
            Self::Hybrid => 1,
            Self::DenseReaderM4 => 2,
            Self::DenseReaderM8 => 3,
            Self::MaxMiller => 4,
            Self::DenseReaderM4Two => 5,
            Self::AutoSetDenseReader => 1000,
            Self::AutoSetStatic => 1002,
            Self::AutoSetStaticFast => 1003,
            Self::AutoSetStaticDrm => 1004,
        }
    }

    /// Whether the forward link is PR-ASK with (possibly) PSK backscatter, i.e. the reported
    /// phase is sign-reversed and randomly offset by π (thesis Sec. 3.2.2 and 5.7.1; notes
    /// "Reader modes"). Only Max Throughput (DSB-ASK) is not. The AutoSet modes may pick any
    /// mode at run time; they are treated as ambiguous (assumed: the conservative choice; the
    /// thesis treats AutoSet Dense so, Sec. 3.2.2).
    pub fn pr_ask(self) -> bool {
        !matches!(self, Self::MaxThroughput)
    }
}

/// A σ at one RSSI, for interpolation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SigmaAt {
    /// RSSI, dBm.
    pub rssi_dbm: f64,
    /// Standard deviation (rad or Hz).
    pub sigma: f64,
}

/// The reader's measurement noise and reporting artefacts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReportModel {
    /// Phase noise σ (wrapped normal, before quantisation) at four RSSIs, strongest first.
    pub phase_sigma_rad: [SigmaAt; 4],
    /// Doppler noise σ at four RSSIs, strongest first.
    pub doppler_sigma_hz: [SigmaAt; 4],
    /// RSSI noise σ before the 0.5 dB quantisation, dB.
    pub rssi_sigma_db: f64,
    /// Probability of a sporadic π jump, any mode.
    pub pi_jump_probability: f64,
    /// Probability of the PSK +π in PR-ASK modes.
    pub pr_ask_pi_probability: f64,
    /// Static Doppler bias, Hz.
    pub doppler_bias_hz: f64,
}

impl ReportModel {
    /// The model of the notes' real R420 ("Measured on a real R420"). The notes' σ figures are
    /// medians over 14-read groups of quantised reports, so each is divided by
    /// [`GROUP_MEDIAN_STD_FACTOR`] and the quantisation variance (`step²/12`; phase step
    /// 2π/1024, RSSI step 0.5 dB, Doppler 1/16 Hz) is taken out. Sporadic π jumps at
    /// [`NOTES_PI_JUMP_FRACTION`]; PSK π at [`PR_ASK_PI_PROBABILITY`]; Doppler bias
    /// [`NOTES_DOPPLER_BIAS_HZ`].
    pub fn r420_notes() -> Self {
        let phase_step = TAU / f64::from(PHASE_EFFECTIVE_LEVELS);
        let deconvolve = |observed: f64, step: f64| {
            ((observed / GROUP_MEDIAN_STD_FACTOR).powi(2) - step * step / 12.0)
                .max(0.0)
                .sqrt()
        };
        let bands = |table: [(f64, f64); 4], step: f64| {
            table.map(|(rssi_dbm, s)| SigmaAt {
                rssi_dbm,
                sigma: deconvolve(s, step),
            })
        };
        Self {
            phase_sigma_rad: bands(NOTES_PHASE_SIGMA_BANDS, phase_step),
            doppler_sigma_hz: bands(NOTES_DOPPLER_SIGMA_BANDS, 1.0 / 16.0),
            rssi_sigma_db: deconvolve(NOTES_RSSI_SIGMA_DB, RSSI_RESOLUTION_DB),
            pi_jump_probability: NOTES_PI_JUMP_FRACTION,
            pr_ask_pi_probability: PR_ASK_PI_PROBABILITY,
            doppler_bias_hz: NOTES_DOPPLER_BIAS_HZ,
        }
    }

    /// This model with its noise scaled (a scene's `noise.rf_*_scale`, 1.0 = as measured):
    /// phase and Doppler σ at every RSSI, the RSSI σ, and the sporadic π-jump probability
    /// (capped at 1).
    pub fn with_noise_scales(mut self, phase: f64, rssi: f64, doppler: f64, pi_jump: f64) -> Self {
        for s in &mut self.phase_sigma_rad {
            s.sigma *= phase;
        }
        for s in &mut self.doppler_sigma_hz {
            s.sigma *= doppler;
        }
        self.rssi_sigma_db *= rssi;
        self.pi_jump_probability = (self.pi_jump_probability * pi_jump).clamp(0.0, 1.0);
        self
    }

    fn validate(&self) -> Result<(), ChannelError> {
        for table in [&self.phase_sigma_rad, &self.doppler_sigma_hz] {
            for w in table.windows(2) {
                if w[0].rssi_dbm.partial_cmp(&w[1].rssi_dbm) != Some(std::cmp::Ordering::Greater) {
                    return Err(ChannelError::OutOfRange {
                        what: "sigma table order",
                        value: w[1].rssi_dbm,
                    });
                }
            }
            for s in table {
                if finite(s.sigma, "sigma")? < 0.0 {
                    return Err(ChannelError::OutOfRange {
                        what: "sigma",
                        value: s.sigma,
                    });
                }
            }
        }
        if finite(self.rssi_sigma_db, "rssi_sigma_db")? < 0.0 {
            return Err(ChannelError::OutOfRange {
                what: "rssi_sigma_db",
                value: self.rssi_sigma_db,
            });
        }
        coefficient(self.pi_jump_probability, "pi_jump_probability")?;
        coefficient(self.pr_ask_pi_probability, "pr_ask_pi_probability")?;
        finite(self.doppler_bias_hz, "doppler_bias_hz")?;
        Ok(())
    }
}

/// σ at `rssi_dbm` from a four-point table (strongest first): log-linear between points and,
/// beyond either end, the thermal-noise law `σ ∝ 10^{−rssi/20}` (σ ∝ 1/√SNR). Above the
/// strongest band σ keeps falling: the notes' p10 of 0.011 rad is half the best band's median
/// 0.022 (a flat extrapolation made the > −45 dBm band's median 11 % too high). Capped at `cap`.
fn sigma_at(table: &[SigmaAt; 4], rssi_dbm: f64, cap: f64) -> f64 {
    let first = table[0];
    let last = table[3];
    let s = if rssi_dbm >= first.rssi_dbm {
        first.sigma * 10f64.powf((first.rssi_dbm - rssi_dbm) / 20.0)
    } else if rssi_dbm <= last.rssi_dbm {
        last.sigma * 10f64.powf((last.rssi_dbm - rssi_dbm) / 20.0)
    } else {
        let mut s = last.sigma;
        for w in table.windows(2) {
            let (hi, lo) = (w[0], w[1]);
            if rssi_dbm <= hi.rssi_dbm && rssi_dbm >= lo.rssi_dbm {
                let t = (hi.rssi_dbm - rssi_dbm) / (hi.rssi_dbm - lo.rssi_dbm);
                s = if hi.sigma > 0.0 && lo.sigma > 0.0 {
                    (hi.sigma.ln() + t * (lo.sigma.ln() - hi.sigma.ln())).exp()
                } else {
                    hi.sigma + t * (lo.sigma - hi.sigma)
                };
                break;
            }
        }
        s
    };
    s.min(cap)
}

/// Phase noise σ (rad) of a read at mean RSSI `rssi_dbm` under `model` (notes' bands,
/// interpolated; see [`ReportModel::r420_notes`]). Capped at 100 rad (already uniform).
pub fn phase_noise_sigma_rad(model: &ReportModel, rssi_dbm: f64) -> f64 {
    sigma_at(&model.phase_sigma_rad, rssi_dbm, 100.0)
}

/// Doppler noise σ (Hz) of a read at mean RSSI `rssi_dbm` (notes' bands, interpolated).
/// Capped at 2048 Hz, the full scale of the 1/16 Hz `i16`.
pub fn doppler_noise_sigma_hz(model: &ReportModel, rssi_dbm: f64) -> f64 {
    sigma_at(&model.doppler_sigma_hz, rssi_dbm, 2048.0)
}

/// The truth behind one read.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ReadTruth {
    /// `arg H` of the channel, rad (thesis Eq. 3.5, hardware and tag phases included).
    pub phase_rad: f64,
    /// Mean RSSI, dBm ([`rssi_dbm_from_channel`]).
    pub rssi_dbm: f64,
    /// Tag approach speed, m/s ([`radial_velocity_mps`]).
    pub radial_velocity_mps: f64,
    /// Carrier frequency, Hz.
    pub f_hz: f64,
}

/// What the R420 puts in a `TagReportData` (notes, "Impinj custom parameters").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Reported {
    /// `ImpinjRFPhaseAngle`, 0..4095 (here a multiple of 4, ≤ 4092).
    pub phase_raw: u16,
    /// `ImpinjPeakRSSI`, hundredths of a dBm (a multiple of 50).
    pub rssi_centi_dbm: i16,
    /// `ImpinjRFDopplerFrequency`, 1/16 Hz.
    pub doppler_raw: i16,
}

/// One read as the notes' R420 reports it ([`ReportModel::r420_notes`]); see
/// [`report_with_model`].
///
/// # Errors
/// As [`report_with_model`].
pub fn report<R: Rng + ?Sized>(
    true_phase_rad: f64,
    rssi_dbm: f64,
    radial_velocity_mps: f64,
    f_hz: f64,
    mode: ReaderMode,
    rng: &mut R,
) -> Result<Reported, ChannelError> {
    let truth = ReadTruth {
        phase_rad: true_phase_rad,
        rssi_dbm,
        radial_velocity_mps,
        f_hz,
    };
    report_with_model(&truth, mode, &ReportModel::r420_notes(), rng)
}

/// One read as the reader reports it. Every call draws exactly five numbers from `rng` (three
/// normals, two uniforms) whatever the mode, so streams stay aligned across modes.
///
/// - Phase: `φ + σ(rssi)·z` (wrapped normal; σ from [`phase_noise_sigma_rad`]). In PR-ASK
///   modes the report is `−φ` (sign reversal) plus π with probability
///   `pr_ask_pi_probability` (PSK; thesis Sec. 3.2.2, inverted by Eq. 3.6
///   `φ = mod(−φ_report, π)`). A sporadic π jump (`pi_jump_probability`, notes) toggles the π
///   in every mode: in PR-ASK modes it is statistically invisible (a coin stays a fair coin)
///   and Eq. 3.6 removes both. Then quantised to 2π/1024 (notes) and coded 0..4092.
/// - RSSI: `rssi + σ·z`, rounded to 0.5 dB (notes), in 0.01 dBm.
/// - Doppler: `2·v_r·f/c + bias + σ(rssi)·z` (notes), in 1/16 Hz, saturating to `i16`. Its
///   sign is not reversed in PR-ASK modes (assumed; the notes do not say).
///
/// # Errors
/// [`ChannelError::NonFinite`] / [`ChannelError::InvalidFrequency`] on bad truth values,
/// [`ChannelError::OutOfRange`] on an inconsistent model.
pub fn report_with_model<R: Rng + ?Sized>(
    truth: &ReadTruth,
    mode: ReaderMode,
    model: &ReportModel,
    rng: &mut R,
) -> Result<Reported, ChannelError> {
    let phase = finite(truth.phase_rad, "true phase")?;
    let rssi = finite(truth.rssi_dbm, "rssi_dbm")?;
    let v = finite(truth.radial_velocity_mps, "radial velocity")?;
    let f_hz = frequency(truth.f_hz)?;
    model.validate()?;

    let z_phase: f64 = rng.sample(StandardNormal);
    let z_rssi: f64 = rng.sample(StandardNormal);
    let z_doppler: f64 = rng.sample(StandardNormal);
    let u_jump: f64 = rng.gen();
    let u_psk: f64 = rng.gen();

    let noisy = phase + phase_noise_sigma_rad(model, rssi) * z_phase;
    let jump = u_jump < model.pi_jump_probability;
    let psk = mode.pr_ask() && u_psk < model.pr_ask_pi_probability;
    let signed = if mode.pr_ask() { -noisy } else { noisy };
    let reported = signed + if jump ^ psk { PI } else { 0.0 };
    let step = TAU / f64::from(PHASE_EFFECTIVE_LEVELS);
    let level =
        (reported.rem_euclid(TAU) / step).round() as u32 % u32::from(PHASE_EFFECTIVE_LEVELS);
    let phase_raw = (level * u32::from(PHASE_RAW_PER_TURN / PHASE_EFFECTIVE_LEVELS)) as u16;

    let rssi_noisy = rssi + model.rssi_sigma_db * z_rssi;
    let rssi_centi = (rssi_noisy / RSSI_RESOLUTION_DB).round() * RSSI_RESOLUTION_DB * 100.0;
    let rssi_centi_dbm = rssi_centi.clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16;

    let doppler = doppler_shift_hz(v, f_hz)
        + model.doppler_bias_hz
        + doppler_noise_sigma_hz(model, rssi) * z_doppler;
    let doppler_raw = (doppler * 16.0)
        .round()
        .clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16;

    Ok(Reported {
        phase_raw,
        rssi_centi_dbm,
        doppler_raw,
    })
}

/// Offset of a channel's mean phase for one visit, rad: normal with σ such that two visits
/// differ by a median [`NOTES_REVISIT_MEDIAN_SHIFT_RAD`] (`σ = 0.04/(0.6745·√2) = 0.042`). For
/// the hop scheduler, which knows when a channel is revisited.
pub fn channel_visit_phase_offset_rad<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    let z: f64 = rng.sample(StandardNormal);
    z * NOTES_REVISIT_MEDIAN_SHIFT_RAD / (0.674_489_75 * std::f64::consts::SQRT_2)
}

// ---------------------------------------------------------------------------------------------
// Tests
// ---------------------------------------------------------------------------------------------

#[cfg(test)]
mod tests {

    fn floor(half: f64) -> PlanarReflector {
        PlanarReflector {
            center: Point3::origin(),
            normal: Vector3::z_axis(),
            axes: [Vector3::x_axis(), Vector3::y_axis()],
            half_size_m: [half, half],
            mu: 0.45,
            phi: 2.1,
        }
    }

    #[test]
    fn specular_point_by_hand() {
        // A at (0,0,1), T at (2,0,1) over the floor z = 0: the bounce is midway, (1,0,0), and
        // the path is 2·√2, the distance from A's image (0,0,-1) to T.
        let a = Point3::new(0.0, 0.0, 1.0);
        let t = Point3::new(2.0, 0.0, 1.0);
        let p = specular_point(&a, &t, &floor(5.0)).unwrap();
        assert!((p - Point3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
        let len = (a - p).norm() + (p - t).norm();
        assert!((len - 8f64.sqrt()).abs() < 1e-12);
        // Unequal heights: A at 3 m, T at 1 m, 4 m apart: the bounce is 3 m from A's foot.
        let a = Point3::new(0.0, 0.0, 3.0);
        let t = Point3::new(4.0, 0.0, 1.0);
        let p = specular_point(&a, &t, &floor(5.0)).unwrap();
        assert!((p - Point3::new(3.0, 0.0, 0.0)).norm() < 1e-12);
        // Angle of incidence equals angle of reflection.
        let (ia, it) = ((a - p).normalize(), (t - p).normalize());
        assert!((ia.z - it.z).abs() < 1e-12 && (ia.x + it.x).abs() < 1e-12);
    }

    #[test]
    fn no_specular_point_behind_off_or_on_the_wall() {
        let a = Point3::new(0.0, 0.0, 1.0);
        // Behind the reflecting side.
        assert_eq!(
            specular_point(&a, &Point3::new(2.0, 0.0, -1.0), &floor(5.0)),
            None
        );
        // The bounce at x = 1 is off a 0.5 m half-width rectangle.
        assert_eq!(
            specular_point(&a, &Point3::new(2.0, 0.0, 1.0), &floor(0.5)),
            None
        );
        // A tag mounted on the wall (2 mm off it).
        assert_eq!(
            specular_point(&a, &Point3::new(2.0, 0.0, 0.002), &floor(5.0)),
            None
        );
    }

    #[test]
    fn a_wall_through_its_specular_point_gives_the_image_source_path() {
        // The reflector term at the specular point: phase k·|A'−T| + φ_W, amplitude μ/|A'−T|
        // (isotropic antenna and tag factors aside), computed here from the image directly.
        let a = Point3::new(0.0, 0.0, 1.2);
        let t = Point3::new(0.7, 0.3, 0.4);
        let w = floor(5.0);
        let s = specular_point(&a, &t, &w).unwrap();
        let image = Point3::new(a.x, a.y, -a.z);
        let d_image = (image - t).norm();
        assert!(((a - s).norm() + (s - t).norm() - d_image).abs() < 1e-12);
    }
    use super::*;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const F: f64 = CHINA_CHANNEL_1_HZ;

    fn k(f_hz: f64) -> f64 {
        TAU * f_hz / SPEED_OF_LIGHT_MPS
    }

    fn wrap(x: f64) -> f64 {
        let y = x.rem_euclid(TAU);
        if y > PI {
            y - TAU
        } else {
            y
        }
    }

    fn thesis_antenna() -> Antenna {
        Antenna::thesis(Point3::origin(), Vector3::z_axis())
    }

    fn isotropic_antenna() -> Antenna {
        Antenna {
            pattern: AntennaPattern::Isotropic,
            ..thesis_antenna()
        }
    }

    fn h47(x: f64, y: f64, z: f64) -> Tag {
        Tag::h47(Point3::new(x, y, z), Vector3::y_axis())
    }

    /// Zero noise, no artefacts: to check the deterministic part of `report`.
    #[test]
    fn noise_scales_multiply_the_notes_sigmas_and_cap_the_jump_probability() {
        let m = ReportModel::r420_notes();
        let s = m.with_noise_scales(2.0, 0.5, 3.0, 1000.0);
        for (a, b) in m.phase_sigma_rad.iter().zip(&s.phase_sigma_rad) {
            assert_eq!(b.sigma, 2.0 * a.sigma);
            assert_eq!(b.rssi_dbm, a.rssi_dbm);
        }
        for (a, b) in m.doppler_sigma_hz.iter().zip(&s.doppler_sigma_hz) {
            assert_eq!(b.sigma, 3.0 * a.sigma);
        }
        assert_eq!(s.rssi_sigma_db, 0.5 * m.rssi_sigma_db);
        assert_eq!(s.pi_jump_probability, 1.0, "2.3 capped at 1");
        assert_eq!(m.with_noise_scales(1.0, 1.0, 1.0, 1.0), m);
    }

    fn noiseless() -> ReportModel {
        let zero = [
            SigmaAt {
                rssi_dbm: -40.0,
                sigma: 0.0,
            },
            SigmaAt {
                rssi_dbm: -50.0,
                sigma: 0.0,
            },
            SigmaAt {
                rssi_dbm: -60.0,
                sigma: 0.0,
            },
            SigmaAt {
                rssi_dbm: -70.0,
                sigma: 0.0,
            },
        ];
        ReportModel {
            phase_sigma_rad: zero,
            doppler_sigma_hz: zero,
            rssi_sigma_db: 0.0,
            pi_jump_probability: 0.0,
            pr_ask_pi_probability: 0.5,
            doppler_bias_hz: 0.0,
        }
    }

    fn raw_to_rad(raw: u16) -> f64 {
        f64::from(raw) * TAU / f64::from(PHASE_RAW_PER_TURN)
    }

    fn circular_sigma(phases: &[f64]) -> (f64, f64) {
        let n = phases.len() as f64;
        let s = phases.iter().fold(Complex64::new(0.0, 0.0), |a, &p| {
            a + Complex64::from_polar(1.0, p)
        }) / n;
        ((-2.0 * s.norm().ln()).sqrt(), s.arg())
    }

    fn std_ddof0(x: &[f64]) -> f64 {
        let n = x.len() as f64;
        let m = x.iter().sum::<f64>() / n;
        (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n).sqrt()
    }

    fn median(mut x: Vec<f64>) -> f64 {
        x.sort_by(f64::total_cmp);
        let n = x.len();
        if n % 2 == 1 {
            x[n / 2]
        } else {
            0.5 * (x[n / 2 - 1] + x[n / 2])
        }
    }

    // --- the antenna pattern -------------------------------------------------------------

    #[test]
    fn thesis_patch_pattern_has_8_dbi_in_closed_form_and_by_numerical_integration() {
        let p = AntennaPattern::thesis_patch();
        assert!((10.0 * p.directivity().log10() - 8.0).abs() < 1e-9);
        // ∫P dΩ by the midpoint rule over θ ∈ [0, π].
        let n = 200_000;
        let dt = PI / n as f64;
        let omega: f64 = (0..n)
            .map(|i| {
                let t = (i as f64 + 0.5) * dt;
                p.power(t.cos()) * t.sin() * dt * TAU
            })
            .sum();
        let d_db = 10.0 * (4.0 * PI / omega).log10();
        assert!(
            (d_db - 8.0).abs() < 0.01,
            "numerical directivity {d_db} dBi"
        );
        let solved = AntennaPattern::cos_q_for_gain(8.0, PATCH_BACK_LOBE_DB).unwrap();
        let AntennaPattern::CosQ { q, .. } = solved else {
            panic!("not cos^q")
        };
        assert!((q - THESIS_PATCH_Q).abs() < 1e-6, "q = {q}");
        // Without a back lobe: D = 2(q+1).
        let AntennaPattern::CosQ { q: q0, .. } =
            AntennaPattern::cos_q_for_gain(8.0, -400.0).unwrap()
        else {
            panic!()
        };
        assert!((q0 - (10f64.powf(0.8) / 2.0 - 1.0)).abs() < 1e-6);
        assert!(AntennaPattern::cos_q_for_gain(1.0, -20.0).is_err());
    }

    // --- Eq. 3.1 → Eq. 3.2 / 3.15–3.18 -----------------------------------------------------

    /// Eq. 3.2 is the first-order expansion of Eq. 3.1: with `ε_i` the i-th reflected path over
    /// the direct path (written out here from Sec. 3.2.2, patterns included), the model's ratio
    /// is exactly `(1 + Σε)²` and differs from Eq. 3.2's `1 + 2Σε` by `(Σε)²`.
    #[test]
    fn eq_3_2_is_the_first_order_expansion_of_the_product_form() {
        let antenna = thesis_antenna();
        let tag = h47(0.1, -0.05, 0.8);
        let reflectors = [
            Reflector {
                position: Point3::new(0.3, 0.0, 1.1),
                mu: 0.4,
                phi: 1.0,
            },
            Reflector {
                position: Point3::new(-0.5, 0.2, 0.9),
                mu: 0.2,
                phi: -2.0,
            },
            Reflector {
                position: Point3::new(0.0, -0.6, 1.5),
                mu: 0.6,
                phi: 0.3,
            },
        ];
        let h = backscatter_channel(F, &antenna, &tag, &reflectors, &[]).unwrap();
        let h0 = backscatter_channel(F, &antenna, &tag, &[], &[]).unwrap();
        let ratio = h / h0;
        let gain = |p: &Point3<f64>| {
            let c = p.coords.normalize().z; // cos θ from boresight +z
            (c.powf(THESIS_PATCH_Q)).max(0.01).sqrt()
        };
        let d0 = tag.position.coords.norm();
        let sum: Complex64 = reflectors
            .iter()
            .map(|w| {
                let di = w.position.coords.norm() + (tag.position - w.position).norm();
                Complex64::from_polar(
                    w.mu * gain(&w.position) / gain(&tag.position) * d0 / di,
                    k(F) * (di - d0) + w.phi,
                )
            })
            .sum();
        assert!((ratio - (1.0 + sum).powi(2)).norm() < 1e-12);
        let first_order = 1.0 + 2.0 * sum; // thesis Eq. 3.2's bracket
        assert!(((ratio - first_order).norm() - sum.norm_sqr()).abs() < 1e-12);
        println!("Eq. 3.2 bracket {first_order:.4}, product form {ratio:.4}, |difference| = |Σε|² = {:.4}", sum.norm_sqr());
    }

    /// Eq. 3.16–3.17 written out by hand: `(γ_m, φ_m)` for `x_m, y_m, z_m`.
    fn eq_3_16(d0: f64, d1: f64, mu: f64, phi_w: f64, f_hz: f64) -> (f64, f64, f64) {
        let arg = 2.0 * PI * f_hz / SPEED_OF_LIGHT_MPS * (d1 - d0) + phi_w;
        let (x, y, z) = (arg.cos(), arg.sin(), 2.0 * mu * d0 / d1);
        let gamma = (1.0 + 2.0 * x * z + z * z).sqrt();
        let phi =
            2.0 * (y * z / (((1.0 + x * z).powi(2) + (y * z).powi(2)).sqrt() + 1.0 + x * z)).atan();
        (gamma, phi, z)
    }

    proptest! {
        /// One reflector anywhere: the model's `γ_m`, `φ_m` equal Eq. 3.16's to within the
        /// second-order term `(z/2)² e^{2jψ}` that Eq. 3.15 drops: `|Δγ| ≤ z²/4`,
        /// `|Δφ| ≤ asin((z²/4)/γ)`.
        #[test]
        fn one_reflector_matches_eq_3_16_within_the_neglected_second_order_term(
            tx in -1.0f64..1.0, ty in -1.0f64..1.0, tz in 0.3f64..3.0,
            wx in -2.0f64..2.0, wy in -2.0f64..2.0, wz in -1.0f64..4.0,
            mu in 0.0f64..1.0, phi in -PI..PI, f_hz in 902e6f64..928e6,
        ) {
            let antenna = isotropic_antenna();
            let tag = h47(tx, ty, tz);
            let w = Point3::new(wx, wy, wz);
            prop_assume!((w - tag.position).norm() > 0.01 && w.coords.norm() > 0.01);
            let r = [Reflector { position: w, mu, phi }];
            let h = backscatter_channel(f_hz, &antenna, &tag, &r, &[]).unwrap();
            let h0 = backscatter_channel(f_hz, &antenna, &tag, &[], &[]).unwrap();
            let m = multipath_terms(h, h0).unwrap();
            let d0 = tag.position.coords.norm();
            let d1 = w.coords.norm() + (tag.position - w).norm();
            let (gamma, phase, z) = eq_3_16(d0, d1, mu, phi, f_hz);
            let bound = z * z / 4.0;
            prop_assert!((m.gamma_m - gamma).abs() <= bound + 1e-9);
            if bound < gamma {
                prop_assert!(wrap(m.phi_m - phase).abs() <= (bound / gamma).asin() + 1e-9);
            }
        }
    }

    /// Thesis Fig. 3.9 / Sec. 3.5.2: antenna, H47 and reflector on one axis, `d₁ = d₀ + 2Δd`,
    /// μ_W = 0.45, φ_W = 2.1, d₀ = 52 cm, 920.625 MHz.
    ///
    /// Hand-worked case, Δd = 10 cm: d₁ = 0.72 m; z = 2·0.45·0.52/0.72 = 0.650000;
    /// λ = c/f = 0.3256401 m; 2π(d₁−d₀)/λ = 2π·0.20/0.3256401 = 3.8589746; ψ = 3.8589746 + 2.1
    /// = 5.9589746 rad; x = cos ψ = 0.9479025, y = sin ψ = −0.3185607.
    /// Eq. 3.16: γ = √(1 + 2·0.9479025·0.65 + 0.65²) = √2.6547732 = 1.6293475;
    /// φ = 2·atan(yz/(√((1+xz)² + (yz)²) + 1 + xz)) = 2·atan(−0.2070644/(1.6293475 + 1.6161366))
    /// = 2·atan(−0.0638008) = −0.1274289 rad.
    /// Product form: (1 + 0.325·e^{jψ})² = (1.3080683 − 0.1035322j)² = 1.7003238 − 0.2708544j,
    /// |·| = 1.7217616, arg = −0.1579686 rad. The difference is the dropped (z/2)²e^{2jψ} of
    /// modulus z²/4 = 0.105625: |Δγ| = 0.0924 ≤ 0.1056 and |Δφ| = 0.0305 ≤ asin(0.105625/1.6293475)
    /// = 0.0649. Eq. 3.18: γ ≈ 1 + zx = 1.6161366 (off by 0.013), φ ≈ zy = −0.2070644 (off by 0.080).
    #[test]
    fn fig_3_9_sweep_against_hand_computed_eq_3_16_and_eq_3_18() {
        let (mu, phi_w, d0) = (0.45, 2.1, 0.52);
        let antenna = thesis_antenna();
        let tag = h47(0.0, 0.0, d0);
        let h0 = backscatter_channel(F, &antenna, &tag, &[], &[]).unwrap();
        let model = |dd: f64| {
            let r = [Reflector {
                position: Point3::new(0.0, 0.0, d0 + dd),
                mu,
                phi: phi_w,
            }];
            multipath_terms(backscatter_channel(F, &antenna, &tag, &r, &[]).unwrap(), h0).unwrap()
        };
        println!("Fig. 3.9 (d0 = 52 cm, μ_W = 0.45, φ_W = 2.1, 920.625 MHz)");
        println!("  Δd   z_m    γ model  γ Eq3.16  γ Eq3.18 | φ model  φ Eq3.16  φ Eq3.18 | z²/4");
        for dd in [0.03, 0.10, 0.20, 0.30, 0.55] {
            let d1 = d0 + 2.0 * dd;
            let m = model(dd);
            let (g, p, z) = eq_3_16(d0, d1, mu, phi_w, F);
            let psi = k(F) * (d1 - d0) + phi_w;
            let (g18, p18) = (1.0 + z * psi.cos(), z * psi.sin());
            println!(
                "  {:.2} {z:.4} {:8.5} {g:8.5} {g18:9.5} | {:8.5} {p:8.5} {p18:9.5} | {:.4}",
                dd,
                m.gamma_m,
                m.phi_m,
                z * z / 4.0
            );
            // The model is exactly the product form (1 + (z/2)e^{jψ})²:
            let exact = (1.0 + Complex64::from_polar(z / 2.0, psi)).powi(2);
            assert!(
                (m.gamma_m - exact.norm()).abs() < 1e-12
                    && wrap(m.phi_m - exact.arg()).abs() < 1e-12
            );
            // ... and within the dropped second-order term of Eq. 3.16:
            assert!((m.gamma_m - g).abs() <= z * z / 4.0 + 1e-12);
            assert!(wrap(m.phi_m - p).abs() <= (z * z / 4.0 / g).min(1.0).asin() + 1e-12);
        }
        // Hand-worked Δd = 10 cm (numbers in the doc comment above).
        let (g, p, z) = eq_3_16(d0, 0.72, mu, phi_w, F);
        assert!(
            (z - 0.65).abs() < 1e-12
                && (g - 1.6293475).abs() < 1e-7
                && (p + 0.1274289).abs() < 1e-7
        );
        let m = model(0.10);
        assert!((m.gamma_m - 1.7217616).abs() < 1e-7 && (m.phi_m + 0.1579686).abs() < 1e-7);

        // Eq. 3.18 against Eq. 3.16 over the whole sweep (3–55 cm, 1 cm steps), with the
        // bounds |Δγ| ≤ z²/(2(1−z)), |Δφ| ≤ z²/(2(1−z)) + (z/(1−z))³/3 (z < 1).
        let mut good = Vec::new();
        let (mut max_dg, mut max_dp) = (0.0f64, 0.0f64);
        for cm in 3..=55 {
            let dd = f64::from(cm) / 100.0;
            let d1 = d0 + 2.0 * dd;
            let (g, p, z) = eq_3_16(d0, d1, mu, phi_w, F);
            let psi = k(F) * (d1 - d0) + phi_w;
            let (dg, dp) = ((1.0 + z * psi.cos() - g).abs(), (z * psi.sin() - p).abs());
            assert!(dg <= z * z / (2.0 * (1.0 - z)) + 1e-12);
            assert!(dp <= z * z / (2.0 * (1.0 - z)) + (z / (1.0 - z)).powi(3) / 3.0 + 1e-12);
            max_dg = max_dg.max(dg);
            max_dp = max_dp.max(dp);
            if dg < 0.05 && dp < 0.05 {
                good.push(cm);
            }
        }
        println!("  Eq. 3.18 vs 3.16 over 3–55 cm: max |Δγ| {max_dg:.3}, max |Δφ| {max_dp:.3} rad; both < 0.05 at Δd (cm) {good:?}");
        println!("  z_m spans {:.2}..{:.2}: never ≪ 1 here; Eq. 3.18 is within 0.01 only for z ≲ 0.13 (d1 ≳ 3.6 m at d0 = 52 cm)", 2.0 * mu * d0 / (d0 + 1.1), 2.0 * mu * d0 / (d0 + 0.06));
    }

    // --- Eq. 3.8, hardware and tag phases, link budget ---------------------------------------

    #[test]
    fn an_obstacle_across_the_path_multiplies_the_channel_by_mu_squared_e_2j_phi() {
        let antenna = thesis_antenna();
        let tag = h47(0.0, 0.0, 1.0);
        let board = Obstacle {
            pose: Isometry3::translation(0.0, 0.0, 0.5),
            size: Vector3::new(0.5, 0.5, 0.03),
            mu: 0.7,
            phi: 0.4,
        };
        let los = backscatter_channel(F, &antenna, &tag, &[], &[]).unwrap();
        let nlos = backscatter_channel(F, &antenna, &tag, &[], &[board]).unwrap();
        assert!((nlos / los - Complex64::from_polar(0.49, 0.8)).norm() < 1e-12); // Eq. 3.8
        let aside = Obstacle {
            pose: Isometry3::translation(2.0, 0.0, 0.5),
            ..board
        };
        assert!(
            (backscatter_channel(F, &antenna, &tag, &[], &[aside]).unwrap() - los).norm() < 1e-20
        );
        // A reflector path that passes the board on one leg only: only that path is scaled.
        let w = Reflector {
            position: Point3::new(0.6, 0.0, 0.2),
            mu: 0.5,
            phi: 0.0,
        };
        let half = Obstacle {
            pose: Isometry3::translation(0.3, 0.0, 0.6),
            size: Vector3::new(0.2, 0.5, 0.02),
            ..board
        };
        let f_clear = one_way_link(F, &antenna, &tag, &[w], &[]).unwrap()
            - one_way_link(F, &antenna, &tag, &[], &[]).unwrap();
        let f_block = one_way_link(F, &antenna, &tag, &[w], &[half]).unwrap()
            - one_way_link(F, &antenna, &tag, &[], &[half]).unwrap();
        assert!((f_block / f_clear - Complex64::from_polar(0.7, 0.4)).norm() < 1e-12);
        // A tag inside a box (a carton): both legs start/end inside.
        let carton = Obstacle {
            pose: Isometry3::translation(0.0, 0.0, 1.0),
            size: Vector3::new(0.3, 0.3, 0.3),
            ..board
        };
        assert!(
            (backscatter_channel(F, &antenna, &tag, &[], &[carton]).unwrap() / los
                - Complex64::from_polar(0.49, 0.8))
            .norm()
                < 1e-12
        );
    }

    #[test]
    fn hardware_phase_is_linear_in_frequency_and_thesis_and_notes_disagree_on_its_slope() {
        let f16 = CHINA_CHANNEL_1_HZ + 15.0 * CHINA_CHANNEL_SPACING_HZ;
        let notes = AntennaPort::default();
        let thesis = AntennaPort {
            delay_s: THESIS_HARDWARE_DELAY_S,
            ..notes
        };
        let brief = AntennaPort {
            delay_s: NOTES_ELECTRICAL_LENGTH_M / SPEED_OF_LIGHT_MPS,
            ..notes
        };
        let slope = |p: &AntennaPort| {
            hardware_phase_rad(f16, p) - hardware_phase_rad(CHINA_CHANNEL_1_HZ, p)
        };
        assert!((slope(&notes) - TAU * NOTES_HARDWARE_DELAY_S * 3.75e6).abs() < 1e-9);
        assert!((slope(&thesis) - 1.2).abs() < 1e-9);
        println!("China ch1→ch16 hardware phase: notes τ = 2L/c = {:.1} ns → {:.3} rad; thesis Sec. 3.3.1 ≈ 1.2 rad (τ = {:.1} ns); τ = L/c = {:.1} ns → {:.3} rad",
            NOTES_HARDWARE_DELAY_S * 1e9, slope(&notes), THESIS_HARDWARE_DELAY_S * 1e9, brief.delay_s * 1e9, slope(&brief));
        assert!((tag_phase_rad(CHINA_CHANNEL_1_HZ, &TagElectrical::default()) - PI).abs() < 1e-9);
        // The channel's phase carries φ_l + φ_T + 4πfd/c (Eq. 3.5 with γ_m = 1):
        let tag = h47(0.0, 0.0, 1.0);
        let h = backscatter_channel(F, &thesis_antenna(), &tag, &[], &[]).unwrap();
        let expected =
            hardware_phase_rad(F, &notes) + tag_phase_rad(F, &tag.electrical) + 2.0 * k(F) * 1.0;
        assert!(wrap(h.arg() - expected).abs() < 1e-9);
    }

    #[test]
    fn rssi_is_eq_3_4_with_friis_eta() {
        // Eq. 3.4: μ_l μ_T (g_A/d0)² γ_m = η^{-1/2} 10^{rssi/20 − 1.5}, γ_m = 1, with the tag's
        // voltage gain and the 1/√2 polarisation factor inside the per-path amplitude.
        let tag = h47(0.0, 0.0, 2.0);
        let h = backscatter_channel(F, &thesis_antenna(), &tag, &[], &[]).unwrap();
        let rssi = rssi_dbm_from_channel(h, F, 30.0);
        let mu_l = 10f64.powf(-2.0 * CABLE_LOSS_DB / 20.0);
        let mu_t = 10f64.powf(-REVERSE_LINK_LOSS_DB / 20.0);
        let g = 10f64.powf(8.0 / 20.0) * 10f64.powf(2.0 / 20.0) * FRAC_1_SQRT_2;
        let lhs = mu_l * mu_t * (g / 2.0).powi(2);
        let rhs = eta_watts(F, 30.0).powf(-0.5) * 10f64.powf(rssi / 20.0 - 1.5);
        assert!((lhs / rhs - 1.0).abs() < 1e-12);
    }

    #[test]
    fn an_h47_at_one_metre_reads_minus_45_dbm_and_the_read_range_is_the_thesis_6_to_10_m() {
        let antenna = thesis_antenna();
        let b = link_budget(
            F,
            30.0,
            &antenna,
            &h47(0.0, 0.0, 1.0),
            &[],
            &[],
            READER_MAX_SENSITIVITY_DBM,
        )
        .unwrap();
        println!(
            "H47 at 1 m, 30 dBm: forward {:.2} dBm at the chip, RSSI {:.2} dBm",
            b.forward_power_at_tag_dbm, b.rssi_dbm
        );
        assert!(
            (b.rssi_dbm + 45.0).abs() < 0.1 && (b.forward_power_at_tag_dbm - 4.27).abs() < 0.05
        );
        assert!(b.readable && !b.tag_overdriven);
        // Largest boresight distance that is still readable, and which link limits it.
        let budget = |d: f64| {
            link_budget(
                F,
                30.0,
                &antenna,
                &h47(0.0, 0.0, d),
                &[],
                &[],
                READER_MAX_SENSITIVITY_DBM,
            )
            .unwrap()
        };
        let limit = |pred: &dyn Fn(&LinkBudget) -> bool| {
            let (mut lo, mut hi) = (1.0, 100.0);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if pred(&budget(mid)) {
                    lo = mid
                } else {
                    hi = mid
                }
            }
            lo
        };
        let forward = limit(&|b| b.tag_powered);
        let reverse = limit(&|b| b.reader_hears_tag);
        let range = limit(&|b| b.readable);
        println!("boresight read range at 30 dBm: {range:.2} m (forward limit {forward:.2} m, reverse limit {reverse:.2} m); thesis Sec. 3.5.1: 6~10 m");
        assert!((6.0..=10.0).contains(&range));
        // Overdrive flag: closer than ~0.33 m at 30 dBm.
        assert!(budget(0.3).tag_overdriven || budget(0.2).tag_overdriven);
    }

    #[test]
    fn receive_sensitivity_table_values_are_db_above_the_maximum_sensitivity() {
        assert_eq!(reader_sensitivity_dbm(0).unwrap(), -84.0);
        assert_eq!(reader_sensitivity_dbm(10).unwrap(), -74.0);
        assert_eq!(reader_sensitivity_dbm(50).unwrap(), -34.0);
        assert!(reader_sensitivity_dbm(-1).is_err() && reader_sensitivity_dbm(129).is_err());
    }

    #[test]
    fn single_dipole_roll_moves_the_phase_by_twice_the_angle_and_its_axis_is_a_null() {
        let antenna = thesis_antenna();
        let at = |axis: Vector3<f64>| {
            let tag = Tag::single_dipole(Point3::new(0.0, 0.0, 1.0), Unit::new_normalize(axis));
            backscatter_channel(F, &antenna, &tag, &[], &[]).unwrap()
        };
        let h0 = at(Vector3::x());
        for psi in [0.3, 1.0, 2.0] {
            let h = at(Vector3::new(f64::cos(psi), f64::sin(psi), 0.0));
            assert!((h.norm() / h0.norm() - 1.0).abs() < 1e-12);
            assert!(wrap(h.arg() - h0.arg() - 2.0 * psi).abs() < 1e-9);
        }
        // sin θ pattern: dipole 30° from the line of sight → round trip ∝ sin²30° = 0.25.
        let h = at(Vector3::new(0.5, 0.0, 0.75f64.sqrt()));
        assert!((h.norm() / h0.norm() - 0.25).abs() < 1e-12);
        assert!(at(Vector3::z()).norm() < 1e-20);
        let b = link_budget(
            F,
            30.0,
            &antenna,
            &Tag::single_dipole(Point3::new(0.0, 0.0, 1.0), Vector3::z_axis()),
            &[],
            &[],
            -84.0,
        )
        .unwrap();
        assert!(
            !b.readable
                && b.rssi_dbm == POWER_FLOOR_DBM
                && b.forward_power_at_tag_dbm == POWER_FLOOR_DBM
        );
        // The dual dipole is isotropic: orientation does not matter.
        let d1 = backscatter_channel(
            F,
            &antenna,
            &Tag::h47(Point3::new(0.0, 0.0, 1.0), Vector3::x_axis()),
            &[],
            &[],
        )
        .unwrap();
        let d2 = backscatter_channel(
            F,
            &antenna,
            &Tag::h47(Point3::new(0.0, 0.0, 1.0), Vector3::z_axis()),
            &[],
            &[],
        )
        .unwrap();
        assert!((d1 - d2).norm() < 1e-20);
    }

    #[test]
    fn frequency_selective_fading_comes_out_of_the_multipath_model() {
        let antenna = Antenna::thesis(
            Point3::new(0.0, 0.0, 2.5),
            Unit::new_normalize(-Vector3::z()),
        );
        let tag = h47(0.3, 0.2, 1.0);
        let std_over = |reflectors: &[Reflector], channels: &[f64]| {
            let r: Vec<f64> = channels
                .iter()
                .map(|&f| {
                    rssi_dbm_from_channel(
                        backscatter_channel(f, &antenna, &tag, reflectors, &[]).unwrap(),
                        f,
                        30.0,
                    )
                })
                .collect();
            std_ddof0(&r)
        };
        let fcc: Vec<f64> = (0..50).map(|i| 902.75e6 + 500e3 * f64::from(i)).collect();
        let china: Vec<f64> = (0..16)
            .map(|i| CHINA_CHANNEL_1_HZ + CHINA_CHANNEL_SPACING_HZ * f64::from(i))
            .collect();
        let room = [
            Reflector {
                position: Point3::new(0.3, 0.2, -0.2),
                mu: 0.5,
                phi: PI,
            }, // floor below the tag
            Reflector {
                position: Point3::new(-2.0, 0.5, 1.5),
                mu: 0.3,
                phi: 2.0,
            }, // wall
            Reflector {
                position: Point3::new(1.2, -1.5, 1.0),
                mu: 0.2,
                phi: -1.0,
            }, // furniture
        ];
        let free = std_over(&[], &fcc);
        println!("RSSI std across channels: free space FCC {free:.3} dB (λ⁴ only); room FCC {:.2} dB, China {:.2} dB; notes: 1.4-2.2 dB across channels",
            std_over(&room, &fcc), std_over(&room, &china));
        assert!(free < 0.2);
    }

    #[test]
    fn invalid_scenes_return_typed_errors_not_panics() {
        let antenna = thesis_antenna();
        let at_antenna = h47(0.0, 0.0, 0.0);
        assert!(matches!(
            backscatter_channel(F, &antenna, &at_antenna, &[], &[]),
            Err(ChannelError::DegenerateGeometry { .. })
        ));
        let tag = h47(0.0, 0.0, 1.0);
        let on_tag = [Reflector {
            position: tag.position,
            mu: 0.5,
            phi: 0.0,
        }];
        assert!(matches!(
            backscatter_channel(F, &antenna, &tag, &on_tag, &[]),
            Err(ChannelError::DegenerateGeometry { .. })
        ));
        let bad_mu = [Reflector {
            position: Point3::new(1.0, 0.0, 1.0),
            mu: 1.5,
            phi: 0.0,
        }];
        assert!(matches!(
            backscatter_channel(F, &antenna, &tag, &bad_mu, &[]),
            Err(ChannelError::OutOfRange { .. })
        ));
        assert!(matches!(
            backscatter_channel(F, &antenna, &h47(f64::NAN, 0.0, 1.0), &[], &[]),
            Err(ChannelError::NonFinite { .. })
        ));
        let zero = Antenna {
            boresight: Unit::new_unchecked(Vector3::zeros()),
            ..antenna
        };
        assert!(matches!(
            backscatter_channel(F, &zero, &tag, &[], &[]),
            Err(ChannelError::ZeroDirection { .. })
        ));
        assert!(matches!(
            backscatter_channel(0.0, &antenna, &tag, &[], &[]),
            Err(ChannelError::InvalidFrequency { .. })
        ));
        assert!(matches!(
            ReaderMode::from_mode_identifier(7),
            Err(ChannelError::UnknownModeIdentifier(7))
        ));
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        assert!(report(
            f64::INFINITY,
            -50.0,
            0.0,
            F,
            ReaderMode::MaxThroughput,
            &mut rng
        )
        .is_err());
        assert!(report(0.0, f64::NAN, 0.0, F, ReaderMode::MaxThroughput, &mut rng).is_err());
        // A non-normalised boresight from a scene file is re-normalised, not trusted.
        let long = Antenna {
            boresight: Unit::new_unchecked(Vector3::new(0.0, 0.0, 5.0)),
            ..antenna
        };
        assert_eq!(
            backscatter_channel(F, &long, &tag, &[], &[]).unwrap(),
            backscatter_channel(F, &antenna, &tag, &[], &[]).unwrap()
        );
    }

    #[test]
    fn mode_identifiers_round_trip() {
        for id in [0, 1, 2, 3, 4, 5, 1000, 1002, 1003, 1004] {
            assert_eq!(
                ReaderMode::from_mode_identifier(id)
                    .unwrap()
                    .mode_identifier(),
                id
            );
        }
        assert!(!ReaderMode::MaxThroughput.pr_ask() && ReaderMode::AutoSetDenseReader.pr_ask());
    }

    // --- report ---------------------------------------------------------------------------

    #[test]
    fn report_is_deterministic_given_the_seed_and_modes_draw_the_same_stream() {
        let draw = |mode: ReaderMode, seed: u64| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let reads: Vec<Reported> = (0..100)
                .map(|i| report(0.1 * f64::from(i), -55.0, 0.2, F, mode, &mut rng).unwrap())
                .collect();
            (reads, rng.gen::<u64>())
        };
        assert_eq!(
            draw(ReaderMode::DenseReaderM4, 9),
            draw(ReaderMode::DenseReaderM4, 9)
        );
        assert_ne!(
            draw(ReaderMode::DenseReaderM4, 9).0,
            draw(ReaderMode::DenseReaderM4, 10).0
        );
        let (a, next_a) = draw(ReaderMode::MaxThroughput, 9);
        let (b, next_b) = draw(ReaderMode::DenseReaderM4, 9);
        assert_eq!(next_a, next_b);
        assert!(a
            .iter()
            .zip(&b)
            .all(|(x, y)| x.rssi_centi_dbm == y.rssi_centi_dbm && x.doppler_raw == y.doppler_raw));
    }

    #[test]
    fn max_throughput_reports_the_true_phase_and_dense_modes_need_eq_3_6() {
        let model = noiseless();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let step = TAU / 1024.0;
        let mut plus_pi = 0;
        for i in 0..2000 {
            let truth = ReadTruth {
                phase_rad: 0.0137 * f64::from(i) - 7.0,
                rssi_dbm: -50.0,
                radial_velocity_mps: 0.0,
                f_hz: F,
            };
            let mt =
                report_with_model(&truth, ReaderMode::MaxThroughput, &model, &mut rng).unwrap();
            assert!(wrap(raw_to_rad(mt.phase_raw) - truth.phase_rad).abs() <= step / 2.0 + 1e-12);
            let dense =
                report_with_model(&truth, ReaderMode::DenseReaderM8, &model, &mut rng).unwrap();
            let reported = raw_to_rad(dense.phase_raw);
            // Eq. 3.6: φ = mod(−φ_report, π) recovers the true phase mod π.
            let for_use = (-reported).rem_euclid(PI);
            let d = (for_use - truth.phase_rad.rem_euclid(PI)).rem_euclid(PI);
            assert!(d.min(PI - d) <= step / 2.0 + 1e-12);
            if wrap(reported + truth.phase_rad).abs() > PI / 2.0 {
                plus_pi += 1;
            }
        }
        println!(
            "dense mode: {:.1} % of reads are −φ + π (PSK, assumed 50 %)",
            f64::from(plus_pi) / 20.0
        );
        assert!((900..=1100).contains(&plus_pi));
    }

    #[test]
    fn doppler_is_two_v_f_over_c_in_sixteenths_of_a_hertz() {
        let model = noiseless();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let approaching = radial_velocity_mps(
            &Point3::origin(),
            &Point3::new(0.0, 0.0, 2.0),
            &Vector3::new(0.3, 0.0, -1.0),
        )
        .unwrap();
        assert!((approaching - 1.0).abs() < 1e-15);
        let truth = ReadTruth {
            phase_rad: 0.0,
            rssi_dbm: -50.0,
            radial_velocity_mps: approaching,
            f_hz: F,
        };
        let r = report_with_model(&truth, ReaderMode::MaxThroughput, &model, &mut rng).unwrap();
        // 2·1·920.625e6/c = 6.14168 Hz = 98.27/16 Hz.
        assert_eq!(r.doppler_raw, 98);
        let fast = ReadTruth {
            radial_velocity_mps: -1e4,
            ..truth
        };
        assert_eq!(
            report_with_model(&fast, ReaderMode::MaxThroughput, &model, &mut rng)
                .unwrap()
                .doppler_raw,
            i16::MIN
        );
        assert_eq!(r.rssi_centi_dbm, -5000);
    }

    proptest! {
        #[test]
        fn reports_are_always_well_formed(
            phase in -1e3f64..1e3, rssi in -300.0f64..20.0, v in -1e3f64..1e3, f_hz in 1e6f64..3e9, seed in 0u64..1000, dense in any::<bool>(),
        ) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mode = if dense { ReaderMode::DenseReaderM4 } else { ReaderMode::MaxThroughput };
            let r = report(phase, rssi, v, f_hz, mode, &mut rng).unwrap();
            prop_assert!(r.phase_raw <= 4092 && r.phase_raw % 4 == 0);
            prop_assert!(r.rssi_centi_dbm % 50 == 0);
        }
    }

    /// The brief's item 7: 42,000 reads of static tags, 14-read groups as in the notes (one channel
    /// dwell), RSSI uniform within each of the notes' bands, Max Throughput (the notes' data
    /// show sporadic π jumps only, so they were not in a PSK mode). Ground truth: the notes.
    #[test]
    fn report_statistics_match_the_r420_notes() {
        struct Band {
            lo: f64,
            hi: f64,
            phase: f64,
            doppler: f64,
            name: &'static str,
        }
        let bands = [
            Band {
                lo: -45.0,
                hi: -35.0,
                phase: 0.022,
                doppler: 7.0,
                name: "> -45",
            },
            Band {
                lo: -55.0,
                hi: -45.0,
                phase: 0.057,
                doppler: 11.0,
                name: "-55..-45",
            },
            Band {
                lo: -65.0,
                hi: -55.0,
                phase: 0.13,
                doppler: 44.0,
                name: "-65..-55",
            },
            Band {
                lo: -75.0,
                hi: -65.0,
                phase: 0.47,
                doppler: 78.0,
                name: "< -65",
            },
        ];
        let groups = 750;
        let mut scene = ChaCha8Rng::seed_from_u64(2024);
        let mut reader = ChaCha8Rng::seed_from_u64(420);
        let (mut jumps, mut jump_groups, mut counted_reads, mut counted_groups) =
            (0usize, 0usize, 0usize, 0usize);
        let (mut rssi_sigmas, mut doppler_sum, mut doppler_n) = (Vec::new(), 0.0, 0usize);
        let mut band_results = Vec::new();
        println!("band (dBm)  | phase σ median: notes  sim   | Doppler σ median: notes  sim");
        for (bi, band) in bands.iter().enumerate() {
            let (mut phase_sigmas, mut doppler_sigmas) = (Vec::new(), Vec::new());
            for _ in 0..groups {
                let rssi = scene.gen_range(band.lo..band.hi);
                let truth = scene.gen_range(0.0..TAU);
                let f_hz = 902.75e6 + 500e3 * f64::from(scene.gen_range(0..50u32));
                let reads: Vec<Reported> = (0..NOTES_GROUP_READS)
                    .map(|_| {
                        report(
                            truth,
                            rssi,
                            0.0,
                            f_hz,
                            ReaderMode::MaxThroughput,
                            &mut reader,
                        )
                        .unwrap()
                    })
                    .collect();
                let phases: Vec<f64> = reads.iter().map(|r| raw_to_rad(r.phase_raw)).collect();
                let (sigma, mean) = circular_sigma(&phases);
                phase_sigmas.push(sigma);
                let dopplers: Vec<f64> = reads
                    .iter()
                    .map(|r| f64::from(r.doppler_raw) / 16.0)
                    .collect();
                doppler_sigmas.push(std_ddof0(&dopplers));
                let rssis: Vec<f64> = reads
                    .iter()
                    .map(|r| f64::from(r.rssi_centi_dbm) / 100.0)
                    .collect();
                rssi_sigmas.push(std_ddof0(&rssis));
                if bi < 3 {
                    // π jumps: reads about π from the group's mean (notes' definition), counted
                    // where noise alone cannot put a read there (σ ≤ 0.13 rad).
                    let n = phases
                        .iter()
                        .filter(|&&p| wrap(p - mean).abs() > PI / 2.0)
                        .count();
                    jumps += n;
                    jump_groups += usize::from(n > 0);
                    counted_reads += phases.len();
                    counted_groups += 1;
                    doppler_sum += dopplers.iter().sum::<f64>();
                    doppler_n += dopplers.len();
                }
            }
            let (ps, ds) = (median(phase_sigmas), median(doppler_sigmas));
            println!(
                "{:>11} |                 {:.3}  {:.3} |                    {:4.0}  {:5.1}",
                band.name, band.phase, ps, band.doppler, ds
            );
            band_results.push((band.name, ps / band.phase, ds / band.doppler));
        }
        let jump_fraction = jumps as f64 / counted_reads as f64;
        let group_fraction = jump_groups as f64 / counted_groups as f64;
        let rssi_sigma = median(rssi_sigmas);
        let doppler_mean = doppler_sum / doppler_n as f64;
        println!(
            "π-jump reads      notes 0.23 %   sim {:.2} % ({counted_reads} reads)",
            100.0 * jump_fraction
        );
        println!(
            "groups with jump  notes 2.9 %    sim {:.1} % ({counted_groups} groups of 14)",
            100.0 * group_fraction
        );
        println!(
            "RSSI σ median     notes 0.44 dB  sim {rssi_sigma:.3} dB (reported in 0.5 dB steps)"
        );
        println!("Doppler mean      notes +9.6 Hz  sim {doppler_mean:+.2} Hz");
        // Tolerances: phase and Doppler σ ±10 % (sampling ≈1 %, the rest for the band shape);
        // jumps ±3 binomial σ of the read count; groups 2–4.5 % (independent jumps give 3.2 %,
        // ±3 binomial σ of 2250 groups is ±1.1 %);
        // RSSI σ ±10 %; Doppler mean ±0.5 Hz (its standard error here is ≈0.1 Hz).
        for (name, phase_ratio, doppler_ratio) in band_results {
            assert!(
                (phase_ratio - 1.0).abs() < 0.10,
                "{name}: phase σ sim/notes = {phase_ratio}"
            );
            assert!(
                (doppler_ratio - 1.0).abs() < 0.10,
                "{name}: Doppler σ sim/notes = {doppler_ratio}"
            );
        }
        let three_sigma = 3.0 * (NOTES_PI_JUMP_FRACTION / counted_reads as f64).sqrt();
        assert!((jump_fraction - NOTES_PI_JUMP_FRACTION).abs() < three_sigma);
        assert!((0.02..0.045).contains(&group_fraction));
        assert!((rssi_sigma / NOTES_RSSI_SIGMA_DB - 1.0).abs() < 0.10);
        assert!((doppler_mean - NOTES_DOPPLER_BIAS_HZ).abs() < 0.5);
    }

    #[test]
    fn noise_levels_are_the_notes_figures_corrected_for_group_size_and_quantisation() {
        let m = ReportModel::r420_notes();
        for (s, (rssi, notes)) in m.phase_sigma_rad.iter().zip(NOTES_PHASE_SIGMA_BANDS) {
            assert_eq!(s.rssi_dbm, rssi);
            assert!(s.sigma > notes && s.sigma < notes / 0.93);
        }
        assert!(
            (phase_noise_sigma_rad(&m, -20.0) * 10.0 - m.phase_sigma_rad[0].sigma).abs() < 1e-15
        );
        let mid = phase_noise_sigma_rad(&m, -55.0);
        assert!(
            (mid - (m.phase_sigma_rad[1].sigma * m.phase_sigma_rad[2].sigma).sqrt()).abs() < 1e-12
        );
        assert!(
            (phase_noise_sigma_rad(&m, -90.0) / m.phase_sigma_rad[3].sigma - 10.0).abs() < 1e-9
        );
        assert!(doppler_noise_sigma_hz(&m, -300.0) <= 2048.0);
        // Revisit offsets: two visits differ by a median 0.04 rad.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let d: Vec<f64> = (0..20_000)
            .map(|_| {
                (channel_visit_phase_offset_rad(&mut rng)
                    - channel_visit_phase_offset_rad(&mut rng))
                .abs()
            })
            .collect();
        assert!((median(d) - NOTES_REVISIT_MEDIAN_SHIFT_RAD).abs() < 0.002);
    }
}
