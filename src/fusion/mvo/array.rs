//! Virtual antenna arrays (thesis Sec. 4.3.1): as one antenna moves it reads a stationary tag
//! at many positions, "just like deploying multiple virtual antennas at each of these
//! positions". An array is L consecutive reads of one antenna; array k + 1 drops array k's
//! first read and adds the next one (L − 1 overlapping elements).
//!
//! Each element is an [`ArraySample`]: the camera's position from visual odometry at the
//! read's time (VO units, scale unknown: X_C of Eq. 4.2), the antenna's offset from the camera
//! in metres in the VO frame's axes (the calibrated antenna-camera displacement ΔX_{A,C}
//! turned by the camera's orientation at that time), and the read's phase and channel. The
//! antenna's real position at scale γ is `γ·X_C + offset` (Eq. 4.17 and 4.23, where the thesis'
//! cart does not turn and the offset is the constant ΔX_{A_ref}). With a metric path (known
//! scale), `camera` may be the antenna position itself and `offset_m` zero.

use nalgebra::Vector3;

use super::error::MvoError;
use super::settings::PhaseModulus;
use crate::fusion::focus::offsets::PhaseOffsetTable;
use crate::fusion::focus::phase::is_valid_frequency;

/// Largest coordinate accepted (VO units or metres); beyond it the input is corrupt.
pub const MAX_COORDINATE: f64 = 1.0e4;

/// One element of a virtual array: a read and where the antenna was.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArraySample {
    /// Read time, µs (UTC or any clock shared by the reads of one tag).
    pub time_us: i64,
    /// X_C: the camera centre in the VO frame at the read's time, VO units.
    pub camera: Vector3<f64>,
    /// Antenna phase centre minus camera centre, metres, VO frame axes (R_C·ΔX_{A,C}).
    pub offset_m: Vector3<f64>,
    /// φ_A of Eq. 4.3, radians (growing with distance; any real, taken mod the phase
    /// modulus).
    pub phase_rad: f64,
    /// Hop-table channel of the read.
    pub channel: u16,
    /// Carrier frequency, Hz.
    pub frequency_hz: f64,
    /// φ_h of Eq. 4.3 for this antenna and channel, if calibrated, modulo the phase modulus
    /// in use. Only pairs across a frequency hop need it (Eq. 4.4 cancels it within one
    /// channel).
    pub hardware_offset_rad: Option<f64>,
}

impl ArraySample {
    /// The antenna position at scale γ, metres: `γ·X_C + offset` (Eq. 4.2, 4.17).
    pub fn antenna_position(&self, gamma: f64) -> Vector3<f64> {
        self.camera * gamma + self.offset_m
    }
}

/// One virtual array: L consecutive reads of one antenna.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VirtualArray<'a> {
    /// Reader antenna port.
    pub antenna: u16,
    /// k − 1 of the thesis: the array's first element is read `index` of the antenna's
    /// sequence, so arrays `index` and `index + 1` share L − 1 elements.
    pub index: usize,
    /// The L elements, in time order.
    pub samples: &'a [ArraySample],
}

impl VirtualArray<'_> {
    /// Time of the middle element, µs (arrays of different antennas are paired by it).
    pub fn mid_time_us(&self) -> i64 {
        self.samples
            .get(self.samples.len() / 2)
            .map_or(0, |s| s.time_us)
    }
}

fn finite_vector(v: &Vector3<f64>) -> bool {
    v.iter().all(|c| c.is_finite() && c.abs() <= MAX_COORDINATE)
}

/// Checks one antenna's reads: finite values, usable frequencies, strictly increasing time.
///
/// # Errors
/// [`MvoError::NonFinite`], [`MvoError::InvalidFrequency`], [`MvoError::OutOfOrder`].
pub fn check_reads(antenna: u16, samples: &[ArraySample]) -> Result<(), MvoError> {
    for (index, s) in samples.iter().enumerate() {
        if !finite_vector(&s.camera) {
            return Err(MvoError::NonFinite {
                what: "camera position",
                index,
            });
        }
        if !finite_vector(&s.offset_m) {
            return Err(MvoError::NonFinite {
                what: "antenna offset",
                index,
            });
        }
        if !s.phase_rad.is_finite() || s.hardware_offset_rad.is_some_and(|h| !h.is_finite()) {
            return Err(MvoError::NonFinite {
                what: "phase",
                index,
            });
        }
        if !is_valid_frequency(s.frequency_hz) {
            return Err(MvoError::InvalidFrequency {
                index,
                frequency_hz: s.frequency_hz,
            });
        }
        if index > 0 && s.time_us <= samples[index - 1].time_us {
            return Err(MvoError::OutOfOrder { antenna, index });
        }
    }
    Ok(())
}

