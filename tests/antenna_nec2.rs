//! The NEC2 chain (deck → nec2c → parser → pattern sets → files) checked against antenna
//! theory, through the real `nec2c` (Debian package `nec2c`, installed by `make deps`). Without
//! it these tests fail, saying so: they are the only check that the solver is driven right.

use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::time::Duration;

use num_complex::Complex64;
use tagsight::antenna::deck::AngleSteps;
use tagsight::antenna::file::{self, PatternFileError};
use tagsight::antenna::geometry::{MeanderDipole, StraightDipole, TagModel, TagPair};
use tagsight::antenna::output::{self, OutputErrorKind};
use tagsight::antenna::pattern::{self, Geometry, PatternGrid, PatternSet, PatternSpec};
use tagsight::antenna::{ChipImpedance, Nec2c, RunError};

/// 299.792458 MHz: λ = 1 m, so lengths below are in wavelengths.
const F_1M: f64 = 299.792458e6;

/// η/4π with η = 120π Ω, the constant of the induced-EMF formulas.
const ETA_OVER_4PI: f64 = 30.0;

/// Euler–Mascheroni constant.
const GAMMA: f64 = 0.577_215_664_901_532_9;

/// nec2c, or a failure that says how to get it.
fn nec() -> Nec2c {
    let nec = Nec2c::default();
    if let Err(e) = nec.version() {
        panic!(
            "these tests run the real NEC2 solver: {e}. Install Debian package nec2c \
             (`make deps` does)"
        );
    }
    nec
}

// ---------------------------------------------------------------------------------------------
// Sine and cosine integrals, for the induced-EMF formulas (written here, independently of the
// code under test)
// ---------------------------------------------------------------------------------------------

/// Si(x) = ∫₀ˣ sin t / t dt, by its power series (all terms alternate; for x ≤ 12 the largest
/// term is < 3e4, so the sum keeps ~1e-11 absolute accuracy).
fn si(x: f64) -> f64 {
    assert!(x.abs() <= 12.0, "series used beyond its range: {x}");
    let (mut sum, mut term, mut n) = (0.0, x, 0u32);
    // term = (−1)ⁿ x^(2n+1) / (2n+1)!
    while term.abs() > 1e-18 || n < 3 {
        sum += term / f64::from(2 * n + 1);
        term *= -x * x / (f64::from(2 * n + 2) * f64::from(2 * n + 3));
        n += 1;
    }
    sum
}

/// Ci(x) = γ + ln x + ∫₀ˣ (cos t − 1)/t dt, x > 0, by its power series.
fn ci(x: f64) -> f64 {
    assert!(x > 0.0 && x <= 12.0, "series used beyond its range: {x}");
    let (mut sum, mut term, mut n) = (0.0, -x * x / 2.0, 1u32);
    // term = (−1)ⁿ x^(2n) / (2n)!
    while term.abs() > 1e-18 || n < 3 {
        sum += term / f64::from(2 * n);
        term *= -x * x / (f64::from(2 * n + 1) * f64::from(2 * n + 2));
        n += 1;
    }
    GAMMA + x.ln() + sum
}

