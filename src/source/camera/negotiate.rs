//! Format negotiation: does a device offer the pixel format, frame size and frame rate asked
//! for? Pure functions over what the device enumerated (`VIDIOC_ENUM_FMT`,
//! `VIDIOC_ENUM_FRAMESIZES`, `VIDIOC_ENUM_FRAMEINTERVALS`), so the decision and its error text
//! are tested without a camera. No thesis equation.
//!
//! A frame rate matches when it is within [`FPS_TOLERANCE`] of the one asked (UVC cameras
//! report 30 fps as 333333/10000000 s, NTSC-style ones as 1001/30000). A driver may accept a
//! mode and quietly set another (V4L2 drivers adjust rather than refuse): what it set is
//! checked again with [`check_applied`].

use std::fmt;
use std::path::PathBuf;

use super::{CameraMode, CameraSettings, PixelFormat};

/// Relative tolerance on frames per second: 0.5 %.
pub const FPS_TOLERANCE: f64 = 0.005;

/// A frame interval, seconds per frame, as V4L2 gives it (`numerator / denominator`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Interval {
    /// Numerator, seconds.
    pub num: u32,
    /// Denominator.
    pub den: u32,
}

impl Interval {
    /// The interval of `fps` frames per second.
    pub fn of_fps(fps: u32) -> Self {
        Self { num: 1, den: fps }
    }

    /// Frames per second, `None` when either term is zero.
    pub fn fps(self) -> Option<f64> {
        (self.num > 0 && self.den > 0).then(|| f64::from(self.den) / f64::from(self.num))
    }
}

/// Frame sizes a device offers for one pixel format.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SizeOffer {
    /// One size.
    Discrete {
        /// Width, pixels.
        width: u32,
        /// Height, pixels.
        height: u32,
    },
    /// Every size in a range, in steps (V4L2's stepwise and continuous kinds; a step of 0 is
    /// read as 1).
    Stepwise {
        /// Smallest width.
        min_width: u32,
        /// Largest width.
        max_width: u32,
        /// Width step.
        step_width: u32,
        /// Smallest height.
        min_height: u32,
        /// Largest height.
        max_height: u32,
        /// Height step.
        step_height: u32,
    },
}

fn in_steps(v: u32, min: u32, max: u32, step: u32) -> bool {
    (min..=max).contains(&v) && (v - min).is_multiple_of(step.max(1))
}

impl SizeOffer {
    /// Whether `width` x `height` is one of the sizes offered.
    pub fn contains(&self, width: u32, height: u32) -> bool {
        match *self {
            Self::Discrete {
                width: w,
                height: h,
            } => w == width && h == height,
            Self::Stepwise {
                min_width,
                max_width,
                step_width,
                min_height,
                max_height,
                step_height,
            } => {
                in_steps(width, min_width, max_width, step_width)
                    && in_steps(height, min_height, max_height, step_height)
            }
        }
    }
}

impl fmt::Display for SizeOffer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::Discrete { width, height } => write!(f, "{width}x{height}"),
            Self::Stepwise {
                min_width,
                max_width,
                step_width,
                min_height,
                max_height,
                step_height,
            } => write!(
                f,
                "{min_width}x{min_height} to {max_width}x{max_height} in steps of \
                 {step_width}x{step_height}"
            ),
        }
    }
}

/// Frame rates a device offers at one size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RateOffer {
    /// One interval.
    Discrete(Interval),
    /// Every interval from `min` (fastest) to `max` (slowest); the step is not checked.
    Stepwise {
        /// Shortest interval (highest rate).
        min: Interval,
        /// Longest interval (lowest rate).
        max: Interval,
    },
}

fn close_to(fps: f64, asked: u32) -> bool {
    let asked = f64::from(asked);
    (fps - asked).abs() <= asked * FPS_TOLERANCE
}

impl RateOffer {
    /// The interval to ask for `fps` frames per second, when this offer has it.
    pub fn interval_for(&self, fps: u32) -> Option<Interval> {
        match *self {
            Self::Discrete(i) => i.fps().is_some_and(|f| close_to(f, fps)).then_some(i),
            Self::Stepwise { min, max } => {
                let (Some(fast), Some(slow)) = (min.fps(), max.fps()) else {
                    return None;
                };
                let asked = f64::from(fps);
                let slack = asked * FPS_TOLERANCE;
                (asked <= fast + slack && asked >= slow - slack).then(|| Interval::of_fps(fps))
            }
        }
    }
}

impl fmt::Display for RateOffer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::Discrete(i) => f.write_str(&fps_text(i)),
            Self::Stepwise { min, max } => write!(f, "{} to {}", fps_text(max), fps_text(min)),
        }
    }
}

