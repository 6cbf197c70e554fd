//! The synchroniser on synthetic timelines whose answers are computed here independently
//! (brute force over every read), never taken from the code under test.

use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::model::{Epc, Frame, TagRead};

const MS: i64 = 1_000_000;
const US: i64 = 1_000;
const S: i64 = 1_000_000_000;
/// A start time in 2025 (so the clock arithmetic is the real one).
const T0: i64 = 1_765_000_000 * S;

fn epc(i: u32) -> Epc {
    Epc::from_hex(&format!("30083300000000000000{i:04x}")).unwrap()
}

fn read(epc: Epc, antenna: u16, channel: u16, first_seen_ns: i64) -> TagRead {
    TagRead {
        epc,
        antenna: Some(antenna),
        channel_index: Some(channel),
        frequency_hz: None,
        phase_rad: Some(1.0),
        rssi_dbm: Some(-50.0),
        doppler_hz: None,
        first_seen_utc_us: Some((first_seen_ns / US) as u64),
        rospec_id: None,
        tag_seen_count: None,
    }
}

fn frame(index: u64, utc_ns: i64) -> Arc<Frame> {
    Arc::new(Frame {
        index,
        utc_ns,
        image: None,
    })
}

fn per_frame(same_channel: bool) -> Subscription {
    Subscription {
        epcs: EpcFilter::all(),
        antennas: None,
        mode: SyncMode::PerFrame { same_channel },
    }
}

fn every_read() -> Subscription {
    Subscription {
        epcs: EpcFilter::all(),
        antennas: None,
        mode: SyncMode::EveryRead,
    }
}

/// Something that reaches the synchroniser, at host time `at`.
#[derive(Clone)]
enum Ev {
    Read(TagRead),
    Frame(i64),
}

/// Pushes `events` (arrival time, event) in arrival order, advancing "now" to each arrival
/// as a replay does, then flushes. Returns every output.
fn drive(sync: &mut Synchronizer, mut events: Vec<(i64, Ev)>) -> Vec<(usize, SyncedSample)> {
    events.sort_by_key(|e| e.0);
    let mut out = Vec::new();
    for (i, (at, ev)) in events.into_iter().enumerate() {
        match ev {
            Ev::Read(r) => sync.push_read(&r, at, &mut out),
            Ev::Frame(t) => sync.push_frame(frame(i as u64, t), &mut out),
        }
        sync.advance(at, &mut out);
    }
    sync.flush(&mut out);
    out
}

/// Independent Eq. 3.37: among `reads` (host time, read) of one stream, the nearest to
/// `t_c` within `horizon`, ties to the earlier.
fn brute_nearest(reads: &[(i64, TagRead)], t_c: i64, horizon: i64) -> Option<(i64, TagRead)> {
    let mut best: Option<(i64, TagRead)> = None;
    for &(t, r) in reads {
        let d = (t - t_c).abs();
        if d > horizon {
            continue;
        }
        let better = match best {
            None => true,
            Some((bt, _)) => d < (bt - t_c).abs() || (d == (bt - t_c).abs() && t < bt),
        };
        if better {
            best = Some((t, r));
        }
    }
    best
}

fn key(r: &TagRead) -> (Epc, u16) {
    (r.epc, r.antenna.unwrap_or(0))
}

/// Reads of `tags` x 2 antennas at irregular intervals (40..200 ms), each arriving with zero
/// delay (so the offset estimate is exactly 0 and host time = FirstSeen); channels from
/// `channel(rng, t)`.
fn streams(
    seed: u64,
    tags: u32,
    secs: i64,
    mut channel: impl FnMut(&mut ChaCha8Rng, i64) -> u16,
) -> Vec<(i64, TagRead)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut all = Vec::new();
    for tag in 0..tags {
        for antenna in [1u16, 2] {
            let mut t = T0 + rng.gen_range(0..100) * MS;
            while t < T0 + secs * S {
                let c = channel(&mut rng, t);
                all.push((t, read(epc(tag), antenna, c, t)));
                t += rng.gen_range(40_000..200_000) * US;
            }
        }
    }
    all
}

fn frames_at_30fps(secs: i64) -> Vec<i64> {
    (0..secs * 30).map(|i| T0 + 200 * MS + i * S / 30).collect()
}

