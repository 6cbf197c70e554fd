//! A camera buffer to BGR pixels (8 bits per channel, as every other frame in tagsight): YUYV
//! through OpenCV's `cvtColor(COLOR_YUV2BGR_YUYV)` (ITU-R BT.601, limited range), MJPG through
//! `imdecode`. No thesis equation.
//!
//! The bytes come from a device: untrusted. Lengths are checked before any `Mat` is made over
//! them, and a JPEG must start with SOI (`FF D8`) and end with EOI (`FF D9`, zero padding
//! after it allowed) before it is decoded: libjpeg decodes a truncated JPEG (a USB transfer
//! cut short, the common webcam fault) into a picture grey below the cut and calls it a
//! warning, so the end marker is what tells a whole frame from a cut one. A frame that fails
//! any check is a [`ConvertError`], never a panic.
//!
//! UVC webcams leave the Huffman tables out of their MJPG frames (the JPEG standard's Annex K
//! tables are implied); libjpeg-turbo, under both `imdecode` and FFmpeg's decoder, supplies
//! them, so such frames decode here and replay as they are (tested below).

use opencv::core::{Mat, Vec2b, CV_8UC3};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};

use super::{PixelFormat, RawFrame};

/// Largest frame side accepted, pixels (as the session's video writer).
pub const MAX_SIDE: u32 = crate::sim::video::MAX_FRAME_SIDE;

/// Why a frame's bytes are not an image.
#[derive(Debug, thiserror::Error)]
pub enum ConvertError {
    /// The frame's declared size cannot be an image of this format.
    #[error("{format} frame size {width}x{height} is not usable: {why}")]
    Size {
        /// The format.
        format: PixelFormat,
        /// Declared width.
        width: u32,
        /// Declared height.
        height: u32,
        /// Why.
        why: &'static str,
    },
    /// The buffer is shorter than the frame it should hold.
    #[error("{format} {width}x{height}: {len} bytes, expected at least {expected}")]
    Length {
        /// The format.
        format: PixelFormat,
        /// Declared width.
        width: u32,
        /// Declared height.
        height: u32,
        /// Bytes in the buffer.
        len: usize,
        /// Bytes needed.
        expected: usize,
    },
    /// The bytes are not a complete JPEG.
    #[error("MJPG frame of {len} bytes is not a complete JPEG: {why}")]
    NotJpeg {
        /// Bytes in the buffer.
        len: usize,
        /// What is missing.
        why: &'static str,
    },
    /// libjpeg could not decode the JPEG.
    #[error("MJPG frame of {len} bytes does not decode (corrupt JPEG)")]
    Undecodable {
        /// Bytes in the JPEG.
        len: usize,
    },
    /// The JPEG decodes to another size than the device declared.
    #[error(
        "MJPG frame decodes to {got_width}x{got_height}, the device declared {width}x{height}"
    )]
    DecodedSize {
        /// Declared width.
        width: u32,
        /// Declared height.
        height: u32,
        /// Decoded width.
        got_width: i32,
        /// Decoded height.
        got_height: i32,
    },
    /// An OpenCV call failed.
    #[error("OpenCV {op}: {source}")]
    OpenCv {
        /// Which call.
        op: &'static str,
        /// OpenCV's error.
        #[source]
        source: opencv::Error,
    },
}

fn cv(op: &'static str) -> impl FnOnce(opencv::Error) -> ConvertError {
    move |source| ConvertError::OpenCv { op, source }
}

fn check_size(format: PixelFormat, width: u32, height: u32) -> Result<(i32, i32), ConvertError> {
    let err = |why| ConvertError::Size {
        format,
        width,
        height,
        why,
    };
    if !(1..=MAX_SIDE).contains(&width) || !(1..=MAX_SIDE).contains(&height) {
        return Err(err("each side must be 1 to 8192 pixels"));
    }
    if format == PixelFormat::Yuyv && !width.is_multiple_of(2) {
        return Err(err("YUYV needs an even width (pixels come in pairs)"));
    }
    // Both are at most 8192: they fit an i32.
    Ok((width as i32, height as i32))
}

