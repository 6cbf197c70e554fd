//! `tagsight record` end to end without a camera: the recorder (`tagsight::record::record`)
//! against the real emulator over loopback, with test cameras (`FrameDevice`s written here)
//! that produce drawn frames with known sequence numbers and buffer times; the session
//! directory it leaves is then opened with the replay source and checked against what the
//! client received and what the camera produced. And the binary with a camera that does not
//! exist.

mod common;

use std::collections::VecDeque;
use std::path::Path;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::*;
use llrp::client::ClientConfig;
use llrp::emulator::{EmulatorConfig, SimpleField};
use opencv::core::{Mat, Rect, Scalar, Vec3b, Vector, CV_8UC3};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};
use tagsight::record::{record, RecordOptions, RecordSummary, DEFAULT_QUEUE};
use tagsight::source::camera::negotiate::Interval;
use tagsight::source::camera::{
    CameraError, CameraMode, CameraSettings, Clocks, DeviceOpener, FrameDevice, PixelFormat,
    RawFrame, SourceOptions,
};
use tagsight::source::replay::manifest::ORIGIN_RECORDED;
use tagsight::source::replay::{ReplayOptions, Sample, Session};
use tokio::sync::Notify;

const W: u32 = 64;
const H: u32 = 48;
/// realtime - monotonic of the test clocks: now, to the second, so that frame times lie by the
/// capture's (the pcap tap stamps packets with the real clock), as on a real host.
fn offset() -> i64 {
    static NOW: std::sync::OnceLock<i64> = std::sync::OnceLock::new();
    *NOW.get_or_init(|| {
        use llrp::clock::Clock;
        let s = llrp::clock::SystemClock.now_utc_us() / 1_000_000;
        i64::try_from(s).unwrap() * 1_000_000_000
    })
}
/// The test cameras' first buffer time, monotonic ns, and their frame period (30 fps).
const T0: i64 = 5_000_000_000;
const PERIOD: i64 = 33_333_333;

/// Clocks with realtime = monotonic + offset() exactly, so frame times are known in advance.
struct Fixed;
impl Clocks for Fixed {
    fn monotonic_ns(&self) -> i64 {
        1_000_000_000
    }
    fn realtime_ns(&self) -> i64 {
        offset() + 1_000_000_000
    }
}

/// Where the red square of frame `n` is: it moves 4 px right per frame.
fn square_x(n: u64) -> i32 {
    (n as i32 * 4) % (W as i32 - 16)
}

/// Frame `n` as BGR: grey background, a 16 x 16 red square at (`square_x(n)`, 16).
fn draw(n: u64) -> Mat {
    let mut m =
        Mat::new_rows_cols_with_default(H as i32, W as i32, CV_8UC3, Scalar::all(128.0)).unwrap();
    imgproc::rectangle(
        &mut m,
        Rect::new(square_x(n), 16, 16, 16),
        Scalar::new(0.0, 0.0, 255.0, 0.0),
        -1,
        imgproc::LINE_8,
        0,
    )
    .unwrap();
    m
}

/// Frame `n` in `format`: a JPEG of [`draw`], or YUYV written directly (grey Y 126 U V 128;
/// red Y 81 U 90 V 240, the BT.601 values of pure red).
fn bytes_of(n: u64, format: PixelFormat) -> Vec<u8> {
    match format {
        PixelFormat::Mjpg => {
            let mut out = Vector::<u8>::new();
            let params = Vector::<i32>::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, 90]);
            imgcodecs::imencode(".jpg", &draw(n), &mut out, &params).unwrap();
            out.to_vec()
        }
        PixelFormat::Yuyv => {
            let x0 = square_x(n);
            let mut b = Vec::with_capacity((W * H * 2) as usize);
            for y in 0..H as i32 {
                for pair in 0..W as i32 / 2 {
                    let x = pair * 2;
                    let red = (16..32).contains(&y) && (x0..x0 + 16).contains(&x);
                    b.extend_from_slice(if red {
                        &[81, 90, 81, 240]
                    } else {
                        &[126, 128, 126, 128]
                    });
                }
            }
            b
        }
    }
}

/// What the test cameras produced, in order: (frame number drawn, sequence, monotonic ns).
type Produced = Arc<Mutex<Vec<(u64, u32, i64)>>>;

