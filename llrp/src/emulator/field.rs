//! The tag field the emulated reader inventories: a trait the scene simulator implements, and
//! [`SimpleField`], a deterministic stand-in with static tags whose phase follows
//! φ = 4π f d / c (round trip over distance d at carrier f).

/// Speed of light in vacuum, m/s.
pub const SPEED_OF_LIGHT: f64 = 299_792_458.0;

/// What the ROSpec asks of the field.
#[derive(Debug, Clone, Copy)]
pub struct FieldContext<'a> {
    /// Antennas in the AISpec, in order.
    pub antennas: &'a [u16],
    /// The hop table in use, kHz, ChannelIndex order.
    pub hop_table_khz: &'a [u32],
    /// Channel dwell time of the region, µs.
    pub dwell_us: u64,
    /// Reader mode (ModeIdentifier).
    pub mode_identifier: u32,
    /// Gen2 session.
    pub session: u8,
}

/// One read the field produced, in the reader's raw units.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldRead {
    /// EPC bytes.
    pub epc: Vec<u8>,
    /// Antenna port.
    pub antenna: u16,
    /// 1-based ChannelIndex.
    pub channel_index: u16,
    /// When the tag was singulated, µs since the Unix epoch (reader clock).
    pub time_utc_us: u64,
    /// ImpinjRFPhaseAngle, 0..4095.
    pub phase_raw: u16,
    /// ImpinjPeakRSSI, 0.01 dBm.
    pub rssi_centi_dbm: i16,
    /// ImpinjRFDopplerFrequency, 1/16 Hz.
    pub doppler_raw: i16,
}

/// A source of tag reads for the emulator: the scene simulator plugs in here.
pub trait TagField: Send {
    /// Appends the reads that happen in the reader-clock interval (`from_us`, `to_us`].
    fn advance(
        &mut self,
        ctx: &FieldContext<'_>,
        from_us: u64,
        to_us: u64,
        out: &mut Vec<FieldRead>,
    );

    /// Passes over the interval (`from_us`, `to_us`] without producing its reads, returning
    /// how many there would have been. With timer ticks the emulator skips what it would only
    /// drop: an interval during which its client's report backlog is full, or the oldest part
    /// of a lag behind real time longer than `MAX_FIELD_LAG` (a machine too slow for the
    /// field's rate); manual ticks (the simulator) never skip. The default produces the reads
    /// and counts them (so a stateful field loses them as a reader would); a field that can
    /// count them cheaply should override it.
    fn skip(&mut self, ctx: &FieldContext<'_>, from_us: u64, to_us: u64) -> u64 {
        let mut reads = Vec::new();
        self.advance(ctx, from_us, to_us, &mut reads);
        reads.len() as u64
    }
}

/// The 1-based channel in use at time `t_us` when hopping through `n` channels in table order
/// with `dwell_us` per channel, starting at channel 1 at t = 0.
pub fn channel_at(t_us: u64, dwell_us: u64, n: usize) -> u16 {
    if n == 0 {
        return 1;
    }
    ((t_us / dwell_us.max(1)) % n as u64) as u16 + 1
}

/// Round-trip phase 4π f d / c reduced to [0, 2π), as the reader's 12-bit ImpinjRFPhaseAngle.
pub fn phase_raw(frequency_hz: f64, distance_m: f64) -> u16 {
    let phase = 4.0 * std::f64::consts::PI * frequency_hz * distance_m / SPEED_OF_LIGHT;
    let turns = (phase / std::f64::consts::TAU).rem_euclid(1.0);
    ((turns * 4096.0).round() as u32 % 4096) as u16
}

/// Static tags at fixed distances from each antenna, read one at a time in turn, antennas
/// cycled after each pass over the tags, channels hopped per the region's dwell.
#[derive(Debug, Clone)]
pub struct SimpleField {
    epcs: Vec<Vec<u8>>,
    /// distance[tag][antenna-1], metres
    distances: Vec<[f64; 4]>,
    slot_us: u64,
}

impl SimpleField {
    /// `n` tags, EPCs `3000…` + tag number, distances 0.5–3 m drawn from `seed`; one read
    /// every `slot_us` (a single tag alone reads about every 14 ms on an R420).
    pub fn new(n: usize, seed: u64, slot_us: u64) -> Self {
        let mut state = seed ^ 0x9e37_79b9_7f4a_7c15;
        let mut next = move || {
            // splitmix64: a small, well-known generator; determinism is all that matters here
            state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        };
        let epcs = (0..n)
            .map(|i| {
                let mut e = vec![0x30, 0x08, 0x33, 0xb2, 0xdd, 0xd9, 0x01, 0x40, 0, 0, 0, 0];
                e[8..].copy_from_slice(&(i as u32 + 1).to_be_bytes());
                e
            })
            .collect();
        let distances = (0..n)
            .map(|_| std::array::from_fn(|_| 0.5 + 2.5 * next()))
            .collect();
        Self {
            epcs,
            distances,
            slot_us: slot_us.max(1),
        }
    }

