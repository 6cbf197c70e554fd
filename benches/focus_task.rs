//! The whole RF-Focus task per frame (issue 5: "≤ 15 ms on one core at 640×480, 10 proposals,
//! 15 tags in view"), on a real simulated session, and the replay of that session through the
//! daemon's graph.
//!
//! Set-up, once: the conveyor scene (`config/scenes/conveyor.toml`, thesis Sec. 3.5.4) is
//! simulated for 20 s into a temporary directory by the library's simulator (what
//! `tagsight simulate conveyor --duration 20` runs); the session is opened by the replay
//! source, its MJPG frames decoded, and its reads and frames merged and pushed through the
//! real [`Synchronizer`] with the demo configuration's focus subscription, exactly as the sync
//! actor does in a lossless replay (push, `advance` to the newest sample's time, flush). That
//! gives the per-frame [`SyncedSample`]s the `focus` task receives in `tagsight replay`, with
//! their Eq. 3.37 matched reads.
//!
//! A survey pass then runs a fresh [`FocusTask`] over every sample and marks the *busy* frames:
//! those where proposals reach the tracker and where all 15 tags (5 on boxes, 10 false
//! positives) have a matched read. Only busy frames are timed; every frame is still fed, in
//! order, so that MOG2 and the tracker see the session as the daemon would (at the end of the
//! session the task is rebuilt and fed from the start again, untimed). Two workloads:
//! - `demo`: the demo's `conveyor-focus` task as configured (top_k = 10, `roi_m` the 63 cm
//!   square; depending on the task's version the ROI drops proposals before the tracker or
//!   scores trajectory steps inside the tracker: the survey prints how many proposals reach it);
//! - `no_roi`: the same without `roi_m`, so that the issue's 10 proposals reach the tracker;
//! - `thesis`: the demo's task with the thesis' method (`rf-focus`, Eq. 3.38–3.41), whichever
//!   method the demo configures.
//!
//! Benchmarks (criterion, one iteration = one busy frame), per workload:
//! - `focus_task/<workload>/on_sample`: `Task::on_sample`, the whole task;
//! - `focus_task/<workload>/vision`: `FocusTask::frame_inputs` (MOG2, Edge Boxes on the
//!   foreground, centroids to the belt plane, reads grouped per EPC);
//! - `focus_task/<workload>/tracker`: `FocusTask::decide` (`FocusTracker::push_frame`, results
//!   built);
//!
//! and `focus_replay/replay_results_20s`: `collect::replay_results` of the whole session with
//! `config/demo.toml` (sync actor, `reads` and `focus` task threads, the feeder decoding the
//! video), printed also as × real time.
//!
//! Beside criterion's medians (of per-sample means) the set-up prints the per-frame
//! distribution (median, p90, max over three passes of every busy frame) of the whole task and
//! of its two halves, timed in the same pass.
//!
//! ```sh
//! taskset -c 1 cargo bench --bench focus_task
//! ```

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion};
use tagsight::config::{Config, FocusParams, Task as TaskConfig, TaskSpec};
use tagsight::daemon::app;
use tagsight::daemon::collect::replay_results;
use tagsight::daemon::focus::{FocusSetupFiles, FocusTask, SharedFocusCounters};
use tagsight::daemon::task::Task;
use tagsight::fusion::focus::Method;
use tagsight::model::Timestamp;
use tagsight::results::TaskResult;
use tagsight::sim::scene::Scene;
use tagsight::source::replay::{ReplayOptions, Sample, Session, VideoMode};
use tagsight::sync::{SyncedSample, Synchronizer};

/// Seconds of conveyor simulated.
const DURATION_S: f64 = 20.0;
/// Tags in the scene: 5 on boxes, 10 false positives.
const TAGS: usize = 15;
/// The issue's budget for the whole task per frame.
const BUDGET: Duration = Duration::from_millis(15);
/// Passes over the session for the per-frame distribution.
const PASSES: usize = 3;

/// The one place this benchmark reads the real clock: it times code.
#[allow(clippy::disallowed_methods)] // a benchmark measures wall time; nothing here is replayed
fn now() -> Instant {
    Instant::now()
}

struct Fixture {
    _tmp: tempfile::TempDir,
    session_dir: PathBuf,
    config: Config,
    files: FocusSetupFiles,
    samples: Vec<SyncedSample>,
}

/// One configuration of the focus task and the frames where it carries the workload.
struct Workload {
    name: &'static str,
    task: TaskConfig,
    busy: Vec<bool>,
}

impl Fixture {
    fn fresh_task(&self, task: &TaskConfig) -> FocusTask {
        FocusTask::new(
            task.id,
            task.clone(),
            self.files.clone(),
            SharedFocusCounters::default(),
        )
        .expect("the demo's focus task builds")
    }

