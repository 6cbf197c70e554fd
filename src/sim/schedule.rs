//! Read scheduling as an Impinj R420 running EPCglobal Gen2 does it: which tag is read, when, on
//! which antenna port and on which channel.
//!
//! This is one module of the scene simulator (it will live at `sim/schedule.rs`). It is pure,
//! deterministic logic: a seeded [`rand_chacha::ChaCha8Rng`] drives every random choice, time is
//! simulated, nothing reads a clock. The caller says which tags are energised; this module says
//! when the reader would singulate them.
//!
//! # Model, layer by layer
//!
//! 1. **Frequency hopping** ([`HopPlan`]): a hop table (kHz, in `ChannelIndex` order, 1-based as
//!    in LLRP) and a dwell. The reader advances one `ChannelIndex` per dwell, wrapping; a phase
//!    offset says how long the reader had been hopping at t = 0. China: 16 channels in sequence,
//!    ~2 s dwell (thesis §3.3.1); FCC: the 50-channel order recovered in the R420 notes, 0.204 s
//!    dwell (notes, "Hopping (FCC)"); or one fixed channel (thesis §5.7, 920.625 MHz).
//!    The carrier (CW) is switched off to hop; a command sequence that would not end before the
//!    dwell ends is not started.
//! 2. **Antenna cycling**: the AISpec's antennas are visited in order. One *visit* is one Gen2
//!    inventory cycle of the configured search mode: dual target runs two rounds, A then B (targets
//!    alternate A→B→A from round to round; in S0, if the A round right after a port switch read
//!    nobody, the B round is skipped: every tag is A after the CW gap); single target runs one
//!    target-A round. Switching port costs
//!    [`ANTENNA_SWITCH_NS`] (CW off/on per Gen2 plus an R420 remainder, calibrated, see there).
//!    Evidence for "two reads per visit": the same public R420 logs the notes were computed from
//!    show reads in pairs per antenna visit (crozenboom/RFID-Locate-main,
//!    `Testing/Fingerprint1/Fingerprint1-1.csv`).
//! 3. **Gen2 inventory round** (slotted ALOHA, Q algorithm of Gen2 Annex D): at each `Query` the
//!    reader asks the caller which tags are energised by the current antenna on the current
//!    channel; those whose inventoried flag (in the configured session) matches the round's target
//!    draw a slot in `0..2^Q`. Each slot is empty, a single reply (RN16 → ACK → PC+EPC+CRC, a
//!    read) or a collision (no capture effect: a collided slot yields nothing). Q follows Annex D
//!    (`Qfp ± C`, `QueryAdjust` when `round(Qfp)` changes); a round starts at Q = log2 of what the
//!    antenna read in its previous round, and ends when a frame of `2^Q` slots is used up with no
//!    collision pending (otherwise a new frame at Q + 1). Slot durations come from the reader
//!    mode's link parameters ([`LinkTiming`], Gen2 link timing). Each round also costs
//!    [`ROUND_SETUP_NS`], the one constant calibrated on read rate (see there).
//! 4. **Sessions and search modes**: inventoried flags per tag with Gen2 persistence (S0: lost
//!    as soon as the tag is unpowered; S1: 0.5–5 s whatever the power; S2/S3: kept while
//!    energised and for > 2 s unpowered). Dual target (default, the thesis' setting in its Tables
//!    4.2 and 5.2) reads every energised tag every round; single target reads a tag once per
//!    persistence period.
//!
//! # The readability callback
//!
//! [`Scheduler::schedule`] takes `readable: FnMut(tag_index, antenna, channel_index, t_us) ->
//! bool`. It is called for every tag at the start of every inventory round (a tag that powers up
//! mid-round joins at the next `Query`, as in Gen2) and once more for each tag about to reply in a
//! slot (a tag that left the field mid-round does not reply). It is never called with a `t_us` at
//! or past the `to_us` of the current call, so a callback that is a pure function of its
//! arguments makes split intervals give exactly the schedule of one long interval.
//!
//! # Measured against the notes and the thesis (tests of this file, seed-fixed)
//!
//! * One tag alone, one antenna, FCC hopping, mode 1000: median interval 14.0 ms (calibrated),
//!   p99 22.0 ms (notes: 21 ms; not tuned, it comes from the hops), 68.6 reads/s (notes: 69.7).
//! * 4 antennas, the tag seen by all: 30.0 ms between reads on successive ports (calibrated with
//!   [`ANTENNA_SWITCH_NS`]), 14.0 ms between the two reads of a visit, 44 ms per visit. Not
//!   calibrated and off: two empty ports cost 83.7 ms here against ~63 ms in the public log.
//! * 40 tags, one antenna, China hopping, S0 dual target (not tuned): median per-tag interval
//!   220 ms in mode 1000/2, 2.75 × the thesis' 0.08 s (§3.4.5); 43 ms in mode 0, 60 ms in mode 1,
//!   92 ms in mode 4, 525 ms in mode 3. C from 0.1 to 0.5 moves mode 2 by 2 %. Why mode 2 cannot
//!   reach 0.08 s: its successful slot alone is 3.76 ms, so 40 reads need ≥ 150 ms of air time
//!   whatever the anticollision does; the thesis' figure fits the 640 kHz Miller modes (1 and 4),
//!   and the thesis does not say which mode its §3.4.5 setup used.

#![warn(missing_docs)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::fmt;

// ---------------------------------------------------------------------------------------------
// Constants: regions and hop tables
// ---------------------------------------------------------------------------------------------

// The hop tables and dwells are the emulated reader's own (one source for both):
// thesis §3.3.1 for China, the R420 notes for FCC; see `llrp::emulator::r420`.
pub use llrp::emulator::r420::{CHINA_DWELL_US, FCC_DWELL_US};

/// FCC hop table in `ChannelIndex` order (index 1 first), kHz. Source: notes "Measured on a real
/// R420", **Hopping (FCC)** (order recovered from public R420 logs, confidence medium-high).
/// Sorted it is 902.75–927.25 MHz in 500 kHz steps (notes "Frequencies"); a test checks that.
/// Note: the EdgeX R420 capture (`conformance/llrp/r420-edgex`) lists a different order, so the
/// order is per reader/configuration; pass that table to [`HopPlan::hopping`] to reproduce it.
pub const FCC_HOP_TABLE_KHZ: [u32; 50] = llrp::emulator::r420::FCC_HOP_ORDER_KHZ;
/// The fixed frequency of the orien3d scene, kHz. Source: thesis §5.7, Table 5.2 ("Operating
/// Frequency 920.625 Mhz"); it is China `ChannelIndex` 1.
pub const ORIEN3D_FIXED_KHZ: u32 = 920_625;

// ---------------------------------------------------------------------------------------------
// Constants: Gen2 air interface (EPCglobal UHF Class 1 Gen 2 = ISO/IEC 18000-63)
// ---------------------------------------------------------------------------------------------

/// R=>T delimiter, ns. Source: Gen2, "R=>T preamble and frame-sync" (delimiter 12.5 µs ±5%).
const DELIMITER_NS: f64 = 12_500.0;
/// Divide ratio DR = 64/3, TRcal = DR / BLF. Source: R420 capture, `DivideRatio = 1` (LLRP: 1 =
/// 64/3) for every fixed mode; Gen2, "R=>T preamble and frame-sync".
const DIVIDE_RATIO: f64 = 64.0 / 3.0;
/// Query length, bits (4 cmd + DR + M 2 + TRext + Sel 2 + Session 2 + Target + Q 4 + CRC-5).
/// Source: Gen2, Query command table.
const QUERY_BITS: f64 = 22.0;
/// QueryRep length, bits (2 cmd + Session 2). Source: Gen2 QueryRep command table.
const QUERY_REP_BITS: f64 = 4.0;
/// QueryAdjust length, bits (4 cmd + Session 2 + UpDn 3). Source: Gen2 QueryAdjust table.
const QUERY_ADJUST_BITS: f64 = 9.0;
/// ACK length, bits (2 cmd + RN16). Source: Gen2 ACK command table.
const ACK_BITS: f64 = 18.0;
/// RN16 reply, bits. Source: Gen2 Query/QueryRep reply tables.
const RN16_BITS: f64 = 16.0;
/// Reply to ACK, bits: PC 16 + EPC 96 + CRC-16 16 = 128. Source: Gen2 ACK reply table; EPC-96 per
/// notes "Habits seen on real readers" ("EPCs are usually 96 bits").
const EPC_REPLY_BITS: f64 = 128.0;
/// Tag end-of-signalling dummy data-1, symbols. Source: Gen2, "FM0 baseband" / "Miller-modulated
/// subcarrier" (end-of-signaling).
const END_SYMBOLS: f64 = 1.0;
/// FM0 preamble with pilot tone (TRext = 1: 12 leading zeros + "1010v1"), symbols. Source: Gen2
/// "FM0 preamble". TRext = 1 is an assumption (Impinj does not document its choice; ≤ 12 symbols
/// per reply, inside the calibration for the calibration mode).
const FM0_PREAMBLE_SYMBOLS: f64 = 18.0;
/// Miller preamble with pilot tone (TRext = 1: 16 zeros + "010111"), symbols. Source: Gen2
/// "Miller subcarrier preamble" (same TRext assumption).
const MILLER_PREAMBLE_SYMBOLS: f64 = 22.0;
/// T2 (tag reply end to next reader command), in Tpri. Source: Gen2 link timing table:
/// 3.0–20.0 Tpri; the reader is modelled as answering at the earliest allowed moment.
const T2_TPRI: f64 = 3.0;
/// T4 (minimum time between reader commands), in RTcal. Source: Gen2 link timing table.
const T4_RTCAL: f64 = 2.0;
/// T1 floor in Tpri: T1 = max(RTcal, 10 Tpri) (nominal). Source: Gen2 link timing table.
const T1_TPRI: f64 = 10.0;

