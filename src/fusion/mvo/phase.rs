//! Phase differences along a virtual array (thesis Eq. 4.3-4.6). Eq. 4.3,
//! `φ_A[i] + N_A[i] = 4π d_A[i] / λ + φ_h`, differenced between neighbours removes the
//! hardware phase φ_h (Eq. 4.4-4.5) and leaves the path difference
//! `Δd_A[i] = λ/(4π) · (Δφ_A[i] + ΔN_A[i])`, the ambiguity difference ΔN_A\[i\] following from
//! Δφ_A\[i\] alone when consecutive reads are less than λ/4 apart in path (Eq. 4.6).
//!
//! Frequency hopping: φ_h and λ change with the channel, so a pair across a hop is only used
//! when both reads carry their channel's hardware offset, removed before differencing. The
//! wavelength then differs between the two reads, and such a pair measures
//! `d[i+1] − (f_i / f_{i+1})·d[i]` instead of `d[i+1] − d[i]` ([`PhaseDifference::frequency_ratio`];
//! within one channel the ratio is 1 and this is Eq. 4.4). Without offsets, a pair across a
//! hop is left out.

use std::f64::consts::PI;

use super::array::ArraySample;
use super::settings::PhaseModulus;
use crate::fusion::focus::phase::SPEED_OF_LIGHT_MPS;

/// Two reads within this (Hz) are on the same carrier.
pub const SAME_CARRIER_TOLERANCE_HZ: f64 = 1_000.0;

/// One usable phase difference between elements `index` and `index + 1` of an array.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhaseDifference {
    /// i, 0-based.
    pub index: usize,
    /// Δφ_A\[i\] = φ_A[i+1] − φ_A\[i\] (Eq. 4.5), each phase reduced to [0, p) first (offsets
    /// removed across a hop), so in (−p, p); p = 2π as in the thesis, or π.
    pub delta_phi: f64,
    /// ΔN_A\[i\] of Eq. 4.6: +p, 0 or −p.
    pub ambiguity: f64,
    /// λ of element i + 1, metres.
    pub wavelength_m: f64,
    /// f_i / f_{i+1}: 1 on one channel.
    pub frequency_ratio: f64,
}

impl PhaseDifference {
    /// Δφ_A\[i\] + ΔN_A\[i\], in [−p/2, p/2].
    pub fn unwrapped(&self) -> f64 {
        self.delta_phi + self.ambiguity
    }

    /// Eq. 4.4: Δd_A\[i\] = λ/(4π) · (Δφ_A\[i\] + ΔN_A\[i\]), metres.
    pub fn path_difference_m(&self) -> f64 {
        self.wavelength_m / (4.0 * PI) * self.unwrapped()
    }
}

/// Eq. 4.6: ΔN_A\[i\] from Δφ_A\[i\] ∈ [−p, p], p the phase period (2π in the thesis):
/// `p` for Δφ < −p/2, `0` for |Δφ| ≤ p/2, `−p` for Δφ > p/2.
pub fn ambiguity_eq_4_6(delta_phi: f64, modulus: PhaseModulus) -> f64 {
    let p = modulus.period();
    if delta_phi < -p / 2.0 {
        p
    } else if delta_phi > p / 2.0 {
        -p
    } else {
        0.0
    }
}

fn reduce(phase: f64, p: f64) -> f64 {
    let r = phase.rem_euclid(p);
    if r >= p {
        0.0
    } else {
        r
    }
}

