//! `poses.csv`: a known path for a session (RF-MVO with a metric trajectory: wheel odometry, a
//! motion-capture system, a robot's localisation; thesis Sec. 4.7.3's "real-world camera
//! trajectory" case). Defined in `docs/SESSIONS.md`:
//!
//! ```text
//! utc_us,source,x_m,y_m,z_m,qw,qx,qy,qz
//! 1700000000000000,1,-0.175,0.000,1.000,1,0,0,0
//! 1700000000000000,camera,0.000,0.050,1.250,0.5,-0.5,0.5,-0.5
//! ```
//!
//! The header is `utc_us,source,x_m,y_m,z_m` or that followed by `,qw,qx,qy,qz`; every row has
//! the header's number of fields. `utc_us`: µs since the Unix epoch, UTC, on the reads' host
//! timeline. `source`: an antenna port (1..=65535; the position is that antenna's phase
//! centre) or `camera` (the camera centre; the quaternion, if given, its camera-to-world
//! rotation, OpenCV camera axes). Positions in metres in one world frame. Rows of one source
//! strictly increase in time (sources may interleave). Empty lines only at the end; `\r\n`
//! and spaces around fields are accepted. Any other content is an error naming the file, the
//! line and the column.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::fusion::mvo::pose::{PoseTrack, TimedPose};

/// The file's name in a session directory.
pub const POSES_CSV: &str = "poses.csv";
/// The header without orientation.
pub const HEADER: &str = "utc_us,source,x_m,y_m,z_m";
/// The header with orientation.
pub const HEADER_WITH_ROTATION: &str = "utc_us,source,x_m,y_m,z_m,qw,qx,qy,qz";
/// Largest `poses.csv` read, bytes (about 4 million rows).
pub const MAX_POSES_CSV_BYTES: u64 = 256 << 20;
/// Largest coordinate accepted, metres.
pub const MAX_COORDINATE_M: f64 = 1.0e4;
/// How far from 1 a quaternion's norm may be (it is then normalised).
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// Which thing a row places.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum PoseSourceId {
    /// An antenna's phase centre, by reader port.
    Antenna(u16),
    /// The camera centre.
    Camera,
}

impl std::fmt::Display for PoseSourceId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Antenna(p) => write!(f, "{p}"),
            Self::Camera => f.write_str("camera"),
        }
    }
}

/// A malformed `poses.csv`: the file, 1-based line and column, and what was expected.
#[derive(Debug, thiserror::Error)]
pub enum PosesError {
    /// The file could not be read (or is too large).
    #[error("cannot read {}: {why}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        why: String,
    },
    /// A line is not what the format says.
    #[error("{}: line {line}, column {column}: {expected}", path.display())]
    Syntax {
        /// The file.
        path: PathBuf,
        /// 1-based line (the header is line 1).
        line: usize,
        /// 1-based character column of the field at fault.
        column: usize,
        /// What was expected there.
        expected: String,
    },
}

/// A session's known path: one track per source.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SessionPoses {
    /// Antenna phase centres, by port.
    pub antennas: BTreeMap<u16, PoseTrack>,
    /// The camera centre (with its orientation when the file has one).
    pub camera: Option<PoseTrack>,
    /// Whether the file has the quaternion columns.
    pub with_rotation: bool,
}

impl SessionPoses {
    /// Rows in the file.
    pub fn rows(&self) -> usize {
        self.antennas
            .values()
            .map(|t| t.poses().len())
            .sum::<usize>()
            + self.camera.as_ref().map_or(0, |t| t.poses().len())
    }
}

/// Reads `dir/poses.csv` if the session has one.
///
/// # Errors
/// [`PosesError`] for a file that exists and cannot be read or parsed.
pub fn read_session_poses(dir: &Path) -> Result<Option<SessionPoses>, PosesError> {
    let path = dir.join(POSES_CSV);
    if !path.exists() {
        return Ok(None);
    }
    read_poses(&path).map(Some)
}

/// Reads and parses a `poses.csv` file (size-capped).
///
/// # Errors
/// [`PosesError`].
pub fn read_poses(path: &Path) -> Result<SessionPoses, PosesError> {
    let text = crate::bounded_read::read_text_capped(path, MAX_POSES_CSV_BYTES).map_err(|e| {
        PosesError::Io {
            path: path.to_owned(),
            why: e.to_string(),
        }
    })?;
    parse(path, &text)
}

/// Fields of a line with their 1-based character columns, trimmed.
fn fields(line: &str) -> Vec<(usize, &str)> {
    let mut out = Vec::new();
    let mut start = 0;
    for part in line.split(',') {
        let lead = part.len() - part.trim_start().len();
        out.push((line[..start + lead].chars().count() + 1, part.trim()));
        start += part.len() + 1;
    }
    out
}

