//! LLRP over TLS through the binary, over loopback, with certificates made here (rcgen):
//! `tagsight emulate --tls-cert/--tls-key` serves it, `tagsight inventory --tls-pinned-cert`
//! gets reads with phase, the daemon (`tagsight run` with `[reader.tls]`) publishes them, and
//! every way it must fail does so with a message and the right exit status: another
//! certificate than the pinned one (1, naming both fingerprints), plaintext against a TLS port
//! and TLS against a plaintext one (1, saying so), a bad file (78, naming the option or key and
//! the file). Never a panic, never a plaintext fallback.

// Waits here are bounded by wall time (never asserted on).
#![allow(clippy::disallowed_methods)]

mod common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::{json_lines, send_signal, tagsight, Emulator, BIN};
use iceoryx2::prelude::*;
use serde_json::Value;
use tagsight::publish::payload::PayloadKind;
use tagsight::publish::{AnySubscriber, PublishSettings};

/// A reader's self-signed certificate and key, and another certificate, as files in `dir`.
struct Certs {
    cert: PathBuf,
    key: PathBuf,
    other: PathBuf,
}

fn certs(dir: &Path) -> Certs {
    let reader = rcgen::generate_simple_self_signed(vec!["speedwayr-10-00-00".into()]).unwrap();
    let other = rcgen::generate_simple_self_signed(vec!["speedwayr-10-00-00".into()]).unwrap();
    let c = Certs {
        cert: dir.join("reader.pem"),
        key: dir.join("reader.key"),
        other: dir.join("other.pem"),
    };
    std::fs::write(&c.cert, reader.cert.pem()).unwrap();
    std::fs::write(&c.key, reader.signing_key.serialize_pem()).unwrap();
    std::fs::write(&c.other, other.cert.pem()).unwrap();
    c
}

/// `openssl x509 -fingerprint -sha256`'s form of a PEM certificate file's fingerprint.
fn fingerprint(pem: &Path) -> String {
    let bytes = std::fs::read(pem).unwrap();
    let der = llrp::tls::certificates_from_pem_or_der(&bytes).unwrap();
    llrp::tls::sha256_fingerprint(der[0].as_ref())
}

fn tls_emulator(c: &Certs) -> Emulator {
    Emulator::start(&[
        "--tags",
        "3",
        "--tls-cert",
        c.cert.to_str().unwrap(),
        "--tls-key",
        c.key.to_str().unwrap(),
    ])
}

fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[track_caller]
fn assert_no_panic(out: &std::process::Output) {
    let e = stderr(out);
    assert!(!e.contains("panicked"), "{e}");
}

