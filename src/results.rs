//! What the task actors produce and the publisher sends (`shared/docs/DESIGN.md`, "Publishing"):
//! plain Rust values, one type per result kind. The publisher ([`crate::publish`]) turns each
//! into its fixed-size `#[repr(C)]` payload; nothing here knows about shared memory, and the
//! task actors know nothing else about publishing.
//!
//! Units: time in [`Timestamp`] (UTC ns), positions in metres in the task's world frame, angles
//! in radians, pixels in the camera image (origin top left, x right, y down).

use serde::Serialize;

use crate::model::{Epc, TagRead, Timestamp};

/// Which task produced a result: its 0-based position in the config's task list.
pub type TaskId = u16;

/// An axis-aligned box in the image, pixels.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct PixelBox {
    /// Left edge.
    pub x: f32,
    /// Top edge.
    pub y: f32,
    /// Width.
    pub w: f32,
    /// Height.
    pub h: f32,
}

/// One read as the sync actor placed it on the host timeline (the pass-through `reads` task).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SyncedRead {
    /// The task that published it.
    pub task: TaskId,
    /// The read as the reader reported it.
    pub read: TagRead,
    /// The read's time on the host timeline: the reader's FirstSeenTimestampUTC minus the
    /// estimated reader-minus-host offset (or the arrival time when the reader gave none).
    pub utc_ns: Timestamp,
}

/// Which EPC a camera object carries, and whether it is inside the region of interest
/// (RF-Focus, thesis ch. 3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Identity {
    /// The task that published it.
    pub task: TaskId,
    /// The frame time the decision refers to.
    pub utc_ns: Timestamp,
    /// The tag.
    pub epc: Epc,
    /// Inside the region of interest (the trajectory's average score passed δ_ROI, Eq. 3.41).
    pub in_roi: bool,
    /// The matching score behind the decision, 0..1 (Eq. 3.38/3.41).
    pub score: f64,
    /// The object's box in that frame.
    pub bbox: PixelBox,
}

/// One point of an object's trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrajectoryPoint {
    /// The frame's time.
    pub utc_ns: Timestamp,
    /// The object's position in the world frame, metres.
    pub position_m: [f64; 3],
    /// The object's box in that frame.
    pub bbox: PixelBox,
}

/// The track of the object carrying `epc` over the last frames (RF-Focus, Eq. 3.40).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Trajectory {
    /// The task that published it.
    pub task: TaskId,
    /// The newest point's time.
    pub utc_ns: Timestamp,
    /// The tag.
    pub epc: Epc,
    /// Oldest first.
    pub points: Vec<TrajectoryPoint>,
}

/// Where a stationary tag is (RF-MVO, thesis ch. 4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Position {
    /// The task that published it.
    pub task: TaskId,
    /// When the estimate was made.
    pub utc_ns: Timestamp,
    /// The tag.
    pub epc: Epc,
    /// Position in the world frame, metres.
    pub position_m: [f64; 3],
    /// Horizontal dilution of precision of the estimate (Sec. 4.5).
    pub hdop: f64,
    /// γ*: metres per unit of the camera path (Eq. 4.2); 1 for a known metric path.
    pub scale: f64,
    /// The reference array index (k − 1, Sec. 4.3.1) of the group the estimate is made in.
    pub array_index: u32,
    /// Array groups with an estimate behind it.
    pub arrays: u32,
    /// Whether the antenna positions determine the point, or leave a family of equally good
    /// ones of which this is the member in front of the antennas.
    pub family: PositionFamily,
}

/// How far the antenna positions determine a [`Position`] (`fusion::mvo::Geometry`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PositionFamily {
    /// One point fits best.
    #[default]
    Determined,
    /// The positions lie in a plane: the point and its mirror image fit equally.
    Mirror,
    /// The positions lie on a line: a circle around it fits equally.
    Circle,
}

impl PositionFamily {
    /// The name in JSON (`determined`, `mirror`, `circle`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Determined => "determined",
            Self::Mirror => "mirror",
            Self::Circle => "circle",
        }
    }
}

/// Which way an object carrying a two-tag array faces (RF-Orien3D, thesis ch. 5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Orientation {
    /// The task that published it.
    pub task: TaskId,
    /// When the estimate was made.
    pub utc_ns: Timestamp,
    /// The array's first tag.
    pub epc_a: Epc,
    /// The array's second tag.
    pub epc_b: Epc,
    /// Azimuth, radians.
    pub azimuth_rad: f64,
    /// Elevation, radians.
    pub elevation_rad: f64,
    /// Confidence of the estimate, 0..1.
    pub confidence: f64,
}

/// A tag entered or left the ROI, once per pass of its object (RF-Focus, our event layer over
/// Eq. 3.41's decisions: [`crate::fusion::focus::events`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RoiEvent {
    /// The task that published it.
    pub task: TaskId,
    /// The deciding frame (entered) or the last frame inside (left).
    pub utc_ns: Timestamp,
    /// The tag.
    pub epc: Epc,
    /// Entered or left.
    pub kind: RoiEventKind,
    /// The pass, numbered from 1 per task; an entered and its left share it.
    pub pass: u32,
    /// The object's point on the belt plane (world frame, m).
    pub position_m: [f64; 3],
    /// Γ̄ of the deciding decision (entered) or the mean over the pass inside (left).
    pub confidence: f64,
    /// Decisions inside the ROI behind it.
    pub decisions: u32,
}

pub use crate::fusion::focus::events::RoiEventKind;

