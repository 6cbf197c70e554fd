//! The scene: a TOML description of one simulated session (reader, antennas, camera, conveyor
//! belt or cart, objects and their tags, false-positive tags, reflectors, obstacles, region of
//! interest, noise) and its motion over time.
//!
//! - Schema: [`Scene`] and the structs below it, every one `#[serde(deny_unknown_fields)]`, so
//!   a misspelt key is an error naming it (with the file's line and column). Units are in the key
//!   names (`_m`, `_mps`, `_s`, `_hz`, `_dbm`, `_rad`, `_deg`, `_ns`, `_dps`).
//! - [`Scene::validate`] returns every problem at once, each with its dotted key path
//!   (`reader.antennas[1].gain_dbi: must be in 0..=15, got 40`).
//! - [`apply_overrides`] sets any existing key by that same path (`--set
//!   world.belt.speed_mps=0.25`), so a key from an error message can be pasted into `--set`.
//! - [`Scene::state_at`] is the motion model: pure and deterministic in `t_s`, it places every
//!   object, tag, array, antenna and the camera; [`SceneState::world_snapshot`] turns that into
//!   the renderer's [`WorldSnapshot`].
//!
//! World frame: metres, right-handed, z up. The camera frame is OpenCV's (x right, y down,
//! z forward). The two-tag array angles follow the thesis' Eq. 5.30 (Sec. 5.6): the azimuth α and
//! elevation β of the reader antenna seen from the array, in the array frame (x from the first
//! tag to the second, y along the parallel dipoles, z the board normal), α ∈ [0°, 180°],
//! β ∈ [0°, 90°] (Sec. 5.3.1).

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::Path;

use nalgebra::{
    Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3,
};
use serde::{Deserialize, Serialize};

use super::camera::{Camera, Intrinsics};
use super::world::{Cuboid, Quad, Texture, WorldSnapshot};

/// The shipped scenes, by name, as their TOML text. The one list of them: [`Scene::shipped`]
/// looks names up here. (Paths are relative to this file; the lead fixes them when moving it.)
pub const SHIPPED: &[(&str, &str)] = &[
    (
        "conveyor",
        include_str!("../../config/scenes/conveyor.toml"),
    ),
    ("cart", include_str!("../../config/scenes/cart.toml")),
    ("orien3d", include_str!("../../config/scenes/orien3d.toml")),
];

/// Largest coordinate accepted anywhere in a scene, metres: keeps arithmetic finite.
const MAX_COORD_M: f64 = 1.0e3;
/// The largest scene file read (the shipped ones are under 20 kB).
const MAX_SCENE_BYTES: u64 = 4 << 20;
/// Longest scene accepted, seconds (an hour of 240 fps video is 864,000 frames).
const MAX_DURATION_S: f64 = 3600.0;
/// Most room scatterers a scene may ask for (each adds a path to every channel evaluation).
const MAX_CLUTTER_SCATTERERS: u32 = 1000;
/// Step of the centred difference used for velocities of rotating objects, seconds.
const VELOCITY_STEP_S: f64 = 1.0e-3;
/// Reader mode identifiers an R420 offers (R420 notes, "Reader modes").
const R420_MODE_IDS: &[u32] = &[0, 1, 2, 3, 4, 5, 1000, 1002, 1003, 1004];

// ---------------------------------------------------------------------------------------------
// Errors
// ---------------------------------------------------------------------------------------------

/// One validation problem: the dotted key path and what is wrong with it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Problem {
    /// Dotted key path, array indices 0-based in brackets: `reader.antennas[1].gain_dbi`.
    pub key: String,
    /// What is allowed and what was found.
    pub message: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.key, self.message)
    }
}

/// Why a scene could not be had.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The file.
        file: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The TOML is malformed or does not fit the schema (unknown key, wrong type, missing key).
    #[error("{file}{}: {}{message}", fmt_line_col(*.line_col), fmt_table(.table))]
    Parse {
        /// The file.
        file: String,
        /// 1-based line and column (in characters) of the offending text, when known.
        line_col: Option<(usize, usize)>,
        /// The enclosing `[table]` header, when there is one.
        table: Option<String>,
        /// The TOML crate's message (names the unknown or missing key).
        message: String,
    },
    /// A `--set key=value` override is malformed, names a key the scene does not have, or gives
    /// a value of the wrong type.
    #[error("{file}: --set {assignment}: {key}: {message}")]
    Override {
        /// The file the override applied to.
        file: String,
        /// The override as given.
        assignment: String,
        /// The key path it names (as far as it was understood).
        key: String,
        /// What went wrong and what was expected.
        message: String,
    },
    /// The scene parsed but is not physically possible or not consistent.
    #[error("{file}: {} problem(s):\n  {}", .problems.len(), fmt_problems(.problems))]
    Invalid {
        /// The file.
        file: String,
        /// Every problem found, each with its key.
        problems: Vec<Problem>,
    },
    /// [`Scene::shipped`] was asked for a name that is not in [`SHIPPED`].
    #[error("no shipped scene `{name}` (shipped: {known})")]
    UnknownScene {
        /// The name asked for.
        name: String,
        /// The shipped names, comma-separated.
        known: String,
    },
}

fn fmt_line_col(lc: Option<(usize, usize)>) -> String {
    lc.map(|(l, c)| format!(":{l}:{c}")).unwrap_or_default()
}

fn fmt_table(t: &Option<String>) -> String {
    t.as_ref().map(|t| format!("in {t}: ")).unwrap_or_default()
}

fn fmt_problems(p: &[Problem]) -> String {
    p.iter()
        .map(Problem::to_string)
        .collect::<Vec<_>>()
        .join("\n  ")
}

// ---------------------------------------------------------------------------------------------
// Schema
// ---------------------------------------------------------------------------------------------

/// One simulated session: everything the reader, the antennas and the camera would meet.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Name of the scene (written into `truth.json`).
    pub name: String,
    /// Seed of every random draw made from this scene (textures' own seeds aside).
    pub seed: u64,
    /// Length of the session, seconds.
    pub duration_s: f64,
    /// The UTC instant of scene time 0, nanoseconds since the Unix epoch.
    #[serde(default = "default_start_utc_ns")]
    pub start_utc_ns: i64,
    /// The R420's settings and its antennas.
    pub reader: Reader,
    /// The camera.
    pub camera: CameraSpec,
    /// The belt or the cart, walls and calibration boards.
    pub world: World,
    /// Tagged boxes.
    #[serde(default)]
    pub objects: Vec<Object>,
    /// Tags that the reader hears but that are outside the region of interest.
    #[serde(default)]
    pub false_positive_tags: Vec<FalsePositiveTag>,
    /// Point scatterers (the thesis' reflector W with μ_W, φ_W, Sec. 3.2).
    #[serde(default)]
    pub reflectors: Vec<Reflector>,
    /// Boxes that block the line of sight (NLOS, Sec. 3.5.2).
    #[serde(default)]
    pub obstacles: Vec<Obstacle>,
    /// The room's diffuse scatterers (floor and ceiling fixtures, frame, furniture), drawn
    /// from the scene's seed ([`super::clutter`]); absent = an anechoic room.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clutter: Option<super::clutter::Clutter>,
    /// The region of interest on the horizontal plane; in-ROI flags come from it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub roi: Option<Roi>,
    /// Image and RF noise.
    #[serde(default)]
    pub noise: Noise,
}

fn default_start_utc_ns() -> i64 {
    // 2023-11-14T22:13:20Z: an arbitrary fixed instant so that sessions are reproducible.
    1_700_000_000_000_000_000
}

/// Which frequencies the reader uses (R420 notes, "Frequencies").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Region {
    /// China 920–925 MHz: 16 channels 920.625–924.375 MHz, 250 kHz apart, hopping in sequence.
    China,
    /// FCC part 15.247: 50 channels 902.75–927.25 MHz, pseudo-random hop table.
    Fcc,
    /// One fixed frequency, `reader.fixed_frequency_hz`.
    Fixed,
}

/// Impinj inventory search mode (R420 notes, ImpinjInventorySearchMode).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SearchMode {
    /// 0: reader selected.
    ReaderSelected,
    /// 1: single target.
    SingleTarget,
    /// 2: dual target.
    DualTarget,
    /// 3: single target with suppression.
    SingleTargetWithSuppression,
}

/// The reader's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reader {
    /// Regulatory region, or one fixed frequency.
    pub region: Region,
    /// The one frequency when `region = "fixed"`, Hz; absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fixed_frequency_hz: Option<f64>,
    /// `C1G2RFControl.ModeIndex`: the mode identifier (0 Max Throughput, 2 Dense Reader M4,
    /// 1000 AutoSet Dense Reader, ...; R420 notes, "Reader modes").
    pub mode_id: u32,
    /// Where in its hop sequence the reader is at scene time 0, seconds.
    #[serde(default)]
    pub hop_offset_s: f64,
    /// Transmit power, dBm.
    pub tx_power_dbm: f64,
    /// Gen2 session, 0..=3.
    #[serde(default)]
    pub session: u8,
    /// Inventory search mode.
    pub search_mode: SearchMode,
    /// The antennas, by port.
    pub antennas: Vec<Antenna>,
}

/// One reader antenna: where it is and its hardware phase φ_hw(f) = 2π f τ + c (R420 notes,
/// "Phase vs frequency"; thesis Eq. 3.13).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Antenna {
    /// Reader port, 1..=4.
    pub port: u16,
    /// Radome centre, metres: world frame, or cart frame when the world has a cart.
    pub position_m: [f64; 3],
    /// Direction of the main beam (any length), same frame as `position_m`.
    pub boresight: [f64; 3],
    /// Gain, dBi.
    pub gain_dbi: f64,
    /// Delay τ of the hardware phase φ_hw = 2π f τ + c, nanoseconds.
    pub tau_ns: f64,
    /// Constant c of the hardware phase, radians.
    pub c_rad: f64,
}

/// The camera: OpenCV intrinsics, image size, frame rate and pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// Focal lengths, principal point and distortion (k1, k2, p1, p2, k3).
    pub intrinsics: Intrinsics,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Frames per second.
    pub fps: f64,
    /// Where it is and where it looks: world frame, or cart frame when the world has a cart
    /// (then the camera path is the cart's path).
    pub pose: PoseSpec,
}

/// A pose given as an eye point, a target and an up direction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSpec {
    /// Eye point, metres.
    pub position_m: [f64; 3],
    /// A point on the optical axis, metres.
    pub look_at_m: [f64; 3],
    /// The direction that is up in the image (any length, not along the optical axis).
    pub up: [f64; 3],
}

/// What carries the objects or the sensors, and the static surfaces.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct World {
    /// A conveyor belt (the RF-Focus setup). At most one of `belt` and `cart`; a scene with
    /// neither (RF-Orien3D) has fixed sensors and no belt.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub belt: Option<Belt>,
    /// A cart carrying the antennas and the camera (the RF-MVO setup).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cart: Option<Cart>,
    /// Static surfaces (desk, floor, wall), drawn first, in order.
    #[serde(default)]
    pub walls: Vec<Wall>,
    /// Static checkerboards, possibly with tags on their back.
    #[serde(default)]
    pub boards: Vec<Board>,
}

/// A straight conveyor belt. Objects placed on it spawn at its start and leave at its end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Belt {
    /// Centre of the belt's start edge, on its surface, metres.
    pub origin_m: [f64; 3],
    /// Direction of travel (any length; the belt's normal is world up made orthogonal to it).
    pub direction: [f64; 3],
    /// Speed, m/s (0 = stopped).
    pub speed_mps: f64,
    /// Width, metres.
    pub width_m: f64,
    /// Length from `origin_m` along `direction`, metres.
    pub length_m: f64,
    /// Look of the belt's surface.
    pub texture: Texture,
}

/// A cart that carries the antennas and the camera along a polyline on the floor. The cart
/// frame: origin on the path, x along the current segment (horizontal), z up, y = z × x.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cart {
    /// Waypoints of the cart-frame origin, metres; the cart stops at the last one.
    pub path_m: Vec<[f64; 3]>,
    /// Constant speed, m/s. Give either this or `min_speed_mps` and `max_speed_mps`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_mps: Option<f64>,
    /// Slowest speed of a speed varying smoothly between min and max, m/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_speed_mps: Option<f64>,
    /// Fastest speed, m/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_speed_mps: Option<f64>,
    /// Period of the speed variation, seconds (v = mid − amp·cos(2πt/T), starting at min).
    #[serde(default = "default_speed_period_s")]
    pub speed_period_s: f64,
}

fn default_speed_period_s() -> f64 {
    4.0
}

/// A static flat rectangle: desk, floor or wall.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wall {
    /// Centre, metres.
    pub center_m: [f64; 3],
    /// The side that faces the scene (any length).
    pub normal: [f64; 3],
    /// Direction of the rectangle's local y (any length, not along `normal`).
    pub up: [f64; 3],
    /// Extent along local x and y, metres.
    pub size_m: [f64; 2],
    /// Look.
    pub texture: Texture,
    /// Amplitude reflection factor for the RF model as a planar reflector, 0..=1 (with
    /// `phi_rad`); absent = not an RF reflector.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mu: Option<f64>,
    /// Reflection phase shift, radians (with `mu`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phi_rad: Option<f64>,
}

/// A static checkerboard (`cols` × `rows` squares) with tags behind some of its inner corners
/// (Sec. 4.7.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Board {
    /// Board id.
    pub id: u32,
    /// Centre of the printed face, metres.
    pub center_m: [f64; 3],
    /// The printed side's normal (any length).
    pub normal: [f64; 3],
    /// Direction of the board's local y (any length, not along `normal`).
    pub up: [f64; 3],
    /// Squares along local x.
    pub cols: u32,
    /// Squares along local y.
    pub rows: u32,
    /// Side of a square, metres.
    pub square_m: f64,
    /// Tags on the back.
    #[serde(default)]
    pub tags: Vec<BoardTag>,
}

/// A tag behind a checkerboard's inner corner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoardTag {
    /// EPC, hex.
    pub epc: String,
    /// Tag type.
    #[serde(default = "default_kind_h47")]
    pub kind: TagKind,
    /// Inner corner `[i, j]`: i along local x from the −x edge, j along −y from the +y edge,
    /// 0-based (i < cols − 1, j < rows − 1).
    pub corner: [u32; 2],
    /// Distance behind the printed face, metres.
    #[serde(default = "default_depth_m")]
    pub depth_m: f64,
    /// Dipole axis in the board frame (any length, not along z).
    #[serde(default = "default_x")]
    pub dipole_axis: [f64; 3],
}

