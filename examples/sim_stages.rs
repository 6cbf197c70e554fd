//! Per-stage cost of the camera side of `tagsight simulate` on a shipped scene, for
//! `docs/BENCHMARKS.md`: the scene's world snapshot, the renderer, and the MJPG encode + AVI
//! write, each timed over every frame of the session, one stage at a time on one thread (the
//! simulator runs them on two threads beside the RF side). Not a test: it asserts nothing
//! about time.
//!
//! ```text
//! cargo run --release --example sim_stages [-- --scene conveyor --duration 20 --rounds 3 --dump FILE]
//! ```
//!
//! Each stage is run `--rounds` times over all frames and the median round is printed in ms per
//! frame. `--dump FILE` writes frame 300's raw BGR bytes (640×480×3) to FILE.

use std::time::{Duration, Instant};

use opencv::prelude::*;

use tagsight::sim::render::Renderer;
use tagsight::sim::scene::Scene;
use tagsight::sim::video::VideoSink;
use tagsight::sim::world::WorldSnapshot;

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

fn ms(d: Duration, n: usize) -> f64 {
    d.as_secs_f64() * 1e3 / n as f64
}

// Wall-clock timing is the point of this example (clippy.toml forbids it elsewhere).
#[allow(clippy::disallowed_methods)]
fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let arg = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let name = arg("--scene").unwrap_or_else(|| "conveyor".into());
    let duration: f64 = arg("--duration").map_or(Ok(20.0), |s| s.parse())?;
    let rounds: usize = arg("--rounds").map_or(Ok(3), |s| s.parse())?;
    let scene = Scene::shipped_with_overrides(&name, &[format!("duration_s={duration}")])?;
    let times = scene.frame_times_utc_ns();
    let n = times.len();
    println!(
        "scene {name}, {duration} s, {n} frames of {}x{}, median of {rounds} rounds, ms per frame",
        scene.camera.width, scene.camera.height
    );

    let mut snaps: Vec<WorldSnapshot> = Vec::new();
    let mut t_snap = Vec::new();
    for _ in 0..rounds {
        let start = Instant::now();
        snaps = times
            .iter()
            .map(|&t| scene.state_at(scene.t_s_at(t)).world_snapshot(&scene))
            .collect();
        t_snap.push(start.elapsed());
    }

    let mut renderer = Renderer::new();
    // Warm-up: textures and the lens map are built once per session, not per frame.
    let warm = Instant::now();
    std::hint::black_box(renderer.render(&snaps[0])?);
    let warm = warm.elapsed();
    // The simulator recycles a few frame buffers between the renderer and the encoder: so
    // does this loop (a ring of 4, allocated before the clock starts).
    let mut ring = (0..4)
        .map(|_| renderer.render(&snaps[0]))
        .collect::<Result<Vec<_>, _>>()?;
    let mut t_render = Vec::new();
    for _ in 0..rounds {
        let start = Instant::now();
        for (i, s) in snaps.iter().enumerate() {
            renderer.render_into(s, &mut ring[i % 4])?;
        }
        t_render.push(start.elapsed());
    }
    // Every frame kept for the encode stage (untimed).
    let frames = snaps
        .iter()
        .map(|s| renderer.render(s))
        .collect::<Result<Vec<_>, _>>()?;
    if let Some(path) = arg("--dump") {
        let f = &frames[n.min(300).saturating_sub(1).min(n - 1)];
        std::fs::write(path, f.data_bytes()?)?;
    }

    let dir = tempfile::tempdir()?;
    let mut t_encode = Vec::new();
    let mut bytes = 0;
    for _ in 0..rounds {
        let (w, h) = (scene.camera.width, scene.camera.height);
        let mut sink = VideoSink::create(
            dir.path().join("video.avi"),
            dir.path().join("frames.csv"),
            scene.camera.fps,
            w,
            h,
        )?;
        let start = Instant::now();
        for (f, &t) in frames.iter().zip(&times) {
            sink.write(f, t)?;
        }
        sink.finish()?;
        t_encode.push(start.elapsed());
        bytes = std::fs::metadata(dir.path().join("video.avi"))?.len();
    }

    let (s, r, e) = (
        ms(median(t_snap), n),
        ms(median(t_render), n),
        ms(median(t_encode), n),
    );
    println!(
        "  first frame (textures, lens map) {:8.1} ms once",
        ms(warm, 1)
    );
    println!("  world snapshot                   {s:8.3}");
    println!("  render (incl. noise)             {r:8.3}");
    println!(
        "  MJPG encode + AVI write          {e:8.3}   ({:.1} KiB/frame)",
        bytes as f64 / 1024.0 / n as f64
    );
    println!("  sum                              {:8.3}", s + r + e);
    Ok(())
}