/// Any one result, as a task actor hands it to the publisher.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum TaskResult {
    /// From the `reads` task.
    Read(SyncedRead),
    /// From `focus`.
    Identity(Identity),
    /// From `focus`.
    Trajectory(Trajectory),
    /// From `mvo`.
    Position(Position),
    /// From `orien3d`.
    Orientation(Orientation),
    /// From `focus`.
    RoiEvent(RoiEvent),
}

/// How a task is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum TaskState {
    /// Started, nothing received yet.
    #[default]
    Starting,
    /// Receiving samples and producing results.
    Running,
    /// Waiting for an input that is down (the camera, the reader).
    Waiting,
    /// Failed; being restarted.
    Restarting,
    /// Gone for good (too many restarts, or stopped).
    Stopped,
}

/// The health of one task, as the status service reports it.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct TaskHealth {
    /// The task's id.
    pub task: TaskId,
    /// Its kind (`reads`, `focus`, `mvo`, `orien3d`).
    pub kind: String,
    /// Its state.
    pub state: TaskState,
    /// Samples received from the sync actor.
    pub samples: u64,
    /// Samples dropped because the task lagged (its inbox was full).
    pub lag_drops: u64,
    /// Results published.
    pub results: u64,
    /// Times the task was restarted.
    pub restarts: u64,
    /// A focus task's self-calibration from traffic; `None` when it is off (or the task is
    /// not a focus task).
    pub self_calibration: Option<SelfCalibrationHealth>,
    /// An `mvo` task's visual odometry (issue 13: tracking loss detected, reported, and
    /// re-initialised); `None` when the task has none (a known path, or not an mvo task).
    pub vo: Option<VoHealth>,
}

/// Where an `mvo` task's visual odometry stands, after the last frame it was given.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum VoState {
    /// No frame yet, or building a map (two-view initialisation).
    #[default]
    Initialising,
    /// The last frame was tracked: a pose.
    Tracking,
    /// The last frame was lost (too few features, matches or inliers, no parallax, a
    /// non-finite or out-of-order pose); the next frames re-initialise a map.
    Lost,
}

impl VoState {
    /// Its number in the status payload (0 is "no visual odometry").
    pub fn code(self) -> u8 {
        match self {
            VoState::Initialising => 1,
            VoState::Tracking => 2,
            VoState::Lost => 3,
        }
    }

    /// The state of a payload number; `None` for 0 (no VO) and undefined numbers.
    pub fn from_code(code: u8) -> Option<Self> {
        match code {
            1 => Some(VoState::Initialising),
            2 => Some(VoState::Tracking),
            3 => Some(VoState::Lost),
            _ => None,
        }
    }

    /// Its name in JSON.
    pub fn name(self) -> &'static str {
        match self {
            VoState::Initialising => "initialising",
            VoState::Tracking => "tracking",
            VoState::Lost => "lost",
        }
    }
}

/// An `mvo` task's visual odometry, as the status service reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Default)]
pub struct VoHealth {
    /// After the last frame.
    pub state: VoState,
    /// Maps started: 1 without a loss, each further one a re-initialisation.
    pub maps: u32,
    /// Frames tracked so far.
    pub tracked: u64,
    /// Frames lost so far (every reason).
    pub lost: u64,
}

/// A focus task's self-calibration (`fusion::focus::calibration::self_calibration`), as the
/// status service reports it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct SelfCalibrationHealth {
    /// Where it stands.
    pub state: crate::fusion::focus::calibration::self_calibration::SelfCalState,
    /// (antenna, channel) offsets estimated with a consensus.
    pub channels_ready: u16,
    /// (antenna, channel) offsets expected (the loaded table's, and any seen).
    pub channels: u16,
    /// Matched samples in the estimation windows.
    pub samples: u64,
    /// The estimate's robust residual over those samples, rad (0 before any channel is
    /// ready).
    pub residual_rms_rad: f64,
    /// The calibration in use, over the same samples, rad.
    pub loaded_residual_rms_rad: f64,
    /// Estimates that replaced the calibration in use since the task started.
    pub applied: u32,
}

/// The daemon's status (the `status` service), published about once a second.
#[derive(Debug, Clone, PartialEq, Serialize, Default)]
pub struct Status {
    /// When the status was taken (host clock).
    pub utc_ns: Timestamp,
    /// Since the daemon started, ns.
    pub uptime_ns: i64,
    /// Reads per second per antenna port over the last interval; index 0 is port 1.
    pub reads_per_s: Vec<f64>,
    /// Frames per second over the last interval.
    pub frames_per_s: f64,
    /// The estimated reader-clock minus host-clock offset, ns; `None` before the first read.
    pub clock_offset_ns: Option<i64>,
    /// The reader session is up.
    pub reader_connected: bool,
    /// The camera is delivering frames.
    pub camera_up: bool,
    /// Reads dropped at the source or the sync inbox (it was full).
    pub reads_dropped: u64,
    /// Frames dropped: the camera's sequence gaps and a full sync inbox.
    pub frames_dropped: u64,
    /// Reads that arrived after the frame they belonged to was released.
    pub late_reads: u64,
    /// Source restarts (reader reconnects, camera reopens).
    pub source_restarts: u64,
    /// A task runs on example calibration (files marked `example = true`, made from a
    /// simulated session): its positions are not this site's.
    pub example_calibration: bool,
    /// Per task.
    pub tasks: Vec<TaskHealth>,
}
