//! The plan of a reflector calibration (`tagsight calibrate phase-offsets --reflector FILE`):
//! which session is the reflector-free reference and which has the reflector W₁ at which
//! position Xₖ, the measured steps `D(Xₖ, Xₖ₊₁)`, the tags and the tag pairs with their
//! measured separations `D(Tₐ, T_b)` (thesis Sec. 3.3.2–3.3.5, Eq. 3.16–3.33; the method itself
//! is [`super::reflector::calibrate_with_reflector`], then Eq. 3.34–3.35).
//!
//! ```toml
//! format = "tagsight-reflector-calibration"
//! version = 1
//! step_direction = "increasing"    # d1 grows from one position to the next (the reflector moves
//!                                  # away); "decreasing", or "unknown" (steps must be < λ/4)
//! steps_m = [0.05, 0.05]           # D(X0, X1), D(X1, X2), ... (one fewer than positions)
//! tags = ["E28011700000020C00000001", "E28011700000020C00000002"]
//! antennas = [1, 2]                # optional: the ports to calibrate (default: all with reads)
//! [[pair]]
//! a = "E28011700000020C00000001"
//! b = "E28011700000020C00000002"
//! separation_m = 0.16              # D(Ta, Tb), must be < λ/2 (Eq. 3.31)
//! [[session]]
//! name = "reference"               # a session directory's name; no position: reflector absent
//! [[session]]
//! name = "x0"
//! position = 0                     # the reflector at X0
//! ```
//!
//! Every position 0..=steps_m.len() needs a session, and the reference one; the sessions given
//! on the command line and the plan's must be the same set.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::input_file::{self, InputFileError};
use super::reflector::{ReflectorRead, ReflectorSession, StepDirection, TagPair};
use crate::model::{Epc, TagRead};

/// `format` of a reflector plan.
pub const REFLECTOR_PLAN_FORMAT: &str = "tagsight-reflector-calibration";
/// `version` this code reads.
pub const REFLECTOR_PLAN_VERSION: u32 = 1;
/// Most reflector positions a plan may have.
pub const MAX_POSITIONS: usize = 1000;

/// How d₁ changes along the positions, as the file writes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PlanDirection {
    /// [`StepDirection::Unknown`].
    Unknown,
    /// [`StepDirection::Increasing`].
    Increasing,
    /// [`StepDirection::Decreasing`].
    Decreasing,
}

impl From<PlanDirection> for StepDirection {
    fn from(d: PlanDirection) -> Self {
        match d {
            PlanDirection::Unknown => StepDirection::Unknown,
            PlanDirection::Increasing => StepDirection::Increasing,
            PlanDirection::Decreasing => StepDirection::Decreasing,
        }
    }
}

/// A tag pair by EPC.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanPair {
    /// First tag's EPC.
    pub a: String,
    /// Second tag's EPC.
    pub b: String,
    /// Their measured separation, m.
    pub separation_m: f64,
}

/// One session of the plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanSession {
    /// The session directory's name (last path component).
    pub name: String,
    /// The reflector's position index; absent for the reflector-free reference.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position: Option<usize>,
}

/// The file (module documentation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReflectorPlan {
    /// Always [`REFLECTOR_PLAN_FORMAT`].
    pub format: String,
    /// [`REFLECTOR_PLAN_VERSION`].
    pub version: u32,
    /// How d₁ changes along the positions.
    pub step_direction: PlanDirection,
    /// `D(Xₖ, Xₖ₊₁)`, m.
    pub steps_m: Vec<f64>,
    /// The tags' EPCs.
    pub tags: Vec<String>,
    /// The ports to calibrate; absent: every port with reads.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub antennas: Option<Vec<u16>>,
    /// The tag pairs.
    #[serde(rename = "pair", default)]
    pub pairs: Vec<PlanPair>,
    /// The sessions.
    #[serde(rename = "session", default)]
    pub sessions: Vec<PlanSession>,
}

/// Why reads cannot be assembled into a reflector session.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// A session given is not in the plan.
    #[error("session {0:?} is not in the reflector plan (its [[session]] names)")]
    UnknownSession(String),
    /// A session of the plan was not given.
    #[error("the reflector plan's session {0:?} was not given")]
    MissingSession(String),
}

/// Reads left out, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct PlanSkips {
    /// An EPC that is not among the plan's tags.
    pub other_tag: usize,
    /// A read lacking antenna, channel, frequency, phase or RSSI.
    pub incomplete: usize,
    /// A port not among the plan's `antennas`.
    pub other_antenna: usize,
}

