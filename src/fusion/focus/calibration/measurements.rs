//! The tape measurements `tagsight calibrate antennas` reads (thesis Sec. 3.4.3: "manually
//! measure the distance of each corner to the casing surface center of each reader antenna"),
//! and every antenna located from them by Eq. 3.36 ([`super::antenna_position::locate_antenna`]).
//!
//! ```toml
//! format = "tagsight-antenna-measurements"
//! version = 1
//! frame = "belt"                         # corners in the belt plane's (checkerboard's) frame
//! [[antenna]]
//! port = 1
//! near_m = [0.0, 0.0, 1.5]               # optional: a rough guess (default: 1 m above the corners)
//! measurements = [
//!   { corner = [0.7, 0.5, 0.0], distance_m = 2.024 },
//!   { corner = [-0.7, 0.5, 0.0], distance_m = 1.941 },
//!   { corner = [-0.7, -0.5, 0.0], distance_m = 1.941 },
//! ]
//! ```
//!
//! At least three corners per antenna, not on one line. Corners on one plane (those of a
//! checkerboard always are) leave a mirror image of the antenna behind the plane; `near_m` picks
//! the side, and by default it is 1 m above the corners' centroid along +z (the belt frame's z
//! points up, toward the antennas).

use std::path::Path;

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use super::antenna_file::{AntennaEntry, AntennaFile, ANTENNA_FILE_FRAME, MAX_PORT};
use super::antenna_position::{locate_antenna, AntennaFit, LocateError};
use super::input_file::{self, finite_within, InputFileError};
use crate::fusion::focus::observation::MAX_WORLD_COORDINATE_M;

/// `format` of a measurement file.
pub const MEASUREMENTS_FORMAT: &str = "tagsight-antenna-measurements";
/// `version` this code reads.
pub const MEASUREMENTS_VERSION: u32 = 1;
/// Height of the default `near_m` above the corners' centroid, m.
pub const DEFAULT_NEAR_HEIGHT_M: f64 = 1.0;

/// One tape measurement.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Measurement {
    /// The corner, belt frame, metres.
    pub corner: [f64; 3],
    /// Its distance to the antenna's casing centre (the phase centre), metres.
    pub distance_m: f64,
}

/// One antenna's measurements.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AntennaMeasurements {
    /// Reader antenna port.
    pub port: u16,
    /// A rough guess of where the antenna is (picks the mirror side), belt frame, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub near_m: Option<[f64; 3]>,
    /// The corners and their distances.
    pub measurements: Vec<Measurement>,
}

/// The file (module documentation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MeasurementFile {
    /// Always [`MEASUREMENTS_FORMAT`].
    pub format: String,
    /// [`MEASUREMENTS_VERSION`].
    pub version: u32,
    /// `true` in an example made from a simulated session (`tagsight calibrate all`), to be
    /// replaced with one's own; absent (false) otherwise.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub example: bool,
    /// Always `"belt"`.
    pub frame: String,
    /// The antennas.
    #[serde(rename = "antenna", default)]
    pub antennas: Vec<AntennaMeasurements>,
}

/// One antenna located.
#[derive(Debug, Clone, PartialEq)]
pub struct LocatedAntenna {
    /// Reader antenna port.
    pub port: u16,
    /// Eq. 3.36's fit.
    pub fit: AntennaFit,
    /// How many distances it rests on.
    pub distances: usize,
}

/// Why an antenna could not be located; names the port.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("antenna port {port}: {source}")]
pub struct LocatePortError {
    /// The port.
    pub port: u16,
    /// What Eq. 3.36 found wrong (too few corners, collinear corners...).
    pub source: LocateError,
}

