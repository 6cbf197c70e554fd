//! Per-stage cost of the vision side of RF-Focus at 640x480 on one core (OpenCV limited to one
//! thread; run under `taskset -c 1`): MOG2 foreground, the gradient edge map, Edge Boxes naive
//! (whole frame, OpenCV defaults) against the foreground/reduced-scale route, pixel -> world,
//! and the whole vision part of a frame (MOG2 + proposals + 10 centroids to the belt).
//!
//! Frames are the conveyor scene (`config/scenes/conveyor.toml`) rendered in-process by the
//! simulator's renderer, as `tagsight simulate` renders them (without the MJPG round trip):
//! scene time 4.0 s to 10.0 s, 30 fps; MOG2 learns the empty belt in the first 1.6 s, then
//! 2-4 boxes are in view. The single-frame benchmarks use the frame at 9.0 s (four boxes in
//! view, three in the ROI).
//!
//! ```sh
//! taskset -c 1 cargo bench --bench vision
//! ```

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use opencv::core::Mat;
use tagsight::sim::render::Renderer;
use tagsight::sim::scene::Scene;
use tagsight::vision::edges::{gradient_edge_maps, EdgeParams};
use tagsight::vision::foreground::{Foreground, ForegroundMask, ForegroundParams};
use tagsight::vision::plane::{pixels_to_plane, CameraIntrinsics, PlanePose};
use tagsight::vision::proposals::{EdgeBoxesParams, ProposalParams, Proposer};

const FPS: f64 = 30.0;
const T0: f64 = 4.0;
const T1: f64 = 10.0;
const T_BENCH: f64 = 9.0;

fn frames() -> (Vec<Mat>, usize) {
    let scene = Scene::shipped("conveyor").expect("shipped scene");
    let mut renderer = Renderer::new();
    let n = ((T1 - T0) * FPS).round() as usize;
    let frames = (0..n)
        .map(|i| {
            let t = T0 + i as f64 / FPS;
            renderer
                .render(&scene.state_at(t).world_snapshot(&scene))
                .expect("render")
        })
        .collect();
    (frames, ((T_BENCH - T0) * FPS).round() as usize)
}

/// MOG2 fed `frames[..=upto]`, and the mask of the last.
fn warmed(frames: &[Mat], upto: usize) -> (Foreground, ForegroundMask) {
    let mut fg = Foreground::new(ForegroundParams::default()).expect("MOG2");
    let mut last = None;
    for (i, f) in frames.iter().enumerate().take(upto + 1) {
        last = Some(fg.apply(f, &format!("frame {i}")).expect("apply"));
    }
    (fg, last.expect("at least one frame"))
}

fn camera() -> (CameraIntrinsics, PlanePose) {
    // The conveyor camera: 1.8 m above the belt looking straight down.
    let k = CameraIntrinsics {
        width: 640,
        height: 480,
        fx: 800.0,
        fy: 800.0,
        cx: 320.0,
        cy: 240.0,
        distortion: [-0.05, 0.01, 0.0, 0.0, 0.0],
    };
    let pose = PlanePose {
        rotation: [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
        translation_m: [0.0, 0.0, 1.8],
    };
    (k, pose)
}

fn bench(c: &mut Criterion) {
    opencv::core::set_num_threads(1).expect("setNumThreads");
    let (frames, at) = frames();
    let frame = &frames[at];
    let (_, mask) = warmed(&frames, at);
    eprintln!(
        "bench frame {at}: {} foreground regions {:?}",
        mask.regions.len(),
        mask.regions.iter().map(|r| r.bbox).collect::<Vec<_>>()
    );

    let mut g = c.benchmark_group("vision_640x480");
    g.sample_size(30);

    // MOG2 + cleaning + regions, fed the sequence in order (wrapping round at its end).
    let (mut fg, _) = warmed(&frames, frames.len() - 1);
    let mut i = 0usize;
    g.bench_function("foreground_mog2", |b| {
        b.iter(|| {
            i = (i + 1) % frames.len();
            black_box(fg.apply(&frames[i], "frame").expect("apply"));
        })
    });

    g.bench_function("gradient_edge_map_whole_frame", |b| {
        b.iter(|| black_box(gradient_edge_maps(frame, &EdgeParams::default(), "frame")))
    });

    let unthinned = EdgeParams {
        thin: false,
        ..EdgeParams::default()
    };
    g.bench_function("gradient_edge_map_whole_frame_unthinned", |b| {
        b.iter(|| black_box(gradient_edge_maps(frame, &unthinned, "frame")))
    });

    let mut naive = Proposer::new(ProposalParams {
        edge_boxes: EdgeBoxesParams::default(),
        ..ProposalParams::default()
    })
    .expect("Edge Boxes");
    g.bench_function("edge_boxes_naive_whole_frame", |b| {
        b.iter(|| black_box(naive.whole_frame(frame, "frame").expect("proposals")))
    });

    let mut fast = Proposer::new(ProposalParams::default()).expect("Edge Boxes");
    g.bench_function("edge_boxes_foreground_half_scale", |b| {
        b.iter(|| {
            black_box(
                fast.in_foreground(frame, &mask, "frame")
                    .expect("proposals"),
            )
        })
    });

    let (k, pose) = camera();
    let pixels: Vec<[f64; 2]> = (0..10)
        .map(|i| [100.0 + 40.0 * f64::from(i), 120.0 + 20.0 * f64::from(i)])
        .collect();
    g.bench_function("pixel_to_world_10_points", |b| {
        b.iter(|| black_box(pixels_to_plane(&k, &pose, &pixels, 0.1).expect("mapping")))
    });

    // The whole vision part of one frame: MOG2, proposals, their centroids on the belt.
    let (mut fg, _) = warmed(&frames, frames.len() - 1);
    let mut j = 0usize;
    g.bench_function("per_frame_mog2_proposals_world", |b| {
        b.iter(|| {
            j = (j + 1) % frames.len();
            let f = &frames[j];
            let m = fg.apply(f, "frame").expect("apply");
            let props = fast.in_foreground(f, &m, "frame").expect("proposals");
            let centres: Vec<[f64; 2]> = props.iter().map(|p| p.bbox.centre()).collect();
            black_box(pixels_to_plane(&k, &pose, &centres, 0.1).expect("mapping"));
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
