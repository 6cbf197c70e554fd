//! Pattern files: a [`PatternSet`] as JSON, with a `format_version` and the spec (geometry,
//! frequency, grid) it was computed for. [`load_for`] refuses a file computed for another spec,
//! naming every field that differs; a consumer (the `orien3d` task) loads its patterns with it
//! and refuses to start on any error.

use std::path::{Path, PathBuf};

use serde_json::Value;

use super::pattern::{Geometry, PatternSet, PatternSpec};

/// The format this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;

/// Largest pattern file read, bytes.
pub const MAX_FILE_BYTES: u64 = 512 << 20;

/// Relative tolerance when comparing a file's spec with the requested one (JSON round-trips
/// f64 exactly; the margin only absorbs a spec typed by hand in another unit).
pub const SPEC_TOLERANCE: f64 = 1e-9;

/// Why a pattern file cannot be written or used.
#[derive(Debug, thiserror::Error)]
pub enum PatternFileError {
    /// Reading or writing failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Not JSON, or not a pattern set (the message has the line, column and field path).
    #[error("{}: {message}", path.display())]
    Syntax {
        /// The file.
        path: PathBuf,
        /// serde_json's message with the field path.
        message: String,
    },
    /// A format version this build does not read.
    #[error(
        "{}: format_version {}, this build reads {FORMAT_VERSION}: recompute it with \
         `tagsight pattern`",
        path.display(),
        found.map_or_else(|| "missing".to_owned(), |v| v.to_string())
    )]
    Version {
        /// The file.
        path: PathBuf,
        /// The file's version (`None`: missing or not a number).
        found: Option<u64>,
    },
    /// The content contradicts itself (table sizes, pair terms, non-finite numbers).
    #[error("{}: {}", path.display(), problems.join("; "))]
    Invalid {
        /// The file.
        path: PathBuf,
        /// Every problem found.
        problems: Vec<String>,
    },
    /// Computed for another geometry, frequency or grid.
    #[error(
        "{}: computed for another spec ({}): recompute it with `tagsight pattern`",
        path.display(),
        differences.join("; ")
    )]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// `field: file X, requested Y`, one per differing field.
        differences: Vec<String>,
    },
    /// The file is larger than [`MAX_FILE_BYTES`].
    #[error("{}: larger than {MAX_FILE_BYTES} bytes", path.display())]
    TooLarge {
        /// The file.
        path: PathBuf,
    },
}

/// Every internal inconsistency of `set` (empty: none).
pub fn problems(set: &PatternSet) -> Vec<String> {
    let mut out = Vec::new();
    if set.format_version != FORMAT_VERSION {
        out.push(format!(
            "format_version {} is not {FORMAT_VERSION}",
            set.format_version
        ));
    }
    if let Err(e) = set.spec.grid.validate() {
        out.push(e.to_string());
    }
    let (na, ne) = (
        set.spec.grid.azimuth.count as usize,
        set.spec.grid.elevation.count as usize,
    );
    let mut element = |name: &str, e: &super::pattern::ElementPattern| {
        for (table, rows) in [
            ("directivity_dbi", e.directivity_dbi.len()),
            ("e_theta", e.e_theta.len()),
            ("e_phi", e.e_phi.len()),
        ] {
            if rows != na {
                out.push(format!(
                    "{name}.{table}: {rows} azimuths, the grid has {na}"
                ));
            }
        }
        let cols_ok = e.directivity_dbi.iter().all(|r| r.len() == ne)
            && e.e_theta.iter().all(|r| r.len() == ne)
            && e.e_phi.iter().all(|r| r.len() == ne);
        if !cols_ok {
            out.push(format!("{name}: a row without {ne} elevations"));
        }
        let finite = e.directivity_dbi.iter().flatten().all(|v| v.is_finite())
            && e.e_theta
                .iter()
                .chain(&e.e_phi)
                .flatten()
                .all(|p| p.magnitude.is_finite() && p.phase_deg.is_finite())
            && [
                e.input_impedance.resistance_ohm,
                e.input_impedance.reactance_ohm,
                e.input_power_w,
                e.radiated_power_w,
            ]
            .iter()
            .all(|v| v.is_finite());
        if !finite {
            out.push(format!("{name}: a number that is not finite"));
        }
    };
    element("isolated", &set.isolated);
    match (&set.spec.geometry, &set.pair) {
        (Geometry::Pair { .. }, None) => out.push("a pair geometry without pair terms".into()),
        (Geometry::Single { .. }, Some(_)) => {
            out.push("pair terms for a single-antenna geometry".into())
        }
        (_, Some(p)) => {
            element("pair.elements[0]", &p.elements[0]);
            element("pair.elements[1]", &p.elements[1]);
            let t = &p.two_port;
            let nums = [
                p.chip_impedance.resistance_ohm,
                p.chip_impedance.reactance_ohm,
                t.z11.resistance_ohm,
                t.z11.reactance_ohm,
                t.z12.resistance_ohm,
                t.z12.reactance_ohm,
                t.z21.resistance_ohm,
                t.z21.reactance_ohm,
                t.z22.resistance_ohm,
                t.z22.reactance_ohm,
                p.toward_neighbour_dbi[0],
                p.toward_neighbour_dbi[1],
            ];
            if !nums.iter().all(|v| v.is_finite()) {
                out.push("pair: a number that is not finite".into());
            }
        }
        (Geometry::Single { .. }, None) => {}
    }
    out
}

