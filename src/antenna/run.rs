//! Running nec2c: the deck is written into a fresh temporary directory, `nec2c -i deck.nec -o
//! deck.out` runs there (relative names: nec2c refuses file names longer than 75 characters)
//! under a time limit, and the output file is read back. The directory is removed afterwards,
//! whatever happened.

use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::time::Duration;

/// The Debian package that provides the solver.
pub const NEC2C_PACKAGE: &str = "nec2c";

/// Default time limit for one nec2c run.
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(60);

/// Largest output file read back, bytes (a pattern of 1,000,000 directions is ~120 MB).
pub const MAX_OUTPUT_BYTES: u64 = 256 << 20;

/// How to run nec2c.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Nec2c {
    /// The program: a name looked up on `PATH`, or a path.
    pub program: PathBuf,
    /// Longest a run may take; it is killed after that.
    pub timeout: Duration,
}

impl Default for Nec2c {
    fn default() -> Self {
        Self {
            program: PathBuf::from("nec2c"),
            timeout: DEFAULT_TIMEOUT,
        }
    }
}

/// Why a run produced no output.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The program is not installed (or not executable).
    #[error(
        "{}: not found or not executable: install Debian package {NEC2C_PACKAGE} (`make deps` \
         does)",
        program.display()
    )]
    NotFound {
        /// The program asked for.
        program: PathBuf,
        /// The error from spawning it.
        source: std::io::Error,
    },
    /// The temporary directory or a file in it could not be created, written or read.
    #[error("nec2c run in {}: {source}", dir.display())]
    Io {
        /// The directory.
        dir: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// nec2c exited with a failure status. nec2c writes its complaints into the output file,
    /// so its last lines are kept.
    #[error("{} exited with {status}: {}", program.display(), last_words(stderr, output_tail))]
    Failed {
        /// The program.
        program: PathBuf,
        /// Its exit status.
        status: ExitStatus,
        /// What it wrote on stderr (at most 4 kB).
        stderr: String,
        /// The last non-empty lines of its output file.
        output_tail: String,
    },
    /// nec2c ran longer than the limit and was killed.
    #[error("{} ran longer than {:.1} s and was killed", program.display(), timeout.as_secs_f64())]
    Timeout {
        /// The program.
        program: PathBuf,
        /// The limit.
        timeout: Duration,
    },
    /// The output file is larger than [`MAX_OUTPUT_BYTES`].
    #[error("nec2c output is larger than {MAX_OUTPUT_BYTES} bytes")]
    OutputTooLarge,
}

fn last_words(stderr: &str, tail: &str) -> String {
    let mut parts = Vec::new();
    if !tail.trim().is_empty() {
        parts.push(format!("output ends: {}", tail.trim()));
    }
    if !stderr.trim().is_empty() {
        parts.push(format!("stderr: {}", stderr.trim()));
    }
    if parts.is_empty() {
        "no message".to_owned()
    } else {
        parts.join("; ")
    }
}

/// The last `n` non-empty lines of `text`, joined with " | ".
fn tail_lines(text: &str, n: usize) -> String {
    let lines: Vec<&str> = text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect();
    lines[lines.len().saturating_sub(n)..].join(" | ")
}

impl Nec2c {
    /// nec2c's own version line (`nec2c -v`: "nec2c 1.3").
    pub fn version(&self) -> Result<String, RunError> {
        let mut child = Command::new(&self.program)
            .arg("-v")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .map_err(|source| self.spawn_error(source))?;
        let io = |source| RunError::Io {
            dir: PathBuf::from("."),
            source,
        };
        let Some(status) = wait_with_timeout(&mut child, self.timeout).map_err(io)? else {
            let _ = child.kill();
            let _ = child.wait();
            return Err(RunError::Timeout {
                program: self.program.clone(),
                timeout: self.timeout,
            });
        };
        let mut text = String::new();
        if let Some(mut out) = child.stdout.take() {
            let _ = out.by_ref().take(4096).read_to_string(&mut text);
        }
        if !status.success() {
            return Err(RunError::Failed {
                program: self.program.clone(),
                status,
                stderr: String::new(),
                output_tail: tail_lines(&text, 3),
            });
        }
        Ok(text.trim().to_owned())
    }

    fn spawn_error(&self, source: std::io::Error) -> RunError {
        match source.kind() {
            std::io::ErrorKind::NotFound | std::io::ErrorKind::PermissionDenied => {
                RunError::NotFound {
                    program: self.program.clone(),
                    source,
                }
            }
            _ => RunError::Io {
                dir: PathBuf::from("."),
                source,
            },
        }
    }

