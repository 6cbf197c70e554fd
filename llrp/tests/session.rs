//! The client against the R420 emulator over loopback TCP: a full session, keepalives and the
//! watchdog, reconnection after the link drops, a rejected ROSpec, a refused second client,
//! and the faults a client must survive.

use std::sync::atomic::Ordering;
use std::time::Duration;

use llrp::client::{
    build_rospec, run, ClientConfig, ClientError, ClientEvent, Connection, InventorySettings,
    Session,
};
use llrp::emulator::field::phase_raw;
use llrp::emulator::{self, EmulatorConfig, EmulatorHandle, Region, SimpleField};
use llrp::message::MessageBody;
use llrp::params::status::status_code;
use tokio::sync::{mpsc, watch};

const SEED: u64 = 42;
const TAGS: usize = 5;
const SLOT_US: u64 = 2_000;

async fn emulator(region: Region, tags: usize) -> EmulatorHandle {
    let cfg = EmulatorConfig {
        region,
        ..EmulatorConfig::default()
    };
    emulator::spawn(
        "127.0.0.1:0",
        cfg,
        Box::new(SimpleField::new(tags, SEED, SLOT_US)),
    )
    .await
    .expect("bind loopback")
}

fn client(emu: &EmulatorHandle) -> ClientConfig {
    let mut c = ClientConfig::new(emu.addr.to_string());
    c.keepalive_interval = Duration::from_millis(100);
    c.response_timeout = Duration::from_secs(2);
    c.backoff_initial = Duration::from_millis(50);
    c.backoff_max = Duration::from_millis(200);
    c.inventory = InventorySettings {
        antennas: vec![1, 2],
        ..InventorySettings::default()
    };
    c
}

async fn collect(s: &mut Session, n: usize) -> Vec<llrp::TagRead> {
    let mut reads = Vec::new();
    while reads.len() < n {
        tokio::time::timeout(Duration::from_secs(5), s.next_reads(&mut reads))
            .await
            .expect("reads within 5 s")
            .expect("session alive");
    }
    reads
}

#[tokio::test]
async fn full_session_reports_what_the_field_holds() {
    let emu = emulator(Region::China, TAGS).await;
    let mut s = Session::start(&client(&emu), None).await.unwrap();
    let caps = &s.info().capabilities;
    assert_eq!(caps.general.as_ref().unwrap().model_name, 2_001_002);
    assert_eq!(s.info().hop_table_khz.len(), 16);
    let reads = collect(&mut s, 60).await;
    // Ground truth from an independent copy of the same deterministic field.
    let truth = SimpleField::new(TAGS, SEED, SLOT_US);
    for r in &reads {
        let tag = usize::from(r.epc.as_bytes()[11]) - 1;
        assert!(tag < TAGS, "unknown EPC {}", r.epc);
        let antenna = r.antenna.unwrap();
        assert!([1, 2].contains(&antenna));
        let ch = r.channel_index.unwrap();
        // China band: 920.625 MHz + 250 kHz per channel (R420 notes).
        let f = 920_625_000 + 250_000 * u32::from(ch - 1);
        assert_eq!(r.frequency_hz, Some(f));
        let expected = phase_raw(f64::from(f), truth.distance(tag, antenna).unwrap());
        let raw = r.phase_rad.unwrap() * 4096.0 / std::f64::consts::TAU;
        assert!(
            (raw - f64::from(expected)).abs() < 1e-9,
            "phase {raw} vs {expected}"
        );
        assert!(r.rssi_dbm.unwrap() < 0.0);
        assert_eq!(r.doppler_hz, Some(0.0));
        assert!(r.first_seen_utc_us.unwrap() > 1_600_000_000_000_000);
    }
    s.stop().await.unwrap();
    emu.shutdown().await;
}

#[tokio::test]
async fn keepalives_are_acknowledged() {
    let emu = emulator(Region::Fcc, 1).await;
    let mut s = Session::start(&client(&emu), None).await.unwrap();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(3);
    while emu.stats.keepalive_acks.load(Ordering::SeqCst) < 3 {
        assert!(
            tokio::time::Instant::now() < deadline,
            "fewer than 3 keepalives acknowledged"
        );
        let mut reads = Vec::new();
        let _ = tokio::time::timeout(Duration::from_millis(50), s.next_reads(&mut reads)).await;
    }
    s.stop().await.unwrap();
    emu.shutdown().await;
}

