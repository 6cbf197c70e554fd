//! The moving-object foreground of thesis Sec. 3.4.1: "a Gaussian Mixture Models (GMMs)-based
//! foreground detector [83] is exploited to detect the absence or presence of moving objects
//! and segment the foreground mask". OpenCV's MOG2 (Zivkovic 2004/2006: an adaptive mixture of
//! up to 5 Gaussians per pixel) gives the raw mask; it is cleaned by morphology and cut into
//! connected regions, which is where [`super::proposals`] then looks for objects.
//!
//! Per frame:
//! 1. The frame is shrunk by [`ForegroundParams::scale`] (`INTER_AREA`): MOG2's cost follows
//!    the pixel count, and a moving box tens of pixels wide survives halving.
//! 2. MOG2 (`history`, `var_threshold`, `detect_shadows`, `learning_rate` as documented on
//!    [`ForegroundParams`]) marks each pixel background (0), shadow (127) or foreground (255);
//!    only 255 counts.
//! 3. Morphological opening with a `open_px` ellipse removes sensor-noise specks, closing with
//!    a `close_px` ellipse fills holes where an object's texture matches the belt and joins its
//!    parts.
//! 4. 8-connected components smaller than `min_region_area_px` (full-resolution pixels) are
//!    dropped; the rest are the regions, their boxes and centroids in full-resolution pixels.

use opencv::core::{self, Mat, Point, Ptr, Scalar, Size};
use opencv::imgproc;
use opencv::prelude::*;
use opencv::video::{self, BackgroundSubtractorMOG2};

use super::{check_8bit, CvContext, PixelBox, VisionError};

/// MOG2 and mask-cleaning parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ForegroundParams {
    /// Frames of history MOG2 models (OpenCV's default 500: at 30 fps, a pixel must stay still
    /// for many seconds before it becomes background, so a box riding the belt never does).
    pub history: i32,
    /// Squared Mahalanobis distance beyond which a pixel is not explained by the background
    /// model (OpenCV's default 16, i.e. 4 σ).
    pub var_threshold: f64,
    /// Whether MOG2 marks shadows (value 127, then ignored here) instead of calling them
    /// foreground. The simulator renders no shadows; under real ceiling lights boxes cast
    /// them, so it is on by default.
    pub detect_shadows: bool,
    /// Learning rate per frame, 0..=1, or negative for MOG2's automatic 1/min(frames, history).
    pub learning_rate: f64,
    /// Scale at which MOG2 and the morphology run, 0 < scale <= 1.
    pub scale: f64,
    /// Diameter of the opening ellipse, full-resolution pixels (0 = no opening).
    pub open_px: i32,
    /// Diameter of the closing ellipse, full-resolution pixels (0 = no closing).
    pub close_px: i32,
    /// Regions smaller than this many full-resolution pixels are dropped.
    pub min_region_area_px: f64,
}

impl Default for ForegroundParams {
    fn default() -> Self {
        Self {
            history: 500,
            var_threshold: 16.0,
            detect_shadows: true,
            learning_rate: -1.0,
            scale: 0.5,
            open_px: 4,
            close_px: 12,
            min_region_area_px: 300.0,
        }
    }
}

impl ForegroundParams {
    /// Checks every field; the first problem found.
    ///
    /// # Errors
    /// [`VisionError::Parameter`] naming the field.
    pub fn validate(&self) -> Result<(), VisionError> {
        let bad = |name, value: String, problem| {
            Err(VisionError::Parameter {
                name,
                value,
                problem,
            })
        };
        if self.history < 1 {
            return bad("history", self.history.to_string(), "must be at least 1");
        }
        if !(self.var_threshold.is_finite() && self.var_threshold > 0.0) {
            return bad(
                "var_threshold",
                self.var_threshold.to_string(),
                "must be positive",
            );
        }
        if !(self.learning_rate.is_finite() && self.learning_rate <= 1.0) {
            return bad(
                "learning_rate",
                self.learning_rate.to_string(),
                "must be <= 1 (negative: automatic)",
            );
        }
        if !(self.scale.is_finite() && self.scale > 0.0 && self.scale <= 1.0) {
            return bad("scale", self.scale.to_string(), "must be in (0, 1]");
        }
        if !(0..=256).contains(&self.open_px) {
            return bad("open_px", self.open_px.to_string(), "must be in 0..=256");
        }
        if !(0..=256).contains(&self.close_px) {
            return bad("close_px", self.close_px.to_string(), "must be in 0..=256");
        }
        if !(self.min_region_area_px.is_finite() && self.min_region_area_px >= 0.0) {
            return bad(
                "min_region_area_px",
                self.min_region_area_px.to_string(),
                "must be >= 0",
            );
        }
        Ok(())
    }
}

