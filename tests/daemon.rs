//! The daemon end to end: a simulated session replayed through the graph (`tagsight replay
//! DIR --config FILE`) to a real iceoryx2 subscriber inside the test, and `tagsight run`
//! against the emulator with its faults: a reader that is not there, a reader that drops, a
//! camera that is missing, a subscriber that never reads, a bad config, systemd's READY.
//!
//! The expected reads come from the session's pcap decoded by the replay source (which
//! `tests/simulate.rs` checks against what the simulator generated), never from the daemon.

// Waits here are bounded by wall time (never asserted on): the wall-clock lint guards the
// daemon's determinism, not a test's patience.
#![allow(clippy::disallowed_methods)]

mod common;

use std::io::Read;
use std::io::{BufRead, BufReader};
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::{send_signal, services_named, Emulator, BIN};
use iceoryx2::prelude::*;
use serde_json::Value;
use tagsight::publish::payload::PayloadKind;
use tagsight::publish::{AnySubscriber, PublishSettings};
use tagsight::source::replay::Session;

fn prefix(test: &str) -> String {
    format!("tagsight-daemon-{}-{test}/", std::process::id())
}

/// A reads-only configuration: `[reader]` at `addr`, camera section when given.
fn config(dir: &Path, prefix: &str, addr: &str, camera: Option<&str>) -> PathBuf {
    config_with(dir, prefix, addr, camera, "")
}

