//! The iceoryx2 publishing layer end to end: results sent through the real
//! [`PublisherThread`] and received by (a) a Rust iceoryx2 subscriber written here against the
//! payload types, (b) `examples/subscribe.py` (the Python bindings, when installed) and (c)
//! `tagsight subscribe`; a subscriber that never reads; and the resources left behind.
//!
//! The expected JSON is written here from the results themselves, not by the code under test.
//! Every test uses its own service prefix, so they run in parallel. Waits are bounded loops
//! (a wait, never a timing assertion).

mod common;

use common::services_named;

use std::collections::HashSet;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use serde_json::{json, Value};
use tagsight::model::{Epc, TagRead};
use tagsight::publish::payload::{self, PayloadKind};
use tagsight::publish::{service_name, PublishError, PublishSettings, Publisher, PublisherThread};
use tagsight::results::{
    Identity, Orientation, PixelBox, Position, RoiEvent, RoiEventKind, Status, SyncedRead,
    TaskHealth, TaskResult, TaskState, Trajectory, TrajectoryPoint, VoHealth, VoState,
};

/// Polls of at most this long, this many times, for anything awaited (about 30 s in all).
const POLL: Duration = Duration::from_millis(2);
const MAX_POLLS: usize = 15_000;

fn prefix(test: &str) -> String {
    format!("tagsight-test-{}-{test}/", std::process::id())
}

fn settings(prefix: &str) -> PublishSettings {
    PublishSettings {
        prefix: prefix.to_owned(),
        ..PublishSettings::default()
    }
}

fn node() -> Node<ipc::Service> {
    NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .expect("test node")
}

fn epc(hex: &str) -> Epc {
    Epc::from_hex(hex).expect("test EPC")
}

// ---------------------------------------------------------------------------------------------
// The results every test sends: one of each kind, with the edge cases (longest and empty EPC,
// absent read fields, a trajectory longer than a payload holds, a status beyond its arrays).
// ---------------------------------------------------------------------------------------------

fn read_full() -> SyncedRead {
    SyncedRead {
        task: 0,
        utc_ns: 1_765_000_000_123_456_789,
        read: TagRead {
            epc: epc("300833b2ddd9014000000001"),
            antenna: Some(2),
            channel_index: Some(7),
            frequency_hz: Some(922_125_000),
            phase_rad: Some(2.513_274_122_871_834_5),
            rssi_dbm: Some(-52.25),
            doppler_hz: Some(-0.4375),
            first_seen_utc_us: Some(1_765_000_000_123_456),
            rospec_id: Some(1234),
            tag_seen_count: Some(3),
        },
    }
}

fn read_sparse() -> SyncedRead {
    SyncedRead {
        task: 0,
        utc_ns: -1,
        read: TagRead {
            epc: Epc::from_slice(&[0xa5; 62]).expect("62-byte EPC"),
            antenna: Some(4),
            channel_index: None,
            frequency_hz: None,
            phase_rad: None,
            rssi_dbm: Some(-70.0),
            doppler_hz: None,
            first_seen_utc_us: None,
            rospec_id: None,
            tag_seen_count: None,
        },
    }
}

fn identity() -> Identity {
    Identity {
        task: 1,
        utc_ns: 1_765_000_000_200_000_000,
        epc: epc("e2801160600002084e6d2b11"),
        in_roi: true,
        score: 0.8125,
        bbox: PixelBox {
            x: 100.5,
            y: 200.25,
            w: 64.0,
            h: 48.125,
        },
    }
}

fn trajectory(points: i64) -> Trajectory {
    Trajectory {
        task: 1,
        utc_ns: 1_765_000_000_000_000_000 + points,
        epc: epc("e2801160600002084e6d2b11"),
        points: (1..=points)
            .map(|i| TrajectoryPoint {
                utc_ns: 1_765_000_000_000_000_000 + i,
                position_m: [i as f64 * 0.03125, -0.5, 1.0 + i as f64],
                bbox: PixelBox {
                    x: i as f32,
                    y: 2.5,
                    w: 10.0,
                    h: 20.0,
                },
            })
            .collect(),
    }
}

fn position() -> Position {
    Position {
        task: 2,
        utc_ns: 1_765_000_000_300_000_000,
        epc: Epc::EMPTY,
        position_m: [0.1, -0.2, 1.75],
        hdop: 1.5,
        scale: 1.0,
        array_index: 12,
        arrays: 40,
        family: tagsight::results::PositionFamily::Mirror,
    }
}

fn orientation() -> Orientation {
    Orientation {
        task: 3,
        utc_ns: 1_765_000_000_400_000_000,
        epc_a: epc("aaaa0001"),
        epc_b: epc("bbbb00000002"),
        azimuth_rad: -2.5,
        elevation_rad: 0.625,
        confidence: 0.9,
    }
}

