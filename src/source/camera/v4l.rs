//! The real [`FrameDevice`]: a V4L2 capture device through the `v4l` crate, MMAP streaming.
//! No thesis equation.
//!
//! Opening checks that the node is a video capture device with streaming I/O
//! (`VIDIOC_QUERYCAP`), enumerates what it offers (formats, sizes, rates), negotiates
//! ([`super::negotiate`]), sets the format and rate (`VIDIOC_S_FMT`, `VIDIOC_S_PARM`) and checks
//! what the driver set, then maps [`BUFFERS`] buffers. Each [`FrameDevice::next`] re-queues the
//! previous buffer, waits (poll) up to the timeout for the next and copies out its `bytesused`
//! bytes, sequence number and timestamp. The timestamp is the buffer's when the driver marks it
//! `V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC` (uvcvideo does), else `CLOCK_MONOTONIC` read at dequeue.
//!
//! The `v4l` crate converts a few driver values with `expect` (an unknown colorspace, a
//! non-UTF-8 card name) and panics when a stream fails to stop for any reason but ENODEV; every
//! call into it here runs under `catch_unwind`, so such a driver gives
//! [`CameraError::Driver`] instead of taking the process down.
//!
//! **Never run on a real camera**: these machines have none (and no v4l2loopback module). It
//! compiles, and its error paths that need no camera (a missing node, a node that is not a
//! V4L2 device) are tested; the streaming path is written from the V4L2 specification and the
//! crate's own examples.

use std::os::unix::ffi::OsStrExt;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use v4l::buffer::{Flags as BufFlags, Type};
use v4l::capability::Flags as CapFlags;
use v4l::frameinterval::FrameIntervalEnum;
use v4l::framesize::FrameSizeEnum;
use v4l::io::mmap::Stream as MmapStream;
use v4l::io::traits::CaptureStream;
use v4l::video::capture::Parameters;
use v4l::video::Capture;
use v4l::{Device, Format, FourCC, Fraction};

use super::clock::Clocks;
use super::negotiate::{
    self, DeviceOffer, FormatOffer, Interval, NegotiationError, RateOffer, SizeOffer, SizeRates,
};
use super::source::DeviceOpener;
use super::{CameraError, CameraMode, CameraSettings, FrameDevice, PixelFormat, RawFrame};

/// Buffers mapped for streaming.
pub const BUFFERS: u32 = 4;
/// How long [`FrameDevice::next`] waits for a frame before [`CameraError::Timeout`].
pub const DEFAULT_TIMEOUT: Duration = Duration::from_millis(500);

/// An open V4L2 capture device, streaming.
pub struct V4lDevice {
    path: PathBuf,
    mode: CameraMode,
    timeout: Duration,
    clocks: Arc<dyn Clocks>,
    // Dropped before `device` (in `Drop`): buffers are released before the node is closed.
    stream: Option<MmapStream<'static>>,
    device: Option<Device>,
    warned_clock: bool,
}

fn panic_text(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>()
        .map(|s| (*s).to_owned())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic".into())
}

/// Runs a call into the `v4l` crate, turning its panics into [`CameraError::Driver`].
fn guarded<T>(device: &Path, op: &'static str, f: impl FnOnce() -> T) -> Result<T, CameraError> {
    catch_unwind(AssertUnwindSafe(f)).map_err(|p| CameraError::Driver {
        device: device.to_owned(),
        op,
        what: panic_text(p.as_ref()),
    })
}

impl V4lDevice {
    /// Opens `settings.device` and sets it to the mode asked for (module docs); `next` waits
    /// up to `timeout` for a frame; `clocks` reads `CLOCK_MONOTONIC` for drivers whose buffers
    /// carry no monotonic timestamp.
    ///
    /// # Errors
    /// [`CameraError::Open`] (missing node, permission), [`CameraError::NotCapture`],
    /// [`CameraError::Negotiation`] naming what was asked and what the device offers,
    /// [`CameraError::Io`] for a failing ioctl or mapping, [`CameraError::Driver`].
    pub fn open(
        settings: &CameraSettings,
        timeout: Duration,
        clocks: Arc<dyn Clocks>,
    ) -> Result<Self, CameraError> {
        guarded(&settings.device, "open", || open(settings, timeout, clocks))?
    }

    /// An opener for [`super::CameraSource`]: opens `settings` anew at each call.
    pub fn opener(
        settings: CameraSettings,
        timeout: Duration,
        clocks: Arc<dyn Clocks>,
    ) -> DeviceOpener {
        Box::new(move || {
            Self::open(&settings, timeout, Arc::clone(&clocks))
                .map(|d| Box::new(d) as Box<dyn FrameDevice>)
        })
    }

