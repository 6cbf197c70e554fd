//! The camera source: V4L2 frames on the shared timeline (`shared/docs/DESIGN.md`, "The flow"
//! and "Time"). No thesis equation lives here; this is the camera half of the data the
//! equations of ch. 3-5 consume (thesis Eq. 3.37 matches each frame time t_c with the nearest
//! reads, so t_c must be on the reader's clock: UTC).
//!
//! The layers, bottom up:
//!
//! - [`FrameDevice`]: one open capture device handing out [`RawFrame`]s (the bytes as the
//!   driver filled the buffer, its sequence number and its `CLOCK_MONOTONIC` timestamp). The
//!   real one is [`v4l::V4lDevice`] (MMAP streaming through the `v4l` crate); everything above
//!   it takes the trait, so it is tested with devices written in the tests (these machines
//!   have no camera and no v4l2loopback).
//! - [`negotiate`]: does the device offer the [`PixelFormat`], size and frame rate asked for
//!   ([`CameraSettings`])? A pure function over what the device enumerated; a
//!   [`NegotiationError`] says what was asked and everything the device offers.
//! - [`convert`]: a [`RawFrame`] to BGR pixels (YUYV through OpenCV's `cvtColor`, MJPG through
//!   `imdecode`), every length checked first; a corrupt frame is a typed error.
//! - [`clock`]: `CLOCK_MONOTONIC` buffer times to UTC through a measured monotonic-to-realtime
//!   offset (tightest of a few bracketed reads, re-measured periodically to follow NTP steps).
//!   The only place in the camera source that reads the host's clocks.
//! - [`sequence`]: dropped frames from gaps in the buffer sequence numbers.
//! - [`source`]: [`CameraSource`], the thread that runs a device (device I/O blocks), converts
//!   frames and offers them to a bounded sink without ever blocking the device, reopens a
//!   device that failed or vanished with backoff, and counts everything ([`CameraCounts`]).

pub mod clock;
pub mod convert;
pub mod negotiate;
pub mod sequence;
pub mod source;
pub mod v4l;

use std::fmt;
use std::path::PathBuf;
use std::time::Duration;

pub use clock::{Clocks, OffsetTracker, SystemClocks};
pub use convert::ConvertError;
pub use negotiate::{Interval, NegotiationError};
pub use source::{
    CameraCounts, CameraHandle, CameraSource, CameraStats, CapturedFrame, DeviceOpener, FrameSink,
    Offered, SourceOptions,
};

/// The pixel formats the camera source captures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum PixelFormat {
    /// Motion JPEG: every frame a complete JPEG (what USB webcams send at high resolutions).
    Mjpg,
    /// YUYV 4:2:2 (`Y0 U Y1 V` per pixel pair), uncompressed.
    Yuyv,
}

impl PixelFormat {
    /// The V4L2 four-character code.
    pub fn fourcc(self) -> [u8; 4] {
        match self {
            Self::Mjpg => *b"MJPG",
            Self::Yuyv => *b"YUYV",
        }
    }

    /// The format with this four-character code, if it is one of ours.
    pub fn from_fourcc(code: [u8; 4]) -> Option<Self> {
        match &code {
            b"MJPG" => Some(Self::Mjpg),
            b"YUYV" => Some(Self::Yuyv),
            _ => None,
        }
    }
}

impl fmt::Display for PixelFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Mjpg => "MJPG",
            Self::Yuyv => "YUYV",
        })
    }
}

/// What to capture: the device node and the mode asked of it.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct CameraSettings {
    /// The device node, e.g. `/dev/video0`.
    pub device: PathBuf,
    /// Pixel format.
    pub pixel_format: PixelFormat,
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// Frames per second.
    pub fps: u32,
}

impl CameraSettings {
    /// The mode asked for, written as in error messages: `MJPG 640x480 at 30 fps`.
    pub fn describe(&self) -> String {
        format!(
            "{} {}x{} at {} fps",
            self.pixel_format, self.width, self.height, self.fps
        )
    }
}

/// The mode a device was set to, as the driver reported it back.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct CameraMode {
    /// Pixel format.
    pub pixel_format: PixelFormat,
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// Bytes per line of an uncompressed frame (0 for MJPG, or when the rows are packed).
    pub bytes_per_line: u32,
    /// Seconds per frame.
    pub interval: Interval,
}