fn roi_event() -> RoiEvent {
    RoiEvent {
        task: 1,
        utc_ns: 1_765_000_000_500_000_000,
        epc: epc("e2801160600002084e6d2b11"),
        kind: RoiEventKind::Entered,
        pass: 3,
        position_m: [0.125, -0.0625, 0.0],
        confidence: 0.96875,
        decisions: 1,
    }
}

fn status() -> Status {
    Status {
        utc_ns: 1_765_000_001_000_000_000,
        uptime_ns: 61_000_000_000,
        reads_per_s: vec![70.5, 0.0, 12.25, 1.0],
        frames_per_s: 29.97,
        clock_offset_ns: Some(-1_500_000),
        reader_connected: true,
        camera_up: false,
        reads_dropped: 11,
        frames_dropped: 12,
        late_reads: 13,
        source_restarts: 14,
        example_calibration: false,
        tasks: vec![
            TaskHealth {
                task: 0,
                kind: "reads".into(),
                state: TaskState::Running,
                samples: 1000,
                lag_drops: 1,
                results: 999,
                restarts: 0,
                self_calibration: None,
                vo: None,
            },
            TaskHealth {
                task: 1,
                kind: "mvo".into(),
                state: TaskState::Restarting,
                samples: 20,
                lag_drops: 0,
                results: 2,
                restarts: 5,
                self_calibration: None,
                vo: Some(VoHealth {
                    state: VoState::Lost,
                    maps: 3,
                    tracked: 1500,
                    lost: 42,
                }),
            },
        ],
    }
}

// ---------------------------------------------------------------------------------------------
// The JSON a subscriber must print for each result, written from docs/IPC.md by hand.
// ---------------------------------------------------------------------------------------------

fn hex(e: &Epc) -> String {
    e.as_bytes().iter().map(|b| format!("{b:02x}")).collect()
}

fn jbox(b: &PixelBox) -> Value {
    json!({"x": f64::from(b.x), "y": f64::from(b.y), "w": f64::from(b.w), "h": f64::from(b.h)})
}

fn expected(r: &TaskResult, sequence: u64) -> Value {
    match r {
        TaskResult::Read(s) => json!({
            "service": "reads", "layout_version": payload::LAYOUT_VERSION, "sequence": sequence, "task": s.task,
            "utc_ns": s.utc_ns, "epc": hex(&s.read.epc), "antenna": s.read.antenna,
            "channel_index": s.read.channel_index, "frequency_hz": s.read.frequency_hz,
            "phase_rad": s.read.phase_rad, "rssi_dbm": s.read.rssi_dbm,
            "doppler_hz": s.read.doppler_hz, "first_seen_utc_us": s.read.first_seen_utc_us,
            "rospec_id": s.read.rospec_id, "tag_seen_count": s.read.tag_seen_count,
        }),
        TaskResult::Identity(i) => json!({
            "service": "identities", "layout_version": payload::LAYOUT_VERSION, "sequence": sequence, "task": i.task,
            "utc_ns": i.utc_ns, "epc": hex(&i.epc), "in_roi": i.in_roi, "score": i.score,
            "bbox": jbox(&i.bbox),
        }),
        TaskResult::Trajectory(t) => {
            let keep = t.points.len().saturating_sub(64);
            let points: Vec<Value> = t.points[keep..]
                .iter()
                .map(|p| json!({"utc_ns": p.utc_ns, "position_m": p.position_m, "bbox": jbox(&p.bbox)}))
                .collect();
            json!({
                "service": "trajectories", "layout_version": payload::LAYOUT_VERSION, "sequence": sequence,
                "task": t.task, "utc_ns": t.utc_ns, "epc": hex(&t.epc), "dropped_points": keep,
                "points": points,
            })
        }
        TaskResult::Position(p) => json!({
            "service": "positions", "layout_version": payload::LAYOUT_VERSION, "sequence": sequence, "task": p.task,
            "utc_ns": p.utc_ns, "epc": hex(&p.epc), "position_m": p.position_m, "hdop": p.hdop,
            "scale": p.scale, "array_index": p.array_index, "arrays": p.arrays,
            "family": p.family.name(),
        }),
        TaskResult::Orientation(o) => json!({
            "service": "orientations", "layout_version": payload::LAYOUT_VERSION, "sequence": sequence,
            "task": o.task, "utc_ns": o.utc_ns, "epc_a": hex(&o.epc_a), "epc_b": hex(&o.epc_b),
            "azimuth_rad": o.azimuth_rad, "elevation_rad": o.elevation_rad,
            "confidence": o.confidence,
        }),
        TaskResult::RoiEvent(e) => json!({
            "service": "roi_events", "layout_version": payload::LAYOUT_VERSION,
            "sequence": sequence, "task": e.task, "utc_ns": e.utc_ns, "epc": hex(&e.epc),
            "event": match e.kind { RoiEventKind::Entered => "entered", RoiEventKind::Left => "left" },
            "pass": e.pass, "position_m": e.position_m, "confidence": e.confidence,
            "decisions": e.decisions,
        }),
    }
}