    fn io(&self, op: &'static str) -> impl FnOnce(std::io::Error) -> CameraError + '_ {
        move |error| classify(&self.path, op, error, self.timeout)
    }
}

/// A device error by what it means for the device: a timeout, the device gone, or another
/// failure.
fn classify(
    device: &Path,
    op: &'static str,
    error: std::io::Error,
    timeout: Duration,
) -> CameraError {
    if error.kind() == std::io::ErrorKind::TimedOut {
        return CameraError::Timeout {
            device: device.to_owned(),
            after: timeout,
        };
    }
    if error.raw_os_error() == Some(rustix::io::Errno::NODEV.raw_os_error()) {
        return CameraError::Vanished {
            device: device.to_owned(),
        };
    }
    CameraError::Io {
        device: device.to_owned(),
        op,
        error,
    }
}

fn open(
    settings: &CameraSettings,
    timeout: Duration,
    clocks: Arc<dyn Clocks>,
) -> Result<V4lDevice, CameraError> {
    let path = settings.device.clone();
    if path.as_os_str().as_bytes().contains(&0) {
        // The crate would panic making a C string of it.
        return Err(CameraError::Open {
            device: path,
            error: std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "the path holds a NUL byte",
            ),
        });
    }
    let device = Device::with_path(&path).map_err(|error| CameraError::Open {
        device: path.clone(),
        error,
    })?;
    let not_capture = |why: String| CameraError::NotCapture {
        device: path.clone(),
        why,
    };
    let caps = device
        .query_caps()
        .map_err(|e| not_capture(format!("VIDIOC_QUERYCAP failed ({e}): not a V4L2 device")))?;
    if !caps.capabilities.contains(CapFlags::VIDEO_CAPTURE) {
        return Err(not_capture(format!(
            "{} ({}) has no single-planar video capture",
            caps.card, caps.driver
        )));
    }
    if !caps.capabilities.contains(CapFlags::STREAMING) {
        return Err(not_capture(format!(
            "{} ({}) has no streaming I/O",
            caps.card, caps.driver
        )));
    }
    let offer = enumerate(&device, settings);
    let negotiation = |why| {
        CameraError::Negotiation(Box::new(NegotiationError {
            device: path.clone(),
            asked: settings.clone(),
            why,
            offer: offer.clone(),
        }))
    };
    let interval = negotiate::negotiate(settings, &offer).map_err(negotiation)?;
    let io = |op| {
        let path = path.clone();
        move |error| classify(&path, op, error, timeout)
    };
    let fourcc = FourCC::new(&settings.pixel_format.fourcc());
    let set = device
        .set_format(&Format::new(settings.width, settings.height, fourcc))
        .map_err(io("VIDIOC_S_FMT"))?;
    let params = device
        .set_params(&Parameters::new(Fraction::new(interval.num, interval.den)))
        .map_err(io("VIDIOC_S_PARM"))?;
    let bytes_per_line = match settings.pixel_format {
        PixelFormat::Yuyv => set.stride,
        PixelFormat::Mjpg => 0,
    };
    let mode = negotiate::check_applied(
        settings,
        set.fourcc.repr,
        set.width,
        set.height,
        bytes_per_line,
        Interval {
            num: params.interval.numerator,
            den: params.interval.denominator,
        },
    )
    .map_err(negotiation)?;
    let mut stream = MmapStream::with_buffers(&device, Type::VideoCapture, BUFFERS)
        .map_err(io("VIDIOC_REQBUFS (mapping buffers)"))?;
    stream.set_timeout(timeout.min(Duration::from_secs(3600)));
    tracing::info!(device = %path.display(), card = %caps.card, %mode, "camera open");
    Ok(V4lDevice {
        path,
        mode,
        timeout,
        clocks,
        stream: Some(stream),
        device: Some(device),
        warned_clock: false,
    })
}

/// What the device offers: every format, its sizes, and the rates at each discrete size (at
/// the size asked for, for a range of sizes). An enumeration the driver does not implement
/// lists nothing.
fn enumerate(device: &Device, asked: &CameraSettings) -> DeviceOffer {
    let rates_at = |fourcc: FourCC, w: u32, h: u32| -> Vec<RateOffer> {
        device
            .enum_frameintervals(fourcc, w, h)
            .unwrap_or_default()
            .into_iter()
            .map(|fi| match fi.interval {
                FrameIntervalEnum::Discrete(f) => RateOffer::Discrete(Interval {
                    num: f.numerator,
                    den: f.denominator,
                }),
                FrameIntervalEnum::Stepwise(s) => RateOffer::Stepwise {
                    min: Interval {
                        num: s.min.numerator,
                        den: s.min.denominator,
                    },
                    max: Interval {
                        num: s.max.numerator,
                        den: s.max.denominator,
                    },
                },
            })
            .collect()
    };
    let formats = device.enum_formats().unwrap_or_default();
    DeviceOffer {
        formats: formats
            .into_iter()
            .map(|desc| {
                let fourcc = desc.fourcc;
                let sizes = device
                    .enum_framesizes(fourcc)
                    .unwrap_or_default()
                    .into_iter()
                    .map(|fs| match fs.size {
                        FrameSizeEnum::Discrete(d) => SizeRates {
                            size: SizeOffer::Discrete {
                                width: d.width,
                                height: d.height,
                            },
                            rates: rates_at(fourcc, d.width, d.height),
                        },
                        FrameSizeEnum::Stepwise(s) => {
                            let size = SizeOffer::Stepwise {
                                min_width: s.min_width,
                                max_width: s.max_width,
                                step_width: s.step_width,
                                min_height: s.min_height,
                                max_height: s.max_height,
                                step_height: s.step_height,
                            };
                            let rates = if size.contains(asked.width, asked.height) {
                                rates_at(fourcc, asked.width, asked.height)
                            } else {
                                Vec::new()
                            };
                            SizeRates { size, rates }
                        }
                    })
                    .collect();
                FormatOffer {
                    fourcc: fourcc.repr,
                    sizes,
                }
            })
            .collect(),
    }
}

