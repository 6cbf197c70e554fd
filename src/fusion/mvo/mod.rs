//! RF-MVO (thesis ch. 4): 3-D positions of stationary tags, and the scale of a monocular
//! camera's path, from two antennas and a camera moving together on a path nobody measured.
//! Plain functions over plain data (nalgebra); no I/O, no threads, no OpenCV. The math, by
//! thesis equation:
//!
//! | equations | what | where |
//! |---|---|---|
//! | Sec. 4.3.1 | virtual arrays of L reads, L − 1 overlap | [`array::virtual_arrays`] |
//! | 4.3-4.6 | phase differences, ambiguity ΔN (per channel, or across hops with offsets) | [`phase::phase_differences`], [`phase::ambiguity_eq_4_6`] |
//! | 4.7-4.9 | scale range γ_min, γ_max; the γ grid | [`scale::scale_range`], [`scale::scale_lower_bound_eq_4_8`], [`scale::scale_upper_bound_eq_4_9`], [`scale::scale_grid`] |
//! | 4.1, 4.18 | (α, β) ↔ direction vector | [`doa::SearchFrame`] |
//! | 4.10-4.11 | spatial power spectrum P(α, β, γ) | [`spectrum::power_eq_4_10`] (exact), the kernel in [`spectrum::search_eq_4_12`] |
//! | 4.12 | joint γ over M antennas, per-antenna DOA | [`spectrum::search_eq_4_12`] |
//! | 4.13-4.14 | DOA averaging over overlapping arrays | [`doa::average_doas_eq_4_13`] (called per array by [`locate`]) |
//! | 4.15-4.18, 4.21 | lines, least-squares intersection by SVD | [`lines::intersect_lines_eq_4_21`] |
//! | 4.19 | local frames to the global frame | [`global::global_origins_eq_4_19`] |
//! | 4.20 | DOA refinement ±μ at fixed γ | [`spectrum::refine_eq_4_20`] |
//! | 4.22-4.23 | joint cost, residuals, Jacobian, damped step | [`optimize::JointProblem`] |
//! | Algorithm 1 | the coarse-to-fine loop | [`locate::Locator`] |
//! | 4.24-4.31 | HDOP | [`hdop::hdop_eq_4_31`] |
//! | Sec. 4.5 | the lowest-HDOP estimate per tag | [`locate::Locator::lowest_hdop`], [`locate::Locator::locate_tag`] |
//! | (ours) | circle / mirror families of equally good positions | [`geometry::resolve_family`] |
//! | (ours) | answers behind the antennas mirrored or skipped | [`locate`], [`geometry::in_front`] |
//! | (ours) | Eq. 4.22 over the whole track at one γ | [`track::refine_over_track`] ([`Selection::WholeTrack`]) |
//!
//! Frames: the input is in the VO frame (camera positions in VO units, antenna offsets in
//! metres along the VO axes); estimates are metres along the VO axes from the VO frame's origin.
//! The search hemisphere is the half-space the antennas face (`MvoSettings::boresight`) and
//! HDOP's horizontal plane is perpendicular to `MvoSettings::up`; the defaults are those of the
//! OpenCV camera frame (z forward, y down) of the first VO frame. Phases are Eq. 4.3's: growing
//! with distance (the R420 reverses the sign in its PR-ASK modes: undo it before), mod 2π, or
//! mod π with [`PhaseModulus::Pi`].
//!
//! The entry point is [`locate_tag`] (or a [`Locator`] reused across tags); what it departs
//! from in the thesis, and why, is said in each module (Eq. 4.8's noise margin, the averaging
//! of unit vectors, Eq. 4.20's window in a chart about the coarse peak, Algorithm 1's
//! monotone acceptance and hand-written damping instead of the `levenberg-marquardt` crate,
//! answers behind the antennas, the whole-track alternative to Sec. 4.5's selection).

pub mod array;
pub mod doa;
pub mod error;
pub mod geometry;
pub mod global;
pub mod hdop;
pub mod lines;
pub mod locate;
pub mod optimize;
pub mod phase;
pub mod pose;
pub mod scale;
pub mod settings;
pub mod spectrum;
pub mod track;

#[cfg(test)]
mod tests;

pub use array::{virtual_arrays, ArraySample, VirtualArray};
pub use error::MvoError;
pub use geometry::Geometry;
pub use locate::{locate_tag, ArrayEstimate, ArrayEstimates, Locator, TagEstimate};
pub use settings::{MvoSettings, PhaseModulus, Selection};
