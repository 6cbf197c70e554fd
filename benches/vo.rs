//! Per-frame cost of the monocular VO (`vision::vo`) at 960x540 on frames the simulator
//! renders of the cart scene, on one core (OpenCV and rayon limited to one thread):
//! - `vo/orb_extract`: ORB + bucketing + undistortion of one frame;
//! - `vo/per_frame`: a fresh tracker over the first 2 s (60 frames: initialisation, tracking,
//!   keyframes with their bundle adjustment), the mean per frame;
//!
//! and, measured once before those, the distribution over the same frames split into plain
//! tracking frames and keyframes (printed: mean, median, p95, max).
//!
//! The tracker gets the scene's intrinsics here: this measures time, not accuracy
//! (`tests/vo.rs` and `examples/vo_session.rs` calibrate first).
//!
//! `cargo bench --bench vo`

use std::time::{Duration, Instant};

use criterion::{criterion_group, Criterion};
use opencv::core::Mat;

use tagsight::sim::render::Renderer;
use tagsight::sim::scene::Scene;
use tagsight::vision::plane::CameraIntrinsics;
use tagsight::vision::vo::features::{ExtractorConfig, FeatureExtractor};
use tagsight::vision::vo::{VisualOdometry, VoConfig};

const FRAMES: usize = 60;

fn setup() -> (CameraIntrinsics, Vec<(i64, Mat)>) {
    let scene = Scene::shipped("cart").expect("shipped cart scene");
    let k = scene.camera.intrinsics;
    let intrinsics = CameraIntrinsics {
        width: scene.camera.width,
        height: scene.camera.height,
        fx: k.fx,
        fy: k.fy,
        cx: k.cx,
        cy: k.cy,
        distortion: k.distortion,
    };
    let mut r = Renderer::new();
    let frames = (0..FRAMES)
        .map(|i| {
            let t = scene.start_utc_ns + (i as f64 * 1e9 / scene.camera.fps).round() as i64;
            let img = r
                .render(&scene.state_at(scene.t_s_at(t)).world_snapshot(&scene))
                .expect("render");
            (t, img)
        })
        .collect();
    (intrinsics, frames)
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn describe(name: &str, mut ms: Vec<f64>) {
    ms.sort_by(f64::total_cmp);
    let mean = ms.iter().sum::<f64>() / ms.len().max(1) as f64;
    eprintln!(
        "vo/{name}: n = {}, mean {mean:.2} ms, median {:.2} ms, p95 {:.2} ms, max {:.2} ms",
        ms.len(),
        percentile(&ms, 0.5),
        percentile(&ms, 0.95),
        ms.last().copied().unwrap_or(f64::NAN)
    );
}

fn bench(c: &mut Criterion) {
    opencv::core::set_num_threads(1).expect("cv::setNumThreads");
    let (intrinsics, frames) = setup();

    // The distribution, once.
    for _ in 0..2 {
        let mut vo = VisualOdometry::new(intrinsics, VoConfig::default()).expect("vo");
        let (mut track, mut kf, mut other) = (Vec::new(), Vec::new(), Vec::new());
        for (t, f) in &frames {
            #[allow(clippy::disallowed_methods)] // a benchmark measures wall time
            let start = Instant::now();
            let out = vo.process(f, *t);
            let ms = start.elapsed().as_secs_f64() * 1e3;
            match (out.pose.is_some(), out.keyframe) {
                (true, true) => kf.push(ms),
                (true, false) => track.push(ms),
                _ => other.push(ms),
            }
        }
        describe("tracking_frames", track);
        describe("keyframes", kf);
        describe("initialising_frames", other);
    }

    let mut ex = FeatureExtractor::new(ExtractorConfig::default(), intrinsics).expect("orb");
    c.bench_function("vo/orb_extract", |b| {
        b.iter(|| ex.extract(&frames[10].1).expect("extract"))
    });

    let mut g = c.benchmark_group("vo");
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    g.bench_function("per_frame", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                let mut vo = VisualOdometry::new(intrinsics, VoConfig::default()).expect("vo");
                #[allow(clippy::disallowed_methods)] // a benchmark measures wall time
                let start = Instant::now();
                for (t, f) in &frames {
                    std::hint::black_box(vo.process(f, *t));
                }
                total += start.elapsed() / FRAMES as u32;
            }
            total
        });
    });
    g.finish();
}

criterion_group!(benches, bench);

fn main() {
    // One core: apex-solver's linearisation runs on rayon's global pool.
    std::env::set_var("RAYON_NUM_THREADS", "1");
    benches();
    Criterion::default().configure_from_args().final_summary();
}
