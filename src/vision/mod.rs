//! The OpenCV boundary: everything tagsight asks of a camera image, as functions over OpenCV
//! `Mat`s and plain data (thesis Sec. 3.4.1-3.4.2; RF-Focus, issue 5).
//!
//! - [`foreground`]: the GMM foreground detector of Sec. 3.4.1 (OpenCV MOG2), its mask cleaned
//!   by morphology and cut into connected regions.
//! - [`edges`]: the edge and orientation maps Edge Boxes takes, computed from image gradients
//!   (the Structured Edge Detection model is not available here).
//! - [`proposals`]: Edge Boxes object proposals (Sec. 3.4.1, [119] in the thesis), naive over a
//!   whole frame or, the fast route, only on the foreground regions at a reduced scale; top-K by
//!   objectness.
//! - [`metrics`]: IoU and proposal recall@K against truth boxes (used by tests, benches and the
//!   `proposal_recall` example; the proposal code never sees the truth).
//! - [`plane`]: pixel -> world on the belt plane (Sec. 3.4.2): undistort, back-project the ray,
//!   intersect it with the plane lifted to the object's height.
//! - [`calibrate`]: Zhang's camera calibration (intrinsics + distortion, Sec. 3.4.2 [116]) and
//!   the belt plane's pose from one checkerboard image (solvePnP), and their files.
//! - [`annotate`]: the `focus` task's identities and trajectories drawn on a session's frames,
//!   written as an annotated MJPG AVI.
//! - [`vo`]: monocular visual odometry for RF-MVO (Sec. 4.2): camera poses up to one scale.
//!
//! OpenCV calls block: call these off the async threads (`shared/docs/STYLE.md`). No function
//! here panics on a bad image (empty, wrong type or size): each returns a [`VisionError`] that
//! says which image and what is wrong.

pub mod annotate;
pub mod calibrate;
pub mod edges;
pub mod foreground;
pub mod metrics;
pub mod orien3d_label;
pub mod plane;
pub mod proposals;
pub mod vo;

use opencv::core::{self, Mat};
use opencv::imgproc;
use opencv::prelude::*;

/// What went wrong in an image operation; every variant names the image (a file, a frame, or
/// the role of the image, such as "frame" or "mask").
#[derive(Debug, thiserror::Error)]
pub enum VisionError {
    /// The image has no pixels.
    #[error("{what}: the image is empty")]
    EmptyImage {
        /// Which image.
        what: String,
    },
    /// The image's element type is not one the operation accepts.
    #[error("{what}: unsupported image type {found} (expected {expected})")]
    ImageType {
        /// Which image.
        what: String,
        /// OpenCV's name of the type found, e.g. `CV_64FC2`.
        found: String,
        /// What is accepted.
        expected: &'static str,
    },
    /// The image's size differs from the one the operation was set up for.
    #[error("{what}: image is {found_w}x{found_h}, expected {expected_w}x{expected_h}")]
    ImageSize {
        /// Which image.
        what: String,
        /// Width found.
        found_w: i32,
        /// Height found.
        found_h: i32,
        /// Width expected.
        expected_w: i32,
        /// Height expected.
        expected_h: i32,
    },
    /// A parameter is out of range.
    #[error("parameter {name} = {value}: {problem}")]
    Parameter {
        /// The parameter's name (as the struct field).
        name: &'static str,
        /// Its value, printed.
        value: String,
        /// What is wrong with it.
        problem: &'static str,
    },
    /// An OpenCV call failed.
    #[error("{what}: OpenCV {op} failed: {source}")]
    OpenCv {
        /// Which image.
        what: String,
        /// Which operation.
        op: &'static str,
        /// OpenCV's error.
        #[source]
        source: opencv::Error,
    },
}

