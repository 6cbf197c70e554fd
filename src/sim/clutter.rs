//! Room clutter: the diffuse scattering a real room adds to every antenna–tag channel (floor
//! and ceiling fixtures, the gantry's frame, shelving and furniture, people standing by),
//! drawn as point scatterers (thesis Fig. 3.2's reflector `W`, [`channel::Reflector`]) at
//! random places in the room, each with its own `μ_W` and `φ_W`.
//!
//! Why: without it the simulated world is far cleaner than a real one. Issue 12 (item 9)
//! measured public real-reader data (one antenna stepped along a 1 m aperture past static tags
//! 0.45–0.9 m away): per (tag, channel) profile, the RMS phase residual to the free-space model
//! is 0.344 rad median (0.25–0.29 rad once 1–2 cm of tag-position error are allowed for).
//! The same geometry simulated with no reflector gives 0.002 rad, with one wall 1.5 m behind
//! the tags 0.12 rad. [`ROOM_SCATTERERS`] and [`ROOM_MU_MAX`] are chosen so that this
//! statistic ([`phase_residual_rms_rad`] over [`reference_aperture_profiles`]) lands on that
//! measurement; the test `reference_aperture_residual_is_as_rich_as_a_real_room` keeps it in
//! 0.2–0.45 rad. Nothing here is an estimator's equation: the channel is the simulator's full
//! product form (Eq. 3.1) with these scatterers as more `W_i`.
//!
//! The scatterers are static (people walking by are not modelled: a moving scatterer would add
//! time variation that no scene needs yet).

use nalgebra::{Point3, Unit, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use super::channel::{self, Antenna, Reflector, ReportModel, Tag, SPEED_OF_LIGHT_MPS};

/// How many scatterers a room has by default: a modelling choice (enough independent paths
/// that their sum is diffuse, thesis Sec. 3.2.2's `Σ_i` over reflectors); its strength is set
/// by [`ROOM_MU_MAX`].
pub const ROOM_SCATTERERS: u32 = 40;

/// Largest `μ_W` of a room scatterer; each draws `U[0, ROOM_MU_MAX]`. Chosen against the
/// measurement of issue 12 item 9: with [`ROOM_SCATTERERS`] = 40, the reference aperture's
/// median residual (exact tag positions, the notes' phase noise; 512 profiles, 4 rooms) is
/// 0.308 rad at 0.65 (0.352 at 0.75, 0.389 at 0.85, 0.246 at 0.7 with 24 scatterers): between
/// the real data's 0.344 rad and its 0.25–0.29 rad once tag-position error is allowed for,
/// since the simulated positions are exact.
pub const ROOM_MU_MAX: f64 = 0.65;

/// No scatterer closer than this to an antenna or a tag, m: a scatterer within the antenna's
/// or the tag's near field (λ/2π ≈ 5 cm, [`channel::WALL_NEAR_FIELD_M`]) is part of it, and
/// anything within a few centimetres would be a neighbour object, which scenes place
/// themselves.
pub const ROOM_KEEP_OUT_M: f64 = 0.25;

/// A room's diffuse scatterers, as a scene file gives them (`[clutter]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Clutter {
    /// How many point scatterers (default [`ROOM_SCATTERERS`]).
    #[serde(default = "default_scatterers")]
    pub scatterers: u32,
    /// Largest `μ_W`; each scatterer draws `U[0, mu_max]` (default [`ROOM_MU_MAX`]).
    #[serde(default = "default_mu_max")]
    pub mu_max: f64,
    /// One corner of the room box, m (world frame).
    pub room_min_m: [f64; 3],
    /// The opposite corner, m.
    pub room_max_m: [f64; 3],
    /// No scatterer within this distance of an antenna or a tag at any time, m (default
    /// [`ROOM_KEEP_OUT_M`]).
    #[serde(default = "default_keep_out")]
    pub keep_out_m: f64,
    /// Seed of the room (default: the scene's `seed`). Sessions in one room (a calibration
    /// session and the traffic after it) give the same value.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
}

fn default_scatterers() -> u32 {
    ROOM_SCATTERERS
}

fn default_mu_max() -> f64 {
    ROOM_MU_MAX
}

fn default_keep_out() -> f64 {
    ROOM_KEEP_OUT_M
}

impl Clutter {
    /// The default room clutter in the box `room_min_m`..`room_max_m`.
    pub fn room(room_min_m: [f64; 3], room_max_m: [f64; 3]) -> Self {
        Self {
            scatterers: ROOM_SCATTERERS,
            mu_max: ROOM_MU_MAX,
            room_min_m,
            room_max_m,
            keep_out_m: ROOM_KEEP_OUT_M,
            seed: None,
        }
    }
}

