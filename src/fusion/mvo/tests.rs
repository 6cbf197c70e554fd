//! RF-MVO end to end on synthetic carts (issue 13's tests). The reads are made here from the
//! plain free-space phase φ = 4πfd/c + φ_h (mod 2π) plus Gaussian noise, with nothing taken
//! from the estimator's code but the input struct.

use std::collections::BTreeMap;
use std::f64::consts::{PI, TAU};

use nalgebra::{Rotation3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::doa::{Doa, SearchFrame};
use super::phase::phase_differences;
use super::spectrum::{coarse_grid, power_eq_4_10, search_eq_4_12, SpectrumArray};
use super::*;

const C: f64 = 299_792_458.0;
/// China band, 16 channels 250 kHz apart (R420 notes; the cart scene's region).
fn channel_hz(ch: u16) -> f64 {
    920.625e6 + 250e3 * f64::from(ch - 1)
}

/// A cart: the camera's real path and heading, antennas fixed to it.
struct Cart {
    /// Real camera position (m) and heading (rad about the VO y axis) at time t (s).
    path: fn(f64) -> (Vector3<f64>, f64),
    /// Antenna phase centres in the camera frame, metres.
    antennas: Vec<(u16, Vector3<f64>)>,
    /// Real metres per VO unit: VO reports real / γ.
    gamma: f64,
    tag: Vector3<f64>,
    duration_s: f64,
    /// Reads per second per antenna (the reader alternates antennas).
    rate_hz: f64,
    /// Dwell per channel, s.
    hop_s: f64,
    noise_rad: f64,
    seed: u64,
}

impl Cart {
    /// φ_h per (antenna, channel), radians.
    fn hardware_phase(port: u16, ch: u16) -> f64 {
        (1.37 * f64::from(port) + 0.61 * f64::from(ch * ch)) % TAU
    }

    /// The reads, each antenna's in time order; channels hop in a fixed pseudo-random order.
    fn reads(&self) -> BTreeMap<u16, Vec<ArraySample>> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let noise = Normal::new(0.0, self.noise_rad.max(1e-300)).unwrap();
        let hops = [1u16, 9, 4, 13, 6, 15, 2, 11, 7, 16, 3, 10, 5, 14, 8, 12];
        let m = self.antennas.len();
        let n = (self.duration_s * self.rate_hz * m as f64) as usize;
        let mut out: BTreeMap<u16, Vec<ArraySample>> = BTreeMap::new();
        for k in 0..n {
            let t = k as f64 / (self.rate_hz * m as f64);
            let (port, offset_cam) = self.antennas[k % m];
            let (cam, heading) = (self.path)(t);
            let r = Rotation3::from_axis_angle(&Vector3::y_axis(), heading);
            let offset = r * offset_cam;
            let ch = hops[((t / self.hop_s) as usize) % hops.len()];
            let f = channel_hz(ch);
            let d = (cam + offset - self.tag).norm();
            let extra = if self.noise_rad > 0.0 {
                noise.sample(&mut rng)
            } else {
                0.0
            };
            let phase =
                (4.0 * PI * f * d / C + Self::hardware_phase(port, ch) + extra).rem_euclid(TAU);
            out.entry(port).or_default().push(ArraySample {
                time_us: (t * 1e6).round() as i64,
                camera: cam / self.gamma,
                offset_m: offset,
                phase_rad: phase,
                channel: ch,
                frequency_hz: f,
                hardware_offset_rad: None,
            });
        }
        out
    }
}

fn arrays_of(reads: &BTreeMap<u16, Vec<ArraySample>>, l: usize) -> Vec<VirtualArray<'_>> {
    reads
        .iter()
        .flat_map(|(port, r)| virtual_arrays(*port, r, l).unwrap())
        .collect()
}

/// The VO frame's x right, y down, z forward; the cart drives along x and swings 12 cm towards
/// a wall ahead (z), turning with its path.
fn curved(t: f64) -> (Vector3<f64>, f64) {
    let v = 0.3;
    let x = v * t;
    let z = 0.12 * (PI * x / 1.2).sin();
    let dz = 0.12 * PI / 1.2 * (PI * x / 1.2).cos();
    // Heading: the camera's x axis along the tangent (1, 0, dz); R_y(θ)·x̂ = (cos θ, 0, −sin θ).
    (Vector3::new(x, 0.0, z), (-dz).atan2(1.0))
}

