//! The RFID fingerprint model of a two-tag array under mutual coupling and multipath (thesis
//! Sec. 5.2, Eq. 5.1–5.5) and its pair-level form over orientations (Sec. 5.3, Eq. 5.7, 5.8,
//! 5.12).
//!
//! Angles: α (azimuth) and β (elevation) of the reader antenna in the array frame of
//! [`crate::antenna::geometry`] (x from tag 1 to tag 2, y along the dipoles, z the board normal),
//! so `d_T1 − d_T2 ≈ D cos α cos β` (Eq. 5.8). Gains `g` are voltage gains `10^{G/20}` of the
//! pattern set's directive gains (the thesis' ε = 1, Sec. 5.4).

use num_complex::Complex64;

use crate::antenna::deck::AngleSteps;
use crate::antenna::geometry::wavelength_m;
use crate::antenna::pattern::{Geometry, PatternSet};

use std::f64::consts::PI;

/// The imaginary unit.
const J: Complex64 = Complex64::new(0.0, 1.0);

/// `x` wrapped into `[0, π)` (the reader's phase after PR-ASK's π ambiguity, Eq. 5.1's `P'`).
pub fn wrap_pi(x: f64) -> f64 {
    let y = x.rem_euclid(PI);
    if y >= PI {
        0.0
    } else {
        y
    }
}

/// `x` wrapped into `[−π, π)`.
pub fn wrap_pm_pi(x: f64) -> f64 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

/// One tag's direct link to the reader antenna: the terms of `h^dir` in Eq. 5.2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagLink {
    /// τ·ρ_l: the constant factor and the leakage amplitude, lumped.
    pub tau_rho_l: f64,
    /// φ_l, the leakage phase, rad.
    pub leakage_phase_rad: f64,
    /// ρ_T^Δ, the tag's modulation factor.
    pub modulation: f64,
    /// g_A, the reader antenna's voltage gain.
    pub antenna_gain: f64,
    /// g_T, the tag's voltage gain toward the antenna.
    pub tag_gain: f64,
    /// μ_{A,T}, the polarisation amplitude term.
    pub polarisation: f64,
    /// θ_{A,T}, the polarisation phase term, rad.
    pub polarisation_phase_rad: f64,
    /// d_T, the tag-to-antenna distance, m.
    pub distance_m: f64,
    /// φ_T, the tag phase shift, rad.
    pub tag_phase_shift_rad: f64,
}

/// `h^dir` of Eq. 5.2: `τ ρ_l ρ_T g_A² g_T² (μ/d)² e^{−J(4πd/λ + 2θ + φ_l + φ_T)}`.
pub fn h_dir_eq_5_2(link: &TagLink, wavelength_m: f64) -> Complex64 {
    let amp = link.tau_rho_l
        * link.modulation
        * link.antenna_gain.powi(2)
        * link.tag_gain.powi(2)
        * (link.polarisation / link.distance_m).powi(2);
    let phase = 4.0 * PI / wavelength_m * link.distance_m
        + 2.0 * link.polarisation_phase_rad
        + link.leakage_phase_rad
        + link.tag_phase_shift_rad;
    amp * (-J * phase).exp()
}

/// The neighbour's terms in `h^ref` of Eq. 5.2 (for T₁: the neighbour is T₂).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    /// ρ_{T2}^Δ.
    pub modulation: f64,
    /// g_{T2}, its voltage gain toward the antenna.
    pub tag_gain: f64,
    /// g_{T12}·g_{T21}, the tags' voltage gains toward each other.
    pub mutual_gain: f64,
    /// d_{T2}, its distance to the antenna, m.
    pub distance_m: f64,
    /// φ_{T2}, rad.
    pub tag_phase_shift_rad: f64,
}

/// `h^ref` of Eq. 5.2 for a tag of gain `g_self` at `d_self`, with its neighbour `D` away:
/// `ρ₂ g₂ g₁₂ g₂₁ d₁ / (g₁ (d₂ + D)) · e^{−J[2π/λ (d₂ + D − d₁) + φ₂]}`.
pub fn h_ref_eq_5_2(
    g_self: f64,
    d_self: f64,
    neighbour: &Neighbour,
    spacing_m: f64,
    wavelength_m: f64,
) -> Complex64 {
    let n = neighbour;
    let amp =
        n.modulation * n.tag_gain * n.mutual_gain * d_self / (g_self * (n.distance_m + spacing_m));
    let phase =
        2.0 * PI / wavelength_m * (n.distance_m + spacing_m - d_self) + n.tag_phase_shift_rad;
    amp * (-J * phase).exp()
}

