//! Hand-made geometry: two ceiling antennas 35 cm apart 1.7 m above a tag plane (belt frame
//! with z down, as the tools' files have it), boxes crossing on two lanes, 16 China channels.

use super::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::f64::consts::{FRAC_PI_2, PI};

const PORTS: [(u16, [f64; 3]); 2] = [(1, [-0.175, 0.0, -1.8]), (2, [0.175, 0.0, -1.8])];

fn freq(ch: u16) -> f64 {
    920.625e6 + 250e3 * f64::from(ch - 1)
}

fn antennas(shift: [f64; 3]) -> BTreeMap<u16, Point3<f64>> {
    PORTS
        .iter()
        .map(|&(p, a)| {
            (
                p,
                Point3::new(a[0] + shift[0], a[1] + shift[1], a[2] + shift[2]),
            )
        })
        .collect()
}

/// True offsets: 2πfτ + c per port, mod π (as a cable delay makes them).
fn truth() -> BTreeMap<(u16, u16), f64> {
    let mut t = BTreeMap::new();
    for (port, tau, c) in [(1u16, 51e-9, 0.7), (2, 49e-9, 2.3)] {
        for ch in 1..=16 {
            t.insert((port, ch), wrap_pi(2.0 * PI * freq(ch) * tau + c));
        }
    }
    t
}

fn table(offsets: &BTreeMap<(u16, u16), f64>) -> PhaseOffsetTable {
    let mut t = PhaseOffsetTable::new();
    for (&(antenna, channel), &o) in offsets {
        t.insert(OffsetEntry {
            antenna,
            channel,
            frequency_hz: freq(channel),
            offset_rad: o,
        })
        .unwrap();
    }
    t
}

/// One box's pass: `steps` frames along x from −0.3 to 0.3 m on lane `y`, one channel, both
/// antennas; the camera's position of the tag is `camera_err` off the truth plus 3 mm noise;
/// `wrong`: 0 a right match; 1 the phases are those of a tag on a box on the other lane 10 cm
/// behind (a wrong match moving alike: the consensus test cannot see it); 2 those of a static
/// tag beside the belt (a false-positive tag matched to a box: the consensus test refuses it).
fn pass(
    rng: &mut ChaCha8Rng,
    truth: &BTreeMap<(u16, u16), f64>,
    channel: u16,
    y: f64,
    wrong: u8,
) -> Vec<PhaseSample> {
    let ants = antennas([0.0; 3]);
    let phase_noise = Normal::new(0.0, 0.1).unwrap();
    let pos_noise = Normal::new(0.0, 0.003).unwrap();
    let x0 = rng.gen_range(-0.35..-0.25);
    let mut out = Vec::new();
    for i in 0..20 {
        let x = x0 + 0.03 * f64::from(i);
        let seen = Point3::new(x + pos_noise.sample(rng), y + pos_noise.sample(rng), -0.1);
        // A wrong match: the tag is on another box (the other lane, 10 cm behind).
        let tag = match wrong {
            0 => Point3::new(x, y, -0.1),
            1 => Point3::new(x - 0.1, -y, -0.1),
            _ => Point3::new(0.2, -0.8, 0.0),
        };
        for (&port, a) in &ants {
            let f = freq(channel);
            let phase = round_trip_phase(f, (tag - a).norm())
                + truth[&(port, channel)]
                + phase_noise.sample(rng);
            out.push(PhaseSample {
                antenna: port,
                channel,
                frequency_hz: f,
                phase_rad: wrap_pi(phase),
                tag_m: seen,
            });
        }
    }
    out
}

/// Feeds `passes` passes per channel (a fraction `wrong` of them wrong matches), updating
/// every 16 passes; returns the last report.
fn run(
    cal: &mut SelfCalibration,
    loaded: &PhaseOffsetTable,
    loaded_ants: &BTreeMap<u16, Point3<f64>>,
    passes: usize,
    wrong: f64,
    seed: u64,
) -> SelfCalReport {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let t = truth();
    let mut last = None;
    for k in 0..passes {
        for ch in 1..=16 {
            let y = if rng.gen_bool(0.5) { 0.12 } else { -0.12 };
            let w = if rng.gen_bool(wrong) {
                rng.gen_range(1..=2)
            } else {
                0
            };
            cal.add_trajectory(&pass(&mut rng, &t, ch, y, w), 0);
        }
        if k % 4 == 3 {
            last = Some(cal.update(loaded, loaded_ants));
        }
    }
    last.unwrap()
}