/// [`config`] with extra `[reader]` lines.
fn config_with(
    dir: &Path,
    prefix: &str,
    addr: &str,
    camera: Option<&str>,
    reader_extra: &str,
) -> PathBuf {
    let camera = camera
        .map(|d| format!("[camera]\ndevice = \"{d}\"\n"))
        .unwrap_or_default();
    let text = format!(
        r#"
[reader]
address = "{addr}"
antennas = [1, 2]
reader_mode = "autoset-dense"
session = 0
expected_region = "china"
{reader_extra}
{camera}
[clock]
max_wait_ms = 100

[publish]
prefix = "{prefix}"

[logging]
level = "info"

[[tasks]]
kind = "reads"
"#
    );
    let path = dir.join("tagsight.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn node() -> Node<ipc::Service> {
    NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .expect("test node")
}

/// The settings the daemon publishes with under `prefix` (the config's defaults).
fn publish_settings(prefix: &str) -> PublishSettings {
    PublishSettings {
        prefix: prefix.to_owned(),
        ..PublishSettings::default()
    }
}

/// Drains `sub` into `out` until `done()` holds and nothing more arrives for 200 ms, or
/// `limit` passes (a bound on a wait, not a timing assertion).
fn drain(
    sub: &AnySubscriber,
    out: &mut Vec<Value>,
    mut done: impl FnMut() -> bool,
    limit: Duration,
) {
    let start = Instant::now();
    let mut quiet_since: Option<Instant> = None;
    while start.elapsed() < limit {
        match sub.receive().expect("receive") {
            Some(r) => {
                out.push(r.json);
                quiet_since = None;
            }
            None => {
                if done() {
                    let q = *quiet_since.get_or_insert_with(Instant::now);
                    if q.elapsed() > Duration::from_millis(200) {
                        return;
                    }
                }
                std::thread::sleep(Duration::from_micros(200));
            }
        }
    }
}

struct Daemon(Child);

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn simulate(dir: &Path, secs: &str) {
    let out = Command::new(BIN)
        .args(["simulate", "conveyor", "--out"])
        .arg(dir)
        .args(["--duration", secs])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn a_replayed_session_reaches_a_subscriber_read_for_read() {
    let tmp = tempfile::tempdir().unwrap();
    let session_dir = tmp.path().join("session");
    simulate(&session_dir, "3");
    let p = prefix("replay");
    let cfg = config(tmp.path(), &p, "127.0.0.1", None);

    // Subscribe before the daemon starts (creating the service as the daemon would), so that
    // nothing it publishes is missed.
    let node = node();
    let sub = AnySubscriber::open_or_create(&node, &publish_settings(&p), PayloadKind::Read)
        .expect("subscribe");
    let mut child = Daemon(
        Command::new(BIN)
            .arg("replay")
            .arg(&session_dir)
            .arg("--config")
            .arg(&cfg)
            .args(["--speed", "3"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let mut got = Vec::new();
    let mut exited = None;
    drain(
        &sub,
        &mut got,
        || {
            if exited.is_none() {
                exited = child.0.try_wait().unwrap();
            }
            exited.is_some()
        },
        Duration::from_secs(120),
    );
    let status = child.0.wait().unwrap();
    let mut stdout = String::new();
    child
        .0
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut stdout)
        .unwrap();
    let mut stderr = String::new();
    child
        .0
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    assert!(status.success(), "{stderr}");
    let summary: Value = serde_json::from_str(&stdout).expect("summary JSON");

    let session = Session::open(&session_dir).unwrap();
    let expected = session.reads();
    assert!(expected.len() > 100, "a 3 s conveyor session has reads");
    assert_eq!(summary["reads_fed"].as_u64(), Some(expected.len() as u64));
    assert_eq!(
        got.len(),
        expected.len(),
        "every read published and received"
    );
    for (i, (g, e)) in got.iter().zip(expected).enumerate() {
        assert_eq!(
            g["sequence"].as_u64(),
            Some(i as u64),
            "no gap in the sequence"
        );
        assert_eq!(
            g["epc"].as_str(),
            Some(e.read.epc.to_hex().as_str()),
            "read {i}"
        );
        assert_eq!(
            g["antenna"].as_u64(),
            e.read.antenna.map(u64::from),
            "read {i}"
        );
        assert_eq!(
            g["channel_index"].as_u64(),
            e.read.channel_index.map(u64::from)
        );
        assert_eq!(
            g["first_seen_utc_us"].as_u64(),
            e.read.first_seen_utc_us,
            "read {i}"
        );
        assert_eq!(g["phase_rad"].as_f64(), e.read.phase_rad, "read {i}");
        assert_eq!(g["rssi_dbm"].as_f64(), e.read.rssi_dbm, "read {i}");
    }
}

/// `tagsight run --config CFG` with stderr collected (for the failure message).
fn start_run(cfg: &Path, envs: &[(&str, &str)]) -> (Daemon, Arc<Mutex<String>>) {
    let mut child = Command::new(BIN)
        .arg("run")
        .arg("--config")
        .arg(cfg)
        .envs(envs.iter().copied())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let log = Arc::new(Mutex::new(String::new()));
    let stderr = child.stderr.take().unwrap();
    let sink = Arc::clone(&log);
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let mut l = sink.lock().unwrap();
            l.push_str(&line);
            l.push('\n');
        }
    });
    (Daemon(child), log)
}

/// The next status for which `pred` holds (statuses come about once a second), within `limit`.
fn status_where(
    sub: &AnySubscriber,
    limit: Duration,
    log: &Mutex<String>,
    what: &str,
    pred: impl Fn(&Value) -> bool,
) -> Value {
    let start = Instant::now();
    while start.elapsed() < limit {
        match sub.receive().expect("receive status") {
            Some(r) if pred(&r.json) => return r.json,
            Some(_) => {}
            None => std::thread::sleep(Duration::from_millis(20)),
        }
    }
    panic!(
        "no status with {what} within {limit:?}; daemon log:\n{}",
        log.lock().unwrap()
    );
}

fn stop_cleanly(mut d: Daemon, log: &Mutex<String>) {
    send_signal(d.0.id(), "TERM");
    let start = Instant::now();
    loop {
        if let Some(st) = d.0.try_wait().unwrap() {
            assert!(st.success(), "exit {st:?}; log:\n{}", log.lock().unwrap());
            return;
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "no exit after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn reads_per_s(s: &Value) -> f64 {
    s["reads_per_s"]
        .as_array()
        .map_or(0.0, |a| a.iter().filter_map(Value::as_f64).sum())
}

#[test]
fn an_unreachable_reader_keeps_the_daemon_up_and_the_status_says_so() {
    let tmp = tempfile::tempdir().unwrap();
    let p = prefix("unreachable");
    let addr = format!("127.0.0.1:{}", free_port());
    let cfg = config_with(
        tmp.path(),
        &p,
        &addr,
        None,
        "backoff_initial_ms = 100\nbackoff_max_ms = 200\n",
    );
    let node = node();
    let status =
        AnySubscriber::open_or_create(&node, &publish_settings(&p), PayloadKind::Status).unwrap();
    let (d, log) = start_run(&cfg, &[]);
    // Two statuses in a row saying the reader is down: the daemon is up and retrying.
    for _ in 0..2 {
        status_where(&status, Duration::from_secs(30), &log, "reader down", |s| {
            s["reader_connected"] == false
        });
    }
    assert!(
        log.lock().unwrap().contains("reconnecting"),
        "{}",
        log.lock().unwrap()
    );
    stop_cleanly(d, &log);
}

#[test]
fn a_reader_that_drops_is_reconnected_and_a_missing_camera_leaves_rfid_running() {
    let tmp = tempfile::tempdir().unwrap();
    let p = prefix("faults");
    let emulator = Emulator::start(&["--tags", "5"]);
    let addr = emulator.addr.to_string();
    let cfg = config_with(
        tmp.path(),
        &p,
        &addr,
        Some("/dev/video-tagsight-test-missing"),
        "backoff_initial_ms = 100\nbackoff_max_ms = 300\n",
    );
    let node = node();
    let settings = publish_settings(&p);
    let status = AnySubscriber::open_or_create(&node, &settings, PayloadKind::Status).unwrap();
    // A subscriber that never reads: the daemon must not notice it.
    let _idle = AnySubscriber::open_or_create(&node, &settings, PayloadKind::Read).unwrap();
    let (d, log) = start_run(&cfg, &[]);

    let up = status_where(
        &status,
        Duration::from_secs(30),
        &log,
        "reads flowing",
        |s| s["reader_connected"] == true && reads_per_s(s) > 0.0,
    );
    assert_eq!(up["camera_up"], false, "the camera is missing: {up}");
    let restarts_before = up["source_restarts"].as_u64().unwrap();

    // The reader goes away, then comes back on the same address.
    drop(emulator);
    status_where(&status, Duration::from_secs(30), &log, "reader down", |s| {
        s["reader_connected"] == false
    });
    let _again = Emulator::start_on(&addr, &["--tags", "5"]);
    let back = status_where(
        &status,
        Duration::from_secs(30),
        &log,
        "reader back with reads",
        |s| s["reader_connected"] == true && reads_per_s(s) > 0.0,
    );
    assert!(
        back["source_restarts"].as_u64().unwrap() > restarts_before,
        "the reconnect is counted: {back}"
    );
    assert_eq!(back["camera_up"], false);
    stop_cleanly(d, &log);
}

#[test]
fn a_bad_config_exits_78_naming_the_key() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = tmp.path().join("bad.toml");
    std::fs::write(
        &cfg,
        "[reader]\naddress = \"x\"\nantennas = [9]\n[[tasks]]\nkind = \"reads\"\n",
    )
    .unwrap();
    let out = Command::new(BIN)
        .arg("run")
        .arg("--config")
        .arg(&cfg)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(78));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("reader.antennas"), "{err}");
}

