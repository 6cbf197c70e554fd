//! Calibration of the RF side of RF-Focus (thesis Sec. 3.3 and 3.4.3): the per-antenna,
//! per-channel hardware phase offset φ_h*(A, f), either from tags at known distances
//! ([`known_distance`], Eq. 3.34–3.35) or by the thesis' reflector method, which first measures
//! the tag-to-antenna distances from how a moved reflector changes RSSI and phase
//! ([`reflector`], Eq. 3.16–3.33, then Eq. 3.34); and the antenna positions in the camera frame
//! from tape-measured distances ([`antenna_position`], Eq. 3.36); both again online from
//! conveyor traffic ([`self_calibration`], ours).

pub mod antenna_file;
pub mod antenna_position;
pub mod input_file;
pub mod known_distance;
pub mod known_placements;
pub mod measurements;
pub mod reflector;
pub mod reflector_plan;
pub mod self_calibration;

pub use antenna_file::{AntennaEntry, AntennaFile, AntennaFileError};
pub use antenna_position::{locate_antenna, AntennaFit, LocateError};
pub use input_file::InputFileError;
pub use known_distance::{
    hardware_offsets_from_known_distances, KnownDistanceSample, OffsetCalibration, OffsetFit,
};
pub use known_placements::{KnownDistancesFile, Placement, PlacementError, PlacementSkips};
pub use reflector::{
    calibrate_with_reflector, ReflectorCalibration, ReflectorRead, ReflectorSession,
    ReflectorSkips, StepDirection, TagDistance, TagPair,
};

/// Why a phase-offset calibration could not run. Input comes from recorded sessions, so every
/// problem names the sample or the quantity.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    /// Nothing to calibrate from.
    #[error("no samples")]
    NoSamples,
    /// A sample is out of its domain.
    #[error("sample {index}: {what}")]
    InvalidSample {
        /// Position of the sample in the input.
        index: usize,
        /// What is wrong with it.
        what: &'static str,
    },
    /// One (antenna, channel) was given two different carrier frequencies.
    #[error("antenna {antenna} channel {channel}: samples disagree on the carrier frequency")]
    InconsistentFrequency {
        /// Antenna port.
        antenna: u16,
        /// Channel index.
        channel: u16,
    },
    /// The session description is inconsistent (named).
    #[error("reflector session: {0}")]
    InvalidSession(String),
    /// The reflector step between two positions is too long for Eq. 3.26 to fix the phase
    /// ambiguity: `2·(2πf/c)·D ≥ 2π` in the sense of the admissible interval's half-width.
    #[error("reflector step {step} ({step_m} m) is too long to resolve the phase ambiguity at {frequency_hz} Hz (must be < {limit_m} m)")]
    StepTooLong {
        /// Index of the step (between positions `step` and `step + 1`).
        step: usize,
        /// Its length, m.
        step_m: f64,
        /// The channel's carrier.
        frequency_hz: f64,
        /// The longest step that can be resolved, m.
        limit_m: f64,
    },
    /// No tag distance could be estimated (every pair skipped: see the counts).
    #[error("no tag distance could be estimated ({0})")]
    NoDistances(String),
}
