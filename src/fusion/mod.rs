//! The thesis' estimators as plain functions over plain data (`shared/docs/DESIGN.md`,
//! "Layout"): no I/O, no threads, no OpenCV. Each task's actor is a thin shell around its
//! module here. `fusion` never imports [`crate::sim`]: the simulator computes the world from
//! the full channel, fusion estimates with the thesis' working models, so a mistake in one is
//! not mirrored in the other.
//!
//! - [`focus`]: RF-Focus (thesis ch. 3), which tagged object on the conveyor carries which EPC,
//!   inside the region of interest or not, and its trajectory.
//! - [`mvo`]: RF-MVO (thesis ch. 4), the 3-D positions of stationary tags and the scale of a
//!   monocular camera's path, from antennas and a camera moving together.
//! - [`orien3d`]: RF-Orien3D (thesis ch. 5), the azimuth and elevation of a two-tag array
//!   from the coupled tags' fingerprints: model, spectrum, feature image, CNN.

pub mod focus;
pub mod mvo;
pub mod orien3d;
