//! The renderer: a [`WorldSnapshot`] drawn as the scene's camera would have seen it, as a BGR
//! 8-bit OpenCV image.
//!
//! Every face is a textured rectangle. Its pixels are found through the *same* projection the
//! ground truth uses ([`Camera::project`], Brown–Conrady included), so a rendered box is where
//! `truth.json` says it is:
//!
//! - the face is clipped in the camera frame against the near plane and the image's view
//!   frustum (so nothing behind the camera is drawn and nothing projects to infinity);
//! - its outline (edges sampled densely when the lens distorts, so straight edges bend as the
//!   lens bends them) is projected with [`Intrinsics::project`] and filled as the face's mask;
//! - its texture is sampled per pixel: without distortion one homography per face
//!   (`warpPerspective`, exact for a plane under a pinhole); with distortion every pixel's ray is
//!   looked up in a per-camera undistortion map (Newton-inverted from [`Intrinsics::project`]
//!   once, then cached), sent through the face's plane homography (`perspectiveTransform`) and
//!   sampled with `remap`. This is exact per pixel, where a grid of per-cell warps would only
//!   approximate the bend, and its cost follows the face's area, not a cell count (faces are
//!   drawn in 32-row strips, each only as wide as the face there).
//!
//! Draw order is a painter's algorithm: quads first in the snapshot's order (background
//! surfaces, as [`WorldSnapshot::quads`] specifies), then cuboids farthest first by the distance
//! of their centre to the camera, each with only the faces that face the camera. Lighting is a
//! global gain times a mild per-face shade (angle to the camera plus a fixed light from the upper
//! left, so the edges between a box's faces stay visible), then Gaussian sensor noise (a table
//! of independent samples drawn with a seeded SplitMix64, read per row from offsets drawn from
//! the frame's seed), so that the same snapshot always gives the same bytes. Faces are drawn at
//! unit illumination; the gain and the noise are applied together in one pass (`expose`).
//!
//! Textures are generated once per look and face size and cached, with a mip pyramid so that
//! distant surfaces do not alias; large ones tile by tile as the camera first sees each part.
//! When the camera and the quads are those of the previous frame (a fixed camera over a belt),
//! the quads' layer is reused and only the boxes are redrawn (the previous boxes' rectangles
//! restored from it). OpenCV calls block: call this off the async threads
//! (`shared/docs/STYLE.md`).

use std::cell::RefCell;
use std::collections::HashMap;

use nalgebra::{Matrix3, Point2, Point3, Vector3};
use opencv::core::{self, Mat, Point, Rect, Scalar, Size, Vec2f, Vector as CvVector};
use opencv::imgproc;
use opencv::prelude::*;

use super::camera::{Camera, Intrinsics};
use super::world::{Quad, Texture, WorldSnapshot};

/// Largest image side the renderer accepts, pixels.
pub const MAX_IMAGE_SIDE: u32 = 8192;
/// Largest number of squares along one side of a checkerboard.
pub const MAX_CHECKERBOARD_SQUARES: u32 = 256;

/// Nearest distance in front of the camera that is drawn, metres.
const Z_NEAR: f64 = 0.005;
/// Fixed-point bits of polygon vertices handed to `fillPoly` (1/16 px).
const POLY_SHIFT: i32 = 4;
/// Resolution of Pattern textures, texels per metre (1 mm texels).
const PATTERN_PPM: f64 = 1000.0;
/// Pattern textures wider than this (texels) repeat instead of growing: 4.096 m at 1 mm.
/// (Sampling a repeating texture takes OpenCV's slow per-pixel border path, so only surfaces
/// larger than this, such as floors, repeat.)
const PATTERN_TILE_PX: i32 = 4096;
/// Texels per checkerboard square, before shrinking for very large boards.
const CHECKER_SQUARE_PX: i32 = 64;
/// Largest texture side the renderer generates, texels.
const MAX_TEXTURE_SIDE: i32 = 8192;
/// Texture cache budget, bytes; the cache is emptied when a new texture would exceed it.
const TEXTURE_CACHE_BYTES: usize = 256 << 20;
/// Outline samples per projected pixel of edge length when the lens distorts (one per 6 px).
const OUTLINE_STEP_PX: f64 = 6.0;
/// Rows per strip when a textured face is drawn.
const STRIP_ROWS: i32 = 32;

/// What went wrong while rendering.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// A field of the snapshot is out of range (its path and what is wrong).
    #[error("invalid snapshot: {field}: {problem}")]
    InvalidSnapshot {
        /// Path of the field, e.g. `cuboids[2].size`.
        field: String,
        /// What is wrong with it.
        problem: &'static str,
    },
    /// The lens model cannot be inverted over the image (it folds back on itself), so the
    /// rendered pixels could not agree with [`Camera::project`].
    #[error("lens distortion {distortion:?} cannot be rendered: {reason}")]
    Distortion {
        /// The distortion coefficients (k1, k2, p1, p2, k3).
        distortion: [f64; 5],
        /// Where and how the model fails.
        reason: String,
    },
    /// An OpenCV call failed.
    #[error("OpenCV {op} failed: {source}")]
    OpenCv {
        /// Which operation.
        op: &'static str,
        /// OpenCV's error.
        #[source]
        source: opencv::Error,
    },
}

/// Attaches the name of the OpenCV operation to its error.
trait CvContext<T> {
    fn op(self, op: &'static str) -> Result<T, RenderError>;
}

impl<T> CvContext<T> for opencv::Result<T> {
    fn op(self, op: &'static str) -> Result<T, RenderError> {
        self.map_err(|source| RenderError::OpenCv { op, source })
    }
}

thread_local! {
    static RENDERER: RefCell<Renderer> = RefCell::new(Renderer::new());
}

/// Renders `snapshot` with this thread's [`Renderer`] (its caches persist between calls on the
/// same thread).
///
/// # Errors
/// As [`Renderer::render`].
pub fn render(snapshot: &WorldSnapshot) -> Result<Mat, RenderError> {
    RENDERER.with(|r| r.borrow_mut().render(snapshot))
}

/// A renderer with its caches: textures (per look and face size), the camera's undistortion
/// map, scratch buffers, the noise table and the static layer. Keep one per thread and reuse it
/// across frames.
#[derive(Default)]
pub struct Renderer {
    lens: Option<Lens>,
    textures: TextureCache,
    scratch: Scratch,
    noise: Option<NoiseTable>,
    background: Option<Background>,
}

/// The quads drawn for the last frame, at unit illumination, and the same layer with the last
/// frame's boxes drawn over it. A static camera over a static belt (the conveyor scenes)
/// redraws only the boxes: the rectangles the previous boxes covered are restored from the
/// quads' layer, the new boxes drawn, and illumination (a global gain, see [`shade`]) and
/// sensor noise are applied in one pass into the output frame.
struct Background {
    camera: Camera,
    quads: Vec<Quad>,
    /// The quads alone.
    image: Mat,
    /// The quads and the last frame's boxes, at unit illumination, no noise.
    composite: Mat,
    /// Where the last frame's boxes were drawn in `composite`.
    dirty: Vec<Rect>,
}

impl Background {
    fn matches(&self, s: &WorldSnapshot) -> bool {
        self.camera == s.camera && self.quads == s.quads
    }
}

impl Renderer {
    /// An empty renderer; caches fill on first use.
    pub fn new() -> Self {
        Self::default()
    }

    /// Draws `snapshot`: a BGR 8-bit image of `camera.width` × `camera.height`, black where
    /// nothing is.
    ///
    /// # Errors
    /// [`RenderError::InvalidSnapshot`] for a non-finite or out-of-range field (naming it),
    /// [`RenderError::Distortion`] for a lens model that cannot be inverted over the image,
    /// [`RenderError::OpenCv`] if OpenCV fails.
    pub fn render(&mut self, snapshot: &WorldSnapshot) -> Result<Mat, RenderError> {
        let mut img = Mat::default();
        self.render_into(snapshot, &mut img)?;
        Ok(img)
    }