fn expected_status(s: &Status, sequence: u64) -> Value {
    let tasks: Vec<Value> = s
        .tasks
        .iter()
        .map(|t| {
            json!({
                "task": t.task, "kind": t.kind,
                "state": serde_json::to_value(t.state).expect("state"),
                "samples": t.samples, "lag_drops": t.lag_drops, "results": t.results,
                "restarts": t.restarts,
                "self_calibration": t.self_calibration.map(|c| json!({
                    "state": c.state.name(), "channels_ready": c.channels_ready,
                    "channels": c.channels, "samples": c.samples,
                    "residual_rad": c.residual_rms_rad,
                    "loaded_residual_rad": c.loaded_residual_rms_rad, "applied": c.applied,
                })),
                "vo": t.vo.map(|v| json!({
                    "state": v.state.name(), "maps": v.maps, "tracked": v.tracked,
                    "lost": v.lost,
                })),
            })
        })
        .collect();
    json!({
        "service": "status", "layout_version": payload::LAYOUT_VERSION, "sequence": sequence, "task": 65535,
        "utc_ns": s.utc_ns, "uptime_ns": s.uptime_ns, "clock_offset_ns": s.clock_offset_ns,
        "frames_per_s": s.frames_per_s, "reads_per_s": s.reads_per_s,
        "reader_connected": s.reader_connected, "camera_up": s.camera_up,
        "reads_dropped": s.reads_dropped, "frames_dropped": s.frames_dropped,
        "late_reads": s.late_reads, "source_restarts": s.source_restarts,
        "example_calibration": s.example_calibration,
        "antennas_truncated": false, "tasks_truncated": false, "tasks": tasks,
    })
}

/// One result of each kind (a trajectory of 100 points: 36 must be dropped).
fn one_of_each() -> Vec<TaskResult> {
    vec![
        TaskResult::Read(read_full()),
        TaskResult::Identity(identity()),
        TaskResult::Trajectory(trajectory(100)),
        TaskResult::Position(position()),
        TaskResult::Orientation(orientation()),
        TaskResult::RoiEvent(roi_event()),
    ]
}

// ---------------------------------------------------------------------------------------------
// Helpers: waiting for subscribers, receiving
// ---------------------------------------------------------------------------------------------

/// Waits until the service `kind` under `prefix` has `n` subscribers.
fn wait_for_subscribers(prefix: &str, kind: PayloadKind, n: usize) {
    fn count<T: core::fmt::Debug + ZeroCopySend + 'static>(
        node: &Node<ipc::Service>,
        name: &str,
    ) -> Option<usize> {
        let s = node
            .service_builder(&ServiceName::new(name).ok()?)
            .publish_subscribe::<T>()
            .open()
            .ok()?;
        Some(s.dynamic_config().number_of_subscribers())
    }
    let node = node();
    let name = service_name(prefix, kind);
    for _ in 0..MAX_POLLS {
        let c = match kind {
            PayloadKind::Read => count::<payload::ReadPayload>(&node, &name),
            PayloadKind::Identity => count::<payload::IdentityPayload>(&node, &name),
            PayloadKind::Trajectory => count::<payload::TrajectoryPayload>(&node, &name),
            PayloadKind::Position => count::<payload::PositionPayload>(&node, &name),
            PayloadKind::Orientation => count::<payload::OrientationPayload>(&node, &name),
            PayloadKind::Status => count::<payload::StatusPayload>(&node, &name),
            PayloadKind::RoiEvent => count::<payload::RoiEventPayload>(&node, &name),
        };
        if c.is_some_and(|c| c >= n) {
            return;
        }
        std::thread::sleep(POLL);
    }
    panic!("{name}: never had {n} subscribers");
}

type Sub<T> = iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>;
type Factory<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;

fn subscribe<T: core::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    prefix: &str,
    kind: PayloadKind,
) -> (Factory<T>, Sub<T>) {
    let name = service_name(prefix, kind);
    let service = node
        .service_builder(&ServiceName::new(&name).expect("name"))
        .publish_subscribe::<T>()
        .open()
        .unwrap_or_else(|e| panic!("open {name}: {e}"));
    let sub = service.subscriber_builder().create().expect("subscriber");
    (service, sub)
}

/// The next sample's payload (copied out), waiting for it.
fn next<T: core::fmt::Debug + ZeroCopySend + Copy + 'static>(sub: &Sub<T>) -> T {
    for _ in 0..MAX_POLLS {
        if let Some(s) = sub.receive().expect("receive") {
            return *s;
        }
        std::thread::sleep(POLL);
    }
    panic!("no sample arrived");
}

