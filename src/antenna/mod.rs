//! Antenna radiation patterns and mutual terms from NEC2, the method-of-moments wire solver
//! (thesis ch. 5, Sec. 5.4: "Simulating Radiation Pattern of Each Element in Two-RFID-Tag
//! Array"; the thesis used Matlab's antenna toolbox). The solver is `nec2c`, Debian package
//! `nec2c` (in `make deps`), driven as a program:
//!
//! - [`geometry`]: wire models from plain parameter structs: a straight dipole, a meandered
//!   dipole (length, width, turns, wire radius, chip impedance), a pair of tags at spacing D;
//!   the array frame and angle conventions; the strip → wire approximation.
//! - [`deck`]: a typed NEC2 deck (GW, GE, FR, LD, EX, RP/XQ, EN) and its writer, which refuses
//!   what nec2c would silently change.
//! - [`run`]: `nec2c -i deck -o out` in a temporary directory under a time limit; typed errors
//!   for a missing program ("install Debian package nec2c"), a failure exit, a timeout.
//! - [`output`]: nec2c's output parsed into typed values (input parameters per source, segment
//!   currents, power budget, pattern tables); bad or truncated output is an error naming the
//!   line, never a panic.
//! - [`pattern`]: a pattern set: the isolated tag, the pair's two-port Z-matrix and each tag's
//!   embedded element pattern over azimuth × elevation with the other tag terminated in its
//!   chip, and each tag's directivity toward the other.
//! - [`mod@file`]: pattern sets as versioned JSON files, loaded with a check against the spec
//!   (geometry, frequency, grid) they are wanted for.
//!
//! # What NEC2 models, and what it does not
//!
//! NEC2 solves the electric-field integral equation on thin round wires (current along the
//! axis only, the thin-wire kernel), in free space here. A tag's printed aluminium trace is a
//! flat strip: it is replaced by a round wire of the *equivalent radius* `a = w/4` for a strip of
//! width `w` ([`geometry::strip_equivalent_radius`]); the PET substrate, the adhesive and the
//! chip package are left out, and so is the object the tags are stuck on. The results are
//! therefore those of the wire model: for a real inlay, expect the resonance to move by a few
//! percent and the resistance to differ (conductor loss is not modelled unless a
//! [`deck::LoadKind::Conductivity`] load is given).
//!
//! # Checks against theory (in `tests/antenna_nec2.rs`, through the real nec2c)
//!
//! - A half-wave dipole (exactly λ/2, radius 1e-4 λ, 21 segments): NEC2 gives 79.66 + j45.12 Ω.
//!   Induced-EMF theory gives 73.13 + j42.54 Ω. The 6.5 Ω difference is expected: the theory
//!   assumes a sinusoidal current on an infinitely thin wire, and its resistance does not depend
//!   on the radius; NEC2 solves for the actual current of a wire of radius 1e-4 λ (thickness
//!   parameter 2·ln(2h/a) ≈ 17), which is not quite sinusoidal, driven by a gap source spread
//!   over one segment of λ/21. A thinner wire comes closer (1e-5 λ: 77.7 + j44.2 Ω); 41 or 81
//!   segments move the result by less than 1 Ω. Both are for the exact half wave, which is not
//!   resonant: the reactance is +j42 to +j45 Ω in both, and resonance is near 0.48 λ.
//! - Its pattern: the doughnut about the dipole axis, maximum broadside, nulls along the axis,
//!   directivity 2.16 dBi (theory 2.15 dBi).
//! - Two parallel side-by-side half-wave dipoles: Z₁₂ from the two-port against the induced-EMF
//!   formula (Si/Ci, implemented independently in the test): 41.9 − j34.0 Ω against 40.79 −
//!   j28.35 Ω at d = 0.25 λ, −16.3 − j31.3 Ω against −12.53 − j29.93 Ω at 0.5 λ; again the
//!   theory's sinusoidal currents on thin wires (1e-5 λ brings NEC to 41.6 − j32.3 Ω and
//!   −15.1 − j30.9 Ω).

pub mod deck;
pub mod file;
pub mod geometry;
pub mod output;
pub mod pattern;
pub mod run;

pub use file::{load_for, PatternFileError, FORMAT_VERSION};
pub use geometry::{ChipImpedance, MeanderDipole, StraightDipole, TagModel, TagPair};
pub use pattern::{compute, Geometry, PatternError, PatternGrid, PatternSet, PatternSpec};
pub use run::{Nec2c, RunError};
