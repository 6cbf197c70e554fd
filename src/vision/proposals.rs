//! Object proposals by Edge Boxes (thesis Sec. 3.4.1: "we adopt purely image-based Edged Boxes
//! [119] to extract the candidate regions ... Edged Boxes also offers an additional objectness
//! score for each object proposal ... we choose those object proposals with high scores").
//!
//! Two routes over the same OpenCV `ximgproc::EdgeBoxes` and the gradient maps of
//! [`super::edges`]:
//!
//! - [`Proposer::whole_frame`]: the naive one, Edge Boxes over the whole frame at full
//!   resolution (what the thesis timed at about 0.2 s a frame; 100-190 ms here).
//! - [`Proposer::in_foreground`]: the thesis' "map the foreground mask into the video frame to
//!   ignore the background image information", made cheap. Each foreground region
//!   ([`super::foreground`]), grown by [`ProposalParams::margin_px`], is cut out, shrunk to
//!   [`ProposalParams::scale`], its edge map computed and zeroed outside the (dilated)
//!   foreground mask, and Edge Boxes runs on that crop alone. The crops' boxes are mapped back
//!   to frame pixels, pooled, de-duplicated (greedy NMS at [`ProposalParams::merge_iou`]) and
//!   the top [`ProposalParams::top_k`] by objectness kept.
//!
//! Scores are Edge Boxes' objectness (edges wholly inside the box minus those crossing its
//! boundary, normalised by the box's perimeter^κ), computed at the crop's scale; they rank
//! proposals, they are not probabilities.

use opencv::core::{self, Mat, Point, Ptr, Rect, Scalar, Size, Vector as CvVector};
use opencv::imgproc;
use opencv::prelude::*;
use opencv::ximgproc::{self, EdgeBoxes};

use super::edges::{gradient_edge_maps, EdgeParams};
use super::foreground::ForegroundMask;
use super::metrics::iou;
use super::{check_8bit, CvContext, PixelBox, VisionError};

/// OpenCV Edge Boxes parameters (`ximgproc::createEdgeBoxes`); defaults are OpenCV's (which are
/// the paper's), except where noted.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EdgeBoxesParams {
    /// Step of the sliding-window search: the IoU of neighbouring windows (0.65). Smaller is
    /// coarser and faster.
    pub alpha: f32,
    /// NMS threshold between proposals (0.75).
    pub beta: f32,
    /// Adaptation rate of the NMS threshold (1: none).
    pub eta: f32,
    /// Smallest score kept (0.01).
    pub min_score: f32,
    /// Most boxes returned (10000).
    pub max_boxes: i32,
    /// Edges weaker than this take no part (0.1).
    pub edge_min_mag: f32,
    /// Orientation budget of one edge group, in units of π (0.5).
    pub edge_merge_thr: f32,
    /// Edge groups with a smaller magnitude sum are merged into neighbours (0.5).
    pub cluster_min_mag: f32,
    /// Largest box aspect ratio (3).
    pub max_aspect_ratio: f32,
    /// Smallest box area, **full-resolution** square pixels (1000); scaled by scale² for a
    /// reduced-scale search.
    pub min_box_area: f32,
    /// Affinity sensitivity γ (2).
    pub gamma: f32,
    /// Scale sensitivity κ (1.5).
    pub kappa: f32,
}

impl Default for EdgeBoxesParams {
    fn default() -> Self {
        Self {
            alpha: 0.65,
            beta: 0.75,
            eta: 1.0,
            min_score: 0.01,
            max_boxes: 10000,
            edge_min_mag: 0.1,
            edge_merge_thr: 0.5,
            cluster_min_mag: 0.5,
            max_aspect_ratio: 3.0,
            min_box_area: 1000.0,
            gamma: 2.0,
            kappa: 1.5,
        }
    }
}