/// A camera that plays a list of frames, then either vanishes or idles (timeouts) and says
/// it is done.
struct TestCamera {
    format: PixelFormat,
    /// (frame number, sequence number, monotonic ns) still to play.
    script: VecDeque<(u64, u32, i64)>,
    vanish_at_end: bool,
    produced: Produced,
    done: Arc<Notify>,
}

impl FrameDevice for TestCamera {
    fn mode(&self) -> CameraMode {
        CameraMode {
            pixel_format: self.format,
            width: W,
            height: H,
            bytes_per_line: 0,
            interval: Interval { num: 1, den: 30 },
        }
    }

    fn next(&mut self) -> Result<RawFrame, CameraError> {
        // A little real time between frames, so reads and frames interleave.
        std::thread::sleep(Duration::from_millis(3));
        let Some((n, sequence, monotonic_ns)) = self.script.pop_front() else {
            if self.vanish_at_end {
                return Err(CameraError::Vanished {
                    device: "/dev/test-camera".into(),
                });
            }
            self.done.notify_one();
            std::thread::sleep(Duration::from_millis(10));
            return Err(CameraError::Timeout {
                device: "/dev/test-camera".into(),
                after: Duration::from_millis(10),
            });
        };
        self.produced
            .lock()
            .unwrap()
            .push((n, sequence, monotonic_ns));
        Ok(RawFrame {
            bytes: bytes_of(n, self.format),
            format: self.format,
            width: W,
            height: H,
            bytes_per_line: 0,
            sequence,
            monotonic_ns,
        })
    }
}

fn options(addr: &str, out: &Path, format: PixelFormat) -> RecordOptions {
    RecordOptions {
        client: ClientConfig::new(addr),
        camera: CameraSettings {
            device: "/dev/test-camera".into(),
            pixel_format: format,
            width: W,
            height: H,
            fps: 30,
        },
        out: out.to_owned(),
        source: SourceOptions {
            clocks: Arc::new(Fixed),
            backoff_initial: Duration::from_millis(1),
            backoff_max: Duration::from_millis(5),
            // An idle test camera is not taken for stalled.
            stall_timeouts: u32::MAX,
            ..SourceOptions::default()
        },
        queue: DEFAULT_QUEUE,
    }
}

/// Records from an emulator (5 tags) with the cameras `opener` hands out, until `done` has
/// been notified and the reader has sent at least `min_reads` reads.
fn run_recording(
    out: &Path,
    format: PixelFormat,
    opener: DeviceOpener,
    done: Arc<Notify>,
    min_reads: u64,
) -> (RecordSummary, String) {
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let field = SimpleField::new(5, 1, 2_800);
        let emu = llrp::emulator::spawn("127.0.0.1:0", EmulatorConfig::default(), Box::new(field))
            .await
            .unwrap();
        let addr = emu.addr.to_string();
        let stats = Arc::clone(&emu.stats);
        let stop = async move {
            done.notified().await;
            while stats.reads_sent.load(Ordering::SeqCst) < min_reads {
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
        };
        let summary = record(options(&addr, out, format), opener, stop)
            .await
            .unwrap();
        emu.shutdown().await;
        (summary, addr)
    })
}

/// A script of `n` frames numbered from `first`, sequence numbers from `seq0` with one
/// number skipped after the third frame (a frame the driver lost).
fn script(first: u64, n: u64, seq0: u32, t0: i64) -> VecDeque<(u64, u32, i64)> {
    (0..n)
        .map(|i| {
            let gap = u32::from(i >= 3);
            (
                first + i,
                seq0 + i as u32 + gap,
                t0 + (i as i64 + i64::from(gap)) * PERIOD,
            )
        })
        .collect()
}

/// The red square's centre is red and the background grey in a replayed frame of number `n`.
fn check_pixels(img: &Mat, n: u64) {
    let px = |x: i32, y: i32| {
        let p = img.at_2d::<Vec3b>(y, x).unwrap();
        [i32::from(p[0]), i32::from(p[1]), i32::from(p[2])]
    };
    let near = |a: [i32; 3], b: [i32; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 12);
    let c = px(square_x(n) + 8, 24);
    assert!(near(c, [0, 0, 255]), "frame {n}: square centre {c:?}");
    let bg = px((square_x(n) + 40) % W as i32, 4);
    assert!(near(bg, [128, 128, 128]), "frame {n}: background {bg:?}");
}