fn worst_offset_error(table: &PhaseOffsetTable) -> f64 {
    truth()
        .iter()
        .map(|(&(a, c), &o)| wrap_half_pi(table.offset(a, c, freq(c)).unwrap() - o).abs())
        .fold(0.0, f64::max)
}

#[test]
fn offsets_wrong_by_up_to_half_pi_are_recovered() {
    // Loaded offsets wrong by up to π/2 (the most a mod-π offset can be), per channel.
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let wrong: BTreeMap<_, _> = truth()
        .into_iter()
        .map(|(k, o)| (k, o + rng.gen_range(-FRAC_PI_2..FRAC_PI_2)))
        .collect();
    let loaded = table(&wrong);
    let ants = antennas([0.0; 3]);
    let params = SelfCalParams {
        refine_antennas: false,
        ..SelfCalParams::default()
    };
    let mut cal = SelfCalibration::new(params, &PORTS.map(|(p, a)| (p, a.into()))).unwrap();
    let r = run(&mut cal, &loaded, &ants, 24, 0.0, 1);
    assert_eq!(r.state, SelfCalState::Converged, "{r:?}");
    assert_eq!((r.channels_ready, r.channels), (32, 32));
    let (new, _) = r.candidate.clone().expect("better than the loaded table");
    // 0.1 rad phase noise, 3 mm camera noise (0.12 rad), ≥ 240 samples a channel.
    assert!(
        worst_offset_error(&new) < 0.05,
        "{}",
        worst_offset_error(&new)
    );
    assert!(r.residual_rms_rad < r.loaded_residual_rms_rad);
    assert!(r.residual_rms_rad < 0.2, "{r:?}");
    // Installing it: the next update offers nothing (not better by min_improvement).
    let again = cal.update(&new, &ants);
    assert!(again.candidate.is_none());
}

#[test]
fn twenty_percent_wrong_matches_are_tolerated() {
    let loaded = table(&truth().into_iter().map(|(k, o)| (k, o + 1.3)).collect());
    let ants = antennas([0.0; 3]);
    let params = SelfCalParams {
        refine_antennas: false,
        ..SelfCalParams::default()
    };
    let mut cal = SelfCalibration::new(params, &PORTS.map(|(p, a)| (p, a.into()))).unwrap();
    let r = run(&mut cal, &loaded, &ants, 32, 0.2, 2);
    assert_eq!(r.state, SelfCalState::Converged, "{r:?}");
    let (new, _) = r.candidate.unwrap();
    assert!(
        worst_offset_error(&new) < 0.06,
        "{}",
        worst_offset_error(&new)
    );
    // The consensus test refused the static tags' trajectories; the trimming took the
    // mirror lane's.
    let (used, refused) = cal.trajectories();
    assert!(refused > 0 && used > refused, "{used} {refused}");
}

#[test]
fn antennas_two_centimetres_off_are_refined_along_the_belt_and_across_it() {
    let loaded = table(&truth().into_iter().map(|(k, o)| (k, o - 0.9)).collect());
    // 2 cm off horizontally (the height is not identifiable from a belt 1.7 m below: module
    // doc; the test keeps it exact so the offsets can be checked against the truth).
    let ants = antennas([0.014, -0.014, 0.0]);
    let mut cal = SelfCalibration::new(
        SelfCalParams::default(),
        &ants.iter().map(|(&p, &a)| (p, a)).collect::<Vec<_>>(),
    )
    .unwrap();
    let r = run(&mut cal, &loaded, &ants, 40, 0.1, 4);
    assert_eq!(r.state, SelfCalState::Converged, "{r:?}");
    let (new, positions) = r.candidate.unwrap();
    let exact = antennas([0.0; 3]);
    for (port, pos) in positions {
        let d = pos - exact[&port];
        assert!(d.x.hypot(d.y) < 0.005, "port {port}: {d:?}");
    }
    for (_, refinement) in &r.antennas {
        match refinement {
            Refinement::Refined { directions, .. } => assert!(*directions >= 2),
            other => panic!("{other:?}"),
        }
    }
    assert!(
        worst_offset_error(&new) < 0.1,
        "{}",
        worst_offset_error(&new)
    );
}

