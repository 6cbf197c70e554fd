//! Ours: where a moving thing was at a read's time, from a track of timed poses (a session's
//! `poses.csv`, or the camera path of visual odometry). Sec. 4.3.1 places each virtual antenna
//! at the antenna's position "at each of these positions" the reads were taken; poses come at
//! their own instants (a motion-capture system at 100 Hz, VO at the frame rate), so the
//! position at the read's time is interpolated: linearly between the two poses around it, the
//! orientation by spherical linear interpolation. A read before the first pose, after the last,
//! or inside a gap longer than [`PoseTrack::max_gap_us`] has no position ([`PoseGap`]): it is
//! skipped and counted by the caller, never extrapolated.

use std::collections::BTreeMap;

use nalgebra::{UnitQuaternion, Vector3};

/// One timed pose: a position (metres, or VO units) and optionally an orientation (the body's
/// axes to the world's: camera-to-world for a camera).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedPose {
    /// µs, on the reads' timeline.
    pub time_us: i64,
    /// Position.
    pub position: Vector3<f64>,
    /// Body-to-world rotation, when known.
    pub rotation: Option<UnitQuaternion<f64>>,
}

/// Why a track gives no pose at an instant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PoseGap {
    /// The track has no pose yet (or at all).
    #[error("no pose")]
    Empty,
    /// Before the track's first pose.
    #[error("before the first pose")]
    Before,
    /// After the track's last pose.
    #[error("after the last pose")]
    After,
    /// Between two poses further apart than the track's largest gap.
    #[error("in a gap of {gap_us} µs between poses")]
    Gap {
        /// The gap, µs.
        gap_us: i64,
    },
}

impl PoseGap {
    /// A stable name for counters.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Empty => "pose_missing",
            Self::Before => "pose_before_start",
            Self::After => "pose_after_end",
            Self::Gap { .. } => "pose_gap",
        }
    }
}

/// Poses in strictly increasing time order.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseTrack {
    poses: Vec<TimedPose>,
    /// Largest time between two poses a read may be interpolated across, µs.
    pub max_gap_us: i64,
}

/// Default [`PoseTrack::max_gap_us`]: 0.5 s (ours: at the thesis' 20-35 cm/s a cart moves
/// 10-18 cm in it; a longer hole in the track is a lost track, not a slow one).
pub const DEFAULT_MAX_GAP_US: i64 = 500_000;

impl Default for PoseTrack {
    fn default() -> Self {
        Self {
            poses: Vec::new(),
            max_gap_us: DEFAULT_MAX_GAP_US,
        }
    }
}

impl PoseTrack {
    /// An empty track.
    pub fn new() -> Self {
        Self::default()
    }

    /// Appends a pose; `Err(previous time)` when it is not later than the last one (the caller
    /// reports where).
    ///
    /// # Errors
    /// The last pose's time when `pose.time_us` is not later.
    pub fn push(&mut self, pose: TimedPose) -> Result<(), i64> {
        match self.poses.last() {
            Some(last) if pose.time_us <= last.time_us => Err(last.time_us),
            _ => {
                self.poses.push(pose);
                Ok(())
            }
        }
    }

    /// The poses, oldest first.
    pub fn poses(&self) -> &[TimedPose] {
        &self.poses
    }

    /// Whether every pose has an orientation.
    pub fn has_rotations(&self) -> bool {
        !self.poses.is_empty() && self.poses.iter().all(|p| p.rotation.is_some())
    }

    /// The first and last pose times, µs.
    pub fn span_us(&self) -> Option<(i64, i64)> {
        Some((self.poses.first()?.time_us, self.poses.last()?.time_us))
    }

