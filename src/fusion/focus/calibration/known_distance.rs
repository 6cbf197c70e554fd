//! Hardware phase offsets when the tag-to-antenna distances are known (thesis Eq. 3.34–3.35,
//! the last step of Sec. 3.3 and the whole of the "simple route"):
//!
//! `φ_h*(f) = argmax_{φ_h ∈ [0, π)} Σᵢ |cos(φ(Tᵢ, f) − 4πf·d₀(Tᵢ)/c − φ_h)|`
//!
//! per antenna and channel, over every sample of every tag. The `|cos|` makes the estimate
//! blind to the π ambiguity, so it is the true offset mod π (Eq. 3.35's `φ_h = mod(φ_l + φ_T, π)`).
//! The maximiser is exact ([`crate::fusion::focus::abs_cos`]), not a grid.

use std::collections::BTreeMap;

use super::super::abs_cos::maximise_abs_cos_sum;
use super::super::offsets::{OffsetEntry, PhaseOffsetTable, FREQUENCY_MATCH_TOLERANCE_HZ};
use super::super::phase::{
    clean_reported_phase, is_valid_frequency, round_trip_phase, wrap_half_pi,
};
use super::CalibrationError;

/// One read of a tag at a known distance from the antenna (reflector absent).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KnownDistanceSample {
    /// Reader antenna port, 1-based.
    pub antenna: u16,
    /// Hop-table channel, 1-based.
    pub channel: u16,
    /// Carrier frequency of the read, Hz.
    pub frequency_hz: f64,
    /// The phase as the reader reported it (ImpinjRFPhaseAngle, radians); Eq. 3.6 is applied
    /// here.
    pub phase_report_rad: f64,
    /// Distance from the antenna's phase centre to the tag, m.
    pub distance_m: f64,
}

/// The fit of one (antenna, channel) offset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OffsetFit {
    /// The entry written to the table.
    pub entry: OffsetEntry,
    /// Samples behind it.
    pub samples: usize,
    /// The maximised objective divided by the sample count: mean `|cos Δφ|` of Eq. 3.34, in
    /// `[0, 1]` (1 = every sample agrees exactly).
    pub mean_abs_cos: f64,
    /// RMS of the residuals `Δφ` of Eq. 3.35 at the optimum, each taken mod π into
    /// `(−π/2, π/2]`, radians: the scatter of the samples around the fitted offset.
    pub residual_rms_rad: f64,
}

/// The table and how well each entry fits.
#[derive(Debug, Clone, PartialEq)]
pub struct OffsetCalibration {
    /// `φ_h*` per (antenna, channel).
    pub table: PhaseOffsetTable,
    /// One per table entry, ordered by (antenna, channel).
    pub fits: Vec<OffsetFit>,
}