#[test]
fn each_frame_gets_the_nearest_read_of_every_stream() {
    let reads = streams(11, 4, 6, |_, t| 1 + ((t - T0) / (2 * S)) as u16 % 16);
    let frames = frames_at_30fps(5);
    let settings = SyncSettings {
        max_wait_ns: 2 * S,
        ..SyncSettings::default()
    };
    let mut sync = Synchronizer::new(settings, vec![per_frame(false)]);
    let mut events: Vec<_> = reads.iter().map(|&(t, r)| (t, Ev::Read(r))).collect();
    events.extend(frames.iter().map(|&t| (t, Ev::Frame(t))));
    let out = drive(&mut sync, events);

    assert_eq!(out.len(), frames.len());
    let horizon = settings.horizon_ns;
    for ((task, sample), &t_c) in out.iter().zip(&frames) {
        assert_eq!(*task, 0);
        assert_eq!(sample.utc_ns, t_c);
        assert_eq!(sample.frame.as_ref().unwrap().utc_ns, t_c);
        let mut expected = Vec::new();
        for tag in 0..4 {
            for antenna in [1u16, 2] {
                let stream: Vec<_> = reads
                    .iter()
                    .copied()
                    .filter(|(_, r)| key(r) == (epc(tag), antenna))
                    .collect();
                if let Some((t, r)) = brute_nearest(&stream, t_c, horizon) {
                    expected.push((t, r));
                }
            }
        }
        let got: Vec<_> = sample.reads.iter().map(|m| (m.utc_ns, m.read)).collect();
        assert_eq!(got, expected, "frame at {}", t_c - T0);
    }
    let c = sync.counters();
    assert_eq!(c.frames, frames.len() as u64);
    // Every frame but those at the very end (whose reads past t_c never came) went out complete.
    assert!(c.released_complete >= frames.len() as u64 - 6, "{c:?}");
    assert_eq!(c.released_by_timeout, 0, "{c:?}");
    assert_eq!(c.late_reads, 0);
    assert_eq!(c.offset_ns, Some(0));
}

#[test]
fn same_channel_picks_a_farther_read_on_the_shared_channel() {
    let e = epc(1);
    let t_c = T0 + S;
    let reads = [
        read(e, 1, 3, t_c - 5 * MS),
        read(e, 2, 3, t_c - 20 * MS),
        read(e, 2, 4, t_c + 2 * MS),
        // The first reads past t_c (they make the frame complete).
        read(e, 1, 3, t_c + 60 * MS),
        read(e, 2, 4, t_c + 70 * MS),
    ];
    let mut sync = Synchronizer::new(
        SyncSettings::default(),
        vec![per_frame(true), per_frame(false)],
    );
    let mut events: Vec<_> = reads
        .iter()
        .map(|r| (r.first_seen_utc_us.unwrap() as i64 * US, Ev::Read(*r)))
        .collect();
    events.push((t_c, Ev::Frame(t_c)));
    let out = drive(&mut sync, events);
    let sample = |task: usize| {
        out.iter()
            .find(|(t, _)| *t == task)
            .map(|(_, s)| {
                s.reads
                    .iter()
                    .map(|m| (m.utc_ns - t_c, m.read.channel_index))
                    .collect::<Vec<_>>()
            })
            .unwrap()
    };
    // Same channel: antenna 2's read on channel 3, 20 ms away, not the one 2 ms away on 4.
    assert_eq!(sample(0), [(-5 * MS, Some(3)), (-20 * MS, Some(3))]);
    // Without the constraint, each antenna's nearest.
    assert_eq!(sample(1), [(-5 * MS, Some(3)), (2 * MS, Some(4))]);
    assert_eq!(sync.counters().released_complete, 2);
}

#[test]
fn same_channel_prefers_the_smaller_worst_distance() {
    // Channel 7: 1 ms and 40 ms away (worst 40); channel 8: 25 and 25 ms (worst 25).
    let e = epc(2);
    let t_c = T0 + S;
    let reads = [
        read(e, 1, 7, t_c - MS),
        read(e, 2, 7, t_c - 40 * MS),
        read(e, 1, 8, t_c - 25 * MS),
        read(e, 2, 8, t_c + 25 * MS),
        // Channel 9 on antenna 1 only, nearest of all: covers one antenna, loses.
        read(e, 1, 9, t_c),
    ];
    let mut sync = Synchronizer::new(SyncSettings::default(), vec![per_frame(true)]);
    let mut out = Vec::new();
    for r in &reads {
        sync.push_read(r, r.first_seen_utc_us.unwrap() as i64 * US, &mut out);
    }
    sync.push_frame(frame(0, t_c), &mut out);
    sync.flush(&mut out);
    let got: Vec<_> = out[0]
        .1
        .reads
        .iter()
        .map(|m| (m.read.antenna, m.utc_ns - t_c, m.read.channel_index))
        .collect();
    assert_eq!(
        got,
        [(Some(1), -25 * MS, Some(8)), (Some(2), 25 * MS, Some(8))]
    );
}

