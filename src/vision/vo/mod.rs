//! Monocular visual odometry for RF-MVO (thesis Sec. 4.2: ORB-SLAM2's front end gives the
//! camera's relative pose up to one unknown scale; no loop closing). Issue 13 item 1.
//!
//! Per frame, [`VisualOdometry::process`] returns a [`VoFrame`]: the frame's `utc_ns`, a
//! [`TrackingState`] and, when tracking, the camera pose in the VO frame ([`VoPose`]:
//! camera-to-world rotation and camera centre, in VO units).
//!
//! The pipeline (each step a function of its own submodule):
//! 1. [`features`]: ORB (Rublee et al. 2011), bucketed over an 8 x 6 grid, capped at 1000,
//!    undistorted into the ideal pinhole image with the camera calibration.
//! 2. Initialisation ([`geometry::initialise_two_view`]): the first frame is the reference;
//!    each later frame is matched to it by a window search (ratio test, one-to-one); once the
//!    essential matrix (RANSAC) and `recoverPose` give a motion under which at least 60 points
//!    triangulate with ≥ 1° parallax, the map starts: the reference is the world origin (VO
//!    frame = the reference camera's frame: x right, y down, z forward) and the distance
//!    between the two cameras is the VO unit. A two-view bundle adjustment polishes it.
//! 3. Tracking: the map points are projected with a constant-velocity prediction and
//!    matched within a radius; `solvePnPRansac` then a Levenberg-Marquardt refinement over
//!    the inliers gives the pose against the *map*, so the scale carries over from frame to
//!    frame; a second, tighter search with that pose adds matches before the final refinement.
//! 4. Keyframes: when the tracked points fall under 75 % of the last keyframe's, or after
//!    10 frames; new points are triangulated between the new keyframe and the previous one
//!    (epipolar-checked window matches, parallax ≥ 1°, reprojection ≤ 2 px).
//! 5. [`ba`]: a windowed bundle adjustment over the last 7 keyframes (the oldest two held,
//!    which fixes gauge and scale) and their points, then outlier observations culled.
//!    Points seen by no keyframe of the window are dropped: the map stays bounded.
//!
//! Bad input never gives a NaN pose: a frame is [`TrackingState::Lost`] with a
//! [`LostReason`] (no features, too few matches, too few PnP inliers, no parallax in
//! time, a non-finite result). Loss while tracking throws the map away and initialises a new
//! one: [`VoFrame::map_id`] increments, and **poses of different `map_id` are in different
//! frames with different, unrelated scales**: a consumer must not mix them (RF-MVO starts its
//! arrays afresh, or gets the scale and the offset between the two maps elsewhere).
//!
//! Per-frame cost is bounded by the caps in [`VoConfig`] (features, map points, search radii,
//! BA iterations, window). [`align`] scores a path against truth (Umeyama, ATE, scale drift).

pub mod align;
pub mod ba;
pub mod features;
pub mod geometry;

use std::collections::{HashMap, VecDeque};

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use opencv::calib3d;
use opencv::core::{self, Mat, Point2d, Point3d, TermCriteria, Vector as CvVector};
use opencv::prelude::*;

use crate::vision::plane::CameraIntrinsics;
use crate::vision::VisionError;
use ba::{adjust_window, BaConfig, Observation};
use features::{Descriptor, ExtractorConfig, FeatureExtractor, FeatureGrid, Features, MatchConfig};
use geometry::{check_point, initialise_two_view, InitConfig, InitFailure, Pinhole, Pose};

/// A camera pose in the VO frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoPose {
    /// Rotation camera-to-world (a camera-frame vector v is `rotation * v` in the VO frame).
    pub rotation: UnitQuaternion<f64>,
    /// The camera centre in the VO frame, VO units (one unknown scale per `map_id`).
    pub position: Vector3<f64>,
}

/// Why a frame has no pose.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LostReason {
    /// The image could not be used (empty, wrong type or size).
    #[error("bad image: {0}")]
    BadImage(String),
    /// Too few features (blank or blurred image).
    #[error("{found} features, {needed} needed")]
    TooFewFeatures {
        /// Found.
        found: usize,
        /// Needed.
        needed: usize,
    },
    /// Too few matches to the reference frame or to the map.
    #[error("{found} matches, {needed} needed")]
    TooFewMatches {
        /// Found.
        found: usize,
        /// Needed.
        needed: usize,
    },
    /// PnP found too few inliers (or failed).
    #[error("{found} PnP inliers, {needed} needed")]
    TooFewInliers {
        /// Found.
        found: usize,
        /// Needed.
        needed: usize,
    },
    /// No initialisation within the time allowed: the motion had too little parallax (a
    /// stationary camera or a pure rotation).
    #[error(
        "no parallax for initialisation over {frames} frames (stationary camera or pure rotation)"
    )]
    NoParallax {
        /// Frames tried against the reference.
        frames: u32,
    },
    /// A computed pose was not finite.
    #[error("non-finite pose")]
    NonFinite,
}

