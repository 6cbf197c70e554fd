//! The replay source: a recorded or simulated *session directory*, yielded as tag reads and
//! video frames in timestamp order on virtual time (`shared/docs/DESIGN.md`, "Time" and
//! "Simulation and sessions").
//!
//! # Session directory
//!
//! | file | needed | what |
//! |---|---|---|
//! | `manifest.toml` | yes | format version and provenance ([`manifest`]) |
//! | `reader.pcap` / `reader.pcapng` | yes | the LLRP TCP conversation(s), any port ([`rfid`]); failing those names, the one file whose name ends in `.pcap` or `.pcapng` |
//! | `video.avi` | no | the camera (MJPG in AVI; failing that name, the one file named `video.*`) ([`video`]) |
//! | `frames.csv` | no | `frame_index,utc_ns`, one line per video frame ([`frames_csv`]) |
//! | `truth.json` | no | ground truth of a simulated session; not read by replay |
//!
//! A session without a video is RFID-only. A `frames.csv` without a video is an error. Without
//! `frames.csv` the frames are timed `start + i / fps`: `fps` from
//! [`ReplayOptions::fps`] (`--fps`) or else the video's own, `start` the time of the first
//! tag read (the earliest on the timeline); with no reads, or no frame rate, the frames cannot
//! be timed ([`ReplayError::FrameTiming`]).
//!
//! # Timeline
//!
//! One timeline, [`crate::model::Timestamp`] (UTC ns): reads at FirstSeenTimestampUTC (reader
//! clock; arrival time when absent), frames at their `frames.csv` time. [`Session::samples`]
//! merges the two ([`merge`]); [`pace::Paced`] plays them at a chosen speed on an injected
//! clock, or as fast as possible. Nothing here reads the wall clock except
//! [`pace::MonotonicClock`], so a replay is deterministic.
//!
//! Modules: [`manifest`], [`rfid`] (pcap to reads), [`stream`] (LLRP framing of captured byte
//! streams, shared with `tagsight decode`), [`frames_csv`], [`video`], [`merge`], [`pace`],
//! [`error`].

pub mod error;
pub mod frames_csv;
pub mod manifest;
pub mod merge;
pub mod pace;
pub mod poses;
pub mod rfid;
pub mod stream;
pub mod video;

use std::path::{Path, PathBuf};

pub use error::ReplayError;
pub use manifest::Manifest;
pub use merge::{Sample, Samples};
pub use pace::{pacing_sleep_ns, Clock, ManualClock, MonotonicClock, Paced, StopSignal};
pub use rfid::{ReplayRead, RfidStats};
pub use video::VideoInfo;

use crate::model::Timestamp;
use video::{FrameTimes, Frames, VideoReader};

/// The manifest's file name.
pub const MANIFEST: &str = "manifest.toml";
/// The frame timestamps' file name.
pub const FRAMES_CSV: &str = "frames.csv";
/// The capture's preferred file names.
pub const PCAP_NAMES: [&str; 2] = ["reader.pcap", "reader.pcapng"];
/// The video's preferred file name.
pub const VIDEO_NAME: &str = "video.avi";

/// What to do with the video.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum VideoMode {
    /// Decode every frame to pixels.
    #[default]
    Decode,
    /// Walk the video and time every frame, without decoding pixels (`image: None`).
    TimesOnly,
    /// Leave the video out: reads only.
    Skip,
}

/// How to replay.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReplayOptions {
    /// What to do with the video.
    pub video: VideoMode,
    /// Frame rate for timing frames when there is no `frames.csv` (else the video's own).
    pub fps: Option<f64>,
}

/// An opened, checked session directory.
#[derive(Debug)]
pub struct Session {
    dir: PathBuf,
    manifest: Manifest,
    pcap: PathBuf,
    video: Option<(PathBuf, VideoInfo)>,
    frame_times: Option<(PathBuf, Vec<Timestamp>)>,
    rfid: rfid::RfidCapture,
}

