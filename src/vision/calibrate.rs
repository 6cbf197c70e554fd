//! Camera and belt-plane calibration (thesis Sec. 3.4.2, Zhang's method [116]), and the files
//! they write.
//!
//! - [`CameraCalibrator`]: checkerboard views in, intrinsics and distortion out. Each view:
//!   `findChessboardCorners` (adaptive threshold, normalised image) on the grey image, corners
//!   refined by `cornerSubPix`; views where the board is not found are listed, not fatal. Then
//!   `calibrateCamera` (Zhang's closed form + Levenberg-Marquardt over k1, k2, p1, p2, k3, or
//!   with k3 fixed at 0) gives K, the distortion, the RMS reprojection error over all corners
//!   and one per view.
//! - [`calibrate_belt`]: one image of a checkerboard lying on the belt (thesis: "we place a
//!   checkerboard in the same plane as RFID-tagged objects"), the intrinsics, and `solvePnP`
//!   (IPPE, the planar solver, refined by Levenberg-Marquardt) give the plane's pose: the
//!   board frame has its origin at the first detected inner corner, x along the board's
//!   rows of corners, y along its columns, z = x × y, all in metres; with it,
//!   [`super::plane`] maps pixels to the belt. The file also lists every corner's position in
//!   the camera frame (what the antenna calibration of Eq. 3.36 measures distances from).
//!
//! A board is named by its **inner corners**, `COLSxROWS` (OpenCV's pattern size: a board of
//! 10 x 7 squares has 9 x 6 inner corners), and the side of one square. The thesis uses an
//! asymmetric board (an even number of squares one way, odd the other), so that the board's
//! orientation, and with it the plane frame, is unambiguous.
//!
//! ## Files (TOML, written with serde)
//!
//! Camera (`tagsight calibrate camera --out FILE`):
//! ```toml
//! format = "tagsight-camera-calibration"
//! version = 1
//! example = true                 # optional: an example made from a simulated session
//! rms_reprojection_px = 0.21     # calibrateCamera's RMS over every corner of every view
//! fix_k3 = false
//! rejected = ["img_07.png"]      # views where the board was not found
//! [intrinsics]                   # plane::CameraIntrinsics
//! width = 640
//! height = 480
//! fx = 800.1
//! fy = 799.8
//! cx = 320.4
//! cy = 239.7
//! distortion = [-0.05, 0.01, 0.0, 0.0, 0.0]   # k1, k2, p1, p2, k3
//! [board]
//! cols = 9                       # inner corners per row
//! rows = 6                       # inner corners per column
//! square_m = 0.025
//! [[views]]
//! name = "img_01.png"
//! rms_px = 0.19
//! tilt_deg = 24.5                # board normal vs optical axis; all small = focal length unknown
//! ```
//!
//! Belt (`tagsight calibrate belt --out FILE`): `format = "tagsight-belt-calibration"`,
//! `version`, `example` (optional, as the camera file's), `image`, `reprojection_rms_px`, `camera_in_plane_m` (the optical centre in the
//! board frame, metres), `[intrinsics]` (a copy, so this one file suffices for pixel -> world),
//! `[board]`, `[plane]` (`rotation` = R as three rows, board -> camera, and `translation_m` =
//! t, with X_c = R X_p + t), `rvec` (R as a Rodrigues vector) and `[[corners]]` (`index`,
//! `pixel`, `camera_m`).

use std::path::{Path, PathBuf};

use nalgebra::{Rotation3, Vector3};
use opencv::core::{self, Mat, Point2f, Point3f, Size, TermCriteria, Vector as CvVector};
use opencv::prelude::*;
use opencv::{calib3d, imgcodecs, imgproc};

use super::plane::{CameraIntrinsics, PlanePose};
use super::{to_grey, VisionError};

/// Layout version of the calibration files this code writes.
pub const CALIBRATION_FORMAT_VERSION: u32 = 1;
/// Oldest layout version this code reads.
pub const MIN_SUPPORTED_CALIBRATION_FORMAT: u32 = 1;
const _: () = assert!(MIN_SUPPORTED_CALIBRATION_FORMAT <= CALIBRATION_FORMAT_VERSION);

/// `format` of a camera calibration file.
pub const CAMERA_FORMAT: &str = "tagsight-camera-calibration";
/// `format` of a belt calibration file.
pub const BELT_FORMAT: &str = "tagsight-belt-calibration";