    /// The pose at `time_us`: linear in position, slerp in orientation (ours, module doc);
    /// exactly a stored pose at its own instant.
    ///
    /// # Errors
    /// [`PoseGap`] when `time_us` is outside the track or in a gap.
    pub fn at(&self, time_us: i64) -> Result<TimedPose, PoseGap> {
        let (first, last) = match (self.poses.first(), self.poses.last()) {
            (Some(f), Some(l)) => (f, l),
            _ => return Err(PoseGap::Empty),
        };
        if time_us < first.time_us {
            return Err(PoseGap::Before);
        }
        if time_us > last.time_us {
            return Err(PoseGap::After);
        }
        let i = self.poses.partition_point(|p| p.time_us < time_us);
        let b = &self.poses[i];
        if b.time_us == time_us {
            return Ok(*b);
        }
        let a = &self.poses[i - 1];
        let gap_us = b.time_us - a.time_us;
        if gap_us > self.max_gap_us {
            return Err(PoseGap::Gap { gap_us });
        }
        let s = (time_us - a.time_us) as f64 / gap_us as f64;
        let rotation = match (a.rotation, b.rotation) {
            (Some(ra), Some(rb)) => Some(ra.try_slerp(&rb, s, 1e-9).unwrap_or(ra)),
            _ => None,
        };
        Ok(TimedPose {
            time_us,
            position: a.position + (b.position - a.position) * s,
            rotation,
        })
    }
}

/// Where the `mvo` task takes each read's antenna position from: the seam between RF-MVO
/// and whatever knows the path.
#[derive(Debug, Clone, PartialEq)]
pub enum PoseSource {
    /// A metric path per antenna (a session's `poses.csv`: motion capture, wheel odometry, a
    /// robot's localisation). Each read's element is the antenna position itself (offset 0)
    /// and the scale is known (γ = 1): Eq. 4.7-4.9 and the γ search are skipped, as in the
    /// thesis' "real-world camera trajectory" case (Sec. 4.7.3).
    Antennas(BTreeMap<u16, PoseTrack>),
    /// The camera's path (camera-to-world rotation + centre) and each antenna's calibrated
    /// offset from the camera in the camera frame (ΔX_{A,C}, metres). Visual odometry pushes
    /// one pose per frame ([`PoseSource::push_camera_pose`]) in its own arbitrary scale
    /// (`metric: false`: γ is searched, Eq. 4.7-4.12); a metric camera path sets `metric`.
    Camera {
        /// Camera centres (VO units, or metres when `metric`) with camera-to-world rotations.
        track: PoseTrack,
        /// ΔX_{A,C} per antenna port, metres, camera axes.
        offsets_m: BTreeMap<u16, Vector3<f64>>,
        /// Whether the track is in metres.
        metric: bool,
    },
}

impl PoseSource {
    /// γ when the path is metric (1), else `None` (searched).
    pub fn known_scale(&self) -> Option<f64> {
        match self {
            Self::Antennas(_) | Self::Camera { metric: true, .. } => Some(1.0),
            Self::Camera { metric: false, .. } => None,
        }
    }

    /// The element of a read of antenna `port` at `time_us`: (X_C, offset) of
    /// [`super::ArraySample`], i.e. the antenna at scale γ is `γ·X_C + offset` (Eq. 4.2, 4.17).
    ///
    /// # Errors
    /// [`PoseGap`]: no track for the port (or no offset for it, or a camera pose without a
    /// rotation: [`PoseGap::Empty`]), or the instant outside the track.
    pub fn element(
        &self,
        port: u16,
        time_us: i64,
    ) -> Result<(Vector3<f64>, Vector3<f64>), PoseGap> {
        match self {
            Self::Antennas(tracks) => {
                let t = tracks.get(&port).ok_or(PoseGap::Empty)?;
                Ok((t.at(time_us)?.position, Vector3::zeros()))
            }
            Self::Camera {
                track, offsets_m, ..
            } => {
                let offset = offsets_m.get(&port).ok_or(PoseGap::Empty)?;
                let pose = track.at(time_us)?;
                let r = pose.rotation.ok_or(PoseGap::Empty)?;
                Ok((pose.position, r * offset))
            }
        }
    }