#[test]
fn same_channel_matches_a_brute_force_over_all_pairs() {
    // Random channels among three per read: the constraint binds on most frames.
    let reads = streams(12, 3, 6, |rng, _| rng.gen_range(1..=3));
    let frames = frames_at_30fps(5);
    let settings = SyncSettings {
        max_wait_ns: 2 * S,
        ..SyncSettings::default()
    };
    let mut sync = Synchronizer::new(settings, vec![per_frame(true)]);
    let mut events: Vec<_> = reads.iter().map(|&(t, r)| (t, Ev::Read(r))).collect();
    events.extend(frames.iter().map(|&t| (t, Ev::Frame(t))));
    let out = drive(&mut sync, events);
    assert_eq!(out.len(), frames.len());
    let h = settings.horizon_ns;
    let mut constrained = 0;
    for ((_, sample), &t_c) in out.iter().zip(&frames) {
        let mut expected = Vec::new();
        for tag in 0..3 {
            let on = |a: u16| -> Vec<(i64, TagRead)> {
                reads
                    .iter()
                    .copied()
                    .filter(|(t, r)| key(r) == (epc(tag), a) && (t - t_c).abs() <= h)
                    .collect()
            };
            let (a1, a2) = (on(1), on(2));
            // Every pair on one channel, scored (worst, sum, channel, earlier reads).
            type Score = (i64, i64, u16, i64, i64);
            let mut best: Option<(Score, [(i64, TagRead); 2])> = None;
            for &(t1, r1) in &a1 {
                for &(t2, r2) in &a2 {
                    if r1.channel_index != r2.channel_index {
                        continue;
                    }
                    let (d1, d2) = ((t1 - t_c).abs(), (t2 - t_c).abs());
                    let score = (d1.max(d2), d1 + d2, r1.channel_index.unwrap(), t1, t2);
                    if best.as_ref().is_none_or(|b| score < b.0) {
                        best = Some((score, [(t1, r1), (t2, r2)]));
                    }
                }
            }
            if let Some((_, pair)) = best {
                let n1 = brute_nearest(&a1, t_c, h).unwrap();
                let n2 = brute_nearest(&a2, t_c, h).unwrap();
                if (n1.0, n2.0) != (pair[0].0, pair[1].0) {
                    constrained += 1;
                }
                expected.extend(pair);
            }
        }
        let got: Vec<_> = sample.reads.iter().map(|m| (m.utc_ns, m.read)).collect();
        assert_eq!(got, expected, "frame at {}", t_c - T0);
    }
    assert!(
        constrained > 50,
        "the constraint changed only {constrained} picks"
    );
}

#[test]
fn every_read_is_passed_on_in_order_on_the_host_timeline() {
    // Reader clock 250 ms ahead of the host; reports delayed 0.2..3 ms.
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let mut sync = Synchronizer::new(SyncSettings::default(), vec![every_read()]);
    let mut out = Vec::new();
    let mut truth = Vec::new();
    let mut t = T0;
    for i in 0..5000 {
        t += rng.gen_range(100..3000) * US;
        let r = read(epc(i % 7), 1 + (i % 2) as u16, 1, t + 250 * MS);
        let arrival = t + rng.gen_range(200..3000) * US;
        sync.push_read(&r, arrival, &mut out);
        truth.push((t, r));
    }
    assert_eq!(out.len(), truth.len());
    for ((task, s), (t, r)) in out.iter().zip(&truth) {
        assert_eq!(*task, 0);
        assert!(s.frame.is_none());
        assert_eq!(s.reads.len(), 1);
        assert_eq!(s.reads[0].read, *r);
        assert_eq!(s.reads[0].utc_ns, s.utc_ns);
        // Until the first 1 s bin closes the estimate is the least delay seen so far (at
        // worst the first read's own 3 ms); after that, within 1 ms.
        let bound = if *t < T0 + 2 * S { 3 * MS } else { MS };
        assert!(
            (s.utc_ns - t).abs() < bound,
            "read placed {} ns off",
            s.utc_ns - t
        );
    }
    let off = sync.offset().unwrap();
    assert!((off - 250 * MS).abs() < MS, "offset {off}");
    assert!(
        sync.counters().offset_alarm,
        "250 ms is past the default 100 ms bound"
    );
}

