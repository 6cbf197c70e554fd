//! The fixed-size `#[repr(C)]` payloads of the iceoryx2 services, one type per service, and
//! the plain functions that turn [`TaskResult`]/[`Status`] into them and back
//! (`shared/docs/DESIGN.md`, "Publishing"). No thesis equation lives here; the payloads carry
//! what the tasks computed (RF-Focus Eq. 3.40-3.41, RF-MVO Sec. 4.5, RF-Orien3D Eq. 5.30).
//!
//! Layout rules, so that C, Python (ctypes) and Rust read the same bytes (`docs/IPC.md` has
//! every offset; a test parses its tables and compares them with `offset_of!`):
//! - `#[repr(C)]`, every field at its natural alignment, padding written out as `reserved`
//!   fields (zero when sent, ignored when read): no implicit padding (checked at compile time).
//! - Only integers, `f32`/`f64` and byte arrays: every bit pattern is a valid value, so a
//!   reader cannot be driven into undefined behaviour by a bad writer, and no pointers.
//! - Native endianness (little-endian on x86_64 and aarch64).
//! - An optional value is a bit in a `present` mask plus the value (zero when absent).
//! - NaN and ±∞ are never published: [`encode`] rejects them, naming the field.
//!
//! A payload that arrives from shared memory is outside input: the `decode_*` functions check
//! the header, every length, count, enum value and float, and return a [`DecodeError`] that
//! names the field; they never panic.

use iceoryx2::prelude::ZeroCopySend;
use serde_json::{json, Map, Value};

use crate::fusion::focus::calibration::self_calibration::SelfCalState;
use crate::model::{Epc, TagRead, Timestamp};
use crate::results::{
    Identity, Orientation, PixelBox, Position, PositionFamily, RoiEvent, RoiEventKind,
    SelfCalibrationHealth, Status, SyncedRead, TaskHealth, TaskId, TaskResult, TaskState,
    Trajectory, TrajectoryPoint, VoHealth, VoState,
};

/// Version of every payload layout in this file. Bumped on any change of a payload's bytes;
/// the iceoryx2 type names carry it too (`...V2`), so a subscriber built for another layout
/// cannot even open the service.
pub const LAYOUT_VERSION: u16 = 2;

/// Longest EPC a payload carries: 62 bytes = 496 bits, the Gen2 maximum (as `llrp::Epc`).
pub const EPC_CAPACITY: usize = llrp::tagread::MAX_EPC_BYTES;

/// Most points a trajectory payload carries. RF-Focus matches over N = 30 fusion samples by
/// default (thesis Sec. 3.6, Eq. 3.40) and RF-MVO builds arrays of L = 60 antenna positions
/// (Sec. 4.7); 64 holds either. A longer trajectory keeps its newest 64 points and reports how
/// many older ones it left out in `dropped_points`.
pub const MAX_TRAJECTORY_POINTS: usize = 64;

/// Antenna ports in a status payload (an R420 has 4; more are left out, flagged).
pub const MAX_ANTENNAS: usize = 8;

/// Tasks in a status payload (more are left out, flagged).
pub const MAX_TASKS: usize = 16;

/// The `task` of a payload that comes from no task (the status service).
pub const NO_TASK: u16 = u16::MAX;

/// Which payload a sample holds (`Header::kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u16)]
pub enum PayloadKind {
    /// [`ReadPayload`], service `reads`.
    Read = 1,
    /// [`IdentityPayload`], service `identities`.
    Identity = 2,
    /// [`TrajectoryPayload`], service `trajectories`.
    Trajectory = 3,
    /// [`PositionPayload`], service `positions`.
    Position = 4,
    /// [`OrientationPayload`], service `orientations`.
    Orientation = 5,
    /// [`StatusPayload`], service `status`.
    Status = 6,
    /// [`RoiEventPayload`], service `roi_events`.
    RoiEvent = 7,
}

impl PayloadKind {
    /// Every kind, in number order.
    pub const ALL: [PayloadKind; 7] = [
        PayloadKind::Read,
        PayloadKind::Identity,
        PayloadKind::Trajectory,
        PayloadKind::Position,
        PayloadKind::Orientation,
        PayloadKind::Status,
        PayloadKind::RoiEvent,
    ];

    /// The service name without prefix (`reads`, `identities`, ...).
    pub fn service(self) -> &'static str {
        match self {
            PayloadKind::Read => "reads",
            PayloadKind::Identity => "identities",
            PayloadKind::Trajectory => "trajectories",
            PayloadKind::Position => "positions",
            PayloadKind::Orientation => "orientations",
            PayloadKind::Status => "status",
            PayloadKind::RoiEvent => "roi_events",
        }
    }

    /// The kind whose service is called `name` (without prefix).
    pub fn from_service(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.service() == name)
    }

    /// The iceoryx2 type name of this kind's payload (what `type_name()` returns in C/Python).
    pub fn type_name(self) -> &'static str {
        use iceoryx2::prelude::ZeroCopySend as Z;
        // SAFETY: `type_name` is only `unsafe` to implement (the implementer vouches for the
        // layout); calling it reads a constant.
        unsafe {
            match self {
                PayloadKind::Read => <ReadPayload as Z>::type_name(),
                PayloadKind::Identity => <IdentityPayload as Z>::type_name(),
                PayloadKind::Trajectory => <TrajectoryPayload as Z>::type_name(),
                PayloadKind::Position => <PositionPayload as Z>::type_name(),
                PayloadKind::Orientation => <OrientationPayload as Z>::type_name(),
                PayloadKind::Status => <StatusPayload as Z>::type_name(),
                PayloadKind::RoiEvent => <RoiEventPayload as Z>::type_name(),
            }
        }
    }

    fn from_u16(v: u16) -> Option<Self> {
        Self::ALL.into_iter().find(|k| *k as u16 == v)
    }
}

/// The first 24 bytes of every payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("TagsightHeaderV2")]
#[repr(C)]
pub struct Header {
    /// [`LAYOUT_VERSION`].
    pub layout_version: u16,
    /// [`PayloadKind`] as its number.
    pub kind: u16,
    /// The task that produced the result ([`NO_TASK`] for status).
    pub task: u16,
    /// Zero.
    pub reserved: [u8; 2],
    /// Per service: 0 for the first sample a publisher sends, +1 for each next one. A gap at a
    /// subscriber means samples it lost (its buffer overflowed).
    pub sequence: u64,
    /// The result's time, ns since the Unix epoch, UTC.
    pub utc_ns: i64,
}

/// An EPC: its length and its bytes, zero-filled after `len`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("TagsightEpcV2")]
#[repr(C)]
pub struct EpcBytes {
    /// Bytes used, 0..=62.
    pub len: u8,
    /// Zero.
    pub reserved: u8,
    /// The EPC, most significant byte first (as on the air), then zeros.
    pub bytes: [u8; EPC_CAPACITY],
}

impl Default for EpcBytes {
    fn default() -> Self {
        Self {
            len: 0,
            reserved: 0,
            bytes: [0; EPC_CAPACITY],
        }
    }
}

/// An image box, pixels.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("TagsightBoxV2")]
#[repr(C)]
pub struct BoxPayload {
    /// Left edge.
    pub x: f32,
    /// Top edge.
    pub y: f32,
    /// Width.
    pub w: f32,
    /// Height.
    pub h: f32,
}

/// `present` bits of [`ReadPayload`].
pub mod read_present {
    /// `antenna` is set.
    pub const ANTENNA: u16 = 1 << 0;
    /// `channel_index` is set.
    pub const CHANNEL_INDEX: u16 = 1 << 1;
    /// `frequency_hz` is set.
    pub const FREQUENCY_HZ: u16 = 1 << 2;
    /// `phase_rad` is set.
    pub const PHASE_RAD: u16 = 1 << 3;
    /// `rssi_dbm` is set.
    pub const RSSI_DBM: u16 = 1 << 4;
    /// `doppler_hz` is set.
    pub const DOPPLER_HZ: u16 = 1 << 5;
    /// `first_seen_utc_us` is set.
    pub const FIRST_SEEN_UTC_US: u16 = 1 << 6;
    /// `rospec_id` is set.
    pub const ROSPEC_ID: u16 = 1 << 7;
    /// `tag_seen_count` is set.
    pub const TAG_SEEN_COUNT: u16 = 1 << 8;
    /// Every defined bit.
    pub const ALL: u16 = (1 << 9) - 1;
}

/// Service `reads`: one synced tag read (the pass-through task).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("TagsightReadV2")]
#[repr(C)]
pub struct ReadPayload {
    /// `utc_ns`: the read on the host timeline.
    pub header: Header,
    /// The tag.
    pub epc: EpcBytes,
    /// Which optional fields are set ([`read_present`]).
    pub present: u16,
    /// Antenna port, 1-based.
    pub antenna: u16,
    /// ChannelIndex, 1-based into the hop table.
    pub channel_index: u16,
    /// TagSeenCount.
    pub tag_seen_count: u16,
    /// Carrier frequency, Hz.
    pub frequency_hz: u32,
    /// ROSpecID.
    pub rospec_id: u32,
    /// Phase as reported, radians, 0..2π.
    pub phase_rad: f64,
    /// Peak RSSI, dBm.
    pub rssi_dbm: f64,
    /// Doppler, Hz.
    pub doppler_hz: f64,
    /// FirstSeenTimestampUTC, µs since the epoch, reader clock.
    pub first_seen_utc_us: u64,
}

/// Service `identities`: which EPC a camera object carries (RF-Focus, Eq. 3.41).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("TagsightIdentityV2")]
#[repr(C)]
pub struct IdentityPayload {
    /// `utc_ns`: the frame the decision refers to.
    pub header: Header,
    /// The tag.
    pub epc: EpcBytes,
    /// The object's box in that frame.
    pub bbox: BoxPayload,
    /// 1 inside the region of interest, 0 outside.
    pub in_roi: u8,
    /// Zero.
    pub reserved: [u8; 7],
    /// Matching score, 0..1.
    pub score: f64,
}

/// One point of [`TrajectoryPayload`].
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("TagsightTrajectoryPointV2")]
#[repr(C)]
pub struct TrajectoryPointPayload {
    /// The frame's time, ns since the epoch, UTC.
    pub utc_ns: i64,
    /// Position in the world frame, metres: x, y, z.
    pub position_m: [f64; 3],
    /// The object's box in that frame.
    pub bbox: BoxPayload,
}

/// Service `trajectories`: the track of one tagged object (RF-Focus, Eq. 3.40).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("TagsightTrajectoryV2")]
#[repr(C)]
pub struct TrajectoryPayload {
    /// `utc_ns`: the newest point.
    pub header: Header,
    /// The tag.
    pub epc: EpcBytes,
    /// Points used, 0..=64.
    pub count: u32,
    /// Older points the task had but this payload left out (only the newest 64 fit).
    pub dropped_points: u32,
    /// Oldest first; entries past `count` are zero.
    pub points: [TrajectoryPointPayload; MAX_TRAJECTORY_POINTS],
}