/// Every sample waiting now (copied out).
fn drain<T: core::fmt::Debug + ZeroCopySend + Copy + 'static>(sub: &Sub<T>) -> Vec<T> {
    let mut out = Vec::new();
    while let Some(s) = sub.receive().expect("receive") {
        out.push(*s);
    }
    out
}

// ---------------------------------------------------------------------------------------------
// (a) A Rust subscriber: every field round-tripped
// ---------------------------------------------------------------------------------------------

#[test]
fn every_result_kind_reaches_a_rust_subscriber_field_for_field() {
    let prefix = prefix("rust");
    let (handle, join) = PublisherThread::spawn(settings(&prefix)).expect("publisher thread");
    let node = node();
    let (_s1, reads) = subscribe::<payload::ReadPayload>(&node, &prefix, PayloadKind::Read);
    let (_s2, ids) = subscribe::<payload::IdentityPayload>(&node, &prefix, PayloadKind::Identity);
    let (_s3, trajs) =
        subscribe::<payload::TrajectoryPayload>(&node, &prefix, PayloadKind::Trajectory);
    let (_s4, poss) = subscribe::<payload::PositionPayload>(&node, &prefix, PayloadKind::Position);
    let (_s5, oris) =
        subscribe::<payload::OrientationPayload>(&node, &prefix, PayloadKind::Orientation);
    let (_s6, stats) = subscribe::<payload::StatusPayload>(&node, &prefix, PayloadKind::Status);
    let (_s7, events) =
        subscribe::<payload::RoiEventPayload>(&node, &prefix, PayloadKind::RoiEvent);

    for r in one_of_each() {
        assert_eq!(handle.try_send(r), tagsight::publish::SendOutcome::Queued);
    }
    assert_eq!(
        handle.try_send(TaskResult::Read(read_sparse())),
        tagsight::publish::SendOutcome::Queued
    );
    handle.try_send_status(status());

    // The read, field by field in the raw payload, as a C reader would see it.
    let p = next(&reads);
    assert_eq!(
        (
            p.header.layout_version,
            p.header.kind,
            p.header.task,
            p.header.sequence
        ),
        (payload::LAYOUT_VERSION, 1, 0, 0)
    );
    assert_eq!(p.header.utc_ns, 1_765_000_000_123_456_789);
    assert_eq!(p.epc.len, 12);
    assert_eq!(
        p.epc.bytes[..12],
        [0x30, 0x08, 0x33, 0xb2, 0xdd, 0xd9, 0x01, 0x40, 0, 0, 0, 1]
    );
    assert_eq!(p.present, 0x1ff, "all nine optional fields present");
    assert_eq!((p.antenna, p.channel_index, p.tag_seen_count), (2, 7, 3));
    assert_eq!((p.frequency_hz, p.rospec_id), (922_125_000, 1234));
    assert_eq!(
        (p.phase_rad, p.rssi_dbm, p.doppler_hz),
        (2.513_274_122_871_834_5, -52.25, -0.4375)
    );
    assert_eq!(p.first_seen_utc_us, 1_765_000_000_123_456);
    assert_eq!(payload::decode_read(&p).expect("decode").1, read_full());

    let p = next(&reads);
    assert_eq!(p.header.sequence, 1, "second sample on the same service");
    assert_eq!(p.epc.len, 62);
    assert_eq!(p.present, 0b1_0001, "antenna and rssi only");
    assert_eq!(payload::decode_read(&p).expect("decode").1, read_sparse());

    let p = next(&ids);
    assert_eq!((p.header.kind, p.header.task, p.header.sequence), (2, 1, 0));
    assert_eq!((p.in_roi, p.score), (1, 0.8125));
    assert_eq!(
        (p.bbox.x, p.bbox.y, p.bbox.w, p.bbox.h),
        (100.5, 200.25, 64.0, 48.125)
    );
    assert_eq!(payload::decode_identity(&p).expect("decode").1, identity());

    let p = next(&trajs);
    assert_eq!(
        (p.count, p.dropped_points),
        (64, 36),
        "the newest 64 of 100 points"
    );
    assert_eq!(
        p.points[0].utc_ns, 1_765_000_000_000_000_037,
        "point 37 is the oldest kept"
    );
    assert_eq!(p.points[63].position_m, [100.0 * 0.03125, -0.5, 101.0]);
    let (_, t, dropped) = payload::decode_trajectory(&p).expect("decode");
    let mut want = trajectory(100);
    want.points.drain(..36);
    assert_eq!((t, dropped), (want, 36));

    let p = next(&poss);
    assert_eq!(
        (p.epc.len, p.position_m, p.hdop),
        (0, [0.1, -0.2, 1.75], 1.5)
    );
    assert_eq!(
        payload::decode_position_payload(&p).expect("decode").1,
        position()
    );

    let p = next(&oris);
    assert_eq!((p.epc_a.len, p.epc_b.len), (4, 6));
    assert_eq!(
        (p.azimuth_rad, p.elevation_rad, p.confidence),
        (-2.5, 0.625, 0.9)
    );
    assert_eq!(
        payload::decode_orientation(&p).expect("decode").1,
        orientation()
    );

    let p = next(&events);
    assert_eq!((p.header.kind, p.event, p.pass, p.epc.len), (7, 1, 3, 12));
    assert_eq!(
        payload::decode_roi_event_payload(&p).expect("decode").1,
        roi_event()
    );

    let p = next(&stats);
    assert_eq!((p.header.kind, p.header.task), (6, u16::MAX));
    assert_eq!((p.antenna_count, p.task_count), (4, 2));
    assert_eq!(p.flags, 0b101, "reader connected, clock offset valid");
    assert_eq!(p.clock_offset_ns, -1_500_000);
    assert_eq!(
        (p.tasks[1].kind, p.tasks[1].state, p.tasks[1].restarts),
        (3, 3, 5)
    );
    assert_eq!(
        (p.tasks[1].vo_state, p.tasks[1].vo_maps, p.tasks[1].vo_lost),
        (3, 3, 42)
    );
    assert_eq!(payload::decode_status(&p).expect("decode").1, status());

    drop(handle);
    let stats = join.join().expect("publisher thread");
    assert_eq!((stats.published, stats.rejected, stats.failed), (8, 0, 0));
}

