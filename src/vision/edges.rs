//! The edge map and orientation map that Edge Boxes takes (thesis Sec. 3.4.1, Edge Boxes [119]),
//! computed from image gradients.
//!
//! Edge Boxes (Zitnick & Dollár, "Edge Boxes: Locating Object Proposals from Edges", ECCV 2014)
//! scores a box by the edges wholly inside it. It expects, per pixel, an edge *magnitude* m_p in
//! 0..1 that is *sparse* (the paper uses the Structured Edge detector followed by non-maximal
//! suppression, so edges are one pixel wide) and an edge *orientation* θ_p, modulo π: edge
//! pixels are grouped greedily into 8-connected segments until the orientation differences sum
//! past π/2, only pixels with m_p > 0.1 take part (`edgeMinMag`), and the affinity of two
//! segments is |cos(θ_i − θ_ij) cos(θ_j − θ_ij)|^γ. OpenCV's port (`ximgproc::EdgeBoxes`)
//! takes both maps as `CV_32F` images; its orientation convention, that of `computeOrientation`
//! in `ximgproc::StructuredEdgeDetection`, is the direction of the edge's *normal* (0 for a
//! vertical edge, π/2 for a horizontal one), in [0, π).
//!
//! The Structured Edge Detection model file that OpenCV's example loads is not in Debian and
//! cannot be downloaded here, so the maps come from the grey image's gradient instead, exactly:
//!
//! 1. I = grey image as `f32`, smoothed by a Gaussian of σ = [`EdgeParams::blur_sigma`] (the
//!    detector's noise floor; OpenCV picks the kernel size from σ).
//! 2. g_x, g_y = 3×3 Sobel derivatives scaled by 1/8, so a ramp of slope s grey levels per pixel
//!    gives |∇I| = s.
//! 3. Magnitude m = min(1, |∇I| / [`EdgeParams::saturation`]): 0..1 as the SE detector's
//!    output, saturating at a fixed contrast (not normalised per frame, so one strong edge does
//!    not dim the others).
//! 4. Orientation: the doubled-angle (structure tensor) field J = (g_x² − g_y², 2 g_x g_y),
//!    smoothed by a Gaussian of σ = [`EdgeParams::orientation_sigma`], θ = ½ atan2(J_y, J_x)
//!    in [0, π): the dominant gradient direction, i.e. the edge normal modulo π, as SE's
//!    `computeOrientation` gives it. Doubling the angle makes θ and θ + π average together
//!    instead of cancelling.
//! 5. Thinning (when [`EdgeParams::thin`]): non-maximal suppression along the normal θ, as
//!    SE's `edgesNms` does, here with θ quantised to the four pixel directions (Canny's
//!    suppression; interpolating costs more than the rest of the map), on |∇I| / saturation
//!    before the clamp to 1 (so a saturated plateau keeps its ridge); pixels at or below
//!    [`EdgeParams::floor`] are dropped and the one-pixel image border is zeroed (Edge Boxes
//!    ignores both).

use opencv::core::{self, Mat, Size};
use opencv::imgproc;
use opencv::prelude::*;

use super::{to_grey, CvContext, VisionError};

/// How the gradient edge map is computed (see the module documentation for each step).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EdgeParams {
    /// σ of the Gaussian applied before differentiating, pixels (0 = none).
    pub blur_sigma: f64,
    /// Gradient magnitude, grey levels per pixel, that maps to edge strength 1.
    pub saturation: f32,
    /// σ of the Gaussian that smooths the doubled-angle orientation field, pixels (0 = none).
    pub orientation_sigma: f64,
    /// Thin the edges to one pixel by non-maximal suppression along their normal.
    pub thin: bool,
    /// When thinning, pixels of strength at or below this are dropped (0..1). At Edge Boxes'
    /// own `edge_min_mag` (0.1 by default) this changes nothing in its result, since Edge
    /// Boxes ignores such pixels, but it saves the suppression most of its work.
    pub floor: f32,
}

impl Default for EdgeParams {
    fn default() -> Self {
        Self {
            blur_sigma: 1.0,
            saturation: 20.0,
            orientation_sigma: 2.0,
            thin: true,
            floor: 0.1,
        }
    }
}

