//! [`CameraSource`]: the thread that runs a capture device. No thesis equation.
//!
//! Device I/O blocks, so the source has a thread of its own. Per frame it counts dropped
//! frames from the sequence number ([`super::sequence`]), converts the pixels to BGR
//! ([`super::convert`]) and the buffer time to UTC ([`super::clock`]), and offers the result
//! to the caller's [`FrameSink`] without waiting: a full sink drops that frame and counts it
//! (DESIGN: sources never block on their consumers; the newest frame is the one dropped,
//! since a standard bounded channel cannot evict its oldest). A frame that does not convert
//! is counted and skipped. A device that fails (an I/O error, ENODEV when unplugged, or no
//! frame for [`SourceOptions::stall_timeouts`] timeouts in a row) is closed and reopened
//! through the caller's opener, with exponential backoff and jitter between failed opens
//! (`llrp::client::backoff_delay`), until it is back or the source is stopped. Every count is
//! an atomic ([`CameraStats`]), readable at any time while the thread runs.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use opencv::core::Mat;

use super::clock::{Clocks, OffsetTracker, SystemClocks};
use super::convert::{self, jpeg_payload};
use super::sequence::dropped_between;
use super::{CameraError, FrameDevice, PixelFormat, RawFrame};
use crate::model::Frame;
use crate::source::replay::pace::{Clock, MonotonicClock, StopSignal};

/// A frame as the camera source hands it on.
#[derive(Debug)]
pub struct CapturedFrame {
    /// The frame on the shared timeline: index (0-based count of frames converted by this
    /// source; a frame the sink had no room for leaves a gap), UTC time, BGR pixels.
    pub frame: Frame,
    /// The driver's sequence number.
    pub sequence: u32,
    /// The buffer timestamp, `CLOCK_MONOTONIC` ns.
    pub monotonic_ns: i64,
    /// The camera's own JPEG (SOI to EOI), when it sends MJPG: a recorder stores these bytes
    /// as they are instead of encoding the pixels again.
    pub jpeg: Option<Vec<u8>>,
}

/// What a sink did with a frame offered to it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offered {
    /// Taken.
    Taken,
    /// No room: the frame is dropped (and counted).
    Full,
    /// The consumer is gone: the source stops.
    Closed,
}

/// Where a camera source puts its frames. Offering never blocks.
pub trait FrameSink: Send + 'static {
    /// Takes `frame` if there is room.
    fn offer(&mut self, frame: CapturedFrame) -> Offered;
}

impl FrameSink for std::sync::mpsc::SyncSender<CapturedFrame> {
    fn offer(&mut self, frame: CapturedFrame) -> Offered {
        match self.try_send(frame) {
            Ok(()) => Offered::Taken,
            Err(std::sync::mpsc::TrySendError::Full(_)) => Offered::Full,
            Err(std::sync::mpsc::TrySendError::Disconnected(_)) => Offered::Closed,
        }
    }
}

impl FrameSink for tokio::sync::mpsc::Sender<CapturedFrame> {
    fn offer(&mut self, frame: CapturedFrame) -> Offered {
        match self.try_send(frame) {
            Ok(()) => Offered::Taken,
            Err(tokio::sync::mpsc::error::TrySendError::Full(_)) => Offered::Full,
            Err(tokio::sync::mpsc::error::TrySendError::Closed(_)) => Offered::Closed,
        }
    }
}

/// Opens the device, again after each failure.
pub type DeviceOpener =
    Box<dyn FnMut() -> Result<Box<dyn FrameDevice>, CameraError> + Send + 'static>;

/// How the source runs.
#[derive(Clone)]
pub struct SourceOptions {
    /// The clocks the buffer times are converted with.
    pub clocks: Arc<dyn Clocks>,
    /// What backoff waits run on (interrupted by stop).
    pub waits: Arc<dyn Clock>,
    /// Re-measure the monotonic-to-realtime offset this often.
    pub remeasure: Duration,
    /// First delay after a failed open.
    pub backoff_initial: Duration,
    /// Largest delay between opens.
    pub backoff_max: Duration,
    /// Consecutive timeouts after which a device is taken for stalled and reopened.
    pub stall_timeouts: u32,
}