/// Largest image file read, bytes.
pub const MAX_IMAGE_FILE_BYTES: u64 = 64 << 20;
/// Largest calibration file read, bytes.
pub const MAX_CALIBRATION_FILE_BYTES: u64 = 4 << 20;
/// Fewest views with a board found that calibrateCamera is asked to use (Zhang's method
/// needs at least 3 views of a plane for all five intrinsics; more give better estimates).
pub const MIN_VIEWS: usize = 3;

/// Why a calibration failed; every variant names the file or image.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// A file or directory could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Read {
        /// The file or directory.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A file could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A file is too large to be what it claims.
    #[error("{}: {size} bytes is larger than the limit of {limit} bytes", path.display())]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Its size.
        size: u64,
        /// The limit.
        limit: u64,
    },
    /// An image file does not decode.
    #[error("{}: not an image OpenCV can decode", path.display())]
    Decode {
        /// The file.
        path: PathBuf,
    },
    /// An image is unusable (empty, wrong type).
    #[error(transparent)]
    Image(#[from] VisionError),
    /// The board description is wrong.
    #[error("board: {0}")]
    Board(String),
    /// The board was not found where it must be.
    #[error("{image}: no {cols}x{rows} checkerboard (inner corners) found")]
    NoBoard {
        /// The image.
        image: String,
        /// Inner corners per row.
        cols: u32,
        /// Inner corners per column.
        rows: u32,
    },
    /// Too few views had the board in them.
    #[error(
        "the board was found in {found} view(s) ({rejected} without it); calibration needs at \
         least {needed}"
    )]
    TooFewViews {
        /// Views with the board.
        found: usize,
        /// At least this many are needed.
        needed: usize,
        /// Views without it.
        rejected: usize,
    },
    /// An image's size differs from the others' or from the intrinsics'.
    #[error("{image}: image is {found_w}x{found_h}, expected {expected_w}x{expected_h}")]
    ImageSize {
        /// The image.
        image: String,
        /// Width found.
        found_w: i32,
        /// Height found.
        found_h: i32,
        /// Width expected.
        expected_w: u32,
        /// Height expected.
        expected_h: u32,
    },
    /// The solver returned something unusable (the views do not constrain the camera).
    #[error("{what}: {problem}")]
    Degenerate {
        /// Which calibration.
        what: String,
        /// What came out wrong.
        problem: String,
    },
    /// An OpenCV call failed.
    #[error("{what}: OpenCV {op} failed: {source}")]
    OpenCv {
        /// Which image or calibration.
        what: String,
        /// Which operation.
        op: &'static str,
        /// OpenCV's error.
        #[source]
        source: opencv::Error,
    },
    /// A calibration file does not parse or does not fit the layout.
    #[error("{}: {problem}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong (with TOML's line and column when it has them).
        problem: String,
    },
}

trait Cv<T> {
    fn cv(self, what: &str, op: &'static str) -> Result<T, CalibrationError>;
}

impl<T> Cv<T> for opencv::Result<T> {
    fn cv(self, what: &str, op: &'static str) -> Result<T, CalibrationError> {
        self.map_err(|source| CalibrationError::OpenCv {
            what: what.to_string(),
            op,
            source,
        })
    }
}

/// A checkerboard: inner corners and square size.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Board {
    /// Inner corners per row.
    pub cols: u32,
    /// Inner corners per column.
    pub rows: u32,
    /// Side of one square, metres.
    pub square_m: f64,
}

impl Board {
    /// From `COLSxROWS` (inner corners) and the square side in millimetres, as the command
    /// line gives them.
    ///
    /// # Errors
    /// [`CalibrationError::Board`] saying what is wrong.
    pub fn parse(spec: &str, square_mm: f64) -> Result<Self, CalibrationError> {
        let bad = |m: String| CalibrationError::Board(m);
        let (c, r) = spec
            .split_once(['x', 'X'])
            .ok_or_else(|| bad(format!("{spec:?} is not COLSxROWS, e.g. 9x6")))?;
        let num = |s: &str| {
            s.trim()
                .parse::<u32>()
                .map_err(|_| bad(format!("{spec:?}: {s:?} is not a whole number")))
        };
        let board = Self {
            cols: num(c)?,
            rows: num(r)?,
            square_m: square_mm / 1000.0,
        };
        board.validate()?;
        Ok(board)
    }

