//! ORB features spread over the image by a grid (bucketing), undistorted to the ideal pinhole
//! image, and the two matchers the tracker uses: a window search between two frames (for
//! initialisation and for new map points) and a search around each map point's predicted
//! projection (for tracking). Both take the best Hamming distance under a threshold, a ratio
//! test against the second best, and keep matches one-to-one (a feature claimed twice keeps
//! the closer claimant): ORB-SLAM2's `SearchForInitialization` / `SearchByProjection` (thesis
//! Sec. 4.2 uses ORB-SLAM2's front end).

use opencv::core::{self, KeyPoint, Mat, Ptr, Vector as CvVector};
use opencv::features2d::{self, ORB};
use opencv::prelude::*;

use crate::vision::plane::{undistort, CameraIntrinsics};
use crate::vision::{to_grey, CvContext, VisionError};

/// An ORB descriptor: 256 bits.
pub type Descriptor = [u8; 32];

/// Hamming distance between two ORB descriptors (0..=256).
pub fn hamming(a: &Descriptor, b: &Descriptor) -> u32 {
    let mut d = 0;
    for i in 0..4 {
        let x = u64::from_le_bytes(a[i * 8..i * 8 + 8].try_into().unwrap_or([0; 8]));
        let y = u64::from_le_bytes(b[i * 8..i * 8 + 8].try_into().unwrap_or([0; 8]));
        d += (x ^ y).count_ones();
    }
    d
}

/// The features of one frame.
#[derive(Debug, Clone, Default)]
pub struct Features {
    /// Undistorted positions in the ideal pinhole image with the calibration's fx, fy, cx, cy
    /// (pixels): every later computation is pinhole.
    pub ideal: Vec<[f64; 2]>,
    /// Descriptors, one per feature.
    pub descriptors: Vec<Descriptor>,
    /// Pyramid level each feature was found on.
    pub octave: Vec<i32>,
}

impl Features {
    /// Number of features.
    pub fn len(&self) -> usize {
        self.ideal.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.ideal.is_empty()
    }
}

/// Settings of [`FeatureExtractor`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExtractorConfig {
    /// The most features kept a frame.
    pub max_features: usize,
    /// Grid columns and rows for bucketing.
    pub grid: (usize, usize),
    /// ORB pyramid levels.
    pub levels: i32,
    /// ORB pyramid scale step.
    pub scale_factor: f32,
    /// FAST threshold.
    pub fast_threshold: i32,
}

impl Default for ExtractorConfig {
    fn default() -> Self {
        Self {
            max_features: 1000, // ORB-SLAM2's default for 640x480 is 1000; ours is ~960x540
            grid: (8, 6),
            levels: 4, // ORB-SLAM2 uses 8; 4 halves the cost and the scale changes little here
            scale_factor: 1.2,
            fast_threshold: 12,
        }
    }
}

/// ORB detector and descriptor with grid bucketing.
pub struct FeatureExtractor {
    orb: Ptr<ORB>,
    config: ExtractorConfig,
    intrinsics: CameraIntrinsics,
}

impl FeatureExtractor {
    /// Sets up ORB for `intrinsics`' image size.
    ///
    /// # Errors
    /// [`VisionError::OpenCv`] if ORB cannot be created.
    pub fn new(config: ExtractorConfig, intrinsics: CameraIntrinsics) -> Result<Self, VisionError> {
        let orb = ORB::create(
            (config.max_features * 2).min(i32::MAX as usize) as i32,
            config.scale_factor,
            config.levels,
            31,
            0,
            2,
            features2d::ORB_ScoreType::HARRIS_SCORE,
            31,
            config.fast_threshold,
        )
        .cv("vo", "ORB::create")?;
        Ok(Self {
            orb,
            config,
            intrinsics,
        })
    }