/// One reflected path of `h^mul` (Eq. 5.2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReflectedPath {
    /// ρ_{o_i}, the reflection amplitude.
    pub reflection: f64,
    /// g_{T,o_i}, the tag's voltage gain toward the reflector.
    pub tag_gain: f64,
    /// d_{o_i}, the path length, m.
    pub distance_m: f64,
    /// φ_{o_i}, the reflection's phase, rad.
    pub phase_rad: f64,
}

/// `h^mul` of Eq. 5.2: `Σ ρ_o g_{T,o} d / (g_T d_o) · e^{−J[2π/λ (d_o − d) + φ_o]}`.
pub fn h_mul_eq_5_2(
    paths: &[ReflectedPath],
    g_self: f64,
    d_self: f64,
    wavelength_m: f64,
) -> Complex64 {
    paths
        .iter()
        .map(|p| {
            let amp = p.reflection * p.tag_gain * d_self / (g_self * p.distance_m);
            let phase = 2.0 * PI / wavelength_m * (p.distance_m - d_self) + p.phase_rad;
            amp * (-J * phase).exp()
        })
        .sum()
}

/// What the reader reports for one tag: RSSI, dBm, and phase in `[0, π)`, rad.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// 𝓡^r, dBm.
    pub rssi_dbm: f64,
    /// 𝓟', rad, in `[0, π)`.
    pub phase_rad: f64,
}

/// Eq. 5.1 solved for the reading (Eq. 5.3–5.4): `𝓡^r = 𝓡^t + 20 log₁₀ |h^dir (1 + h^ref +
/// h^mul)|`, `𝓟' = ∠(h^dir (1 + h^ref + h^mul)) mod π`.
pub fn reading_eq_5_1(
    tx_power_dbm: f64,
    h_dir: Complex64,
    h_ref: Complex64,
    h_mul: Complex64,
) -> Reading {
    let h = h_dir * (1.0 + h_ref + h_mul);
    Reading {
        rssi_dbm: tx_power_dbm + 20.0 * h.norm().log10(),
        phase_rad: wrap_pi(h.arg()),
    }
}

/// Eq. 5.5: the reading free from coupling and multipath, `10^{(𝓡̄ − 𝓡^t)/20} = |h^dir|`,
/// `𝓟̄' = −(4πd/λ + 2θ + φ_T + φ_l) mod π` (the link's `modulation` and `tag_gain` are then
/// the non-coupled ρ̄ and ḡ).
pub fn reading_eq_5_5(tx_power_dbm: f64, link: &TagLink, wavelength_m: f64) -> Reading {
    let amp = link.tau_rho_l
        * link.modulation
        * link.antenna_gain.powi(2)
        * link.tag_gain.powi(2)
        * (link.polarisation / link.distance_m).powi(2);
    Reading {
        rssi_dbm: tx_power_dbm + 20.0 * amp.log10(),
        phase_rad: wrap_pi(
            -(4.0 * PI / wavelength_m * link.distance_m
                + 2.0 * link.polarisation_phase_rad
                + link.tag_phase_shift_rad
                + link.leakage_phase_rad),
        ),
    }
}

/// Eq. 5.8: `d_T1 − d_T2 ≈ D cos α cos β`, m (angles in degrees).
pub fn distance_difference_eq_5_8(spacing_m: f64, azimuth_deg: f64, elevation_deg: f64) -> f64 {
    spacing_m * azimuth_deg.to_radians().cos() * elevation_deg.to_radians().cos()
}

/// The orientation-independent coupling constants of Eq. 5.7.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coupling {
    /// ε²ρ_T^Δ, the scaled modulation factor (Eq. 5.28; the thesis' 1.027 at 4 cm, Sec. 5.7.2).
    pub scaled_modulation: f64,
    /// 𝔻_{T12}·𝔻_{T21}: the voltage directivities of each tag toward the other, from the
    /// pattern set (so ρ_T^Δ g₁₂ g₂₁ = ε²ρ_T^Δ 𝔻₁₂ 𝔻₂₁, Sec. 5.4).
    pub mutual_directivity: f64,
    /// φ_T, rad (the thesis' π, Sec. 5.5.1).
    pub tag_phase_shift_rad: f64,
}

impl Coupling {
    /// `ρ_T^Δ g₁₂ g₂₁`, the amplitude factor of `h^ref` in Eq. 5.7.
    pub fn strength(&self) -> f64 {
        self.scaled_modulation * self.mutual_directivity
    }
}

/// Eq. 5.7's `h_{T1}^{ref}(α, β)` and `h_{T2}^{ref}(α, β)` for gains `g1`, `g2` toward the
/// antenna, `s = D/λ` and `cc = cos α cos β`.
pub fn h_ref_pair_eq_5_7(
    coupling: &Coupling,
    g1: f64,
    g2: f64,
    spacing_wavelengths: f64,
    cos_cos: f64,
) -> (Complex64, Complex64) {
    let c = coupling.strength();
    let k = 2.0 * PI * spacing_wavelengths;
    let p1 = k * (1.0 - cos_cos) + coupling.tag_phase_shift_rad;
    let p2 = k * (1.0 + cos_cos) + coupling.tag_phase_shift_rad;
    (c * g2 / g1 * (-J * p1).exp(), c * g1 / g2 * (-J * p2).exp())
}

