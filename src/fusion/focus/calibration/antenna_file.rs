//! The antenna-position file (`antennas.toml`): where each reader antenna's phase centre is in
//! the belt-plane frame, metres (thesis Sec. 3.4.3, Eq. 3.36). `tagsight calibrate antennas`
//! writes it from tape-measured distances; the `focus` task reads it and takes the pair of
//! ports it is configured with.
//!
//! ```toml
//! format = "tagsight-antenna-positions"
//! version = 1
//! example = true                 # optional: an example made from a simulated session
//! frame = "belt"                 # the frame of belt_plane.toml (the checkerboard's), or
//!                                # "camera": offsets from the camera centre in the camera
//!                                # frame (x right, y down, z forward), RF-MVO's ΔX_{A,C}
//! [[antenna]]
//! port = 1
//! position_m = [-0.175, 0.0, 1.8]
//! residual_rms_m = 0.002         # optional: Eq. 3.36's fit residual, when calibrated
//! ```
//!
//! A file is outside input: size-capped, parsed into the schema (unknown keys refused), then
//! checked (format, version, frame, finite positions within
//! [`MAX_WORLD_COORDINATE_M`], ports 1..=32 and not repeated), every problem named.

use std::path::Path;

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use super::input_file::{self, InputFileError};
use crate::fusion::focus::observation::{Antenna, AntennaPair, MAX_WORLD_COORDINATE_M};

/// `format` of an antenna-position file.
pub const ANTENNA_FILE_FORMAT: &str = "tagsight-antenna-positions";
/// `version` this code writes and reads.
pub const ANTENNA_FILE_VERSION: u32 = 1;
/// The frame of RF-Focus' positions: the belt plane's (its checkerboard's).
pub const ANTENNA_FILE_FRAME: &str = "belt";
/// The frame of RF-MVO's antenna-camera offsets ΔX_{A,C} (thesis Sec. 4.3.1, Eq. 4.2): the
/// camera's (OpenCV axes: x right, y down, z forward), origin at the optical centre.
pub const ANTENNA_FILE_CAMERA_FRAME: &str = "camera";
/// Highest reader antenna port (LLRP AntennaID of an R420 with hubs stays far below it).
pub const MAX_PORT: u16 = 32;

/// One antenna.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AntennaEntry {
    /// Reader antenna port, 1-based.
    pub port: u16,
    /// Phase centre in the belt frame, metres.
    pub position_m: [f64; 3],
    /// RMS residual of Eq. 3.36's fit, metres, when the position was calibrated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub residual_rms_m: Option<f64>,
}

/// The file (module documentation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AntennaFile {
    /// Always [`ANTENNA_FILE_FORMAT`].
    pub format: String,
    /// [`ANTENNA_FILE_VERSION`].
    pub version: u32,
    /// `true` in an example made from a simulated session (`tagsight calibrate all`), to be
    /// replaced with one's own; absent (false) otherwise.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub example: bool,
    /// Always [`ANTENNA_FILE_FRAME`].
    pub frame: String,
    /// The antennas.
    #[serde(rename = "antenna", default)]
    pub antennas: Vec<AntennaEntry>,
}

/// Why an antenna file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum AntennaFileError {
    /// The file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file's content is wrong (every problem listed).
    #[error("{}: {}", path.display(), problems.join("; "))]
    Invalid {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong.
        problems: Vec<String>,
    },
}

impl From<InputFileError> for AntennaFileError {
    fn from(e: InputFileError) -> Self {
        match e {
            InputFileError::Io { path, source } => Self::Io { path, source },
            InputFileError::Invalid { path, problems } => Self::Invalid { path, problems },
        }
    }
}

impl AntennaFile {
    /// A file holding `antennas`.
    pub fn new(antennas: Vec<AntennaEntry>) -> Self {
        Self {
            format: ANTENNA_FILE_FORMAT.into(),
            version: ANTENNA_FILE_VERSION,
            example: false,
            frame: ANTENNA_FILE_FRAME.into(),
            antennas,
        }
    }

    /// A file holding uncalibrated positions (tape, truth, an estimate: no fit residual), one
    /// per `(port, position_m)`.
    pub fn from_positions(positions: impl IntoIterator<Item = (u16, [f64; 3])>) -> Self {
        Self::new(
            positions
                .into_iter()
                .map(|(port, position_m)| AntennaEntry {
                    port,
                    position_m,
                    residual_rms_m: None,
                })
                .collect(),
        )
    }

    /// Every problem with the content.
    pub fn problems(&self) -> Vec<String> {
        let mut p = Vec::new();
        input_file::header_problems(
            &mut p,
            (&self.format, ANTENNA_FILE_FORMAT),
            (self.version, ANTENNA_FILE_VERSION),
        );
        if self.frame != ANTENNA_FILE_FRAME && self.frame != ANTENNA_FILE_CAMERA_FRAME {
            p.push(format!(
                "frame is {:?}; positions must be in the {ANTENNA_FILE_FRAME:?} frame (RF-Focus) \
                 or the {ANTENNA_FILE_CAMERA_FRAME:?} frame (RF-MVO's offsets)",
                self.frame
            ));
        }
        if self.antennas.is_empty() {
            p.push("no [[antenna]] entry".into());
        }
        for (i, a) in self.antennas.iter().enumerate() {
            if a.port == 0 || a.port > MAX_PORT {
                p.push(format!(
                    "antenna[{i}].port = {}: must be 1..={MAX_PORT}",
                    a.port
                ));
            }
            if a.position_m
                .iter()
                .any(|v| !v.is_finite() || v.abs() > MAX_WORLD_COORDINATE_M)
            {
                p.push(format!(
                    "antenna[{i}].position_m = {:?}: must be finite metres within ±{MAX_WORLD_COORDINATE_M}",
                    a.position_m
                ));
            }
            if let Some(r) = a.residual_rms_m {
                if !r.is_finite() || r < 0.0 {
                    p.push(format!("antenna[{i}].residual_rms_m = {r}: must be ≥ 0"));
                }
            }
            if self.antennas[..i].iter().any(|b| b.port == a.port) {
                p.push(format!("antenna[{i}].port = {}: listed twice", a.port));
            }
        }
        p
    }