/// The JPEG in an MJPG buffer: from its SOI marker to its EOI marker, zero padding after EOI
/// removed.
///
/// # Errors
/// [`ConvertError::NotJpeg`] when the buffer does not start with SOI or does not end with EOI.
pub fn jpeg_payload(bytes: &[u8]) -> Result<&[u8], ConvertError> {
    let not = |why| ConvertError::NotJpeg {
        len: bytes.len(),
        why,
    };
    if !bytes.starts_with(&[0xFF, 0xD8]) {
        return Err(not("it does not start with the SOI marker FF D8"));
    }
    let end = bytes.iter().rposition(|&b| b != 0).map_or(0, |i| i + 1);
    let payload = bytes.get(..end).unwrap_or_default();
    if payload.len() < 4 || !payload.ends_with(&[0xFF, 0xD9]) {
        return Err(not(
            "it does not end with the EOI marker FF D9 (cut short?)",
        ));
    }
    Ok(payload)
}

/// Decodes an MJPG frame declared `width` x `height` to BGR.
///
/// # Errors
/// [`ConvertError::NotJpeg`] (see [`jpeg_payload`]), [`ConvertError::Undecodable`],
/// [`ConvertError::DecodedSize`] when it decodes to another size, [`ConvertError::Size`].
pub fn mjpg_to_bgr(bytes: &[u8], width: u32, height: u32) -> Result<Mat, ConvertError> {
    let (w, h) = check_size(PixelFormat::Mjpg, width, height)?;
    let jpeg = jpeg_payload(bytes)?;
    let buf = Mat::from_slice(jpeg).map_err(cv("Mat::from_slice"))?;
    let img = imgcodecs::imdecode(&buf, imgcodecs::IMREAD_COLOR).map_err(cv("imdecode"))?;
    if img.empty() || img.typ() != CV_8UC3 {
        return Err(ConvertError::Undecodable { len: jpeg.len() });
    }
    if img.cols() != w || img.rows() != h {
        return Err(ConvertError::DecodedSize {
            width,
            height,
            got_width: img.cols(),
            got_height: img.rows(),
        });
    }
    Ok(img)
}

/// Converts a YUYV frame (`Y0 U Y1 V` per pixel pair, rows `bytes_per_line` apart, 0 meaning
/// packed) to BGR.
///
/// # Errors
/// [`ConvertError::Size`] for an odd width or an out-of-range size, [`ConvertError::Length`]
/// when the buffer is too short for the declared size and row pitch.
pub fn yuyv_to_bgr(
    bytes: &[u8],
    width: u32,
    height: u32,
    bytes_per_line: u32,
) -> Result<Mat, ConvertError> {
    let (w, h) = check_size(PixelFormat::Yuyv, width, height)?;
    // At most 8192 * 2 and 8192 rows: no overflow in usize.
    let row = width as usize * 2;
    let rows = height as usize;
    let pitch = if bytes_per_line == 0 {
        row
    } else {
        bytes_per_line as usize
    };
    let short = |expected| ConvertError::Length {
        format: PixelFormat::Yuyv,
        width,
        height,
        len: bytes.len(),
        expected,
    };
    if pitch < row {
        return Err(short(row * rows));
    }
    // The last row needs no padding after it.
    let needed = pitch * (rows - 1) + row;
    if bytes.len() < needed {
        return Err(short(needed));
    }
    let packed: std::borrow::Cow<'_, [u8]> = if pitch == row {
        bytes.get(..row * rows).unwrap_or_default().into()
    } else {
        bytes
            .chunks(pitch)
            .take(rows)
            .flat_map(|r| r.get(..row).unwrap_or_default())
            .copied()
            .collect::<Vec<u8>>()
            .into()
    };
    let src = Mat::new_rows_cols_with_bytes::<Vec2b>(h, w, &packed)
        .map_err(cv("Mat::new_rows_cols_with_bytes"))?;
    let mut bgr = Mat::default();
    imgproc::cvt_color_def(&src, &mut bgr, imgproc::COLOR_YUV2BGR_YUYV)
        .map_err(cv("cvtColor(COLOR_YUV2BGR_YUYV)"))?;
    Ok(bgr)
}

