//! The reader-minus-host clock offset, estimated from when reads were seen (reader clock) and
//! when their reports arrived (host clock), by minimum-delay filtering as NTP does
//! (`shared/docs/DESIGN.md`, "Time"). It puts the reader's `FirstSeenTimestampUTC` on the host
//! timeline that thesis Eq. 3.37 matches frames against (thesis Sec. 3.4.4 relies on NTP for
//! that common baseline; this measures how well it holds).
//!
//! # Model
//! A read seen at reader time `r` reaches the host at `a = r − θ(a) + d`, where `θ` is the
//! reader-minus-host offset and `d ≥ 0` the delay: the report's wait for its batch (reports
//! every N tags), the reader's processing, the network. So `y = r − a = θ − d ≤ θ`: every
//! sample lies on or below the offset, and the ones with the least delay lie closest to it.
//!
//! # Estimator
//! Samples go into bins of [`OffsetSettings::bin_ns`] of arrival time; each bin keeps only its
//! largest `y` (its least-delayed read: the last read of a batch, a report that met an idle
//! network). Over the bins of the last [`OffsetSettings::window_ns`] a line `θ(t) = θ₀ + s·t`
//! is fitted robustly: `s` is the Theil–Sen slope (median of the pairwise slopes between bin
//! maxima, clamped to ±[`OffsetSettings::max_drift_ppm`]) and `θ₀` the median of the bins'
//! residuals. The slope follows clock drift (50 ppm is 1 ms in 20 s, which a flat windowed
//! maximum would lose); the medians make one bad bin harmless: a bin whose every report was
//! held up (a network stall) sits low, a read with a corrupt, too-late timestamp sits high, and
//! neither moves a median. The fit is redone when a bin closes (once per `bin_ns` of data);
//! until the first bin has closed, the estimate is the open bin's maximum.
//!
//! # Limits
//! A delay every report shares (the reader's fixed processing time, the network's minimum)
//! cannot be told apart from the offset with one-way timing: it is absorbed into the estimate
//! and moves the host timeline by that much (a few hundred µs on a LAN). With few reads per
//! bin the bin maxima carry more delay, and the estimate sits lower by the median of the bins'
//! smallest delays; at the thesis' read rates (Sec. 3.4.5: 40 tags, 0.08 s per read per tag,
//! i.e. ~500 reads per 1 s bin) that is the network's minimum. A step of the reader's clock is
//! followed once it holds in more than half the window's bins.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::model::Timestamp;
use crate::stats::median;

/// How the offset is estimated; see the module docs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OffsetSettings {
    /// How far back samples count, ns of arrival time (default 20 s).
    pub window_ns: i64,
    /// Width of one bin, ns (default 1 s). The window holds `window_ns / bin_ns` bins.
    pub bin_ns: i64,
    /// Largest clock drift believed, ppm (default 500; quartz is ±50, an NTP-slewed clock
    /// ±500): the fitted slope is clamped to it.
    pub max_drift_ppm: f64,
    /// The alarm is raised when the estimate's magnitude exceeds this, ns (default 100 ms).
    pub alarm_bound_ns: i64,
}

impl Default for OffsetSettings {
    fn default() -> Self {
        Self {
            window_ns: 20_000_000_000,
            bin_ns: 1_000_000_000,
            max_drift_ppm: 500.0,
            alarm_bound_ns: 100_000_000,
        }
    }
}

/// Most bins a window may hold (`window_ns / bin_ns`): bounds the memory and the fit's work
/// (the Theil–Sen fit is quadratic in the bins).
pub const MAX_BINS: i64 = 120;

/// One bin of arrival time: its largest `y = reader − arrival` and where that sample arrived.
#[derive(Debug, Clone, Copy)]
struct Bin {
    index: i64,
    max_y: i64,
    at: Timestamp,
}

/// The fitted line `θ(t) = y_ref + a + b·(t − t_ref)`, in ns, kept relative to one bin so that
/// the f64 arithmetic works on small numbers.
#[derive(Debug, Clone, Copy)]
struct Line {
    t_ref: Timestamp,
    y_ref: i64,
    a: f64,
    b: f64,
}

/// Reader-minus-host clock offset estimator (minimum-delay filtering over a sliding window of
/// arrival time, robust line fit for drift); see the module docs.
#[derive(Debug, Clone)]
pub struct ClockOffsetEstimator {
    settings: OffsetSettings,
    bins_in_window: i64,
    bins: VecDeque<Bin>,
    line: Option<Line>,
    newest_arrival: Option<Timestamp>,
    samples: u64,
    scratch: Vec<f64>,
}

