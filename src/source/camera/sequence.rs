//! Dropped frames from buffer sequence numbers. V4L2 drivers number frames as they capture
//! them (`v4l2_buffer.sequence`), also those they had no free buffer for, so a jump from `n`
//! to `n + k` means `k - 1` frames were lost (the reader of the device was too slow, or the
//! bus dropped them). No thesis equation.

/// A jump forward larger than this is read as the counter going backwards (the device
/// restarted its stream), not as billions of dropped frames.
pub const MAX_FORWARD_JUMP: u32 = 1 << 31;

/// Frames lost between the frame numbered `prev` and the one numbered `seq`: 0 for the first
/// frame (`prev` is `None`), for consecutive numbers, for a repeated number and for a counter
/// that went backwards (a restarted stream). The counter wraps at 2^32.
pub fn dropped_between(prev: Option<u32>, seq: u32) -> u64 {
    let Some(prev) = prev else { return 0 };
    match seq.wrapping_sub(prev) {
        0 => 0,
        d if d <= MAX_FORWARD_JUMP => u64::from(d - 1),
        _ => 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_count_the_missing_numbers() {
        assert_eq!(dropped_between(None, 17), 0);
        assert_eq!(dropped_between(Some(4), 5), 0);
        assert_eq!(dropped_between(Some(4), 6), 1);
        assert_eq!(dropped_between(Some(4), 14), 9);
        // Wrapping past u32::MAX: MAX, 0 are consecutive; MAX - 1, 1 lose two.
        assert_eq!(dropped_between(Some(u32::MAX), 0), 0);
        assert_eq!(dropped_between(Some(u32::MAX - 1), 1), 2);
    }

    #[test]
    fn a_repeated_or_backward_number_is_no_drop() {
        assert_eq!(dropped_between(Some(9), 9), 0);
        assert_eq!(dropped_between(Some(1000), 0), 0);
        assert_eq!(dropped_between(Some(1000), 999), 0);
    }

    #[test]
    fn a_stream_of_sequence_numbers_adds_up() {
        // Frames 0..=9 with 3, 4 and 8 missing: 3 dropped.
        let seen = [0, 1, 2, 5, 6, 7, 9];
        let mut prev = None;
        let mut dropped = 0;
        for s in seen {
            dropped += dropped_between(prev, s);
            prev = Some(s);
        }
        assert_eq!(dropped, 3);
    }
}