fn straight(t: f64) -> (Vector3<f64>, f64) {
    (Vector3::new(0.3 * t, 0.0, 0.0), 0.0)
}

/// Antennas 35 cm apart along travel, one 15 cm below the camera and one 15 cm above.
fn staggered() -> Vec<(u16, Vector3<f64>)> {
    vec![
        (1, Vector3::new(-0.175, 0.15, 0.0)),
        (2, Vector3::new(0.175, -0.15, 0.0)),
    ]
}

#[test]
fn spectrum_peaks_at_the_true_doa_and_scale_on_a_noiseless_array() {
    // Far field (tag 1 km away) so Eq. 4.1 holds; a 3-D path so the direction is unique.
    let frame = SearchFrame::from_boresight(&Vector3::z_axis());
    let truth = Doa {
        azimuth_deg: 60.0,
        elevation_deg: 35.0,
    };
    let u = frame.direction(truth);
    let gamma = 0.6;
    let f = 922.125e6;
    let offsets = [Vector3::new(-0.2, 0.1, 0.0), Vector3::new(0.2, -0.1, 0.0)];
    let tag = Vector3::new(0.2, 0.0, 0.0) - u.into_inner() * 1000.0;
    let mut arrays = Vec::new();
    let mut mod_pi = Vec::new();
    for o in offsets {
        let samples: Vec<ArraySample> = (0..60)
            .map(|i| {
                let t = i as f64 / 40.0;
                let real = Vector3::new(0.3 * t, 0.06 * (4.0 * t).sin(), 0.05 * (3.0 * t).cos());
                let d = (real + o - tag).norm();
                ArraySample {
                    time_us: i,
                    camera: real / gamma,
                    offset_m: o,
                    phase_rad: (4.0 * PI * f * d / C).rem_euclid(TAU),
                    channel: 7,
                    frequency_hz: f,
                    hardware_offset_rad: None,
                }
            })
            .collect();
        let pairs = phase_differences(&samples, PhaseModulus::TwoPi);
        assert_eq!(pairs.len(), 59);
        arrays.push(SpectrumArray::new(&samples, &pairs, PhaseModulus::TwoPi));
        // The same reads from a PR-ASK mode: π added to every third phase (R420 notes).
        let flipped: Vec<ArraySample> = samples
            .iter()
            .enumerate()
            .map(|(i, s)| ArraySample {
                phase_rad: s.phase_rad + if i % 3 == 0 { PI } else { 0.0 },
                ..*s
            })
            .collect();
        let pairs = phase_differences(&flipped, PhaseModulus::Pi);
        mod_pi.push(SpectrumArray::new(&flipped, &pairs, PhaseModulus::Pi));
    }
    // Exact: P = 1 at the truth (up to the far-field residue).
    for a in &arrays {
        assert!(power_eq_4_10(a, &u, gamma) > 1.0 - 1e-6);
    }
    let dirs = coarse_grid(&frame, 5.0);
    let gammas: Vec<f64> = (2..=15).map(|k| 0.1 * k as f64).collect();
    let refs: Vec<&SpectrumArray> = arrays.iter().collect();
    let peak = search_eq_4_12(&refs, &dirs, &gammas, &mut Vec::new()).unwrap();
    assert!((peak.scale - gamma).abs() < 1e-9, "γ = {}", peak.scale);
    for d in &peak.directions {
        let got = frame.doa(d);
        assert!(
            (got.azimuth_deg - 60.0).abs() < 1e-6 && (got.elevation_deg - 35.0).abs() < 1e-6,
            "{got:?}"
        );
    }
    assert!(peak.mean_power > 1.0 - 1e-4, "{}", peak.mean_power);
    // Neighbouring cells and γ values are lower, if only slightly: each term of Eq. 4.10 sees
    // one 7.5 mm step, so 5° off the truth costs ~1e-4 of P (the spectrum's lobe is wide).
    let at_truth = power_eq_4_10(&arrays[0], &u, gamma);
    for (da, db) in [(5.0, 0.0), (-5.0, 0.0), (0.0, 5.0), (0.0, -5.0)] {
        let off = frame.direction(Doa {
            azimuth_deg: 60.0 + da,
            elevation_deg: 35.0 + db,
        });
        assert!(power_eq_4_10(&arrays[0], &off, gamma) < at_truth - 1e-5);
    }
    for dg in [-0.1, 0.1] {
        assert!(power_eq_4_10(&arrays[0], &u, gamma + dg) < at_truth - 1e-5);
    }
    // Mod-π phases with PhaseModulus::Pi peak at the same place.
    let refs: Vec<&SpectrumArray> = mod_pi.iter().collect();
    let peak = search_eq_4_12(&refs, &dirs, &gammas, &mut Vec::new()).unwrap();
    assert!((peak.scale - gamma).abs() < 1e-9, "γ = {}", peak.scale);
    assert!(peak.directions.iter().all(|d| d.dot(&u) > 1.0 - 1e-9));
    assert!(peak.mean_power > 1.0 - 1e-4);
}

