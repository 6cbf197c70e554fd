//! The daemon's configuration: one TOML file (`config/tagsight.toml` documents every key), read
//! into the serde schema ([`ConfigFile`] and the `*File` structs, every table
//! `#[serde(deny_unknown_fields)]`), then validated into the typed [`Config`].
//!
//! Every error names the key by its dotted path, array indices 0-based in brackets
//! (`tasks[1].params.delta_roi`), the file, the line and column, and what is allowed. A file
//! that does not fit the schema (unknown key, wrong type, missing key) stops at the first such
//! error, as serde does; a file that fits is then validated as a whole and every problem is
//! reported at once.
//!
//! Sections: `[reader]` ([`reader`]: the R420 and how the client drives it, mapped to
//! [`llrp::client::ClientConfig`]), `[camera]` (optional: absent means RFID only), `[clock]`,
//! `[[tasks]]` ([`task`]: one entry per fusion task, kind-specific `params` and `calibration`),
//! `[publish]`, `[logging]`.
//!
//! Nothing here computes a thesis equation; the task parameters carry the thesis' symbols:
//! RF-Focus δ_ROI (Eq. 3.41), N (Eq. 3.40), δ_P (Eq. 3.39), the same-channel constraint
//! (Eq. 3.37), the φ_m search of Eq. 3.38; RF-MVO L, Δα/Δβ, Δγ (Eq. 4.10-4.12), Δα_opt, μ
//! (Eq. 4.20) and the Levenberg-Marquardt settings of its Algorithm 1; RF-Orien3D's tag spacing,
//! ε²ρ_T^Δ and φ_T (Sec. 5.5) and its 4° angle grid (Sec. 5.3.2).
//!
//! A bad configuration is [`ConfigError`]; the binary exits with [`EX_CONFIG`] (78) on it,
//! wherever it is met.

mod locate;
pub mod reader;
pub mod task;

use std::collections::BTreeMap;
use std::fmt;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::{Deserialize, Serialize};

pub use reader::{
    ReaderFile, ReaderMode, ReaderSettings, ReaderTls, ReaderTlsFile, Region, SearchMode,
    TlsTrustFile,
};
pub use task::{AntennaSide, Orien3dLabelFile};
pub use task::{
    CalibrationFile, EpcPrefix, FocusCalibration, FocusParams, MvoCalibration, MvoParams,
    MvoPoseSource, MvoSelection, Orien3dCalibration, Orien3dParams, Task, TaskFile, TaskKind,
    TaskSpec,
};

/// Exit status for a bad configuration (`EX_CONFIG` of BSD's `sysexits.h`).
pub const EX_CONFIG: u8 = 78;

/// Largest configuration file accepted, bytes: read no further than this.
pub const MAX_FILE_BYTES: u64 = 1 << 20;

// ---------------------------------------------------------------------------------------------
// Errors
// ---------------------------------------------------------------------------------------------

/// One problem with a configuration: the key, what is wrong and what is allowed, and where the
/// key is in the file when it is there.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    /// Dotted key path, array indices 0-based in brackets: `tasks[1].params.delta_roi`. Empty
    /// when the problem is with the file as a whole.
    pub key: String,
    /// What is wrong, and what is allowed.
    pub message: String,
    /// 1-based line and column of the key's value (or of its table when the key is absent).
    pub line_col: Option<(usize, usize)>,
}

impl Problem {
    fn new(key: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            message: message.into(),
            line_col: None,
        }
    }
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.key.is_empty() {
            write!(f, "{}", self.message)
        } else {
            write!(f, "{}: {}", self.key, self.message)
        }
    }
}

