//! From the reader's reports of a two-tag array to the [`Fingerprint`] of Eq. 5.3–5.4: the
//! reported phase put into the model's convention, and the reads of a short window combined.
//!
//! **The phase convention.** Chapter 5 writes the channel as `h = h^dir(1 + h^ref + h^mul)`
//! with `h^dir ∝ e^{−J 4πd/λ}` and the reading `𝓟' = ∠h mod π` (Eq. 5.3–5.4). The R420 in a
//! PR-ASK mode (Dense Reader M4, Hybrid, Miller: every mode but Max Throughput) reports the
//! sign-reversed phase plus an unknown π (R420 notes, "Reader modes"; thesis Eq. 3.6 undoes it
//! as `φ = mod(−φ_report, π)` for chapter 3's `+4πd/λ` convention). Chapter 5's `e^{−J…}` is
//! that sign-reversed channel, so in a PR-ASK mode `𝓟' = mod(φ_report, π)`; in Max Throughput
//! (DSB-ASK, no sign reversal) `𝓟' = mod(−φ_report, π)`
//! ([`model_phase_eq_5_4`]). A test through the simulator's reports checks the sign.
//!
//! **The window (ours).** One read of each tag gives a fingerprint, but the R420's phase noise
//! (0.1–0.5 rad, notes) and 0.5 dB RSSI steps make it a noisy one; the thesis does not say how
//! its samples were formed. Here the reads of each tag in the last `window` on one antenna and
//! one channel are combined: RSSI by its mean in dB, phase by the circular mean of `2𝓟'`
//! halved (the mean of angles known mod π, [`mean_phase_mod_pi`]). The fingerprint is dated at
//! the mean time of its reads, the time it describes.

use std::f64::consts::PI;

use super::model::{wrap_pi, Fingerprint, Reading};

/// `𝓟'` of Eq. 5.4, in `[0, π)`, from the phase the reader reported, rad: `mod(φ, π)` in a
/// PR-ASK mode (sign-reversed reports), `mod(−φ, π)` in a DSB-ASK mode (module documentation).
pub fn model_phase_eq_5_4(reported_rad: f64, pr_ask: bool) -> f64 {
    if pr_ask {
        wrap_pi(reported_rad)
    } else {
        wrap_pi(-reported_rad)
    }
}

/// One read of one tag of an array, in the model's terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagSample {
    /// Host time of the read, ns.
    pub utc_ns: i64,
    /// Peak RSSI, dBm.
    pub rssi_dbm: f64,
    /// `𝓟'`, rad, in `[0, π)` ([`model_phase_eq_5_4`]).
    pub phase_rad: f64,
    /// The channel it was read on (0 when the reader gave none).
    pub channel: u16,
}

/// The circular mean of angles known mod π, in `[0, π)`: `arg(Σ e^{j2x}) / 2`; `None` when
/// there are none or they cancel (no mean direction).
pub fn mean_phase_mod_pi(phases_rad: impl IntoIterator<Item = f64>) -> Option<f64> {
    let (mut s, mut c, mut n) = (0.0f64, 0.0f64, 0usize);
    for x in phases_rad {
        s += (2.0 * x).sin();
        c += (2.0 * x).cos();
        n += 1;
    }
    if n == 0 || s.hypot(c) <= 1e-9 * n as f64 {
        return None;
    }
    Some(wrap_pi(s.atan2(c) / 2.0))
}

/// A fingerprint made from a window of reads.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowFingerprint {
    /// Both tags' combined readings.
    pub fingerprint: Fingerprint,
    /// The mean time of the reads behind it, ns: the time it describes.
    pub utc_ns: i64,
    /// Reads of tag 1 and tag 2 behind it.
    pub reads: [usize; 2],
    /// The channel.
    pub channel: u16,
}

/// Why no fingerprint was made from a window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FingerprintSkip {
    /// A tag of the pair has no read in the window (on a channel the other has).
    #[error("tag {0} of the array has no read in the window")]
    TagUnread(u8),
    /// A read is not finite, or the phases cancel.
    #[error("the window's readings are not finite")]
    NonFinite,
}