    /// Runs `task` over the session once and marks its busy frames (module docs).
    fn survey(&self, name: &'static str, task: TaskConfig) -> Workload {
        let mut survey = self.fresh_task(&task);
        let mut out = Vec::new();
        let (mut busy, mut handed) = (Vec::new(), Vec::new());
        for s in &self.samples {
            let inputs = survey.frame_inputs(s);
            let m = inputs.as_ref().map_or(0, |i| i.proposals.len());
            if let Some(i) = &inputs {
                survey.decide(s.utc_ns, i, &mut out);
            }
            let b = m > 0 && distinct_epcs(s) >= TAGS;
            busy.push(b);
            if b {
                handed.push(m);
            }
        }
        eprintln!(
            "{name}: busy frames (proposals reach the tracker, all {TAGS} tags read): {} of {}; \
             the tracker got {:.1} proposals a frame (10 in {}); {} results",
            handed.len(),
            self.samples.len(),
            handed.iter().sum::<usize>() as f64 / handed.len().max(1) as f64,
            handed.iter().filter(|m| **m >= 10).count(),
            out.len(),
        );
        assert!(handed.len() > 30, "too few busy frames to measure");
        Workload { name, task, busy }
    }
}

fn demo_config() -> Config {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/demo.toml");
    Config::load(&path).expect("config/demo.toml loads")
}

/// The session's samples through the real synchroniser, as the sync actor feeds a focus task
/// in a lossless replay.
fn synced_samples(session: &Session, config: &Config, index: usize) -> Vec<SyncedSample> {
    let task = &config.tasks[index];
    let subscription = app::subscription(index, task).expect("subscription");
    let mut sync = Synchronizer::new(app::sync_settings(config), vec![subscription]);
    let opts = ReplayOptions {
        video: VideoMode::Decode,
        fps: None,
    };
    let mut out = Vec::new();
    let mut newest: Option<Timestamp> = None;
    for sample in session.samples(&opts).expect("samples") {
        match sample.expect("a readable session") {
            Sample::Read(r) => {
                sync.push_read(&r.read, r.arrival_ns, &mut out);
                let t = sync.host_time(&r.read, r.arrival_ns);
                newest = Some(newest.map_or(t, |n| n.max(t)));
            }
            Sample::Frame(f) => {
                newest = Some(newest.map_or(f.utc_ns, |n| n.max(f.utc_ns)));
                sync.push_frame(Arc::new(f), &mut out);
            }
        }
        if let Some(t) = newest {
            sync.advance(t, &mut out);
        }
    }
    sync.flush(&mut out);
    out.into_iter().map(|(_, s)| s).collect()
}

fn distinct_epcs(s: &SyncedSample) -> usize {
    let mut epcs: Vec<_> = s.reads.iter().map(|m| m.read.epc).collect();
    epcs.sort();
    epcs.dedup();
    epcs.len()
}

fn fixture() -> (Fixture, TaskConfig) {
    opencv::core::set_num_threads(1).expect("setNumThreads");
    let tmp = tempfile::tempdir().expect("temp dir");
    let session_dir = tmp.path().join("conveyor");
    let scene = Scene::shipped_with_overrides("conveyor", &[format!("duration_s={DURATION_S}")])
        .expect("shipped scene");
    let t0 = now();
    let summary = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime")
        .block_on(tagsight::sim::session::simulate(
            scene,
            "conveyor",
            &session_dir,
        ))
        .expect("simulate");
    eprintln!(
        "simulated {} s: {} frames, {} reads in {:.1} s",
        summary.duration_s,
        summary.frames,
        summary.reads,
        t0.elapsed().as_secs_f64()
    );

    let config = demo_config();
    let index = config
        .tasks
        .iter()
        .position(|t| matches!(t.spec, TaskSpec::Focus { .. }))
        .expect("demo.toml has a focus task");
    let task = config.tasks[index].clone();
    let TaskSpec::Focus {
        calibration,
        params,
    } = &task.spec
    else {
        unreachable!("found as a focus task")
    };
    assert_eq!(params.top_k, 10, "the issue's workload: 10 proposals");
    let files = FocusSetupFiles::load(calibration, &task.antennas).expect("calibration");
    let session = Session::open(&session_dir).expect("session");
    let samples = synced_samples(&session, &config, index);
    eprintln!(
        "{} synced frames, {} with all {TAGS} tags read",
        samples.len(),
        samples.iter().filter(|s| distinct_epcs(s) >= TAGS).count()
    );
    let fx = Fixture {
        _tmp: tmp,
        session_dir,
        config,
        files,
        samples,
    };
    (fx, task)
}

/// The demo's task; the same without `roi_m`; the same with the thesis' method (Eq. 3.38–3.41,
/// whatever method the demo configures).
fn workloads(fx: &Fixture, demo: TaskConfig) -> [Workload; 3] {
    let with = |f: &dyn Fn(&mut FocusParams)| {
        let mut t = demo.clone();
        if let TaskSpec::Focus { params, .. } = &mut t.spec {
            f(params);
        }
        t
    };
    let no_roi = with(&|p| p.roi_m = None);
    let thesis = with(&|p| p.method = Method::RfFocus);
    [
        fx.survey("demo", demo),
        fx.survey("no_roi", no_roi),
        fx.survey("thesis", thesis),
    ]
}

