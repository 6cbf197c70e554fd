//! `tagsight emulate` as a process under load and abuse (issue 11): 10,000 tags, clients that
//! stop reading, a second client while one is connected, the fault-injection switches, and
//! sllurp's own client. Loopback only; every wait is bounded.

// Processes measured from outside: wall-clock time is what matters here.
#![allow(clippy::disallowed_methods)]

mod common;

use std::collections::BTreeSet;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::*;
use llrp::client::{ClientError, Connection};
use llrp::message::{msg_type, MessageBody};
use llrp::params::config::{KeepaliveSpec, ReaderConfig};
use serde_json::Value;

/// A child process killed (and reaped) on drop, stopped or not.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `tagsight inventory` running in the background: its stdout lines counted and its stderr
/// kept by threads, so that it never blocks on a pipe (unless stopped with SIGSTOP).
struct Background {
    proc: Proc,
    lines: Arc<AtomicU64>,
    stderr: Arc<Mutex<String>>,
}

fn background_inventory(addr: &str, args: &[&str]) -> Background {
    let mut child = Command::new(BIN)
        .args(["inventory", "--reader", addr])
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn tagsight inventory");
    let stdout = child.stdout.take().expect("stdout");
    let stderr = child.stderr.take().expect("stderr");
    let lines = Arc::new(AtomicU64::new(0));
    let n = lines.clone();
    std::thread::spawn(move || {
        for l in BufReader::new(stdout).lines() {
            if l.is_err() {
                break;
            }
            n.fetch_add(1, Ordering::Relaxed);
        }
    });
    let text = Arc::new(Mutex::new(String::new()));
    let t = text.clone();
    std::thread::spawn(move || {
        for l in BufReader::new(stderr).lines() {
            let Ok(l) = l else { break };
            let mut t = t.lock().unwrap();
            t.push_str(&l);
            t.push('\n');
        }
    });
    Background {
        proc: Proc(child),
        lines,
        stderr: text,
    }
}

