//! The session's video: rendered frames as an MJPG AVI (`video.avi`) plus `frames.csv`, the
//! capture instant of every frame (`frame_index,utc_ns`, one line per frame), and the reader
//! that the replay source and the tests use to get them back. Also [`save_png`] for single
//! frames (docs, debugging).
//!
//! MJPG is intra-only, so every frame decodes on its own and seeking is exact. Writing encodes
//! each frame with TurboJPEG ([`super::jpeg`], a webcam's settings) and muxes it with our own
//! AVI writer ([`super::avi`]); frames encoded elsewhere (the simulator encodes on several
//! threads) go in with [`VideoSink::write_jpeg`]. Reading uses FFmpeg, which also opens a
//! truncated file and fails at the first missing frame, so a damaged session reports which
//! frame is lost instead of refusing the whole file. All of it blocks: run it off the async
//! threads (`shared/docs/STYLE.md`).

use std::fs::File;
use std::io::{self, BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use opencv::core::{self, Mat, Size, Vector as CvVector};
use opencv::prelude::*;
use opencv::{imgcodecs, videoio};

use super::jpeg::{JpegEncoder, JpegError, JpegSettings};
use crate::model::Timestamp;

/// How the written frames are encoded: a USB webcam's MJPG (quality 85, 4:2:0, fast DCT).
pub const MJPG_SETTINGS: JpegSettings = JpegSettings::WEBCAM;
/// JPEG quality of the written frames (OpenCV's own default is 95, an archive's setting).
pub const MJPG_QUALITY: i32 = MJPG_SETTINGS.quality as i32;
/// Header line of `frames.csv`.
pub const FRAMES_CSV_HEADER: &str = "frame_index,utc_ns";
/// Largest frame side accepted by [`VideoSink::create`], pixels.
pub const MAX_FRAME_SIDE: u32 = 8192;

/// What went wrong with a video, a `frames.csv` or a PNG; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    /// The video writer could not be created.
    #[error("cannot create video {path}: {reason}")]
    Create {
        /// The video file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A frame handed to [`VideoSink::write`] does not fit the video.
    #[error("{path}: frame {frame}: {reason}")]
    FrameFormat {
        /// The video file.
        path: PathBuf,
        /// Index of the frame being written.
        frame: u64,
        /// What is wrong with it.
        reason: String,
    },
    /// A video could not be opened for reading.
    #[error("cannot open video {path}: {reason}")]
    Open {
        /// The video file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A frame could not be read or decoded (a truncated or corrupt file).
    #[error("{path}: frame {frame}: {reason}")]
    Read {
        /// The video file.
        path: PathBuf,
        /// Index of the frame.
        frame: u64,
        /// Why.
        reason: String,
    },
    /// A frame index past the end.
    #[error("{path}: frame {frame} requested, the video has {count}")]
    OutOfRange {
        /// The video file.
        path: PathBuf,
        /// Index requested.
        frame: u64,
        /// Frames in the video.
        count: u64,
    },
    /// `frames.csv` is malformed.
    #[error("{path}:{line}: {reason}")]
    Csv {
        /// The CSV file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// A file-system error.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        #[source]
        source: io::Error,
    },
    /// The AVI container could not be written.
    #[error("{path}: {source}")]
    Avi {
        /// The video file.
        path: PathBuf,
        /// Why.
        #[source]
        source: super::avi::AviError,
    },
    /// A frame could not be encoded.
    #[error("{path}: frame {frame}: {source}")]
    Encode {
        /// The video file.
        path: PathBuf,
        /// Index of the frame being written.
        frame: u64,
        /// Why.
        #[source]
        source: JpegError,
    },
    /// An OpenCV call failed.
    #[error("{path}: OpenCV {op} failed: {source}")]
    OpenCv {
        /// The file being worked on.
        path: PathBuf,
        /// Which operation.
        op: &'static str,
        /// OpenCV's error.
        #[source]
        source: opencv::Error,
    },
}

/// Attaches the file and the operation to an OpenCV error.
trait CvContext<T> {
    fn at(self, path: &Path, op: &'static str) -> Result<T, VideoError>;
}

impl<T> CvContext<T> for opencv::Result<T> {
    fn at(self, path: &Path, op: &'static str) -> Result<T, VideoError> {
        self.map_err(|source| VideoError::OpenCv {
            path: path.to_owned(),
            op,
            source,
        })
    }
}

fn io_err(path: &Path) -> impl FnOnce(io::Error) -> VideoError + '_ {
    move |source| VideoError::Io {
        path: path.to_owned(),
        source,
    }
}

/// One line of `frames.csv`: when frame `index` was captured.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameStamp {
    /// 0-based frame index in the video.
    pub index: u64,
    /// Capture instant, ns since the Unix epoch, UTC.
    pub utc_ns: Timestamp,
}

/// Writes frames to an MJPG AVI and their instants to `frames.csv`.
///
/// Call [`VideoSink::finish`] at the end: it closes the AVI (writing its index) and flushes the
/// CSV, and reports errors that dropping the sink would lose.
pub struct VideoSink {
    avi: super::avi::AviWriter<BufWriter<File>>,
    encoder: JpegEncoder,
    csv: BufWriter<File>,
    video_path: PathBuf,
    csv_path: PathBuf,
    size: Size,
    frames: u64,
}

impl VideoSink {
    /// Creates (or truncates) `video_path` (MJPG AVI, `fps`, `width` × `height`, BGR) and
    /// `csv_path` (with its header line).
    ///
    /// # Errors
    /// [`VideoError::Create`] for an invalid fps or size or if OpenCV cannot open the writer
    /// (e.g. a missing directory); [`VideoError::Io`] if the CSV cannot be created.
    pub fn create(
        video_path: impl AsRef<Path>,
        csv_path: impl AsRef<Path>,
        fps: f64,
        width: u32,
        height: u32,
    ) -> Result<Self, VideoError> {
        let video_path = video_path.as_ref().to_owned();
        let csv_path = csv_path.as_ref().to_owned();
        let create_err = |reason: String| VideoError::Create {
            path: video_path.clone(),
            reason,
        };
        if !(fps.is_finite() && fps > 0.0) {
            return Err(create_err(format!("fps {fps} must be positive and finite")));
        }
        let side_ok = |s: u32| (1..=MAX_FRAME_SIDE).contains(&s);
        if !side_ok(width) || !side_ok(height) {
            return Err(create_err(format!(
                "frame size {width}x{height} must be within 1..={MAX_FRAME_SIDE}"
            )));
        }
        let size = Size::new(width as i32, height as i32);
        // The AVI's frame rate as a rational: exact for integer and NTSC-like rates (1/1000).
        let (num, den) = if (fps - fps.round()).abs() < 1e-9 {
            (fps.round() as u32, 1)
        } else {
            ((fps * 1000.0).round() as u32, 1000)
        };
        let file = File::create(&video_path).map_err(|e| create_err(e.to_string()))?;
        let avi = super::avi::AviWriter::new(BufWriter::new(file), width, height, num, den)
            .map_err(|e| create_err(e.to_string()))?;
        let encoder = JpegEncoder::new(width, height, MJPG_SETTINGS)
            .map_err(|e| create_err(e.to_string()))?;
        let mut csv = BufWriter::new(File::create(&csv_path).map_err(io_err(&csv_path))?);
        writeln!(csv, "{FRAMES_CSV_HEADER}").map_err(io_err(&csv_path))?;
        Ok(Self {
            avi,
            encoder,
            csv,
            video_path,
            csv_path,
            size,
            frames: 0,
        })
    }

    /// Appends `frame` (BGR 8-bit, the video's size), captured at `utc_ns`.
    ///
    /// # Errors
    /// [`VideoError::FrameFormat`] for a frame of another size or type; [`VideoError::OpenCv`]
    /// or [`VideoError::Io`] if writing fails.
    pub fn write(&mut self, frame: &Mat, utc_ns: Timestamp) -> Result<(), VideoError> {
        let format_err = |reason: String| VideoError::FrameFormat {
            path: self.video_path.clone(),
            frame: self.frames,
            reason,
        };
        let size = frame.size().at(&self.video_path, "Mat::size")?;
        if size != self.size {
            return Err(format_err(format!(
                "size {}x{}, the video is {}x{}",
                size.width, size.height, self.size.width, self.size.height
            )));
        }
        if frame.typ() != core::CV_8UC3 {
            return Err(format_err(format!(
                "type {}, expected CV_8UC3 (BGR 8-bit)",
                frame.typ()
            )));
        }
        let bytes = frame.data_bytes().at(&self.video_path, "Mat::data_bytes")?;
        let jpeg = self
            .encoder
            .encode(bytes)
            .map_err(|source| VideoError::Encode {
                path: self.video_path.clone(),
                frame: self.frames,
                source,
            })?;
        write_frame(
            &mut self.avi,
            &mut self.csv,
            (&self.video_path, &self.csv_path),
            self.frames,
            jpeg,
            utc_ns,
        )?;
        self.frames += 1;
        Ok(())
    }

    /// Appends a frame already encoded as a JPEG, captured at `utc_ns`, as it is: one encoded
    /// by [`JpegEncoder`] with [`MJPG_SETTINGS`] on another thread, or a camera's own MJPG
    /// frame (`tagsight record`). The AVI's header names the size given to
    /// [`VideoSink::create`]; the caller vouches that the frame decodes to that size (the muxer
    /// checks the SOI marker).
    ///
    /// # Errors
    /// [`VideoError::Avi`] for data that is not a JPEG (no SOI marker) or if writing fails;
    /// [`VideoError::Io`] if `frames.csv` cannot be written.
    pub fn write_jpeg(&mut self, jpeg: &[u8], utc_ns: Timestamp) -> Result<(), VideoError> {
        write_frame(
            &mut self.avi,
            &mut self.csv,
            (&self.video_path, &self.csv_path),
            self.frames,
            jpeg,
            utc_ns,
        )?;
        self.frames += 1;
        Ok(())
    }

    /// The frame size of the video.
    pub fn size(&self) -> (u32, u32) {
        // Made from u32s in `create`.
        (self.size.width as u32, self.size.height as u32)
    }

    /// Frames written so far.
    pub fn frames_written(&self) -> u64 {
        self.frames
    }

    /// Closes the video and flushes `frames.csv`; returns the number of frames written.
    ///
    /// # Errors
    /// [`VideoError::OpenCv`] or [`VideoError::Io`] if closing fails.
    pub fn finish(mut self) -> Result<u64, VideoError> {
        let mut out = self.avi.finish().map_err(|source| VideoError::Avi {
            path: self.video_path.clone(),
            source,
        })?;
        out.flush().map_err(io_err(&self.video_path))?;
        self.csv.flush().map_err(io_err(&self.csv_path))?;
        self.csv
            .get_ref()
            .sync_all()
            .map_err(io_err(&self.csv_path))?;
        Ok(self.frames)
    }
}

/// One frame into the AVI and its line into `frames.csv`.
fn write_frame(
    avi: &mut super::avi::AviWriter<BufWriter<File>>,
    csv: &mut BufWriter<File>,
    (video_path, csv_path): (&Path, &Path),
    index: u64,
    jpeg: &[u8],
    utc_ns: Timestamp,
) -> Result<(), VideoError> {
    avi.write_jpeg(jpeg).map_err(|source| VideoError::Avi {
        path: video_path.to_owned(),
        source,
    })?;
    writeln!(csv, "{index},{utc_ns}").map_err(io_err(csv_path))
}

/// Reads frames back from a video written by [`VideoSink`] (or any file FFmpeg decodes).
pub struct VideoSource {
    capture: videoio::VideoCapture,
    path: PathBuf,
    count: u64,
    /// Index of the frame the next `read` returns.
    next: u64,
}

impl VideoSource {
    /// Opens `path`.
    ///
    /// # Errors
    /// [`VideoError::Io`] if the file is missing or unreadable; [`VideoError::Open`] if no
    /// decoder accepts it or it claims no frames.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, VideoError> {
        let path = path.as_ref().to_owned();
        let meta = std::fs::metadata(&path).map_err(io_err(&path))?;
        let open_err = |reason: &str| VideoError::Open {
            path: path.clone(),
            reason: reason.into(),
        };
        if !meta.is_file() {
            return Err(open_err("not a regular file"));
        }
        let mut capture = None;
        for api in [videoio::CAP_FFMPEG, videoio::CAP_OPENCV_MJPEG] {
            let c = videoio::VideoCapture::from_file(&path, api).at(&path, "open")?;
            if c.is_opened().at(&path, "VideoCapture::isOpened")? {
                capture = Some(c);
                break;
            }
        }
        let capture = capture.ok_or_else(|| open_err("no decoder accepts it (corrupt?)"))?;
        let count = capture
            .get(videoio::CAP_PROP_FRAME_COUNT)
            .at(&path, "CAP_PROP_FRAME_COUNT")?;
        if !(count.is_finite() && count >= 1.0) {
            return Err(open_err("the container reports no frames"));
        }
        Ok(Self {
            capture,
            path,
            count: count as u64,
            next: 0,
        })
    }

    /// Frames the container says it holds. A truncated file claims more than it has: reading
    /// past the damage gives [`VideoError::Read`] for the first missing frame.
    pub fn frame_count(&self) -> u64 {
        self.count
    }

    /// Frames per second the container declares.
    ///
    /// # Errors
    /// [`VideoError::OpenCv`] if OpenCV fails.
    pub fn fps(&self) -> Result<f64, VideoError> {
        self.capture
            .get(videoio::CAP_PROP_FPS)
            .at(&self.path, "CAP_PROP_FPS")
    }

    /// Decodes frame `index` (BGR 8-bit). Sequential reads are cheapest; others seek.
    ///
    /// # Errors
    /// [`VideoError::OutOfRange`] past the end; [`VideoError::Read`] (naming the file and the
    /// frame) if the frame is missing or does not decode.
    pub fn frame(&mut self, index: u64) -> Result<Mat, VideoError> {
        if index >= self.count {
            return Err(VideoError::OutOfRange {
                path: self.path.clone(),
                frame: index,
                count: self.count,
            });
        }
        let read_err = |reason: &str| VideoError::Read {
            path: self.path.clone(),
            frame: index,
            reason: reason.into(),
        };
        if index != self.next {
            let ok = self
                .capture
                .set(videoio::CAP_PROP_POS_FRAMES, index as f64)
                .at(&self.path, "seek")?;
            if !ok {
                return Err(read_err("cannot seek to it"));
            }
        }
        let mut frame = Mat::default();
        let ok = self
            .capture
            .read(&mut frame)
            .at(&self.path, "VideoCapture::read")?;
        // A failed read leaves the position unknown: seek before the next one.
        self.next = u64::MAX;
        if !ok || frame.empty() {
            return Err(read_err(
                "missing or undecodable (truncated or corrupt file?)",
            ));
        }
        if frame.typ() != core::CV_8UC3 {
            return Err(read_err("decoded to a non-BGR image"));
        }
        self.next = index + 1;
        Ok(frame)
    }
}