fn curved_cart(noise_rad: f64, seed: u64) -> Cart {
    Cart {
        path: curved,
        antennas: staggered(),
        gamma: 0.568,
        tag: Vector3::new(0.6, 0.05, 0.8),
        duration_s: 4.0,
        rate_hz: 40.0,
        hop_s: 2.0,
        noise_rad,
        seed,
    }
}

fn whole_track() -> MvoSettings {
    MvoSettings {
        selection: Selection::WholeTrack,
        ..MvoSettings::default()
    }
}

/// Position error (m), scale error and answer of both selections (the thesis' and the whole
/// track) on one cart, from one run of the groups.
fn errors(cart: &Cart, settings: &MvoSettings) -> [(f64, f64, TagEstimate); 2] {
    let reads = cart.reads();
    let arrays = arrays_of(&reads, settings.array_len);
    let locator = Locator::new(settings).unwrap();
    let all = locator.estimate_arrays(&arrays).unwrap();
    let thesis = locator.lowest_hdop(&all).unwrap();
    let track = super::track::refine_over_track(&arrays, &all, settings).unwrap();
    [thesis, track].map(|e| {
        // Global frame: origin at the camera's first position, which is the real origin here.
        let err = (e.position_m.coords - cart.tag).norm();
        (err, (e.scale - cart.gamma).abs(), e)
    })
}

#[test]
fn a_curved_cart_recovers_tag_and_scale() {
    // σ = 0.1 rad, three times the R420's median phase noise, the thesis' settings. Over seeds
    // 1-10 (the ignored `diagnose_seeds`, run with --release): the thesis' lowest-HDOP group
    // is 11-27 cm off (mean 20), γ off by up to 0.078 (mean 0.044); the whole track 1.3-7.7
    // cm (mean 4.4), γ off by up to 0.015 (mean 0.007). Seed 2 is the whole track's worst.
    let [(e, s, thesis), (e2, s2, track)] = errors(&curved_cart(0.1, 2), &MvoSettings::default());
    assert!(
        e < 0.35 && s < 0.1,
        "thesis' selection: {e} m, γ off by {s}"
    );
    assert!(e2 < 0.10 && s2 < 0.03, "whole track: {e2} m, γ off by {s2}");
    assert_eq!(thesis.method, Selection::LowestHdop);
    assert_eq!(track.method, Selection::WholeTrack);
    assert_eq!(thesis.geometry, Geometry::Determined);
    assert_eq!((thesis.arrays, thesis.skipped.len()), (101, 0));
    assert!(thesis.hdop.is_finite() && thesis.hdop > 0.0 && track.hdop < thesis.hdop);
}

#[test]
fn a_noiseless_curved_cart_is_recovered_to_millimetres() {
    // Table 4.3's 10° grid (the optimisation refines at 1° all the same), on 3 s of reads.
    let cart = Cart {
        duration_s: 3.0,
        ..curved_cart(0.0, 1)
    };
    let settings = MvoSettings {
        doa_step_deg: 10.0,
        ..MvoSettings::default()
    };
    for (e, s, est) in errors(&cart, &settings) {
        assert!(
            e < 0.005 && s < 0.002,
            "{:?}: {e} m, γ off by {s}",
            est.method
        );
    }
    // A tag first read 1 s into the run is still placed from the VO frame's origin (Eq. 4.19
    // anchored at X_C = 0), where every tag of the run is.
    let mut reads = cart.reads();
    for r in reads.values_mut() {
        r.drain(..40);
    }
    let arrays = arrays_of(&reads, 60);
    assert!(arrays[0].samples[0].camera.norm() > 0.4);
    for selection in [Selection::LowestHdop, Selection::WholeTrack] {
        let s = MvoSettings {
            selection,
            ..settings.clone()
        };
        let e = locate_tag(&arrays, &s).unwrap();
        let err = (e.position_m.coords - cart.tag).norm();
        assert!(err < 0.005, "{selection:?}: {err} m");
    }
}