/// The tracker's state for one frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TrackingState {
    /// Building a map: no pose yet.
    Initialising,
    /// Tracked: the frame has a pose.
    Tracking,
    /// No pose, and why. A loss while tracking starts a new map (`map_id` + 1).
    Lost(LostReason),
}

/// The output for one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct VoFrame {
    /// The frame's instant, UTC ns (as given).
    pub utc_ns: i64,
    /// Tracking state.
    pub state: TrackingState,
    /// The pose when `state` is `Tracking`, else `None`; always finite.
    pub pose: Option<VoPose>,
    /// Which map (and so which frame and scale) the pose is in: 0 before the first map, +1 at
    /// each initialisation.
    pub map_id: u32,
    /// How many times a map was lost and a new one initialised (`map_id − 1` once tracking).
    pub reinitialisations: u32,
    /// Features found in the frame.
    pub features: usize,
    /// Map points the pose rests on (PnP inliers), 0 without a pose.
    pub tracked: usize,
    /// Whether the frame became a keyframe.
    pub keyframe: bool,
}

/// Settings; the defaults are the shipped operating point (caps bound the per-frame cost).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoConfig {
    /// Feature extraction.
    pub extractor: ExtractorConfig,
    /// Two-view initialisation.
    pub init: InitConfig,
    /// Descriptor matching.
    pub matching: MatchConfig,
    /// Fewest features for a usable frame.
    pub min_features: usize,
    /// Window radius of the initialisation search, pixels.
    pub init_search_px: f64,
    /// Frames tried against one reference before giving up ([`LostReason::NoParallax`]).
    pub init_timeout_frames: u32,
    /// Tracking search radius around the predicted projection, pixels.
    pub track_radius_px: f64,
    /// The wider radius tried when the first finds too few.
    pub track_radius_wide_px: f64,
    /// Radius of the second search with the PnP pose, pixels.
    pub refine_radius_px: f64,
    /// Fewest map matches to attempt PnP.
    pub min_tracked: usize,
    /// Fewest PnP inliers for a pose.
    pub min_inliers: usize,
    /// PnP RANSAC threshold, pixels.
    pub pnp_reproj_px: f64,
    /// The most map points kept.
    pub max_map_points: usize,
    /// Keyframes in the bundle-adjustment window.
    pub window: usize,
    /// Fewest frames between keyframes.
    pub kf_min_gap: u32,
    /// Most frames between keyframes.
    pub kf_max_gap: u32,
    /// A keyframe when the tracked points fall under this fraction of the last keyframe's.
    pub kf_tracked_ratio: f64,
    /// Window radius for new-point matches between keyframes, pixels.
    pub kf_search_px: f64,
    /// Bundle adjustment.
    pub ba: BaConfig,
    /// Frames in a row the tracker may fail (keeping its map and predicting with the motion
    /// model) before it drops the map and initialises anew; 0: drop at the first failure.
    pub max_lost_frames: u32,
}

impl Default for VoConfig {
    fn default() -> Self {
        Self {
            extractor: ExtractorConfig::default(),
            init: InitConfig::default(),
            matching: MatchConfig::default(),
            min_features: 50,
            init_search_px: 100.0,
            init_timeout_frames: 45, // 1.5 s at 30 fps
            track_radius_px: 15.0,
            track_radius_wide_px: 50.0,
            refine_radius_px: 5.0,
            min_tracked: 30,
            min_inliers: 20,
            pnp_reproj_px: 2.5,
            max_map_points: 3000,
            window: 7,
            kf_min_gap: 3,
            kf_max_gap: 10,
            kf_tracked_ratio: 0.75,
            kf_search_px: 150.0,
            ba: BaConfig::default(),
            // Assumed: a fifth of a second at 30 fps; one bad frame (a RANSAC draw that finds
            // nothing, a blur) should not cost the map.
            max_lost_frames: 5,
        }
    }
}

/// Why the VO could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum VoError {
    /// The calibration is unusable.
    #[error("camera intrinsics: {0}")]
    Intrinsics(String),
    /// OpenCV failed to set up.
    #[error(transparent)]
    Vision(#[from] VisionError),
}

struct MapPoint {
    x: Vector3<f64>,
    descriptor: Descriptor,
    /// (keyframe id, ideal pixel) for keyframes of the window.
    observations: Vec<(u64, [f64; 2])>,
    last_seen: u64,
}