#[test]
fn an_injected_offset_is_taken_out_before_matching() {
    // One stream, a read every 50 ms; the reader clock is 250 ms behind the host.
    let e = epc(3);
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    let mut events = Vec::new();
    let mut truth = Vec::new();
    for i in 0..200 {
        let t = T0 + i * 50 * MS + rng.gen_range(0..10_000) * US;
        let r = read(e, 1, 1, t - 250 * MS);
        events.push((t + rng.gen_range(300..2000) * US, Ev::Read(r)));
        truth.push(t);
    }
    let frames: Vec<i64> = (0..50).map(|i| T0 + 2 * S + i * 97 * MS).collect();
    events.extend(frames.iter().map(|&t| (t, Ev::Frame(t))));
    let mut sync = Synchronizer::new(SyncSettings::default(), vec![per_frame(false)]);
    let out = drive(&mut sync, events);
    for ((_, s), &t_c) in out.iter().zip(&frames) {
        let want = *truth.iter().min_by_key(|&&t| (t - t_c).abs()).unwrap();
        let [m] = s.reads.as_slice() else {
            panic!("one stream, one read: {:?}", s.reads)
        };
        let seen = m.read.first_seen_utc_us.unwrap() as i64 * US;
        assert_eq!(seen + 250 * MS, want / US * US, "frame at {}", t_c - T0);
        assert!((m.utc_ns - want).abs() < MS);
    }
    assert_eq!(out.len(), frames.len());
}

#[test]
fn a_read_that_comes_after_its_frame_went_out_is_late() {
    let (a, b) = (epc(4), epc(5));
    let settings = SyncSettings {
        max_wait_ns: 50 * MS,
        ..SyncSettings::default()
    };
    let mut sync = Synchronizer::new(settings, vec![per_frame(false)]);
    let mut out = Vec::new();
    sync.push_read(&read(a, 1, 1, T0), T0, &mut out);
    sync.push_read(&read(b, 1, 1, T0), T0, &mut out);
    let t_c = T0 + 100 * MS;
    sync.push_frame(frame(0, t_c), &mut out);
    sync.advance(t_c + 50 * MS, &mut out);
    assert_eq!(out.len(), 1, "released by the bounded wait");
    assert_eq!(sync.counters().released_by_timeout, 1);
    // a's next read, 20 ms after the frame: nearer than a's read 100 ms before it. Late.
    sync.push_read(&read(a, 1, 1, T0 + 120 * MS), T0 + 170 * MS, &mut out);
    assert_eq!(sync.counters().late_reads, 1);
    // b's next read, 200 ms after the frame: the frame was better served by b's read at T0.
    sync.push_read(&read(b, 1, 1, T0 + 300 * MS), T0 + 300 * MS, &mut out);
    assert_eq!(sync.counters().late_reads, 1);
    // A tag never seen before, read 10 ms after the frame: no frame could wait for it.
    sync.push_read(&read(epc(9), 1, 1, t_c + 10 * MS), T0 + 310 * MS, &mut out);
    assert_eq!(sync.counters().late_reads, 1);
    // The released sample had what was there: both reads at T0.
    let times: Vec<_> = out[0].1.reads.iter().map(|m| m.utc_ns).collect();
    assert_eq!(times, [T0, T0]);
}

