//! The annotated video of a session: what the `focus` task decided, drawn on the session's own
//! frames and written as an MJPG AVI for a person to look at (issue 5). Implements no thesis
//! equation; it draws two of them: each identity (Eq. 3.41: the object's box, its EPC, the
//! trajectory's average score Γ̄, green when Γ̄ > δ_ROI and red otherwise) and its trajectory
//! (Eq. 3.40: the centres of the trajectory's boxes as a trail, the newest marked by a dot).
//!
//! - [`OverlayTimeline`]: which results are on screen at a frame time. Per (task, EPC) the
//!   newest [`Identity`] and the newest [`Trajectory`] whose `utc_ns` is at or before the frame
//!   time; an identity stays on screen for [`HOLD_NS`] after its decision and is then dropped
//!   (the tracker decides per frame while a tag is read, so a gap means the tag went quiet).
//!   Pure logic over plain data.
//! - [`draw_overlays`]: OpenCV `rectangle`, `putText`, `polylines`, `circle` on a BGR frame.
//! - [`write_annotated_video`]: the session's video frame by frame, each frame at its
//!   `frames.csv` time (or the replay source's frame-rate time), drawn on, encoded by the
//!   simulator's MJPG encoder ([`crate::sim::jpeg`], quality 85) and muxed by its AVI writer
//!   ([`crate::sim::avi`]).
//!
//! Frames are read through the AVI's index (every MJPG chunk located and checked, then decoded
//! with `imdecode` one by one), so a frame that does not decode is counted and skipped and the
//! frames after it still come. A video without a usable index (not one of our AVIs, or cut
//! before its index) is read with OpenCV's `VideoCapture` instead ([`VideoReader`]), where a
//! frame that cannot be read is counted and skipped too, but a container that stops yielding
//! frames ends the video there.
//!
//! Labels are the EPC's last six hex digits, or more when six do not tell the session's EPCs
//! apart (the conveyor scene's box tags `…020A00000001` and false positives `…020B00000001`
//! share their last eight).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use opencv::core::{self, Mat, Point, Rect, Scalar, Vector};
use opencv::imgcodecs;
use opencv::imgproc;
use opencv::prelude::*;

use super::{CvContext, VisionError};
use crate::model::{Epc, Timestamp};
use crate::results::{Identity, PixelBox, TaskId, TaskResult, Trajectory};
use crate::sim::avi::{read_index, AviWriter, IndexedFrame};
use crate::sim::jpeg::JpegEncoder;
use crate::sim::video::MJPG_SETTINGS;
use crate::source::replay::video::{FrameTimes, VideoReader};
use crate::source::replay::{ReplayError, Session};

/// How long an identity stays on screen after its last decision, ns (0.5 s).
pub const HOLD_NS: i64 = 500_000_000;
/// Most trajectory points drawn per trail (the newest).
pub const TRAIL_POINTS: usize = 30;
/// Hex digits of an EPC shown when they tell the session's EPCs apart.
pub const LABEL_DIGITS: usize = 6;
/// An identity inside the region of interest (BGR green).
pub const IN_ROI: [u8; 3] = [0, 255, 0];
/// An identity outside it (BGR red).
pub const OUTSIDE_ROI: [u8; 3] = [0, 0, 255];
/// Line thickness of boxes and trails, pixels.
pub const LINE_PX: i32 = 2;
/// Frame rate of the output when the session's video states none and its frame times do not
/// give one.
const DEFAULT_FPS: f64 = 30.0;