impl Session {
    /// Opens the session in `dir`: reads and checks the manifest, decodes the capture into
    /// reads, parses `frames.csv` and opens the video (whose frames are read, and checked
    /// against `frames.csv`, by [`samples`](Self::samples)).
    ///
    /// # Errors
    /// [`ReplayError::Layout`] for a missing or ambiguous file, [`ReplayError::Io`] /
    /// [`ReplayError::TooLarge`] for one that cannot be read, and the errors of the manifest,
    /// the capture, `frames.csv` and the video, each naming the file and the place in it.
    pub fn open(dir: &Path) -> Result<Self, ReplayError> {
        let names = file_names(dir)?;
        let layout = |why: String| ReplayError::Layout {
            dir: dir.to_path_buf(),
            why,
        };
        let manifest_path = dir.join(MANIFEST);
        if !names.iter().any(|n| n == MANIFEST) {
            return Err(layout(format!("no {MANIFEST}")));
        }
        let text = read_text(&manifest_path, manifest::MAX_MANIFEST_BYTES)?;
        let manifest = Manifest::parse(&manifest_path, &text)?;

        let is_pcap = |n: &str| n.ends_with(".pcap") || n.ends_with(".pcapng");
        let pcap = pick(&names, &PCAP_NAMES, is_pcap)
            .map_err(|found| match found.is_empty() {
                true => layout("no capture: expected reader.pcap (or a *.pcap / *.pcapng)".into()),
                false => layout(format!(
                    "several captures ({}) and none named reader.pcap or reader.pcapng",
                    found.join(", ")
                )),
            })
            .map(|n| dir.join(n))?;
        let video_name = match pick(&names, &[VIDEO_NAME], |n| n.starts_with("video.")) {
            Ok(n) => Some(n),
            Err(found) if found.is_empty() => None,
            Err(found) => {
                return Err(layout(format!(
                    "several videos ({}) and none named {VIDEO_NAME}",
                    found.join(", ")
                )))
            }
        };
        let frame_times = if names.iter().any(|n| n == FRAMES_CSV) {
            let path = dir.join(FRAMES_CSV);
            if video_name.is_none() {
                return Err(layout(format!("{FRAMES_CSV} but no video (video.avi)")));
            }
            let text = read_text(&path, frames_csv::MAX_FRAMES_CSV_BYTES)?;
            let times = frames_csv::parse(&path, &text)?;
            Some((path, times))
        } else {
            None
        };
        let video = match video_name {
            Some(n) => {
                let path = dir.join(n);
                let info = VideoReader::open(&path, false)?.info().clone();
                Some((path, info))
            }
            None => None,
        };
        let rfid = rfid::read_capture_file(&pcap)?;
        manifest
            .check_capture(rfid.digest)
            .map_err(|why| layout(format!("{}: {why}", pcap.display())))?;
        if let Some((path, times)) = &frame_times {
            check_frames_meet_reads(path, times, &rfid.reads)?;
        }
        Ok(Self {
            dir: dir.to_path_buf(),
            manifest,
            pcap,
            video,
            frame_times,
            rfid,
        })
    }

    /// The session directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The capture file.
    pub fn pcap_path(&self) -> &Path {
        &self.pcap
    }

    /// The video file and what its container says, when the session has one.
    pub fn video(&self) -> Option<(&Path, &VideoInfo)> {
        self.video.as_ref().map(|(p, i)| (p.as_path(), i))
    }

    /// The frame times from `frames.csv`, when the session has one.
    pub fn frame_times(&self) -> Option<&[Timestamp]> {
        self.frame_times.as_ref().map(|(_, t)| t.as_slice())
    }

    /// The number of frames expected: `frames.csv`'s lines, else what the video declares.
    pub fn expected_frames(&self) -> Option<u64> {
        match (&self.frame_times, &self.video) {
            (Some((_, t)), _) => Some(t.len() as u64),
            (None, Some((_, info))) => info.declared_frames,
            (None, None) => Some(0),
        }
    }

    /// Every tag read, in timeline order.
    pub fn reads(&self) -> &[ReplayRead] {
        &self.rfid.reads
    }

    /// What decoding the capture found: connections, reconnects, gaps, skipped bytes...
    pub fn rfid_stats(&self) -> &RfidStats {
        &self.rfid.stats
    }

    /// The session's samples in timestamp order (see the module docs). Each call starts from
    /// the beginning (the video is opened anew), and gives the same samples.
    ///
    /// # Errors
    /// [`ReplayError::Video`] when the video cannot be opened, [`ReplayError::FrameTiming`]
    /// when frames cannot be timed (no `frames.csv`, and no reads or no frame rate, or a
    /// bad `fps`). Errors met while reading frames come out of the iterator.
    pub fn samples(&self, opts: &ReplayOptions) -> Result<Samples, ReplayError> {
        let reads = self.rfid.reads.clone();
        let video = match (&self.video, opts.video) {
            (None, _) | (_, VideoMode::Skip) => return Ok(Samples::new(reads, None)),
            (Some((path, info)), mode) => (path, info, mode == VideoMode::Decode),
        };
        let (path, info, decode) = video;
        let timing = |why: String| ReplayError::FrameTiming {
            path: path.clone(),
            why,
        };
        let times = match &self.frame_times {
            Some((csv, times)) => FrameTimes::Csv {
                path: csv.clone(),
                times: times.clone(),
            },
            None => {
                let fps = match opts.fps {
                    Some(f) if f.is_finite() && f > 0.0 => f,
                    Some(f) => return Err(timing(format!("--fps {f} is not a positive number"))),
                    None => info.fps.ok_or_else(|| {
                        timing(format!(
                            "no {FRAMES_CSV}, and the video states no frame rate (give --fps)"
                        ))
                    })?,
                };
                let start = reads.first().map(ReplayRead::utc_ns).ok_or_else(|| {
                    timing(format!(
                        "no {FRAMES_CSV}, and no tag read to start the frames' timeline at"
                    ))
                })?;
                FrameTimes::Rate { start, fps }
            }
        };
        let reader = VideoReader::open(path, decode)?;
        Ok(Samples::new(reads, Some(Frames::new(reader, times))))
    }
}