impl Default for SourceOptions {
    /// The host's clocks; re-measure every second; backoff 0.25 s doubling to 5 s; a device
    /// silent for 4 timeouts in a row is reopened.
    fn default() -> Self {
        Self {
            clocks: Arc::new(SystemClocks),
            waits: Arc::new(MonotonicClock::new()),
            remeasure: Duration::from_secs(1),
            backoff_initial: Duration::from_millis(250),
            backoff_max: Duration::from_secs(5),
            stall_timeouts: 4,
        }
    }
}

/// The source's counters, updated as it runs.
#[derive(Debug, Default)]
pub struct CameraStats {
    /// Frames the device handed out.
    pub captured: AtomicU64,
    /// Frames the sink took.
    pub delivered: AtomicU64,
    /// Frames lost before they reached us (gaps in the sequence numbers).
    pub dropped_sequence: AtomicU64,
    /// Frames dropped because the sink was full.
    pub dropped_full: AtomicU64,
    /// Frames that did not convert (corrupt JPEG, short buffer, driver-flagged error).
    pub decode_errors: AtomicU64,
    /// Times no frame came within the device's timeout.
    pub timeouts: AtomicU64,
    /// Devices given up on (failed, vanished or stalled).
    pub device_failures: AtomicU64,
    /// Failed attempts to open the device.
    pub open_failures: AtomicU64,
    /// Successful reopens after a device was given up on.
    pub reopens: AtomicU64,
    /// Steps of the realtime clock seen while converting times.
    pub clock_steps: AtomicU64,
}

/// A snapshot of [`CameraStats`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct CameraCounts {
    /// See [`CameraStats::captured`].
    pub captured: u64,
    /// See [`CameraStats::delivered`].
    pub delivered: u64,
    /// See [`CameraStats::dropped_sequence`].
    pub dropped_sequence: u64,
    /// See [`CameraStats::dropped_full`].
    pub dropped_full: u64,
    /// See [`CameraStats::decode_errors`].
    pub decode_errors: u64,
    /// See [`CameraStats::timeouts`].
    pub timeouts: u64,
    /// See [`CameraStats::device_failures`].
    pub device_failures: u64,
    /// See [`CameraStats::open_failures`].
    pub open_failures: u64,
    /// See [`CameraStats::reopens`].
    pub reopens: u64,
    /// See [`CameraStats::clock_steps`].
    pub clock_steps: u64,
}

impl CameraStats {
    /// The counters now.
    pub fn snapshot(&self) -> CameraCounts {
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        CameraCounts {
            captured: g(&self.captured),
            delivered: g(&self.delivered),
            dropped_sequence: g(&self.dropped_sequence),
            dropped_full: g(&self.dropped_full),
            decode_errors: g(&self.decode_errors),
            timeouts: g(&self.timeouts),
            device_failures: g(&self.device_failures),
            open_failures: g(&self.open_failures),
            reopens: g(&self.reopens),
            clock_steps: g(&self.clock_steps),
        }
    }
}

fn bump(a: &AtomicU64) {
    a.fetch_add(1, Ordering::Relaxed);
}

/// A running camera source.
pub struct CameraHandle {
    stats: Arc<CameraStats>,
    stop: Arc<StopSignal>,
    thread: Option<JoinHandle<()>>,
}

impl CameraHandle {
    /// The counters now.
    pub fn counts(&self) -> CameraCounts {
        self.stats.snapshot()
    }

    /// The live counters (for a status publisher).
    pub fn stats(&self) -> Arc<CameraStats> {
        Arc::clone(&self.stats)
    }

    /// Whether the thread has ended (stopped, or its sink closed).
    pub fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(JoinHandle::is_finished)
    }

    /// Stops the source and waits for its thread (at most one device timeout, the device
    /// being blocking); returns the final counts. Dropping the handle does the same.
    pub fn stop(mut self) -> CameraCounts {
        self.stop.raise();
        self.join();
        self.stats.snapshot()
    }

    /// Waits for the thread to end on its own (its sink closed, or its stop signal raised
    /// elsewhere); returns the final counts.
    pub fn wait(mut self) -> CameraCounts {
        self.join();
        self.stats.snapshot()
    }

    fn join(&mut self) {
        if let Some(t) = self.thread.take() {
            if t.join().is_err() {
                tracing::error!("the camera thread panicked");
            }
        }
    }
}