impl MeasurementFile {
    /// Every problem with the content, each naming its key.
    pub fn problems(&self) -> Vec<String> {
        let mut out = Vec::new();
        input_file::header_problems(
            &mut out,
            (&self.format, MEASUREMENTS_FORMAT),
            (self.version, MEASUREMENTS_VERSION),
        );
        if self.frame != ANTENNA_FILE_FRAME {
            out.push(format!(
                "frame is {:?}; corners must be in the {ANTENNA_FILE_FRAME:?} frame",
                self.frame
            ));
        }
        if self.antennas.is_empty() {
            out.push("no [[antenna]] entry".into());
        }
        for (i, a) in self.antennas.iter().enumerate() {
            let k = format!("antenna[{i}]");
            if a.port == 0 || a.port > MAX_PORT {
                out.push(format!("{k}.port = {}: must be 1..={MAX_PORT}", a.port));
            }
            if self.antennas[..i].iter().any(|b| b.port == a.port) {
                out.push(format!("{k}.port = {}: listed twice", a.port));
            }
            if let Some(n) = a.near_m {
                if !finite_within(&n, MAX_WORLD_COORDINATE_M) {
                    out.push(format!("{k}.near_m = {n:?}: must be finite metres"));
                }
            }
            for (j, m) in a.measurements.iter().enumerate() {
                if !finite_within(&m.corner, MAX_WORLD_COORDINATE_M) {
                    out.push(format!(
                        "{k}.measurements[{j}].corner = {:?}: must be finite metres within ±{MAX_WORLD_COORDINATE_M}",
                        m.corner
                    ));
                }
                if !(m.distance_m.is_finite()
                    && m.distance_m > 0.0
                    && m.distance_m <= MAX_WORLD_COORDINATE_M)
                {
                    out.push(format!(
                        "{k}.measurements[{j}].distance_m = {}: must be a positive length in metres",
                        m.distance_m
                    ));
                }
            }
        }
        out
    }

    /// Parses and checks a file's text; `path` only names it in errors.
    ///
    /// # Errors
    /// [`InputFileError::Invalid`] naming every problem.
    pub fn parse(text: &str, path: &Path) -> Result<Self, InputFileError> {
        input_file::parse_checked(text, path, Self::problems)
    }

    /// Reads and checks a file.
    ///
    /// # Errors
    /// As [`input_file::read_text`] and [`Self::parse`].
    pub fn load(path: &Path) -> Result<Self, InputFileError> {
        input_file::load_checked(path, Self::problems)
    }

    /// Whether this is an example (`example = true`: made from a simulated session by
    /// `tagsight calibrate all`), not a measurement of the user's own installation.
    pub fn example(&self) -> bool {
        self.example
    }

    /// Eq. 3.36 for every antenna, in file order.
    ///
    /// # Errors
    /// [`LocatePortError`] for the first antenna that cannot be located (too few corners,
    /// collinear corners, a diverged fit), naming its port.
    pub fn locate(&self) -> Result<Vec<LocatedAntenna>, LocatePortError> {
        self.antennas
            .iter()
            .map(|a| {
                let corners: Vec<Point3<f64>> = a
                    .measurements
                    .iter()
                    .map(|m| Point3::from(m.corner))
                    .collect();
                let distances: Vec<f64> = a.measurements.iter().map(|m| m.distance_m).collect();
                let near = a
                    .near_m
                    .map_or_else(|| default_near(&corners), Point3::from);
                locate_antenna(&corners, &distances, near)
                    .map(|fit| LocatedAntenna {
                        port: a.port,
                        fit,
                        distances: distances.len(),
                    })
                    .map_err(|source| LocatePortError {
                        port: a.port,
                        source,
                    })
            })
            .collect()
    }
}

/// [`DEFAULT_NEAR_HEIGHT_M`] above the centroid of `corners` (the origin when there are none).
pub fn default_near(corners: &[Point3<f64>]) -> Point3<f64> {
    let n = corners.len().max(1) as f64;
    let c = corners
        .iter()
        .fold(Vector3::zeros(), |acc, p| acc + p.coords)
        / n;
    Point3::from(c + Vector3::new(0.0, 0.0, DEFAULT_NEAR_HEIGHT_M))
}

