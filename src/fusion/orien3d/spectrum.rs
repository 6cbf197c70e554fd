//! The orientation spectrum, RF-Orien3D's low-multipath estimator (thesis Sec. 5.3.1,
//! Eq. 5.6, 5.9–5.11): at every grid direction, how far the measured ratio of the two tags'
//! channels is from the one the coupling model predicts there.

use num_complex::Complex64;

use super::model::{CellTerms, Fingerprint, PairModel};
use std::f64::consts::PI;

/// Eq. 5.10: the integer `Δk = k_{T1} − k_{T2}` from `ΔΛ = 𝓟'₂ − 𝓟'₁ + ∠Δh^ref` and the sign
/// of `cos α cos β`, valid while `|D cos α cos β| < λ/4`. The table is
/// `Δk = ⌊ΔΛ/π⌋` when `cos α cos β > 0` and `⌊ΔΛ/π⌋ + 1` when it is `< 0`, so that
/// `ΔΛ − πΔk` (Eq. 5.9, `= 4πD cos α cos β/λ`) has the sign of `cos α cos β`. At
/// `cos α cos β = 0` the `> 0` row is used.
pub fn delta_k_eq_5_10(delta_lambda: f64, cos_cos: f64) -> i32 {
    let f = (delta_lambda / PI).floor() as i32;
    if cos_cos < 0.0 {
        f + 1
    } else {
        f
    }
}

/// `ΔΛ(α, β)` of Eq. 5.9 for a fingerprint and a cell's `Δh^ref`.
pub fn delta_lambda_eq_5_9(fp: &Fingerprint, delta_h_ref: Complex64) -> f64 {
    fp.tag2.phase_rad - fp.tag1.phase_rad + delta_h_ref.arg()
}

/// The measured `Δh_{T1,T2}` at one cell, its `Δk` from Eq. 5.10 with the cell's coupling-only
/// `Δh^ref` (Eq. 5.7).
pub fn measured_delta_h(fp: &Fingerprint, t: &CellTerms) -> Complex64 {
    let dref = (1.0 + t.h1) / (1.0 + t.h2);
    let dk = delta_k_eq_5_10(delta_lambda_eq_5_9(fp, dref), t.cos_cos);
    fp.delta_h(dk)
}

/// Eq. 5.6: `ℙ(α, β) = |Δh^dir Δh^ref / Δh_{T1,T2} − 1|` at every cell, `[a · n_e + e]`.
pub fn orientation_spectrum_eq_5_6(model: &PairModel, fp: &Fingerprint) -> Vec<f64> {
    let (na, ne) = (model.n_azimuth(), model.n_elevation());
    let mut out = Vec::with_capacity(na * ne);
    for a in 0..na {
        for e in 0..ne {
            let t = model.terms(a, e);
            if model.is_full_wave() {
                // Ours: Δh from the full-wave patterns has no Eq. 5.10 rule for the reader's
                // π ambiguity; the nearer of the two readings is taken.
                let p = [0, 1]
                    .map(|k| (t.delta_h_dir / fp.delta_h(k) - 1.0).norm())
                    .into_iter()
                    .fold(f64::INFINITY, f64::min);
                out.push(p);
                continue;
            }
            let dref = (1.0 + t.h1) / (1.0 + t.h2);
            let m = measured_delta_h(fp, &t);
            out.push((t.delta_h_dir * dref / m - 1.0).norm());
        }
    }
    out
}

/// An orientation estimate on the grid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpectrumPeak {
    /// α*, degrees.
    pub azimuth_deg: f64,
    /// β*, degrees.
    pub elevation_deg: f64,
    /// Grid indices.
    pub cell: (usize, usize),
    /// ℙ(α*, β*).
    pub value: f64,
}

/// Eq. 5.11: `(α*, β*) = argmin ℙ(α, β)`; `None` when no cell is finite.
pub fn estimate_eq_5_11(model: &PairModel, fp: &Fingerprint) -> Option<SpectrumPeak> {
    let spec = orientation_spectrum_eq_5_6(model, fp);
    let ne = model.n_elevation();
    let (i, v) = spec
        .iter()
        .copied()
        .enumerate()
        .filter(|(_, v)| v.is_finite())
        .min_by(|x, y| x.1.total_cmp(&y.1))?;
    let (a, e) = (i / ne, i % ne);
    Some(SpectrumPeak {
        azimuth_deg: model.azimuth.at(a as u32),
        elevation_deg: model.elevation.at(e as u32),
        cell: (a, e),
        value: v,
    })
}

#[cfg(test)]
mod tests {
    use super::super::model::tests::synthetic_model;
    use super::*;

    #[test]
    fn delta_k_matches_the_table_of_eq_5_10() {
        // Every row of the thesis' table, at a point inside its interval.
        let rows: [(f64, f64, i32); 8] = [
            (-1.5 * PI, 1.0, -2),
            (-1.5 * PI, -1.0, -1),
            (-0.5 * PI, 1.0, -1),
            (-0.5 * PI, -1.0, 0),
            (0.5 * PI, 1.0, 0),
            (0.5 * PI, -1.0, 1),
            (1.5 * PI, 1.0, 1),
            (1.5 * PI, -1.0, 2),
        ];
        for (dl, cc, want) in rows {
            assert_eq!(delta_k_eq_5_10(dl, cc), want, "ΔΛ = {dl}, cc = {cc}");
        }
    }

    #[test]
    fn delta_k_recovers_the_phase_difference_of_eq_5_9() {
        // Model fingerprints without multipath: ΔΛ − πΔk = 4πD cos α cos β / λ exactly.
        let m = synthetic_model(1.027);
        for a in (0..46).step_by(3) {
            for e in (0..23).step_by(4) {
                let fp = m.fingerprint(a, e, Complex64::new(0.0, 0.0));
                let t = m.terms(a, e);
                let dref = (1.0 + t.h1) / (1.0 + t.h2);
                let dl = delta_lambda_eq_5_9(&fp, dref);
                let dk = delta_k_eq_5_10(dl, t.cos_cos);
                let want = 4.0 * PI * m.spacing_wavelengths() * t.cos_cos;
                assert!((dl - PI * f64::from(dk) - want).abs() < 1e-9, "{a} {e}");
            }
        }
    }

    #[test]
    fn spectrum_finds_the_true_orientation_on_noiseless_fingerprints() {
        let m = synthetic_model(1.027);
        let mut n = 0;
        for a in (1..46).step_by(4) {
            for e in (1..23).step_by(3) {
                let fp = m.fingerprint(a, e, Complex64::new(0.0, 0.0));
                let p = estimate_eq_5_11(&m, &fp).unwrap();
                assert_eq!(p.cell, (a, e), "truth ({a}, {e}), value {}", p.value);
                assert!(p.value < 1e-9);
                n += 1;
            }
        }
        assert!(n >= 80);
    }

    #[test]
    fn spectrum_by_hand_at_one_cell() {
        // With no coupling, ℙ = |(g₁/g₂)² e^{−J4πDcc/λ} / Δh − 1|.
        let m = synthetic_model(0.0);
        let fp = Fingerprint::from_delta_h(Complex64::from_polar(1.1, 0.4));
        let s = orientation_spectrum_eq_5_6(&m, &fp);
        let (a, e) = (7, 9);
        let t = m.terms(a, e);
        let dk = delta_k_eq_5_10(fp.tag2.phase_rad - fp.tag1.phase_rad, t.cos_cos);
        let want = (t.delta_h_dir / fp.delta_h(dk) - 1.0).norm();
        assert!((s[a * 23 + e] - want).abs() < 1e-12);
    }
}