/// Why an annotated video could not be written. Each variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum AnnotateError {
    /// The session directory cannot be opened (the replay source's error names the file).
    #[error(transparent)]
    Session(#[from] ReplayError),
    /// The session has no video.
    #[error("{}: the session has no video to annotate", dir.display())]
    NoVideo {
        /// The session directory.
        dir: PathBuf,
    },
    /// The output would overwrite the session's own video.
    #[error("{}: is the session's own video; write the annotated video elsewhere", path.display())]
    SameFile {
        /// The file.
        path: PathBuf,
    },
    /// The session's video cannot be read at all.
    #[error("{}: {reason}", path.display())]
    Video {
        /// The video file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// Not one frame of the session's video decodes.
    #[error("{}: no frame of the video decodes ({skipped} skipped)", path.display())]
    NoFrames {
        /// The video file.
        path: PathBuf,
        /// Frames counted and skipped.
        skipped: u64,
    },
    /// Drawing on a frame failed.
    #[error("{}: frame {frame}: {source}", path.display())]
    Draw {
        /// The session's video.
        path: PathBuf,
        /// The frame's index in it.
        frame: u64,
        /// What OpenCV said.
        #[source]
        source: VisionError,
    },
    /// The output video cannot be created, written or closed.
    #[error("{}: {reason}", path.display())]
    Output {
        /// The output file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

/// What [`write_annotated_video`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct AnnotateStats {
    /// Frames found in the session's video.
    pub frames_read: u64,
    /// Frames written to the output.
    pub frames_written: u64,
    /// Frames that did not decode (or decoded to another size than the first): skipped.
    pub undecodable: u64,
    /// Frames written without overlays because the session gives them no time.
    pub untimed: u64,
    /// Frames written with at least one identity drawn.
    pub annotated: u64,
    /// Identity boxes drawn, over all frames.
    pub boxes: u64,
}

/// One identity as it is drawn on a frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Overlay {
    /// The task that decided it.
    pub task: TaskId,
    /// The tag.
    pub epc: Epc,
    /// The text drawn by the box: the EPC's short label and the score.
    pub label: String,
    /// Inside the region of interest (green) or not (red).
    pub in_roi: bool,
    /// Γ̄, as decided.
    pub score: f64,
    /// The object's box; `None` when the decision had no proposal to show.
    pub bbox: Option<PixelBox>,
    /// The trajectory's box centres, oldest first (at most [`TRAIL_POINTS`]).
    pub trail: Vec<[f32; 2]>,
}

/// The EPC's label: its last `digits` hex digits, lower case as every stream and file writes EPCs (all of them when it is shorter).
pub fn short_label(epc: &Epc, digits: usize) -> String {
    let hex = epc.to_hex().to_ascii_lowercase();
    let from = hex.len().saturating_sub(digits);
    hex.get(from..).unwrap_or(&hex).to_owned()
}

/// The fewest trailing hex digits, at least [`LABEL_DIGITS`], that tell every EPC of `epcs`
/// apart (at most the longest EPC's length).
pub fn label_digits<'a>(epcs: impl IntoIterator<Item = &'a Epc>) -> usize {
    let hex: Vec<String> = {
        let mut v: Vec<String> = epcs.into_iter().map(Epc::to_hex).collect();
        v.sort();
        v.dedup();
        v
    };
    let longest = hex.iter().map(String::len).max().unwrap_or(0);
    let mut digits = LABEL_DIGITS;
    while digits < longest {
        let mut tails: Vec<&str> = hex
            .iter()
            .map(|h| h.get(h.len().saturating_sub(digits)..).unwrap_or(h))
            .collect();
        tails.sort_unstable();
        tails.dedup();
        if tails.len() == hex.len() {
            break;
        }
        digits += 1;
    }
    digits
}

/// Which identities and trajectories are on screen at a frame time (module docs).
#[derive(Debug, Clone)]
pub struct OverlayTimeline {
    /// Identities and trajectories by time (stable: at equal times, the later result wins).
    events: Vec<Shown>,
    next: usize,
    last_t: Option<Timestamp>,
    identities: BTreeMap<(TaskId, Epc), Identity>,
    trajectories: BTreeMap<(TaskId, Epc), usize>,
    hold_ns: i64,
    digits: usize,
}

#[derive(Debug, Clone)]
enum Shown {
    Identity(Identity),
    Trajectory(Trajectory),
}

impl Shown {
    fn utc_ns(&self) -> Timestamp {
        match self {
            Shown::Identity(i) => i.utc_ns,
            Shown::Trajectory(t) => t.utc_ns,
        }
    }
}

impl OverlayTimeline {
    /// The identities and trajectories among `results` (other kinds are ignored), each shown
    /// for `hold_ns` after its time.
    pub fn new(results: &[TaskResult], hold_ns: i64) -> Self {
        let mut events: Vec<Shown> = results
            .iter()
            .filter_map(|r| match r {
                TaskResult::Identity(i) => Some(Shown::Identity(*i)),
                TaskResult::Trajectory(t) => Some(Shown::Trajectory(t.clone())),
                _ => None,
            })
            .collect();
        events.sort_by_key(Shown::utc_ns);
        let digits = label_digits(events.iter().map(|e| match e {
            Shown::Identity(i) => &i.epc,
            Shown::Trajectory(t) => &t.epc,
        }));
        Self {
            events,
            next: 0,
            last_t: None,
            identities: BTreeMap::new(),
            trajectories: BTreeMap::new(),
            hold_ns: hold_ns.max(0),
            digits,
        }
    }