/// Writes `set` to `path` (pretty JSON, through a temporary file renamed into place).
pub fn save(path: &Path, set: &PatternSet) -> Result<(), PatternFileError> {
    let p = problems(set);
    if !p.is_empty() {
        return Err(PatternFileError::Invalid {
            path: path.to_path_buf(),
            problems: p,
        });
    }
    let io = |source| PatternFileError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut text = serde_json::to_string_pretty(set).map_err(|e| PatternFileError::Syntax {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    text.push('\n');
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut tmp = tempfile::NamedTempFile::new_in(dir).map_err(io)?;
    std::io::Write::write_all(&mut tmp, text.as_bytes()).map_err(io)?;
    // Readable by all, as a file written with std::fs::write under the usual umask (the
    // temporary file is created 0600).
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        tmp.as_file()
            .set_permissions(std::fs::Permissions::from_mode(0o644))
            .map_err(io)?;
    }
    tmp.persist(path).map_err(|e| io(e.error))?;
    Ok(())
}

/// Reads a pattern file: its version first, then the whole set, then its consistency.
pub fn load(path: &Path) -> Result<PatternSet, PatternFileError> {
    let io = |source| PatternFileError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let mut bytes = Vec::new();
    std::io::Read::read_to_end(
        &mut std::io::Read::take(file, MAX_FILE_BYTES + 1),
        &mut bytes,
    )
    .map_err(io)?;
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(PatternFileError::TooLarge {
            path: path.to_path_buf(),
        });
    }
    parse(path, &bytes)
}

/// [`load`] on bytes already read (`path` only names them in errors).
pub fn parse(path: &Path, bytes: &[u8]) -> Result<PatternSet, PatternFileError> {
    let syntax = |message: String| PatternFileError::Syntax {
        path: path.to_path_buf(),
        message,
    };
    let value: Value = serde_json::from_slice(bytes).map_err(|e| syntax(e.to_string()))?;
    let found = value.get("format_version").and_then(Value::as_u64);
    if found != Some(u64::from(FORMAT_VERSION)) {
        return Err(PatternFileError::Version {
            path: path.to_path_buf(),
            found,
        });
    }
    // Parse the text again (not the Value) so that errors keep their line and column.
    let de = &mut serde_json::Deserializer::from_slice(bytes);
    let set: PatternSet = serde_path_to_error::deserialize(de).map_err(|e| {
        let at = e.path().to_string();
        syntax(format!("{at}: {}", e.into_inner()))
    })?;
    let p = problems(&set);
    if !p.is_empty() {
        return Err(PatternFileError::Invalid {
            path: path.to_path_buf(),
            problems: p,
        });
    }
    Ok(set)
}

