//! `tagsight`: fuses an Impinj R420 RFID reader (LLRP) with a camera to tell which tagged object
//! is where and which way it faces (see `shared/docs/DESIGN.md`). The LLRP protocol itself lives
//! in the [`llrp`] crate; this crate holds everything above it.
//!
//! Modules:
//! - [`antenna`]: radiation patterns and mutual terms of RFID tags and tag pairs from the NEC2
//!   method-of-moments solver (`nec2c`): deck writer, runner, output parser, pattern files.
//! - [`config`]: the daemon's TOML configuration, validated into typed settings with errors
//!   that name the key, file, line and column.
//! - [`daemon`]: the actor graph: sources, sync, tasks, publisher, counters.
//! - [`eval`]: the RF-Focus evaluation against a simulated session's ground truth (ROC,
//!   localisation error, plots; `tagsight eval`).
//! - [`fusion`]: the thesis' estimators as plain functions ([`fusion::focus`], RF-Focus;
//!   [`fusion::mvo`], RF-MVO's math).
//! - [`model`]: value types shared by every stage: [`model::TagRead`], [`model::Epc`],
//!   [`model::Frame`], [`model::Timestamp`].
//! - [`results`]: what the tasks produce and the publisher sends (identities, trajectories,
//!   positions, orientations, synced reads, status).
//! - [`source`]: where reads and frames come from: [`source::replay`], a recorded or
//!   simulated session directory on virtual time, and [`source::camera`], a V4L2 camera.
//! - [`sync`]: reads and frames on one host timeline: the reader clock offset, and per frame
//!   the nearest read of each (EPC, antenna) (thesis Eq. 3.37).
//! - [`publish`]: the iceoryx2 services the results go out on, their `#[repr(C)]` payloads,
//!   the publisher thread and a decoding subscriber (`docs/IPC.md`).
//! - [`sim`]: the scene simulator.
//! - [`record`]: a live reader and camera into a session directory (`tagsight record`).
//! - [`vision`]: the OpenCV boundary: foreground (MOG2), Edge Boxes proposals, pixel -> world
//!   on the belt plane, camera and belt calibration.
//! - [`cli`]: the subcommands of the `tagsight` binary (`emulate`, `inventory`, `decode`,
//!   `replay`, `simulate`, `record`, `subscribe`, `run`, `check-config`, `calibrate`, `eval`): their arguments and
//!   implementations. `src/main.rs` only parses and dispatches.

pub mod antenna;
pub mod bounded_read;
pub mod cli;
pub mod config;
pub mod daemon;
pub mod eval;
pub mod fusion;
pub mod model;
pub mod publish;
pub mod record;
pub mod results;
pub mod sim;
pub mod source;
pub mod stats;
pub mod sync;
pub mod vision;