/// Why a configuration could not be had.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read (missing, unreadable, larger than [`MAX_FILE_BYTES`], not
    /// UTF-8).
    #[error("{}: cannot read: {source}", file.display())]
    Io {
        /// The file.
        file: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The text is not TOML.
    #[error("{}{}: {}not TOML: {message}", file.display(), fmt_line_col(*line_col), key.as_deref().map(|k| format!("{k}: ")).unwrap_or_default())]
    Syntax {
        /// The file.
        file: PathBuf,
        /// 1-based line and column of the error, when the parser gave one.
        line_col: Option<(usize, usize)>,
        /// The key assigned on that line, under its table (`reader.session`), when there is one.
        key: Option<String>,
        /// The parser's message.
        message: String,
    },
    /// The TOML does not fit the schema, or its values are not valid: every problem found, each
    /// with its key.
    #[error("{}: invalid configuration ({} problem{}):{}", file.display(), problems.len(),
        if problems.len() == 1 { "" } else { "s" }, fmt_problems(file, problems))]
    Invalid {
        /// The file.
        file: PathBuf,
        /// Every problem, in file order where the file says where.
        problems: Vec<Problem>,
    },
}

impl ConfigError {
    /// The problems, for an [`ConfigError::Invalid`]; empty otherwise.
    pub fn problems(&self) -> &[Problem] {
        match self {
            ConfigError::Invalid { problems, .. } => problems,
            _ => &[],
        }
    }
}

fn fmt_line_col(lc: Option<(usize, usize)>) -> String {
    lc.map(|(l, c)| format!(":{l}:{c}")).unwrap_or_default()
}

fn fmt_problems(file: &Path, problems: &[Problem]) -> String {
    problems
        .iter()
        .map(|p| format!("\n  {}{}: {p}", file.display(), fmt_line_col(p.line_col)))
        .collect()
}

/// Collects problems during validation.
#[derive(Debug, Default)]
pub(crate) struct Check {
    problems: Vec<Problem>,
}

impl Check {
    pub(crate) fn push(&mut self, key: impl Into<String>, message: impl Into<String>) {
        self.problems.push(Problem::new(key, message));
    }

    /// `lo <= v <= hi`; pushes "must be in lo..=hi" otherwise.
    pub(crate) fn range_u64(&mut self, key: &str, v: u64, lo: u64, hi: u64) -> bool {
        let ok = (lo..=hi).contains(&v);
        if !ok {
            self.push(key, format!("must be in {lo}..={hi}, got {v}"));
        }
        ok
    }

    /// `lo <= v <= hi` and finite; pushes "must be in lo..=hi" otherwise.
    pub(crate) fn range_f64(&mut self, key: &str, v: f64, lo: f64, hi: f64, unit: &str) -> bool {
        let ok = v.is_finite() && v >= lo && v <= hi;
        if !ok {
            self.push(key, format!("must be in {lo}..={hi}{unit}, got {v}{unit}"));
        }
        ok
    }

    /// `0 < v <= hi` and finite.
    pub(crate) fn positive_f64(&mut self, key: &str, v: f64, hi: f64, unit: &str) -> bool {
        let ok = v.is_finite() && v > 0.0 && v <= hi;
        if !ok {
            self.push(key, format!("must be > 0 and <= {hi}{unit}, got {v}{unit}"));
        }
        ok
    }
}

// ---------------------------------------------------------------------------------------------
// Schema (the file as written)
// ---------------------------------------------------------------------------------------------

/// The configuration file as written: what serde reads, and what [`Config::to_file`] gives back
/// (with every default filled in).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConfigFile {
    /// `[reader]`: the R420.
    pub reader: ReaderFile,
    /// `[camera]`: the V4L2 camera; absent means RFID only (only `reads` and `orien3d` tasks).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<CameraSettings>,
    /// `[clock]`: matching reads to frames.
    #[serde(default)]
    pub clock: ClockFile,
    /// `[publish]`: the iceoryx2 services.
    #[serde(default)]
    pub publish: PublishSettings,
    /// `[logging]`.
    #[serde(default)]
    pub logging: LoggingSettings,
    /// `[[tasks]]`: at least one.
    #[serde(default)]
    pub tasks: Vec<TaskFile>,
}