impl Drop for CameraHandle {
    fn drop(&mut self) {
        if self.thread.is_some() {
            self.stop.raise();
            self.join();
        }
    }
}

/// The camera source (see the module docs).
pub struct CameraSource;

impl CameraSource {
    /// Starts the source's thread. `first` is a device already open (so that a caller can
    /// fail early on a camera that cannot be opened at all); without one, the thread opens
    /// one. `opener` opens a device whenever one is needed after that. Raising `stop` (or
    /// [`CameraHandle::stop`]) ends the thread after the device call in progress.
    ///
    /// # Errors
    /// When the thread cannot be spawned.
    pub fn spawn(
        first: Option<Box<dyn FrameDevice>>,
        opener: DeviceOpener,
        sink: impl FrameSink,
        opts: SourceOptions,
        stop: Arc<StopSignal>,
    ) -> std::io::Result<CameraHandle> {
        let stats = Arc::new(CameraStats::default());
        let run = Runner {
            device: first,
            opener,
            stats: Arc::clone(&stats),
            stop: Arc::clone(&stop),
            clock: OffsetTracker::new(Arc::clone(&opts.clocks), opts.remeasure),
            opts,
            next_index: 0,
        };
        let thread = std::thread::Builder::new()
            .name("camera".into())
            .spawn(move || run.run(sink))?;
        Ok(CameraHandle {
            stats,
            stop,
            thread: Some(thread),
        })
    }
}

struct Runner {
    device: Option<Box<dyn FrameDevice>>,
    opener: DeviceOpener,
    stats: Arc<CameraStats>,
    stop: Arc<StopSignal>,
    clock: OffsetTracker,
    opts: SourceOptions,
    next_index: u64,
}

impl Runner {
    fn run(mut self, mut sink: impl FrameSink) {
        let mut failed_opens: u32 = 0;
        let mut had_device = self.device.is_some();
        let mut last_sequence = None;
        let mut timeouts_in_a_row = 0u32;
        while !self.stop.is_raised() {
            let Some(dev) = self.device.as_mut() else {
                match (self.opener)() {
                    Ok(d) => {
                        if had_device {
                            bump(&self.stats.reopens);
                            tracing::info!(mode = %d.mode(), "camera reopened");
                        }
                        had_device = true;
                        self.device = Some(d);
                        failed_opens = 0;
                        last_sequence = None;
                        timeouts_in_a_row = 0;
                    }
                    Err(e) => {
                        bump(&self.stats.open_failures);
                        let delay = llrp::client::backoff_delay(
                            self.opts.backoff_initial,
                            self.opts.backoff_max,
                            failed_opens,
                            rand::random::<f64>(),
                        );
                        if failed_opens == 0 {
                            tracing::warn!(error = %e, retry_in = ?delay, "camera open failed");
                        } else {
                            tracing::debug!(error = %e, retry_in = ?delay, "camera open failed");
                        }
                        failed_opens = failed_opens.saturating_add(1);
                        let ns = u64::try_from(delay.as_nanos()).unwrap_or(u64::MAX);
                        self.opts.waits.sleep(ns, &self.stop);
                    }
                }
                continue;
            };
            match dev.next() {
                Ok(raw) => {
                    timeouts_in_a_row = 0;
                    bump(&self.stats.captured);
                    let lost = dropped_between(last_sequence, raw.sequence);
                    last_sequence = Some(raw.sequence);
                    if lost > 0 {
                        self.stats
                            .dropped_sequence
                            .fetch_add(lost, Ordering::Relaxed);
                        tracing::debug!(lost, sequence = raw.sequence, "camera frames lost");
                    }
                    let Some(frame) = self.convert(raw) else {
                        continue;
                    };
                    match sink.offer(frame) {
                        Offered::Taken => bump(&self.stats.delivered),
                        Offered::Full => bump(&self.stats.dropped_full),
                        Offered::Closed => break,
                    }
                }
                Err(CameraError::Timeout { .. }) => {
                    bump(&self.stats.timeouts);
                    timeouts_in_a_row += 1;
                    if timeouts_in_a_row >= self.opts.stall_timeouts.max(1) {
                        tracing::warn!(timeouts = timeouts_in_a_row, "camera stalled; reopening");
                        self.give_up_device();
                    }
                }
                Err(e) if e.is_frame_error() => {
                    bump(&self.stats.decode_errors);
                    tracing::debug!(error = %e, "camera frame skipped");
                }
                Err(e) => {
                    tracing::warn!(error = %e, "camera failed; reopening");
                    self.give_up_device();
                }
            }
        }
        self.stats
            .clock_steps
            .store(self.clock.steps(), Ordering::Relaxed);
    }

