//! Per-array cost of RF-MVO (`tagsight::fusion::mvo`, thesis ch. 4) with the thesis' defaults
//! (L = 60, Δα = Δβ = 5°, Δγ = 0.1, Δα_opt = 1°, μ = 20°, Algorithm 1 with ρ¹ = 0.01, 𝕃 = 30),
//! and with the exhaustive 1° grid (Δα = Δβ = 1°), against the thesis' 1.376 s and 20.7 s
//! (Table 4.3).
//!
//! Workload: a cart as in the module's tests, made here independently: the camera drives
//! 0.3 m/s along x and swings 12 cm towards a wall and back, turning with its path; two
//! antennas 35 cm apart along travel, one 15 cm below the camera and one 15 cm above; 40 reads
//! a second per antenna, the reader alternating between them; China hopping (2 s dwell);
//! phase φ = 4πfd/c + φ_h mod 2π with σ = 0.1 rad noise; VO positions at 1/0.568 of the real
//! ones; a tag 0.8 m ahead. 2.5 s of reads: 100 per antenna, 41 arrays per antenna, 41 array
//! groups. The scale range is Eq. 4.8-4.9's alone (no configured bounds): about 0.1-3.0, 30 γ
//! values.
//!
//! `per_array/*`: `Locator::estimate_arrays` over all 41 groups (initialisation of every
//! group: pairs, Eq. 4.7-4.12, Eq. 4.20; then Algorithm 1 and HDOP for every group), the time
//! divided by 41: what each new array costs in steady state. `kernels/*`: the parts for one
//! group. `whole_track`: ours, Eq. 4.22 over all 200 reads from the groups' estimates
//! (excluding the groups).
//!
//! `taskset -c 1 cargo bench --bench mvo` (results in docs/BENCHMARKS.md).

use std::collections::BTreeMap;
use std::f64::consts::{PI, TAU};
use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{Rotation3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use tagsight::fusion::mvo::doa::SearchFrame;
use tagsight::fusion::mvo::optimize::{minimise, Descent, JointProblem};
use tagsight::fusion::mvo::phase::phase_differences;
use tagsight::fusion::mvo::scale::{scale_grid, scale_range};
use tagsight::fusion::mvo::spectrum::{
    coarse_grid, refine_eq_4_20, search_eq_4_12, RefinementPatch, SpectrumArray,
};
use tagsight::fusion::mvo::track::refine_over_track;
use tagsight::fusion::mvo::{
    virtual_arrays, ArraySample, Locator, MvoSettings, PhaseModulus, VirtualArray,
};

const C: f64 = 299_792_458.0;
const GAMMA: f64 = 0.568;
const RATE_HZ: f64 = 40.0;
const SECONDS: f64 = 2.5;

/// The one place this benchmark reads the real clock: it times code.
#[allow(clippy::disallowed_methods)] // a benchmark measures wall time; nothing here is replayed
fn now() -> Instant {
    Instant::now()
}

fn reads() -> BTreeMap<u16, Vec<ArraySample>> {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let noise = Normal::new(0.0, 0.1).expect("σ > 0");
    let tag = Vector3::new(0.6, 0.05, 0.8);
    let antennas = [
        (1u16, Vector3::new(-0.175, 0.15, 0.0)),
        (2u16, Vector3::new(0.175, -0.15, 0.0)),
    ];
    let hops = [1u16, 9, 4, 13, 6, 15, 2, 11];
    let mut out: BTreeMap<u16, Vec<ArraySample>> = BTreeMap::new();
    let n = (SECONDS * RATE_HZ * 2.0) as usize;
    for k in 0..n {
        let t = k as f64 / (2.0 * RATE_HZ);
        let (port, offset_cam) = antennas[k % 2];
        let x = 0.3 * t;
        let cam = Vector3::new(x, 0.0, 0.12 * (PI * x / 1.2).sin());
        let heading = (-(0.12 * PI / 1.2 * (PI * x / 1.2).cos())).atan2(1.0);
        let offset = Rotation3::from_axis_angle(&Vector3::y_axis(), heading) * offset_cam;
        let ch = hops[(t / 2.0) as usize % hops.len()];
        let f = 920.625e6 + 250e3 * f64::from(ch - 1);
        let d = (cam + offset - tag).norm();
        let hw = (1.37 * f64::from(port) + 0.61 * f64::from(ch)) % TAU;
        let phase = (4.0 * PI * f * d / C + hw + noise.sample(&mut rng)).rem_euclid(TAU);
        out.entry(port).or_default().push(ArraySample {
            time_us: (t * 1e6).round() as i64,
            camera: cam / GAMMA,
            offset_m: offset,
            phase_rad: phase,
            channel: ch,
            frequency_hz: f,
            hardware_offset_rad: None,
        });
    }
    out
}

fn arrays(reads: &BTreeMap<u16, Vec<ArraySample>>) -> Vec<VirtualArray<'_>> {
    reads
        .iter()
        .flat_map(|(p, r)| virtual_arrays(*p, r, 60).expect("enough reads"))
        .collect()
}