    /// Parses and checks the text of a file; `path` only names it in errors.
    ///
    /// # Errors
    /// [`AntennaFileError::Invalid`] naming every problem.
    pub fn parse(text: &str, path: &Path) -> Result<Self, AntennaFileError> {
        Ok(input_file::parse_checked(text, path, Self::problems)?)
    }

    /// Reads and checks a file.
    ///
    /// # Errors
    /// [`AntennaFileError::Io`], or [`AntennaFileError::Invalid`] (also for a file larger than
    /// [`input_file::MAX_INPUT_FILE_BYTES`] or not UTF-8).
    pub fn load(path: &Path) -> Result<Self, AntennaFileError> {
        Ok(input_file::load_checked(path, Self::problems)?)
    }

    /// Writes the file.
    ///
    /// # Errors
    /// [`AntennaFileError::Io`]; [`AntennaFileError::Invalid`] when the content has problems.
    pub fn save(&self, path: &Path) -> Result<(), AntennaFileError> {
        self.save_with_header(path, "")
    }

    /// Writes the file after `header` (already TOML comment lines, or empty).
    ///
    /// # Errors
    /// As [`AntennaFile::save`].
    pub fn save_with_header(&self, path: &Path, header: &str) -> Result<(), AntennaFileError> {
        let problems = self.problems();
        if !problems.is_empty() {
            return Err(AntennaFileError::Invalid {
                path: path.to_path_buf(),
                problems,
            });
        }
        let body = toml::to_string_pretty(self).map_err(|e| AntennaFileError::Invalid {
            path: path.to_path_buf(),
            problems: vec![format!("cannot serialise: {e}")],
        })?;
        let text = format!("{header}{body}");
        std::fs::write(path, text).map_err(|source| AntennaFileError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Whether this is an example (`example = true`: made from a simulated session by
    /// `tagsight calibrate all`), not a measurement of the user's own installation.
    pub fn example(&self) -> bool {
        self.example
    }

    /// The entry for `port`.
    pub fn get(&self, port: u16) -> Option<&AntennaEntry> {
        self.antennas.iter().find(|a| a.port == port)
    }

    /// The antenna pair of ports `first` and `second`, checked (Eq. 3.36's two antennas).
    ///
    /// # Errors
    /// A message naming a missing port or the geometry problem.
    pub fn pair(&self, first: u16, second: u16) -> Result<AntennaPair, String> {
        let antenna = |port: u16| {
            self.get(port)
                .map(|a| Antenna {
                    port,
                    position: Point3::from(a.position_m),
                })
                .ok_or_else(|| format!("no entry for antenna port {port}"))
        };
        let pair = AntennaPair {
            first: antenna(first)?,
            second: antenna(second)?,
        };
        pair.validate().map_err(|e| e.to_string())?;
        Ok(pair)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = "format = \"tagsight-antenna-positions\"\nversion = 1\nframe = \"belt\"\n\
        [[antenna]]\nport = 1\nposition_m = [-0.175, 0.0, 1.8]\n\
        [[antenna]]\nport = 2\nposition_m = [0.175, 0.0, 1.8]\nresidual_rms_m = 0.002\n";

    #[test]
    fn a_good_file_gives_the_pair_and_round_trips() {
        let f = AntennaFile::parse(GOOD, Path::new("a.toml")).unwrap();
        let pair = f.pair(1, 2).unwrap();
        assert_eq!(pair.first.position, Point3::new(-0.175, 0.0, 1.8));
        assert_eq!(pair.second.port, 2);
        let again = AntennaFile::parse(&toml::to_string_pretty(&f).unwrap(), Path::new("b"));
        assert_eq!(again.unwrap(), f);
        assert!(f.pair(1, 3).unwrap_err().contains("port 3"));
        assert!(f.pair(1, 1).is_err(), "one antenna twice is no pair");
    }

    #[test]
    fn every_problem_is_named() {
        let bad = GOOD
            .replace("frame = \"belt\"", "frame = \"cart\"")
            .replace("port = 2", "port = 1")
            .replace("0.175, 0.0, 1.8]\nres", "1e9, 0.0, 1.8]\nres");
        let Err(AntennaFileError::Invalid { problems, path }) =
            AntennaFile::parse(&bad, Path::new("x.toml"))
        else {
            panic!("accepted");
        };
        assert_eq!(path, Path::new("x.toml"));
        let all = problems.join("\n");
        for want in [
            "frame",
            "antenna[1].port = 1: listed twice",
            "antenna[1].position_m",
        ] {
            assert!(all.contains(want), "{want} missing from {all}");
        }
        let unknown = GOOD.replace("version = 1", "version = 1\ncolour = 3");
        assert!(AntennaFile::parse(&unknown, Path::new("x")).is_err());
        assert!(AntennaFile::parse("", Path::new("x")).is_err());
    }
}