#[test]
fn a_singular_geometry_is_refused() {
    // Every sample at one point: no direction of the antenna position is determined.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let noise = Normal::new(0.0, 0.05).unwrap();
    let a = Point3::new(0.0, 0.0, -1.8);
    let x = Point3::new(0.1, 0.05, -0.1);
    let f = freq(1);
    let s: Vec<(f64, Point3<f64>)> = (0..200)
        .map(|_| {
            (
                wrap_pi(round_trip_phase(f, (x - a).norm()) + 0.4 + noise.sample(&mut rng)),
                x,
            )
        })
        .collect();
    let channels: ChannelSamples<'_> = vec![(f, s.as_slice())];
    let p = SelfCalParams::default();
    let shifted = a + Vector3::new(0.02, 0.0, 0.0);
    assert_eq!(
        refine_antenna_position(&channels, shifted, shifted, &p),
        Refinement::IllConditioned
    );
    // Tags on a sphere about the antenna (every distance equal) are as singular.
    let sphere: Vec<(f64, Point3<f64>)> = (0..200)
        .map(|i| {
            let t = f64::from(i) * 0.01;
            let x = a + Vector3::new(0.3 * t.cos(), 0.3 * t.sin(), 1.65);
            (wrap_pi(round_trip_phase(f, (x - a).norm()) + 0.4), x)
        })
        .collect();
    let channels: ChannelSamples<'_> = vec![(f, sphere.as_slice())];
    assert!(matches!(
        refine_antenna_position(&channels, a, a, &p),
        Refinement::IllConditioned
            | Refinement::Refined {
                directions: 1..=2,
                ..
            }
    ));
    // Too few samples.
    let channels: ChannelSamples<'_> = vec![(f, &s[..3])];
    assert_eq!(
        refine_antenna_position(&channels, a, a, &p),
        Refinement::TooFewSamples
    );
}

#[test]
fn noise_never_converges_and_the_loaded_calibration_is_kept() {
    let loaded = table(&truth());
    let ants = antennas([0.0; 3]);
    let params = SelfCalParams {
        refine_antennas: false,
        max_unconverged_updates: 5,
        ..SelfCalParams::default()
    };
    let mut cal = SelfCalibration::new(params, &PORTS.map(|(p, a)| (p, a.into()))).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut states = Vec::new();
    for _ in 0..8 {
        for ch in 1..=16u16 {
            for port in [1u16, 2] {
                for _ in 0..20 {
                    cal.add_sample(&PhaseSample {
                        antenna: port,
                        channel: ch,
                        frequency_hz: freq(ch),
                        phase_rad: rng.gen_range(0.0..PI),
                        tag_m: Point3::new(rng.gen_range(-0.3..0.3), 0.12, -0.1),
                    });
                }
            }
        }
        let r = cal.update(&loaded, &ants);
        assert!(r.candidate.is_none(), "{r:?}");
        states.push(r.state);
    }
    assert!(!states.contains(&SelfCalState::Converged), "{states:?}");
    assert_eq!(
        states.last(),
        Some(&SelfCalState::NotConverging),
        "{states:?}"
    );
    // Uniform phases: trajectories are refused by the consensus test too.
    let mut rng = ChaCha8Rng::seed_from_u64(10);
    let noise: Vec<PhaseSample> = (0..20)
        .map(|i| PhaseSample {
            antenna: 1,
            channel: 3,
            frequency_hz: freq(3),
            phase_rad: rng.gen_range(0.0..PI),
            tag_m: Point3::new(-0.3 + 0.03 * f64::from(i), 0.12, -0.1),
        })
        .collect();
    assert!(!cal.add_trajectory(&noise, 0));
}