/// Feeds the session in order, frame after frame; each `next_busy` call feeds (untimed) up to
/// the next busy frame and hands it back with the task that is to take it. At the end of the
/// session the task is rebuilt and the session starts again.
struct Cursor<'a> {
    fx: &'a Fixture,
    w: &'a Workload,
    task: FocusTask,
    at: usize,
    out: Vec<TaskResult>,
}

impl<'a> Cursor<'a> {
    fn new(fx: &'a Fixture, w: &'a Workload) -> Self {
        Self {
            fx,
            w,
            task: fx.fresh_task(&w.task),
            at: 0,
            out: Vec::new(),
        }
    }

    fn next_busy(&mut self) -> (&mut FocusTask, &'a SyncedSample) {
        loop {
            if self.at >= self.fx.samples.len() {
                self.task = self.fx.fresh_task(&self.w.task);
                self.at = 0;
            }
            let i = self.at;
            self.at += 1;
            let s = &self.fx.samples[i];
            if self.w.busy[i] {
                self.out.clear();
                return (&mut self.task, s);
            }
            self.task.on_sample(s, &mut self.out);
            self.out.clear();
        }
    }
}

#[derive(Default)]
struct Split {
    whole: Vec<Duration>,
    vision: Vec<Duration>,
    tracker: Vec<Duration>,
}

fn percentiles(workload: &str, name: &str, v: &mut [Duration]) {
    v.sort();
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize].as_secs_f64() * 1e3;
    let over = v.iter().filter(|d| **d > BUDGET).count();
    eprintln!(
        "{workload}: per frame {name:>7}: median {:.2} ms, p90 {:.2} ms, max {:.2} ms, over \
         {} ms: {over} ({} frames)",
        at(0.5),
        at(0.9),
        at(1.0),
        BUDGET.as_millis(),
        v.len()
    );
}

/// Every busy frame of the session, `PASSES` times, each half timed.
fn distribution(fx: &Fixture, w: &Workload) {
    let mut split = Split::default();
    let mut out = Vec::new();
    for _ in 0..PASSES {
        let mut task = fx.fresh_task(&w.task);
        for (s, busy) in fx.samples.iter().zip(&w.busy) {
            out.clear();
            if !busy {
                task.on_sample(s, &mut out);
                continue;
            }
            let t0 = now();
            let inputs = task.frame_inputs(s);
            let t1 = now();
            if let Some(i) = &inputs {
                task.decide(s.utc_ns, i, &mut out);
            }
            let t2 = now();
            black_box(&out);
            split.vision.push(t1 - t0);
            split.tracker.push(t2 - t1);
            split.whole.push(t2 - t0);
        }
    }
    percentiles(w.name, "whole", &mut split.whole);
    percentiles(w.name, "vision", &mut split.vision);
    percentiles(w.name, "tracker", &mut split.tracker);
}

fn bench(c: &mut Criterion) {
    let (fx, demo) = fixture();
    let workloads = workloads(&fx, demo);
    for w in &workloads {
        distribution(&fx, w);
    }

    let mut g = c.benchmark_group("focus_task");
    g.sample_size(30);
    g.measurement_time(Duration::from_secs(8));
    for w in &workloads {
        let mut cur = Cursor::new(&fx, w);
        g.bench_function(format!("{}/on_sample", w.name), |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    let (task, s) = cur.next_busy();
                    let mut out = Vec::new();
                    let t0 = now();
                    task.on_sample(s, &mut out);
                    total += t0.elapsed();
                    black_box(out);
                }
                total
            })
        });
        let mut cur = Cursor::new(&fx, w);
        g.bench_function(format!("{}/vision", w.name), |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    let (task, s) = cur.next_busy();
                    let t0 = now();
                    let inputs = task.frame_inputs(s);
                    total += t0.elapsed();
                    let mut out = Vec::new();
                    if let Some(i) = &inputs {
                        task.decide(s.utc_ns, i, &mut out);
                    }
                }
                total
            })
        });
        let mut cur = Cursor::new(&fx, w);
        g.bench_function(format!("{}/tracker", w.name), |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    let (task, s) = cur.next_busy();
                    let inputs = task.frame_inputs(s);
                    let mut out = Vec::new();
                    let t0 = now();
                    if let Some(i) = &inputs {
                        task.decide(s.utc_ns, i, &mut out);
                    }
                    total += t0.elapsed();
                    black_box(out);
                }
                total
            })
        });
    }
    g.finish();

    let mut g = c.benchmark_group("focus_replay");
    g.sample_size(10);
    g.measurement_time(Duration::from_secs(45));
    let mut walls = Vec::new();
    g.bench_function("replay_results_20s", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                let t0 = now();
                let collected = replay_results(&fx.session_dir, &fx.config).expect("replay");
                let wall = t0.elapsed();
                total += wall;
                walls.push(wall);
                black_box(collected);
            }
            total
        })
    });
    g.finish();
    walls.sort();
    if let Some(median) = walls.get(walls.len() / 2) {
        eprintln!(
            "replay_results of the {DURATION_S} s session: median {:.2} s of {} runs = {:.1}x \
             real time",
            median.as_secs_f64(),
            walls.len(),
            DURATION_S / median.as_secs_f64()
        );
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