    /// Checks the fields.
    ///
    /// # Errors
    /// [`CalibrationError::Board`].
    pub fn validate(&self) -> Result<(), CalibrationError> {
        if !(2..=100).contains(&self.cols) || !(2..=100).contains(&self.rows) {
            return Err(CalibrationError::Board(format!(
                "{}x{} inner corners: each side must be 2..=100",
                self.cols, self.rows
            )));
        }
        if !(self.square_m.is_finite() && self.square_m > 0.0 && self.square_m < 10.0) {
            return Err(CalibrationError::Board(format!(
                "square side {} m must be positive and under 10 m",
                self.square_m
            )));
        }
        Ok(())
    }

    /// OpenCV's pattern size.
    fn pattern(&self) -> Size {
        Size::new(self.cols as i32, self.rows as i32)
    }

    /// The inner corners in the board frame, OpenCV's detection order (row by row), metres.
    pub fn object_points(&self) -> Vec<[f64; 3]> {
        (0..self.rows)
            .flat_map(|j| (0..self.cols).map(move |i| (i, j)))
            .map(|(i, j)| {
                [
                    f64::from(i) * self.square_m,
                    f64::from(j) * self.square_m,
                    0.0,
                ]
            })
            .collect()
    }

    fn object_points_cv(&self) -> CvVector<Point3f> {
        self.object_points()
            .iter()
            .map(|p| Point3f::new(p[0] as f32, p[1] as f32, p[2] as f32))
            .collect()
    }
}

/// Finds the board's inner corners in an 8-bit image, refined to sub-pixel accuracy;
/// `Ok(None)` when the board is not in it. `what` names the image in errors.
///
/// # Errors
/// [`CalibrationError::Image`] for an unusable image, [`CalibrationError::OpenCv`].
pub fn find_corners(
    image: &Mat,
    board: &Board,
    what: &str,
) -> Result<Option<Vec<[f64; 2]>>, CalibrationError> {
    board.validate()?;
    let grey = to_grey(image, what)?;
    let mut corners = CvVector::<Point2f>::new();
    let found = calib3d::find_chessboard_corners(
        &grey,
        board.pattern(),
        &mut corners,
        calib3d::CALIB_CB_ADAPTIVE_THRESH | calib3d::CALIB_CB_NORMALIZE_IMAGE,
    )
    .cv(what, "findChessboardCorners")?;
    if !found || corners.len() != (board.cols * board.rows) as usize {
        return Ok(None);
    }
    // The refinement window: 5x5 half-size, or less when squares are small in the image
    // (the window must stay within one square's corner neighbourhood).
    let spacing = corners
        .iter()
        .zip(corners.iter().skip(1))
        .map(|(a, b)| ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt())
        .fold(f32::INFINITY, f32::min);
    let half = ((spacing / 3.0).floor() as i32).clamp(2, 5);
    let criteria = TermCriteria::new(core::TermCriteria_EPS + core::TermCriteria_COUNT, 50, 1e-4)
        .cv(what, "TermCriteria")?;
    imgproc::corner_sub_pix(
        &grey,
        &mut corners,
        Size::new(half, half),
        Size::new(-1, -1),
        criteria,
    )
    .cv(what, "cornerSubPix")?;
    Ok(Some(
        corners
            .iter()
            .map(|p| [f64::from(p.x), f64::from(p.y)])
            .collect(),
    ))
}

/// Reads an image file (at most [`MAX_IMAGE_FILE_BYTES`]) as OpenCV decodes it (BGR).
///
/// # Errors
/// [`CalibrationError::Read`], [`CalibrationError::TooLarge`], [`CalibrationError::Decode`].
pub fn read_image(path: &Path) -> Result<Mat, CalibrationError> {
    let bytes = read_capped(path, MAX_IMAGE_FILE_BYTES)?;
    let buf = CvVector::<u8>::from_slice(&bytes);
    let img = imgcodecs::imdecode(&buf, imgcodecs::IMREAD_COLOR).map_err(|_| {
        CalibrationError::Decode {
            path: path.to_path_buf(),
        }
    })?;
    if img.empty() {
        return Err(CalibrationError::Decode {
            path: path.to_path_buf(),
        });
    }
    Ok(img)
}

fn read_capped(path: &Path, limit: u64) -> Result<Vec<u8>, CalibrationError> {
    let read = |source| CalibrationError::Read {
        path: path.to_path_buf(),
        source,
    };
    crate::bounded_read::read_capped(path, limit)
        .map_err(read)?
        .map_err(|t| CalibrationError::TooLarge {
            path: path.to_path_buf(),
            size: t.size,
            limit,
        })
}

