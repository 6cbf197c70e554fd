//! Cost of the focus task's self-calibration (`fusion::focus::calibration::self_calibration`):
//! offering one decision's trajectory (28 steps × 2 antennas: the consensus test, then the
//! samples added), and one re-estimate with full windows (600 samples × 32 (port, channel)),
//! with and without the antenna refinement. The per-frame cost is the first times the
//! decisions per frame, plus the second divided by the frames in an interval (10 s × 30 fps).
//!
//! `cargo bench --bench self_calibration` (results in docs/BENCHMARKS.md).

use std::collections::BTreeMap;
use std::f64::consts::PI;
use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tagsight::fusion::focus::calibration::self_calibration::{
    PhaseSample, SelfCalParams, SelfCalibration,
};
use tagsight::fusion::focus::phase::round_trip_phase;
use tagsight::fusion::focus::{OffsetEntry, PhaseOffsetTable};

const PORTS: [(u16, [f64; 3]); 2] = [(1, [-0.175, 0.0, -1.8]), (2, [0.175, 0.0, -1.8])];

fn freq(ch: u16) -> f64 {
    920.625e6 + 250e3 * f64::from(ch - 1)
}

fn trajectory(rng: &mut ChaCha8Rng, ch: u16) -> Vec<PhaseSample> {
    let y = if rng.gen_bool(0.5) { 0.12 } else { -0.12 };
    let x0 = rng.gen_range(-0.35..-0.25);
    let mut v = Vec::new();
    for i in 0..28 {
        let p = Point3::new(x0 + 0.006 * f64::from(i), y, -0.1);
        for (port, a) in PORTS {
            let d = (p - Point3::from(a)).norm();
            v.push(PhaseSample {
                antenna: port,
                channel: ch,
                frequency_hz: freq(ch),
                phase_rad: (round_trip_phase(freq(ch), d)
                    + 0.3 * f64::from(port)
                    + rng.gen_range(-0.1..0.1))
                .rem_euclid(PI),
                tag_m: p,
            });
        }
    }
    v
}

fn full(
    refine: bool,
) -> (
    SelfCalibration,
    PhaseOffsetTable,
    BTreeMap<u16, Point3<f64>>,
) {
    let ants: Vec<(u16, Point3<f64>)> = PORTS.iter().map(|&(p, a)| (p, a.into())).collect();
    let params = SelfCalParams {
        refine_antennas: refine,
        ..SelfCalParams::default()
    };
    let mut cal = SelfCalibration::new(params, &ants).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut table = PhaseOffsetTable::new();
    for ch in 1..=16 {
        for _ in 0..30 {
            cal.add_trajectory(&trajectory(&mut rng, ch), 0);
        }
        for (port, _) in PORTS {
            table
                .insert(OffsetEntry {
                    antenna: port,
                    channel: ch,
                    frequency_hz: freq(ch),
                    offset_rad: 1.0,
                })
                .unwrap();
        }
    }
    (cal, table, ants.into_iter().collect())
}

fn bench(c: &mut Criterion) {
    let (mut cal, table, ants) = full(false);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let trajs: Vec<Vec<PhaseSample>> = (0..64).map(|i| trajectory(&mut rng, 1 + i % 16)).collect();
    let mut i = 0;
    c.bench_function("self_calibration/offer_trajectory_28_steps", |b| {
        b.iter(|| {
            i = (i + 1) % trajs.len();
            // As the task offers a sliding trajectory: tested whole, its newest step added.
            black_box(cal.add_trajectory(black_box(&trajs[i]), 54))
        })
    });
    c.bench_function("self_calibration/update_offsets_only_19200_samples", |b| {
        b.iter(|| black_box(cal.update(&table, &ants)))
    });
    let (mut cal, table, ants) = full(true);
    c.bench_function("self_calibration/update_with_antennas_19200_samples", |b| {
        b.iter(|| black_box(cal.update(&table, &ants)))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
