//! What converting one camera frame to BGR costs (`tagsight::source::camera::convert`), at the
//! sizes a webcam gives: YUYV through `cvtColor`, MJPG through `imdecode` (JPEG quality 90 of
//! a textured, noisy picture, like a camera's). The camera source does one of these per frame
//! on its own thread, so at 30 fps it has 33 ms. Results: `docs/BENCHMARKS.md`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use opencv::core::{self, Mat, Rect, Scalar, Vector, CV_8UC3};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};
use tagsight::source::camera::convert::{mjpg_to_bgr, yuyv_to_bgr};

/// A picture with edges, gradients and sensor-like noise (σ 4 grey levels), seeded.
fn picture(w: i32, h: i32) -> Mat {
    let mut m = Mat::new_rows_cols_with_default(h, w, CV_8UC3, Scalar::all(0.0)).unwrap();
    for y in 0..h {
        let v = f64::from(40 + 160 * y / h);
        imgproc::line(
            &mut m,
            core::Point::new(0, y),
            core::Point::new(w - 1, y),
            Scalar::new(v, v * 0.8, 255.0 - v, 0.0),
            1,
            imgproc::LINE_8,
            0,
        )
        .unwrap();
    }
    for i in 0..24 {
        let (x, y) = ((i * 97) % w, (i * 61) % h);
        imgproc::rectangle(
            &mut m,
            Rect::new(x, y, w / 8, h / 8),
            Scalar::new(f64::from(i * 10), 200.0, f64::from(255 - i * 10), 0.0),
            -1,
            imgproc::LINE_8,
            0,
        )
        .unwrap();
    }
    let mut noise = Mat::new_rows_cols_with_default(h, w, CV_8UC3, Scalar::all(0.0)).unwrap();
    core::set_rng_seed(7).unwrap();
    core::randn(&mut noise, &Scalar::all(0.0), &Scalar::all(4.0)).unwrap();
    let mut out = Mat::default();
    core::add(&m, &noise, &mut out, &core::no_array(), -1).unwrap();
    out
}

fn jpeg(m: &Mat) -> Vec<u8> {
    let mut out = Vector::<u8>::new();
    let params = Vector::<i32>::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, 90]);
    imgcodecs::imencode(".jpg", m, &mut out, &params).unwrap();
    out.to_vec()
}

/// YUYV bytes of a picture: Y from a grey conversion, U and V at mid-scale with a ramp (the
/// conversion's cost does not depend on the values).
fn yuyv(w: u32, h: u32) -> Vec<u8> {
    (0..w * h)
        .flat_map(|i| {
            let y = (i * 7 % 220 + 16) as u8;
            let c = (128 + (i / 2) % 40) as u8;
            [y, c]
        })
        .collect()
}

fn convert(c: &mut Criterion) {
    let mut g = c.benchmark_group("camera_convert");
    g.throughput(Throughput::Elements(1));
    for (w, h) in [(640u32, 480u32), (1280, 720), (1920, 1080)] {
        let label = format!("{w}x{h}");
        let y = yuyv(w, h);
        assert!(yuyv_to_bgr(&y, w, h, 0).is_ok());
        g.bench_with_input(BenchmarkId::new("yuyv_to_bgr", &label), &y, |b, y| {
            b.iter(|| yuyv_to_bgr(std::hint::black_box(y), w, h, 0).unwrap())
        });
        let j = jpeg(&picture(w as i32, h as i32));
        assert!(mjpg_to_bgr(&j, w, h).is_ok());
        g.bench_with_input(BenchmarkId::new("mjpg_to_bgr", &label), &j, |b, j| {
            b.iter(|| mjpg_to_bgr(std::hint::black_box(j), w, h).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, convert);
criterion_main!(benches);