/// The reprojection error of one view.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewReport {
    /// The view's name (file name, or `frame N`).
    pub name: String,
    /// RMS distance between detected and reprojected corners, pixels.
    pub rms_px: f64,
    /// Angle between the board's normal and the optical axis in this view, degrees. Zhang's
    /// method needs views at different tilts: boards all seen nearly face-on leave the focal
    /// length undetermined (a low RMS then proves nothing).
    pub tilt_deg: f64,
}

/// Below this largest view tilt, degrees, [`CameraCalibration::weak_geometry`] is true.
pub const MIN_USEFUL_TILT_DEG: f64 = 15.0;

/// The result of [`CameraCalibrator::calibrate`]: the camera calibration file.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraCalibration {
    /// Always [`CAMERA_FORMAT`].
    pub format: String,
    /// [`CALIBRATION_FORMAT_VERSION`] when written.
    pub version: u32,
    /// `true` in an example calibration made from a simulated session (`tagsight calibrate
    /// all`), to be replaced with one's own; absent (false) in a real one. See `example()`.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub example: bool,
    /// RMS reprojection error over every corner of every used view, pixels.
    pub rms_reprojection_px: f64,
    /// Whether k3 was held at 0.
    pub fix_k3: bool,
    /// Views where the board was not found.
    pub rejected: Vec<String>,
    /// The result.
    pub intrinsics: CameraIntrinsics,
    /// The board used.
    pub board: Board,
    /// Every used view and its error.
    pub views: Vec<ViewReport>,
}

/// Collects checkerboard views, then runs Zhang's calibration over them.
#[derive(Debug)]
pub struct CameraCalibrator {
    board: Board,
    size: Option<(i32, i32)>,
    names: Vec<String>,
    corners: Vec<Vec<[f64; 2]>>,
    rejected: Vec<String>,
}

impl CameraCalibrator {
    /// A calibrator for `board`.
    ///
    /// # Errors
    /// [`CalibrationError::Board`].
    pub fn new(board: Board) -> Result<Self, CalibrationError> {
        board.validate()?;
        Ok(Self {
            board,
            size: None,
            names: Vec::new(),
            corners: Vec::new(),
            rejected: Vec::new(),
        })
    }

    /// Views with the board found so far.
    pub fn views(&self) -> usize {
        self.corners.len()
    }

    /// Views without it so far.
    pub fn rejected(&self) -> &[String] {
        &self.rejected
    }

    /// Adds one view: `Ok(true)` when the board was found in it, `Ok(false)` when not (the
    /// view is listed as rejected).
    ///
    /// # Errors
    /// [`CalibrationError::Image`] for an unusable image, [`CalibrationError::ImageSize`] when
    /// it differs in size from the first view, [`CalibrationError::OpenCv`].
    pub fn add_view(&mut self, name: &str, image: &Mat) -> Result<bool, CalibrationError> {
        super::check_8bit(image, name)?;
        let (w, h) = (image.cols(), image.rows());
        if let Some((ew, eh)) = self.size {
            if (ew, eh) != (w, h) {
                return Err(CalibrationError::ImageSize {
                    image: name.into(),
                    found_w: w,
                    found_h: h,
                    expected_w: ew as u32,
                    expected_h: eh as u32,
                });
            }
        }
        self.size = Some((w, h));
        match find_corners(image, &self.board, name)? {
            Some(c) => {
                self.names.push(name.into());
                self.corners.push(c);
                Ok(true)
            }
            None => {
                self.rejected.push(name.into());
                Ok(false)
            }
        }
    }