#[tokio::test]
async fn watchdog_declares_the_link_dead_when_the_reader_goes_silent() {
    let emu = emulator(Region::China, 0).await; // no tags: only keepalives keep the link alive
    let mut s = Session::start(&client(&emu), None).await.unwrap();
    emu.faults.stop_keepalives(true);
    let mut reads = Vec::new();
    let r = tokio::time::timeout(Duration::from_secs(5), s.next_reads(&mut reads)).await;
    match r {
        Ok(Err(ClientError::LinkDead(d))) => assert_eq!(d, Duration::from_millis(300)),
        other => panic!("expected LinkDead, got {other:?}"),
    }
    emu.shutdown().await;
}

#[tokio::test]
async fn client_reconnects_and_reconfigures_after_the_link_drops() {
    let emu = emulator(Region::China, TAGS).await;
    let (tx, mut rx) = mpsc::channel(64);
    let (stop_tx, stop_rx) = watch::channel(false);
    let task = tokio::spawn(run(client(&emu), tx, stop_rx, || None));
    let mut connected = 0;
    let mut disconnected = 0;
    let mut reads_after_reconnect = 0;
    while reads_after_reconnect < 20 {
        let ev = tokio::time::timeout(Duration::from_secs(10), rx.recv())
            .await
            .expect("event within 10 s")
            .expect("client running");
        match ev {
            ClientEvent::Connected(_) => connected += 1,
            ClientEvent::Reads(r) if connected == 1 && disconnected == 0 && !r.is_empty() => {
                emu.faults.drop_connection();
            }
            ClientEvent::Reads(r) if connected == 2 => reads_after_reconnect += r.len(),
            ClientEvent::Disconnected { .. } => disconnected += 1,
            _ => {}
        }
    }
    assert_eq!((connected, disconnected), (2, 1));
    assert_eq!(emu.stats.sessions.load(Ordering::SeqCst), 2);
    stop_tx.send(true).unwrap();
    task.await.unwrap();
    emu.shutdown().await;
}

#[tokio::test]
async fn a_rejected_rospec_names_the_offending_parameter_and_field() {
    let emu = emulator(Region::China, TAGS).await;
    // Client-side check first: an unknown mode never reaches the reader.
    let mut cfg = client(&emu);
    cfg.inventory.mode_identifier = 7;
    let e = Session::start(&cfg, None)
        .await
        .err()
        .expect("mode 7 refused");
    assert!(matches!(e, ClientError::Settings(_)), "{e}");
    assert!(
        e.to_string().contains("1000"),
        "lists the modes the reader has: {e}"
    );

    // Reader-side: send a ROSpec with a bad ModeIndex directly. The session above connected
    // (for the capabilities) and left; on a loaded machine the reader may not have seen it go
    // yet and refuses a second client (LLRP 1.0.1 section 18.1), so connect until accepted.
    let mut conn = connection_when_free(&emu.addr.to_string()).await;
    let caps = llrp::emulator::r420_capabilities(Region::China, 4);
    let mut spec = build_rospec(&InventorySettings::default(), &caps).unwrap();
    if let llrp::params::rospec::SpecParameter::AiSpec(ai) = &mut spec.spec[0] {
        let cmd = &mut ai.inventory_parameter_specs[0].antenna_configurations[0]
            .c1g2_inventory_commands[0];
        cmd.rf_control.as_mut().unwrap().mode_index = 7;
    }
    let e = conn
        .request(MessageBody::AddRoSpec(spec))
        .await
        .expect_err("rejected");
    let ClientError::Rejected { request, status } = &e else {
        panic!("{e}")
    };
    assert_eq!(*request, "ADD_ROSPEC");
    assert_eq!(status.status_code, status_code::M_PARAMETER_ERROR);
    // ROSpec > AISpec > InventoryParameterSpec > AntennaConfiguration > C1G2InventoryCommand
    // > C1G2RFControl, field 0 (ModeIndex), A_Invalid.
    let mut path = Vec::new();
    let mut p = status.parameter_error.as_ref();
    let mut last = None;
    while let Some(pe) = p {
        path.push(pe.parameter_type);
        last = Some(pe);
        p = pe.parameter_error.as_deref();
    }
    assert_eq!(path, vec![177, 183, 186, 222, 330, 335]);
    let fe = last.unwrap().field_error.as_ref().unwrap();
    assert_eq!((fe.field_num, fe.error_code), (0, status_code::A_INVALID));
    let text = e.to_string();
    assert!(text.contains("ModeIndex 7"), "{text}");
    assert!(text.contains("M_ParameterError"), "{text}");
    emu.shutdown().await;
}

