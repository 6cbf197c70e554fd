//! Publishes **synthetic** results on every tagsight service, ten rounds a second, so that a
//! subscriber (`tagsight subscribe`, `examples/subscribe.py`, a C reader of `docs/IPC.md`) can
//! be tried without a daemon, reader or camera.
//!
//! ```sh
//! cargo run --example publish_demo -- [PREFIX] [ROUNDS]     # default tagsight-demo/ 100
//! tagsight subscribe reads --prefix tagsight-demo/ --count 3
//! ```
//!
//! Times are a fixed start plus 100 ms per round (no clock is read): the values are made up.

use std::time::Duration;

use tagsight::model::{Epc, TagRead};
use tagsight::publish::{PublishSettings, PublisherThread};
use tagsight::results::{
    Identity, Orientation, PixelBox, Position, Status, SyncedRead, TaskHealth, TaskResult,
    TaskState, Trajectory, TrajectoryPoint,
};

const START_NS: i64 = 1_765_000_000_000_000_000;
const ROUND_NS: i64 = 100_000_000;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let prefix = args.next().unwrap_or_else(|| "tagsight-demo/".into());
    let rounds: i64 = args.next().map_or(Ok(100), |s| s.parse())?;
    let (handle, join) = PublisherThread::spawn(PublishSettings {
        prefix: prefix.clone(),
        ..PublishSettings::default()
    })?;
    eprintln!("publishing synthetic results under {prefix:?} for {rounds} rounds");
    let epc = Epc::from_hex("300833b2ddd9014000000001").ok_or("EPC")?;
    let bbox = |i: i64| PixelBox {
        x: 100.0 + i as f32,
        y: 200.0,
        w: 64.0,
        h: 48.0,
    };
    let mut points = Vec::new();
    for i in 0..rounds {
        let t = START_NS + i * ROUND_NS;
        let x = 0.01 * i as f64;
        points.push(TrajectoryPoint {
            utc_ns: t,
            position_m: [x, 0.0, 1.0],
            bbox: bbox(i),
        });
        let results = [
            TaskResult::Read(SyncedRead {
                task: 0,
                utc_ns: t,
                read: TagRead {
                    epc,
                    antenna: Some(1 + (i % 2) as u16),
                    channel_index: Some(1 + (i % 16) as u16),
                    frequency_hz: Some(920_625_000 + 250_000 * (i % 16) as u32),
                    phase_rad: Some((0.3 * i as f64) % std::f64::consts::TAU),
                    rssi_dbm: Some(-55.5),
                    doppler_hz: None,
                    first_seen_utc_us: Some((t / 1000) as u64),
                    rospec_id: Some(1),
                    tag_seen_count: None,
                },
            }),
            TaskResult::Identity(Identity {
                task: 1,
                utc_ns: t,
                epc,
                in_roi: i % 10 < 7,
                score: 0.8,
                bbox: bbox(i),
            }),
            TaskResult::Trajectory(Trajectory {
                task: 1,
                utc_ns: t,
                epc,
                points: points.clone(),
            }),
            TaskResult::Position(Position {
                task: 2,
                utc_ns: t,
                epc,
                position_m: [0.5, 0.25, x],
                hdop: 1.2,
                scale: 1.0,
                array_index: i as u32,
                arrays: 1,
                family: tagsight::results::PositionFamily::Determined,
            }),
            TaskResult::Orientation(Orientation {
                task: 3,
                utc_ns: t,
                epc_a: epc,
                epc_b: Epc::from_hex("300833b2ddd9014000000002").ok_or("EPC")?,
                azimuth_rad: 0.1 * i as f64,
                elevation_rad: 0.2,
                confidence: 0.9,
            }),
        ];
        for r in results {
            handle.try_send(r);
        }
        handle.try_send_status(Status {
            utc_ns: t,
            uptime_ns: i * ROUND_NS,
            reads_per_s: vec![10.0, 10.0],
            frames_per_s: 10.0,
            clock_offset_ns: Some(0),
            reader_connected: true,
            camera_up: true,
            tasks: vec![TaskHealth {
                task: 0,
                kind: "reads".into(),
                state: TaskState::Running,
                samples: i as u64,
                results: i as u64,
                ..TaskHealth::default()
            }],
            ..Status::default()
        });
        std::thread::sleep(Duration::from_millis(100));
    }
    let counters = handle.counters();
    eprintln!(
        "done: {} published, {} dropped, {} rejected",
        counters.published(),
        counters.dropped(),
        counters.rejected()
    );
    drop(handle);
    join.join().map_err(|_| "publisher thread panicked")?;
    Ok(())
}