impl Default for TrajectoryPayload {
    fn default() -> Self {
        Self {
            header: Header::default(),
            epc: EpcBytes::default(),
            count: 0,
            dropped_points: 0,
            points: [TrajectoryPointPayload::default(); MAX_TRAJECTORY_POINTS],
        }
    }
}

/// Service `positions`: where a stationary tag is (RF-MVO, Sec. 4.5).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("TagsightPositionV2")]
#[repr(C)]
pub struct PositionPayload {
    /// `utc_ns`: when the estimate was made.
    pub header: Header,
    /// The tag.
    pub epc: EpcBytes,
    /// Position in the world frame, metres: x, y, z.
    pub position_m: [f64; 3],
    /// Horizontal dilution of precision.
    pub hdop: f64,
    /// γ*, metres per unit of the camera path (1 for a known path).
    pub scale: f64,
    /// The reference array index of the estimate's group.
    pub array_index: u32,
    /// Array groups with an estimate.
    pub arrays: u32,
    /// 0 determined, 1 mirror pair, 2 circle ([`PositionFamily`]).
    pub family: u8,
    /// Zero.
    pub reserved: [u8; 7],
}

fn family_code(f: PositionFamily) -> u8 {
    match f {
        PositionFamily::Determined => 0,
        PositionFamily::Mirror => 1,
        PositionFamily::Circle => 2,
    }
}

/// Service `roi_events`: a tag entered or left the ROI, once per pass of its object
/// (RF-Focus; [`crate::fusion::focus::events`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("TagsightRoiEventV2")]
#[repr(C)]
pub struct RoiEventPayload {
    /// `utc_ns`: the deciding frame (entered) or the last frame inside (left).
    pub header: Header,
    /// The tag.
    pub epc: EpcBytes,
    /// The object's point on the belt plane, world frame, metres: x, y, z.
    pub position_m: [f64; 3],
    /// Γ̄ of the deciding decision (entered) or its mean over the pass inside (left), 0..1.
    pub confidence: f64,
    /// The pass, from 1 per task; an entered and its left share it.
    pub pass: u32,
    /// Decisions inside the ROI behind it.
    pub decisions: u32,
    /// 1 entered, 2 left.
    pub event: u8,
    /// Zero.
    pub reserved: [u8; 7],
}

fn event_code(k: RoiEventKind) -> u8 {
    match k {
        RoiEventKind::Entered => 1,
        RoiEventKind::Left => 2,
    }
}

/// Service `orientations`: which way a two-tag array faces (RF-Orien3D, Eq. 5.30).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("TagsightOrientationV2")]
#[repr(C)]
pub struct OrientationPayload {
    /// `utc_ns`: when the estimate was made.
    pub header: Header,
    /// The array's first tag.
    pub epc_a: EpcBytes,
    /// The array's second tag.
    pub epc_b: EpcBytes,
    /// Azimuth, radians.
    pub azimuth_rad: f64,
    /// Elevation, radians.
    pub elevation_rad: f64,
    /// Confidence, 0..1.
    pub confidence: f64,
}

/// `TaskHealthPayload::kind`: which task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum TaskKind {
    /// A kind this layout has no number for (its name is not published).
    Unknown = 0,
    /// `reads`: the pass-through.
    Reads = 1,
    /// `focus`: RF-Focus.
    Focus = 2,
    /// `mvo`: RF-MVO.
    Mvo = 3,
    /// `orien3d`: RF-Orien3D.
    Orien3d = 4,
}

impl TaskKind {
    const ALL: [TaskKind; 5] = [
        TaskKind::Unknown,
        TaskKind::Reads,
        TaskKind::Focus,
        TaskKind::Mvo,
        TaskKind::Orien3d,
    ];

    /// The config name (`reads`, `focus`, `mvo`, `orien3d`; `unknown` for 0).
    pub fn name(self) -> &'static str {
        match self {
            TaskKind::Unknown => "unknown",
            TaskKind::Reads => "reads",
            TaskKind::Focus => "focus",
            TaskKind::Mvo => "mvo",
            TaskKind::Orien3d => "orien3d",
        }
    }

    /// The kind called `name`; [`TaskKind::Unknown`] for any other name.
    pub fn from_name(name: &str) -> Self {
        Self::ALL
            .into_iter()
            .find(|k| *k != TaskKind::Unknown && k.name() == name)
            .unwrap_or(TaskKind::Unknown)
    }

    fn from_u8(v: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|k| *k as u8 == v)
    }
}

/// `TaskHealthPayload::state` as a number.
pub fn task_state_number(s: TaskState) -> u8 {
    match s {
        TaskState::Starting => 0,
        TaskState::Running => 1,
        TaskState::Waiting => 2,
        TaskState::Restarting => 3,
        TaskState::Stopped => 4,
    }
}

fn task_state_from_number(v: u8) -> Option<TaskState> {
    [
        TaskState::Starting,
        TaskState::Running,
        TaskState::Waiting,
        TaskState::Restarting,
        TaskState::Stopped,
    ]
    .into_iter()
    .find(|s| task_state_number(*s) == v)
}

/// The name of a [`TaskState`] as JSON and the docs write it.
pub fn task_state_name(s: TaskState) -> &'static str {
    match s {
        TaskState::Starting => "starting",
        TaskState::Running => "running",
        TaskState::Waiting => "waiting",
        TaskState::Restarting => "restarting",
        TaskState::Stopped => "stopped",
    }
}

/// One task's health in [`StatusPayload`].
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("TagsightTaskHealthV3")]
#[repr(C)]
pub struct TaskHealthPayload {
    /// The task's id.
    pub task: u16,
    /// [`TaskKind`] as its number.
    pub kind: u8,
    /// [`TaskState`]: 0 starting, 1 running, 2 waiting, 3 restarting, 4 stopped.
    pub state: u8,
    /// A focus task's self-calibration state ([`SelfCalState::code`]): 0 off (every other
    /// `self_cal_*` field zero), 1 collecting, 2 converging, 3 converged, 4 drifting, 5 not
    /// converging.
    pub self_cal_state: u8,
    /// Zero.
    pub reserved: u8,
    /// (antenna, channel) offsets estimated with a consensus.
    pub self_cal_channels_ready: u16,
    /// Samples received.
    pub samples: u64,
    /// Samples dropped because the task lagged.
    pub lag_drops: u64,
    /// Results published.
    pub results: u64,
    /// Restarts.
    pub restarts: u64,
    /// (antenna, channel) offsets expected.
    pub self_cal_channels: u16,
    /// Zero.
    pub reserved2: [u8; 2],
    /// Self-calibrated estimates put in use since the task started.
    pub self_cal_applied: u32,
    /// Matched samples in the self-calibration's windows.
    pub self_cal_samples: u64,
    /// The self-calibration's robust residual, rad.
    pub self_cal_residual_rad: f64,
    /// The calibration in use, over the same samples, rad.
    pub self_cal_loaded_residual_rad: f64,
    /// An mvo task's visual odometry ([`VoState::code`]): 0 none (every other `vo_*` field
    /// zero), 1 initialising, 2 tracking, 3 lost.
    pub vo_state: u8,
    /// Zero.
    pub reserved3: [u8; 3],
    /// Maps VO started (each after the first a re-initialisation).
    pub vo_maps: u32,
    /// Frames VO tracked.
    pub vo_tracked: u64,
    /// Frames VO lost.
    pub vo_lost: u64,
}

/// `flags` bits of [`StatusPayload`].
pub mod status_flags {
    /// The reader session is up.
    pub const READER_CONNECTED: u8 = 1 << 0;
    /// The camera delivers frames.
    pub const CAMERA_UP: u8 = 1 << 1;
    /// `clock_offset_ns` is set.
    pub const CLOCK_OFFSET_VALID: u8 = 1 << 2;
    /// The daemon had more than 8 antenna ports; only the first 8 are here.
    pub const ANTENNAS_TRUNCATED: u8 = 1 << 3;
    /// The daemon had more than 16 tasks; only the first 16 are here.
    pub const TASKS_TRUNCATED: u8 = 1 << 4;
    /// A task runs on example calibration (made from a simulated session).
    pub const EXAMPLE_CALIBRATION: u8 = 1 << 5;
    /// Every defined bit.
    pub const ALL: u8 = (1 << 6) - 1;
}

/// Service `status`: the daemon's health, about once a second.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("TagsightStatusV3")]
#[repr(C)]
pub struct StatusPayload {
    /// `task` is [`NO_TASK`]; `utc_ns`: when the status was taken.
    pub header: Header,
    /// Since the daemon started, ns.
    pub uptime_ns: i64,
    /// Reader clock minus host clock, ns (valid when the flag says so).
    pub clock_offset_ns: i64,
    /// Frames per second over the last interval.
    pub frames_per_s: f64,
    /// Reads per second per antenna port; index 0 is port 1; entries past `antenna_count` zero.
    pub reads_per_s: [f64; MAX_ANTENNAS],
    /// Reads dropped at the source or the sync inbox.
    pub reads_dropped: u64,
    /// Frames dropped.
    pub frames_dropped: u64,
    /// Reads that came after their frame was released.
    pub late_reads: u64,
    /// Source restarts.
    pub source_restarts: u64,
    /// Entries of `reads_per_s` used, 0..=8.
    pub antenna_count: u8,
    /// Entries of `tasks` used, 0..=16.
    pub task_count: u8,
    /// [`status_flags`].
    pub flags: u8,
    /// Zero.
    pub reserved: [u8; 5],
    /// Per task; entries past `task_count` zero.
    pub tasks: [TaskHealthPayload; MAX_TASKS],
}

impl Default for StatusPayload {
    fn default() -> Self {
        Self {
            header: Header::default(),
            uptime_ns: 0,
            clock_offset_ns: 0,
            frames_per_s: 0.0,
            reads_per_s: [0.0; MAX_ANTENNAS],
            reads_dropped: 0,
            frames_dropped: 0,
            late_reads: 0,
            source_restarts: 0,
            antenna_count: 0,
            task_count: 0,
            flags: 0,
            reserved: [0; 5],
            tasks: [TaskHealthPayload::default(); MAX_TASKS],
        }
    }
}