/// Eq. 5.7's `Δh^dir(α, β) = (g₁/g₂)² e^{−J 4π D cos α cos β / λ}`.
pub fn delta_h_dir_eq_5_7(g1: f64, g2: f64, spacing_wavelengths: f64, cos_cos: f64) -> Complex64 {
    (g1 / g2).powi(2) * (-J * 4.0 * PI * spacing_wavelengths * cos_cos).exp()
}

/// Eq. 5.12: `Δh^ref = (1 + h₁^ref + h^mul) / (1 + h₂^ref + h^mul)` with one multipath term
/// `h^mul = ρ_m e^{Jφ_m}` shared by both tags (Eq. 5.7's form is `h_mul = 0`).
pub fn delta_h_ref_eq_5_12(h1: Complex64, h2: Complex64, h_mul: Complex64) -> Complex64 {
    (1.0 + h1 + h_mul) / (1.0 + h2 + h_mul)
}

/// A pair's fingerprint as the reader reports it: each tag's RSSI and phase in `[0, π)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fingerprint {
    /// Tag 1 (the array's −x tag).
    pub tag1: Reading,
    /// Tag 2.
    pub tag2: Reading,
}

impl Fingerprint {
    /// Eq. 5.7's `Δh_{T1,T2} = 10^{(𝓡₁ − 𝓡₂)/20} e^{J[(𝓟'₁ − 𝓟'₂) + πΔk]}`.
    pub fn delta_h(&self, delta_k: i32) -> Complex64 {
        let amp = 10f64.powf((self.tag1.rssi_dbm - self.tag2.rssi_dbm) / 20.0);
        let phase = self.tag1.phase_rad - self.tag2.phase_rad + PI * f64::from(delta_k);
        Complex64::from_polar(amp, phase)
    }

    /// True when every value is finite.
    pub fn is_finite(&self) -> bool {
        [
            self.tag1.rssi_dbm,
            self.tag1.phase_rad,
            self.tag2.rssi_dbm,
            self.tag2.phase_rad,
        ]
        .iter()
        .all(|x| x.is_finite())
    }

    /// The fingerprint whose complex ratio is `delta_h` (tag 2's RSSI 0 dBm and phase 0):
    /// what the reader would report for a modelled ratio, up to the common terms.
    pub fn from_delta_h(delta_h: Complex64) -> Self {
        Self {
            tag1: Reading {
                rssi_dbm: 20.0 * delta_h.norm().log10(),
                phase_rad: wrap_pi(delta_h.arg()),
            },
            tag2: Reading {
                rssi_dbm: 0.0,
                phase_rad: 0.0,
            },
        }
    }
}

/// Why a [`PairModel`] could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// The pattern set is of one antenna, not a pair.
    #[error("the pattern set is of a single antenna; RF-Orien3D needs a tag pair's (tagsight pattern pair)")]
    NotAPair,
    /// A value is out of range.
    #[error("{0}")]
    Invalid(String),
}

/// Everything Eq. 5.6–5.14 need about one tag pair: its gains over the grid, the spacing and
/// wavelength, and the coupling constants.
#[derive(Debug, Clone, PartialEq)]
pub struct PairModel {
    /// λ, m.
    pub wavelength_m: f64,
    /// D, m.
    pub spacing_m: f64,
    /// The azimuth grid, degrees.
    pub azimuth: AngleSteps,
    /// The elevation grid, degrees.
    pub elevation: AngleSteps,
    /// Voltage gains `[tag][azimuth · n_elevation + elevation]`.
    gain: [Vec<f64>; 2],
    /// The coupling constants.
    pub coupling: Coupling,
    /// Ours, not the thesis': `Δh_{T1,T2}` per cell from the pair's full-wave embedded
    /// patterns ([`full_wave_delta_h`]); when present it replaces Eq. 5.7 (`h^ref` = 0).
    full_wave: Option<Vec<Complex64>>,
}

