//! The per-orientation multipath term of Eq. 5.13 in closed form, its grid search for
//! comparison, and the CNN's feature image of Eq. 5.14 (thesis Sec. 5.3.2).
//!
//! At one direction (α, β), Eq. 5.6 with Eq. 5.12's shared multipath term `m = ρ_m e^{Jφ_m}` is
//! `|g(m)|` with `g(m) = A(1 + h₁ + m) / (M(1 + h₂ + m)) − 1 = (u + v m)/(r + s m)`, a Möbius map
//! of `m` (`A = Δh^dir`, `M` the measured `Δh_{T1,T2}`, `u = A(1+h₁) − M(1+h₂)`, `v = A − M`,
//! `r = M(1+h₂)`, `s = M`). Its minimum over the closed unit disk `ρ_m ∈ [0, 1]`:
//!
//! - `m = 0` when the map is constant (`u s = v r`, i.e. `h₁ = h₂`: every `m` is as good);
//! - the root `m₀ = −u/v` when `|m₀| ≤ 1` (ℙ = 0 there: the multipath that explains the
//!   measurement exactly);
//! - otherwise on the circle `|m| = 1` (with no zero inside, `1/g` is analytic on the disk and
//!   `|1/g|` peaks on its boundary). A Möbius map sends the unit circle to a circle whose centre
//!   is the image of the point symmetric to the pole `p = −r/s`, `c = g(1/p̄)` (symmetric points
//!   go to symmetric points, and the pole goes to ∞, symmetric to the centre), of radius
//!   `R = |g(1) − c|`. The nearest point of that circle to 0 is `w* = c (1 − R/|c|)`, and
//!   `m* = g⁻¹(w*) = (r w* − u)/(v − s w*)`.
//!
//! The thesis searched a 0.05 × 20° grid of `(ρ_m, φ_m)` instead (Sec. 5.3.2); the test shows
//! the closed form is the grid's answer in the limit, never worse than any grid point.

use num_complex::Complex64;

use super::model::{CellTerms, Fingerprint, PairModel};
use super::spectrum::measured_delta_h;
use std::f64::consts::PI;

/// The multipath term that best explains a measurement at one direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MultipathTerm {
    /// ρ_m*, in `[0, 1]`.
    pub rho: f64,
    /// φ_m*, rad, in `(−π, π]`.
    pub phi_rad: f64,
    /// ℙ at the optimum.
    pub value: f64,
}

/// The Möbius map `g(m) = (u + v m)/(r + s m)` of one cell.
#[derive(Debug, Clone, Copy)]
struct Mobius {
    u: Complex64,
    v: Complex64,
    r: Complex64,
    s: Complex64,
}

impl Mobius {
    fn at(&self, m: Complex64) -> Complex64 {
        (self.u + self.v * m) / (self.r + self.s * m)
    }

    fn inverse(&self, w: Complex64) -> Complex64 {
        (self.r * w - self.u) / (self.v - self.s * w)
    }
}

fn cell_map(t: &CellTerms, measured: Complex64) -> Mobius {
    let a = t.delta_h_dir;
    Mobius {
        u: a * (1.0 + t.h1) - measured * (1.0 + t.h2),
        v: a - measured,
        r: measured * (1.0 + t.h2),
        s: measured,
    }
}

/// Eq. 5.6 with Eq. 5.12 at one cell for a candidate multipath term.
pub fn spectrum_with_multipath(t: &CellTerms, measured: Complex64, h_mul: Complex64) -> f64 {
    (t.delta_h_dir * (1.0 + t.h1 + h_mul) / ((1.0 + t.h2 + h_mul) * measured) - 1.0).norm()
}

fn term(m: Complex64, value: f64) -> MultipathTerm {
    let rho = m.norm().min(1.0);
    MultipathTerm {
        rho,
        phi_rad: if rho == 0.0 { 0.0 } else { m.arg() },
        value,
    }
}

