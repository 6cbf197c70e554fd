//! CPU cost of the synchroniser (`tagsight::sync`, thesis Eq. 3.37) on a realistic stream:
//! 10 s of data, 40 tags on two antennas, each (tag, antenna) read ~10 times a second (the
//! thesis' 0.08 s per read per tag with 40 tags in the field, Sec. 3.4.5, split over two
//! antennas, rounded up), FCC-style hopping (0.204 s dwell, R420 notes), reader clock 250 ms
//! ahead of the host, reports of one read each delayed 0.2 ms + Exp(1 ms); a 30 fps camera
//! whose frames arrive 5 ms after they were taken, without pixels. Two subscriptions: one
//! PerFrame with the same-channel rule (RF-Focus) and one EveryRead (the `reads` task).
//!
//! Each iteration feeds the whole 10 s through a fresh `Synchronizer` as the sync actor does
//! in replay (push, then `advance` to the arrival time, outputs dropped), so the time per
//! iteration divided by 10 s is the share of one core the synchroniser needs.
//!
//! Run: `cargo bench --bench sync` (see docs/BENCHMARKS.md).

use std::hint::black_box;
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Exp};
use tagsight::model::{Epc, Frame, TagRead};
use tagsight::sync::{EpcFilter, Subscription, SyncMode, SyncSettings, Synchronizer};

const MS: i64 = 1_000_000;
const S: i64 = 1_000_000_000;
const T0: i64 = 1_765_000_000 * S;
const SECONDS: i64 = 10;
const TAGS: u32 = 40;
const READS_PER_STREAM_PER_S: f64 = 10.0;
const FPS: i64 = 30;
const DWELL_NS: i64 = 204 * MS;
const CHANNELS: i64 = 50;

enum Ev {
    Read(TagRead),
    Frame(Arc<Frame>),
}

fn workload() -> Vec<(i64, Ev)> {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let gap = Exp::new(READS_PER_STREAM_PER_S).unwrap();
    let jitter = Exp::new(1.0 / MS as f64).unwrap();
    let mut events = Vec::new();
    for tag in 0..TAGS {
        let epc = Epc::from_hex(&format!("e2801170000002000000{tag:04x}")).unwrap();
        for antenna in [1u16, 2] {
            let mut t = T0 + rng.gen_range(0..100 * MS);
            while t < T0 + SECONDS * S {
                let channel = 1 + ((t - T0) / DWELL_NS % CHANNELS) as u16;
                let read = TagRead {
                    epc,
                    antenna: Some(antenna),
                    channel_index: Some(channel),
                    frequency_hz: Some(902_750_000 + 500_000 * u32::from(channel - 1)),
                    phase_rad: Some(rng.gen_range(0.0..std::f64::consts::TAU)),
                    rssi_dbm: Some(rng.gen_range(-70.0..-40.0)),
                    doppler_hz: Some(0.0),
                    first_seen_utc_us: Some(((t + 250 * MS) / 1000) as u64),
                    rospec_id: Some(1),
                    tag_seen_count: None,
                };
                let arrival = t + 200_000 + jitter.sample(&mut rng) as i64;
                events.push((arrival, Ev::Read(read)));
                t += (gap.sample(&mut rng) * 1e9) as i64;
            }
        }
    }
    for i in 0..SECONDS * FPS {
        let t_c = T0 + i * S / FPS;
        let frame = Arc::new(Frame {
            index: i as u64,
            utc_ns: t_c,
            image: None,
        });
        events.push((t_c + 5 * MS, Ev::Frame(frame)));
    }
    events.sort_by_key(|e| e.0);
    events
}

fn subscriptions() -> Vec<Subscription> {
    vec![
        Subscription {
            epcs: EpcFilter::all(),
            antennas: Some(vec![1, 2]),
            mode: SyncMode::PerFrame { same_channel: true },
        },
        Subscription {
            epcs: EpcFilter::all(),
            antennas: None,
            mode: SyncMode::EveryRead,
        },
    ]
}

fn run(
    events: &[(i64, Ev)],
    settings: SyncSettings,
    out: &mut Vec<(usize, tagsight::sync::SyncedSample)>,
) -> Synchronizer {
    let mut sync = Synchronizer::new(settings, subscriptions());
    for (at, ev) in events {
        match ev {
            Ev::Read(r) => sync.push_read(black_box(r), *at, out),
            Ev::Frame(f) => sync.push_frame(Arc::clone(f), out),
        }
        sync.advance(*at, out);
        black_box(&out);
        out.clear();
    }
    sync.flush(out);
    out.clear();
    sync
}

fn bench(c: &mut Criterion) {
    let events = workload();
    let reads = events.iter().filter(|e| matches!(e.1, Ev::Read(_))).count();
    let mut out = Vec::new();
    let check = run(&events, SyncSettings::default(), &mut out).counters();
    eprintln!(
        "sync bench workload: {SECONDS} s, {reads} reads, {} frames; counters {check:?}",
        SECONDS * FPS
    );
    assert_eq!(check.frames, (SECONDS * FPS) as u64);
    // How the bounded wait trades latency for late reads on this stream (not timed).
    eprintln!("max_wait_ms released_complete released_by_timeout late_reads");
    for wait_ms in [100, 250, 500, 750, 1000] {
        let settings = SyncSettings {
            max_wait_ns: wait_ms * MS,
            ..SyncSettings::default()
        };
        let c = run(&events, settings, &mut out).counters();
        eprintln!(
            "{wait_ms} {} {} {}",
            c.released_complete, c.released_by_timeout, c.late_reads
        );
    }
    let mut group = c.benchmark_group("sync");
    group.throughput(Throughput::Elements(reads as u64));
    group.sample_size(30);
    group.bench_function("10s_40tags_2ant_30fps", |b| {
        b.iter(|| black_box(run(&events, SyncSettings::default(), &mut out)))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