#[test]
fn the_bounded_wait_releases_a_frame_when_an_antenna_goes_silent() {
    let e = epc(6);
    let settings = SyncSettings {
        max_wait_ns: 80 * MS,
        horizon_ns: 500 * MS,
        ..SyncSettings::default()
    };
    let mut sync = Synchronizer::new(settings, vec![per_frame(false)]);
    let mut out = Vec::new();
    // Both antennas every 40 ms until T0 + 1 s; then antenna 2 falls silent.
    let mut t = T0;
    while t <= T0 + S {
        sync.push_read(&read(e, 1, 1, t), t, &mut out);
        sync.push_read(&read(e, 2, 1, t), t, &mut out);
        sync.advance(t, &mut out);
        t += 40 * MS;
    }
    let t_c = T0 + S + 10 * MS;
    sync.push_frame(frame(0, t_c), &mut out);
    sync.advance(t_c, &mut out);
    // Antenna 1 goes on, past the frame.
    let mut t1 = T0 + S + 40 * MS;
    sync.push_read(&read(e, 1, 1, t1), t1, &mut out);
    sync.advance(t_c + 80 * MS - 1, &mut out);
    assert!(
        out.is_empty(),
        "antenna 2 is awaited until the wait expires"
    );
    sync.advance(t_c + 80 * MS, &mut out);
    assert_eq!(out.len(), 1);
    let c = sync.counters();
    assert_eq!((c.released_by_timeout, c.released_complete), (1, 0));
    // Nearest on antenna 1 (T0 + 1 s, 10 ms before), antenna 2's last read (10 ms before).
    let got: Vec<_> = out[0]
        .1
        .reads
        .iter()
        .map(|m| (m.read.antenna, m.utc_ns - t_c))
        .collect();
    assert_eq!(got, [(Some(1), -10 * MS), (Some(2), -10 * MS)]);
    // Past the horizon, antenna 2 is no longer awaited: frames go out complete.
    out.clear();
    while t1 < T0 + 2 * S {
        t1 += 40 * MS;
        sync.push_read(&read(e, 1, 1, t1), t1, &mut out);
        sync.advance(t1, &mut out);
    }
    let late_frame = T0 + S + 600 * MS;
    let before = sync.counters();
    sync.push_frame(frame(1, late_frame), &mut out);
    let c = sync.counters();
    assert_eq!(c.released_complete, before.released_complete + 1, "{c:?}");
    let (_, s) = out.last().unwrap();
    assert!(s.reads.iter().all(|m| m.read.antenna == Some(1)));
}

#[test]
fn filters_select_epcs_and_antennas() {
    let mine = Epc::from_hex("e2801170000002000000000a").unwrap();
    let other = Epc::from_hex("300833b2ddd9014000000001").unwrap();
    let subs = vec![
        Subscription {
            epcs: EpcFilter::from_hex_prefixes(["3008"]).unwrap(),
            antennas: None,
            mode: SyncMode::EveryRead,
        },
        Subscription {
            epcs: EpcFilter::from_hex_prefixes(["e2"]).unwrap(),
            antennas: Some(vec![2]),
            mode: SyncMode::PerFrame {
                same_channel: false,
            },
        },
        Subscription {
            epcs: EpcFilter::all(),
            antennas: Some(vec![1]),
            mode: SyncMode::EveryRead,
        },
    ];
    let mut sync = Synchronizer::new(SyncSettings::default(), subs);
    let mut out = Vec::new();
    let mut no_antenna = read(mine, 2, 1, T0 + 2 * MS);
    no_antenna.antenna = None;
    for r in [
        read(mine, 1, 1, T0),
        read(mine, 2, 1, T0),
        read(other, 1, 1, T0),
        read(other, 2, 1, T0),
        no_antenna,
    ] {
        sync.push_read(&r, T0 + MS, &mut out);
    }
    let every: Vec<_> = out
        .iter()
        .map(|(task, s)| (*task, s.reads[0].read.epc, s.reads[0].read.antenna))
        .collect();
    assert_eq!(
        every,
        [
            (2, mine, Some(1)),
            (0, other, Some(1)),
            (2, other, Some(1)),
            (0, other, Some(2)),
        ]
    );
    out.clear();
    sync.push_frame(frame(0, T0), &mut out);
    sync.flush(&mut out);
    let [(1, s)] = out.as_slice() else {
        panic!("one frame sample for task 1: {out:?}")
    };
    let got: Vec<_> = s
        .reads
        .iter()
        .map(|m| (m.read.epc, m.read.antenna))
        .collect();
    assert_eq!(got, [(mine, Some(2))]);
}