/// Eq. 5.13 in closed form (module documentation) at one cell, for a measured `Δh_{T1,T2}`.
pub fn multipath_closed_form_eq_5_13(t: &CellTerms, measured: Complex64) -> MultipathTerm {
    let g = cell_map(t, measured);
    let scale = g.u.norm() + g.v.norm() + g.r.norm() + g.s.norm();
    let eps = 1e-14 * scale.max(f64::MIN_POSITIVE);
    // A constant map (`u s − v r = A M (h₁ − h₂) = 0`: no coupling difference at this cell, so
    // the shared term cancels in Eq. 5.12): every m gives the same ℙ; no multipath is needed.
    let det = g.u * g.s - g.v * g.r;
    if det.norm() <= 1e-12 * (g.u.norm() * g.s.norm() + g.v.norm() * g.r.norm()) {
        let zero = Complex64::new(0.0, 0.0);
        return term(zero, spectrum_with_multipath(t, measured, zero));
    }
    // Interior root.
    if g.v.norm() > eps {
        let m0 = -g.u / g.v;
        if m0.norm() <= 1.0 && (g.r + g.s * m0).norm() > eps {
            return term(m0, spectrum_with_multipath(t, measured, m0));
        }
    }
    let p = -g.r / g.s;
    let pole_on_circle = ((p.norm() - 1.0).abs() < 1e-9) || !p.is_finite();
    if g.v.norm() <= eps || pole_on_circle {
        return boundary_search(t, measured);
    }
    let c = if p.norm() < 1e-300 {
        g.v / g.s
    } else {
        g.at(1.0 / p.conj())
    };
    let radius = (g.at(Complex64::new(1.0, 0.0)) - c).norm();
    let w = if c.norm() < eps {
        g.at(Complex64::new(1.0, 0.0))
    } else {
        c * (1.0 - radius / c.norm())
    };
    let m = g.inverse(w);
    if !m.is_finite() {
        return boundary_search(t, measured);
    }
    let m = m / m.norm();
    term(m, spectrum_with_multipath(t, measured, m))
}

/// The degenerate cases (a line image, a constant map): a fine search of the circle `|m| = 1`
/// refined by golden section.
fn boundary_search(t: &CellTerms, measured: Complex64) -> MultipathTerm {
    let f = |th: f64| spectrum_with_multipath(t, measured, Complex64::from_polar(1.0, th));
    let n = 720;
    let step = 2.0 * PI / f64::from(n);
    let (mut best, mut bv) = (0.0, f64::INFINITY);
    for i in 0..n {
        let th = -PI + step * f64::from(i);
        let v = f(th);
        if v < bv {
            (best, bv) = (th, v);
        }
    }
    let (mut lo, mut hi) = (best - step, best + step);
    let gr = (5f64.sqrt() - 1.0) / 2.0;
    for _ in 0..60 {
        let x1 = hi - gr * (hi - lo);
        let x2 = lo + gr * (hi - lo);
        if f(x1) < f(x2) {
            hi = x2;
        } else {
            lo = x1;
        }
    }
    let th = 0.5 * (lo + hi);
    let m = Complex64::from_polar(1.0, th);
    let v = f(th);
    if v <= bv {
        term(m, v)
    } else {
        term(Complex64::from_polar(1.0, best), bv)
    }
}

/// The thesis' grid: ρ_m = 0, 0.05, …, 1 (21 values) × φ_m = −180°, −160°, …, 180° (19).
pub fn thesis_multipath_grid() -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(21 * 19);
    for i in 0..21 {
        for j in 0..19 {
            out.push((
                0.05 * f64::from(i),
                (-180.0 + 20.0 * f64::from(j)).to_radians(),
            ));
        }
    }
    out
}