/// Eq. 3.34–3.35 over `samples`, grouped by (antenna, channel).
///
/// # Errors
/// [`CalibrationError::NoSamples`] when `samples` is empty;
/// [`CalibrationError::InvalidSample`] for a non-finite phase or distance, a negative distance
/// or an invalid frequency (with the sample's index); [`CalibrationError::InconsistentFrequency`]
/// when one (antenna, channel) carries two frequencies.
pub fn hardware_offsets_from_known_distances(
    samples: &[KnownDistanceSample],
) -> Result<OffsetCalibration, CalibrationError> {
    if samples.is_empty() {
        return Err(CalibrationError::NoSamples);
    }
    // (antenna, channel) -> (frequency, Eq. 3.35 residuals before φ_h)
    let mut groups: BTreeMap<(u16, u16), (f64, Vec<f64>)> = BTreeMap::new();
    for (i, s) in samples.iter().enumerate() {
        if !s.phase_report_rad.is_finite() || !s.distance_m.is_finite() || s.distance_m < 0.0 {
            return Err(CalibrationError::InvalidSample {
                index: i,
                what: "phase and distance must be finite, distance ≥ 0",
            });
        }
        if !is_valid_frequency(s.frequency_hz) {
            return Err(CalibrationError::InvalidSample {
                index: i,
                what: "frequency_hz is not a carrier frequency",
            });
        }
        let x = clean_reported_phase(s.phase_report_rad)
            - round_trip_phase(s.frequency_hz, s.distance_m);
        let g = groups
            .entry((s.antenna, s.channel))
            .or_insert_with(|| (s.frequency_hz, Vec::new()));
        if (g.0 - s.frequency_hz).abs() > FREQUENCY_MATCH_TOLERANCE_HZ {
            return Err(CalibrationError::InconsistentFrequency {
                antenna: s.antenna,
                channel: s.channel,
            });
        }
        g.1.push(x);
    }
    let mut table = PhaseOffsetTable::new();
    let mut fits = Vec::with_capacity(groups.len());
    for ((antenna, channel), (frequency_hz, xs)) in groups {
        let Some(m) = maximise_abs_cos_sum(&xs) else {
            continue; // cannot happen: xs is non-empty and finite
        };
        let entry = OffsetEntry {
            antenna,
            channel,
            frequency_hz,
            offset_rad: m.phi,
        };
        table
            .insert(entry)
            .map_err(|_| CalibrationError::InvalidSample {
                index: 0,
                what: "fitted offset out of domain",
            })?;
        let n = xs.len() as f64;
        let rms = (xs
            .iter()
            .map(|&x| wrap_half_pi(x - m.phi).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        fits.push(OffsetFit {
            entry,
            samples: xs.len(),
            mean_abs_cos: (m.value / n).clamp(0.0, 1.0),
            residual_rms_rad: rms,
        });
    }
    Ok(OffsetCalibration { table, fits })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fusion::focus::phase::wrap_pi;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};
    use std::f64::consts::{PI, TAU};

    /// The reader's report of a true phase (Eq. 3.5–3.6 run forwards): sign reversed, plus π
    /// at random (PSK), mod 2π.
    fn report(true_phase: f64, rng: &mut ChaCha8Rng) -> f64 {
        let pi = if rng.gen_bool(0.5) { PI } else { 0.0 };
        (-true_phase + pi).rem_euclid(TAU)
    }

    /// Signed distance between two angles mod π.
    fn mod_pi_err(a: f64, b: f64) -> f64 {
        wrap_half_pi(a - b).abs()
    }

    #[test]
    fn recovers_per_channel_offsets_from_noisy_reads_at_known_distances() {
        // Two antennas, 16 China channels, hardware phase 2πfτ + c per port (R420 notes:
        // linear in f, τ ≈ 40 ns for 12 m of cable) plus a tag term; three tags at measured
        // distances; phase noise 0.05 rad (worse than the notes' median 0.033); 40 reads each.
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let noise = Normal::new(0.0, 0.05).unwrap();
        let ports = [(1u16, 40.1e-9, 0.7), (2u16, 41.3e-9, 2.2)];
        let tag_delay = 0.54e-9;
        let distances = [0.458, 0.43, 0.458 + 0.16];
        let mut samples = Vec::new();
        let mut truth = BTreeMap::new();
        for &(port, tau, c0) in &ports {
            for ch in 1..=16u16 {
                let f = 920.625e6 + 250e3 * f64::from(ch - 1);
                let hw = TAU * f * tau + c0 + TAU * f * tag_delay;
                truth.insert((port, ch), wrap_pi(hw));
                for &d in &distances {
                    for _ in 0..40 {
                        let phase = round_trip_phase(f, d) + hw + noise.sample(&mut rng);
                        samples.push(KnownDistanceSample {
                            antenna: port,
                            channel: ch,
                            frequency_hz: f,
                            phase_report_rad: report(phase, &mut rng),
                            distance_m: d,
                        });
                    }
                }
            }
        }
        let cal = hardware_offsets_from_known_distances(&samples).unwrap();
        assert_eq!(cal.table.len(), 32);
        for fit in &cal.fits {
            let e = fit.entry;
            let want = truth[&(e.antenna, e.channel)];
            // 120 reads of σ = 0.05: the offset's standard error is ≈ 0.005 rad; allow 0.03.
            assert!(mod_pi_err(e.offset_rad, want) < 0.03, "{e:?} vs {want}");
            assert_eq!(fit.samples, 120);
            assert!((fit.residual_rms_rad - 0.05).abs() < 0.015, "{fit:?}");
            assert!(fit.mean_abs_cos > 0.99);
        }
        // The lookups an estimator makes.
        let f1 = 920.625e6;
        assert!(cal.table.offset(1, 1, f1).is_some());
        assert!(cal.table.offset(1, 17, f1).is_none());
    }

    #[test]
    fn a_distance_error_of_one_centimetre_costs_0_385_rad() {
        // Thesis Sec. 3.3.1: "with even 1cm measurement error, the estimate of the hardware-related
        // phase shift at Channel 1 will introduce additional 0.385 radians phase-shift error".
        let f = 920.625e6;
        let hw = 1.172;
        let phase = round_trip_phase(f, 0.35) + hw;
        let s = |d: f64| KnownDistanceSample {
            antenna: 1,
            channel: 1,
            frequency_hz: f,
            phase_report_rad: (-phase).rem_euclid(TAU),
            distance_m: d,
        };
        let exact = hardware_offsets_from_known_distances(&[s(0.35)]).unwrap();
        assert!(mod_pi_err(exact.fits[0].entry.offset_rad, hw) < 1e-9);
        let off = hardware_offsets_from_known_distances(&[s(0.36)]).unwrap();
        let err = mod_pi_err(off.fits[0].entry.offset_rad, hw);
        assert!((err - 0.3859).abs() < 1e-3, "{err}");
    }

    #[test]
    fn bad_samples_are_named() {
        assert!(matches!(
            hardware_offsets_from_known_distances(&[]),
            Err(CalibrationError::NoSamples)
        ));
        let good = KnownDistanceSample {
            antenna: 1,
            channel: 1,
            frequency_hz: 920.625e6,
            phase_report_rad: 1.0,
            distance_m: 0.5,
        };
        let mut bad = good;
        bad.distance_m = f64::NAN;
        assert!(matches!(
            hardware_offsets_from_known_distances(&[good, bad]),
            Err(CalibrationError::InvalidSample { index: 1, .. })
        ));
        let mut other_f = good;
        other_f.frequency_hz = 902.75e6;
        assert!(matches!(
            hardware_offsets_from_known_distances(&[good, other_f]),
            Err(CalibrationError::InconsistentFrequency {
                antenna: 1,
                channel: 1
            })
        ));
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
        #[test]
        fn no_nan_for_finite_inputs(
            v in proptest::collection::vec((1u16..3, 1u16..4, 1e6f64..1e11, -1e300f64..1e300, 0.0f64..1e6), 1..20),
        ) {
            let samples: Vec<KnownDistanceSample> = v
                .iter()
                .map(|&(antenna, channel, _, phase, d)| KnownDistanceSample {
                    antenna,
                    channel,
                    frequency_hz: 900e6 + f64::from(channel) * 1e6,
                    phase_report_rad: phase,
                    distance_m: d,
                })
                .collect();
            if let Ok(cal) = hardware_offsets_from_known_distances(&samples) {
                for f in &cal.fits {
                    proptest::prop_assert!(f.entry.offset_rad.is_finite() && f.mean_abs_cos.is_finite() && f.residual_rms_rad.is_finite());
                }
            }
        }
    }
}