#[test]
fn drift_after_convergence_keeps_the_old_calibration() {
    let loaded = table(&truth().into_iter().map(|(k, o)| (k, o + 0.7)).collect());
    let ants = antennas([0.0; 3]);
    let params = SelfCalParams {
        refine_antennas: false,
        window: 200,
        ..SelfCalParams::default()
    };
    let mut cal = SelfCalibration::new(params, &PORTS.map(|(p, a)| (p, a.into()))).unwrap();
    let r = run(&mut cal, &loaded, &ants, 24, 0.0, 6);
    assert_eq!(r.state, SelfCalState::Converged);
    let (good, _) = r.candidate.unwrap();
    // The hardware jumps by 1 rad on every channel: once the windows hold mostly new samples
    // the estimate jumps, which is drift, not convergence.
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let jumped: BTreeMap<_, _> = truth().into_iter().map(|(k, o)| (k, o + 1.0)).collect();
    let mut states = Vec::new();
    for k in 0..12 {
        for ch in 1..=16 {
            cal.add_trajectory(&pass(&mut rng, &jumped, ch, 0.12, 0), 0);
        }
        if k % 2 == 1 {
            let r = cal.update(&good, &ants);
            if r.state == SelfCalState::Drifting {
                assert!(r.candidate.is_none());
            }
            states.push(r.state);
        }
    }
    assert!(states.contains(&SelfCalState::Drifting), "{states:?}");
}

#[test]
fn the_consensus_test_is_blind_to_the_offset() {
    // A right match scores the same whatever the offsets are; a wrong one scores lower.
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let t = truth();
    let shifted: BTreeMap<_, _> = t.iter().map(|(&k, &o)| (k, o + 1.1)).collect();
    let ants = antennas([0.0; 3]);
    let right = pass(&mut rng, &t, 5, 0.12, 0);
    let mut rng2 = ChaCha8Rng::seed_from_u64(8);
    let right_shifted = pass(&mut rng2, &shifted, 5, 0.12, 0);
    let c1 = trajectory_coherence_per_antenna(&right, &ants).unwrap();
    let c2 = trajectory_coherence_per_antenna(&right_shifted, &ants).unwrap();
    assert!((c1 - c2).abs() < 1e-9 && c1 > 0.95, "{c1} {c2}");
    let wrong = pass(&mut rng, &t, 5, 0.12, 2);
    let c3 = trajectory_coherence_per_antenna(&wrong, &ants).unwrap();
    assert!(c3 < c1, "{c3} {c1}");
    // Unknown antenna: no answer.
    let mut odd = right.clone();
    odd[0].antenna = 9;
    assert!(trajectory_coherence_per_antenna(&odd, &ants).is_none());
}

#[test]
fn trimmed_offset_is_exact_mod_pi_and_ignores_outliers() {
    // Hand-worked: 8 samples at 3.0 (≡ 3.0 − π mod π = −0.1416) and 2 far off.
    let xs = [3.0, 3.0 + PI, 3.0 - PI, 3.0, 3.0, 3.0, 3.0, 3.0, 1.3, 1.6];
    let (o, n, rms) = trimmed_offset_mod_pi(&xs, 0.5).unwrap();
    assert!((o - 3.0).abs() < 1e-9, "{o}");
    assert_eq!(n, 8);
    assert!(rms < 1e-9);
    assert!(trimmed_offset_mod_pi(&[], 0.5).is_none());
    assert!(
        (truncated_rms([0.1, -0.1, 3.0].into_iter(), 0.5) - ((0.01 + 0.01 + 0.25) / 3.0f64).sqrt())
            .abs()
            < 1e-12
    );
}

#[test]
fn bad_parameters_and_antennas_are_named() {
    let e = SelfCalibration::new(
        SelfCalParams {
            min_samples: 0,
            drift_rad: 0.01,
            ..SelfCalParams::default()
        },
        &[],
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("min_samples") && e.contains("stable_rad"), "{e}");
    let nan = Point3::new(f64::NAN, 0.0, 0.0);
    assert!(SelfCalibration::new(SelfCalParams::default(), &[(1, nan)]).is_err());
    assert_eq!(
        SelfCalState::from_code(SelfCalState::Drifting.code()),
        Some(SelfCalState::Drifting)
    );
    assert_eq!(SelfCalState::from_code(77), None);
}
