//! Phase cleaning and the phase–distance relation of RF-Focus (thesis Sec. 3.2.2): Eq. 3.6
//! (`φ = mod(−φ_report, π)`, which undoes the R420's sign reversal and its π ambiguity in the
//! PR-ASK/PSK dense modes), the round-trip phase `4πfd/c` of Eq. 3.7, removal of the hardware
//! offset `φ_h*(A, f)` (Eq. 3.35, `mod π`), and the wrapping helpers every other file uses.
//!
//! Conventions: every cleaned phase lives in `[0, π)`; differences of cleaned phases are only
//! defined modulo π, and [`wrap_half_pi`] picks the representative in `(−π/2, π/2]`.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// Speed of light in vacuum, m/s.
pub const SPEED_OF_LIGHT_MPS: f64 = 299_792_458.0;

/// Lowest carrier frequency a phase is turned into a distance with, Hz. Anything below is
/// treated as corrupt input (UHF RFID is 860–960 MHz).
pub const MIN_FREQUENCY_HZ: f64 = 1.0e6;

/// Highest carrier frequency accepted, Hz (see [`MIN_FREQUENCY_HZ`]).
pub const MAX_FREQUENCY_HZ: f64 = 1.0e11;

/// `x mod π`, in `[0, π)`: the range of Eq. 3.6 and of the hardware offsets (Eq. 3.35).
/// Non-finite input gives `0.0`, so no NaN leaves this function.
pub fn wrap_pi(x: f64) -> f64 {
    if !x.is_finite() {
        return 0.0;
    }
    let r = x.rem_euclid(PI);
    // rem_euclid can round up to exactly π for tiny negative x.
    if r >= PI {
        0.0
    } else {
        r
    }
}

/// `x mod 2π`, in `(−π, π]`: the range of `Arg(·)` in Eq. 3.5. Non-finite input gives `0.0`.
pub fn wrap_signed_pi(x: f64) -> f64 {
    if !x.is_finite() {
        return 0.0;
    }
    let r = x.rem_euclid(TAU); // [0, 2π]
    if r > PI {
        r - TAU
    } else {
        r
    }
}

/// `x mod π`, in `(−π/2, π/2]`: the representative of a difference of two cleaned (mod π)
/// phases that is nearest zero. Non-finite input gives `0.0`.
pub fn wrap_half_pi(x: f64) -> f64 {
    let r = wrap_pi(x); // [0, π)
    if r > FRAC_PI_2 {
        r - PI
    } else {
        r
    }
}

/// Eq. 3.6: the phase for use, `φ = mod(−φ_report, π)` in `[0, π)`, from the R420's reported
/// phase (ImpinjRFPhaseAngle, radians). The sign flip undoes the PR-ASK phase reversal; the
/// `mod π` removes the PSK π ambiguity (R420 notes, "Phase ambiguity"). It costs the 2π
/// periodicity of distance: a cleaned phase repeats every λ/4 of tag-to-antenna distance.
pub fn clean_reported_phase(phase_report_rad: f64) -> f64 {
    wrap_pi(-phase_report_rad)
}

/// Eq. 3.7 without the hardware and multipath terms: the round-trip propagation phase
/// `4πfd/c` (radians) of a tag at distance `d` (m) at carrier `f` (Hz).
pub fn round_trip_phase(frequency_hz: f64, distance_m: f64) -> f64 {
    4.0 * PI * frequency_hz * distance_m / SPEED_OF_LIGHT_MPS
}

/// Free-space wavelength `λ = c / f`, m.
pub fn wavelength_m(frequency_hz: f64) -> f64 {
    SPEED_OF_LIGHT_MPS / frequency_hz
}

/// The distance step that moves a cleaned (mod π) phase by one period: `λ/4 = c / (4f)`, m.
/// Eq. 3.39's default reachability bound δ_P is this length (thesis: "λ/4 (about 8 cm)").
pub fn phase_period_distance_m(frequency_hz: f64) -> f64 {
    SPEED_OF_LIGHT_MPS / (4.0 * frequency_hz)
}

/// Eq. 3.7 solved for distance: the smallest non-negative distance consistent with a cleaned
/// phase `φ` (already free of hardware offset and multipath), `d = φ·c/(4πf)`, in `[0, λ/4)`.
/// Every `d + n·λ/4` fits equally well (the integer ambiguity πk of Eq. 3.7).
pub fn distance_from_phase(frequency_hz: f64, phase_rad: f64) -> f64 {
    wrap_pi(phase_rad) * SPEED_OF_LIGHT_MPS / (4.0 * PI * frequency_hz)
}

/// A cleaned phase with the hardware offset of its antenna and channel removed:
/// `mod(φ − φ_h*(A, f), π)` (Eq. 3.35/3.38). What is left is `4πfd/c + φ_m (mod π)`.
pub fn remove_hardware_offset(phase_rad: f64, offset_rad: f64) -> f64 {
    wrap_pi(phase_rad - offset_rad)
}

/// Whether `f` is a carrier frequency the estimators accept (finite, within
/// [`MIN_FREQUENCY_HZ`]..=[`MAX_FREQUENCY_HZ`]).
pub fn is_valid_frequency(frequency_hz: f64) -> bool {
    frequency_hz.is_finite() && (MIN_FREQUENCY_HZ..=MAX_FREQUENCY_HZ).contains(&frequency_hz)
}