/// Ours, not the thesis': the ratio of the two tags' modulated backscatter from the pair's
/// embedded element patterns (NEC2: each tag excited, the other terminated in its chip), by
/// reciprocity: `Δh = (E₁·ê)² P₁ / ((E₂·ê)² P₂)`, `P_i = Z_i/(Z_i + z_chip)` (the chip's
/// reflecting state a short), `E_i` the far field per volt at tag i's feed referred to the
/// array centre (so the path difference of Eq. 5.8 is in it), `ê` the conjugate (NEC's
/// `e^{jωt}` convention, the one Eq. 5.7 is written in) of a circular field arriving from
/// (α, β). It is what Eq. 5.7 approximates with one reflected path and the patterns' moduli;
/// with the tags far apart it is Eq. 5.7's `Δh^dir` (tested). `None` at a null of tag 2.
pub fn full_wave_delta_h(
    terms: &crate::antenna::pattern::PairTerms,
    a: usize,
    e: usize,
    azimuth_deg: f64,
    elevation_deg: f64,
) -> Option<Complex64> {
    use nalgebra::Vector3;
    let (th, ph) = (
        (90.0 - elevation_deg).to_radians(),
        azimuth_deg.to_radians(),
    );
    let t_hat = Vector3::new(th.cos() * ph.cos(), th.cos() * ph.sin(), -th.sin());
    let p_hat = Vector3::new(-ph.sin(), ph.cos(), 0.0);
    let u = Vector3::new(th.sin() * ph.cos(), th.sin() * ph.sin(), th.cos());
    // The circular field's basis: the dipole axis (y) across the line of sight, else x.
    let reference = [Vector3::y(), Vector3::x()]
        .into_iter()
        .map(|r| r - r.dot(&u) * u)
        .find(|r| r.norm() > 1e-6)?
        .normalize();
    let prop = -u;
    let yb = prop.cross(&reference);
    let e_hat: [Complex64; 3] =
        [0, 1, 2].map(|c| Complex64::new(reference[c], -yb[c]) * std::f64::consts::FRAC_1_SQRT_2);
    let z_chip: Complex64 = terms.chip_impedance.into();
    let delta = |i: usize| -> Option<Complex64> {
        let el = &terms.elements[i];
        let (et, ep) = (
            el.e_theta.get(a)?.get(e)?.to_complex(),
            el.e_phi.get(a)?.get(e)?.to_complex(),
        );
        let f: Complex64 = (0..3)
            .map(|c| (et * t_hat[c] + ep * p_hat[c]) * e_hat[c])
            .sum();
        let z: Complex64 = el.input_impedance.into();
        Some(f * f * z / (z + z_chip))
    };
    let (d1, d2) = (delta(0)?, delta(1)?);
    let r = d1 / d2;
    (d2.norm() > 0.0 && r.is_finite()).then_some(r)
}

/// Smallest voltage gain used (a pattern null would divide by zero in Eq. 5.7), −60 dBi.
const MIN_GAIN: f64 = 1e-3;

impl PairModel {
    /// The model of a pair's pattern set with the given ε²ρ_T^Δ and φ_T.
    pub fn from_pattern_set(
        set: &PatternSet,
        scaled_modulation: f64,
        tag_phase_shift_rad: f64,
    ) -> Result<Self, ModelError> {
        let (Geometry::Pair { pair }, Some(terms)) = (&set.spec.geometry, &set.pair) else {
            return Err(ModelError::NotAPair);
        };
        if !(scaled_modulation.is_finite() && scaled_modulation >= 0.0) {
            return Err(ModelError::Invalid(format!(
                "scaled modulation factor {scaled_modulation}: must be finite and >= 0"
            )));
        }
        if !tag_phase_shift_rad.is_finite() {
            return Err(ModelError::Invalid("tag phase shift must be finite".into()));
        }
        let grid = set.spec.grid;
        let (na, ne) = (grid.azimuth.count as usize, grid.elevation.count as usize);
        let mut gain = [Vec::with_capacity(na * ne), Vec::with_capacity(na * ne)];
        for (t, g) in gain.iter_mut().enumerate() {
            for a in 0..na {
                for e in 0..ne {
                    let v = terms.elements[t].voltage_gain_at(a, e).ok_or_else(|| {
                        ModelError::Invalid(format!(
                            "pattern of tag {} has no direction ({a}, {e})",
                            t + 1
                        ))
                    })?;
                    if !v.is_finite() {
                        return Err(ModelError::Invalid(format!(
                            "pattern of tag {} is not finite at ({a}, {e})",
                            t + 1
                        )));
                    }
                    g.push(v.max(MIN_GAIN));
                }
            }
        }
        let [d12, d21] = terms.toward_neighbour_dbi.map(|g| 10f64.powf(g / 20.0));
        Ok(Self {
            wavelength_m: wavelength_m(set.spec.frequency_hz),
            spacing_m: pair.spacing_m,
            azimuth: grid.azimuth,
            elevation: grid.elevation,
            gain,
            coupling: Coupling {
                scaled_modulation,
                mutual_directivity: d12 * d21,
                tag_phase_shift_rad,
            },
            full_wave: None,
        })
    }