/// The names of the regular files in `dir`, sorted.
fn file_names(dir: &Path) -> Result<Vec<String>, ReplayError> {
    let io = |error| ReplayError::Io {
        path: dir.to_path_buf(),
        error,
    };
    let meta = std::fs::metadata(dir).map_err(io)?;
    if !meta.is_dir() {
        return Err(ReplayError::Layout {
            dir: dir.to_path_buf(),
            why: "not a directory".into(),
        });
    }
    let mut names = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let entry = entry.map_err(io)?;
        let Some(n) = entry.file_name().to_str().map(str::to_owned) else {
            continue;
        };
        // Symbolic links to files count (a session may link a shared video).
        if entry.path().is_file() {
            names.push(n);
        } else if is_session_file_name(&n) {
            // A session file that is a dangling link, a FIFO or a directory would otherwise
            // be passed over in silence (frames re-timed from the frame rate, say).
            let what = match std::fs::symlink_metadata(entry.path()) {
                Ok(m) if m.file_type().is_symlink() => "a symbolic link to nothing readable",
                Ok(m) if m.is_dir() => "a directory",
                _ => "not a regular file (a FIFO, socket or device)",
            };
            return Err(ReplayError::Layout {
                dir: dir.to_path_buf(),
                why: format!("{n} is {what}"),
            });
        }
    }
    names.sort();
    Ok(names)
}

/// How far apart the frames' times and the reads' arrival times (both the recording host's
/// clock: `frames.csv` and the capture's packet times) may be: a day. Frames centuries away
/// belong to another clock or another session, and a paced replay would sleep forever between
/// them. (The reader's own clock is not compared: a reader without NTP may be off by years,
/// which the sync's offset estimate takes out.)
pub const MAX_FRAMES_TO_READS_NS: i64 = 86_400 * 1_000_000_000;

/// Refuses `frames.csv` times whose span lies more than [`MAX_FRAMES_TO_READS_NS`] from the
/// span of the reads' arrival times.
fn check_frames_meet_reads(
    path: &Path,
    times: &[Timestamp],
    reads: &[ReplayRead],
) -> Result<(), ReplayError> {
    let (Some(&f0), Some(&f1)) = (times.iter().min(), times.iter().max()) else {
        return Ok(());
    };
    let (Some(r0), Some(r1)) = (
        reads.iter().map(|r| r.arrival_ns).min(),
        reads.iter().map(|r| r.arrival_ns).max(),
    ) else {
        return Ok(());
    };
    let apart = if f1 < r0 {
        r0.saturating_sub(f1)
    } else {
        f0.saturating_sub(r1)
    };
    if apart > MAX_FRAMES_TO_READS_NS {
        return Err(ReplayError::Layout {
            dir: path.parent().unwrap_or(path).to_path_buf(),
            why: format!(
                "{}: the frames are {:.0} s away from the reads' arrival (frames {f0}..{f1} ns, \
                 reads arrived {r0}..{r1} ns UTC); more than a day apart, they are not one \
                 session's",
                path.display(),
                apart as f64 / 1e9
            ),
        });
    }
    Ok(())
}

/// Whether `name` is one a session is read from (manifest, capture, video, frame times).
fn is_session_file_name(name: &str) -> bool {
    name == MANIFEST
        || name == FRAMES_CSV
        || PCAP_NAMES.contains(&name)
        || name.starts_with("video.")
}

/// The file to use: the first of `preferred` present, else the only name matching `any`.
/// `Err` holds the candidates when there are none or several.
fn pick(
    names: &[String],
    preferred: &[&str],
    any: impl Fn(&str) -> bool,
) -> Result<String, Vec<String>> {
    if let Some(p) = preferred.iter().find(|p| names.iter().any(|n| n == *p)) {
        return Ok((*p).to_owned());
    }
    let found: Vec<String> = names.iter().filter(|n| any(n)).cloned().collect();
    match found.as_slice() {
        [one] => Ok(one.clone()),
        _ => Err(found),
    }
}

/// Reads a text file of at most `limit` bytes.
fn read_text(path: &Path, limit: u64) -> Result<String, ReplayError> {
    let io = |error| ReplayError::Io {
        path: path.to_path_buf(),
        error,
    };
    let bytes = crate::bounded_read::read_capped(path, limit)
        .map_err(io)?
        .map_err(|t| ReplayError::TooLarge {
            path: path.to_path_buf(),
            size: t.size,
            limit,
        })?;
    String::from_utf8(bytes).map_err(|e| {
        io(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("not UTF-8 text (at byte {})", e.utf8_error().valid_up_to()),
        ))
    })
}
