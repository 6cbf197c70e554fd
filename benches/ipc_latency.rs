//! iceoryx2 publish-to-receive latency of the `reads` service: a synced read stamped with the
//! monotonic clock just before it is handed over, received by a subscriber that polls without
//! sleeping on another thread, which subtracts the stamp from the clock on arrival.
//!
//! Three paths, each over `SAMPLES` samples after `WARMUP` discarded ones, one sample every
//! `GAP` (so that each is measured alone, not behind a queue):
//! - `publisher`: [`Publisher::publish`] called on the sending thread (encode + loan + send);
//! - `thread`: [`PublishHandle::try_send`], through the bounded channel and the publisher
//!   thread (what the daemon's tasks do);
//! - `same`: publish, then receive on the same thread: the IPC cost alone, no thread hand-over
//!   and no scheduler in between (the floor of the other two).
//!
//! `cargo bench --bench ipc_latency` prints p50, p90, p99, p99.9 and the maximum per path, and
//! how many samples the subscriber missed (sequence gaps; expected 0). Numbers go to
//! `docs/BENCHMARKS.md`.

use std::sync::Arc;
use std::time::Duration;

use iceoryx2::prelude::*;
use tagsight::model::{Epc, TagRead};
use tagsight::publish::payload::{PayloadKind, ReadPayload};
use tagsight::publish::{service_name, PublishSettings, Publisher, PublisherThread};
use tagsight::results::{SyncedRead, TaskResult};
use tagsight::source::replay::{Clock, MonotonicClock};

const SAMPLES: usize = 20_000;
const WARMUP: usize = 1_000;
const GAP: Duration = Duration::from_micros(100);

fn read(stamp_ns: u64) -> TaskResult {
    TaskResult::Read(SyncedRead {
        task: 0,
        utc_ns: i64::try_from(stamp_ns).unwrap_or(i64::MAX),
        read: TagRead {
            epc: Epc::from_hex("300833b2ddd9014000000001").expect("EPC"),
            antenna: Some(1),
            channel_index: Some(3),
            frequency_hz: Some(921_125_000),
            phase_rad: Some(1.5),
            rssi_dbm: Some(-52.25),
            doppler_hz: Some(0.5),
            first_seen_utc_us: Some(1_765_000_000_000_000),
            rospec_id: Some(1),
            tag_seen_count: Some(1),
        },
    })
}

/// Latencies in ns of the samples after the warm-up, and the samples missed.
struct Measured {
    latencies: Vec<u64>,
    missed: u64,
}

/// Starts a subscriber thread on `prefix`'s `reads` that collects `total` samples; returns
/// once it is subscribed.
fn subscriber(
    prefix: String,
    total: usize,
    clock: Arc<MonotonicClock>,
) -> std::thread::JoinHandle<Measured> {
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let join = std::thread::spawn(move || {
        let node = NodeBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .expect("node");
        let name = service_name(&prefix, PayloadKind::Read);
        let service = node
            .service_builder(&ServiceName::new(&name).expect("name"))
            .publish_subscribe::<ReadPayload>()
            .open()
            .expect("open");
        let sub = service.subscriber_builder().create().expect("subscriber");
        ready_tx.send(()).expect("ready");
        // Until the last sample: safe overflow always delivers the newest, so this ends even
        // when the subscriber was descheduled long enough to lose some (counted as missed).
        let last = total as u64 - 1;
        let mut latencies = Vec::with_capacity(total);
        let mut next_seq = 0u64;
        let mut missed = 0u64;
        while next_seq <= last {
            match sub.receive().expect("receive") {
                Some(s) => {
                    let now = clock.now_ns();
                    let stamp = u64::try_from(s.header.utc_ns).unwrap_or(0);
                    missed += s.header.sequence.saturating_sub(next_seq);
                    next_seq = s.header.sequence + 1;
                    if s.header.sequence >= WARMUP as u64 {
                        latencies.push(now.saturating_sub(stamp));
                    }
                }
                None => std::hint::spin_loop(),
            }
        }
        Measured { latencies, missed }
    });
    ready_rx.recv().expect("subscriber ready");
    join
}

fn percentile(sorted: &[u64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)] as f64 / 1000.0
}

fn report(path: &str, mut m: Measured) {
    m.latencies.sort_unstable();
    let l = &m.latencies;
    println!(
        "{path:<10} n={} p50={:.1}us p90={:.1}us p99={:.1}us p99.9={:.1}us max={:.1}us missed={}",
        l.len(),
        percentile(l, 0.50),
        percentile(l, 0.90),
        percentile(l, 0.99),
        percentile(l, 0.999),
        percentile(l, 1.0),
        m.missed
    );
}

fn prefix(path: &str) -> String {
    format!("tagsight-bench-{}-{path}/", std::process::id())
}

fn bench_publisher(clock: &Arc<MonotonicClock>) {
    let prefix = prefix("publisher");
    let mut publisher = Publisher::new(&PublishSettings {
        prefix: prefix.clone(),
        ..PublishSettings::default()
    })
    .expect("publisher");
    let sub = subscriber(prefix, SAMPLES + WARMUP, Arc::clone(clock));
    for _ in 0..SAMPLES + WARMUP {
        publisher.publish(&read(clock.now_ns())).expect("publish");
        std::thread::sleep(GAP);
    }
    report("publisher", sub.join().expect("subscriber"));
}

fn bench_thread(clock: &Arc<MonotonicClock>) {
    let prefix = prefix("thread");
    let (handle, join) = PublisherThread::spawn(PublishSettings {
        prefix: prefix.clone(),
        ..PublishSettings::default()
    })
    .expect("publisher thread");
    let sub = subscriber(prefix, SAMPLES + WARMUP, Arc::clone(clock));
    for _ in 0..SAMPLES + WARMUP {
        handle.try_send(read(clock.now_ns()));
        std::thread::sleep(GAP);
    }
    let measured = sub.join().expect("subscriber");
    assert_eq!(handle.dropped(), 0, "the queue never filled");
    drop(handle);
    join.join().expect("publisher thread");
    report("thread", measured);
}

fn bench_same_thread(clock: &Arc<MonotonicClock>) {
    let prefix = prefix("same");
    let mut publisher = Publisher::new(&PublishSettings {
        prefix: prefix.clone(),
        ..PublishSettings::default()
    })
    .expect("publisher");
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .expect("node");
    let name = service_name(&prefix, PayloadKind::Read);
    let service = node
        .service_builder(&ServiceName::new(&name).expect("name"))
        .publish_subscribe::<ReadPayload>()
        .open()
        .expect("open");
    let sub = service.subscriber_builder().create().expect("subscriber");
    let mut latencies = Vec::with_capacity(SAMPLES);
    let mut missed = 0;
    for i in 0..SAMPLES + WARMUP {
        publisher.publish(&read(clock.now_ns())).expect("publish");
        let Some(s) = sub.receive().expect("receive") else {
            missed += 1;
            continue;
        };
        let now = clock.now_ns();
        if i >= WARMUP {
            latencies.push(now.saturating_sub(u64::try_from(s.header.utc_ns).unwrap_or(0)));
        }
        drop(s);
        std::thread::sleep(GAP);
    }
    report("same", Measured { latencies, missed });
}

fn main() {
    let clock = Arc::new(MonotonicClock::new());
    println!(
        "iceoryx2 {} reads service, {SAMPLES} samples per path after {WARMUP} warm-up, one per {GAP:?}",
        tagsight::publish::ICEORYX2_VERSION
    );
    bench_same_thread(&clock);
    bench_publisher(&clock);
    bench_thread(&clock);
}