/// Sec. 4.3.1: every array of `array_len` (L) consecutive reads of one antenna, with L − 1
/// elements shared between neighbours; `reads.len() − L + 1` arrays, borrowing `reads`.
///
/// # Errors
/// [`MvoError::TooFewReads`] with fewer than L reads (or L < 2), and [`check_reads`]'s.
pub fn virtual_arrays(
    antenna: u16,
    reads: &[ArraySample],
    array_len: usize,
) -> Result<Vec<VirtualArray<'_>>, MvoError> {
    if array_len < 2 || reads.len() < array_len {
        return Err(MvoError::TooFewReads {
            antenna,
            reads: reads.len(),
            needed: array_len.max(2),
        });
    }
    check_reads(antenna, reads)?;
    Ok(reads
        .windows(array_len)
        .enumerate()
        .map(|(index, samples)| VirtualArray {
            antenna,
            index,
            samples,
        })
        .collect())
}

/// Fills `hardware_offset_rad` of one antenna's reads from the calibration table RF-Focus
/// uses; returns how many reads got one. The table holds φ_h mod π (Eq. 3.35), which removes
/// the hardware phase from a mod-π phase only, so it is applied under [`PhaseModulus::Pi`]
/// and refused under [`PhaseModulus::TwoPi`] (a π error would remain on every cross-channel
/// pair).
///
/// # Errors
/// [`MvoError::InvalidSettings`] (`phase_modulus`) under [`PhaseModulus::TwoPi`].
pub fn hardware_offsets_from_table(
    antenna: u16,
    reads: &mut [ArraySample],
    table: &PhaseOffsetTable,
    modulus: PhaseModulus,
) -> Result<usize, MvoError> {
    if modulus != PhaseModulus::Pi {
        return Err(MvoError::InvalidSettings {
            field: "phase_modulus",
            reason: "the phase offset table is mod π; use it with PhaseModulus::Pi".into(),
        });
    }
    let mut filled = 0;
    for s in reads.iter_mut() {
        s.hardware_offset_rad = table.offset(antenna, s.channel, s.frequency_hz);
        filled += usize::from(s.hardware_offset_rad.is_some());
    }
    Ok(filled)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fusion::focus::offsets::OffsetEntry;

    fn read(t: i64) -> ArraySample {
        ArraySample {
            time_us: t,
            camera: Vector3::new(t as f64 * 1e-3, 0.0, 0.0),
            offset_m: Vector3::zeros(),
            phase_rad: 0.1 * t as f64,
            channel: 1,
            frequency_hz: 920.625e6,
            hardware_offset_rad: None,
        }
    }

    #[test]
    fn arrays_of_l_overlap_by_l_minus_one() {
        let reads: Vec<_> = (0..10).map(read).collect();
        let arrays = virtual_arrays(3, &reads, 4).unwrap();
        assert_eq!(arrays.len(), 7);
        for (k, a) in arrays.iter().enumerate() {
            assert_eq!((a.antenna, a.index, a.samples.len()), (3, k, 4));
            assert_eq!(a.samples[0].time_us, k as i64);
        }
        assert_eq!(arrays[0].samples[1..], arrays[1].samples[..3]);
        assert_eq!(arrays[2].mid_time_us(), 4);
    }

    #[test]
    fn too_few_reads_out_of_order_and_nan_are_typed_errors() {
        let reads: Vec<_> = (0..5).map(read).collect();
        assert_eq!(
            virtual_arrays(1, &reads, 6),
            Err(MvoError::TooFewReads {
                antenna: 1,
                reads: 5,
                needed: 6
            })
        );
        let mut r = reads.clone();
        r[3].time_us = 2;
        assert_eq!(
            virtual_arrays(1, &r, 3),
            Err(MvoError::OutOfOrder {
                antenna: 1,
                index: 3
            })
        );
        let mut r = reads.clone();
        r[2].camera.y = f64::NAN;
        assert!(matches!(
            virtual_arrays(1, &r, 3),
            Err(MvoError::NonFinite { index: 2, .. })
        ));
        let mut r = reads.clone();
        r[4].phase_rad = f64::INFINITY;
        assert!(matches!(
            virtual_arrays(1, &r, 3),
            Err(MvoError::NonFinite { index: 4, .. })
        ));
        let mut r = reads;
        r[0].frequency_hz = 0.0;
        assert!(matches!(
            virtual_arrays(1, &r, 3),
            Err(MvoError::InvalidFrequency { index: 0, .. })
        ));
    }

    #[test]
    fn offset_table_fills_mod_pi_phases_only() {
        let mut table = PhaseOffsetTable::new();
        table
            .insert(OffsetEntry {
                antenna: 2,
                channel: 1,
                frequency_hz: 920.625e6,
                offset_rad: 0.7,
            })
            .unwrap();
        let mut reads: Vec<_> = (0..4).map(read).collect();
        reads[3].channel = 5;
        assert!(hardware_offsets_from_table(2, &mut reads, &table, PhaseModulus::TwoPi).is_err());
        assert_eq!(
            hardware_offsets_from_table(2, &mut reads, &table, PhaseModulus::Pi),
            Ok(3)
        );
        assert_eq!(reads[0].hardware_offset_rad, Some(0.7));
        assert_eq!(reads[3].hardware_offset_rad, None);
    }
}
