//! `manifest.toml`: what a session directory is and which format it is written in.
//!
//! ```toml
//! format_version = 3          # the session format the writer used
//! min_reader_version = 1      # the oldest replay format version that reads it correctly
//! scene = "scenes/conveyor.toml"  # simulated sessions: the scene file (absent for real captures)
//! seed = 7                    # simulated sessions: the simulator's seed (absent for real captures)
//! origin = "recorded"         # format 2, recorded sessions: how the session came to be
//! reader = "192.0.2.10:5084"  # format 2, recorded sessions: the reader's address
//! camera = "/dev/video0"      # format 2, recorded sessions: the camera device
//! camera_mode = "MJPG 640x480 at 30 fps"  # format 2, recorded sessions: the mode it was set to
//! capture_bytes = 48213       # format 3: the length of reader.pcap when the session was written
//! capture_crc32 = "9a3c01fe"  # format 3: its CRC-32 (IEEE), 8 hex digits
//! overrides = ["seed=7", "world.belt.speed_mps=0.3"]  # format 4, simulated sessions: every --set
//! tagsight_version = "0.1.0"  # the tagsight that wrote the session
//! created_utc = 2025-03-01T12:00:00Z  # when it was written (a TOML offset date-time)
//! ```
//!
//! Format history: 1, the keys above but `origin`, `reader`, `camera` and `camera_mode`; 2
//! (`tagsight record`) added those four, all optional, so a format 2 file is written with
//! `min_reader_version = 1` ([`WRITTEN_MIN_READER`]): a format 1 reader reads it, ignoring them.
//! 3 added `capture_bytes` and `capture_crc32`, optional too: they bind the manifest to its
//! capture, so that a `reader.pcap` copied in from another session is refused
//! ([`Manifest::check_capture`]); a recording cut short has none (its manifest is written
//! first), and neither has a session of format 1 or 2. 4 added `overrides`, optional: every
//! `--set KEY=VALUE` (with `--seed` and `--duration` as the `--set`s they stand for) a simulated
//! session was made with, in the order applied, so that a session says how it was made; the
//! effective scene itself is beside it as `scene.toml`.
//!
//! Versioning (as in `shared/docs/STYLE.md`, "Versioned file formats"): this build writes
//! [`FORMAT_VERSION`] and reads formats [`MIN_SUPPORTED_FORMAT`] to [`FORMAT_VERSION`]. A file
//! whose `format_version` is older than [`MIN_SUPPORTED_FORMAT`] is refused. A file written in
//! a newer format is read only when its writer declared it readable by this build
//! (`min_reader_version <= FORMAT_VERSION`: the newer format only added what an older reader
//! may ignore); otherwise it is refused. Unknown keys are errors in a format this build knows
//! (a typo must not pass silently) and ignored in a newer one (they are what it added).

use std::path::Path;

use toml::value::{Date, Datetime, Offset, Time};

use super::error::ReplayError;
use crate::model::Timestamp;

/// The session format this build writes, and the newest it reads.
pub const FORMAT_VERSION: u32 = 4;
/// The oldest session format this build reads.
pub const MIN_SUPPORTED_FORMAT: u32 = 1;
/// The `min_reader_version` this build writes: formats 2 to 4 only added optional keys,
/// which a format 1 reader may ignore.
pub const WRITTEN_MIN_READER: u32 = 1;

// The supported range is non-empty and excludes 0 (what a file with no version would say).
const _: () = assert!(MIN_SUPPORTED_FORMAT >= 1);
const _: () = assert!(MIN_SUPPORTED_FORMAT <= FORMAT_VERSION);
// What is written claims a reader version that exists and that this build itself satisfies.
const _: () = assert!(WRITTEN_MIN_READER >= 1 && WRITTEN_MIN_READER <= FORMAT_VERSION);

/// Largest manifest read, bytes: a manifest is a handful of lines.
pub const MAX_MANIFEST_BYTES: u64 = 64 * 1024;