#[test]
fn nan_is_rejected_naming_service_and_field_and_takes_no_sequence_number() {
    let prefix = prefix("nan");
    let mut publisher = Publisher::new(&settings(&prefix)).expect("publisher");
    let node = node();
    let (_s, sub) = subscribe::<payload::PositionPayload>(&node, &prefix, PayloadKind::Position);
    let mut bad = position();
    bad.hdop = f64::NAN;
    let err = publisher
        .publish(&TaskResult::Position(bad))
        .expect_err("NaN must not be published");
    assert!(matches!(err, PublishError::Rejected { .. }));
    assert_eq!(
        err.to_string(),
        format!("service {prefix}positions: result rejected: hdop is not a finite number")
    );
    assert_eq!(
        publisher
            .publish(&TaskResult::Position(position()))
            .expect("send"),
        1
    );
    let got = drain(&sub);
    assert_eq!(got.len(), 1, "only the good one");
    assert_eq!(got[0].header.sequence, 0);

    // Through the thread: counted as rejected.
    drop(publisher);
    let prefix2 = format!("{}-thread/", prefix.trim_end_matches('/'));
    let (handle, join) = PublisherThread::spawn(settings(&prefix2)).expect("thread");
    let mut bad = status();
    bad.frames_per_s = f64::INFINITY;
    handle.try_send_status(bad);
    drop(handle);
    let stats = join.join().expect("join");
    assert_eq!((stats.published, stats.rejected), (0, 1));
}

#[test]
fn a_second_publisher_on_the_same_prefix_fails_naming_the_service() {
    let prefix = prefix("twice");
    let _first = Publisher::new(&settings(&prefix)).expect("first");
    let err = Publisher::new(&settings(&prefix)).expect_err("second must fail");
    assert!(
        matches!(&err, PublishError::PublisherPort { service, .. } if *service == format!("{prefix}reads")),
        "{err}"
    );
}

#[test]
fn a_late_subscriber_gets_the_newest_sample_from_the_history_without_a_new_send() {
    let prefix = prefix("history");
    let (handle, join) = PublisherThread::spawn(settings(&prefix)).expect("thread");
    let node = node();
    // An early subscriber sees both statuses go out, so the late one below connects after them.
    let (_f0, early) = subscribe::<payload::StatusPayload>(&node, &prefix, PayloadKind::Status);
    let mut s = status();
    handle.try_send_status(s.clone());
    s.uptime_ns += 1;
    handle.try_send_status(s.clone());
    assert_eq!(next(&early).header.sequence, 0);
    assert_eq!(next(&early).header.sequence, 1);
    let (_f1, late) = subscribe::<payload::StatusPayload>(&node, &prefix, PayloadKind::Status);
    // Nothing more is published: the idle publisher thread connects the late subscriber and
    // hands it the history (1 sample: the newest).
    let got = next(&late);
    assert_eq!(got.header.sequence, 1);
    assert_eq!(payload::decode_status(&got).expect("decode").1, s);
    assert!(drain(&late).is_empty(), "history holds one sample");
    drop(handle);
    join.join().expect("join");
}

// ---------------------------------------------------------------------------------------------
// A subscriber that never reads
// ---------------------------------------------------------------------------------------------

