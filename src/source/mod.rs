//! Sources: where tag reads and frames come from before they meet on one timeline
//! (`shared/docs/DESIGN.md`, "The flow"). Sources know nothing of fusion.
//!
//! - [`replay`]: a recorded or simulated session directory (pcap of the LLRP conversation,
//!   video, frame timestamps, manifest), yielded in timestamp order on virtual time.
//! - [`camera`]: a V4L2 camera (MMAP streaming, MJPG or YUYV), frames converted to BGR and
//!   timed in UTC on a thread of their own, with drop counters and reopen-with-backoff.
//!
//! The live reader source (`reader.rs`) of DESIGN.md is not written yet; `tagsight inventory`
//! and `tagsight record` talk to the reader through [`llrp::client`] directly.

pub mod camera;
pub mod replay;

/// LLRP's TCP port (LLRP 1.0.1 section 18.1; the R420 notes, "Identity"). In a capture, the
/// side on this port is the reader.
pub const LLRP_PORT: u16 = 5084;