impl EdgeParams {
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
        if !(self.blur_sigma.is_finite() && (0.0..=20.0).contains(&self.blur_sigma)) {
            return bad(
                "blur_sigma",
                self.blur_sigma.to_string(),
                "must be in 0..=20",
            );
        }
        if !(self.orientation_sigma.is_finite() && (0.0..=20.0).contains(&self.orientation_sigma)) {
            return bad(
                "orientation_sigma",
                self.orientation_sigma.to_string(),
                "must be in 0..=20",
            );
        }
        if !(self.floor.is_finite() && (0.0..1.0).contains(&self.floor)) {
            return bad("floor", self.floor.to_string(), "must be in 0..1");
        }
        if !(self.saturation.is_finite() && self.saturation > 0.0) {
            return bad(
                "saturation",
                self.saturation.to_string(),
                "must be positive",
            );
        }
        Ok(())
    }
}

/// The two maps Edge Boxes takes, same size as the image.
#[derive(Debug)]
pub struct EdgeMaps {
    /// Edge strength, `CV_32FC1`, 0..=1.
    pub edges: Mat,
    /// Edge normal direction, `CV_32FC1`, radians in [0, π).
    pub orientation: Mat,
}

/// Gaussian smoothing by σ (kernel size chosen by OpenCV), or a copy for σ = 0.
fn gaussian(src: &Mat, sigma: f64, what: &str) -> Result<Mat, VisionError> {
    let mut out = Mat::default();
    if sigma > 0.0 {
        imgproc::gaussian_blur(
            src,
            &mut out,
            Size::new(0, 0),
            sigma,
            sigma,
            core::BORDER_REFLECT_101,
        )
        .cv(what, "GaussianBlur")?;
    } else {
        out = src.try_clone().cv(what, "Mat::clone")?;
    }
    Ok(out)
}

/// The edge and orientation maps of an 8-bit grey, BGR or BGRA image (module documentation,
/// steps 1-5). `what` names the image in errors.
///
/// # Errors
/// [`VisionError::EmptyImage`] / [`VisionError::ImageType`] for an unusable image,
/// [`VisionError::Parameter`] for bad parameters, [`VisionError::OpenCv`] if OpenCV fails.
pub fn gradient_edge_maps(
    image: &Mat,
    params: &EdgeParams,
    what: &str,
) -> Result<EdgeMaps, VisionError> {
    params.validate()?;
    let grey = to_grey(image, what)?;
    let mut f = Mat::default();
    grey.convert_to(&mut f, core::CV_32F, 1.0, 0.0)
        .cv(what, "convertTo")?;
    let smooth = gaussian(&f, params.blur_sigma, what)?;
    let (mut gx, mut gy) = (Mat::default(), Mat::default());
    imgproc::sobel(
        &smooth,
        &mut gx,
        core::CV_32F,
        1,
        0,
        3,
        0.125,
        0.0,
        core::BORDER_REFLECT_101,
    )
    .cv(what, "Sobel x")?;
    imgproc::sobel(
        &smooth,
        &mut gy,
        core::CV_32F,
        0,
        1,
        3,
        0.125,
        0.0,
        core::BORDER_REFLECT_101,
    )
    .cv(what, "Sobel y")?;

    // Magnitude, scaled to 0..1 and saturated.
    let mut mag = Mat::default();
    core::magnitude(&gx, &gy, &mut mag).cv(what, "magnitude")?;
    let mut scaled = Mat::default();
    mag.convert_to(
        &mut scaled,
        core::CV_32F,
        1.0 / f64::from(params.saturation),
        0.0,
    )
    .cv(what, "convertTo")?;
    let mut strength = Mat::default();
    imgproc::threshold(&scaled, &mut strength, 1.0, 1.0, imgproc::THRESH_TRUNC)
        .cv(what, "threshold")?;

    // Orientation from the doubled-angle field.
    let (mut gxx, mut gyy, mut gxy) = (Mat::default(), Mat::default(), Mat::default());
    core::multiply(&gx, &gx, &mut gxx, 1.0, -1).cv(what, "multiply")?;
    core::multiply(&gy, &gy, &mut gyy, 1.0, -1).cv(what, "multiply")?;
    core::multiply(&gx, &gy, &mut gxy, 2.0, -1).cv(what, "multiply")?;
    let mut jx = Mat::default();
    core::subtract(&gxx, &gyy, &mut jx, &core::no_array(), -1).cv(what, "subtract")?;
    let jx = gaussian(&jx, params.orientation_sigma, what)?;
    let jy = gaussian(&gxy, params.orientation_sigma, what)?;
    let mut doubled = Mat::default();
    core::phase(&jx, &jy, &mut doubled, false).cv(what, "phase")?;
    let mut orientation = Mat::default();
    doubled
        .convert_to(&mut orientation, core::CV_32F, 0.5, 0.0)
        .cv(what, "convertTo")?;
    // phase() returns [0, 2π]; 2π itself (rounding) would give θ = π: fold it to 0.
    {
        let o = orientation
            .data_typed_mut::<f32>()
            .cv(what, "Mat::data_typed_mut")?;
        for v in o.iter_mut() {
            if *v >= std::f32::consts::PI {
                *v -= std::f32::consts::PI;
            }
        }
    }

    let edges = if params.thin {
        let rows = usize::try_from(strength.rows()).unwrap_or(0);
        let cols = usize::try_from(strength.cols()).unwrap_or(0);
        let mut out = Mat::zeros(strength.rows(), strength.cols(), core::CV_32F)
            .cv(what, "Mat::zeros")?
            .to_mat()
            .cv(what, "Mat::zeros")?;
        {
            // Suppression on the unsaturated magnitude: on a saturated plateau it would keep
            // the plateau's last pixel, not the ridge.
            let e = scaled.data_typed::<f32>().cv(what, "Mat::data_typed")?;
            let o = orientation
                .data_typed::<f32>()
                .cv(what, "Mat::data_typed")?;
            let dst = out
                .data_typed_mut::<f32>()
                .cv(what, "Mat::data_typed_mut")?;
            thin_edges(e, o, rows, cols, params.floor, dst);
            for v in dst.iter_mut() {
                *v = v.min(1.0);
            }
        }
        out
    } else {
        strength
    };
    Ok(EdgeMaps { edges, orientation })
}