/// The fingerprint of the reads of each tag in `(end_ns − window_ns, end_ns]`: on the channel
/// of the latest read that the other tag also has in the window; RSSI the mean in dB, `𝓟'`
/// [`mean_phase_mod_pi`].
///
/// # Errors
/// [`FingerprintSkip::TagUnread`] when a tag has no such read, [`FingerprintSkip::NonFinite`]
/// for a non-finite value.
pub fn window_fingerprint(
    tag1: &[TagSample],
    tag2: &[TagSample],
    end_ns: i64,
    window_ns: i64,
) -> Result<WindowFingerprint, FingerprintSkip> {
    let start = end_ns.saturating_sub(window_ns);
    let inside = |s: &&TagSample| s.utc_ns > start && s.utc_ns <= end_ns;
    let w1: Vec<&TagSample> = tag1.iter().filter(inside).collect();
    let w2: Vec<&TagSample> = tag2.iter().filter(inside).collect();
    if w1.is_empty() {
        return Err(FingerprintSkip::TagUnread(1));
    }
    if w2.is_empty() {
        return Err(FingerprintSkip::TagUnread(2));
    }
    // The latest read whose channel the other tag also has.
    let mut latest: Vec<&&TagSample> = w1.iter().chain(w2.iter()).collect();
    latest.sort_by_key(|s| std::cmp::Reverse(s.utc_ns));
    let channel = latest
        .iter()
        .map(|s| s.channel)
        .find(|c| w1.iter().any(|s| s.channel == *c) && w2.iter().any(|s| s.channel == *c))
        .ok_or(FingerprintSkip::TagUnread(if w1.len() < w2.len() {
            1
        } else {
            2
        }))?;
    let combine = |w: &[&TagSample]| -> Result<(Reading, usize, f64), FingerprintSkip> {
        let on: Vec<&&TagSample> = w.iter().filter(|s| s.channel == channel).collect();
        let n = on.len();
        let rssi = on.iter().map(|s| s.rssi_dbm).sum::<f64>() / n as f64;
        let phase =
            mean_phase_mod_pi(on.iter().map(|s| s.phase_rad)).ok_or(FingerprintSkip::NonFinite)?;
        let t = on.iter().map(|s| (s.utc_ns - start) as f64).sum::<f64>() / n as f64;
        if !(rssi.is_finite() && phase.is_finite() && t.is_finite()) {
            return Err(FingerprintSkip::NonFinite);
        }
        Ok((
            Reading {
                rssi_dbm: rssi,
                phase_rad: phase,
            },
            n,
            t,
        ))
    };
    let (r1, n1, t1) = combine(&w1)?;
    let (r2, n2, t2) = combine(&w2)?;
    let mean_t = (t1 * n1 as f64 + t2 * n2 as f64) / (n1 + n2) as f64;
    Ok(WindowFingerprint {
        fingerprint: Fingerprint { tag1: r1, tag2: r2 },
        utc_ns: start.saturating_add(mean_t.round() as i64),
        reads: [n1, n2],
        channel,
    })
}

/// `|a − b|` for angles known mod π, rad, in `[0, π/2]`.
pub fn phase_distance_mod_pi(a: f64, b: f64) -> f64 {
    let d = wrap_pi(a - b);
    d.min(PI - d)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s(t_ms: i64, rssi: f64, phase: f64, channel: u16) -> TagSample {
        TagSample {
            utc_ns: t_ms * 1_000_000,
            rssi_dbm: rssi,
            phase_rad: phase,
            channel,
        }
    }

    #[test]
    fn the_phase_convention_follows_the_mode() {
        // PR-ASK: the report is −arg H (+π): 𝓟' = report mod π.
        assert!((model_phase_eq_5_4(0.3, true) - 0.3).abs() < 1e-12);
        assert!((model_phase_eq_5_4(0.3 + PI, true) - 0.3).abs() < 1e-12);
        // DSB-ASK: the report is arg H: 𝓟' = −report mod π.
        assert!((model_phase_eq_5_4(0.3, false) - (PI - 0.3)).abs() < 1e-12);
        assert!((model_phase_eq_5_4(-0.3, false) - 0.3).abs() < 1e-12);
    }

    #[test]
    fn the_mean_of_phases_mod_pi_is_hand_computed() {
        // 0.1 and π − 0.1 are 0.2 apart mod π: their mean is 0 (mod π).
        let m = mean_phase_mod_pi([0.1, PI - 0.1]).unwrap();
        assert!(phase_distance_mod_pi(m, 0.0) < 1e-12, "{m}");
        // 1.0 and 1.2: 1.1.
        assert!((mean_phase_mod_pi([1.0, 1.2]).unwrap() - 1.1).abs() < 1e-12);
        // A π jump changes nothing.
        assert!((mean_phase_mod_pi([1.0, 1.2 + PI]).unwrap() - 1.1).abs() < 1e-12);
        // 0 and π/2 cancel.
        assert_eq!(mean_phase_mod_pi([0.0, PI / 2.0]), None);
        assert_eq!(mean_phase_mod_pi([]), None);
    }

    #[test]
    fn a_window_combines_each_tags_reads_on_one_channel() {
        let t1 = [
            s(100, -50.0, 1.0, 1),
            s(300, -52.0, 1.2, 1),
            s(900, -40.0, 0.0, 1),
        ];
        let t2 = [s(200, -60.0, 2.0, 1), s(250, -61.0, 0.5, 2)];
        // Window (0, 400]: tag 2's latest read is on channel 2, which tag 1 lacks: channel 1.
        let w = window_fingerprint(&t1, &t2, 400_000_000, 400_000_000).unwrap();
        assert_eq!(w.channel, 1);
        assert_eq!(w.reads, [2, 1]);
        assert!((w.fingerprint.tag1.rssi_dbm + 51.0).abs() < 1e-12);
        assert!((w.fingerprint.tag1.phase_rad - 1.1).abs() < 1e-12);
        assert!((w.fingerprint.tag2.rssi_dbm + 60.0).abs() < 1e-12);
        assert!((w.fingerprint.tag2.phase_rad - 2.0).abs() < 1e-12);
        // Mean time of 100, 300, 200 ms.
        assert_eq!(w.utc_ns, 200_000_000);
        // (500, 900]: tag 2 unread.
        assert_eq!(
            window_fingerprint(&t1, &t2, 900_000_000, 400_000_000),
            Err(FingerprintSkip::TagUnread(2))
        );
        assert_eq!(
            window_fingerprint(&[], &t2, 400_000_000, 400_000_000),
            Err(FingerprintSkip::TagUnread(1))
        );
        // A non-finite RSSI is refused.
        let bad = [s(100, f64::NAN, 1.0, 1)];
        assert_eq!(
            window_fingerprint(&bad, &t2, 400_000_000, 400_000_000),
            Err(FingerprintSkip::NonFinite)
        );
    }
}
