//! Thesis Eq. 3.37: for a frame at `t_c` and each (EPC, antenna) stream, the read nearest in
//! time; with the same-channel constraint `f(A_1) = f(A_2)`, the reads chosen for one EPC on
//! its antennas share one channel. Pure functions over a stream's time-ordered reads.
//!
//! Rules (the thesis leaves them open):
//! - **Horizon.** A read farther than `horizon` from `t_c` is never chosen: a stream without a
//!   read within it contributes nothing to the frame.
//! - **Ties.** Two reads equally far from `t_c` (one before, one after): the earlier one, the
//!   read already observed when the frame was taken.
//! - **Same channel.** For one EPC with reads within the horizon on two or more antennas, each
//!   channel `c` seen within the horizon on any of them is a candidate: on each antenna, the
//!   read on `c` nearest to `t_c`. The candidate covering the most antennas wins; among those,
//!   the one whose farthest read is nearest to `t_c` (the pairing's worst staleness, which is
//!   what limits the phase's agreement with the frame), then the smaller sum of distances,
//!   then the lower channel index. When no channel is shared by two antennas, the EPC
//!   contributes only its single nearest read (any antenna, any channel; ties: the earlier
//!   read, then the lower antenna). Reads without a ChannelIndex never pair.

use std::collections::VecDeque;

use crate::model::{TagRead, Timestamp};

/// A read on the host timeline, as the synchroniser keeps it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stored {
    /// Its host time, ns.
    pub utc_ns: Timestamp,
    /// The read.
    pub read: TagRead,
}

/// Index of the read in `reads` (ordered by time) nearest to `t_c`, within `horizon` ns;
/// ties go to the earlier read.
pub fn nearest(reads: &VecDeque<Stored>, t_c: Timestamp, horizon: u64) -> Option<usize> {
    let i = reads.partition_point(|r| r.utc_ns < t_c);
    let before = i
        .checked_sub(1)
        .and_then(|j| reads.get(j).map(|r| (j, r.utc_ns.abs_diff(t_c))));
    let after = reads.get(i).map(|r| (i, r.utc_ns.abs_diff(t_c)));
    let (idx, dist) = match (before, after) {
        (Some(b), Some(a)) => {
            if a.1 < b.1 {
                a
            } else {
                b
            }
        }
        (Some(b), None) => b,
        (None, Some(a)) => a,
        (None, None) => return None,
    };
    (dist <= horizon).then_some(idx)
}

/// The best read of one (channel, antenna slot) pair found so far.
#[derive(Debug, Clone, Copy)]
pub struct Candidate {
    channel: u16,
    slot: usize,
    dist: u64,
    idx: usize,
}

/// What [`same_channel_picks`] found, for deciding whether later reads could still change it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pairing {
    /// Streams in the chosen same-channel pairing (0 when no channel is shared by two).
    pub covered: usize,
    /// Streams with at least one ChannelIndex-carrying read within the horizon.
    pub eligible: usize,
    /// The pairing's largest distance to `t_c`, ns (0 when `covered` is 0).
    pub worst: u64,
}

/// The reads of one EPC under the same-channel rule (module docs): the EPC has `n` streams
/// (one per antenna), `stream(slot)` gives slot `0..n`'s reads ordered by time; `picks`
/// receives `(slot, index in that stream)`, ordered by slot. `scratch` is working memory,
/// reused across calls so that a frame costs no allocation.
pub fn same_channel_picks<'a>(
    n: usize,
    stream: impl Fn(usize) -> Option<&'a VecDeque<Stored>>,
    t_c: Timestamp,
    horizon: u64,
    scratch: &mut Vec<Candidate>,
    picks: &mut Vec<(usize, usize)>,
) -> Pairing {
    picks.clear();
    scratch.clear();
    let lo_t = t_c.saturating_sub_unsigned(horizon);
    let group = (0..n).filter_map(|slot| stream(slot).map(|r| (slot, r)));
    for (slot, reads) in group.clone() {
        let start = reads.partition_point(|r| r.utc_ns < lo_t);
        for (idx, r) in reads.iter().enumerate().skip(start) {
            let dist = r.utc_ns.abs_diff(t_c);
            if r.utc_ns > t_c && dist > horizon {
                break;
            }
            let Some(channel) = r.read.channel_index else {
                continue;
            };
            match scratch
                .iter_mut()
                .find(|c| c.channel == channel && c.slot == slot)
            {
                // Strictly nearer only: reads come in time order, so ties keep the earlier.
                Some(c) if dist < c.dist => {
                    c.dist = dist;
                    c.idx = idx;
                }
                Some(_) => {}
                None => scratch.push(Candidate {
                    channel,
                    slot,
                    dist,
                    idx,
                }),
            }
        }
    }
    // Score each channel: more antennas covered first, then the smaller worst distance, the
    // smaller total distance, the lower channel index (smallest key wins).
    let mut best: Option<(std::cmp::Reverse<usize>, u64, u64, u16)> = None;
    for c in scratch.iter() {
        if best.is_some_and(|b| b.3 == c.channel) {
            continue;
        }
        let (mut n, mut worst, mut sum) = (0usize, 0u64, 0u64);
        for d in scratch.iter().filter(|d| d.channel == c.channel) {
            n += 1;
            worst = worst.max(d.dist);
            sum = sum.saturating_add(d.dist);
        }
        let key = (std::cmp::Reverse(n), worst, sum, c.channel);
        if best.is_none_or(|b| key < b) {
            best = Some(key);
        }
    }
    let eligible = (0..n)
        .filter(|&slot| scratch.iter().any(|c| c.slot == slot))
        .count();
    if let Some((std::cmp::Reverse(covered), worst, _, channel)) = best {
        if covered >= 2 {
            picks.extend(
                scratch
                    .iter()
                    .filter(|c| c.channel == channel)
                    .map(|c| (c.slot, c.idx)),
            );
            picks.sort_unstable();
            return Pairing {
                covered,
                eligible,
                worst,
            };
        }
    }
    // No channel shared by two antennas: the single nearest read.
    let mut single: Option<(u64, Timestamp, usize, usize)> = None;
    for (slot, reads) in group {
        if let Some(idx) = nearest(reads, t_c, horizon) {
            if let Some(r) = reads.get(idx) {
                let key = (r.utc_ns.abs_diff(t_c), r.utc_ns, slot, idx);
                if single.is_none_or(|s| (key.0, key.1, key.2) < (s.0, s.1, s.2)) {
                    single = Some(key);
                }
            }
        }
    }
    if let Some((_, _, slot, idx)) = single {
        picks.push((slot, idx));
    }
    Pairing {
        covered: 0,
        eligible,
        worst: 0,
    }
}
