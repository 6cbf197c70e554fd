//! The known path of a simulated cart session, `poses.csv` (format: `docs/SESSIONS.md`,
//! parser `crate::source::replay::poses`): what a motion-capture system tracking the cart
//! would have logged. Rows at [`MOCAP_RATE_HZ`] for each antenna's phase centre (the radome
//! centre the channel model radiates from) and the camera centre, each with its body-to-world
//! rotation (the cart's for an antenna, camera-to-world for the camera), positions with the
//! system's error added. Only scenes with a cart have one.

use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::scene::Scene;
use crate::source::replay::poses::{to_csv, PoseSourceId};

/// Rows per second per source. Assumed: a marker-based motion-capture system (OptiTrack,
/// Vicon) logs rigid bodies at 100-360 Hz; 100 Hz, the low end.
pub const MOCAP_RATE_HZ: f64 = 100.0;
/// Per-axis position error of the logged poses, metres (Gaussian, independent per row).
/// Assumed: marker-based motion capture locates rigid bodies to about a millimetre over a
/// room-sized volume; σ = 1 mm.
pub const MOCAP_POSITION_SIGMA_M: f64 = 0.001;
/// Stream of the random generator for the pose errors, mixed into the scene's seed (so the
/// RF and video draws are unchanged by writing poses).
const POSE_NOISE_STREAM: u64 = 0x706f_7365_735f_6373;

/// `poses.csv` text for `scene`, or `None` when it has no cart. Rotations are logged exactly
/// (assumed: a rigid body's orientation error, ~0.1°, moves a 35 cm lever by < 1 mm; not
/// modelled).
pub fn cart_poses_csv(scene: &Scene) -> Option<String> {
    scene.world.cart.as_ref()?;
    let mut rng = ChaCha8Rng::seed_from_u64(scene.seed ^ POSE_NOISE_STREAM);
    let noise = Normal::new(0.0, MOCAP_POSITION_SIGMA_M).ok()?;
    let mut jitter = || {
        Vector3::new(
            noise.sample(&mut rng),
            noise.sample(&mut rng),
            noise.sample(&mut rng),
        )
    };
    let n = (scene.duration_s * MOCAP_RATE_HZ).floor() as u64;
    let mut rows = Vec::with_capacity((n as usize + 1) * (scene.reader.antennas.len() + 1));
    for i in 0..=n {
        let t_s = i as f64 / MOCAP_RATE_HZ;
        let t_us = scene.utc_ns_at(t_s) / 1000;
        let state = scene.state_at(t_s);
        let cart_rot = state
            .cart
            .map_or_else(UnitQuaternion::identity, |c| c.rotation);
        for a in &state.antennas {
            rows.push((
                t_us,
                PoseSourceId::Antenna(a.port),
                a.position_m.coords + jitter(),
                Some(cart_rot),
            ));
        }
        rows.push((
            t_us,
            PoseSourceId::Camera,
            state.camera_to_world.translation.vector + jitter(),
            Some(state.camera_to_world.rotation),
        ));
    }
    Some(to_csv(&rows))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::source::replay::poses::parse;

    #[test]
    fn a_cart_scene_has_poses_within_the_error_of_the_truth() {
        let scene = Scene::shipped_with_overrides("cart", &["duration_s=1.0"]).unwrap();
        let text = cart_poses_csv(&scene).unwrap();
        let poses = parse(std::path::Path::new("poses.csv"), &text).unwrap();
        assert_eq!(poses.antennas.len(), 2);
        let track = &poses.antennas[&1];
        assert_eq!(track.poses().len(), 101);
        let mut worst: f64 = 0.0;
        for p in track.poses() {
            let t_s = scene.t_s_at(p.time_us * 1000);
            let truth = scene.state_at(t_s).antennas[0].position_m.coords;
            worst = worst.max((p.position - truth).norm());
        }
        assert!(
            worst > 0.0 && worst < 6.0 * MOCAP_POSITION_SIGMA_M,
            "{worst}"
        );
        assert!(poses.camera.unwrap().has_rotations());
        let conveyor = Scene::shipped("conveyor").unwrap();
        assert!(cart_poses_csv(&conveyor).is_none());
    }
}