fn default_depth_m() -> f64 {
    0.003
}

/// Tag type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TagKind {
    /// Impinj H47: dual dipole, nearly isotropic (Sec. 3.5.1, 4.6).
    H47,
    /// A single-dipole tag (Impinj E51, Alien AZ-9640; Sec. 4.6, 5.7.1).
    SingleDipole,
}

fn default_kind_h47() -> TagKind {
    TagKind::H47
}

fn default_kind_single() -> TagKind {
    TagKind::SingleDipole
}

fn default_x() -> [f64; 3] {
    [1.0, 0.0, 0.0]
}

fn default_z() -> [f64; 3] {
    [0.0, 0.0, 1.0]
}

/// A tagged box. Placed by exactly one of `position_m` (static, or the array centre when its
/// `array` has a `sweep`) and `belt`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Object {
    /// Object id (as in `truth.json` and the renderer's cuboids).
    pub id: u32,
    /// Extent along the box's local x, y, z, metres.
    pub size_m: [f64; 3],
    /// Look of the box (its `seed` draws the pattern).
    pub texture: Texture,
    /// Look of the local +z face, if different (a checkerboard for RF-Orien3D).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub top_texture: Option<Texture>,
    /// Static centre, metres; with a swept array, the point the array centre stays at.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position_m: Option<[f64; 3]>,
    /// Turn about world z (static) or the belt normal (on the belt), degrees.
    #[serde(default)]
    pub yaw_deg: f64,
    /// Placement on the belt.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub belt: Option<BeltPlacement>,
    /// Placement on a circular track (the thesis' toy train, Sec. 3.5.4).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track: Option<TrackPlacement>,
    /// Tags on the box.
    #[serde(default)]
    pub tags: Vec<TagSpec>,
    /// A two-tag array on the box (RF-Orien3D).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub array: Option<TagArray>,
}

/// When and where an object is put on the belt.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BeltPlacement {
    /// Scene time at which the box's centre is at the belt's start, seconds.
    pub spawn_s: f64,
    /// Offset from the belt's centreline, to the left of the direction of travel, metres.
    #[serde(default)]
    pub lane_m: f64,
}

/// A circular track on a horizontal surface, the object riding it anticlockwise seen from
/// above (thesis Sec. 3.5.4: "the RFID-tagged toy train moves on the circular track at a speed
/// of about 18cm/s", "3 laps anticlockwise" in about 30 s). The box's local x points along
/// the direction of travel, its local z up; `yaw_deg` turns it about z from there.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackPlacement {
    /// The track's centre on the surface the object stands on, metres (world frame; the box's
    /// bottom is at this z).
    pub centre_m: [f64; 3],
    /// The radius of the circle the box's centre follows, metres.
    pub radius_m: f64,
    /// Speed along the track, m/s.
    pub speed_mps: f64,
    /// Where on the circle the box is at scene time 0, degrees anticlockwise from world +x.
    #[serde(default)]
    pub start_deg: f64,
}

impl TrackPlacement {
    /// The angle of the box's centre about the track's centre at `t_s`, radians.
    pub fn angle_rad(&self, t_s: f64) -> f64 {
        self.start_deg.to_radians() + self.speed_mps * t_s / self.radius_m
    }
}

/// A tag on a box.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TagSpec {
    /// EPC, hex.
    pub epc: String,
    /// Tag type.
    pub kind: TagKind,
    /// Tag centre in the box frame (box centre at the origin), metres.
    pub offset_m: [f64; 3],
    /// Dipole axis in the box frame (any length, not along `normal`).
    #[serde(default = "default_x")]
    pub dipole_axis: [f64; 3],
    /// Tag face normal in the box frame (any length).
    #[serde(default = "default_z")]
    pub normal: [f64; 3],
}

/// Two tags `spacing_m` apart along the array's x, dipoles parallel along its y, face normal
/// its z (Sec. 5.1: "the tag spacing is fixed, and two tags are deployed in parallel"). The
/// array frame has the box's orientation and its origin at `offset_m` in the box frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TagArray {
    /// The two EPCs: the first at −spacing/2 on x, the second at +spacing/2.
    pub epcs: Vec<String>,
    /// Tag type.
    #[serde(default = "default_kind_single")]
    pub kind: TagKind,
    /// Tag-to-tag spacing, metres.
    #[serde(default = "default_spacing_m")]
    pub spacing_m: f64,
    /// Array centre in the box frame, metres (default: centre of the +z face).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset_m: Option<[f64; 3]>,
    /// The antenna port the orientation is measured against.
    #[serde(default = "default_port")]
    pub relative_to_port: u16,
    /// Orientation sweep; absent = the array keeps the box's static orientation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sweep: Option<Sweep>,
    /// Whether the two tags couple (default true). `false` reads each tag as it would be read
    /// alone at its place, the other removed: the thesis' non-coupling recordings of Sec. 5.5
    /// (Fig. 5.5a), which `tagsight calibrate orien3d` pairs with coupled ones.
    #[serde(default = "default_coupled", skip_serializing_if = "is_true")]
    pub coupled: bool,
}

fn default_coupled() -> bool {
    true
}

fn is_true(b: &bool) -> bool {
    *b
}

fn default_spacing_m() -> f64 {
    0.04
}

fn default_port() -> u16 {
    1
}

/// A raster sweep of the antenna's direction seen from the array: azimuth passes back and
/// forth across `azimuth_deg` at `azimuth_rate_dps`, elevation steps by `elevation_step_deg`
/// after each pass, and the array holds its last orientation once the raster is done.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sweep {
    /// Azimuth range `[from, to]`, degrees, within 0..=180.
    pub azimuth_deg: [f64; 2],
    /// Elevation range `[from, to]`, degrees, within 0..=90.
    pub elevation_deg: [f64; 2],
    /// Elevation step between passes, degrees.
    pub elevation_step_deg: f64,
    /// Azimuth rate, degrees per second.
    pub azimuth_rate_dps: f64,
}

/// A tag outside the region of interest, static or moving along a path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FalsePositiveTag {
    /// EPC, hex.
    pub epc: String,
    /// Tag type.
    #[serde(default = "default_kind_h47")]
    pub kind: TagKind,
    /// Static position, metres (exactly one of this and `path`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position_m: Option<[f64; 3]>,
    /// A path (a person walking, a neighbouring belt).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path: Option<TagPath>,
    /// Dipole axis, world frame (any length, not along `normal`).
    #[serde(default = "default_x")]
    pub dipole_axis: [f64; 3],
    /// Tag face normal, world frame (any length).
    #[serde(default = "default_z")]
    pub normal: [f64; 3],
}

/// A polyline walked at constant speed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TagPath {
    /// Waypoints, metres.
    pub waypoints_m: Vec<[f64; 3]>,
    /// Speed, m/s.
    pub speed_mps: f64,
    /// Closed loop (last waypoint back to the first, forever) instead of stopping at the end.
    #[serde(default)]
    pub looping: bool,
    /// Distance along the path at scene time 0, metres.
    #[serde(default)]
    pub start_distance_m: f64,
}

/// A point scatterer: the reflector W of the thesis' multipath model (Sec. 3.2, Fig. 3.9).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reflector {
    /// Position, metres.
    pub position_m: [f64; 3],
    /// Amplitude reflection factor μ_W, 0..=1.
    pub mu: f64,
    /// Reflection phase shift φ_W, radians.
    pub phi_rad: f64,
}

/// A box in the line of sight (NLOS): a path crossing it is scaled by `mu` and shifted by
/// `phi_rad`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Obstacle {
    /// Centre, metres.
    pub center_m: [f64; 3],
    /// Extent along its local x, y, z, metres.
    pub size_m: [f64; 3],
    /// Turn about world z, degrees.
    #[serde(default)]
    pub yaw_deg: f64,
    /// Amplitude transmission factor, 0..=1.
    pub mu: f64,
    /// Phase shift, radians.
    pub phi_rad: f64,
}

/// The region of interest on the horizontal plane (world x, y; heights ignored): either an
/// axis-aligned rectangle (`center_m` + `size_m`) or a polygon (`polygon_m`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Roi {
    /// Rectangle centre `[x, y]`, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub center_m: Option<[f64; 2]>,
    /// Rectangle size `[x, y]`, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub size_m: Option<[f64; 2]>,
    /// Polygon vertices `[[x, y], ...]`, metres, in order.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub polygon_m: Option<Vec<[f64; 2]>>,
}

/// Image and RF noise. RF scale factors multiply the R420 notes' measured statistics
/// (1.0 = as measured).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Noise {
    /// Image sensor noise, standard deviation in 8-bit grey levels.
    pub image_sigma_dn: f64,
    /// Relative amplitude of the illumination drift (gain = 1 + a·sin(2πt/T)), 0..1.
    pub illumination_amplitude: f64,
    /// Period of the illumination drift, seconds.
    pub illumination_period_s: f64,
    /// Scale of the phase noise.
    pub rf_phase_noise_scale: f64,
    /// Scale of the RSSI noise.
    pub rf_rssi_noise_scale: f64,
    /// Scale of the Doppler noise.
    pub rf_doppler_noise_scale: f64,
    /// Scale of the rate of π jumps.
    pub rf_pi_jump_scale: f64,
}

impl Default for Noise {
    fn default() -> Self {
        Noise {
            image_sigma_dn: 2.0,
            illumination_amplitude: 0.0,
            illumination_period_s: 60.0,
            rf_phase_noise_scale: 1.0,
            rf_rssi_noise_scale: 1.0,
            rf_doppler_noise_scale: 1.0,
            rf_pi_jump_scale: 1.0,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Loading and overrides
// ---------------------------------------------------------------------------------------------

impl Scene {
    /// Parses and validates a scene; `file` names it in errors.
    ///
    /// # Errors
    /// [`SceneError::Parse`] for malformed TOML or an unknown/missing/mistyped key,
    /// [`SceneError::Invalid`] with every problem [`Scene::validate`] finds.
    pub fn from_toml_str(text: &str, file: &str) -> Result<Scene, SceneError> {
        Self::from_toml_str_with_overrides::<&str>(text, file, &[])
    }

    /// Parses a scene, applies `--set key=value` overrides (see [`apply_overrides`]), then
    /// validates.
    ///
    /// # Errors
    /// As [`Scene::from_toml_str`], plus [`SceneError::Override`] for an override that is
    /// malformed, names a missing key, or gives a value of the wrong type.
    pub fn from_toml_str_with_overrides<S: AsRef<str>>(
        text: &str,
        file: &str,
        overrides: &[S],
    ) -> Result<Scene, SceneError> {
        // The text itself first, so that its errors carry line and column.
        let mut scene: Scene = toml::from_str(text).map_err(|e| parse_error(&e, text, file))?;
        if !overrides.is_empty() {
            let table: toml::Table =
                toml::from_str(text).map_err(|e| parse_error(&e, text, file))?;
            let mut doc = toml::Value::Table(table);
            for o in overrides {
                let key = apply_one(&mut doc, o.as_ref(), file)?;
                // Deserialise after each one, so a type error names the override that caused it.
                scene =
                    doc.clone()
                        .try_into()
                        .map_err(|e: toml::de::Error| SceneError::Override {
                            file: file.to_owned(),
                            assignment: o.as_ref().to_owned(),
                            key: key.clone(),
                            message: e.message().trim().to_owned(),
                        })?;
            }
        }
        let problems = scene.validate();
        if problems.is_empty() {
            Ok(scene)
        } else {
            Err(SceneError::Invalid {
                file: file.to_owned(),
                problems,
            })
        }
    }

    /// Reads, parses and validates a scene file.
    ///
    /// # Errors
    /// [`SceneError::Io`] when the file cannot be read, else as [`Scene::from_toml_str`].
    pub fn load(path: impl AsRef<Path>) -> Result<Scene, SceneError> {
        Self::load_with_overrides::<&str>(path, &[])
    }

    /// Reads a scene file, applies overrides, validates.
    ///
    /// # Errors
    /// As [`Scene::load`] and [`Scene::from_toml_str_with_overrides`].
    pub fn load_with_overrides<S: AsRef<str>>(
        path: impl AsRef<Path>,
        overrides: &[S],
    ) -> Result<Scene, SceneError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text =
            crate::bounded_read::read_text_capped(path, MAX_SCENE_BYTES).map_err(|source| {
                SceneError::Io {
                    file: file.clone(),
                    source,
                }
            })?;
        Self::from_toml_str_with_overrides(&text, &file, overrides)
    }

    /// A shipped scene by name (see [`SHIPPED`]).
    ///
    /// # Errors
    /// [`SceneError::UnknownScene`] for a name not shipped.
    pub fn shipped(name: &str) -> Result<Scene, SceneError> {
        Self::shipped_with_overrides::<&str>(name, &[])
    }

    /// A shipped scene with overrides applied.
    ///
    /// # Errors
    /// As [`Scene::shipped`] and [`Scene::from_toml_str_with_overrides`].
    pub fn shipped_with_overrides<S: AsRef<str>>(
        name: &str,
        overrides: &[S],
    ) -> Result<Scene, SceneError> {
        let text = shipped_text(name)?;
        Self::from_toml_str_with_overrides(text, &format!("{name}.toml"), overrides)
    }

    /// The scene as TOML text that [`Scene::from_toml_str`] reads back to an equal scene: what
    /// a session writes as `scene.toml`, so that it says exactly which world it was made in
    /// (overrides and the experiment runner's variants applied).
    ///
    /// # Errors
    /// The serialiser's message (a value TOML cannot hold, such as a non-finite float that
    /// validation would have refused).
    pub fn to_toml_text(&self) -> Result<String, String> {
        toml::to_string(self).map_err(|e| e.to_string())
    }

    /// The UTC instant (ns) of scene time `t_s`.
    pub fn utc_ns_at(&self, t_s: f64) -> i64 {
        // `as` saturates; validated scenes stay far from the limits.
        self.start_utc_ns.saturating_add((t_s * 1e9).round() as i64)
    }

    /// Scene time (s) of the UTC instant `t_utc_ns`.
    pub fn t_s_at(&self, t_utc_ns: i64) -> f64 {
        (i128::from(t_utc_ns) - i128::from(self.start_utc_ns)) as f64 * 1e-9
    }

    /// Nominal frame instants: every 1/fps from scene time 0 while before `duration_s`, UTC ns.
    /// Empty for a scene whose fps or duration is not positive and finite.
    pub fn frame_times_utc_ns(&self) -> Vec<i64> {
        let (fps, dur) = (self.camera.fps, self.duration_s.min(MAX_DURATION_S));
        if !(fps.is_finite() && fps > 0.0 && dur.is_finite() && dur > 0.0) {
            return Vec::new();
        }
        let n = ((dur * fps).ceil() as u64).min(10_000_000);
        (0..n)
            .map(|i| i as f64 / fps)
            .take_while(|t| *t < dur)
            .map(|t| self.utc_ns_at(t))
            .collect()
    }
}

/// The TOML text of a shipped scene.
///
/// # Errors
/// [`SceneError::UnknownScene`] for a name not in [`SHIPPED`].
pub fn shipped_text(name: &str) -> Result<&'static str, SceneError> {
    SHIPPED
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, t)| *t)
        .ok_or_else(|| SceneError::UnknownScene {
            name: name.to_owned(),
            known: SHIPPED
                .iter()
                .map(|(n, _)| *n)
                .collect::<Vec<_>>()
                .join(", "),
        })
}