/// Sums of field sizes equal the struct sizes: no implicit padding anywhere (a field added
/// without its padding written out fails the build).
const _: () = {
    use core::mem::size_of as s;
    assert!(s::<Header>() == 2 + 2 + 2 + 2 + 8 + 8);
    assert!(s::<EpcBytes>() == 1 + 1 + EPC_CAPACITY);
    assert!(s::<BoxPayload>() == 16);
    assert!(s::<ReadPayload>() == 24 + 64 + 4 * 2 + 2 * 4 + 4 * 8);
    assert!(s::<IdentityPayload>() == 24 + 64 + 16 + 1 + 7 + 8);
    assert!(s::<TrajectoryPointPayload>() == 8 + 24 + 16);
    assert!(s::<TrajectoryPayload>() == 24 + 64 + 4 + 4 + 48 * MAX_TRAJECTORY_POINTS);
    assert!(s::<PositionPayload>() == 24 + 64 + 24 + 8 + 8 + 4 + 4 + 1 + 7);
    assert!(s::<OrientationPayload>() == 24 + 64 + 64 + 3 * 8);
    assert!(s::<RoiEventPayload>() == 24 + 64 + 24 + 8 + 4 + 4 + 1 + 7);
    assert!(
        s::<TaskHealthPayload>()
            == 2 + 1 + 1 + 1 + 1 + 2 + 4 * 8 + 2 + 2 + 4 + 3 * 8 + 1 + 3 + 4 + 2 * 8
    );
    assert!(s::<StatusPayload>() == 24 + 3 * 8 + 8 * MAX_ANTENNAS + 4 * 8 + 3 + 5 + 96 * MAX_TASKS);
    assert!(core::mem::align_of::<StatusPayload>() == 8);
    assert!(EPC_CAPACITY <= u8::MAX as usize);
    assert!(MAX_TASKS <= u8::MAX as usize);
};

/// A result could not be turned into a payload.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// A float is NaN or infinite: never published.
    #[error("{field} is not a finite number")]
    NotFinite {
        /// The field, as `docs/IPC.md` names it (`points[3].position_m[1]`).
        field: String,
    },
}

/// A payload from shared memory is not one this layout version can read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The header's layout version is not [`LAYOUT_VERSION`].
    #[error("header.layout_version is {found}, this reader knows {LAYOUT_VERSION}")]
    LayoutVersion {
        /// The value found.
        found: u16,
    },
    /// The header's kind is not the service's.
    #[error("header.kind is {found}, the {service} service carries {expected}")]
    Kind {
        /// The service.
        service: &'static str,
        /// The value found.
        found: u16,
        /// The service's kind.
        expected: u16,
    },
    /// A length or count is larger than its array.
    #[error("{field} is {value}, at most {max}")]
    TooLarge {
        /// The field.
        field: String,
        /// The value found.
        value: u64,
        /// The array's size.
        max: u64,
    },
    /// An enum or flag field holds a number this layout does not define.
    #[error("{field} is {value}, which this layout does not define")]
    Undefined {
        /// The field.
        field: String,
        /// The value found.
        value: u64,
    },
    /// A float is NaN or infinite.
    #[error("{field} is not a finite number")]
    NotFinite {
        /// The field.
        field: String,
    },
}

/// Any one payload, as [`encode`] makes it for a [`TaskResult`].
#[derive(Debug, Clone, PartialEq)]
pub enum Payload {
    /// For `reads`.
    Read(ReadPayload),
    /// For `identities`.
    Identity(IdentityPayload),
    /// For `trajectories` (boxed: 3 KiB).
    Trajectory(Box<TrajectoryPayload>),
    /// For `positions`.
    Position(PositionPayload),
    /// For `orientations`.
    Orientation(OrientationPayload),
    /// For `roi_events`.
    RoiEvent(RoiEventPayload),
}

impl Payload {
    /// Its kind.
    pub fn kind(&self) -> PayloadKind {
        match self {
            Payload::Read(_) => PayloadKind::Read,
            Payload::Identity(_) => PayloadKind::Identity,
            Payload::Trajectory(_) => PayloadKind::Trajectory,
            Payload::Position(_) => PayloadKind::Position,
            Payload::Orientation(_) => PayloadKind::Orientation,
            Payload::RoiEvent(_) => PayloadKind::RoiEvent,
        }
    }
}

/// The kind of payload a result becomes.
pub fn kind_of(r: &TaskResult) -> PayloadKind {
    match r {
        TaskResult::Read(_) => PayloadKind::Read,
        TaskResult::Identity(_) => PayloadKind::Identity,
        TaskResult::Trajectory(_) => PayloadKind::Trajectory,
        TaskResult::Position(_) => PayloadKind::Position,
        TaskResult::Orientation(_) => PayloadKind::Orientation,
        TaskResult::RoiEvent(_) => PayloadKind::RoiEvent,
    }
}

// ---------------------------------------------------------------------------------------------
// Encoding: results -> payloads
// ---------------------------------------------------------------------------------------------

fn header(kind: PayloadKind, task: TaskId, sequence: u64, utc_ns: Timestamp) -> Header {
    Header {
        layout_version: LAYOUT_VERSION,
        kind: kind as u16,
        task,
        reserved: [0; 2],
        sequence,
        utc_ns,
    }
}

fn finite(v: f64, field: impl FnOnce() -> String) -> Result<f64, EncodeError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(EncodeError::NotFinite { field: field() })
    }
}

fn finite32(v: f32, field: impl FnOnce() -> String) -> Result<f32, EncodeError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(EncodeError::NotFinite { field: field() })
    }
}

/// The payload form of an EPC.
pub fn epc_bytes(epc: &Epc) -> EpcBytes {
    let src = epc.as_bytes();
    let mut out = EpcBytes::default();
    // `Epc` holds at most EPC_CAPACITY bytes, so this copies all of it.
    for (d, s) in out.bytes.iter_mut().zip(src) {
        *d = *s;
    }
    out.len = u8::try_from(src.len().min(EPC_CAPACITY)).unwrap_or(u8::MAX);
    out
}

fn box_payload(b: &PixelBox, field: &str) -> Result<BoxPayload, EncodeError> {
    Ok(BoxPayload {
        x: finite32(b.x, || format!("{field}.x"))?,
        y: finite32(b.y, || format!("{field}.y"))?,
        w: finite32(b.w, || format!("{field}.w"))?,
        h: finite32(b.h, || format!("{field}.h"))?,
    })
}

fn position(p: &[f64; 3], field: &str) -> Result<[f64; 3], EncodeError> {
    let mut out = [0.0; 3];
    for (i, (d, s)) in out.iter_mut().zip(p).enumerate() {
        *d = finite(*s, || format!("{field}[{i}]"))?;
    }
    Ok(out)
}

/// The `reads` payload of a synced read.
///
/// # Errors
/// [`EncodeError::NotFinite`] when phase, RSSI or Doppler is NaN or infinite.
pub fn encode_read(r: &SyncedRead, sequence: u64) -> Result<ReadPayload, EncodeError> {
    use read_present as p;
    let t = &r.read;
    let mut out = ReadPayload {
        header: header(PayloadKind::Read, r.task, sequence, r.utc_ns),
        epc: epc_bytes(&t.epc),
        ..ReadPayload::default()
    };
    if let Some(v) = t.antenna {
        out.present |= p::ANTENNA;
        out.antenna = v;
    }
    if let Some(v) = t.channel_index {
        out.present |= p::CHANNEL_INDEX;
        out.channel_index = v;
    }
    if let Some(v) = t.tag_seen_count {
        out.present |= p::TAG_SEEN_COUNT;
        out.tag_seen_count = v;
    }
    if let Some(v) = t.frequency_hz {
        out.present |= p::FREQUENCY_HZ;
        out.frequency_hz = v;
    }
    if let Some(v) = t.rospec_id {
        out.present |= p::ROSPEC_ID;
        out.rospec_id = v;
    }
    if let Some(v) = t.phase_rad {
        out.present |= p::PHASE_RAD;
        out.phase_rad = finite(v, || "phase_rad".into())?;
    }
    if let Some(v) = t.rssi_dbm {
        out.present |= p::RSSI_DBM;
        out.rssi_dbm = finite(v, || "rssi_dbm".into())?;
    }
    if let Some(v) = t.doppler_hz {
        out.present |= p::DOPPLER_HZ;
        out.doppler_hz = finite(v, || "doppler_hz".into())?;
    }
    if let Some(v) = t.first_seen_utc_us {
        out.present |= p::FIRST_SEEN_UTC_US;
        out.first_seen_utc_us = v;
    }
    Ok(out)
}

/// The `identities` payload.
///
/// # Errors
/// [`EncodeError::NotFinite`] for a NaN/infinite score or box edge.
pub fn encode_identity(r: &Identity, sequence: u64) -> Result<IdentityPayload, EncodeError> {
    Ok(IdentityPayload {
        header: header(PayloadKind::Identity, r.task, sequence, r.utc_ns),
        epc: epc_bytes(&r.epc),
        bbox: box_payload(&r.bbox, "bbox")?,
        in_roi: u8::from(r.in_roi),
        reserved: [0; 7],
        score: finite(r.score, || "score".into())?,
    })
}

/// The `trajectories` payload: the newest [`MAX_TRAJECTORY_POINTS`] points, oldest first;
/// `dropped_points` counts the older ones left out.
///
/// # Errors
/// [`EncodeError::NotFinite`] for a NaN/infinite coordinate or box edge of a kept point.
pub fn encode_trajectory(
    r: &Trajectory,
    sequence: u64,
) -> Result<Box<TrajectoryPayload>, EncodeError> {
    let skip = r.points.len().saturating_sub(MAX_TRAJECTORY_POINTS);
    let kept = r.points.get(skip..).unwrap_or_default();
    let mut out = Box::new(TrajectoryPayload {
        header: header(PayloadKind::Trajectory, r.task, sequence, r.utc_ns),
        epc: epc_bytes(&r.epc),
        count: u32::try_from(kept.len()).unwrap_or(u32::MAX),
        dropped_points: u32::try_from(skip).unwrap_or(u32::MAX),
        ..TrajectoryPayload::default()
    });
    for (i, (d, s)) in out.points.iter_mut().zip(kept).enumerate() {
        *d = TrajectoryPointPayload {
            utc_ns: s.utc_ns,
            position_m: position(&s.position_m, &format!("points[{i}].position_m"))?,
            bbox: box_payload(&s.bbox, &format!("points[{i}].bbox"))?,
        };
    }
    Ok(out)
}

/// The `positions` payload.
///
/// # Errors
/// [`EncodeError::NotFinite`] for a NaN/infinite coordinate or HDOP.
pub fn encode_position(r: &Position, sequence: u64) -> Result<PositionPayload, EncodeError> {
    Ok(PositionPayload {
        header: header(PayloadKind::Position, r.task, sequence, r.utc_ns),
        epc: epc_bytes(&r.epc),
        position_m: position(&r.position_m, "position_m")?,
        hdop: finite(r.hdop, || "hdop".into())?,
        scale: finite(r.scale, || "scale".into())?,
        array_index: r.array_index,
        arrays: r.arrays,
        family: family_code(r.family),
        reserved: [0; 7],
    })
}