#[test]
fn a_known_path_skips_the_scale_search() {
    // Sec. 4.7.3's "real-world camera trajectory": VO in metres, γ = 1 known.
    let cart = Cart {
        gamma: 1.0,
        ..curved_cart(0.1, 4)
    };
    let reads = cart.reads();
    let arrays = arrays_of(&reads, 60);
    for selection in [Selection::LowestHdop, Selection::WholeTrack] {
        let settings = MvoSettings {
            known_scale: Some(1.0),
            selection,
            ..MvoSettings::default()
        };
        let e = locate_tag(&arrays, &settings).unwrap();
        assert_eq!(e.scale, 1.0);
        let err = (e.position_m.coords - cart.tag).norm();
        assert!(
            err < if selection == Selection::WholeTrack {
                0.05
            } else {
                0.2
            },
            "{selection:?}: {err}"
        );
    }
}

#[test]
fn a_straight_pass_with_antennas_in_line_leaves_a_circle() {
    // The simulator's cart scene: both antennas at one height, side by side along travel, on a
    // straight path. Only the distance from the path and the position along it are fixed.
    let cart = Cart {
        path: straight,
        antennas: vec![
            (1, Vector3::new(-0.175, 0.0, 0.0)),
            (2, Vector3::new(0.175, 0.0, 0.0)),
        ],
        tag: Vector3::new(0.6, 0.1, 0.8),
        ..curved_cart(0.1, 5)
    };
    let settings = MvoSettings {
        doa_step_deg: 10.0,
        selection: Selection::WholeTrack,
        ..MvoSettings::default()
    };
    let reads = cart.reads();
    let arrays = arrays_of(&reads, 60);
    let e = locate_tag(&arrays, &settings).unwrap();
    let Geometry::Circle {
        axis,
        radius_m,
        axis_point_m,
    } = e.geometry
    else {
        panic!("{:?}", e.geometry);
    };
    assert!(axis.x.abs() > 0.999, "{axis:?}");
    let truth_radius = cart.tag.y.hypot(cart.tag.z);
    assert!((radius_m - truth_radius).abs() < 0.05, "radius {radius_m}");
    assert!(
        (axis_point_m.x - cart.tag.x).abs() < 0.05,
        "along {}",
        axis_point_m.x
    );
    // The family's member in front of the antennas (+z) is returned.
    let front = Vector3::new(axis_point_m.x, 0.0, radius_m);
    assert!(
        (e.position_m.coords - front).norm() < 1e-6,
        "{}",
        e.position_m
    );
}