/// One connected foreground region.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Region {
    /// Bounding box, full-resolution pixels.
    pub bbox: PixelBox,
    /// Area, full-resolution pixels.
    pub area_px: f64,
    /// Centroid, full-resolution pixels.
    pub centroid: [f64; 2],
}

/// The cleaned foreground of one frame.
#[derive(Debug)]
pub struct ForegroundMask {
    /// The cleaned mask (`CV_8UC1`, 0 or 255) at [`ForegroundMask::scale`] of the frame.
    pub mask: Mat,
    /// Scale of `mask` relative to the frame.
    pub scale: f64,
    /// Frame width, pixels.
    pub frame_width: i32,
    /// Frame height, pixels.
    pub frame_height: i32,
    /// Connected regions, largest first.
    pub regions: Vec<Region>,
}

/// A MOG2 foreground detector with its cleaning kernels; one per camera, fed every frame in
/// order.
pub struct Foreground {
    mog2: Ptr<BackgroundSubtractorMOG2>,
    params: ForegroundParams,
    open: Option<Mat>,
    close: Option<Mat>,
    size: Option<(i32, i32)>,
    typ: Option<i32>,
    frames: u64,
}

impl std::fmt::Debug for Foreground {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Foreground")
            .field("params", &self.params)
            .field("size", &self.size)
            .field("frames", &self.frames)
            .finish_non_exhaustive()
    }
}

/// An ellipse kernel of `diameter_px` full-resolution pixels at `scale`, rounded to the next
/// odd size (an even kernel has no centre and shifts the mask), or `None` when that is 1 (a
/// 1-pixel kernel does nothing).
fn ellipse(diameter_px: i32, scale: f64) -> Result<Option<Mat>, VisionError> {
    let d = (f64::from(diameter_px) * scale).round() as i32 | 1;
    if d < 3 {
        return Ok(None);
    }
    imgproc::get_structuring_element(imgproc::MORPH_ELLIPSE, Size::new(d, d), Point::new(-1, -1))
        .cv("kernel", "getStructuringElement")
        .map(Some)
}

