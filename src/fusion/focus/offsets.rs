//! The hardware phase offset table: `φ_h*(A, f) = mod(φ_l + φ_T, π)` per reader antenna port
//! and hop-table channel (thesis Eq. 3.34–3.35), as the calibration writes it and RF-Focus
//! removes it from every read (Eq. 3.38).
//!
//! Stored as TOML or JSON, one entry per (antenna, channel), each with the carrier frequency
//! it was measured at, so that a table calibrated with one hop table is not silently applied
//! under another (a lookup at a different frequency finds nothing):
//!
//! ```toml
//! format = 1
//! example = true        # optional: an example made from a simulated session (`example()`)
//! [[offset]]
//! antenna = 1
//! channel = 1
//! frequency_hz = 920625000.0
//! offset_rad = 1.172
//! ```
//!
//! A file is outside input: it is checked on load (format, finite values, positive frequency,
//! no duplicate key) and every problem is named with the entry's position.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::phase::{is_valid_frequency, wrap_pi};

/// The file format this code writes and reads.
pub const OFFSET_TABLE_FORMAT: u32 = 1;

/// Largest table file read, bytes.
pub const MAX_OFFSET_FILE_BYTES: u64 = 4 << 20;
/// How far a read's carrier may be from the frequency an entry was measured at, Hz, and
/// still use it (hop-table channels are ≥ 250 kHz apart).
pub const FREQUENCY_MATCH_TOLERANCE_HZ: f64 = 1_000.0;

/// One calibrated offset.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OffsetEntry {
    /// Reader antenna port, 1-based.
    pub antenna: u16,
    /// Hop-table channel, 1-based (LLRP ChannelIndex).
    pub channel: u16,
    /// The carrier frequency of that channel when it was calibrated, Hz.
    pub frequency_hz: f64,
    /// `φ_h*` in `[0, π)`, radians (values outside are reduced mod π on load).
    pub offset_rad: f64,
}

/// Per-antenna, per-channel hardware phase offsets (module doc).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "OffsetFile", into = "OffsetFile")]
pub struct PhaseOffsetTable {
    entries: BTreeMap<(u16, u16), OffsetEntry>,
    example: bool,
}

/// The on-disk shape.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct OffsetFile {
    format: u32,
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    example: bool,
    #[serde(default, rename = "offset")]
    offsets: Vec<OffsetEntry>,
}