#[test]
fn systemd_gets_ready_watchdog_and_stopping() {
    let tmp = tempfile::tempdir().unwrap();
    let p = prefix("notify");
    let addr = format!("127.0.0.1:{}", free_port());
    let cfg = config(tmp.path(), &p, &addr, None);
    let sock_path = tmp.path().join("notify.sock");
    let sock = UnixDatagram::bind(&sock_path).unwrap();
    sock.set_read_timeout(Some(Duration::from_secs(30)))
        .unwrap();
    let (d, log) = start_run(
        &cfg,
        &[
            ("NOTIFY_SOCKET", sock_path.to_str().unwrap()),
            ("WATCHDOG_USEC", "2000000"),
        ],
    );
    let mut seen = String::new();
    let mut buf = [0u8; 4096];
    // While it runs, its six services exist.
    let start = Instant::now();
    while services_named(&p).len() < 6 {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "services never appeared"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    while !(seen.contains("READY=1") && seen.contains("WATCHDOG=1")) {
        let n = sock
            .recv(&mut buf)
            .unwrap_or_else(|e| panic!("{e}: got {seen:?}; log:\n{}", log.lock().unwrap()));
        seen.push_str(&String::from_utf8_lossy(&buf[..n]));
        seen.push('\n');
    }
    stop_cleanly(d, &log);
    while let Ok(n) = sock.recv(&mut buf) {
        seen.push_str(&String::from_utf8_lossy(&buf[..n]));
        if seen.contains("STOPPING=1") {
            break;
        }
    }
    assert!(seen.contains("STOPPING=1"), "{seen}");
    // A clean stop leaves no iceoryx2 service of its prefix behind.
    assert_eq!(services_named(&p), Vec::<String>::new());
}

#[test]
fn the_bundled_rfid_session_replays_through_the_daemon() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay/conveyor-2s-rfid");
    let tmp = tempfile::tempdir().unwrap();
    let p = prefix("bundled");
    let cfg = config(tmp.path(), &p, "127.0.0.1", None);
    let out = Command::new(BIN)
        .arg("replay")
        .arg(&dir)
        .arg("--config")
        .arg(&cfg)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: Value = serde_json::from_slice(&out.stdout).unwrap();
    let session = Session::open(&dir).unwrap();
    let n = session.reads().len() as u64;
    assert!(n > 100, "{n}");
    assert_eq!(summary["reads_fed"].as_u64(), Some(n));
    assert_eq!(summary["frames_fed"].as_u64(), Some(0), "RFID only");
    assert_eq!(
        summary["results"][0].as_u64(),
        Some(n),
        "the reads task passed every read on"
    );
}