/// `[camera]`: the V4L2 capture settings. The same fields as the camera source's
/// `CameraSettings`, so the two convert field by field.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSettings {
    /// `device`: the V4L2 device node, an absolute path (default `/dev/video0`; a stable name
    /// such as `/dev/v4l/by-id/...` survives re-plugging). Not checked for existence: the
    /// camera may appear after the configuration is checked.
    #[serde(default = "default_camera_device")]
    pub device: PathBuf,
    /// `pixel_format`: `"mjpg"` (default: compressed, what USB cameras deliver at full frame
    /// rate) or `"yuyv"` (uncompressed 4:2:2; the width must be even).
    #[serde(default)]
    pub pixel_format: PixelFormat,
    /// `width`: pixels, 16..=7680 (default 640).
    #[serde(default = "default_camera_width")]
    pub width: u32,
    /// `height`: pixels, 16..=4320 (default 480).
    #[serde(default = "default_camera_height")]
    pub height: u32,
    /// `fps`: frames per second asked of the driver, 1..=240 (default 30, the thesis' rate,
    /// Sec. 3.5.1).
    #[serde(default = "default_camera_fps")]
    pub fps: u32,
}

impl Default for CameraSettings {
    fn default() -> Self {
        Self {
            device: default_camera_device(),
            pixel_format: PixelFormat::default(),
            width: default_camera_width(),
            height: default_camera_height(),
            fps: default_camera_fps(),
        }
    }
}

fn default_camera_device() -> PathBuf {
    PathBuf::from("/dev/video0")
}
fn default_camera_width() -> u32 {
    640
}
fn default_camera_height() -> u32 {
    480
}
fn default_camera_fps() -> u32 {
    30
}

/// The camera's pixel format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PixelFormat {
    /// Motion JPEG (V4L2 `MJPG`).
    #[default]
    Mjpg,
    /// YUYV 4:2:2 (V4L2 `YUYV`).
    Yuyv,
}

impl PixelFormat {
    /// The name as written in the file.
    pub fn name(self) -> &'static str {
        match self {
            PixelFormat::Mjpg => "mjpg",
            PixelFormat::Yuyv => "yuyv",
        }
    }
}

/// `[clock]` as written.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClockFile {
    /// `max_wait_ms`: how long a frame waits for the reads that match it (DESIGN "Matching",
    /// thesis Eq. 3.37) before it is released with what has arrived, ms, 1..=10000 (default 500: with
    /// 40 tags on two antennas a frame's slowest stream is about 0.5 s apart, and at 250 ms nearly
    /// every frame went out by the timeout with 0.5 % of reads late; docs/BENCHMARKS.md, sync).
    #[serde(default = "default_max_wait_ms")]
    pub max_wait_ms: u64,
    /// `offset_alarm_ms`: warn when the estimated reader-minus-host clock offset exceeds this in
    /// magnitude, ms, 1..=3600000 (default 50).
    #[serde(default = "default_offset_alarm_ms")]
    pub offset_alarm_ms: u64,
}

impl Default for ClockFile {
    fn default() -> Self {
        Self {
            max_wait_ms: default_max_wait_ms(),
            offset_alarm_ms: default_offset_alarm_ms(),
        }
    }
}

fn default_max_wait_ms() -> u64 {
    500
}
fn default_offset_alarm_ms() -> u64 {
    50
}

/// `[publish]`: the iceoryx2 publish-subscribe services. The same fields as the publisher's
/// `PublishSettings`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PublishSettings {
    /// `prefix`: prepended to every service name (`tagsight/identities`, ...): printable ASCII
    /// without spaces, 1..=200 bytes, not starting with `iox2://` (default `"tagsight/"`).
    #[serde(default = "default_prefix")]
    pub prefix: String,
    /// `history`: samples a late subscriber receives on connecting, per service, 0..=1024
    /// (default 1: the latest status).
    #[serde(default = "default_history")]
    pub history: usize,
    /// `max_subscribers`: subscribers per service, 1..=1024 (default 8, iceoryx2's own).
    #[serde(default = "default_max_subscribers")]
    pub max_subscribers: usize,
}