/// Mean of cleaned (mod π) phases: the circular mean of the doubled angles, halved, in
/// `[0, π)`; with the mean resultant length of the doubled angles, in `[0, 1]` (1 = all equal).
/// `None` when `phases` is empty, holds a non-finite value, or the doubled angles cancel.
pub fn mean_phase_mod_pi(phases: &[f64]) -> Option<(f64, f64)> {
    if phases.is_empty() || phases.iter().any(|p| !p.is_finite()) {
        return None;
    }
    let (s, c) = phases.iter().fold((0.0, 0.0), |(s, c), p| {
        let (sp, cp) = (2.0 * p).sin_cos();
        (s + sp, c + cp)
    });
    let n = phases.len() as f64;
    let r = (s * s + c * c).sqrt() / n;
    if r.is_nan() || r <= 1e-12 {
        return None;
    }
    Some((wrap_pi(s.atan2(c) / 2.0), r.min(1.0)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eq_3_6_undoes_sign_reversal_and_pi_jump() {
        // True phase 0.4 rad: the reader reports −0.4 (mod 2π) or −0.4 + π.
        let truth = 0.4;
        for reported in [TAU - 0.4, PI - 0.4] {
            assert!((clean_reported_phase(reported) - truth).abs() < 1e-12);
        }
        // A true phase above π comes back mod π.
        let truth = 2.5 + PI / 2.0; // 4.07 rad
        let reported = (TAU - truth).rem_euclid(TAU);
        assert!((clean_reported_phase(reported) - (truth - PI)).abs() < 1e-12);
    }

    #[test]
    fn wraps_land_in_their_ranges() {
        for x in [
            -1e6,
            -7.0,
            -PI,
            -1e-300,
            0.0,
            1e-300,
            PI,
            3.0 * PI,
            1e6,
            1e300,
        ] {
            let a = wrap_pi(x);
            assert!((0.0..PI).contains(&a), "{x} -> {a}");
            let b = wrap_signed_pi(x);
            assert!(b > -PI && b <= PI, "{x} -> {b}");
            let c = wrap_half_pi(x);
            assert!(c > -FRAC_PI_2 && c <= FRAC_PI_2, "{x} -> {c}");
        }
        assert_eq!(wrap_pi(f64::NAN), 0.0);
        assert_eq!(wrap_signed_pi(f64::INFINITY), 0.0);
        assert!((wrap_half_pi(PI - 0.1) + 0.1).abs() < 1e-12);
        assert!((wrap_signed_pi(1.5 * PI) + 0.5 * PI).abs() < 1e-12);
    }

    #[test]
    fn round_trip_phase_by_hand() {
        // f = 920.625 MHz, d = 0.35 m (thesis Sec. 3.3.1): 4π·920.625e6·0.35 / 299792458.
        let expected = 4.0 * PI * 920.625e6 * 0.35 / 299_792_458.0;
        assert!((round_trip_phase(920.625e6, 0.35) - expected).abs() < 1e-12);
        // λ at 922.5 MHz is 0.32498 m; the cleaned phase repeats every λ/4 = 8.12 cm.
        assert!((wavelength_m(922.5e6) - 0.324_978).abs() < 1e-6);
        assert!((phase_period_distance_m(922.5e6) - 0.081_245).abs() < 1e-6);
        // One λ/4 of distance is one full period π of the cleaned phase.
        let f = 922.5e6;
        let q = phase_period_distance_m(f);
        assert!((round_trip_phase(f, q) - PI).abs() < 1e-12);
    }

    #[test]
    fn distance_from_phase_inverts_the_model_mod_quarter_wavelength() {
        let f = 915.25e6;
        for d in [0.01, 0.35, 1.234, 2.9] {
            let phi = wrap_pi(round_trip_phase(f, d));
            let back = distance_from_phase(f, phi);
            let q = phase_period_distance_m(f);
            let n = ((d - back) / q).round();
            assert!((back + n * q - d).abs() < 1e-9, "{d}: {back} + {n}·{q}");
            assert!(back < q);
        }
    }

    #[test]
    fn hardware_offset_removal_is_mod_pi() {
        assert!((remove_hardware_offset(0.2, 1.0) - (PI - 0.8)).abs() < 1e-12);
        assert!((remove_hardware_offset(3.0, 1.0) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn mean_phase_mod_pi_handles_the_wrap() {
        // 0.05 and π − 0.05 are 0.1 apart mod π: the mean is 0 (or π), not π/2.
        let (m, r) = mean_phase_mod_pi(&[0.05, PI - 0.05]).unwrap();
        assert!(m.min(PI - m) < 1e-12, "{m}");
        assert!((r - (0.1f64).cos()).abs() < 1e-12);
        assert!(mean_phase_mod_pi(&[]).is_none());
        assert!(mean_phase_mod_pi(&[0.0, PI / 2.0]).is_none()); // doubled angles cancel
        assert!(mean_phase_mod_pi(&[f64::NAN]).is_none());
    }

    #[test]
    fn frequency_validity() {
        assert!(is_valid_frequency(920.625e6));
        assert!(!is_valid_frequency(0.0));
        assert!(!is_valid_frequency(f64::NAN));
        assert!(!is_valid_frequency(1e300));
    }
}
