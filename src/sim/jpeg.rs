//! The simulated camera's MJPG encoder: a BGR 8-bit frame to one baseline JPEG, as a USB
//! webcam's MJPG mode sends it, with libjpeg-turbo's TurboJPEG API (Debian's `libturbojpeg0`,
//! through the `turbojpeg-sys` bindings). No thesis equation: this is the camera's output
//! format.
//!
//! Why not OpenCV's `imencode`: it swaps every frame to RGB in a scalar loop before handing it
//! to libjpeg, which cost a fifth of the encode; TurboJPEG takes BGR as it is (its colour
//! conversion is SIMD) and exposes the fast integer DCT.
//!
//! The settings are a webcam's, not an archive's ([`JpegSettings::WEBCAM`]): quality 85, 4:2:0
//! chroma subsampling (OpenCV's default sampling too; OpenCV's default quality is 95), and the
//! fast integer DCT (libjpeg-turbo: "little or no perceptible difference" from the accurate one
//! at quality 90 and below). The same frame and settings always give the same bytes.

use std::ffi::CStr;
use std::ptr::NonNull;

use turbojpeg_sys as tj;

/// How frames are encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct JpegSettings {
    /// IJG quality, 1..=100.
    pub quality: u8,
    /// The fast integer DCT instead of the accurate one.
    pub fast_dct: bool,
}

impl JpegSettings {
    /// A USB webcam's MJPG: quality 85, 4:2:0, fast DCT.
    pub const WEBCAM: JpegSettings = JpegSettings {
        quality: 85,
        fast_dct: true,
    };
}

/// What went wrong while encoding.
#[derive(Debug, thiserror::Error)]
pub enum JpegError {
    /// The settings or the frame size are out of range.
    #[error("JPEG encoder: {0}")]
    Invalid(String),
    /// A frame of the wrong length.
    #[error("JPEG encoder: frame of {got} bytes, expected {expected} ({width}x{height} BGR)")]
    FrameSize {
        /// Bytes handed in.
        got: usize,
        /// Bytes of a `width` × `height` BGR frame.
        expected: usize,
        /// Frame width, pixels.
        width: u32,
        /// Frame height, pixels.
        height: u32,
    },
    /// TurboJPEG failed (its message).
    #[error("TurboJPEG: {0}")]
    TurboJpeg(String),
}

/// A TurboJPEG compressor for frames of one size, with its output buffer (sized for the worst
/// case once, so encoding allocates nothing). Not shared between threads; one per encoding
/// thread.
pub struct JpegEncoder {
    handle: NonNull<std::ffi::c_void>,
    out: Vec<u8>,
    width: u32,
    height: u32,
    settings: JpegSettings,
}

// SAFETY: a TurboJPEG handle is plain heap state with no thread affinity; `JpegEncoder` owns it
// exclusively and every use goes through `&mut self`, so moving it to another thread is sound.
unsafe impl Send for JpegEncoder {}

impl JpegEncoder {
    /// An encoder for `width` × `height` BGR frames.
    ///
    /// # Errors
    /// [`JpegError::Invalid`] for a zero or oversized frame (each side at most 65,535, JPEG's
    /// limit) or a quality outside 1..=100; [`JpegError::TurboJpeg`] if the library cannot
    /// start a compressor.
    pub fn new(width: u32, height: u32, settings: JpegSettings) -> Result<Self, JpegError> {
        if !(1..=100).contains(&settings.quality) {
            return Err(JpegError::Invalid(format!(
                "quality {} outside 1..=100",
                settings.quality
            )));
        }
        if !(1..=65_535).contains(&width) || !(1..=65_535).contains(&height) {
            return Err(JpegError::Invalid(format!(
                "frame size {width}x{height} outside 1..=65535"
            )));
        }
        // SAFETY: plain C calls without pointer arguments; tjBufSize returns (unsigned long)-1
        // for invalid input, which the conversion below rejects.
        let (handle, bound) = unsafe {
            (
                tj::tjInitCompress(),
                tj::tjBufSize(width as i32, height as i32, tj::TJSAMP_TJSAMP_420 as i32),
            )
        };
        let handle = NonNull::new(handle)
            .ok_or_else(|| JpegError::TurboJpeg("tjInitCompress returned no handle".into()))?;
        // From here on `Drop` destroys the handle, whatever fails.
        let mut encoder = Self {
            handle,
            out: Vec::new(),
            width,
            height,
            settings,
        };
        let bound = usize::try_from(bound)
            .ok()
            .filter(|&b| b > 0 && b < isize::MAX as usize)
            .ok_or_else(|| JpegError::Invalid(format!("no buffer bound for {width}x{height}")))?;
        encoder.out = vec![0; bound];
        Ok(encoder)
    }