impl ClockOffsetEstimator {
    /// An estimator with no samples. Settings out of range are brought into range (a bin of at
    /// least 1 µs, at most [`MAX_BINS`] bins, a drift bound ≥ 0); [`OffsetSettings::problems`]
    /// reports them.
    pub fn new(settings: OffsetSettings) -> Self {
        let mut s = settings;
        s.bin_ns = s.bin_ns.max(1_000);
        s.window_ns = s
            .window_ns
            .clamp(s.bin_ns, s.bin_ns.saturating_mul(MAX_BINS));
        if !s.max_drift_ppm.is_finite() || s.max_drift_ppm < 0.0 {
            s.max_drift_ppm = 0.0;
        }
        s.alarm_bound_ns = s.alarm_bound_ns.max(0);
        let bins_in_window = (s.window_ns / s.bin_ns).max(1);
        Self {
            settings: s,
            bins_in_window,
            bins: VecDeque::with_capacity(bins_in_window as usize + 1),
            line: None,
            newest_arrival: None,
            samples: 0,
            scratch: Vec::new(),
        }
    }

    /// The settings in use (after [`ClockOffsetEstimator::new`] brought them into range).
    pub fn settings(&self) -> &OffsetSettings {
        &self.settings
    }

    /// Adds one sample: a read the reader saw at `reader_ns` (its `FirstSeenTimestampUTC` in
    /// ns) whose report arrived at host time `arrival_ns`. A sample whose arrival is older than
    /// the window is ignored.
    pub fn observe(&mut self, reader_ns: Timestamp, arrival_ns: Timestamp) {
        let Some(y) = reader_ns.checked_sub(arrival_ns) else {
            return;
        };
        self.samples += 1;
        self.newest_arrival = Some(
            self.newest_arrival
                .map_or(arrival_ns, |n| n.max(arrival_ns)),
        );
        let index = arrival_ns.div_euclid(self.settings.bin_ns);
        match self.bins.back_mut() {
            Some(b) if b.index == index => {
                if y > b.max_y {
                    b.max_y = y;
                    b.at = arrival_ns;
                }
            }
            Some(b) if b.index > index => {
                // An arrival out of order (a capture's retransmission): into its bin if kept.
                if let Ok(i) = self.bins.binary_search_by_key(&index, |b| b.index) {
                    if let Some(b) = self.bins.get_mut(i) {
                        if y > b.max_y {
                            b.max_y = y;
                            b.at = arrival_ns;
                        }
                    }
                }
            }
            _ => {
                // A new bin: the previous one is closed; bins out of the window go.
                self.bins.push_back(Bin {
                    index,
                    max_y: y,
                    at: arrival_ns,
                });
                let oldest_kept = index.saturating_sub(self.bins_in_window);
                while self.bins.front().is_some_and(|b| b.index <= oldest_kept) {
                    self.bins.pop_front();
                }
                self.refit();
            }
        }
    }

    /// Fits the line through the closed bins (all but the newest).
    fn refit(&mut self) {
        let closed = self.bins.len().saturating_sub(1);
        let Some(last) = (closed > 0).then(|| self.bins.get(closed - 1)).flatten() else {
            self.line = None;
            return;
        };
        let (t_ref, y_ref) = (last.at, last.max_y);
        let point = |b: &Bin| {
            (
                b.at.saturating_sub(t_ref) as f64,
                b.max_y.saturating_sub(y_ref) as f64,
            )
        };
        let max_slope = self.settings.max_drift_ppm * 1e-6;
        let mut b = 0.0;
        if closed >= 3 {
            self.scratch.clear();
            for (i, p) in self.bins.iter().take(closed).enumerate() {
                let (xi, zi) = point(p);
                for q in self.bins.iter().take(closed).skip(i + 1) {
                    let (xj, zj) = point(q);
                    if xj != xi {
                        self.scratch.push((zj - zi) / (xj - xi));
                    }
                }
            }
            if let Some(m) = median(&mut self.scratch) {
                b = m.clamp(-max_slope, max_slope);
            }
        }
        self.scratch.clear();
        self.scratch.extend(self.bins.iter().take(closed).map(|p| {
            let (x, z) = point(p);
            z - b * x
        }));
        let a = median(&mut self.scratch).unwrap_or(0.0);
        self.line = Some(Line { t_ref, y_ref, a, b });
    }