/// The `orientations` payload.
///
/// # Errors
/// [`EncodeError::NotFinite`] for a NaN/infinite angle or confidence.
pub fn encode_orientation(
    r: &Orientation,
    sequence: u64,
) -> Result<OrientationPayload, EncodeError> {
    Ok(OrientationPayload {
        header: header(PayloadKind::Orientation, r.task, sequence, r.utc_ns),
        epc_a: epc_bytes(&r.epc_a),
        epc_b: epc_bytes(&r.epc_b),
        azimuth_rad: finite(r.azimuth_rad, || "azimuth_rad".into())?,
        elevation_rad: finite(r.elevation_rad, || "elevation_rad".into())?,
        confidence: finite(r.confidence, || "confidence".into())?,
    })
}

/// The `roi_events` payload.
///
/// # Errors
/// [`EncodeError::NotFinite`] for a NaN/infinite coordinate or confidence.
pub fn encode_roi_event(r: &RoiEvent, sequence: u64) -> Result<RoiEventPayload, EncodeError> {
    Ok(RoiEventPayload {
        header: header(PayloadKind::RoiEvent, r.task, sequence, r.utc_ns),
        epc: epc_bytes(&r.epc),
        position_m: position(&r.position_m, "position_m")?,
        confidence: finite(r.confidence, || "confidence".into())?,
        pass: r.pass,
        decisions: r.decisions,
        event: event_code(r.kind),
        reserved: [0; 7],
    })
}

/// The payload of any result, with `sequence` in its header.
///
/// # Errors
/// [`EncodeError::NotFinite`], naming the field, when a float is NaN or infinite.
pub fn encode(r: &TaskResult, sequence: u64) -> Result<Payload, EncodeError> {
    Ok(match r {
        TaskResult::Read(v) => Payload::Read(encode_read(v, sequence)?),
        TaskResult::Identity(v) => Payload::Identity(encode_identity(v, sequence)?),
        TaskResult::Trajectory(v) => Payload::Trajectory(encode_trajectory(v, sequence)?),
        TaskResult::Position(v) => Payload::Position(encode_position(v, sequence)?),
        TaskResult::Orientation(v) => Payload::Orientation(encode_orientation(v, sequence)?),
        TaskResult::RoiEvent(v) => Payload::RoiEvent(encode_roi_event(v, sequence)?),
    })
}

/// The `status` payload: the first [`MAX_ANTENNAS`] ports and [`MAX_TASKS`] tasks, with a
/// flag when more were left out; task kinds other than `reads`, `focus`, `mvo`, `orien3d`
/// become [`TaskKind::Unknown`].
///
/// # Errors
/// [`EncodeError::NotFinite`] for a NaN/infinite rate.
pub fn from_status(s: &Status, sequence: u64) -> Result<StatusPayload, EncodeError> {
    use status_flags as f;
    let mut out = StatusPayload {
        header: header(PayloadKind::Status, NO_TASK, sequence, s.utc_ns),
        uptime_ns: s.uptime_ns,
        clock_offset_ns: s.clock_offset_ns.unwrap_or(0),
        frames_per_s: finite(s.frames_per_s, || "frames_per_s".into())?,
        reads_dropped: s.reads_dropped,
        frames_dropped: s.frames_dropped,
        late_reads: s.late_reads,
        source_restarts: s.source_restarts,
        antenna_count: u8::try_from(s.reads_per_s.len().min(MAX_ANTENNAS)).unwrap_or(0),
        task_count: u8::try_from(s.tasks.len().min(MAX_TASKS)).unwrap_or(0),
        ..StatusPayload::default()
    };
    for (flag, on) in [
        (f::READER_CONNECTED, s.reader_connected),
        (f::CAMERA_UP, s.camera_up),
        (f::CLOCK_OFFSET_VALID, s.clock_offset_ns.is_some()),
        (f::ANTENNAS_TRUNCATED, s.reads_per_s.len() > MAX_ANTENNAS),
        (f::TASKS_TRUNCATED, s.tasks.len() > MAX_TASKS),
        (f::EXAMPLE_CALIBRATION, s.example_calibration),
    ] {
        if on {
            out.flags |= flag;
        }
    }
    for (i, (d, v)) in out.reads_per_s.iter_mut().zip(&s.reads_per_s).enumerate() {
        *d = finite(*v, || format!("reads_per_s[{i}]"))?;
    }
    for (d, t) in out.tasks.iter_mut().zip(&s.tasks) {
        let cal = t.self_calibration.filter(|c| c.state != SelfCalState::Off);
        let c = cal.unwrap_or_default();
        *d = TaskHealthPayload {
            task: t.task,
            kind: TaskKind::from_name(&t.kind) as u8,
            state: task_state_number(t.state),
            self_cal_state: c.state.code(),
            reserved: 0,
            self_cal_channels_ready: c.channels_ready,
            samples: t.samples,
            lag_drops: t.lag_drops,
            results: t.results,
            restarts: t.restarts,
            self_cal_channels: c.channels,
            reserved2: [0; 2],
            self_cal_applied: c.applied,
            self_cal_samples: c.samples,
            self_cal_residual_rad: finite(c.residual_rms_rad, || {
                format!("tasks[{}].self_cal_residual_rad", t.task)
            })?,
            self_cal_loaded_residual_rad: finite(c.loaded_residual_rms_rad, || {
                format!("tasks[{}].self_cal_loaded_residual_rad", t.task)
            })?,
            vo_state: t.vo.map_or(0, |v| v.state.code()),
            reserved3: [0; 3],
            vo_maps: t.vo.map_or(0, |v| v.maps),
            vo_tracked: t.vo.map_or(0, |v| v.tracked),
            vo_lost: t.vo.map_or(0, |v| v.lost),
        };
    }
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
// Decoding: payloads (outside input) -> results
// ---------------------------------------------------------------------------------------------

/// A payload's header fields once checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SampleInfo {
    /// The service's kind.
    pub kind: PayloadKind,
    /// `header.task`.
    pub task: u16,
    /// `header.sequence`.
    pub sequence: u64,
    /// `header.utc_ns`.
    pub utc_ns: Timestamp,
}

/// Checks a header against the service's kind.
///
/// # Errors
/// [`DecodeError::LayoutVersion`], [`DecodeError::Kind`].
pub fn check_header(h: &Header, expected: PayloadKind) -> Result<SampleInfo, DecodeError> {
    if h.layout_version != LAYOUT_VERSION {
        return Err(DecodeError::LayoutVersion {
            found: h.layout_version,
        });
    }
    match PayloadKind::from_u16(h.kind) {
        Some(k) if k == expected => Ok(SampleInfo {
            kind: k,
            task: h.task,
            sequence: h.sequence,
            utc_ns: h.utc_ns,
        }),
        _ => Err(DecodeError::Kind {
            service: expected.service(),
            found: h.kind,
            expected: expected as u16,
        }),
    }
}

fn check_finite(v: f64, field: impl FnOnce() -> String) -> Result<f64, DecodeError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(DecodeError::NotFinite { field: field() })
    }
}

fn check_finite32(v: f32, field: impl FnOnce() -> String) -> Result<f32, DecodeError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(DecodeError::NotFinite { field: field() })
    }
}

/// The EPC a payload carries.
///
/// # Errors
/// [`DecodeError::TooLarge`] when `len` exceeds 62.
pub fn decode_epc(e: &EpcBytes, field: &str) -> Result<Epc, DecodeError> {
    let too_large = || DecodeError::TooLarge {
        field: format!("{field}.len"),
        value: u64::from(e.len),
        max: EPC_CAPACITY as u64,
    };
    let bytes = e.bytes.get(..usize::from(e.len)).ok_or_else(too_large)?;
    Epc::from_slice(bytes).ok_or_else(too_large)
}

fn decode_box(b: &BoxPayload, field: &str) -> Result<PixelBox, DecodeError> {
    Ok(PixelBox {
        x: check_finite32(b.x, || format!("{field}.x"))?,
        y: check_finite32(b.y, || format!("{field}.y"))?,
        w: check_finite32(b.w, || format!("{field}.w"))?,
        h: check_finite32(b.h, || format!("{field}.h"))?,
    })
}

fn decode_position(p: &[f64; 3], field: &str) -> Result<[f64; 3], DecodeError> {
    let mut out = [0.0; 3];
    for (i, (d, s)) in out.iter_mut().zip(p).enumerate() {
        *d = check_finite(*s, || format!("{field}[{i}]"))?;
    }
    Ok(out)
}

fn check_count(value: u64, max: usize, field: &str) -> Result<usize, DecodeError> {
    match usize::try_from(value) {
        Ok(v) if v <= max => Ok(v),
        _ => Err(DecodeError::TooLarge {
            field: field.into(),
            value,
            max: max as u64,
        }),
    }
}

/// A `reads` payload back as the synced read it came from.
///
/// # Errors
/// Any [`DecodeError`]: header, EPC length, undefined `present` bits, non-finite floats.
pub fn decode_read(p: &ReadPayload) -> Result<(SampleInfo, SyncedRead), DecodeError> {
    use read_present as b;
    let info = check_header(&p.header, PayloadKind::Read)?;
    if p.present & !b::ALL != 0 {
        return Err(DecodeError::Undefined {
            field: "present".into(),
            value: u64::from(p.present),
        });
    }
    let has = |bit: u16| p.present & bit != 0;
    let float = |bit: u16, v: f64, name: &'static str| -> Result<Option<f64>, DecodeError> {
        if has(bit) {
            check_finite(v, || name.into()).map(Some)
        } else {
            Ok(None)
        }
    };
    let read = TagRead {
        epc: decode_epc(&p.epc, "epc")?,
        antenna: has(b::ANTENNA).then_some(p.antenna),
        channel_index: has(b::CHANNEL_INDEX).then_some(p.channel_index),
        frequency_hz: has(b::FREQUENCY_HZ).then_some(p.frequency_hz),
        phase_rad: float(b::PHASE_RAD, p.phase_rad, "phase_rad")?,
        rssi_dbm: float(b::RSSI_DBM, p.rssi_dbm, "rssi_dbm")?,
        doppler_hz: float(b::DOPPLER_HZ, p.doppler_hz, "doppler_hz")?,
        first_seen_utc_us: has(b::FIRST_SEEN_UTC_US).then_some(p.first_seen_utc_us),
        rospec_id: has(b::ROSPEC_ID).then_some(p.rospec_id),
        tag_seen_count: has(b::TAG_SEEN_COUNT).then_some(p.tag_seen_count),
    };
    Ok((
        info,
        SyncedRead {
            task: info.task,
            read,
            utc_ns: info.utc_ns,
        },
    ))
}