fn parse_error(e: &toml::de::Error, text: &str, file: &str) -> SceneError {
    let (line_col, table) = match e.span() {
        Some(span) => {
            let start = span.start.min(text.len());
            let before = text.get(..start).unwrap_or("");
            let line = before.matches('\n').count() + 1;
            let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
            // The header enclosing the error: the last one up to the end of its line (a
            // missing-field error points at the table's own header).
            let line_end = text
                .get(start..)
                .and_then(|t| t.find('\n'))
                .map_or(text.len(), |i| start + i);
            let table = text
                .get(..line_end)
                .unwrap_or("")
                .lines()
                .map(str::trim)
                .rfind(|l| l.starts_with('['))
                .map(|l| l.split('#').next().unwrap_or(l).trim().to_owned());
            (Some((line, col)), table)
        }
        None => (None, None),
    };
    SceneError::Parse {
        file: file.to_owned(),
        line_col,
        table,
        message: e.message().trim().to_owned(),
    }
}

/// Sets existing keys of a parsed TOML document by dotted path: each override is
/// `path=value`, the path as in validation messages (`reader.antennas[1].gain_dbi`: array
/// indices 0-based in brackets), the value any TOML value (`0.25`, `true`, `"fcc"`,
/// `[0.0, 0.0, 1.8]`, `{ kind = "solid", rgb = [1, 2, 3] }`). A bare word that is not TOML is
/// taken as a string when the key holds a string (`reader.region=fcc`). An integer given for a
/// key holding a float becomes a float.
///
/// # Errors
/// [`SceneError::Override`] (its `file` is `(document)`) when an override has no `=`, its path is
/// malformed or names a key or index that does not exist (so typos are caught; the message
/// lists the keys that do), or its value is not TOML.
pub fn apply_overrides<S: AsRef<str>>(
    doc: &mut toml::Value,
    overrides: &[S],
) -> Result<(), SceneError> {
    for o in overrides {
        apply_one(doc, o.as_ref(), "(document)")?;
    }
    Ok(())
}

/// One step of an override path.
enum Step<'a> {
    Key(&'a str),
    Index(usize),
}

fn parse_path(path: &str) -> Result<Vec<Step<'_>>, String> {
    let mut steps = Vec::new();
    for seg in path.split('.') {
        let (name, mut rest) = match seg.find('[') {
            Some(i) => (&seg[..i], &seg[i..]),
            None => (seg, ""),
        };
        if name.is_empty() {
            return Err(format!("empty key in path `{path}`"));
        }
        if !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        {
            return Err(format!("`{name}` is not a key (letters, digits, _ and -)"));
        }
        steps.push(Step::Key(name));
        while !rest.is_empty() {
            let close = rest
                .find(']')
                .ok_or_else(|| format!("unclosed `[` in `{seg}`"))?;
            let idx = rest
                .get(1..close)
                .and_then(|s| s.parse::<usize>().ok())
                .ok_or_else(|| format!("`{}` is not an index [N]", &rest[..=close]))?;
            steps.push(Step::Index(idx));
            rest = &rest[close + 1..];
            if !rest.is_empty() && !rest.starts_with('[') {
                return Err(format!("unexpected `{rest}` after an index in `{seg}`"));
            }
        }
    }
    Ok(steps)
}

/// Applies one override; returns the key path it named.
fn apply_one(doc: &mut toml::Value, assignment: &str, file: &str) -> Result<String, SceneError> {
    let err = |key: &str, message: String| SceneError::Override {
        file: file.to_owned(),
        assignment: assignment.to_owned(),
        key: key.to_owned(),
        message,
    };
    let (key, rhs) = assignment
        .split_once('=')
        .map(|(k, v)| (k.trim(), v.trim()))
        .ok_or_else(|| err("", "expected key=value".to_owned()))?;
    let steps = parse_path(key).map_err(|m| err(key, m))?;
    let mut cur = doc;
    let mut walked = String::new();
    for step in &steps {
        let here = if walked.is_empty() {
            "the scene's top level".to_owned()
        } else {
            format!("`{walked}`")
        };
        cur = match step {
            Step::Key(k) => {
                let table = match cur {
                    toml::Value::Table(t) => t,
                    _ => return Err(err(key, format!("{here} is not a table, has no key `{k}`"))),
                };
                if !table.contains_key(*k) {
                    let known: Vec<&str> = table.keys().map(String::as_str).collect();
                    return Err(err(
                        key,
                        format!(
                            "no key `{k}` in {here} (it has: {}); --set only changes keys the \
                             scene file has",
                            known.join(", ")
                        ),
                    ));
                }
                if !walked.is_empty() {
                    walked.push('.');
                }
                walked.push_str(k);
                match table.get_mut(*k) {
                    Some(v) => v,
                    None => return Err(err(key, format!("no key `{k}` in {here}"))),
                }
            }
            Step::Index(i) => {
                let arr = match cur {
                    toml::Value::Array(a) => a,
                    _ => return Err(err(key, format!("{here} is not an array, has no [{i}]"))),
                };
                let len = arr.len();
                walked.push_str(&format!("[{i}]"));
                match arr.get_mut(*i) {
                    Some(v) => v,
                    None => {
                        return Err(err(
                            key,
                            format!("{here} has {len} element(s), no [{i}] (indices are 0-based)"),
                        ))
                    }
                }
            }
        };
    }
    let mut new = match toml::from_str::<toml::Table>(&format!("v = {rhs}")) {
        Ok(t) if t.len() == 1 => match t.into_iter().next() {
            Some((_, v)) => v,
            None => return Err(err(key, "empty value".to_owned())),
        },
        _ if matches!(cur, toml::Value::String(_)) && !rhs.contains(['\n', '"', '\'']) => {
            toml::Value::String(rhs.to_owned())
        }
        _ => {
            return Err(err(
                key,
                format!("`{rhs}` is not a TOML value (strings need quotes)"),
            ))
        }
    };
    if let (toml::Value::Float(_), toml::Value::Integer(i)) = (&*cur, &new) {
        new = toml::Value::Float(*i as f64);
    }
    *cur = new;
    Ok(key.to_owned())
}

// ---------------------------------------------------------------------------------------------
// Validation
// ---------------------------------------------------------------------------------------------

/// A number for a message: plain when moderate, scientific when huge or tiny.
fn num(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-4..1e6).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// Collects problems.
#[derive(Default)]
struct Check {
    problems: Vec<Problem>,
    /// Normalised EPC -> the key where it was first seen.
    epcs: BTreeMap<String, String>,
}

impl Check {
    fn push(&mut self, key: impl Into<String>, message: impl Into<String>) {
        self.problems.push(Problem {
            key: key.into(),
            message: message.into(),
        });
    }

    /// `lo <= v <= hi`, and finite.
    fn range(&mut self, key: &str, v: f64, lo: f64, hi: f64) -> bool {
        let ok = v.is_finite() && v >= lo && v <= hi;
        if !ok {
            self.push(key, format!("must be in {lo}..={hi}, got {}", num(v)));
        }
        ok
    }

    /// `0 < v <= hi`, and finite.
    fn positive(&mut self, key: &str, v: f64, hi: f64) -> bool {
        let ok = v.is_finite() && v > 0.0 && v <= hi;
        if !ok {
            self.push(key, format!("must be > 0 and <= {hi}, got {}", num(v)));
        }
        ok
    }

    fn finite(&mut self, key: &str, v: f64) -> bool {
        let ok = v.is_finite();
        if !ok {
            self.push(key, format!("must be a finite number, got {}", num(v)));
        }
        ok
    }

    /// A point: finite coordinates within ±MAX_COORD_M.
    fn point<const N: usize>(&mut self, key: &str, p: &[f64; N]) -> bool {
        let ok = p.iter().all(|c| c.is_finite() && c.abs() <= MAX_COORD_M);
        if !ok {
            self.push(
                key,
                format!(
                    "coordinates must be finite and within ±{MAX_COORD_M} m, got [{}]",
                    p.iter().map(|c| num(*c)).collect::<Vec<_>>().join(", ")
                ),
            );
        }
        ok
    }

    /// A direction: finite, not zero.
    fn direction(&mut self, key: &str, d: &[f64; 3]) -> bool {
        let ok = d.iter().all(|c| c.is_finite() && c.abs() <= 1e6)
            && d.iter().map(|c| c * c).sum::<f64>() > 1e-18;
        if !ok {
            self.push(
                key,
                format!(
                    "must be a finite, non-zero vector, got [{}]",
                    d.iter().map(|c| num(*c)).collect::<Vec<_>>().join(", ")
                ),
            );
        }
        ok
    }

    /// Two directions that are not parallel (both already checked non-zero).
    fn not_parallel(&mut self, key: &str, a: &[f64; 3], b: &[f64; 3], what: &str) {
        let (a, b) = (v3(*a).normalize(), v3(*b).normalize());
        if a.cross(&b).norm() < 1e-6 {
            self.push(key, format!("must not be parallel to {what}"));
        }
    }

    fn texture(&mut self, key: &str, t: &Texture) {
        match t {
            Texture::Solid { .. } => {}
            Texture::Pattern { contrast, .. } => {
                self.range(&format!("{key}.contrast"), *contrast, 0.0, 1.0);
            }
            Texture::Checkerboard {
                cols,
                rows,
                square_m,
            } => {
                if !(2..=100).contains(cols) {
                    self.push(
                        format!("{key}.cols"),
                        format!("must be in 2..=100, got {cols}"),
                    );
                }
                if !(2..=100).contains(rows) {
                    self.push(
                        format!("{key}.rows"),
                        format!("must be in 2..=100, got {rows}"),
                    );
                }
                self.positive(&format!("{key}.square_m"), *square_m, 1.0);
            }
        }
    }

    /// An EPC: hex, whole 16-bit words (4..=124 hex digits), not used before.
    fn epc(&mut self, key: &str, epc: &str) {
        let ok = (4..=124).contains(&epc.len())
            && epc.len().is_multiple_of(4)
            && epc.chars().all(|c| c.is_ascii_hexdigit());
        if !ok {
            self.push(
                key,
                format!(
                    "must be hex digits, whole 16-bit words (4..=124 digits, a multiple of 4), \
                     got {epc:?}"
                ),
            );
            return;
        }
        let norm = epc.to_ascii_lowercase();
        if let Some(first) = self.epcs.get(&norm) {
            let msg = format!("duplicate EPC {norm}, first used at {first}");
            self.push(key, msg);
        } else {
            self.epcs.insert(norm, key.to_owned());
        }
    }
}

impl Scene {
    /// Every problem of the scene, each with its dotted key path and what is allowed; empty
    /// when the scene is valid. Never panics, whatever the values.
    pub fn validate(&self) -> Vec<Problem> {
        let mut c = Check::default();
        if self.name.trim().is_empty() {
            c.push("name", "must not be empty");
        }
        c.positive("duration_s", self.duration_s, MAX_DURATION_S);
        if self.start_utc_ns < 0 {
            c.push(
                "start_utc_ns",
                format!("must be >= 0, got {}", self.start_utc_ns),
            );
        }
        self.validate_reader(&mut c);
        self.validate_camera(&mut c);
        self.validate_world(&mut c);
        self.validate_objects(&mut c);
        self.validate_false_positives(&mut c);
        for (i, r) in self.reflectors.iter().enumerate() {
            let k = format!("reflectors[{i}]");
            c.point(&format!("{k}.position_m"), &r.position_m);
            c.range(&format!("{k}.mu"), r.mu, 0.0, 1.0);
            c.finite(&format!("{k}.phi_rad"), r.phi_rad);
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            let k = format!("obstacles[{i}]");
            c.point(&format!("{k}.center_m"), &o.center_m);
            for (a, s) in o.size_m.iter().enumerate() {
                c.positive(&format!("{k}.size_m[{a}]"), *s, 100.0);
            }
            c.finite(&format!("{k}.yaw_deg"), o.yaw_deg);
            c.range(&format!("{k}.mu"), o.mu, 0.0, 1.0);
            c.finite(&format!("{k}.phi_rad"), o.phi_rad);
        }
        if let Some(cl) = &self.clutter {
            if cl.scatterers > MAX_CLUTTER_SCATTERERS {
                c.push(
                    "clutter.scatterers",
                    format!("must be <= {MAX_CLUTTER_SCATTERERS}, got {}", cl.scatterers),
                );
            }
            c.range("clutter.mu_max", cl.mu_max, 0.0, 1.0);
            c.range("clutter.keep_out_m", cl.keep_out_m, 0.0, 10.0);
            let lo = c.point("clutter.room_min_m", &cl.room_min_m);
            let hi = c.point("clutter.room_max_m", &cl.room_max_m);
            if lo && hi && (0..3).any(|a| cl.room_min_m[a] >= cl.room_max_m[a]) {
                c.push(
                    "clutter.room_max_m",
                    "must be greater than room_min_m on every axis",
                );
            }
        }
        if let Some(roi) = &self.roi {
            validate_roi(roi, &mut c);
        }
        let n = &self.noise;
        c.range("noise.image_sigma_dn", n.image_sigma_dn, 0.0, 255.0);
        c.range(
            "noise.illumination_amplitude",
            n.illumination_amplitude,
            0.0,
            0.99,
        );
        c.positive("noise.illumination_period_s", n.illumination_period_s, 1e6);
        for (k, v) in [
            ("noise.rf_phase_noise_scale", n.rf_phase_noise_scale),
            ("noise.rf_rssi_noise_scale", n.rf_rssi_noise_scale),
            ("noise.rf_doppler_noise_scale", n.rf_doppler_noise_scale),
            ("noise.rf_pi_jump_scale", n.rf_pi_jump_scale),
        ] {
            c.range(k, v, 0.0, 100.0);
        }
        if c.problems.is_empty() {
            // Only a scene that is otherwise sound can be placed and looked at.
            self.validate_view(&mut c);
        }
        c.problems
    }