#[test]
fn a_subscriber_that_never_reads_neither_blocks_nor_breaks_publishing() {
    let prefix = prefix("slow");
    let s = PublishSettings {
        subscriber_buffer: 4,
        ..settings(&prefix)
    };
    let mut publisher = Publisher::new(&s).expect("publisher");
    let node = node();
    let (_f1, idle) = subscribe::<payload::ReadPayload>(&node, &prefix, PayloadKind::Read);
    let (_f2, hoarder) = subscribe::<payload::ReadPayload>(&node, &prefix, PayloadKind::Read);

    let mut read = read_full();
    let mut send = |publisher: &mut Publisher, i: i64| {
        read.utc_ns = i;
        publisher
            .publish(&TaskResult::Read(read))
            .unwrap_or_else(|e| panic!("publish {i}: {e}"))
    };
    // The hoarder takes two samples and holds them (its borrow limit) for the whole test.
    send(&mut publisher, 0);
    send(&mut publisher, 1);
    let held: Vec<_> = (0..2)
        .map(|_| hoarder.receive().expect("receive").expect("sample"))
        .collect();
    // Far more samples than any buffer holds: every one is sent, to both subscribers.
    for i in 2..5000 {
        assert_eq!(
            send(&mut publisher, i),
            2,
            "sample {i} reached both subscribers"
        );
    }
    // Safe overflow: the idle subscriber kept the newest 4; the hoarder the newest 4 after
    // its two held ones.
    let seqs: Vec<u64> = drain(&idle).iter().map(|p| p.header.sequence).collect();
    assert_eq!(seqs, [4996, 4997, 4998, 4999]);
    assert_eq!(held[0].header.sequence, 0);
    assert_eq!(held[1].header.sequence, 1);
    drop(held);
    let seqs: Vec<u64> = drain(&hoarder).iter().map(|p| p.header.sequence).collect();
    assert_eq!(seqs, [4996, 4997, 4998, 4999]);

    // Through the thread: everything queued is published, none fails.
    drop(publisher);
    drop((idle, hoarder, _f1, _f2));
    let prefix2 = format!("{}-thread/", prefix.trim_end_matches('/'));
    let (handle, join) = PublisherThread::spawn(PublishSettings {
        queue_capacity: 10_000,
        ..settings(&prefix2)
    })
    .expect("thread");
    let (_f, _never) = subscribe::<payload::ReadPayload>(&node, &prefix2, PayloadKind::Read);
    let queued = (0..5000)
        .filter(|_| {
            handle.try_send(TaskResult::Read(read_full())) == tagsight::publish::SendOutcome::Queued
        })
        .count() as u64;
    assert_eq!(queued + handle.dropped(), 5000);
    drop(handle);
    let stats = join.join().expect("join");
    assert_eq!((stats.published, stats.failed), (queued, 0));
}

// ---------------------------------------------------------------------------------------------
// Resources
// ---------------------------------------------------------------------------------------------

/// Every file under the iceoryx2 places (`/dev/shm`, `/tmp/iceoryx2`) whose name contains
/// one of `ids`.
fn files_naming(ids: &HashSet<String>) -> Vec<PathBuf> {
    fn walk(dir: &Path, ids: &HashSet<String>, out: &mut Vec<PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for e in entries.flatten() {
            let path = e.path();
            let name = e.file_name().to_string_lossy().into_owned();
            if ids.iter().any(|id| name.contains(id.as_str())) {
                out.push(path.clone());
            }
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                walk(&path, ids, out);
            }
        }
    }
    let mut out = Vec::new();
    for root in ["/dev/shm", "/tmp/iceoryx2"] {
        walk(Path::new(root), ids, &mut out);
    }
    out
}

/// The names iceoryx2 gives the files of one service and its publisher (`naming_scheme.rs`
/// of iceoryx2 0.10): the service hash (static config), the unique service id (dynamic
/// config), each publisher's port id (data segment, connections) and node id (node directory).
fn resource_ids<T: core::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    prefix: &str,
    kind: PayloadKind,
) -> Vec<String> {
    let name = service_name(prefix, kind);
    let service = node
        .service_builder(&ServiceName::new(&name).expect("name"))
        .publish_subscribe::<T>()
        .open()
        .unwrap_or_else(|e| panic!("open {name}: {e}"));
    let mut ids = vec![
        service.service_hash().as_str().to_owned(),
        service.unique_service_id().value().to_string(),
    ];
    service.dynamic_config().list_publishers(|p| {
        ids.push(p.publisher_id.value().to_string());
        ids.push(p.node_id.value().to_string());
        CallbackProgression::Continue
    });
    assert_eq!(ids.len(), 4, "{name}: one publisher");
    ids
}

