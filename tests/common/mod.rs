//! Shared by the integration tests: the built binary, an emulator child process that is killed
//! when the test ends (pass or fail), and the ground truth the tests check against, written
//! here independently of the code under test.

// Each test binary uses a different subset of these helpers.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::sync::mpsc;
use std::time::Duration;

use serde_json::Value;

/// The `tagsight` binary cargo built for these tests.
pub const BIN: &str = env!("CARGO_BIN_EXE_tagsight");

/// The TagRead field names: the JSON keys and CSV columns `inventory` must print.
pub const TAG_READ_KEYS: [&str; 10] = [
    "epc",
    "antenna",
    "channel_index",
    "frequency_hz",
    "phase_rad",
    "rssi_dbm",
    "doppler_hz",
    "first_seen_utc_us",
    "rospec_id",
    "tag_seen_count",
];

/// EPC of emulated tag `n` (1-based): the emulator's `SimpleField` numbers its tags after a
/// fixed 64-bit prefix.
pub fn emulated_epc(n: u32) -> String {
    format!("300833b2ddd90140{n:08x}")
}

/// China 920-925 MHz hop table: 920.625 MHz + 250 kHz per channel, ChannelIndex 1-based
/// (R420 notes, "Frequencies").
pub fn china_frequency_hz(channel_index: u64) -> u64 {
    920_625_000 + 250_000 * (channel_index - 1)
}

/// A file of the LLRP crate's test data (`llrp/tests/data/`, sources and licences in its
/// README): bytes from real readers, kept in the repository.
pub fn llrp_test_data(rel: &str) -> std::path::PathBuf {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/llrp/tests/data")).join(rel)
}

/// A `tagsight emulate` child process, killed on drop.
pub struct Emulator {
    child: Child,
    /// Where it listens.
    pub addr: SocketAddr,
}

impl Emulator {
    /// Starts `tagsight emulate --listen 127.0.0.1:0 ARGS...` and waits for its
    /// `listening on ADDR` line on stderr.
    pub fn start(args: &[&str]) -> Self {
        Self::start_on("127.0.0.1:0", args)
    }

    /// Like [`start`](Self::start) on a given address (to bring a reader back where it was).
    pub fn start_on(listen: &str, args: &[&str]) -> Self {
        let mut child = Command::new(BIN)
            .args(["emulate", "--listen", listen])
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn tagsight emulate");
        let stderr = child.stderr.take().expect("piped stderr");
        let (tx, rx) = mpsc::channel();
        // Keeps draining stderr after the address line, so the child never blocks on a full
        // pipe.
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines() {
                let Ok(line) = line else { break };
                if let Some(a) = line.strip_prefix("listening on ") {
                    let _ = tx.send(a.trim().to_owned());
                }
            }
        });
        let mut guard = Guard(Some(child));
        let line = rx
            .recv_timeout(Duration::from_secs(60))
            .expect("tagsight emulate printed no `listening on ADDR` line");
        let addr = line
            .parse()
            .unwrap_or_else(|e| panic!("bad address {line:?}: {e}"));
        let child = guard.0.take().expect("child");
        Self { child, addr }
    }

    /// The child's process ID.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The child process, to poll it (`try_wait`) for a bounded wait.
    pub fn child_mut(&mut self) -> &mut Child {
        &mut self.child
    }

    /// Waits for the child to exit on its own.
    pub fn wait(&mut self) -> std::process::ExitStatus {
        self.child.wait().expect("wait for emulator")
    }
}

impl Drop for Emulator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Kills a child that has not been handed on yet.
struct Guard(Option<Child>);

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Sends `signal` (e.g. "INT", "TERM") to process `pid`.
pub fn send_signal(pid: u32, signal: &str) {
    let st = Command::new("kill")
        .args([&format!("-{signal}"), &pid.to_string()])
        .status()
        .expect("run kill");
    assert!(st.success(), "kill -{signal} {pid} failed");
}

/// Runs `tagsight ARGS...` to completion.
pub fn tagsight(args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("run tagsight")
}

/// Stdout as JSON lines; panics (showing the output) on a line that is not JSON.
pub fn json_lines(out: &Output) -> Vec<Value> {
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| {
            serde_json::from_str(l).unwrap_or_else(|e| {
                panic!(
                    "not JSON ({e}): {l:?}\nstderr:\n{}",
                    String::from_utf8_lossy(&out.stderr)
                )
            })
        })
        .collect()
}

/// Panics with the command's stderr unless it succeeded.
pub fn assert_success(out: &Output, what: &str) {
    assert!(
        out.status.success(),
        "{what} failed with {}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
}

/// What one `tagsight inventory --pcap` run against a fresh emulator left behind.
pub struct CapturedRun {
    /// The JSON lines inventory printed.
    pub reads: Vec<Value>,
    /// The capture it wrote.
    pub pcap: std::path::PathBuf,
    /// The emulator's (server) port, for tshark's "decode as".
    pub port: u16,
}

/// Starts an emulator with 5 tags and runs `tagsight inventory --count N --format json
/// --pcap DIR/inventory.pcap` against it.
pub fn inventory_with_pcap(dir: &Path, count: u32) -> CapturedRun {
    let emu = Emulator::start(&["--tags", "5"]);
    let pcap = dir.join("inventory.pcap");
    let addr = emu.addr.to_string();
    let pcap_arg = pcap.to_str().expect("utf-8 temp path");
    let count = count.to_string();
    let out = tagsight(&[
        "inventory",
        "--reader",
        &addr,
        "--count",
        &count,
        "--format",
        "json",
        "--pcap",
        pcap_arg,
    ]);
    assert_success(&out, "tagsight inventory --pcap");
    CapturedRun {
        reads: json_lines(&out),
        pcap,
        port: emu.addr.port(),
    }
}

/// Whether tshark (the independent LLRP decoder) is installed; without it a test fails, unless
/// `TAGSIGHT_SKIP_TSHARK=1` says to skip (then this returns false).
pub fn tshark_available() -> bool {
    let found = std::process::Command::new("tshark")
        .arg("--version")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !found {
        assert!(
            std::env::var("TAGSIGHT_SKIP_TSHARK").as_deref() == Ok("1"),
            "tshark is not installed (Debian/Ubuntu: apt-get install tshark); it is the \
             independent decoder this test checks the pcap against. Set TAGSIGHT_SKIP_TSHARK=1 \
             to skip it."
        );
        eprintln!("tshark not installed and TAGSIGHT_SKIP_TSHARK=1: skipping");
    }
    found
}

/// The iceoryx2 services whose names start with `prefix` (the resources a daemon or publisher
/// left behind, or still holds).
pub fn services_named(prefix: &str) -> Vec<String> {
    use iceoryx2::prelude::*;
    let mut names = Vec::new();
    ipc::Service::list(Config::global_config(), |s| {
        let n = s.static_details.name().as_str().to_owned();
        if n.starts_with(prefix) {
            names.push(n);
        }
        CallbackProgression::Continue
    })
    .expect("list services");
    names
}