/// The keys of this format, in the order they are written.
const KEYS: [&str; 13] = [
    "format_version",
    "min_reader_version",
    "scene",
    "seed",
    "origin",
    "reader",
    "camera",
    "camera_mode",
    "capture_bytes",
    "capture_crc32",
    "overrides",
    "tagsight_version",
    "created_utc",
];

/// `origin` of a session written by `tagsight record`.
pub const ORIGIN_RECORDED: &str = "recorded";

/// The contents of `manifest.toml`.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct Manifest {
    /// The session format the file was written in.
    pub format_version: u32,
    /// The oldest replay format version that reads it correctly.
    pub min_reader_version: u32,
    /// The scene file a simulated session was made from; `None` for a real capture.
    pub scene: Option<String>,
    /// The simulator's seed; `None` for a real capture.
    pub seed: Option<u64>,
    /// How the session came to be: [`ORIGIN_RECORDED`] for `tagsight record`; `None` when
    /// the writer did not say (simulated sessions say it with `scene` and `seed`).
    pub origin: Option<String>,
    /// The reader's address, for a recorded session.
    pub reader: Option<String>,
    /// The camera device, for a recorded session.
    pub camera: Option<String>,
    /// The mode the camera was set to (`MJPG 640x480 at 30 fps`), for a recorded session.
    pub camera_mode: Option<String>,
    /// The capture's length and CRC-32 when the session was written (format 3), binding the
    /// manifest to its `reader.pcap`.
    pub capture: Option<CaptureDigest>,
    /// Every `--set KEY=VALUE` a simulated session was made with, in the order applied
    /// (format 4); empty for a recorded session or one made without overrides.
    pub overrides: Vec<String>,
    /// The tagsight version that wrote the session.
    pub tagsight_version: String,
    /// When the session was written.
    pub created_utc: Timestamp,
}

/// A capture file's length and CRC-32 (IEEE 802.3, as `crc32fast` computes it).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct CaptureDigest {
    /// Bytes.
    pub bytes: u64,
    /// CRC-32 of all of them.
    pub crc32: u32,
}

impl CaptureDigest {
    /// The digest of `data`.
    pub fn of(data: &[u8]) -> Self {
        Self {
            bytes: data.len() as u64,
            crc32: crc32fast::hash(data),
        }
    }
}

impl Manifest {
    /// `Ok` when the manifest names no capture digest or `actual` matches it.
    ///
    /// # Errors
    /// The words of the mismatch: a capture from another session, or one changed since.
    pub fn check_capture(&self, actual: CaptureDigest) -> Result<(), String> {
        match self.capture {
            Some(want) if want != actual => Err(format!(
                "the capture is not the one this manifest was written with ({} bytes, CRC-32 \
                 {:08x}; the manifest says {} bytes, CRC-32 {:08x}): a reader.pcap from another \
                 session, or one changed since",
                actual.bytes, actual.crc32, want.bytes, want.crc32
            )),
            _ => Ok(()),
        }
    }

    /// A manifest of this build's format, written now by this tagsight version.
    pub fn new(scene: Option<String>, seed: Option<u64>, created_utc: Timestamp) -> Self {
        Self {
            format_version: FORMAT_VERSION,
            min_reader_version: WRITTEN_MIN_READER,
            scene,
            seed,
            origin: None,
            reader: None,
            camera: None,
            camera_mode: None,
            capture: None,
            overrides: Vec::new(),
            tagsight_version: env!("CARGO_PKG_VERSION").to_owned(),
            created_utc,
        }
    }

    /// The manifest of a session recorded from the reader at `reader` and the camera
    /// `camera` set to `camera_mode`, started at `created_utc`.
    pub fn recorded(
        reader: String,
        camera: String,
        camera_mode: String,
        created_utc: Timestamp,
    ) -> Self {
        Self {
            origin: Some(ORIGIN_RECORDED.to_owned()),
            reader: Some(reader),
            camera: Some(camera),
            camera_mode: Some(camera_mode),
            ..Self::new(None, None, created_utc)
        }
    }