    /// Detects, buckets, describes and undistorts the features of `image` (8-bit grey, BGR
    /// or BGRA, of the calibration's size).
    ///
    /// # Errors
    /// [`VisionError`] for an empty image, a wrong type or size, or an OpenCV failure.
    pub fn extract(&mut self, image: &Mat) -> Result<Features, VisionError> {
        let grey = to_grey(image, "vo frame")?;
        let (w, h) = (self.intrinsics.width as i32, self.intrinsics.height as i32);
        if grey.cols() != w || grey.rows() != h {
            return Err(VisionError::ImageSize {
                what: "vo frame".into(),
                found_w: grey.cols(),
                found_h: grey.rows(),
                expected_w: w,
                expected_h: h,
            });
        }
        let mut keypoints = CvVector::<KeyPoint>::new();
        let mut desc = Mat::default();
        self.orb
            .detect_and_compute(&grey, &core::no_array(), &mut keypoints, &mut desc, false)
            .cv("vo frame", "ORB::detectAndCompute")?;
        let n = keypoints.len();
        if n == 0 || desc.rows() as usize != n || desc.cols() != 32 {
            return Ok(Features::default());
        }
        let kps: Vec<KeyPoint> = keypoints.to_vec();
        let keep = bucket(
            &kps.iter()
                .map(|k| (k.pt().x, k.pt().y, k.response()))
                .collect::<Vec<_>>(),
            (w as f32, h as f32),
            self.config.grid,
            self.config.max_features,
        );
        let bytes = desc.data_bytes().cv("vo frame", "Mat::data_bytes")?;
        let mut raw = Vec::with_capacity(keep.len());
        let mut out = Features::default();
        for &i in &keep {
            let k = &kps[i];
            raw.push([f64::from(k.pt().x), f64::from(k.pt().y)]);
            let mut d = [0u8; 32];
            d.copy_from_slice(&bytes[i * 32..i * 32 + 32]);
            out.descriptors.push(d);
            out.octave.push(k.octave());
        }
        let normalised = undistort(&self.intrinsics, &raw).map_err(|e| VisionError::Parameter {
            name: "keypoints",
            value: e.to_string(),
            problem: "keypoints could not be undistorted",
        })?;
        let k = &self.intrinsics;
        out.ideal = normalised
            .iter()
            .map(|p| [k.fx * p[0] + k.cx, k.fy * p[1] + k.cy])
            .collect();
        Ok(out)
    }
}

/// Indices of at most `max` of `points` (x, y, response), spread over a `grid` of cells: each
/// cell first keeps its strongest up to an equal share, then the strongest of the rest fill
/// what is left.
pub fn bucket(
    points: &[(f32, f32, f32)],
    size: (f32, f32),
    grid: (usize, usize),
    max: usize,
) -> Vec<usize> {
    let (gc, gr) = (grid.0.max(1), grid.1.max(1));
    let share = max.div_ceil(gc * gr);
    let mut order: Vec<usize> = (0..points.len())
        .filter(|&i| points[i].0.is_finite() && points[i].1.is_finite())
        .collect();
    order.sort_by(|&a, &b| points[b].2.total_cmp(&points[a].2));
    let mut count = vec![0usize; gc * gr];
    let mut taken = vec![false; points.len()];
    let mut keep = Vec::with_capacity(max);
    for &i in &order {
        if keep.len() >= max {
            break;
        }
        let cx = ((points[i].0 / size.0.max(1.0) * gc as f32) as usize).min(gc - 1);
        let cy = ((points[i].1 / size.1.max(1.0) * gr as f32) as usize).min(gr - 1);
        let c = cy * gc + cx;
        if count[c] < share {
            count[c] += 1;
            taken[i] = true;
            keep.push(i);
        }
    }
    for &i in &order {
        if keep.len() >= max {
            break;
        }
        if !taken[i] {
            keep.push(i);
        }
    }
    keep
}

/// A grid over feature positions for radius queries.
pub struct FeatureGrid {
    cell: f64,
    cols: usize,
    rows: usize,
    cells: Vec<Vec<u32>>,
}

impl FeatureGrid {
    /// Indexes `points` (pixels) in cells of `cell` pixels over a `width` x `height` image
    /// (points outside are clamped to the border cells).
    pub fn new(points: &[[f64; 2]], width: f64, height: f64, cell: f64) -> Self {
        let cell = cell.max(1.0);
        let cols = ((width / cell).ceil() as usize).clamp(1, 4096);
        let rows = ((height / cell).ceil() as usize).clamp(1, 4096);
        let mut cells = vec![Vec::new(); cols * rows];
        for (i, p) in points.iter().enumerate() {
            if let Some(c) = Self::cell_of(p, cell, cols, rows) {
                cells[c.1 * cols + c.0].push(i as u32);
            }
        }
        Self {
            cell,
            cols,
            rows,
            cells,
        }
    }

    fn cell_of(p: &[f64; 2], cell: f64, cols: usize, rows: usize) -> Option<(usize, usize)> {
        if !(p[0].is_finite() && p[1].is_finite()) {
            return None;
        }
        let cx = (p[0] / cell).floor().clamp(0.0, (cols - 1) as f64) as usize;
        let cy = (p[1] / cell).floor().clamp(0.0, (rows - 1) as f64) as usize;
        Some((cx, cy))
    }

    /// Calls `f` with every indexed point in the cells that the disc of `radius` around `p`
    /// touches (a superset of the disc: callers check the distance).
    pub fn for_each_near(&self, p: &[f64; 2], radius: f64, mut f: impl FnMut(usize)) {
        if !(p[0].is_finite() && p[1].is_finite() && radius.is_finite()) {
            return;
        }
        let lo = |v: f64, n: usize| {
            ((v - radius) / self.cell)
                .floor()
                .clamp(0.0, (n - 1) as f64) as usize
        };
        let hi = |v: f64, n: usize| {
            ((v + radius) / self.cell)
                .floor()
                .clamp(0.0, (n - 1) as f64) as usize
        };
        for cy in lo(p[1], self.rows)..=hi(p[1], self.rows) {
            for cx in lo(p[0], self.cols)..=hi(p[0], self.cols) {
                for &i in &self.cells[cy * self.cols + cx] {
                    f(i as usize);
                }
            }
        }
    }
}

