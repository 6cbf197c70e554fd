//! Camera time to UTC (`shared/docs/DESIGN.md`, "Time": V4L2 buffer timestamps are
//! `CLOCK_MONOTONIC`; convert with a measured monotonic-to-realtime offset, at the source).
//! No thesis equation; the conversion is
//!
//! ```text
//! utc = t_monotonic + (t_realtime - t_monotonic)
//! ```
//!
//! where the offset in brackets is measured by reading the monotonic clock, the realtime clock
//! and the monotonic clock again ([`Bracket`]): the realtime read happened somewhere between
//! the two monotonic reads, so taking their midpoint errs by at most half the bracket's width.
//! Of a few tries the tightest bracket wins (a preemption between reads widens a bracket; it
//! cannot narrow one). The offset is re-measured periodically ([`OffsetTracker`]), so a step
//! of the realtime clock (NTP, an operator) is followed within one period, and counted.
//!
//! [`SystemClocks`] is the only code of the camera source that reads the host's clocks
//! (`clippy.toml` forbids `rustix::time::clock_gettime` elsewhere).

use std::sync::Arc;
use std::time::Duration;

use crate::model::Timestamp;

/// How many brackets a measurement takes; the tightest is kept.
pub const MEASURE_TRIES: usize = 5;
/// A re-measured offset that differs from the previous one by more than this is a step of the
/// realtime clock (logged and counted), not jitter.
pub const STEP_THRESHOLD_NS: i64 = 1_000_000;

/// The two host clocks the conversion needs, injected so that tests fix them.
pub trait Clocks: Send + Sync {
    /// `CLOCK_MONOTONIC`, ns (the V4L2 buffer timestamps' clock).
    fn monotonic_ns(&self) -> i64;
    /// `CLOCK_REALTIME`, ns since the Unix epoch (UTC).
    fn realtime_ns(&self) -> i64;
}

/// The host's clocks, through `clock_gettime`.
#[derive(Debug, Clone, Copy, Default)]
pub struct SystemClocks;

fn ns_of(t: rustix::time::Timespec) -> i64 {
    t.tv_sec
        .saturating_mul(1_000_000_000)
        .saturating_add(t.tv_nsec)
}

impl Clocks for SystemClocks {
    fn monotonic_ns(&self) -> i64 {
        #[allow(clippy::disallowed_methods)] // this is the camera source's clock
        let t = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
        ns_of(t)
    }

    fn realtime_ns(&self) -> i64 {
        #[allow(clippy::disallowed_methods)] // this is the camera source's clock
        let t = rustix::time::clock_gettime(rustix::time::ClockId::Realtime);
        ns_of(t)
    }
}

/// One bracketed read: monotonic, realtime, monotonic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Bracket {
    /// Monotonic read before the realtime read, ns.
    pub before_ns: i64,
    /// The realtime read, ns since the epoch.
    pub realtime_ns: i64,
    /// Monotonic read after, ns.
    pub after_ns: i64,
}

impl Bracket {
    /// Reads the three clocks in order.
    pub fn read(clocks: &dyn Clocks) -> Self {
        let before_ns = clocks.monotonic_ns();
        let realtime_ns = clocks.realtime_ns();
        let after_ns = clocks.monotonic_ns();
        Self {
            before_ns,
            realtime_ns,
            after_ns,
        }
    }

    /// The bracket's width, ns (`None` if the monotonic clock went backwards).
    pub fn width_ns(&self) -> Option<i64> {
        self.after_ns
            .checked_sub(self.before_ns)
            .filter(|w| *w >= 0)
    }

    /// The offset this bracket gives: realtime minus the monotonic midpoint.
    pub fn offset(&self) -> Option<ClockOffset> {
        let w = self.width_ns()?;
        let mid = self.before_ns.checked_add(w / 2)?;
        Some(ClockOffset {
            offset_ns: self.realtime_ns.checked_sub(mid)?,
            uncertainty_ns: w - w / 2,
            measured_at_ns: self.after_ns,
        })
    }
}

/// A measured realtime-minus-monotonic offset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct ClockOffset {
    /// `CLOCK_REALTIME - CLOCK_MONOTONIC`, ns.
    pub offset_ns: i64,
    /// At most this far from the true offset, ns (half the bracket).
    pub uncertainty_ns: i64,
    /// When it was measured, monotonic ns.
    pub measured_at_ns: i64,
}