/// CW power-down (fall) time, ns. Source: Gen2, "Interrogator power-down waveform", Tf ≤ 500 µs.
const CW_FALL_NS: u64 = 500_000;
/// Minimum CW-off time before powering up again, ns. Source: Gen2, "Interrogator power-down
/// waveform" (the interrogator remains powered down for at least 1 ms).
const CW_OFF_NS: u64 = 1_000_000;
/// CW power-up settling time before the first command, ns. Source: Gen2, "Interrogator power-up
/// waveform", Ts ≤ 1500 µs.
const CW_SETTLE_NS: u64 = 1_500_000;
/// One CW off/on cycle (hop or port switch): fall + off + settle = 3.0 ms (Gen2 figures above).
pub const CW_CYCLE_NS: u64 = CW_FALL_NS + CW_OFF_NS + CW_SETTLE_NS;

/// Qfp (so Q) of an antenna's first round; later rounds start at log2 of the previous round's
/// reads. Source: Gen2 Annex D, Fig. D.1 (typical initial Qfp = 4.0).
pub const DEFAULT_INITIAL_QFP: f64 = 4.0;
/// Annex D step C. Source: Gen2 Annex D ("typical values for C are 0.1 < C < 0.5"); 0.3 is the
/// middle of that range, a choice, not a calibration (test (c) prints the sensitivity).
pub const DEFAULT_Q_STEP: f64 = 0.3;
/// Largest Q. Source: Gen2 Query, Q is 4 bits (0–15).
const MAX_Q: f64 = 15.0;
/// Safety cap on slots in one round (Q ≤ 15 means ≤ 32768 slots per frame; a round that needs
/// more is cut, which only a pathological callback can cause). Implementation limit, no source.
const MAX_SLOTS_PER_ROUND: u32 = 1 << 16;
/// Parked slot counter (Gen2: a tag whose counter wrapped past 0 holds 7FFFh until the next
/// `QueryAdjust`/`Query`). Source: Gen2, "Slot counter".
const PARKED: u32 = u32::MAX;

/// S1 persistence lower bound, µs. Source: Gen2, "Sessions and inventoried flags", table "Tag flags and persistence values":
/// S1 500 ms < persistence < 5 s, energised or not.
pub const S1_MIN_PERSISTENCE_US: u64 = 500_000;
/// S1 persistence upper bound, µs. Source: as [`S1_MIN_PERSISTENCE_US`].
pub const S1_MAX_PERSISTENCE_US: u64 = 5_000_000;
/// S2/S3 persistence once unpowered, µs (a minimum: "> 2 s"; indefinite while energised).
/// Source: Gen2, same table. (The brief said "≥ 2 s when energised"; Gen2 says
/// indefinite when energised and > 2 s when not, which is what is modelled.)
pub const S23_UNPOWERED_PERSISTENCE_US: u64 = 2_000_000;

// ---------------------------------------------------------------------------------------------
// Calibrated constants (each the only knob for its observable)
// ---------------------------------------------------------------------------------------------

/// Per-inventory-round reader overhead, ns (added before each `Query`). **Calibration**: chosen so
/// that one tag alone on one antenna in mode 1000 (→ mode 2) is read every 14.0 ms, the median of
/// the notes ("Read rate": 69.7 reads/s, interval median 14.0 ms). The Gen2 air time of that
/// cycle (Query, RN16, ACK, PC+EPC+CRC, T1/T2 gaps) is 4.378 ms
/// ([`LinkTiming::lone_tag_cycle_ns`]), so this absorbs 9.622 ms of R420 firmware: round set-up,
/// the report path (one `RO_ACCESS_REPORT` per read with N = 1), processing inside the reader.
///
/// It is charged per *round*, not per *read*: charged per read it would cap the reader at ~70
/// reads/s whatever the population, while the thesis saw 40 tags at ~0.08 s each, ~500 reads/s
/// (§3.4.5). The notes do not say which mode the 14.0 ms was measured in; mode 1000 is the Impinj
/// default and is assumed. Had it been mode 0 this would be 13.26 ms.
pub const ROUND_SETUP_NS: u64 = 9_621_520;

/// Antenna port switch, ns: one Gen2 CW cycle ([`CW_CYCLE_NS`], 3 ms) plus 13 ms of R420
/// remainder. **Calibration** on the notes ("Read rate": "with 4 antennas cycled: ~30 ms between
/// antennas", medium confidence), read as the gap between the last read on one port and the first
/// on the next: that gap is one lone-tag cycle (14.0 ms) plus this, so 16 ms gives 30 ms. The
/// 13 ms remainder has no public breakdown (port check, per-antenna settings reload are guesses).
pub const ANTENNA_SWITCH_NS: u64 = 16_000_000;

// ---------------------------------------------------------------------------------------------
// Errors
// ---------------------------------------------------------------------------------------------

/// A hop plan that cannot exist.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum HopPlanError {
    /// The frequency table is empty.
    EmptyTable,
    /// The table has more than 65535 entries (`ChannelIndex` is a `u16`).
    TableTooLong(usize),
    /// A frequency of 0 kHz at this 1-based `ChannelIndex`.
    ZeroFrequency(u16),
    /// A hopping plan with a dwell of 0 µs.
    ZeroDwell,
    /// A fixed `ChannelIndex` outside `1..=len`.
    ChannelIndexOutOfRange {
        /// The index asked for.
        index: u16,
        /// The table length.
        len: usize,
    },
}

impl fmt::Display for HopPlanError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::EmptyTable => write!(f, "hop table is empty"),
            Self::TableTooLong(n) => write!(f, "hop table has {n} entries, more than 65535"),
            Self::ZeroFrequency(i) => write!(f, "hop table ChannelIndex {i} is 0 kHz"),
            Self::ZeroDwell => write!(f, "hopping dwell is 0 us"),
            Self::ChannelIndexOutOfRange { index, len } => {
                write!(f, "fixed ChannelIndex {index} is outside 1..={len}")
            }
        }
    }
}

impl std::error::Error for HopPlanError {}

/// One problem in a [`ReaderConfig`], named by its key.
#[derive(Debug, Clone, PartialEq)]
pub enum ConfigError {
    /// `antennas` is empty.
    NoAntennas,
    /// `antennas[position]` is 0 (LLRP antenna IDs are 1-based; 0 means "all").
    AntennaIdZero {
        /// Position in `antennas`.
        position: usize,
    },
    /// `mode_identifier` is not in the R420 capture's mode table.
    UnknownMode(u16),
    /// `q_step` outside (0, 1].
    QStepOutOfRange(f64),
    /// `initial_qfp` outside [0, 15].
    InitialQfpOutOfRange(f64),
    /// `persistence.s1_min_us > persistence.s1_max_us`.
    S1PersistenceInverted {
        /// Configured minimum.
        min_us: u64,
        /// Configured maximum.
        max_us: u64,
    },
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoAntennas => write!(f, "antennas: empty"),
            Self::AntennaIdZero { position } => {
                write!(f, "antennas[{position}]: antenna ID 0 (IDs are 1-based)")
            }
            Self::UnknownMode(m) => write!(f, "mode_identifier: {m} not in the R420 mode table"),
            Self::QStepOutOfRange(c) => write!(f, "q_step: {c} outside (0, 1]"),
            Self::InitialQfpOutOfRange(q) => write!(f, "initial_qfp: {q} outside [0, 15]"),
            Self::S1PersistenceInverted { min_us, max_us } => {
                write!(f, "persistence: s1_min_us {min_us} > s1_max_us {max_us}")
            }
        }
    }
}

/// Errors of this module.
#[derive(Debug, Clone, PartialEq)]
pub enum ScheduleError {
    /// The hop plan is invalid.
    HopPlan(HopPlanError),
    /// The reader configuration has these problems (all of them, not only the first).
    InvalidConfig(Vec<ConfigError>),
    /// `mode_identifier` is not in the R420 capture's mode table.
    UnknownMode(u16),
    /// `schedule` was asked for an interval starting before the end of the previous one.
    IntervalOverlapsPast {
        /// Requested start, µs.
        from_us: u64,
        /// End of what was already handed out, µs.
        emitted_until_us: u64,
    },
}

impl fmt::Display for ScheduleError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::HopPlan(e) => write!(f, "hop plan: {e}"),
            Self::InvalidConfig(errs) => {
                write!(f, "invalid reader config:")?;
                for e in errs {
                    write!(f, " {e};")?;
                }
                Ok(())
            }
            Self::UnknownMode(m) => write!(f, "mode {m} not in the R420 mode table"),
            Self::IntervalOverlapsPast {
                from_us,
                emitted_until_us,
            } => write!(
                f,
                "interval starts at {from_us} us, before {emitted_until_us} us already scheduled"
            ),
        }
    }
}

impl std::error::Error for ScheduleError {}

impl From<HopPlanError> for ScheduleError {
    fn from(e: HopPlanError) -> Self {
        Self::HopPlan(e)
    }
}

// ---------------------------------------------------------------------------------------------
// Hop plan
// ---------------------------------------------------------------------------------------------

/// The serialised form of a [`HopPlan`]; deserialising goes through [`HopPlan::try_from`], so a
/// `HopPlan` is always valid.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HopPlanSpec {
    /// Frequencies in `ChannelIndex` order (index 1 first), kHz, as in LLRP `FrequencyHopTable`.
    pub frequencies_khz: Vec<u32>,
    /// Dwell per channel, µs (ignored when `fixed_channel_index` is set).
    pub dwell_us: u64,
    /// How long the reader had been hopping at t = 0, µs.
    #[serde(default)]
    pub phase_offset_us: u64,
    /// `Some(i)`: no hopping, always 1-based `ChannelIndex` `i` of the table.
    #[serde(default)]
    pub fixed_channel_index: Option<u16>,
}

/// A region's hop table and dwell: which channel the reader is on at any time.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "HopPlanSpec", into = "HopPlanSpec")]
pub struct HopPlan {
    frequencies_khz: Vec<u32>,
    dwell_us: u64,
    phase_offset_us: u64,
    fixed: Option<u16>,
}

impl TryFrom<HopPlanSpec> for HopPlan {
    type Error = HopPlanError;