    /// Distance of tag `tag` from antenna `antenna` (1-based), metres.
    pub fn distance(&self, tag: usize, antenna: u16) -> Option<f64> {
        let a = usize::from(antenna).checked_sub(1)?;
        self.distances.get(tag).and_then(|d| d.get(a % 4)).copied()
    }
}

impl TagField for SimpleField {
    fn advance(
        &mut self,
        ctx: &FieldContext<'_>,
        from_us: u64,
        to_us: u64,
        out: &mut Vec<FieldRead>,
    ) {
        let n = self.epcs.len();
        if n == 0 || ctx.antennas.is_empty() || ctx.hop_table_khz.is_empty() {
            return;
        }
        // Slots are aligned to multiples of slot_us on the reader clock.
        let first = from_us / self.slot_us + 1;
        let last = to_us / self.slot_us;
        for k in first..=last {
            let t = k * self.slot_us;
            let tag = (k % n as u64) as usize;
            let antenna = ctx.antennas[((k / n as u64) % ctx.antennas.len() as u64) as usize];
            let channel_index = channel_at(t, ctx.dwell_us, ctx.hop_table_khz.len());
            let f_hz = f64::from(ctx.hop_table_khz[usize::from(channel_index) - 1]) * 1e3;
            let d = self.distance(tag, antenna).unwrap_or(1.0);
            // Free-space one-way loss at 1 m ≈ 31.7 dB at 920 MHz; -30 dBm at 1 m, 40 dB/decade
            // (the backscatter link loses twice).
            let rssi = -30.0 - 40.0 * d.log10();
            out.push(FieldRead {
                epc: self.epcs[tag].clone(),
                antenna,
                channel_index,
                time_utc_us: t,
                phase_raw: phase_raw(f_hz, d),
                rssi_centi_dbm: (rssi * 100.0).round() as i16,
                doppler_raw: 0,
            });
        }
    }

    fn skip(&mut self, ctx: &FieldContext<'_>, from_us: u64, to_us: u64) -> u64 {
        if self.epcs.is_empty() || ctx.antennas.is_empty() || ctx.hop_table_khz.is_empty() {
            return 0;
        }
        // One read per slot, as `advance` makes them.
        (to_us / self.slot_us).saturating_sub(from_us / self.slot_us)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phase_matches_a_hand_computed_case() {
        // 920.625 MHz: λ = c / f = 0.3256401 m. At d = 1 m the round trip is 2d/λ = 6.1417489
        // wavelengths; the fractional 0.1417489 turn is 580.60 of 4096 steps.
        assert_eq!(phase_raw(920.625e6, 1.0), 581);
        // Half a wavelength further adds exactly one turn of round-trip phase.
        let lambda = SPEED_OF_LIGHT / 920.625e6;
        assert_eq!(phase_raw(920.625e6, 1.0 + lambda / 2.0), 581);
        // A quarter wavelength further adds half a turn.
        assert_eq!(phase_raw(920.625e6, 1.0 + lambda / 4.0), 581 + 2048);
    }

    #[test]
    fn channels_hop_in_sequence_per_dwell() {
        assert_eq!(channel_at(0, 2_000_000, 16), 1);
        assert_eq!(channel_at(1_999_999, 2_000_000, 16), 1);
        assert_eq!(channel_at(2_000_000, 2_000_000, 16), 2);
        assert_eq!(channel_at(32_000_000, 2_000_000, 16), 1);
    }

    #[test]
    fn skipping_counts_what_advancing_would_produce() {
        let table: Vec<u32> = (0..16).map(|i| 920_625 + 250 * i).collect();
        let ctx = FieldContext {
            antennas: &[1, 2],
            hop_table_khz: &table,
            dwell_us: 2_000_000,
            mode_identifier: 1000,
            session: 2,
        };
        let mut f = SimpleField::new(7, 3, 1_400);
        for (from, to) in [(0, 1_000_000), (1_399, 1_401), (5_000, 5_000), (9_000, 100)] {
            let mut reads = Vec::new();
            f.advance(&ctx, from, to, &mut reads);
            assert_eq!(f.skip(&ctx, from, to), reads.len() as u64, "({from}, {to}]");
        }
    }

    #[test]
    fn field_is_deterministic_and_reads_every_slot() {
        let table: Vec<u32> = (0..16).map(|i| 920_625 + 250 * i).collect();
        let ctx = FieldContext {
            antennas: &[1, 2],
            hop_table_khz: &table,
            dwell_us: 2_000_000,
            mode_identifier: 1000,
            session: 2,
        };
        let mut a = SimpleField::new(5, 7, 10_000);
        let mut b = SimpleField::new(5, 7, 10_000);
        let (mut ra, mut rb) = (Vec::new(), Vec::new());
        a.advance(&ctx, 0, 1_000_000, &mut ra);
        b.advance(&ctx, 0, 1_000_000, &mut rb);
        assert_eq!(ra, rb);
        assert_eq!(ra.len(), 100);
        let d = a
            .distance(ra[0].epc[11] as usize - 1, ra[0].antenna)
            .unwrap();
        assert_eq!(ra[0].phase_raw, phase_raw(920.625e6, d));
    }
}