    /// Ours: the model of a pair's pattern set with `Δh` from its full-wave embedded patterns
    /// ([`full_wave_delta_h`]) instead of Eq. 5.7; the coupling constants are unused (zero
    /// strength).
    pub fn full_wave_from_pattern_set(set: &PatternSet) -> Result<Self, ModelError> {
        let mut m = Self::from_pattern_set(set, 0.0, PI)?;
        let terms = set.pair.as_ref().ok_or(ModelError::NotAPair)?;
        let mut v = Vec::with_capacity(m.n_azimuth() * m.n_elevation());
        for a in 0..m.n_azimuth() {
            for e in 0..m.n_elevation() {
                let (az, el) = (m.azimuth.at(a as u32), m.elevation.at(e as u32));
                v.push(
                    full_wave_delta_h(terms, a, e, az, el)
                        .unwrap_or(Complex64::new(f64::NAN, f64::NAN)),
                );
            }
        }
        m.full_wave = Some(v);
        Ok(m)
    }

    /// True when `Δh` comes from the full-wave patterns (ours), not Eq. 5.7.
    pub fn is_full_wave(&self) -> bool {
        self.full_wave.is_some()
    }

    /// A model from plain gains (`[tag][a · n_e + e]`), for tests and other pattern sources.
    pub fn from_gains(
        wavelength_m: f64,
        spacing_m: f64,
        azimuth: AngleSteps,
        elevation: AngleSteps,
        gain: [Vec<f64>; 2],
        coupling: Coupling,
    ) -> Result<Self, ModelError> {
        let n = azimuth.count as usize * elevation.count as usize;
        if gain.iter().any(|g| g.len() != n) {
            return Err(ModelError::Invalid(format!(
                "gain tables must have {n} values"
            )));
        }
        Ok(Self {
            wavelength_m,
            spacing_m,
            azimuth,
            elevation,
            gain: gain.map(|g| g.into_iter().map(|v| v.max(MIN_GAIN)).collect()),
            coupling,
            full_wave: None,
        })
    }

    /// Number of azimuths.
    pub fn n_azimuth(&self) -> usize {
        self.azimuth.count as usize
    }

    /// Number of elevations.
    pub fn n_elevation(&self) -> usize {
        self.elevation.count as usize
    }

    /// D/λ.
    pub fn spacing_wavelengths(&self) -> f64 {
        self.spacing_m / self.wavelength_m
    }

    /// `(g₁, g₂)` at grid cell `(a, e)`.
    pub fn gains(&self, a: usize, e: usize) -> (f64, f64) {
        let i = a * self.n_elevation() + e;
        (self.gain[0][i], self.gain[1][i])
    }

    /// Largest voltage gain of tag `t` (0 or 1) over the grid: Eq. 5.21b's `max(g_T)`.
    pub fn max_gain(&self, t: usize) -> f64 {
        self.gain[t].iter().copied().fold(0.0, f64::max)
    }

    /// `cos α cos β` at grid cell `(a, e)`.
    pub fn cos_cos(&self, a: usize, e: usize) -> f64 {
        let al = self.azimuth.at(a as u32).to_radians();
        let be = self.elevation.at(e as u32).to_radians();
        al.cos() * be.cos()
    }

    /// Eq. 5.7 at grid cell `(a, e)`: `(Δh^dir, h₁^ref, h₂^ref)`.
    pub fn terms(&self, a: usize, e: usize) -> CellTerms {
        if let Some(fw) = &self.full_wave {
            let zero = Complex64::new(0.0, 0.0);
            return CellTerms {
                delta_h_dir: fw[a * self.n_elevation() + e],
                h1: zero,
                h2: zero,
                cos_cos: self.cos_cos(a, e),
            };
        }
        let (g1, g2) = self.gains(a, e);
        let s = self.spacing_wavelengths();
        let cc = self.cos_cos(a, e);
        let (h1, h2) = h_ref_pair_eq_5_7(&self.coupling, g1, g2, s, cc);
        CellTerms {
            delta_h_dir: delta_h_dir_eq_5_7(g1, g2, s, cc),
            h1,
            h2,
            cos_cos: cc,
        }
    }

    /// `(g₁, g₂)` at any (α, β) inside the grid, degrees, bilinear; `None` outside.
    pub fn gains_at(&self, azimuth_deg: f64, elevation_deg: f64) -> Option<(f64, f64)> {
        let (ia, fa) = locate(&self.azimuth, azimuth_deg)?;
        let (ie, fe) = locate(&self.elevation, elevation_deg)?;
        let a1 = (ia + 1).min(self.n_azimuth() - 1);
        let e1 = (ie + 1).min(self.n_elevation() - 1);
        let ne = self.n_elevation();
        let g = |t: usize| {
            let v = |a: usize, e: usize| self.gain[t][a * ne + e];
            (v(ia, ie) * (1.0 - fe) + v(ia, e1) * fe) * (1.0 - fa)
                + (v(a1, ie) * (1.0 - fe) + v(a1, e1) * fe) * fa
        };
        Some((g(0), g(1)))
    }

