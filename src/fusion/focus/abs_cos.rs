//! The `|cos(·)|` objective that RF-Focus maximises wherever the π-periodic cleaned phase meets
//! an unknown offset: `max_φ Σᵢ |cos(xᵢ − φ)|`. Eq. 3.34 (the hardware offset φ_h*(f), over
//! all tags and reflector positions) is exactly this; Eq. 3.38 is its two-term case, which
//! has a closed form (see `score.rs`).
//!
//! Exact, not a grid: between two "kinks" (where some `xᵢ − φ = π/2 mod π`) every term keeps
//! its sign, so the sum is `A cos φ + B sin φ`, whose maximum on the interval is either its
//! stationary point `atan2(B, A)` or an end. Sorting the kinks and flipping one sign per kink
//! visits every interval: O(n log n). The value at the returned φ is recomputed from scratch,
//! so rounding in the running sums cannot leak into it.

use std::f64::consts::{FRAC_PI_2, PI};

use super::phase::wrap_pi;

/// The maximiser of `f(φ) = Σᵢ |cos(xᵢ − φ)|` over `φ ∈ [0, π)` (f is π-periodic).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AbsCosMax {
    /// The maximising φ, in `[0, π)`.
    pub phi: f64,
    /// `f(phi)`, in `[0, n]`.
    pub value: f64,
}

/// `argmax_φ Σᵢ |cos(xᵢ − φ)|`, exactly (module doc). `None` when `x` is empty or holds a
/// non-finite value. Ties go to the smallest φ found first.
pub fn maximise_abs_cos_sum(x: &[f64]) -> Option<AbsCosMax> {
    if x.is_empty() || x.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let xs: Vec<f64> = x.iter().map(|&v| wrap_pi(v)).collect();
    // For φ, xᵢ in [0, π): cos(xᵢ − φ) > 0 ⇔ |xᵢ − φ| < π/2. So just after φ = 0 term i is
    // positive iff xᵢ ≤ π/2, and it changes sign once in (0, π], at its kink
    // xᵢ + π/2 (xᵢ ≤ π/2) or xᵢ − π/2 (xᵢ > π/2).
    let mut kinks: Vec<(f64, usize)> = xs
        .iter()
        .enumerate()
        .map(|(i, &v)| {
            (
                if v <= FRAC_PI_2 {
                    v + FRAC_PI_2
                } else {
                    v - FRAC_PI_2
                },
                i,
            )
        })
        .collect();
    kinks.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut sign: Vec<f64> = xs
        .iter()
        .map(|&v| if v <= FRAC_PI_2 { 1.0 } else { -1.0 })
        .collect();
    let (mut a, mut b) = xs.iter().zip(&sign).fold((0.0, 0.0), |(a, b), (&v, &s)| {
        (a + s * v.cos(), b + s * v.sin())
    });

    let eval = |phi: f64| -> f64 { xs.iter().map(|&v| (v - phi).cos().abs()).sum() };
    let mut best = AbsCosMax {
        phi: 0.0,
        value: eval(0.0),
    };
    let consider = |phi: f64, best: &mut AbsCosMax| {
        let phi = wrap_pi(phi);
        let value = eval(phi);
        if value > best.value {
            *best = AbsCosMax { phi, value };
        }
    };

    let mut lo = 0.0;
    for idx in 0..=kinks.len() {
        let hi = kinks.get(idx).map_or(PI, |k| k.0);
        // Stationary point of A cos φ + B sin φ (its maximum), if inside [lo, hi].
        if a != 0.0 || b != 0.0 {
            let theta = b.atan2(a);
            for cand in [theta, theta + 2.0 * PI, theta - 2.0 * PI] {
                if cand >= lo && cand <= hi {
                    consider(cand, &mut best);
                }
            }
        }
        consider(hi, &mut best);
        // Cross the kink: its term changes sign.
        if let Some(&(_, i)) = kinks.get(idx) {
            if let (Some(s), Some(&v)) = (sign.get_mut(i), xs.get(i)) {
                a -= 2.0 * *s * v.cos();
                b -= 2.0 * *s * v.sin();
                *s = -*s;
            }
        }
        lo = hi;
    }
    Some(best)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn grid_max(x: &[f64], steps: usize) -> (f64, f64) {
        (0..steps)
            .map(|k| {
                let phi = PI * k as f64 / steps as f64;
                (phi, x.iter().map(|&v| (v - phi).cos().abs()).sum::<f64>())
            })
            .fold((0.0, f64::MIN), |acc, p| if p.1 > acc.1 { p } else { acc })
    }

    #[test]
    fn one_term_is_maximised_at_itself() {
        let m = maximise_abs_cos_sum(&[1.2]).unwrap();
        assert!((m.phi - 1.2).abs() < 1e-12);
        assert!((m.value - 1.0).abs() < 1e-12);
        // And a term above π lands mod π.
        let m = maximise_abs_cos_sum(&[1.2 + PI]).unwrap();
        assert!((m.phi - 1.2).abs() < 1e-12);
    }

    #[test]
    fn two_orthogonal_terms_by_hand() {
        // x = {0, π/2}: |cos φ| + |sin φ| peaks at φ = π/4 with √2.
        let m = maximise_abs_cos_sum(&[0.0, FRAC_PI_2]).unwrap();
        assert!((m.value - 2f64.sqrt()).abs() < 1e-12);
        assert!((m.phi - PI / 4.0).abs() < 1e-9 || (m.phi - 3.0 * PI / 4.0).abs() < 1e-9);
    }

    #[test]
    fn clustered_terms_across_the_wrap() {
        // 0.02 and π − 0.02 are 0.04 apart mod π; the optimum sits on the wrap, at 0 (≡ π).
        let m = maximise_abs_cos_sum(&[0.02, PI - 0.02]).unwrap();
        assert!(m.phi.min(PI - m.phi) < 1e-9, "{}", m.phi);
        assert!((m.value - 2.0 * 0.02f64.cos()).abs() < 1e-12);
    }

    #[test]
    fn empty_and_non_finite_are_none() {
        assert!(maximise_abs_cos_sum(&[]).is_none());
        assert!(maximise_abs_cos_sum(&[0.1, f64::NAN]).is_none());
        assert!(maximise_abs_cos_sum(&[f64::INFINITY]).is_none());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]
        #[test]
        fn matches_a_fine_grid(x in proptest::collection::vec(-10.0f64..10.0, 1..12)) {
            let m = maximise_abs_cos_sum(&x).unwrap();
            let (_, g) = grid_max(&x, 5_000);
            // The exact optimum is never below the grid's and at most the grid's resolution above.
            prop_assert!(m.value >= g - 1e-9, "exact {} < grid {}", m.value, g);
            prop_assert!(m.value <= g + x.len() as f64 * (PI / 5_000.0), "exact {} ≫ grid {}", m.value, g);
            prop_assert!((0.0..PI).contains(&m.phi));
        }
    }
}