/// Attaches the image and the OpenCV operation to an OpenCV error.
pub(crate) trait CvContext<T> {
    /// Maps an OpenCV error to [`VisionError::OpenCv`] naming `what` and `op`.
    fn cv(self, what: &str, op: &'static str) -> Result<T, VisionError>;
}

impl<T> CvContext<T> for opencv::Result<T> {
    fn cv(self, what: &str, op: &'static str) -> Result<T, VisionError> {
        self.map_err(|source| VisionError::OpenCv {
            what: what.to_string(),
            op,
            source,
        })
    }
}

/// OpenCV's name of an element type (`CV_8UC3`, ...), or its number when OpenCV has none.
fn type_name(typ: i32) -> String {
    core::type_to_string(typ).unwrap_or_else(|_| format!("type {typ}"))
}

/// The image as 8-bit grey: a `CV_8UC1` image as it is, `CV_8UC3` (BGR) and `CV_8UC4` (BGRA)
/// converted.
///
/// # Errors
/// [`VisionError::EmptyImage`], [`VisionError::ImageType`] for any other type.
pub fn to_grey(image: &Mat, what: &str) -> Result<Mat, VisionError> {
    if image.empty() || image.rows() <= 0 || image.cols() <= 0 {
        return Err(VisionError::EmptyImage { what: what.into() });
    }
    let code = match image.typ() {
        core::CV_8UC1 => return image.try_clone().cv(what, "Mat::clone"),
        core::CV_8UC3 => imgproc::COLOR_BGR2GRAY,
        core::CV_8UC4 => imgproc::COLOR_BGRA2GRAY,
        other => {
            return Err(VisionError::ImageType {
                what: what.into(),
                found: type_name(other),
                expected: "CV_8UC1 (grey), CV_8UC3 (BGR) or CV_8UC4 (BGRA)",
            })
        }
    };
    let mut grey = Mat::default();
    imgproc::cvt_color_def(image, &mut grey, code).cv(what, "cvtColor")?;
    Ok(grey)
}

/// Checks that `image` is a non-empty 8-bit image with 1, 3 or 4 channels.
///
/// # Errors
/// As [`to_grey`].
pub fn check_8bit(image: &Mat, what: &str) -> Result<(), VisionError> {
    if image.empty() || image.rows() <= 0 || image.cols() <= 0 {
        return Err(VisionError::EmptyImage { what: what.into() });
    }
    match image.typ() {
        core::CV_8UC1 | core::CV_8UC3 | core::CV_8UC4 => Ok(()),
        other => Err(VisionError::ImageType {
            what: what.into(),
            found: type_name(other),
            expected: "CV_8UC1 (grey), CV_8UC3 (BGR) or CV_8UC4 (BGRA)",
        }),
    }
}

/// A box in pixel coordinates, `[x0, x1) x [y0, y1)` (as `truth.json` writes its boxes:
/// `[x0, y0, x1, y1]`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PixelBox {
    /// Left edge, pixels.
    pub x0: f64,
    /// Top edge, pixels.
    pub y0: f64,
    /// Right edge (exclusive), pixels.
    pub x1: f64,
    /// Bottom edge (exclusive), pixels.
    pub y1: f64,
}

impl PixelBox {
    /// A result's `x, y, w, h` box ([`crate::results::PixelBox`]) as corners. A negative or
    /// non-finite size gives an empty box (IoU 0), never a flipped one.
    pub fn from_result_box(b: &crate::results::PixelBox) -> Self {
        let (x, y) = (f64::from(b.x), f64::from(b.y));
        let (w, h) = (f64::from(b.w).max(0.0), f64::from(b.h).max(0.0));
        if !(x.is_finite() && y.is_finite() && w.is_finite() && h.is_finite()) {
            return Self {
                x0: 0.0,
                y0: 0.0,
                x1: 0.0,
                y1: 0.0,
            };
        }
        Self {
            x0: x,
            y0: y,
            x1: x + w,
            y1: y + h,
        }
    }

    /// From `[x0, y0, x1, y1]`.
    pub fn from_array(b: [f64; 4]) -> Self {
        Self {
            x0: b[0],
            y0: b[1],
            x1: b[2],
            y1: b[3],
        }
    }

    /// From an OpenCV rectangle (`x, y, width, height`).
    pub fn from_rect(r: core::Rect) -> Self {
        Self {
            x0: f64::from(r.x),
            y0: f64::from(r.y),
            x1: f64::from(r.x) + f64::from(r.width),
            y1: f64::from(r.y) + f64::from(r.height),
        }
    }

    /// Width, pixels (0 when inverted).
    pub fn width(&self) -> f64 {
        (self.x1 - self.x0).max(0.0)
    }

    /// Height, pixels (0 when inverted).
    pub fn height(&self) -> f64 {
        (self.y1 - self.y0).max(0.0)
    }

    /// Area, square pixels.
    pub fn area(&self) -> f64 {
        self.width() * self.height()
    }

    /// Centre, pixels: the proposal's centroid that Sec. 3.4.2 maps to the world.
    pub fn centre(&self) -> [f64; 2] {
        [(self.x0 + self.x1) / 2.0, (self.y0 + self.y1) / 2.0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::Scalar;

    #[test]
    fn grey_conversion_rejects_empty_and_float_images() {
        let empty = Mat::default();
        assert!(matches!(
            to_grey(&empty, "frame 3"),
            Err(VisionError::EmptyImage { what }) if what == "frame 3"
        ));
        let float =
            Mat::new_rows_cols_with_default(4, 4, core::CV_64FC2, Scalar::all(0.0)).unwrap();
        let err = to_grey(&float, "frame 4").unwrap_err();
        assert!(err.to_string().contains("CV_64FC2"), "{err}");
        assert!(err.to_string().contains("frame 4"), "{err}");
        let bgr = Mat::new_rows_cols_with_default(4, 5, core::CV_8UC3, Scalar::all(9.0)).unwrap();
        let g = to_grey(&bgr, "bgr").unwrap();
        assert_eq!((g.typ(), g.rows(), g.cols()), (core::CV_8UC1, 4, 5));
        assert_eq!(*g.at_2d::<u8>(1, 1).unwrap(), 9);
    }

    #[test]
    fn pixel_box_from_rect_is_half_open() {
        let b = PixelBox::from_rect(core::Rect::new(10, 20, 30, 40));
        assert_eq!((b.x0, b.y0, b.x1, b.y1), (10.0, 20.0, 40.0, 60.0));
        assert_eq!(b.area(), 1200.0);
        assert_eq!(b.centre(), [25.0, 40.0]);
    }
}