    /// Zhang's calibration over the views with the board (module documentation); `fix_k3`
    /// holds k3 at 0 (advisable with few views or a mild lens).
    ///
    /// # Errors
    /// [`CalibrationError::TooFewViews`] below [`MIN_VIEWS`], [`CalibrationError::Degenerate`]
    /// when the result is not a usable camera, [`CalibrationError::OpenCv`].
    pub fn calibrate(&self, fix_k3: bool) -> Result<CameraCalibration, CalibrationError> {
        let what = "calibrateCamera";
        let (w, h) = match self.size {
            Some(s) if self.corners.len() >= MIN_VIEWS => s,
            _ => {
                return Err(CalibrationError::TooFewViews {
                    found: self.corners.len(),
                    needed: MIN_VIEWS,
                    rejected: self.rejected.len(),
                })
            }
        };
        let obj = self.board.object_points_cv();
        let object_points: CvVector<CvVector<Point3f>> =
            self.corners.iter().map(|_| obj.clone()).collect();
        let image_points: CvVector<CvVector<Point2f>> = self
            .corners
            .iter()
            .map(|c| {
                c.iter()
                    .map(|p| Point2f::new(p[0] as f32, p[1] as f32))
                    .collect()
            })
            .collect();
        let mut k = Mat::eye(3, 3, core::CV_64F)
            .cv(what, "Mat::eye")?
            .to_mat()
            .cv(what, "Mat::eye")?;
        let mut d = Mat::zeros(1, 5, core::CV_64F)
            .cv(what, "Mat::zeros")?
            .to_mat()
            .cv(what, "Mat::zeros")?;
        let (mut rvecs, mut tvecs) = (CvVector::<Mat>::new(), CvVector::<Mat>::new());
        let (mut sd_i, mut sd_e, mut per_view) = (Mat::default(), Mat::default(), Mat::default());
        let criteria = TermCriteria::new(
            core::TermCriteria_COUNT + core::TermCriteria_EPS,
            200,
            f64::EPSILON,
        )
        .cv(what, "TermCriteria")?;
        let flags = if fix_k3 { calib3d::CALIB_FIX_K3 } else { 0 };
        let rms = calib3d::calibrate_camera_extended(
            &object_points,
            &image_points,
            Size::new(w, h),
            &mut k,
            &mut d,
            &mut rvecs,
            &mut tvecs,
            &mut sd_i,
            &mut sd_e,
            &mut per_view,
            flags,
            criteria,
        )
        .cv(what, "calibrateCamera")?;
        let kv = |r, c| k.at_2d::<f64>(r, c).copied().cv(what, "Mat::at");
        let dist: Vec<f64> = (0..5)
            .map(|i| d.at::<f64>(i).copied().unwrap_or(0.0))
            .collect();
        let intrinsics = CameraIntrinsics {
            width: w as u32,
            height: h as u32,
            fx: kv(0, 0)?,
            fy: kv(1, 1)?,
            cx: kv(0, 2)?,
            cy: kv(1, 2)?,
            distortion: [dist[0], dist[1], dist[2], dist[3], dist[4]],
        };
        intrinsics
            .validate()
            .map_err(|e| CalibrationError::Degenerate {
                what: what.into(),
                problem: e.to_string(),
            })?;
        if !rms.is_finite() {
            return Err(CalibrationError::Degenerate {
                what: what.into(),
                problem: format!("RMS reprojection error {rms}"),
            });
        }
        let tilt = |i: usize| -> f64 {
            let Ok(r) = rvecs.get(i) else {
                return f64::NAN;
            };
            let v: Vec<f64> = (0..3)
                .map(|j| r.at::<f64>(j).copied().unwrap_or(f64::NAN))
                .collect();
            let rot = Rotation3::from_scaled_axis(Vector3::new(v[0], v[1], v[2]));
            (rot * Vector3::z()).z.abs().min(1.0).acos().to_degrees()
        };
        let views = self
            .names
            .iter()
            .enumerate()
            .map(|(i, name)| ViewReport {
                name: name.clone(),
                rms_px: per_view.at::<f64>(i as i32).copied().unwrap_or(f64::NAN),
                tilt_deg: tilt(i),
            })
            .collect();
        Ok(CameraCalibration {
            format: CAMERA_FORMAT.into(),
            version: CALIBRATION_FORMAT_VERSION,
            example: false,
            rms_reprojection_px: rms,
            fix_k3,
            rejected: self.rejected.clone(),
            intrinsics,
            board: self.board,
            views,
        })
    }
}

/// One board corner of a belt calibration.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BeltCorner {
    /// Index in detection order (row by row).
    pub index: u32,
    /// Where it was detected, pixels.
    pub pixel: [f64; 2],
    /// Where it is in the camera frame, metres (R X_p + t).
    pub camera_m: [f64; 3],
}

