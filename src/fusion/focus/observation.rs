//! What RF-Focus consumes per frame (thesis Sec. 3.4.4–3.4.5): object proposals with their
//! world points on the belt plane, and per tag the two antennas' reads nearest the frame
//! (Eq. 3.37), plus the antenna geometry. Plain data; validation turns outside values into
//! [`DualSample`]s or a typed reason to skip.

use nalgebra::Point3;

use crate::model::{Epc, TagRead, Timestamp};
use crate::results::PixelBox;

use super::offsets::PhaseOffsetTable;
use super::phase::{clean_reported_phase, is_valid_frequency};

/// World coordinates beyond this (m) are treated as corrupt input.
pub const MAX_WORLD_COORDINATE_M: f64 = 1.0e4;

/// Two antennas closer than this (m) are treated as coincident.
pub const MIN_ANTENNA_SPACING_M: f64 = 1.0e-3;

/// One object proposal P_i^ℓ: its box in the image and its centroid's world point on the belt
/// plane (Sec. 3.4.2, object height applied by the vision side).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Proposal {
    /// The box, pixels.
    pub bbox: PixelBox,
    /// X(P), world frame, m.
    pub world: Point3<f64>,
}

impl Proposal {
    /// Whether the proposal is usable: a finite world point within [`MAX_WORLD_COORDINATE_M`]
    /// and a finite box (it is published with the decision).
    pub fn is_valid(&self) -> bool {
        let b = self.bbox;
        self.world
            .iter()
            .all(|c| c.is_finite() && c.abs() <= MAX_WORLD_COORDINATE_M)
            && [b.x, b.y, b.w, b.h].iter().all(|v| v.is_finite())
    }
}

/// One reader antenna of the pair: its port and its phase centre in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Antenna {
    /// Reader antenna port, 1-based.
    pub port: u16,
    /// Position, world frame, m (Eq. 3.36).
    pub position: Point3<f64>,
}

/// The tightly spaced antenna pair A₁, A₂ of the dual-antenna hypothesis (Sec. 3.2.5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AntennaPair {
    /// A₁.
    pub first: Antenna,
    /// A₂.
    pub second: Antenna,
}

/// Why an antenna pair is unusable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum GeometryError {
    /// Both antennas are the same port.
    #[error("both antennas are port {0}")]
    SamePort(u16),
    /// A position is non-finite or absurd.
    #[error("antenna port {0}: position is not finite or out of range")]
    InvalidPosition(u16),
    /// The antennas are closer than [`MIN_ANTENNA_SPACING_M`]: no phase difference to use.
    #[error("antennas {0} and {1} coincide")]
    Coincident(u16, u16),
}

impl AntennaPair {
    /// Checks the pair (distinct ports, finite positions, not coincident).
    ///
    /// # Errors
    /// [`GeometryError`].
    pub fn validate(&self) -> Result<(), GeometryError> {
        if self.first.port == self.second.port {
            return Err(GeometryError::SamePort(self.first.port));
        }
        for a in [self.first, self.second] {
            if !a
                .position
                .iter()
                .all(|c| c.is_finite() && c.abs() <= MAX_WORLD_COORDINATE_M)
            {
                return Err(GeometryError::InvalidPosition(a.port));
            }
        }
        if (self.first.position - self.second.position).norm() < MIN_ANTENNA_SPACING_M {
            return Err(GeometryError::Coincident(self.first.port, self.second.port));
        }
        Ok(())
    }

    /// `[d₀(A₁, X), d₀(A₂, X)]`, m.
    pub fn distances(&self, x: &Point3<f64>) -> [f64; 2] {
        [
            (x - self.first.position).norm(),
            (x - self.second.position).norm(),
        ]
    }
}

/// One antenna's read of a tag, as the sync stage matched it to a frame (Eq. 3.37).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AntennaPhase {
    /// Reader antenna port, 1-based.
    pub antenna: u16,
    /// Hop-table channel, 1-based.
    pub channel: u16,
    /// Carrier frequency, Hz.
    pub frequency_hz: f64,
    /// Phase as reported (ImpinjRFPhaseAngle, radians, 0..2π, not cleaned).
    pub phase_report_rad: f64,
    /// Peak RSSI, dBm, when reported.
    pub rssi_dbm: Option<f64>,
}

/// Why a [`TagRead`] cannot become an [`AntennaPhase`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ObservationError {
    /// The read lacks a field RF-Focus needs.
    #[error("read has no {0}")]
    Missing(&'static str),
}