impl EdgeBoxesParams {
    /// Checks every field; the first problem found.
    ///
    /// # Errors
    /// [`VisionError::Parameter`] naming the field.
    pub fn validate(&self) -> Result<(), VisionError> {
        let bad = |name, value: f32, problem| {
            Err(VisionError::Parameter {
                name,
                value: value.to_string(),
                problem,
            })
        };
        let open01 = |v: f32| v.is_finite() && v > 0.0 && v < 1.0;
        if !open01(self.alpha) {
            return bad("alpha", self.alpha, "must be in (0, 1)");
        }
        if !(self.beta.is_finite() && self.beta > 0.0 && self.beta <= 1.0) {
            return bad("beta", self.beta, "must be in (0, 1]");
        }
        if !(self.eta.is_finite() && self.eta > 0.0 && self.eta <= 1.0) {
            return bad("eta", self.eta, "must be in (0, 1]");
        }
        if self.max_boxes < 1 {
            return bad("max_boxes", self.max_boxes as f32, "must be at least 1");
        }
        if !(self.max_aspect_ratio.is_finite() && self.max_aspect_ratio >= 1.0) {
            return bad("max_aspect_ratio", self.max_aspect_ratio, "must be >= 1");
        }
        if !(self.min_box_area.is_finite() && self.min_box_area >= 1.0) {
            return bad("min_box_area", self.min_box_area, "must be >= 1");
        }
        for (name, v) in [
            ("min_score", self.min_score),
            ("edge_min_mag", self.edge_min_mag),
            ("edge_merge_thr", self.edge_merge_thr),
            ("cluster_min_mag", self.cluster_min_mag),
            ("gamma", self.gamma),
            ("kappa", self.kappa),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, v, "must be finite and >= 0");
            }
        }
        Ok(())
    }
}

/// How proposals are made.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProposalParams {
    /// The gradient edge map.
    pub edges: EdgeParams,
    /// Edge Boxes.
    pub edge_boxes: EdgeBoxesParams,
    /// Scale at which the foreground route runs Edge Boxes, 0 < scale <= 1.
    pub scale: f64,
    /// Margin added on every side of a foreground region before it is cut out, full-resolution
    /// pixels (an object's outer edge must lie inside the crop, and Edge Boxes ignores a
    /// crop's outermost pixel).
    pub margin_px: f64,
    /// Radius by which the foreground mask is grown before it masks the edge map,
    /// full-resolution pixels (MOG2's mask can stop short of the object's outline).
    pub mask_dilate_px: f64,
    /// Proposals kept per frame, best objectness first (the K of recall@K).
    pub top_k: usize,
    /// When pooling the regions' proposals, one overlapping a better one by more than this IoU
    /// is dropped.
    pub merge_iou: f64,
}

impl Default for ProposalParams {
    /// OpenCV's Edge Boxes defaults except κ = 1.2 (paper and OpenCV: 1.5): the scale
    /// penalty lowered so that a whole textured box outscores the patches of its own texture.
    /// Tuned on simulated conveyor sessions by proposal recall (`docs/BENCHMARKS.md`).
    fn default() -> Self {
        Self {
            edges: EdgeParams::default(),
            edge_boxes: EdgeBoxesParams {
                kappa: 1.2,
                ..EdgeBoxesParams::default()
            },
            scale: 0.5,
            margin_px: 12.0,
            mask_dilate_px: 6.0,
            top_k: 10,
            merge_iou: 0.75,
        }
    }
}