    /// Eq. 5.7 at any (α, β) inside the grid (gains bilinear, [`Self::gains_at`]).
    pub fn terms_at(&self, azimuth_deg: f64, elevation_deg: f64) -> Option<CellTerms> {
        let (g1, g2) = self.gains_at(azimuth_deg, elevation_deg)?;
        let s = self.spacing_wavelengths();
        let cc = azimuth_deg.to_radians().cos() * elevation_deg.to_radians().cos();
        let (h1, h2) = h_ref_pair_eq_5_7(&self.coupling, g1, g2, s, cc);
        Some(CellTerms {
            delta_h_dir: delta_h_dir_eq_5_7(g1, g2, s, cc),
            h1,
            h2,
            cos_cos: cc,
        })
    }

    /// [`Self::delta_h`] at any (α, β) inside the grid.
    pub fn delta_h_at(
        &self,
        azimuth_deg: f64,
        elevation_deg: f64,
        h_mul: Complex64,
    ) -> Option<Complex64> {
        let t = self.terms_at(azimuth_deg, elevation_deg)?;
        Some(t.delta_h_dir * delta_h_ref_eq_5_12(t.h1, t.h2, h_mul))
    }

    /// The modelled `Δh_{T1,T2} = Δh^dir · Δh^ref` (Eq. 5.6 at its zero, with Eq. 5.12's
    /// multipath term `h_mul`) at grid cell `(a, e)`.
    pub fn delta_h(&self, a: usize, e: usize, h_mul: Complex64) -> Complex64 {
        let t = self.terms(a, e);
        t.delta_h_dir * delta_h_ref_eq_5_12(t.h1, t.h2, h_mul)
    }

    /// The fingerprint the model predicts at grid cell `(a, e)` with multipath `ρ_m e^{Jφ_m}`.
    pub fn fingerprint(&self, a: usize, e: usize, h_mul: Complex64) -> Fingerprint {
        Fingerprint::from_delta_h(self.delta_h(a, e, h_mul))
    }
}

/// Index and fraction of `x` in `steps`; `None` outside.
fn locate(steps: &AngleSteps, x: f64) -> Option<(usize, f64)> {
    if steps.count == 1 {
        return ((x - steps.start_deg).abs() < 1e-9).then_some((0, 0.0));
    }
    let u = (x - steps.start_deg) / steps.step_deg;
    let n = f64::from(steps.count - 1);
    if !(-1e-9..=n + 1e-9).contains(&u) {
        return None;
    }
    let u = u.clamp(0.0, n);
    let i = (u.floor() as usize).min(steps.count as usize - 2);
    Some((i, u - i as f64))
}