    fn validate_reader(&self, c: &mut Check) {
        let r = &self.reader;
        match (r.region, r.fixed_frequency_hz) {
            (Region::Fixed, None) => c.push(
                "reader.fixed_frequency_hz",
                "required when reader.region = \"fixed\"",
            ),
            (Region::Fixed, Some(f)) => {
                c.range("reader.fixed_frequency_hz", f, 840e6, 960e6);
            }
            (_, Some(_)) => c.push(
                "reader.fixed_frequency_hz",
                "only allowed when reader.region = \"fixed\"",
            ),
            (_, None) => {}
        }
        if !R420_MODE_IDS.contains(&r.mode_id) {
            c.push(
                "reader.mode_id",
                format!(
                    "must be an R420 mode identifier ({}), got {}",
                    R420_MODE_IDS
                        .iter()
                        .map(u32::to_string)
                        .collect::<Vec<_>>()
                        .join(", "),
                    r.mode_id
                ),
            );
        }
        c.range("reader.hop_offset_s", r.hop_offset_s, 0.0, 1e6);
        c.range("reader.tx_power_dbm", r.tx_power_dbm, 10.0, 32.5);
        if r.session > 3 {
            c.push(
                "reader.session",
                format!("must be in 0..=3, got {}", r.session),
            );
        }
        if r.antennas.is_empty() || r.antennas.len() > 4 {
            c.push(
                "reader.antennas",
                format!("an R420 has 1..=4 antennas, got {}", r.antennas.len()),
            );
        }
        let mut ports = BTreeSet::new();
        for (i, a) in r.antennas.iter().enumerate() {
            let k = format!("reader.antennas[{i}]");
            if !(1..=4).contains(&a.port) {
                c.push(
                    format!("{k}.port"),
                    format!("must be in 1..=4, got {}", a.port),
                );
            } else if !ports.insert(a.port) {
                c.push(format!("{k}.port"), format!("duplicate port {}", a.port));
            }
            c.point(&format!("{k}.position_m"), &a.position_m);
            c.direction(&format!("{k}.boresight"), &a.boresight);
            c.range(&format!("{k}.gain_dbi"), a.gain_dbi, 0.0, 15.0);
            c.range(&format!("{k}.tau_ns"), a.tau_ns, 0.0, 200.0);
            c.range(&format!("{k}.c_rad"), a.c_rad, -100.0, 100.0);
        }
    }

    fn validate_camera(&self, c: &mut Check) {
        let cam = &self.camera;
        let k = &cam.intrinsics;
        c.positive("camera.intrinsics.fx", k.fx, 1e5);
        c.positive("camera.intrinsics.fy", k.fy, 1e5);
        c.range("camera.intrinsics.cx", k.cx, 0.0, f64::from(cam.width));
        c.range("camera.intrinsics.cy", k.cy, 0.0, f64::from(cam.height));
        for (i, d) in k.distortion.iter().enumerate() {
            c.range(
                &format!("camera.intrinsics.distortion[{i}]"),
                *d,
                -10.0,
                10.0,
            );
        }
        for (key, v) in [("camera.width", cam.width), ("camera.height", cam.height)] {
            if !(1..=8192).contains(&v) {
                c.push(key, format!("must be in 1..=8192, got {v}"));
            }
        }
        c.positive("camera.fps", cam.fps, 240.0);
        validate_pose(&cam.pose, "camera.pose", c);
    }

    fn validate_world(&self, c: &mut Check) {
        let w = &self.world;
        if w.belt.is_some() && w.cart.is_some() {
            c.push("world", "give at most one of world.belt and world.cart");
        }
        if let Some(b) = &w.belt {
            c.point("world.belt.origin_m", &b.origin_m);
            if c.direction("world.belt.direction", &b.direction) {
                c.not_parallel(
                    "world.belt.direction",
                    &b.direction,
                    &[0.0, 0.0, 1.0],
                    "world up (a belt is not a lift)",
                );
            }
            c.range("world.belt.speed_mps", b.speed_mps, 0.0, 10.0);
            c.positive("world.belt.width_m", b.width_m, 100.0);
            c.positive("world.belt.length_m", b.length_m, 1000.0);
            c.texture("world.belt.texture", &b.texture);
        }
        if let Some(cart) = &w.cart {
            if cart.path_m.len() < 2 {
                c.push(
                    "world.cart.path_m",
                    format!("needs at least 2 waypoints, got {}", cart.path_m.len()),
                );
            }
            let mut ok = true;
            for (i, p) in cart.path_m.iter().enumerate() {
                ok &= c.point(&format!("world.cart.path_m[{i}]"), p);
            }
            if ok {
                for (i, pair) in cart.path_m.windows(2).enumerate() {
                    let d = v3(pair[1]) - v3(pair[0]);
                    if d.xy().norm() < 1e-6 {
                        c.push(
                            format!("world.cart.path_m[{}]", i + 1),
                            "each segment must move the cart horizontally (it rolls on the floor)",
                        );
                    }
                }
            }
            match (cart.speed_mps, cart.min_speed_mps, cart.max_speed_mps) {
                (Some(v), None, None) => {
                    c.positive("world.cart.speed_mps", v, 5.0);
                }
                (None, Some(lo), Some(hi)) => {
                    let a = c.positive("world.cart.min_speed_mps", lo, 5.0);
                    let b = c.positive("world.cart.max_speed_mps", hi, 5.0);
                    if a && b && lo > hi {
                        c.push(
                            "world.cart.min_speed_mps",
                            format!("must be <= max_speed_mps ({hi}), got {lo}"),
                        );
                    }
                }
                _ => c.push(
                    "world.cart",
                    "give either speed_mps or both min_speed_mps and max_speed_mps",
                ),
            }
            c.positive("world.cart.speed_period_s", cart.speed_period_s, 1e6);
        }
        for (i, wall) in w.walls.iter().enumerate() {
            let k = format!("world.walls[{i}]");
            c.point(&format!("{k}.center_m"), &wall.center_m);
            let n = c.direction(&format!("{k}.normal"), &wall.normal);
            if c.direction(&format!("{k}.up"), &wall.up) && n {
                c.not_parallel(&format!("{k}.up"), &wall.up, &wall.normal, "normal");
            }
            for (a, s) in wall.size_m.iter().enumerate() {
                c.positive(&format!("{k}.size_m[{a}]"), *s, 1000.0);
            }
            c.texture(&format!("{k}.texture"), &wall.texture);
            match (wall.mu, wall.phi_rad) {
                (Some(mu), Some(phi)) => {
                    c.range(&format!("{k}.mu"), mu, 0.0, 1.0);
                    c.finite(&format!("{k}.phi_rad"), phi);
                }
                (None, None) => {}
                _ => c.push(k, "give both mu and phi_rad, or neither"),
            }
        }
        let mut ids = BTreeSet::new();
        for (i, b) in w.boards.iter().enumerate() {
            let k = format!("world.boards[{i}]");
            if !ids.insert(b.id) {
                c.push(format!("{k}.id"), format!("duplicate board id {}", b.id));
            }
            c.point(&format!("{k}.center_m"), &b.center_m);
            let n = c.direction(&format!("{k}.normal"), &b.normal);
            if c.direction(&format!("{k}.up"), &b.up) && n {
                c.not_parallel(&format!("{k}.up"), &b.up, &b.normal, "normal");
            }
            let cols_ok = (2..=100).contains(&b.cols);
            let rows_ok = (2..=100).contains(&b.rows);
            if !cols_ok {
                c.push(
                    format!("{k}.cols"),
                    format!("must be in 2..=100, got {}", b.cols),
                );
            }
            if !rows_ok {
                c.push(
                    format!("{k}.rows"),
                    format!("must be in 2..=100, got {}", b.rows),
                );
            }
            c.positive(&format!("{k}.square_m"), b.square_m, 1.0);
            for (j, t) in b.tags.iter().enumerate() {
                let tk = format!("{k}.tags[{j}]");
                c.epc(&format!("{tk}.epc"), &t.epc);
                let [ci, cj] = t.corner;
                if cols_ok && rows_ok && (ci + 1 >= b.cols || cj + 1 >= b.rows) {
                    c.push(
                        format!("{tk}.corner"),
                        format!(
                            "inner corners are [0..={}, 0..={}] on a {}x{} board, got {:?}",
                            b.cols - 2,
                            b.rows - 2,
                            b.cols,
                            b.rows,
                            t.corner
                        ),
                    );
                }
                c.range(&format!("{tk}.depth_m"), t.depth_m, 0.0, 0.1);
                if c.direction(&format!("{tk}.dipole_axis"), &t.dipole_axis) {
                    c.not_parallel(
                        &format!("{tk}.dipole_axis"),
                        &t.dipole_axis,
                        &[0.0, 0.0, 1.0],
                        "the board normal (local z)",
                    );
                }
            }
        }
    }

    fn validate_objects(&self, c: &mut Check) {
        let mut ids = BTreeSet::new();
        let ports: BTreeSet<u16> = self.reader.antennas.iter().map(|a| a.port).collect();
        for (i, o) in self.objects.iter().enumerate() {
            let k = format!("objects[{i}]");
            if !ids.insert(o.id) {
                c.push(format!("{k}.id"), format!("duplicate object id {}", o.id));
            }
            let mut size_ok = true;
            for (a, s) in o.size_m.iter().enumerate() {
                size_ok &= c.positive(&format!("{k}.size_m[{a}]"), *s, 10.0);
            }
            c.texture(&format!("{k}.texture"), &o.texture);
            if let Some(t) = &o.top_texture {
                c.texture(&format!("{k}.top_texture"), t);
            }
            c.finite(&format!("{k}.yaw_deg"), o.yaw_deg);
            let swept = o.array.as_ref().is_some_and(|a| a.sweep.is_some());
            match (&o.position_m, &o.belt, &o.track) {
                (Some(p), None, None) => {
                    c.point(&format!("{k}.position_m"), p);
                }
                (None, None, Some(tp)) => {
                    c.point(&format!("{k}.track.centre_m"), &tp.centre_m);
                    c.positive(&format!("{k}.track.radius_m"), tp.radius_m, 100.0);
                    c.range(&format!("{k}.track.speed_mps"), tp.speed_mps, 0.0, 10.0);
                    c.finite(&format!("{k}.track.start_deg"), tp.start_deg);
                    if swept {
                        c.push(
                            format!("{k}.track"),
                            "an object with a swept array is placed by position_m, not on a track",
                        );
                    }
                }
                (None, Some(bp), None) => {
                    c.finite(&format!("{k}.belt.spawn_s"), bp.spawn_s);
                    if swept {
                        c.push(
                            format!("{k}.belt"),
                            "an object with a swept array is placed by position_m, not on the belt",
                        );
                    }
                    match &self.world.belt {
                        None => c.push(format!("{k}.belt"), "the world has no belt"),
                        Some(b) => {
                            let half = b.width_m / 2.0;
                            let reach =
                                bp.lane_m.abs() + if size_ok { o.size_m[1] / 2.0 } else { 0.0 };
                            if !(bp.lane_m.is_finite() && reach <= half) {
                                c.push(
                                    format!("{k}.belt.lane_m"),
                                    format!(
                                        "the box must stay on the belt: |lane_m| + size_m[1]/2 \
                                         <= width_m/2 = {half}, got lane_m = {}",
                                        bp.lane_m
                                    ),
                                );
                            }
                        }
                    }
                }
                _ => c.push(k.clone(), "give exactly one of position_m, belt and track"),
            }
            for (j, t) in o.tags.iter().enumerate() {
                let tk = format!("{k}.tags[{j}]");
                c.epc(&format!("{tk}.epc"), &t.epc);
                c.point(&format!("{tk}.offset_m"), &t.offset_m);
                let a = c.direction(&format!("{tk}.dipole_axis"), &t.dipole_axis);
                if c.direction(&format!("{tk}.normal"), &t.normal) && a {
                    c.not_parallel(
                        &format!("{tk}.dipole_axis"),
                        &t.dipole_axis,
                        &t.normal,
                        "normal",
                    );
                }
            }
            if let Some(arr) = &o.array {
                let ak = format!("{k}.array");
                if arr.epcs.len() == 2 {
                    for (j, e) in arr.epcs.iter().enumerate() {
                        c.epc(&format!("{ak}.epcs[{j}]"), e);
                    }
                } else {
                    c.push(
                        format!("{ak}.epcs"),
                        format!(
                            "a two-tag array needs exactly 2 EPCs, got {}",
                            arr.epcs.len()
                        ),
                    );
                }
                c.positive(&format!("{ak}.spacing_m"), arr.spacing_m, 0.5);
                if let Some(off) = &arr.offset_m {
                    c.point(&format!("{ak}.offset_m"), off);
                }
                if !ports.contains(&arr.relative_to_port) {
                    c.push(
                        format!("{ak}.relative_to_port"),
                        format!("no antenna on port {}", arr.relative_to_port),
                    );
                }
                if let Some(s) = &arr.sweep {
                    let sk = format!("{ak}.sweep");
                    let a0 = c.range(
                        &format!("{sk}.azimuth_deg[0]"),
                        s.azimuth_deg[0],
                        0.0,
                        180.0,
                    );
                    let a1 = c.range(
                        &format!("{sk}.azimuth_deg[1]"),
                        s.azimuth_deg[1],
                        0.0,
                        180.0,
                    );
                    let e0 = c.range(
                        &format!("{sk}.elevation_deg[0]"),
                        s.elevation_deg[0],
                        0.0,
                        90.0,
                    );
                    let e1 = c.range(
                        &format!("{sk}.elevation_deg[1]"),
                        s.elevation_deg[1],
                        0.0,
                        90.0,
                    );
                    let moving_el = s.elevation_deg[0] != s.elevation_deg[1];
                    if moving_el {
                        c.positive(
                            &format!("{sk}.elevation_step_deg"),
                            s.elevation_step_deg,
                            90.0,
                        );
                    }
                    if a0 && a1 && e0 && e1 && moving_el && s.azimuth_deg[0] == s.azimuth_deg[1] {
                        c.push(
                            format!("{sk}.azimuth_deg"),
                            "an elevation raster needs an azimuth range to sweep",
                        );
                    }
                    c.positive(
                        &format!("{sk}.azimuth_rate_dps"),
                        s.azimuth_rate_dps,
                        3600.0,
                    );
                    if o.yaw_deg != 0.0 {
                        c.push(
                            format!("{k}.yaw_deg"),
                            "must be 0 with a swept array (the sweep sets the orientation)",
                        );
                    }
                }
            }
        }
    }