/// Reads a pattern file and checks that it was computed for `spec`.
pub fn load_for(path: &Path, spec: &PatternSpec) -> Result<PatternSet, PatternFileError> {
    let set = load(path)?;
    let differences = spec_differences(&set.spec, spec);
    if !differences.is_empty() {
        return Err(PatternFileError::Mismatch {
            path: path.to_path_buf(),
            differences,
        });
    }
    Ok(set)
}

/// Every field where `file` differs from `requested`, as `path: file X, requested Y`.
pub fn spec_differences(file: &PatternSpec, requested: &PatternSpec) -> Vec<String> {
    let (a, b) = match (serde_json::to_value(file), serde_json::to_value(requested)) {
        (Ok(a), Ok(b)) => (a, b),
        _ => return vec!["spec: cannot be compared (a number is not finite)".into()],
    };
    let mut out = Vec::new();
    diff("spec", &a, &b, &mut out);
    out
}

fn diff(at: &str, a: &Value, b: &Value, out: &mut Vec<String>) {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
            for k in keys {
                let here = format!("{at}.{k}");
                match (x.get(k), y.get(k)) {
                    (Some(p), Some(q)) => diff(&here, p, q, out),
                    (p, q) => out.push(format!("{here}: file {}, requested {}", show(p), show(q))),
                }
            }
        }
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (
                x.as_f64().unwrap_or(f64::NAN),
                y.as_f64().unwrap_or(f64::NAN),
            );
            let close = (x - y).abs() <= SPEC_TOLERANCE * x.abs().max(y.abs());
            if !close {
                out.push(format!("{at}: file {x}, requested {y}"));
            }
        }
        _ if a == b => {}
        _ => out.push(format!("{at}: file {a}, requested {b}")),
    }
}

fn show(v: Option<&Value>) -> String {
    v.map_or_else(|| "(absent)".to_owned(), Value::to_string)
}

#[cfg(test)]
mod tests {
    use super::super::deck::AngleSteps;
    use super::super::geometry::{MeanderDipole, StraightDipole, TagModel, TagPair};
    use super::super::output::Polar;
    use super::super::pattern::{ElementPattern, Impedance, PairTerms, PatternGrid, TwoPort};
    use super::*;

    fn element(na: usize, ne: usize, seed: f64) -> ElementPattern {
        let polar = |i: usize, j: usize| Polar {
            magnitude: seed + (i * ne + j) as f64 * 1e-3,
            phase_deg: -170.0 + (i + j) as f64,
        };
        ElementPattern {
            input_impedance: Impedance {
                resistance_ohm: seed,
                reactance_ohm: -seed / 3.0,
            },
            input_power_w: 1e-3 * seed,
            radiated_power_w: 0.9e-3 * seed,
            directivity_dbi: (0..na)
                .map(|i| (0..ne).map(|j| (i as f64 - j as f64) / 7.0).collect())
                .collect(),
            e_theta: (0..na)
                .map(|i| (0..ne).map(|j| polar(i, j)).collect())
                .collect(),
            e_phi: (0..na)
                .map(|i| (0..ne).map(|j| polar(j, i)).collect())
                .collect(),
        }
    }