    /// As [`Renderer::render`], into `out`, whose buffer is reused when it already has the
    /// camera's size and type (so a caller that recycles its frames allocates nothing per
    /// frame). The bytes are the same as [`Renderer::render`] gives.
    ///
    /// # Errors
    /// As [`Renderer::render`].
    pub fn render_into(
        &mut self,
        snapshot: &WorldSnapshot,
        out: &mut Mat,
    ) -> Result<(), RenderError> {
        validate(snapshot)?;
        let cam = &snapshot.camera;
        let (w, h) = (cam.width as i32, cam.height as i32);
        let lens = match self.lens.take() {
            Some(lens) if lens.fits(cam) => lens,
            _ => Lens::new(cam)?,
        };
        let lens = &*self.lens.insert(lens);
        self.scratch.ensure(w, h)?;
        // Faces are drawn at unit illumination; the global gain is applied with the noise.
        let frame = Frame { camera: cam, lens };
        let (quads, cuboids) = faces(snapshot);
        let bg = match self.background.take() {
            Some(mut bg) if bg.matches(snapshot) => {
                for r in bg.dirty.drain(..) {
                    let src = bg.image.roi(r).op("roi")?;
                    let mut dst = bg.composite.roi_mut(r).op("roi")?;
                    src.copy_to(&mut dst).op("copyTo")?;
                }
                bg
            }
            _ => {
                let mut layer =
                    Mat::new_rows_cols_with_default(h, w, core::CV_8UC3, Scalar::all(0.0))
                        .op("Mat::new")?;
                for face in &quads {
                    draw_face(
                        face,
                        &frame,
                        &mut self.textures,
                        &mut self.scratch,
                        &mut layer,
                    )?;
                }
                let composite = layer.try_clone().op("Mat::clone")?;
                Background {
                    camera: *cam,
                    quads: snapshot.quads.clone(),
                    image: layer,
                    composite,
                    dirty: Vec::new(),
                }
            }
        };
        let bg = self.background.insert(bg);
        for face in &cuboids {
            if let Some(r) = draw_face(
                face,
                &frame,
                &mut self.textures,
                &mut self.scratch,
                &mut bg.composite,
            )? {
                bg.dirty.push(r);
            }
        }
        if out.rows() != h || out.cols() != w || out.typ() != core::CV_8UC3 || !out.is_continuous()
        {
            *out = Mat::new_rows_cols_with_default(h, w, core::CV_8UC3, Scalar::all(0.0))
                .op("Mat::new")?;
        }
        let noise = if snapshot.noise_sigma > 0.0 {
            let table = match self.noise.take() {
                Some(t) if t.sigma == snapshot.noise_sigma => t,
                _ => NoiseTable::new(snapshot.noise_sigma),
            };
            Some(&*self.noise.insert(table))
        } else {
            None
        };
        let src = bg.composite.data_bytes().op("Mat::data_bytes")?;
        let dst = out.data_bytes_mut().op("Mat::data_bytes_mut")?;
        expose(
            src,
            dst,
            w as usize * 3,
            snapshot.illumination as f32,
            noise.map(|t| (t, snapshot.noise_seed)),
        );
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Validation

fn invalid(field: String, problem: &'static str) -> RenderError {
    RenderError::InvalidSnapshot { field, problem }
}

fn finite_iso(iso: &nalgebra::Isometry3<f64>) -> bool {
    iso.translation.vector.iter().all(|v| v.is_finite())
        && iso.rotation.coords.iter().all(|v| v.is_finite())
}

fn validate_texture(t: &Texture, field: String) -> Result<(), RenderError> {
    match t {
        Texture::Solid { .. } => Ok(()),
        Texture::Pattern { contrast, .. } => {
            if contrast.is_finite() && (0.0..=1.0).contains(contrast) {
                Ok(())
            } else {
                Err(invalid(field + ".contrast", "must be in 0..=1"))
            }
        }
        Texture::Checkerboard {
            cols,
            rows,
            square_m,
        } => {
            if !(1..=MAX_CHECKERBOARD_SQUARES).contains(cols) {
                Err(invalid(field + ".cols", "must be in 1..=256"))
            } else if !(1..=MAX_CHECKERBOARD_SQUARES).contains(rows) {
                Err(invalid(field + ".rows", "must be in 1..=256"))
            } else if !(square_m.is_finite() && *square_m > 0.0) {
                Err(invalid(field + ".square_m", "must be positive and finite"))
            } else {
                Ok(())
            }
        }
    }
}

fn validate(s: &WorldSnapshot) -> Result<(), RenderError> {
    let cam = &s.camera;
    let k = &cam.intrinsics;
    if !(1..=MAX_IMAGE_SIDE).contains(&cam.width) {
        return Err(invalid("camera.width".into(), "must be in 1..=8192"));
    }
    if !(1..=MAX_IMAGE_SIDE).contains(&cam.height) {
        return Err(invalid("camera.height".into(), "must be in 1..=8192"));
    }
    if !(k.fx.is_finite() && k.fx > 0.0 && k.fy.is_finite() && k.fy > 0.0) {
        return Err(invalid(
            "camera.intrinsics.fx/fy".into(),
            "must be positive and finite",
        ));
    }
    if !(k.cx.is_finite() && k.cy.is_finite() && k.distortion.iter().all(|d| d.is_finite())) {
        return Err(invalid(
            "camera.intrinsics".into(),
            "principal point and distortion must be finite",
        ));
    }
    if !finite_iso(&cam.world_to_camera) {
        return Err(invalid("camera.world_to_camera".into(), "must be finite"));
    }
    if !(s.illumination.is_finite() && s.illumination >= 0.0) {
        return Err(invalid("illumination".into(), "must be finite and >= 0"));
    }
    if !(s.noise_sigma.is_finite() && s.noise_sigma >= 0.0) {
        return Err(invalid("noise_sigma".into(), "must be finite and >= 0"));
    }
    for (i, q) in s.quads.iter().enumerate() {
        if !finite_iso(&q.pose) {
            return Err(invalid(format!("quads[{i}].pose"), "must be finite"));
        }
        if !q.size.iter().all(|v| v.is_finite() && *v > 0.0) {
            return Err(invalid(
                format!("quads[{i}].size"),
                "must be positive and finite",
            ));
        }
        validate_texture(&q.texture, format!("quads[{i}].texture"))?;
    }
    for (i, c) in s.cuboids.iter().enumerate() {
        if !finite_iso(&c.pose) {
            return Err(invalid(format!("cuboids[{i}].pose"), "must be finite"));
        }
        if !c.size.iter().all(|v| v.is_finite() && *v > 0.0) {
            return Err(invalid(
                format!("cuboids[{i}].size"),
                "must be positive and finite",
            ));
        }
        validate_texture(&c.texture, format!("cuboids[{i}].texture"))?;
        if let Some(top) = &c.top {
            validate_texture(top, format!("cuboids[{i}].top"))?;
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Faces

/// One rectangle to draw, in the camera frame. Texture columns run along +u and rows along
/// −v, so a texture reads the right way round from the face's front (normal u × v).
struct Face<'a> {
    centre: Vector3<f64>,
    u: Vector3<f64>,
    v: Vector3<f64>,
    half: [f64; 2],
    texture: &'a Texture,
    /// Mixed into a Pattern's seed so that the faces of one box differ.
    salt: u64,
}

/// The six faces of a box in its local frame: (normal axis index, sign, u, v). Side faces have
/// v = +z, so their textures stand upright; the top reads along +x, +y.
const CUBOID_FACES: [(usize, f64, [f64; 3], [f64; 3]); 6] = [
    (2, 1.0, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
    (2, -1.0, [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]),
    (0, 1.0, [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]),
    (0, -1.0, [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]),
    (1, 1.0, [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
    (1, -1.0, [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
];

/// The faces to draw, in drawing order: the quads as given (two-sided), and each cuboid's faces
/// that face the camera, cuboids farthest first.
fn faces(s: &WorldSnapshot) -> (Vec<Face<'_>>, Vec<Face<'_>>) {
    let w2c = s.camera.world_to_camera;
    let mut quads = Vec::with_capacity(s.quads.len());
    for q in &s.quads {
        let pose = w2c * q.pose;
        quads.push(Face {
            centre: pose.translation.vector,
            u: pose.rotation * Vector3::x(),
            v: pose.rotation * Vector3::y(),
            half: [q.size.x / 2.0, q.size.y / 2.0],
            texture: &q.texture,
            salt: 0,
        });
    }
    let mut out = Vec::with_capacity(3 * s.cuboids.len());
    let mut order: Vec<(f64, usize)> = s
        .cuboids
        .iter()
        .enumerate()
        .map(|(i, c)| ((w2c * c.pose).translation.vector.norm(), i))
        .collect();
    order.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    for (_, i) in order {
        let c = &s.cuboids[i];
        let pose = w2c * c.pose;
        let half = c.size / 2.0;
        for (f, &(axis, sign, local_u, local_v)) in CUBOID_FACES.iter().enumerate() {
            let mut offset = Vector3::zeros();
            offset[axis] = sign * half[axis];
            let (local_u, local_v) = (Vector3::from(local_u), Vector3::from(local_v));
            let centre = pose * Point3::from(offset);
            let (u, v) = (pose.rotation * local_u, pose.rotation * local_v);
            // Back faces of a convex box are hidden by its front faces.
            if u.cross(&v).dot(&-centre.coords) <= 0.0 {
                continue;
            }
            let extent = |a: &Vector3<f64>| half[a.iamax()];
            let texture = match (&c.top, axis == 2 && sign > 0.0) {
                (Some(top), true) => top,
                _ => &c.texture,
            };
            out.push(Face {
                centre: centre.coords,
                u,
                v,
                half: [extent(&local_u), extent(&local_v)],
                texture,
                salt: f as u64 + 1,
            });
        }
    }
    (quads, out)
}

/// Brightness factor of a face at unit illumination: a mild shade from its angle to the camera
/// and to a fixed light up and to the left of the camera, so that neighbouring faces of a box
/// differ. It is at most 1, so a shaded texel never saturates; the scene's illumination is a
/// global gain on top of it, applied to the whole frame ([`expose`]).
fn shade(face: &Face<'_>) -> f64 {
    let to_camera = -face.centre.normalize();
    let n = face.u.cross(&face.v);
    let facing = if n.dot(&to_camera) >= 0.0 { n } else { -n };
    let light = Vector3::new(-0.35, -0.75, -0.55).normalize();
    let cos_view = facing.dot(&to_camera).clamp(0.0, 1.0);
    let cos_light = facing.dot(&light).max(0.0);
    0.6 + 0.28 * cos_view + 0.12 * cos_light
}

/// Per-frame context of the face drawer.
struct Frame<'a> {
    camera: &'a Camera,
    lens: &'a Lens,
}

#[derive(Clone, Copy)]
struct ClipVertex {
    p: Vector3<f64>,
    ab: [f64; 2],
}

/// Sutherland–Hodgman: keeps the part of `poly` where n·p + d >= 0 for every plane.
fn clip(poly: Vec<ClipVertex>, planes: &[(Vector3<f64>, f64)]) -> Vec<ClipVertex> {
    let mut cur = poly;
    for &(n, d) in planes {
        if cur.len() < 3 {
            return Vec::new();
        }
        let mut next = Vec::with_capacity(cur.len() + 2);
        for (i, &a) in cur.iter().enumerate() {
            let b = cur[(i + 1) % cur.len()];
            let (da, db) = (n.dot(&a.p) + d, n.dot(&b.p) + d);
            if da >= 0.0 {
                next.push(a);
            }
            if (da >= 0.0) != (db >= 0.0) {
                let t = da / (da - db);
                next.push(ClipVertex {
                    p: a.p + (b.p - a.p) * t,
                    ab: [
                        a.ab[0] + (b.ab[0] - a.ab[0]) * t,
                        a.ab[1] + (b.ab[1] - a.ab[1]) * t,
                    ],
                });
            }
        }
        cur = next;
    }
    if cur.len() < 3 {
        Vec::new()
    } else {
        cur
    }
}

fn shoelace(pts: impl Iterator<Item = [f64; 2]> + Clone) -> f64 {
    let next = pts.clone().cycle().skip(1);
    0.5 * pts
        .zip(next)
        .map(|(a, b)| a[0] * b[1] - b[0] * a[1])
        .sum::<f64>()
        .abs()
}

/// Draws `face` into `img`; returns the rectangle holding every pixel it may have changed
/// (`None` when the face is not in view).
fn draw_face(
    face: &Face<'_>,
    frame: &Frame<'_>,
    textures: &mut TextureCache,
    scratch: &mut Scratch,
    img: &mut Mat,
) -> Result<Option<Rect>, RenderError> {
    let k = &frame.camera.intrinsics;
    let [hu, hv] = face.half;
    let corners = [[-hu, -hv], [hu, -hv], [hu, hv], [-hu, hv]].map(|ab| ClipVertex {
        p: face.centre + face.u * ab[0] + face.v * ab[1],
        ab,
    });
    let [xmin, xmax, ymin, ymax] = frame.lens.bounds;
    let planes = [
        (Vector3::new(0.0, 0.0, 1.0), -Z_NEAR),
        (Vector3::new(1.0, 0.0, -xmin), 0.0),
        (Vector3::new(-1.0, 0.0, xmax), 0.0),
        (Vector3::new(0.0, 1.0, -ymin), 0.0),
        (Vector3::new(0.0, -1.0, ymax), 0.0),
    ];
    let poly = clip(corners.to_vec(), &planes);
    if poly.is_empty() {
        return Ok(None);
    }

    // The outline in pixels, through the shared projection; dense where the lens bends edges.
    let project = |p: &Vector3<f64>| k.project(&Point3::from(*p));
    let mut outline: Vec<Point2<f64>> = Vec::with_capacity(poly.len() * 8);
    for (i, a) in poly.iter().enumerate() {
        let b = &poly[(i + 1) % poly.len()];
        let (Some(pa), Some(pb)) = (project(&a.p), project(&b.p)) else {
            return Ok(None);
        };
        let steps = if frame.lens.map.is_some() {
            ((pb - pa).norm() / OUTLINE_STEP_PX)
                .ceil()
                .clamp(1.0, 256.0) as usize
        } else {
            1
        };
        outline.push(pa);
        for s in 1..steps {
            let t = s as f64 / steps as f64;
            if let Some(p) = project(&(a.p + (b.p - a.p) * t)) {
                outline.push(p);
            }
        }
    }
    let (w, h) = (frame.camera.width as i32, frame.camera.height as i32);
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for p in &outline {
        (x0, y0, x1, y1) = (x0.min(p.x), y0.min(p.y), x1.max(p.x), y1.max(p.y));
    }
    let rx0 = ((x0.floor() as i32) - 1).clamp(0, w);
    let ry0 = ((y0.floor() as i32) - 1).clamp(0, h);
    let rx1 = ((x1.ceil() as i32) + 2).clamp(0, w);
    let ry1 = ((y1.ceil() as i32) + 2).clamp(0, h);
    if rx1 <= rx0 || ry1 <= ry0 {
        return Ok(None);
    }
    // Every pixel this face may change lies in here.
    let bbox = Rect::new(rx0, ry0, rx1 - rx0, ry1 - ry0);
    let to_poly = |ox: i32, oy: i32| -> CvVector<CvVector<Point>> {
        let scale = f64::from(1 << POLY_SHIFT);
        let pts: CvVector<Point> = outline
            .iter()
            .map(|p| {
                Point::new(
                    ((p.x - f64::from(ox)) * scale).round() as i32,
                    ((p.y - f64::from(oy)) * scale).round() as i32,
                )
            })
            .collect();
        CvVector::from_iter([pts])
    };
    let factor = shade(face);

    if let Texture::Solid { rgb } = face.texture {
        let c = |v: u8| (f64::from(v) * factor).min(255.0);
        let colour = Scalar::new(c(rgb[2]), c(rgb[1]), c(rgb[0]), 0.0);
        imgproc::fill_poly(
            img,
            &to_poly(0, 0),
            colour,
            imgproc::LINE_8,
            POLY_SHIFT,
            Point::new(0, 0),
        )
        .op("fillPoly")?;
        return Ok(Some(bbox));
    }

    let tex = textures.get(face)?;
    // Mip level: texels of level 0 per screen pixel, from the visible part's two areas.
    let tex_area = shoelace(poly.iter().map(|v| v.ab)) * tex.ppm * tex.ppm;
    let screen_area = shoelace(outline.iter().map(|p| [p.x, p.y])).max(1e-9);
    let minification = (tex_area / screen_area).sqrt();
    let level = if minification >= 2.0 {
        (minification.log2().floor() as usize).min(tex.levels.len() - 1)
    } else {
        0
    };
    let s = 0.5f64.powi(level as i32);
    // Plane (a, b, 1) -> texel of `level`; texel centres at integers.
    let plane_to_tex = Matrix3::new(
        s * tex.ppm,
        0.0,
        s * (f64::from(tex.width) / 2.0 - 0.5),
        0.0,
        -s * tex.ppm,
        s * (f64::from(tex.height) / 2.0 - 0.5),
        0.0,
        0.0,
        1.0,
    );
    // Ray (x, y, 1) in the camera frame -> plane (a, b, 1): inverse of [u v centre].
    let plane = Matrix3::from_columns(&[face.u, face.v, face.centre]);
    let Some(ray_to_plane) = plane.try_inverse() else {
        return Ok(Some(bbox)); // The plane passes through the camera centre: seen edge-on.
    };
    let ray_to_tex = plane_to_tex * ray_to_plane;
    // The texels the visible part samples (bilinear neighbours and the outline's chords
    // included), drawn if they are not yet.
    let (mut t0, mut t1) = ([f64::MAX; 2], [f64::MIN; 2]);
    for v in &poly {
        let t = [
            v.ab[0] * tex.ppm + f64::from(tex.width) / 2.0 - 0.5,
            -v.ab[1] * tex.ppm + f64::from(tex.height) / 2.0 - 0.5,
        ];
        t0 = [t0[0].min(t[0]), t0[1].min(t[1])];
        t1 = [t1[0].max(t[0]), t1[1].max(t[1])];
    }
    let margin = f64::from(4 * (1 << level) + 2);
    let (nx, ny) = ((t0[0] - margin).floor(), (t0[1] - margin).floor());
    let need = Rect::new(
        nx.clamp(-1e6, 1e6) as i32,
        ny.clamp(-1e6, 1e6) as i32,
        ((t1[0] + margin).ceil() - nx).clamp(1.0, 2e6) as i32,
        ((t1[1] + margin).ceil() - ny).clamp(1.0, 2e6) as i32,
    );
    tex.ensure(level, need)?;
    let Some(source) = tex.levels.get(level) else {
        return Err(invalid("texture".into(), "mip level out of range"));
    };
    // Image pixel -> texel without distortion: one homography (the ROI offset is added per
    // strip); with distortion, normalised ray -> texel, applied to the undistortion map.
    let pixel_to_tex = match &frame.lens.map {
        Some(_) => None,
        None => Some(
            ray_to_tex
                * Matrix3::new(
                    1.0 / k.fx,
                    0.0,
                    -k.cx / k.fx,
                    0.0,
                    1.0 / k.fy,
                    -k.cy / k.fy,
                    0.0,
                    0.0,
                    1.0,
                ),
        ),
    };
    let ray_to_tex = mat3(&ray_to_tex)?;

    // Horizontal strips, each only as wide as the outline within it, so that a face crossing
    // the image diagonally does not warp its whole bounding box.
    let mut strip_y = ry0;
    while strip_y < ry1 {
        let strip_end = (strip_y + STRIP_ROWS).min(ry1);
        let span = outline_span(
            &outline,
            f64::from(strip_y) - 1.0,
            f64::from(strip_end) + 1.0,
        );
        let y = strip_y;
        strip_y = strip_end;
        let Some((sx0, sx1)) = span else { continue };
        let x = ((sx0.floor() as i32) - 1).clamp(0, w);
        let x_end = ((sx1.ceil() as i32) + 2).clamp(0, w);
        if x_end <= x {
            continue;
        }
        let rect = Rect::new(x, y, x_end - x, strip_end - y);
        let mut warped = scratch.warped.roi_mut(rect).op("roi")?;
        match (&frame.lens.map, &pixel_to_tex) {
            (Some(map), _) => {
                let rays = map.roi(rect).op("roi")?;
                let mut tex_map = scratch.map.roi_mut(rect).op("roi")?;
                core::perspective_transform(&rays, &mut tex_map, &ray_to_tex)
                    .op("perspectiveTransform")?;
                imgproc::remap(
                    source,
                    &mut warped,
                    &tex_map,
                    &core::no_array(),
                    imgproc::INTER_LINEAR,
                    tex.border,
                    Scalar::all(0.0),
                )
                .op("remap")?;
            }
            (None, Some(pixel_to_tex)) => {
                let roi_to_pixel = Matrix3::new(
                    1.0,
                    0.0,
                    f64::from(x),
                    0.0,
                    1.0,
                    f64::from(y),
                    0.0,
                    0.0,
                    1.0,
                );
                imgproc::warp_perspective(
                    source,
                    &mut warped,
                    &mat3(&(pixel_to_tex * roi_to_pixel))?,
                    rect.size(),
                    imgproc::INTER_LINEAR | imgproc::WARP_INVERSE_MAP,
                    tex.border,
                    Scalar::all(0.0),
                )
                .op("warpPerspective")?;
            }
            (None, None) => return Ok(Some(bbox)),
        }
        let mut mask = scratch.mask.roi_mut(rect).op("roi")?;
        mask.set_to(&Scalar::all(0.0), &core::no_array())
            .op("setTo")?;
        imgproc::fill_poly(
            &mut mask,
            &to_poly(x, y),
            Scalar::all(255.0),
            imgproc::LINE_8,
            POLY_SHIFT,
            Point::new(0, 0),
        )
        .op("fillPoly")?;
        let mut shaded = scratch.shaded.roi_mut(rect).op("roi")?;
        warped
            .convert_to(&mut shaded, -1, factor, 0.0)
            .op("convertTo")?;
        let mut target = img.roi_mut(rect).op("roi")?;
        shaded.copy_to_masked(&mut target, &mask).op("copyTo")?;
    }
    Ok(Some(bbox))
}

/// The x extent of a closed outline within the band lo <= y <= hi, if it enters the band.
fn outline_span(outline: &[Point2<f64>], lo: f64, hi: f64) -> Option<(f64, f64)> {
    let mut span: Option<(f64, f64)> = None;
    let mut grow = |x: f64| {
        span = Some(span.map_or((x, x), |(a, b)| (a.min(x), b.max(x))));
    };
    for (i, p) in outline.iter().enumerate() {
        let q = outline[(i + 1) % outline.len()];
        if (p.y < lo && q.y < lo) || (p.y > hi && q.y > hi) {
            continue;
        }
        // The part of the edge inside the band: its endpoints bound the polygon's x there.
        let at = |y: f64| {
            if (q.y - p.y).abs() < 1e-12 {
                p.x
            } else {
                p.x + (q.x - p.x) * ((y - p.y) / (q.y - p.y)).clamp(0.0, 1.0)
            }
        };
        let (ya, yb) = (p.y.clamp(lo, hi), q.y.clamp(lo, hi));
        grow(at(ya));
        grow(at(yb));
    }
    span
}

fn mat3(m: &Matrix3<f64>) -> Result<Mat, RenderError> {
    let rows: [[f64; 3]; 3] = [0, 1, 2].map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)]]);
    Mat::from_slice_2d(&rows).op("Mat::from_slice_2d")
}

/// Full-frame scratch buffers; faces use ROIs of them, so nothing is allocated per face.
#[derive(Default)]
struct Scratch {
    size: (i32, i32),
    warped: Mat,
    shaded: Mat,
    mask: Mat,
    map: Mat,
}

impl Scratch {
    fn ensure(&mut self, w: i32, h: i32) -> Result<(), RenderError> {
        if self.size == (w, h) {
            return Ok(());
        }
        let zero = Scalar::all(0.0);
        self.warped = Mat::new_rows_cols_with_default(h, w, core::CV_8UC3, zero).op("Mat::new")?;
        self.shaded = Mat::new_rows_cols_with_default(h, w, core::CV_8UC3, zero).op("Mat::new")?;
        self.mask = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, zero).op("Mat::new")?;
        self.map = Mat::new_rows_cols_with_default(h, w, core::CV_32FC2, zero).op("Mat::new")?;
        self.size = (w, h);
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// Lens: the view frustum and, when the lens distorts, the per-pixel undistortion map

/// What a camera's intrinsics imply for drawing, cached while they stay the same.
struct Lens {
    intrinsics: Intrinsics,
    size: (u32, u32),
    /// Normalised (undistorted) x/z, y/z bounds of the image plus a margin:
    /// [xmin, xmax, ymin, ymax].
    bounds: [f64; 4],
    /// Per pixel, the undistorted normalised ray (x/z, y/z) that [`Intrinsics::project`] sends
    /// to that pixel, as CV_32FC2; `None` without distortion.
    map: Option<Mat>,
}

impl Lens {
    fn fits(&self, cam: &Camera) -> bool {
        self.intrinsics == cam.intrinsics && self.size == (cam.width, cam.height)
    }

    fn new(cam: &Camera) -> Result<Self, RenderError> {
        let k = cam.intrinsics;
        let (w, h) = (cam.width, cam.height);
        let distorted = k.distortion.iter().any(|&d| d != 0.0);
        let mut bounds = [f64::MAX, f64::MIN, f64::MAX, f64::MIN];
        let mut grow = |x: f64, y: f64| {
            bounds = [
                bounds[0].min(x),
                bounds[1].max(x),
                bounds[2].min(y),
                bounds[3].max(y),
            ];
        };
        let map = if distorted {
            let mut map = Mat::new_rows_cols_with_default(
                h as i32,
                w as i32,
                core::CV_32FC2,
                Scalar::all(0.0),
            )
            .op("Mat::new")?;
            // Rows are independent (each starts from the linear guess): split over threads.
            let cells = map.data_typed_mut::<Vec2f>().op("Mat::data_typed_mut")?;
            let threads = worker_threads();
            let rows_per = (h as usize).div_ceil(threads).max(1);
            let parts: Vec<Result<[f64; 4], RenderError>> = std::thread::scope(|scope| {
                let workers: Vec<_> = cells
                    .chunks_mut(rows_per * w as usize)
                    .enumerate()
                    .map(|(i, chunk)| {
                        let k = &k;
                        scope.spawn(move || undistort_rows(k, w, h, (i * rows_per) as u32, chunk))
                    })
                    .collect();
                workers
                    .into_iter()
                    .map(|t| {
                        t.join().unwrap_or_else(|_| {
                            Err(invalid("lens map".into(), "a worker thread panicked"))
                        })
                    })
                    .collect()
            });
            // The first failing pixel in row order is the one reported.
            for part in parts {
                let b = part?;
                grow(b[0], b[2]);
                grow(b[1], b[3]);
            }
            Some(map)
        } else {
            for (u, v) in [(-0.5, -0.5), (f64::from(w) - 0.5, f64::from(h) - 0.5)] {
                grow((u - k.cx) / k.fx, (v - k.cy) / k.fy);
            }
            None
        };
        // Margin: 2 % of the span plus 4 px, so outlines reach a little past the border.
        let mx = 0.02 * (bounds[1] - bounds[0]) + 4.0 / k.fx;
        let my = 0.02 * (bounds[3] - bounds[2]) + 4.0 / k.fy;
        let bounds = [
            bounds[0] - mx,
            bounds[1] + mx,
            bounds[2] - my,
            bounds[3] + my,
        ];
        if distorted {
            // Outline points out to the frustum's corners must project monotonically, or a
            // face's mask could land on the wrong pixels: d(r·R(r))/dr > 0 up to there.
            let [k1, k2, _, _, k3] = k.distortion;
            let r2_max = [bounds[0], bounds[1]]
                .iter()
                .flat_map(|x| [bounds[2], bounds[3]].map(|y| x * x + y * y))
                .fold(0.0, f64::max);
            let fold = (0..=256).map(|i| r2_max * f64::from(i) / 256.0).find(|r2| {
                1.0 + 3.0 * k1 * r2 + 5.0 * k2 * r2 * r2 + 7.0 * k3 * r2 * r2 * r2 <= 0.0
            });
            if let Some(r2) = fold {
                return Err(RenderError::Distortion {
                    distortion: k.distortion,
                    reason: format!(
                        "the radial model folds back at r = {:.3} (x/z, y/z), inside the view",
                        r2.sqrt()
                    ),
                });
            }
        }
        Ok(Self {
            intrinsics: k,
            size: (w, h),
            bounds,
            map,
        })
    }
}

/// Threads for the one-off parallel work of the renderer (the lens map, texture tiles): one per
/// core, at most 4.
fn worker_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get().clamp(1, 4))
}

/// Fills `cells` (whole rows of a `w` × `h` map from row `v0` on) with the undistorted ray of
/// each pixel; returns the bounds [xmin, xmax, ymin, ymax] of the rays on the image's border.
fn undistort_rows(
    k: &Intrinsics,
    w: u32,
    h: u32,
    v0: u32,
    cells: &mut [Vec2f],
) -> Result<[f64; 4], RenderError> {
    let mut bounds = [f64::MAX, f64::MIN, f64::MAX, f64::MIN];
    for (dv, row) in cells.chunks_mut(w as usize).enumerate() {
        let v = v0 + dv as u32;
        let mut guess = ((-k.cx) / k.fx, (f64::from(v) - k.cy) / k.fy);
        for (u, cell) in row.iter_mut().enumerate() {
            let u = u as u32;
            // Start from the neighbour's solution: Newton then converges in 2–3 steps.
            let (x, y) = undistort(k, f64::from(u), f64::from(v), guess).ok_or_else(|| {
                RenderError::Distortion {
                    distortion: k.distortion,
                    reason: format!("not invertible at pixel ({u}, {v})"),
                }
            })?;
            guess = (x, y);
            *cell = Vec2f::from([x as f32, y as f32]);
            if u == 0 || v == 0 || u == w - 1 || v == h - 1 {
                bounds = [
                    bounds[0].min(x),
                    bounds[1].max(x),
                    bounds[2].min(y),
                    bounds[3].max(y),
                ];
            }
        }
    }
    Ok(bounds)
}

/// The normalised ray (x/z, y/z) that `k.project` sends to pixel (u, v): Newton's method on the
/// Brown–Conrady model, checked against `k.project` itself to 1e-3 px. `None` if it does not
/// converge there.
fn undistort(k: &Intrinsics, u: f64, v: f64, start: (f64, f64)) -> Option<(f64, f64)> {
    let [k1, k2, p1, p2, k3] = k.distortion;
    let (xd, yd) = ((u - k.cx) / k.fx, (v - k.cy) / k.fy);
    let (mut x, mut y) = start;
    for _ in 0..50 {
        let r2 = x * x + y * y;
        let radial = 1.0 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2;
        let dradial = k1 + 2.0 * k2 * r2 + 3.0 * k3 * r2 * r2; // d(radial)/d(r²)
        let fx = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x) - xd;
        let fy = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y - yd;
        let j11 = radial + 2.0 * x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x;
        let j12 = 2.0 * x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y;
        let j22 = radial + 2.0 * y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x;
        let det = j11 * j22 - j12 * j12;
        if !det.is_finite() || det.abs() < 1e-12 {
            return None;
        }
        let (dx, dy) = ((j22 * fx - j12 * fy) / det, (j11 * fy - j12 * fx) / det);
        x -= dx;
        y -= dy;
        // Quadratic convergence: after a step this small the error is ~1e-10 (1e-7 px), far
        // inside the check below.
        if dx.abs() < 1e-5 && dy.abs() < 1e-5 {
            break;
        }
    }
    let p = k.project(&Point3::new(x, y, 1.0))?;
    ((p.x - u).abs() < 1e-3 && (p.y - v).abs() < 1e-3).then_some((x, y))
}

// ---------------------------------------------------------------------------------------------
// Textures

/// Side of a texture tile, level-0 texels. Pattern textures with a side above
/// [`TILED_MIN_SIDE`] are drawn tile by tile as the camera first sees each part (a desk of which
/// the camera sees a fifth costs a fifth).
const TILE_PX: i32 = 256;
/// Pattern textures with both sides at most this are drawn whole on first use.
const TILED_MIN_SIDE: i32 = 1024;
/// Highest mip level drawn per tile; a face that needs a coarser level (a large surface far
/// away) gets its texture drawn whole, once.
const MAX_TILED_LEVEL: usize = 3;

/// A generated texture: level 0 and its mip pyramid (each level half the previous, texel i of
/// level l+1 centred on texel 2i of level l). A large pattern is drawn lazily: each tile of each
/// level when a face first samples it, from the pattern's marks alone, so that a texel's value
/// does not depend on which frames were drawn before.
struct TextureImage {
    /// One image per level; for a lazily drawn texture, empty until a tile of the level is
    /// drawn, then full size with undrawn tiles black.
    levels: Vec<Mat>,
    /// Level-0 texels per metre.
    ppm: f64,
    /// Level-0 size, texels; centred on the face (it may extend past the face's edges).
    width: i32,
    height: i32,
    /// OpenCV border mode used when sampling (wrap for repeating patterns).
    border: i32,
    /// What is still to be drawn of a lazily drawn texture; `None` once the texture is whole.
    lazy: Option<LazyTexture>,
}

/// The pattern of a lazily drawn texture and which tiles of which level are drawn.
struct LazyTexture {
    pattern: PatternMarks,
    /// Level sizes (level 0 first), texels.
    sizes: Vec<Size>,
    cols: i32,
    rows: i32,
    /// Per level, per tile (row-major): drawn yet?
    ready: Vec<Vec<bool>>,
}

/// Sizes of a mip pyramid as [`imgproc::pyr_down`] makes it, down to the first level with a
/// side under 32 texels.
fn pyramid_sizes(width: i32, height: i32) -> Vec<Size> {
    let mut sizes = vec![Size::new(width, height)];
    while let Some(&last) = sizes.last() {
        if last.width < 32 || last.height < 32 {
            break;
        }
        sizes.push(Size::new((last.width + 1) / 2, (last.height + 1) / 2));
    }
    sizes
}

/// `base` and its mip pyramid.
fn pyramid(base: Mat) -> Result<Vec<Mat>, RenderError> {
    let mut levels = vec![base];
    while let Some(last) = levels.last() {
        if last.cols() < 32 || last.rows() < 32 {
            break;
        }
        let mut next = Mat::default();
        imgproc::pyr_down(last, &mut next, Size::default(), core::BORDER_DEFAULT).op("pyrDown")?;
        levels.push(next);
    }
    Ok(levels)
}

impl TextureImage {
    /// Makes sure that the texels of `level` covering `need` (a rectangle in level-0 texels;
    /// past the edges of a repeating texture it wraps) are drawn.
    fn ensure(&mut self, level: usize, need: Rect) -> Result<(), RenderError> {
        let Some(lazy) = self.lazy.as_mut() else {
            return Ok(());
        };
        if level > MAX_TILED_LEVEL {
            let full = pattern_image(&lazy.pattern, self.width, self.height)?;
            self.levels = pyramid(full)?;
            self.lazy = None;
            return Ok(());
        }
        let (Some(size), Some(ready), Some(image)) = (
            lazy.sizes.get(level).copied(),
            lazy.ready.get_mut(level),
            self.levels.get_mut(level),
        ) else {
            return Err(invalid("texture".into(), "mip level out of range"));
        };
        if image.empty() {
            *image = Mat::new_rows_cols_with_default(
                size.height,
                size.width,
                core::CV_8UC3,
                Scalar::all(0.0),
            )
            .op("Mat::new")?;
        }
        let wrap = self.border == core::BORDER_WRAP;
        let span = |lo: i32, len: i32, side: i32, tiles: i32| {
            if wrap && (lo < 0 || lo + len > side) {
                (0, tiles - 1)
            } else {
                (
                    (lo.max(0) / TILE_PX).min(tiles - 1),
                    ((lo + len - 1).clamp(0, side - 1) / TILE_PX).min(tiles - 1),
                )
            }
        };
        let (tx0, tx1) = span(need.x, need.width, self.width, lazy.cols);
        let (ty0, ty1) = span(need.y, need.height, self.height, lazy.rows);
        let mut missing = Vec::new();
        for ty in ty0..=ty1 {
            for tx in tx0..=tx1 {
                if let Some(done) = ready.get_mut((ty * lazy.cols + tx) as usize) {
                    if !*done {
                        missing.push((tx, ty));
                        *done = true;
                    }
                }
            }
        }
        if missing.is_empty() {
            return Ok(());
        }
        // Tiles are independent: drawn on every core (the first frame of a session waits for
        // them), then copied in.
        let (pattern, width, height) = (&lazy.pattern, self.width, self.height);
        let threads = worker_threads().min(missing.len());
        let per = missing.len().div_ceil(threads);
        let drawn: Vec<Result<Vec<(Rect, Mat)>, RenderError>> = std::thread::scope(|scope| {
            let workers: Vec<_> = missing
                .chunks(per)
                .map(|tiles| {
                    scope.spawn(move || {
                        tiles
                            .iter()
                            .map(|&(tx, ty)| tile_patch(pattern, width, height, level, tx, ty))
                            .collect::<Result<Vec<_>, _>>()
                    })
                })
                .collect();
            workers
                .into_iter()
                .map(|t| {
                    t.join().unwrap_or_else(|_| {
                        Err(invalid("texture".into(), "a tile thread panicked"))
                    })
                })
                .collect()
        });
        for part in drawn {
            for (dst, patch) in part? {
                let mut to = image.roi_mut(dst).op("roi")?;
                patch.copy_to(&mut to).op("copyTo")?;
            }
        }
        Ok(())
    }
}

/// Tile (`tx`, `ty`) of mip `level` of a `width` × `height` pattern: where it goes in that
/// level and its texels. The tile plus a margin is drawn at level 0 from the pattern's marks and
/// reduced with the same `pyrDown` steps as the whole pyramid. The margin is a multiple of
/// 2^level (so the reduced texels line up with the whole pyramid's) and wider than what the
/// edge of the drawn patch disturbs (drawing clipped there, then the reflected border of each
/// reduction: under 3 texels of each level).
fn tile_patch(
    pattern: &PatternMarks,
    width: i32,
    height: i32,
    level: usize,
    tx: i32,
    ty: i32,
) -> Result<(Rect, Mat), RenderError> {
    let scale = 1i32 << level;
    let margin = 16 + 4 * scale;
    let tile =
        Rect::new(tx * TILE_PX, ty * TILE_PX, TILE_PX, TILE_PX) & Rect::new(0, 0, width, height);
    let x0 = (tile.x - margin).max(0);
    let y0 = (tile.y - margin).max(0);
    let x1 = (tile.x + tile.width + margin).min(width);
    let y1 = (tile.y + tile.height + margin).min(height);
    let mut patch = Mat::new_rows_cols_with_default(y1 - y0, x1 - x0, core::CV_8UC3, pattern.base)
        .op("Mat::new")?;
    draw_marks(pattern, &mut patch, Point::new(x0, y0))?;
    for _ in 0..level {
        let mut next = Mat::default();
        imgproc::pyr_down(&patch, &mut next, Size::default(), core::BORDER_DEFAULT)
            .op("pyrDown")?;
        patch = next;
    }
    // The tile at `level`, in that level's texels and in the reduced patch's.
    let level_w = (width + scale - 1) / scale;
    let level_h = (height + scale - 1) / scale;
    let (lx0, ly0) = (tile.x / scale, tile.y / scale);
    let lx1 = ((tile.x + tile.width + scale - 1) / scale).min(level_w);
    let ly1 = ((tile.y + tile.height + scale - 1) / scale).min(level_h);
    let dst = Rect::new(lx0, ly0, lx1 - lx0, ly1 - ly0);
    let src = Rect::new(lx0 - x0 / scale, ly0 - y0 / scale, dst.width, dst.height);
    let texels = patch.roi(src).op("roi")?.try_clone().op("Mat::clone")?;
    Ok((dst, texels))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum TextureKey {
    Pattern {
        seed: u64,
        rgb: [u8; 3],
        contrast_bits: u64,
        width: i32,
        height: i32,
    },
    Checkerboard {
        cols: u32,
        rows: u32,
        square_px: i32,
        width: i32,
        height: i32,
    },
}

#[derive(Default)]
struct TextureCache {
    map: HashMap<TextureKey, TextureImage>,
    bytes: usize,
}

impl TextureCache {
    /// The texture of `face` (not Solid), created on first use: whole for small patterns and
    /// checkerboards, tile by tile ([`TextureImage::ensure`]) for large patterns.
    fn get(&mut self, face: &Face<'_>) -> Result<&mut TextureImage, RenderError> {
        let (fw, fh) = (2.0 * face.half[0], 2.0 * face.half[1]);
        let (key, ppm) = match *face.texture {
            Texture::Solid { .. } => {
                return Err(invalid(
                    "texture".into(),
                    "a solid face has no texture image",
                ))
            }
            Texture::Pattern {
                seed,
                rgb,
                contrast,
            } => {
                // 2 spare texels each side so samples on the face stay inside; repeat past 4 m.
                let side = |m: f64| {
                    let px = (m * PATTERN_PPM).ceil() + 4.0;
                    if px > f64::from(PATTERN_TILE_PX) {
                        PATTERN_TILE_PX
                    } else {
                        px as i32
                    }
                };
                let key = TextureKey::Pattern {
                    seed: mix(seed ^ face.salt.wrapping_mul(0xA076_1D64_78BD_642F)),
                    rgb,
                    contrast_bits: contrast.to_bits(),
                    width: side(fw),
                    height: side(fh),
                };
                (key, PATTERN_PPM)
            }
            Texture::Checkerboard {
                cols,
                rows,
                square_m,
            } => {
                let mut square_px = CHECKER_SQUARE_PX;
                loop {
                    let ppm = f64::from(square_px) / square_m;
                    // Board centred, white around it out to the face's edges plus 2 texels.
                    let side = |n: u32, m: f64| {
                        let board = f64::from(n) * f64::from(square_px);
                        let border = (((m * ppm - board) / 2.0).ceil()).max(0.0) + 2.0;
                        board + 2.0 * border
                    };
                    let (tw, th) = (side(cols, fw), side(rows, fh));
                    let limit = f64::from(MAX_TEXTURE_SIDE);
                    if tw <= limit && th <= limit {
                        let key = TextureKey::Checkerboard {
                            cols,
                            rows,
                            square_px,
                            width: tw as i32,
                            height: th as i32,
                        };
                        break (key, ppm);
                    }
                    if square_px <= 2 {
                        return Err(invalid(
                            "checkerboard".into(),
                            "quad too large for its squares (texture over 8192 texels)",
                        ));
                    }
                    square_px /= 2;
                }
            }
        };
        if !self.map.contains_key(&key) {
            let (width, height, border, levels, lazy) = match key {
                TextureKey::Pattern {
                    seed,
                    rgb,
                    contrast_bits,
                    width,
                    height,
                } => {
                    let marks = pattern_marks(
                        seed,
                        rgb,
                        f64::from_bits(contrast_bits),
                        width,
                        height,
                        PATTERN_PPM,
                    )?;
                    let border = if width == PATTERN_TILE_PX || height == PATTERN_TILE_PX {
                        core::BORDER_WRAP
                    } else {
                        core::BORDER_REPLICATE
                    };
                    if width > TILED_MIN_SIDE || height > TILED_MIN_SIDE {
                        let sizes = pyramid_sizes(width, height);
                        let (cols, rows) = (
                            (width + TILE_PX - 1) / TILE_PX,
                            (height + TILE_PX - 1) / TILE_PX,
                        );
                        let lazy = LazyTexture {
                            ready: vec![vec![false; (cols * rows) as usize]; sizes.len()],
                            pattern: marks,
                            sizes,
                            cols,
                            rows,
                        };
                        let levels = vec![Mat::default(); lazy.sizes.len()];
                        (width, height, border, levels, Some(lazy))
                    } else {
                        let levels = pyramid(pattern_image(&marks, width, height)?)?;
                        (width, height, border, levels, None)
                    }
                }
                TextureKey::Checkerboard {
                    cols,
                    rows,
                    square_px,
                    width,
                    height,
                } => {
                    let levels = pyramid(checkerboard(cols, rows, square_px, width, height)?)?;
                    (width, height, core::BORDER_REPLICATE, levels, None)
                }
            };
            let bytes: usize = pyramid_sizes(width, height)
                .iter()
                .map(|s| s.width as usize * s.height as usize * 3)
                .sum();
            if self.bytes + bytes > TEXTURE_CACHE_BYTES {
                self.map.clear();
                self.bytes = 0;
            }
            self.bytes += bytes;
            self.map.insert(
                key,
                TextureImage {
                    levels,
                    ppm,
                    width,
                    height,
                    border,
                    lazy,
                },
            );
        }
        self.map
            .get_mut(&key)
            .ok_or(invalid("texture".into(), "cache lost an entry"))
    }
}

/// A black/white checkerboard of `cols` × `rows` squares of `square_px` texels, centred, with
/// white around it. Square (0, 0) (texture top-left, local −x/+y) is black.
fn checkerboard(
    cols: u32,
    rows: u32,
    square_px: i32,
    width: i32,
    height: i32,
) -> Result<Mat, RenderError> {
    let mut m = Mat::new_rows_cols_with_default(height, width, core::CV_8UC3, Scalar::all(255.0))
        .op("Mat::new")?;
    let ox = (width - cols as i32 * square_px) / 2;
    let oy = (height - rows as i32 * square_px) / 2;
    for r in 0..rows as i32 {
        for c in 0..cols as i32 {
            if (r + c) % 2 == 0 {
                let sq = Rect::new(ox + c * square_px, oy + r * square_px, square_px, square_px);
                imgproc::rectangle(&mut m, sq, Scalar::all(0.0), -1, imgproc::LINE_8, 0)
                    .op("rectangle")?;
            }
        }
    }
    Ok(m)
}

/// SplitMix64 (Steele, Lea & Flood 2014): small, fast, and the same numbers on every platform.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        mix(self.0)
    }

    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
}

/// SplitMix64's finaliser: a bijective 64-bit mix.
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// One mark of a pattern, in level-0 texels.
enum Mark {
    Ellipse {
        centre: Point,
        axes: Size,
        angle: f64,
    },
    Line {
        a: Point,
        b: Point,
        thickness: i32,
    },
    Rectangle {
        rect: Rect,
        thickness: i32,
    },
    Text {
        text: String,
        origin: Point,
        font: i32,
        scale: f64,
        thickness: i32,
    },
}

/// A mark where it is drawn (a mark that crosses the seam of a repeating texture is placed on
/// both sides), with its colour and the rectangle that holds every texel it touches.
struct Placed {
    mark: Mark,
    colour: Scalar,
    bounds: Rect,
}

/// A pattern texture as marks over a base colour, in drawing order.
struct PatternMarks {
    base: Scalar,
    marks: Vec<Placed>,
}

/// The marks of a deterministic surface around `rgb`: blobs, strokes, print-like text, labels
/// and bar codes, sized in millimetres so that a box and a belt look alike at the same
/// distance, with plenty of corners for FAST/ORB and edges for Edge Boxes. A side of
/// `PATTERN_TILE_PX` repeats seamlessly (marks crossing it are placed on both sides).
fn pattern_marks(
    seed: u64,
    rgb: [u8; 3],
    contrast: f64,
    width: i32,
    height: i32,
    ppm: f64,
) -> Result<PatternMarks, RenderError> {
    let base = [f64::from(rgb[2]), f64::from(rgb[1]), f64::from(rgb[0])];
    let mut rng = SplitMix64(seed);
    let mm = ppm / 1000.0; // texels per millimetre
    let area_m2 = f64::from(width) * f64::from(height) / (ppm * ppm);
    let count = |per_m2: f64| ((area_m2 * per_m2).round() as usize).clamp(1, 20_000);
    let luminance = (0.114 * base[0] + 0.587 * base[1] + 0.299 * base[2]) / 255.0;
    let ink = |rng: &mut SplitMix64, strength: (f64, f64)| {
        let amount = contrast * rng.range(strength.0, strength.1);
        let darker = rng.unit() < 0.25 + 0.7 * luminance;
        let c = base.map(|b| {
            if darker {
                b * (1.0 - amount)
            } else {
                b + (255.0 - b) * amount
            }
        });
        Scalar::new(c[0], c[1], c[2], 0.0)
    };
    let wrap_x = width == PATTERN_TILE_PX;
    let wrap_y = height == PATTERN_TILE_PX;
    let mut offsets = Vec::with_capacity(9);
    for dy in [0, -height, height] {
        for dx in [0, -width, width] {
            if (dx == 0 || wrap_x) && (dy == 0 || wrap_y) {
                offsets.push(Point::new(dx, dy));
            }
        }
    }
    let at = |rng: &mut SplitMix64| {
        Point::new(
            (rng.unit() * f64::from(width)) as i32,
            (rng.unit() * f64::from(height)) as i32,
        )
    };
    let px = |v_mm: f64| ((v_mm * mm).round() as i32).max(1);
    let texture = Rect::new(0, 0, width, height);
    let mut marks = Vec::new();
    // Places `mark` at every offset where it touches the texture; `bounds` is its box at
    // offset zero.
    let mut place = |mark: &dyn Fn(Point) -> Mark, colour: Scalar, bounds: Rect| {
        for &o in &offsets {
            let b = Rect::new(bounds.x + o.x, bounds.y + o.y, bounds.width, bounds.height);
            if (b & texture).area() > 0 {
                marks.push(Placed {
                    mark: mark(o),
                    colour,
                    bounds: b,
                });
            }
        }
    };
    // AA edges and rounding reach a texel or two past the geometry.
    let pad = |r: Rect, by: i32| Rect::new(r.x - by, r.y - by, r.width + 2 * by, r.height + 2 * by);

    // Soft blobs: stains, shadows of the weave.
    for _ in 0..count(40.0) {
        let c = at(&mut rng);
        let axes = Size::new(px(rng.range(8.0, 50.0)), px(rng.range(5.0, 30.0)));
        let angle = rng.range(0.0, 180.0);
        let colour = ink(&mut rng, (0.15, 0.5));
        let r = axes.width.max(axes.height);
        place(
            &|o| Mark::Ellipse {
                centre: c + o,
                axes,
                angle,
            },
            colour,
            pad(Rect::new(c.x - r, c.y - r, 2 * r + 1, 2 * r + 1), 3),
        );
    }
    // Strokes and scuffs.
    for _ in 0..count(25.0) {
        let a = at(&mut rng);
        let len = rng.range(20.0, 150.0) * mm;
        let dir = rng.range(0.0, std::f64::consts::TAU);
        let b = a + Point::new((len * dir.cos()) as i32, (len * dir.sin()) as i32);
        let thickness = px(rng.range(1.0, 4.0));
        let colour = ink(&mut rng, (0.4, 0.9));
        let bounds = Rect::new(
            a.x.min(b.x),
            a.y.min(b.y),
            (a.x - b.x).abs() + 1,
            (a.y - b.y).abs() + 1,
        );
        place(
            &|o| Mark::Line {
                a: a + o,
                b: b + o,
                thickness,
            },
            colour,
            pad(bounds, thickness + 3),
        );
    }
    // Labels: filled rectangles, some with a frame.
    for _ in 0..count(60.0) {
        let p = at(&mut rng);
        let size = Size::new(px(rng.range(4.0, 25.0)), px(rng.range(4.0, 18.0)));
        let colour = ink(&mut rng, (0.5, 1.0));
        let thickness = if rng.unit() < 0.3 { px(1.0) } else { -1 };
        let rect = Rect::new(p.x, p.y, size.width, size.height);
        place(
            &|o| Mark::Rectangle {
                rect: Rect::new(rect.x + o.x, rect.y + o.y, rect.width, rect.height),
                thickness,
            },
            colour,
            pad(rect, thickness.max(1) + 2),
        );
    }
    // Bar codes: runs of thin bars.
    for _ in 0..count(12.0) {
        let p = at(&mut rng);
        let bar_h = px(rng.range(8.0, 20.0));
        let colour = ink(&mut rng, (0.7, 1.0));
        let mut x = 0;
        for _ in 0..(6 + (rng.next_u64() % 10) as i32) {
            let bar_w = px(rng.range(0.6, 2.5));
            let rect = Rect::new(p.x + x, p.y, bar_w, bar_h);
            place(
                &|o| Mark::Rectangle {
                    rect: Rect::new(rect.x + o.x, rect.y + o.y, rect.width, rect.height),
                    thickness: -1,
                },
                colour,
                pad(rect, 2),
            );
            x += bar_w + px(rng.range(0.6, 2.5));
        }
    }
    // Print: short codes in a Hershey font (height of "A" at scale 1 is ~22 px).
    const GLYPHS: &[u8] = b"ABCDEFGHJKLMNPRSTUVWXYZ0123456789-/#";
    for _ in 0..count(200.0) {
        let p = at(&mut rng);
        let height_px = rng.range(5.0, 16.0) * mm;
        let n = 1 + (rng.next_u64() % 5) as usize;
        let text: String = (0..n)
            .map(|_| char::from(GLYPHS[(rng.next_u64() % GLYPHS.len() as u64) as usize]))
            .collect();
        let colour = ink(&mut rng, (0.6, 1.0));
        let thickness = (height_px / 7.0).round().max(1.0) as i32;
        let font = if rng.unit() < 0.5 {
            imgproc::FONT_HERSHEY_SIMPLEX
        } else {
            imgproc::FONT_HERSHEY_DUPLEX
        };
        let scale = height_px / 22.0;
        let mut baseline = 0;
        let size = imgproc::get_text_size(&text, font, scale, thickness, &mut baseline)
            .op("getTextSize")?;
        // The text's box from its bottom-left origin: up by its height, down by the baseline
        // (descenders), plus the stroke on every side.
        let bounds = Rect::new(
            p.x,
            p.y - size.height,
            size.width,
            size.height + baseline.max(0),
        );
        place(
            &|o| Mark::Text {
                text: text.clone(),
                origin: p + o,
                font,
                scale,
                thickness,
            },
            colour,
            pad(bounds, 2 * thickness + 4),
        );
    }
    Ok(PatternMarks {
        base: Scalar::new(base[0], base[1], base[2], 0.0),
        marks,
    })
}

/// Draws every mark of `pattern` that touches `patch`, which holds the texture's texels from
/// `origin` on.
fn draw_marks(pattern: &PatternMarks, patch: &mut Mat, origin: Point) -> Result<(), RenderError> {
    let area = Rect::new(origin.x, origin.y, patch.cols(), patch.rows());
    for placed in &pattern.marks {
        if (placed.bounds & area).area() <= 0 {
            continue;
        }
        let colour = placed.colour;
        let shift = |p: Point| p - origin;
        match &placed.mark {
            Mark::Ellipse {
                centre,
                axes,
                angle,
            } => imgproc::ellipse(
                patch,
                shift(*centre),
                *axes,
                *angle,
                0.0,
                360.0,
                colour,
                -1,
                imgproc::LINE_AA,
                0,
            )
            .op("ellipse")?,
            Mark::Line { a, b, thickness } => imgproc::line(
                patch,
                shift(*a),
                shift(*b),
                colour,
                *thickness,
                imgproc::LINE_AA,
                0,
            )
            .op("line")?,
            Mark::Rectangle { rect, thickness } => imgproc::rectangle(
                patch,
                Rect::new(
                    rect.x - origin.x,
                    rect.y - origin.y,
                    rect.width,
                    rect.height,
                ),
                colour,
                *thickness,
                imgproc::LINE_8,
                0,
            )
            .op("rectangle")?,
            Mark::Text {
                text,
                origin: at,
                font,
                scale,
                thickness,
            } => imgproc::put_text(
                patch,
                text,
                shift(*at),
                *font,
                *scale,
                colour,
                *thickness,
                imgproc::LINE_AA,
                false,
            )
            .op("putText")?,
        }
    }
    Ok(())
}

/// The whole texture of `pattern`, `width` × `height` texels.
fn pattern_image(pattern: &PatternMarks, width: i32, height: i32) -> Result<Mat, RenderError> {
    let mut m = Mat::new_rows_cols_with_default(height, width, core::CV_8UC3, pattern.base)
        .op("Mat::new")?;
    draw_marks(pattern, &mut m, Point::new(0, 0))?;
    Ok(m)
}

/// A deterministic surface around `rgb` (see [`pattern_marks`]), drawn whole.
#[cfg(test)]
fn pattern(
    seed: u64,
    rgb: [u8; 3],
    contrast: f64,
    width: i32,
    height: i32,
    ppm: f64,
) -> Result<Mat, RenderError> {
    pattern_image(
        &pattern_marks(seed, rgb, contrast, width, height, ppm)?,
        width,
        height,
    )
}

// ---------------------------------------------------------------------------------------------
// Sensor noise

/// Length of the noise table, samples (1 MiB): large beside a frame's row (at most
/// 3 × [`MAX_IMAGE_SIDE`] bytes), so that rows drawn at random offsets rarely overlap.
const NOISE_TABLE_LEN: usize = 1 << 20;

/// Gaussian sensor noise of one σ: a table of [`NOISE_TABLE_LEN`] independent samples, each
/// one of 65,536 equiprobable integer values (the normal quantiles round(σ·Φ⁻¹((i + ½)/65536)),
/// clamped to ±127 DN), drawn once with a SplitMix64 seeded by σ. A frame's rows each read the
/// table from an offset drawn from the frame's noise seed: every pixel's noise is one of the
/// table's independent samples, two pixels share a sample only when their rows' offsets happen
/// to line up (a chance of about 1 in 2^20 for a given pair of rows and columns), and
/// applying it is a streaming add that the compiler vectorises.
struct NoiseTable {
    sigma: f64,
    values: Vec<i8>,
}

impl NoiseTable {
    fn new(sigma: f64) -> Self {
        let quantiles: Vec<i8> = (0..65536u32)
            .map(|i| {
                let z = inverse_normal_cdf((f64::from(i) + 0.5) / 65536.0);
                (sigma * z).round().clamp(-127.0, 127.0) as i8
            })
            .collect();
        let mut rng = SplitMix64(mix(sigma.to_bits() ^ 0x6E6F_6973_6520_7462));
        let mut values = vec![0i8; NOISE_TABLE_LEN];
        for quad in values.chunks_exact_mut(4) {
            let r = rng.next_u64();
            for (k, v) in quad.iter_mut().enumerate() {
                *v = quantiles[((r >> (16 * k)) & 0xFFFF) as usize];
            }
        }
        Self { sigma, values }
    }