#[test]
fn bad_inputs_give_typed_errors() {
    let short = Cart {
        duration_s: 2.0,
        ..curved_cart(0.0, 6)
    };
    let reads = short.reads();
    let arrays = arrays_of(&reads, 60);
    let settings = MvoSettings::default();
    assert_eq!(locate_tag(&[], &settings), Err(MvoError::NoArrays));
    // Too few reads for one array.
    assert!(matches!(
        virtual_arrays(1, &reads[&1][..59], 60),
        Err(MvoError::TooFewReads {
            reads: 59,
            needed: 60,
            ..
        })
    ));
    // One antenna.
    let one: Vec<_> = arrays.iter().filter(|a| a.antenna == 1).copied().collect();
    assert_eq!(
        locate_tag(&one, &settings),
        Err(MvoError::TooFewAntennas {
            found: 1,
            needed: 2
        })
    );
    // Arrays of another L.
    let l40 = arrays_of(&reads, 40);
    assert!(matches!(
        locate_tag(&l40, &settings),
        Err(MvoError::ArrayLength { len: 40, .. })
    ));
    // A NaN from VO, caught by the array builder and by the locator for arrays made by hand.
    let mut broken = reads.clone();
    broken.get_mut(&2).unwrap()[30].camera.x = f64::NAN;
    assert!(matches!(
        virtual_arrays(2, &broken[&2], 60),
        Err(MvoError::NonFinite {
            what: "camera position",
            index: 30
        })
    ));
    let by_hand: Vec<VirtualArray<'_>> = broken
        .iter()
        .flat_map(|(port, r)| {
            (0..=r.len() - 60).map(move |index| VirtualArray {
                antenna: *port,
                index,
                samples: &r[index..index + 60],
            })
        })
        .collect();
    assert!(matches!(
        locate_tag(&by_hand, &settings),
        Err(MvoError::NonFinite { .. })
    ));
    // One array of one antenna (allowed with min_antennas = 1): every element gets that
    // array's DOA (Eq. 4.13 has nothing else to average), so all of Eq. 4.15's lines are
    // parallel. (With both antennas' arrays the two bundles cross, and that suffices.)
    let lone: Vec<_> = one.iter().filter(|a| a.index == 0).copied().collect();
    let single = MvoSettings {
        min_antennas: 1,
        ..MvoSettings::default()
    };
    let reason = match locate_tag(&lone, &single) {
        Err(MvoError::NoEstimate { arrays: 1, reason }) => *reason,
        other => panic!("{other:?}"),
    };
    assert!(
        matches!(reason, MvoError::ParallelLines { .. }),
        "{reason:?}"
    );
    // A cart that never moves.
    let still = Cart {
        path: |_| (Vector3::zeros(), 0.0),
        ..curved_cart(0.05, 7)
    };
    let r = still.reads();
    let reason = match locate_tag(&arrays_of(&r, 60), &settings) {
        Err(MvoError::NoEstimate { reason, .. }) => *reason,
        other => panic!("{other:?}"),
    };
    assert_eq!(reason, MvoError::NoMotion);

    // A channel per read: without offsets no phase difference is usable; with the hardware
    // offsets supplied, the pairs across hops are, and the tag is found.
    let hopping = Cart {
        hop_s: 1.0 / 80.0,
        ..short
    };
    let mut r = hopping.reads();
    let reason = match locate_tag(&arrays_of(&r, 60), &settings) {
        Err(MvoError::NoEstimate { reason, .. }) => *reason,
        other => panic!("{other:?}"),
    };
    assert!(
        matches!(reason, MvoError::TooFewPairs { usable: 0, .. }),
        "{reason:?}"
    );
    for (port, reads) in r.iter_mut() {
        for s in reads.iter_mut() {
            s.hardware_offset_rad = Some(Cart::hardware_phase(*port, s.channel));
        }
    }
    let e = locate_tag(&arrays_of(&r, 60), &whole_track()).unwrap();
    let err = (e.position_m.coords - hopping.tag).norm();
    assert!(err < 0.01, "{err}");
}

#[test]
#[ignore]
fn diagnose_seeds() {
    let noise: f64 = std::env::var("MVO_NOISE")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.1);
    let loc = Locator::new(&MvoSettings::default()).unwrap();
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for seed in 1..=10 {
        let cart = curved_cart(noise, seed);
        let reads = cart.reads();
        let arrays = arrays_of(&reads, 60);
        let all = loc.estimate_arrays(&arrays).unwrap();
        let (e, o) = all
            .estimates
            .iter()
            .zip(&all.origins_m)
            .min_by(|x, y| x.0.hdop.total_cmp(&y.0.hdop))
            .unwrap();
        let lowest = ((e.local_position_m + o + all.anchor_m).coords - cart.tag).norm();
        let t = super::track::refine_over_track(&arrays, &all, loc.settings()).unwrap();
        let track = (t.position_m.coords - cart.tag).norm();
        eprintln!(
            "seed {seed}: lowest-hdop {lowest:.4} m γ {:.4} | whole track {track:.4} m γ {:.4} hdop {:.3} rms {:.4}",
            e.scale, t.scale, t.hdop, t.residual_rms_m
        );
        a.push((lowest, (e.scale - cart.gamma).abs()));
        b.push((track, (t.scale - cart.gamma).abs()));
    }
    let mean = |v: &[(f64, f64)], k: usize| {
        v.iter()
            .map(|p| if k == 0 { p.0 } else { p.1 })
            .sum::<f64>()
            / v.len() as f64
    };
    eprintln!(
        "lowest-hdop: mean {:.4} m, scale {:.4}; whole track: mean {:.4} m, scale {:.4}",
        mean(&a, 0),
        mean(&a, 1),
        mean(&b, 0),
        mean(&b, 1)
    );
}