    fn try_from(s: HopPlanSpec) -> Result<Self, Self::Error> {
        let plan = match s.fixed_channel_index {
            Some(i) => HopPlan::fixed(s.frequencies_khz, i)?,
            None => HopPlan::hopping(s.frequencies_khz, s.dwell_us)?,
        };
        Ok(plan.with_phase_offset_us(s.phase_offset_us))
    }
}

impl From<HopPlan> for HopPlanSpec {
    fn from(p: HopPlan) -> Self {
        HopPlanSpec {
            frequencies_khz: p.frequencies_khz,
            dwell_us: p.dwell_us,
            phase_offset_us: p.phase_offset_us,
            fixed_channel_index: p.fixed,
        }
    }
}

fn check_table(frequencies_khz: &[u32]) -> Result<(), HopPlanError> {
    if frequencies_khz.is_empty() {
        return Err(HopPlanError::EmptyTable);
    }
    if frequencies_khz.len() > usize::from(u16::MAX) {
        return Err(HopPlanError::TableTooLong(frequencies_khz.len()));
    }
    if let Some(pos) = frequencies_khz.iter().position(|&f| f == 0) {
        // pos < 65535 was checked just above.
        return Err(HopPlanError::ZeroFrequency(pos as u16 + 1));
    }
    Ok(())
}

impl HopPlan {
    /// A hopping plan: `ChannelIndex` advances by one every `dwell_us`, wrapping after the last.
    ///
    /// # Errors
    /// Empty table, a 0 kHz entry, more than 65535 entries, or a zero dwell.
    pub fn hopping(frequencies_khz: Vec<u32>, dwell_us: u64) -> Result<Self, HopPlanError> {
        check_table(&frequencies_khz)?;
        if dwell_us == 0 {
            return Err(HopPlanError::ZeroDwell);
        }
        Ok(HopPlan {
            frequencies_khz,
            dwell_us,
            phase_offset_us: 0,
            fixed: None,
        })
    }

    /// A fixed-frequency plan: always `channel_index` (1-based) of `frequencies_khz`, as with
    /// `ImpinjFixedFrequencyList` (notes, custom parameter 26).
    ///
    /// # Errors
    /// Empty or bad table, or `channel_index` outside `1..=len`.
    pub fn fixed(frequencies_khz: Vec<u32>, channel_index: u16) -> Result<Self, HopPlanError> {
        check_table(&frequencies_khz)?;
        if channel_index == 0 || usize::from(channel_index) > frequencies_khz.len() {
            return Err(HopPlanError::ChannelIndexOutOfRange {
                index: channel_index,
                len: frequencies_khz.len(),
            });
        }
        Ok(HopPlan {
            frequencies_khz,
            dwell_us: 0,
            phase_offset_us: 0,
            fixed: Some(channel_index),
        })
    }

    /// The China 920–925 MHz table (16 channels from 920.625 MHz, 250 kHz apart) hopped in
    /// sequence with a 2 s dwell (thesis §3.3.1).
    pub fn china() -> Self {
        HopPlan {
            frequencies_khz: china_table_khz(),
            dwell_us: CHINA_DWELL_US,
            phase_offset_us: 0,
            fixed: None,
        }
    }

    /// The FCC table in the notes' `ChannelIndex` order, 0.204 s dwell (notes "Hopping (FCC)").
    pub fn fcc() -> Self {
        HopPlan {
            frequencies_khz: FCC_HOP_TABLE_KHZ.to_vec(),
            dwell_us: FCC_DWELL_US,
            phase_offset_us: 0,
            fixed: None,
        }
    }

    /// The orien3d scene: China table, fixed at `ChannelIndex` 1 = 920.625 MHz (thesis §5.7).
    pub fn orien3d_fixed() -> Self {
        HopPlan {
            frequencies_khz: china_table_khz(),
            dwell_us: 0,
            phase_offset_us: 0,
            fixed: Some(1),
        }
    }

    /// The same plan with the hop sequence advanced by `offset_us` at t = 0 (the reader has been
    /// hopping since boot). No effect on a fixed plan.
    pub fn with_phase_offset_us(mut self, offset_us: u64) -> Self {
        self.phase_offset_us = offset_us;
        self
    }

    /// The hop table, kHz, in `ChannelIndex` order.
    pub fn frequencies_khz(&self) -> &[u32] {
        &self.frequencies_khz
    }

    /// Dwell per channel, µs; `None` for a fixed plan.
    pub fn dwell_us(&self) -> Option<u64> {
        self.fixed.is_none().then_some(self.dwell_us)
    }

    /// Channel at time `t_us`: (1-based `ChannelIndex`, frequency in Hz).
    pub fn channel_at(&self, t_us: u64) -> (u16, u32) {
        let index = match self.fixed {
            Some(i) => i,
            None => {
                let hop = t_us.saturating_add(self.phase_offset_us) / self.dwell_us;
                // The table has ≤ 65535 entries (checked at construction), so this fits a u16.
                (hop % self.frequencies_khz.len() as u64) as u16 + 1
            }
        };
        let khz = self.frequencies_khz[usize::from(index) - 1];
        (index, khz.saturating_mul(1000))
    }

    /// First channel boundary strictly after `t_us`, µs; `None` for a fixed plan (or past
    /// `u64::MAX`).
    pub fn next_boundary_after_us(&self, t_us: u64) -> Option<u64> {
        if self.fixed.is_some() {
            return None;
        }
        let shifted = t_us.checked_add(self.phase_offset_us)?;
        let next = (shifted / self.dwell_us)
            .checked_add(1)?
            .checked_mul(self.dwell_us)?;
        Some(next - self.phase_offset_us)
    }
}

fn china_table_khz() -> Vec<u32> {
    llrp::emulator::Region::China.hop_table_khz()
}

// ---------------------------------------------------------------------------------------------
// Reader modes and link timing
// ---------------------------------------------------------------------------------------------

/// Tag-to-reader encoding (LLRP `M`: 0 FM0, 1 Miller 2, 2 Miller 4, 3 Miller 8).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum TagEncoding {
    /// FM0 baseband, one BLF period per bit.
    Fm0,
    /// Miller, 2 subcarrier cycles per bit.
    Miller2,
    /// Miller, 4 subcarrier cycles per bit.
    Miller4,
    /// Miller, 8 subcarrier cycles per bit.
    Miller8,
}

impl TagEncoding {
    /// BLF periods per bit (Gen2, "Tag-to-Interrogator communications").
    pub fn cycles_per_bit(self) -> u32 {
        match self {
            Self::Fm0 => 1,
            Self::Miller2 => 2,
            Self::Miller4 => 4,
            Self::Miller8 => 8,
        }
    }
}

/// One entry of the reader's `UHFC1G2RFModeTable`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RfMode {
    /// LLRP `ModeIdentifier` (what `C1G2RFControl.ModeIndex` carries, notes "Reader modes").
    pub mode_identifier: u16,
    /// Tag-to-reader encoding.
    pub encoding: TagEncoding,
    /// Backscatter link frequency, Hz. The R420 reports this in the LLRP `BDR` field, which LLRP
    /// 1.0.1 §15.2.1.1.2.1 calls a data rate in bps; read as a data rate, mode 2 (Miller 4, 274000)
    /// would need a 1.1 MHz BLF, beyond Gen2's 640 kHz, and the thesis (§4.2.1) reads mode 3's
    /// 170.6 kHz as BLF; so it is BLF.
    pub blf_hz: u32,
    /// LLRP `PIE`: 1000 × data-1 / data-0 length (1500–2000).
    pub pie_milli: u16,
    /// Tari (data-0 length), ns.
    pub tari_ns: u32,
}

/// The R420's fixed modes. Source: R420 capture `GetReaderCapabilitiesResponse`
/// (`conformance/llrp/r420-edgex`, firmware 5.14.0.240): ModeIdentifier, M, BDR, PIE, Tari.
pub const R420_MODES: [RfMode; 5] = [
    // 0 Max Throughput: FM0, 640 kHz, PIE 1.5, Tari 6.25 µs (DSB-ASK).
    RfMode {
        mode_identifier: 0,
        encoding: TagEncoding::Fm0,
        blf_hz: 640_000,
        pie_milli: 1500,
        tari_ns: 6250,
    },
    // 1 Hybrid: Miller 2, 640 kHz, PIE 1.5, Tari 6.25 µs.
    RfMode {
        mode_identifier: 1,
        encoding: TagEncoding::Miller2,
        blf_hz: 640_000,
        pie_milli: 1500,
        tari_ns: 6250,
    },
    // 2 Dense Reader M4: Miller 4, 274 kHz, PIE 2.0, Tari 20 µs (PR-ASK).
    RfMode {
        mode_identifier: 2,
        encoding: TagEncoding::Miller4,
        blf_hz: 274_000,
        pie_milli: 2000,
        tari_ns: 20_000,
    },
    // 3 Dense Reader M8: Miller 8, 170.6 kHz, PIE 2.0, Tari 20 µs.
    RfMode {
        mode_identifier: 3,
        encoding: TagEncoding::Miller8,
        blf_hz: 170_600,
        pie_milli: 2000,
        tari_ns: 20_000,
    },
    // 4 Max Miller: Miller 4, 640 kHz, PIE 1.5, Tari 7.14 µs.
    RfMode {
        mode_identifier: 4,
        encoding: TagEncoding::Miller4,
        blf_hz: 640_000,
        pie_milli: 1500,
        tari_ns: 7140,
    },
];

/// AutoSet identifiers in the R420 capture (1000 AutoSet Dense Reader, 1002 AutoSet Static,
/// 1003 AutoSet Static Fast, 1004 AutoSet Static DRM, 1005). Their capture entries are
/// placeholders (BDR 40000, DR 0) and Impinj does not publish the AutoSet algorithm.
pub const R420_AUTOSET_MODES: [u16; 5] = [1000, 1002, 1003, 1004, 1005];