/// An `identities` payload back as the identity.
///
/// # Errors
/// Any [`DecodeError`]: header, EPC length, `in_roi` other than 0/1, non-finite floats.
pub fn decode_identity(p: &IdentityPayload) -> Result<(SampleInfo, Identity), DecodeError> {
    let info = check_header(&p.header, PayloadKind::Identity)?;
    let in_roi = match p.in_roi {
        0 => false,
        1 => true,
        v => {
            return Err(DecodeError::Undefined {
                field: "in_roi".into(),
                value: u64::from(v),
            })
        }
    };
    Ok((
        info,
        Identity {
            task: info.task,
            utc_ns: info.utc_ns,
            epc: decode_epc(&p.epc, "epc")?,
            in_roi,
            score: check_finite(p.score, || "score".into())?,
            bbox: decode_box(&p.bbox, "bbox")?,
        },
    ))
}

/// A `trajectories` payload back as the trajectory (its kept points) and `dropped_points`.
///
/// # Errors
/// Any [`DecodeError`]: header, EPC length, `count` over 64, non-finite floats.
pub fn decode_trajectory(
    p: &TrajectoryPayload,
) -> Result<(SampleInfo, Trajectory, u32), DecodeError> {
    let info = check_header(&p.header, PayloadKind::Trajectory)?;
    let count = check_count(u64::from(p.count), MAX_TRAJECTORY_POINTS, "count")?;
    let mut points = Vec::with_capacity(count);
    for (i, s) in p.points.iter().take(count).enumerate() {
        points.push(TrajectoryPoint {
            utc_ns: s.utc_ns,
            position_m: decode_position(&s.position_m, &format!("points[{i}].position_m"))?,
            bbox: decode_box(&s.bbox, &format!("points[{i}].bbox"))?,
        });
    }
    Ok((
        info,
        Trajectory {
            task: info.task,
            utc_ns: info.utc_ns,
            epc: decode_epc(&p.epc, "epc")?,
            points,
        },
        p.dropped_points,
    ))
}

/// A `positions` payload back as the position.
///
/// # Errors
/// Any [`DecodeError`]: header, EPC length, non-finite floats.
pub fn decode_position_payload(p: &PositionPayload) -> Result<(SampleInfo, Position), DecodeError> {
    let info = check_header(&p.header, PayloadKind::Position)?;
    Ok((
        info,
        Position {
            task: info.task,
            utc_ns: info.utc_ns,
            epc: decode_epc(&p.epc, "epc")?,
            position_m: decode_position(&p.position_m, "position_m")?,
            hdop: check_finite(p.hdop, || "hdop".into())?,
            scale: check_finite(p.scale, || "scale".into())?,
            array_index: p.array_index,
            arrays: p.arrays,
            family: match p.family {
                0 => PositionFamily::Determined,
                1 => PositionFamily::Mirror,
                2 => PositionFamily::Circle,
                other => {
                    return Err(DecodeError::Undefined {
                        field: "family".into(),
                        value: u64::from(other),
                    })
                }
            },
        },
    ))
}

/// A `roi_events` payload back as the event.
///
/// # Errors
/// Any [`DecodeError`]: header, EPC length, non-finite floats, an undefined `event`.
pub fn decode_roi_event_payload(
    p: &RoiEventPayload,
) -> Result<(SampleInfo, RoiEvent), DecodeError> {
    let info = check_header(&p.header, PayloadKind::RoiEvent)?;
    Ok((
        info,
        RoiEvent {
            task: info.task,
            utc_ns: info.utc_ns,
            epc: decode_epc(&p.epc, "epc")?,
            kind: match p.event {
                1 => RoiEventKind::Entered,
                2 => RoiEventKind::Left,
                other => {
                    return Err(DecodeError::Undefined {
                        field: "event".into(),
                        value: u64::from(other),
                    })
                }
            },
            pass: p.pass,
            position_m: decode_position(&p.position_m, "position_m")?,
            confidence: check_finite(p.confidence, || "confidence".into())?,
            decisions: p.decisions,
        },
    ))
}

/// An `orientations` payload back as the orientation.
///
/// # Errors
/// Any [`DecodeError`]: header, EPC lengths, non-finite floats.
pub fn decode_orientation(
    p: &OrientationPayload,
) -> Result<(SampleInfo, Orientation), DecodeError> {
    let info = check_header(&p.header, PayloadKind::Orientation)?;
    Ok((
        info,
        Orientation {
            task: info.task,
            utc_ns: info.utc_ns,
            epc_a: decode_epc(&p.epc_a, "epc_a")?,
            epc_b: decode_epc(&p.epc_b, "epc_b")?,
            azimuth_rad: check_finite(p.azimuth_rad, || "azimuth_rad".into())?,
            elevation_rad: check_finite(p.elevation_rad, || "elevation_rad".into())?,
            confidence: check_finite(p.confidence, || "confidence".into())?,
        },
    ))
}

/// What a status payload says beyond [`Status`] itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StatusTruncation {
    /// More than 8 antenna ports existed.
    pub antennas: bool,
    /// More than 16 tasks existed.
    pub tasks: bool,
}

/// A `status` payload back as the status (task kinds by name, `unknown` for 0).
///
/// # Errors
/// Any [`DecodeError`]: header, counts, undefined flags/kinds/states, non-finite floats.
pub fn decode_status(
    p: &StatusPayload,
) -> Result<(SampleInfo, Status, StatusTruncation), DecodeError> {
    use status_flags as f;
    let info = check_header(&p.header, PayloadKind::Status)?;
    if p.flags & !f::ALL != 0 {
        return Err(DecodeError::Undefined {
            field: "flags".into(),
            value: u64::from(p.flags),
        });
    }
    let antennas = check_count(u64::from(p.antenna_count), MAX_ANTENNAS, "antenna_count")?;
    let tasks = check_count(u64::from(p.task_count), MAX_TASKS, "task_count")?;
    let mut reads_per_s = Vec::with_capacity(antennas);
    for (i, v) in p.reads_per_s.iter().take(antennas).enumerate() {
        reads_per_s.push(check_finite(*v, || format!("reads_per_s[{i}]"))?);
    }
    let mut health = Vec::with_capacity(tasks);
    for (i, t) in p.tasks.iter().take(tasks).enumerate() {
        let kind = TaskKind::from_u8(t.kind).ok_or_else(|| DecodeError::Undefined {
            field: format!("tasks[{i}].kind"),
            value: u64::from(t.kind),
        })?;
        let state = task_state_from_number(t.state).ok_or_else(|| DecodeError::Undefined {
            field: format!("tasks[{i}].state"),
            value: u64::from(t.state),
        })?;
        let cal_state =
            SelfCalState::from_code(t.self_cal_state).ok_or_else(|| DecodeError::Undefined {
                field: format!("tasks[{i}].self_cal_state"),
                value: u64::from(t.self_cal_state),
            })?;
        let self_calibration = if cal_state == SelfCalState::Off {
            None
        } else {
            Some(SelfCalibrationHealth {
                state: cal_state,
                channels_ready: t.self_cal_channels_ready,
                channels: t.self_cal_channels,
                samples: t.self_cal_samples,
                residual_rms_rad: check_finite(t.self_cal_residual_rad, || {
                    format!("tasks[{i}].self_cal_residual_rad")
                })?,
                loaded_residual_rms_rad: check_finite(t.self_cal_loaded_residual_rad, || {
                    format!("tasks[{i}].self_cal_loaded_residual_rad")
                })?,
                applied: t.self_cal_applied,
            })
        };
        let vo = match t.vo_state {
            0 => None,
            code => Some(VoHealth {
                state: VoState::from_code(code).ok_or_else(|| DecodeError::Undefined {
                    field: format!("tasks[{i}].vo_state"),
                    value: u64::from(code),
                })?,
                maps: t.vo_maps,
                tracked: t.vo_tracked,
                lost: t.vo_lost,
            }),
        };
        health.push(TaskHealth {
            task: t.task,
            kind: kind.name().to_owned(),
            state,
            samples: t.samples,
            lag_drops: t.lag_drops,
            results: t.results,
            restarts: t.restarts,
            self_calibration,
            vo,
        });
    }
    let flag = |bit: u8| p.flags & bit != 0;
    Ok((
        info,
        Status {
            utc_ns: info.utc_ns,
            uptime_ns: p.uptime_ns,
            reads_per_s,
            frames_per_s: check_finite(p.frames_per_s, || "frames_per_s".into())?,
            clock_offset_ns: flag(f::CLOCK_OFFSET_VALID).then_some(p.clock_offset_ns),
            reader_connected: flag(f::READER_CONNECTED),
            camera_up: flag(f::CAMERA_UP),
            reads_dropped: p.reads_dropped,
            frames_dropped: p.frames_dropped,
            late_reads: p.late_reads,
            source_restarts: p.source_restarts,
            example_calibration: flag(f::EXAMPLE_CALIBRATION),
            tasks: health,
        },
        StatusTruncation {
            antennas: flag(f::ANTENNAS_TRUNCATED),
            tasks: flag(f::TASKS_TRUNCATED),
        },
    ))
}

// ---------------------------------------------------------------------------------------------
// JSON: one object per sample, the shape `tagsight subscribe` and examples/subscribe.py print
// ---------------------------------------------------------------------------------------------

fn json_header(info: &SampleInfo) -> Map<String, Value> {
    let mut m = Map::new();
    m.insert("service".into(), json!(info.kind.service()));
    m.insert("layout_version".into(), json!(LAYOUT_VERSION));
    m.insert("sequence".into(), json!(info.sequence));
    m.insert("task".into(), json!(info.task));
    m.insert("utc_ns".into(), json!(info.utc_ns));
    m
}

fn json_box(b: &PixelBox) -> Value {
    // Widened to f64, as C and Python read an f32: the same digits in every language.
    json!({"x": f64::from(b.x), "y": f64::from(b.y), "w": f64::from(b.w), "h": f64::from(b.h)})
}

fn extend(mut m: Map<String, Value>, v: Value) -> Value {
    if let Value::Object(o) = v {
        m.extend(o);
    }
    Value::Object(m)
}

/// A `reads` payload as one JSON object (`docs/IPC.md`, "JSON lines").
///
/// # Errors
/// As [`decode_read`].
pub fn read_json(p: &ReadPayload) -> Result<Value, DecodeError> {
    let (info, r) = decode_read(p)?;
    let t = r.read;
    Ok(extend(
        json_header(&info),
        json!({
            "epc": t.epc.to_hex(),
            "antenna": t.antenna,
            "channel_index": t.channel_index,
            "frequency_hz": t.frequency_hz,
            "phase_rad": t.phase_rad,
            "rssi_dbm": t.rssi_dbm,
            "doppler_hz": t.doppler_hz,
            "first_seen_utc_us": t.first_seen_utc_us,
            "rospec_id": t.rospec_id,
            "tag_seen_count": t.tag_seen_count,
        }),
    ))
}