/// Eq. 4.4-4.6 over one array: the phase difference of every neighbouring pair on one
/// carrier, or across a hop when both reads carry a hardware offset. Pairs are in element
/// order; `index` says which elements each joins.
pub fn phase_differences(samples: &[ArraySample], modulus: PhaseModulus) -> Vec<PhaseDifference> {
    let p = modulus.period();
    let mut out = Vec::with_capacity(samples.len().saturating_sub(1));
    for (index, w) in samples.windows(2).enumerate() {
        let (a, b) = (&w[0], &w[1]);
        let same = a.channel == b.channel
            && (a.frequency_hz - b.frequency_hz).abs() <= SAME_CARRIER_TOLERANCE_HZ;
        let delta_phi = if same {
            reduce(b.phase_rad, p) - reduce(a.phase_rad, p)
        } else {
            match (a.hardware_offset_rad, b.hardware_offset_rad) {
                (Some(ha), Some(hb)) => reduce(b.phase_rad - hb, p) - reduce(a.phase_rad - ha, p),
                _ => continue,
            }
        };
        out.push(PhaseDifference {
            index,
            delta_phi,
            ambiguity: ambiguity_eq_4_6(delta_phi, modulus),
            wavelength_m: SPEED_OF_LIGHT_MPS / b.frequency_hz,
            frequency_ratio: if same {
                1.0
            } else {
                a.frequency_hz / b.frequency_hz
            },
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use std::f64::consts::TAU;

    use nalgebra::Vector3;

    use super::*;

    fn s(phase: f64, channel: u16, f: f64, h: Option<f64>) -> ArraySample {
        ArraySample {
            time_us: 0,
            camera: Vector3::zeros(),
            offset_m: Vector3::zeros(),
            phase_rad: phase,
            channel,
            frequency_hz: f,
            hardware_offset_rad: h,
        }
    }

    #[test]
    fn eq_4_6_case_by_case() {
        let two = PhaseModulus::TwoPi;
        for (dphi, n) in [
            (-TAU, TAU),
            (-PI - 1e-9, TAU),
            (-PI, 0.0),
            (0.0, 0.0),
            (PI, 0.0),
            (PI + 1e-9, -TAU),
            (TAU, -TAU),
        ] {
            assert_eq!(ambiguity_eq_4_6(dphi, two), n, "Δφ = {dphi}");
        }
        let pi = PhaseModulus::Pi;
        assert_eq!(ambiguity_eq_4_6(-2.0, pi), PI);
        assert_eq!(ambiguity_eq_4_6(1.0, pi), 0.0);
        assert_eq!(ambiguity_eq_4_6(1.6, pi), -PI);
    }

    #[test]
    fn a_wrap_through_zero_is_a_small_path_difference() {
        // d goes 1.000 -> 1.010 m at 920 MHz; phases are taken mod 2π by the reader.
        let f = 920e6;
        let lambda = SPEED_OF_LIGHT_MPS / f;
        let phi = |d: f64| (4.0 * PI * d / lambda).rem_euclid(TAU);
        // Pick distances straddling a wrap: the phase at d0 is just below 2π.
        let d0 = (4.0 * PI * 1.0 / lambda / TAU).ceil() * lambda / 2.0 - 0.001;
        let d1 = d0 + 0.01;
        let pairs = phase_differences(
            &[s(phi(d0), 1, f, None), s(phi(d1), 1, f, None)],
            PhaseModulus::TwoPi,
        );
        assert_eq!(pairs.len(), 1);
        assert!(pairs[0].delta_phi < -PI, "{}", pairs[0].delta_phi);
        assert_eq!(pairs[0].ambiguity, TAU);
        assert!((pairs[0].path_difference_m() - 0.01).abs() < 1e-9);
    }

    #[test]
    fn hops_are_skipped_without_offsets_and_used_with_them() {
        let (f1, f2) = (920.625e6, 921.125e6);
        let reads = [
            s(1.0, 1, f1, None),
            s(1.2, 1, f1, None),
            s(4.0, 3, f2, None),
            s(4.1, 3, f2, None),
        ];
        let pairs = phase_differences(&reads, PhaseModulus::TwoPi);
        assert_eq!(pairs.iter().map(|p| p.index).collect::<Vec<_>>(), [0, 2]);
        assert!(pairs.iter().all(|p| p.frequency_ratio == 1.0));

        // With offsets: the tag at d = 1.30 m then 1.31 m, φ_h 0.4 on channel 1, 2.9 on 3.
        let phi = |d: f64, f: f64, h: f64| 4.0 * PI * f * d / SPEED_OF_LIGHT_MPS + h;
        let reads = [
            s(phi(1.30, f1, 0.4), 1, f1, Some(0.4)),
            s(phi(1.31, f2, 2.9), 3, f2, Some(2.9)),
        ];
        let pairs = phase_differences(&reads, PhaseModulus::TwoPi);
        assert_eq!(pairs.len(), 1);
        let p = pairs[0];
        assert!((p.frequency_ratio - f1 / f2).abs() < 1e-15);
        // What it measures: d[i+1] − (f_i / f_{i+1}) d[i].
        let expected = 1.31 - f1 / f2 * 1.30;
        assert!((p.path_difference_m() - expected).abs() < 1e-9);
    }

    #[test]
    fn mod_pi_phases_use_half_periods() {
        let f = 920e6;
        let lambda = SPEED_OF_LIGHT_MPS / f;
        // A 1 cm step is 0.39 rad of round-trip phase; reported mod π with a random +π.
        let d = [0.90, 0.91];
        let ph: Vec<f64> = d.iter().map(|d| 4.0 * PI * d / lambda).collect();
        let reads = [s(ph[0] + PI, 1, f, None), s(ph[1], 1, f, None)];
        let pairs = phase_differences(&reads, PhaseModulus::Pi);
        assert!(pairs[0].delta_phi.abs() < PI);
        assert!((pairs[0].path_difference_m() - 0.01).abs() < 1e-9);
    }
}