/// The fixed mode every AutoSet identifier is modelled as: 2, Dense Reader M4, what AutoSet Dense
/// settles on in a dense field. Impinj documents mode 1000 as "listens to RF environment before
/// selecting reader mode 1 to 5" (support.impinj.com, "Reader Modes (RF Modes) Made Easy") and
/// publishes no more of the algorithm, so which of 1-5 it picks in a quiet field is unknown: in
/// 40-tag scenes mode 1 reads each tag every 60 ms, mode 4 every 92 ms, mode 2 every 220 ms
/// (`forty_tags_interval_against_thesis`); the thesis' 0.08 s (§3.4.5) lies between the two
/// fast modes AutoSet may pick in a quiet room, and mode 2 cannot reach it (3.76 ms a slot,
/// ≥ 150 ms for 40 reads). Assumption kept: a gantry shares its hall with other readers;
/// choose a fixed mode explicitly to avoid it (issue 12 item 6).
pub const AUTOSET_EFFECTIVE_MODE: u16 = 2;

/// The mode the reader effectively runs for `mode_identifier` (AutoSet → [`AUTOSET_EFFECTIVE_MODE`]).
///
/// # Errors
/// [`ScheduleError::UnknownMode`] for an identifier the R420 capture does not list (5 included:
/// the notes list it but the capture does not, and the notes say to trust the capabilities).
pub fn r420_mode(mode_identifier: u16) -> Result<RfMode, ScheduleError> {
    let id = if R420_AUTOSET_MODES.contains(&mode_identifier) {
        AUTOSET_EFFECTIVE_MODE
    } else {
        mode_identifier
    };
    R420_MODES
        .iter()
        .copied()
        .find(|m| m.mode_identifier == id)
        .ok_or(ScheduleError::UnknownMode(mode_identifier))
}

/// The reader command that opens a slot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Command {
    /// `Query` (with preamble): opens a round.
    Query,
    /// `QueryAdjust` (frame-sync): new Q, tags redraw slots.
    QueryAdjust,
    /// `QueryRep` (frame-sync): next slot.
    QueryRep,
}

/// Gen2 durations of one reader mode, ns (Gen2 R=>T and T=>R signalling, link timing table).
///
/// R=>T bits are counted at the mean PIE symbol, (data-0 + data-1)/2. Empty slot: the reader
/// waits T1 plus one tag preamble for a reply that does not come (at least T4). Collided slot: a
/// full RN16 of garble plus T2. Successful slot: RN16, T2, ACK, T1, PC+EPC+CRC, T2.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct LinkTiming {
    /// `Query` with preamble (delimiter, data-0, RTcal, TRcal).
    pub query_ns: u64,
    /// `QueryRep` with frame-sync.
    pub query_rep_ns: u64,
    /// `QueryAdjust` with frame-sync.
    pub query_adjust_ns: u64,
    /// `ACK` with frame-sync.
    pub ack_ns: u64,
    /// T1, reader command end to tag reply.
    pub t1_ns: u64,
    /// T2, tag reply end to next command.
    pub t2_ns: u64,
    /// Wait after a command before declaring the slot empty.
    pub empty_wait_ns: u64,
    /// RN16 reply with preamble and end symbol.
    pub rn16_ns: u64,
    /// PC+EPC+CRC reply with preamble and end symbol.
    pub epc_ns: u64,
}

impl LinkTiming {
    /// Durations for `mode`.
    pub fn for_mode(mode: &RfMode) -> Self {
        let tari = f64::from(mode.tari_ns);
        let data1 = tari * f64::from(mode.pie_milli) / 1000.0;
        let rtcal = tari + data1;
        let blf = f64::from(mode.blf_hz.max(1));
        let tpri = 1e9 / blf;
        let trcal = DIVIDE_RATIO * tpri;
        let bit = (tari + data1) / 2.0;
        let frame_sync = DELIMITER_NS + tari + rtcal;
        let preamble = frame_sync + trcal;
        let symbol = f64::from(mode.encoding.cycles_per_bit()) * tpri;
        let tag_preamble = match mode.encoding {
            TagEncoding::Fm0 => FM0_PREAMBLE_SYMBOLS,
            _ => MILLER_PREAMBLE_SYMBOLS,
        };
        let t1 = rtcal.max(T1_TPRI * tpri);
        let ns = |x: f64| x.round() as u64;
        LinkTiming {
            query_ns: ns(preamble + QUERY_BITS * bit),
            query_rep_ns: ns(frame_sync + QUERY_REP_BITS * bit),
            query_adjust_ns: ns(frame_sync + QUERY_ADJUST_BITS * bit),
            ack_ns: ns(frame_sync + ACK_BITS * bit),
            t1_ns: ns(t1),
            t2_ns: ns(T2_TPRI * tpri),
            empty_wait_ns: ns((t1 + tag_preamble * symbol).max(T4_RTCAL * rtcal)),
            rn16_ns: ns((tag_preamble + RN16_BITS + END_SYMBOLS) * symbol),
            epc_ns: ns((tag_preamble + EPC_REPLY_BITS + END_SYMBOLS) * symbol),
        }
    }

    /// Duration of `cmd`.
    pub fn command_ns(&self, cmd: Command) -> u64 {
        match cmd {
            Command::Query => self.query_ns,
            Command::QueryAdjust => self.query_adjust_ns,
            Command::QueryRep => self.query_rep_ns,
        }
    }

    /// Empty slot opened by `cmd`.
    pub fn empty_slot_ns(&self, cmd: Command) -> u64 {
        self.command_ns(cmd) + self.empty_wait_ns
    }

    /// Collided slot opened by `cmd`.
    pub fn collided_slot_ns(&self, cmd: Command) -> u64 {
        self.command_ns(cmd) + self.t1_ns + self.rn16_ns + self.t2_ns
    }

    /// From the start of `cmd` to the end of the EPC reply (the read's timestamp).
    pub fn read_offset_ns(&self, cmd: Command) -> u64 {
        self.command_ns(cmd)
            + 2 * self.t1_ns
            + self.rn16_ns
            + self.t2_ns
            + self.ack_ns
            + self.epc_ns
    }

    /// Successful slot opened by `cmd`.
    pub fn success_slot_ns(&self, cmd: Command) -> u64 {
        self.read_offset_ns(cmd) + self.t2_ns
    }

    /// Air time of one lone-tag round: a `Query` at Q = 0 answered by the single tag; its
    /// one-slot frame then had no collision, so the round is over (what [`ROUND_SETUP_NS`] is
    /// calibrated against).
    pub fn lone_tag_cycle_ns(&self) -> u64 {
        self.success_slot_ns(Command::Query)
    }
}

// ---------------------------------------------------------------------------------------------
// Sessions, search modes, configuration
// ---------------------------------------------------------------------------------------------

/// Gen2 session whose inventoried flag the rounds use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Session {
    /// S0: flag kept while energised, lost at once when not (thesis Tables 4.2, 5.2).
    S0,
    /// S1: flag decays after 0.5–5 s, energised or not.
    S1,
    /// S2: kept while energised, and for > 2 s unpowered.
    S2,
    /// S3: as S2.
    S3,
}

/// Impinj inventory search mode (`ImpinjInventorySearchMode`, notes custom parameter 23).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SearchMode {
    /// Rounds alternate target A and B, so every energised tag answers every round (2).
    DualTarget,
    /// Target A only: a tag read flips to B and is read again only when its flag decays (1).
    SingleTarget,
    /// Single target whose B flags are held while the tag stays energised, so a tag is read once
    /// per stay in the field plus persistence (3). Modelled after Impinj's description of
    /// TagFocus; not verified here.
    SingleTargetWithSuppression,
}

/// Persistence bounds (Gen2 table "Tag flags and persistence values"); each tag draws its S1 persistence once, uniformly.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Persistence {
    /// S1 lower bound, µs.
    pub s1_min_us: u64,
    /// S1 upper bound, µs.
    pub s1_max_us: u64,
    /// S2/S3 unpowered persistence, µs.
    pub s23_unpowered_us: u64,
}

impl Default for Persistence {
    fn default() -> Self {
        Persistence {
            s1_min_us: S1_MIN_PERSISTENCE_US,
            s1_max_us: S1_MAX_PERSISTENCE_US,
            s23_unpowered_us: S23_UNPOWERED_PERSISTENCE_US,
        }
    }
}

/// What the reader was told (the ROSpec/AISpec settings that shape the schedule).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReaderConfig {
    /// `C1G2RFControl.ModeIndex` (a ModeIdentifier of the R420 table).
    pub mode_identifier: u16,
    /// AISpec antenna IDs, visited in this order.
    pub antennas: Vec<u16>,
    /// Hop plan.
    pub hop_plan: HopPlan,
    /// Gen2 session.
    pub session: Session,
    /// Search mode.
    pub search_mode: SearchMode,
    /// Annex D step C.
    pub q_step: f64,
    /// Qfp of each antenna before its first round.
    pub initial_qfp: f64,
    /// Persistence bounds.
    pub persistence: Persistence,
}

impl ReaderConfig {
    /// The thesis' reader settings: mode 1000, one antenna (port 1), S0, dual target
    /// (thesis Tables 4.2 and 5.2), Annex D defaults, Gen2 persistence, the given hop plan.
    pub fn thesis_default(hop_plan: HopPlan) -> Self {
        ReaderConfig {
            mode_identifier: 1000,
            antennas: vec![1],
            hop_plan,
            session: Session::S0,
            search_mode: SearchMode::DualTarget,
            q_step: DEFAULT_Q_STEP,
            initial_qfp: DEFAULT_INITIAL_QFP,
            persistence: Persistence::default(),
        }
    }