/// An `identities` payload as one JSON object.
///
/// # Errors
/// As [`decode_identity`].
pub fn identity_json(p: &IdentityPayload) -> Result<Value, DecodeError> {
    let (info, r) = decode_identity(p)?;
    Ok(extend(
        json_header(&info),
        json!({"epc": r.epc.to_hex(), "in_roi": r.in_roi, "score": r.score, "bbox": json_box(&r.bbox)}),
    ))
}

/// A `trajectories` payload as one JSON object.
///
/// # Errors
/// As [`decode_trajectory`].
pub fn trajectory_json(p: &TrajectoryPayload) -> Result<Value, DecodeError> {
    let (info, r, dropped) = decode_trajectory(p)?;
    let points: Vec<Value> = r
        .points
        .iter()
        .map(|q| json!({"utc_ns": q.utc_ns, "position_m": q.position_m, "bbox": json_box(&q.bbox)}))
        .collect();
    Ok(extend(
        json_header(&info),
        json!({"epc": r.epc.to_hex(), "dropped_points": dropped, "points": points}),
    ))
}

/// A `positions` payload as one JSON object.
///
/// # Errors
/// As [`decode_position_payload`].
pub fn position_json(p: &PositionPayload) -> Result<Value, DecodeError> {
    let (info, r) = decode_position_payload(p)?;
    Ok(extend(
        json_header(&info),
        json!({"epc": r.epc.to_hex(), "position_m": r.position_m, "hdop": r.hdop,
            "scale": r.scale, "array_index": r.array_index, "arrays": r.arrays,
            "family": r.family.name()}),
    ))
}

/// A `roi_events` payload as one JSON object.
///
/// # Errors
/// As [`decode_roi_event_payload`].
pub fn roi_event_json(p: &RoiEventPayload) -> Result<Value, DecodeError> {
    let (info, r) = decode_roi_event_payload(p)?;
    let event = match r.kind {
        RoiEventKind::Entered => "entered",
        RoiEventKind::Left => "left",
    };
    Ok(extend(
        json_header(&info),
        json!({"epc": r.epc.to_hex(), "event": event, "pass": r.pass,
            "position_m": r.position_m, "confidence": r.confidence, "decisions": r.decisions}),
    ))
}

/// An `orientations` payload as one JSON object.
///
/// # Errors
/// As [`decode_orientation`].
pub fn orientation_json(p: &OrientationPayload) -> Result<Value, DecodeError> {
    let (info, r) = decode_orientation(p)?;
    Ok(extend(
        json_header(&info),
        json!({
            "epc_a": r.epc_a.to_hex(),
            "epc_b": r.epc_b.to_hex(),
            "azimuth_rad": r.azimuth_rad,
            "elevation_rad": r.elevation_rad,
            "confidence": r.confidence,
        }),
    ))
}