/// Eq. 5.7's orientation terms at one cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellTerms {
    /// Δh^dir.
    pub delta_h_dir: Complex64,
    /// h_{T1}^{ref}.
    pub h1: Complex64,
    /// h_{T2}^{ref}.
    pub h2: Complex64,
    /// cos α cos β.
    pub cos_cos: f64,
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::antenna::geometry::THESIS_FREQUENCY_HZ;

    /// A synthetic pair: tag 1 stronger toward −x, tag 2 toward +x (mirror images), varying with
    /// elevation; the thesis' 46 × 23 grid.
    pub(crate) fn synthetic_model(strength: f64) -> PairModel {
        let az = AngleSteps {
            start_deg: 0.0,
            step_deg: 4.0,
            count: 46,
        };
        let el = AngleSteps {
            start_deg: 0.0,
            step_deg: 4.0,
            count: 23,
        };
        let mut g = [Vec::new(), Vec::new()];
        for a in 0..46 {
            for e in 0..23 {
                let al = az.at(a).to_radians();
                let be = el.at(e).to_radians();
                let base = 1.2 + 0.4 * be.sin() + 0.1 * (2.0 * al).sin();
                g[0].push(base * (1.0 - 0.25 * al.cos() * be.cos()) * (1.0 + 0.2 * be.sin()));
                g[1].push(base * (1.0 + 0.25 * al.cos() * be.cos()) * (1.0 - 0.1 * be.sin()));
            }
        }
        PairModel::from_gains(
            wavelength_m(THESIS_FREQUENCY_HZ),
            0.04,
            az,
            el,
            g,
            Coupling {
                scaled_modulation: strength,
                mutual_directivity: 1.1,
                tag_phase_shift_rad: PI,
            },
        )
        .unwrap()
    }

    fn close(a: Complex64, b: Complex64, tol: f64) -> bool {
        (a - b).norm() <= tol * (1.0 + b.norm())
    }

    #[test]
    fn wraps() {
        assert!((wrap_pi(-0.5) - (PI - 0.5)).abs() < 1e-12);
        assert!((wrap_pi(3.0 * PI + 0.25) - 0.25).abs() < 1e-12);
        assert!((wrap_pm_pi(PI + 0.1) - (-PI + 0.1)).abs() < 1e-12);
        assert!((wrap_pm_pi(-0.3) + 0.3).abs() < 1e-12);
    }

    fn link(d: f64, g: f64) -> TagLink {
        TagLink {
            tau_rho_l: 0.05,
            leakage_phase_rad: 0.3,
            modulation: 0.9,
            antenna_gain: 2.5,
            tag_gain: g,
            polarisation: 0.7,
            polarisation_phase_rad: 0.2,
            distance_m: d,
            tag_phase_shift_rad: PI,
        }
    }

    #[test]
    fn h_dir_by_hand() {
        // 0.05 · 0.9 · 2.5² · 1.5² · (0.7/2)² = 0.0775195..., phase 4π·2/λ + 0.4 + 0.3 + π.
        let lam = 0.3;
        let h = h_dir_eq_5_2(&link(2.0, 1.5), lam);
        let amp = 0.05 * 0.9 * 6.25 * 2.25 * 0.1225;
        assert!((h.norm() - amp).abs() < 1e-12);
        let ph = -(4.0 * PI * 2.0 / lam + 0.4 + 0.3 + PI);
        assert!(wrap_pm_pi(h.arg() - ph).abs() < 1e-9);
    }

    #[test]
    fn h_ref_by_hand() {
        // ρ₂ g₂ g₁₂g₂₁ d₁/(g₁(d₂+D)) = 0.8 · 1.2 · 1.1 · 2.00 / (1.5 · 2.01).
        let n = Neighbour {
            modulation: 0.8,
            tag_gain: 1.2,
            mutual_gain: 1.1,
            distance_m: 1.97,
            tag_phase_shift_rad: PI,
        };
        let lam = 0.32;
        let h = h_ref_eq_5_2(1.5, 2.0, &n, 0.04, lam);
        assert!((h.norm() - 0.8 * 1.2 * 1.1 * 2.0 / (1.5 * 2.01)).abs() < 1e-12);
        let ph = -(2.0 * PI / lam * (1.97 + 0.04 - 2.0) + PI);
        assert!(wrap_pm_pi(h.arg() - ph).abs() < 1e-9);
    }

    #[test]
    fn coupling_free_when_the_second_tag_is_removed() {
        // Eq. 5.3 with the neighbour gone (ρ₂ = 0, so h^ref = 0) and no reflector is Eq. 5.5.
        let lam = wavelength_m(THESIS_FREQUENCY_HZ);
        let l = link(1.7, 1.3);
        let gone = Neighbour {
            modulation: 0.0,
            tag_gain: 1.2,
            mutual_gain: 1.1,
            distance_m: 1.68,
            tag_phase_shift_rad: PI,
        };
        let h_ref = h_ref_eq_5_2(l.tag_gain, l.distance_m, &gone, 0.04, lam);
        let h_mul = h_mul_eq_5_2(&[], l.tag_gain, l.distance_m, lam);
        let coupled = reading_eq_5_1(30.0, h_dir_eq_5_2(&l, lam), h_ref, h_mul);
        let free = reading_eq_5_5(30.0, &l, lam);
        assert!((coupled.rssi_dbm - free.rssi_dbm).abs() < 1e-9);
        assert!(wrap_pm_pi(2.0 * (coupled.phase_rad - free.phase_rad)).abs() < 1e-9);
        // Pair level: no coupling (ε²ρ = 0) leaves Δh = (g₁/g₂)² e^{−J4πD cos α cos β/λ} at
        // every multipath term: the common h^mul cancels in Eq. 5.12.
        let m = synthetic_model(0.0);
        for (a, e) in [(0, 0), (10, 5), (30, 20), (45, 22)] {
            let (g1, g2) = m.gains(a, e);
            let want = (g1 / g2).powi(2)
                * (-J * 4.0 * PI * m.spacing_wavelengths() * m.cos_cos(a, e)).exp();
            for hm in [Complex64::new(0.0, 0.0), Complex64::from_polar(0.6, 1.0)] {
                assert!(close(m.delta_h(a, e, hm), want, 1e-12));
            }
        }
    }

    #[test]
    fn pair_model_is_the_ratio_of_the_two_tags_readings_far_away() {
        // Eq. 5.7 is Eq. 5.3 of T₁ over Eq. 5.3 of T₂ with D ≪ d: compute both tags' readings
        // from Eq. 5.2 at d = 30 m and compare the ratio with PairModel::delta_h.
        let m = synthetic_model(1.027);
        let lam = m.wavelength_m;
        let dd = m.spacing_m;
        let d0 = 30.0;
        for (a, e) in [(3, 2), (20, 10), (40, 15), (11, 21)] {
            let (g1, g2) = m.gains(a, e);
            let cc = m.cos_cos(a, e);
            let (d1, d2) = (d0 + dd * cc / 2.0, d0 - dd * cc / 2.0);
            let rho = 0.9;
            let mut l1 = link(d1, g1);
            let mut l2 = link(d2, g2);
            l1.modulation = rho;
            l2.modulation = rho;
            let mutual = m.coupling.strength() / rho;
            let n_of = |g: f64, d: f64| Neighbour {
                modulation: rho,
                tag_gain: g,
                mutual_gain: mutual,
                distance_m: d,
                tag_phase_shift_rad: PI,
            };
            let hm = Complex64::from_polar(0.3, -0.7);
            let h1 =
                h_dir_eq_5_2(&l1, lam) * (1.0 + h_ref_eq_5_2(g1, d1, &n_of(g2, d2), dd, lam) + hm);
            let h2 =
                h_dir_eq_5_2(&l2, lam) * (1.0 + h_ref_eq_5_2(g2, d2, &n_of(g1, d1), dd, lam) + hm);
            assert!(close(h1 / h2, m.delta_h(a, e, hm), 5e-3), "{a} {e}");
        }
    }

    #[test]
    fn delta_h_dir_by_hand() {
        // g₁/g₂ = 2, D/λ = 0.125, cc = 0.5: 4 e^{−Jπ/4}.
        let h = delta_h_dir_eq_5_7(2.0, 1.0, 0.125, 0.5);
        assert!(close(h, Complex64::from_polar(4.0, -PI / 4.0), 1e-12));
    }

    #[test]
    fn fingerprint_delta_h_round_trips() {
        let dh = Complex64::from_polar(1.3, 2.5);
        let f = Fingerprint::from_delta_h(dh);
        // 2.5 rad ≥ π/2... P'₁ = 2.5 mod π = 2.5, Δk = 0 gives it back.
        assert!(close(f.delta_h(0), dh, 1e-12));
        let f = Fingerprint::from_delta_h(Complex64::from_polar(0.7, -1.0));
        assert!(close(
            f.delta_h(-1),
            Complex64::from_polar(0.7, -1.0),
            1e-12
        ));
    }

    /// Ours: with the tags far apart (1.5 m, NEC2), the full-wave `Δh` is Eq. 5.7's
    /// `Δh^dir = (g₁/g₂)² e^{−J 4π D cos α cos β / λ}`: the same convention and the same path
    /// difference, the coupling gone.
    #[test]
    fn full_wave_delta_h_far_apart_is_eq_5_7s_delta_h_dir() {
        use crate::antenna::deck::AngleSteps;
        use crate::antenna::geometry::{MeanderDipole, TagModel, TagPair};
        use crate::antenna::pattern::{compute, Geometry, PatternGrid, PatternSpec};
        let nec = crate::antenna::run::Nec2c::default();
        if let Err(e) = nec.version() {
            eprintln!("skipped: {e}");
            return;
        }
        let spacing = 1.5;
        let spec = PatternSpec {
            geometry: Geometry::Pair {
                pair: TagPair {
                    tag: TagModel::MeanderDipole(MeanderDipole::e51_like()),
                    spacing_m: spacing,
                },
            },
            frequency_hz: THESIS_FREQUENCY_HZ,
            grid: PatternGrid {
                azimuth: AngleSteps {
                    start_deg: 0.0,
                    step_deg: 30.0,
                    count: 7,
                },
                elevation: AngleSteps {
                    start_deg: 0.0,
                    step_deg: 30.0,
                    count: 3,
                },
            },
        };
        let set = compute(&spec, &nec).unwrap();
        let m = PairModel::full_wave_from_pattern_set(&set).unwrap();
        let thesis = PairModel::from_pattern_set(&set, 1.027, PI).unwrap();
        assert!(m.is_full_wave() && !thesis.is_full_wave());
        let mut worst: (f64, f64) = (0.0, 0.0);
        for a in 0..7 {
            for e in 0..3 {
                if a == 3 && e == 0 {
                    continue; // α = 90°, β = 0°: along the dipoles, a null
                }
                let (g1, g2) = thesis.gains(a, e);
                let eq57 =
                    delta_h_dir_eq_5_7(g1, g2, thesis.spacing_wavelengths(), thesis.cos_cos(a, e));
                let fw = m.terms(a, e).delta_h_dir;
                let r = fw / eq57;
                worst.0 = worst.0.max((r.norm() - 1.0).abs());
                worst.1 = worst.1.max(r.arg().abs());
            }
        }
        assert!(worst.0 < 0.1 && worst.1 < 0.15, "{worst:?}");
    }
}