/// Steps per metre positions and residuals are written with (0.01 mm: far below a tape's
/// resolution).
pub const WRITTEN_STEPS_PER_M: f64 = 1e5;

fn rounded(v: f64) -> f64 {
    (v * WRITTEN_STEPS_PER_M).round() / WRITTEN_STEPS_PER_M
}

/// The antenna file of located antennas, each with its residual, rounded to
/// 1/[`WRITTEN_STEPS_PER_M`] m.
pub fn antenna_file(located: &[LocatedAntenna]) -> AntennaFile {
    AntennaFile::new(
        located
            .iter()
            .map(|l| AntennaEntry {
                port: l.port,
                position_m: [
                    rounded(l.fit.position.x),
                    rounded(l.fit.position.y),
                    rounded(l.fit.position.z),
                ],
                residual_rms_m: Some(rounded(l.fit.rms_m)),
            })
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(measurements: &str) -> String {
        format!(
            "format = \"tagsight-antenna-measurements\"\nversion = 1\nframe = \"belt\"\n[[antenna]]\nport = 2\nmeasurements = [{measurements}]\n"
        )
    }

    fn exact(antenna: [f64; 3], corners: &[[f64; 3]]) -> String {
        corners
            .iter()
            .map(|c| {
                let d = (Point3::from(antenna) - Point3::from(*c)).norm();
                format!("{{ corner = {c:?}, distance_m = {d} }}")
            })
            .collect::<Vec<_>>()
            .join(", ")
    }

    #[test]
    fn locates_an_antenna_above_four_coplanar_corners() {
        let truth = [0.175, 0.0, 1.8];
        let corners = [
            [0.7, 0.5, 0.0],
            [-0.7, 0.5, 0.0],
            [-0.7, -0.5, 0.0],
            [0.7, -0.5, 0.0],
        ];
        let f =
            MeasurementFile::parse(&file(&exact(truth, &corners)), Path::new("m.toml")).unwrap();
        let located = f.locate().unwrap();
        let p = located[0].fit.position;
        assert!((p - Point3::from(truth)).norm() < 1e-6, "{p:?}");
        assert_eq!(located[0].distances, 4);
        let out = antenna_file(&located);
        assert!(out.problems().is_empty());
        assert_eq!(out.antennas[0].port, 2);
        let written = Point3::from(out.antennas[0].position_m);
        assert!((written - Point3::from(truth)).norm() < 1e-5, "{written:?}");
    }

    #[test]
    fn too_few_and_collinear_corners_name_the_port() {
        let truth = [0.175, 0.0, 1.8];
        let two = exact(truth, &[[0.7, 0.5, 0.0], [-0.7, 0.5, 0.0]]);
        let f = MeasurementFile::parse(&file(&two), Path::new("m.toml")).unwrap();
        let e = f.locate().unwrap_err();
        assert_eq!(e.port, 2);
        assert!(matches!(e.source, LocateError::TooFewPoints(2)));
        assert!(e.to_string().contains("antenna port 2"), "{e}");
        let line = exact(truth, &[[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [1.0, 0.0, 0.0]]);
        let f = MeasurementFile::parse(&file(&line), Path::new("m.toml")).unwrap();
        assert!(matches!(
            f.locate().unwrap_err().source,
            LocateError::Degenerate
        ));
    }

    #[test]
    fn bad_files_name_every_problem() {
        let bad = file("{ corner = [0.0, 0.0, 1e9], distance_m = -1.0 }")
            .replace("version = 1", "version = 3")
            .replace("port = 2", "port = 0");
        let e = MeasurementFile::parse(&bad, Path::new("m.toml"))
            .unwrap_err()
            .to_string();
        for want in [
            "m.toml",
            "version 3",
            "antenna[0].port = 0",
            "measurements[0].corner",
            "measurements[0].distance_m = -1",
        ] {
            assert!(e.contains(want), "{want} missing in {e}");
        }
        let e = MeasurementFile::parse(
            &file("").replace("measurements", "distances"),
            Path::new("m.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("distances"), "{e}");
    }
}