struct KeyFrame {
    id: u64,
    pose: Pose,
    features: Features,
    /// Map point of each feature.
    points: Vec<Option<u64>>,
}

enum Phase {
    NeedReference,
    Initialising {
        reference: Features,
        frames: u32,
    },
    Tracking {
        last: Pose,
        velocity: Pose,
        since_kf: u32,
        kf_tracked: usize,
    },
}

/// The monocular VO tracker (module documentation).
pub struct VisualOdometry {
    config: VoConfig,
    cam: Pinhole,
    size: (f64, f64),
    extractor: FeatureExtractor,
    phase: Phase,
    points: HashMap<u64, MapPoint>,
    keyframes: VecDeque<KeyFrame>,
    next_point: u64,
    next_kf: u64,
    frame_no: u64,
    map_id: u32,
    /// Tracking failures in a row (reset by a tracked frame).
    lost_in_a_row: u32,
}

fn lost(reason: LostReason) -> TrackingState {
    TrackingState::Lost(reason)
}

impl VisualOdometry {
    /// A tracker for a camera with `intrinsics` (its calibration file's).
    ///
    /// # Errors
    /// [`VoError`] for unusable intrinsics or an OpenCV failure.
    pub fn new(intrinsics: CameraIntrinsics, config: VoConfig) -> Result<Self, VoError> {
        intrinsics
            .validate()
            .map_err(|e| VoError::Intrinsics(e.to_string()))?;
        let cam = Pinhole {
            fx: intrinsics.fx,
            fy: intrinsics.fy,
            cx: intrinsics.cx,
            cy: intrinsics.cy,
        };
        let size = (f64::from(intrinsics.width), f64::from(intrinsics.height));
        Ok(Self {
            config,
            cam,
            size,
            extractor: FeatureExtractor::new(config.extractor, intrinsics)?,
            phase: Phase::NeedReference,
            points: HashMap::new(),
            keyframes: VecDeque::new(),
            next_point: 0,
            next_kf: 0,
            frame_no: 0,
            lost_in_a_row: 0,
            map_id: 0,
        })
    }

    /// Map points held now (bounded by [`VoConfig::max_map_points`]).
    pub fn map_points(&self) -> usize {
        self.points.len()
    }

    /// The median depth (camera-frame z, VO units) of the map points in front of a camera at
    /// `pose`; `None` without such points. ORB-SLAM's monocular initialisation, which the thesis
    /// runs (Sec. 4.2), makes the initial map's median depth one unit; a caller can divide by
    /// this at a map's first frame to put the path in those units, so that γ is of the order
    /// of the scene depth in metres and Eq. 4.12's Δγ grid means what it means in the thesis.
    pub fn median_depth(&self, pose: &VoPose) -> Option<f64> {
        let inv = pose.rotation.inverse();
        let mut z: Vec<f64> = self
            .points
            .values()
            .map(|p| (inv * (p.x - pose.position)).z)
            .filter(|z| z.is_finite() && *z > 0.0)
            .collect();
        if z.is_empty() {
            return None;
        }
        let mid = z.len() / 2;
        let (_, m, _) = z.select_nth_unstable_by(mid, f64::total_cmp);
        Some(*m)
    }

    /// Processes one frame (8-bit grey, BGR or BGRA of the calibration's size) taken at
    /// `utc_ns`.
    pub fn process(&mut self, image: &Mat, utc_ns: i64) -> VoFrame {
        self.frame_no += 1;
        let mut out = VoFrame {
            utc_ns,
            state: TrackingState::Initialising,
            pose: None,
            map_id: self.map_id,
            reinitialisations: self.map_id.saturating_sub(1),
            features: 0,
            tracked: 0,
            keyframe: false,
        };
        let features = match self.extractor.extract(image) {
            Ok(f) => f,
            Err(e) => {
                out.state = lost(LostReason::BadImage(e.to_string()));
                self.on_loss();
                return out;
            }
        };
        out.features = features.len();
        if features.len() < self.config.min_features {
            out.state = lost(LostReason::TooFewFeatures {
                found: features.len(),
                needed: self.config.min_features,
            });
            self.on_loss();
            return out;
        }
        let phase = std::mem::replace(&mut self.phase, Phase::NeedReference);
        match phase {
            Phase::NeedReference => {
                self.phase = Phase::Initialising {
                    reference: features,
                    frames: 0,
                };
            }
            Phase::Initialising { reference, frames } => {
                self.initialise(reference, frames, features, &mut out);
            }
            Phase::Tracking {
                last,
                velocity,
                since_kf,
                kf_tracked,
            } => {
                self.track(features, last, velocity, since_kf, kf_tracked, &mut out);
            }
        }
        out.map_id = self.map_id;
        out.reinitialisations = self.map_id.saturating_sub(1);
        if let Some(p) = &out.pose {
            if !(p.position.iter().all(|v| v.is_finite())
                && p.rotation.coords.iter().all(|v| v.is_finite()))
            {
                out.pose = None;
                out.tracked = 0;
                out.state = lost(LostReason::NonFinite);
                self.on_loss();
            }
        }
        out
    }