/// Eq. 5.13 by search over `grid` (`(ρ_m, φ_m rad)` pairs): the thesis' method.
pub fn multipath_grid_search_eq_5_13(
    t: &CellTerms,
    measured: Complex64,
    grid: &[(f64, f64)],
) -> MultipathTerm {
    let mut best = MultipathTerm {
        rho: 0.0,
        phi_rad: 0.0,
        value: f64::INFINITY,
    };
    for &(rho, phi) in grid {
        let v = spectrum_with_multipath(t, measured, Complex64::from_polar(rho, phi));
        if v < best.value {
            best = MultipathTerm {
                rho,
                phi_rad: phi,
                value: v,
            };
        }
    }
    best
}

/// Feature image width (azimuths) of the thesis' grid.
pub const IMAGE_AZIMUTHS: usize = 46;
/// Feature image height (elevations).
pub const IMAGE_ELEVATIONS: usize = 23;
/// Channels: cos φ_m*, sin φ_m*, ρ_m*.
pub const IMAGE_CHANNELS: usize = 3;

/// The CNN's input (Eq. 5.14), channel-major `[c][a][e]`, each value `norm(·)/255` in
/// `[0, 1]`: channel 0 `(cos φ_m* + 1)/2`, channel 1 `(sin φ_m* + 1)/2`, channel 2 `ρ_m*`.
/// (The thesis' `norm` maps to 0–255; a fixed map of each quantity's range is assumed, so that
/// one image does not rescale another.)
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureImage {
    /// Azimuths.
    pub n_azimuth: usize,
    /// Elevations.
    pub n_elevation: usize,
    /// `[c][a][e]`, length `3 · n_azimuth · n_elevation`.
    pub data: Vec<f32>,
}

impl FeatureImage {
    /// The value at channel `c`, cell `(a, e)`.
    pub fn at(&self, c: usize, a: usize, e: usize) -> f32 {
        self.data[(c * self.n_azimuth + a) * self.n_elevation + e]
    }
}

/// Why no feature image was made.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FeatureError {
    /// A reading is NaN or infinite.
    #[error("the fingerprint has a non-finite value")]
    NonFinite,
    /// No cell gave a finite multipath term.
    #[error("no cell of the feature image is valid")]
    NoValidCell,
}

/// Eq. 5.13 (closed form) at every cell and Eq. 5.14's image of the result. A cell whose
/// term is not finite is set to ρ = 1, φ = 0 (the least informative value); if none is finite
/// the sample is refused.
pub fn feature_image_eq_5_14(
    model: &PairModel,
    fp: &Fingerprint,
) -> Result<FeatureImage, FeatureError> {
    if !fp.is_finite() {
        return Err(FeatureError::NonFinite);
    }
    let (na, ne) = (model.n_azimuth(), model.n_elevation());
    let n = na * ne;
    let mut data = vec![0f32; 3 * n];
    let mut valid = 0usize;
    for a in 0..na {
        for e in 0..ne {
            let t = model.terms(a, e);
            let m = measured_delta_h(fp, &t);
            let mt = multipath_closed_form_eq_5_13(&t, m);
            let (rho, phi) = if mt.rho.is_finite() && mt.phi_rad.is_finite() {
                valid += 1;
                (mt.rho, mt.phi_rad)
            } else {
                (1.0, 0.0)
            };
            let i = a * ne + e;
            data[i] = ((phi.cos() + 1.0) / 2.0) as f32;
            data[n + i] = ((phi.sin() + 1.0) / 2.0) as f32;
            data[2 * n + i] = rho as f32;
        }
    }
    if valid == 0 {
        return Err(FeatureError::NoValidCell);
    }
    Ok(FeatureImage {
        n_azimuth: na,
        n_elevation: ne,
        data,
    })
}

#[cfg(test)]
mod tests {
    use super::super::model::tests::synthetic_model;
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn fine_grid() -> Vec<(f64, f64)> {
        let mut g = Vec::new();
        for i in 0..=400 {
            for j in 0..1440 {
                g.push((f64::from(i) / 400.0, -PI + 2.0 * PI * f64::from(j) / 1440.0));
            }
        }
        g
    }

