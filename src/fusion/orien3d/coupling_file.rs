//! The coupling-calibration file (`coupling.toml`): the tag phase shift φ_T (Eq. 5.24) and the
//! scaled modulation factor ε²ρ_T^Δ (Eq. 5.28) of one tag pair, from `tagsight calibrate
//! orien3d` (thesis Sec. 5.5); the `orien3d` task reads it (`calibration.coupling`) in place of
//! its params' `tag_phase_shift_rad` and `modulation_factor`.
//!
//! ```toml
//! format = "tagsight-orien3d-coupling"
//! version = 1
//! example = true                 # optional: made from simulated sessions
//! tag_spacing_m = 0.04           # D the recordings were made at
//! tag_phase_shift_rad = 3.52     # φ_T*, the median over recordings (Fig. 5.5d)
//! modulation_factor = 1.41       # ε²ρ_T^Δ at φ_T*, the median (Table 5.1)
//! recordings = 200               # coupling/non-coupling window pairs
//! used_for_phase = 180           # those meeting Eq. 5.21b
//! used_for_modulation = 175
//! ```
//!
//! Outside input: size-capped, parsed into the schema (unknown keys refused), then checked
//! (format, version, finite values in the task's ranges), every problem named.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::fusion::focus::calibration::input_file::{self, InputFileError};

/// `format` of a coupling file.
pub const COUPLING_FILE_FORMAT: &str = "tagsight-orien3d-coupling";
/// `version` this code writes and reads.
pub const COUPLING_FILE_VERSION: u32 = 1;

/// The file (module documentation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CouplingFile {
    /// Always [`COUPLING_FILE_FORMAT`].
    pub format: String,
    /// [`COUPLING_FILE_VERSION`].
    pub version: u32,
    /// `true` in an example made from simulated sessions.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub example: bool,
    /// D, metres.
    pub tag_spacing_m: f64,
    /// φ_T, radians, in `[0, 2π]`.
    pub tag_phase_shift_rad: f64,
    /// ε²ρ_T^Δ, > 0 and ≤ 100.
    pub modulation_factor: f64,
    /// Recordings (window pairs) given.
    pub recordings: usize,
    /// Recordings behind φ_T.
    pub used_for_phase: usize,
    /// Recordings behind ε²ρ_T^Δ.
    pub used_for_modulation: usize,
}

/// Every problem of `f`.
pub fn problems(f: &CouplingFile) -> Vec<String> {
    let mut out = Vec::new();
    input_file::header_problems(
        &mut out,
        (&f.format, COUPLING_FILE_FORMAT),
        (f.version, COUPLING_FILE_VERSION),
    );
    if !(f.tag_spacing_m.is_finite() && (0.01..=0.2).contains(&f.tag_spacing_m)) {
        out.push(format!(
            "tag_spacing_m = {}: must be 0.01..=0.2 m",
            f.tag_spacing_m
        ));
    }
    if !(f.tag_phase_shift_rad.is_finite()
        && (0.0..=std::f64::consts::TAU).contains(&f.tag_phase_shift_rad))
    {
        out.push(format!(
            "tag_phase_shift_rad = {}: must be 0..=2π",
            f.tag_phase_shift_rad
        ));
    }
    if !(f.modulation_factor.is_finite()
        && f.modulation_factor > 0.0
        && f.modulation_factor <= 100.0)
    {
        out.push(format!(
            "modulation_factor = {}: must be > 0 and <= 100",
            f.modulation_factor
        ));
    }
    if f.used_for_phase == 0 || f.used_for_modulation == 0 {
        out.push(
            "no recording behind the values (used_for_phase / used_for_modulation = 0)".into(),
        );
    }
    out
}

/// Reads and checks a coupling file.
///
/// # Errors
/// [`InputFileError`] naming the file and every problem.
pub fn load(path: &Path) -> Result<CouplingFile, InputFileError> {
    input_file::load_checked(path, problems)
}

/// The file's text: `header` lines as comments, then the TOML.
///
/// # Errors
/// When the values cannot be written as TOML.
pub fn to_toml(f: &CouplingFile, header: &[String]) -> Result<String, toml::ser::Error> {
    let mut text: String = header.iter().map(|l| format!("# {l}\n")).collect();
    text.push_str(&toml::to_string(f)?);
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file() -> CouplingFile {
        CouplingFile {
            format: COUPLING_FILE_FORMAT.into(),
            version: COUPLING_FILE_VERSION,
            example: true,
            tag_spacing_m: 0.04,
            tag_phase_shift_rad: 3.5,
            modulation_factor: 1.4,
            recordings: 10,
            used_for_phase: 9,
            used_for_modulation: 8,
        }
    }

    #[test]
    fn a_file_round_trips_and_bad_values_are_named() {
        let f = file();
        let text = to_toml(&f, &["made by a test".into()]).unwrap();
        let back: CouplingFile =
            input_file::parse_checked(&text, Path::new("c.toml"), problems).unwrap();
        assert_eq!(back, f);
        let mut bad = file();
        bad.modulation_factor = f64::NAN;
        bad.tag_phase_shift_rad = 7.0;
        bad.format = "x".into();
        let p = problems(&bad);
        assert_eq!(p.len(), 3, "{p:?}");
        assert!(p.iter().any(|s| s.contains("modulation_factor")));
        let e =
            input_file::parse_checked::<CouplingFile>("format = 1", Path::new("c.toml"), problems)
                .unwrap_err();
        assert!(e.to_string().contains("c.toml"), "{e}");
    }
}