impl ClockOffset {
    /// The UTC instant of monotonic time `monotonic_ns` (saturating).
    pub fn to_utc(&self, monotonic_ns: i64) -> Timestamp {
        monotonic_ns.saturating_add(self.offset_ns)
    }
}

/// The offset of the tightest valid bracket (`None` when none is valid).
pub fn tightest(brackets: &[Bracket]) -> Option<ClockOffset> {
    brackets
        .iter()
        .filter_map(Bracket::offset)
        .min_by_key(|o| o.uncertainty_ns)
}

/// Measures the offset from [`MEASURE_TRIES`] brackets. Should every bracket be invalid (a
/// monotonic clock that went backwards, which a real one never does), the last one is used
/// with its realtime read taken at its `after` read, and an uncertainty of `i64::MAX`.
pub fn measure(clocks: &dyn Clocks) -> ClockOffset {
    let brackets: Vec<Bracket> = (0..MEASURE_TRIES).map(|_| Bracket::read(clocks)).collect();
    tightest(&brackets).unwrap_or_else(|| {
        let b = brackets
            .last()
            .copied()
            .unwrap_or_else(|| Bracket::read(clocks));
        ClockOffset {
            offset_ns: b.realtime_ns.saturating_sub(b.after_ns),
            uncertainty_ns: i64::MAX,
            measured_at_ns: b.after_ns,
        }
    })
}

/// Converts monotonic times to UTC, re-measuring the offset every `period` (of monotonic time)
/// and counting realtime steps ([`STEP_THRESHOLD_NS`]).
pub struct OffsetTracker {
    clocks: Arc<dyn Clocks>,
    period_ns: i64,
    current: ClockOffset,
    steps: u64,
}

impl OffsetTracker {
    /// Measures the offset now; re-measures every `period`.
    pub fn new(clocks: Arc<dyn Clocks>, period: Duration) -> Self {
        let current = measure(clocks.as_ref());
        Self {
            clocks,
            period_ns: i64::try_from(period.as_nanos()).unwrap_or(i64::MAX),
            current,
            steps: 0,
        }
    }

    /// The offset in force.
    pub fn offset(&self) -> ClockOffset {
        self.current
    }

    /// Realtime steps seen so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Re-measures if a period has passed since the last measurement. Returns whether the
    /// offset stepped.
    pub fn refresh(&mut self) -> bool {
        let now = self.clocks.monotonic_ns();
        if now.saturating_sub(self.current.measured_at_ns) < self.period_ns {
            return false;
        }
        let next = measure(self.clocks.as_ref());
        let moved = next.offset_ns.saturating_sub(self.current.offset_ns);
        let stepped = moved.saturating_abs() > STEP_THRESHOLD_NS;
        if stepped {
            self.steps += 1;
            tracing::info!(
                step_ns = moved,
                "the realtime clock stepped; camera times follow from now on"
            );
        }
        self.current = next;
        stepped
    }

    /// The UTC instant of monotonic time `monotonic_ns`, with the offset refreshed first.
    pub fn to_utc(&mut self, monotonic_ns: i64) -> Timestamp {
        self.refresh();
        self.current.to_utc(monotonic_ns)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicI64, AtomicUsize, Ordering};
    use std::sync::Mutex;

    /// Clocks that return scripted monotonic reads, and a realtime clock that reads
    /// `true_offset + t` where `t` is a scripted "true monotonic instant" of the realtime read.
    struct Scripted {
        mono: Mutex<Vec<i64>>,
        real_at: Mutex<Vec<i64>>,
        offset: AtomicI64,
        reads: AtomicUsize,
    }

    impl Scripted {
        fn new(offset: i64, mono: &[i64], real_at: &[i64]) -> Self {
            Self {
                mono: Mutex::new(mono.iter().rev().copied().collect()),
                real_at: Mutex::new(real_at.iter().rev().copied().collect()),
                offset: AtomicI64::new(offset),
                reads: AtomicUsize::new(0),
            }
        }
    }

    impl Clocks for Scripted {
        fn monotonic_ns(&self) -> i64 {
            self.reads.fetch_add(1, Ordering::SeqCst);
            self.mono.lock().unwrap().pop().expect("script ran out")
        }
        fn realtime_ns(&self) -> i64 {
            let t = self.real_at.lock().unwrap().pop().expect("script ran out");
            self.offset.load(Ordering::SeqCst) + t
        }
    }

    const OFFSET: i64 = 1_700_000_000_000_000_000;