/// Opens the session with the replay source and checks it against what the client received
/// and what the cameras produced.
fn check_session(out: &Path, summary: &RecordSummary, addr: &str, produced: &Produced) {
    let session = Session::open(out).unwrap();
    let m = session.manifest();
    assert_eq!(m.origin.as_deref(), Some(ORIGIN_RECORDED));
    assert_eq!(m.reader.as_deref(), Some(addr));
    assert_eq!(m.camera.as_deref(), Some("/dev/test-camera"));
    assert_eq!(m.scene, None);
    assert!(!out.join("truth.json").exists());

    // Every read the client received is in the capture, same values, same order. The reader
    // may have sent a few more while the ROSpec was being stopped: those come after.
    let client = &summary.tag_reads;
    assert!(!client.is_empty());
    let replayed: Vec<_> = session.reads().iter().map(|r| r.read).collect();
    assert!(
        replayed.len() >= client.len(),
        "{} < {}",
        replayed.len(),
        client.len()
    );
    assert_eq!(&replayed[..client.len()], &client[..]);
    assert_eq!(session.rfid_stats().tcp_connections, 1);

    // Frames: as many as the cameras produced, timed exactly at their buffer times + offset().
    let produced = produced.lock().unwrap().clone();
    let want: Vec<i64> = produced.iter().map(|&(_, _, t)| t + offset()).collect();
    assert_eq!(session.frame_times(), Some(&want[..]));
    assert_eq!(summary.frames, produced.len() as u64);

    // And their pixels are the frames drawn, in order, interleaved with the reads by time.
    let mut frames = 0;
    let mut last = i64::MIN;
    for s in session.samples(&ReplayOptions::default()).unwrap() {
        let s = s.unwrap();
        assert!(s.utc_ns() >= last);
        last = s.utc_ns();
        if let Sample::Frame(f) = s {
            let img = f.image.expect("decoded");
            assert_eq!((img.cols(), img.rows()), (W as i32, H as i32));
            check_pixels(&img, produced[frames].0);
            frames += 1;
        }
    }
    assert_eq!(frames, produced.len());
}

#[test]
fn a_recording_replays_as_the_client_and_the_camera_saw_it() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("session");
    let produced: Produced = Arc::default();
    let done = Arc::new(Notify::new());
    let mut first = Some(TestCamera {
        format: PixelFormat::Mjpg,
        script: script(0, 12, 100, T0),
        vanish_at_end: false,
        produced: Arc::clone(&produced),
        done: Arc::clone(&done),
    });
    let opener: DeviceOpener = Box::new(move || match first.take() {
        Some(c) => Ok(Box::new(c) as Box<dyn FrameDevice>),
        None => Err(CameraError::Open {
            device: "/dev/test-camera".into(),
            error: std::io::ErrorKind::NotFound.into(),
        }),
    });
    let (summary, addr) = run_recording(&out, PixelFormat::Mjpg, opener, done, 40);
    assert_eq!(summary.frames, 12);
    let c = summary.camera_counts;
    assert_eq!((c.captured, c.delivered, c.decode_errors), (12, 12, 0));
    // The one sequence number skipped in the script.
    assert_eq!(c.dropped_sequence, 1);
    assert_eq!((c.device_failures, c.reopens), (0, 0));
    assert_eq!(summary.camera_mode, "MJPG 64x48 at 30 fps");
    check_session(&out, &summary, &addr, &produced);
    // MJPG frames are stored as the camera sent them: the first JPEG is in the AVI verbatim.
    let avi = std::fs::read(out.join("video.avi")).unwrap();
    let jpeg = bytes_of(0, PixelFormat::Mjpg);
    assert!(avi.windows(jpeg.len()).any(|w| w == jpeg.as_slice()));
}