impl Foreground {
    /// A detector with `params`.
    ///
    /// # Errors
    /// [`VisionError::Parameter`] for bad parameters; [`VisionError::OpenCv`] if OpenCV cannot
    /// create MOG2.
    pub fn new(params: ForegroundParams) -> Result<Self, VisionError> {
        params.validate()?;
        let mog2 = video::create_background_subtractor_mog2(
            params.history,
            params.var_threshold,
            params.detect_shadows,
        )
        .cv("MOG2", "createBackgroundSubtractorMOG2")?;
        Ok(Self {
            mog2,
            open: ellipse(params.open_px, params.scale)?,
            close: ellipse(params.close_px, params.scale)?,
            params,
            size: None,
            typ: None,
            frames: 0,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &ForegroundParams {
        &self.params
    }

    /// Frames seen so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Feeds the next frame (8-bit grey, BGR or BGRA; every frame the size of the first) and
    /// returns its cleaned foreground. `what` names the frame in errors.
    ///
    /// # Errors
    /// [`VisionError::EmptyImage`] / [`VisionError::ImageType`] for an unusable frame,
    /// [`VisionError::ImageSize`] / [`VisionError::ImageType`] when its size or element type
    /// differs from the first frame's,
    /// [`VisionError::OpenCv`] if OpenCV fails. A rejected frame leaves the model unchanged.
    pub fn apply(&mut self, frame: &Mat, what: &str) -> Result<ForegroundMask, VisionError> {
        check_8bit(frame, what)?;
        let (w, h) = (frame.cols(), frame.rows());
        match self.size {
            Some((ew, eh)) if (ew, eh) != (w, h) => {
                return Err(VisionError::ImageSize {
                    what: what.into(),
                    found_w: w,
                    found_h: h,
                    expected_w: ew,
                    expected_h: eh,
                })
            }
            _ => {}
        }
        // The element type must match too (MOG2 keeps one model layout per channel count).
        if let Some(t) = self.typ {
            if t != frame.typ() {
                return Err(VisionError::ImageType {
                    what: what.into(),
                    found: super::type_name(frame.typ()),
                    expected: "the element type of the first frame",
                });
            }
        }
        let scale = self.params.scale;
        let small = if scale < 1.0 {
            let sw = ((f64::from(w) * scale).round() as i32).max(1);
            let sh = ((f64::from(h) * scale).round() as i32).max(1);
            let mut s = Mat::default();
            imgproc::resize(
                frame,
                &mut s,
                Size::new(sw, sh),
                0.0,
                0.0,
                imgproc::INTER_AREA,
            )
            .cv(what, "resize")?;
            s
        } else {
            frame.try_clone().cv(what, "Mat::clone")?
        };
        let mut raw = Mat::default();
        opencv::video::BackgroundSubtractorMOG2Trait::apply(
            &mut self.mog2,
            &small,
            &mut raw,
            self.params.learning_rate,
        )
        .cv(what, "BackgroundSubtractorMOG2::apply")?;
        self.size = Some((w, h));
        self.typ = Some(frame.typ());
        self.frames += 1;

        // Foreground only (shadows are 127).
        let mut mask = Mat::default();
        imgproc::threshold(&raw, &mut mask, 200.0, 255.0, imgproc::THRESH_BINARY)
            .cv(what, "threshold")?;
        for (kernel, op) in [
            (&self.open, imgproc::MORPH_OPEN),
            (&self.close, imgproc::MORPH_CLOSE),
        ] {
            if let Some(k) = kernel {
                let mut out = Mat::default();
                imgproc::morphology_ex(
                    &mask,
                    &mut out,
                    op,
                    k,
                    Point::new(-1, -1),
                    1,
                    core::BORDER_CONSTANT,
                    Scalar::all(0.0),
                )
                .cv(what, "morphologyEx")?;
                mask = out;
            }
        }
        let regions = regions(&mask, scale, self.params.min_region_area_px, what)?;
        Ok(ForegroundMask {
            mask,
            scale,
            frame_width: w,
            frame_height: h,
            regions,
        })
    }
}

/// The 8-connected components of `mask` (at `scale` of the frame) of at least `min_area_px`
/// full-resolution pixels, largest first, in full-resolution pixels.
fn regions(
    mask: &Mat,
    scale: f64,
    min_area_px: f64,
    what: &str,
) -> Result<Vec<Region>, VisionError> {
    let (mut labels, mut stats, mut centroids) = (Mat::default(), Mat::default(), Mat::default());
    let n = imgproc::connected_components_with_stats(
        mask,
        &mut labels,
        &mut stats,
        &mut centroids,
        8,
        core::CV_32S,
    )
    .cv(what, "connectedComponentsWithStats")?;
    let inv = 1.0 / scale;
    let mut out = Vec::new();
    // Label 0 is the background.
    for i in 1..n {
        let stat = |c: i32| stats.at_2d::<i32>(i, c).map(|v| f64::from(*v));
        let area = stat(imgproc::CC_STAT_AREA).cv(what, "stats")? * inv * inv;
        if area < min_area_px {
            continue;
        }
        let (x, y) = (
            stat(imgproc::CC_STAT_LEFT).cv(what, "stats")?,
            stat(imgproc::CC_STAT_TOP).cv(what, "stats")?,
        );
        let (bw, bh) = (
            stat(imgproc::CC_STAT_WIDTH).cv(what, "stats")?,
            stat(imgproc::CC_STAT_HEIGHT).cv(what, "stats")?,
        );
        let cx = *centroids.at_2d::<f64>(i, 0).cv(what, "centroids")?;
        let cy = *centroids.at_2d::<f64>(i, 1).cv(what, "centroids")?;
        out.push(Region {
            bbox: PixelBox {
                x0: x * inv,
                y0: y * inv,
                x1: (x + bw) * inv,
                y1: (y + bh) * inv,
            },
            area_px: area,
            // Pixel centres: a pixel i covers [i, i+1) at its scale.
            centroid: [(cx + 0.5) * inv - 0.5, (cy + 0.5) * inv - 0.5],
        });
    }
    out.sort_by(|a, b| b.area_px.total_cmp(&a.area_px));
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::Rect;

    fn frame(boxes: &[Rect], seed: u32) -> Mat {
        let mut img =
            Mat::new_rows_cols_with_default(240, 320, core::CV_8UC3, Scalar::all(90.0)).unwrap();
        // Some sensor noise, deterministic.
        let mut noise =
            Mat::new_rows_cols_with_default(240, 320, core::CV_8UC3, Scalar::all(0.0)).unwrap();
        let mut rng = core::RNG::new(u64::from(seed)).unwrap();
        rng.fill(
            &mut noise,
            core::RNG_NORMAL,
            &Scalar::all(0.0),
            &Scalar::all(2.0),
            false,
        )
        .unwrap();
        let mut noisy = Mat::default();
        core::add(&img, &noise, &mut noisy, &core::no_array(), -1).unwrap();
        img = noisy;
        for b in boxes {
            imgproc::rectangle(
                &mut img,
                *b,
                Scalar::new(30.0, 60.0, 200.0, 0.0),
                -1,
                imgproc::LINE_8,
                0,
            )
            .unwrap();
        }
        img
    }

    #[test]
    fn moving_boxes_become_regions_at_their_place() {
        let mut fg = Foreground::new(ForegroundParams::default()).unwrap();
        for i in 0..30 {
            fg.apply(&frame(&[], i), &format!("frame {i}")).unwrap();
        }
        let boxes = [Rect::new(40, 50, 60, 30), Rect::new(200, 150, 50, 40)];
        let out = fg.apply(&frame(&boxes, 99), "frame 30").unwrap();
        assert_eq!(out.regions.len(), 2, "{:?}", out.regions);
        // Largest first: 60 x 30 = 1800 < 50 x 40 = 2000.
        for (region, b) in out.regions.iter().zip([boxes[1], boxes[0]]) {
            let t = PixelBox::from_rect(b);
            for (got, want) in [
                (region.bbox.x0, t.x0),
                (region.bbox.y0, t.y0),
                (region.bbox.x1, t.x1),
                (region.bbox.y1, t.y1),
            ] {
                assert!((got - want).abs() <= 2.0, "{region:?} vs {t:?}");
            }
            let c = t.centre();
            assert!(
                (region.centroid[0] - (c[0] - 0.5)).abs() < 1.5,
                "{region:?}"
            );
            assert!(
                (region.centroid[1] - (c[1] - 0.5)).abs() < 1.5,
                "{region:?}"
            );
            assert!((region.area_px - t.area()).abs() / t.area() < 0.1);
        }
    }

    #[test]
    fn bad_frames_are_typed_errors_and_leave_the_model_alone() {
        let mut fg = Foreground::new(ForegroundParams::default()).unwrap();
        assert!(matches!(
            fg.apply(&Mat::default(), "frame 0"),
            Err(VisionError::EmptyImage { .. })
        ));
        fg.apply(&frame(&[], 1), "frame 1").unwrap();
        let other =
            Mat::new_rows_cols_with_default(100, 100, core::CV_8UC3, Scalar::all(0.0)).unwrap();
        let err = fg.apply(&other, "frame 2").unwrap_err();
        assert!(matches!(err, VisionError::ImageSize { .. }), "{err}");
        assert!(err.to_string().contains("frame 2") && err.to_string().contains("320x240"));
        let grey =
            Mat::new_rows_cols_with_default(240, 320, core::CV_8UC1, Scalar::all(0.0)).unwrap();
        assert!(matches!(
            fg.apply(&grey, "frame 3"),
            Err(VisionError::ImageType { .. })
        ));
        let float =
            Mat::new_rows_cols_with_default(240, 320, core::CV_32FC3, Scalar::all(0.0)).unwrap();
        assert!(matches!(
            fg.apply(&float, "frame 3"),
            Err(VisionError::ImageType { .. })
        ));
        assert_eq!(fg.frames(), 1);
        assert!(matches!(
            Foreground::new(ForegroundParams {
                scale: 0.0,
                ..ForegroundParams::default()
            }),
            Err(VisionError::Parameter { name: "scale", .. })
        ));
    }
}
