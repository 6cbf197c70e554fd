//! `tagsight record`: a live reader and a live camera into a session directory, in the layout
//! the simulator writes and the replay source reads (`shared/docs/DESIGN.md`, "Simulation and
//! sessions"; [`crate::source::replay`]). No thesis equation: this is how real data for the
//! estimators of ch. 3-5 is captured.
//!
//! | file | from |
//! |---|---|
//! | `reader.pcap` | the live LLRP conversation, as [`PcapTap`] saw it (real addresses, host time) |
//! | `video.avi` | MJPG: the camera's own JPEG bytes when it sends MJPG, else the BGR frames encoded with `imencode` |
//! | `frames.csv` | `frame_index,utc_ns`: each frame's buffer timestamp converted to UTC at the source ([`crate::source::camera::clock`]) |
//! | `manifest.toml` | `origin = "recorded"`, the reader's address, the camera and its mode ([`Manifest::recorded`]) |
//!
//! No `truth.json`. The camera is opened first, so a camera that cannot be opened fails the
//! command before the reader is touched; then the reader session starts (capabilities,
//! ROSpec, ...), and the camera thread ([`CameraSource`]) and a writer thread run until the
//! stop future resolves (`--duration`, SIGINT/SIGTERM). Then, in order: the ROSpec is
//! stopped and the connection closed, the camera is stopped, the video and `frames.csv` are
//! finalised, the capture gets its FIN. The manifest is written at the start, so even a
//! recording that was killed leaves a directory the replay source opens (it reads a capture
//! without FIN and a video without index).
//!
//! A camera that vanishes mid-way is reopened with backoff by the camera source; the session
//! keeps the frames it got. A session in which the camera gave no frame at all is written
//! without `video.avi` and `frames.csv` (an RFID-only session). Frames whose time is not after
//! the previous frame's (a realtime clock stepped back) are dropped and counted, since
//! `frames.csv` must increase. A classic AVI holds at most 1 GiB ([`crate::sim::avi`]): when
//! the video is full the recording ends as if stopped, and says so ([`End::VideoFull`]).
//! A reader that fails mid-way ends the recording with its error, the files finalised.

use std::future::Future;
use std::path::{Path, PathBuf};

use llrp::client::{ClientConfig, ClientError, PcapTap, Session};
use llrp::TagRead;
use opencv::prelude::*;
use tokio::sync::oneshot;

use crate::model::Timestamp;
use crate::sim::avi::AviError;
use crate::sim::video::{VideoError, VideoSink};
use crate::source::camera::{
    CameraCounts, CameraError, CameraSettings, CameraSource, CapturedFrame, DeviceOpener,
    SourceOptions,
};
use crate::source::replay::manifest::Manifest;
use crate::source::replay::pace::StopSignal;
use crate::source::replay::{FRAMES_CSV, MANIFEST, VIDEO_NAME};

/// Frames that may wait between the camera thread and the writer thread (about 2 s at 30 fps).
pub const DEFAULT_QUEUE: usize = 64;

/// What to record, and how.
#[derive(Clone)]
pub struct RecordOptions {
    /// The reader (address and inventory settings).
    pub client: ClientConfig,
    /// The camera, as asked (for the manifest and the messages).
    pub camera: CameraSettings,
    /// The session directory (created if missing).
    pub out: PathBuf,
    /// How the camera source runs (clocks, backoff).
    pub source: SourceOptions,
    /// Frames between the camera and writer threads; when full, the camera source drops.
    pub queue: usize,
}

/// Why the recording ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum End {
    /// The stop future resolved (`--duration`, a signal).
    Stopped,
    /// The video reached the AVI 1.0 size limit.
    VideoFull,
}

/// When one frame was captured, as written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameTime {
    /// The driver's sequence number.
    pub sequence: u32,
    /// The buffer timestamp, `CLOCK_MONOTONIC` ns.
    pub monotonic_ns: i64,
    /// What `frames.csv` says.
    pub utc_ns: Timestamp,
}

/// What `record` wrote.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RecordSummary {
    /// The session directory.
    pub dir: PathBuf,
    /// The reader's address.
    pub reader: String,
    /// The camera device.
    pub camera: PathBuf,
    /// The mode the camera was set to.
    pub camera_mode: String,
    /// Why it ended.
    pub end: End,
    /// Tag reads the client received.
    pub reads: u64,
    /// Messages from the reader that did not decode (skipped).
    pub reader_decode_errors: u64,
    /// Frames written to the video.
    pub frames: u64,
    /// Frames not written because their time was not after the previous frame's.
    pub frames_out_of_order: u64,
    /// Frames not written because their size differs from the video's (a reopened device
    /// set to another size).
    pub frames_wrong_size: u64,
    /// The camera source's counters.
    pub camera_counts: CameraCounts,
    /// Every read the client received, in order.
    #[serde(skip)]
    pub tag_reads: Vec<TagRead>,
    /// The time of every frame written, in order.
    #[serde(skip)]
    pub frame_times: Vec<FrameTime>,
}