/// Polls `cond` every 20 ms for at most `limit`; panics naming `what` when it never holds.
fn wait_until(what: &str, limit: Duration, mut cond: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !cond() {
        assert!(t0.elapsed() < limit, "{what}: not within {limit:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Waits at most `limit` for `child` to exit.
fn exit_within(child: &mut Child, limit: Duration) -> Option<ExitStatus> {
    let t0 = Instant::now();
    loop {
        if let Some(s) = child.try_wait().expect("try_wait") {
            return Some(s);
        }
        if t0.elapsed() >= limit {
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Sends SIGTERM to the emulator and returns how long it took to exit (at most `limit`).
fn sigterm_latency(emu: &mut Emulator, limit: Duration) -> (Duration, ExitStatus) {
    let t0 = Instant::now();
    send_signal(emu.pid(), "TERM");
    let status = exit_within(emu.child_mut(), limit)
        .unwrap_or_else(|| panic!("the emulator did not exit within {limit:?} of SIGTERM"));
    (t0.elapsed(), status)
}

// 1. 10,000 tags: the paced rate is one read per µs (`slot_us`), which used to livelock the
//    emulator (a quadratic drain of the report backlog in a loop that never awaited).

#[test]
fn ten_thousand_tags_are_served_and_stop_rospec_is_answered() {
    let emu = Emulator::start(&["--tags", "10000", "--antennas", "2"]);
    let addr = emu.addr.to_string();
    let t0 = Instant::now();
    let out = tagsight(&[
        "inventory",
        "--reader",
        &addr,
        "--duration",
        "3",
        "--antennas",
        "1,2",
    ]);
    let took = t0.elapsed();
    // Exit 0 means the clean stop worked: STOP_ROSPEC, DELETE_ROSPEC and CLOSE_CONNECTION
    // were each answered within the client's 5 s.
    assert_success(&out, "tagsight inventory of 10,000 tags");
    assert!(took < Duration::from_secs(20), "inventory took {took:?}");
    let reads = json_lines(&out);
    let epcs: BTreeSet<&str> = reads.iter().filter_map(|r| r["epc"].as_str()).collect();
    eprintln!(
        "10,000 tags: {} reads in {took:?} ({} distinct EPCs)",
        reads.len(),
        epcs.len()
    );
    // A tick of 10 ms reads every tag once; reads are only ever dropped a whole tick at a time.
    assert_eq!(epcs.len(), 10_000, "distinct EPCs");
    assert!(
        epcs.contains(emulated_epc(1).as_str()) && epcs.contains(emulated_epc(10_000).as_str())
    );
    let antennas: BTreeSet<u64> = reads.iter().filter_map(|r| r["antenna"].as_u64()).collect();
    assert!(antennas.is_subset(&[1, 2].into()), "{antennas:?}");
}

#[test]
fn sigterm_ends_an_emulator_streaming_ten_thousand_tags_promptly() {
    let mut emu = Emulator::start(&["--tags", "10000", "--antennas", "2"]);
    let addr = emu.addr.to_string();
    let client = background_inventory(&addr, &["--antennas", "1,2"]);
    wait_until("10,000 reads", Duration::from_secs(30), || {
        client.lines.load(Ordering::Relaxed) >= 10_000
    });
    let (took, status) = sigterm_latency(&mut emu, Duration::from_secs(5));
    eprintln!("SIGTERM to exit, a client streaming 10,000 tags: {took:?}");
    assert!(status.success(), "emulator exited with {status}");
}

// 2. Clients that stop reading.

#[test]
fn sigterm_does_not_wait_for_a_client_that_never_reads() {
    let mut emu = Emulator::start(&["--tags", "10000", "--antennas", "2"]);
    let addr = emu.addr.to_string();
    let client = background_inventory(&addr, &["--antennas", "1,2"]);
    wait_until("1,000 reads", Duration::from_secs(30), || {
        client.lines.load(Ordering::Relaxed) >= 1_000
    });
    // The client stops reading its socket; the socket buffers fill within a second.
    send_signal(client.proc.0.id(), "STOP");
    std::thread::sleep(Duration::from_millis(1500));
    let (took, status) = sigterm_latency(&mut emu, Duration::from_secs(5));
    eprintln!("SIGTERM to exit, a client that stopped reading: {took:?}");
    assert!(status.success(), "emulator exited with {status}");
}

#[test]
fn a_client_that_stopped_reading_loses_the_reader_to_the_next_one() {
    let emu = Emulator::start(&["--tags", "10000", "--antennas", "2"]);
    let addr = emu.addr.to_string();
    let stuck = background_inventory(&addr, &["--antennas", "1,2"]);
    wait_until("1,000 reads", Duration::from_secs(30), || {
        stuck.lines.load(Ordering::Relaxed) >= 1_000
    });
    send_signal(stuck.proc.0.id(), "STOP");
    // Longer than the emulator's takeover threshold (1 s) beyond the time its socket buffers
    // take to fill.
    std::thread::sleep(Duration::from_secs(3));
    let t0 = Instant::now();
    let out = tagsight(&["inventory", "--reader", &addr, "--count", "5"]);
    assert_success(&out, "inventory while another client is stuck");
    assert_eq!(json_lines(&out).len(), 5);
    assert!(t0.elapsed() < Duration::from_secs(10), "{:?}", t0.elapsed());
    drop(stuck);
}

#[test]
fn the_connected_client_is_told_of_a_second_connection_which_is_refused() {
    let emu = Emulator::start(&["--tags", "3"]);
    let addr = emu.addr.to_string();
    let dir = tempfile::tempdir().unwrap();
    let pcap = dir.path().join("first.pcap");
    let pcap_arg = pcap.to_str().unwrap();
    let mut first = background_inventory(&addr, &["--pcap", pcap_arg]);
    wait_until("3 reads", Duration::from_secs(30), || {
        first.lines.load(Ordering::Relaxed) >= 3
    });
    let second = tagsight(&["inventory", "--reader", &addr, "--count", "1"]);
    assert_eq!(second.status.code(), Some(1));
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(err.contains("ConnectionAttemptEvent status 2"), "{err}");
    send_signal(first.proc.0.id(), "INT");
    let status = exit_within(&mut first.proc.0, Duration::from_secs(10)).expect("first exits");
    assert!(
        status.success(),
        "first inventory: {status}\n{}",
        first.stderr.lock().unwrap()
    );
    // LLRP 1.0.1 section 18.1: the established connection hears of the attempt.
    let decoded = tagsight(&["decode", pcap_arg]);
    assert_success(&decoded, "tagsight decode");
    let statuses: Vec<u64> = json_lines(&decoded)
        .iter()
        .filter(|m| m["direction"] == "from_reader" && m["type"] == "READER_EVENT_NOTIFICATION")
        .filter_map(|m| m["body"]["connection_attempt"]["status"].as_u64())
        .collect();
    assert_eq!(
        statuses,
        [0, 4],
        "ConnectionAttemptEvents the first client got"
    );
}

// 4. The fault-injection switches.

#[test]
fn the_fault_switches_are_in_the_help() {
    let out = tagsight(&["emulate", "--help"]);
    assert_success(&out, "tagsight emulate --help");
    let help = String::from_utf8_lossy(&out.stdout);
    for s in [
        "Fault injection",
        "--drop-connection-after <SECS>",
        "--stop-keepalives-after <SECS>",
        "--malformed-report-after <SECS>",
        "--error-message-after <SECS>",
        "--response-delay-ms <MS>",
    ] {
        assert!(help.contains(s), "no {s:?} in:\n{help}");
    }
    let bad = tagsight(&["emulate", "--drop-connection-after", "-1"]);
    assert_eq!(
        bad.status.code(),
        Some(2),
        "a negative delay is a usage error"
    );
}

#[test]
fn drop_connection_after_cuts_the_client_off() {
    let emu = Emulator::start(&["--tags", "5", "--drop-connection-after", "0.5"]);
    let t0 = Instant::now();
    let out = tagsight(&[
        "inventory",
        "--reader",
        &emu.addr.to_string(),
        "--duration",
        "10",
    ]);
    assert_eq!(out.status.code(), Some(1), "inventory of a dropped link");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("connection closed by the reader"), "{err}");
    assert!(!out.stdout.is_empty(), "no reads before the drop");
    assert!(t0.elapsed() < Duration::from_secs(5), "{:?}", t0.elapsed());
}

#[test]
fn malformed_report_after_sends_one_undecodable_report() {
    let emu = Emulator::start(&["--tags", "5", "--malformed-report-after", "0.3"]);
    let out = tagsight(&[
        "inventory",
        "--reader",
        &emu.addr.to_string(),
        "--duration",
        "1.5",
    ]);
    assert_success(&out, "inventory with a malformed report");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("decode_errors=1"), "{err}");
    assert!(
        err.contains("skipping undecodable RO_ACCESS_REPORT"),
        "{err}"
    );
}

#[test]
fn error_message_after_sends_one_error_message() {
    let emu = Emulator::start(&["--tags", "5", "--error-message-after", "0.3"]);
    let out = tagsight(&[
        "inventory",
        "--reader",
        &emu.addr.to_string(),
        "--duration",
        "1.5",
    ]);
    assert_success(&out, "inventory with an ERROR_MESSAGE");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.matches("reader sent ERROR_MESSAGE").count(), 1, "{err}");
    assert!(err.contains("emulated device fault"), "{err}");
}

/// Connects a bare LLRP connection to `addr` (responses awaited for `response_timeout`) and
/// waits for its ConnectionAttemptEvent, which must say success.
async fn bare_connection(addr: &str, response_timeout: Duration) -> Connection {
    try_bare_connection(addr, response_timeout)
        .await
        .expect("connection refused")
}

/// A connection once the reader takes it: a client that has just closed may still be the
/// reader's for a moment (LLRP 18.1 refuses a second client meanwhile), so a refusal is
/// retried for up to 5 s.
async fn bare_connection_when_free(addr: &str, response_timeout: Duration) -> Connection {
    for _ in 0..50 {
        if let Some(c) = try_bare_connection(addr, response_timeout).await {
            return c;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("the reader refused every connection for 5 s");
}

/// A connection, or `None` when the reader's connection event refuses it.
async fn try_bare_connection(addr: &str, response_timeout: Duration) -> Option<Connection> {
    let mut c = Connection::connect(
        addr,
        Duration::from_secs(5),
        response_timeout,
        llrp::framer::DEFAULT_MAX_MESSAGE_LEN,
        None,
        None,
    )
    .await
    .expect("connect");
    let f = tokio::time::timeout(Duration::from_secs(5), c.next_frame())
        .await
        .expect("connection event in time")
        .expect("connection event");
    assert_eq!(f.header.ty, msg_type::READER_EVENT_NOTIFICATION);
    let MessageBody::ReaderEventNotification(d) = f.decode().expect("decodes").body else {
        panic!("not an event notification");
    };
    let status = d.connection_attempt.map(|e| e.status);
    assert!(status.is_some(), "no connection attempt event");
    (status == Some(0)).then_some(c)
}

#[test]
fn stop_keepalives_after_silences_the_keepalives() {
    let emu = Emulator::start(&["--tags", "1", "--stop-keepalives-after", "0.5"]);
    let addr = emu.addr.to_string();
    let rt = tokio::runtime::Runtime::new().unwrap();
    let keepalives_at = rt.block_on(async {
        let t0 = tokio::time::Instant::now();
        let mut c = bare_connection(&addr, Duration::from_secs(5)).await;
        c.request(MessageBody::SetReaderConfig {
            reset_to_factory_default: false,
            config: ReaderConfig {
                keepalive_spec: Some(KeepaliveSpec {
                    keepalive_trigger_type: 1,
                    time_interval: 100,
                }),
                ..Default::default()
            },
        })
        .await
        .expect("SET_READER_CONFIG");
        // No ROSpec: keepalives are all the reader sends. Listen for 1.5 s.
        let mut at = Vec::new();
        let end = t0 + Duration::from_millis(1500);
        while let Ok(f) = tokio::time::timeout_at(end, c.next_frame()).await {
            if f.expect("frame").header.ty == msg_type::KEEPALIVE {
                at.push(t0.elapsed());
            }
        }
        at
    });
    // Every 100 ms until 0.5 s after connecting, then none.
    assert!(
        (3..=5).contains(&keepalives_at.len()),
        "keepalives at {keepalives_at:?}"
    );
    assert!(
        keepalives_at
            .iter()
            .all(|t| *t < Duration::from_millis(650)),
        "keepalives at {keepalives_at:?}"
    );
}

#[test]
fn response_delay_ms_delays_every_response() {
    let emu = Emulator::start(&["--tags", "1", "--response-delay-ms", "400"]);
    let addr = emu.addr.to_string();
    let rt = tokio::runtime::Runtime::new().unwrap();
    let (took, late) = rt.block_on(async {
        let mut c = bare_connection(&addr, Duration::from_secs(5)).await;
        let t0 = tokio::time::Instant::now();
        c.request(MessageBody::GetReaderCapabilities {
            requested_data: 0,
            custom: Vec::new(),
        })
        .await
        .expect("capabilities");
        let took = t0.elapsed();
        // The reader is free for the next client once this one has gone. A client with a
        // shorter response timeout than the delay times out, naming the request.
        c.close().await;
        let mut impatient = bare_connection_when_free(&addr, Duration::from_millis(100)).await;
        let late = impatient.request(MessageBody::GetReaderConfig {
            antenna_id: 0,
            requested_data: 0,
            gpi_port: 0,
            gpo_port: 0,
            custom: Vec::new(),
        });
        (took, late.await.err())
    });
    assert!(
        took >= Duration::from_millis(400) && took < Duration::from_secs(3),
        "GET_READER_CAPABILITIES answered after {took:?}"
    );
    assert!(
        matches!(
            late,
            Some(ClientError::Timeout {
                request: "GET_READER_CONFIG",
                ..
            })
        ),
        "{late:?}"
    );
}

// 3. AccessSpecs: held as a reader holds them (no access operations are emulated).

/// An AccessSpec as sllurp 3.0.5 sends one for a C1G2Read (its own bytes, see
/// llrp/src/params/access.rs), with the given ID and state.
fn access_spec(id: u32, active: bool) -> llrp::params::access::AccessSpec {
    let bytes: Vec<u8> = (0..SLLURP_ACCESS_SPEC.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&SLLURP_ACCESS_SPEC[i..i + 2], 16).unwrap())
        .collect();
    let mut s: llrp::params::access::AccessSpec = llrp::wire::decode_param(&bytes).unwrap();
    s.access_spec_id = id;
    s.current_state = active;
    s
}

const SLLURP_ACCESS_SPEC: &str = "00cf003e00000001000001000000000000d0000701000100d100220152000f\
    0153000b200000000000000155000f000100000000800000000200ef000501";

#[test]
fn access_specs_are_added_enabled_listed_disabled_and_deleted() {
    use MessageBody as B;
    let emu = Emulator::start(&["--tags", "1"]);
    let addr = emu.addr.to_string();
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let mut c = bare_connection(&addr, Duration::from_secs(5)).await;
        let listed = |m: llrp::Message| match m.body {
            B::GetAccessSpecsResponse { access_specs, .. } => access_specs
                .iter()
                .map(|s| (s.access_spec_id, s.current_state))
                .collect::<Vec<_>>(),
            other => panic!("{other:?}"),
        };
        // sllurp's connect: delete all, of none.
        c.request(B::DeleteAccessSpec { access_spec_id: 0 })
            .await
            .expect("DELETE_ACCESSSPEC 0 with none");
        for id in [7, 3] {
            c.request(B::AddAccessSpec(access_spec(id, false)))
                .await
                .expect("ADD_ACCESSSPEC");
        }
        let rejected = |r: Result<llrp::Message, ClientError>| match r {
            Err(ClientError::Rejected { status, .. }) => status.error_description,
            other => panic!("expected a rejection, got {other:?}"),
        };
        let dup = rejected(c.request(B::AddAccessSpec(access_spec(7, false))).await);
        assert!(dup.contains("AccessSpec 7 exists"), "{dup}");
        let active = rejected(c.request(B::AddAccessSpec(access_spec(9, true))).await);
        assert!(active.contains("must be added disabled"), "{active}");
        let zero = rejected(c.request(B::AddAccessSpec(access_spec(0, false))).await);
        assert!(zero.contains("AccessSpecID 0"), "{zero}");
        c.request(B::EnableAccessSpec { access_spec_id: 3 })
            .await
            .expect("ENABLE_ACCESSSPEC");
        // In the order they were added (LLRP 1.0.1 section 11.1.10).
        let got = listed(c.request(B::GetAccessSpecs).await.expect("GET"));
        assert_eq!(got, [(7, false), (3, true)]);
        c.request(B::DisableAccessSpec { access_spec_id: 0 })
            .await
            .expect("DISABLE_ACCESSSPEC all");
        let gone = rejected(c.request(B::DeleteAccessSpec { access_spec_id: 5 }).await);
        assert!(gone.contains("no AccessSpec 5"), "{gone}");
        c.request(B::DeleteAccessSpec { access_spec_id: 7 })
            .await
            .expect("DELETE_ACCESSSPEC 7");
        let got = listed(c.request(B::GetAccessSpecs).await.expect("GET"));
        assert_eq!(got, [(3, false)]);
        c.request(B::DeleteAccessSpec { access_spec_id: 0 })
            .await
            .expect("DELETE_ACCESSSPEC all");
        assert!(listed(c.request(B::GetAccessSpecs).await.expect("GET")).is_empty());
    });
}

// sllurp 3.0.5's own client, default settings (Impinj phase, RSSI and Doppler asked for).

#[test]
fn sllurps_own_client_gets_reads_with_phase_and_disconnects_cleanly() {
    match Command::new("python3")
        .args(["-c", "import sllurp"])
        .output()
    {
        Ok(o) if o.status.success() => {}
        Ok(o) => {
            let err = String::from_utf8_lossy(&o.stderr);
            eprintln!(
                "SKIPPED: python3 cannot import sllurp ({}); `make deps` installs sllurp==3.0.5",
                err.trim().lines().last().unwrap_or("no reason given")
            );
            return;
        }
        Err(e) => {
            eprintln!("SKIPPED: no python3 ({e}); `make deps` installs sllurp==3.0.5");
            return;
        }
    }
    let emu = Emulator::start(&["--tags", "5"]);
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/sllurp_client.py");
    let mut child = Command::new("python3")
        .arg(script)
        .arg(emu.addr.ip().to_string())
        .arg(emu.addr.port().to_string())
        .args(["--seconds", "1.5"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run python3");
    let status = exit_within(&mut child, Duration::from_secs(60));
    let mut child = Proc(child);
    let status = status.expect("the sllurp client finished within 60 s");
    let mut stdout = String::new();
    let mut stderr = String::new();
    use std::io::Read;
    child
        .0
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut stdout)
        .unwrap();
    child
        .0
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    assert!(status.success(), "sllurp client: {status}\n{stderr}");
    let r: Value = serde_json::from_str(stdout.trim())
        .unwrap_or_else(|e| panic!("not JSON ({e}): {stdout:?}\n{stderr}"));
    eprintln!("sllurp: {r}");
    let n = |k: &str| r[k].as_u64().unwrap_or_else(|| panic!("{k} in {r}"));
    assert!(n("reads") >= 20, "{r}");
    assert_eq!(n("reads_with_phase"), n("reads"), "{r}");
    assert_eq!(n("reads_with_rssi"), n("reads"), "{r}");
    assert_eq!(n("reads_with_doppler"), n("reads"), "{r}");
    let expected: BTreeSet<String> = (1..=5).map(emulated_epc).collect();
    let epcs: BTreeSet<String> = r["epcs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e.as_str().unwrap().to_owned())
        .collect();
    assert_eq!(epcs, expected, "{r}");
    // Default settings: reset_on_connect, so DELETE_ACCESSSPEC and DELETE_ROSPEC while
    // connecting, then inventory; sllurp's disconnect (DELETE_ACCESSSPEC, DELETE_ROSPEC)
    // completes.
    let states: Vec<&str> = r["states"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap())
        .collect();
    let inventorying = states
        .iter()
        .position(|s| *s == "STATE_INVENTORYING")
        .unwrap_or_else(|| panic!("never inventorying: {states:?}"));
    assert!(
        states[..inventorying].contains(&"STATE_SENT_DELETE_ACCESSSPEC"),
        "{states:?}"
    );
    assert_eq!(states.last(), Some(&"STATE_DISCONNECTED"), "{states:?}");
    assert_eq!(r["disconnected"], true, "{r}");
    assert_eq!(
        r["errors"],
        serde_json::json!([]),
        "sllurp logged errors: {r}"
    );
}