#[test]
fn inventory_over_tls_with_the_pinned_certificate_gets_reads_with_phase() {
    let tmp = tempfile::tempdir().unwrap();
    let c = certs(tmp.path());
    let emu = tls_emulator(&c);
    let out = tagsight(&[
        "inventory",
        "--reader",
        &emu.addr.to_string(),
        "--tls-pinned-cert",
        c.cert.to_str().unwrap(),
        "--count",
        "20",
        "--antennas",
        "1,2",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let reads = json_lines(&out);
    assert_eq!(reads.len(), 20);
    for r in &reads {
        let phase = r["phase_rad"].as_f64().expect("phase");
        assert!((0.0..std::f64::consts::TAU).contains(&phase), "{r}");
        assert!(
            r["rssi_dbm"].as_f64().is_some() && r["epc"].as_str().is_some(),
            "{r}"
        );
    }
}

#[test]
fn another_certificate_plaintext_to_tls_and_tls_to_plaintext_are_refused_saying_why() {
    let tmp = tempfile::tempdir().unwrap();
    let c = certs(tmp.path());
    let emu = tls_emulator(&c);
    let addr = emu.addr.to_string();

    let out = tagsight(&[
        "inventory",
        "--reader",
        &addr,
        "--tls-pinned-cert",
        c.other.to_str().unwrap(),
        "--count",
        "1",
    ]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert_no_panic(&out);
    assert!(out.stdout.is_empty(), "no read from a refused reader");
    let e = stderr(&out);
    assert!(
        e.contains(&addr) && e.contains("is not the pinned one"),
        "{e}"
    );
    assert!(
        e.contains(&fingerprint(&c.cert)) && e.contains(&fingerprint(&c.other)),
        "both fingerprints named: {e}"
    );

    // Plaintext to the TLS port: the reader says nothing, and the client says why.
    let out = tagsight(&["inventory", "--reader", &addr, "--count", "1"]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert_no_panic(&out);
    assert!(stderr(&out).contains("over TLS"), "{}", stderr(&out));

    // TLS to a plaintext port.
    let plain = Emulator::start(&["--tags", "3"]);
    let out = tagsight(&[
        "inventory",
        "--reader",
        &plain.addr.to_string(),
        "--tls-pinned-cert",
        c.cert.to_str().unwrap(),
        "--count",
        "1",
    ]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert_no_panic(&out);
    let e = stderr(&out);
    assert!(
        e.contains("plaintext LLRP port") || e.contains("does not speak TLS"),
        "{e}"
    );
}

#[test]
fn bad_tls_files_exit_78_naming_the_option_or_key_and_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let c = certs(tmp.path());
    let missing = tmp.path().join("missing.pem");

    let out = tagsight(&[
        "inventory",
        "--reader",
        "127.0.0.1",
        "--tls-pinned-cert",
        missing.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(78), "{}", stderr(&out));
    let e = stderr(&out);
    assert!(
        e.contains("--tls-pinned-cert") && e.contains("missing.pem"),
        "{e}"
    );

    // The emulator's key is not its certificate's.
    let out = tagsight(&[
        "emulate",
        "--tls-cert",
        c.other.to_str().unwrap(),
        "--tls-key",
        c.key.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(78), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("not the certificate's"),
        "{}",
        stderr(&out)
    );

    // check-config refuses what run would, and accepts what run takes.
    let cfg = |tls: &str| {
        let p = tmp.path().join("tagsight.toml");
        std::fs::write(
            &p,
            format!(
                "[reader]\naddress = \"192.0.2.10\"\nantennas = [1]\n[reader.tls]\n{tls}\n[[tasks]]\nkind = \"reads\"\n"
            ),
        )
        .unwrap();
        p
    };
    let bad = cfg("enabled = true\npinned_certificate_file = \"reader.key\"");
    for cmd in ["check-config", "run"] {
        let out = match cmd {
            "run" => tagsight(&["run", "--config", bad.to_str().unwrap()]),
            _ => tagsight(&[cmd, bad.to_str().unwrap()]),
        };
        assert_eq!(out.status.code(), Some(78), "{cmd}: {}", stderr(&out));
        let e = stderr(&out);
        assert!(
            e.contains("reader.tls.pinned_certificate_file") && e.contains("reader.key"),
            "{cmd}: {e}"
        );
    }
    let good = cfg("enabled = true\npinned_certificate_file = \"reader.pem\"");
    let out = tagsight(&["check-config", good.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let summary = String::from_utf8_lossy(&out.stdout);
    assert!(summary.contains("192.0.2.10:5085"), "{summary}");
    assert!(summary.contains(&fingerprint(&c.cert)), "{summary}");
}

/// `tagsight run --config CFG`, its stderr collected.
struct Daemon {
    child: Child,
    log: Arc<Mutex<String>>,
}

impl Daemon {
    fn start(cfg: &Path) -> Self {
        let mut child = Command::new(BIN)
            .args(["run", "--config"])
            .arg(cfg)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let log = Arc::new(Mutex::new(String::new()));
        let sink = Arc::clone(&log);
        let stderr = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                let mut l = sink.lock().unwrap();
                l.push_str(&line);
                l.push('\n');
            }
        });
        Self { child, log }
    }

    fn log(&self) -> String {
        self.log.lock().unwrap().clone()
    }

    fn stop(mut self) {
        send_signal(self.child.id(), "TERM");
        let start = Instant::now();
        while self.child.try_wait().unwrap().is_none() {
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "no exit after SIGTERM"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn daemon_config(dir: &Path, name: &str, addr: &str, prefix: &str, pinned: &Path) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(
        &p,
        format!(
            "[reader]\naddress = \"{addr}\"\nantennas = [1, 2]\nexpected_region = \"china\"\nbackoff_initial_ms = 100\nbackoff_max_ms = 300\n\
             [reader.tls]\nenabled = true\npinned_certificate_file = \"{}\"\n\
             [publish]\nprefix = \"{prefix}\"\n[[tasks]]\nkind = \"reads\"\n",
            pinned.display()
        ),
    )
    .unwrap();
    p
}

/// The first status for which `pred` holds within `limit`.
fn status_where(
    sub: &AnySubscriber,
    limit: Duration,
    pred: impl Fn(&Value) -> bool,
) -> Option<Value> {
    let start = Instant::now();
    while start.elapsed() < limit {
        match sub.receive().expect("receive status") {
            Some(r) if pred(&r.json) => return Some(r.json),
            Some(_) => {}
            None => std::thread::sleep(Duration::from_millis(20)),
        }
    }
    None
}

#[test]
fn the_daemon_publishes_reads_over_tls_and_keeps_off_a_reader_with_another_certificate() {
    let tmp = tempfile::tempdir().unwrap();
    let c = certs(tmp.path());
    let emu = tls_emulator(&c);
    let addr = emu.addr.to_string();
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap();
    let settings = |prefix: &str| PublishSettings {
        prefix: prefix.to_owned(),
        ..PublishSettings::default()
    };

    let good = format!("tagsight-tls-{}-good/", std::process::id());
    let reads = AnySubscriber::open_or_create(&node, &settings(&good), PayloadKind::Read).unwrap();
    let d = Daemon::start(&daemon_config(
        tmp.path(),
        "good.toml",
        &addr,
        &good,
        &c.cert,
    ));
    let start = Instant::now();
    let mut got = Vec::new();
    while got.len() < 10 && start.elapsed() < Duration::from_secs(30) {
        match reads.receive().unwrap() {
            Some(r) => got.push(r.json),
            None => std::thread::sleep(Duration::from_millis(5)),
        }
    }
    assert!(
        got.len() >= 10,
        "reads over TLS reach a subscriber; log:\n{}",
        d.log()
    );
    assert!(
        got.iter().all(|r| r["phase_rad"].as_f64().is_some()),
        "{got:?}"
    );
    assert!(d.log().contains("LLRP over TLS"), "{}", d.log());
    d.stop();

    // Pinned to another certificate: never connected, and the log says why. (The emulator
    // takes one client at a time, so this runs after the first daemon left.)
    let bad = format!("tagsight-tls-{}-bad/", std::process::id());
    let status =
        AnySubscriber::open_or_create(&node, &settings(&bad), PayloadKind::Status).unwrap();
    let d = Daemon::start(&daemon_config(
        tmp.path(),
        "bad.toml",
        &addr,
        &bad,
        &c.other,
    ));
    let down = status_where(&status, Duration::from_secs(20), |s| {
        s["reader_connected"] == false
    });
    assert!(
        down.is_some(),
        "a status saying the reader is down; log:\n{}",
        d.log()
    );
    let start = Instant::now();
    while !d.log().contains("is not the pinned one") && start.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(d.log().contains("is not the pinned one"), "{}", d.log());
    assert!(
        status_where(&status, Duration::from_secs(2), |s| s["reader_connected"]
            == true)
        .is_none(),
        "never connected"
    );
    d.stop();
}