/// Why a recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The output directory or a file in it could not be made or written.
    #[error("{}: {error}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// Why.
        error: std::io::Error,
    },
    /// The camera could not be opened (the message names it and why).
    #[error(transparent)]
    Camera(#[from] CameraError),
    /// The reader session failed (refused, rejected, lost...).
    #[error("reader {addr}: {error}")]
    Reader {
        /// The reader's address.
        addr: String,
        /// The client's error.
        error: ClientError,
    },
    /// The capture could not be written.
    #[error("{}: {error}", path.display())]
    Pcap {
        /// The capture file.
        path: PathBuf,
        /// Why.
        error: llrp::capture::CaptureError,
    },
    /// The video or `frames.csv` could not be written.
    #[error(transparent)]
    Video(#[from] VideoError),
    /// Stopped before the reader session had started: nothing was recorded.
    #[error("stopped before the reader session started; nothing recorded")]
    StoppedEarly,
    /// A thread failed to start or panicked.
    #[error("{0}")]
    Thread(String),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RecordError + '_ {
    move |error| RecordError::Io {
        path: path.to_owned(),
        error,
    }
}

/// What the writer thread did.
struct Written {
    frames: u64,
    out_of_order: u64,
    wrong_size: u64,
    full: bool,
    times: Vec<FrameTime>,
}

/// Writes frames from `rx` until the camera source closes the channel, or the video is full.
fn write_frames(
    mut video: VideoSink,
    rx: std::sync::mpsc::Receiver<CapturedFrame>,
) -> Result<Written, VideoError> {
    let (width, height) = video.size();
    let mut w = Written {
        frames: 0,
        out_of_order: 0,
        wrong_size: 0,
        full: false,
        times: Vec::new(),
    };
    let mut last_utc = None;
    for cf in rx {
        let Some(image) = cf.frame.image.as_ref() else {
            continue; // the camera source always decodes; nothing to write otherwise
        };
        let size = (image.cols(), image.rows());
        if size != (width as i32, height as i32) {
            w.wrong_size += 1;
            continue;
        }
        let utc_ns = cf.frame.utc_ns;
        if last_utc.is_some_and(|t| utc_ns <= t) {
            w.out_of_order += 1;
            continue;
        }
        let written = match &cf.jpeg {
            Some(jpeg) => video.write_jpeg(jpeg, utc_ns),
            None => video.write(image, utc_ns),
        };
        match written {
            Ok(()) => {}
            Err(VideoError::Avi {
                source: AviError::TooLarge { .. },
                ..
            }) => {
                w.full = true;
                break;
            }
            Err(e) => return Err(e),
        }
        last_utc = Some(utc_ns);
        w.times.push(FrameTime {
            sequence: cf.sequence,
            monotonic_ns: cf.monotonic_ns,
            utc_ns,
        });
    }
    w.frames = video.finish()?;
    Ok(w)
}

/// Records until `stop` resolves (see the module docs). `opener` opens the camera, first
/// before anything else, then again whenever the camera source has lost it.
///
/// # Errors
/// [`RecordError::Camera`] when the camera cannot be opened at the start (missing node, mode
/// not offered: the message says what was asked and what the device offers);
/// [`RecordError::Reader`] when the reader session cannot start or fails mid-way (the files
/// are finalised first); [`RecordError::Io`], [`RecordError::Pcap`], [`RecordError::Video`]
/// for files that cannot be written; [`RecordError::StoppedEarly`].
pub async fn record(
    opts: RecordOptions,
    mut opener: DeviceOpener,
    stop: impl Future<Output = ()>,
) -> Result<RecordSummary, RecordError> {
    tokio::pin!(stop);
    let out = opts.out.clone();
    let thread_err = |e: tokio::task::JoinError| RecordError::Thread(e.to_string());

    // The camera first: a camera that cannot be opened fails before the reader is touched.
    let (opener, first) = tokio::task::spawn_blocking(move || {
        let first = opener();
        (opener, first)
    })
    .await
    .map_err(thread_err)?;
    let first = first?;
    std::fs::create_dir_all(&out).map_err(io(&out))?;
    let mode = first.mode();
    let fps = mode.fps().unwrap_or(f64::from(opts.camera.fps));
    let video_path = out.join(VIDEO_NAME);
    let csv_path = out.join(FRAMES_CSV);
    let video = VideoSink::create(&video_path, &csv_path, fps, mode.width, mode.height)?;
    let mut manifest = Manifest::recorded(
        opts.client.addr.clone(),
        opts.camera.device.display().to_string(),
        mode.to_string(),
        opts.source.clocks.realtime_ns(),
    );
    let manifest_path = out.join(MANIFEST);
    std::fs::write(&manifest_path, manifest.to_toml()).map_err(io(&manifest_path))?;

    let pcap_path = out.join("reader.pcap");
    let pcap_err = |path: &Path| {
        let path = path.to_owned();
        move |error| RecordError::Pcap { path, error }
    };
    let tap = PcapTap::create(&pcap_path).map_err(pcap_err(&pcap_path))?;
    let reader_err = |error| RecordError::Reader {
        addr: opts.client.addr.clone(),
        error,
    };
    tracing::info!(reader = %opts.client.addr, camera = %opts.camera.device.display(), %mode, "connecting to the reader");
    let started = tokio::select! {
        r = Session::start(&opts.client, Some(Box::new(tap.clone()))) => r.map_err(reader_err),
        () = &mut stop => Err(RecordError::StoppedEarly),
    };
    let mut session = match started {
        Ok(s) => s,
        Err(e) => {
            // Nothing was recorded: leave no half session behind.
            drop(first);
            let _ = tap.finish();
            let _ = video.finish();
            remove_files(&[&video_path, &csv_path, &pcap_path, &manifest_path]);
            return Err(e);
        }
    };

    let (tx, rx) = std::sync::mpsc::sync_channel::<CapturedFrame>(opts.queue.max(1));
    let (done_tx, mut done_rx) = oneshot::channel();
    std::thread::Builder::new()
        .name("record-video".into())
        .spawn(move || {
            let _ = done_tx.send(write_frames(video, rx));
        })
        .map_err(|e| RecordError::Thread(format!("starting the video writer: {e}")))?;
    let camera = CameraSource::spawn(
        Some(first),
        opener,
        tx,
        opts.source.clone(),
        StopSignal::new(),
    )
    .map_err(|e| RecordError::Thread(format!("starting the camera thread: {e}")))?;
    tracing::info!("recording");

    let mut reads = Vec::new();
    let mut writer_result = None;
    let mut end = End::Stopped;
    let failure = loop {
        tokio::select! {
            r = session.next_reads(&mut reads) => {
                if let Err(e) = r {
                    break Some(e);
                }
            }
            () = &mut stop => break None,
            w = &mut done_rx => {
                // The writer only ends early when the video is full or failed.
                let w = w.map_err(|_| RecordError::Thread("the video writer panicked".into()));
                if matches!(&w, Ok(Ok(Written { full: true, .. }))) {
                    end = End::VideoFull;
                    tracing::warn!("the video reached the AVI limit of 1 GiB; stopping");
                }
                writer_result = Some(w);
                break None;
            }
        }
    };

    let decode_errors = session.decode_errors();
    let stopped = match failure {
        Some(e) => {
            tracing::error!(error = %e, "the reader session failed; finalising the files");
            drop(session);
            Err(reader_err(e))
        }
        None => session.stop().await.map_err(reader_err),
    };
    let camera_counts = tokio::task::spawn_blocking(move || camera.stop())
        .await
        .map_err(thread_err)?;
    let written = match writer_result {
        Some(w) => w,
        None => done_rx
            .await
            .map_err(|_| RecordError::Thread("the video writer panicked".into())),
    }??;
    tap.finish().map_err(pcap_err(&pcap_path))?;
    // The capture is complete: bind the manifest to it (a recording cut short keeps the
    // first manifest, without the digest).
    manifest.bind_capture(&pcap_path).map_err(io(&pcap_path))?;
    std::fs::write(&manifest_path, manifest.to_toml()).map_err(io(&manifest_path))?;
    if written.frames == 0 {
        tracing::warn!("the camera gave no frame: the session is RFID-only");
        remove_files(&[&video_path, &csv_path]);
    }
    stopped?;
    tracing::info!(
        reads = reads.len(),
        frames = written.frames,
        ?camera_counts,
        "recorded"
    );
    Ok(RecordSummary {
        dir: out,
        reader: opts.client.addr.clone(),
        camera: opts.camera.device.clone(),
        camera_mode: mode.to_string(),
        end,
        reads: reads.len() as u64,
        reader_decode_errors: decode_errors,
        frames: written.frames,
        frames_out_of_order: written.out_of_order,
        frames_wrong_size: written.wrong_size,
        camera_counts,
        tag_reads: reads,
        frame_times: written.times,
    })
}

/// Removes files of a session that hold nothing (a video and `frames.csv` without frames: a
/// session without them is RFID-only, with an empty video it would not open).
fn remove_files(paths: &[&Path]) {
    for p in paths {
        if let Err(e) = std::fs::remove_file(p) {
            if e.kind() != std::io::ErrorKind::NotFound {
                tracing::warn!(path = %p.display(), error = %e, "cannot remove");
            }
        }
    }
}