    /// Encodes one frame: `bgr` holds `height` rows of `width` × 3 bytes (B, G, R), no
    /// padding. Returns the JPEG, valid until the next call.
    ///
    /// # Errors
    /// [`JpegError::FrameSize`] for a buffer of the wrong length; [`JpegError::TurboJpeg`] if
    /// the library fails.
    pub fn encode(&mut self, bgr: &[u8]) -> Result<&[u8], JpegError> {
        let expected = self.width as usize * self.height as usize * 3;
        if bgr.len() != expected {
            return Err(JpegError::FrameSize {
                got: bgr.len(),
                expected,
                width: self.width,
                height: self.height,
            });
        }
        let mut flags = tj::TJFLAG_NOREALLOC;
        if self.settings.fast_dct {
            flags |= tj::TJFLAG_FASTDCT;
        }
        let mut out_ptr = self.out.as_mut_ptr();
        let mut out_len = self.out.len() as std::ffi::c_ulong;
        // SAFETY: `bgr` holds exactly width × 3 × height bytes (checked above) and TurboJPEG
        // only reads it; `out` is tjBufSize() bytes, the documented worst case, and with
        // TJFLAG_NOREALLOC TurboJPEG writes at most `out_len` bytes into it and never frees or
        // replaces the pointer. The handle is alive (owned by `self`).
        let rc = unsafe {
            tj::tjCompress2(
                self.handle.as_ptr(),
                bgr.as_ptr(),
                self.width as i32,
                0,
                self.height as i32,
                tj::TJPF_TJPF_BGR,
                &mut out_ptr,
                &mut out_len,
                tj::TJSAMP_TJSAMP_420 as i32,
                i32::from(self.settings.quality),
                flags as i32,
            )
        };
        if rc != 0 {
            return Err(JpegError::TurboJpeg(self.last_error()));
        }
        let len = usize::try_from(out_len).unwrap_or(usize::MAX);
        if out_ptr != self.out.as_mut_ptr() || len > self.out.len() {
            return Err(JpegError::TurboJpeg(format!(
                "output of {len} bytes outside the {}-byte buffer",
                self.out.len()
            )));
        }
        Ok(self.out.get(..len).unwrap_or(&[]))
    }

    fn last_error(&self) -> String {
        // SAFETY: tjGetErrorStr2 returns a pointer to a NUL-terminated string inside the
        // handle (or a static one), valid until the next call on the handle; it is copied out
        // at once.
        unsafe {
            let p = tj::tjGetErrorStr2(self.handle.as_ptr());
            if p.is_null() {
                "unknown error".into()
            } else {
                CStr::from_ptr(p).to_string_lossy().into_owned()
            }
        }
    }
}

impl Drop for JpegEncoder {
    fn drop(&mut self) {
        // SAFETY: the handle came from tjInitCompress and is destroyed exactly once.
        unsafe {
            tj::tjDestroy(self.handle.as_ptr());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth BGR gradient with a sharp square: easy to recognise after a round trip.
    fn frame(w: u32, h: u32) -> Vec<u8> {
        let mut f = Vec::with_capacity((w * h * 3) as usize);
        for y in 0..h {
            for x in 0..w {
                let inside = (w / 4..w / 2).contains(&x) && (h / 4..h / 2).contains(&y);
                let (b, g, r) = if inside {
                    (20, 200, 240)
                } else {
                    ((x * 255 / w) as u8, (y * 255 / h) as u8, 90)
                };
                f.extend_from_slice(&[b, g, r]);
            }
        }
        f
    }

    #[test]
    fn encodes_a_decodable_baseline_jpeg_of_the_frame() {
        let (w, h) = (64, 48);
        let src = frame(w, h);
        let mut enc = JpegEncoder::new(w, h, JpegSettings::WEBCAM).unwrap();
        let jpeg = enc.encode(&src).unwrap().to_vec();
        assert_eq!(&jpeg[..2], &[0xFF, 0xD8], "SOI");
        assert_eq!(&jpeg[jpeg.len() - 2..], &[0xFF, 0xD9], "EOI");
        // Decoded by an independent decoder (OpenCV's libjpeg), it is the same picture.
        let buf = opencv::core::Vector::<u8>::from_slice(&jpeg);
        let img = opencv::imgcodecs::imdecode(&buf, opencv::imgcodecs::IMREAD_COLOR).unwrap();
        use opencv::prelude::*;
        assert_eq!((img.cols(), img.rows()), (w as i32, h as i32));
        let back = img.data_bytes().unwrap();
        let mad = back
            .iter()
            .zip(&src)
            .map(|(&a, &b)| f64::from(a.abs_diff(b)))
            .sum::<f64>()
            / src.len() as f64;
        assert!(mad < 4.0, "mean absolute difference {mad}");
        // Channel order kept: the square is orange-yellow (high R, low B), not blue.
        let p = ((h / 3 * w + w / 3) * 3) as usize;
        assert!(back[p + 2] > 200 && back[p] < 60, "{:?}", &back[p..p + 3]);
        // Deterministic.
        assert_eq!(enc.encode(&src).unwrap(), &jpeg[..]);
    }

    #[test]
    fn wrong_sizes_and_settings_are_errors() {
        let mut enc = JpegEncoder::new(16, 8, JpegSettings::WEBCAM).unwrap();
        assert!(matches!(
            enc.encode(&[0; 10]),
            Err(JpegError::FrameSize {
                got: 10,
                expected: 384,
                ..
            })
        ));
        let bad = JpegSettings {
            quality: 0,
            fast_dct: false,
        };
        assert!(matches!(
            JpegEncoder::new(16, 8, bad),
            Err(JpegError::Invalid(_))
        ));
        assert!(matches!(
            JpegEncoder::new(0, 8, JpegSettings::WEBCAM),
            Err(JpegError::Invalid(_))
        ));
    }
}
