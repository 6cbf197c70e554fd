//! RF-Focus (thesis ch. 3): which moving object in the camera view carries which EPC, and is it
//! inside the region of interest. The math, by thesis equation:
//!
//! | equations | what | module |
//! |---|---|---|
//! | 3.6, 3.7, 3.35 (mod π) | phase cleaning, phase ↔ distance, wrapping | [`phase`] |
//! | 3.34 (maximiser) | exact `argmax Σ|cos(xᵢ − φ)|` | [`abs_cos`] |
//! | 3.34–3.35 | hardware offsets from known distances | [`calibration::known_distance`] |
//! | 3.16–3.33, then 3.34 | the reflector method | [`calibration::reflector`] |
//! | 3.36 | antenna positions from tape-measured distances | [`calibration::antenna_position`] |
//! | — | the offset table (TOML/JSON) | [`offsets`] |
//! | 3.37 (consumer side) | tag reads per frame, cleaned | [`observation`] |
//! | 3.38 | matching score Γ, closed form | [`score`] |
//! | 3.42, Sec. 3.5.4 | RSSI differencing, TagVision-, "Tell me what I see"-style | [`baselines`] |
//! | — | the scorer interface, method selection | [`scorer`] |
//! | 3.39–3.41 | three-sample search, trajectory, Γ̄ against δ_ROI | [`search`] |
//! | 3.38–3.41 over frames | per-tag state, decisions, counters | [`tracker`] |
//! | — (ours) | once-per-pass ROI entered/left events from the decisions | [`events`] |
//!
//! The entry point for the task actor is [`FocusTracker`]; the calibration tools call
//! [`calibration`]'s functions and write a [`PhaseOffsetTable`].

pub mod abs_cos;
pub mod baselines;
pub mod calibration;
pub mod coherence;
pub mod events;
pub mod observation;
pub mod offsets;
pub mod phase;
pub mod score;
pub mod scorer;
pub mod search;
pub mod tracker;

pub use observation::{Antenna, AntennaPair, AntennaPhase, Proposal, TagObservation};
pub use offsets::{OffsetEntry, PhaseOffsetTable};
pub use scorer::{MatchScorer, Method};
pub use search::RoiRule;
pub use tracker::{
    Decision, FocusCounters, FocusError, FocusParams, FocusSetup, FocusTracker, TrajectoryStep,
};