    /// What is on screen at `t`, ordered by (task, EPC). Meant to be asked in time order; a
    /// time before the previous one starts the timeline over (same answer, more work).
    pub fn at(&mut self, t: Timestamp) -> Vec<Overlay> {
        if self.last_t.is_some_and(|last| t < last) {
            self.next = 0;
            self.identities.clear();
            self.trajectories.clear();
        }
        self.last_t = Some(t);
        while let Some(e) = self.events.get(self.next) {
            if e.utc_ns() > t {
                break;
            }
            match e {
                Shown::Identity(i) => {
                    self.identities.insert((i.task, i.epc), *i);
                }
                Shown::Trajectory(tr) => {
                    self.trajectories.insert((tr.task, tr.epc), self.next);
                }
            }
            self.next += 1;
        }
        let hold = self.hold_ns;
        let fresh = |at: Timestamp| t.saturating_sub(at) <= hold;
        self.identities.retain(|_, i| fresh(i.utc_ns));
        let events = &self.events;
        self.trajectories.retain(
            |_, at| matches!(events.get(*at), Some(Shown::Trajectory(tr)) if fresh(tr.utc_ns)),
        );
        self.identities
            .iter()
            .map(|(key, i)| {
                let trail = match self.trajectories.get(key).and_then(|at| events.get(*at)) {
                    Some(Shown::Trajectory(tr)) => trail_of(tr),
                    _ => Vec::new(),
                };
                Overlay {
                    task: i.task,
                    epc: i.epc,
                    label: format!("{} {:.3}", short_label(&i.epc, self.digits), i.score),
                    in_roi: i.in_roi,
                    score: i.score,
                    bbox: usable_box(&i.bbox),
                    trail,
                }
            })
            .collect()
    }
}

/// The newest [`TRAIL_POINTS`] box centres of a trajectory, oldest first.
fn trail_of(tr: &Trajectory) -> Vec<[f32; 2]> {
    let from = tr.points.len().saturating_sub(TRAIL_POINTS);
    tr.points
        .get(from..)
        .unwrap_or_default()
        .iter()
        .filter_map(|p| usable_box(&p.bbox))
        .map(|b| [b.x + b.w / 2.0, b.y + b.h / 2.0])
        .collect()
}

/// A box worth drawing: finite, with a positive size (a decision without a proposal carries
/// an all-zero box).
fn usable_box(b: &PixelBox) -> Option<PixelBox> {
    let finite = [b.x, b.y, b.w, b.h].iter().all(|v| v.is_finite());
    (finite && b.w > 0.0 && b.h > 0.0).then_some(*b)
}

/// Most label slots tried above (and inside) a box before labels may overlap.
const MAX_STACK: i32 = 16;

/// Whether two rectangles share any pixel.
fn overlaps(a: &Rect, b: &Rect) -> bool {
    a.x < b.x + b.width && b.x < a.x + a.width && a.y < b.y + b.height && b.y < a.y + a.height
}

/// A pixel coordinate for OpenCV (rounded; saturating, OpenCV clips what lies outside).
fn px(v: f32) -> i32 {
    v.round() as i32
}

fn colour(c: [u8; 3]) -> Scalar {
    Scalar::new(f64::from(c[0]), f64::from(c[1]), f64::from(c[2]), 0.0)
}