#[test]
fn no_iceoryx2_resources_of_the_prefix_remain_after_the_thread_ends() {
    let prefix = prefix("cleanup");
    let (handle, join) = PublisherThread::spawn(settings(&prefix)).expect("thread");
    let mut ids = HashSet::new();
    {
        let node = node();
        let (_f, sub) = subscribe::<payload::StatusPayload>(&node, &prefix, PayloadKind::Status);
        handle.try_send_status(status());
        next(&sub);
        for k in PayloadKind::ALL {
            let found = match k {
                PayloadKind::Read => resource_ids::<payload::ReadPayload>(&node, &prefix, k),
                PayloadKind::Identity => {
                    resource_ids::<payload::IdentityPayload>(&node, &prefix, k)
                }
                PayloadKind::Trajectory => {
                    resource_ids::<payload::TrajectoryPayload>(&node, &prefix, k)
                }
                PayloadKind::Position => {
                    resource_ids::<payload::PositionPayload>(&node, &prefix, k)
                }
                PayloadKind::Orientation => {
                    resource_ids::<payload::OrientationPayload>(&node, &prefix, k)
                }
                PayloadKind::Status => resource_ids::<payload::StatusPayload>(&node, &prefix, k),
                PayloadKind::RoiEvent => {
                    resource_ids::<payload::RoiEventPayload>(&node, &prefix, k)
                }
            };
            ids.extend(found);
        }
        // While running, the services exist and every id names a file: the checks below can
        // fail.
        let names = services_named(&prefix);
        assert_eq!(names.len(), PayloadKind::ALL.len(), "{names:?}");
        assert!(names.contains(&format!("{prefix}trajectories")));
        for id in &ids {
            let one: HashSet<String> = [id.clone()].into();
            assert!(
                !files_naming(&one).is_empty(),
                "no file is named after {id}"
            );
        }
    }
    drop(handle);
    join.join().expect("join");
    assert_eq!(services_named(&prefix), Vec::<String>::new());
    assert_eq!(files_naming(&ids), Vec::<PathBuf>::new());
    let mut nodes = Vec::new();
    Node::<ipc::Service>::list(Config::global_config(), |n| {
        let name = match &n {
            NodeState::Alive(v) => v.details().as_ref().map(|d| d.name().as_str().to_owned()),
            NodeState::Dead(v) => v.details().as_ref().map(|d| d.name().as_str().to_owned()),
            _ => None,
        };
        if let Some(name) = name.filter(|n| n.contains(prefix.as_str())) {
            nodes.push(name);
        }
        CallbackProgression::Continue
    })
    .expect("list nodes");
    assert_eq!(nodes, Vec::<String>::new(), "the publisher's node is gone");
}

// ---------------------------------------------------------------------------------------------
// (b) Python, (c) tagsight subscribe: same JSON from another process
// ---------------------------------------------------------------------------------------------

/// A child process killed when the test ends, its stdout collected by a thread.
struct Reader {
    child: Child,
    lines: std::sync::mpsc::Receiver<String>,
}

impl Reader {
    fn start(cmd: &mut Command) -> Self {
        let mut child = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn subscriber");
        let out = child.stdout.take().expect("stdout");
        let (tx, lines) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for l in BufReader::new(out).lines().map_while(Result::ok) {
                let _ = tx.send(l);
            }
        });
        Self { child, lines }
    }

    fn json(&self, n: usize) -> Vec<Value> {
        (0..n)
            .map(|i| {
                let l = self
                    .lines
                    .recv_timeout(Duration::from_secs(30))
                    .unwrap_or_else(|e| panic!("line {i} of {n}: {e}"));
                serde_json::from_str(&l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}"))
            })
            .collect()
    }

    fn exit_ok(mut self) {
        let st = self.child.wait().expect("wait");
        assert!(st.success(), "subscriber exited with {st}");
    }
}