#[tokio::test]
async fn a_second_client_is_refused_as_a_reader_refuses_it() {
    let emu = emulator(Region::China, TAGS).await;
    let first = Session::start(&client(&emu), None).await.unwrap();
    let e = Session::start(&client(&emu), None)
        .await
        .err()
        .expect("second refused");
    assert!(matches!(e, ClientError::Refused(2)), "{e}");
    assert_eq!(emu.stats.refused.load(Ordering::SeqCst), 1);
    first.stop().await.unwrap();
    // After a clean stop the reader accepts a new client (once it has closed the old one:
    // retry briefly, as a client of a real reader must).
    let mut again = Session::start(&client(&emu), None).await;
    for _ in 0..20 {
        if !matches!(again, Err(ClientError::Refused(_))) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
        again = Session::start(&client(&emu), None).await;
    }
    let again = again.unwrap();
    again.stop().await.unwrap();
    emu.shutdown().await;
}

#[tokio::test]
async fn malformed_reports_and_error_messages_are_counted_and_survived() {
    let emu = emulator(Region::China, TAGS).await;
    let mut s = Session::start(&client(&emu), None).await.unwrap();
    collect(&mut s, 5).await;
    emu.faults.send_malformed_frame();
    emu.faults.send_error_message();
    let before = s.decode_errors();
    let mut reads = Vec::new();
    while s.decode_errors() == before || reads.len() < 20 {
        tokio::time::timeout(Duration::from_secs(5), s.next_reads(&mut reads))
            .await
            .expect("reads keep coming")
            .expect("session survives");
    }
    assert_eq!(s.decode_errors(), before + 1);
    s.stop().await.unwrap();
    emu.shutdown().await;
}

#[tokio::test]
async fn slow_responses_time_out_with_the_request_named() {
    let emu = emulator(Region::China, TAGS).await;
    emu.faults.delay_responses(Duration::from_millis(500));
    let mut cfg = client(&emu);
    cfg.response_timeout = Duration::from_millis(100);
    let e = Session::start(&cfg, None).await.err().expect("timeout");
    assert!(
        matches!(
            e,
            ClientError::Timeout {
                request: "GET_READER_CAPABILITIES",
                ..
            }
        ),
        "{e}"
    );
    emu.shutdown().await;
}

#[tokio::test]
async fn a_client_that_stops_reading_is_given_up_after_the_write_timeout() {
    let cfg = EmulatorConfig {
        write_timeout: Duration::from_millis(300),
        ..EmulatorConfig::default()
    };
    // One read per µs: the socket buffers fill within a second once the client stops reading.
    let field = SimpleField::new(10_000, SEED, 1);
    let emu = emulator::spawn("127.0.0.1:0", cfg, Box::new(field))
        .await
        .expect("bind loopback");
    let stuck = Session::start(&client(&emu), None).await.unwrap();
    // `stuck` is never read again.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
    while emu.stats.stalled_clients.load(Ordering::SeqCst) == 0 {
        assert!(
            tokio::time::Instant::now() < deadline,
            "the emulator never gave up the client that stopped reading"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(emu.stats.reads_dropped.load(Ordering::SeqCst) > 0);
    // The reader is free for the next client.
    let next = Session::start(&client(&emu), None).await.unwrap();
    next.stop().await.unwrap();
    assert_eq!(emu.stats.sessions.load(Ordering::SeqCst), 2);
    drop(stuck);
    emu.shutdown().await;
}

/// A bare connection the reader accepts (its ConnectionAttemptEvent says Success), retried for
/// up to 5 s while an earlier client's departure is still being processed.
async fn connection_when_free(addr: &str) -> Connection {
    for _ in 0..50 {
        let mut c = Connection::connect(
            addr,
            Duration::from_secs(2),
            Duration::from_secs(2),
            1 << 20,
            None,
            None,
        )
        .await
        .expect("connect");
        let f = tokio::time::timeout(Duration::from_secs(5), c.next_frame())
            .await
            .expect("connection event in time")
            .expect("connection event");
        if let Ok(m) = f.decode() {
            if let MessageBody::ReaderEventNotification(d) = m.body {
                if d.connection_attempt.map(|e| e.status) == Some(0) {
                    return c;
                }
            }
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("the reader refused every connection for 5 s");
}