/// Frames per second as text: `30`, `29.97`, or `1/0 s` for a degenerate interval.
pub fn fps_text(i: Interval) -> String {
    match i.fps() {
        Some(f) if (f - f.round()).abs() < 1e-6 => format!("{}", f.round()),
        Some(f) => {
            let s = format!("{f:.3}");
            s.trim_end_matches('0').trim_end_matches('.').to_owned()
        }
        None => format!("{}/{} s", i.num, i.den),
    }
}

/// One size and the rates offered at it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SizeRates {
    /// The size (or range of sizes).
    pub size: SizeOffer,
    /// The rates at that size (for a range: at the size asked for, when it is in the range).
    pub rates: Vec<RateOffer>,
}

/// One pixel format and its sizes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FormatOffer {
    /// The V4L2 four-character code.
    pub fourcc: [u8; 4],
    /// The sizes.
    pub sizes: Vec<SizeRates>,
}

/// Everything a device said it can capture.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct DeviceOffer {
    /// The formats, in the device's order.
    pub formats: Vec<FormatOffer>,
}

/// A four-character code as text: the letters when printable, else hex.
pub fn fourcc_text(code: [u8; 4]) -> String {
    if code.iter().all(|b| b.is_ascii_graphic() || *b == b' ') {
        code.iter().map(|&b| char::from(b)).collect::<String>()
    } else {
        format!("0x{:08x}", u32::from_le_bytes(code))
    }
}

impl fmt::Display for DeviceOffer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.formats.is_empty() {
            return f.write_str("no capture formats");
        }
        for (i, fo) in self.formats.iter().enumerate() {
            if i > 0 {
                f.write_str("; ")?;
            }
            write!(f, "{}", fourcc_text(fo.fourcc))?;
            if fo.sizes.is_empty() {
                f.write_str(" (no sizes listed)")?;
            }
            for (j, s) in fo.sizes.iter().enumerate() {
                f.write_str(if j == 0 { " " } else { ", " })?;
                write!(f, "{}", s.size)?;
                if !s.rates.is_empty() {
                    let rates: Vec<String> = s.rates.iter().map(ToString::to_string).collect();
                    write!(f, " at {} fps", rates.join("/"))?;
                }
            }
        }
        Ok(())
    }
}

/// Why a device cannot capture what was asked.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Mismatch {
    /// The pixel format is not offered.
    NoFormat,
    /// The format is offered, but not at this size.
    NoSize,
    /// The format and size are offered, but not at this rate.
    NoRate,
    /// The driver accepted the request but set another mode.
    Adjusted {
        /// What it set, as text.
        got: String,
    },
}

/// The device cannot capture the mode asked for: what was asked, why not, and everything the
/// device offers.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("camera {}: cannot capture {}: {}; the device offers: {offer}",
        device.display(), asked.describe(), why_text(asked, why))]
pub struct NegotiationError {
    /// The device node.
    pub device: PathBuf,
    /// What was asked.
    pub asked: CameraSettings,
    /// Why it cannot be had.
    pub why: Mismatch,
    /// What the device offers.
    pub offer: DeviceOffer,
}

fn why_text(asked: &CameraSettings, why: &Mismatch) -> String {
    match why {
        Mismatch::NoFormat => format!("no {} format", asked.pixel_format),
        Mismatch::NoSize => format!(
            "{} is not offered at {}x{}",
            asked.pixel_format, asked.width, asked.height
        ),
        Mismatch::NoRate => format!(
            "{} {}x{} is not offered at {} fps",
            asked.pixel_format, asked.width, asked.height, asked.fps
        ),
        Mismatch::Adjusted { got } => format!("the driver set {got} instead"),
    }
}

/// The interval to request for `asked` from a device offering `offer`. A size listed without
/// rates (a driver that does not enumerate them) is taken to allow any; the rate the driver
/// then sets is checked by [`check_applied`].
///
/// # Errors
/// The first [`Mismatch`] met: the format, then the size, then the rate.
pub fn negotiate(asked: &CameraSettings, offer: &DeviceOffer) -> Result<Interval, Mismatch> {
    let fourcc = asked.pixel_format.fourcc();
    let formats: Vec<&FormatOffer> = offer
        .formats
        .iter()
        .filter(|f| f.fourcc == fourcc)
        .collect();
    if formats.is_empty() {
        return Err(Mismatch::NoFormat);
    }
    let sizes: Vec<&SizeRates> = formats
        .iter()
        .flat_map(|f| f.sizes.iter())
        .filter(|s| s.size.contains(asked.width, asked.height))
        .collect();
    if sizes.is_empty() {
        return Err(Mismatch::NoSize);
    }
    if sizes.iter().all(|s| s.rates.is_empty()) {
        // The driver lists no rates (it does not implement VIDIOC_ENUM_FRAMEINTERVALS): ask
        // for the rate, and let what it sets decide ([`check_applied`]).
        return Ok(Interval::of_fps(asked.fps));
    }
    sizes
        .iter()
        .flat_map(|s| s.rates.iter())
        .find_map(|r| r.interval_for(asked.fps))
        .ok_or(Mismatch::NoRate)
}

