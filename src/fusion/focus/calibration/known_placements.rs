//! Where the tags of a known-distance calibration session were (`tagsight calibrate
//! phase-offsets --known-distances FILE`), and the reads of a session turned into Eq. 3.34's
//! samples ([`KnownDistanceSample`], thesis Eq. 3.34–3.35 in [`super::known_distance`]).
//!
//! ```toml
//! format = "tagsight-known-distances"
//! version = 1
//! [[placement]]
//! epc = "E28011700000020C00000001"   # the tag (hex, as the reader reports it)
//! position_m = [0.0, -0.16, 1.37]    # its centre, belt frame (the antennas file's), metres
//! session = "kd"                     # optional: only in the session directory of this name
//! from_s = 0.0                       # optional: from this many seconds after the session start
//! to_s = 16.0                        # optional: until then (the manifest's created_utc is t = 0)
//! [[placement]]
//! epc = "E28011700000020C00000002"
//! distances = [{ port = 1, distance_m = 0.4643 }, { port = 2, distance_m = 0.4643 }]
//! ```
//!
//! Each placement gives either the tag's position (distances then come from the antenna file,
//! `--antennas`) or its distance to each antenna's phase centre. A tag that moved between
//! positions is several placements of one EPC, told apart by `session` or time window; a read
//! that two placements claim is an error (the file is ambiguous), a read no placement claims is
//! counted and left out, as are reads lacking antenna, channel, frequency or phase.

use std::path::Path;

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use super::antenna_file::AntennaFile;
use super::input_file::{self, finite_within, InputFileError};
use super::known_distance::KnownDistanceSample;
use crate::fusion::focus::observation::MAX_WORLD_COORDINATE_M;
use crate::model::{Epc, TagRead, Timestamp};

/// `format` of a known-distances file.
pub const KNOWN_DISTANCES_FORMAT: &str = "tagsight-known-distances";
/// `version` this code reads.
pub const KNOWN_DISTANCES_VERSION: u32 = 1;

/// One antenna's distance to the tag.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PortDistance {
    /// Reader antenna port.
    pub port: u16,
    /// Distance from the antenna's phase centre to the tag's centre, metres.
    pub distance_m: f64,
}

/// Where one tag was, and when (module documentation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Placement {
    /// The tag's EPC, hex.
    pub epc: String,
    /// Its centre in the belt frame, metres (exactly one of this and `distances`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position_m: Option<[f64; 3]>,
    /// Its distance to each antenna.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distances: Option<Vec<PortDistance>>,
    /// Only reads of the session directory with this name (its last path component).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub session: Option<String>,
    /// Only reads at or after this many seconds from the session start.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from_s: Option<f64>,
    /// Only reads before this many seconds from the session start.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub to_s: Option<f64>,
}

/// The file (module documentation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KnownDistancesFile {
    /// Always [`KNOWN_DISTANCES_FORMAT`].
    pub format: String,
    /// [`KNOWN_DISTANCES_VERSION`].
    pub version: u32,
    /// `true` in an example made from a simulated session (`tagsight calibrate all`), to be
    /// replaced with one's own; absent (false) otherwise.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub example: bool,
    /// The placements.
    #[serde(rename = "placement", default)]
    pub placements: Vec<Placement>,
}

/// Reads the extraction left out, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct PlacementSkips {
    /// No placement claims the read (another tag, session or time).
    pub unplaced: usize,
    /// The read lacks its antenna, channel, frequency or phase.
    pub incomplete: usize,
    /// The placement gives a position but the antenna file lacks the read's port, or gives
    /// distances but none for that port.
    pub unknown_port: usize,
}

/// Why reads and placements could not be matched.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlacementError {
    /// A read falls under two placements.
    #[error("session {session}: read {read} (EPC {epc}) is claimed by placement[{first}] and placement[{second}]: give them disjoint sessions or time windows")]
    Ambiguous {
        /// The session's name.
        session: String,
        /// Index of the read in the session.
        read: usize,
        /// Its EPC, hex.
        epc: String,
        /// The first placement claiming it.
        first: usize,
        /// The second.
        second: usize,
    },
    /// Placements give positions but no antenna file was given.
    #[error("placement[{0}] gives position_m: the antenna positions are needed (--antennas FILE)")]
    NeedAntennas(usize),
}

/// A placement with its EPC parsed.
#[derive(Debug, Clone)]
struct Parsed<'a> {
    epc: Epc,
    p: &'a Placement,
}

