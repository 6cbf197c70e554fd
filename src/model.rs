//! Value types shared by every stage of tagsight: what a tag read and a camera frame are and
//! how an instant is written. Sources produce them, fusion consumes them, and neither needs to
//! know about the other (`shared/docs/DESIGN.md`, "The flow").

pub use llrp::{Epc, TagRead};

/// An instant: nanoseconds since the Unix epoch (1970-01-01T00:00:00Z), UTC, as `i64`.
///
/// The one representation of time in tagsight (`shared/docs/DESIGN.md`, "Time"). The reader's
/// `FirstSeenTimestampUTC` (µs), the host's `CLOCK_REALTIME` and pcap packet times all convert
/// to it at their source; `i64` nanoseconds reach the year 2262, and a negative value is an
/// instant before 1970.
pub type Timestamp = i64;

/// One camera frame on the shared timeline.
///
/// `image` is the decoded picture (BGR, 8 bits per channel, as OpenCV decodes it), or `None`
/// when the source was asked not to decode pixels (a summary, a timing check): the frame's
/// place and time are known without them.
#[derive(Debug)]
pub struct Frame {
    /// 0-based position of the frame in its video.
    pub index: u64,
    /// When the frame was taken ([`Timestamp`]): from the camera's buffer timestamp converted
    /// at the source, or from a session's `frames.csv` in replay.
    pub utc_ns: Timestamp,
    /// The pixels, when decoded.
    pub image: Option<opencv::core::Mat>,
}

impl Frame {
    /// The bytes its pixels hold (0 without pixels): what a queue of frames is bounded by.
    pub fn image_bytes(&self) -> usize {
        use opencv::prelude::MatTraitConst;
        self.image
            .as_ref()
            .map_or(0, |m| m.total().saturating_mul(m.elem_size().unwrap_or(0)))
    }
}
