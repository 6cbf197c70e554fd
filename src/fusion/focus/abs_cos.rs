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
///
/// Candidates are compared by the interval's closed form `A cos φ + B sin φ` (exact on the
/// interval, kinks included: the term changing sign there is 0), so the sweep is O(n) after
/// the sort; only the winner's value is summed term by term.
pub fn maximise_abs_cos_sum(x: &[f64]) -> Option<AbsCosMax> {
    if x.is_empty() || x.iter().any(|v| !v.is_finite()) {
        return None;
    }
    // For φ, xᵢ in [0, π): cos(xᵢ − φ) > 0 ⇔ |xᵢ − φ| < π/2. So just after φ = 0 term i is
    // positive iff xᵢ ≤ π/2, and it changes sign once in (0, π], at its kink
    // xᵢ + π/2 (xᵢ ≤ π/2) or xᵢ − π/2 (xᵢ > π/2). Per term: (kink, cos xᵢ, sin xᵢ), and its
    // sign just after φ = 0 is that of cos xᵢ's contribution, +1 below π/2.
    let mut kinks: Vec<(f64, f64, f64)> = Vec::with_capacity(x.len());
    let (mut a, mut b) = (0.0, 0.0);
    for &v in x {
        let v = wrap_pi(v);
        let (sin, cos) = v.sin_cos();
        let (kink, s) = if v <= FRAC_PI_2 {
            (v + FRAC_PI_2, 1.0)
        } else {
            (v - FRAC_PI_2, -1.0)
        };
        a += s * cos;
        b += s * sin;
        // Crossing the kink flips the sign: subtract twice the current contribution.
        kinks.push((kink, 2.0 * s * cos, 2.0 * s * sin));
    }
    kinks.sort_by(|p, q| p.0.total_cmp(&q.0));

    let (mut best_phi, mut best_value) = (0.0, a);
    let mut consider = |phi: f64, value: f64| {
        if value > best_value {
            best_phi = phi;
            best_value = value;
        }
    };
    let mut lo = 0.0;
    for idx in 0..=kinks.len() {
        let hi = kinks.get(idx).map_or(PI, |k| k.0);
        // Stationary point of A cos φ + B sin φ (its maximum, √(A² + B²)), if inside [lo, hi].
        if a != 0.0 || b != 0.0 {
            let theta = b.atan2(a);
            for cand in [theta, theta + 2.0 * PI, theta - 2.0 * PI] {
                if cand >= lo && cand <= hi {
                    consider(cand, a.hypot(b));
                }
            }
        }
        let (sin, cos) = hi.sin_cos();
        consider(hi, a * cos + b * sin);
        if let Some(&(_, da, db)) = kinks.get(idx) {
            a -= da;
            b -= db;
        }
        lo = hi;
    }
    let phi = wrap_pi(best_phi);
    let value = x.iter().map(|&v| (v - phi).cos().abs()).sum();
    Some(AbsCosMax { phi, value })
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
        fn matches_a_fine_grid(x in proptest::collection::vec(-10.0f64..10.0, 1..80)) {
            let m = maximise_abs_cos_sum(&x).unwrap();
            let (_, g) = grid_max(&x, 5_000);
            // The exact optimum is never below the grid's and at most the grid's resolution above.
            prop_assert!(m.value >= g - 1e-9, "exact {} < grid {}", m.value, g);
            prop_assert!(m.value <= g + x.len() as f64 * (PI / 5_000.0), "exact {} ≫ grid {}", m.value, g);
            prop_assert!((0.0..PI).contains(&m.phi));
        }
    }
}