#[test]
fn too_many_waiting_frames_release_the_oldest() {
    let settings = SyncSettings {
        max_pending_frames: 2,
        ..SyncSettings::default()
    };
    let mut sync = Synchronizer::new(settings, vec![per_frame(false)]);
    let mut out = Vec::new();
    sync.push_read(&read(epc(7), 1, 1, T0), T0, &mut out);
    for i in 0..3 {
        sync.push_frame(frame(i, T0 + (i as i64 + 1) * 33 * MS), &mut out);
    }
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].1.utc_ns, T0 + 33 * MS);
    let c = sync.counters();
    assert_eq!((c.pending_overflow, c.pending_frames), (1, 2));
    sync.flush(&mut out);
    let times: Vec<_> = out.iter().map(|(_, s)| s.utc_ns - T0).collect();
    assert_eq!(times, [33 * MS, 66 * MS, 99 * MS]);
    assert_eq!(sync.counters().released_at_flush, 2);
}

#[test]
fn frames_without_streams_go_out_at_once_and_old_frames_are_counted() {
    let mut sync = Synchronizer::new(SyncSettings::default(), vec![per_frame(true)]);
    let mut out = Vec::new();
    sync.push_frame(frame(0, T0 + S), &mut out);
    assert_eq!(out.len(), 1);
    assert!(out[0].1.reads.is_empty());
    sync.push_frame(frame(1, T0), &mut out);
    assert_eq!(out.len(), 2);
    assert_eq!(sync.counters().frames_out_of_order, 1);
}

#[test]
fn reads_without_first_seen_sit_at_their_arrival() {
    let mut sync = Synchronizer::new(SyncSettings::default(), vec![every_read()]);
    let mut out = Vec::new();
    let mut r = read(epc(8), 1, 1, T0);
    r.first_seen_utc_us = None;
    sync.push_read(&r, T0 + 7 * MS, &mut out);
    // A FirstSeen past the year 2262 does not fit a Timestamp: arrival too.
    r.first_seen_utc_us = Some(u64::MAX / 2);
    sync.push_read(&r, T0 + 9 * MS, &mut out);
    let times: Vec<_> = out.iter().map(|(_, s)| s.utc_ns).collect();
    assert_eq!(times, [T0 + 7 * MS, T0 + 9 * MS]);
    let c = sync.counters();
    assert_eq!(
        (c.reads, c.reads_without_first_seen, c.offset_ns),
        (2, 2, None)
    );
}

#[test]
fn memory_stays_bounded_and_departed_tags_are_forgotten() {
    // 60 s; 20 tags read at ~10/s per antenna, each tag in the field for 10 s only.
    let mut rng = ChaCha8Rng::seed_from_u64(15);
    let settings = SyncSettings::default();
    let mut sync = Synchronizer::new(settings, vec![per_frame(true), every_read()]);
    let mut events = Vec::new();
    for tag in 0..20u32 {
        let enter = T0 + i64::from(tag) * 2500 * MS;
        for antenna in [1u16, 2] {
            let mut t = enter;
            while t < enter + 10 * S {
                events.push((t, Ev::Read(read(epc(tag), antenna, 1, t))));
                t += rng.gen_range(50..150) * MS;
            }
        }
    }
    events.extend((0..60 * 30).map(|i| {
        let t = T0 + i * S / 30;
        (t, Ev::Frame(t))
    }));
    events.sort_by_key(|e| e.0);
    let mut out = Vec::new();
    let mut most_stored = 0;
    let mut most_streams = 0;
    for (i, (at, ev)) in events.into_iter().enumerate() {
        match ev {
            Ev::Read(r) => sync.push_read(&r, at, &mut out),
            Ev::Frame(t) => sync.push_frame(frame(i as u64, t), &mut out),
        }
        sync.advance(at, &mut out);
        out.clear();
        let c = sync.counters();
        most_stored = most_stored.max(c.stored_reads);
        most_streams = most_streams.max(c.streams);
    }
    // At most 4 tags in the field at once (10 s stay, 2.5 s apart), 8 streams at ~10 reads/s;
    // a stream keeps horizon + max_wait + the GC period (about 2.25 s) and its newest read,
    // i.e. under 23 + 1 reads at 10/s, or 45 at the fastest 20/s.
    assert!(
        most_stored <= 8 * 46,
        "stored reads peaked at {most_stored}"
    );
    assert!(most_streams <= 2 * 6, "streams peaked at {most_streams}");
    let c = sync.counters();
    assert_eq!(
        c.streams, 0,
        "every tag left more than a horizon ago: {c:?}"
    );
    assert_eq!(c.history_overflow, 0);
    // The counter matches the histories.
    assert_eq!(c.stored_reads, 0);
}