impl CameraMode {
    /// Frames per second (`None` for a degenerate interval with a zero term).
    pub fn fps(&self) -> Option<f64> {
        self.interval.fps()
    }
}

impl fmt::Display for CameraMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} {}x{} at {} fps",
            self.pixel_format,
            self.width,
            self.height,
            negotiate::fps_text(self.interval)
        )
    }
}

/// One buffer as the device filled it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RawFrame {
    /// The image bytes (`bytesused` of the buffer): a JPEG for MJPG, `Y0 U Y1 V` pairs for
    /// YUYV.
    pub bytes: Vec<u8>,
    /// How the bytes are laid out.
    pub format: PixelFormat,
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// Bytes per line for YUYV (0: packed, `2 * width`); ignored for MJPG.
    pub bytes_per_line: u32,
    /// The driver's frame counter (`v4l2_buffer.sequence`); a gap means frames were lost.
    pub sequence: u32,
    /// When the frame was captured, ns on `CLOCK_MONOTONIC` (the buffer timestamp).
    pub monotonic_ns: i64,
}

/// Why the camera could not give a frame. Each message names the device (or the frame) and
/// says what was expected.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    /// The device node cannot be opened (missing, no permission, busy...).
    #[error("camera {}: cannot open: {error}", device.display())]
    Open {
        /// The device node.
        device: PathBuf,
        /// Why.
        error: std::io::Error,
    },
    /// The node is not a V4L2 video capture device with streaming I/O.
    #[error("camera {}: not a V4L2 capture device: {why}", device.display())]
    NotCapture {
        /// The device node.
        device: PathBuf,
        /// What it lacks.
        why: String,
    },
    /// The device does not offer the mode asked for.
    #[error(transparent)]
    Negotiation(#[from] Box<NegotiationError>),
    /// An ioctl or the buffer queue failed.
    #[error("camera {}: {op}: {error}", device.display())]
    Io {
        /// The device node.
        device: PathBuf,
        /// The operation (VIDIOC_DQBUF, ...).
        op: &'static str,
        /// Why.
        error: std::io::Error,
    },
    /// The device went away (unplugged: ENODEV).
    #[error("camera {}: the device vanished", device.display())]
    Vanished {
        /// The device node.
        device: PathBuf,
    },
    /// No frame came within the timeout.
    #[error("camera {}: no frame within {after:?}", device.display())]
    Timeout {
        /// The device node.
        device: PathBuf,
        /// The timeout.
        after: Duration,
    },
    /// A buffer the driver returned does not hold a usable frame (flagged as an error, or its
    /// length does not fit); the device itself goes on.
    #[error("camera {}: frame {sequence}: {why}", device.display())]
    BadBuffer {
        /// The device node.
        device: PathBuf,
        /// The buffer's sequence number.
        sequence: u32,
        /// What is wrong with it.
        why: String,
    },
    /// A frame's bytes do not convert to an image (a corrupt or truncated JPEG, a YUYV buffer
    /// of the wrong length).
    #[error("frame {sequence}: {error}")]
    Decode {
        /// The frame's sequence number.
        sequence: u32,
        /// Why.
        error: ConvertError,
    },
    /// The `v4l` crate panicked on a value the driver returned (it converts some with
    /// `expect`); caught at the device boundary and reported instead.
    #[error("camera {}: {op}: the driver returned a value the v4l crate does not handle ({what})", device.display())]
    Driver {
        /// The device node.
        device: PathBuf,
        /// The operation.
        op: &'static str,
        /// The panic message.
        what: String,
    },
}

impl CameraError {
    /// Whether the error concerns one frame only (the device can go on) rather than the
    /// device (which must be closed and reopened).
    pub fn is_frame_error(&self) -> bool {
        matches!(self, Self::BadBuffer { .. } | Self::Decode { .. })
    }
}

/// One open capture device: hands out frames one at a time, blocking until the next is ready
/// or a timeout ([`CameraError::Timeout`]) passes. Dropping it closes the device.
pub trait FrameDevice: Send {
    /// The mode the device was set to.
    fn mode(&self) -> CameraMode;

    /// The next frame.
    ///
    /// # Errors
    /// [`CameraError::Timeout`] when no frame came in time (the device may still be fine);
    /// [`CameraError::BadBuffer`] / [`CameraError::Decode`] for one bad frame; any other
    /// variant means the device is unusable and must be reopened.
    fn next(&mut self) -> Result<RawFrame, CameraError>;
}