/// Draws `overlays` on `frame` (BGR, 8-bit): each box in [`IN_ROI`] or [`OUTSIDE_ROI`] colour
/// with its label on a filled tab above it (stacked upwards when several EPCs claim one box or
/// labels would overlap; downwards inside the box at the image's top edge), and
/// each trail as a polyline with a dot at its newest point. Returns the boxes drawn. `what`
/// names the frame in errors.
///
/// # Errors
/// [`VisionError::EmptyImage`] / [`VisionError::ImageType`] for a frame that is not 8-bit BGR;
/// [`VisionError::OpenCv`] if drawing fails.
pub fn draw_overlays(
    frame: &mut Mat,
    overlays: &[Overlay],
    what: &str,
) -> Result<usize, VisionError> {
    if frame.empty() || frame.rows() <= 0 || frame.cols() <= 0 {
        return Err(VisionError::EmptyImage { what: what.into() });
    }
    if frame.typ() != core::CV_8UC3 {
        return Err(VisionError::ImageType {
            what: what.into(),
            found: super::type_name(frame.typ()),
            expected: "CV_8UC3 (BGR)",
        });
    }
    let font = imgproc::FONT_HERSHEY_SIMPLEX;
    let scale = 0.45;
    let mut boxes = 0;
    // Label tabs drawn so far: several EPCs may claim the same box, so a tab goes to the first
    // place above the box (or down inside it, at the image's top) that no other tab takes.
    let mut tabs: Vec<Rect> = Vec::new();
    let colour_of = |o: &Overlay| colour(if o.in_roi { IN_ROI } else { OUTSIDE_ROI });
    // Trails first, then boxes, then labels: no line crosses a label.
    for o in overlays {
        let c = colour_of(o);
        if o.trail.len() >= 2 {
            let pts: Vector<Point> = o
                .trail
                .iter()
                .map(|p| Point::new(px(p[0]), px(p[1])))
                .collect();
            let mut lines: Vector<Vector<Point>> = Vector::new();
            lines.push(pts);
            imgproc::polylines(frame, &lines, false, c, LINE_PX, imgproc::LINE_AA, 0)
                .cv(what, "polylines")?;
        }
        if let Some(p) = o.trail.last() {
            imgproc::circle(
                frame,
                Point::new(px(p[0]), px(p[1])),
                LINE_PX + 2,
                c,
                imgproc::FILLED,
                imgproc::LINE_AA,
                0,
            )
            .cv(what, "circle")?;
        }
    }
    let rects: Vec<(&Overlay, Rect)> = overlays
        .iter()
        .filter_map(|o| {
            o.bbox.map(|b| {
                let rect = Rect::new(px(b.x), px(b.y), px(b.w).max(1), px(b.h).max(1));
                (o, rect)
            })
        })
        .collect();
    for (o, rect) in &rects {
        imgproc::rectangle(frame, *rect, colour_of(o), LINE_PX, imgproc::LINE_8, 0)
            .cv(what, "rectangle")?;
    }
    for (o, rect) in &rects {
        let mut baseline = 0;
        let size = imgproc::get_text_size(&o.label, font, scale, 1, &mut baseline)
            .cv(what, "getTextSize")?;
        let tab_h = size.height + baseline + 4;
        let tab_at = |top: i32| Rect::new(rect.x, top, size.width + 4, tab_h);
        let above = (1..=MAX_STACK)
            .map(|k| rect.y - k * tab_h)
            .filter(|t| *t >= 0);
        let inside = (0..MAX_STACK).map(|k| rect.y + k * tab_h);
        let top = above
            .chain(inside)
            .find(|t| !tabs.iter().any(|r| overlaps(r, &tab_at(*t))))
            .unwrap_or(rect.y);
        let tab = tab_at(top);
        tabs.push(tab);
        imgproc::rectangle(
            frame,
            tab,
            colour_of(o),
            imgproc::FILLED,
            imgproc::LINE_8,
            0,
        )
        .cv(what, "rectangle")?;
        imgproc::put_text(
            frame,
            &o.label,
            Point::new(rect.x + 2, top + size.height + 2),
            font,
            scale,
            Scalar::all(0.0),
            1,
            imgproc::LINE_AA,
            false,
        )
        .cv(what, "putText")?;
        boxes += 1;
    }
    Ok(boxes)
}

/// The session's frames one by one: through the AVI index, or OpenCV's reader.
enum FrameSource {
    Indexed {
        file: File,
        frames: Vec<IndexedFrame>,
        next: usize,
        buf: Vector<u8>,
    },
    Capture(Box<VideoReader>),
}

/// One step of a [`FrameSource`].
enum Next {
    Frame(Mat),
    Skipped,
    End,
}

impl FrameSource {
    fn open(path: &Path) -> Result<Self, AnnotateError> {
        let video_err = |reason: String| AnnotateError::Video {
            path: path.to_path_buf(),
            reason,
        };
        let mut file = File::open(path).map_err(|e| video_err(e.to_string()))?;
        match read_index(&mut file) {
            Ok(frames) => Ok(Self::Indexed {
                file,
                frames,
                next: 0,
                buf: Vector::new(),
            }),
            Err(why) => {
                tracing::info!(video = %path.display(), %why, "no usable AVI index; reading with OpenCV");
                VideoReader::open(path, true)
                    .map(|r| Self::Capture(Box::new(r)))
                    .map_err(|e| video_err(e.to_string()))
            }
        }
    }

    fn next(&mut self) -> Next {
        match self {
            Self::Indexed {
                file,
                frames,
                next,
                buf,
            } => {
                let Some(f) = frames.get(*next).copied() else {
                    return Next::End;
                };
                *next += 1;
                // The index entry was checked against the file by `read_index`.
                let mut bytes = vec![0u8; f.len as usize];
                if file.seek(SeekFrom::Start(f.offset)).is_err()
                    || file.read_exact(&mut bytes).is_err()
                {
                    return Next::Skipped;
                }
                *buf = Vector::from_slice(&bytes);
                match imgcodecs::imdecode(buf, imgcodecs::IMREAD_COLOR) {
                    Ok(m) if !m.empty() => Next::Frame(m),
                    _ => Next::Skipped,
                }
            }
            Self::Capture(reader) => {
                let before = reader.position();
                match reader.next_image() {
                    Ok(Some(Some(m))) => Next::Frame(m),
                    Ok(Some(None)) => Next::Skipped,
                    Ok(None) => Next::End,
                    // A frame the container gave but that did not decode: skip it. A container
                    // that gives nothing more ends the video.
                    Err(_) if reader.position() > before => Next::Skipped,
                    Err(e) => {
                        tracing::warn!(error = %e, "the video ends at an unreadable frame");
                        Next::End
                    }
                }
            }
        }
    }
}

