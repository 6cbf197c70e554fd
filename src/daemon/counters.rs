//! The daemon's counters: every drop, late sample and restart is counted here
//! (`shared/docs/DESIGN.md`, "Actors") and reported on the status service. Atomics, written by
//! the actors that see the event and read by the status loop; nothing else is shared between
//! actors.

use std::sync::atomic::{AtomicBool, AtomicI64, AtomicU64, Ordering};

use crate::results::{TaskHealth, TaskState};

/// Antenna ports counted separately (the R420 has 4; LLRP allows more, which count in the last).
pub const COUNTED_PORTS: usize = 8;

/// Counters of one task actor.
#[derive(Debug, Default)]
pub struct TaskCounters {
    /// Samples received.
    pub samples: AtomicU64,
    /// Samples dropped because the task's inbox was full.
    pub lag_drops: AtomicU64,
    /// Results handed to the publisher.
    pub results: AtomicU64,
    /// Restarts after a failure.
    pub restarts: AtomicU64,
    /// [`TaskState`] as a number (see [`state_code`]).
    pub state: AtomicU64,
}

/// [`TaskState`] as stored in [`TaskCounters::state`].
pub fn state_code(s: TaskState) -> u64 {
    match s {
        TaskState::Starting => 0,
        TaskState::Running => 1,
        TaskState::Waiting => 2,
        TaskState::Restarting => 3,
        TaskState::Stopped => 4,
    }
}

/// The inverse of [`state_code`]; unknown codes read as `Stopped`.
pub fn state_from_code(c: u64) -> TaskState {
    match c {
        0 => TaskState::Starting,
        1 => TaskState::Running,
        2 => TaskState::Waiting,
        3 => TaskState::Restarting,
        _ => TaskState::Stopped,
    }
}

impl TaskCounters {
    /// Sets the state.
    pub fn set_state(&self, s: TaskState) {
        self.state.store(state_code(s), Ordering::Relaxed);
    }

    /// A snapshot as [`TaskHealth`].
    pub fn health(&self, task: u16, kind: &str) -> TaskHealth {
        TaskHealth {
            task,
            kind: kind.to_owned(),
            state: state_from_code(self.state.load(Ordering::Relaxed)),
            samples: self.samples.load(Ordering::Relaxed),
            lag_drops: self.lag_drops.load(Ordering::Relaxed),
            results: self.results.load(Ordering::Relaxed),
            restarts: self.restarts.load(Ordering::Relaxed),
            self_calibration: None,
            vo: None,
        }
    }
}

/// Counters of the whole graph.
#[derive(Debug, Default)]
pub struct Counters {
    /// Reads received from the reader (or the capture), per antenna port (index 0 = port 1;
    /// reads without an antenna and ports past [`COUNTED_PORTS`] count in the last slot).
    pub reads_by_port: [AtomicU64; COUNTED_PORTS],
    /// Frames received.
    pub frames: AtomicU64,
    /// Reads dropped: the sync inbox was full.
    pub reads_dropped: AtomicU64,
    /// Frames dropped: the camera's sequence gaps and a full sync inbox.
    pub frames_dropped: AtomicU64,
    /// Reads that came after their frame was released (from the sync actor).
    pub late_reads: AtomicU64,
    /// Reads no task subscribes to: an antenna or EPC outside every task's scope (from the
    /// sync actor).
    pub reads_out_of_scope: AtomicU64,
    /// Source restarts: reader reconnects and camera reopens.
    pub source_restarts: AtomicU64,
    /// Results the publisher dropped (its queue was full).
    pub publish_drops: AtomicU64,
    /// The reader session is up.
    pub reader_connected: AtomicBool,
    /// The camera delivers frames.
    pub camera_up: AtomicBool,
    /// A task runs on example calibration (set once at start).
    pub example_calibration: AtomicBool,
    /// The reader-minus-host clock offset estimate, ns ([`i64::MIN`] = none yet).
    pub clock_offset_ns: AtomicI64,
    /// Bumped by the sync actor on every turn of its loop (also when idle): the watchdog's
    /// proof that the graph is alive.
    pub heartbeat: AtomicU64,
}

impl Counters {
    /// All zero, no offset yet.
    pub fn new() -> Self {
        let c = Self::default();
        c.clock_offset_ns.store(i64::MIN, Ordering::Relaxed);
        c
    }

    /// Counts one read from antenna `port` (1-based).
    pub fn count_read(&self, port: Option<u16>) {
        let slot = match port {
            Some(p) if p >= 1 && usize::from(p) <= COUNTED_PORTS => usize::from(p) - 1,
            _ => COUNTED_PORTS - 1,
        };
        self.reads_by_port[slot].fetch_add(1, Ordering::Relaxed);
    }

    /// Reads so far per port.
    pub fn reads_per_port(&self) -> [u64; COUNTED_PORTS] {
        std::array::from_fn(|i| self.reads_by_port[i].load(Ordering::Relaxed))
    }

    /// The clock offset estimate, when there is one.
    pub fn clock_offset(&self) -> Option<i64> {
        match self.clock_offset_ns.load(Ordering::Relaxed) {
            i64::MIN => None,
            v => Some(v),
        }
    }
}

/// Rates from two snapshots of a monotone counter taken `dt_ns` apart (0 when `dt_ns` ≤ 0).
pub fn rate_per_s(before: u64, after: u64, dt_ns: i64) -> f64 {
    if dt_ns <= 0 {
        return 0.0;
    }
    after.saturating_sub(before) as f64 * 1e9 / dt_ns as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_count_per_port_and_overflow_slot() {
        let c = Counters::new();
        c.count_read(Some(1));
        c.count_read(Some(2));
        c.count_read(Some(2));
        c.count_read(None);
        c.count_read(Some(99));
        let r = c.reads_per_port();
        assert_eq!(r[0], 1);
        assert_eq!(r[1], 2);
        assert_eq!(r[COUNTED_PORTS - 1], 2);
        assert_eq!(c.clock_offset(), None);
    }

    #[test]
    fn rates() {
        assert_eq!(rate_per_s(10, 40, 500_000_000), 60.0);
        assert_eq!(rate_per_s(10, 5, 1), 0.0);
        assert_eq!(rate_per_s(0, 5, 0), 0.0);
    }

    #[test]
    fn state_codes_round_trip() {
        for s in [
            TaskState::Starting,
            TaskState::Running,
            TaskState::Waiting,
            TaskState::Restarting,
            TaskState::Stopped,
        ] {
            assert_eq!(state_from_code(state_code(s)), s);
        }
    }
}