/// Checks what the driver set (`VIDIOC_S_FMT` / `VIDIOC_S_PARM` as read back) against what was
/// asked; returns the mode in force.
///
/// # Errors
/// [`Mismatch::Adjusted`] naming what the driver set when the format, the size or the rate
/// (beyond [`FPS_TOLERANCE`]) differ.
pub fn check_applied(
    asked: &CameraSettings,
    fourcc: [u8; 4],
    width: u32,
    height: u32,
    bytes_per_line: u32,
    interval: Interval,
) -> Result<CameraMode, Mismatch> {
    let got = || Mismatch::Adjusted {
        got: format!(
            "{} {width}x{height} at {} fps",
            fourcc_text(fourcc),
            fps_text(interval)
        ),
    };
    let format = PixelFormat::from_fourcc(fourcc).ok_or_else(got)?;
    let rate_ok = interval.fps().is_some_and(|f| close_to(f, asked.fps));
    if format != asked.pixel_format || width != asked.width || height != asked.height || !rate_ok {
        return Err(got());
    }
    Ok(CameraMode {
        pixel_format: format,
        width,
        height,
        bytes_per_line,
        interval,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn asked(pixel_format: PixelFormat, width: u32, height: u32, fps: u32) -> CameraSettings {
        CameraSettings {
            device: "/dev/video0".into(),
            pixel_format,
            width,
            height,
            fps,
        }
    }

    fn discrete(width: u32, height: u32, rates: &[(u32, u32)]) -> SizeRates {
        SizeRates {
            size: SizeOffer::Discrete { width, height },
            rates: rates
                .iter()
                .map(|&(num, den)| RateOffer::Discrete(Interval { num, den }))
                .collect(),
        }
    }

    /// A typical UVC webcam: MJPG up to 1080p, YUYV only small and slow at the top.
    fn webcam() -> DeviceOffer {
        DeviceOffer {
            formats: vec![
                FormatOffer {
                    fourcc: *b"MJPG",
                    sizes: vec![
                        discrete(1920, 1080, &[(333_333, 10_000_000), (1, 15)]),
                        discrete(640, 480, &[(1, 30)]),
                    ],
                },
                FormatOffer {
                    fourcc: *b"YUYV",
                    sizes: vec![
                        discrete(640, 480, &[(1, 30)]),
                        discrete(1920, 1080, &[(1, 5)]),
                    ],
                },
            ],
        }
    }

    #[test]
    fn an_offered_mode_negotiates_to_the_devices_own_interval() {
        // UVC writes 30 fps as 333333/10000000 s: that interval is the one to ask for.
        let i = negotiate(&asked(PixelFormat::Mjpg, 1920, 1080, 30), &webcam()).unwrap();
        assert_eq!(
            i,
            Interval {
                num: 333_333,
                den: 10_000_000
            }
        );
        let i = negotiate(&asked(PixelFormat::Yuyv, 640, 480, 30), &webcam()).unwrap();
        assert_eq!(i, Interval { num: 1, den: 30 });
    }

    #[test]
    fn each_mismatch_is_found_in_order_format_size_rate() {
        let cam = webcam();
        let no_format = DeviceOffer {
            formats: vec![cam.formats[0].clone()],
        };
        assert_eq!(
            negotiate(&asked(PixelFormat::Yuyv, 640, 480, 30), &no_format),
            Err(Mismatch::NoFormat)
        );
        assert_eq!(
            negotiate(&asked(PixelFormat::Mjpg, 1280, 720, 30), &cam),
            Err(Mismatch::NoSize)
        );
        assert_eq!(
            negotiate(&asked(PixelFormat::Yuyv, 1920, 1080, 30), &cam),
            Err(Mismatch::NoRate)
        );
        // 29 fps is 3.3 % from 30: outside the 0.5 % tolerance.
        assert_eq!(
            negotiate(&asked(PixelFormat::Mjpg, 640, 480, 29), &cam),
            Err(Mismatch::NoRate)
        );
    }

    #[test]
    fn a_size_listed_without_rates_asks_for_the_rate_as_it_is() {
        let offer = DeviceOffer {
            formats: vec![FormatOffer {
                fourcc: *b"YUYV",
                sizes: vec![discrete(640, 480, &[])],
            }],
        };
        assert_eq!(
            negotiate(&asked(PixelFormat::Yuyv, 640, 480, 25), &offer),
            Ok(Interval { num: 1, den: 25 })
        );
        assert_eq!(offer.to_string(), "YUYV 640x480");
    }

    #[test]
    fn stepwise_sizes_and_rates_are_ranges() {
        let offer = DeviceOffer {
            formats: vec![FormatOffer {
                fourcc: *b"YUYV",
                sizes: vec![SizeRates {
                    size: SizeOffer::Stepwise {
                        min_width: 160,
                        max_width: 1280,
                        step_width: 16,
                        min_height: 120,
                        max_height: 720,
                        step_height: 8,
                    },
                    rates: vec![RateOffer::Stepwise {
                        min: Interval { num: 1, den: 60 },
                        max: Interval { num: 1, den: 5 },
                    }],
                }],
            }],
        };
        let ok = negotiate(&asked(PixelFormat::Yuyv, 640, 480, 25), &offer).unwrap();
        assert_eq!(ok, Interval { num: 1, den: 25 });
        // 650 - 160 is not a multiple of 16.
        assert_eq!(
            negotiate(&asked(PixelFormat::Yuyv, 650, 480, 25), &offer),
            Err(Mismatch::NoSize)
        );
        assert_eq!(
            negotiate(&asked(PixelFormat::Yuyv, 640, 480, 120), &offer),
            Err(Mismatch::NoRate)
        );
        assert_eq!(
            negotiate(&asked(PixelFormat::Yuyv, 640, 480, 2), &offer),
            Err(Mismatch::NoRate)
        );
    }

    #[test]
    fn the_error_says_what_was_asked_why_not_and_what_is_offered() {
        let a = asked(PixelFormat::Yuyv, 1920, 1080, 30);
        let why = negotiate(&a, &webcam()).unwrap_err();
        let e = NegotiationError {
            device: "/dev/video2".into(),
            asked: a,
            why,
            offer: webcam(),
        };
        assert_eq!(
            e.to_string(),
            "camera /dev/video2: cannot capture YUYV 1920x1080 at 30 fps: YUYV 1920x1080 is \
             not offered at 30 fps; the device offers: MJPG 1920x1080 at 30/15 fps, 640x480 at \
             30 fps; YUYV 640x480 at 30 fps, 1920x1080 at 5 fps"
        );
        let nothing = NegotiationError {
            device: "/dev/video2".into(),
            asked: asked(PixelFormat::Mjpg, 640, 480, 30),
            why: Mismatch::NoFormat,
            offer: DeviceOffer::default(),
        };
        assert_eq!(
            nothing.to_string(),
            "camera /dev/video2: cannot capture MJPG 640x480 at 30 fps: no MJPG format; the \
             device offers: no capture formats"
        );
    }

    #[test]
    fn a_mode_the_driver_adjusted_is_refused_naming_what_it_set() {
        let a = asked(PixelFormat::Mjpg, 1920, 1080, 30);
        let ok = check_applied(
            &a,
            *b"MJPG",
            1920,
            1080,
            0,
            Interval {
                num: 1001,
                den: 30_000,
            },
        );
        // 29.97 fps is within 0.5 % of 30.
        assert_eq!(ok.unwrap().fps(), Some(30_000.0 / 1001.0));
        assert_eq!(
            check_applied(&a, *b"MJPG", 1280, 720, 0, Interval { num: 1, den: 30 }),
            Err(Mismatch::Adjusted {
                got: "MJPG 1280x720 at 30 fps".into()
            })
        );
        assert_eq!(
            check_applied(&a, *b"MJPG", 1920, 1080, 0, Interval { num: 1, den: 15 }),
            Err(Mismatch::Adjusted {
                got: "MJPG 1920x1080 at 15 fps".into()
            })
        );
        assert_eq!(
            check_applied(
                &a,
                [0x10, 0, 0, 0],
                1920,
                1080,
                0,
                Interval { num: 1, den: 30 }
            ),
            Err(Mismatch::Adjusted {
                got: "0x00000010 1920x1080 at 30 fps".into()
            })
        );
    }

    #[test]
    fn fps_text_is_short() {
        assert_eq!(fps_text(Interval { num: 1, den: 30 }), "30");
        assert_eq!(
            fps_text(Interval {
                num: 333_333,
                den: 10_000_000
            }),
            "30"
        );
        assert_eq!(
            fps_text(Interval {
                num: 1001,
                den: 30_000
            }),
            "29.97"
        );
        assert_eq!(fps_text(Interval { num: 0, den: 30 }), "0/30 s");
    }
}