/// The belt calibration file: the plane's pose and everything needed for pixel -> world.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BeltCalibration {
    /// Always [`BELT_FORMAT`].
    pub format: String,
    /// [`CALIBRATION_FORMAT_VERSION`] when written.
    pub version: u32,
    /// `true` in an example calibration made from a simulated session (`tagsight calibrate
    /// all`), to be replaced with one's own; absent (false) in a real one. See `example()`.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub example: bool,
    /// The image the board was found in.
    pub image: String,
    /// RMS distance between detected and reprojected corners, pixels.
    pub reprojection_rms_px: f64,
    /// The camera's optical centre in the board frame, metres.
    pub camera_in_plane_m: [f64; 3],
    /// R as a Rodrigues vector (OpenCV's rvec).
    pub rvec: [f64; 3],
    /// The camera (a copy of the intrinsics used).
    pub intrinsics: CameraIntrinsics,
    /// The board.
    pub board: Board,
    /// The plane's pose: board frame -> camera frame.
    pub plane: PlanePose,
    /// Every inner corner.
    pub corners: Vec<BeltCorner>,
}

/// The belt plane from one image of a checkerboard lying on it (module documentation).
/// `name` names the image in errors and in the result.
///
/// # Errors
/// [`CalibrationError::Image`], [`CalibrationError::ImageSize`] when the image is not the size
/// the intrinsics hold for, [`CalibrationError::NoBoard`], [`CalibrationError::Degenerate`],
/// [`CalibrationError::OpenCv`].
pub fn calibrate_belt(
    image: &Mat,
    name: &str,
    intrinsics: &CameraIntrinsics,
    board: &Board,
) -> Result<BeltCalibration, CalibrationError> {
    super::check_8bit(image, name)?;
    intrinsics
        .validate()
        .map_err(|e| CalibrationError::Degenerate {
            what: "intrinsics".into(),
            problem: e.to_string(),
        })?;
    if (image.cols(), image.rows()) != (intrinsics.width as i32, intrinsics.height as i32) {
        return Err(CalibrationError::ImageSize {
            image: name.into(),
            found_w: image.cols(),
            found_h: image.rows(),
            expected_w: intrinsics.width,
            expected_h: intrinsics.height,
        });
    }
    let corners = find_corners(image, board, name)?.ok_or(CalibrationError::NoBoard {
        image: name.into(),
        cols: board.cols,
        rows: board.rows,
    })?;
    let obj = board.object_points_cv();
    let img: CvVector<Point2f> = corners
        .iter()
        .map(|p| Point2f::new(p[0] as f32, p[1] as f32))
        .collect();
    let k = intrinsics.camera_matrix().cv(name, "Mat::from_slice_2d")?;
    let d = intrinsics.distortion_mat().cv(name, "Mat::from_slice")?;
    let (mut rvec, mut tvec) = (Mat::default(), Mat::default());
    let ok = calib3d::solve_pnp(
        &obj,
        &img,
        &k,
        &d,
        &mut rvec,
        &mut tvec,
        false,
        calib3d::SOLVEPNP_IPPE,
    )
    .cv(name, "solvePnP")?;
    if !ok {
        return Err(CalibrationError::Degenerate {
            what: name.into(),
            problem: "solvePnP found no pose for the board".into(),
        });
    }
    let criteria = TermCriteria::new(
        core::TermCriteria_COUNT + core::TermCriteria_EPS,
        100,
        1e-12,
    )
    .cv(name, "TermCriteria")?;
    calib3d::solve_pnp_refine_lm(&obj, &img, &k, &d, &mut rvec, &mut tvec, criteria)
        .cv(name, "solvePnPRefineLM")?;
    let v3 = |m: &Mat| -> Result<[f64; 3], CalibrationError> {
        let mut out = [0.0; 3];
        for (i, o) in out.iter_mut().enumerate() {
            *o = *m.at::<f64>(i as i32).cv(name, "Mat::at")?;
        }
        Ok(out)
    };
    let r = v3(&rvec)?;
    let t = v3(&tvec)?;
    if !r.iter().chain(&t).all(|v| v.is_finite()) {
        return Err(CalibrationError::Degenerate {
            what: name.into(),
            problem: "solvePnP returned a pose that is not finite".into(),
        });
    }
    let rot = Rotation3::from_scaled_axis(Vector3::from(r));
    let tv = Vector3::from(t);
    let plane = PlanePose::from_rt(&rot, &tv);
    let camera_in_plane_m = plane
        .camera_in_plane()
        .map_err(|e| CalibrationError::Degenerate {
            what: name.into(),
            problem: e.to_string(),
        })?;

    // Reprojection error, through OpenCV's own projection.
    let mut projected = CvVector::<Point2f>::new();
    calib3d::project_points(
        &obj,
        &rvec,
        &tvec,
        &k,
        &d,
        &mut projected,
        &mut core::no_array(),
        0.0,
    )
    .cv(name, "projectPoints")?;
    let sq: f64 = projected
        .iter()
        .zip(&corners)
        .map(|(p, c)| (f64::from(p.x) - c[0]).powi(2) + (f64::from(p.y) - c[1]).powi(2))
        .sum();
    let rms = (sq / corners.len().max(1) as f64).sqrt();

    let corners = board
        .object_points()
        .iter()
        .zip(&corners)
        .enumerate()
        .map(|(i, (xp, px))| {
            let xc = rot * Vector3::from(*xp) + tv;
            BeltCorner {
                index: i as u32,
                pixel: *px,
                camera_m: [xc.x, xc.y, xc.z],
            }
        })
        .collect();
    Ok(BeltCalibration {
        format: BELT_FORMAT.into(),
        version: CALIBRATION_FORMAT_VERSION,
        example: false,
        image: name.into(),
        reprojection_rms_px: rms,
        camera_in_plane_m,
        rvec: r,
        intrinsics: *intrinsics,
        board: *board,
        plane,
        corners,
    })
}