    /// The offset (reader minus host, ns) at host time `host_ns`: the fitted line there (its
    /// extrapolation limited to one window either side), else the open bin's maximum; `None`
    /// before the first sample.
    pub fn offset_at(&self, host_ns: Timestamp) -> Option<i64> {
        match self.line {
            Some(l) => {
                let w = self.settings.window_ns;
                let dt = host_ns.saturating_sub(l.t_ref).clamp(-w, w) as f64;
                let rel = (l.a + l.b * dt).round();
                // |rel| is at most a few windows of drift or the spread of the bins' y, far
                // inside i64 unless the samples themselves are near its ends.
                Some(l.y_ref.saturating_add(rel as i64))
            }
            None => self.bins.back().map(|b| b.max_y),
        }
    }

    /// The offset at the newest arrival seen (ns), `None` before the first sample.
    pub fn offset(&self) -> Option<i64> {
        self.newest_arrival.and_then(|t| self.offset_at(t))
    }

    /// The fitted drift of the reader's clock against the host's, ppm (`None` until a line
    /// has been fitted; 0 while fewer than three bins have closed).
    pub fn drift_ppm(&self) -> Option<f64> {
        self.line.map(|l| l.b * 1e6)
    }

    /// Whether the estimate's magnitude exceeds [`OffsetSettings::alarm_bound_ns`].
    pub fn alarm(&self) -> bool {
        self.offset()
            .is_some_and(|o| o.unsigned_abs() > self.settings.alarm_bound_ns.unsigned_abs())
    }

    /// How many samples were observed.
    pub fn samples(&self) -> u64 {
        self.samples
    }
}

impl OffsetSettings {
    /// Every setting out of range, with its key (relative to this struct) and why.
    pub fn problems(&self) -> Vec<(&'static str, String)> {
        let mut p = Vec::new();
        if self.bin_ns < 1_000 {
            p.push((
                "bin_ns",
                format!("{} ns; must be at least 1000", self.bin_ns),
            ));
        }
        if self.window_ns < self.bin_ns {
            p.push((
                "window_ns",
                format!(
                    "{} ns; must be at least bin_ns ({})",
                    self.window_ns, self.bin_ns
                ),
            ));
        } else if self.bin_ns > 0 && self.window_ns / self.bin_ns > MAX_BINS {
            p.push((
                "window_ns",
                format!(
                    "{} bins of bin_ns; at most {MAX_BINS}",
                    self.window_ns / self.bin_ns
                ),
            ));
        }
        if !self.max_drift_ppm.is_finite() || self.max_drift_ppm < 0.0 {
            p.push((
                "max_drift_ppm",
                format!("{}; must be finite and >= 0", self.max_drift_ppm),
            ));
        }
        if self.alarm_bound_ns <= 0 {
            p.push((
                "alarm_bound_ns",
                format!("{} ns; must be > 0", self.alarm_bound_ns),
            ));
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Exp};

    const S: i64 = 1_000_000_000;
    const MS: i64 = 1_000_000;
    const US: i64 = 1_000;

    /// How reports reach the host in one simulated session.
    struct Link {
        /// Reads per report (the ROReportSpec's N).
        batch: usize,
        /// Fixed part of the delay (reader processing + wire), ns.
        base_ns: i64,
        /// Mean of the exponential network jitter, ns.
        jitter_mean_ns: f64,
        /// Share of reports held up by a stall of 20 to 200 ms.
        stall_share: f64,
        /// Share of reads whose FirstSeen timestamp is corrupted by up to ±2 s.
        corrupt_share: f64,
    }

    /// Simulates `secs` of reads (Poisson, `rate` per s, on the host clock from `t0`) with the
    /// reader clock at `offset(t)` and feeds them to an estimator; returns the largest error
    /// of the estimate against the injected offset once the window has filled.
    fn run(
        seed: u64,
        secs: i64,
        rate: f64,
        offset: impl Fn(i64) -> i64,
        link: &Link,
        est: &mut ClockOffsetEstimator,
    ) -> i64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let gap = Exp::new(rate).unwrap();
        let jitter = Exp::new(1.0 / link.jitter_mean_ns).unwrap();
        let t0: i64 = 1_765_000_000 * S;
        let mut t = t0;
        let mut batch: Vec<i64> = Vec::new();
        let mut worst = 0i64;
        let mut checked = 0u64;
        while t < t0 + secs * S {
            t += (gap.sample(&mut rng) * 1e9) as i64;
            batch.push(t);
            if batch.len() < link.batch {
                continue;
            }
            // The report leaves when its last read is in; every read in it arrives together.
            let mut delay = link.base_ns + jitter.sample(&mut rng) as i64;
            if rng.gen_bool(link.stall_share) {
                delay += rng.gen_range(20 * MS..200 * MS);
            }
            let arrival = t + delay;
            for &seen in &batch {
                let mut reader_us = (seen + offset(seen)).div_euclid(US);
                if rng.gen_bool(link.corrupt_share) {
                    reader_us += rng.gen_range(-2_000_000..2_000_000);
                }
                est.observe(reader_us * US, arrival);
                if arrival > t0 + est.settings().window_ns + 2 * S {
                    let err = (est.offset_at(arrival).unwrap() - offset(arrival)).abs();
                    worst = worst.max(err);
                    checked += 1;
                }
            }
            batch.clear();
        }
        assert!(checked > 1000, "too few checks: {checked}");
        worst
    }