/// Converts a raw frame to BGR according to its format.
///
/// # Errors
/// Those of [`mjpg_to_bgr`] and [`yuyv_to_bgr`].
pub fn to_bgr(raw: &RawFrame) -> Result<Mat, ConvertError> {
    match raw.format {
        PixelFormat::Mjpg => mjpg_to_bgr(&raw.bytes, raw.width, raw.height),
        PixelFormat::Yuyv => yuyv_to_bgr(&raw.bytes, raw.width, raw.height, raw.bytes_per_line),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{Scalar, Vec3b, Vector};

    fn px(m: &Mat, x: i32, y: i32) -> [i32; 3] {
        let p = m.at_2d::<Vec3b>(y, x).unwrap();
        [i32::from(p[0]), i32::from(p[1]), i32::from(p[2])]
    }

    fn near(got: [i32; 3], want: [i32; 3], tol: i32) -> bool {
        got.iter().zip(want).all(|(g, w)| (g - w).abs() <= tol)
    }

    /// BT.601 limited range, by hand (the coefficients of the standard, not OpenCV's
    /// fixed-point ones):
    ///   R = 1.164 (Y - 16) + 1.596 (V - 128)
    ///   G = 1.164 (Y - 16) - 0.813 (V - 128) - 0.391 (U - 128)
    ///   B = 1.164 (Y - 16) + 2.018 (U - 128)
    /// Pair Y0 = 81, U = 90, Y1 = 145, V = 240 (BT.601 red is Y 81, U 90, V 240):
    ///   pixel 0: R = 75.66 + 178.75 = 254.4; G = 75.66 - 91.06 + 14.86 = -0.5 -> 0;
    ///            B = 75.66 - 76.68 = -1.0 -> 0.                          BGR (0, 0, 254)
    ///   pixel 1 (same U, V): 1.164 * 129 = 150.16; R = 328.9 -> 255; G = 73.96; B = 73.48.
    ///                                                                    BGR (73, 74, 255)
    /// Pair Y0 = 126, U = V = 128, Y1 = 235: grey 1.164 * 110 = 128.0, white 1.164 * 219 = 254.9.
    #[test]
    fn yuyv_pairs_convert_as_bt601_by_hand() {
        let bytes = [81, 90, 145, 240, 126, 128, 235, 128];
        let bgr = yuyv_to_bgr(&bytes, 4, 1, 0).unwrap();
        assert_eq!((bgr.cols(), bgr.rows(), bgr.typ()), (4, 1, CV_8UC3));
        let want = [[0, 0, 254], [73, 74, 255], [128, 128, 128], [255, 255, 255]];
        for (x, w) in want.into_iter().enumerate() {
            let got = px(&bgr, x as i32, 0);
            assert!(near(got, w, 1), "pixel {x}: {got:?}, by hand {w:?}");
        }
    }

    #[test]
    fn yuyv_rows_with_padding_are_read_at_their_pitch() {
        // Two rows of one grey pair (Y 126) and one white pair (Y 235), 4 bytes of padding
        // (0xEE, which would show as a colour if read as pixels) after each row.
        let grey = [126, 128, 126, 128];
        let white = [235, 128, 235, 128];
        let mut bytes = Vec::new();
        bytes.extend_from_slice(&grey);
        bytes.extend_from_slice(&[0xEE; 4]);
        bytes.extend_from_slice(&white);
        let bgr = yuyv_to_bgr(&bytes, 2, 2, 8).unwrap();
        assert!(near(px(&bgr, 1, 0), [128, 128, 128], 1));
        assert!(near(px(&bgr, 0, 1), [255, 255, 255], 1));
    }

    #[test]
    fn a_short_or_odd_yuyv_frame_is_an_error_not_a_panic() {
        assert!(matches!(
            yuyv_to_bgr(&[0; 15], 4, 2, 0),
            Err(ConvertError::Length { expected: 16, .. })
        ));
        assert!(matches!(
            yuyv_to_bgr(&[0; 32], 4, 2, 6),
            Err(ConvertError::Length { .. })
        ));
        assert!(matches!(
            yuyv_to_bgr(&[0; 30], 3, 2, 0),
            Err(ConvertError::Size { .. })
        ));
        assert!(matches!(
            yuyv_to_bgr(&[], 0, 0, 0),
            Err(ConvertError::Size { .. })
        ));
        assert!(matches!(
            yuyv_to_bgr(&[0; 8], 9000, 1, 0),
            Err(ConvertError::Size { .. })
        ));
    }

    /// 32 x 32, four 16 x 16 quadrants of known colours (each quadrant one JPEG MCU in 4:2:0,
    /// so chroma subsampling does not mix them).
    const QUADRANTS: [[i32; 3]; 4] = [[0, 0, 255], [0, 255, 0], [255, 0, 0], [40, 200, 230]];

    fn quadrants() -> Mat {
        let mut m = Mat::new_rows_cols_with_default(32, 32, CV_8UC3, Scalar::all(0.0)).unwrap();
        for (q, c) in QUADRANTS.iter().enumerate() {
            let (x0, y0) = ((q % 2) as i32 * 16, (q / 2) as i32 * 16);
            for y in y0..y0 + 16 {
                for x in x0..x0 + 16 {
                    *m.at_2d_mut::<Vec3b>(y, x).unwrap() =
                        Vec3b::from([c[0] as u8, c[1] as u8, c[2] as u8]);
                }
            }
        }
        m
    }

    fn encode(m: &Mat) -> Vec<u8> {
        let mut out = Vector::<u8>::new();
        let params = Vector::<i32>::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, 95]);
        imgcodecs::imencode(".jpg", m, &mut out, &params).unwrap();
        out.to_vec()
    }

    fn check_quadrants(m: &Mat) {
        for (q, c) in QUADRANTS.iter().enumerate() {
            let (x0, y0) = ((q % 2) as i32 * 16, (q / 2) as i32 * 16);
            for (x, y) in [(x0 + 2, y0 + 2), (x0 + 8, y0 + 8), (x0 + 13, y0 + 13)] {
                let got = px(m, x, y);
                assert!(
                    near(got, *c, 8),
                    "quadrant {q} ({x}, {y}): {got:?} vs {c:?}"
                );
            }
        }
    }

    #[test]
    fn an_mjpg_frame_decodes_to_the_colours_encoded() {
        let jpeg = encode(&quadrants());
        let bgr = mjpg_to_bgr(&jpeg, 32, 32).unwrap();
        check_quadrants(&bgr);
        // Zero padding after EOI (some drivers' bytesused covers the whole buffer) is fine.
        let mut padded = jpeg.clone();
        padded.extend_from_slice(&[0; 100]);
        check_quadrants(&mjpg_to_bgr(&padded, 32, 32).unwrap());
        assert_eq!(jpeg_payload(&padded).unwrap(), &jpeg[..]);
    }

    /// The JPEG without its DHT segments (marker FF C4), as UVC webcams send MJPG.
    fn without_huffman_tables(jpeg: &[u8]) -> Vec<u8> {
        let mut out = jpeg[..2].to_vec();
        let mut at = 2;
        while at + 4 <= jpeg.len() && jpeg[at] == 0xFF {
            let marker = jpeg[at + 1];
            let len = usize::from(u16::from_be_bytes([jpeg[at + 2], jpeg[at + 3]]));
            if marker == 0xDA {
                break; // start of scan: the rest is entropy-coded data and EOI
            }
            if marker != 0xC4 {
                out.extend_from_slice(&jpeg[at..at + 2 + len]);
            }
            at += 2 + len;
        }
        out.extend_from_slice(&jpeg[at..]);
        out
    }

    #[test]
    fn a_webcam_mjpg_frame_without_huffman_tables_decodes() {
        let jpeg = encode(&quadrants());
        let bare = without_huffman_tables(&jpeg);
        assert!(bare.len() < jpeg.len(), "the encoder wrote DHT segments");
        assert!(!bare.windows(2).any(|w| w == [0xFF, 0xC4]));
        let full = mjpg_to_bgr(&jpeg, 32, 32).unwrap();
        let implied = mjpg_to_bgr(&bare, 32, 32).unwrap();
        // libjpeg's defaults are the Annex K tables the encoder used: the same pixels.
        let mut diff = Mat::default();
        opencv::core::absdiff(&full, &implied, &mut diff).unwrap();
        let sum = opencv::core::sum_elems(&diff).unwrap();
        assert_eq!((sum[0], sum[1], sum[2]), (0.0, 0.0, 0.0));
    }

    #[test]
    fn a_corrupt_mjpg_frame_is_a_typed_error_not_a_panic() {
        let jpeg = encode(&quadrants());
        // Cut short (a lost USB transfer): no EOI.
        let cut = &jpeg[..jpeg.len() / 2];
        assert!(matches!(
            mjpg_to_bgr(cut, 32, 32),
            Err(ConvertError::NotJpeg { .. })
        ));
        // Not a JPEG at all; empty.
        assert!(matches!(
            mjpg_to_bgr(&[0x12; 64], 32, 32),
            Err(ConvertError::NotJpeg { .. })
        ));
        assert!(matches!(
            mjpg_to_bgr(&[], 32, 32),
            Err(ConvertError::NotJpeg { .. })
        ));
        // SOI, garbage, EOI: libjpeg gives up.
        let mut garbage = vec![0xFF, 0xD8];
        garbage.extend(std::iter::repeat_n(0x5A, 200));
        garbage.extend_from_slice(&[0xFF, 0xD9]);
        assert!(matches!(
            mjpg_to_bgr(&garbage, 32, 32),
            Err(ConvertError::Undecodable { .. })
        ));
        // A whole JPEG of another size than declared.
        assert!(matches!(
            mjpg_to_bgr(&jpeg, 64, 32),
            Err(ConvertError::DecodedSize {
                got_width: 32,
                got_height: 32,
                ..
            })
        ));
    }
}