impl Default for PublishSettings {
    fn default() -> Self {
        Self {
            prefix: default_prefix(),
            history: default_history(),
            max_subscribers: default_max_subscribers(),
        }
    }
}

fn default_prefix() -> String {
    "tagsight/".to_owned()
}
fn default_history() -> usize {
    1
}
fn default_max_subscribers() -> usize {
    8
}

/// `[logging]`: what goes to stderr (the journal, under systemd).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoggingSettings {
    /// `level`: `error`, `warn`, `info` (default), `debug`, `trace` or `off`, or a
    /// tracing-subscriber env-filter of comma-separated directives, each a level or
    /// `target=level` (`"info,llrp=debug"`). `RUST_LOG`, when set, overrides it.
    #[serde(default = "default_level")]
    pub level: String,
    /// `format`: `"text"` (default) or `"json"` (one object per line).
    #[serde(default)]
    pub format: LogFormat,
}

impl Default for LoggingSettings {
    fn default() -> Self {
        Self {
            level: default_level(),
            format: LogFormat::default(),
        }
    }
}

fn default_level() -> String {
    "info".to_owned()
}

/// The log line format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LogFormat {
    /// Human-readable lines.
    #[default]
    Text,
    /// One JSON object per line.
    Json,
}

// ---------------------------------------------------------------------------------------------
// The typed configuration
// ---------------------------------------------------------------------------------------------

/// `[clock]`, typed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClockSettings {
    /// How long a frame waits for its reads.
    pub max_wait: Duration,
    /// Warn past this reader-minus-host offset.
    pub offset_alarm: Duration,
}

/// A validated configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// The reader and how to drive it.
    pub reader: ReaderSettings,
    /// The camera, if any.
    pub camera: Option<CameraSettings>,
    /// Read/frame matching.
    pub clock: ClockSettings,
    /// The tasks, in file order; a task's position is its [`crate::results::TaskId`].
    pub tasks: Vec<Task>,
    /// The iceoryx2 services.
    pub publish: PublishSettings,
    /// Logging.
    pub logging: LoggingSettings,
}

impl Config {
    /// Reads, parses and validates a configuration file. Relative paths in it (calibration
    /// files) are taken from the file's own directory.
    ///
    /// # Errors
    /// [`ConfigError::Io`] when the file cannot be read, else as [`Config::from_toml_str`].
    pub fn load(path: impl AsRef<Path>) -> Result<Config, ConfigError> {
        let path = path.as_ref();
        let text = read_capped(path)?;
        let base = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let base = std::path::absolute(base).unwrap_or_else(|_| base.to_path_buf());
        Self::from_toml_str(&text, path, &base)
    }

    /// Parses and validates configuration text; `file` names it in errors, `base_dir` is where
    /// relative calibration paths start (and the calibration files are checked there).
    ///
    /// # Errors
    /// [`ConfigError::Syntax`] when the text is not TOML; [`ConfigError::Invalid`] with the
    /// first schema error (unknown, missing or mistyped key), or with every validation problem.
    pub fn from_toml_str(text: &str, file: &Path, base_dir: &Path) -> Result<Config, ConfigError> {
        let doc = toml_edit::ImDocument::parse(text).map_err(|e| {
            let line_col = e.span().map(|s| locate::line_col(text, s.start));
            ConfigError::Syntax {
                file: file.to_path_buf(),
                line_col,
                key: line_col.and_then(|(line, _)| locate::key_on_line(text, line)),
                message: e.message().trim().to_owned(),
            }
        })?;
        let invalid = |mut problems: Vec<Problem>| {
            for p in &mut problems {
                if p.line_col.is_none() {
                    p.line_col = locate::locate(&doc, text, &p.key);
                }
            }
            // File order; problems without a place keep their order, last.
            problems.sort_by_key(|p| p.line_col.unwrap_or((usize::MAX, usize::MAX)));
            ConfigError::Invalid {
                file: file.to_path_buf(),
                problems,
            }
        };
        let raw: ConfigFile = serde_path_to_error::deserialize(toml::Deserializer::new(text))
            .map_err(|e| {
                let mut p =
                    schema_problem(path_string(e.path()), e.inner().message(), SCHEMA_HINTS);
                p.line_col = e.inner().span().map(|s| locate::line_col(text, s.start));
                invalid(vec![p])
            })?;
        raw.validate(base_dir).map_err(invalid)
    }