    /// Appends a camera pose (visual odometry, per frame); `Err` for a source without a camera
    /// track or a pose not later than the last one.
    ///
    /// # Errors
    /// The last pose's time (or `i64::MIN` for an antenna source).
    pub fn push_camera_pose(&mut self, pose: TimedPose) -> Result<(), i64> {
        match self {
            Self::Camera { track, .. } => track.push(pose),
            Self::Antennas(_) => Err(i64::MIN),
        }
    }

    /// Empties the camera track (visual odometry started a new map: a new frame and scale,
    /// never mixed with the old one); nothing for an antenna source.
    pub fn restart_camera_track(&mut self) {
        if let Self::Camera { track, .. } = self {
            *track = PoseTrack {
                poses: Vec::new(),
                max_gap_us: track.max_gap_us,
            };
        }
    }

    /// The camera track's last pose time, µs (`None`: no camera track or no pose yet).
    pub fn camera_track_end_us(&self) -> Option<i64> {
        match self {
            Self::Camera { track, .. } => track.span_us().map(|(_, e)| e),
            Self::Antennas(_) => None,
        }
    }

    /// The ports it can place.
    pub fn ports(&self) -> Vec<u16> {
        match self {
            Self::Antennas(t) => t.keys().copied().collect(),
            Self::Camera { offsets_m, .. } => offsets_m.keys().copied().collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(t: i64, x: f64) -> TimedPose {
        TimedPose {
            time_us: t,
            position: Vector3::new(x, 2.0 * x, 0.0),
            rotation: Some(UnitQuaternion::from_axis_angle(
                &Vector3::z_axis(),
                x.to_radians(),
            )),
        }
    }

    #[test]
    fn interpolates_between_poses_and_refuses_outside() {
        let mut t = PoseTrack::new();
        t.push(p(0, 0.0)).unwrap();
        t.push(p(100, 10.0)).unwrap();
        t.push(p(1_000_000, 20.0)).unwrap();
        assert_eq!(t.push(p(1_000_000, 1.0)), Err(1_000_000));
        // Hand-worked: a quarter of the way from 0 to 10 is 2.5, the angle 2.5°.
        let m = t.at(25).unwrap();
        assert!((m.position - Vector3::new(2.5, 5.0, 0.0)).norm() < 1e-12);
        let angle = m.rotation.unwrap().angle().to_degrees();
        assert!((angle - 2.5).abs() < 1e-9, "{angle}");
        assert_eq!(t.at(100).unwrap(), p(100, 10.0));
        assert_eq!(t.at(-1), Err(PoseGap::Before));
        assert_eq!(t.at(1_000_001), Err(PoseGap::After));
        assert_eq!(t.at(500_000), Err(PoseGap::Gap { gap_us: 999_900 }));
        assert_eq!(PoseTrack::new().at(0), Err(PoseGap::Empty));
    }

    #[test]
    fn a_camera_source_turns_the_offset_with_the_camera() {
        let mut track = PoseTrack::new();
        let quarter =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        for t in [0, 100] {
            track
                .push(TimedPose {
                    time_us: t,
                    position: Vector3::new(t as f64, 0.0, 0.0),
                    rotation: Some(quarter),
                })
                .unwrap();
        }
        let src = PoseSource::Camera {
            track,
            offsets_m: BTreeMap::from([(1, Vector3::new(0.2, 0.0, 0.0))]),
            metric: false,
        };
        // Hand-worked: x turned by 90° about z is y.
        let (c, o) = src.element(1, 50).unwrap();
        assert!((c - Vector3::new(50.0, 0.0, 0.0)).norm() < 1e-12);
        assert!((o - Vector3::new(0.0, 0.2, 0.0)).norm() < 1e-12);
        assert_eq!(src.element(2, 50), Err(PoseGap::Empty));
        assert_eq!(src.known_scale(), None);
        let ants = PoseSource::Antennas(BTreeMap::new());
        assert_eq!(ants.known_scale(), Some(1.0));
    }
}