    fn validate_false_positives(&self, c: &mut Check) {
        let roi = self.roi.as_ref().map(Roi::polygon);
        for (i, f) in self.false_positive_tags.iter().enumerate() {
            let k = format!("false_positive_tags[{i}]");
            c.epc(&format!("{k}.epc"), &f.epc);
            let a = c.direction(&format!("{k}.dipole_axis"), &f.dipole_axis);
            if c.direction(&format!("{k}.normal"), &f.normal) && a {
                c.not_parallel(
                    &format!("{k}.dipole_axis"),
                    &f.dipole_axis,
                    &f.normal,
                    "normal",
                );
            }
            match (&f.position_m, &f.path) {
                (Some(p), None) => {
                    if c.point(&format!("{k}.position_m"), p) {
                        if let Some(poly) = &roi {
                            if point_in_polygon(poly, [p[0], p[1]]) {
                                c.push(
                                    format!("{k}.position_m"),
                                    "a false-positive tag must be outside the roi",
                                );
                            }
                        }
                    }
                }
                (None, Some(path)) => {
                    let pk = format!("{k}.path");
                    let mut ok = path.waypoints_m.len() >= 2;
                    if !ok {
                        c.push(
                            format!("{pk}.waypoints_m"),
                            format!("needs at least 2 waypoints, got {}", path.waypoints_m.len()),
                        );
                    }
                    for (j, p) in path.waypoints_m.iter().enumerate() {
                        ok &= c.point(&format!("{pk}.waypoints_m[{j}]"), p);
                    }
                    c.range(&format!("{pk}.speed_mps"), path.speed_mps, 0.0, 10.0);
                    c.range(
                        &format!("{pk}.start_distance_m"),
                        path.start_distance_m,
                        0.0,
                        1e6,
                    );
                    if let (true, Some(poly)) = (ok, &roi) {
                        let pts: Vec<[f64; 2]> =
                            path.waypoints_m.iter().map(|p| [p[0], p[1]]).collect();
                        if polyline_touches_polygon(&pts, path.looping, poly) {
                            c.push(
                                format!("{pk}.waypoints_m"),
                                "the path enters the roi; a false-positive tag must stay outside",
                            );
                        }
                    }
                }
                _ => c.push(k.clone(), "give exactly one of position_m and path"),
            }
        }
    }

    /// The camera must see something of the scene at t = 0.
    fn validate_view(&self, c: &mut Check) {
        let snap = self.state_at(0.0).world_snapshot(self);
        let cam = &snap.camera;
        let sees = |p: Point3<f64>| cam.project(&p).is_some_and(|q| cam.in_image(&q));
        let quad_seen = snap.quads.iter().any(|q| {
            let (hx, hy) = (q.size.x / 2.0, q.size.y / 2.0);
            [(0.0, 0.0), (-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
                .iter()
                .any(|(x, y)| sees(q.pose * Point3::new(*x, *y, 0.0)))
        });
        let cuboid_seen = snap
            .cuboids
            .iter()
            .any(|b| sees(b.pose * Point3::origin()) || cuboid_corners(b).into_iter().any(sees));
        let roi_seen = match &self.roi {
            None => true,
            Some(roi) => {
                let z = self.world.belt.as_ref().map_or(0.0, |b| b.origin_m[2]);
                roi.polygon()
                    .iter()
                    .any(|p| sees(Point3::new(p[0], p[1], z)))
                    || sees(Point3::new(roi.centroid()[0], roi.centroid()[1], z))
            }
        };
        if !(quad_seen || cuboid_seen) {
            c.push(
                "camera.pose",
                "the camera looks at nothing: no belt, wall, board or object is in its image at t = 0",
            );
        } else if !roi_seen {
            c.push(
                "camera.pose",
                "the roi is not in the camera's image at t = 0",
            );
        }
    }
}

fn validate_pose(p: &PoseSpec, key: &str, c: &mut Check) {
    let a = c.point(&format!("{key}.position_m"), &p.position_m);
    let b = c.point(&format!("{key}.look_at_m"), &p.look_at_m);
    let u = c.direction(&format!("{key}.up"), &p.up);
    if a && b {
        let axis = v3(p.look_at_m) - v3(p.position_m);
        if axis.norm() < 1e-6 {
            c.push(
                format!("{key}.look_at_m"),
                "must differ from position_m (the camera would look at nothing)",
            );
        } else if u {
            c.not_parallel(
                &format!("{key}.up"),
                &p.up,
                &[axis.x, axis.y, axis.z],
                "the optical axis (look_at_m - position_m)",
            );
        }
    }
}

fn validate_roi(roi: &Roi, c: &mut Check) {
    match (&roi.center_m, &roi.size_m, &roi.polygon_m) {
        (Some(ctr), Some(size), None) => {
            c.point("roi.center_m", ctr);
            c.positive("roi.size_m[0]", size[0], 1000.0);
            c.positive("roi.size_m[1]", size[1], 1000.0);
        }
        (None, None, Some(poly)) => {
            if poly.len() < 3 {
                c.push(
                    "roi.polygon_m",
                    format!("needs at least 3 vertices, got {}", poly.len()),
                );
                return;
            }
            let mut ok = true;
            for (i, p) in poly.iter().enumerate() {
                ok &= c.point(&format!("roi.polygon_m[{i}]"), p);
            }
            if ok && polygon_area(poly).abs() < 1e-6 {
                c.push("roi.polygon_m", "must enclose an area");
            }
        }
        _ => c.push(
            "roi",
            "give either center_m and size_m (a rectangle) or polygon_m",
        ),
    }
}

// ---------------------------------------------------------------------------------------------
// Geometry helpers
// ---------------------------------------------------------------------------------------------

fn v3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

fn p3(a: [f64; 3]) -> Point3<f64> {
    Point3::new(a[0], a[1], a[2])
}

/// A rotation from its three (orthonormal) column axes.
fn rotation_from_axes(x: Vector3<f64>, y: Vector3<f64>, z: Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(
        &[x, y, z],
    )))
}

/// Camera-to-parent pose of a camera at `eye` looking at `target`, OpenCV axes (x right,
/// y down, z forward), `up` up in the image.
pub fn look_at_pose(eye: [f64; 3], target: [f64; 3], up: [f64; 3]) -> Isometry3<f64> {
    let z = (v3(target) - v3(eye)).normalize();
    let x = z.cross(&v3(up)).normalize();
    let y = z.cross(&x);
    Isometry3::from_parts(Translation3::from(v3(eye)), rotation_from_axes(x, y, z))
}

/// Local-to-world pose of a flat rectangle centred at `center` facing `normal` (local z), its
/// local y along `up` made orthogonal to the normal.
fn surface_pose(center: [f64; 3], normal: [f64; 3], up: [f64; 3]) -> Isometry3<f64> {
    let z = v3(normal).normalize();
    let u = v3(up);
    let y = (u - z * u.dot(&z)).normalize();
    let x = y.cross(&z);
    Isometry3::from_parts(Translation3::from(v3(center)), rotation_from_axes(x, y, z))
}

/// The 8 corners of a cuboid, world frame.
pub fn cuboid_corners(c: &Cuboid) -> [Point3<f64>; 8] {
    let h = c.size / 2.0;
    let mut out = [Point3::origin(); 8];
    for (i, o) in out.iter_mut().enumerate() {
        let sx = if i & 1 == 0 { -h.x } else { h.x };
        let sy = if i & 2 == 0 { -h.y } else { h.y };
        let sz = if i & 4 == 0 { -h.z } else { h.z };
        *o = c.pose * Point3::new(sx, sy, sz);
    }
    out
}

fn polygon_area(poly: &[[f64; 2]]) -> f64 {
    let n = poly.len();
    (0..n)
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum::<f64>()
        / 2.0
}

/// Even-odd rule; points on an edge may fall either way.
fn point_in_polygon(poly: &[[f64; 2]], p: [f64; 2]) -> bool {
    let n = poly.len();
    let mut inside = false;
    let mut j = n.wrapping_sub(1);
    for i in 0..n {
        let (a, b) = (poly[i], poly[j % n]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
            if p[0] < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

fn segments_intersect(p1: [f64; 2], p2: [f64; 2], q1: [f64; 2], q2: [f64; 2]) -> bool {
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let d1 = cross(q1, q2, p1);
    let d2 = cross(q1, q2, p2);
    let d3 = cross(p1, p2, q1);
    let d4 = cross(p1, p2, q2);
    (d1 * d2 <= 0.0) && (d3 * d4 <= 0.0)
}

fn polyline_touches_polygon(pts: &[[f64; 2]], closed: bool, poly: &[[f64; 2]]) -> bool {
    if pts.iter().any(|p| point_in_polygon(poly, *p)) {
        return true;
    }
    let n = pts.len();
    let segs = if closed && n > 2 {
        n
    } else {
        n.saturating_sub(1)
    };
    (0..segs).any(|i| {
        let (a, b) = (pts[i], pts[(i + 1) % n]);
        (0..poly.len()).any(|j| segments_intersect(a, b, poly[j], poly[(j + 1) % poly.len()]))
    })
}

impl Roi {
    /// The region as a polygon (a rectangle's four corners, counter-clockwise).
    pub fn polygon(&self) -> Vec<[f64; 2]> {
        match (&self.center_m, &self.size_m, &self.polygon_m) {
            (_, _, Some(p)) => p.clone(),
            (Some(c), Some(s), None) => {
                let (hx, hy) = (s[0] / 2.0, s[1] / 2.0);
                vec![
                    [c[0] - hx, c[1] - hy],
                    [c[0] + hx, c[1] - hy],
                    [c[0] + hx, c[1] + hy],
                    [c[0] - hx, c[1] + hy],
                ]
            }
            _ => Vec::new(),
        }
    }

    /// Whether a world point lies inside the region (its height ignored).
    pub fn contains(&self, p: &Point3<f64>) -> bool {
        let poly = self.polygon();
        poly.len() >= 3 && point_in_polygon(&poly, [p.x, p.y])
    }

    /// The mean of the region's vertices.
    pub fn centroid(&self) -> [f64; 2] {
        let poly = self.polygon();
        let n = poly.len().max(1) as f64;
        let (x, y) = poly
            .iter()
            .fold((0.0, 0.0), |(x, y), p| (x + p[0], y + p[1]));
        [x / n, y / n]
    }
}

/// A polyline with arc-length lookup.
struct Polyline {
    /// Segments: start, unit direction, length.
    segs: Vec<(Vector3<f64>, Vector3<f64>, f64)>,
    total: f64,
    closed: bool,
    first: Vector3<f64>,
}

impl Polyline {
    fn new(pts: &[[f64; 3]], closed: bool) -> Polyline {
        let n = pts.len();
        let count = if closed && n > 2 {
            n
        } else {
            n.saturating_sub(1)
        };
        let segs: Vec<_> = (0..count)
            .map(|i| {
                let a = v3(pts[i]);
                let d = v3(pts[(i + 1) % n]) - a;
                let len = d.norm();
                let dir = if len > 0.0 { d / len } else { Vector3::zeros() };
                (a, dir, len)
            })
            .collect();
        Polyline {
            total: segs.iter().map(|s| s.2).sum(),
            segs,
            closed,
            first: pts.first().map_or_else(Vector3::zeros, |p| v3(*p)),
        }
    }

    /// Position and unit tangent at arc length `s`, and whether the path is still going
    /// (false when an open path is at its end, or before its start).
    fn at(&self, s: f64) -> (Vector3<f64>, Vector3<f64>, bool) {
        if !(self.total > 0.0 && s.is_finite()) {
            return (self.first, Vector3::zeros(), false);
        }
        let (s, going) = if self.closed {
            (s.rem_euclid(self.total), true)
        } else if s < 0.0 {
            (0.0, false)
        } else if s >= self.total {
            (self.total, false)
        } else {
            (s, true)
        };
        let mut left = s;
        for (a, dir, len) in &self.segs {
            if left <= *len {
                return (a + dir * left, *dir, going);
            }
            left -= len;
        }
        match self.segs.last() {
            Some((a, dir, len)) => (a + dir * *len, *dir, going),
            None => (self.first, Vector3::zeros(), false),
        }
    }
}

fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

// ---------------------------------------------------------------------------------------------
// Motion
// ---------------------------------------------------------------------------------------------

/// A reader antenna at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct AntennaState {
    /// Reader port.
    pub port: u16,
    /// Radome centre, world frame, metres.
    pub position_m: Point3<f64>,
    /// Unit boresight, world frame.
    pub boresight: Vector3<f64>,
    /// Velocity, m/s (non-zero on a moving cart).
    pub velocity_mps: Vector3<f64>,
}

/// An object at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectState {
    /// Object id.
    pub id: u32,
    /// Whether it is in the scene (a belt object is only between spawning and leaving).
    pub present: bool,
    /// Box-to-world pose (box centre at the origin).
    pub pose: Isometry3<f64>,
    /// Velocity of the box centre, m/s.
    pub velocity_mps: Vector3<f64>,
    /// Present and its centre inside the region of interest (false without a roi).
    pub in_roi: bool,
}

/// What a tag is attached to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Carrier {
    /// An object, by id (its tags or its array).
    Object(u32),
    /// A checkerboard, by id.
    Board(u32),
    /// `false_positive_tags[i]`.
    FalsePositive(usize),
}

/// A tag at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct TagState {
    /// EPC, lower-case hex.
    pub epc: String,
    /// Tag type.
    pub kind: TagKind,
    /// What it is on.
    pub carrier: Carrier,
    /// Whether it is in the scene (a tag on a belt object is only while the object is).
    pub present: bool,
    /// Tag centre, world frame, metres.
    pub position_m: Point3<f64>,
    /// Velocity, m/s (for Doppler).
    pub velocity_mps: Vector3<f64>,
    /// Unit dipole axis, world frame.
    pub dipole_axis: Vector3<f64>,
    /// Unit face normal, world frame.
    pub normal: Vector3<f64>,
    /// Present and inside the region of interest (false without a roi).
    pub in_roi: bool,
}