    /// The noise for one row of `len` bytes, from the frame's generator.
    fn row(&self, rng: &mut SplitMix64, len: usize) -> &[i8] {
        let span = (self.values.len().saturating_sub(len) + 1) as u64;
        let start = (rng.next_u64() % span) as usize;
        self.values.get(start..start + len).unwrap_or(&[])
    }
}

/// The camera's exposure of a frame: every byte of `src` (rows of `row_len` bytes) times the
/// illumination `gain`, rounded, plus the sensor noise seeded by the frame's seed, saturated
/// to 0..=255 into `dst`. Illumination is a global gain in the shading model, so the faces are
/// drawn at unit illumination and scaled here once, with the noise.
///
/// For gains in [0, 1.99) (every shipped scene: a few percent of drift) the product is
/// computed as s + s·(gain − 1) in 16-bit fixed point, gain − 1 to 1/16384 and the product to
/// 1/128 DN, which the compiler turns into vector multiplies; other gains take a scalar
/// floating-point path with the same rounding.
fn expose(
    src: &[u8],
    dst: &mut [u8],
    row_len: usize,
    gain: f32,
    noise: Option<(&NoiseTable, u64)>,
) {
    static ZEROS: [i8; 3 * MAX_IMAGE_SIDE as usize] = [0; 3 * MAX_IMAGE_SIDE as usize];
    let mut rng = noise.map(|(_, seed)| SplitMix64(mix(seed)));
    let fixed = (0.0..1.99).contains(&gain);
    // (gain − 1)·128 = hi + lo/128, hi in -128..=126, lo in 0..128.
    let d128 = (f64::from(gain) - 1.0) * 128.0;
    let mut hi = d128.floor();
    let mut lo = ((d128 - hi) * 128.0).round();
    if lo >= 128.0 {
        hi += 1.0;
        lo = 0.0;
    }
    let (hi, lo) = (hi.clamp(-128.0, 126.0) as i16, lo as i16);
    for (s, d) in src.chunks_exact(row_len).zip(dst.chunks_exact_mut(row_len)) {
        let n = match (&noise, &mut rng) {
            (Some((table, _)), Some(rng)) => table.row(rng, row_len),
            _ => ZEROS.get(..row_len).unwrap_or(&[]),
        };
        if fixed {
            expose_row_fixed(s, d, n, hi, lo);
        } else {
            for ((d, &s), &n) in d.iter_mut().zip(s).zip(n) {
                let v = (f32::from(s) * gain + 0.5).floor() + f32::from(n);
                *d = v.clamp(0.0, 255.0) as u8;
            }
        }
    }
}

/// One row of [`expose`] for gains in [0, 1.99), (gain − 1)·128 = `hi` + `lo`/128. Every
/// product and sum fits an i16 (s·hi in ±32640, s·lo/128 under 255), so the compiler
/// vectorises it with 16-bit multiplies.
fn expose_row_fixed(src: &[u8], dst: &mut [u8], noise: &[i8], hi: i16, lo: i16) {
    for ((d, &s), &n) in dst.iter_mut().zip(src).zip(noise) {
        let s = i16::from(s);
        // 128·s·(gain − 1), to within 1.
        let t = s * hi + ((s * lo) >> 7);
        let v = s + ((t + 64) >> 7) + i16::from(n);
        *d = v.clamp(0, 255) as u8;
    }
}

/// Φ⁻¹(p) for 0 < p < 1, Acklam's rational approximation (relative error < 1.2e-9).
fn inverse_normal_cdf(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    const P_LOW: f64 = 0.02425;
    if p < P_LOW {
        tail((-2.0 * p.ln()).sqrt())
    } else if p <= 1.0 - P_LOW {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera(distortion: [f64; 5]) -> Camera {
        Camera {
            intrinsics: Intrinsics {
                fx: 500.0,
                fy: 520.0,
                cx: 320.0,
                cy: 240.0,
                distortion,
            },
            width: 640,
            height: 480,
            world_to_camera: nalgebra::Isometry3::identity(),
        }
    }

    #[test]
    fn undistortion_map_is_the_inverse_of_project() {
        let cam = camera([-0.2, 0.05, 0.001, -0.002, 0.0]);
        let lens = Lens::new(&cam).unwrap();
        let map = lens.map.as_ref().unwrap();
        for (u, v) in [(0, 0), (639, 479), (320, 240), (17, 401), (600, 3)] {
            let ray = map.at_2d::<Vec2f>(v, u).unwrap();
            let p = cam
                .intrinsics
                .project(&Point3::new(f64::from(ray[0]), f64::from(ray[1]), 1.0))
                .unwrap();
            // f32 storage: a few thousandths of a pixel.
            assert!((p.x - f64::from(u)).abs() < 5e-3 && (p.y - f64::from(v)).abs() < 5e-3);
        }
        let corner = Point3::new(lens.bounds[0], lens.bounds[2], 1.0);
        let p = cam.intrinsics.project(&corner).unwrap();
        assert!(
            p.x < 0.0 && p.y < 0.0,
            "frustum must reach past the image corner"
        );
    }

    #[test]
    fn lens_that_folds_inside_the_view_is_an_error() {
        let cam = camera([-1.5, 0.0, 0.0, 0.0, 0.0]);
        assert!(matches!(
            Lens::new(&cam),
            Err(RenderError::Distortion { .. })
        ));
    }

    #[test]
    fn inverse_normal_cdf_matches_tabulated_quantiles() {
        assert!(inverse_normal_cdf(0.5).abs() < 1e-12);
        assert!((inverse_normal_cdf(0.975) - 1.959_963_985).abs() < 1e-8);
        assert!((inverse_normal_cdf(0.001) + 3.090_232_306).abs() < 1e-8);
    }

    #[test]
    fn noise_has_the_requested_sigma_and_no_bias() {
        let sigma = 3.0;
        let (w, h) = (300usize, 200usize);
        let src = vec![128u8; w * h * 3];
        let mut dst = vec![0u8; w * h * 3];
        let table = NoiseTable::new(sigma);
        expose(&src, &mut dst, w * 3, 1.0, Some((&table, 9)));
        let n = dst.len() as f64;
        let mean = dst.iter().map(|&b| f64::from(b)).sum::<f64>() / n;
        let var = dst
            .iter()
            .map(|&b| (f64::from(b) - mean).powi(2))
            .sum::<f64>()
            / n;
        // Rounding to integers adds 1/12 to the variance.
        let expected = (sigma * sigma + 1.0 / 12.0).sqrt();
        assert!((mean - 128.0).abs() < 0.02, "mean {mean}");
        assert!(
            (var.sqrt() - expected).abs() < 0.02 * expected,
            "sd {}",
            var.sqrt()
        );
        // Neighbouring pixels, rows and frames are uncorrelated.
        let z: Vec<f64> = dst.iter().map(|&b| f64::from(b) - mean).collect();
        let corr = |a: &[f64], b: &[f64]| {
            a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>() / (a.len() as f64 * var)
        };
        let row = w * 3;
        assert!(corr(&z[..z.len() - 3], &z[3..]).abs() < 0.01, "next pixel");
        assert!(
            corr(&z[..z.len() - row], &z[row..]).abs() < 0.01,
            "next row"
        );
        let mut next = vec![0u8; w * h * 3];
        expose(&src, &mut next, row, 1.0, Some((&table, 10)));
        let z2: Vec<f64> = next.iter().map(|&b| f64::from(b) - mean).collect();
        assert!(corr(&z, &z2).abs() < 0.01, "next frame");
    }

    #[test]
    fn exposure_scales_rounds_and_saturates() {
        let src = [0u8, 1, 100, 200, 255, 254];
        let mut dst = [0u8; 6];
        expose(&src, &mut dst, 3, 1.03, None);
        assert_eq!(dst, [0, 1, 103, 206, 255, 255]);
        expose(&src, &mut dst, 3, 0.5, None);
        assert_eq!(dst, [0, 1, 50, 100, 128, 127]);
        // The floating-point path for large gains rounds the same way.
        expose(&src, &mut dst, 3, 2.5, None);
        assert_eq!(dst, [0, 3, 250, 255, 255, 255]);
        expose(&src, &mut dst, 3, 0.0, None);
        assert_eq!(dst, [0; 6]);
    }

    #[test]
    fn clipping_keeps_only_the_part_in_front_of_the_near_plane() {
        let v = |x: f64, z: f64| ClipVertex {
            p: Vector3::new(x, 0.0, z),
            ab: [x, z],
        };
        let square = vec![v(-1.0, -1.0), v(1.0, -1.0), v(1.0, 1.0), v(-1.0, 1.0)];
        let out = clip(square, &[(Vector3::z(), -Z_NEAR)]);
        assert_eq!(out.len(), 4);
        assert!(out.iter().all(|c| c.p.z >= Z_NEAR - 1e-12));
        let behind = vec![v(-1.0, -2.0), v(1.0, -2.0), v(1.0, -1.0)];
        assert!(clip(behind, &[(Vector3::z(), -Z_NEAR)]).is_empty());
    }

    #[test]
    fn outline_span_bounds_the_polygon_within_a_band() {
        let tri = [
            Point2::new(0.0, 0.0),
            Point2::new(100.0, 100.0),
            Point2::new(0.0, 100.0),
        ];
        assert_eq!(outline_span(&tri, 40.0, 60.0), Some((0.0, 60.0)));
        assert_eq!(outline_span(&tri, 200.0, 300.0), None);
    }

    #[test]
    fn pattern_is_a_function_of_its_seed() {
        let a = pattern(1, [100, 120, 140], 0.7, 300, 200, PATTERN_PPM).unwrap();
        let b = pattern(1, [100, 120, 140], 0.7, 300, 200, PATTERN_PPM).unwrap();
        let c = pattern(2, [100, 120, 140], 0.7, 300, 200, PATTERN_PPM).unwrap();
        assert_eq!(a.data_bytes().unwrap(), b.data_bytes().unwrap());
        assert_ne!(a.data_bytes().unwrap(), c.data_bytes().unwrap());
    }
}
