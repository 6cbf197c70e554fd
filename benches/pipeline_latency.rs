//! The daemon's latency from a read's arrival on the socket to its publication on the `reads`
//! service (issue 4: "p99 under 1 ms at 2,000 reads/s"), over the real path:
//!
//! ```text
//! emulated R420 (llrp::emulator, its own thread and runtime), paced at R reads/s
//!   --loopback TCP, one RO_ACCESS_REPORT per read-->
//! llrp::client::run via daemon::source::run_reader (multi-thread runtime, as `tagsight run`)
//!   --> Graph (Delivery::Live): sync thread --> `reads` task thread --> PublishSink
//!   --> PublisherThread --> iceoryx2 `reads` --> AnySubscriber on its own thread
//! ```
//!
//! The one hook is the emulator's tag field ([`PacedField`]): it stamps each read's
//! FirstSeenTimestampUTC with the host's realtime clock when the emulator builds the report,
//! just before it encodes and writes the frame. The subscriber reads the same clock when
//! `AnySubscriber::receive` returns the decoded sample, so a read's latency is
//! `received − first_seen`: the daemon's whole path, plus the emulator's encode and loopback
//! write (the write alone is measured and printed first), the subscriber's poll interval and
//! its JSON decode. The published `utc_ns` is not used (it is `first_seen` minus the estimated
//! reader offset). A second stamp is taken where the `reads` task hands each read to the
//! publisher thread's queue (a wrapper around the daemon's own `PublishSink`): the path up to
//! the task's output.
//!
//! The subscriber sleeps `PIPELINE_POLL_US` (default 20; 0 = spin) when nothing is waiting, at
//! normal priority like every thread here. Experiments: `PIPELINE_SUB_FIFO=1` runs it
//! SCHED_FIFO (`chrt`), so that its own wake-ups on a busy machine do not count, at the price
//! of preempting the daemon's threads 50,000 times a second (at 5,000 reads/s that costs the
//! daemon more than it saves); `PIPELINE_NICE=N` renices the daemon's threads.
//!
//! First the bare last hop with the same subscriber ([`bare_hop`]), then per rate (default
//! 500, 2000, 5000 reads/s; `PIPELINE_RATES=2000` for one) 2 s of warm-up after the first read
//! arrives and a window of `PIPELINE_SECS` (default 20) seconds. Printed per rate: p50, p90,
//! p99, p99.9, max of the reads first seen in the window, samples missed (sequence gaps) and
//! dropped (inboxes, publisher queue), and CPU over the window: the whole process
//! (`CLOCK_PROCESS_CPUTIME_ID`, the utime + stime that `getrusage(RUSAGE_SELF)` reports, at ns
//! resolution) and per thread (`/proc/self/task/*/schedstat`: CPU, and the mean time a slice
//! waited on a run queue), the daemon's threads apart from the bench's own (emulator, pacer,
//! subscriber).
//!
//! `cargo bench --bench pipeline_latency`. Numbers go to `docs/BENCHMARKS.md`.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use iceoryx2::prelude::*;
use llrp::clock::Clock as _;
use llrp::clock::SystemClock;
use llrp::emulator::field::{channel_at, phase_raw};
use llrp::emulator::{self, EmulatorConfig, FieldContext, FieldRead, Region, TagField, Ticks};
use tagsight::cli::run::{SOURCE_INBOX, TASK_INBOX};
use tagsight::config::Config;
use tagsight::daemon::app::{self, PublishSink};
use tagsight::daemon::graph::{Delivery, Graph, GraphSpec};
use tagsight::daemon::source::run_reader;
use tagsight::daemon::task::ResultSink;
use tagsight::publish::{AnySubscriber, PayloadKind, PublishSettings, PublisherThread};
use tagsight::results::TaskResult;
use tagsight::source::replay::Clock as _;
use tagsight::source::replay::MonotonicClock;

const WARMUP: Duration = Duration::from_secs(2);
const TAGS: usize = 40;
/// The daemon's threads, by name: the runtime's workers (named here; `tagsight run` leaves
/// tokio's default name), the sync actor, the one task, the publisher.
const DAEMON_THREADS: [&str; 4] = ["tokio-daemon", "sync", "task-0", "tagsight-publish"];