    fn pair_set() -> PatternSet {
        let grid = PatternGrid {
            azimuth: AngleSteps {
                start_deg: 0.0,
                step_deg: 45.0,
                count: 5,
            },
            elevation: AngleSteps {
                start_deg: 0.0,
                step_deg: 30.0,
                count: 4,
            },
        };
        let z = |r: f64, x: f64| Impedance {
            resistance_ohm: r,
            reactance_ohm: x,
        };
        PatternSet {
            format_version: FORMAT_VERSION,
            computed_with: "test".into(),
            spec: PatternSpec {
                geometry: Geometry::Pair {
                    pair: TagPair {
                        tag: TagModel::MeanderDipole(MeanderDipole::e51_like()),
                        spacing_m: 0.04,
                    },
                },
                frequency_hz: 920.625e6,
                grid,
            },
            isolated: element(5, 4, 1.0 / 3.0),
            pair: Some(PairTerms {
                chip_impedance: z(43.1, -190.2),
                two_port: TwoPort {
                    method: "test".into(),
                    z11: z(1.0, 2.0),
                    z12: z(0.1, -0.2),
                    z21: z(0.1, -0.2),
                    z22: z(1.0, 2.0),
                },
                toward_neighbour_dbi: [-3.25, -3.26],
                elements: [element(5, 4, 2.0), element(5, 4, 3.0)],
            }),
        }
    }

    #[test]
    fn round_trip_is_exact() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("pair.json");
        let set = pair_set();
        save(&path, &set).unwrap();
        assert_eq!(load_for(&path, &set.spec).unwrap(), set);
    }

    #[test]
    fn another_spec_is_refused_naming_the_fields() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("pair.json");
        let set = pair_set();
        save(&path, &set).unwrap();
        let mut other = set.spec.clone();
        other.frequency_hz = 915e6;
        if let Geometry::Pair { pair } = &mut other.geometry {
            pair.spacing_m = 0.05;
        }
        let e = load_for(&path, &other).unwrap_err();
        let PatternFileError::Mismatch { differences, .. } = &e else {
            panic!("{e}");
        };
        assert_eq!(
            differences,
            &[
                "spec.frequency_hz: file 920625000, requested 915000000".to_owned(),
                "spec.geometry.pair.spacing_m: file 0.04, requested 0.05".to_owned(),
            ]
        );
        let mut single = set.spec.clone();
        single.geometry = Geometry::Single {
            antenna: TagModel::StraightDipole(StraightDipole::half_wave(920.625e6)),
        };
        let e = load_for(&path, &single).unwrap_err();
        assert!(
            e.to_string()
                .contains("spec.geometry.kind: file \"pair\", requested \"single\""),
            "{e}"
        );
    }

    #[test]
    fn another_version_is_refused_before_anything_else() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v2.json");
        std::fs::write(&path, r#"{"format_version": 2, "whatever": true}"#).unwrap();
        let e = load(&path).unwrap_err();
        assert!(
            matches!(e, PatternFileError::Version { found: Some(2), .. }),
            "{e}"
        );
        std::fs::write(&path, "{}").unwrap();
        assert!(matches!(
            load(&path).unwrap_err(),
            PatternFileError::Version { found: None, .. }
        ));
    }

    #[test]
    fn broken_files_are_refused_with_a_place() {
        let set = pair_set();
        let text = serde_json::to_string_pretty(&set).unwrap();
        let p = Path::new("x.json");
        // A wrong type deep inside: the error names the field path (down to the tagged
        // geometry, which serde reads as a whole) and the line.
        let bad = text.replacen("\"spacing_m\": 0.04", "\"spacing_m\": \"4 cm\"", 1);
        let e = parse(p, bad.as_bytes()).unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("spec.geometry: invalid type: string \"4 cm\""),
            "{msg}"
        );
        assert!(msg.contains("line"), "{msg}");
        // A table of the wrong size.
        let mut short = set.clone();
        short.isolated.directivity_dbi.pop();
        let e = parse(p, serde_json::to_string(&short).unwrap().as_bytes()).unwrap_err();
        assert!(matches!(e, PatternFileError::Invalid { .. }), "{e}");
        // Truncated JSON.
        let e = parse(p, &text.as_bytes()[..text.len() / 2]).unwrap_err();
        assert!(matches!(e, PatternFileError::Syntax { .. }), "{e}");
        // Not finite: refused on save.
        let mut nan = set;
        nan.isolated.directivity_dbi[0][0] = f64::NAN;
        assert!(matches!(
            save(Path::new("/nonexistent/x.json"), &nan),
            Err(PatternFileError::Invalid { .. })
        ));
    }
}