/// Why a table could not be built or loaded.
#[derive(Debug, thiserror::Error)]
pub enum OffsetTableError {
    /// The TOML did not parse into the schema (the message names the line and key).
    #[error("phase offset table (TOML): {0}")]
    Toml(#[from] toml::de::Error),
    /// The JSON did not parse into the schema (the message names line and column).
    #[error("phase offset table (JSON): {0}")]
    Json(#[from] serde_json::Error),
    /// Serialising to TOML failed (not expected for a valid table).
    #[error("phase offset table: cannot write TOML: {0}")]
    WriteToml(#[from] toml::ser::Error),
    /// A value is out of its domain.
    #[error("phase offset table: {0}")]
    Invalid(String),
    /// The file could not be read or written.
    #[error("phase offset table {}: {source}", path.display())]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

impl PhaseOffsetTable {
    /// An empty table.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds or replaces the entry for `(antenna, channel)`; the offset is reduced mod π.
    ///
    /// # Errors
    /// [`OffsetTableError::Invalid`] for a non-finite offset or an invalid frequency.
    pub fn insert(&mut self, entry: OffsetEntry) -> Result<(), OffsetTableError> {
        let entry = checked(entry).map_err(OffsetTableError::Invalid)?;
        self.entries.insert((entry.antenna, entry.channel), entry);
        Ok(())
    }

    /// Whether this is an example table (`example = true` in the file: made from a simulated
    /// session by `tagsight calibrate all`), not a calibration of the user's own reader.
    pub fn example(&self) -> bool {
        self.example
    }

    /// Marks (or unmarks) the table as an example ([`Self::example`]).
    pub fn set_example(&mut self, example: bool) {
        self.example = example;
    }

    /// The entry for `(antenna, channel)`, or `None` when the table lacks it.
    pub fn get(&self, antenna: u16, channel: u16) -> Option<&OffsetEntry> {
        self.entries.get(&(antenna, channel))
    }

    /// `φ_h*(A, f)` for a read on `antenna`, `channel` at `frequency_hz`: `None` when the table
    /// lacks the channel or measured it at a frequency more than
    /// [`FREQUENCY_MATCH_TOLERANCE_HZ`] away (another hop table).
    pub fn offset(&self, antenna: u16, channel: u16, frequency_hz: f64) -> Option<f64> {
        self.get(antenna, channel)
            .filter(|e| (e.frequency_hz - frequency_hz).abs() <= FREQUENCY_MATCH_TOLERANCE_HZ)
            .map(|e| e.offset_rad)
    }

    /// Every entry, ordered by (antenna, channel).
    pub fn entries(&self) -> impl Iterator<Item = &OffsetEntry> {
        self.entries.values()
    }

    /// Number of entries.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether the table has no entry.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Whether any entry is for `antenna`.
    pub fn has_antenna(&self, antenna: u16) -> bool {
        self.entries.keys().any(|&(a, _)| a == antenna)
    }

    /// Parses a TOML table (module doc).
    ///
    /// # Errors
    /// [`OffsetTableError::Toml`] naming the line and key of the problem.
    pub fn from_toml_str(s: &str) -> Result<Self, OffsetTableError> {
        Ok(toml::from_str(s)?)
    }

    /// The table as TOML (module doc).
    ///
    /// # Errors
    /// [`OffsetTableError::WriteToml`] (not expected).
    pub fn to_toml_string(&self) -> Result<String, OffsetTableError> {
        Ok(toml::to_string(self)?)
    }

    /// Reads a TOML table from `path` (at most [`MAX_OFFSET_FILE_BYTES`]).
    ///
    /// # Errors
    /// [`OffsetTableError::Io`], or [`OffsetTableError::Toml`] / [`OffsetTableError::Invalid`]
    /// with the file named.
    pub fn load(path: &std::path::Path) -> Result<Self, OffsetTableError> {
        let io = |source| OffsetTableError::Io {
            path: path.to_path_buf(),
            source,
        };
        let bytes = crate::bounded_read::read_capped(path, MAX_OFFSET_FILE_BYTES)
            .map_err(io)?
            .map_err(|t| {
                OffsetTableError::Invalid(format!(
                    "{}: {} bytes, larger than the {MAX_OFFSET_FILE_BYTES} a table may be",
                    path.display(),
                    t.size
                ))
            })?;
        let text = String::from_utf8(bytes).map_err(|_| {
            OffsetTableError::Invalid(format!("{}: not UTF-8 text", path.display()))
        })?;
        Self::from_toml_str(&text).map_err(|e| match e {
            OffsetTableError::Toml(t) => {
                OffsetTableError::Invalid(format!("{}: {t}", path.display()))
            }
            other => other,
        })
    }

    /// Writes the table as TOML to `path`.
    ///
    /// # Errors
    /// [`OffsetTableError::Io`].
    pub fn save(&self, path: &std::path::Path) -> Result<(), OffsetTableError> {
        let text = self.to_toml_string()?;
        std::fs::write(path, text).map_err(|source| OffsetTableError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Parses the JSON form (`{"format":1,"offset":[{...}]}`).
    ///
    /// # Errors
    /// [`OffsetTableError::Json`] naming line and column.
    pub fn from_json_str(s: &str) -> Result<Self, OffsetTableError> {
        Ok(serde_json::from_str(s)?)
    }

    /// The table as pretty JSON.
    pub fn to_json_string(&self) -> String {
        // A map of plain numbers always serialises.
        serde_json::to_string_pretty(self).unwrap_or_default()
    }
}

fn checked(mut e: OffsetEntry) -> Result<OffsetEntry, String> {
    if !e.offset_rad.is_finite() {
        return Err(format!(
            "antenna {} channel {}: offset_rad is not finite",
            e.antenna, e.channel
        ));
    }
    if !is_valid_frequency(e.frequency_hz) {
        return Err(format!(
            "antenna {} channel {}: frequency_hz {} is not a carrier frequency",
            e.antenna, e.channel, e.frequency_hz
        ));
    }
    e.offset_rad = wrap_pi(e.offset_rad);
    Ok(e)
}

impl TryFrom<OffsetFile> for PhaseOffsetTable {
    type Error = String;

    fn try_from(file: OffsetFile) -> Result<Self, String> {
        if file.format != OFFSET_TABLE_FORMAT {
            return Err(format!(
                "format {} is not supported (this build reads format {OFFSET_TABLE_FORMAT})",
                file.format
            ));
        }
        let mut problems = Vec::new();
        let mut entries = BTreeMap::new();
        for (i, e) in file.offsets.into_iter().enumerate() {
            match checked(e) {
                Ok(e) => {
                    if entries.insert((e.antenna, e.channel), e).is_some() {
                        problems.push(format!(
                            "offset[{i}]: antenna {} channel {} appears twice",
                            e.antenna, e.channel
                        ));
                    }
                }
                Err(msg) => problems.push(format!("offset[{i}]: {msg}")),
            }
        }
        if problems.is_empty() {
            Ok(Self {
                entries,
                example: file.example,
            })
        } else {
            Err(problems.join("; "))
        }
    }
}

impl From<PhaseOffsetTable> for OffsetFile {
    fn from(t: PhaseOffsetTable) -> Self {
        OffsetFile {
            format: OFFSET_TABLE_FORMAT,
            example: t.example,
            offsets: t.entries.into_values().collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn entry(antenna: u16, channel: u16, f: f64, o: f64) -> OffsetEntry {
        OffsetEntry {
            antenna,
            channel,
            frequency_hz: f,
            offset_rad: o,
        }
    }

    fn sample() -> PhaseOffsetTable {
        let mut t = PhaseOffsetTable::new();
        t.insert(entry(1, 1, 920.625e6, 1.172)).unwrap();
        t.insert(entry(1, 2, 920.875e6, 1.25)).unwrap();
        t.insert(entry(2, 1, 920.625e6, 0.3 + PI)).unwrap(); // reduced mod π
        t
    }

    #[test]
    fn lookups_and_missing_channels() {
        let t = sample();
        assert_eq!(t.offset(1, 1, 920.625e6), Some(1.172));
        assert!((t.offset(2, 1, 920.625e6).unwrap() - 0.3).abs() < 1e-12);
        assert_eq!(t.offset(1, 3, 921.125e6), None, "channel absent");
        assert_eq!(t.offset(3, 1, 920.625e6), None, "antenna absent");
        // Same index, another hop table's frequency: not applied.
        assert_eq!(t.offset(1, 1, 902.75e6), None);
        assert!(t.has_antenna(2) && !t.has_antenna(4));
        assert_eq!(t.len(), 3);
    }

    #[test]
    fn toml_and_json_round_trip() {
        let t = sample();
        let toml = t.to_toml_string().unwrap();
        assert!(
            toml.contains("[[offset]]") && toml.contains("format = 1"),
            "{toml}"
        );
        assert_eq!(PhaseOffsetTable::from_toml_str(&toml).unwrap(), t);
        let json = t.to_json_string();
        assert_eq!(PhaseOffsetTable::from_json_str(&json).unwrap(), t);
    }

    #[test]
    fn reads_the_documented_toml() {
        let t = PhaseOffsetTable::from_toml_str(
            "format = 1\n[[offset]]\nantenna = 1\nchannel = 1\nfrequency_hz = 920625000.0\noffset_rad = 1.172\n",
        )
        .unwrap();
        assert_eq!(t.offset(1, 1, 920_625_000.0), Some(1.172));
        // An empty table is valid.
        assert!(PhaseOffsetTable::from_toml_str("format = 1\n")
            .unwrap()
            .is_empty());
    }

    #[test]
    fn bad_files_are_typed_errors_that_say_where() {
        let dup = "format = 1\n[[offset]]\nantenna = 1\nchannel = 1\nfrequency_hz = 920625000.0\noffset_rad = 1.0\n[[offset]]\nantenna = 1\nchannel = 1\nfrequency_hz = 920625000.0\noffset_rad = 2.0\n";
        let e = PhaseOffsetTable::from_toml_str(dup)
            .unwrap_err()
            .to_string();
        assert!(e.contains("offset[1]") && e.contains("twice"), "{e}");

        let bad_f = "format = 1\n[[offset]]\nantenna = 1\nchannel = 1\nfrequency_hz = -5.0\noffset_rad = 1.0\n";
        let e = PhaseOffsetTable::from_toml_str(bad_f)
            .unwrap_err()
            .to_string();
        assert!(e.contains("offset[0]") && e.contains("frequency_hz"), "{e}");

        let e = PhaseOffsetTable::from_toml_str("format = 2\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("format 2"), "{e}");

        let e = PhaseOffsetTable::from_toml_str("format = 1\n[[offset]]\nantenna = 1\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("channel"), "{e}");

        let unknown = "format = 1\n[[offset]]\nantenna = 1\nchannel = 1\nfrequency_hz = 920625000.0\noffset_rad = 1.0\ngain = 3\n";
        assert!(PhaseOffsetTable::from_toml_str(unknown).is_err());

        let e = PhaseOffsetTable::from_json_str(
            r#"{"format":1,"offset":[{"antenna":1,"channel":1,"frequency_hz":9.2e8,"offset_rad":null}]}"#,
        );
        assert!(e.is_err());
        assert!(PhaseOffsetTable::from_json_str("{").is_err());

        let mut t = PhaseOffsetTable::new();
        assert!(t.insert(entry(1, 1, 920.625e6, f64::NAN)).is_err());
        assert!(t.insert(entry(1, 1, f64::INFINITY, 0.0)).is_err());
        assert!(t.is_empty());
    }
}