/// A field of [`TAGS`] static tags read in turn at `rate` reads/s, on the reader's antennas in
/// turn; every read is stamped with the time the emulator advances the field to, which is
/// when it builds and writes the reports (the "socket arrival" stamp of the module docs).
struct PacedField {
    rate: f64,
    epcs: Vec<Vec<u8>>,
    start_us: Option<u64>,
    emitted: u64,
}

impl PacedField {
    fn new(rate: f64) -> Self {
        let epcs = (0..TAGS)
            .map(|i| {
                let mut e = vec![0x30, 0x08, 0x33, 0xb2, 0xdd, 0xd9, 0x01, 0x40, 0, 0, 0, 0];
                e[8..].copy_from_slice(&(i as u32 + 1).to_be_bytes());
                e
            })
            .collect();
        Self {
            rate,
            epcs,
            start_us: None,
            emitted: 0,
        }
    }
}

impl TagField for PacedField {
    fn advance(&mut self, ctx: &FieldContext<'_>, _: u64, to_us: u64, out: &mut Vec<FieldRead>) {
        let (Some(&first_antenna), false) = (ctx.antennas.first(), ctx.hop_table_khz.is_empty())
        else {
            return;
        };
        let start = *self.start_us.get_or_insert(to_us);
        let due = (to_us.saturating_sub(start) as f64 * self.rate / 1e6) as u64;
        let channel_index = channel_at(to_us, ctx.dwell_us, ctx.hop_table_khz.len());
        let khz = ctx
            .hop_table_khz
            .get(usize::from(channel_index) - 1)
            .copied()
            .unwrap_or(920_000);
        while self.emitted < due {
            let k = self.emitted;
            self.emitted += 1;
            let tag = (k % TAGS as u64) as usize;
            let antenna = ctx
                .antennas
                .get(((k / TAGS as u64) % ctx.antennas.len() as u64) as usize)
                .copied()
                .unwrap_or(first_antenna);
            out.push(FieldRead {
                epc: self.epcs[tag].clone(),
                antenna,
                channel_index,
                time_utc_us: to_us,
                phase_raw: phase_raw(f64::from(khz) * 1e3, 1.0 + 0.05 * tag as f64),
                rssi_centi_dbm: -5500,
                doppler_raw: 0,
            });
        }
    }
}

/// The emulator on its own thread with a current-thread runtime, its field advanced by
/// [`Ticks::Manual`] from the pacer thread.
struct EmulatorThread {
    addr: std::net::SocketAddr,
    stop: tokio::sync::oneshot::Sender<()>,
    join: JoinHandle<u64>,
    advance: tokio::sync::watch::Sender<u64>,
}

fn start_emulator(rate: f64) -> EmulatorThread {
    let (advance, advance_rx) = tokio::sync::watch::channel(0u64);
    let (done, _) = tokio::sync::watch::channel(0u64);
    let (addr_tx, addr_rx) = std::sync::mpsc::channel();
    let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let join = std::thread::Builder::new()
        .name("emulator".into())
        .spawn(move || {
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .expect("emulator runtime");
            rt.block_on(async move {
                let cfg = EmulatorConfig {
                    region: Region::China,
                    antennas: 4,
                    ticks: Ticks::Manual {
                        advance: advance_rx,
                        done: Arc::new(done),
                    },
                    clock: Arc::new(SystemClock),
                    ..EmulatorConfig::default()
                };
                let h = emulator::spawn("127.0.0.1:0", cfg, Box::new(PacedField::new(rate)))
                    .await
                    .expect("emulator");
                addr_tx.send(h.addr).expect("address");
                let _ = stop_rx.await;
                let sent = h.stats.reads_sent.load(Ordering::Relaxed);
                h.shutdown().await;
                sent
            })
        })
        .expect("emulator thread");
    let addr = addr_rx.recv().expect("emulator address");
    EmulatorThread {
        addr,
        stop,
        join,
        advance,
    }
}