    /// Binds the manifest to the capture file at `pcap` (its length and CRC-32), to be written
    /// once the capture is complete.
    ///
    /// # Errors
    /// The file cannot be read (or is over the capture cap).
    pub fn bind_capture(&mut self, pcap: &Path) -> std::io::Result<()> {
        let data = crate::bounded_read::read_capped(pcap, llrp::capture::MAX_CAPTURE_BYTES)?
            .map_err(|t| {
                std::io::Error::new(
                    std::io::ErrorKind::InvalidData,
                    format!("{} bytes, over the capture cap", t.size),
                )
            })?;
        self.capture = Some(CaptureDigest::of(&data));
        Ok(())
    }

    /// The manifest as TOML text, in the layout the module docs show.
    pub fn to_toml(&self) -> String {
        let mut t = toml::Table::new();
        t.insert("format_version".into(), self.format_version.into());
        t.insert("min_reader_version".into(), self.min_reader_version.into());
        if let Some(s) = &self.scene {
            t.insert("scene".into(), s.clone().into());
        }
        if let Some(s) = self.seed {
            // TOML integers are i64; a larger seed is written as a string, which `parse`
            // refuses, so keep seeds below 2^63.
            t.insert(
                "seed".into(),
                i64::try_from(s).map_or_else(|_| s.to_string().into(), toml::Value::from),
            );
        }
        for (k, v) in [
            ("origin", &self.origin),
            ("reader", &self.reader),
            ("camera", &self.camera),
            ("camera_mode", &self.camera_mode),
        ] {
            if let Some(v) = v {
                t.insert(k.into(), v.clone().into());
            }
        }
        if let Some(c) = self.capture {
            // Lengths past i64::MAX cannot be (a capture is capped at 1 GiB).
            t.insert(
                "capture_bytes".into(),
                i64::try_from(c.bytes).unwrap_or(i64::MAX).into(),
            );
            t.insert("capture_crc32".into(), format!("{:08x}", c.crc32).into());
        }
        if !self.overrides.is_empty() {
            t.insert("overrides".into(), self.overrides.clone().into());
        }
        t.insert(
            "tagsight_version".into(),
            self.tagsight_version.clone().into(),
        );
        t.insert(
            "created_utc".into(),
            toml::Value::Datetime(datetime_of(self.created_utc)),
        );
        // Written key by key so the order is the documented one, not the table's.
        KEYS.iter()
            .filter_map(|k| {
                t.get(*k).map(|v| match v {
                    // A bare date-time, not toml's private serde wrapper that `Value`'s
                    // Display writes for it.
                    toml::Value::Datetime(d) => format!("{k} = {d}\n"),
                    v => format!("{k} = {v}\n"),
                })
            })
            .collect()
    }