    /// After a loss: drop the map; the next usable frame becomes a new reference.
    fn on_loss(&mut self) {
        if let Phase::Tracking { last, velocity, .. } = &mut self.phase {
            self.lost_in_a_row += 1;
            if self.lost_in_a_row <= self.config.max_lost_frames {
                // Keep the map; the next frame is predicted one more step ahead.
                *last = velocity.compose(last);
                return;
            }
        }
        self.lost_in_a_row = 0;
        if matches!(self.phase, Phase::Tracking { .. }) {
            self.points.clear();
            self.keyframes.clear();
            self.phase = Phase::NeedReference;
        }
    }

    fn initialise(
        &mut self,
        reference: Features,
        frames: u32,
        current: Features,
        out: &mut VoFrame,
    ) {
        let grid = FeatureGrid::new(&current.ideal, self.size.0, self.size.1, 32.0);
        let queries: Vec<_> = reference
            .ideal
            .iter()
            .zip(&reference.descriptors)
            .map(|(p, d)| (*p, *d, self.config.init_search_px))
            .collect();
        let m =
            features::match_by_window(&queries, &current, &grid, self.config.matching, |_, _| true);
        let pairs: Vec<(usize, usize)> = m
            .iter()
            .enumerate()
            .filter_map(|(i, j)| j.map(|j| (i, j)))
            .collect();
        let px1: Vec<_> = pairs.iter().map(|&(i, _)| reference.ideal[i]).collect();
        let px2: Vec<_> = pairs.iter().map(|&(_, j)| current.ideal[j]).collect();
        match initialise_two_view(&self.cam, &px1, &px2, &self.config.init) {
            Ok(tv) => self.start_map(reference, current, &pairs, tv, out),
            Err(InitFailure::TooFewMatches { found, needed }) => {
                // The view changed too much since the reference: start again from this frame.
                out.state = lost(LostReason::TooFewMatches { found, needed });
                self.phase = Phase::Initialising {
                    reference: current,
                    frames: 0,
                };
            }
            Err(_) if frames + 1 >= self.config.init_timeout_frames => {
                out.state = lost(LostReason::NoParallax { frames: frames + 1 });
                self.phase = Phase::Initialising {
                    reference: current,
                    frames: 0,
                };
            }
            Err(_) => {
                out.state = TrackingState::Initialising;
                self.phase = Phase::Initialising {
                    reference,
                    frames: frames + 1,
                };
            }
        }
    }

    fn start_map(
        &mut self,
        reference: Features,
        current: Features,
        pairs: &[(usize, usize)],
        tv: geometry::TwoView,
        out: &mut VoFrame,
    ) {
        self.points.clear();
        self.keyframes.clear();
        let (id0, id1) = (self.next_kf, self.next_kf + 1);
        self.next_kf += 2;
        let mut kf0 = KeyFrame {
            id: id0,
            pose: Pose::identity(),
            points: vec![None; reference.len()],
            features: reference,
        };
        let mut kf1 = KeyFrame {
            id: id1,
            pose: tv.pose2,
            points: vec![None; current.len()],
            features: current,
        };
        for (&(i, j), x) in pairs.iter().zip(&tv.points) {
            let Some(x) = x else { continue };
            let id = self.next_point;
            self.next_point += 1;
            self.points.insert(
                id,
                MapPoint {
                    x: *x,
                    descriptor: kf1.features.descriptors[j],
                    observations: vec![(id0, kf0.features.ideal[i]), (id1, kf1.features.ideal[j])],
                    last_seen: self.frame_no,
                },
            );
            kf0.points[i] = Some(id);
            kf1.points[j] = Some(id);
        }
        self.keyframes.push_back(kf0);
        self.keyframes.push_back(kf1);
        self.map_id += 1;
        // Two-view BA with the reference held, then the unit reset to the baseline.
        self.bundle_adjust(1);
        let c = self.keyframes[1].pose.centre().norm();
        if c.is_finite() && c > 1e-9 {
            let s = 1.0 / c;
            for kf in &mut self.keyframes {
                kf.pose.t *= s;
            }
            for p in self.points.values_mut() {
                p.x *= s;
            }
        }
        let pose = self.keyframes[1].pose;
        let tracked = self.keyframes[1].points.iter().flatten().count();
        out.state = TrackingState::Tracking;
        self.lost_in_a_row = 0;
        out.pose = Some(to_vo_pose(&pose));
        out.tracked = tracked;
        out.keyframe = true;
        self.phase = Phase::Tracking {
            last: pose,
            velocity: Pose::identity(),
            since_kf: 0,
            kf_tracked: tracked,
        };
    }

