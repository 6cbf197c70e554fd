//! Per-sample cost of RF-Orien3D inference (`tagsight::fusion::orien3d`, thesis Sec. 5.3.2):
//! the feature image of Eq. 5.13–5.14 (closed-form multipath term at each of the 46 × 23
//! directions) and the CNN's forward pass on it (burn, `flex` CPU backend), for one sample at a
//! time, as the task would run them; plus the orientation spectrum of Eq. 5.6 for comparison.
//!
//! Model: the committed pattern file `config/orien3d/e51_pair_4cm.patterns.json` with the
//! thesis' ε²ρ = 1.027, φ_T = π; weights `config/orien3d/cnn.weights` (a fresh network if
//! absent: the cost is the same). The fingerprint: the model's own at (α, β) = (52°, 28°) with
//! ρ_m = 0.3.
//!
//! One core: `RAYON_NUM_THREADS=1 taskset -c 1 cargo bench --bench orien3d` (results in
//! docs/BENCHMARKS.md).

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use burn::module::Module;
use burn::tensor::Device;
use criterion::{criterion_group, criterion_main, Criterion};
use num_complex::Complex64;
use tagsight::antenna::file;
use tagsight::fusion::orien3d::cnn::{infer, load_weights, OrientationNet};
use tagsight::fusion::orien3d::model::PairModel;
use tagsight::fusion::orien3d::multipath::feature_image_eq_5_14;
use tagsight::fusion::orien3d::spectrum::estimate_eq_5_11;

fn bench(c: &mut Criterion) {
    let set =
        file::load(Path::new("config/orien3d/e51_pair_4cm.patterns.json")).expect("pattern file");
    let model = PairModel::from_pattern_set(&set, 1.027, std::f64::consts::PI).expect("model");
    let fp = model.fingerprint(13, 7, Complex64::from_polar(0.3, 1.0));
    let device = Device::flex();
    let net = load_weights(Path::new("config/orien3d/cnn.weights"), &device)
        .map(|(n, _)| n)
        .unwrap_or_else(|_| OrientationNet::new(&device).valid());
    let image = feature_image_eq_5_14(&model, &fp).expect("image");

    let mut g = c.benchmark_group("orien3d");
    g.measurement_time(Duration::from_secs(5));
    g.bench_function("feature_image_eq_5_14", |b| {
        b.iter(|| feature_image_eq_5_14(black_box(&model), black_box(&fp)).unwrap())
    });
    g.bench_function("cnn_forward_one_sample", |b| {
        b.iter(|| infer(&net, &[black_box(&image)], &device).unwrap())
    });
    g.bench_function("sample_image_plus_cnn", |b| {
        b.iter(|| {
            let im = feature_image_eq_5_14(black_box(&model), black_box(&fp)).unwrap();
            infer(&net, &[&im], &device).unwrap()
        })
    });
    g.bench_function("spectrum_eq_5_6_argmin", |b| {
        b.iter(|| estimate_eq_5_11(black_box(&model), black_box(&fp)).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