/// Non-maximal suppression of the edge strength `e` along the normal `o` (both row-major
/// `rows × cols`), into `dst` (zeroed by the caller). The normal is quantised to the nearest
/// of the four pixel directions (0, π/4, π/2, 3π/4), as Canny's suppression does; a pixel
/// survives when it is larger than its neighbour ahead along the normal and not smaller than
/// the one behind (so of a two-pixel plateau exactly one survives), and when it is above
/// `floor` (weaker pixels are dropped: Edge Boxes ignores them anyway). The one-pixel border
/// stays zero.
pub fn thin_edges(e: &[f32], o: &[f32], rows: usize, cols: usize, floor: f32, dst: &mut [f32]) {
    let n = rows * cols;
    if rows < 3 || cols < 3 || e.len() < n || o.len() < n || dst.len() < n {
        return;
    }
    // Offsets of the neighbour ahead for normals near 0, π/4, π/2, 3π/4 (y down: θ = π/4
    // points right and down).
    let step = [1isize, cols as isize + 1, cols as isize, cols as isize - 1];
    let bin = 4.0 / std::f32::consts::PI;
    for r in 1..rows - 1 {
        let row = r * cols;
        for c in 1..cols - 1 {
            let i = row + c;
            let v = e[i];
            if v <= floor {
                continue;
            }
            // Nearest of the four directions; θ in [0, π), θ near π is direction 0 again.
            let k = ((o[i] * bin + 0.5) as usize) & 3;
            let d = step[k];
            let (ahead, behind) = (i as isize + d, i as isize - d);
            // Both stay inside the map: r and c are at least 1 away from every edge.
            let a = e.get(ahead as usize).copied().unwrap_or(0.0);
            let b = e.get(behind as usize).copied().unwrap_or(0.0);
            if v > a && v >= b {
                dst[i] = v;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{Rect, Scalar};
    use std::f32::consts::{FRAC_PI_2, PI};

    /// A 120 x 100 dark image with a bright rectangle x in 30..80, y in 25..70.
    fn rectangle_image() -> Mat {
        let mut img =
            Mat::new_rows_cols_with_default(100, 120, core::CV_8UC1, Scalar::all(30.0)).unwrap();
        imgproc::rectangle(
            &mut img,
            Rect::new(30, 25, 50, 45),
            Scalar::all(200.0),
            -1,
            imgproc::LINE_8,
            0,
        )
        .unwrap();
        img
    }

    fn angle_to(o: f32, target: f32) -> f32 {
        let d = (o - target).rem_euclid(PI);
        d.min(PI - d)
    }

    #[test]
    fn rectangle_edges_are_thin_strong_and_oriented_along_their_normal() {
        let maps = gradient_edge_maps(&rectangle_image(), &EdgeParams::default(), "rect").unwrap();
        let e = |r: i32, c: i32| *maps.edges.at_2d::<f32>(r, c).unwrap();
        let o = |r: i32, c: i32| *maps.orientation.at_2d::<f32>(r, c).unwrap();
        // Left side (x = 29.5 between the dark and bright columns): along rows 35..60, exactly
        // one strong pixel within x 24..36, at column 29 or 30, saturated (step of 170).
        for r in 35..60 {
            let strong: Vec<i32> = (24..36).filter(|&c| e(r, c) > 0.1).collect();
            let all: Vec<(f32, f32)> = (24..36).map(|c| (e(r, c), o(r, c))).collect();
            assert_eq!(strong.len(), 1, "row {r}: {strong:?} {all:?}");
            let c = strong[0];
            assert!(c == 29 || c == 30, "row {r}: column {c} {all:?}");
            assert!((e(r, c) - 1.0).abs() < 1e-6);
            assert!(angle_to(o(r, c), 0.0) < 0.02, "row {r}: θ = {}", o(r, c));
        }
        // Top side (y = 24.5): normal vertical, θ = π/2.
        for c in 40..70 {
            let strong: Vec<i32> = (19..31).filter(|&r| e(r, c) > 0.1).collect();
            assert_eq!(strong.len(), 1, "column {c}: {strong:?}");
            assert!(angle_to(o(strong[0], c), FRAC_PI_2) < 0.02);
        }
        // Far from the rectangle there is nothing; all values in range.
        assert_eq!(e(5, 5), 0.0);
        assert_eq!(e(90, 110), 0.0);
        let (mut min, mut max) = (0.0, 0.0);
        core::min_max_loc(
            &maps.edges,
            Some(&mut min),
            Some(&mut max),
            None,
            None,
            &core::no_array(),
        )
        .unwrap();
        assert!(min >= 0.0 && max <= 1.0);
        core::min_max_loc(
            &maps.orientation,
            Some(&mut min),
            Some(&mut max),
            None,
            None,
            &core::no_array(),
        )
        .unwrap();
        assert!(min >= 0.0 && max < f64::from(PI));
    }

    #[test]
    fn ramp_of_known_slope_gives_that_magnitude() {
        // I(x) = 3 x grey levels: |∇I| = 3 per pixel everywhere inside; saturation 30 -> 0.1.
        let mut img =
            Mat::new_rows_cols_with_default(20, 60, core::CV_8UC1, Scalar::all(0.0)).unwrap();
        for r in 0..20 {
            for c in 0..60 {
                *img.at_2d_mut::<u8>(r, c).unwrap() = (3 * c) as u8;
            }
        }
        let params = EdgeParams {
            saturation: 30.0,
            thin: false,
            ..EdgeParams::default()
        };
        let maps = gradient_edge_maps(&img, &params, "ramp").unwrap();
        let v = *maps.edges.at_2d::<f32>(10, 30).unwrap();
        assert!((v - 0.1).abs() < 1e-4, "{v}");
        let o = *maps.orientation.at_2d::<f32>(10, 30).unwrap();
        assert!(angle_to(o, 0.0) < 1e-3, "{o}");
    }

    #[test]
    fn bad_images_and_parameters_are_errors_not_panics() {
        let p = EdgeParams::default();
        assert!(matches!(
            gradient_edge_maps(&Mat::default(), &p, "empty"),
            Err(VisionError::EmptyImage { .. })
        ));
        let f = Mat::new_rows_cols_with_default(8, 8, core::CV_32FC1, Scalar::all(0.0)).unwrap();
        assert!(matches!(
            gradient_edge_maps(&f, &p, "float"),
            Err(VisionError::ImageType { .. })
        ));
        let tiny = Mat::new_rows_cols_with_default(1, 1, core::CV_8UC1, Scalar::all(0.0)).unwrap();
        let maps = gradient_edge_maps(&tiny, &p, "tiny").unwrap();
        assert_eq!(maps.edges.rows(), 1);
        let bad = EdgeParams {
            saturation: 0.0,
            ..p
        };
        assert!(matches!(
            gradient_edge_maps(&rectangle_image(), &bad, "x"),
            Err(VisionError::Parameter {
                name: "saturation",
                ..
            })
        ));
    }
}