    /// Matches map points projected with `pose` into `current` within `radius`: (feature,
    /// point id) pairs.
    fn search_map(
        &self,
        current: &Features,
        grid: &FeatureGrid,
        pose: &Pose,
        radius: f64,
    ) -> Vec<(usize, u64)> {
        let mut ids = Vec::new();
        let mut queries = Vec::new();
        for (id, p) in &self.points {
            let Some(px) = self.cam.project(&pose.transform(&p.x)) else {
                continue;
            };
            if px[0] < -radius
                || px[1] < -radius
                || px[0] > self.size.0 + radius
                || px[1] > self.size.1 + radius
            {
                continue;
            }
            ids.push(*id);
            queries.push((px, p.descriptor, radius));
        }
        let m =
            features::match_by_window(&queries, current, grid, self.config.matching, |_, _| true);
        m.iter()
            .enumerate()
            .filter_map(|(q, f)| f.map(|f| (f, ids[q])))
            .collect()
    }

    fn track(
        &mut self,
        current: Features,
        last: Pose,
        velocity: Pose,
        since_kf: u32,
        kf_tracked: usize,
        out: &mut VoFrame,
    ) {
        let grid = FeatureGrid::new(&current.ideal, self.size.0, self.size.1, 32.0);
        let predicted = velocity.compose(&last);
        let mut matches = self.search_map(&current, &grid, &predicted, self.config.track_radius_px);
        if matches.len() < self.config.min_tracked {
            matches = self.search_map(
                &current,
                &grid,
                &predicted,
                self.config.track_radius_wide_px,
            );
        }
        if matches.len() < self.config.min_tracked {
            out.state = lost(LostReason::TooFewMatches {
                found: matches.len(),
                needed: self.config.min_tracked,
            });
            self.phase = Phase::Tracking {
                last,
                velocity,
                since_kf,
                kf_tracked,
            };
            self.on_loss();
            return;
        }
        let pose = match self.pnp(&current, &matches, &predicted) {
            Ok(p) => p,
            Err(reason) => {
                out.state = lost(reason);
                self.phase = Phase::Tracking {
                    last,
                    velocity,
                    since_kf,
                    kf_tracked,
                };
                self.on_loss();
                return;
            }
        };
        // Second search with the PnP pose, then the final refinement over its inliers.
        let more = self.search_map(&current, &grid, &pose.0, self.config.refine_radius_px);
        let (pose, inliers) = if more.len() > pose.1.len() {
            match self.refine(&current, &more, &pose.0) {
                Some(r) if r.1.len() >= self.config.min_inliers => r,
                _ => pose,
            }
        } else {
            pose
        };
        if !pose.is_finite() {
            out.state = lost(LostReason::NonFinite);
            self.phase = Phase::Tracking {
                last,
                velocity,
                since_kf,
                kf_tracked,
            };
            self.on_loss();
            return;
        }
        for (_, id) in &inliers {
            if let Some(p) = self.points.get_mut(id) {
                p.last_seen = self.frame_no;
            }
        }
        let since_kf = since_kf + 1;
        let make_kf = since_kf >= self.config.kf_min_gap
            && ((inliers.len() as f64) < self.config.kf_tracked_ratio * kf_tracked as f64
                || since_kf >= self.config.kf_max_gap);
        let mut pose = pose;
        let mut tracked = inliers.len();
        let (mut since, mut kf_count) = (since_kf, kf_tracked);
        if make_kf {
            pose = self.add_keyframe(current, pose, &inliers);
            tracked = inliers.len();
            since = 0;
            kf_count = tracked;
            out.keyframe = true;
        }
        out.state = TrackingState::Tracking;
        out.pose = Some(to_vo_pose(&pose));
        out.tracked = tracked;
        self.phase = Phase::Tracking {
            last: pose,
            velocity: pose.compose(&last.inverse()),
            since_kf: since,
            kf_tracked: kf_count,
        };
    }