impl ProposalParams {
    /// Checks every field; the first problem found.
    ///
    /// # Errors
    /// [`VisionError::Parameter`] naming the field.
    pub fn validate(&self) -> Result<(), VisionError> {
        self.edges.validate()?;
        self.edge_boxes.validate()?;
        let bad = |name, value: f64, problem| {
            Err(VisionError::Parameter {
                name,
                value: value.to_string(),
                problem,
            })
        };
        if !(self.scale.is_finite() && self.scale > 0.0 && self.scale <= 1.0) {
            return bad("scale", self.scale, "must be in (0, 1]");
        }
        if !(self.margin_px.is_finite() && (0.0..=1000.0).contains(&self.margin_px)) {
            return bad("margin_px", self.margin_px, "must be in 0..=1000");
        }
        if !(self.mask_dilate_px.is_finite() && (0.0..=100.0).contains(&self.mask_dilate_px)) {
            return bad("mask_dilate_px", self.mask_dilate_px, "must be in 0..=100");
        }
        if self.top_k == 0 {
            return bad("top_k", 0.0, "must be at least 1");
        }
        if !(self.merge_iou.is_finite() && self.merge_iou > 0.0 && self.merge_iou <= 1.0) {
            return bad("merge_iou", self.merge_iou, "must be in (0, 1]");
        }
        Ok(())
    }
}

/// One object proposal.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Proposal {
    /// The box, frame pixels.
    pub bbox: PixelBox,
    /// Edge Boxes' objectness score (higher is better).
    pub score: f32,
}

/// Edge Boxes with its parameters; keep one per camera (creating it allocates its tables).
pub struct Proposer {
    edge_boxes: Ptr<EdgeBoxes>,
    params: ProposalParams,
}

impl std::fmt::Debug for Proposer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Proposer")
            .field("params", &self.params)
            .finish_non_exhaustive()
    }
}

impl Proposer {
    /// Edge Boxes with `params`.
    ///
    /// # Errors
    /// [`VisionError::Parameter`] for bad parameters; [`VisionError::OpenCv`] if OpenCV cannot
    /// create Edge Boxes.
    pub fn new(params: ProposalParams) -> Result<Self, VisionError> {
        params.validate()?;
        let p = params.edge_boxes;
        let edge_boxes = ximgproc::create_edge_boxes(
            p.alpha,
            p.beta,
            p.eta,
            p.min_score,
            p.max_boxes,
            p.edge_min_mag,
            p.edge_merge_thr,
            p.cluster_min_mag,
            p.max_aspect_ratio,
            p.min_box_area,
            p.gamma,
            p.kappa,
        )
        .cv("Edge Boxes", "createEdgeBoxes")?;
        Ok(Self { edge_boxes, params })
    }

    /// The parameters.
    pub fn params(&self) -> &ProposalParams {
        &self.params
    }

    /// Edge Boxes on `edges` / `orientation` (one image), boxes in that image's pixels.
    fn run(
        &mut self,
        edges: &Mat,
        orientation: &Mat,
        min_box_area: f32,
        what: &str,
    ) -> Result<Vec<(Rect, f32)>, VisionError> {
        // Edge Boxes indexes its tables by (box width + height) / 2 up to 10,000 and treats
        // the outermost pixel as border: tiny or huge inputs give nothing or are refused.
        if edges.rows() < 8 || edges.cols() < 8 {
            return Ok(Vec::new());
        }
        if edges.rows() > 8192 || edges.cols() > 8192 {
            return Err(VisionError::ImageSize {
                what: what.into(),
                found_w: edges.cols(),
                found_h: edges.rows(),
                expected_w: 8192,
                expected_h: 8192,
            });
        }
        self.edge_boxes
            .set_min_box_area(min_box_area.max(1.0))
            .cv(what, "EdgeBoxes::setMinBoxArea")?;
        let mut boxes = CvVector::<Rect>::new();
        let mut scores = CvVector::<f32>::new();
        self.edge_boxes
            .get_bounding_boxes(edges, orientation, &mut boxes, &mut scores)
            .cv(what, "EdgeBoxes::getBoundingBoxes")?;
        // Edge Boxes normalises a score by (w/2 + h/2)^-κ from a table whose entry 0 is
        // infinite: a degenerate box in a tiny input comes out with an infinite or NaN score.
        // Such boxes, and empty ones, are dropped.
        Ok(boxes
            .iter()
            .zip(scores.iter().chain(std::iter::repeat(0.0)))
            .filter(|(r, s)| s.is_finite() && r.width > 0 && r.height > 0)
            .collect())
    }