    /// Parses and checks a manifest; `path` is only used in errors.
    ///
    /// # Errors
    /// [`ReplayError::Manifest`] for a syntax error (with its line), a missing key, a value of
    /// the wrong type or range, or an unknown key (each naming the key);
    /// [`ReplayError::UnsupportedFormat`] for a format this build does not read (module docs).
    pub fn parse(path: &Path, text: &str) -> Result<Self, ReplayError> {
        let err = |key: Option<&str>, expected: String| ReplayError::Manifest {
            path: path.to_path_buf(),
            key: key.map(str::to_owned),
            line: None,
            expected,
        };
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
            let line = e
                .span()
                .map(|s| 1 + text.get(..s.start).map_or(0, |t| t.matches('\n').count()));
            ReplayError::Manifest {
                path: path.to_path_buf(),
                key: None,
                line,
                expected: format!("not valid TOML: {}", e.message()),
            }
        })?;
        let int = |key: &'static str| -> Result<Option<i64>, ReplayError> {
            match table.get(key) {
                None => Ok(None),
                Some(toml::Value::Integer(i)) => Ok(Some(*i)),
                Some(v) => Err(err(
                    Some(key),
                    format!("expected an integer, found {}", v.type_str()),
                )),
            }
        };
        let string = |key: &'static str| -> Result<Option<String>, ReplayError> {
            match table.get(key) {
                None => Ok(None),
                Some(toml::Value::String(s)) => Ok(Some(s.clone())),
                Some(v) => Err(err(
                    Some(key),
                    format!("expected a string, found {}", v.type_str()),
                )),
            }
        };
        let required = |key: &'static str, what: &str| err(Some(key), format!("missing: {what}"));

        let format_version = int("format_version")?
            .ok_or_else(|| required("format_version", "the session format version, an integer"))?;
        let min_reader_version = int("min_reader_version")?.ok_or_else(|| {
            required(
                "min_reader_version",
                "the oldest format version that reads this session, an integer",
            )
        })?;
        let unsupported = |key, found, hint| ReplayError::UnsupportedFormat {
            path: path.to_path_buf(),
            key,
            found,
            min: MIN_SUPPORTED_FORMAT,
            max: FORMAT_VERSION,
            hint,
        };
        if format_version < i64::from(MIN_SUPPORTED_FORMAT) {
            return Err(unsupported(
                "format_version",
                format_version,
                "; rewrite the session with a tagsight that still reads it",
            ));
        }
        if min_reader_version < 1 || min_reader_version > format_version {
            return Err(err(
                Some("min_reader_version"),
                format!(
                    "expected 1 to format_version ({format_version}), found {min_reader_version}"
                ),
            ));
        }
        if min_reader_version > i64::from(FORMAT_VERSION) {
            return Err(unsupported(
                "min_reader_version",
                min_reader_version,
                "; the session needs a newer tagsight",
            ));
        }
        let newer = format_version > i64::from(FORMAT_VERSION);
        if !newer {
            if let Some(k) = table.keys().find(|k| !KEYS.contains(&k.as_str())) {
                return Err(err(
                    Some(k),
                    format!("unknown key; expected one of {}", KEYS.join(", ")),
                ));
            }
        }
        let seed = match int("seed")? {
            None => None,
            Some(s) => Some(u64::try_from(s).map_err(|_| {
                err(
                    Some("seed"),
                    format!("expected a non-negative integer, found {s}"),
                )
            })?),
        };
        let tagsight_version = string("tagsight_version")?.ok_or_else(|| {
            required(
                "tagsight_version",
                "the version of tagsight that wrote the session",
            )
        })?;
        let created_utc = match table.get("created_utc") {
            None => {
                return Err(required(
                    "created_utc",
                    "when the session was written, e.g. 2025-03-01T12:00:00Z",
                ))
            }
            Some(toml::Value::Datetime(d)) => timestamp_of(d).map_err(|why| {
                err(
                    Some("created_utc"),
                    format!("expected an offset date-time such as 2025-03-01T12:00:00Z: {why}"),
                )
            })?,
            Some(v) => {
                return Err(err(
                    Some("created_utc"),
                    format!(
                        "expected an offset date-time such as 2025-03-01T12:00:00Z (unquoted), \
                         found {}",
                        v.type_str()
                    ),
                ))
            }
        };
        let capture = match (int("capture_bytes")?, string("capture_crc32")?) {
            (None, None) => None,
            (Some(bytes), Some(hex)) => {
                let bytes = u64::try_from(bytes).map_err(|_| {
                    err(
                        Some("capture_bytes"),
                        format!("expected a non-negative integer, found {bytes}"),
                    )
                })?;
                let crc32 = (hex.len() == 8)
                    .then(|| u32::from_str_radix(&hex, 16).ok())
                    .flatten()
                    .ok_or_else(|| {
                        err(
                            Some("capture_crc32"),
                            format!("expected 8 hex digits, found {hex:?}"),
                        )
                    })?;
                Some(CaptureDigest { bytes, crc32 })
            }
            (Some(_), None) => {
                return Err(required("capture_crc32", "with capture_bytes, the CRC-32"))
            }
            (None, Some(_)) => {
                return Err(required("capture_bytes", "with capture_crc32, the length"))
            }
        };
        let overrides = match table.get("overrides") {
            None => Vec::new(),
            Some(toml::Value::Array(items)) => items
                .iter()
                .enumerate()
                .map(|(i, v)| match v {
                    toml::Value::String(s) => Ok(s.clone()),
                    v => Err(err(
                        Some("overrides"),
                        format!(
                            "expected an array of \"KEY=VALUE\" strings; item {} is {}",
                            i + 1,
                            v.type_str()
                        ),
                    )),
                })
                .collect::<Result<_, _>>()?,
            Some(v) => {
                return Err(err(
                    Some("overrides"),
                    format!(
                        "expected an array of \"KEY=VALUE\" strings, found {}",
                        v.type_str()
                    ),
                ))
            }
        };
        Ok(Self {
            // Both are in 1..=format_version, and format_version fits: checked above against
            // the supported range or below i64::MAX; u32 holds every version worth naming.
            format_version: u32::try_from(format_version).unwrap_or(u32::MAX),
            min_reader_version: u32::try_from(min_reader_version).unwrap_or(u32::MAX),
            scene: string("scene")?,
            seed,
            origin: string("origin")?,
            reader: string("reader")?,
            camera: string("camera")?,
            camera_mode: string("camera_mode")?,
            capture,
            overrides,
            tagsight_version,
            created_utc,
        })
    }
}