    /// PnP RANSAC from `matches`, started at `guess`, refined over the inliers.
    fn pnp(
        &self,
        current: &Features,
        matches: &[(usize, u64)],
        guess: &Pose,
    ) -> Result<(Pose, Vec<(usize, u64)>), LostReason> {
        let fail = |found| LostReason::TooFewInliers {
            found,
            needed: self.config.min_inliers,
        };
        let (obj, img) = self.correspondences(current, matches);
        let k = cv_k(&self.cam).map_err(|_| fail(0))?;
        let (mut rvec, mut tvec) = pose_to_cv(guess).map_err(|_| fail(0))?;
        let mut inl = CvVector::<i32>::new();
        let reproj_px = self.config.pnp_reproj_px as f32;
        let mut ransac = |use_guess: bool, draws: i32, flags: i32, inl: &mut CvVector<i32>| {
            inl.clear();
            calib3d::solve_pnp_ransac(
                &obj,
                &img,
                &k,
                &core::no_array(),
                &mut rvec,
                &mut tvec,
                use_guess,
                draws,
                reproj_px,
                0.99,
                inl,
                flags,
            )
            .unwrap_or(false)
        };
        let mut ok = ransac(true, 100, calib3d::SOLVEPNP_ITERATIVE, &mut inl);
        if !ok || inl.len() < self.config.min_inliers {
            // Once more without the motion model's guess and with three times the draws: a
            // failed draw from a poor guess should not lose the frame.
            ok = ransac(false, 300, calib3d::SOLVEPNP_EPNP, &mut inl);
        }
        if !ok || inl.len() < self.config.min_inliers {
            return Err(fail(if ok { inl.len() } else { 0 }));
        }
        let inliers: Vec<(usize, u64)> = inl
            .iter()
            .filter_map(|i| {
                usize::try_from(i)
                    .ok()
                    .and_then(|i| matches.get(i).copied())
            })
            .collect();
        let pose = cv_to_pose(&rvec, &tvec).ok_or(LostReason::NonFinite)?;
        // The refinement is kept when it explains at least as many matches as RANSAC's pose;
        // LM can slide into another minimum from a good start (a CI run lost track with 258
        // RANSAC inliers that way), and then RANSAC's own pose is the better answer.
        let unrefined = self.within_threshold(current, &inliers, &pose);
        let best = match self.refine(current, &inliers, &pose) {
            Some(r) if r.1.len() >= unrefined.len() => r,
            _ => (pose, unrefined),
        };
        if best.1.len() >= self.config.min_inliers {
            Ok(best)
        } else {
            Err(fail(best.1.len()))
        }
    }

    /// Levenberg-Marquardt pose refinement (`solvePnPRefineLM`) over `matches` from `start`;
    /// returns the pose and the matches within the PnP threshold of it.
    fn refine(
        &self,
        current: &Features,
        matches: &[(usize, u64)],
        start: &Pose,
    ) -> Option<(Pose, Vec<(usize, u64)>)> {
        let (obj, img) = self.correspondences(current, matches);
        if obj.len() < 4 {
            return None;
        }
        let k = cv_k(&self.cam).ok()?;
        let (mut rvec, mut tvec) = pose_to_cv(start).ok()?;
        let criteria =
            TermCriteria::new(core::TermCriteria_COUNT + core::TermCriteria_EPS, 20, 1e-10).ok()?;
        calib3d::solve_pnp_refine_lm(
            &obj,
            &img,
            &k,
            &core::no_array(),
            &mut rvec,
            &mut tvec,
            criteria,
        )
        .ok()?;
        let pose = cv_to_pose(&rvec, &tvec)?;
        let keep = self.within_threshold(current, matches, &pose);
        Some((pose, keep))
    }

    /// The matches whose map point reprojects within the PnP threshold at `pose`.
    fn within_threshold(
        &self,
        current: &Features,
        matches: &[(usize, u64)],
        pose: &Pose,
    ) -> Vec<(usize, u64)> {
        let max_sq = self.config.pnp_reproj_px.powi(2);
        matches
            .iter()
            .filter(|(f, id)| {
                self.points
                    .get(id)
                    .and_then(|p| {
                        current
                            .ideal
                            .get(*f)
                            .and_then(|q| geometry::reprojection_sq(&self.cam, pose, &p.x, q))
                    })
                    .is_some_and(|e| e <= max_sq)
            })
            .copied()
            .collect()
    }

    fn correspondences(
        &self,
        current: &Features,
        matches: &[(usize, u64)],
    ) -> (CvVector<Point3d>, CvVector<Point2d>) {
        let mut obj = CvVector::<Point3d>::new();
        let mut img = CvVector::<Point2d>::new();
        for (f, id) in matches {
            if let Some(p) = self.points.get(id) {
                obj.push(Point3d::new(p.x.x, p.x.y, p.x.z));
                let q = current.ideal[*f];
                img.push(Point2d::new(q[0], q[1]));
            }
        }
        (obj, img)
    }