#[test]
fn a_camera_that_vanishes_midway_still_gives_a_valid_session() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("session");
    let produced: Produced = Arc::default();
    let done = Arc::new(Notify::new());
    // Six frames, then the camera is unplugged; two opens fail; it comes back numbering its
    // frames from 0 again and plays six more.
    let mut cameras: VecDeque<Option<TestCamera>> = VecDeque::from([
        Some(TestCamera {
            format: PixelFormat::Yuyv,
            script: script(0, 6, 40, T0),
            vanish_at_end: true,
            produced: Arc::clone(&produced),
            done: Arc::clone(&done),
        }),
        None,
        None,
        Some(TestCamera {
            format: PixelFormat::Yuyv,
            script: script(6, 6, 0, T0 + 20 * PERIOD),
            vanish_at_end: false,
            produced: Arc::clone(&produced),
            done: Arc::clone(&done),
        }),
    ]);
    let opener: DeviceOpener = Box::new(move || match cameras.pop_front().flatten() {
        Some(c) => Ok(Box::new(c) as Box<dyn FrameDevice>),
        None => Err(CameraError::Open {
            device: "/dev/test-camera".into(),
            error: std::io::ErrorKind::NotFound.into(),
        }),
    });
    let (summary, addr) = run_recording(&out, PixelFormat::Yuyv, opener, done, 20);
    let c = summary.camera_counts;
    assert_eq!(summary.frames, 12);
    assert_eq!(c.device_failures, 1);
    assert_eq!(c.open_failures, 2);
    assert_eq!(c.reopens, 1);
    // One skipped number in each script; the restart from 0 is not a gap.
    assert_eq!(c.dropped_sequence, 2);
    check_session(&out, &summary, &addr, &produced);
}

#[test]
fn a_camera_that_does_not_exist_fails_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never");
    let out_arg = out.to_str().unwrap();
    // No reader is listening on port 1: the camera is opened, and refused, first.
    let o = tagsight(&[
        "record",
        "--reader",
        "127.0.0.1:1",
        "--camera",
        "/dev/video-tagsight-missing",
        "--out",
        out_arg,
        "--duration",
        "1",
    ]);
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("camera /dev/video-tagsight-missing: cannot open: No such file or directory"),
        "{err}"
    );
    assert!(o.stdout.is_empty());
    assert!(
        !out.exists(),
        "nothing is written for a camera that cannot be opened"
    );
}

#[test]
fn a_camera_that_gives_no_frame_leaves_an_rfid_only_session() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("session");
    let produced: Produced = Arc::default();
    let done = Arc::new(Notify::new());
    let mut first = Some(TestCamera {
        format: PixelFormat::Mjpg,
        script: VecDeque::new(),
        vanish_at_end: false,
        produced: Arc::clone(&produced),
        done: Arc::clone(&done),
    });
    let opener: DeviceOpener = Box::new(move || {
        first
            .take()
            .map(|c| Box::new(c) as Box<dyn FrameDevice>)
            .ok_or_else(|| CameraError::Vanished {
                device: "/dev/test-camera".into(),
            })
    });
    let (summary, _) = run_recording(&out, PixelFormat::Mjpg, opener, done, 10);
    assert_eq!(summary.frames, 0);
    assert!(!out.join("video.avi").exists() && !out.join("frames.csv").exists());
    let session = Session::open(&out).unwrap();
    assert!(session.video().is_none());
    assert!(session.reads().len() >= summary.tag_reads.len());
    assert!(!summary.tag_reads.is_empty());
}

#[test]
fn a_reader_that_cannot_be_reached_fails_and_leaves_no_half_session() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("session");
    let mut first = Some(TestCamera {
        format: PixelFormat::Mjpg,
        script: script(0, 3, 0, T0),
        vanish_at_end: false,
        produced: Arc::default(),
        done: Arc::new(Notify::new()),
    });
    let opener: DeviceOpener = Box::new(move || {
        first
            .take()
            .map(|c| Box::new(c) as Box<dyn FrameDevice>)
            .ok_or_else(|| CameraError::Vanished {
                device: "/dev/test-camera".into(),
            })
    });
    let rt = tokio::runtime::Runtime::new().unwrap();
    // Port 1 on loopback: nothing listens, the connection is refused.
    let e = rt
        .block_on(record(
            options("127.0.0.1:1", &out, PixelFormat::Mjpg),
            opener,
            std::future::pending(),
        ))
        .unwrap_err();
    assert!(
        matches!(e, tagsight::record::RecordError::Reader { .. }),
        "{e}"
    );
    assert!(e.to_string().starts_with("reader 127.0.0.1:1: "), "{e}");
    let left: Vec<_> = std::fs::read_dir(&out).unwrap().collect();
    assert!(left.is_empty(), "{left:?}");
}