    fn give_up_device(&mut self) {
        bump(&self.stats.device_failures);
        self.device = None;
    }

    /// The frame converted, or `None` (counted) when it does not convert.
    fn convert(&mut self, raw: RawFrame) -> Option<CapturedFrame> {
        let converted: Result<(Mat, Option<Vec<u8>>), _> = (|| {
            let image = convert::to_bgr(&raw)?;
            let jpeg = match raw.format {
                PixelFormat::Mjpg => Some(jpeg_payload(&raw.bytes)?.to_vec()),
                PixelFormat::Yuyv => None,
            };
            Ok((image, jpeg))
        })();
        match converted {
            Ok((image, jpeg)) => {
                let utc_ns = self.clock.to_utc(raw.monotonic_ns);
                self.stats
                    .clock_steps
                    .store(self.clock.steps(), Ordering::Relaxed);
                let index = self.next_index;
                self.next_index += 1;
                Some(CapturedFrame {
                    frame: Frame {
                        index,
                        utc_ns,
                        image: Some(image),
                    },
                    sequence: raw.sequence,
                    monotonic_ns: raw.monotonic_ns,
                    jpeg,
                })
            }
            Err(error) => {
                bump(&self.stats.decode_errors);
                let e = CameraError::Decode {
                    sequence: raw.sequence,
                    error,
                };
                tracing::debug!(error = %e, "camera frame skipped");
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::source::camera::negotiate::Interval;
    use crate::source::camera::CameraMode;
    use crate::source::replay::pace::ManualClock;
    use opencv::prelude::MatTraitConst;
    use std::collections::VecDeque;
    use std::sync::atomic::AtomicI64;
    use std::sync::Mutex;

    const OFFSET: i64 = 1_700_000_000_000_000_000;

    /// Fixed clocks: realtime = monotonic + OFFSET, monotonic at 1 s.
    struct Fixed;
    impl Clocks for Fixed {
        fn monotonic_ns(&self) -> i64 {
            1_000_000_000
        }
        fn realtime_ns(&self) -> i64 {
            OFFSET + 1_000_000_000
        }
    }

    fn mode() -> CameraMode {
        CameraMode {
            pixel_format: PixelFormat::Yuyv,
            width: 2,
            height: 1,
            bytes_per_line: 0,
            interval: Interval { num: 1, den: 30 },
        }
    }

    /// What a scripted device does at each call of `next`.
    enum Step {
        Frame(u32, i64),
        Corrupt(u32),
        Timeout,
        Vanish,
    }

    struct Scripted {
        steps: VecDeque<Step>,
        stop: Arc<StopSignal>,
    }

    impl FrameDevice for Scripted {
        fn mode(&self) -> CameraMode {
            mode()
        }
        fn next(&mut self) -> Result<RawFrame, CameraError> {
            let raw = |sequence, monotonic_ns, bytes: &[u8]| RawFrame {
                bytes: bytes.to_vec(),
                format: PixelFormat::Yuyv,
                width: 2,
                height: 1,
                bytes_per_line: 0,
                sequence,
                monotonic_ns,
            };
            match self.steps.pop_front() {
                // A grey pixel pair.
                Some(Step::Frame(s, t)) => Ok(raw(s, t, &[126, 128, 126, 128])),
                Some(Step::Corrupt(s)) => Ok(raw(s, 0, &[1, 2])),
                Some(Step::Timeout) => Err(CameraError::Timeout {
                    device: "/dev/test".into(),
                    after: Duration::from_millis(1),
                }),
                Some(Step::Vanish) => Err(CameraError::Vanished {
                    device: "/dev/test".into(),
                }),
                // The script is done: stop the source (as its owner would).
                None => {
                    self.stop.raise();
                    Err(CameraError::Timeout {
                        device: "/dev/test".into(),
                        after: Duration::from_millis(1),
                    })
                }
            }
        }
    }

    /// A sink that keeps what it takes, with room for `room` frames in all.
    struct Keep {
        frames: Arc<Mutex<Vec<CapturedFrame>>>,
        room: usize,
    }
    impl FrameSink for Keep {
        fn offer(&mut self, frame: CapturedFrame) -> Offered {
            let mut f = self.frames.lock().unwrap();
            if f.len() >= self.room {
                return Offered::Full;
            }
            f.push(frame);
            Offered::Taken
        }
    }

    struct Run {
        counts: CameraCounts,
        frames: Vec<CapturedFrame>,
        opens: i64,
        waits: Vec<u64>,
    }

    /// Runs a source whose first device plays `first` and whose opener hands out, in turn,
    /// a failure for each `None` and a device playing the script for each `Some`.
    fn run(first: Vec<Step>, later: Vec<Option<Vec<Step>>>, room: usize) -> Run {
        let stop = StopSignal::new();
        let opens = Arc::new(AtomicI64::new(0));
        let waits = Arc::new(ManualClock::new(0));
        let frames = Arc::new(Mutex::new(Vec::new()));
        let mut later: VecDeque<_> = later.into();
        let (o, s) = (Arc::clone(&opens), Arc::clone(&stop));
        let opener: DeviceOpener = Box::new(move || {
            o.fetch_add(1, Ordering::SeqCst);
            match later.pop_front() {
                Some(Some(steps)) => Ok(Box::new(Scripted {
                    steps: steps.into(),
                    stop: Arc::clone(&s),
                }) as Box<dyn FrameDevice>),
                Some(None) => Err(CameraError::Open {
                    device: "/dev/test".into(),
                    error: std::io::ErrorKind::NotFound.into(),
                }),
                None => {
                    s.raise();
                    Err(CameraError::Vanished {
                        device: "/dev/test".into(),
                    })
                }
            }
        });
        let first = Scripted {
            steps: first.into(),
            stop: Arc::clone(&stop),
        };
        let opts = SourceOptions {
            clocks: Arc::new(Fixed),
            waits: waits.clone(),
            backoff_initial: Duration::from_millis(100),
            backoff_max: Duration::from_millis(400),
            stall_timeouts: 3,
            ..SourceOptions::default()
        };
        let sink = Keep {
            frames: Arc::clone(&frames),
            room,
        };
        let h = CameraSource::spawn(Some(Box::new(first)), opener, sink, opts, stop).unwrap();
        // The scripts raise the stop signal when they are done.
        let counts = h.wait();
        let frames = std::mem::take(&mut *frames.lock().unwrap());
        Run {
            counts,
            frames,
            opens: opens.load(Ordering::SeqCst),
            waits: waits.sleeps(),
        }
    }

    #[test]
    fn frames_are_converted_timed_and_sequence_gaps_counted() {
        use Step::*;
        let r = run(
            vec![
                Frame(10, 2_000),
                Frame(11, 3_000),
                Frame(14, 4_000),
                Frame(15, 5_000),
            ],
            vec![],
            100,
        );
        assert_eq!(r.counts.captured, 4);
        assert_eq!(r.counts.delivered, 4);
        // 12 and 13 never arrived.
        assert_eq!(r.counts.dropped_sequence, 2);
        let got: Vec<(u64, u32, i64)> = r
            .frames
            .iter()
            .map(|f| (f.frame.index, f.sequence, f.frame.utc_ns))
            .collect();
        assert_eq!(
            got,
            vec![
                (0, 10, OFFSET + 2_000),
                (1, 11, OFFSET + 3_000),
                (2, 14, OFFSET + 4_000),
                (3, 15, OFFSET + 5_000)
            ]
        );
        let img = r.frames[0].frame.image.as_ref().unwrap();
        assert_eq!((img.cols(), img.rows()), (2, 1));
        assert!(r.frames[0].jpeg.is_none());
    }

    #[test]
    fn a_full_sink_drops_and_counts_without_blocking() {
        use Step::*;
        let r = run(
            vec![
                Frame(0, 1),
                Frame(1, 2),
                Frame(2, 3),
                Frame(3, 4),
                Frame(4, 5),
            ],
            vec![],
            2,
        );
        assert_eq!(r.counts.captured, 5);
        assert_eq!(r.counts.delivered, 2);
        assert_eq!(r.counts.dropped_full, 3);
        assert_eq!(r.counts.dropped_sequence, 0);
    }

    #[test]
    fn a_corrupt_frame_is_counted_and_the_device_goes_on() {
        use Step::*;
        let r = run(vec![Frame(0, 1), Corrupt(1), Frame(2, 3)], vec![], 100);
        assert_eq!(r.counts.decode_errors, 1);
        assert_eq!(r.counts.delivered, 2);
        assert_eq!(r.counts.device_failures, 0);
        assert_eq!(r.opens, 0);
    }

    #[test]
    fn a_vanished_device_is_reopened_with_backoff() {
        use Step::*;
        // The camera vanishes after two frames; two opens fail; the third brings it back,
        // numbering from 0 again (a restarted stream is not a gap).
        let r = run(
            vec![Frame(7, 1_000), Frame(8, 2_000), Vanish],
            vec![None, None, Some(vec![Frame(0, 9_000), Frame(1, 10_000)])],
            100,
        );
        assert_eq!(r.counts.device_failures, 1);
        assert_eq!(r.counts.open_failures, 2);
        assert_eq!(r.counts.reopens, 1);
        assert_eq!(r.counts.delivered, 4);
        assert_eq!(r.counts.dropped_sequence, 0);
        let times: Vec<i64> = r.frames.iter().map(|f| f.frame.utc_ns - OFFSET).collect();
        assert_eq!(times, vec![1_000, 2_000, 9_000, 10_000]);
        // One wait per failed open: 100 ms, then 200 ms, each with jitter in [d/2, d].
        assert_eq!(r.waits.len(), 2, "{:?}", r.waits);
        assert!(
            (50_000_000..=100_000_000).contains(&r.waits[0]),
            "{:?}",
            r.waits
        );
        assert!(
            (100_000_000..=200_000_000).contains(&r.waits[1]),
            "{:?}",
            r.waits
        );
    }

    #[test]
    fn a_device_silent_for_too_long_is_reopened() {
        use Step::*;
        let r = run(
            vec![Frame(0, 1), Timeout, Timeout, Timeout],
            vec![Some(vec![Frame(0, 5)])],
            100,
        );
        // Three in a row, and the one with which the second script ends.
        assert_eq!(r.counts.timeouts, 4);
        assert_eq!(r.counts.device_failures, 1);
        assert_eq!(r.counts.reopens, 1);
        assert_eq!(r.counts.delivered, 2);
    }

    #[test]
    fn a_closed_sink_ends_the_source() {
        struct Gone;
        impl FrameSink for Gone {
            fn offer(&mut self, _: CapturedFrame) -> Offered {
                Offered::Closed
            }
        }
        let stop = StopSignal::new();
        let dev = Scripted {
            steps: VecDeque::from(vec![Step::Frame(0, 1)]),
            stop: Arc::clone(&stop),
        };
        let opener: DeviceOpener = Box::new(|| {
            Err(CameraError::Vanished {
                device: "/dev/test".into(),
            })
        });
        let opts = SourceOptions {
            clocks: Arc::new(Fixed),
            ..SourceOptions::default()
        };
        let h = CameraSource::spawn(Some(Box::new(dev)), opener, Gone, opts, Arc::clone(&stop))
            .unwrap();
        // The thread ends on its own, nobody raised stop (the script's end, which raises it,
        // was never reached).
        let c = h.wait();
        assert_eq!((c.captured, c.delivered), (1, 0));
        assert!(!stop.is_raised());
    }
}