#[test]
fn settings_out_of_range_are_named() {
    let bad = SyncSettings {
        max_wait_ns: -1,
        horizon_ns: 0,
        max_pending_frames: 0,
        offset_bin_ns: 10,
        ..SyncSettings::default()
    };
    let keys: Vec<_> = bad
        .validate()
        .unwrap_err()
        .into_iter()
        .map(|e| e.key)
        .collect();
    // A 10 ns bin also makes the 20 s window far more than MAX_BINS bins.
    assert_eq!(
        keys,
        [
            "max_wait_ns",
            "horizon_ns",
            "max_pending_frames",
            "offset_bin_ns",
            "offset_window_ns"
        ]
    );
    assert!(SyncSettings::default().validate().is_ok());
    // Still usable: brought into range.
    let sync = Synchronizer::new(bad, vec![]);
    assert_eq!(sync.settings().horizon_ns, 1);
}

#[test]
fn settings_and_subscriptions_deserialise_from_toml() {
    let s: SyncSettings = toml::from_str("max_wait_ns = 5\n").unwrap();
    assert_eq!(s.max_wait_ns, 5);
    assert_eq!(s.horizon_ns, SyncSettings::default().horizon_ns);
    assert!(toml::from_str::<SyncSettings>("max_wait = 5\n").is_err());
    let sub: Subscription = toml::from_str(
        "epcs = [\"3008\"]\nantennas = [1, 2]\nmode = { per_frame = { same_channel = true } }\n",
    )
    .unwrap();
    assert_eq!(sub.mode, SyncMode::PerFrame { same_channel: true });
    assert!(sub.covers(&epc(1), Some(2)));
    assert!(!sub.covers(&epc(1), Some(3)));
    let sub: Subscription = toml::from_str("mode = \"every_read\"\n").unwrap();
    assert_eq!(sub.mode, SyncMode::EveryRead);
    assert!(toml::from_str::<Subscription>("epcs = [\"xy\"]\nmode = \"every_read\"\n").is_err());
}

#[test]
fn every_read_only_streams_are_forgotten_too() {
    let mut sync = Synchronizer::new(SyncSettings::default(), vec![every_read()]);
    let mut out = Vec::new();
    for i in 0..50u32 {
        let t = T0 + i64::from(i) * 100 * MS;
        sync.push_read(&read(epc(i), 1, 1, t), t, &mut out);
        sync.advance(t, &mut out);
    }
    assert_eq!(out.len(), 50);
    assert_eq!(
        sync.counters().stored_reads,
        0,
        "nothing kept without PerFrame tasks"
    );
    // 5 s of tags, each read once: only those of the last ~2.25 s (+ GC period) are tracked.
    let streams = sync.counters().streams;
    assert!((1..=35).contains(&streams), "{streams} streams tracked");
}

mod hostile_input {
    use super::*;
    use proptest::prelude::*;

    #[derive(Debug, Clone)]
    enum Op {
        Read {
            tag: u32,
            antenna: Option<u16>,
            channel: Option<u16>,
            first_seen_us: Option<u64>,
            arrival: i64,
        },
        Frame(i64),
        Advance(i64),
    }

    fn any_time() -> impl Strategy<Value = i64> {
        prop_oneof![
            Just(i64::MIN),
            Just(i64::MAX),
            Just(0i64),
            (T0..T0 + 5 * S),
            any::<i64>(),
        ]
    }