    /// The configuration as a file, every default written out; parsing it again gives this
    /// configuration back. Calibration paths are written as resolved (absolute when the
    /// configuration was loaded from a file).
    pub fn to_file(&self) -> ConfigFile {
        ConfigFile {
            reader: self.reader.to_file(),
            camera: self.camera.clone(),
            clock: ClockFile {
                max_wait_ms: duration_ms(self.clock.max_wait),
                offset_alarm_ms: duration_ms(self.clock.offset_alarm),
            },
            publish: self.publish.clone(),
            logging: self.logging.clone(),
            tasks: self.tasks.iter().map(Task::to_file).collect(),
        }
    }

    /// [`Config::to_file`] as TOML text.
    ///
    /// # Errors
    /// Only if a value cannot be written as TOML (a non-finite float, which validation rejects).
    pub fn to_toml(&self) -> Result<String, toml::ser::Error> {
        toml::to_string(&self.to_file())
    }
}

pub(crate) fn duration_ms(d: Duration) -> u64 {
    u64::try_from(d.as_millis()).unwrap_or(u64::MAX)
}

/// Reads at most [`MAX_FILE_BYTES`] of `path` as UTF-8.
fn read_capped(path: &Path) -> Result<String, ConfigError> {
    let io = |source| ConfigError::Io {
        file: path.to_path_buf(),
        source,
    };
    let f = std::fs::File::open(path).map_err(io)?;
    let mut text = String::new();
    f.take(MAX_FILE_BYTES + 1)
        .read_to_string(&mut text)
        .map_err(io)?;
    if text.len() as u64 > MAX_FILE_BYTES {
        return Err(io(std::io::Error::other(format!(
            "larger than the limit of {MAX_FILE_BYTES} bytes"
        ))));
    }
    Ok(text)
}

/// What is allowed, for keys whose serde type error does not say it (the last key of the path).
const SCHEMA_HINTS: &[(&str, &str)] = &[
    (
        "address",
        "a host name or address, with an optional :port; default port 5084",
    ),
    ("antennas", "a list of R420 antenna ports 1..=4"),
    ("session", "a Gen2 session 0..=3"),
    ("tag_population", "an integer 1..=65535"),
    ("report_every_n_tags", "an integer 1..=65535"),
    (
        "hop_table_id",
        "an integer 1..=255 from the reader's capabilities",
    ),
    ("power_dbm", "dBm, 10.0..=32.5"),
    (
        "antenna_power_dbm",
        "a table of antenna port = dBm, e.g. { 1 = 30.0, 2 = 28.5 }",
    ),
    ("width", "pixels"),
    ("height", "pixels"),
    ("fps", "an integer, frames per second"),
    ("epcs", "a list of hex EPC prefixes, e.g. [\"E280\"]"),
    (
        "calibration",
        "a table of paths: camera, belt_plane, antennas, phase_offsets, orientation_model, patterns, coupling",
    ),
    ("params", "a table of the task kind's parameters"),
];

/// A serde path as a dotted key path (`tasks[1].kind`); empty for the document itself.
pub(crate) fn path_string(path: &serde_path_to_error::Path) -> String {
    use serde_path_to_error::Segment;
    let mut s = String::new();
    for seg in path.iter() {
        match seg {
            Segment::Seq { index } => s.push_str(&format!("[{index}]")),
            Segment::Map { key } => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(key);
            }
            Segment::Enum { variant } => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(variant);
            }
            Segment::Unknown => {}
        }
    }
    s
}