/// Advances the emulator's field every 1/`rate` s (absolute deadlines on the monotonic clock;
/// a late tick is sent at once, and the field catches up by time).
fn start_pacer(
    rate: f64,
    advance: tokio::sync::watch::Sender<u64>,
    stop: Arc<AtomicBool>,
) -> JoinHandle<()> {
    std::thread::Builder::new()
        .name("pacer".into())
        .spawn(move || {
            let clock = MonotonicClock::new();
            let period_ns = 1e9 / rate;
            let mut k = 0u64;
            while !stop.load(Ordering::Relaxed) {
                k += 1;
                let deadline = (k as f64 * period_ns) as u64;
                let now = clock.now_ns();
                if deadline > now {
                    std::thread::sleep(Duration::from_nanos(deadline - now));
                }
                advance.send_replace(k);
            }
        })
        .expect("pacer thread")
}

/// The daemon's [`PublishSink`], with the time each read was handed to the publisher
/// thread's queue noted beside its first-seen stamp: the path up to the `reads` task's output,
/// without the publisher thread, iceoryx2 and the subscriber.
struct StampingSink {
    inner: PublishSink,
    stamps: Arc<Mutex<Vec<(u64, u64)>>>,
}

impl ResultSink for StampingSink {
    fn put(&mut self, result: TaskResult) -> bool {
        let first_seen = match &result {
            TaskResult::Read(r) => r.read.first_seen_utc_us,
            _ => None,
        };
        let queued = self.inner.put(result);
        if let Some(f) = first_seen {
            let now = SystemClock.now_utc_us();
            if let Ok(mut s) = self.stamps.lock() {
                s.push((f, now));
            }
        }
        queued
    }
}

/// One sample as the subscriber saw it.
struct Seen {
    sequence: u64,
    first_seen_us: Option<u64>,
    received_us: u64,
}

fn start_subscriber(
    settings: PublishSettings,
    poll: Option<Duration>,
    fifo: bool,
    received: Arc<AtomicU64>,
    done: Arc<AtomicBool>,
) -> JoinHandle<Vec<Seen>> {
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let join = std::thread::Builder::new()
        .name("subscriber".into())
        .spawn(move || {
            let node = NodeBuilder::new()
                .signal_handling_mode(SignalHandlingMode::Disabled)
                .create::<ipc::Service>()
                .expect("node");
            let sub = AnySubscriber::open_or_create(&node, &settings, PayloadKind::Read)
                .expect("subscriber");
            if fifo {
                set_scheduling(&own_tid(), &["chrt", "-f", "-p", "10"]);
            }
            ready_tx.send(()).expect("ready");
            let clock = SystemClock;
            let mut seen = Vec::with_capacity(1 << 18);
            loop {
                match sub.receive().expect("receive") {
                    Some(r) => {
                        let received_us = clock.now_utc_us();
                        seen.push(Seen {
                            sequence: r.sequence,
                            first_seen_us: r.json.get("first_seen_utc_us").and_then(|v| v.as_u64()),
                            received_us,
                        });
                        received.fetch_add(1, Ordering::Relaxed);
                    }
                    None if done.load(Ordering::Relaxed) => break,
                    None => match poll {
                        Some(d) => std::thread::sleep(d),
                        None => std::hint::spin_loop(),
                    },
                }
            }
            seen
        })
        .expect("subscriber thread");
    ready_rx.recv().expect("subscriber ready");
    join
}

/// The calling thread's id (as `/proc/thread-self` names it).
fn own_tid() -> String {
    std::fs::read_link("/proc/thread-self")
        .ok()
        .and_then(|p| p.file_name().map(|f| f.to_string_lossy().into_owned()))
        .unwrap_or_default()
}

/// Runs `command… TID` (util-linux `chrt` or `renice`) on one thread; says so when it fails
/// (it needs root or CAP_SYS_NICE), and the run goes on at normal priority.
fn set_scheduling(tid: &str, command: &[&str]) {
    let (Some(program), args) = (command.first(), command.get(1..).unwrap_or_default()) else {
        return;
    };
    let ok = std::process::Command::new(program)
        .args(args)
        .arg(tid)
        .stdout(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        eprintln!(
            "{} {tid} failed: that thread keeps its priority",
            command.join(" ")
        );
    }
}

/// Renices every live thread of the daemon's (by name) to `nice`.
fn renice_daemon(nice: i32) {
    let n = nice.to_string();
    for (tid, (name, _)) in thread_sched() {
        if is_daemon_thread(&name) {
            set_scheduling(&tid.to_string(), &["renice", "-n", &n, "-p"]);
        }
    }
}

