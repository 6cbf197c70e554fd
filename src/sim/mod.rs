//! The scene simulator: what an R420 and a camera beside a conveyor or on a cart would have
//! produced, from a scene description, with every modelling constant taken from the thesis or
//! the R420 notes. `sim` and `fusion` share value types, never equations (DESIGN.md).
//!
//! - [`avi`]: a small MJPG AVI (RIFF) muxer for already-encoded JPEG frames.
//! - [`camera`]: pinhole + Brown–Conrady projection shared by the renderer and the truth.
//! - [`channel`]: the RF channel (thesis Eq. 3.1-3.8, 5.2), link budget, and the R420's
//!   reporting: sign, π ambiguity, quantisation, noise (R420 notes).
//! - [`clutter`]: a room's diffuse scatterers (floor, ceiling, frame, furniture), sized
//!   against real-reader data (issue 12 item 9).
//! - [`field`]: the emulator's tag field during a simulation: scheduler + channel over a
//!   moving world.
//! - [`install`]: simulated calibration sessions with an installer's errors (checkerboard
//!   views, a belt photo, tape measurements, a hand-placed tag rig) for `calibrate all`.
//! - [`jpeg`]: the simulated camera's MJPG encoder (TurboJPEG, a webcam's settings).
//! - [`rf_world`]: the scene as the RF side sees it (antennas, tags, reflectors, obstacles).
//! - [`scene`]: the TOML scene schema, the shipped scenes (`config/scenes/`), `--set`
//!   overrides, and motion over time.
//! - [`schedule`]: Gen2 read scheduling: antennas cycled, channels hopped, slotted ALOHA.
//! - [`session`]: `tagsight simulate`: scene to session directory on virtual time.
//! - [`truth`]: the ground truth written as `truth.json`.
//! - [`world`]: what the camera sees at one instant (quads, cuboids, textures), as plain data.
//! - [`render`]: a [`world::WorldSnapshot`] drawn with OpenCV as the camera sees it.
//! - [`video`]: MJPG AVI + `frames.csv` writer and reader, PNG snapshots.

pub mod array_coupling;
pub mod avi;
pub mod camera;
pub mod channel;
pub mod clutter;
pub mod field;
pub mod install;
pub mod jpeg;
pub mod poses;
pub mod render;
pub mod rf_world;
pub mod scene;
pub mod schedule;
pub mod session;
pub mod truth;
pub mod video;
pub mod world;