    fn op() -> impl Strategy<Value = Op> {
        prop_oneof![
            6 => (
                0u32..6,
                prop::option::of(0u16..4),
                prop::option::of(0u16..4),
                prop::option::of(prop_oneof![
                    Just(u64::MAX),
                    Just(0u64),
                    ((T0 / US) as u64..((T0 + 5 * S) / US) as u64),
                    any::<u64>(),
                ]),
                any_time(),
            )
                .prop_map(|(tag, antenna, channel, first_seen_us, arrival)| Op::Read {
                    tag,
                    antenna,
                    channel,
                    first_seen_us,
                    arrival,
                }),
            2 => any_time().prop_map(Op::Frame),
            2 => any_time().prop_map(Op::Advance),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

        /// Any order, any times (extremes included): no panic, and each PerFrame task
        /// releases every frame exactly once, in its time order or counted as out of order.
        #[test]
        fn every_frame_goes_out_once_per_task(ops in prop::collection::vec(op(), 0..200)) {
            let settings = SyncSettings {
                max_pending_frames: 8,
                max_reads_per_stream: 16,
                max_streams: 10,
                ..SyncSettings::default()
            };
            let subs = vec![per_frame(true), every_read(), per_frame(false)];
            let mut sync = Synchronizer::new(settings, subs);
            let mut out = Vec::new();
            let mut frames = 0u64;
            for o in &ops {
                match o {
                    Op::Read { tag, antenna, channel, first_seen_us, arrival } => {
                        let mut r = read(epc(*tag), 1, 1, 0);
                        r.antenna = *antenna;
                        r.channel_index = *channel;
                        r.first_seen_utc_us = *first_seen_us;
                        sync.push_read(&r, *arrival, &mut out);
                    }
                    Op::Frame(t) => {
                        sync.push_frame(frame(frames, *t), &mut out);
                        frames += 1;
                    }
                    Op::Advance(t) => sync.advance(*t, &mut out),
                }
            }
            sync.flush(&mut out);
            for task in [0usize, 2] {
                let mut got: Vec<u64> = out
                    .iter()
                    .filter(|(k, _)| *k == task)
                    .map(|(_, s)| s.frame.as_ref().unwrap().index)
                    .collect();
                got.sort_unstable();
                prop_assert_eq!(got, (0..frames).collect::<Vec<_>>());
            }
            let c = sync.counters();
            prop_assert_eq!(c.pending_frames, 0);
            prop_assert_eq!(
                c.released_complete + c.released_by_timeout + c.released_at_flush
                    + c.pending_overflow + c.frames_out_of_order,
                2 * frames
            );
            let kept: u64 = c.stored_reads;
            prop_assert!(kept <= 10 * 16);
        }
    }
}

#[test]
fn reads_outside_every_subscription_are_counted_not_lost_in_silence() {
    let mut sub = every_read();
    sub.antennas = Some(vec![1, 2]);
    let mut frames = per_frame(false);
    frames.antennas = Some(vec![1]);
    let mut sync = Synchronizer::new(SyncSettings::default(), vec![sub, frames]);
    let mut out = Vec::new();
    for (i, antenna) in [1u16, 2, 3, 4, 3, 1].into_iter().enumerate() {
        let t = T0 + i as i64 * MS;
        sync.push_read(&read(epc(1), antenna, 1, t), t, &mut out);
    }
    assert_eq!(out.len(), 3, "the reads on antennas 1 and 2 passed on");
    assert_eq!(sync.counters().reads_out_of_scope, 3, "antennas 3, 4, 3");
    assert_eq!(sync.counters().reads, 6);
}

#[test]
fn reads_and_frames_get_every_read_and_every_frame_at_once() {
    let sub = Subscription {
        epcs: EpcFilter::all(),
        antennas: Some(vec![1]),
        mode: SyncMode::ReadsAndFrames,
    };
    let mut sync = Synchronizer::new(SyncSettings::default(), vec![sub, per_frame(false)]);
    let events = vec![
        (T0, Ev::Frame(T0)),
        (T0 + MS, Ev::Read(read(epc(1), 1, 1, T0 + MS))),
        (T0 + 2 * MS, Ev::Read(read(epc(1), 2, 1, T0 + 2 * MS))),
        (T0 + 33 * MS, Ev::Frame(T0 + 33 * MS)),
    ];
    let out = drive(&mut sync, events);
    let mine: Vec<_> = out
        .iter()
        .filter(|(k, _)| *k == 0)
        .map(|(_, s)| s)
        .collect();
    // Frame, the antenna-1 read (antenna 2 is out of its scope), frame: in push order.
    assert_eq!(mine.len(), 3, "{mine:?}");
    assert!(mine[0].frame.is_some() && mine[0].reads.is_empty());
    assert_eq!(mine[0].utc_ns, T0);
    assert!(mine[1].frame.is_none() && mine[1].reads.len() == 1);
    assert_eq!(mine[1].reads[0].read.antenna, Some(1));
    assert_eq!(mine[2].utc_ns, T0 + 33 * MS);
    // The PerFrame task still gets its two frames.
    assert_eq!(out.iter().filter(|(k, _)| *k == 1).count(), 2);
}
