//! Reading the calibration tools' input files (tape measurements, known tag placements, the
//! reflector plan, antenna positions): size-capped, UTF-8, TOML parsed into a schema with unknown keys refused,
//! then checked, every problem named with the file. No thesis equation lives here; the files
//! feed Eq. 3.36 ([`super::measurements`]), Eq. 3.34–3.35 ([`super::known_placements`]) and
//! Eq. 3.16–3.35 ([`super::reflector_plan`]).

use std::path::{Path, PathBuf};

/// Largest input file read, bytes.
pub const MAX_INPUT_FILE_BYTES: u64 = 1 << 20;

/// Why an input file cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum InputFileError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The file is not TOML of the expected schema, or its content is wrong (every problem).
    #[error("{}: {}", path.display(), problems.join("; "))]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong, each naming the key.
        problems: Vec<String>,
    },
}

impl InputFileError {
    /// An [`InputFileError::Invalid`] for `path`.
    pub fn invalid(path: &Path, problems: Vec<String>) -> Self {
        Self::Invalid {
            path: path.to_path_buf(),
            problems,
        }
    }
}

/// Reads `path` as UTF-8 text of at most [`MAX_INPUT_FILE_BYTES`].
///
/// # Errors
/// [`InputFileError::Io`]; [`InputFileError::Invalid`] for a file too large or not UTF-8.
pub fn read_text(path: &Path) -> Result<String, InputFileError> {
    let io = |source| InputFileError::Io {
        path: path.to_path_buf(),
        source,
    };
    let bytes = crate::bounded_read::read_capped(path, MAX_INPUT_FILE_BYTES)
        .map_err(io)?
        .map_err(|t| {
            InputFileError::invalid(
                path,
                vec![format!(
                    "{} bytes: larger than the {MAX_INPUT_FILE_BYTES} an input file may be",
                    t.size
                )],
            )
        })?;
    String::from_utf8(bytes)
        .map_err(|_| InputFileError::invalid(path, vec!["not UTF-8 text".into()]))
}

/// Parses `text` into `T` (TOML), naming `path` and the line and key in the error.
///
/// # Errors
/// [`InputFileError::Invalid`] with the parser's message.
pub fn parse_toml<T: serde::de::DeserializeOwned>(
    text: &str,
    path: &Path,
) -> Result<T, InputFileError> {
    toml::from_str(text).map_err(|e| InputFileError::invalid(path, vec![e.to_string()]))
}

/// Parses `text` into `T` (as [`parse_toml`]) and runs `problems` on it: the file, or an
/// [`InputFileError::Invalid`] naming every problem; `path` only names it in errors.
///
/// # Errors
/// As [`parse_toml`]; [`InputFileError::Invalid`] when `problems` finds any.
pub fn parse_checked<T: serde::de::DeserializeOwned>(
    text: &str,
    path: &Path,
    problems: impl Fn(&T) -> Vec<String>,
) -> Result<T, InputFileError> {
    let file: T = parse_toml(text, path)?;
    let found = problems(&file);
    if found.is_empty() {
        Ok(file)
    } else {
        Err(InputFileError::invalid(path, found))
    }
}

/// [`read_text`], then [`parse_checked`].
///
/// # Errors
/// As those two.
pub fn load_checked<T: serde::de::DeserializeOwned>(
    path: &Path,
    problems: impl Fn(&T) -> Vec<String>,
) -> Result<T, InputFileError> {
    parse_checked(&read_text(path)?, path, problems)
}

/// The problems of a versioned file's header: its `format` and `version` against the ones
/// this build reads, pushed onto `out`.
pub fn header_problems(
    out: &mut Vec<String>,
    (format, expected_format): (&str, &str),
    (version, expected_version): (u32, u32),
) {
    if format != expected_format {
        out.push(format!(
            "format is {format:?}, expected {expected_format:?}"
        ));
    }
    if version != expected_version {
        out.push(format!(
            "version {version} is not supported (this build reads {expected_version})"
        ));
    }
}

/// Whether every coordinate of `p` is finite and within `limit` metres of the origin.
pub fn finite_within(p: &[f64; 3], limit: f64) -> bool {
    p.iter().all(|v| v.is_finite() && v.abs() <= limit)
}