    #[test]
    fn closed_form_equals_the_grid_search() {
        // Random measurements at random cells: the closed form is never worse than any point
        // of the thesis' grid, and agrees with a fine grid (0.0025 × 0.25°) in value (to the
        // grid's resolution) and place.
        let m = synthetic_model(1.027);
        let coarse = thesis_multipath_grid();
        let fine = fine_grid();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (mut interior, mut boundary) = (0, 0);
        for _ in 0..40 {
            let (a, e) = (rng.gen_range(0..46), rng.gen_range(0..23));
            let t = m.terms(a, e);
            let meas = Complex64::from_polar(rng.gen_range(0.3..3.0), rng.gen_range(-PI..PI));
            let cf = multipath_closed_form_eq_5_13(&t, meas);
            let gc = multipath_grid_search_eq_5_13(&t, meas, &coarse);
            let gf = multipath_grid_search_eq_5_13(&t, meas, &fine);
            assert!(cf.value <= gc.value + 1e-12);
            assert!(cf.value <= gf.value + 1e-12);
            // The fine grid's best is within its spacing of the optimum: no worse than ℙ's
            // local slope L times the half-diagonal h of a grid cell at ρ* (0.0025 × 0.25°).
            let m_star = Complex64::from_polar(cf.rho, cf.phi_rad);
            let delta = 1e-4;
            let slope = (0..16)
                .map(|k| {
                    let dm = Complex64::from_polar(delta, PI * f64::from(k) / 8.0);
                    (spectrum_with_multipath(&t, meas, m_star + dm) - cf.value).abs() / delta
                })
                .fold(0.0, f64::max);
            let h = (0.00125f64.powi(2) + (cf.rho * PI / 1440.0).powi(2)).sqrt();
            assert!(
                gf.value - cf.value <= 1.5 * slope * h + 1e-9,
                "{cf:?} {gf:?}, slope {slope}"
            );
            let d = (Complex64::from_polar(cf.rho, cf.phi_rad)
                - Complex64::from_polar(gf.rho, gf.phi_rad))
            .norm();
            assert!(d < 0.01, "closed form {cf:?}, fine grid {gf:?}");
            if cf.value < 1e-9 {
                interior += 1;
            } else {
                boundary += 1;
            }
        }
        assert!(interior > 3 && boundary > 3, "{interior} {boundary}");
    }

    #[test]
    fn closed_form_finds_the_true_multipath_at_the_true_orientation() {
        let m = synthetic_model(1.027);
        for (a, e, rho, phi) in [(10, 5, 0.4, 1.0), (30, 12, 0.8, -2.0), (44, 20, 0.15, 3.0)] {
            let hm = Complex64::from_polar(rho, phi);
            let dh = m.delta_h(a, e, hm);
            let t = m.terms(a, e);
            let cf = multipath_closed_form_eq_5_13(&t, dh);
            assert!(cf.value < 1e-9);
            assert!((Complex64::from_polar(cf.rho, cf.phi_rad) - hm).norm() < 1e-9);
        }
    }

    #[test]
    fn feature_image_by_hand() {
        // No coupling and a measurement equal to Δh^dir at a cell: m* = 0 there, so the cell is
        // (cos 0 + 1)/2 = 1, (sin 0 + 1)/2 = 0.5, ρ = 0.
        let m = synthetic_model(0.0);
        let (a, e) = (12, 6);
        let fp = m.fingerprint(a, e, Complex64::new(0.0, 0.0));
        let img = feature_image_eq_5_14(&m, &fp).unwrap();
        assert_eq!(img.data.len(), 3 * 46 * 23);
        assert!((img.at(0, a, e) - 1.0).abs() < 1e-6);
        assert!((img.at(1, a, e) - 0.5).abs() < 1e-6);
        assert!(img.at(2, a, e).abs() < 1e-6);
        assert!(img.data.iter().all(|v| (0.0..=1.0).contains(v)));
        let mut bad = fp;
        bad.tag1.rssi_dbm = f64::NAN;
        assert_eq!(
            feature_image_eq_5_14(&m, &bad),
            Err(FeatureError::NonFinite)
        );
    }
}