/// A `status` payload as one JSON object.
///
/// # Errors
/// As [`decode_status`].
pub fn status_json(p: &StatusPayload) -> Result<Value, DecodeError> {
    let (info, s, cut) = decode_status(p)?;
    let tasks: Vec<Value> = s
        .tasks
        .iter()
        .map(|t| {
            json!({
                "task": t.task,
                "kind": t.kind,
                "state": task_state_name(t.state),
                "samples": t.samples,
                "lag_drops": t.lag_drops,
                "results": t.results,
                "restarts": t.restarts,
                "self_calibration": t.self_calibration.map(|c| json!({
                    "state": c.state.name(),
                    "channels_ready": c.channels_ready,
                    "channels": c.channels,
                    "samples": c.samples,
                    "residual_rad": c.residual_rms_rad,
                    "loaded_residual_rad": c.loaded_residual_rms_rad,
                    "applied": c.applied,
                })),
                "vo": t.vo.map(|v| json!({
                    "state": v.state.name(),
                    "maps": v.maps,
                    "tracked": v.tracked,
                    "lost": v.lost,
                })),
            })
        })
        .collect();
    Ok(extend(
        json_header(&info),
        json!({
            "uptime_ns": s.uptime_ns,
            "clock_offset_ns": s.clock_offset_ns,
            "frames_per_s": s.frames_per_s,
            "reads_per_s": s.reads_per_s,
            "reader_connected": s.reader_connected,
            "camera_up": s.camera_up,
            "reads_dropped": s.reads_dropped,
            "frames_dropped": s.frames_dropped,
            "late_reads": s.late_reads,
            "source_restarts": s.source_restarts,
            "example_calibration": s.example_calibration,
            "antennas_truncated": cut.antennas,
            "tasks_truncated": cut.tasks,
            "tasks": tasks,
        }),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn epc(hex: &str) -> Epc {
        Epc::from_hex(hex).unwrap()
    }

    fn full_read() -> SyncedRead {
        SyncedRead {
            task: 3,
            utc_ns: 1_700_000_000_123_456_789,
            read: TagRead {
                epc: epc("300833b2ddd9014000000001"),
                antenna: Some(2),
                channel_index: Some(7),
                frequency_hz: Some(922_125_000),
                phase_rad: Some(1.25),
                rssi_dbm: Some(-52.5),
                doppler_hz: Some(-0.375),
                first_seen_utc_us: Some(1_700_000_000_123_456),
                rospec_id: Some(42),
                tag_seen_count: Some(9),
            },
        }
    }

    fn status(ports: usize, tasks: usize) -> Status {
        Status {
            utc_ns: 5,
            uptime_ns: 6_000_000_000,
            reads_per_s: (0..ports).map(|i| 10.0 * i as f64 + 0.5).collect(),
            frames_per_s: 29.97,
            clock_offset_ns: Some(-1234),
            reader_connected: true,
            camera_up: false,
            reads_dropped: 1,
            frames_dropped: 2,
            late_reads: 3,
            source_restarts: 4,
            example_calibration: true,
            tasks: (0..tasks)
                .map(|i| TaskHealth {
                    task: i as u16,
                    kind: ["reads", "focus", "mvo", "orien3d"][i % 4].into(),
                    state: TaskState::Running,
                    samples: 100 + i as u64,
                    lag_drops: i as u64,
                    results: 50,
                    restarts: 0,
                    self_calibration: (i % 4 == 1).then_some(SelfCalibrationHealth {
                        state: SelfCalState::Converging,
                        channels_ready: 30,
                        channels: 32,
                        samples: 4000 + i as u64,
                        residual_rms_rad: 0.21,
                        loaded_residual_rms_rad: 0.43,
                        applied: 1,
                    }),
                    vo: (i % 4 == 2).then_some(VoHealth {
                        state: [VoState::Initialising, VoState::Tracking, VoState::Lost][i % 3],
                        maps: 2,
                        tracked: 900 + i as u64,
                        lost: 12,
                    }),
                })
                .collect(),
        }
    }

    #[test]
    fn header_carries_version_kind_task_sequence_time() {
        let p = encode_read(&full_read(), 77).unwrap();
        assert_eq!(p.header.layout_version, 2);
        assert_eq!(p.header.kind, 1);
        assert_eq!(p.header.task, 3);
        assert_eq!(p.header.sequence, 77);
        assert_eq!(p.header.utc_ns, 1_700_000_000_123_456_789);
        assert_eq!(p.header.reserved, [0, 0]);
    }

    #[test]
    fn read_round_trips_every_field() {
        let r = full_read();
        let p = encode_read(&r, 0).unwrap();
        assert_eq!(p.present, read_present::ALL);
        assert_eq!(p.epc.len, 12);
        assert_eq!(&p.epc.bytes[..12], r.read.epc.as_bytes());
        assert!(p.epc.bytes[12..].iter().all(|b| *b == 0));
        assert_eq!(decode_read(&p).unwrap().1, r);
    }

    #[test]
    fn absent_read_fields_are_clear_bits_and_zeros() {
        let mut r = full_read();
        r.read.phase_rad = None;
        r.read.antenna = None;
        r.read.first_seen_utc_us = None;
        let p = encode_read(&r, 0).unwrap();
        assert_eq!(
            p.present,
            read_present::ALL
                & !(read_present::PHASE_RAD
                    | read_present::ANTENNA
                    | read_present::FIRST_SEEN_UTC_US)
        );
        assert_eq!((p.phase_rad, p.antenna, p.first_seen_utc_us), (0.0, 0, 0));
        assert_eq!(decode_read(&p).unwrap().1, r);
    }

    #[test]
    fn nan_and_infinity_are_rejected_naming_the_field() {
        let mut r = full_read();
        r.read.rssi_dbm = Some(f64::NAN);
        assert_eq!(
            encode_read(&r, 0).unwrap_err(),
            EncodeError::NotFinite {
                field: "rssi_dbm".into()
            }
        );
        let pos = Position {
            task: 0,
            utc_ns: 0,
            epc: epc("01"),
            position_m: [0.0, f64::INFINITY, 0.0],
            hdop: 1.0,
            scale: 1.0,
            array_index: 0,
            arrays: 1,
            family: PositionFamily::Determined,
        };
        assert_eq!(
            encode_position(&pos, 0).unwrap_err().to_string(),
            "position_m[1] is not a finite number"
        );
        let mut s = status(4, 1);
        s.reads_per_s[2] = f64::NAN;
        assert_eq!(
            from_status(&s, 0).unwrap_err().to_string(),
            "reads_per_s[2] is not a finite number"
        );
    }

    #[test]
    fn longest_epc_fits_and_round_trips() {
        let e = Epc::from_slice(&[0xab; 62]).unwrap();
        let b = epc_bytes(&e);
        assert_eq!(b.len, 62);
        assert_eq!(decode_epc(&b, "epc").unwrap(), e);
        assert_eq!(epc_bytes(&Epc::EMPTY).len, 0);
    }

    #[test]
    fn epc_length_over_62_is_a_decode_error_not_a_panic() {
        let mut b = epc_bytes(&epc("aabb"));
        b.len = 63;
        assert_eq!(
            decode_epc(&b, "epc_b").unwrap_err().to_string(),
            "epc_b.len is 63, at most 62"
        );
        b.len = 255;
        assert!(decode_epc(&b, "epc").is_err());
    }

    #[test]
    fn trajectory_keeps_the_newest_64_points_and_counts_the_rest() {
        let points: Vec<TrajectoryPoint> = (0..100)
            .map(|i| TrajectoryPoint {
                utc_ns: i,
                position_m: [i as f64, 0.5, -1.0],
                bbox: PixelBox {
                    x: 1.0,
                    y: 2.0,
                    w: 3.0,
                    h: 4.0,
                },
            })
            .collect();
        let t = Trajectory {
            task: 1,
            utc_ns: 99,
            epc: epc("0102"),
            points: points.clone(),
        };
        let p = encode_trajectory(&t, 0).unwrap();
        assert_eq!((p.count, p.dropped_points), (64, 36));
        assert_eq!(p.points[0].utc_ns, 36, "oldest kept point is number 36");
        assert_eq!(p.points[63].utc_ns, 99, "newest point last");
        let (_, back, dropped) = decode_trajectory(&p).unwrap();
        assert_eq!(dropped, 36);
        assert_eq!(back.points, points[36..]);

        let short = Trajectory {
            points: points[..3].to_vec(),
            ..t
        };
        let p = encode_trajectory(&short, 0).unwrap();
        assert_eq!((p.count, p.dropped_points), (3, 0));
        assert_eq!(p.points[3], TrajectoryPointPayload::default());
        assert_eq!(decode_trajectory(&p).unwrap().1, short);
    }

    #[test]
    fn trajectory_count_over_capacity_is_rejected() {
        let p = TrajectoryPayload {
            header: header(PayloadKind::Trajectory, 0, 0, 0),
            count: 65,
            ..TrajectoryPayload::default()
        };
        assert_eq!(
            decode_trajectory(&p).unwrap_err().to_string(),
            "count is 65, at most 64"
        );
    }

    #[test]
    fn identity_position_orientation_round_trip() {
        let id = Identity {
            task: 2,
            utc_ns: -5,
            epc: epc("e28011"),
            in_roi: true,
            score: 0.875,
            bbox: PixelBox {
                x: 10.5,
                y: 20.25,
                w: 30.0,
                h: 40.125,
            },
        };
        let p = encode_identity(&id, 1).unwrap();
        assert_eq!(p.in_roi, 1);
        assert_eq!(decode_identity(&p).unwrap().1, id);

        let pos = Position {
            task: 4,
            utc_ns: 8,
            epc: epc("aa"),
            position_m: [0.1, -0.2, 1.5],
            hdop: 1.75,
            scale: 0.5,
            array_index: 3,
            arrays: 7,
            family: PositionFamily::Circle,
        };
        assert_eq!(
            decode_position_payload(&encode_position(&pos, 2).unwrap())
                .unwrap()
                .1,
            pos
        );

        let o = Orientation {
            task: 5,
            utc_ns: 9,
            epc_a: epc("a1"),
            epc_b: epc("b2b2"),
            azimuth_rad: -1.0,
            elevation_rad: 0.5,
            confidence: 0.25,
        };
        assert_eq!(
            decode_orientation(&encode_orientation(&o, 3).unwrap())
                .unwrap()
                .1,
            o
        );
    }

    #[test]
    fn roi_events_round_trip_and_an_undefined_event_is_refused() {
        let e = RoiEvent {
            task: 1,
            utc_ns: 42,
            epc: epc("e2801170000000000000000a"),
            kind: RoiEventKind::Left,
            pass: 17,
            position_m: [0.25, -0.125, 0.0],
            confidence: 0.9375,
            decisions: 31,
        };
        let mut p = encode_roi_event(&e, 4).unwrap();
        assert_eq!((p.event, p.header.kind), (2, 7));
        assert_eq!(decode_roi_event_payload(&p).unwrap().1, e);
        let v = roi_event_json(&p).unwrap();
        assert_eq!(
            (v["event"].as_str(), v["pass"].as_u64()),
            (Some("left"), Some(17))
        );
        assert_eq!(v["service"], "roi_events");
        p.event = 3;
        assert!(matches!(
            decode_roi_event_payload(&p).unwrap_err(),
            DecodeError::Undefined { .. }
        ));
        let nan = RoiEvent {
            confidence: f64::NAN,
            ..e
        };
        assert!(encode_roi_event(&nan, 0).is_err());
    }

    #[test]
    fn status_round_trips_within_capacity() {
        let s = status(4, 4);
        let p = from_status(&s, 10).unwrap();
        assert_eq!(p.header.task, NO_TASK);
        assert_eq!((p.antenna_count, p.task_count), (4, 4));
        assert_eq!(
            p.flags,
            status_flags::READER_CONNECTED
                | status_flags::CLOCK_OFFSET_VALID
                | status_flags::EXAMPLE_CALIBRATION
        );
        assert_eq!(
            [
                p.tasks[0].kind,
                p.tasks[1].kind,
                p.tasks[2].kind,
                p.tasks[3].kind
            ],
            [1, 2, 3, 4]
        );
        let (_, back, cut) = decode_status(&p).unwrap();
        assert_eq!(back, s);
        assert_eq!(cut, StatusTruncation::default());
    }

    #[test]
    fn status_beyond_capacity_keeps_the_first_and_flags_it() {
        let mut s = status(10, 20);
        s.clock_offset_ns = None;
        s.tasks[0].kind = "something-new".into();
        let p = from_status(&s, 0).unwrap();
        assert_eq!((p.antenna_count, p.task_count), (8, 16));
        assert_eq!(p.reads_per_s[7], 70.5);
        assert_eq!(p.tasks[15].task, 15);
        assert_eq!(p.tasks[0].kind, TaskKind::Unknown as u8);
        let (_, back, cut) = decode_status(&p).unwrap();
        assert_eq!(back.clock_offset_ns, None);
        assert_eq!(back.reads_per_s, s.reads_per_s[..8]);
        assert_eq!(back.tasks.len(), 16);
        assert_eq!(back.tasks[0].kind, "unknown");
        assert!(cut.antennas && cut.tasks);
    }

    #[test]
    fn wrong_version_kind_or_enum_is_a_decode_error() {
        let mut p = encode_read(&full_read(), 0).unwrap();
        p.header.layout_version = 1;
        assert_eq!(
            decode_read(&p).unwrap_err(),
            DecodeError::LayoutVersion { found: 1 }
        );
        p.header.layout_version = LAYOUT_VERSION;
        p.header.kind = PayloadKind::Status as u16;
        assert!(matches!(
            decode_read(&p).unwrap_err(),
            DecodeError::Kind { found: 6, .. }
        ));
        p.header.kind = 1;
        p.present |= 1 << 12;
        assert!(matches!(
            decode_read(&p).unwrap_err(),
            DecodeError::Undefined { .. }
        ));

        let mut s = from_status(&status(1, 1), 0).unwrap();
        s.tasks[0].state = 9;
        assert_eq!(
            decode_status(&s).unwrap_err().to_string(),
            "tasks[0].state is 9, which this layout does not define"
        );
        let mut c = from_status(&status(1, 2), 0).unwrap();
        c.tasks[1].self_cal_state = 9;
        assert!(decode_status(&c)
            .unwrap_err()
            .to_string()
            .contains("tasks[1].self_cal_state"));
        let mut i = encode_identity(
            &Identity {
                task: 0,
                utc_ns: 0,
                epc: epc("01"),
                in_roi: false,
                score: 0.0,
                bbox: PixelBox::default(),
            },
            0,
        )
        .unwrap();
        i.in_roi = 2;
        assert!(decode_identity(&i).is_err());
        i.in_roi = 0;
        i.score = f64::NAN;
        assert!(matches!(
            decode_identity(&i).unwrap_err(),
            DecodeError::NotFinite { .. }
        ));
    }

    #[test]
    fn json_lines_are_flat_with_the_header_first() {
        let v = read_json(&encode_read(&full_read(), 5).unwrap()).unwrap();
        assert_eq!(v["service"], "reads");
        assert_eq!(v["sequence"], 5);
        assert_eq!(v["epc"], "300833b2ddd9014000000001");
        assert_eq!(v["rssi_dbm"], -52.5);
        let mut r = full_read();
        r.read.doppler_hz = None;
        let v = read_json(&encode_read(&r, 0).unwrap()).unwrap();
        assert!(v["doppler_hz"].is_null());
        let s = status_json(&from_status(&status(2, 1), 0).unwrap()).unwrap();
        assert_eq!(s["tasks"][0]["kind"], "reads");
        assert_eq!(s["tasks"][0]["state"], "running");
        assert_eq!(s["task"], u64::from(NO_TASK));
    }

    #[test]
    fn json_box_prints_an_f32_as_c_and_python_widen_it() {
        let b = PixelBox {
            x: 0.1,
            ..PixelBox::default()
        };
        // 0.1f32 is 0.100000001490116119384765625 exactly; as a double it prints so.
        assert_eq!(json_box(&b)["x"], 0.10000000149011612);
    }

    #[test]
    fn services_and_type_names_are_distinct_and_versioned() {
        let mut names: Vec<&str> = PayloadKind::ALL.iter().map(|k| k.service()).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), 7);
        for k in PayloadKind::ALL {
            assert_eq!(PayloadKind::from_service(k.service()), Some(k));
            assert!(k.type_name().starts_with("Tagsight"));
            // A payload whose own fields changed carries its own V<n> (docs/IPC.md "Changing
            // a layout"): status became V3 with the VO fields of its task entries.
            let v = match k {
                PayloadKind::Status => 3,
                _ => LAYOUT_VERSION,
            };
            assert!(
                k.type_name().ends_with(&format!("V{v}")),
                "{} must carry version {v}",
                k.type_name()
            );
        }
        assert_eq!(PayloadKind::Read.type_name(), "TagsightReadV2");
        assert_eq!(PayloadKind::from_service("nope"), None);
    }
}

/// `docs/IPC.md` against the code: every table's offsets, sizes and types, the struct sizes
/// and alignments, the service and kind tables. The doc is compiled in, so it cannot rot.
#[cfg(test)]
mod doc_tests {
    use super::*;
    use core::mem::{align_of, offset_of, size_of, size_of_val};

    const IPC_MD: &str = include_str!("../../docs/IPC.md");

    #[derive(Debug, PartialEq, Eq)]
    struct Row {
        offset: usize,
        size: usize,
        ty: String,
        field: String,
    }

    struct Layout {
        doc_name: &'static str,
        size: usize,
        align: usize,
        rows: Vec<Row>,
    }

    /// The code's layout of `$t`, field by field, with the type each field must be documented as.
    macro_rules! layout {
        ($doc:literal, $t:ty { $($f:ident : $ty:literal),* $(,)? }) => {{
            let d = <$t>::default();
            Layout {
                doc_name: $doc,
                size: size_of::<$t>(),
                align: align_of::<$t>(),
                rows: vec![$(Row {
                    offset: offset_of!($t, $f),
                    size: size_of_val(&d.$f),
                    ty: $ty.to_owned(),
                    field: stringify!($f).to_owned(),
                }),*],
            }
        }};
    }