/// Writes `value` as TOML to `path`, after `header` (each line written as a `# ` comment).
fn save_toml<T: serde::Serialize>(
    value: &T,
    path: &Path,
    header: &[String],
) -> Result<(), CalibrationError> {
    let body = toml::to_string_pretty(value).map_err(|e| CalibrationError::File {
        path: path.to_path_buf(),
        problem: format!("cannot serialise: {e}"),
    })?;
    let text = format!("{}{body}", comment_block(header));
    std::fs::write(path, text).map_err(|source| CalibrationError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// `lines` as a TOML comment block (`# ` before each line, a line break in one starts a new
/// comment line), empty for no lines.
pub fn comment_block(lines: &[String]) -> String {
    let mut out = String::new();
    for line in lines.iter().flat_map(|l| l.lines()) {
        out.push_str(if line.is_empty() { "#" } else { "# " });
        out.push_str(line);
        out.push('\n');
    }
    out
}

/// Reads a calibration file: size-capped, TOML, the expected `format`, a supported `version`.
fn load_toml<T: serde::de::DeserializeOwned>(
    path: &Path,
    format: &str,
) -> Result<T, CalibrationError> {
    let bytes = read_capped(path, MAX_CALIBRATION_FILE_BYTES)?;
    let file_err = |problem: String| CalibrationError::File {
        path: path.to_path_buf(),
        problem,
    };
    let text = String::from_utf8(bytes).map_err(|_| file_err("not UTF-8 text".into()))?;
    // Format and version first, so that a wrong file says so rather than "unknown field".
    let head: toml::Table = toml::from_str(&text).map_err(|e| file_err(e.to_string()))?;
    match head.get("format").and_then(|v| v.as_str()) {
        Some(f) if f == format => {}
        Some(f) => return Err(file_err(format!("format is {f:?}, expected {format:?}"))),
        None => return Err(file_err(format!("no format key (expected {format:?})"))),
    }
    match head.get("version").and_then(|v| v.as_integer()) {
        Some(v)
            if (i64::from(MIN_SUPPORTED_CALIBRATION_FORMAT)
                ..=i64::from(CALIBRATION_FORMAT_VERSION))
                .contains(&v) => {}
        Some(v) => {
            return Err(file_err(format!(
                "version {v} is not supported (this build reads {MIN_SUPPORTED_CALIBRATION_FORMAT}..={CALIBRATION_FORMAT_VERSION})"
            )))
        }
        None => return Err(file_err("no integer version key".into())),
    }
    toml::from_str(&text).map_err(|e| file_err(e.to_string()))
}

impl CameraCalibration {
    /// Whether every view saw the board nearly face-on (largest tilt under
    /// [`MIN_USEFUL_TILT_DEG`]): the focal length is then poorly determined, whatever the RMS.
    pub fn weak_geometry(&self) -> bool {
        self.views.iter().map(|v| v.tilt_deg).fold(0.0, f64::max) < MIN_USEFUL_TILT_DEG
    }

    /// Writes the file (module documentation).
    ///
    /// # Errors
    /// [`CalibrationError::Write`].
    pub fn save(&self, path: &Path) -> Result<(), CalibrationError> {
        save_toml(self, path, &[])
    }

    /// Writes the file after a comment header (each of `header` a `# ` line).
    ///
    /// # Errors
    /// [`CalibrationError::Write`].
    pub fn save_with_header(&self, path: &Path, header: &[String]) -> Result<(), CalibrationError> {
        save_toml(self, path, header)
    }

    /// Whether this is an example calibration (`example = true`: made from a simulated
    /// session by `tagsight calibrate all`), not a calibration of the user's own hardware.
    pub fn example(&self) -> bool {
        self.example
    }

    /// Reads and checks a camera calibration file.
    ///
    /// # Errors
    /// [`CalibrationError::Read`], [`CalibrationError::TooLarge`], [`CalibrationError::File`]
    /// naming the file and what is wrong (including intrinsics out of range).
    pub fn load(path: &Path) -> Result<Self, CalibrationError> {
        let c: Self = load_toml(path, CAMERA_FORMAT)?;
        c.intrinsics
            .validate()
            .map_err(|e| CalibrationError::File {
                path: path.to_path_buf(),
                problem: e.to_string(),
            })?;
        Ok(c)
    }
}

impl BeltCalibration {
    /// Writes the file (module documentation).
    ///
    /// # Errors
    /// [`CalibrationError::Write`].
    pub fn save(&self, path: &Path) -> Result<(), CalibrationError> {
        save_toml(self, path, &[])
    }

    /// Writes the file after a comment header (each of `header` a `# ` line).
    ///
    /// # Errors
    /// [`CalibrationError::Write`].
    pub fn save_with_header(&self, path: &Path, header: &[String]) -> Result<(), CalibrationError> {
        save_toml(self, path, header)
    }

    /// Whether this is an example calibration (`example = true`: made from a simulated
    /// session by `tagsight calibrate all`), not a calibration of the user's own hardware.
    pub fn example(&self) -> bool {
        self.example
    }

    /// Reads and checks a belt calibration file.
    ///
    /// # Errors
    /// [`CalibrationError::Read`], [`CalibrationError::TooLarge`], [`CalibrationError::File`]
    /// naming the file and what is wrong (including an unusable camera or pose).
    pub fn load(path: &Path) -> Result<Self, CalibrationError> {
        let c: Self = load_toml(path, BELT_FORMAT)?;
        let problem = |e: super::plane::GeometryError| CalibrationError::File {
            path: path.to_path_buf(),
            problem: e.to_string(),
        };
        c.intrinsics.validate().map_err(problem)?;
        c.plane.rt().map_err(problem)?;
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn board_spec_parses_and_names_what_is_wrong() {
        let b = Board::parse("9x6", 25.0).unwrap();
        assert_eq!((b.cols, b.rows), (9, 6));
        assert!((b.square_m - 0.025).abs() < 1e-15);
        assert_eq!(b.object_points().len(), 54);
        assert_eq!(b.object_points()[10], [0.025, 0.025, 0.0]);
        for (spec, mm) in [
            ("9*6", 25.0),
            ("9x", 25.0),
            ("1x6", 25.0),
            ("9x6", 0.0),
            ("9x6", f64::NAN),
        ] {
            let e = Board::parse(spec, mm).unwrap_err();
            assert!(matches!(e, CalibrationError::Board(_)), "{spec}: {e}");
        }
    }

    #[test]
    fn too_few_views_is_an_error_not_a_guess() {
        let c = CameraCalibrator::new(Board::parse("9x6", 25.0).unwrap()).unwrap();
        assert!(matches!(
            c.calibrate(false),
            Err(CalibrationError::TooFewViews { found: 0, .. })
        ));
    }

    #[test]
    fn calibration_files_check_format_and_version() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.toml");
        std::fs::write(&p, "format = \"tagsight-belt-calibration\"\nversion = 1\n").unwrap();
        let e = CameraCalibration::load(&p).unwrap_err();
        assert!(
            e.to_string()
                .contains("expected \"tagsight-camera-calibration\""),
            "{e}"
        );
        std::fs::write(
            &p,
            "format = \"tagsight-camera-calibration\"\nversion = 99\n",
        )
        .unwrap();
        let e = CameraCalibration::load(&p).unwrap_err();
        assert!(e.to_string().contains("version 99"), "{e}");
        std::fs::write(&p, "not toml [").unwrap();
        assert!(matches!(
            CameraCalibration::load(&p),
            Err(CalibrationError::File { .. })
        ));
        let e = CameraCalibration::load(&dir.path().join("missing.toml")).unwrap_err();
        assert!(
            matches!(e, CalibrationError::Read { .. }) && e.to_string().contains("missing.toml")
        );
    }
}