impl AntennaPhase {
    /// The fields RF-Focus needs from a read.
    ///
    /// # Errors
    /// [`ObservationError::Missing`] naming the first absent field (antenna, channel,
    /// frequency or phase).
    pub fn from_tag_read(r: &TagRead) -> Result<Self, ObservationError> {
        Ok(Self {
            antenna: r.antenna.ok_or(ObservationError::Missing("antenna"))?,
            channel: r
                .channel_index
                .ok_or(ObservationError::Missing("channel index"))?,
            frequency_hz: f64::from(
                r.frequency_hz
                    .ok_or(ObservationError::Missing("frequency"))?,
            ),
            phase_report_rad: r.phase_rad.ok_or(ObservationError::Missing("phase"))?,
            rssi_dbm: r.rssi_dbm,
        })
    }
}

/// One tag at one frame: the read of each antenna of the pair, when it has one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagObservation {
    /// The tag.
    pub epc: Epc,
    /// Its read on the pair's first antenna.
    pub first: Option<AntennaPhase>,
    /// Its read on the pair's second antenna.
    pub second: Option<AntennaPhase>,
}

impl TagObservation {
    /// Picks, from `reads` of one tag, the newest usable read of each antenna of `pair`
    /// (reads of other antennas and reads lacking fields are ignored).
    pub fn from_reads(epc: Epc, reads: &[TagRead], pair: &AntennaPair) -> Self {
        let pick = |port: u16| {
            reads
                .iter()
                .filter(|r| r.epc == epc && r.antenna == Some(port))
                .filter_map(|r| {
                    AntennaPhase::from_tag_read(r)
                        .ok()
                        .map(|p| (r.first_seen_utc_us, p))
                })
                .max_by_key(|(t, _)| *t)
                .map(|(_, p)| p)
        };
        Self {
            epc,
            first: pick(pair.first.port),
            second: pick(pair.second.port),
        }
    }
}

/// One antenna's part of a fusion sample, cleaned.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AntennaSample {
    /// Hop-table channel.
    pub channel: u16,
    /// Carrier, Hz.
    pub frequency_hz: f64,
    /// Eq. 3.6 phase `mod(−φ_report, π)`, in `[0, π)`.
    pub phase_rad: f64,
    /// `φ_h*(A, f)` from the offset table, `None` when the table lacks the channel.
    pub offset_rad: Option<f64>,
    /// Peak RSSI, dBm (finite), when reported.
    pub rssi_dbm: Option<f64>,
}

/// A fusion sample F^ℓ's RF half for one tag: both antennas' cleaned reads at one frame time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DualSample {
    /// The frame time t_c^ℓ.
    pub t: Timestamp,
    /// `[A₁, A₂]`.
    pub antennas: [AntennaSample; 2],
}

/// Why an observation did not become a [`DualSample`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SampleSkip {
    /// Only one antenna (or none) read the tag near this frame.
    OneAntennaOnly,
    /// A read's port is not the antenna it was given as.
    WrongAntenna,
    /// The two reads are on different channels (Eq. 3.37 requires f(A₁) = f(A₂)).
    ChannelMismatch,
    /// A phase is non-finite or a frequency invalid.
    InvalidValue,
}

