//! RF-Orien3D (thesis ch. 5): the azimuth and elevation of the reader antenna seen from a
//! two-tag array, from the two tags' RSSI and phase under mutual coupling.
//!
//! - [`model`]: the fingerprint model (Eq. 5.1–5.5 per tag, Eq. 5.7, 5.8, 5.12 for the pair
//!   over the pattern grid), built from an [`crate::antenna::PatternSet`].
//! - [`spectrum`]: the orientation spectrum, the low-multipath estimator (Eq. 5.6, 5.9–5.11).
//! - [`multipath`]: the per-orientation multipath term of Eq. 5.13 in closed form (a Möbius
//!   map's nearest point), the thesis' grid search beside it, the feature image of Eq. 5.14.
//! - [`calibration`]: the tag phase shift (Eq. 5.15–5.24) and the scaled modulation factor
//!   (Eq. 5.25–5.28) from non-coupling and coupling recordings.
//! - [`cnn`]: the network of Sec. 5.3.2 / 5.7.2 (burn, CPU), inference and its weights file.
//! - [`train`]: simulated fingerprints from the model, pre-training and fine-tuning.
//! - [`fingerprint`]: the reader's reports to Eq. 5.4's convention, a window's reads combined.
//! - [`estimate`]: one fingerprint to one orientation (the CNN, else Eq. 5.11).
//! - [`coupling_file`]: φ_T and ε²ρ_T^Δ as `tagsight calibrate orien3d` writes them.
//!
//! Plain functions over plain data; uses [`crate::antenna`]'s types, never [`crate::sim`].

pub mod calibration;
pub mod cnn;
pub mod coupling_file;
pub mod estimate;
pub mod fingerprint;
pub mod model;
pub mod multipath;
pub mod spectrum;
pub mod train;