/// Waits until the daemon's log contains `what`.
fn log_shows(log: &Mutex<String>, what: &str) {
    let start = Instant::now();
    while !log.lock().unwrap().contains(what) {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "the log never showed {what:?}:\n{}",
            log.lock().unwrap()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn sighup_reloads_task_parameters_and_keeps_running_on_a_bad_file() {
    let tmp = tempfile::tempdir().unwrap();
    let p = prefix("hup");
    let addr = format!("127.0.0.1:{}", free_port());
    let cfg = config(tmp.path(), &p, &addr, None);
    let node = node();
    let status =
        AnySubscriber::open_or_create(&node, &publish_settings(&p), PayloadKind::Status).unwrap();
    let (d, log) = start_run(&cfg, &[]);
    status_where(
        &status,
        Duration::from_secs(30),
        &log,
        "a first status",
        |_| true,
    );
    send_signal(d.0.id(), "HUP");
    log_shows(&log, "task parameters reloaded");
    // A change a running `reads` task cannot take is refused, and said so.
    let text = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(
        &cfg,
        text.replace("kind = \"reads\"", "kind = \"reads\"\nantennas = [1]"),
    )
    .unwrap();
    send_signal(d.0.id(), "HUP");
    log_shows(&log, "take effect at the next start");
    // A broken file is reported and the running configuration kept.
    std::fs::write(&cfg, "[reader]\nnonsense = 1\n").unwrap();
    send_signal(d.0.id(), "HUP");
    log_shows(&log, "keeping the running one");
    status_where(
        &status,
        Duration::from_secs(30),
        &log,
        "status after the reloads",
        |_| true,
    );
    stop_cleanly(d, &log);
}