/// Simpson's rule of `f` over [a, b] with `n` (even) intervals.
fn simpson(f: impl Fn(f64) -> f64, a: f64, b: f64, n: usize) -> f64 {
    let h = (b - a) / n as f64;
    let mut s = f(a) + f(b);
    for i in 1..n {
        s += f(a + i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    s * h / 3.0
}

#[test]
fn si_and_ci_match_tables_and_quadrature() {
    // Abramowitz & Stegun Table 5.1 / DLMF 6.
    for (x, s, c) in [
        (1.0, 0.946_083_070_367_183, 0.337_403_922_900_968),
        (5.0, 1.549_931_244_944_674, -0.190_029_749_656_644),
        (10.0, 1.658_347_594_218_874, -0.045_456_433_004_455),
    ] {
        assert!((si(x) - s).abs() < 1e-11, "Si({x}) = {}", si(x));
        assert!((ci(x) - c).abs() < 1e-11, "Ci({x}) = {}", ci(x));
    }
    // And against their defining integrals, over the arguments the formulas below use.
    for x in [0.1, 0.3707, FRAC_PI_2, PI, TAU, 7.58] {
        let s = simpson(|t| if t == 0.0 { 1.0 } else { t.sin() / t }, 0.0, x, 4000);
        let c = GAMMA
            + x.ln()
            + simpson(
                |t| if t == 0.0 { 0.0 } else { (t.cos() - 1.0) / t },
                0.0,
                x,
                4000,
            );
        assert!((si(x) - s).abs() < 1e-10, "Si({x}): {} vs {s}", si(x));
        assert!((ci(x) - c).abs() < 1e-10, "Ci({x}): {} vs {c}", ci(x));
    }
}

/// Self impedance of a thin half-wave dipole, induced-EMF method (Balanis Eq. 8-57, 8-60 with
/// kl = π): `Z = 30 [Cin(2π) + j Si(2π)]`, `Cin(x) = γ + ln x − Ci(x)`.
fn induced_emf_self() -> Complex64 {
    let cin = GAMMA + TAU.ln() - ci(TAU);
    Complex64::new(ETA_OVER_4PI * cin, ETA_OVER_4PI * si(TAU))
}

/// Mutual impedance of two parallel side-by-side half-wave dipoles `d` wavelengths apart,
/// induced-EMF method (Balanis Eq. 8-71): `R = 30 [2Ci(u0) − Ci(u1) − Ci(u2)]`,
/// `X = −30 [2Si(u0) − Si(u1) − Si(u2)]`, `u0 = kd`, `u1,2 = k(√(d² + l²) ± l)`, l = λ/2.
fn induced_emf_mutual(d: f64) -> Complex64 {
    let (k, l) = (TAU, 0.5);
    let r = (d * d + l * l).sqrt();
    let (u0, u1, u2) = (k * d, k * (r + l), k * (r - l));
    Complex64::new(
        ETA_OVER_4PI * (2.0 * ci(u0) - ci(u1) - ci(u2)),
        -ETA_OVER_4PI * (2.0 * si(u0) - si(u1) - si(u2)),
    )
}

#[test]
fn induced_emf_formulas_give_the_textbook_values() {
    let z = induced_emf_self();
    assert!((z - Complex64::new(73.13, 42.54)).norm() < 0.01, "{z}");
    let z = induced_emf_mutual(0.25);
    assert!((z - Complex64::new(40.79, -28.35)).norm() < 0.01, "{z}");
    let z = induced_emf_mutual(0.5);
    assert!((z - Complex64::new(-12.53, -29.93)).norm() < 0.01, "{z}");
}

// ---------------------------------------------------------------------------------------------
// The half-wave dipole
// ---------------------------------------------------------------------------------------------

fn whole_sphere(step: f64) -> PatternGrid {
    PatternGrid {
        azimuth: AngleSteps {
            start_deg: 0.0,
            step_deg: step,
            count: (360.0 / step) as u32,
        },
        elevation: AngleSteps {
            start_deg: -90.0,
            step_deg: step,
            count: (180.0 / step) as u32 + 1,
        },
    }
}

fn dipole_set(nec: &Nec2c, grid: PatternGrid) -> PatternSet {
    let spec = PatternSpec {
        geometry: Geometry::Single {
            antenna: TagModel::StraightDipole(StraightDipole::half_wave(F_1M)),
        },
        frequency_hz: F_1M,
        grid,
    };
    pattern::compute(&spec, nec).unwrap()
}

/// A half-wave dipole's input impedance, NEC2 against induced-EMF theory.
///
/// Theory (sinusoidal current on an infinitely thin wire, exactly λ/2): 73.13 + j42.54 Ω.
/// NEC2 (21 segments, radius 1e-4 λ, exactly λ/2): 79.66 + j45.12 Ω. The two differ by a few
/// ohms, as they should:
/// - *finite radius*: NEC2 solves the current of a wire of radius a = 1e-4 λ (thickness
///   parameter 2·ln(2h/a) ≈ 17), which is not quite sinusoidal; induced-EMF resistance does not
///   depend on the radius at all. A thinner wire brings NEC2 closer (1e-5 λ: 77.7 + j44.2 Ω);
/// - *segmentation*: the delta-gap source is spread over one segment of λ/21, and the current
///   is piecewise sinusoidal over 21 segments (more segments move the result by < 1 Ω);
/// - *exact length*: both are for the exact half wave, which is not resonant (resonance is
///   near 0.48 λ), hence the +j42..45 Ω in both.
#[test]
fn half_wave_dipole_impedance_is_close_to_induced_emf_theory() {
    let nec = nec();
    let set = dipole_set(&nec, PatternGrid::thesis());
    let z: Complex64 = set.isolated.input_impedance.into();
    // The solver as documented: about 79.7 + j45.1 Ω.
    assert!((z - Complex64::new(79.7, 45.1)).norm() < 0.5, "NEC2: {z}");
    // Theory, within a few ohms (see above).
    let theory = induced_emf_self();
    assert!(
        (z.re - theory.re).abs() < 8.0,
        "R: NEC2 {z}, theory {theory}"
    );
    assert!(
        (z.im - theory.im).abs() < 4.0,
        "X: NEC2 {z}, theory {theory}"
    );
    assert!(set.pair.is_none());
    // Lossless: everything delivered is radiated.
    let e = &set.isolated;
    assert!((e.input_power_w - e.radiated_power_w).abs() <= 1e-6 * e.input_power_w);
}

/// The dipole's pattern: the doughnut about its axis (y), maximum broadside, nulls along the
/// axis, directivity 2.15 dBi, and the directivity integrating to 4π over the sphere.
#[test]
fn half_wave_dipole_pattern_is_the_doughnut() {
    let nec = nec();
    let step = 5.0;
    let grid = whole_sphere(step);
    let set = dipole_set(&nec, grid);
    let p = &set.isolated;
    let (na, ne) = (grid.azimuth.count as usize, grid.elevation.count as usize);
    let mut integral = 0.0;
    let mut max = (f64::NEG_INFINITY, 0.0, 0.0);
    for ia in 0..na {
        for ie in 0..ne {
            let (a, b) = (
                grid.azimuth.at(ia as u32).to_radians(),
                grid.elevation.at(ie as u32).to_radians(),
            );
            let d = p.directivity_dbi_at(ia, ie).unwrap();
            // Direction cosine with the dipole axis (y).
            let cos_psi = b.cos() * a.sin();
            let sin_psi = (1.0 - cos_psi * cos_psi).max(0.0).sqrt();
            if sin_psi < 1e-6 {
                assert!(d < -100.0, "no null along the axis at α {a} β {b}: {d} dBi");
            } else {
                // Thin-wire theory: D(ψ) = 1.641·[cos(π/2·cos ψ)/sin ψ]².
                let shape = ((FRAC_PI_2 * cos_psi).cos() / sin_psi).powi(2);
                let theory = 10.0 * (1.641 * shape).log10();
                if theory > -20.0 {
                    assert!(
                        (d - theory).abs() < 0.1,
                        "α {} β {}: {d} dBi, theory {theory}",
                        a.to_degrees(),
                        b.to_degrees()
                    );
                }
            }
            if d > max.0 {
                max = (d, a, b);
            }
            // ∫ D dΩ over the sphere, cos β dα dβ (trapezoid in β: half weight at the poles).
            let w = if ie == 0 || ie == ne - 1 { 0.5 } else { 1.0 };
            integral += 10f64.powf(d / 10.0) * b.cos() * w * step.to_radians().powi(2);
        }
    }
    // Maximum broadside (perpendicular to y), 2.15 dBi.
    assert!((max.0 - 2.15).abs() <= 0.02, "maximum {} dBi", max.0);
    assert!(
        (max.2.cos() * max.1.sin()).abs() < 1e-9,
        "maximum off broadside"
    );
    for (a, b) in [(0.0, 0.0), (180.0, 0.0), (0.0, 90.0), (45.0, -90.0)] {
        let g = p.voltage_gain(&grid, a, b).unwrap();
        assert!((20.0 * g.log10() - 2.16).abs() < 0.011, "α {a} β {b}");
    }
    // Rotationally symmetric about the axis: the same at every azimuth of the broadside circle
    // (x-z plane: α = 0/180 at every β).
    assert!(
        (integral / (4.0 * PI) - 1.0).abs() < 0.01,
        "∫D dΩ / 4π = {}",
        integral / (4.0 * PI)
    );
}

// ---------------------------------------------------------------------------------------------
// Two dipoles: the two-port
// ---------------------------------------------------------------------------------------------

fn dipole_pair(nec: &Nec2c, d: f64) -> PatternSet {
    let spec = PatternSpec {
        geometry: Geometry::Pair {
            pair: TagPair {
                tag: TagModel::StraightDipole(StraightDipole::half_wave(F_1M)),
                spacing_m: d,
            },
        },
        frequency_hz: F_1M,
        grid: PatternGrid {
            azimuth: AngleSteps {
                start_deg: 0.0,
                step_deg: 30.0,
                count: 7,
            },
            elevation: AngleSteps {
                start_deg: 0.0,
                step_deg: 30.0,
                count: 4,
            },
        },
    };
    pattern::compute(&spec, nec).unwrap()
}

/// Mutual impedance of two parallel side-by-side half-wave dipoles: NEC2's two-port (two
/// excitations, Z = V·I⁻¹) against the induced-EMF formula. NEC2 gives 41.9 − j34.0 Ω at
/// 0.25 λ and −16.3 − j31.3 Ω at 0.5 λ; the formula 40.79 − j28.35 Ω and −12.53 − j29.93 Ω.
/// The difference, a few ohms, has the causes of the self-impedance's (finite radius: 1e-5 λ
/// gives 41.6 − j32.3 and −15.1 − j30.9 Ω; currents not sinusoidal; the open-circuited dipole
/// of the Z-parameter definition still carries a little current, which the formula ignores).
#[test]
fn parallel_dipoles_mutual_impedance_is_close_to_induced_emf_theory() {
    let nec = nec();
    for (d, nec_reference) in [
        (0.25, Complex64::new(41.94, -34.03)),
        (0.5, Complex64::new(-16.26, -31.31)),
    ] {
        let set = dipole_pair(&nec, d);
        let pair = set.pair.as_ref().unwrap();
        let t = &pair.two_port;
        let (z11, z12, z21, z22): (Complex64, Complex64, Complex64, Complex64) =
            (t.z11.into(), t.z12.into(), t.z21.into(), t.z22.into());
        let theory = induced_emf_mutual(d);
        assert!((z12 - nec_reference).norm() < 0.1, "d {d}: NEC2 Z12 {z12}");
        assert!(
            (z12 - theory).norm() < 7.0,
            "d {d}: NEC2 Z12 {z12}, theory {theory}"
        );
        // Reciprocity and the symmetry of the pair, to NEC's five digits.
        assert!((z12 - z21).norm() < 0.02, "{z12} vs {z21}");
        assert!((z11 - z22).norm() < 0.02, "{z11} vs {z22}");
        // Z11 with the other dipole open is nearly the isolated dipole's (an open half-wave
        // dipole is two quarter waves, which carry little current).
        let alone: Complex64 = set.isolated.input_impedance.into();
        assert!((z11 - alone).norm() < 2.0, "Z11 {z11}, alone {alone}");
        // Shorted chips (plain dipoles): the active impedance of an element is
        // Z11 − Z12²/Z22.
        let active: Complex64 = pair.elements[0].input_impedance.into();
        let expected = z11 - z12 * z21 / z22;
        assert!(
            (active - expected).norm() < 0.1,
            "active {active}, from Z {expected}"
        );
    }
}

// ---------------------------------------------------------------------------------------------
// The tag pair
// ---------------------------------------------------------------------------------------------

fn e51_pair_spec(spacing_m: f64) -> PatternSpec {
    PatternSpec {
        geometry: Geometry::Pair {
            pair: TagPair {
                tag: TagModel::MeanderDipole(MeanderDipole::e51_like()),
                spacing_m,
            },
        },
        frequency_hz: 920.625e6,
        grid: PatternGrid::thesis(),
    }
}

/// The thesis' setup: two E51-like meandered tags 4 cm apart at 920.625 MHz, chips
/// conjugate-matched. The embedded patterns are mirror images of each other, differ from the
/// isolated tag's, and the two-port is reciprocal.
#[test]
fn tag_pair_patterns_are_mirror_images_and_coupled() {
    let nec = nec();
    let spec = e51_pair_spec(0.04);
    let set = pattern::compute(&spec, &nec).unwrap();
    let pair = set.pair.as_ref().unwrap();
    let z_ant: Complex64 = set.isolated.input_impedance.into();
    // An inductive tag antenna, its chip the conjugate.
    assert!(z_ant.im > 100.0 && z_ant.re > 0.0, "Z_ant {z_ant}");
    let chip: Complex64 = pair.chip_impedance.into();
    assert_eq!(chip, z_ant.conj());
    let grid = spec.grid;
    let (na, ne) = (grid.azimuth.count as usize, grid.elevation.count as usize);
    let mut coupled = 0.0f64;
    for ia in 0..na {
        for ie in 0..ne {
            // α ↔ 180° − α mirrors x.
            let d1 = pair.elements[0].directivity_dbi_at(ia, ie).unwrap();
            let d2 = pair.elements[1]
                .directivity_dbi_at(na - 1 - ia, ie)
                .unwrap();
            if d1 > -30.0 {
                assert!(
                    (d1 - d2).abs() <= 0.02,
                    "α index {ia} β index {ie}: {d1} vs {d2}"
                );
            }
            let alone = set.isolated.directivity_dbi_at(ia, ie).unwrap();
            if alone > -10.0 {
                coupled = coupled.max((d1 - alone).abs());
            }
        }
    }
    // Mutual coupling at 4 cm (0.12 λ) reshapes the pattern by decibels (thesis Sec. 5.4).
    assert!(
        coupled > 1.0,
        "largest change from the isolated pattern: {coupled} dB"
    );
    let [g12, g21] = pair.toward_neighbour_dbi;
    assert!((g12 - g21).abs() <= 0.02, "g12 {g12} g21 {g21}");
    let t = &pair.two_port;
    let (z12, z21): (Complex64, Complex64) = (t.z12.into(), t.z21.into());
    assert!((z12 - z21).norm() < 0.05 * z12.norm(), "{z12} vs {z21}");
}

#[test]
fn pattern_file_round_trips_and_refuses_another_geometry() {
    let nec = nec();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pair.json");
    let spec = e51_pair_spec(0.04);
    let set = pattern::compute(&spec, &nec).unwrap();
    assert!(set.computed_with.contains("nec2c"), "{}", set.computed_with);
    file::save(&path, &set).unwrap();
    assert_eq!(file::load_for(&path, &spec).unwrap(), set);
    let e = file::load_for(&path, &e51_pair_spec(0.05)).unwrap_err();
    assert!(matches!(e, PatternFileError::Mismatch { .. }), "{e}");
    assert!(
        e.to_string()
            .contains("spec.geometry.pair.spacing_m: file 0.04, requested 0.05"),
        "{e}"
    );
    let mut other = spec.clone();
    if let Geometry::Pair { pair } = &mut other.geometry {
        if let TagModel::MeanderDipole(m) = &mut pair.tag {
            m.chip = ChipImpedance::Ohms {
                resistance_ohm: 9.04,
                reactance_ohm: -182.23,
            };
        }
    }
    let e = file::load_for(&path, &other).unwrap_err();
    assert!(
        e.to_string().contains("spec.geometry.pair.tag.chip.kind"),
        "{e}"
    );
}

// ---------------------------------------------------------------------------------------------
// The runner and the parser on real nec2c
// ---------------------------------------------------------------------------------------------

const DIPOLE_DECK: &str = "CM dipole\nCE\nGW 1 21 0 -0.25 0 0 0.25 0 0.0001\nGE 0\n\
                           FR 0 1 0 0 299.792458 0\nEX 0 1 11 0 1 0\nRP 0 3 4 1010 0 0 45 90\nEN\n";

#[test]
fn truncated_real_output_is_an_error_naming_the_line() {
    let nec = nec();
    let text = nec.run(DIPOLE_DECK).unwrap();
    let full = output::parse(&text).unwrap();
    assert_eq!(full.solutions[0].patterns[0].points.len(), 12);
    // Cut the output inside the currents table, after a whole row.
    let lines: Vec<&str> = text.lines().collect();
    let row = lines
        .iter()
        .position(|l| l.starts_with("     5    1"))
        .unwrap();
    let cut = lines[..=row].join("\n");
    let e = output::parse(&cut).unwrap_err();
    assert_eq!(e.line, row + 2, "{e}");
    assert!(matches!(e.kind, OutputErrorKind::Truncated(_)), "{e}");
    assert!(e.to_string().contains(&format!("line {}", row + 2)), "{e}");
}

#[test]
fn nec2c_failures_are_typed() {
    let nec = nec();
    // A source on a tag that does not exist: nec2c complains in its output and exits 255.
    let bad = DIPOLE_DECK.replace("EX 0 1 11", "EX 0 9 11");
    let e = nec.run(&bad).unwrap_err();
    assert!(matches!(e, RunError::Failed { .. }), "{e}");
    assert!(e.to_string().contains("NO SEGMENT HAS AN ITAG OF 9"), "{e}");
    // A 2-second limit on a run that takes longer: a 1,500-segment wire's N³ factorisation.
    let slow = Nec2c {
        timeout: Duration::from_millis(100),
        ..nec
    };
    let big = "CE\nGW 1 1500 0 -20 0 0 20 0 0.0001\nGE 0\nFR 0 1 0 0 299.792458 0\n\
               EX 0 1 750 0 1 0\nXQ\nEN\n";
    let e = slow.run(big).unwrap_err();
    assert!(matches!(e, RunError::Timeout { .. }), "{e}");
}