/// The scatterers of `clutter`: scatterer `i` is drawn from its own stream of the room's
/// seed (`clutter.seed`, else `scene_seed`): position uniform in the room box, `μ_W` uniform
/// in `[0, mu_max]`, `φ_W` uniform in `[0, 2π)`; one within `keep_out_m` of a point of
/// `occupied` (antennas and tags over the session) is left out, not redrawn. So one room seed
/// is one room whatever stands in it: a calibration session and the traffic after it share
/// their scatterers except those the equipment displaces.
pub fn room_scatterers(
    clutter: &Clutter,
    scene_seed: u64,
    occupied: &[Point3<f64>],
) -> Vec<Reflector> {
    let seed = clutter.seed.unwrap_or(scene_seed);
    let (lo, hi) = (clutter.room_min_m, clutter.room_max_m);
    let keep_out2 = clutter.keep_out_m * clutter.keep_out_m;
    (0..clutter.scatterers)
        .filter_map(|i| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xc1a7_7e40_5ca7_7e55);
            rng.set_stream(u64::from(i));
            let p = Point3::new(
                draw_between(&mut rng, lo[0], hi[0]),
                draw_between(&mut rng, lo[1], hi[1]),
                draw_between(&mut rng, lo[2], hi[2]),
            );
            let mu = rng.gen::<f64>() * clutter.mu_max;
            let phi = rng.gen::<f64>() * std::f64::consts::TAU;
            occupied
                .iter()
                .all(|q| (p - q).norm_squared() >= keep_out2)
                .then_some(Reflector {
                    position: p,
                    mu,
                    phi,
                })
        })
        .collect()
}

fn draw_between(rng: &mut ChaCha8Rng, a: f64, b: f64) -> f64 {
    let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
    lo + rng.gen::<f64>() * (hi - lo)
}

/// RMS phase residual of one (tag, channel) profile to the free-space model, rad: with
/// `r_i = φ_i − 4πf·d_i/c` (the round trip, thesis Sec. 3.2.2's `2πfd/c` each way) and the
/// constant `c` that best explains the profile modulo π (the R420's π ambiguity, Eq. 3.6),
/// `sqrt(mean(wrap_π(r_i − c)²))` with `wrap_π` into `[−π/2, π/2)`. `c` is the half-angle of
/// the circular mean of `e^{j2r_i}` (the doubled angle removes the π ambiguity). `None` for
/// fewer than two samples or a non-finite value.
pub fn phase_residual_rms_rad(f_hz: f64, profile: &[(f64, f64)]) -> Option<f64> {
    if profile.len() < 2 || !f_hz.is_finite() {
        return None;
    }
    let k2 = 2.0 * std::f64::consts::TAU * f_hz / SPEED_OF_LIGHT_MPS;
    let residual: Vec<f64> = profile.iter().map(|&(d, phi)| phi - k2 * d).collect();
    if residual.iter().any(|r| !r.is_finite()) {
        return None;
    }
    let (s, c) = residual.iter().fold((0.0, 0.0), |(s, c), r| {
        (s + (2.0 * r).sin(), c + (2.0 * r).cos())
    });
    let offset = 0.5 * s.atan2(c);
    let half_pi = std::f64::consts::FRAC_PI_2;
    let sum2: f64 = residual
        .iter()
        .map(|r| {
            let w = (r - offset + half_pi).rem_euclid(std::f64::consts::PI) - half_pi;
            w * w
        })
        .sum();
    Some((sum2 / residual.len() as f64).sqrt())
}

/// The reference aperture of issue 12 item 9, as the simulator sees it: one thesis patch
/// antenna (8 dBi, boresight +y) stepped in 1 cm steps along x over 1 m at 1 m height; eight
/// static single-dipole tags (vertical) 0.45–0.9 m in front of the aperture; the 16 China
/// channels; `reflectors` (e.g. [`room_scatterers`] of a room around it) as the room.
/// Phases are the full channel's (Eq. 3.1) with the notes' R420 phase noise at each read's
/// RSSI. Returns each (tag, channel) profile's [`phase_residual_rms_rad`].
pub fn reference_aperture_profiles(reflectors: &[Reflector], seed: u64) -> Vec<f64> {
    let model = ReportModel::r420_notes();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let boresight = Unit::new_normalize(Vector3::y());
    let tags: Vec<Tag> = [0.45, 0.6, 0.75, 0.9]
        .iter()
        .flat_map(|&y| {
            [-0.2, 0.2].map(|x| {
                Tag::single_dipole(Point3::new(x, y, 1.0), Unit::new_normalize(Vector3::z()))
            })
        })
        .collect();
    let mut out = Vec::new();
    for tag in &tags {
        for ch in 0..channel::CHINA_CHANNEL_COUNT {
            let f_hz =
                channel::CHINA_CHANNEL_1_HZ + f64::from(ch) * channel::CHINA_CHANNEL_SPACING_HZ;
            let profile: Vec<(f64, f64)> = (0..=100)
                .filter_map(|i| {
                    let x = -0.5 + f64::from(i) * 0.01;
                    let antenna = Antenna::thesis(Point3::new(x, 0.0, 1.0), boresight);
                    let b = channel::link_budget(
                        f_hz,
                        30.0,
                        &antenna,
                        tag,
                        reflectors,
                        &[],
                        channel::READER_MAX_SENSITIVITY_DBM,
                    )
                    .ok()?;
                    let sigma = channel::phase_noise_sigma_rad(&model, b.rssi_dbm);
                    let z: f64 = rng.sample(StandardNormal);
                    let d = (tag.position - antenna.position).norm();
                    Some((d, b.channel.arg() + sigma * z))
                })
                .collect();
            if let Some(r) = phase_residual_rms_rad(f_hz, &profile) {
                out.push(r);
            }
        }
    }
    out
}