    /// The naive route: Edge Boxes over the whole frame at full resolution; the top
    /// [`ProposalParams::top_k`] by score. `what` names the frame in errors.
    ///
    /// # Errors
    /// [`VisionError`] for an unusable frame or an OpenCV failure.
    pub fn whole_frame(&mut self, frame: &Mat, what: &str) -> Result<Vec<Proposal>, VisionError> {
        check_8bit(frame, what)?;
        let maps = gradient_edge_maps(frame, &self.params.edges, what)?;
        let min_area = self.params.edge_boxes.min_box_area;
        let mut out: Vec<Proposal> = self
            .run(&maps.edges, &maps.orientation, min_area, what)?
            .into_iter()
            .map(|(r, score)| Proposal {
                bbox: PixelBox::from_rect(r),
                score,
            })
            .collect();
        out.sort_by(|a, b| b.score.total_cmp(&a.score));
        out.truncate(self.params.top_k);
        Ok(out)
    }

    /// The fast route (module documentation): Edge Boxes on each foreground region of `fg`
    /// only, at [`ProposalParams::scale`], its edges masked by the foreground; pooled,
    /// de-duplicated, top [`ProposalParams::top_k`]. `fg` must come from this frame. No
    /// regions, no proposals.
    ///
    /// # Errors
    /// [`VisionError`] for an unusable frame, a mask that does not fit it, or an OpenCV
    /// failure.
    pub fn in_foreground(
        &mut self,
        frame: &Mat,
        fg: &ForegroundMask,
        what: &str,
    ) -> Result<Vec<Proposal>, VisionError> {
        check_8bit(frame, what)?;
        let (w, h) = (frame.cols(), frame.rows());
        if (fg.frame_width, fg.frame_height) != (w, h) {
            return Err(VisionError::ImageSize {
                what: format!("{what}: foreground mask"),
                found_w: fg.frame_width,
                found_h: fg.frame_height,
                expected_w: w,
                expected_h: h,
            });
        }
        if fg.regions.is_empty() {
            return Ok(Vec::new());
        }
        if fg.mask.empty() || fg.mask.rows() < 1 || fg.mask.cols() < 1 {
            return Err(VisionError::EmptyImage {
                what: format!("{what}: foreground mask"),
            });
        }
        if fg.mask.typ() != core::CV_8UC1 {
            return Err(VisionError::ImageType {
                what: format!("{what}: foreground mask"),
                found: super::type_name(fg.mask.typ()),
                expected: "CV_8UC1",
            });
        }
        let p = self.params;
        let s = p.scale;
        let min_area = (f64::from(p.edge_boxes.min_box_area) * s * s) as f32;
        let dilate = {
            let d = (2.0 * p.mask_dilate_px * s).round() as i32 + 1;
            if d >= 3 {
                Some(
                    imgproc::get_structuring_element(
                        imgproc::MORPH_ELLIPSE,
                        Size::new(d, d),
                        Point::new(-1, -1),
                    )
                    .cv(what, "getStructuringElement")?,
                )
            } else {
                None
            }
        };
        let mut pooled: Vec<Proposal> = Vec::new();
        for region in &fg.regions {
            let b = region.bbox;
            let x0 = ((b.x0 - p.margin_px).floor().max(0.0)) as i32;
            let y0 = ((b.y0 - p.margin_px).floor().max(0.0)) as i32;
            let x1 = ((b.x1 + p.margin_px).ceil().min(f64::from(w))) as i32;
            let y1 = ((b.y1 + p.margin_px).ceil().min(f64::from(h))) as i32;
            if x1 - x0 < 2 || y1 - y0 < 2 {
                continue;
            }
            let crop_rect = Rect::new(x0, y0, x1 - x0, y1 - y0);
            let sw = ((f64::from(crop_rect.width) * s).round() as i32).max(1);
            let sh = ((f64::from(crop_rect.height) * s).round() as i32).max(1);
            let crop = Mat::roi(frame, crop_rect).cv(what, "Mat::roi")?;
            let mut small = Mat::default();
            imgproc::resize(
                &crop,
                &mut small,
                Size::new(sw, sh),
                0.0,
                0.0,
                imgproc::INTER_AREA,
            )
            .cv(what, "resize")?;
            let maps = gradient_edge_maps(&small, &p.edges, what)?;

            // The region's mask at the crop's scale, grown, then everything outside it zeroed.
            let ms = fg.scale;
            let mask_rect = {
                let mx0 = ((f64::from(x0) * ms).floor() as i32).clamp(0, fg.mask.cols() - 1);
                let my0 = ((f64::from(y0) * ms).floor() as i32).clamp(0, fg.mask.rows() - 1);
                let mx1 = ((f64::from(x1) * ms).ceil() as i32).clamp(mx0 + 1, fg.mask.cols());
                let my1 = ((f64::from(y1) * ms).ceil() as i32).clamp(my0 + 1, fg.mask.rows());
                Rect::new(mx0, my0, mx1 - mx0, my1 - my0)
            };
            let mask_crop = Mat::roi(&fg.mask, mask_rect).cv(what, "Mat::roi")?;
            let mut mask_small = Mat::default();
            imgproc::resize(
                &mask_crop,
                &mut mask_small,
                Size::new(sw, sh),
                0.0,
                0.0,
                imgproc::INTER_NEAREST,
            )
            .cv(what, "resize")?;
            if let Some(k) = &dilate {
                let mut grown = Mat::default();
                imgproc::dilate(
                    &mask_small,
                    &mut grown,
                    k,
                    Point::new(-1, -1),
                    1,
                    core::BORDER_CONSTANT,
                    Scalar::all(0.0),
                )
                .cv(what, "dilate")?;
                mask_small = grown;
            }
            let mut outside = Mat::default();
            core::compare(&mask_small, &Scalar::all(0.0), &mut outside, core::CMP_EQ)
                .cv(what, "compare")?;
            let mut edges = maps.edges;
            edges
                .set_to(&Scalar::all(0.0), &outside)
                .cv(what, "Mat::setTo")?;

            let fx = f64::from(crop_rect.width) / f64::from(sw);
            let fy = f64::from(crop_rect.height) / f64::from(sh);
            for (r, score) in self.run(&edges, &maps.orientation, min_area, what)? {
                pooled.push(Proposal {
                    bbox: PixelBox {
                        x0: f64::from(x0) + f64::from(r.x) * fx,
                        y0: f64::from(y0) + f64::from(r.y) * fy,
                        x1: f64::from(x0) + f64::from(r.x + r.width) * fx,
                        y1: f64::from(y0) + f64::from(r.y + r.height) * fy,
                    },
                    score,
                });
            }
        }
        Ok(top_k_nms(pooled, p.merge_iou, p.top_k))
    }
}