/// A two-tag array at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct ArrayState {
    /// The object carrying it.
    pub object_id: u32,
    /// Its two EPCs (lower-case hex), in array order.
    pub epcs: [String; 2],
    /// Array centre, world frame, metres.
    pub center_m: Point3<f64>,
    /// Array-to-world pose (x from the first tag to the second, y along the dipoles).
    pub pose: Isometry3<f64>,
    /// Azimuth α of the antenna seen from the array, degrees, 0..=180 (Eq. 5.30).
    pub azimuth_deg: f64,
    /// Elevation β of the antenna seen from the array, degrees, 0..=90 (Eq. 5.30).
    pub elevation_deg: f64,
    /// Whether its tags couple ([`TagArray::coupled`]).
    pub coupled: bool,
}

/// Everything that moves, at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneState {
    /// Scene time, seconds.
    pub t_s: f64,
    /// The camera (intrinsics, size, world-to-camera).
    pub camera: Camera,
    /// Camera-to-world pose (OpenCV camera axes).
    pub camera_to_world: Isometry3<f64>,
    /// Cart-to-world pose, when the world has a cart.
    pub cart: Option<Isometry3<f64>>,
    /// The antennas, in scene order.
    pub antennas: Vec<AntennaState>,
    /// The objects, in scene order.
    pub objects: Vec<ObjectState>,
    /// Every tag: objects' tags and arrays (in object order), then boards', then false
    /// positives.
    pub tags: Vec<TagState>,
    /// The two-tag arrays, in object order.
    pub arrays: Vec<ArrayState>,
}

/// The direction (α, β) in degrees of a point in the array frame (thesis Eq. 5.30, with
/// atan2 so that α covers 0..=180).
pub fn array_angles_deg(p_array: &Vector3<f64>) -> (f64, f64) {
    let az = p_array.y.abs().atan2(p_array.x).to_degrees();
    let el = p_array.z.abs().atan2(p_array.xy().norm()).to_degrees();
    (az, el)
}

impl Sweep {
    /// The commanded (azimuth, elevation), degrees, at scene time `t_s`.
    pub fn command_at(&self, t_s: f64) -> (f64, f64) {
        let [a0, a1] = self.azimuth_deg;
        let [e0, e1] = self.elevation_deg;
        let rows = if e0 == e1
            || self.elevation_step_deg.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)
        {
            1
        } else {
            (((e1 - e0).abs() / self.elevation_step_deg + 1e-9).floor() as u64).saturating_add(1)
        };
        let pass_s = (a1 - a0).abs() / self.azimuth_rate_dps;
        if !(pass_s > 0.0 && pass_s.is_finite() && t_s.is_finite()) {
            return (a0, e0);
        }
        let t = t_s.max(0.0);
        let k = ((t / pass_s).floor() as u64).min(rows - 1);
        let frac = ((t - k as f64 * pass_s) / pass_s).clamp(0.0, 1.0);
        let az = if k.is_multiple_of(2) {
            a0 + (a1 - a0) * frac
        } else {
            a1 - (a1 - a0) * frac
        };
        let el = e0 + (e1 - e0).signum() * self.elevation_step_deg * k as f64;
        (az, el)
    }
}

impl Scene {
    /// Cart-to-world pose and cart velocity at `t_s`.
    fn cart_at(&self, cart: &Cart, t_s: f64) -> (Isometry3<f64>, Vector3<f64>) {
        let path = Polyline::new(&cart.path_m, false);
        let t = t_s.max(0.0);
        let (s, v) = match (cart.speed_mps, cart.min_speed_mps, cart.max_speed_mps) {
            (Some(v), _, _) => (v * t, v),
            (None, Some(lo), Some(hi)) => {
                let (mid, amp) = ((lo + hi) / 2.0, (hi - lo) / 2.0);
                let w = std::f64::consts::TAU / cart.speed_period_s;
                (mid * t - amp / w * (w * t).sin(), mid - amp * (w * t).cos())
            }
            _ => (0.0, 0.0),
        };
        let (pos, tangent, going) = path.at(s);
        // Heading: the segment's horizontal direction (the tangent is kept at the end).
        let (_, seg_dir, _) = path.at(s.min(path.total - 1e-9));
        let x = Vector3::new(seg_dir.x, seg_dir.y, 0.0).normalize();
        let z = Vector3::z();
        let y = z.cross(&x);
        let pose = Isometry3::from_parts(Translation3::from(pos), rotation_from_axes(x, y, z));
        let vel = if going && t_s > 0.0 {
            tangent * v
        } else {
            Vector3::zeros()
        };
        (pose, vel)
    }

    fn antennas_at(&self, t_s: f64) -> (Option<Isometry3<f64>>, Vec<AntennaState>) {
        let cart = self.world.cart.as_ref().map(|c| self.cart_at(c, t_s));
        let antennas = self
            .reader
            .antennas
            .iter()
            .map(|a| {
                let (p, b) = (p3(a.position_m), v3(a.boresight).normalize());
                match &cart {
                    Some((pose, vel)) => AntennaState {
                        port: a.port,
                        position_m: pose * p,
                        boresight: pose.rotation * b,
                        velocity_mps: *vel,
                    },
                    None => AntennaState {
                        port: a.port,
                        position_m: p,
                        boresight: b,
                        velocity_mps: Vector3::zeros(),
                    },
                }
            })
            .collect();
        (cart.map(|(p, _)| p), antennas)
    }

    /// The world position of the antenna on `port` at `t_s` (origin when there is none).
    fn antenna_position(&self, port: u16, t_s: f64) -> Point3<f64> {
        self.antennas_at(t_s)
            .1
            .into_iter()
            .find(|a| a.port == port)
            .map_or_else(Point3::origin, |a| a.position_m)
    }

    /// Box pose, presence and centre velocity of `obj` at `t_s`.
    fn object_motion(&self, obj: &Object, t_s: f64) -> (Isometry3<f64>, bool, Vector3<f64>) {
        let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), obj.yaw_deg.to_radians());
        if let (Some(bp), Some(belt)) = (&obj.belt, &self.world.belt) {
            let dir = v3(belt.direction).normalize();
            let up = Vector3::z();
            let normal = (up - dir * up.dot(&dir)).normalize();
            let lateral = normal.cross(&dir);
            let s = belt.speed_mps * (t_s - bp.spawn_s);
            let present = t_s >= bp.spawn_s && s <= belt.length_m;
            let s_clamped = s.clamp(0.0, belt.length_m.max(0.0));
            let centre = v3(belt.origin_m)
                + dir * s_clamped
                + lateral * bp.lane_m
                + normal * (obj.size_m[2] / 2.0);
            let turn = UnitQuaternion::from_axis_angle(
                &nalgebra::Unit::new_normalize(normal),
                obj.yaw_deg.to_radians(),
            );
            let rot = turn * rotation_from_axes(dir, lateral, normal);
            let vel = if present {
                dir * belt.speed_mps
            } else {
                Vector3::zeros()
            };
            return (
                Isometry3::from_parts(Translation3::from(centre), rot),
                present,
                vel,
            );
        }
        if let Some(tp) = &obj.track {
            let a = tp.angle_rad(t_s);
            let (sin, cos) = a.sin_cos();
            let centre = v3(tp.centre_m)
                + Vector3::new(cos, sin, 0.0) * tp.radius_m
                + Vector3::z() * (obj.size_m[2] / 2.0);
            // Anticlockwise: the direction of travel is the tangent (−sin, cos, 0).
            let heading = a + std::f64::consts::FRAC_PI_2;
            let rot = UnitQuaternion::from_axis_angle(
                &Vector3::z_axis(),
                heading + obj.yaw_deg.to_radians(),
            );
            let vel = Vector3::new(-sin, cos, 0.0) * tp.speed_mps;
            return (
                Isometry3::from_parts(Translation3::from(centre), rot),
                true,
                vel,
            );
        }
        let pos = obj.position_m.map_or_else(Vector3::zeros, v3);
        if let Some((arr, sweep)) = obj
            .array
            .as_ref()
            .and_then(|a| a.sweep.as_ref().map(|s| (a, s)))
        {
            // position_m is the array centre; turn the box about it so that the antenna is at
            // the commanded (α, β) in the array frame.
            let (az, el) = sweep.command_at(t_s);
            let (a, b) = (az.to_radians(), el.to_radians());
            let antenna = self.antenna_position(arr.relative_to_port, t_s).coords;
            let d = antenna - pos;
            let up = if d.normalize().cross(&Vector3::z()).norm() < 1e-6 {
                Vector3::x()
            } else {
                Vector3::z()
            };
            // B: z towards the antenna. Q maps u(α, β) to z, so (B·Q)ᵀ d̂ = u(α, β).
            let facing = UnitQuaternion::face_towards(&d, &up);
            let q = UnitQuaternion::from_axis_angle(
                &Vector3::y_axis(),
                b - std::f64::consts::FRAC_PI_2,
            ) * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -a);
            let rot = facing * q;
            let offset = array_offset(obj, arr);
            let centre = pos - rot * offset;
            return (
                Isometry3::from_parts(Translation3::from(centre), rot),
                true,
                Vector3::zeros(), // recomputed by the caller by central difference
            );
        }
        (
            Isometry3::from_parts(Translation3::from(pos), yaw),
            true,
            Vector3::zeros(),
        )
    }

    /// Everything at scene time `t_s`: pure and deterministic.
    pub fn state_at(&self, t_s: f64) -> SceneState {
        let (cart, antennas) = self.antennas_at(t_s);
        let local_cam = look_at_pose(
            self.camera.pose.position_m,
            self.camera.pose.look_at_m,
            self.camera.pose.up,
        );
        let camera_to_world = match &cart {
            Some(c) => c * local_cam,
            None => local_cam,
        };
        let camera = Camera {
            intrinsics: self.camera.intrinsics,
            width: self.camera.width,
            height: self.camera.height,
            world_to_camera: camera_to_world.inverse(),
        };
        let roi_has = |p: &Point3<f64>| self.roi.as_ref().is_some_and(|r| r.contains(p));

        let mut objects = Vec::with_capacity(self.objects.len());
        let mut tags = Vec::new();
        let mut arrays = Vec::new();
        for obj in &self.objects {
            let (pose, present, mut vel) = self.object_motion(obj, t_s);
            let swept = obj.array.as_ref().is_some_and(|a| a.sweep.is_some());
            // Rotating objects: velocities by central difference of the same pure motion.
            let (before, after) = if swept {
                let h = VELOCITY_STEP_S;
                let b = self.object_motion(obj, t_s - h).0;
                let a = self.object_motion(obj, t_s + h).0;
                vel = (a.translation.vector - b.translation.vector) / (2.0 * h);
                (Some(b), Some(a))
            } else {
                (None, None)
            };
            let point_velocity = |local: &Point3<f64>| match (&before, &after) {
                (Some(b), Some(a)) => ((a * local) - (b * local)) / (2.0 * VELOCITY_STEP_S),
                _ => vel,
            };
            let centre = Point3::from(pose.translation.vector);
            objects.push(ObjectState {
                id: obj.id,
                present,
                pose,
                velocity_mps: vel,
                in_roi: present && roi_has(&centre),
            });
            let mut push_tag = |epc: &str,
                                kind,
                                local: Point3<f64>,
                                dipole: Vector3<f64>,
                                normal: Vector3<f64>| {
                let position_m = pose * local;
                tags.push(TagState {
                    epc: epc.to_ascii_lowercase(),
                    kind,
                    carrier: Carrier::Object(obj.id),
                    present,
                    position_m,
                    velocity_mps: point_velocity(&local),
                    dipole_axis: pose.rotation * dipole.normalize(),
                    normal: pose.rotation * normal.normalize(),
                    in_roi: present && roi_has(&position_m),
                });
            };
            for t in &obj.tags {
                push_tag(
                    &t.epc,
                    t.kind,
                    p3(t.offset_m),
                    v3(t.dipole_axis),
                    v3(t.normal),
                );
            }
            if let Some(arr) = &obj.array {
                let off = array_offset(obj, arr);
                let half = arr.spacing_m / 2.0;
                let e0 = arr.epcs.first().cloned().unwrap_or_default();
                let e1 = arr.epcs.get(1).cloned().unwrap_or_default();
                for (epc, sx) in [(&e0, -half), (&e1, half)] {
                    let local = Point3::from(off + Vector3::new(sx, 0.0, 0.0));
                    push_tag(epc, arr.kind, local, Vector3::y(), Vector3::z());
                }
                let array_pose = pose * Translation3::from(off);
                let center_m = array_pose * Point3::origin();
                let antenna = antennas
                    .iter()
                    .find(|a| a.port == arr.relative_to_port)
                    .map_or_else(Point3::origin, |a| a.position_m);
                let (azimuth_deg, elevation_deg) =
                    array_angles_deg(&(array_pose.inverse() * antenna).coords);
                arrays.push(ArrayState {
                    object_id: obj.id,
                    epcs: [e0.to_ascii_lowercase(), e1.to_ascii_lowercase()],
                    center_m,
                    pose: array_pose,
                    azimuth_deg,
                    elevation_deg,
                    coupled: arr.coupled,
                });
            }
        }
        for b in &self.world.boards {
            let pose = surface_pose(b.center_m, b.normal, b.up);
            let (w, h) = (
                f64::from(b.cols) * b.square_m,
                f64::from(b.rows) * b.square_m,
            );
            for t in &b.tags {
                let local = Point3::new(
                    -w / 2.0 + f64::from(t.corner[0] + 1) * b.square_m,
                    h / 2.0 - f64::from(t.corner[1] + 1) * b.square_m,
                    -t.depth_m,
                );
                let position_m = pose * local;
                tags.push(TagState {
                    epc: t.epc.to_ascii_lowercase(),
                    kind: t.kind,
                    carrier: Carrier::Board(b.id),
                    present: true,
                    position_m,
                    velocity_mps: Vector3::zeros(),
                    dipole_axis: pose.rotation * v3(t.dipole_axis).normalize(),
                    normal: pose.rotation * Vector3::z(),
                    in_roi: roi_has(&position_m),
                });
            }
        }
        for (i, f) in self.false_positive_tags.iter().enumerate() {
            let (pos, vel) = match (&f.position_m, &f.path) {
                (Some(p), _) => (v3(*p), Vector3::zeros()),
                (None, Some(path)) => {
                    let line = Polyline::new(&path.waypoints_m, path.looping);
                    let (p, dir, going) = line.at(path.start_distance_m + path.speed_mps * t_s);
                    (
                        p,
                        if going {
                            dir * path.speed_mps
                        } else {
                            Vector3::zeros()
                        },
                    )
                }
                (None, None) => (Vector3::zeros(), Vector3::zeros()),
            };
            let position_m = Point3::from(pos);
            tags.push(TagState {
                epc: f.epc.to_ascii_lowercase(),
                kind: f.kind,
                carrier: Carrier::FalsePositive(i),
                present: true,
                position_m,
                velocity_mps: vel,
                dipole_axis: v3(f.dipole_axis).normalize(),
                normal: v3(f.normal).normalize(),
                in_roi: roi_has(&position_m),
            });
        }
        SceneState {
            t_s,
            camera,
            camera_to_world,
            cart,
            antennas,
            objects,
            tags,
            arrays,
        }
    }
}