/// Parses `poses.csv` text; `path` is only used in errors.
///
/// # Errors
/// [`PosesError::Syntax`] naming the line and column of a wrong header, a wrong field count,
/// a field that is not a number (or `camera`), a non-finite or out-of-range value, a
/// quaternion far from unit norm, a time not after the same source's previous row, or a
/// non-empty line after an empty one.
pub fn parse(path: &Path, text: &str) -> Result<SessionPoses, PosesError> {
    let err = |line: usize, column: usize, expected: String| PosesError::Syntax {
        path: path.to_path_buf(),
        line,
        column,
        expected,
    };
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l));
    let with_rotation = match lines.next() {
        Some((_, h)) => {
            let names: Vec<&str> = h.split(',').map(str::trim).collect();
            if names.iter().copied().eq(HEADER_WITH_ROTATION.split(',')) {
                true
            } else if names.iter().copied().eq(HEADER.split(',')) {
                false
            } else {
                return Err(err(
                    1,
                    1,
                    format!(
                        "expected the header `{HEADER}` or `{HEADER_WITH_ROTATION}`, found `{}`",
                        h.trim()
                    ),
                ));
            }
        }
        None => {
            return Err(err(
                1,
                1,
                format!("empty file; expected the header `{HEADER}`"),
            ))
        }
    };
    let n_fields = if with_rotation { 9 } else { 5 };
    let mut out = SessionPoses {
        with_rotation,
        ..SessionPoses::default()
    };
    let mut last_line: BTreeMap<PoseSourceId, usize> = BTreeMap::new();
    let mut blank_at = None;
    for (n, line) in lines {
        if line.trim().is_empty() {
            blank_at.get_or_insert(n);
            continue;
        }
        if let Some(b) = blank_at {
            return Err(err(b, 1, "an empty line before the end of the file".into()));
        }
        let f = fields(line);
        if f.len() != n_fields {
            return Err(err(
                n,
                1,
                format!(
                    "expected {n_fields} fields as the header says, found {}",
                    f.len()
                ),
            ));
        }
        let (c0, t) = f[0];
        let time_us: i64 = t.parse().map_err(|_| {
            err(
                n,
                c0,
                format!("utc_us: expected an integer (µs), found `{t}`"),
            )
        })?;
        if time_us < 0 {
            return Err(err(n, c0, format!("utc_us: must be >= 0, found {time_us}")));
        }
        let (c1, s) = f[1];
        let source = if s == "camera" {
            PoseSourceId::Camera
        } else {
            match s.parse::<u16>() {
                Ok(p) if p >= 1 => PoseSourceId::Antenna(p),
                _ => {
                    return Err(err(
                        n,
                        c1,
                        format!(
                            "source: expected an antenna port 1..=65535 or `camera`, found `{s}`"
                        ),
                    ))
                }
            }
        };
        let number = |i: usize, name: &str, limit: f64| -> Result<f64, PosesError> {
            let (c, v) = f[i];
            match v.parse::<f64>() {
                Ok(x) if x.is_finite() && x.abs() <= limit => Ok(x),
                Ok(x) => Err(err(
                    n,
                    c,
                    format!("{name}: must be finite and within ±{limit}, found {x}"),
                )),
                Err(_) => Err(err(n, c, format!("{name}: expected a number, found `{v}`"))),
            }
        };
        let position = Vector3::new(
            number(2, "x_m", MAX_COORDINATE_M)?,
            number(3, "y_m", MAX_COORDINATE_M)?,
            number(4, "z_m", MAX_COORDINATE_M)?,
        );
        let rotation = if with_rotation {
            let q = Quaternion::new(
                number(5, "qw", 2.0)?,
                number(6, "qx", 2.0)?,
                number(7, "qy", 2.0)?,
                number(8, "qz", 2.0)?,
            );
            let norm = q.norm();
            if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
                return Err(err(
                    n,
                    f[5].0,
                    format!(
                        "qw,qx,qy,qz: a rotation quaternion has norm 1 (±{QUATERNION_NORM_TOLERANCE}), found {norm}"
                    ),
                ));
            }
            Some(UnitQuaternion::from_quaternion(q))
        } else {
            None
        };
        let track = match source {
            PoseSourceId::Antenna(p) => out.antennas.entry(p).or_default(),
            PoseSourceId::Camera => out.camera.get_or_insert_with(PoseTrack::new),
        };
        let pose = TimedPose {
            time_us,
            position,
            rotation,
        };
        if let Err(previous) = track.push(pose) {
            let before = last_line.get(&source).copied().unwrap_or(0);
            return Err(err(
                n,
                c0,
                format!(
                    "utc_us: {time_us} is not later than {previous} on line {before} (source \
                     {source}): each source's rows must be in strictly increasing time"
                ),
            ));
        }
        last_line.insert(source, n);
    }
    Ok(out)
}