impl Drop for Reader {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// `Ok(version)` of the importable Python iceoryx2 package, or why there is none.
fn python_iceoryx2() -> Result<String, String> {
    let script = "import iceoryx2, importlib.metadata as m; print(m.version('iceoryx2'))";
    match Command::new("python3").args(["-c", script]).output() {
        Ok(o) if o.status.success() => Ok(String::from_utf8_lossy(&o.stdout).trim().to_owned()),
        Ok(o) => Err(String::from_utf8_lossy(&o.stderr).trim().to_owned()),
        Err(e) => Err(format!("python3: {e}")),
    }
}

fn by_service(lines: Vec<Value>) -> std::collections::BTreeMap<String, Vec<Value>> {
    let mut m = std::collections::BTreeMap::<String, Vec<Value>>::new();
    for l in lines {
        let s = l["service"].as_str().expect("service key").to_owned();
        m.entry(s).or_default().push(l);
    }
    m
}

#[test]
fn the_python_example_reads_every_service_field_for_field() {
    match python_iceoryx2() {
        Err(why) => {
            eprintln!("SKIPPED: python3 cannot import iceoryx2 ({why}); `make deps` installs it");
            return;
        }
        // Another release cannot open our services (VersionMismatch): say so plainly.
        Ok(v) => assert_eq!(
            v,
            tagsight::publish::ICEORYX2_VERSION,
            "the Python iceoryx2 must be the Rust crate's release; `make deps` installs it"
        ),
    }
    let prefix = prefix("python");
    let (handle, join) = PublisherThread::spawn(settings(&prefix)).expect("thread");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/subscribe.py");
    let py = Reader::start(
        Command::new("python3")
            .arg(&script)
            .args([
                "reads",
                "identities",
                "trajectories",
                "positions",
                "orientations",
                "status",
                "roi_events",
            ])
            .args(["--prefix", &prefix, "--count", "8", "--timeout", "60"]),
    );
    for k in PayloadKind::ALL {
        wait_for_subscribers(&prefix, k, 1);
    }
    let results = one_of_each();
    for r in &results {
        handle.try_send(r.clone());
    }
    handle.try_send(TaskResult::Read(read_sparse()));
    handle.try_send_status(status());

    let got = by_service(py.json(8));
    py.exit_ok();
    let mut want = by_service(results.iter().map(|r| expected(r, 0)).collect());
    want.entry("reads".into())
        .or_default()
        .push(expected(&TaskResult::Read(read_sparse()), 1));
    want.insert("status".into(), vec![expected_status(&status(), 0)]);
    assert_eq!(got, want);
    drop(handle);
    join.join().expect("join");
}

#[test]
fn tagsight_subscribe_prints_the_documented_json_and_ends_after_count() {
    let prefix = prefix("cli");
    let (handle, join) = PublisherThread::spawn(settings(&prefix)).expect("thread");
    let cli = Reader::start(
        Command::new(common::BIN)
            .args(["subscribe", "trajectories", "--prefix", &prefix])
            .args(["--count", "2", "--timeout", "60"]),
    );
    let status_cli =
        Reader::start(Command::new(common::BIN).args(["subscribe", "status", "--prefix", &prefix]));
    wait_for_subscribers(&prefix, PayloadKind::Trajectory, 1);
    wait_for_subscribers(&prefix, PayloadKind::Status, 1);
    let short = TaskResult::Trajectory(trajectory(3));
    let long = TaskResult::Trajectory(trajectory(100));
    handle.try_send(short.clone());
    handle.try_send(long.clone());
    handle.try_send_status(status());
    assert_eq!(cli.json(2), [expected(&short, 0), expected(&long, 1)]);
    cli.exit_ok();
    assert_eq!(status_cli.json(1), [expected_status(&status(), 0)]);
    common::send_signal(status_cli.child.id(), "TERM");
    status_cli.exit_ok();
    drop(handle);
    join.join().expect("join");
}

#[test]
fn tagsight_subscribe_times_out_with_an_error_when_count_is_not_reached() {
    let prefix = prefix("cli-timeout");
    let out = common::tagsight(&[
        "subscribe",
        "reads",
        "--prefix",
        &prefix,
        "--count",
        "1",
        "--timeout",
        "0.3",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("{prefix}reads: 0 of 1 samples within 0.3 s")),
        "{err}"
    );
}

/// SIGCONT (after Ctrl-Z and `fg`) cuts `subscribe`'s sleep short but is no stop: it keeps
/// waiting. SIGTERM with fewer than `--count` samples is an error (exit 1) that says how many
/// came, not a success.
#[test]
fn subscribe_survives_sigcont_and_a_short_count_stopped_by_a_signal_is_an_error() {
    let prefix = format!("tagsight-test-sigcont-{}/", std::process::id());
    let mut child = Command::new(common::BIN)
        .args(["subscribe", "status", "--prefix", &prefix, "--count", "3"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("subscribe");
    // Its signal handling is in place once it says it waits (its node exists): only then
    // are the signals sent, however slow the start on a loaded machine.
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    let stderr = child.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let mut err = String::new();
    loop {
        let line = rx
            .recv_timeout(Duration::from_secs(60))
            .expect("subscribe says it waits");
        err.push_str(&line);
        err.push('\n');
        if line.contains("waiting for the daemon") {
            break;
        }
    }
    common::send_signal(child.id(), "CONT");
    std::thread::sleep(Duration::from_millis(600));
    assert!(
        child.try_wait().unwrap().is_none(),
        "subscribe ended on SIGCONT"
    );
    common::send_signal(child.id(), "TERM");
    let status = child.wait().unwrap();
    reader.join().unwrap();
    err.extend(rx.try_iter().map(|l| l + "\n"));
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(err.contains("0 of 3 samples"), "{err}");
    assert!(services_named(&prefix).is_empty());
}