/// Array centre in the box frame: given, or the centre of the +z face.
fn array_offset(obj: &Object, arr: &TagArray) -> Vector3<f64> {
    arr.offset_m
        .map_or_else(|| Vector3::new(0.0, 0.0, obj.size_m[2] / 2.0), v3)
}

impl SceneState {
    /// What the camera sees at this instant, for the renderer: walls (in order), the belt,
    /// the boards, then the present objects far to near.
    pub fn world_snapshot(&self, scene: &Scene) -> WorldSnapshot {
        let mut quads = Vec::new();
        for w in &scene.world.walls {
            quads.push(Quad {
                pose: surface_pose(w.center_m, w.normal, w.up),
                size: Vector2::new(w.size_m[0], w.size_m[1]),
                texture: w.texture.clone(),
            });
        }
        if let Some(b) = &scene.world.belt {
            let dir = v3(b.direction).normalize();
            let up = Vector3::z();
            let normal = (up - dir * up.dot(&dir)).normalize();
            let lateral = normal.cross(&dir);
            let centre = v3(b.origin_m) + dir * (b.length_m / 2.0);
            quads.push(Quad {
                pose: Isometry3::from_parts(
                    Translation3::from(centre),
                    rotation_from_axes(dir, lateral, normal),
                ),
                size: Vector2::new(b.length_m, b.width_m),
                texture: b.texture.clone(),
            });
        }
        for b in &scene.world.boards {
            quads.push(Quad {
                pose: surface_pose(b.center_m, b.normal, b.up),
                size: Vector2::new(
                    f64::from(b.cols) * b.square_m,
                    f64::from(b.rows) * b.square_m,
                ),
                texture: Texture::Checkerboard {
                    cols: b.cols,
                    rows: b.rows,
                    square_m: b.square_m,
                },
            });
        }
        let eye = Point3::from(self.camera_to_world.translation.vector);
        let mut cuboids: Vec<(f64, Cuboid)> = scene
            .objects
            .iter()
            .zip(&self.objects)
            .filter(|(_, s)| s.present)
            .map(|(o, s)| {
                let dist = (Point3::from(s.pose.translation.vector) - eye).norm();
                (
                    dist,
                    Cuboid {
                        id: o.id,
                        pose: s.pose,
                        size: v3(o.size_m),
                        texture: o.texture.clone(),
                        top: o.top_texture.clone(),
                    },
                )
            })
            .collect();
        cuboids.sort_by(|a, b| b.0.total_cmp(&a.0));
        let n = &scene.noise;
        let illumination = 1.0
            + n.illumination_amplitude
                * (std::f64::consts::TAU * self.t_s / n.illumination_period_s).sin();
        let t_ns = (self.t_s * 1e9).round() as i64;
        WorldSnapshot {
            camera: self.camera,
            quads,
            cuboids: cuboids.into_iter().map(|(_, c)| c).collect(),
            illumination: if illumination.is_finite() {
                illumination
            } else {
                1.0
            },
            noise_sigma: n.image_sigma_dn,
            noise_seed: splitmix64(scene.seed ^ splitmix64(t_ns as u64)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn conveyor() -> Scene {
        Scene::shipped("conveyor").expect("conveyor loads")
    }

    fn problems_of(err: SceneError) -> Vec<Problem> {
        match err {
            SceneError::Invalid { problems, .. } => problems,
            other => panic!("expected Invalid, got {other}"),
        }
    }

    fn has_key(problems: &[Problem], key: &str) -> bool {
        problems.iter().any(|p| p.key == key)
    }

    #[test]
    fn every_shipped_scene_round_trips_through_its_toml_text() {
        for (name, _) in SHIPPED {
            let s = Scene::shipped_with_overrides(name, &["seed=11", "duration_s=3.25"])
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            let text = s.to_toml_text().unwrap_or_else(|e| panic!("{name}: {e}"));
            let back = Scene::from_toml_str(&text, "scene.toml")
                .unwrap_or_else(|e| panic!("{name}: {e}\n{text}"));
            assert_eq!(back, s, "{name}");
        }
    }

    #[test]
    fn every_shipped_scene_loads_and_validates() {
        for (name, _) in SHIPPED {
            let s = Scene::shipped(name).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(s.name, *name);
            assert!(s.validate().is_empty());
        }
    }

    #[test]
    fn shipped_scenes_match_the_thesis_setups() {
        let c = conveyor();
        assert_eq!(c.objects.len(), 5, "Sec. 3.5.4: K = 5");
        assert_eq!(
            c.false_positive_tags.len(),
            10,
            "Sec. 3.5.4: ten false positives"
        );
        assert_eq!(c.reader.mode_id, 1000);
        let a = &c.reader.antennas;
        assert!((v3(a[0].position_m) - v3(a[1].position_m)).norm() - 0.35 < 1e-12);
        assert_eq!(c.world.belt.as_ref().map(|b| b.speed_mps), Some(0.18));

        let cart = Scene::shipped("cart").expect("cart");
        assert_eq!(cart.reader.mode_id, 0, "Table 4.2: Max Throughput");
        let board_tags: usize = cart.world.boards.iter().map(|b| b.tags.len()).sum();
        assert_eq!(board_tags, 8);
        let len = Polyline::new(&cart.world.cart.as_ref().expect("cart").path_m, false).total;
        assert!((len - 2.3).abs() < 0.05, "Sec. 4.7.1: ~2.3 m, got {len}");

        let o = Scene::shipped("orien3d").expect("orien3d");
        assert_eq!(o.reader.mode_id, 2);
        assert_eq!(o.reader.fixed_frequency_hz, Some(920_625_000.0));
        assert_eq!(o.objects[0].array.as_ref().map(|a| a.spacing_m), Some(0.04));
    }

    #[test]
    fn a_scene_serialises_and_parses_back_unchanged() {
        for (name, _) in SHIPPED {
            let s = Scene::shipped(name).expect("loads");
            let text = toml::to_string(&s).expect("serialises");
            let back = Scene::from_toml_str(&text, "roundtrip").expect("parses back");
            assert_eq!(s, back, "{name}");
        }
    }

    #[test]
    fn an_unknown_key_is_an_error_naming_it_and_its_line() {
        let text = shipped_text("conveyor").expect("shipped").replacen(
            "gain_dbi = 8.0",
            "gian_dbi = 8.0",
            1,
        );
        let line = text
            .lines()
            .position(|l| l.starts_with("gian_dbi"))
            .expect("line")
            + 1;
        match Scene::from_toml_str(&text, "x.toml") {
            Err(e @ SceneError::Parse { .. }) => {
                let msg = e.to_string();
                assert!(msg.contains("gian_dbi"), "{msg}");
                assert!(msg.starts_with(&format!("x.toml:{line}:")), "{msg}");
                assert!(msg.contains("[[reader.antennas]]"), "{msg}");
            }
            other => panic!("expected a parse error, got {other:?}"),
        }
    }

    #[test]
    fn an_unknown_texture_field_is_an_error() {
        let text = shipped_text("conveyor").expect("shipped").replacen(
            "contrast = 0.25",
            "contrast = 0.25, shine = 1",
            1,
        );
        let msg = Scene::from_toml_str(&text, "x.toml")
            .expect_err("rejected")
            .to_string();
        assert!(msg.contains("shine"), "{msg}");
    }

    #[test]
    fn an_impossible_value_is_an_error_naming_the_key() {
        let err = Scene::shipped_with_overrides("conveyor", &["reader.antennas[1].gain_dbi=40"])
            .expect_err("40 dBi is impossible");
        let problems = problems_of(err);
        assert_eq!(
            problems,
            vec![Problem {
                key: "reader.antennas[1].gain_dbi".into(),
                message: "must be in 0..=15, got 40".into()
            }]
        );
    }

    #[test]
    fn several_problems_are_all_reported() {
        let err = Scene::shipped_with_overrides(
            "conveyor",
            &[
                "camera.fps=0",
                "world.belt.speed_mps=-1",
                "objects[0].tags[0].epc=\"XYZ\"",
                "objects[2].tags[0].epc=\"e28011700000020a00000002\"",
                "reader.antennas[0].boresight=[0, 0, 0]",
                "objects[1].belt.lane_m=0.3",
                "false_positive_tags[0].position_m=[0.1, 0.1, 0.0]",
                "reader.mode_id=7",
            ],
        )
        .expect_err("invalid");
        let p = problems_of(err);
        for key in [
            "camera.fps",
            "world.belt.speed_mps",
            "objects[0].tags[0].epc",
            "objects[2].tags[0].epc",
            "reader.antennas[0].boresight",
            "objects[1].belt.lane_m",
            "false_positive_tags[0].position_m",
            "reader.mode_id",
        ] {
            assert!(has_key(&p, key), "{key} missing from {p:#?}");
        }
        let dup = p
            .iter()
            .find(|p| p.key == "objects[2].tags[0].epc")
            .expect("dup");
        assert!(dup.message.contains("objects[1].tags[0].epc"), "{dup}");
    }

    #[test]
    fn a_camera_looking_at_nothing_is_an_error() {
        let err =
            Scene::shipped_with_overrides("conveyor", &["camera.pose.look_at_m=[0.0, 0.0, 1.8]"])
                .expect_err("degenerate");
        assert!(has_key(&problems_of(err), "camera.pose.look_at_m"));
        let err =
            Scene::shipped_with_overrides("conveyor", &["camera.pose.look_at_m=[0.0, 0.0, 3.0]"])
                .expect_err("looks at the ceiling");
        assert!(has_key(&problems_of(err), "camera.pose"));
        let err = Scene::shipped_with_overrides("conveyor", &["camera.pose.up=[0, 0, 1]"])
            .expect_err("up along the axis");
        assert!(has_key(&problems_of(err), "camera.pose.up"));
    }

    #[test]
    fn region_and_fixed_frequency_must_agree() {
        let p = problems_of(
            Scene::shipped_with_overrides("orien3d", &["reader.region=china"]).expect_err("bad"),
        );
        assert!(has_key(&p, "reader.fixed_frequency_hz"), "{p:?}");
    }

    #[test]
    fn a_false_positive_path_through_the_roi_is_an_error() {
        let p = problems_of(
            Scene::shipped_with_overrides(
                "conveyor",
                &["false_positive_tags[4].path.waypoints_m=[[-1.2, -0.85, 0.3], [1.2, 0.85, 0.3]]"],
            )
            .expect_err("crosses the roi"),
        );
        assert!(
            has_key(&p, "false_positive_tags[4].path.waypoints_m"),
            "{p:?}"
        );
    }

    #[test]
    fn overrides_set_keys_by_dotted_path() {
        let s = Scene::shipped_with_overrides(
            "conveyor",
            &[
                "world.belt.speed_mps=0.25",
                "reader.antennas[1].gain_dbi=6",
                "reader.region=fcc",
                "camera.pose.position_m=[0.0, 0.0, 1.7]",
                "objects[4].belt = { spawn_s = 7.0, lane_m = 0.1 }",
            ],
        )
        .expect("valid");
        assert_eq!(s.world.belt.as_ref().map(|b| b.speed_mps), Some(0.25));
        assert_eq!(s.reader.antennas[1].gain_dbi, 6.0);
        assert_eq!(s.reader.region, Region::Fcc);
        assert_eq!(s.camera.pose.position_m, [0.0, 0.0, 1.7]);
        assert_eq!(s.objects[4].belt.as_ref().map(|b| b.spawn_s), Some(7.0));
    }

    #[test]
    fn a_misspelt_override_path_is_an_error() {
        let cases = [
            ("world.belt.sped_mps=0.25", "sped_mps"),
            ("reader.antennas[7].gain_dbi=6", "no [7]"),
            ("reader.antenas[0].gain_dbi=6", "antenas"),
            ("world.belt.speed_mps[0]=1", "not an array"),
            ("world.belt.speed_mps", "key=value"),
            ("world..belt=1", "empty key"),
            ("reader.antennas[x].port=1", "not an index"),
        ];
        for (o, needle) in cases {
            match Scene::shipped_with_overrides("conveyor", &[o]) {
                Err(e @ SceneError::Override { .. }) => {
                    let msg = e.to_string();
                    assert!(msg.contains(needle), "{o}: {msg}");
                    assert!(msg.starts_with("conveyor.toml: --set "), "{msg}");
                }
                other => panic!("{o}: expected an override error, got {other:?}"),
            }
        }
        let msg = Scene::shipped_with_overrides("conveyor", &["world.belt.sped_mps=0.25"])
            .expect_err("typo")
            .to_string();
        assert!(
            msg.contains("speed_mps"),
            "lists the keys that exist: {msg}"
        );
    }

    #[test]
    fn an_override_of_the_wrong_type_names_its_key() {
        match Scene::shipped_with_overrides("conveyor", &["world.belt.speed_mps=\"fast\""]) {
            Err(SceneError::Override { key, message, .. }) => {
                assert_eq!(key, "world.belt.speed_mps");
                assert!(message.contains("fast"), "{message}");
            }
            other => panic!("expected an override error, got {other:?}"),
        }
    }

    #[test]
    fn apply_overrides_edits_a_document_in_place() {
        let mut doc: toml::Value = toml::from_str("a = 1.5\n[[t]]\nb = \"x\"\n").expect("toml");
        apply_overrides(&mut doc, &["a=2", "t[0].b=y"]).expect("applies");
        assert_eq!(doc.get("a"), Some(&toml::Value::Float(2.0)));
        assert_eq!(
            doc.get("t").and_then(|t| t.get(0)).and_then(|t| t.get("b")),
            Some(&toml::Value::String("y".into()))
        );
        assert!(apply_overrides(&mut doc, &["c=1"]).is_err());
    }

    #[test]
    fn load_names_the_file_and_reports_a_missing_one() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("s.toml");
        let text = shipped_text("cart")
            .expect("cart")
            .replacen("fps = 30.0", "fps = 0.0", 1);
        std::fs::write(&path, text).expect("write");
        let msg = Scene::load(&path).expect_err("fps 0").to_string();
        assert!(
            msg.contains("s.toml") && msg.contains("camera.fps"),
            "{msg}"
        );
        let missing = Scene::load(dir.path().join("none.toml")).expect_err("missing");
        assert!(matches!(missing, SceneError::Io { .. }), "{missing}");
        assert!(matches!(
            Scene::shipped("nope"),
            Err(SceneError::UnknownScene { .. })
        ));
    }

    #[test]
    fn an_object_on_a_belt_at_0_18_mps_moves_0_18_m_in_1_s() {
        let s = conveyor();
        let (a, b) = (s.state_at(7.0), s.state_at(8.0));
        let moved = b.objects[0].pose.translation.vector - a.objects[0].pose.translation.vector;
        assert!(
            (moved - Vector3::new(0.18, 0.0, 0.0)).norm() < 1e-12,
            "{moved}"
        );
        assert!((a.objects[0].velocity_mps - Vector3::new(0.18, 0.0, 0.0)).norm() < 1e-12);
        // Its tag moves with it and sits on the top face.
        let tag = &a.tags[0];
        assert_eq!(tag.carrier, Carrier::Object(1));
        assert!((tag.position_m.z - 0.10).abs() < 1e-12);
        assert!((tag.velocity_mps - Vector3::new(0.18, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn belt_objects_spawn_at_their_time_and_leave_at_the_end() {
        let s = conveyor();
        // Object 2 spawns at 1.5 s; the belt is 3 m long at 0.18 m/s: it leaves at 1.5 + 16.67 s.
        assert!(!s.state_at(1.49).objects[1].present);
        assert!(s.state_at(1.5).objects[1].present);
        assert!(s.state_at(18.1).objects[1].present);
        assert!(!s.state_at(18.2).objects[1].present);
        assert!(!s.state_at(18.2).tags[1].present);
        let lane = s.state_at(2.0).objects[1].pose.translation.vector.y;
        assert!(
            (lane - 0.12).abs() < 1e-12,
            "lane_m is to the left of travel: {lane}"
        );
    }

    #[test]
    fn in_roi_flips_when_an_object_crosses_the_roi_boundary() {
        let s = conveyor();
        // Object 1: x = -1.5 + 0.18 t; the ROI spans x in [-0.315, 0.315].
        let enter = (1.5 - 0.315) / 0.18;
        let leave = (1.5 + 0.315) / 0.18;
        let flag = |t: f64| s.state_at(t).objects[0].in_roi;
        assert!(!flag(enter - 0.01) && flag(enter + 0.01));
        assert!(flag(leave - 0.01) && !flag(leave + 0.01));
        let tag_flag = |t: f64| s.state_at(t).tags[0].in_roi;
        assert!(!tag_flag(enter - 0.01) && tag_flag(enter + 0.01));
    }

    #[test]
    fn false_positive_tags_move_along_their_paths_outside_the_roi() {
        let s = conveyor();
        for t in [0.0, 3.3, 10.0, 29.9] {
            let st = s.state_at(t);
            let fps: Vec<_> = st
                .tags
                .iter()
                .filter(|t| matches!(t.carrier, Carrier::FalsePositive(_)))
                .collect();
            assert_eq!(fps.len(), 10);
            assert!(fps.iter().all(|t| !t.in_roi && t.present));
        }
        // The walking person: 0.5 m/s along x.
        let (a, b) = (s.state_at(0.0), s.state_at(1.0));
        let i = 5 + 4;
        assert!(((b.tags[i].position_m - a.tags[i].position_m).norm() - 0.5).abs() < 1e-9);
        assert!((a.tags[i].velocity_mps.norm() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn the_cart_carries_antennas_and_camera_along_its_path() {
        let s = Scene::shipped("cart").expect("cart");
        let cart = s.world.cart.as_ref().expect("cart");
        let mut last = s.state_at(0.0);
        for k in 1..=100 {
            let st = s.state_at(f64::from(k) * 0.1);
            let pose = st.cart.expect("cart pose");
            // Antennas and camera keep their cart-frame poses.
            let a0 = pose.inverse() * st.antennas[0].position_m;
            assert!((a0.coords - v3(s.reader.antennas[0].position_m)).norm() < 1e-9);
            let cam = pose.inverse() * st.camera_to_world;
            assert!((cam.translation.vector - v3(s.camera.pose.position_m)).norm() < 1e-9);
            // Speed within the thesis' 20-35 cm/s until the end of the path.
            let v = st.antennas[0].velocity_mps.norm();
            let moved = (st.antennas[0].position_m - last.antennas[0].position_m).norm();
            if v > 0.0 {
                assert!(v >= cart.min_speed_mps.unwrap_or(0.0) - 1e-9);
                assert!(v <= cart.max_speed_mps.unwrap_or(0.0) + 1e-9);
                assert!(moved > 0.0);
            }
            last = st;
        }
        // Stopped at the end.
        let end = s.state_at(9.9);
        assert_eq!(end.antennas[1].velocity_mps, Vector3::zeros());
        let p = end.cart.expect("pose").translation.vector;
        assert!((p - Vector3::new(2.15, 0.3, 0.0)).norm() < 1e-9, "{p}");
        // The wall (y = 1.0) is 1.0 m from the antennas at the start and ~0.7 m at the end.
        let d0 = 1.0 - s.state_at(0.0).antennas[0].position_m.y;
        let d1 = 1.0 - end.antennas[0].position_m.y;
        assert!(
            (0.95..=1.05).contains(&d0) && (0.65..=0.75).contains(&d1),
            "{d0} {d1}"
        );
    }

    #[test]
    fn the_swept_array_faces_the_antenna_at_the_commanded_angles() {
        let s = Scene::shipped("orien3d").expect("orien3d");
        let sweep = s.objects[0]
            .array
            .as_ref()
            .and_then(|a| a.sweep.clone())
            .expect("sweep");
        for k in 0..210 {
            let t = f64::from(k) * 0.5;
            let st = s.state_at(t);
            let (az, el) = sweep.command_at(t);
            let a = &st.arrays[0];
            assert!(
                (a.elevation_deg - el).abs() < 1e-6,
                "t={t}: {} vs {el}",
                a.elevation_deg
            );
            if el < 89.0 {
                assert!(
                    (a.azimuth_deg - az).abs() < 1e-6,
                    "t={t}: {} vs {az}",
                    a.azimuth_deg
                );
            }
            // The array centre stays put and the tags stay 4 cm apart.
            assert!((a.center_m.coords - Vector3::new(0.8, 0.0, 1.0)).norm() < 1e-9);
            let d = (st.tags[1].position_m - st.tags[0].position_m).norm();
            assert!((d - 0.04).abs() < 1e-12);
            assert!(st
                .tags
                .iter()
                .all(|t| t.velocity_mps.iter().all(|v| v.is_finite())));
        }
        // Sweeping: the tags move (12 deg/s at 2 cm from the centre ~ 4 mm/s).
        let v = s.state_at(3.0).tags[0].velocity_mps.norm();
        assert!(v > 1e-3 && v < 0.05, "{v}");
        // The raster covers the whole range and then holds.
        assert_eq!(sweep.command_at(0.0), (0.0, 0.0));
        assert_eq!(sweep.command_at(15.0 * 7.0 + 5.0), (180.0, 90.0));
    }

    #[test]
    fn array_angles_follow_eq_5_30() {
        // Antenna along +x: α = 0, β = 0; along +y: α = 90; along -x: α = 180; along ±z: β = 90.
        let cases = [
            (Vector3::new(1.0, 0.0, 0.0), 0.0, 0.0),
            (Vector3::new(0.0, 2.0, 0.0), 90.0, 0.0),
            (Vector3::new(0.0, -2.0, 0.0), 90.0, 0.0),
            (Vector3::new(-1.0, 0.0, 0.0), 180.0, 0.0),
            (Vector3::new(1.0, 1.0, 2f64.sqrt()), 45.0, 45.0),
            (Vector3::new(0.0, 0.0, -3.0), 0.0, 90.0),
        ];
        for (p, az, el) in cases {
            let (a, e) = array_angles_deg(&p);
            assert!(
                (a - az).abs() < 1e-9 && (e - el).abs() < 1e-9,
                "{p}: {a} {e}"
            );
        }
    }

    #[test]
    fn state_is_a_pure_function_of_time() {
        for (name, _) in SHIPPED {
            let s = Scene::shipped(name).expect("loads");
            for t in [0.0, 1.234, 7.5] {
                assert_eq!(s.state_at(t), s.state_at(t));
                let (a, b) = (
                    s.state_at(t).world_snapshot(&s),
                    s.state_at(t).world_snapshot(&s),
                );
                assert_eq!(a, b);
            }
        }
    }

    #[test]
    fn the_snapshot_holds_what_the_camera_can_see() {
        let s = conveyor();
        let snap = s.state_at(8.0).world_snapshot(&s);
        assert_eq!(snap.quads.len(), 2, "desk and belt");
        assert_eq!(snap.cuboids.len(), 5, "all five on the belt at 8 s");
        let eye = Point3::new(0.0, 0.0, 1.8);
        let d: Vec<f64> = snap
            .cuboids
            .iter()
            .map(|c| (Point3::from(c.pose.translation.vector) - eye).norm())
            .collect();
        assert!(d.windows(2).all(|w| w[0] >= w[1]), "nearest last: {d:?}");
        // The camera looks straight down: the ROI centre is the principal point.
        let c = snap.camera.project(&Point3::origin()).expect("in front");
        assert!((c.x - 320.0).abs() < 1e-9 && (c.y - 240.0).abs() < 1e-9);

        let cart = Scene::shipped("cart").expect("cart");
        let snap = cart.state_at(0.0).world_snapshot(&cart);
        assert_eq!(snap.quads.len(), 2 + 4, "floor, wall, four boards");
        assert!(matches!(
            snap.quads[5].texture,
            Texture::Checkerboard {
                cols: 9,
                rows: 7,
                ..
            }
        ));
    }

    #[test]
    fn board_tags_sit_behind_their_corners() {
        let s = Scene::shipped("cart").expect("cart");
        let st = s.state_at(0.0);
        // Board 2 is centred at x = 0.75, z = 1.1 and 9 x 7 squares of 2.9 cm: corner [0, 0] is
        // one square in from the -x / +z corner (local x runs along world +x for this normal).
        let t = &st.tags[0];
        assert_eq!(t.carrier, Carrier::Board(2));
        let expect = Point3::new(
            0.75 - 4.5 * 0.029 + 0.029,
            0.995 + 0.003,
            1.1 + 3.5 * 0.029 - 0.029,
        );
        assert!(
            (t.position_m - expect).norm() < 1e-12,
            "{} vs {expect}",
            t.position_m
        );
    }

    #[test]
    fn frame_times_follow_the_frame_rate() {
        let s = conveyor();
        let t = s.frame_times_utc_ns();
        assert_eq!(t.len(), 900);
        assert_eq!(t[0], s.start_utc_ns);
        assert_eq!(t[3] - t[0], 100_000_000);
        assert!((s.t_s_at(t[899]) - 899.0 / 30.0).abs() < 1e-9);
    }

    mod props {
        use super::*;
        use proptest::prelude::*;

        /// Every scalar leaf of a TOML document, as override paths.
        fn scalar_paths(v: &toml::Value, prefix: &str, out: &mut Vec<String>) {
            match v {
                toml::Value::Table(t) => {
                    for (k, v) in t {
                        let p = if prefix.is_empty() {
                            k.clone()
                        } else {
                            format!("{prefix}.{k}")
                        };
                        scalar_paths(v, &p, out);
                    }
                }
                toml::Value::Array(a) => {
                    for (i, v) in a.iter().enumerate() {
                        scalar_paths(v, &format!("{prefix}[{i}]"), out);
                    }
                }
                _ => out.push(prefix.to_owned()),
            }
        }

        /// Built once: parsing TOML is slow in debug builds.
        fn all_paths() -> &'static [(&'static str, String)] {
            static PATHS: std::sync::OnceLock<Vec<(&'static str, String)>> =
                std::sync::OnceLock::new();
            PATHS.get_or_init(collect_paths)
        }

        fn collect_paths() -> Vec<(&'static str, String)> {
            let mut out = Vec::new();
            for (name, text) in SHIPPED {
                let doc: toml::Value = toml::from_str(text).expect("toml");
                let mut paths = Vec::new();
                scalar_paths(&doc, "", &mut paths);
                out.extend(paths.into_iter().map(|p| (*name, p)));
            }
            out
        }

        fn value() -> impl Strategy<Value = toml::Value> {
            prop_oneof![
                any::<i64>().prop_map(toml::Value::Integer),
                (-3i64..5000).prop_map(toml::Value::Integer),
                any::<f64>().prop_map(toml::Value::Float),
                (-10.0f64..10.0).prop_map(toml::Value::Float),
                prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(-0.0), Just(1e300)]
                    .prop_map(toml::Value::Float),
                any::<bool>().prop_map(toml::Value::Boolean),
                "[a-z0-9_]{0,12}".prop_map(toml::Value::String),
            ]
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(256))]
            #[test]
            fn random_scalar_overrides_never_panic(
                pick in any::<prop::sample::Index>(),
                pick2 in any::<prop::sample::Index>(),
                v in value(),
                v2 in value(),
            ) {
                let paths = all_paths();
                let (name, path) = &paths[pick.index(paths.len())];
                let same: Vec<_> = paths.iter().filter(|(n, _)| n == name).collect();
                let (_, path2) = same[pick2.index(same.len())];
                let overrides = [format!("{path}={v}"), format!("{path2}={v2}")];
                match Scene::shipped_with_overrides(name, &overrides) {
                    Ok(scene) => {
                        // A scene that validates can be moved, looked at and written down.
                        prop_assert!(scene.validate().is_empty());
                        let times: Vec<i64> = [0.0, 0.5 * scene.duration_s, scene.duration_s]
                            .iter()
                            .map(|t| scene.utc_ns_at(*t))
                            .collect();
                        let truth = crate::sim::truth::Truth::build(&scene, &times);
                        prop_assert!(truth.to_json().is_ok(), "non-finite truth for {overrides:?}");
                    }
                    Err(e) => {
                        // Every error explains itself.
                        prop_assert!(!e.to_string().is_empty());
                    }
                }
            }
        }
    }
}