    /// Runs `deck` (the text of an input deck) and returns the text of nec2c's output file
    /// (invalid UTF-8, which nec2c never writes, replaced).
    pub fn run(&self, deck: &str) -> Result<String, RunError> {
        let dir = tempfile::Builder::new()
            .prefix("tagsight-nec2c-")
            .tempdir()
            .map_err(|source| RunError::Io {
                dir: std::env::temp_dir(),
                source,
            })?;
        let io = |source| RunError::Io {
            dir: dir.path().to_path_buf(),
            source,
        };
        std::fs::write(dir.path().join("deck.nec"), deck).map_err(io)?;
        let stderr_file = std::fs::File::create(dir.path().join("stderr.txt")).map_err(io)?;
        let mut child = Command::new(&self.program)
            .args(["-i", "deck.nec", "-o", "deck.out"])
            .current_dir(dir.path())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(stderr_file)
            .spawn()
            .map_err(|source| match self.spawn_error(source) {
                RunError::Io { source, .. } => RunError::Io {
                    dir: dir.path().to_path_buf(),
                    source,
                },
                e => e,
            })?;
        let status = match wait_with_timeout(&mut child, self.timeout).map_err(io)? {
            Some(s) => s,
            None => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(RunError::Timeout {
                    program: self.program.clone(),
                    timeout: self.timeout,
                });
            }
        };
        let output = read_capped(&dir.path().join("deck.out"));
        if !status.success() {
            let stderr = read_capped(&dir.path().join("stderr.txt"))
                .map(|s| s.chars().take(4096).collect())
                .unwrap_or_default();
            return Err(RunError::Failed {
                program: self.program.clone(),
                status,
                stderr,
                output_tail: output.map(|o| tail_lines(&o, 3)).unwrap_or_default(),
            });
        }
        match output {
            Ok(o) => Ok(o),
            Err(ReadError::TooLarge) => Err(RunError::OutputTooLarge),
            Err(ReadError::Io(e)) => Err(io(e)),
        }
    }
}

enum ReadError {
    Io(std::io::Error),
    TooLarge,
}

fn read_capped(path: &Path) -> Result<String, ReadError> {
    let file = std::fs::File::open(path).map_err(ReadError::Io)?;
    let mut bytes = Vec::new();
    file.take(MAX_OUTPUT_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(ReadError::Io)?;
    if bytes.len() as u64 > MAX_OUTPUT_BYTES {
        return Err(ReadError::TooLarge);
    }
    Ok(String::from_utf8_lossy(&bytes).into_owned())
}

/// Waits for `child` at most `timeout`; `None` if it is still running then.
fn wait_with_timeout(
    child: &mut std::process::Child,
    timeout: Duration,
) -> std::io::Result<Option<ExitStatus>> {
    // A subprocess' time limit is wall-clock time by definition: the one place here it is read.
    #[allow(clippy::disallowed_methods)]
    let start = std::time::Instant::now();
    let mut pause = Duration::from_millis(1);
    loop {
        if let Some(status) = child.try_wait()? {
            return Ok(Some(status));
        }
        #[allow(clippy::disallowed_methods)]
        let elapsed = start.elapsed();
        if elapsed >= timeout {
            return Ok(None);
        }
        std::thread::sleep(pause.min(timeout - elapsed));
        pause = (pause * 2).min(Duration::from_millis(20));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_program_says_which_package_to_install() {
        let nec = Nec2c {
            program: PathBuf::from("/nonexistent/nec2c"),
            timeout: Duration::from_secs(1),
        };
        let e = nec.run("EN\n").unwrap_err();
        assert!(matches!(e, RunError::NotFound { .. }), "{e}");
        let text = e.to_string();
        assert!(text.contains("install Debian package nec2c"), "{text}");
        assert!(text.contains("make deps"), "{text}");
    }

    #[cfg(unix)]
    fn script(dir: &Path, body: &str) -> PathBuf {
        use std::os::unix::fs::PermissionsExt;
        let p = dir.join("fake-nec2c");
        std::fs::write(&p, format!("#!/bin/sh\n{body}\n")).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).unwrap();
        p
    }

    #[cfg(unix)]
    #[test]
    fn a_slow_run_is_killed_at_the_limit() {
        let dir = tempfile::tempdir().unwrap();
        let nec = Nec2c {
            program: script(dir.path(), "exec sleep 30"),
            timeout: Duration::from_millis(200),
        };
        let e = nec.run("EN\n").unwrap_err();
        assert!(matches!(e, RunError::Timeout { .. }), "{e}");
        assert!(e.to_string().contains("longer than 0.2 s"), "{e}");
    }

    #[cfg(unix)]
    #[test]
    fn a_failing_run_reports_status_and_last_words() {
        let dir = tempfile::tempdir().unwrap();
        let nec = Nec2c {
            program: script(
                dir.path(),
                "printf 'header\\n\\n  NO SEGMENT HAS AN ITAG OF 7' > deck.out; echo oops >&2; exit 3",
            ),
            timeout: Duration::from_secs(10),
        };
        let e = nec.run("EN\n").unwrap_err();
        let RunError::Failed {
            status,
            output_tail,
            stderr,
            ..
        } = &e
        else {
            panic!("{e}");
        };
        assert_eq!(status.code(), Some(3));
        assert!(output_tail.ends_with("NO SEGMENT HAS AN ITAG OF 7"), "{e}");
        assert_eq!(stderr.trim(), "oops");
        assert!(e.to_string().contains("NO SEGMENT HAS AN ITAG OF 7"), "{e}");
    }

    #[cfg(unix)]
    #[test]
    fn the_deck_is_handed_over_and_the_output_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let nec = Nec2c {
            program: script(dir.path(), "tr a-z A-Z < deck.nec > deck.out"),
            timeout: Duration::from_secs(10),
        };
        assert_eq!(nec.run("gw en\n").unwrap(), "GW EN\n");
    }
}