    /// Makes `current` a keyframe: records its observations, triangulates new points with the
    /// previous keyframe, runs the windowed BA, bounds the map. Returns its (adjusted) pose.
    fn add_keyframe(&mut self, current: Features, pose: Pose, inliers: &[(usize, u64)]) -> Pose {
        let id = self.next_kf;
        self.next_kf += 1;
        let mut kf = KeyFrame {
            id,
            pose,
            points: vec![None; current.len()],
            features: current,
        };
        for &(f, pid) in inliers {
            if let Some(p) = self.points.get_mut(&pid) {
                kf.points[f] = Some(pid);
                p.observations.push((id, kf.features.ideal[f]));
                p.descriptor = kf.features.descriptors[f];
            }
        }
        if !self.keyframes.is_empty() {
            self.triangulate_new(self.keyframes.len() - 1, &mut kf);
        }
        self.keyframes.push_back(kf);
        while self.keyframes.len() > self.config.window {
            if let Some(old) = self.keyframes.pop_front() {
                for p in self.points.values_mut() {
                    p.observations.retain(|(k, _)| *k != old.id);
                }
            }
        }
        self.points.retain(|_, p| !p.observations.is_empty());
        let fixed = if self.keyframes.len() >= 3 { 2 } else { 1 };
        self.bundle_adjust(fixed);
        // Bound the map: drop the points seen longest ago.
        if self.points.len() > self.config.max_map_points {
            let mut by_age: Vec<(u64, u64)> =
                self.points.iter().map(|(k, p)| (p.last_seen, *k)).collect();
            by_age.sort_unstable();
            let excess = self.points.len() - self.config.max_map_points;
            for (_, k) in by_age.into_iter().take(excess) {
                self.points.remove(&k);
            }
            for kf in &mut self.keyframes {
                for slot in &mut kf.points {
                    if slot.is_some_and(|k| !self.points.contains_key(&k)) {
                        *slot = None;
                    }
                }
            }
        }
        self.keyframes.back().map_or(pose, |k| k.pose)
    }

    /// New points from `kf`'s unmatched features and the unmatched features of keyframe
    /// `prev` (epipolar-checked window search, [`check_point`]).
    fn triangulate_new(&mut self, prev: usize, kf: &mut KeyFrame) {
        let Some(p) = self.keyframes.get(prev) else {
            return;
        };
        let rel = kf.pose.compose(&p.pose.inverse()); // prev camera -> new camera
        let tx = rel.t;
        let skew = Matrix3::new(0.0, -tx.z, tx.y, tx.z, 0.0, -tx.x, -tx.y, tx.x, 0.0);
        let e = skew * rel.r.matrix();
        let kinv = self
            .cam
            .matrix()
            .try_inverse()
            .unwrap_or_else(Matrix3::identity);
        let f = kinv.transpose() * e * kinv; // x_new^T F x_prev = 0
        let unmatched_prev: Vec<usize> = (0..p.features.len())
            .filter(|&i| p.points[i].is_none())
            .collect();
        let target_free: Vec<bool> = kf.points.iter().map(|s| s.is_none()).collect();
        let grid = FeatureGrid::new(&kf.features.ideal, self.size.0, self.size.1, 32.0);
        let queries: Vec<_> = unmatched_prev
            .iter()
            .map(|&i| {
                (
                    p.features.ideal[i],
                    p.features.descriptors[i],
                    self.config.kf_search_px,
                )
            })
            .collect();
        let prev_px: Vec<[f64; 2]> = unmatched_prev
            .iter()
            .map(|&i| p.features.ideal[i])
            .collect();
        let new_px = &kf.features.ideal;
        let m = features::match_by_window(
            &queries,
            &kf.features,
            &grid,
            self.config.matching,
            |q, t| {
                if !target_free[t] {
                    return false;
                }
                let a = Vector3::new(prev_px[q][0], prev_px[q][1], 1.0);
                let b = Vector3::new(new_px[t][0], new_px[t][1], 1.0);
                let l = f * a;
                let n = (l.x * l.x + l.y * l.y).sqrt();
                n > 0.0 && (b.dot(&l) / n).abs() < 2.0
            },
        );
        let max_sq = self.config.init.max_reproj_px.powi(2);
        let max_cos = self.config.init.min_parallax_deg.to_radians().cos();
        let (prev_pose, prev_id) = (p.pose, p.id);
        let mut created = Vec::new();
        for (q, t) in m.iter().enumerate() {
            let Some(t) = *t else { continue };
            let pi = unmatched_prev[q];
            let a = p.features.ideal[pi];
            let b = kf.features.ideal[t];
            if let Some(x) = check_point(&self.cam, &prev_pose, &a, &kf.pose, &b, max_sq, max_cos) {
                created.push((pi, t, a, b, x));
            }
        }
        for (pi, t, a, b, x) in created {
            let id = self.next_point;
            self.next_point += 1;
            self.points.insert(
                id,
                MapPoint {
                    x,
                    descriptor: kf.features.descriptors[t],
                    observations: vec![(prev_id, a), (kf.id, b)],
                    last_seen: self.frame_no,
                },
            );
            kf.points[t] = Some(id);
            if let Some(pk) = self.keyframes.get_mut(prev) {
                pk.points[pi] = Some(id);
            }
        }
    }