    #[test]
    fn the_tightest_bracket_wins_and_is_within_its_uncertainty() {
        // Five brackets; the realtime read sits off-centre in the wide ones (a preemption after
        // it), which would bias a plain average. True offset: OFFSET.
        let mono = [
            1_000, 21_000, // 20 µs wide, realtime read at 1 100 (near the start)
            30_000, 30_400, // 400 ns: the tightest, realtime read at 30 250
            40_000, 45_000, //
            50_000, 50_900, //
            60_000, 90_000,
        ];
        let real_at = [1_100, 30_250, 44_000, 50_100, 61_000];
        let clocks = Scripted::new(OFFSET, &mono, &real_at);
        let o = measure(&clocks);
        assert_eq!(clocks.reads.load(Ordering::SeqCst), 2 * MEASURE_TRIES);
        assert_eq!(o.uncertainty_ns, 200);
        assert_eq!(o.measured_at_ns, 30_400);
        // Midpoint 30 200; the read happened at 30 250: 50 ns off, inside the 200 ns bound.
        assert_eq!(o.offset_ns, OFFSET + 50);
        assert!((o.offset_ns - OFFSET).abs() <= o.uncertainty_ns);
        // Conversion: monotonic 5 s is OFFSET + 5 s (+ the 50 ns error).
        assert_eq!(o.to_utc(5_000_000_000), OFFSET + 5_000_000_050);
    }

    #[test]
    fn a_bracket_whose_monotonic_reads_go_backwards_is_ignored() {
        let bad = Bracket {
            before_ns: 10,
            realtime_ns: 5,
            after_ns: 9,
        };
        assert_eq!(bad.offset(), None);
        let good = Bracket {
            before_ns: 100,
            realtime_ns: OFFSET + 150,
            after_ns: 200,
        };
        assert_eq!(tightest(&[bad, good]).unwrap().offset_ns, OFFSET);
        assert_eq!(tightest(&[bad]), None);
    }

    /// Monotonic time that advances 10 ns per read; the realtime read happens 5 ns after the
    /// monotonic read before it (the bracket's midpoint): realtime = offset + that instant.
    struct Ticking {
        mono: AtomicI64,
        offset: AtomicI64,
    }

    impl Clocks for Ticking {
        fn monotonic_ns(&self) -> i64 {
            self.mono.fetch_add(10, Ordering::SeqCst)
        }
        fn realtime_ns(&self) -> i64 {
            self.offset.load(Ordering::SeqCst) + self.mono.load(Ordering::SeqCst) - 5
        }
    }

    #[test]
    fn a_realtime_step_is_followed_after_the_next_remeasure_and_counted() {
        let clocks = Arc::new(Ticking {
            mono: AtomicI64::new(1_000_000_000),
            offset: AtomicI64::new(OFFSET),
        });
        let mut t = OffsetTracker::new(clocks.clone(), Duration::from_secs(1));
        // The true offset: the realtime read sits at the bracket's midpoint.
        assert_eq!(t.offset().offset_ns, OFFSET);
        assert_eq!(t.to_utc(1_500_000_000), OFFSET + 1_500_000_000);
        // NTP steps the realtime clock back 2 s; within the period the old offset holds.
        clocks
            .offset
            .store(OFFSET - 2_000_000_000, Ordering::SeqCst);
        assert_eq!(t.to_utc(1_500_000_000), OFFSET + 1_500_000_000);
        assert_eq!(t.steps(), 0);
        // A second of monotonic time later, the tracker re-measures and follows.
        clocks.mono.fetch_add(1_000_000_000, Ordering::SeqCst);
        assert_eq!(
            t.to_utc(2_600_000_000),
            OFFSET - 2_000_000_000 + 2_600_000_000
        );
        assert_eq!(t.steps(), 1);
        // Re-measuring without a step does not count one.
        clocks.mono.fetch_add(1_000_000_000, Ordering::SeqCst);
        assert!(!t.refresh());
        assert_eq!(t.steps(), 1);
    }

    #[test]
    fn the_system_clocks_give_an_offset_near_the_epoch_distance() {
        // CLOCK_REALTIME is decades past the epoch; CLOCK_MONOTONIC counts from boot. The offset
        // is then positive and after 2020 (1.58e18 ns); its bracket is far below a second.
        let o = measure(&SystemClocks);
        assert!(o.offset_ns > 1_577_836_800_000_000_000, "{o:?}");
        assert!(o.uncertainty_ns < 1_000_000_000, "{o:?}");
    }
}