/// A frame rate as the AVI's rational (exact for integer rates, else in 1/1000).
fn fps_rational(fps: f64) -> (u32, u32) {
    if (fps - fps.round()).abs() < 1e-9 {
        (fps.round().clamp(1.0, 1000.0) as u32, 1)
    } else {
        ((fps * 1000.0).round().clamp(1.0, 1e6) as u32, 1000)
    }
}

/// The output's frame rate: the video's own, else from the frame times' median interval.
fn output_fps(stated: Option<f64>, times: Option<&[Timestamp]>) -> f64 {
    if let Some(f) = stated.filter(|f| f.is_finite() && *f > 0.0) {
        return f;
    }
    let mut steps: Vec<i64> = times
        .unwrap_or_default()
        .windows(2)
        .filter_map(|w| match w {
            [a, b] if b > a => Some(b - a),
            _ => None,
        })
        .collect();
    steps.sort_unstable();
    match steps.get(steps.len() / 2) {
        Some(&ns) if ns > 0 => 1e9 / ns as f64,
        _ => DEFAULT_FPS,
    }
}

/// The output AVI, created at the first frame (its size is the first frame's).
struct Output {
    avi: AviWriter<BufWriter<File>>,
    encoder: JpegEncoder,
    width: i32,
    height: i32,
}

