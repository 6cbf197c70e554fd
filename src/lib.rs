//! `tagsight`: fuses an Impinj R420 RFID reader (LLRP) with a camera to tell which tagged object
//! is where and which way it faces (see `shared/docs/DESIGN.md`). The LLRP protocol itself lives
//! in the [`llrp`] crate; this crate holds everything above it.
//!
//! Modules:
//! - [`model`]: value types shared by every stage: [`model::TagRead`], [`model::Epc`],
//!   [`model::Frame`], [`model::Timestamp`].
//! - [`results`]: what the tasks produce and the publisher sends (identities, trajectories,
//!   positions, orientations, synced reads, status).
//! - [`publish`]: the iceoryx2 services the results go out on, their `#[repr(C)]` payloads,
//!   the publisher thread and a decoding subscriber (`docs/IPC.md`).
//! - [`source`]: where reads and frames come from; today [`source::replay`], a recorded or
//!   simulated session directory on virtual time.
//! - [`sim`]: the scene simulator.
//! - [`cli`]: the subcommands of the `tagsight` binary (`emulate`, `inventory`, `decode`,
//!   `replay`, `simulate`, `subscribe`): their arguments and implementations. `src/main.rs`
//!   only parses and dispatches.

pub mod cli;
pub mod model;
pub mod publish;
pub mod results;
pub mod sim;
pub mod source;