impl FrameDevice for V4lDevice {
    fn mode(&self) -> CameraMode {
        self.mode
    }

    fn next(&mut self) -> Result<RawFrame, CameraError> {
        let Some(stream) = self.stream.as_mut() else {
            return Err(CameraError::Vanished {
                device: self.path.clone(),
            });
        };
        let got = guarded(&self.path, "VIDIOC_DQBUF", || {
            CaptureStream::next(stream).map(|(buf, meta)| {
                let used = usize::try_from(meta.bytesused).unwrap_or(usize::MAX);
                (buf.get(..used).map(<[u8]>::to_vec), buf.len(), *meta)
            })
        })?;
        let (bytes, len, meta) = got.map_err(self.io("VIDIOC_DQBUF"))?;
        let bad = |why: String| CameraError::BadBuffer {
            device: self.path.clone(),
            sequence: meta.sequence,
            why,
        };
        if meta.flags.contains(BufFlags::ERROR) {
            return Err(bad(
                "the driver flagged the buffer as corrupt (V4L2_BUF_FLAG_ERROR)".into(),
            ));
        }
        let bytes = bytes.ok_or_else(|| {
            bad(format!(
                "bytesused {} is larger than the buffer ({len} bytes)",
                meta.bytesused
            ))
        })?;
        if bytes.is_empty() {
            return Err(bad("the buffer is empty (bytesused 0)".into()));
        }
        let ts_type = meta.flags.bits() & BufFlags::TIMESTAMP_MASK.bits();
        // time_t is i64 on 64-bit Linux and i32 on some 32-bit targets.
        #[allow(clippy::useless_conversion)]
        let stamped = i64::from(meta.timestamp.sec)
            .checked_mul(1_000_000_000)
            .and_then(|ns| ns.checked_add(i64::from(meta.timestamp.usec).checked_mul(1000)?));
        let monotonic_ns = match stamped {
            Some(ns) if ts_type == BufFlags::TIMESTAMP_MONOTONIC.bits() && ns > 0 => ns,
            _ => {
                if !self.warned_clock {
                    self.warned_clock = true;
                    tracing::warn!(
                        device = %self.path.display(),
                        "the driver's buffers carry no monotonic timestamp; timing frames at \
                         dequeue instead (later by the driver's latency)"
                    );
                }
                self.clocks.monotonic_ns()
            }
        };
        Ok(RawFrame {
            bytes,
            format: self.mode.pixel_format,
            width: self.mode.width,
            height: self.mode.height,
            bytes_per_line: self.mode.bytes_per_line,
            sequence: meta.sequence,
            monotonic_ns,
        })
    }
}

impl Drop for V4lDevice {
    fn drop(&mut self) {
        let stream = self.stream.take();
        let device = self.device.take();
        // The crate panics when STREAMOFF or a buffer release fails for another reason than
        // ENODEV: a device being closed must not take the process down with it.
        let closed = guarded(&self.path, "close", move || {
            drop(stream);
            drop(device);
        });
        if let Err(e) = closed {
            tracing::warn!(error = %e, "closing the camera");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::source::camera::SystemClocks;

    fn settings(device: &Path) -> CameraSettings {
        CameraSettings {
            device: device.to_owned(),
            pixel_format: PixelFormat::Mjpg,
            width: 640,
            height: 480,
            fps: 30,
        }
    }

    fn open(device: &Path) -> Result<V4lDevice, CameraError> {
        V4lDevice::open(&settings(device), DEFAULT_TIMEOUT, Arc::new(SystemClocks))
    }

    #[test]
    fn a_missing_device_node_is_an_open_error_naming_it() {
        let e = open(Path::new("/dev/video-does-not-exist-42"))
            .err()
            .unwrap();
        assert!(
            matches!(&e, CameraError::Open { error, .. } if error.kind() == std::io::ErrorKind::NotFound),
            "{e:?}"
        );
        let text = e.to_string();
        assert!(
            text.starts_with("camera /dev/video-does-not-exist-42: cannot open: "),
            "{text}"
        );
    }

    #[test]
    fn a_node_that_is_not_v4l2_is_refused_as_such() {
        // A regular file and a character device that are not video devices: QUERYCAP fails.
        let file = tempfile::NamedTempFile::new().unwrap();
        for path in [file.path(), Path::new("/dev/null")] {
            let e = open(path).err().unwrap();
            assert!(
                matches!(e, CameraError::NotCapture { .. }),
                "{path:?}: {e:?}"
            );
            assert!(e.to_string().contains("not a V4L2 device"), "{e}");
        }
    }
}