const NS_PER_DAY: i64 = 86_400 * 1_000_000_000;

/// Days since 1970-01-01 of a proleptic Gregorian date (H. Hinnant's `days_from_civil`).
fn days_from_civil(y: i64, m: i64, d: i64) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m + 9) % 12; // March = 0
    let doy = (153 * mp + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// The date of a day count since 1970-01-01 (H. Hinnant's `civil_from_days`).
fn civil_from_days(z: i64) -> (i64, i64, i64) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    (
        if m <= 2 {
            yoe + era * 400 + 1
        } else {
            yoe + era * 400
        },
        m,
        d,
    )
}

/// A TOML offset date-time as nanoseconds since the Unix epoch.
fn timestamp_of(d: &Datetime) -> Result<Timestamp, &'static str> {
    let (Some(date), Some(time), Some(offset)) = (d.date, d.time, d.offset) else {
        return Err("it needs a date, a time and an offset (Z for UTC)");
    };
    let offset_min = match offset {
        Offset::Z => 0,
        Offset::Custom { minutes } => i64::from(minutes),
    };
    let days = days_from_civil(
        i64::from(date.year),
        i64::from(date.month),
        i64::from(date.day),
    );
    let secs = i64::from(time.hour) * 3600 + i64::from(time.minute) * 60 - offset_min * 60
        + i64::from(time.second);
    days.checked_mul(NS_PER_DAY)
        .and_then(|ns| ns.checked_add(secs.checked_mul(1_000_000_000)?))
        .and_then(|ns| ns.checked_add(i64::from(time.nanosecond)))
        .ok_or("outside the years 1678 to 2261 that a nanosecond timestamp holds")
}