/// A schema error as a problem. serde names a missing key only in its message (`missing field
/// `address``) with the path of the table that lacks it; the key goes on the path, so the
/// problem names `reader.address`. `hints` adds what is allowed for some keys.
pub(crate) fn schema_problem(mut key: String, message: &str, hints: &[(&str, &str)]) -> Problem {
    let message = message.trim();
    if let Some(field) = message
        .strip_prefix("missing field `")
        .and_then(|m| m.strip_suffix('`'))
    {
        if !key.is_empty() {
            key.push('.');
        }
        key.push_str(field);
        return Problem::new(key, "missing: this key is required");
    }
    let last = locate::parse_path(&key)
        .into_iter()
        .rev()
        .find_map(|s| match s {
            locate::Step::Key(k) => Some(k),
            locate::Step::Index(_) => None,
        })
        .unwrap_or_default();
    let hint = hints
        .iter()
        .find(|(k, _)| *k == last)
        .map(|(_, h)| format!(" ({h})"))
        .unwrap_or_default();
    Problem::new(key, format!("{message}{hint}"))
}

impl ConfigFile {
    /// Checks every value and builds the typed configuration; `base_dir` resolves relative
    /// calibration paths, which must name readable files.
    ///
    /// # Errors
    /// Every problem found, each with its key (line and column are filled in by the caller).
    pub fn validate(&self, base_dir: &Path) -> Result<Config, Vec<Problem>> {
        let mut c = Check::default();
        let reader = self.reader.validate(&mut c, base_dir);
        if let Some(cam) = &self.camera {
            validate_camera(cam, &mut c);
        }
        let clock = ClockSettings {
            max_wait: Duration::from_millis(self.clock.max_wait_ms),
            offset_alarm: Duration::from_millis(self.clock.offset_alarm_ms),
        };
        c.range_u64("clock.max_wait_ms", self.clock.max_wait_ms, 1, 10_000);
        c.range_u64(
            "clock.offset_alarm_ms",
            self.clock.offset_alarm_ms,
            1,
            3_600_000,
        );
        validate_publish(&self.publish, &mut c);
        validate_logging(&self.logging, &mut c);
        let tasks = task::validate_tasks(
            &self.tasks,
            &task::Context {
                reader_antennas: &reader.antennas,
                has_camera: self.camera.is_some(),
                base_dir,
            },
            &mut c,
        );
        if c.problems.is_empty() {
            Ok(Config {
                reader,
                camera: self.camera.clone(),
                clock,
                tasks,
                publish: self.publish.clone(),
                logging: self.logging.clone(),
            })
        } else {
            Err(c.problems)
        }
    }
}

fn validate_camera(cam: &CameraSettings, c: &mut Check) {
    if !cam.device.is_absolute() {
        c.push(
            "camera.device",
            format!(
                "must be an absolute device path such as /dev/video0, got {:?}",
                cam.device.display().to_string()
            ),
        );
    }
    c.range_u64("camera.width", u64::from(cam.width), 16, 7680);
    c.range_u64("camera.height", u64::from(cam.height), 16, 4320);
    c.range_u64("camera.fps", u64::from(cam.fps), 1, 240);
    if cam.pixel_format == PixelFormat::Yuyv && !cam.width.is_multiple_of(2) {
        c.push(
            "camera.width",
            format!(
                "must be even for pixel_format \"yuyv\" (4:2:2 pairs pixels), got {}",
                cam.width
            ),
        );
    }
}

fn validate_publish(p: &PublishSettings, c: &mut Check) {
    let bad_char = p.prefix.chars().find(|ch| !ch.is_ascii_graphic());
    if p.prefix.is_empty() || p.prefix.len() > 200 {
        c.push(
            "publish.prefix",
            format!("must be 1..=200 bytes long, got {}", p.prefix.len()),
        );
    } else if let Some(ch) = bad_char {
        c.push(
            "publish.prefix",
            format!(
                "must be printable ASCII without spaces, got {ch:?} in {:?}",
                p.prefix
            ),
        );
    } else if p.prefix.starts_with("iox2://") {
        c.push(
            "publish.prefix",
            "must not start with \"iox2://\" (iceoryx2 reserves it for its own services)",
        );
    }
    c.range_u64("publish.history", p.history as u64, 0, 1024);
    c.range_u64("publish.max_subscribers", p.max_subscribers as u64, 1, 1024);
}