impl ReflectorPlan {
    /// Every problem with the content, each naming its key.
    pub fn problems(&self) -> Vec<String> {
        let mut out = Vec::new();
        input_file::header_problems(
            &mut out,
            (&self.format, REFLECTOR_PLAN_FORMAT),
            (self.version, REFLECTOR_PLAN_VERSION),
        );
        if self.steps_m.is_empty() {
            out.push("steps_m: at least one step (two positions) is needed".into());
        }
        if self.steps_m.len() >= MAX_POSITIONS {
            out.push(format!("steps_m: more than {MAX_POSITIONS} positions"));
        }
        for (i, d) in self.steps_m.iter().enumerate() {
            if !(d.is_finite() && *d > 0.0 && *d <= 10.0) {
                out.push(format!(
                    "steps_m[{i}] = {d}: must be a positive length in metres"
                ));
            }
        }
        if self.tags.len() < 2 {
            out.push("tags: at least two tags are needed".into());
        }
        for (i, t) in self.tags.iter().enumerate() {
            match Epc::from_hex(t) {
                None => out.push(format!("tags[{i}] = {t:?}: not a hex EPC")),
                Some(e) => {
                    if self.tags[..i]
                        .iter()
                        .any(|u| Epc::from_hex(u).is_some_and(|u| u == e))
                    {
                        out.push(format!("tags[{i}] = {t:?}: listed twice"));
                    }
                }
            }
        }
        if self.pairs.is_empty() {
            out.push("no [[pair]] entry".into());
        }
        for (i, p) in self.pairs.iter().enumerate() {
            for (k, epc) in [("a", &p.a), ("b", &p.b)] {
                if self.tag_index(epc).is_none() {
                    out.push(format!("pair[{i}].{k} = {epc:?}: not among tags"));
                }
            }
            if self.tag_index(&p.a).is_some() && self.tag_index(&p.a) == self.tag_index(&p.b) {
                out.push(format!("pair[{i}]: a and b are the same tag"));
            }
            if !(p.separation_m.is_finite() && p.separation_m > 0.0 && p.separation_m <= 10.0) {
                out.push(format!(
                    "pair[{i}].separation_m = {}: must be a positive length in metres",
                    p.separation_m
                ));
            }
        }
        let positions = self.steps_m.len() + 1;
        let mut reference = 0;
        let mut seen = vec![false; positions.min(MAX_POSITIONS)];
        for (i, s) in self.sessions.iter().enumerate() {
            if s.name.is_empty() {
                out.push(format!("session[{i}].name: empty"));
            }
            if self.sessions[..i].iter().any(|t| t.name == s.name) {
                out.push(format!("session[{i}].name = {:?}: listed twice", s.name));
            }
            match s.position {
                None => reference += 1,
                Some(k) => match seen.get_mut(k) {
                    Some(slot) => *slot = true,
                    None => out.push(format!(
                        "session[{i}].position = {k}: beyond the {positions} positions steps_m gives"
                    )),
                },
            }
        }
        if reference != 1 {
            out.push(format!(
                "exactly one [[session]] without position (the reflector-free reference) is needed, found {reference}"
            ));
        }
        for (k, s) in seen.iter().enumerate() {
            if !s {
                out.push(format!("no [[session]] has the reflector at position {k}"));
            }
        }
        if let Some(a) = &self.antennas {
            if a.is_empty() {
                out.push("antennas: empty (leave it out for every port)".into());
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

    /// The index of `epc` among the plan's tags.
    pub fn tag_index(&self, epc: &str) -> Option<usize> {
        let e = Epc::from_hex(epc)?;
        self.tags
            .iter()
            .position(|t| Epc::from_hex(t).is_some_and(|t| t == e))
    }

    /// One [`ReflectorSession`] per antenna (ascending port) from the reads of every session,
    /// each given as `(name, reads)`. Call it on a checked plan ([`Self::parse`]).
    ///
    /// # Errors
    /// [`PlanError`] when the sessions given and the plan's differ.
    pub fn sessions_per_antenna(
        &self,
        sessions: &[(String, &[TagRead])],
        skips: &mut PlanSkips,
    ) -> Result<Vec<ReflectorSession>, PlanError> {
        for (name, _) in sessions {
            if !self.sessions.iter().any(|s| &s.name == name) {
                return Err(PlanError::UnknownSession(name.clone()));
            }
        }
        for s in &self.sessions {
            if !sessions.iter().any(|(n, _)| n == &s.name) {
                return Err(PlanError::MissingSession(s.name.clone()));
            }
        }
        let epcs: Vec<Option<Epc>> = self.tags.iter().map(|t| Epc::from_hex(t)).collect();
        let pairs: Vec<TagPair> = self
            .pairs
            .iter()
            .filter_map(|p| {
                Some(TagPair {
                    a: self.tag_index(&p.a)?,
                    b: self.tag_index(&p.b)?,
                    separation_m: p.separation_m,
                })
            })
            .collect();
        let mut per_antenna: std::collections::BTreeMap<u16, Vec<ReflectorRead>> =
            std::collections::BTreeMap::new();
        for (name, reads) in sessions {
            let position = self
                .sessions
                .iter()
                .find(|s| &s.name == name)
                .and_then(|s| s.position);
            for r in reads.iter() {
                let Some(tag) = epcs.iter().position(|e| e.as_ref() == Some(&r.epc)) else {
                    skips.other_tag += 1;
                    continue;
                };
                let (Some(antenna), Some(channel), Some(f), Some(phase), Some(rssi)) = (
                    r.antenna,
                    r.channel_index,
                    r.frequency_hz,
                    r.phase_rad,
                    r.rssi_dbm,
                ) else {
                    skips.incomplete += 1;
                    continue;
                };
                if self
                    .antennas
                    .as_ref()
                    .is_some_and(|a| !a.contains(&antenna))
                {
                    skips.other_antenna += 1;
                    continue;
                }
                per_antenna.entry(antenna).or_default().push(ReflectorRead {
                    tag,
                    channel,
                    frequency_hz: f64::from(f),
                    position,
                    phase_report_rad: phase,
                    rssi_dbm: rssi,
                });
            }
        }
        Ok(per_antenna
            .into_iter()
            .map(|(antenna, reads)| ReflectorSession {
                antenna,
                steps_m: self.steps_m.clone(),
                step_direction: self.step_direction.into(),
                pairs: pairs.clone(),
                reads,
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PLAN: &str = r#"
format = "tagsight-reflector-calibration"
version = 1
step_direction = "increasing"
steps_m = [0.05]
tags = ["E28011700000020C00000001", "E28011700000020C00000002"]
[[pair]]
a = "E28011700000020C00000001"
b = "e28011700000020c00000002"
separation_m = 0.16
[[session]]
name = "ref"
[[session]]
name = "x0"
position = 0
[[session]]
name = "x1"
position = 1
"#;

    fn read(epc: &str, antenna: u16) -> TagRead {
        TagRead {
            epc: Epc::from_hex(epc).unwrap(),
            antenna: Some(antenna),
            channel_index: Some(1),
            frequency_hz: Some(920_625_000),
            phase_rad: Some(1.0),
            rssi_dbm: Some(-50.0),
            doppler_hz: None,
            first_seen_utc_us: None,
            rospec_id: None,
            tag_seen_count: None,
        }
    }

    #[test]
    fn reads_are_sorted_by_antenna_tag_and_position() {
        let plan = ReflectorPlan::parse(PLAN, Path::new("p.toml")).unwrap();
        let r_ref = [
            read("E28011700000020C00000001", 1),
            read("E28011700000020C00000002", 2),
            read("E28011700000020C00000009", 1),
        ];
        let r_x0 = [read("E28011700000020C00000002", 1)];
        let r_x1: [TagRead; 0] = [];
        let given = [
            ("ref".to_owned(), &r_ref[..]),
            ("x0".to_owned(), &r_x0[..]),
            ("x1".to_owned(), &r_x1[..]),
        ];
        let mut skips = PlanSkips::default();
        let s = plan.sessions_per_antenna(&given, &mut skips).unwrap();
        assert_eq!(s.len(), 2);
        assert_eq!(s[0].antenna, 1);
        assert_eq!(s[0].reads.len(), 2);
        assert_eq!(s[0].reads[0].position, None);
        assert_eq!((s[0].reads[1].tag, s[0].reads[1].position), (1, Some(0)));
        assert_eq!(s[1].reads[0].tag, 1);
        assert_eq!(s[0].pairs[0].b, 1);
        assert_eq!(s[0].step_direction, StepDirection::Increasing);
        assert_eq!(skips.other_tag, 1);
        let e = plan
            .sessions_per_antenna(&given[..2], &mut skips)
            .unwrap_err();
        assert_eq!(e, PlanError::MissingSession("x1".into()));
        let extra = [("ref".to_owned(), &r_ref[..]), ("zz".to_owned(), &r_x1[..])];
        let e = plan.sessions_per_antenna(&extra, &mut skips).unwrap_err();
        assert_eq!(e, PlanError::UnknownSession("zz".into()));
    }

    #[test]
    fn bad_plans_name_every_problem() {
        let bad = PLAN
            .replace("steps_m = [0.05]", "steps_m = [0.05, -1.0]")
            .replace(
                "b = \"e28011700000020c00000002\"",
                "b = \"E28011700000020C0000000F\"",
            )
            .replace("[[session]]\nname = \"ref\"\n", "");
        let e = ReflectorPlan::parse(&bad, Path::new("p.toml"))
            .unwrap_err()
            .to_string();
        for want in [
            "p.toml",
            "steps_m[1] = -1",
            "pair[0].b",
            "without position",
            "position 2",
        ] {
            assert!(e.contains(want), "{want} missing in {e}");
        }
    }
}