/// The reference room around [`reference_aperture_profiles`]' aperture: a 5 × 5.5 × 3 m box
/// (floor at z = 0, the aperture 1 m above it, 2 m of room behind it and 3.5 m in front).
pub fn reference_room() -> Clutter {
    Clutter::room([-2.5, -2.0, 0.0], [2.5, 3.5, 3.0])
}

/// The points [`reference_aperture_profiles`] occupies (antenna path and tags), for the
/// keep-out of [`room_scatterers`].
pub fn reference_aperture_occupied() -> Vec<Point3<f64>> {
    let mut v: Vec<Point3<f64>> = (0..=10)
        .map(|i| Point3::new(-0.5 + f64::from(i) * 0.1, 0.0, 1.0))
        .collect();
    for y in [0.45, 0.6, 0.75, 0.9] {
        for x in [-0.2, 0.2] {
            v.push(Point3::new(x, y, 1.0));
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Median of the finite values of `v` (`None` if there are none).
    fn median(v: &[f64]) -> Option<f64> {
        let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        crate::stats::median(&mut s)
    }

    #[test]
    fn residual_of_a_free_space_profile_is_zero_whatever_its_offset_and_pi_jumps() {
        let f = 921e6;
        let k2 = 2.0 * std::f64::consts::TAU * f / SPEED_OF_LIGHT_MPS;
        let profile: Vec<(f64, f64)> = (0..50)
            .map(|i| {
                let d = 0.5 + 0.01 * f64::from(i);
                let jump = if i % 7 == 0 {
                    std::f64::consts::PI
                } else {
                    0.0
                };
                (d, k2 * d + 1.234 + jump)
            })
            .collect();
        let r = phase_residual_rms_rad(f, &profile).unwrap();
        assert!(r < 1e-9, "{r}");
    }

    #[test]
    fn residual_of_a_square_wave_is_its_amplitude() {
        // Hand-worked: residuals alternating ±0.3 around the offset: RMS exactly 0.3.
        let f = 921e6;
        let k2 = 2.0 * std::f64::consts::TAU * f / SPEED_OF_LIGHT_MPS;
        let profile: Vec<(f64, f64)> = (0..40)
            .map(|i| {
                let d = 0.6 + 0.013 * f64::from(i);
                let e = if i % 2 == 0 { 0.3 } else { -0.3 };
                (d, k2 * d - 2.0 + e)
            })
            .collect();
        let r = phase_residual_rms_rad(f, &profile).unwrap();
        assert!((r - 0.3).abs() < 1e-9, "{r}");
        assert_eq!(phase_residual_rms_rad(f, &profile[..1]), None);
    }

    #[test]
    fn scatterers_keep_out_of_the_occupied_points_and_stay_in_the_room() {
        let room = reference_room();
        let occ = reference_aperture_occupied();
        for seed in 0..5 {
            let s = room_scatterers(&room, seed, &occ);
            let all = room_scatterers(&room, seed, &[]);
            assert_eq!(all.len(), ROOM_SCATTERERS as usize);
            assert!(
                s.len() + 3 >= all.len(),
                "few left out: {} of {}",
                s.len(),
                all.len()
            );
            assert!(
                s.iter().all(|w| all.contains(w)),
                "the same room, less what is occupied"
            );
            for w in &s {
                assert!(occ
                    .iter()
                    .all(|q| (w.position - q).norm() >= ROOM_KEEP_OUT_M));
                for a in 0..3 {
                    assert!(
                        w.position[a] >= room.room_min_m[a] && w.position[a] <= room.room_max_m[a]
                    );
                }
                assert!((0.0..=ROOM_MU_MAX).contains(&w.mu));
            }
            assert_eq!(
                s,
                room_scatterers(&room, seed, &occ),
                "same seed, same room"
            );
        }
        let crowded = Clutter {
            keep_out_m: 100.0,
            ..reference_room()
        };
        assert!(room_scatterers(&crowded, 1, &occ).is_empty());
    }

    /// Issue 12 item 9: the reference aperture in the default room gives a median RMS phase
    /// residual within 0.2–0.45 rad (real data: 0.344 rad), against ~0 with no room.
    #[test]
    fn reference_aperture_residual_is_as_rich_as_a_real_room() {
        let empty = median(&reference_aperture_profiles(&[], 1)).unwrap();
        assert!(empty < 0.1, "no room: {empty}");
        let mut all = Vec::new();
        for seed in 0..4 {
            let room = room_scatterers(&reference_room(), seed, &reference_aperture_occupied());
            all.extend(reference_aperture_profiles(&room, seed));
        }
        let m = median(&all).unwrap();
        eprintln!(
            "reference aperture: median RMS residual {m:.3} rad over {} profiles",
            all.len()
        );
        assert!(
            (0.2..=0.45).contains(&m),
            "median RMS phase residual {m} rad"
        );
    }
}