/// Reads `frames.csv`: the header, then `index,utc_ns` lines with indices 0, 1, 2, …
///
/// # Errors
/// [`VideoError::Io`] if the file cannot be read; [`VideoError::Csv`] naming the line for a
/// wrong header, a malformed line or an index out of sequence.
pub fn read_frames_csv(path: impl AsRef<Path>) -> Result<Vec<FrameStamp>, VideoError> {
    let path = path.as_ref();
    let file = File::open(path).map_err(io_err(path))?;
    let csv_err = |line: usize, reason: String| VideoError::Csv {
        path: path.to_owned(),
        line,
        reason,
    };
    let mut stamps = Vec::new();
    let mut saw_header = false;
    for (i, line) in BufReader::new(file).lines().enumerate() {
        let line = line.map_err(io_err(path))?;
        let line_no = i + 1;
        let line = line.trim_end_matches('\r');
        if i == 0 {
            if line != FRAMES_CSV_HEADER {
                return Err(csv_err(
                    line_no,
                    format!("header {line:?}, expected {FRAMES_CSV_HEADER:?}"),
                ));
            }
            saw_header = true;
            continue;
        }
        let (index, utc) = line
            .split_once(',')
            .ok_or_else(|| csv_err(line_no, format!("{line:?} is not `index,utc_ns`")))?;
        let index: u64 = index
            .parse()
            .map_err(|e| csv_err(line_no, format!("frame index {index:?}: {e}")))?;
        let utc_ns: Timestamp = utc
            .parse()
            .map_err(|e| csv_err(line_no, format!("utc_ns {utc:?}: {e}")))?;
        let expected = stamps.len() as u64;
        if index != expected {
            return Err(csv_err(
                line_no,
                format!("frame index {index}, expected {expected}"),
            ));
        }
        stamps.push(FrameStamp { index, utc_ns });
    }
    if !saw_header {
        // A header alone is a valid session without frames; an empty file is not.
        return Err(csv_err(1, "empty file, expected the header".into()));
    }
    Ok(stamps)
}

/// Saves `frame` as a PNG at `path` (lossless, for docs and debugging).
///
/// # Errors
/// [`VideoError::Io`] naming the path if OpenCV cannot write it (missing directory, no
/// permission, empty frame); [`VideoError::OpenCv`] if encoding fails.
pub fn save_png(path: impl AsRef<Path>, frame: &Mat) -> Result<(), VideoError> {
    let path = path.as_ref();
    if frame.empty() {
        return Err(VideoError::Io {
            path: path.to_owned(),
            source: io::Error::new(io::ErrorKind::InvalidInput, "empty frame"),
        });
    }
    let mut buf = CvVector::<u8>::new();
    let ok = imgcodecs::imencode(".png", frame, &mut buf, &CvVector::new()).at(path, "imencode")?;
    if !ok {
        return Err(VideoError::Io {
            path: path.to_owned(),
            source: io::Error::other("PNG encoding failed"),
        });
    }
    std::fs::write(path, buf.as_slice()).map_err(io_err(path))
}