/// A timestamp as a TOML offset date-time in UTC.
fn datetime_of(t: Timestamp) -> Datetime {
    let days = t.div_euclid(NS_PER_DAY);
    let ns = t.rem_euclid(NS_PER_DAY);
    let (y, m, d) = civil_from_days(days);
    let secs = ns / 1_000_000_000;
    // Every value below is in range by construction (a day has < 86 400 s, an i64 of ns spans
    // years 1677..2262); the fallbacks are never taken.
    Datetime {
        date: Some(Date {
            year: u16::try_from(y).unwrap_or(1970),
            month: u8::try_from(m).unwrap_or(1),
            day: u8::try_from(d).unwrap_or(1),
        }),
        time: Some(Time {
            hour: u8::try_from(secs / 3600).unwrap_or(0),
            minute: u8::try_from(secs / 60 % 60).unwrap_or(0),
            second: u8::try_from(secs % 60).unwrap_or(0),
            nanosecond: u32::try_from(ns % 1_000_000_000).unwrap_or(0),
        }),
        offset: Some(Offset::Z),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Manifest, ReplayError> {
        Manifest::parse(Path::new("s/manifest.toml"), text)
    }

    const GOOD: &str = "format_version = 1\nmin_reader_version = 1\nscene = \"conveyor.toml\"\n\
                        seed = 7\ntagsight_version = \"0.1.0\"\n\
                        created_utc = 2025-03-01T12:00:00.5Z\n";

    #[test]
    fn a_good_manifest_parses() {
        let m = parse(GOOD).unwrap();
        assert_eq!(m.format_version, 1);
        assert_eq!(m.scene.as_deref(), Some("conveyor.toml"));
        assert_eq!(m.seed, Some(7));
        // 2025-03-01T12:00:00Z is 1740830400 s after the epoch.
        assert_eq!(m.created_utc, 1_740_830_400_500_000_000);
    }

    #[test]
    fn manifest_round_trips_through_toml() {
        for t in [
            0,
            1_740_830_400_123_456_789,
            -86_400_000_000_001,
            951_782_400 * 1_000_000_000,
        ] {
            let m = Manifest::new(Some("a \"b\".toml".into()), Some(3), t);
            let text = m.to_toml();
            assert!(
                text.starts_with("format_version = 4\nmin_reader_version = 1\n"),
                "{text}"
            );
            assert_eq!(parse(&text).unwrap(), m, "{text}");
        }
        let real = Manifest::new(None, None, 0);
        assert_eq!(parse(&real.to_toml()).unwrap(), real);
        let recorded = Manifest::recorded(
            "192.0.2.10:5084".into(),
            "/dev/video0".into(),
            "MJPG 640x480 at 30 fps".into(),
            1_740_830_400_000_000_000,
        );
        let text = recorded.to_toml();
        assert!(
            text.contains("origin = \"recorded\"\nreader = \"192.0.2.10:5084\"\n"),
            "{text}"
        );
        assert_eq!(parse(&text).unwrap(), recorded);
        // Bound to a capture: both keys written, read back, and checked.
        let mut bound = recorded.clone();
        bound.capture = Some(CaptureDigest::of(b"123456789"));
        let text = bound.to_toml();
        // CRC-32 (IEEE) of "123456789" is the standard check value cbf43926.
        assert!(
            text.contains("capture_bytes = 9\ncapture_crc32 = \"cbf43926\"\n"),
            "{text}"
        );
        let back = parse(&text).unwrap();
        assert_eq!(back, bound);
        assert!(back.check_capture(CaptureDigest::of(b"123456789")).is_ok());
        assert!(back.check_capture(CaptureDigest::of(b"12345678")).is_err());
        assert!(recorded.check_capture(CaptureDigest::of(b"x")).is_ok());
        let half = text.replace("capture_crc32 = \"cbf43926\"\n", "");
        assert!(parse(&half).is_err());
        let bad = text.replace("cbf43926", "cbf4392");
        assert!(parse(&bad).is_err());
    }

    #[test]
    fn a_format_1_manifest_still_reads_and_a_format_1_reader_reads_ours() {
        // Format 1, as written before `record` existed.
        let v1 = GOOD;
        let m = parse(v1).unwrap();
        assert_eq!((m.format_version, m.origin.as_deref()), (1, None));
        // Ours says a format 1 reader may read it: the rule a format 1 build applies is
        // min_reader_version <= 1, and it ignores keys it does not know in a newer format.
        let ours = Manifest::recorded("r:5084".into(), "/dev/v".into(), "m".into(), 0);
        assert_eq!(ours.min_reader_version, 1);
        assert!(ours.format_version > 1);
    }

    #[test]
    fn a_newer_format_is_refused_unless_declared_readable() {
        let newer = GOOD.replace(
            "format_version = 1\nmin_reader_version = 1",
            "format_version = 5\nmin_reader_version = 5",
        );
        let e = parse(&newer).unwrap_err();
        assert!(
            matches!(
                e,
                ReplayError::UnsupportedFormat {
                    key: "min_reader_version",
                    found: 5,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("needs a newer tagsight"), "{e}");
        // Version 5 that says version 1 readers can read it: accepted, its new key ignored.
        let additive = GOOD.replace("format_version = 1", "format_version = 5") + "lens = \"x\"\n";
        assert_eq!(parse(&additive).unwrap().format_version, 5);
    }

    #[test]
    fn an_older_format_than_supported_is_refused() {
        let old = GOOD.replace(
            "format_version = 1\nmin_reader_version = 1",
            "format_version = 0\nmin_reader_version = 0",
        );
        let e = parse(&old).unwrap_err();
        assert!(
            matches!(
                e,
                ReplayError::UnsupportedFormat {
                    key: "format_version",
                    found: 0,
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn errors_name_the_key() {
        let cases = [
            (GOOD.replace("seed = 7", "seed = \"7\""), "seed"),
            (GOOD.replace("seed = 7", "seed = -1"), "seed"),
            (
                GOOD.replace(
                    "created_utc = 2025-03-01T12:00:00.5Z",
                    "created_utc = \"2025\"",
                ),
                "created_utc",
            ),
            (
                GOOD.replace(
                    "created_utc = 2025-03-01T12:00:00.5Z",
                    "created_utc = 2025-03-01",
                ),
                "created_utc",
            ),
            (
                GOOD.replace("tagsight_version = \"0.1.0\"\n", ""),
                "tagsight_version",
            ),
            (GOOD.replace("format_version = 1\n", ""), "format_version"),
            (GOOD.to_owned() + "sede = 1\n", "sede"),
        ];
        for (text, key) in cases {
            match parse(&text) {
                Err(ReplayError::Manifest { key: Some(k), .. }) => assert_eq!(k, key, "{text}"),
                other => panic!("{text}: {other:?}"),
            }
        }
    }

    #[test]
    fn overrides_round_trip_in_order_and_bad_ones_name_the_key() {
        let mut m = Manifest::new(Some("conveyor".into()), Some(3), 0);
        m.overrides = vec![
            "seed=3".into(),
            "belt.speed_m_s=0.3".into(),
            "reflectors = [\"a\"]".into(),
        ];
        let text = m.to_toml();
        assert!(
            text.contains("overrides = [\"seed=3\", \"belt.speed_m_s=0.3\""),
            "{text}"
        );
        assert_eq!(parse(&text).unwrap(), m, "{text}");
        // None: the key is not written at all, and a file without it reads as none.
        assert!(!Manifest::new(None, None, 0).to_toml().contains("overrides"));
        for bad in ["overrides = \"seed=3\"\n", "overrides = [\"a=1\", 2]\n"] {
            match parse(&(GOOD.to_owned() + bad)) {
                Err(ReplayError::Manifest { key: Some(k), .. }) => assert_eq!(k, "overrides"),
                other => panic!("{bad}: {other:?}"),
            }
        }
    }

    #[test]
    fn a_syntax_error_names_the_line() {
        let e = parse("format_version = 1\nmin_reader_version = = 1\n").unwrap_err();
        assert!(
            matches!(e, ReplayError::Manifest { line: Some(2), .. }),
            "{e:?}"
        );
    }
}
