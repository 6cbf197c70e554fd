//! The daemon end to end: a simulated session replayed through the graph (`tagsight replay
//! DIR --config FILE`) to a real iceoryx2 subscriber inside the test, and `tagsight run`
//! against the emulator with its faults: a reader that is not there, a reader that drops, a
//! camera that is missing, a subscriber that never reads, a bad config, systemd's READY.
//!
//! The expected reads come from the session's pcap decoded by the replay source (which
//! `tests/simulate.rs` checks against what the simulator generated), never from the daemon.

mod common;

use std::io::Read;
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::{send_signal, Emulator, BIN};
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
fn drain(sub: &AnySubscriber, out: &mut Vec<Value>, mut done: impl FnMut() -> bool, limit: Duration) {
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
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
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
    child.0.stdout.take().unwrap().read_to_string(&mut stdout).unwrap();
    let mut stderr = String::new();
    child.0.stderr.take().unwrap().read_to_string(&mut stderr).unwrap();
    assert!(status.success(), "{stderr}");
    let summary: Value = serde_json::from_str(&stdout).expect("summary JSON");

    let session = Session::open(&session_dir).unwrap();
    let expected = session.reads();
    assert!(expected.len() > 100, "a 3 s conveyor session has reads");
    assert_eq!(summary["reads_fed"].as_u64(), Some(expected.len() as u64));
    assert_eq!(got.len(), expected.len(), "every read published and received");
    for (i, (g, e)) in got.iter().zip(expected).enumerate() {
        assert_eq!(g["sequence"].as_u64(), Some(i as u64), "no gap in the sequence");
        assert_eq!(g["epc"].as_str(), Some(e.read.epc.to_hex().as_str()), "read {i}");
        assert_eq!(g["antenna"].as_u64(), e.read.antenna.map(u64::from), "read {i}");
        assert_eq!(g["channel_index"].as_u64(), e.read.channel_index.map(u64::from));
        assert_eq!(g["first_seen_utc_us"].as_u64(), e.read.first_seen_utc_us, "read {i}");
        assert_eq!(g["phase_rad"].as_f64(), e.read.phase_rad, "read {i}");
        assert_eq!(g["rssi_dbm"].as_f64(), e.read.rssi_dbm, "read {i}");
    }
}