impl KnownDistancesFile {
    /// Every problem with the content, each naming its key.
    pub fn problems(&self) -> Vec<String> {
        let mut out = Vec::new();
        input_file::header_problems(
            &mut out,
            (&self.format, KNOWN_DISTANCES_FORMAT),
            (self.version, KNOWN_DISTANCES_VERSION),
        );
        if self.placements.is_empty() {
            out.push("no [[placement]] entry".into());
        }
        for (i, p) in self.placements.iter().enumerate() {
            let k = format!("placement[{i}]");
            if Epc::from_hex(&p.epc).is_none() {
                out.push(format!("{k}.epc = {:?}: not a hex EPC", p.epc));
            }
            match (&p.position_m, &p.distances) {
                (Some(_), Some(_)) | (None, None) => {
                    out.push(format!("{k}: give exactly one of position_m and distances"))
                }
                (Some(pos), None) if !finite_within(pos, MAX_WORLD_COORDINATE_M) => out.push(
                    format!("{k}.position_m = {pos:?}: must be finite metres within ±{MAX_WORLD_COORDINATE_M}"),
                ),
                (None, Some(ds)) => {
                    if ds.is_empty() {
                        out.push(format!("{k}.distances: empty"));
                    }
                    for (j, d) in ds.iter().enumerate() {
                        if !(d.distance_m.is_finite()
                            && d.distance_m > 0.0
                            && d.distance_m <= MAX_WORLD_COORDINATE_M)
                        {
                            out.push(format!(
                                "{k}.distances[{j}].distance_m = {}: must be a positive length in metres",
                                d.distance_m
                            ));
                        }
                        if ds[..j].iter().any(|e| e.port == d.port) {
                            out.push(format!("{k}.distances[{j}].port = {}: listed twice", d.port));
                        }
                    }
                }
                _ => {}
            }
            for (key, v) in [("from_s", p.from_s), ("to_s", p.to_s)] {
                if let Some(v) = v {
                    if !v.is_finite() {
                        out.push(format!("{k}.{key} = {v}: must be finite seconds"));
                    }
                }
            }
            if let (Some(a), Some(b)) = (p.from_s, p.to_s) {
                if a >= b {
                    out.push(format!("{k}: from_s = {a} is not before to_s = {b}"));
                }
            }
            if p.session.as_deref().is_some_and(str::is_empty) {
                out.push(format!("{k}.session: empty"));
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

    /// Whether any placement gives a position (and so needs the antenna file).
    pub fn needs_antennas(&self) -> Option<usize> {
        self.placements.iter().position(|p| p.position_m.is_some())
    }

    /// The samples of Eq. 3.34 from the reads of one session: `session` is the session's name
    /// (what `placement.session` matches), `start` its t = 0 (UTC ns), `antennas` the antenna
    /// positions (needed when a placement gives `position_m`). Skipped reads are counted in
    /// `skips`. Call it on a checked file ([`Self::parse`]); placements with a bad EPC never
    /// match.
    ///
    /// # Errors
    /// [`PlacementError::Ambiguous`] when two placements claim a read;
    /// [`PlacementError::NeedAntennas`] when a position needs `antennas` and it is `None`.
    pub fn samples(
        &self,
        session: &str,
        start: Timestamp,
        reads: &[TagRead],
        antennas: Option<&AntennaFile>,
        skips: &mut PlacementSkips,
    ) -> Result<Vec<KnownDistanceSample>, PlacementError> {
        if antennas.is_none() {
            if let Some(i) = self.needs_antennas() {
                return Err(PlacementError::NeedAntennas(i));
            }
        }
        let parsed: Vec<Parsed> = self
            .placements
            .iter()
            .filter_map(|p| Epc::from_hex(&p.epc).map(|epc| Parsed { epc, p }))
            .collect();
        let mut out = Vec::new();
        for (i, r) in reads.iter().enumerate() {
            let t_s = r
                .first_seen_utc_us
                .map(|us| (i128::from(us) * 1000 - i128::from(start)) as f64 / 1e9);
            let mut claim: Option<(usize, &Placement)> = None;
            for (j, c) in parsed.iter().enumerate() {
                if c.epc != r.epc || !in_window(c.p, session, t_s) {
                    continue;
                }
                if let Some((first, _)) = claim {
                    return Err(PlacementError::Ambiguous {
                        session: session.to_owned(),
                        read: i,
                        epc: r.epc.to_hex(),
                        first,
                        second: j,
                    });
                }
                claim = Some((j, c.p));
            }
            let Some((_, p)) = claim else {
                skips.unplaced += 1;
                continue;
            };
            let (Some(antenna), Some(channel), Some(f), Some(phase)) =
                (r.antenna, r.channel_index, r.frequency_hz, r.phase_rad)
            else {
                skips.incomplete += 1;
                continue;
            };
            let distance = match (&p.position_m, &p.distances, antennas) {
                (Some(pos), _, Some(ants)) => ants
                    .get(antenna)
                    .map(|a| (Point3::from(a.position_m) - Point3::from(*pos)).norm()),
                (_, Some(ds), _) => ds.iter().find(|d| d.port == antenna).map(|d| d.distance_m),
                _ => None,
            };
            let Some(distance_m) = distance else {
                skips.unknown_port += 1;
                continue;
            };
            out.push(KnownDistanceSample {
                antenna,
                channel,
                frequency_hz: f64::from(f),
                phase_report_rad: phase,
                distance_m,
            });
        }
        Ok(out)
    }
}

/// Whether a read of `session` at `t_s` (seconds from its start, `None` if untimed) falls in
/// the placement's session and window. An untimed read matches only an unbounded window.
fn in_window(p: &Placement, session: &str, t_s: Option<f64>) -> bool {
    if p.session.as_deref().is_some_and(|s| s != session) {
        return false;
    }
    match (p.from_s, p.to_s, t_s) {
        (None, None, _) => true,
        (_, _, None) => false,
        (from, to, Some(t)) => from.is_none_or(|a| t >= a) && to.is_none_or(|b| t < b),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fusion::focus::calibration::antenna_file::AntennaEntry;

    const FILE: &str = r#"
format = "tagsight-known-distances"
version = 1
[[placement]]
epc = "E28011700000020C00000001"
position_m = [0.0, 0.0, 1.0]
session = "a"
from_s = 0.0
to_s = 5.0
[[placement]]
epc = "E28011700000020C00000001"
position_m = [0.0, 0.3, 1.0]
session = "a"
from_s = 5.0
[[placement]]
epc = "e28011700000020c00000002"
distances = [{ port = 1, distance_m = 0.5 }]
"#;

    fn read(epc: &str, antenna: u16, t_s: f64) -> TagRead {
        TagRead {
            epc: Epc::from_hex(epc).unwrap(),
            antenna: Some(antenna),
            channel_index: Some(3),
            frequency_hz: Some(921_125_000),
            phase_rad: Some(1.0),
            rssi_dbm: Some(-50.0),
            doppler_hz: None,
            first_seen_utc_us: Some(1_000_000 + (t_s * 1e6) as u64),
            rospec_id: None,
            tag_seen_count: None,
        }
    }

    fn antennas() -> AntennaFile {
        AntennaFile::new(vec![AntennaEntry {
            port: 1,
            position_m: [0.0, 0.0, 1.8],
            residual_rms_m: None,
        }])
    }

    #[test]
    fn reads_get_the_distance_of_their_placement() {
        let f = KnownDistancesFile::parse(FILE, Path::new("k.toml")).unwrap();
        let start = 1_000_000_000; // ns: the reads' t = 0
        let reads = [
            read("E28011700000020C00000001", 1, 1.0),
            read("E28011700000020C00000001", 1, 6.0),
            read("E28011700000020C00000002", 1, 6.0),
            read("E28011700000020C00000002", 2, 6.0), // no distance for port 2
            read("E28011700000020C00000009", 1, 6.0), // no placement
        ];
        let mut skips = PlacementSkips::default();
        let s = f
            .samples("a", start, &reads, Some(&antennas()), &mut skips)
            .unwrap();
        assert_eq!(s.len(), 3);
        assert!((s[0].distance_m - 0.8).abs() < 1e-12);
        assert!((s[1].distance_m - (0.8f64.powi(2) + 0.09).sqrt()).abs() < 1e-12);
        assert!((s[2].distance_m - 0.5).abs() < 1e-12);
        assert_eq!(s[0].frequency_hz, 921.125e6);
        assert_eq!(skips.unknown_port, 1);
        assert_eq!(skips.unplaced, 1);
        // Another session: the first tag's placements do not apply.
        let mut skips = PlacementSkips::default();
        let s = f
            .samples("b", start, &reads, Some(&antennas()), &mut skips)
            .unwrap();
        assert_eq!(s.len(), 1);
        assert_eq!(skips.unplaced, 3);
    }

    #[test]
    fn overlapping_placements_and_missing_antennas_are_errors() {
        let overlapping = FILE.replace("from_s = 5.0", "from_s = 4.0");
        let f = KnownDistancesFile::parse(&overlapping, Path::new("k.toml")).unwrap();
        let reads = [read("E28011700000020C00000001", 1, 4.5)];
        let e = f
            .samples(
                "a",
                1_000_000_000,
                &reads,
                Some(&antennas()),
                &mut PlacementSkips::default(),
            )
            .unwrap_err();
        assert!(
            matches!(
                e,
                PlacementError::Ambiguous {
                    first: 0,
                    second: 1,
                    ..
                }
            ),
            "{e}"
        );
        let e = f
            .samples("a", 0, &reads, None, &mut PlacementSkips::default())
            .unwrap_err();
        assert_eq!(e, PlacementError::NeedAntennas(0));
    }

    #[test]
    fn bad_files_name_every_problem() {
        let bad = r#"
format = "tagsight-known-distances"
version = 2
[[placement]]
epc = "XYZ"
position_m = [0.0, 0.0, 1.0]
distances = [{ port = 1, distance_m = -1.0 }]
from_s = 3.0
to_s = 1.0
"#;
        let e = KnownDistancesFile::parse(bad, Path::new("k.toml"))
            .unwrap_err()
            .to_string();
        for want in [
            "k.toml",
            "version 2",
            "placement[0].epc",
            "exactly one of",
            "from_s = 3",
        ] {
            assert!(e.contains(want), "{want} missing in {e}");
        }
        let e = KnownDistancesFile::parse(&FILE.replace("to_s", "until_s"), Path::new("k.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("until_s"), "{e}");
    }
}