/// Writes `out`, an MJPG AVI of the session in `session_dir` with `results` drawn on it (only
/// identities and trajectories are drawn; module docs): every frame of the session's video that
/// decodes, in order, at the session's frame rate.
///
/// # Errors
/// [`AnnotateError`] naming the file: the session cannot be opened or has no video, the video
/// cannot be read or no frame of it decodes, `out` is the session's video, or `out` cannot be
/// written. A frame that does not decode is not an error: it is counted
/// ([`AnnotateStats::undecodable`]) and left out.
pub fn write_annotated_video(
    session_dir: &Path,
    results: &[TaskResult],
    out: &Path,
) -> Result<AnnotateStats, AnnotateError> {
    let session = Session::open(session_dir)?;
    let (video, info) = session.video().ok_or_else(|| AnnotateError::NoVideo {
        dir: session_dir.to_path_buf(),
    })?;
    let video = video.to_path_buf();
    if let (Ok(a), Ok(b)) = (out.canonicalize(), video.canonicalize()) {
        if a == b {
            return Err(AnnotateError::SameFile { path: a });
        }
    }
    let csv_times = session.frame_times();
    let fps = output_fps(info.fps, csv_times);
    let first_read = session.reads().first().map(|r| r.utc_ns());
    let time_of = |i: u64| -> Option<Timestamp> {
        match csv_times {
            Some(times) => usize::try_from(i).ok().and_then(|i| times.get(i)).copied(),
            None => first_read.map(|start| FrameTimes::by_rate(start, fps, i)),
        }
    };
    let out_err = |reason: String| AnnotateError::Output {
        path: out.to_path_buf(),
        reason,
    };

    let mut source = FrameSource::open(&video)?;
    let mut timeline = OverlayTimeline::new(results, HOLD_NS);
    let mut stats = AnnotateStats::default();
    let mut output: Option<Output> = None;
    let mut index = 0u64;
    loop {
        let frame = match source.next() {
            Next::End => break,
            Next::Skipped => {
                index += 1;
                stats.frames_read += 1;
                stats.undecodable += 1;
                continue;
            }
            Next::Frame(m) => m,
        };
        let i = index;
        index += 1;
        stats.frames_read += 1;
        let mut frame = frame;
        if output.is_none() {
            let (w, h) = (frame.cols(), frame.rows());
            let (num, den) = fps_rational(fps);
            let (uw, uh) = (
                u32::try_from(w).map_err(|_| out_err(format!("frame width {w}")))?,
                u32::try_from(h).map_err(|_| out_err(format!("frame height {h}")))?,
            );
            let file = File::create(out).map_err(|e| out_err(format!("cannot create: {e}")))?;
            let avi = AviWriter::new(BufWriter::new(file), uw, uh, num, den)
                .map_err(|e| out_err(e.to_string()))?;
            let encoder =
                JpegEncoder::new(uw, uh, MJPG_SETTINGS).map_err(|e| out_err(e.to_string()))?;
            output = Some(Output {
                avi,
                encoder,
                width: w,
                height: h,
            });
        }
        let Some(o) = output.as_mut() else {
            continue;
        };
        if frame.cols() != o.width || frame.rows() != o.height || frame.typ() != core::CV_8UC3 {
            stats.undecodable += 1;
            continue;
        }
        match time_of(i) {
            Some(t) => {
                let overlays = timeline.at(t);
                let drawn = draw_overlays(&mut frame, &overlays, &format!("frame {i}")).map_err(
                    |source| AnnotateError::Draw {
                        path: video.clone(),
                        frame: i,
                        source,
                    },
                )?;
                if drawn > 0 {
                    stats.annotated += 1;
                    stats.boxes += drawn as u64;
                }
            }
            None => stats.untimed += 1,
        }
        let bytes = frame
            .data_bytes()
            .map_err(|e| out_err(format!("frame {i}: {e}")))?;
        let jpeg = o
            .encoder
            .encode(bytes)
            .map_err(|e| out_err(format!("frame {i}: {e}")))?;
        o.avi
            .write_jpeg(jpeg)
            .map_err(|e| out_err(format!("frame {i}: {e}")))?;
        stats.frames_written += 1;
    }
    let Some(o) = output else {
        return Err(AnnotateError::NoFrames {
            path: video,
            skipped: stats.undecodable,
        });
    };
    let mut w = o.avi.finish().map_err(|e| out_err(e.to_string()))?;
    std::io::Write::flush(&mut w).map_err(|e| out_err(e.to_string()))?;
    w.get_ref().sync_all().map_err(|e| out_err(e.to_string()))?;
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::results::TrajectoryPoint;
    use crate::sim::video::VideoSource;

    const MS: i64 = 1_000_000;

    fn epc(hex: &str) -> Epc {
        Epc::from_hex(hex).unwrap()
    }

    fn identity(epc_hex: &str, t: Timestamp, in_roi: bool, bbox: PixelBox) -> TaskResult {
        TaskResult::Identity(Identity {
            task: 1,
            utc_ns: t,
            epc: epc(epc_hex),
            in_roi,
            score: if in_roi { 0.998 } else { 0.912 },
            bbox,
        })
    }

    fn bx(x: f32, y: f32, w: f32, h: f32) -> PixelBox {
        PixelBox { x, y, w, h }
    }

    const A: &str = "E28011700000020A00000001";
    const B: &str = "E28011700000020B00000001";

    #[test]
    fn newest_decision_per_epc_is_shown_for_the_hold_then_dropped() {
        let t0 = 1_000 * MS;
        let results = vec![
            identity(A, t0 + 200 * MS, false, bx(5.0, 5.0, 10.0, 10.0)),
            identity(A, t0, true, bx(1.0, 1.0, 10.0, 10.0)),
            identity(B, t0 + 100 * MS, false, bx(50.0, 5.0, 10.0, 10.0)),
        ];
        let mut tl = OverlayTimeline::new(&results, HOLD_NS);
        let shown = |tl: &mut OverlayTimeline, t| -> Vec<(Epc, bool)> {
            tl.at(t).iter().map(|o| (o.epc, o.in_roi)).collect()
        };
        assert!(
            shown(&mut tl, t0 - 1).is_empty(),
            "nothing before a decision"
        );
        assert_eq!(shown(&mut tl, t0), vec![(epc(A), true)]);
        assert_eq!(
            shown(&mut tl, t0 + 150 * MS),
            vec![(epc(A), true), (epc(B), false)]
        );
        // A's newer decision replaces the older one.
        assert_eq!(
            shown(&mut tl, t0 + 300 * MS),
            vec![(epc(A), false), (epc(B), false)]
        );
        // B decided at +100 ms: gone after +600 ms; A (at +200 ms) stays until +700 ms.
        assert_eq!(shown(&mut tl, t0 + 601 * MS), vec![(epc(A), false)]);
        assert_eq!(shown(&mut tl, t0 + 700 * MS), vec![(epc(A), false)]);
        assert!(shown(&mut tl, t0 + 701 * MS).is_empty());
        // Asked out of order: the same answer as in order.
        assert_eq!(
            shown(&mut tl, t0 + 150 * MS),
            vec![(epc(A), true), (epc(B), false)]
        );
    }

    #[test]
    fn trails_are_the_newest_box_centres_and_labels_tell_epcs_apart() {
        let t = 5_000 * MS;
        let points: Vec<TrajectoryPoint> = (0..40)
            .map(|i| TrajectoryPoint {
                utc_ns: t - (40 - i) * 33 * MS,
                position_m: [0.0; 3],
                bbox: bx(10.0 * i as f32, 100.0, 20.0, 40.0),
            })
            .collect();
        let results = vec![
            identity(A, t, true, bx(390.0, 100.0, 20.0, 40.0)),
            TaskResult::Trajectory(Trajectory {
                task: 1,
                utc_ns: t,
                epc: epc(A),
                points,
            }),
            identity(B, t, false, PixelBox::default()),
        ];
        let shown = OverlayTimeline::new(&results, HOLD_NS).at(t);
        assert_eq!(shown.len(), 2);
        let a = &shown[0];
        assert_eq!(a.trail.len(), TRAIL_POINTS);
        // Point i has its centre at 10 i + 10; the newest 30 are i = 10..40.
        assert_eq!(a.trail.first(), Some(&[110.0, 120.0]));
        assert_eq!(a.trail.last(), Some(&[400.0, 120.0]));
        // Six digits ("000001") do not tell the box tag from the false positive.
        assert_eq!(a.label, "a00000001 0.998");
        assert_eq!(shown[1].label, "b00000001 0.912");
        // A decision without a proposal has no box to draw.
        assert_eq!(shown[1].bbox, None);
        assert_eq!(label_digits([&epc(A)]), LABEL_DIGITS);
        assert_eq!(short_label(&epc(A), 6), "000001");
    }

    #[test]
    fn labels_of_one_box_are_stacked_and_drawn_over_trails() {
        let mut frame =
            Mat::new_rows_cols_with_default(240, 320, core::CV_8UC3, Scalar::all(0.0)).unwrap();
        let overlay = |label: &str, in_roi, trail: Vec<[f32; 2]>| Overlay {
            task: 1,
            epc: epc(A),
            label: label.into(),
            in_roi,
            score: 0.9,
            bbox: Some(bx(100.0, 150.0, 80.0, 60.0)),
            trail,
        };
        // The green one's trail runs right through where the red label goes.
        let overlays = [
            overlay("A00000001 0.900", true, vec![[50.0, 125.0], [250.0, 125.0]]),
            overlay("B00000001 0.900", false, Vec::new()),
        ];
        assert_eq!(draw_overlays(&mut frame, &overlays, "test").unwrap(), 2);
        let mut baseline = 0;
        let size = imgproc::get_text_size(
            "B00000001 0.900",
            imgproc::FONT_HERSHEY_SIMPLEX,
            0.45,
            1,
            &mut baseline,
        )
        .unwrap();
        let tab_h = size.height + baseline + 4;
        let at = |x: i32, y: i32| *frame.at_2d::<core::Vec3b>(y, x).unwrap();
        let (black, green, red) = (
            core::Vec3b::from([0, 0, 0]),
            core::Vec3b::from([0, 255, 0]),
            core::Vec3b::from([0, 0, 255]),
        );
        // Left column of each tab (no text there): green tab right above the box, the red one
        // above it, nothing above that.
        assert_eq!(at(100, 150 - tab_h + 1), green);
        assert_eq!(at(100, 150 - 2 * tab_h + 1), red);
        assert_eq!(at(100, 150 - 3 * tab_h + 1), black);
        // Where the green trail (y = 125) crosses the red tab, the tab wins; beside it, the trail.
        assert!(
            ((150 - 2 * tab_h)..(150 - tab_h)).contains(&125),
            "the trail must cross the red tab for this test (tab height {tab_h})"
        );
        assert_eq!(at(101, 125), red);
        assert_eq!(at(60, 125), green);
        // Not a frame the drawing takes.
        let mut grey =
            Mat::new_rows_cols_with_default(8, 8, core::CV_8UC1, Scalar::all(0.0)).unwrap();
        assert!(matches!(
            draw_overlays(&mut grey, &overlays, "grey"),
            Err(VisionError::ImageType { .. })
        ));
    }

    /// Largest "how much more `c` than the other two channels" in the 5×5 pixels about (x, y).
    fn dominance(frame: &Mat, x: i32, y: i32, c: usize) -> i32 {
        let mut best = i32::MIN;
        for yy in y - 2..=y + 2 {
            for xx in x - 2..=x + 2 {
                let p = frame.at_2d::<core::Vec3b>(yy, xx).unwrap();
                let v = [i32::from(p[0]), i32::from(p[1]), i32::from(p[2])];
                let others = (0..3).filter(|&k| k != c).map(|k| v[k]).max().unwrap();
                best = best.max(v[c] - others);
            }
        }
        best
    }

    /// Mean absolute difference of two frames over a rectangle.
    fn mean_abs_diff(a: &Mat, b: &Mat, r: Rect) -> f64 {
        let (mut sum, mut n) = (0.0, 0.0);
        for y in r.y..r.y + r.height {
            for x in r.x..r.x + r.width {
                let p = a.at_2d::<core::Vec3b>(y, x).unwrap();
                let q = b.at_2d::<core::Vec3b>(y, x).unwrap();
                for k in 0..3 {
                    sum += (f64::from(p[k]) - f64::from(q[k])).abs();
                    n += 1.0;
                }
            }
        }
        sum / n
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_session_is_annotated_where_the_results_say_and_nowhere_else() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("session");
        let scene = crate::sim::scene::Scene::shipped_with_overrides("conveyor", &["duration_s=1"])
            .unwrap();
        crate::sim::session::simulate(scene, "conveyor", &dir)
            .await
            .unwrap();
        let times = Session::open(&dir).unwrap().frame_times().unwrap().to_vec();
        let n = times.len();
        assert_eq!(n, 30, "1 s at 30 fps");

        // Two identities decided at frame 5, a trail for the green one.
        let green = bx(100.0, 120.0, 160.0, 100.0);
        let red = bx(380.0, 260.0, 120.0, 90.0);
        let trail: Vec<TrajectoryPoint> = (0..10)
            .map(|i| TrajectoryPoint {
                utc_ns: times[5] - (10 - i) * 33 * MS,
                position_m: [0.0; 3],
                bbox: bx(60.0 + 20.0 * i as f32, 380.0, 20.0, 20.0),
            })
            .collect();
        let results = vec![
            identity(A, times[5], true, green),
            identity(B, times[5], false, red),
            TaskResult::Trajectory(Trajectory {
                task: 1,
                utc_ns: times[5],
                epc: epc(A),
                points: trail,
            }),
        ];
        let out = tmp.path().join("annotated.avi");
        let stats = write_annotated_video(&dir, &results, &out).unwrap();
        assert_eq!(stats.frames_read, 30);
        assert_eq!(stats.frames_written, 30);
        assert_eq!((stats.undecodable, stats.untimed), (0, 0));
        // Frames 5..=20 lie within 0.5 s of the decisions (frame 20 right at the edge).
        assert!((15..=16).contains(&stats.annotated), "{stats:?}");
        assert_eq!(stats.boxes, 2 * stats.annotated);

        let mut original = VideoSource::open(dir.join("video.avi")).unwrap();
        let mut annotated = VideoSource::open(&out).unwrap();
        assert_eq!(annotated.frame_count(), 30);
        const GREEN: usize = 1;
        const RED: usize = 2;
        // Mid-points of the left and bottom borders, and a trail point.
        let green_edges = [(100, 170), (180, 220)];
        let red_edges = [(380, 305), (440, 350)];
        let trail_point = (150, 390);
        for k in [5usize, 10, 19] {
            let (o, a) = (
                original.frame(k as u64).unwrap(),
                annotated.frame(k as u64).unwrap(),
            );
            for (x, y) in green_edges.into_iter().chain([trail_point]) {
                assert!(
                    dominance(&o, x, y, GREEN) < 60,
                    "frame {k} green at {x},{y} before"
                );
                assert!(
                    dominance(&a, x, y, GREEN) > 150,
                    "frame {k}: no green at {x},{y}"
                );
            }
            for (x, y) in red_edges {
                assert!(
                    dominance(&o, x, y, RED) < 60,
                    "frame {k} red at {x},{y} before"
                );
                assert!(
                    dominance(&a, x, y, RED) > 150,
                    "frame {k}: no red at {x},{y}"
                );
            }
            // Far from any box, label or trail: the frame as it was, up to JPEG's error.
            for far in [Rect::new(560, 20, 60, 40), Rect::new(20, 20, 40, 40)] {
                let d = mean_abs_diff(&o, &a, far);
                assert!(d < 3.0, "frame {k}: {far:?} changed by {d:.2} on average");
            }
        }
        // Before the decisions and after the hold: nothing drawn.
        for k in [0usize, 4, 22, 29] {
            let (o, a) = (
                original.frame(k as u64).unwrap(),
                annotated.frame(k as u64).unwrap(),
            );
            for (x, y) in green_edges {
                assert!(
                    dominance(&a, x, y, GREEN) < 60,
                    "frame {k}: green at {x},{y}"
                );
            }
            let d = mean_abs_diff(&o, &a, Rect::new(90, 100, 420, 260));
            assert!(d < 3.0, "frame {k}: the boxes' area changed by {d:.2}");
        }

        // The session's own video is not a place to write to.
        let e = write_annotated_video(&dir, &results, &dir.join("video.avi")).unwrap_err();
        assert!(matches!(e, AnnotateError::SameFile { .. }), "{e}");

        // A frame whose JPEG is destroyed (SOI kept) is counted and left out.
        let video = dir.join("video.avi");
        let frames = read_index(&mut File::open(&video).unwrap()).unwrap();
        let mut bytes = std::fs::read(&video).unwrap();
        let f = frames[7];
        let start = usize::try_from(f.offset).unwrap() + 2;
        let end = usize::try_from(f.offset).unwrap() + f.len as usize;
        bytes[start..end].fill(0);
        std::fs::write(&video, bytes).unwrap();
        let stats = write_annotated_video(&dir, &results, &out).unwrap();
        assert_eq!((stats.frames_read, stats.undecodable), (30, 1), "{stats:?}");
        assert_eq!(stats.frames_written, 29);
        assert_eq!(VideoSource::open(&out).unwrap().frame_count(), 29);
    }
}