/// CPU time of the whole process, ns (utime + stime of every thread, as getrusage gives).
fn process_cpu_ns() -> u64 {
    #[allow(clippy::disallowed_methods)] // the process's CPU clock, not a wall clock
    let t = rustix::time::clock_gettime(rustix::time::ClockId::ProcessCPUTime);
    u64::try_from(t.tv_sec).unwrap_or(0) * 1_000_000_000 + u64::try_from(t.tv_nsec).unwrap_or(0)
}

/// One thread's scheduler statistics (`/proc/self/task/TID/schedstat`): ns on a CPU, ns
/// waiting on a run queue (runnable but not running: what a wake-up waits for a CPU), and
/// time slices run.
#[derive(Debug, Clone, Copy, Default)]
struct Sched {
    cpu_ns: u64,
    wait_ns: u64,
    slices: u64,
}

impl Sched {
    fn since(self, before: Sched) -> Sched {
        Sched {
            cpu_ns: self.cpu_ns.saturating_sub(before.cpu_ns),
            wait_ns: self.wait_ns.saturating_sub(before.wait_ns),
            slices: self.slices.saturating_sub(before.slices),
        }
    }

    fn add(&mut self, o: Sched) {
        self.cpu_ns += o.cpu_ns;
        self.wait_ns += o.wait_ns;
        self.slices += o.slices;
    }
}

/// Each live thread's name (as the kernel keeps it: at most 15 bytes) and scheduler
/// statistics, by thread id.
fn thread_sched() -> BTreeMap<u32, (String, Sched)> {
    let mut out = BTreeMap::new();
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else {
        return out;
    };
    for e in dir.flatten() {
        let Some(tid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        let comm = std::fs::read_to_string(e.path().join("comm")).unwrap_or_default();
        let text = std::fs::read_to_string(e.path().join("schedstat")).unwrap_or_default();
        let mut f = text
            .split_whitespace()
            .map(|v| v.parse::<u64>().unwrap_or(0));
        let sched = Sched {
            cpu_ns: f.next().unwrap_or(0),
            wait_ns: f.next().unwrap_or(0),
            slices: f.next().unwrap_or(0),
        };
        out.insert(tid, (comm.trim().to_owned(), sched));
    }
    out
}

/// Scheduler statistics per thread name between two [`thread_sched`] snapshots.
fn sched_by_name(
    before: &BTreeMap<u32, (String, Sched)>,
    after: &BTreeMap<u32, (String, Sched)>,
) -> BTreeMap<String, Sched> {
    let mut out: BTreeMap<String, Sched> = BTreeMap::new();
    for (tid, (name, s)) in after {
        let was = before.get(tid).map(|(_, b)| *b).unwrap_or_default();
        out.entry(name.clone()).or_default().add(s.since(was));
    }
    out
}

/// Whether `comm` (a kernel thread name, cut at 15 bytes) is one of the daemon's threads.
fn is_daemon_thread(comm: &str) -> bool {
    DAEMON_THREADS
        .iter()
        .any(|d| d.get(..comm.len().min(d.len())) == Some(comm) && !comm.is_empty())
}

fn percentile(sorted: &[u64], p: f64) -> u64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted
        .get(i.min(sorted.len().saturating_sub(1)))
        .copied()
        .unwrap_or(0)
}

fn config(addr: &str, prefix: &str) -> Config {
    let text = format!(
        r#"
[reader]
address = "{addr}"
antennas = [1, 2]
reader_mode = "autoset-dense"
session = 0
expected_region = "china"

[publish]
prefix = "{prefix}"

[[tasks]]
kind = "reads"
"#
    );
    Config::from_toml_str(&text, Path::new("pipeline_latency.toml"), Path::new("."))
        .expect("bench configuration")
}

/// How the bench's subscriber and the daemon's threads are scheduled.
#[derive(Debug, Clone, Copy)]
struct Scheduling {
    poll: Option<Duration>,
    subscriber_fifo: bool,
    daemon_nice: Option<i32>,
}