/// Validates and cleans one observation into a [`DualSample`] (Eq. 3.6 applied; offsets looked
/// up, `None` where the table lacks the channel).
///
/// # Errors
/// The [`SampleSkip`] reason.
pub fn dual_sample(
    t: Timestamp,
    obs: &TagObservation,
    pair: &AntennaPair,
    offsets: &PhaseOffsetTable,
) -> Result<DualSample, SampleSkip> {
    let (Some(a), Some(b)) = (obs.first, obs.second) else {
        return Err(SampleSkip::OneAntennaOnly);
    };
    if a.antenna != pair.first.port || b.antenna != pair.second.port {
        return Err(SampleSkip::WrongAntenna);
    }
    if a.channel != b.channel {
        return Err(SampleSkip::ChannelMismatch);
    }
    let clean = |p: AntennaPhase| -> Result<AntennaSample, SampleSkip> {
        if !p.phase_report_rad.is_finite() || !is_valid_frequency(p.frequency_hz) {
            return Err(SampleSkip::InvalidValue);
        }
        Ok(AntennaSample {
            channel: p.channel,
            frequency_hz: p.frequency_hz,
            phase_rad: clean_reported_phase(p.phase_report_rad),
            offset_rad: offsets.offset(p.antenna, p.channel, p.frequency_hz),
            rssi_dbm: p.rssi_dbm.filter(|r| r.is_finite()),
        })
    };
    Ok(DualSample {
        t,
        antennas: [clean(a)?, clean(b)?],
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pair() -> AntennaPair {
        AntennaPair {
            first: Antenna {
                port: 1,
                position: Point3::new(-0.175, 0.0, 1.8),
            },
            second: Antenna {
                port: 2,
                position: Point3::new(0.175, 0.0, 1.8),
            },
        }
    }

    fn read(port: u16, t_us: u64, phase: f64) -> TagRead {
        TagRead {
            epc: Epc::from_slice(&[1, 2, 3]).unwrap(),
            antenna: Some(port),
            channel_index: Some(3),
            frequency_hz: Some(921_125_000),
            phase_rad: Some(phase),
            rssi_dbm: Some(-55.0),
            doppler_hz: None,
            first_seen_utc_us: Some(t_us),
            rospec_id: None,
            tag_seen_count: None,
        }
    }

    #[test]
    fn geometry_validation() {
        assert!(pair().validate().is_ok());
        let mut p = pair();
        p.second.port = 1;
        assert_eq!(p.validate(), Err(GeometryError::SamePort(1)));
        let mut p = pair();
        p.second.position = p.first.position;
        assert_eq!(p.validate(), Err(GeometryError::Coincident(1, 2)));
        let mut p = pair();
        p.first.position.x = f64::NAN;
        assert_eq!(p.validate(), Err(GeometryError::InvalidPosition(1)));
        let d = pair().distances(&Point3::new(-0.175, 0.0, 0.0));
        assert!(
            (d[0] - 1.8).abs() < 1e-12
                && (d[1] - (1.8f64.powi(2) + 0.35f64.powi(2)).sqrt()).abs() < 1e-12
        );
    }

    #[test]
    fn observations_from_reads_pick_the_newest_per_antenna() {
        let epc = Epc::from_slice(&[1, 2, 3]).unwrap();
        let reads = [
            read(1, 10, 0.1),
            read(1, 30, 0.3),
            read(2, 20, 0.2),
            read(4, 40, 0.4),
        ];
        let o = TagObservation::from_reads(epc, &reads, &pair());
        assert_eq!(o.first.unwrap().phase_report_rad, 0.3);
        assert_eq!(o.second.unwrap().phase_report_rad, 0.2);
        let only_one = TagObservation::from_reads(epc, &reads[..2], &pair());
        assert!(only_one.second.is_none());
        let mut r = read(1, 1, 0.1);
        r.frequency_hz = None;
        assert_eq!(
            AntennaPhase::from_tag_read(&r),
            Err(ObservationError::Missing("frequency"))
        );
    }

    #[test]
    fn dual_sample_cleans_and_skips() {
        let epc = Epc::from_slice(&[1, 2, 3]).unwrap();
        let reads = [read(1, 10, 0.5), read(2, 20, 4.0)];
        let o = TagObservation::from_reads(epc, &reads, &pair());
        let table = PhaseOffsetTable::new();
        let s = dual_sample(7, &o, &pair(), &table).unwrap();
        assert!((s.antennas[0].phase_rad - (std::f64::consts::PI - 0.5)).abs() < 1e-12);
        assert!(s.antennas[0].offset_rad.is_none(), "empty table: no offset");
        assert_eq!(s.t, 7);

        let mut one = o;
        one.second = None;
        assert_eq!(
            dual_sample(0, &one, &pair(), &table),
            Err(SampleSkip::OneAntennaOnly)
        );
        let mut swapped = o;
        std::mem::swap(&mut swapped.first, &mut swapped.second);
        assert_eq!(
            dual_sample(0, &swapped, &pair(), &table),
            Err(SampleSkip::WrongAntenna)
        );
        let mut hop = o;
        if let Some(s) = hop.second.as_mut() {
            s.channel = 4;
        }
        assert_eq!(
            dual_sample(0, &hop, &pair(), &table),
            Err(SampleSkip::ChannelMismatch)
        );
        let mut nan = o;
        if let Some(s) = nan.first.as_mut() {
            s.phase_report_rad = f64::NAN;
        }
        assert_eq!(
            dual_sample(0, &nan, &pair(), &table),
            Err(SampleSkip::InvalidValue)
        );
    }
}