    /// Windowed BA over the keyframes held, the first `fixed` held; then observations with
    /// a reprojection error over the Huber threshold are dropped (and points left with none).
    fn bundle_adjust(&mut self, fixed: usize) {
        let kf_index: HashMap<u64, usize> = self
            .keyframes
            .iter()
            .enumerate()
            .map(|(i, k)| (k.id, i))
            .collect();
        let mut ids = Vec::new();
        let mut xs = Vec::new();
        let mut obs = Vec::new();
        for (id, p) in &self.points {
            let in_window: Vec<_> = p
                .observations
                .iter()
                .filter_map(|(k, px)| kf_index.get(k).map(|&i| (i, *px)))
                .collect();
            if in_window.len() < 2 {
                continue;
            }
            let j = xs.len();
            ids.push(*id);
            xs.push(p.x);
            for (i, px) in in_window {
                obs.push(Observation {
                    kf: i,
                    point: j,
                    pixel: px,
                });
            }
        }
        let mut poses: Vec<Pose> = self.keyframes.iter().map(|k| k.pose).collect();
        let fixed = fixed.min(poses.len());
        if adjust_window(&self.cam, &mut poses, fixed, &mut xs, &obs, &self.config.ba).is_err() {
            return;
        }
        for (k, p) in self.keyframes.iter_mut().zip(&poses) {
            k.pose = *p;
        }
        for (id, x) in ids.iter().zip(&xs) {
            if let Some(p) = self.points.get_mut(id) {
                p.x = *x;
            }
        }
        // Cull outlier observations.
        let max_sq = self.config.ba.huber_px.powi(2);
        let poses_by_id: HashMap<u64, Pose> =
            self.keyframes.iter().map(|k| (k.id, k.pose)).collect();
        let cam = self.cam;
        let mut dropped: Vec<(u64, u64)> = Vec::new();
        for (id, p) in self.points.iter_mut() {
            let x = p.x;
            p.observations.retain(|(k, px)| {
                let good = poses_by_id
                    .get(k)
                    .and_then(|pose| geometry::reprojection_sq(&cam, pose, &x, px))
                    .is_some_and(|e| e <= max_sq);
                if !good {
                    dropped.push((*k, *id));
                }
                good
            });
        }
        self.points.retain(|_, p| !p.observations.is_empty());
        if !dropped.is_empty() {
            let gone: std::collections::HashSet<(u64, u64)> = dropped.into_iter().collect();
            for kf in &mut self.keyframes {
                let kid = kf.id;
                for slot in &mut kf.points {
                    if let Some(pid) = *slot {
                        if gone.contains(&(kid, pid)) || !self.points.contains_key(&pid) {
                            *slot = None;
                        }
                    }
                }
            }
        }
    }
}

fn to_vo_pose(p: &Pose) -> VoPose {
    VoPose {
        rotation: p.camera_to_world(),
        position: p.centre(),
    }
}

fn cv_k(cam: &Pinhole) -> opencv::Result<Mat> {
    Mat::from_slice_2d(&[
        [cam.fx, 0.0, cam.cx],
        [0.0, cam.fy, cam.cy],
        [0.0, 0.0, 1.0],
    ])
}

fn pose_to_cv(p: &Pose) -> opencv::Result<(Mat, Mat)> {
    let r = p.r.scaled_axis();
    Ok((
        Mat::from_slice_2d(&[[r.x], [r.y], [r.z]])?,
        Mat::from_slice_2d(&[[p.t.x], [p.t.y], [p.t.z]])?,
    ))
}

fn cv_to_pose(rvec: &Mat, tvec: &Mat) -> Option<Pose> {
    let v = |m: &Mat| -> Option<Vector3<f64>> {
        let d = m.data_typed::<f64>().ok()?;
        (d.len() == 3 && d.iter().all(|x| x.is_finite())).then(|| Vector3::new(d[0], d[1], d[2]))
    };
    let (r, t) = (v(rvec)?, v(tvec)?);
    Some(Pose {
        r: Rotation3::from_scaled_axis(r),
        t,
    })
}