/// Greedy non-maximal suppression: best score first, each box kept unless it overlaps a kept
/// one by more than `max_iou`; at most `k` kept.
pub fn top_k_nms(mut boxes: Vec<Proposal>, max_iou: f64, k: usize) -> Vec<Proposal> {
    boxes.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut kept: Vec<Proposal> = Vec::with_capacity(k);
    for b in boxes {
        if kept.len() >= k {
            break;
        }
        if kept.iter().all(|q| iou(&q.bbox, &b.bbox) <= max_iou) {
            kept.push(b);
        }
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::foreground::{ForegroundMask, Region};

    fn scene() -> (Mat, [PixelBox; 2]) {
        let mut img =
            Mat::new_rows_cols_with_default(240, 320, core::CV_8UC3, Scalar::all(70.0)).unwrap();
        let a = Rect::new(40, 60, 90, 40);
        let b = Rect::new(190, 140, 80, 50);
        for (r, c) in [(a, 210.0), (b, 150.0)] {
            imgproc::rectangle(&mut img, r, Scalar::all(c), -1, imgproc::LINE_8, 0).unwrap();
        }
        (img, [PixelBox::from_rect(a), PixelBox::from_rect(b)])
    }

    fn mask_of(truth: &[PixelBox], scale: f64) -> ForegroundMask {
        let mut mask = Mat::new_rows_cols_with_default(
            (240.0 * scale) as i32,
            (320.0 * scale) as i32,
            core::CV_8UC1,
            Scalar::all(0.0),
        )
        .unwrap();
        let mut regions = Vec::new();
        for t in truth {
            let r = Rect::new(
                (t.x0 * scale) as i32,
                (t.y0 * scale) as i32,
                (t.width() * scale) as i32,
                (t.height() * scale) as i32,
            );
            imgproc::rectangle(&mut mask, r, Scalar::all(255.0), -1, imgproc::LINE_8, 0).unwrap();
            regions.push(Region {
                bbox: *t,
                area_px: t.area(),
                centroid: t.centre(),
            });
        }
        ForegroundMask {
            mask,
            scale,
            frame_width: 320,
            frame_height: 240,
            regions,
        }
    }

    fn best_iou(props: &[Proposal], t: &PixelBox) -> f64 {
        props.iter().map(|p| iou(&p.bbox, t)).fold(0.0, f64::max)
    }

    #[test]
    fn whole_frame_finds_both_rectangles() {
        let (img, truth) = scene();
        let mut p = Proposer::new(ProposalParams::default()).unwrap();
        let props = p.whole_frame(&img, "frame").unwrap();
        assert!(!props.is_empty() && props.len() <= 10);
        assert!(props.windows(2).all(|w| w[0].score >= w[1].score));
        for t in &truth {
            assert!(best_iou(&props, t) >= 0.7, "{t:?}: {props:?}");
        }
    }

    #[test]
    fn foreground_route_finds_both_rectangles_at_half_scale() {
        let (img, truth) = scene();
        let mut p = Proposer::new(ProposalParams::default()).unwrap();
        let props = p
            .in_foreground(&img, &mask_of(&truth, 0.5), "frame")
            .unwrap();
        for t in &truth {
            assert!(best_iou(&props, t) >= 0.7, "{t:?}: {props:?}");
        }
        // Nothing in the foreground, nothing proposed.
        let none = p.in_foreground(&img, &mask_of(&[], 0.5), "frame").unwrap();
        assert!(none.is_empty());
    }

    #[test]
    fn mismatched_mask_and_bad_frames_are_errors() {
        let (img, truth) = scene();
        let mut p = Proposer::new(ProposalParams::default()).unwrap();
        let mut fg = mask_of(&truth, 0.5);
        fg.frame_width = 640;
        assert!(matches!(
            p.in_foreground(&img, &fg, "frame 7"),
            Err(VisionError::ImageSize { .. })
        ));
        assert!(matches!(
            p.whole_frame(&Mat::default(), "frame 8"),
            Err(VisionError::EmptyImage { .. })
        ));
        // An empty mask with regions, or one of the wrong type: errors, not panics.
        let mut fg = mask_of(&truth, 0.5);
        fg.mask = Mat::default();
        assert!(matches!(
            p.in_foreground(&img, &fg, "frame 10"),
            Err(VisionError::EmptyImage { .. })
        ));
        let mut fg = mask_of(&truth, 0.5);
        fg.mask =
            Mat::new_rows_cols_with_default(120, 160, core::CV_32FC1, Scalar::all(1.0)).unwrap();
        assert!(matches!(
            p.in_foreground(&img, &fg, "frame 11"),
            Err(VisionError::ImageType { .. })
        ));
        // A region reaching past the frame is clipped, not a panic.
        let mut fg = mask_of(&truth, 0.5);
        fg.regions[0].bbox = PixelBox {
            x0: -50.0,
            y0: -50.0,
            x1: 1000.0,
            y1: 1000.0,
        };
        p.in_foreground(&img, &fg, "frame 9").unwrap();
        assert!(matches!(
            Proposer::new(ProposalParams {
                top_k: 0,
                ..ProposalParams::default()
            }),
            Err(VisionError::Parameter { name: "top_k", .. })
        ));
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(24))]
        /// Random small images (noise, stripes, blocks) and random regions, some reaching
        /// past the frame: proposals or a typed error, never a crash, boxes inside the frame.
        #[test]
        fn random_images_and_regions_never_crash(
            w in 1i32..90, h in 1i32..90, seed in 0u64..1000, kind in 0u8..3,
            rx in -20.0f64..100.0, ry in -20.0f64..100.0, rw in 0.0f64..120.0, rh in 0.0f64..120.0,
        ) {
            let mut img = Mat::new_rows_cols_with_default(h, w, core::CV_8UC1, Scalar::all(0.0)).unwrap();
            let mut rng = core::RNG::new(seed).unwrap();
            match kind {
                0 => rng.fill(&mut img, core::RNG_UNIFORM, &Scalar::all(0.0), &Scalar::all(255.0), false).unwrap(),
                1 => {
                    for c in (0..w).step_by(3) {
                        imgproc::line(&mut img, core::Point::new(c, 0), core::Point::new(c, h), Scalar::all(255.0), 1, imgproc::LINE_8, 0).unwrap();
                    }
                }
                _ => {
                    imgproc::rectangle(&mut img, Rect::new(w / 4, h / 4, w / 2 + 1, h / 2 + 1), Scalar::all(200.0), -1, imgproc::LINE_8, 0).unwrap();
                }
            }
            let params = ProposalParams { edge_boxes: EdgeBoxesParams { min_box_area: 20.0, ..EdgeBoxesParams::default() }, ..ProposalParams::default() };
            let mut p = Proposer::new(params).unwrap();
            for prop in p.whole_frame(&img, "random").unwrap() {
                proptest::prop_assert!(prop.bbox.x0 >= 0.0 && prop.bbox.y0 >= 0.0);
                proptest::prop_assert!(prop.bbox.x1 <= f64::from(w) && prop.bbox.y1 <= f64::from(h));
            }
            let mask = Mat::new_rows_cols_with_default((h + 1) / 2, (w + 1) / 2, core::CV_8UC1, Scalar::all(255.0)).unwrap();
            let fg = ForegroundMask {
                mask,
                scale: 0.5,
                frame_width: w,
                frame_height: h,
                regions: vec![Region { bbox: PixelBox { x0: rx, y0: ry, x1: rx + rw, y1: ry + rh }, area_px: rw * rh, centroid: [rx, ry] }],
            };
            for prop in p.in_foreground(&img, &fg, "random").unwrap() {
                proptest::prop_assert!(prop.score.is_finite());
                proptest::prop_assert!(prop.bbox.x0 >= 0.0 && prop.bbox.y0 >= 0.0);
                proptest::prop_assert!(prop.bbox.x1 <= f64::from(w) && prop.bbox.y1 <= f64::from(h));
            }
        }
    }

    #[test]
    fn nms_keeps_the_best_of_overlapping_boxes() {
        let b = |x0: f64, s: f32| Proposal {
            bbox: PixelBox {
                x0,
                y0: 0.0,
                x1: x0 + 10.0,
                y1: 10.0,
            },
            score: s,
        };
        let kept = top_k_nms(vec![b(0.0, 0.5), b(1.0, 0.9), b(50.0, 0.1)], 0.5, 10);
        assert_eq!(kept, vec![b(1.0, 0.9), b(50.0, 0.1)]);
        assert_eq!(top_k_nms(vec![b(0.0, 0.5), b(50.0, 0.1)], 0.5, 1).len(), 1);
    }
}