/// Settings of a match search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchConfig {
    /// Largest accepted Hamming distance (ORB-SLAM2's TH_LOW is 50, TH_HIGH 100).
    pub max_distance: u32,
    /// Best / second best must be below this (Lowe's ratio test).
    pub ratio: f32,
}

impl Default for MatchConfig {
    fn default() -> Self {
        Self {
            max_distance: 64,
            ratio: 0.8,
        }
    }
}

/// For each query `(predicted pixel, descriptor, radius)`, the index of the best feature of
/// `target` within the radius that passes `config`, one-to-one over the queries.
pub fn match_by_window(
    queries: &[([f64; 2], Descriptor, f64)],
    target: &Features,
    grid: &FeatureGrid,
    config: MatchConfig,
    mut allow: impl FnMut(usize, usize) -> bool,
) -> Vec<Option<usize>> {
    let mut result: Vec<Option<usize>> = vec![None; queries.len()];
    // claimed[t] = (query, distance)
    let mut claimed: Vec<Option<(usize, u32)>> = vec![None; target.len()];
    for (qi, (p, d, r)) in queries.iter().enumerate() {
        let (mut best, mut best_d, mut second_d) = (usize::MAX, u32::MAX, u32::MAX);
        grid.for_each_near(p, *r, |ti| {
            let t = &target.ideal[ti];
            if (t[0] - p[0]).powi(2) + (t[1] - p[1]).powi(2) > r * r || !allow(qi, ti) {
                return;
            }
            let dist = hamming(d, &target.descriptors[ti]);
            if dist < best_d {
                second_d = best_d;
                best_d = dist;
                best = ti;
            } else if dist < second_d {
                second_d = dist;
            }
        });
        if best == usize::MAX || best_d > config.max_distance {
            continue;
        }
        if second_d != u32::MAX && (best_d as f32) >= config.ratio * second_d as f32 {
            continue;
        }
        match claimed[best] {
            Some((_, dd)) if dd <= best_d => {}
            Some((other, _)) => {
                result[other] = None;
                claimed[best] = Some((qi, best_d));
                result[qi] = Some(best);
            }
            None => {
                claimed[best] = Some((qi, best_d));
                result[qi] = Some(best);
            }
        }
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hamming_counts_bits() {
        let a = [0u8; 32];
        let mut b = [0u8; 32];
        assert_eq!(hamming(&a, &b), 0);
        b[0] = 0b1011;
        b[31] = 0xff;
        assert_eq!(hamming(&a, &b), 11);
    }

    #[test]
    fn bucket_spreads_over_cells() {
        // 100 strong points in the top-left cell, 4 weak ones elsewhere: with max 8 over a
        // 2x2 grid each cell gets its share of 2 before the strong cell fills the rest.
        let mut pts: Vec<(f32, f32, f32)> =
            (0..100).map(|i| (1.0, 1.0, 100.0 + i as f32)).collect();
        pts.extend([
            (90.0, 1.0, 1.0),
            (1.0, 90.0, 1.0),
            (90.0, 90.0, 1.0),
            (91.0, 91.0, 0.5),
        ]);
        let keep = bucket(&pts, (100.0, 100.0), (2, 2), 8);
        assert_eq!(keep.len(), 8);
        for i in 100..104 {
            assert!(keep.contains(&i), "{i} missing from {keep:?}");
        }
    }

    #[test]
    fn window_match_is_one_to_one_and_ratio_tested() {
        let mut target = Features::default();
        let d0 = [0u8; 32];
        let mut d1 = [0u8; 32];
        d1[0] = 0xff; // 8 bits from d0
        target.ideal = vec![[10.0, 10.0], [12.0, 10.0], [50.0, 50.0]];
        target.descriptors = vec![d0, d1, d0];
        target.octave = vec![0; 3];
        let grid = FeatureGrid::new(&target.ideal, 100.0, 100.0, 10.0);
        let cfg = MatchConfig::default();
        // Query 0 near the first two: d0 matches feature 0 (0 bits, second 8: ratio passes).
        // Query 1 identical: feature 0 is claimed by an equal distance first: query 1 loses.
        // Query 2 far from everything within radius 5.
        let q = vec![
            ([10.0, 10.0], d0, 5.0),
            ([10.0, 10.0], d0, 5.0),
            ([80.0, 80.0], d0, 5.0),
        ];
        let m = match_by_window(&q, &target, &grid, cfg, |_, _| true);
        assert_eq!(m, vec![Some(0), None, None]);
        // Two equally good candidates fail the ratio test.
        target.descriptors = vec![d0, d0, d0];
        let m = match_by_window(&q[..1], &target, &grid, cfg, |_, _| true);
        assert_eq!(m, vec![None]);
    }
}