fn run_rate(rate: f64, window: Duration, sched: Scheduling) {
    let prefix = format!("tagsight-bench-{}-pipeline-{rate}/", std::process::id());
    let emu = start_emulator(rate);
    let cfg = config(&emu.addr.to_string(), &prefix);
    let settings = PublishSettings {
        prefix: cfg.publish.prefix.clone(),
        history: cfg.publish.history,
        max_subscribers: cfg.publish.max_subscribers,
        ..PublishSettings::default()
    };
    let (publish, publisher) = PublisherThread::spawn(settings.clone()).expect("publisher");
    let received = Arc::new(AtomicU64::new(0));
    let sub_done = Arc::new(AtomicBool::new(false));
    let subscriber = start_subscriber(
        settings,
        sched.poll,
        sched.subscriber_fifo,
        Arc::clone(&received),
        Arc::clone(&sub_done),
    );

    let clock: Arc<dyn llrp::clock::Clock> = Arc::new(SystemClock);
    let handed_over = Arc::new(Mutex::new(Vec::with_capacity(1 << 18)));
    let tasks = app::task_specs(
        &cfg,
        |_| {
            Box::new(StampingSink {
                inner: PublishSink::new(publish.clone(), false),
                stamps: Arc::clone(&handed_over),
            })
        },
        None,
    )
    .expect("tasks");
    let graph = Graph::start(GraphSpec {
        delivery: Delivery::Live,
        sync: app::sync_settings(&cfg),
        tasks,
        source_inbox: SOURCE_INBOX,
        task_inbox: TASK_INBOX,
        clock: Arc::clone(&clock),
    })
    .expect("graph");
    let counters = graph.counters();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("tokio-daemon")
        .build()
        .expect("daemon runtime");
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let expected = cfg.reader.clone();
    let reader = rt.spawn(run_reader(
        cfg.reader.client_config(),
        Box::new(move |caps| expected.check_capabilities(caps)),
        graph.source_inbox(),
        Arc::clone(&counters),
        stop_rx,
        Arc::clone(&clock),
    ));
    if let Some(n) = sched.daemon_nice {
        renice_daemon(n);
    }
    let pacer_stop = Arc::new(AtomicBool::new(false));
    let pacer = start_pacer(rate, emu.advance.clone(), Arc::clone(&pacer_stop));

    // Bounded wait for the first read (connect, configure, ROSpec), then the warm-up.
    for _ in 0..200 {
        if received.load(Ordering::Relaxed) > 0 {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(
        received.load(Ordering::Relaxed) > 0,
        "no read reached the subscriber within 10 s"
    );
    std::thread::sleep(WARMUP);
    let t0_us = SystemClock.now_utc_us();
    let (cpu0, threads0) = (process_cpu_ns(), thread_sched());
    std::thread::sleep(window);
    let (cpu1, threads1) = (process_cpu_ns(), thread_sched());
    let t1_us = SystemClock.now_utc_us();

    // Stop: the reader (clean LLRP stop), the graph, the publisher, then the subscriber.
    let _ = stop_tx.send(true);
    let _ = rt.block_on(reader);
    pacer_stop.store(true, Ordering::Relaxed);
    let _ = pacer.join();
    let lag_drops: u64 = graph
        .tasks()
        .iter()
        .map(|(_, _, c)| c.lag_drops.load(Ordering::Relaxed))
        .sum();
    graph.shutdown();
    let publish_dropped = publish.dropped();
    drop(publish);
    let _ = publisher.join();
    sub_done.store(true, Ordering::Relaxed);
    let seen = subscriber.join().expect("subscriber");
    let _ = emu.stop.send(());
    let sent = emu.join.join().expect("emulator thread");
    drop(rt);

    let mut latencies = Vec::new();
    let mut missed = 0u64;
    let mut next_seq: Option<u64> = None;
    for s in &seen {
        let in_window = s.first_seen_us.is_some_and(|f| f >= t0_us && f < t1_us);
        if let Some(n) = next_seq {
            if in_window {
                missed += s.sequence.saturating_sub(n);
            }
        }
        next_seq = Some(s.sequence + 1);
        if let (true, Some(f)) = (in_window, s.first_seen_us) {
            latencies.push(s.received_us.saturating_sub(f));
        }
    }
    latencies.sort_unstable();
    let mut to_task_output: Vec<u64> = handed_over
        .lock()
        .map(|v| {
            v.iter()
                .filter(|(f, _)| *f >= t0_us && *f < t1_us)
                .map(|(f, t)| t.saturating_sub(*f))
                .collect()
        })
        .unwrap_or_default();
    to_task_output.sort_unstable();
    let secs = (t1_us - t0_us) as f64 / 1e6;
    let by_name = sched_by_name(&threads0, &threads1);
    let pct = |ns: u64| 100.0 * ns as f64 / 1e9 / secs;
    let mut daemon = Sched::default();
    for (n, s) in &by_name {
        if is_daemon_thread(n) {
            daemon.add(*s);
        }
    }
    let wait_us = |s: &Sched| s.wait_ns as f64 / 1e3 / s.slices.max(1) as f64;
    let threads: Vec<String> = by_name
        .iter()
        .filter(|(_, s)| s.cpu_ns > 0)
        .map(|(n, s)| format!("{n} {:.1} (waits {:.0}us/slice)", pct(s.cpu_ns), wait_us(s)))
        .collect();
    println!(
        "rate {rate:>5.0}/s: n={} ({:.1}/s) p50={}us p90={}us p99={}us p99.9={}us max={}us \
         missed={missed} dropped inbox/lag/publish={}/{lag_drops}/{publish_dropped} \
         (emulator sent {sent})",
        latencies.len(),
        latencies.len() as f64 / secs,
        percentile(&latencies, 0.50),
        percentile(&latencies, 0.90),
        percentile(&latencies, 0.99),
        percentile(&latencies, 0.999),
        percentile(&latencies, 1.0),
        counters.reads_dropped.load(Ordering::Relaxed),
    );
    println!(
        "            to the reads task's output (queued for the publisher thread): n={} \
         p50={}us p90={}us p99={}us p99.9={}us max={}us",
        to_task_output.len(),
        percentile(&to_task_output, 0.50),
        percentile(&to_task_output, 0.90),
        percentile(&to_task_output, 0.99),
        percentile(&to_task_output, 0.999),
        percentile(&to_task_output, 1.0),
    );
    println!(
        "            cpu % of one core: process {:.1}, daemon threads {:.1} (run-queue wait {:.0}us \
         per slice); by thread: {}",
        pct(cpu1.saturating_sub(cpu0)),
        pct(daemon.cpu_ns),
        wait_us(&daemon),
        threads.join(", ")
    );
}

/// The bare last hop with the same subscriber: a thread stamps a read's first-seen time and
/// hands it to a [`PublisherThread`] (`PublishHandle::try_send`, what the `reads` task's sink
/// does) at `rate` reads/s; the subscriber measures as in [`run_rate`]. This is
/// `benches/ipc_latency.rs`'s `thread` path, paced like the pipeline and read by the
/// pipeline's subscriber, so the two compare directly.
fn bare_hop(rate: f64, window: Duration, sched: Scheduling) {
    let prefix = format!("tagsight-bench-{}-hop-{rate}/", std::process::id());
    let settings = PublishSettings {
        prefix,
        ..PublishSettings::default()
    };
    let (publish, publisher) = PublisherThread::spawn(settings.clone()).expect("publisher");
    let received = Arc::new(AtomicU64::new(0));
    let done = Arc::new(AtomicBool::new(false));
    let subscriber = start_subscriber(
        settings,
        sched.poll,
        sched.subscriber_fifo,
        received,
        Arc::clone(&done),
    );
    let t0_us = SystemClock.now_utc_us() + WARMUP.as_micros() as u64;
    let t1_us = t0_us + window.as_micros() as u64;
    let clock = MonotonicClock::new();
    let period_ns = 1e9 / rate;
    let mut k = 0u64;
    while SystemClock.now_utc_us() < t1_us {
        k += 1;
        let deadline = (k as f64 * period_ns) as u64;
        let now = clock.now_ns();
        if deadline > now {
            std::thread::sleep(Duration::from_nanos(deadline - now));
        }
        let stamp = SystemClock.now_utc_us();
        publish.try_send(TaskResult::Read(tagsight::results::SyncedRead {
            task: 0,
            utc_ns: i64::try_from(stamp).unwrap_or(0) * 1000,
            read: tagsight::model::TagRead {
                epc: tagsight::model::Epc::from_hex("300833b2ddd9014000000001").expect("EPC"),
                antenna: Some(1),
                channel_index: Some(3),
                frequency_hz: Some(921_125_000),
                phase_rad: Some(1.5),
                rssi_dbm: Some(-52.25),
                doppler_hz: Some(0.5),
                first_seen_utc_us: Some(stamp),
                rospec_id: Some(1),
                tag_seen_count: Some(1),
            },
        }));
    }
    let dropped = publish.dropped();
    drop(publish);
    let _ = publisher.join();
    done.store(true, Ordering::Relaxed);
    let seen = subscriber.join().expect("subscriber");
    let mut l: Vec<u64> = seen
        .iter()
        .filter_map(|s| {
            let f = s.first_seen_us.filter(|f| *f >= t0_us && *f < t1_us)?;
            Some(s.received_us.saturating_sub(f))
        })
        .collect();
    l.sort_unstable();
    println!(
        "bare hop {rate:.0}/s (try_send -> publisher thread -> iceoryx2 -> this subscriber): n={} \
         p50={}us p90={}us p99={}us p99.9={}us max={}us dropped={dropped}",
        l.len(),
        percentile(&l, 0.50),
        percentile(&l, 0.90),
        percentile(&l, 0.99),
        percentile(&l, 0.999),
        percentile(&l, 1.0),
    );
}

/// The cost of one 86-byte write on a loopback TCP connection (the stamp-to-arrival part the
/// latency includes besides encoding): median and p99 of 20,000 writes, µs.
fn loopback_write_cost() -> (f64, f64) {
    use std::io::{Read, Write};
    let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    let addr = listener.local_addr().expect("addr");
    let drain = std::thread::spawn(move || {
        let (mut s, _) = listener.accept().expect("accept");
        let mut buf = [0u8; 65536];
        while matches!(s.read(&mut buf), Ok(n) if n > 0) {}
    });
    let mut s = std::net::TcpStream::connect(addr).expect("connect");
    s.set_nodelay(true).expect("nodelay");
    let clock = MonotonicClock::new();
    let frame = [0u8; 86];
    let mut ns: Vec<u64> = (0..20_000)
        .map(|_| {
            let t = clock.now_ns();
            s.write_all(&frame).expect("write");
            let d = clock.now_ns() - t;
            std::thread::sleep(Duration::from_micros(50));
            d
        })
        .collect();
    drop(s);
    let _ = drain.join();
    ns.sort_unstable();
    (
        percentile(&ns, 0.5) as f64 / 1e3,
        percentile(&ns, 0.99) as f64 / 1e3,
    )
}

fn env<T: std::str::FromStr>(name: &str) -> Option<T> {
    std::env::var(name).ok().and_then(|s| s.trim().parse().ok())
}

fn main() {
    let rates: Vec<f64> = std::env::var("PIPELINE_RATES")
        .ok()
        .map(|s| s.split(',').filter_map(|r| r.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![500.0, 2000.0, 5000.0]);
    let window = Duration::from_secs(env("PIPELINE_SECS").unwrap_or(20));
    let poll_us: u64 = env("PIPELINE_POLL_US").unwrap_or(20);
    let sched = Scheduling {
        poll: (poll_us > 0).then(|| Duration::from_micros(poll_us)),
        subscriber_fifo: env::<u8>("PIPELINE_SUB_FIFO").unwrap_or(0) != 0,
        daemon_nice: env("PIPELINE_NICE"),
    };
    println!(
        "pipeline latency: emulator -> LLRP client -> graph (reads task) -> publisher thread -> \
         iceoryx2 {} -> AnySubscriber; {TAGS} tags, 2 antennas, one read per report; \
         {window:?} per rate after {WARMUP:?} warm-up",
        tagsight::publish::ICEORYX2_VERSION,
    );
    println!(
        "subscriber: {}, {}; daemon threads: {}",
        sched.poll.map_or("spinning".to_owned(), |d| format!(
            "sleeping {d:?} when idle"
        )),
        if sched.subscriber_fifo {
            "SCHED_FIFO 10 (chrt)"
        } else {
            "normal priority"
        },
        sched
            .daemon_nice
            .map_or("normal priority".to_owned(), |n| format!("nice {n}")),
    );
    let (w50, w99) = loopback_write_cost();
    println!("loopback write of 86 bytes: p50 {w50:.1}us p99 {w99:.1}us (inside every latency)");
    if env::<u8>("PIPELINE_BARE_HOP").unwrap_or(1) != 0 {
        bare_hop(2000.0, window, sched);
    }
    for rate in rates {
        run_rate(rate, window, sched);
    }
}