    fn layouts() -> Vec<Layout> {
        vec![
            layout!(
                "Header",
                Header {
                    layout_version: "u16",
                    kind: "u16",
                    task: "u16",
                    reserved: "u8[2]",
                    sequence: "u64",
                    utc_ns: "i64",
                }
            ),
            layout!(
                "Epc",
                EpcBytes {
                    len: "u8",
                    reserved: "u8",
                    bytes: "u8[62]"
                }
            ),
            layout!(
                "Box",
                BoxPayload {
                    x: "f32",
                    y: "f32",
                    w: "f32",
                    h: "f32"
                }
            ),
            layout!(
                "TrajectoryPoint",
                TrajectoryPointPayload {
                    utc_ns: "i64",
                    position_m: "f64[3]",
                    bbox: "Box",
                }
            ),
            layout!(
                "TaskHealth",
                TaskHealthPayload {
                    task: "u16",
                    kind: "u8",
                    state: "u8",
                    self_cal_state: "u8",
                    reserved: "u8",
                    self_cal_channels_ready: "u16",
                    samples: "u64",
                    lag_drops: "u64",
                    results: "u64",
                    restarts: "u64",
                    self_cal_channels: "u16",
                    reserved2: "u8[2]",
                    self_cal_applied: "u32",
                    self_cal_samples: "u64",
                    self_cal_residual_rad: "f64",
                    self_cal_loaded_residual_rad: "f64",
                    vo_state: "u8",
                    reserved3: "u8[3]",
                    vo_maps: "u32",
                    vo_tracked: "u64",
                    vo_lost: "u64",
                }
            ),
            layout!(
                "TagsightReadV2",
                ReadPayload {
                    header: "Header",
                    epc: "Epc",
                    present: "u16",
                    antenna: "u16",
                    channel_index: "u16",
                    tag_seen_count: "u16",
                    frequency_hz: "u32",
                    rospec_id: "u32",
                    phase_rad: "f64",
                    rssi_dbm: "f64",
                    doppler_hz: "f64",
                    first_seen_utc_us: "u64",
                }
            ),
            layout!(
                "TagsightIdentityV2",
                IdentityPayload {
                    header: "Header",
                    epc: "Epc",
                    bbox: "Box",
                    in_roi: "u8",
                    reserved: "u8[7]",
                    score: "f64",
                }
            ),
            layout!(
                "TagsightTrajectoryV2",
                TrajectoryPayload {
                    header: "Header",
                    epc: "Epc",
                    count: "u32",
                    dropped_points: "u32",
                    points: "TrajectoryPoint[64]",
                }
            ),
            layout!(
                "TagsightPositionV2",
                PositionPayload {
                    header: "Header",
                    epc: "Epc",
                    position_m: "f64[3]",
                    hdop: "f64",
                    scale: "f64",
                    array_index: "u32",
                    arrays: "u32",
                    family: "u8",
                    reserved: "u8[7]",
                }
            ),
            layout!(
                "TagsightOrientationV2",
                OrientationPayload {
                    header: "Header",
                    epc_a: "Epc",
                    epc_b: "Epc",
                    azimuth_rad: "f64",
                    elevation_rad: "f64",
                    confidence: "f64",
                }
            ),
            layout!(
                "TagsightRoiEventV2",
                RoiEventPayload {
                    header: "Header",
                    epc: "Epc",
                    position_m: "f64[3]",
                    confidence: "f64",
                    pass: "u32",
                    decisions: "u32",
                    event: "u8",
                    reserved: "u8[7]",
                }
            ),
            layout!(
                "TagsightStatusV3",
                StatusPayload {
                    header: "Header",
                    uptime_ns: "i64",
                    clock_offset_ns: "i64",
                    frames_per_s: "f64",
                    reads_per_s: "f64[8]",
                    reads_dropped: "u64",
                    frames_dropped: "u64",
                    late_reads: "u64",
                    source_restarts: "u64",
                    antenna_count: "u8",
                    task_count: "u8",
                    flags: "u8",
                    reserved: "u8[5]",
                    tasks: "TaskHealth[16]",
                }
            ),
        ]
    }

    /// The number right before `word` in `line` ("136 bytes" -> 136).
    fn number_before(line: &str, word: &str) -> usize {
        let at = line
            .find(word)
            .unwrap_or_else(|| panic!("no {word:?} in {line:?}"));
        let digits: String = line[..at]
            .trim_end()
            .chars()
            .rev()
            .take_while(char::is_ascii_digit)
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect();
        digits
            .parse()
            .unwrap_or_else(|_| panic!("no number before {word:?} in {line:?}"))
    }

    /// The size, alignment and rows documented under the heading "### `name`".
    fn documented(name: &str) -> (usize, usize, Vec<Row>) {
        let heading = format!("### `{name}`");
        let lines: Vec<&str> = IPC_MD.lines().collect();
        let at = lines
            .iter()
            .position(|l| l.starts_with(&heading))
            .unwrap_or_else(|| panic!("IPC.md has no heading {heading:?}"));
        let head = lines[at];
        let size = number_before(head, " bytes");
        let align = head
            .rsplit("alignment ")
            .next()
            .and_then(|s| s.trim().parse().ok())
            .unwrap_or_else(|| panic!("no alignment in {head:?}"));
        let table: Vec<&str> = lines[at + 1..]
            .iter()
            .skip_while(|l| !l.starts_with('|'))
            .take_while(|l| l.starts_with('|'))
            .copied()
            .collect();
        assert!(table.len() > 2, "{name}: no table");
        assert_eq!(
            table[0].split('|').map(str::trim).collect::<Vec<_>>(),
            ["", "offset", "size", "type", "field", "unit", "meaning", ""],
            "{name}: columns"
        );
        let rows = table[2..]
            .iter()
            .map(|l| {
                let c: Vec<&str> = l.split('|').map(str::trim).collect();
                assert_eq!(c.len(), 8, "{name}: row {l:?}");
                Row {
                    offset: c[1].parse().unwrap_or_else(|_| panic!("offset in {l:?}")),
                    size: c[2].parse().unwrap_or_else(|_| panic!("size in {l:?}")),
                    ty: c[3].to_owned(),
                    field: c[4].to_owned(),
                }
            })
            .collect();
        (size, align, rows)
    }

    #[test]
    fn layout_matches_docs() {
        for l in layouts() {
            let (size, align, rows) = documented(l.doc_name);
            assert_eq!(
                (size, align),
                (l.size, l.align),
                "{}: size, alignment",
                l.doc_name
            );
            assert_eq!(rows, l.rows, "{}: fields", l.doc_name);
            // The code's rows tile the struct: nothing undocumented, no implicit padding.
            let mut end = 0;
            for r in &l.rows {
                assert_eq!(r.offset, end, "{}.{} follows a gap", l.doc_name, r.field);
                end = r.offset + r.size;
            }
            assert_eq!(end, l.size, "{}: bytes after the last field", l.doc_name);
        }
    }

    #[test]
    fn service_and_kind_tables_match_the_code() {
        let sizes = [
            (
                PayloadKind::Read,
                size_of::<ReadPayload>(),
                align_of::<ReadPayload>(),
            ),
            (
                PayloadKind::Identity,
                size_of::<IdentityPayload>(),
                align_of::<IdentityPayload>(),
            ),
            (
                PayloadKind::Trajectory,
                size_of::<TrajectoryPayload>(),
                align_of::<TrajectoryPayload>(),
            ),
            (
                PayloadKind::Position,
                size_of::<PositionPayload>(),
                align_of::<PositionPayload>(),
            ),
            (
                PayloadKind::Orientation,
                size_of::<OrientationPayload>(),
                align_of::<OrientationPayload>(),
            ),
            (
                PayloadKind::Status,
                size_of::<StatusPayload>(),
                align_of::<StatusPayload>(),
            ),
            (
                PayloadKind::RoiEvent,
                size_of::<RoiEventPayload>(),
                align_of::<RoiEventPayload>(),
            ),
        ];
        for (k, size, align) in sizes {
            let service = format!(
                "| `{}` | `{}` | {size} | {align} |",
                super::super::service_name(super::super::DEFAULT_PREFIX, k),
                k.type_name()
            );
            assert!(
                IPC_MD.contains(&service),
                "IPC.md lacks the row {service:?}"
            );
            let kind = format!("| {} | `{}` | `{}` |", k as u16, k.type_name(), k.service());
            assert!(IPC_MD.contains(&kind), "IPC.md lacks the row {kind:?}");
        }
        assert!(IPC_MD.contains(&format!(
            "[iceoryx2](https://iceoryx.io) **{}**",
            super::super::ICEORYX2_VERSION
        )));
        assert!(IPC_MD.contains(&format!("| layout version | **{LAYOUT_VERSION}**")));
        use read_present as r;
        for (bit, field) in [
            (r::ANTENNA, "antenna"),
            (r::CHANNEL_INDEX, "channel_index"),
            (r::FREQUENCY_HZ, "frequency_hz"),
            (r::PHASE_RAD, "phase_rad"),
            (r::RSSI_DBM, "rssi_dbm"),
            (r::DOPPLER_HZ, "doppler_hz"),
            (r::FIRST_SEEN_UTC_US, "first_seen_utc_us"),
            (r::ROSPEC_ID, "rospec_id"),
            (r::TAG_SEEN_COUNT, "tag_seen_count"),
        ] {
            let row = format!("| {} | 0x{bit:03x} | {field} |", bit.trailing_zeros());
            assert!(
                IPC_MD.contains(&row),
                "IPC.md lacks the present bit row {row:?}"
            );
        }
        use status_flags as f;
        for (bit, name) in [
            (f::READER_CONNECTED, "READER_CONNECTED"),
            (f::CAMERA_UP, "CAMERA_UP"),
            (f::CLOCK_OFFSET_VALID, "CLOCK_OFFSET_VALID"),
            (f::ANTENNAS_TRUNCATED, "ANTENNAS_TRUNCATED"),
            (f::TASKS_TRUNCATED, "TASKS_TRUNCATED"),
            (f::EXAMPLE_CALIBRATION, "EXAMPLE_CALIBRATION"),
        ] {
            let row = format!("| {} | 0x{bit:02x} | {name} |", bit.trailing_zeros());
            assert!(
                IPC_MD.contains(&row),
                "IPC.md lacks the status flag row {row:?}"
            );
        }
        for k in TaskKind::ALL {
            let row = format!("| {} | {} |", k as u8, k.name());
            assert!(
                IPC_MD.contains(&row),
                "IPC.md lacks the task kind row {row:?}"
            );
        }
        for s in [
            TaskState::Starting,
            TaskState::Running,
            TaskState::Waiting,
            TaskState::Restarting,
            TaskState::Stopped,
        ] {
            let row = format!("| {} | {} |", task_state_number(s), task_state_name(s));
            assert!(
                IPC_MD.contains(&row),
                "IPC.md lacks the task state row {row:?}"
            );
        }
    }
}