/// One row to write: utc_us, source, position, rotation.
pub type PoseRow = (i64, PoseSourceId, Vector3<f64>, Option<UnitQuaternion<f64>>);

/// Writes poses as `poses.csv` text (the header with rotation when any row has one; rows
/// without one then get the identity).
pub fn to_csv(rows: &[PoseRow]) -> String {
    let with_rotation = rows.iter().any(|r| r.3.is_some());
    let mut s = String::with_capacity(rows.len() * 64 + 64);
    s.push_str(if with_rotation {
        HEADER_WITH_ROTATION
    } else {
        HEADER
    });
    s.push('\n');
    for (t, src, p, q) in rows {
        s.push_str(&format!("{t},{src},{:.6},{:.6},{:.6}", p.x, p.y, p.z));
        if with_rotation {
            let q = q.unwrap_or_else(UnitQuaternion::identity);
            s.push_str(&format!(",{:.9},{:.9},{:.9},{:.9}", q.w, q.i, q.j, q.k));
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(text: &str) -> Result<SessionPoses, PosesError> {
        parse(Path::new("poses.csv"), text)
    }

    fn place(e: PosesError) -> (usize, usize, String) {
        match e {
            PosesError::Syntax {
                line,
                column,
                expected,
                ..
            } => (line, column, expected),
            PosesError::Io { why, .. } => panic!("io: {why}"),
        }
    }

    #[test]
    fn parses_antennas_and_camera_with_rotation() {
        let text = "utc_us,source,x_m,y_m,z_m,qw,qx,qy,qz\r\n\
                    10,1,0.1,0.2,0.3,1,0,0,0\n\
                    10, camera ,1,2,3,0,1,0,0\n\
                    20,1,0.2,0.2,0.3,1,0,0,0\n\n";
        let s = p(text).unwrap();
        assert!(s.with_rotation);
        assert_eq!(s.rows(), 3);
        assert_eq!(s.antennas[&1].poses().len(), 2);
        let cam = s.camera.unwrap();
        assert_eq!(cam.poses()[0].position, Vector3::new(1.0, 2.0, 3.0));
        assert!(cam.has_rotations());
        let mid = s.antennas[&1].at(15).unwrap();
        assert!((mid.position.x - 0.15).abs() < 1e-12);
    }

    #[test]
    fn round_trips_through_to_csv() {
        let q = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
        let rows = vec![
            (
                5,
                PoseSourceId::Antenna(2),
                Vector3::new(1.0, -2.0, 0.5),
                Some(q),
            ),
            (
                5,
                PoseSourceId::Camera,
                Vector3::new(0.0, 0.0, 1.0),
                Some(q),
            ),
        ];
        let s = p(&to_csv(&rows)).unwrap();
        let a = s.antennas[&2].poses()[0];
        assert_eq!(a.position, Vector3::new(1.0, -2.0, 0.5));
        assert!(a.rotation.unwrap().angle_to(&q) < 1e-8);
    }

    #[test]
    fn errors_name_line_and_column() {
        let h = "utc_us,source,x_m,y_m,z_m\n";
        let cases: Vec<(String, usize, usize, &str)> = vec![
            ("t,s\n1,1,0,0,0\n".into(), 1, 1, "header"),
            (String::new(), 1, 1, "empty file"),
            (format!("{h}1,1,0,0\n"), 2, 1, "5 fields"),
            (format!("{h}x,1,0,0,0\n"), 2, 1, "utc_us"),
            (format!("{h}1,cam,0,0,0\n"), 2, 3, "source"),
            (format!("{h}1,0,0,0,0\n"), 2, 3, "source"),
            (format!("{h}1,1,0,nan,0\n"), 2, 7, "y_m"),
            (format!("{h}1,1,0,0,1e9\n"), 2, 9, "z_m"),
            (
                format!("{h}1,1,0,0,0\n1,1,0,0,0\n"),
                3,
                1,
                "not later than 1 on line 2",
            ),
            (format!("{h}1,1,0,0,0\n\n2,1,0,0,0\n"), 3, 1, "empty line"),
            (
                "utc_us,source,x_m,y_m,z_m,qw,qx,qy,qz\n1,camera,0,0,0,1,1,0,0\n".into(),
                2,
                16,
                "norm 1",
            ),
        ];
        for (text, line, column, what) in cases {
            let (l, c, e) = place(p(&text).unwrap_err());
            assert_eq!((l, c), (line, column), "{text:?}: {e}");
            assert!(e.contains(what), "{text:?}: {e}");
        }
        // Interleaved sources are fine; each source's own order is what counts.
        p(&format!("{h}2,1,0,0,0\n1,2,0,0,0\n3,1,0,0,0\n")).unwrap();
    }
}