/// Log levels a `logging.level` directive may name.
const LEVELS: &[&str] = &["off", "error", "warn", "info", "debug", "trace"];

fn validate_logging(l: &LoggingSettings, c: &mut Check) {
    let allowed = "a level (error, warn, info, debug, trace, off) or comma-separated \
                   directives each a level or target=level, e.g. \"info,llrp=debug\"";
    if l.level.trim().is_empty() {
        c.push("logging.level", format!("must be {allowed}, got \"\""));
        return;
    }
    // tracing's filter syntax takes a bare word as a target name, so a misspelt level
    // ("inof") would pass it silently: every directive must be a level or contain '='.
    let bad = l.level.split(',').map(str::trim).find(|d| {
        !(LEVELS.contains(&d.to_ascii_lowercase().as_str())
            || (d.contains('=') && !d.starts_with('=')))
    });
    if let Some(d) = bad {
        c.push("logging.level", format!("directive {d:?} is not {allowed}"));
    } else if let Err(e) = tracing_subscriber::EnvFilter::try_new(&l.level) {
        c.push(
            "logging.level",
            format!("{e}: must be {allowed}, got {:?}", l.level),
        );
    }
}

/// Everything about a configuration a person checks at a glance: one line per section.
impl fmt::Display for Config {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let r = &self.reader;
        let ants = join(&r.antennas);
        write!(
            f,
            "reader   {}; antennas {ants}; mode {}; search {}; session {}; power ",
            r.addr(),
            r.mode,
            r.search_mode.name(),
            r.session,
        )?;
        match r.power_dbm {
            Some(p) => write!(f, "{p} dBm")?,
            None => write!(f, "reader maximum")?,
        }
        for (a, p) in &r.antenna_power_dbm {
            write!(f, ", antenna {a} {p} dBm")?;
        }
        match r.expected_region {
            Some(reg) => write!(f, "; region {}", reg.name())?,
            None => write!(f, "; region not checked")?,
        }
        match &r.tls {
            Some(t) => writeln!(f, "; {}", t.summary())?,
            None => writeln!(f, "; plain TCP (no TLS)")?,
        }
        match &self.camera {
            Some(c) => writeln!(
                f,
                "camera   {} {} {}x{} @ {} fps",
                c.device.display(),
                c.pixel_format.name(),
                c.width,
                c.height,
                c.fps
            )?,
            None => writeln!(f, "camera   none (RFID only)")?,
        }
        writeln!(
            f,
            "clock    frames wait up to {} ms for reads; offset alarm at {} ms",
            duration_ms(self.clock.max_wait),
            duration_ms(self.clock.offset_alarm)
        )?;
        writeln!(f, "tasks    {}", self.tasks.len())?;
        for t in &self.tasks {
            let epcs = if t.epcs.is_empty() {
                "all EPCs".to_owned()
            } else {
                format!("EPCs {}", join(&t.epcs))
            };
            writeln!(
                f,
                "  [{}] {} ({}): antennas {}; {epcs}",
                t.id,
                t.name,
                t.kind().name(),
                join(&t.antennas)
            )?;
        }
        writeln!(
            f,
            "publish  {}*; history {}; up to {} subscribers",
            self.publish.prefix, self.publish.history, self.publish.max_subscribers
        )?;
        write!(
            f,
            "logging  {} ({})",
            self.logging.level,
            match self.logging.format {
                LogFormat::Text => "text",
                LogFormat::Json => "json",
            }
        )
    }
}

fn join<T: fmt::Display>(v: &[T]) -> String {
    v.iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join(",")
}

/// Per-antenna map keys as written (`"1"`), for [`ReaderFile::antenna_power_dbm`].
pub(crate) fn antenna_keys(m: &BTreeMap<u16, f64>) -> BTreeMap<String, f64> {
    m.iter().map(|(k, v)| (k.to_string(), *v)).collect()
}

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_tls;