fn bench(c: &mut Criterion) {
    let reads = reads();
    let arrays = arrays(&reads);
    let groups = arrays.iter().filter(|a| a.antenna == 1).count() as u32;

    let mut g = c.benchmark_group("mvo");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(20));
    for (name, step) in [
        ("per_array/thesis_defaults_5deg", 5.0),
        ("per_array/exhaustive_1deg", 1.0),
    ] {
        let settings = MvoSettings {
            doa_step_deg: step,
            ..MvoSettings::default()
        };
        let locator = Locator::new(&settings).expect("valid settings");
        let check = locator.estimate_arrays(&arrays).expect("estimates");
        assert_eq!(check.estimates.len() + check.skipped.len(), groups as usize);
        g.bench_function(name, |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    let t0 = now();
                    black_box(locator.estimate_arrays(black_box(&arrays)).ok());
                    total += t0.elapsed() / groups;
                }
                total
            })
        });
    }

    // One group's parts: the first arrays of both antennas.
    let settings = MvoSettings::default();
    let one: Vec<_> = arrays.iter().filter(|a| a.index == 20).collect();
    let pairs: Vec<_> = one
        .iter()
        .map(|a| phase_differences(a.samples, PhaseModulus::TwoPi))
        .collect();
    let spectra: Vec<SpectrumArray> = one
        .iter()
        .zip(&pairs)
        .map(|(a, p)| SpectrumArray::new(a.samples, p, PhaseModulus::TwoPi))
        .collect();
    let refs: Vec<&SpectrumArray> = spectra.iter().collect();
    let inputs: Vec<_> = one
        .iter()
        .zip(&pairs)
        .map(|(a, p)| (a.samples, p.as_slice()))
        .collect();
    let range = scale_range(&inputs, 0.5, 0.04, None, None).expect("range");
    let gammas = scale_grid(range, 0.1).expect("grid");
    let frame = SearchFrame::from_boresight(&settings.boresight);
    let coarse = coarse_grid(&frame, 5.0);
    let patch = RefinementPatch::new(1.0, 20.0);
    let mut scratch = Vec::new();
    let peak = search_eq_4_12(&refs, &coarse, &gammas, &mut scratch).expect("peak");
    eprintln!(
        "one group: {} + {} pairs, {} γ values in [{:.3}, {:.3}], {} directions",
        pairs[0].len(),
        pairs[1].len(),
        gammas.len(),
        range.min,
        range.max,
        coarse.len()
    );
    g.bench_function("kernels/spectrum_eq_4_12_5deg", |b| {
        b.iter(|| black_box(search_eq_4_12(&refs, &coarse, &gammas, &mut scratch)))
    });
    g.bench_function("kernels/refine_eq_4_20_two_arrays", |b| {
        b.iter(|| {
            for (s, u) in spectra.iter().zip(&peak.directions) {
                black_box(refine_eq_4_20(
                    s,
                    u,
                    peak.scale,
                    &patch,
                    &frame,
                    &mut scratch,
                ));
            }
        })
    });
    let origin = one[0].samples[0].camera;
    let problem = JointProblem::new(&inputs, &origin);
    let descent = Descent {
        initial_damping: 0.01,
        max_loops: 30,
        threshold_m: 1e-6,
        fixed_scale: false,
    };
    let start = nalgebra::Point3::new(0.35, 0.1, 0.7);
    g.bench_function("kernels/lm_eq_4_22_from_10cm_off", |b| {
        b.iter(|| black_box(minimise(&problem, start, 0.6, &descent)))
    });
    let locator = Locator::new(&settings).expect("valid");
    let all = locator.estimate_arrays(&arrays).expect("estimates");
    g.bench_function("whole_track", |b| {
        b.iter(|| black_box(refine_over_track(&arrays, &all, &settings)))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
