//! `tagsight`: fuses an Impinj R420 RFID reader (LLRP) with a camera to tell which tagged object
//! is where and which way it faces (see `shared/docs/DESIGN.md`). The LLRP protocol itself lives
//! in the [`llrp`] crate; this crate holds everything above it.
//!
//! Modules:
//! - [`daemon`]: the actor graph: sources, sync, tasks, publisher, counters.
//! - [`model`]: value types shared by every stage: [`model::TagRead`], [`model::Epc`],
//!   [`model::Frame`], [`model::Timestamp`].
//! - [`results`]: what the tasks produce and the publisher sends (identities, trajectories,
//!   positions, orientations, synced reads, status).
//! - [`source`]: where reads and frames come from; today [`source::replay`], a recorded or
//!   simulated session directory on virtual time.
//! - [`sim`]: the scene simulator.
//! - [`vision`]: the OpenCV boundary: foreground (MOG2), Edge Boxes proposals, pixel -> world
//!   on the belt plane, camera and belt calibration.
//! - [`cli`]: the subcommands of the `tagsight` binary (`emulate`, `inventory`, `decode`,
//!   `replay`): their arguments and implementations. `src/main.rs` only parses and dispatches.

pub mod cli;
pub mod daemon;
pub mod model;
pub mod results;
pub mod sim;
pub mod source;
pub mod vision;