    /// Every problem of this configuration, each named by its key.
    ///
    /// # Errors
    /// The list of [`ConfigError`]s when there is at least one.
    pub fn validate(&self) -> Result<(), Vec<ConfigError>> {
        let mut errs = Vec::new();
        if self.antennas.is_empty() {
            errs.push(ConfigError::NoAntennas);
        }
        for (position, &a) in self.antennas.iter().enumerate() {
            if a == 0 {
                errs.push(ConfigError::AntennaIdZero { position });
            }
        }
        if r420_mode(self.mode_identifier).is_err() {
            errs.push(ConfigError::UnknownMode(self.mode_identifier));
        }
        if !(self.q_step > 0.0 && self.q_step <= 1.0) {
            errs.push(ConfigError::QStepOutOfRange(self.q_step));
        }
        if !(0.0..=MAX_Q).contains(&self.initial_qfp) {
            errs.push(ConfigError::InitialQfpOutOfRange(self.initial_qfp));
        }
        if self.persistence.s1_min_us > self.persistence.s1_max_us {
            errs.push(ConfigError::S1PersistenceInverted {
                min_us: self.persistence.s1_min_us,
                max_us: self.persistence.s1_max_us,
            });
        }
        if errs.is_empty() {
            Ok(())
        } else {
            Err(errs)
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Output
// ---------------------------------------------------------------------------------------------

/// One singulation: the reader got tag `tag`'s EPC at `t_us` (end of the EPC reply).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ScheduledRead {
    /// Simulated time of the read, µs.
    pub t_us: u64,
    /// Index of the tag (as the callback knows it).
    pub tag: usize,
    /// Antenna ID (1-based port).
    pub antenna: u16,
    /// 1-based `ChannelIndex` into the hop table.
    pub channel_index: u16,
    /// Carrier frequency, Hz.
    pub frequency_hz: u32,
}

// ---------------------------------------------------------------------------------------------
// Scheduler
// ---------------------------------------------------------------------------------------------

#[derive(Debug, Clone)]
struct TagState {
    /// Inventoried flag of the configured session: false = A, true = B.
    flag_b: bool,
    /// When the flag last went to B (or was refreshed), ns.
    b_since_ns: u64,
    /// This tag's S1 persistence, ns.
    s1_persistence_ns: u64,
    /// Since when the tag has been seen unpowered (CW off or not energised), ns.
    unpowered_since_ns: Option<u64>,
}

#[derive(Debug, Clone)]
struct Round {
    target_b: bool,
    q: u8,
    qfp: f64,
    /// Slots used since the last `Query`/`QueryAdjust`.
    frame_slots: u32,
    participants: Vec<usize>,
    counters: Vec<u32>,
    next: Command,
    collided_pending: bool,
    slots: u32,
    reads: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Op {
    /// Reader set-up before a round ([`ROUND_SETUP_NS`]).
    RoundSetup,
    /// The `Query`: sample who is energised, draw slots.
    RoundQuery,
    /// One slot of the round.
    Slot,
}

/// Reads as the reader would make them, interval after interval, with state kept across calls.
#[derive(Debug, Clone)]
pub struct Scheduler {
    config: ReaderConfig,
    mode: RfMode,
    timing: LinkTiming,
    seed: u64,
    rng: ChaCha8Rng,
    tags: Vec<TagState>,
    t_ns: u64,
    op: Op,
    antenna_pos: usize,
    round_in_visit: u8,
    visit_after_power_up: bool,
    next_target_a: bool,
    last_target_b: bool,
    round: Option<Round>,
    /// Tags singulated in the last round on each antenna (`None` before the first).
    last_round_reads: Vec<Option<u32>>,
    channel: (u16, u32),
    boundary_ns: Option<u64>,
    pending: Option<ScheduledRead>,
    emitted_until_us: u64,
}

impl Scheduler {
    /// A reader powered up at t = 0 with `tag_count` tags (indices `0..tag_count`) in the world.
    ///
    /// # Errors
    /// [`ScheduleError::InvalidConfig`] with every problem of `config`.
    pub fn new(config: ReaderConfig, tag_count: usize, seed: u64) -> Result<Self, ScheduleError> {
        config.validate().map_err(ScheduleError::InvalidConfig)?;
        let mode = r420_mode(config.mode_identifier)?;
        let timing = LinkTiming::for_mode(&mode);
        let last_round_reads = vec![None; config.antennas.len()];
        let mut s = Scheduler {
            config,
            mode,
            timing,
            seed,
            rng: ChaCha8Rng::seed_from_u64(seed),
            tags: Vec::new(),
            t_ns: 0,
            op: Op::RoundSetup,
            antenna_pos: 0,
            round_in_visit: 0,
            visit_after_power_up: true,
            next_target_a: true,
            last_target_b: false,
            round: None,
            last_round_reads,
            channel: (0, 0),
            boundary_ns: None,
            pending: None,
            emitted_until_us: 0,
        };
        s.set_tag_count(tag_count);
        // Power-up: the first command waits for the CW to settle (Gen2 Ts).
        s.t_ns = CW_SETTLE_NS;
        s.refresh_channel();
        Ok(s)
    }

    /// Change the tag population, effective at the end of the interval last scheduled: new
    /// indices start unread (flag A); dropped indices vanish, also from a round in progress and
    /// from a read decided but not yet handed out.
    pub fn set_tag_count(&mut self, n: usize) {
        let persistence = self.config.persistence;
        while self.tags.len() < n {
            let index = self.tags.len() as u64;
            // A stream per tag, so a tag's chip persistence does not depend on call order.
            let mut chip = ChaCha8Rng::seed_from_u64(self.seed);
            chip.set_stream(index.wrapping_add(1));
            let s1_us = chip.gen_range(persistence.s1_min_us..=persistence.s1_max_us);
            self.tags.push(TagState {
                flag_b: false,
                b_since_ns: 0,
                s1_persistence_ns: s1_us.saturating_mul(1000),
                unpowered_since_ns: None,
            });
        }
        self.tags.truncate(n);
        // A read already decided but not yet handed out belongs to a tag that has now vanished.
        if self.pending.is_some_and(|r| r.tag >= n) {
            self.pending = None;
        }
        if let Some(r) = self.round.as_mut() {
            let (participants, counters) = r
                .participants
                .iter()
                .zip(&r.counters)
                .filter(|(&tag, _)| tag < n)
                .map(|(&tag, &c)| (tag, c))
                .unzip();
            r.participants = participants;
            r.counters = counters;
        }
    }

    /// Number of tags in the world.
    pub fn tag_count(&self) -> usize {
        self.tags.len()
    }

    /// The mode the reader effectively runs (AutoSet resolved).
    pub fn effective_mode(&self) -> RfMode {
        self.mode
    }

    /// The Gen2 durations in use.
    pub fn link_timing(&self) -> LinkTiming {
        self.timing
    }

    /// The configuration.
    pub fn config(&self) -> &ReaderConfig {
        &self.config
    }

    /// Reads with `from_us <= t_us < to_us`, in time order. Successive calls must not go back in
    /// time: `[a, b)` then `[b, c)` gives exactly the reads of `[a, c)`. A gap (`from_us` after the
    /// previous `to_us`) is simulated and its reads dropped. `to_us <= from_us` gives no reads.
    ///
    /// # Errors
    /// [`ScheduleError::IntervalOverlapsPast`] when `from_us` is before the previous `to_us`.
    pub fn schedule<F>(
        &mut self,
        from_us: u64,
        to_us: u64,
        mut readable: F,
    ) -> Result<Vec<ScheduledRead>, ScheduleError>
    where
        F: FnMut(usize, u16, u16, u64) -> bool,
    {
        if from_us < self.emitted_until_us {
            return Err(ScheduleError::IntervalOverlapsPast {
                from_us,
                emitted_until_us: self.emitted_until_us,
            });
        }
        let mut out = Vec::new();
        if to_us <= from_us {
            return Ok(out);
        }
        let to_ns = to_us.saturating_mul(1000);
        loop {
            if let Some(r) = self.pending {
                if r.t_us >= to_us {
                    break;
                }
                if r.t_us >= from_us {
                    out.push(r);
                }
                self.pending = None;
            }
            if self.t_ns >= to_ns {
                break;
            }
            self.pending = self.step(&mut readable);
        }
        self.emitted_until_us = to_us;
        Ok(out)
    }

    // --- simulation -----------------------------------------------------------------------

    fn antenna(&self) -> u16 {
        self.config.antennas[self.antenna_pos]
    }

    fn refresh_channel(&mut self) {
        let t_us = self.t_ns / 1000;
        self.channel = self.config.hop_plan.channel_at(t_us);
        self.boundary_ns = self
            .config
            .hop_plan
            .next_boundary_after_us(t_us)
            .map(|b| b.saturating_mul(1000));
    }

    /// Does an operation of `dur_ns` starting now end before the dwell does?
    fn fits(&self, dur_ns: u64) -> bool {
        match self.boundary_ns {
            None => true,
            Some(b) => self.t_ns.saturating_add(dur_ns) < b,
        }
    }

    /// CW off, wait at least `min_on_ns`, CW on and settled. Every tag loses power.
    fn cw_cycle(&mut self, min_on_ns: u64) {
        let off_at = self.t_ns;
        for tag in &mut self.tags {
            tag.unpowered_since_ns.get_or_insert(off_at);
        }
        let on = off_at.saturating_add(CW_FALL_NS + CW_OFF_NS).max(min_on_ns);
        self.t_ns = on.saturating_add(CW_SETTLE_NS);
        self.visit_after_power_up = true;
        self.refresh_channel();
    }

    /// The dwell is over: hop, then redo the interrupted round on the same antenna (in S0 with
    /// target A: the CW gap has reset every tag to A).
    fn hop(&mut self) {
        self.round = None;
        let boundary = self.boundary_ns.unwrap_or(self.t_ns);
        self.cw_cycle(boundary);
        if self.config.session == Session::S0 {
            self.next_target_a = true;
        }
        self.op = Op::RoundSetup;
    }

    fn step<F>(&mut self, readable: &mut F) -> Option<ScheduledRead>
    where
        F: FnMut(usize, u16, u16, u64) -> bool,
    {
        match self.op {
            Op::RoundSetup => {
                let need = ROUND_SETUP_NS + self.timing.success_slot_ns(Command::Query);
                if self.fits(need) {
                    self.t_ns += ROUND_SETUP_NS;
                    self.op = Op::RoundQuery;
                } else {
                    self.hop();
                }
                None
            }
            Op::RoundQuery => {
                self.round_query(readable);
                None
            }
            Op::Slot => self.slot(readable),
        }
    }

    /// Dual target alternates A→B→A from round to round; a visit to a new port starts with A, and
    /// so does the first round after a CW gap in S0 (every tag is A again).
    fn round_target_b(&self) -> bool {
        matches!(self.config.search_mode, SearchMode::DualTarget)
            && !self.next_target_a
            && !self.last_target_b
    }

    /// Update tag `i`'s flag for being (or not being) energised at `now`.
    fn observe(&mut self, i: usize, energised: bool, now: u64) {
        let session = self.config.session;
        let s23 = self
            .config
            .persistence
            .s23_unpowered_us
            .saturating_mul(1000);
        let suppress = self.config.search_mode == SearchMode::SingleTargetWithSuppression;
        let tag = &mut self.tags[i];
        if !energised {
            tag.unpowered_since_ns.get_or_insert(now);
            return;
        }
        if let Some(since) = tag.unpowered_since_ns.take() {
            match session {
                Session::S0 => tag.flag_b = false,
                Session::S2 | Session::S3 => {
                    if now.saturating_sub(since) > s23 {
                        tag.flag_b = false;
                    }
                }
                Session::S1 => {}
            }
        }
        if session == Session::S1
            && tag.flag_b
            && now >= tag.b_since_ns.saturating_add(tag.s1_persistence_ns)
        {
            tag.flag_b = false;
        }
        if suppress && tag.flag_b {
            tag.b_since_ns = now;
        }
    }

    fn round_query<F>(&mut self, readable: &mut F)
    where
        F: FnMut(usize, u16, u16, u64) -> bool,
    {
        let now = self.t_ns;
        let t_us = now / 1000;
        let antenna = self.antenna();
        let channel_index = self.channel.0;
        let target_b = self.round_target_b();
        self.next_target_a = false;
        self.last_target_b = target_b;
        let mut participants = Vec::new();
        for i in 0..self.tags.len() {
            let energised = readable(i, antenna, channel_index, t_us);
            self.observe(i, energised, now);
            if energised && self.tags[i].flag_b == target_b {
                participants.push(i);
            }
        }
        // Start Q: log2 of the population this antenna singulated last round (the reader's own
        // estimate; LLRP 1.0.1 §15.2.1.2.1.3 leaves the start Q of a Query to the reader).
        let q = match self.last_round_reads[self.antenna_pos] {
            None => round_q(self.config.initial_qfp),
            Some(n) => round_q(f64::from(n.max(1)).log2()),
        };
        let counters = participants
            .iter()
            .map(|_| self.rng.gen_range(0..(1u32 << q)))
            .collect();
        self.round = Some(Round {
            target_b,
            q,
            qfp: f64::from(q),
            frame_slots: 0,
            participants,
            counters,
            next: Command::Query,
            collided_pending: false,
            slots: 0,
            reads: 0,
        });
        self.op = Op::Slot;
    }

    fn slot<F>(&mut self, readable: &mut F) -> Option<ScheduledRead>
    where
        F: FnMut(usize, u16, u16, u64) -> bool,
    {
        let mut round = self.round.take()?;
        let cmd = round.next;
        if !self.fits(self.timing.success_slot_ns(cmd)) {
            self.hop();
            return None;
        }
        if cmd == Command::QueryRep {
            for c in &mut round.counters {
                *c = match *c {
                    0 => PARKED, // replied, not acknowledged: out until redraw
                    PARKED => PARKED,
                    n => n - 1,
                };
            }
        }
        let now = self.t_ns;
        let t_us = now / 1000;
        let antenna = self.antenna();
        let (channel_index, frequency_hz) = self.channel;
        // Tags whose counter is 0 reply, if they are still energised.
        let mut repliers = Vec::new();
        let mut k = 0;
        while k < round.participants.len() {
            if round.counters[k] == 0 {
                let tag = round.participants[k];
                if readable(tag, antenna, channel_index, t_us) {
                    repliers.push(k);
                } else {
                    self.observe(tag, false, now);
                    round.participants.swap_remove(k);
                    round.counters.swap_remove(k);
                    continue;
                }
            }
            k += 1;
        }
        let c = self.config.q_step;
        let mut read = None;
        let dur = match repliers.len() {
            0 => {
                round.qfp = (round.qfp - c).max(0.0);
                self.timing.empty_slot_ns(cmd)
            }
            1 => {
                let k = repliers[0];
                let tag = round.participants[k];
                let t_read = now + self.timing.read_offset_ns(cmd);
                let state = &mut self.tags[tag];
                state.flag_b = !round.target_b;
                state.b_since_ns = t_read;
                round.participants.swap_remove(k);
                round.counters.swap_remove(k);
                round.reads += 1;
                read = Some(ScheduledRead {
                    t_us: t_read / 1000,
                    tag,
                    antenna,
                    channel_index,
                    frequency_hz,
                });
                self.timing.success_slot_ns(cmd)
            }
            _ => {
                round.qfp = (round.qfp + c).min(MAX_Q);
                round.collided_pending = true;
                self.timing.collided_slot_ns(cmd)
            }
        };
        self.t_ns = now + dur;
        round.slots += 1;
        round.frame_slots += 1;
        let mut new_q = round_q(round.qfp);
        if new_q == round.q && round.frame_slots >= 1u32 << round.q {
            // Frame used up. Annex D does not say when a round ends; here: with no collision
            // pending every participant has been read (or left), so the round is over; with
            // collided tags parked, a new frame at least one Q larger.
            if !round.collided_pending {
                let reads = round.reads;
                self.end_round(reads);
                return read;
            }
            new_q = (round.q + 1).max(new_q).min(MAX_Q as u8);
            round.qfp = round.qfp.max(f64::from(new_q));
        }
        if round.slots >= MAX_SLOTS_PER_ROUND {
            let reads = round.reads;
            self.end_round(reads);
            return read;
        }
        if new_q != round.q || round.frame_slots >= 1u32 << round.q {
            round.q = new_q;
            round.next = Command::QueryAdjust;
            round.collided_pending = false;
            round.frame_slots = 0;
            for c in &mut round.counters {
                *c = self.rng.gen_range(0..(1u32 << new_q));
            }
        } else {
            round.next = Command::QueryRep;
        }
        self.round = Some(round);
        read
    }

    fn end_round(&mut self, reads_in_round: u32) {
        self.round = None;
        self.last_round_reads[self.antenna_pos] = Some(reads_in_round);
        self.op = Op::RoundSetup;
        self.round_in_visit += 1;
        let visit_over = match self.config.search_mode {
            SearchMode::DualTarget => {
                // In S0, right after a power-up every tag is A; if the A round read nobody, the
                // B round has nobody to read.
                self.round_in_visit >= 2
                    || (self.config.session == Session::S0
                        && self.visit_after_power_up
                        && reads_in_round == 0)
            }
            SearchMode::SingleTarget | SearchMode::SingleTargetWithSuppression => true,
        };
        if !visit_over {
            return;
        }
        self.round_in_visit = 0;
        let prev = self.antenna();
        self.antenna_pos = (self.antenna_pos + 1) % self.config.antennas.len();
        if self.antenna() != prev {
            self.next_target_a = true;
            self.cw_cycle(0);
            self.t_ns = self
                .t_ns
                .saturating_add(ANTENNA_SWITCH_NS.saturating_sub(CW_CYCLE_NS));
            self.refresh_channel();
        } else {
            self.visit_after_power_up = false;
        }
    }
}

fn round_q(qfp: f64) -> u8 {
    qfp.round().clamp(0.0, MAX_Q) as u8
}

// ---------------------------------------------------------------------------------------------
// Tests
// ---------------------------------------------------------------------------------------------

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn quantile(sorted: &[u64], p: f64) -> u64 {
        if sorted.is_empty() {
            return 0;
        }
        let i = ((sorted.len() - 1) as f64 * p).round() as usize;
        sorted[i]
    }

    fn intervals_of(reads: &[ScheduledRead], tag: usize) -> Vec<u64> {
        let ts: Vec<u64> = reads
            .iter()
            .filter(|r| r.tag == tag)
            .map(|r| r.t_us)
            .collect();
        let mut d: Vec<u64> = ts.windows(2).map(|w| w[1] - w[0]).collect();
        d.sort_unstable();
        d
    }

    fn always(_: usize, _: u16, _: u16, _: u64) -> bool {
        true
    }

    fn run(config: ReaderConfig, tags: usize, seed: u64, secs: u64) -> Vec<ScheduledRead> {
        let mut s = Scheduler::new(config, tags, seed).expect("valid config");
        s.schedule(0, secs * 1_000_000, always).expect("forward")
    }

    #[test]
    fn round_setup_is_the_documented_calibration() {
        let mode2 = r420_mode(1000).expect("autoset");
        assert_eq!(mode2.mode_identifier, 2);
        let cycle = LinkTiming::for_mode(&mode2).lone_tag_cycle_ns();
        println!("mode 2 lone-tag air cycle {cycle} ns");
        // 14.0 ms (notes) = air cycle + ROUND_SETUP_NS, to 1 us.
        assert!((cycle + ROUND_SETUP_NS).abs_diff(14_000_000) < 1_000);
        let mode0 = LinkTiming::for_mode(&r420_mode(0).expect("mode 0")).lone_tag_cycle_ns();
        println!(
            "mode 0 lone-tag air cycle {mode0} ns (setup would be {})",
            14_000_000 - mode0
        );
    }

    #[test]
    fn link_timing_matches_hand_computation_for_mode_3() {
        // Thesis §4.2.1: mode 3 (M8, 170.6 kHz) takes "about 6e-3 s" for a 128-bit EPC packet:
        // 128 * 8 / 170600 = 6.002 ms; with preamble and end symbol, 151 * 8 / 170600.
        let t = LinkTiming::for_mode(&r420_mode(3).expect("mode 3"));
        assert_eq!(t.epc_ns, (151.0 * 8.0 / 170_600.0 * 1e9_f64).round() as u64);
        // Query: delimiter 12.5 + Tari 20 + RTcal 60 + TRcal (64/3)/170.6k + 22 bits * 30 us.
        let trcal = 64.0 / 3.0 / 170_600.0 * 1e9;
        assert_eq!(
            t.query_ns,
            (12_500.0 + 20_000.0 + 60_000.0 + trcal + 22.0 * 30_000.0_f64).round() as u64
        );
        assert_eq!(t.t1_ns, 60_000); // max(RTcal = 60 us, 10 Tpri = 58.6 us)
    }

    #[test]
    fn mode_table_is_the_r420_capture() {
        let m = |id| r420_mode(id).expect("known");
        assert_eq!(
            (m(0).blf_hz, m(0).tari_ns, m(0).pie_milli),
            (640_000, 6250, 1500)
        );
        assert_eq!(m(1).encoding, TagEncoding::Miller2);
        assert_eq!(
            (m(2).blf_hz, m(2).tari_ns, m(2).pie_milli),
            (274_000, 20_000, 2000)
        );
        assert_eq!(
            (m(3).encoding, m(3).blf_hz),
            (TagEncoding::Miller8, 170_600)
        );
        assert_eq!((m(4).encoding, m(4).tari_ns), (TagEncoding::Miller4, 7140));
        for id in R420_AUTOSET_MODES {
            assert_eq!(m(id).mode_identifier, AUTOSET_EFFECTIVE_MODE);
        }
        assert_eq!(r420_mode(5), Err(ScheduleError::UnknownMode(5)));
    }

    /// (a) one tag alone on one antenna.
    #[test]
    fn lone_tag_interval_matches_notes() {
        let reads = run(ReaderConfig::thesis_default(HopPlan::fcc()), 1, 1, 60);
        let d = intervals_of(&reads, 0);
        let (med, p99) = (quantile(&d, 0.5), quantile(&d, 0.99));
        let rate = reads.len() as f64 / 60.0;
        println!("(a) lone tag FCC mode 1000: {rate:.1} reads/s, median {med} us, p99 {p99} us (notes: 69.7/s, 14.0 ms, 21 ms)");
        assert!(med.abs_diff(14_000) <= 1_400, "median {med}");
        assert!((14_000..=25_000).contains(&p99), "p99 {p99}");
    }

    /// (b) 4 antennas cycled, the tag seen by all four.
    #[test]
    fn four_antennas_cycle_about_30_ms_apart() {
        let mut c = ReaderConfig::thesis_default(HopPlan::fcc());
        c.antennas = vec![1, 2, 3, 4];
        let reads = run(c, 1, 2, 60);
        let mut cross: Vec<u64> = Vec::new();
        let mut visit: Vec<u64> = Vec::new();
        let mut same: Vec<u64> = Vec::new();
        let mut last_first: Option<u64> = None;
        for w in reads.windows(2) {
            let d = w[1].t_us - w[0].t_us;
            if w[1].antenna != w[0].antenna {
                cross.push(d);
                if let Some(f) = last_first {
                    visit.push(w[1].t_us - f);
                }
                last_first = Some(w[1].t_us);
            } else {
                same.push(d);
            }
        }
        // Antennas visited in AISpec order.
        for w in reads.windows(2) {
            if w[1].antenna != w[0].antenna {
                assert_eq!(w[1].antenna, w[0].antenna % 4 + 1);
            }
        }
        for v in [&mut cross, &mut visit, &mut same] {
            v.sort_unstable();
        }
        let per_antenna: Vec<usize> = (1..=4)
            .map(|a| reads.iter().filter(|r| r.antenna == a).count())
            .collect();
        println!(
            "(b) 4 antennas: cross-antenna gap median {} us, visit period median {} us, within-visit gap median {} us, reads per antenna {per_antenna:?}",
            quantile(&cross, 0.5),
            quantile(&visit, 0.5),
            quantile(&same, 0.5)
        );
        assert!(quantile(&cross, 0.5).abs_diff(30_000) <= 3_000);
        assert!(quantile(&same, 0.5).abs_diff(14_000) <= 1_400);
    }

    /// (b') the empty-visit cost, against the public 4-antenna log (not calibrated).
    #[test]
    fn empty_ports_cost_compared_with_public_log() {
        let mut c = ReaderConfig::thesis_default(HopPlan::orien3d_fixed());
        c.antennas = vec![1, 2, 3, 4];
        let mut s = Scheduler::new(c, 1, 3).expect("valid");
        // The tag is seen by antennas 3 and 4 only, as in Fingerprint1-1.csv.
        let reads = s
            .schedule(0, 20_000_000, |_, a, _, _| a >= 3)
            .expect("forward");
        let mut gaps: Vec<u64> = reads
            .windows(2)
            .filter(|w| w[0].antenna == 4 && w[1].antenna == 3)
            .map(|w| w[1].t_us - w[0].t_us)
            .collect();
        gaps.sort_unstable();
        println!(
            "(b') gap ant 4 -> ant 3 across two empty antennas: median {} us (log: ~63 ms)",
            quantile(&gaps, 0.5)
        );
        assert!(!gaps.is_empty());
    }

    fn forty_tag_median(mode: u16, q_step: f64, seed: u64) -> (u64, f64) {
        let mut c = ReaderConfig::thesis_default(HopPlan::china());
        c.mode_identifier = mode;
        c.q_step = q_step;
        let reads = run(c, 40, seed, 20);
        let mut all: Vec<u64> = (0..40).flat_map(|t| intervals_of(&reads, t)).collect();
        all.sort_unstable();
        (quantile(&all, 0.5), reads.len() as f64 / 20.0)
    }

    /// (c) 40 tags: checked, not tuned.
    #[test]
    fn forty_tags_interval_against_thesis() {
        println!("(c) 40 tags, one antenna, China hopping, S0 dual target; thesis §3.4.5: ~80000 us per tag");
        let mut by_mode = Vec::new();
        for mode in [0u16, 1, 4, 2, 3] {
            let (med, rate) = forty_tag_median(mode, DEFAULT_Q_STEP, 7);
            println!("    mode {mode}: median per-tag interval {med} us ({:.2} x thesis), {rate:.0} reads/s", med as f64 / 80_000.0);
            by_mode.push((mode, med));
        }
        for c in [0.1, 0.5] {
            let (med, _) = forty_tag_median(2, c, 7);
            println!("    mode 2, C = {c}: median {med} us");
        }
        let lone_reads = run(ReaderConfig::thesis_default(HopPlan::china()), 1, 7, 5);
        let lone = quantile(&intervals_of(&lone_reads, 0), 0.5);
        let med = |m: u16| by_mode.iter().find(|x| x.0 == m).map(|x| x.1).unwrap_or(0);
        // Air-time floor: 40 successful slots of mode 2 and one round set-up.
        let slot =
            LinkTiming::for_mode(&r420_mode(2).expect("mode 2")).success_slot_ns(Command::QueryRep);
        let floor_us = (40 * slot + ROUND_SETUP_NS) / 1000;
        println!("    mode 2 floor (40 successful slots + set-up, no collision, no empty): {floor_us} us");
        assert!(med(2) >= floor_us);
        // Trend the physics demands: slower links read each of 40 tags less often, and 40 tags
        // are read less often than one.
        assert!(med(0) < med(1) && med(1) < med(4) && med(4) < med(2) && med(2) < med(3));
        assert!(med(2) > 5 * lone);
        // The thesis' 0.08 s lies inside the range the R420's modes span.
        assert!(med(0) < 80_000 && 80_000 < med(3));
    }

    /// (d) hopping.
    #[test]
    fn china_hops_in_sequence_every_two_seconds() {
        let p = HopPlan::china();
        for k in 0..40u64 {
            let (i, f) = p.channel_at(k * 2_000_000 + 1_999_999);
            assert_eq!(i as u64, k % 16 + 1);
            assert_eq!(f, 920_625_000 + 250_000 * (i as u32 - 1));
            assert_eq!(p.channel_at(k * 2_000_000).0, i);
        }
        assert_eq!(p.channel_at(15 * 2_000_000).1, 924_375_000);
        assert_eq!(p.channel_at(16 * 2_000_000).0, 1);
        // The reads follow the plan.
        let reads = run(ReaderConfig::thesis_default(p.clone()), 1, 4, 40);
        for r in &reads {
            assert_eq!((r.channel_index, r.frequency_hz), p.channel_at(r.t_us));
        }
        let seen: std::collections::BTreeSet<u16> = reads.iter().map(|r| r.channel_index).collect();
        assert_eq!(seen.len(), 16);
    }

    #[test]
    fn fcc_advances_one_channel_index_every_204_ms() {
        let p = HopPlan::fcc();
        for k in 0..120u64 {
            let (i, f) = p.channel_at(k * 204_000 + 100_000);
            assert_eq!(i as u64, k % 50 + 1);
            assert_eq!(f, FCC_HOP_TABLE_KHZ[(k % 50) as usize] * 1000);
        }
        let mut sorted = FCC_HOP_TABLE_KHZ.to_vec();
        sorted.sort_unstable();
        let expect: Vec<u32> = (0..50).map(|i| 902_750 + 500 * i).collect();
        assert_eq!(sorted, expect);
        let reads = run(ReaderConfig::thesis_default(p.clone()), 2, 5, 30);
        for r in &reads {
            assert_eq!((r.channel_index, r.frequency_hz), p.channel_at(r.t_us));
        }
    }

    #[test]
    fn phase_offset_shifts_the_hop_sequence() {
        let p = HopPlan::fcc().with_phase_offset_us(3 * 204_000 + 50_000);
        assert_eq!(p.channel_at(0).0, 4);
        assert_eq!(p.next_boundary_after_us(0), Some(154_000));
        assert_eq!(p.channel_at(154_000).0, 5);
        let fixed = HopPlan::orien3d_fixed();
        assert_eq!(fixed.channel_at(123_456_789), (1, 920_625_000));
        assert_eq!(fixed.next_boundary_after_us(5), None);
    }

    /// (e) determinism.
    #[test]
    fn same_seed_same_schedule_other_seed_other_schedule() {
        let c = ReaderConfig::thesis_default(HopPlan::china());
        assert_eq!(run(c.clone(), 40, 11, 3), run(c.clone(), 40, 11, 3));
        assert_ne!(run(c.clone(), 40, 11, 3), run(c, 40, 12, 3));
    }

    fn moving(tag: usize, antenna: u16, _ch: u16, t_us: u64) -> bool {
        // A scene: tag k is in antenna (k % 2 + 1)'s field during its own windows.
        let phase = (t_us / 1000 + tag as u64 * 37) % 900;
        antenna == (tag % 2) as u16 + 1 && phase < 600
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        #[test]
        fn split_intervals_equal_one_interval(cuts in proptest::collection::vec(0u64..4_000_000, 0..6), seed in 0u64..1000) {
            let mut c = ReaderConfig::thesis_default(HopPlan::fcc().with_phase_offset_us(77_777));
            c.antennas = vec![1, 2];
            let whole = Scheduler::new(c.clone(), 12, seed).unwrap().schedule(0, 4_000_000, moving).unwrap();
            let mut cuts = cuts;
            cuts.push(0);
            cuts.push(4_000_000);
            cuts.sort_unstable();
            let mut s = Scheduler::new(c, 12, seed).unwrap();
            let mut parts = Vec::new();
            for w in cuts.windows(2) {
                parts.extend(s.schedule(w[0], w[1], moving).unwrap());
            }
            prop_assert_eq!(parts, whole);
        }

        #[test]
        fn channel_at_is_total_and_consistent(t in any::<u64>(), off in any::<u64>()) {
            let p = HopPlan::fcc().with_phase_offset_us(off);
            let (i, f) = p.channel_at(t);
            prop_assert!((1..=50).contains(&i));
            prop_assert_eq!(f, FCC_HOP_TABLE_KHZ[usize::from(i) - 1] * 1000);
            if let Some(b) = p.next_boundary_after_us(t) {
                prop_assert!(b > t);
                prop_assert_eq!(p.channel_at(b - 1).0, i);
            }
        }
    }

    #[test]
    fn callback_is_never_asked_about_the_future() {
        let mut c = ReaderConfig::thesis_default(HopPlan::fcc());
        c.antennas = vec![1, 2, 3];
        let mut s = Scheduler::new(c, 20, 4).expect("valid");
        let mut from = 0;
        for to in (1..200).map(|k| k * 9_973) {
            let reads = s
                .schedule(from, to, |_, _, _, t| {
                    assert!(t < to, "asked at {t} us, interval ends {to} us");
                    true
                })
                .expect("forward");
            assert!(reads.iter().all(|r| (from..to).contains(&r.t_us)));
            assert!(reads.windows(2).all(|w| w[0].t_us <= w[1].t_us));
            from = to;
        }
    }

    /// (f) unreadable tags never appear; the population changes mid-run.
    #[test]
    fn unreadable_tags_never_appear() {
        let mut s =
            Scheduler::new(ReaderConfig::thesis_default(HopPlan::china()), 10, 9).expect("valid");
        let reads = s
            .schedule(0, 5_000_000, |t, _, _, _| t % 3 == 0)
            .expect("forward");
        assert!(!reads.is_empty());
        assert!(reads.iter().all(|r| r.tag % 3 == 0));
        for t in [0, 3, 6, 9] {
            assert!(reads.iter().any(|r| r.tag == t));
        }
    }

    #[test]
    fn population_change_mid_run_is_handled() {
        let mut s =
            Scheduler::new(ReaderConfig::thesis_default(HopPlan::fcc()), 5, 10).expect("valid");
        let first = s.schedule(0, 2_000_000, always).expect("forward");
        assert!((0..5).all(|t| first.iter().any(|r| r.tag == t)));
        // Tag 4 leaves the field at 2.5 s (callback), tags 5..8 arrive at 3 s, then 0..1 remain.
        let leave = |t: usize, _: u16, _: u16, t_us: u64| t != 4 || t_us < 2_500_000;
        let mid = s.schedule(2_000_000, 3_000_000, leave).expect("forward");
        let slot_us = s.link_timing().success_slot_ns(Command::Query) / 1000 + 1;
        assert!(mid
            .iter()
            .filter(|r| r.tag == 4)
            .all(|r| r.t_us < 2_500_000 + slot_us));
        s.set_tag_count(8);
        let late = s.schedule(3_000_000, 5_000_000, leave).expect("forward");
        assert!(late.iter().all(|r| r.tag != 4 && r.tag < 8));
        assert!((5..8).all(|t| late.iter().any(|r| r.tag == t)));
        s.set_tag_count(2);
        let last = s.schedule(5_000_000, 6_000_000, leave).expect("forward");
        assert!(!last.is_empty() && last.iter().all(|r| r.tag < 2));
    }

    #[test]
    fn single_target_s0_reads_once_per_power_up() {
        let mut c = ReaderConfig::thesis_default(HopPlan::orien3d_fixed());
        c.search_mode = SearchMode::SingleTarget;
        // Fixed frequency, one antenna: the CW never drops, an S0 tag read once stays B.
        assert_eq!(run(c.clone(), 3, 1, 10).len(), 3);
        // FCC hopping drops the CW every 204 ms: read again after each hop.
        c.hop_plan = HopPlan::fcc();
        let n = run(c, 1, 1, 10).len();
        assert!((45..=51).contains(&n), "{n} reads in 10 s");
    }

    #[test]
    fn single_target_s1_rereads_after_persistence() {
        let mut c = ReaderConfig::thesis_default(HopPlan::orien3d_fixed());
        c.search_mode = SearchMode::SingleTarget;
        c.session = Session::S1;
        c.persistence.s1_min_us = 1_000_000;
        c.persistence.s1_max_us = 1_000_000;
        let reads = run(c, 1, 1, 10);
        let d = intervals_of(&reads, 0);
        assert!(
            d.iter().all(|&x| (1_000_000..1_020_000).contains(&x)),
            "{d:?}"
        );
        assert!((9..=10).contains(&reads.len()));
    }

    #[test]
    fn suppression_reads_once_per_stay_and_s2_survives_short_absence() {
        let mut c = ReaderConfig::thesis_default(HopPlan::orien3d_fixed());
        c.search_mode = SearchMode::SingleTargetWithSuppression;
        c.session = Session::S1;
        let mut s = Scheduler::new(c, 1, 1).expect("valid");
        // In the field 0-6 s: one read despite S1 decay (held); out 6-12 s; back 12-14 s.
        let present = |_: usize, _: u16, _: u16, t: u64| !(6_000_000..12_000_000).contains(&t);
        let reads = s.schedule(0, 14_000_000, present).expect("forward");
        assert_eq!(reads.len(), 2, "{reads:?}");
        assert!(reads[1].t_us >= 12_000_000);

        let mut c = ReaderConfig::thesis_default(HopPlan::orien3d_fixed());
        c.search_mode = SearchMode::SingleTarget;
        c.session = Session::S2;
        let mut s = Scheduler::new(c, 1, 1).expect("valid");
        // Out for 1 s (< 2 s): still B, not re-read. Out for 3 s: A again, re-read.
        let present = |_: usize, _: u16, _: u16, t: u64| {
            !(2_000_000..3_000_000).contains(&t) && !(5_000_000..8_000_000).contains(&t)
        };
        let reads = s.schedule(0, 10_000_000, present).expect("forward");
        assert_eq!(reads.len(), 2, "{reads:?}");
        assert!(reads[1].t_us >= 8_000_000);
    }

    #[test]
    fn bad_input_is_a_typed_error_not_a_panic() {
        assert_eq!(HopPlan::hopping(vec![], 1), Err(HopPlanError::EmptyTable));
        assert_eq!(
            HopPlan::hopping(vec![915_000], 0),
            Err(HopPlanError::ZeroDwell)
        );
        assert_eq!(
            HopPlan::hopping(vec![915_000, 0], 5),
            Err(HopPlanError::ZeroFrequency(2))
        );
        assert_eq!(
            HopPlan::fixed(vec![915_000], 2),
            Err(HopPlanError::ChannelIndexOutOfRange { index: 2, len: 1 })
        );
        assert!(HopPlan::fixed(vec![915_000], 0).is_err());
        let bad_spec = HopPlanSpec {
            frequencies_khz: vec![],
            dwell_us: 1,
            phase_offset_us: 0,
            fixed_channel_index: None,
        };
        assert_eq!(HopPlan::try_from(bad_spec), Err(HopPlanError::EmptyTable));

        let mut c = ReaderConfig::thesis_default(HopPlan::china());
        c.antennas = vec![];
        c.mode_identifier = 5;
        c.q_step = 0.0;
        c.initial_qfp = 16.0;
        c.persistence.s1_min_us = 10;
        c.persistence.s1_max_us = 1;
        match Scheduler::new(c, 3, 0) {
            Err(ScheduleError::InvalidConfig(errs)) => assert_eq!(errs.len(), 5, "{errs:?}"),
            other => panic!("expected InvalidConfig, got {other:?}"),
        }
        let mut c = ReaderConfig::thesis_default(HopPlan::china());
        c.antennas = vec![1, 0];
        assert!(matches!(
            Scheduler::new(c, 3, 0),
            Err(ScheduleError::InvalidConfig(e)) if e == vec![ConfigError::AntennaIdZero { position: 1 }]
        ));

        let mut s =
            Scheduler::new(ReaderConfig::thesis_default(HopPlan::china()), 0, 0).expect("valid");
        assert_eq!(s.schedule(0, 1_000_000, always), Ok(vec![]));
        assert_eq!(s.schedule(2_000_000, 1_000_000, always), Ok(vec![]));
        assert!(matches!(
            s.schedule(500_000, 3_000_000, always),
            Err(ScheduleError::IntervalOverlapsPast { .. })
        ));
        // A dwell shorter than one slot: the reader hops forever and reads nothing.
        let tiny = ReaderConfig::thesis_default(
            HopPlan::hopping(vec![915_000, 916_000], 1_000).expect("valid"),
        );
        assert_eq!(run(tiny, 3, 0, 1), vec![]);
    }

    #[test]
    fn serde_round_trip_keeps_the_plan_valid() {
        let spec: HopPlanSpec = HopPlan::fcc().with_phase_offset_us(9).into();
        assert_eq!(
            HopPlan::try_from(spec.clone()),
            Ok(HopPlan::fcc().with_phase_offset_us(9))
        );
        assert_eq!(spec.frequencies_khz.len(), 50);
    }
}
