//! The `status` service's content: rates from the difference of two counter snapshots, plus
//! the counters themselves and each task's health (`issues` #4, "Publishing").

use std::sync::atomic::Ordering;

use super::counters::{rate_per_s, Counters, TaskCounters, COUNTED_PORTS};
use crate::model::Timestamp;
use crate::results::{Status, TaskId};

/// What the last status was computed from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Snapshot {
    /// When it was taken (host clock).
    pub utc_ns: Timestamp,
    /// Reads per port so far.
    pub reads: [u64; COUNTED_PORTS],
    /// Frames so far.
    pub frames: u64,
}

impl Snapshot {
    /// The counters as they are at `utc_ns`.
    pub fn take(counters: &Counters, utc_ns: Timestamp) -> Self {
        Self {
            utc_ns,
            reads: counters.reads_per_port(),
            frames: counters.frames.load(Ordering::Relaxed),
        }
    }
}

/// The status at `now`, with rates over the interval since `prev`; returns the new snapshot
/// for the next call. `reads_per_s` lists the ports up to the highest one with any reads (at
/// least `min_ports`).
pub fn status(
    counters: &Counters,
    tasks: &[(TaskId, String, std::sync::Arc<TaskCounters>)],
    started_ns: Timestamp,
    prev: &Snapshot,
    now: Timestamp,
    min_ports: usize,
) -> (Status, Snapshot) {
    let snap = Snapshot::take(counters, now);
    let dt = now.saturating_sub(prev.utc_ns);
    let used = snap
        .reads
        .iter()
        .rposition(|&n| n > 0)
        .map_or(0, |i| i + 1)
        .max(min_ports.min(COUNTED_PORTS));
    let reads_per_s = (0..used)
        .map(|i| rate_per_s(prev.reads[i], snap.reads[i], dt))
        .collect();
    let status = Status {
        utc_ns: now,
        uptime_ns: now.saturating_sub(started_ns),
        reads_per_s,
        frames_per_s: rate_per_s(prev.frames, snap.frames, dt),
        clock_offset_ns: counters.clock_offset(),
        reader_connected: counters.reader_connected.load(Ordering::Relaxed),
        camera_up: counters.camera_up.load(Ordering::Relaxed),
        reads_dropped: counters.reads_dropped.load(Ordering::Relaxed),
        frames_dropped: counters.frames_dropped.load(Ordering::Relaxed),
        late_reads: counters.late_reads.load(Ordering::Relaxed),
        source_restarts: counters.source_restarts.load(Ordering::Relaxed),
        example_calibration: counters.example_calibration.load(Ordering::Relaxed),
        tasks: tasks
            .iter()
            .map(|(id, kind, c)| c.health(*id, kind))
            .collect(),
    };
    (status, snap)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn rates_over_the_interval_and_counters_as_they_are() {
        let c = Counters::new();
        let t0 = 1_000_000_000;
        let prev = Snapshot::take(&c, t0);
        for _ in 0..30 {
            c.count_read(Some(1));
        }
        for _ in 0..10 {
            c.count_read(Some(2));
        }
        c.frames.fetch_add(15, Ordering::Relaxed);
        c.late_reads.store(3, Ordering::Relaxed);
        c.clock_offset_ns.store(-250_000_000, Ordering::Relaxed);
        let tc = Arc::new(TaskCounters::default());
        tc.samples.store(7, Ordering::Relaxed);
        let tasks = vec![(0u16, "reads".to_string(), tc)];
        let (s, snap) = status(&c, &tasks, 0, &prev, t0 + 500_000_000, 1);
        assert_eq!(s.reads_per_s, vec![60.0, 20.0]);
        assert_eq!(s.frames_per_s, 30.0);
        assert_eq!(s.late_reads, 3);
        assert_eq!(s.clock_offset_ns, Some(-250_000_000));
        assert_eq!(s.uptime_ns, t0 + 500_000_000);
        assert_eq!(s.tasks[0].samples, 7);
        // The next interval starts from the new snapshot: nothing new, zero rates.
        let (s2, _) = status(&c, &tasks, 0, &snap, t0 + 1_500_000_000, 1);
        assert_eq!(s2.reads_per_s, vec![0.0, 0.0]);
        // No reads at all: still `min_ports` entries.
        let empty = Counters::new();
        let (s3, _) = status(&empty, &[], 0, &Snapshot::take(&empty, 0), 1, 2);
        assert_eq!(s3.reads_per_s, vec![0.0, 0.0]);
    }
}