    fn lan(batch: usize) -> Link {
        Link {
            batch,
            base_ns: 150 * US,
            jitter_mean_ns: 2.0 * MS as f64,
            stall_share: 0.01,
            corrupt_share: 0.0005,
        }
    }

    #[test]
    fn recovers_plus_and_minus_250_ms_with_drift_within_1_ms() {
        let t0: i64 = 1_765_000_000 * S;
        for (seed, base, ppm) in [
            (1, 250 * MS, 0.0),
            (2, -250 * MS, 0.0),
            (3, 250 * MS, 50.0),
            (4, -250 * MS, -50.0),
            (5, 250 * MS, -50.0),
            (6, -250 * MS, 50.0),
        ] {
            for batch in [1, 10] {
                let offset = |t: i64| base + ((t - t0) as f64 * ppm * 1e-6) as i64;
                let mut est = ClockOffsetEstimator::new(OffsetSettings::default());
                // 40 tags x 2 antennas x ~10 reads/s.
                let worst = run(seed, 60, 800.0, offset, &lan(batch), &mut est);
                assert!(
                    worst < MS,
                    "offset {base} ns, {ppm} ppm, batch {batch}: worst error {worst} ns"
                );
                let drift = est.drift_ppm().unwrap();
                assert!((drift - ppm).abs() < 5.0, "{ppm} ppm fitted as {drift}");
                assert!(est.alarm(), "250 ms is past the 100 ms bound");
            }
        }
    }

    #[test]
    fn a_single_tag_with_long_batches_is_still_within_1_ms() {
        // One tag on one antenna at the R420's 70 reads/s, reported 20 at a time.
        let t0: i64 = 1_765_000_000 * S;
        let offset = |t: i64| -250 * MS + ((t - t0) as f64 * 50e-6) as i64;
        let mut est = ClockOffsetEstimator::new(OffsetSettings::default());
        let worst = run(7, 60, 70.0, offset, &lan(20), &mut est);
        assert!(worst < MS, "worst error {worst} ns");
    }

    #[test]
    fn follows_a_reader_clock_step_within_a_window() {
        let t0: i64 = 1_765_000_000 * S;
        let step_at = t0 + 30 * S;
        let offset = |t: i64| if t < step_at { 2 * MS } else { 40 * MS };
        let mut est = ClockOffsetEstimator::new(OffsetSettings::default());
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let mut t = t0;
        while t < t0 + 70 * S {
            t += rng.gen_range(0..4 * MS);
            let arrival = t + 200 * US + rng.gen_range(0..3 * MS);
            est.observe(t + offset(t), arrival);
        }
        assert!(!est.alarm());
        let err = (est.offset().unwrap() - 40 * MS).abs();
        assert!(err < MS, "after the step: error {err} ns");
    }

    #[test]
    fn no_estimate_before_the_first_sample_then_the_open_bin() {
        let mut est = ClockOffsetEstimator::new(OffsetSettings::default());
        assert_eq!(est.offset(), None);
        assert!(!est.alarm());
        est.observe(1_000 * S + 5 * MS, 1_000 * S + MS); // y = 4 ms
        est.observe(1_000 * S + 2 * MS, 1_000 * S + MS); // y = 1 ms
        assert_eq!(est.offset(), Some(4 * MS));
        assert_eq!(est.drift_ppm(), None);
    }

    #[test]
    fn out_of_range_settings_are_reported_and_clamped() {
        let bad = OffsetSettings {
            window_ns: 10,
            bin_ns: 500,
            max_drift_ppm: f64::NAN,
            alarm_bound_ns: 0,
        };
        let keys: Vec<_> = bad.problems().into_iter().map(|(k, _)| k).collect();
        assert_eq!(
            keys,
            ["bin_ns", "window_ns", "max_drift_ppm", "alarm_bound_ns"]
        );
        let est = ClockOffsetEstimator::new(bad);
        assert_eq!(est.settings().bin_ns, 1_000);
        assert!(OffsetSettings::default().problems().is_empty());
    }
}
