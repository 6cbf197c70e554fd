//! The joint optimisation of tag position and scale (thesis Eq. 4.22-4.23, Algorithm 1's
//! Levenberg-Marquardt step).
//!
//! ```text
//! (X_T, γ) = argmin Σ_i Σ_j ‖Δd_{A_j}\[i\] − Δd_{C_j}\[i\]‖                                  (4.22)
//! Δd_A\[i\] = λ/(4π) (Δφ_A\[i\] + ΔN_A\[i\])                   measured, ΔN by Eq. 4.6
//! Δd_C\[i\] = ‖X_A[i+1] − X_T‖ − ‖X_A\[i\] − X_T‖             modelled                         (4.23)
//! X_A\[i\]  = ΔX_{A_ref} + γ (X_C\[i\] − X_C\[1\])
//! ```
//!
//! Unlike the spectrum's far-field Eq. 4.1 this is exact for a tag at any distance. Algorithm
//! 1 minimises the squared error (its e = ‖ΔD_A − ΔD_C‖ and Gauss-Newton Hessian JᵀJ), which is
//! what is minimised here; [`JointProblem::cost_eq_4_22`] is e², [`JointProblem::abs_cost`]
//! the sum of magnitudes Eq. 4.22 writes. Generalisations (the thesis' form in its setting):
//! X_A\[i\] = γ(X_C\[i\] − X_C,ref) + O\[i\] with the antenna offset O turning with the camera; and a
//! pair across a frequency hop models `d[i+1] − (f_i/f_{i+1}) d[i]` ([`super::phase`]).
//!
//! Why not the `levenberg-marquardt` crate: Algorithm 1 prescribes the damping, an initial
//! ρ¹ (config `initial_damping`) multiplied or divided by 10 on every rejected or accepted
//! step, and interleaves the steps with the DOA refinement and line intersection (Sec. 4.4
//! steps 2-3). The crate is MINPACK's trust-region method: its damping is internal (no ρ¹ to
//! set) and its loop cannot be interleaved. With four unknowns the step is a 4 × 4 Cholesky
//! solve, written here with nalgebra.

use nalgebra::{DMatrix, DVector, Matrix4, Point3, Vector3, Vector4};

use super::array::ArraySample;
use super::error::MvoError;
use super::phase::PhaseDifference;

/// Distances below this (m) count as the tag sitting on an antenna.
pub const MIN_DISTANCE_M: f64 = 1e-9;

/// One pair of Eq. 4.22, in a group's local frame.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Term {
    /// X_C\[i\] − X_C,ref, X_C[i+1] − X_C,ref (VO units).
    camera: [Vector3<f64>; 2],
    /// O\[i\], O[i+1] (m).
    offset: [Vector3<f64>; 2],
    /// Δd_A\[i\] (m).
    measured: f64,
    /// f_i / f_{i+1}.
    ratio: f64,
}

/// Eq. 4.22 over the arrays of one group (one per antenna), in the frame whose origin is the
/// camera position `origin` (VO units) and whose axes are the VO frame's.
#[derive(Debug, Clone, PartialEq)]
pub struct JointProblem {
    terms: Vec<Term>,
}

impl JointProblem {
    /// From each array's elements and usable pairs.
    pub fn new(arrays: &[(&[ArraySample], &[PhaseDifference])], origin: &Vector3<f64>) -> Self {
        let mut terms = Vec::new();
        for (samples, pairs) in arrays {
            for p in *pairs {
                let (Some(a), Some(b)) = (samples.get(p.index), samples.get(p.index + 1)) else {
                    continue;
                };
                terms.push(Term {
                    camera: [a.camera - origin, b.camera - origin],
                    offset: [a.offset_m, b.offset_m],
                    measured: p.path_difference_m(),
                    ratio: p.frequency_ratio,
                });
            }
        }
        Self { terms }
    }

    /// 𝕅, the number of pairs (Algorithm 1, line 5: M × (L − 1) when every pair is usable).
    pub fn len(&self) -> usize {
        self.terms.len()
    }

    /// No pair.
    pub fn is_empty(&self) -> bool {
        self.terms.is_empty()
    }

    /// Residual, and ∂Δd_C/∂(x, y, z, γ), of one term.
    fn term(t: &Term, x: &Point3<f64>, gamma: f64) -> Result<(f64, Vector4<f64>), MvoError> {
        let pa = t.camera[0] * gamma + t.offset[0] - x.coords;
        let pb = t.camera[1] * gamma + t.offset[1] - x.coords;
        let (da, db) = (pa.norm(), pb.norm());
        if !(da > MIN_DISTANCE_M && db > MIN_DISTANCE_M) {
            return Err(if da.is_finite() && db.is_finite() {
                MvoError::TagAtAntenna
            } else {
                MvoError::Diverged { what: "distance" }
            });
        }
        let (ua, ub) = (pa / da, pb / db);
        let modelled = db - t.ratio * da;
        // ∂d/∂X_T = −(X_A − X_T)/d; ∂d/∂γ = (X_A − X_T)/d · (X_C − X_C,ref).
        let gx = -ub + ua * t.ratio;
        let gg = ub.dot(&t.camera[1]) - t.ratio * ua.dot(&t.camera[0]);
        Ok((t.measured - modelled, Vector4::new(gx.x, gx.y, gx.z, gg)))
    }

    /// ΔD_A − ΔD_C at (X_T, γ), one entry per pair (Algorithm 1, lines 11-12).
    ///
    /// # Errors
    /// [`MvoError::TagAtAntenna`], [`MvoError::Diverged`].
    pub fn residuals_eq_4_22(&self, x: &Point3<f64>, gamma: f64) -> Result<DVector<f64>, MvoError> {
        let mut r = DVector::zeros(self.terms.len());
        for (i, t) in self.terms.iter().enumerate() {
            r[i] = Self::term(t, x, gamma)?.0;
        }
        Ok(r)
    }

    /// e² = ‖ΔD_A − ΔD_C‖², m², what Algorithm 1 lowers.
    ///
    /// # Errors
    /// As [`Self::residuals_eq_4_22`].
    pub fn cost_eq_4_22(&self, x: &Point3<f64>, gamma: f64) -> Result<f64, MvoError> {
        let mut s = 0.0;
        for t in &self.terms {
            s += Self::term(t, x, gamma)?.0.powi(2);
        }
        if s.is_finite() {
            Ok(s)
        } else {
            Err(MvoError::Diverged { what: "cost" })
        }
    }

    /// Σ |Δd_A − Δd_C|, m: Eq. 4.22 as written.
    ///
    /// # Errors
    /// As [`Self::residuals_eq_4_22`].
    pub fn abs_cost(&self, x: &Point3<f64>, gamma: f64) -> Result<f64, MvoError> {
        let mut s = 0.0;
        for t in &self.terms {
            s += Self::term(t, x, gamma)?.0.abs();
        }
        Ok(s)
    }

    /// J (𝕅 × 4): ∂ΔD_C/∂(x_T, y_T, z_T, γ) (Algorithm 1, line 13).
    ///
    /// # Errors
    /// As [`Self::residuals_eq_4_22`].
    pub fn jacobian_eq_4_23(&self, x: &Point3<f64>, gamma: f64) -> Result<DMatrix<f64>, MvoError> {
        let mut j = DMatrix::zeros(self.terms.len(), 4);
        for (i, t) in self.terms.iter().enumerate() {
            let g = Self::term(t, x, gamma)?.1;
            for c in 0..4 {
                j[(i, c)] = g[c];
            }
        }
        Ok(j)
    }

    /// JᵀJ, Jᵀ(ΔD_A − ΔD_C) and e² in one pass.
    fn normal_equations(
        &self,
        x: &Point3<f64>,
        gamma: f64,
    ) -> Result<(Matrix4<f64>, Vector4<f64>, f64), MvoError> {
        let mut h = Matrix4::zeros();
        let mut g = Vector4::zeros();
        let mut e2 = 0.0;
        for t in &self.terms {
            let (r, j) = Self::term(t, x, gamma)?;
            h += j * j.transpose();
            g += j * r;
            e2 += r * r;
        }
        Ok((h, g, e2))
    }

    /// Algorithm 1, lines 13 and 18-21: one damped Gauss-Newton step from (X_T, γ),
    /// `h = (JᵀJ + ρI)⁻¹ Jᵀ(ΔD_A − ΔD_C)` (Δd_C moves by J·h towards Δd_A), and the e² it
    /// started from. With `fixed_scale` γ does not move.
    ///
    /// # Errors
    /// [`MvoError::Diverged`] when the damped matrix is not positive definite or the step is
    /// not finite; [`Self::residuals_eq_4_22`]'s.
    pub fn lm_step(
        &self,
        x: &Point3<f64>,
        gamma: f64,
        damping: f64,
        fixed_scale: bool,
    ) -> Result<(Point3<f64>, f64, f64), MvoError> {
        let (mut h, mut g, e2) = self.normal_equations(x, gamma)?;
        if fixed_scale {
            for i in 0..4 {
                h[(3, i)] = 0.0;
                h[(i, 3)] = 0.0;
            }
            h[(3, 3)] = 1.0;
            g[3] = 0.0;
        }
        let damped = h + Matrix4::identity() * damping;
        let step = damped
            .cholesky()
            .ok_or(MvoError::Diverged {
                what: "damped Hessian",
            })?
            .solve(&g);
        if !step.iter().all(|v| v.is_finite()) {
            return Err(MvoError::Diverged { what: "step" });
        }
        Ok((
            x + Vector3::new(step[0], step[1], step[2]),
            gamma + step[3],
            e2,
        ))
    }
}

/// Damping bounds of Algorithm 1's ρ (beyond them a step is meaningless).
pub const MIN_DAMPING: f64 = 1e-12;
/// See [`MIN_DAMPING`].
pub const MAX_DAMPING: f64 = 1e12;

/// Algorithm 1, lines 18-23: the damped step from (x, γ), kept when it lowers e² below `e2`
/// and γ stays positive; the new point, γ and e².
pub fn try_step(
    problem: &JointProblem,
    x: &Point3<f64>,
    gamma: f64,
    damping: f64,
    fixed_scale: bool,
    e2: f64,
) -> Option<(Point3<f64>, f64, f64)> {
    let (x1, g1, _) = problem.lm_step(x, gamma, damping, fixed_scale).ok()?;
    if !g1.is_finite() || g1 <= 0.0 {
        return None;
    }
    let c = problem.cost_eq_4_22(&x1, g1).ok()?;
    (c < e2).then_some((x1, g1, c))
}

/// How [`minimise`] runs: Algorithm 1's ρ¹, 𝕃 and ξ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Descent {
    /// ρ¹.
    pub initial_damping: f64,
    /// 𝕃.
    pub max_loops: u32,
    /// ξ, metres of e.
    pub threshold_m: f64,
    /// γ held fixed.
    pub fixed_scale: bool,
}

/// Algorithm 1's damped steps alone (lines 18-32, without its DOA re-seeding): from (x, γ),
/// ρ ÷ 10 after an accepted step and × 10 after a rejected one, until e ≤ ξ, an accepted step
/// gains ≤ ξ, ρ leaves [`MIN_DAMPING`]..[`MAX_DAMPING`] or 𝕃 loops. Returns the point, γ, e²
/// and the loops run.
///
/// # Errors
/// [`JointProblem::cost_eq_4_22`]'s at the start.
pub fn minimise(
    problem: &JointProblem,
    mut x: Point3<f64>,
    mut gamma: f64,
    d: &Descent,
) -> Result<(Point3<f64>, f64, f64, u32), MvoError> {
    let mut e2 = problem.cost_eq_4_22(&x, gamma)?;
    let mut rho = d.initial_damping;
    let mut loops = 0;
    for _ in 0..d.max_loops {
        loops += 1;
        if let Some((x1, g1, c)) = try_step(problem, &x, gamma, rho, d.fixed_scale, e2) {
            let gain = e2.sqrt() - c.sqrt();
            (x, gamma, e2) = (x1, g1, c);
            rho = (rho / 10.0).max(MIN_DAMPING);
            if c.sqrt() <= d.threshold_m || gain <= d.threshold_m {
                break;
            }
        } else {
            rho *= 10.0;
            if rho > MAX_DAMPING {
                break;
            }
        }
    }
    Ok((x, gamma, e2, loops))
}

#[cfg(test)]
mod tests {
    use std::f64::consts::{PI, TAU};

    use super::*;
    use crate::fusion::mvo::phase::phase_differences;
    use crate::fusion::mvo::settings::PhaseModulus;

    const C: f64 = 299_792_458.0;

    /// A curved 3-D path seen by VO at 1/γ scale, one tag; phases from φ = 4πfd/c mod 2π.
    fn problem(gamma: f64, tag: Point3<f64>) -> (JointProblem, Vec<ArraySample>) {
        let f = 920.625e6;
        let offset = Vector3::new(0.1, -0.05, 0.0);
        let samples: Vec<ArraySample> = (0..40)
            .map(|i| {
                let s = i as f64 * 0.01;
                let real = Vector3::new(s, 0.05 * (6.0 * s).sin(), 0.03 * (4.0 * s).cos());
                let d = (real + offset - tag.coords).norm();
                ArraySample {
                    time_us: i,
                    camera: real / gamma,
                    offset_m: offset,
                    phase_rad: (4.0 * PI * f * d / C).rem_euclid(TAU),
                    channel: 1,
                    frequency_hz: f,
                    hardware_offset_rad: None,
                }
            })
            .collect();
        let pairs = phase_differences(&samples, PhaseModulus::TwoPi);
        (
            JointProblem::new(&[(&samples, &pairs)], &Vector3::zeros()),
            samples,
        )
    }

    #[test]
    fn the_truth_has_zero_cost() {
        let tag = Point3::new(0.2, 0.1, 0.9);
        let (p, _) = problem(0.57, tag);
        assert_eq!(p.len(), 39);
        assert!(p.cost_eq_4_22(&tag, 0.57).unwrap() < 1e-20);
        assert!(p.abs_cost(&tag, 0.57).unwrap() < 1e-9);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let tag = Point3::new(0.2, 0.1, 0.9);
        let (p, _) = problem(0.57, tag);
        let x = Point3::new(0.25, 0.05, 0.8);
        let g = 0.6;
        let j = p.jacobian_eq_4_23(&x, g).unwrap();
        let r0 = p.residuals_eq_4_22(&x, g).unwrap();
        let h = 1e-6;
        for c in 0..4 {
            let (mut xp, mut gp) = (x, g);
            if c < 3 {
                xp[c] += h;
            } else {
                gp += h;
            }
            let r1 = p.residuals_eq_4_22(&xp, gp).unwrap();
            // J is of Δd_C; the residual is Δd_A − Δd_C.
            let fd = -(r1 - &r0) / h;
            let err = (fd - j.column(c)).amax();
            assert!(err < 1e-6, "column {c}: {err}");
        }
    }

    #[test]
    fn an_lm_step_lowers_the_cost_of_eq_4_22() {
        let tag = Point3::new(0.2, 0.1, 0.9);
        let (p, _) = problem(0.57, tag);
        let x = Point3::new(0.24, 0.07, 0.86);
        let g = 0.6;
        let before = p.cost_eq_4_22(&x, g).unwrap();
        let before_abs = p.abs_cost(&x, g).unwrap();
        let (x1, g1, e2) = p.lm_step(&x, g, 0.01, false).unwrap();
        assert!((e2 - before).abs() < 1e-15);
        let after = p.cost_eq_4_22(&x1, g1).unwrap();
        assert!(after < before, "{after} >= {before}");
        assert!(p.abs_cost(&x1, g1).unwrap() < before_abs);
        // A few more steps reach the truth.
        let (mut x, mut g) = (x1, g1);
        // (The valley along which γ trades against the tag's distance is flat: its curvature
        // is far below 1e-6, so Gauss-Newton, not a damped step, walks it.)
        for _ in 0..20 {
            let (x2, g2, _) = p.lm_step(&x, g, 1e-15, false).unwrap();
            (x, g) = (x2, g2);
        }
        assert!(
            (x - tag).norm() < 1e-6 && (g - 0.57).abs() < 1e-6,
            "{x} {g}"
        );
        // With the scale fixed, γ stays.
        let (_, g3, _) = p
            .lm_step(&Point3::new(0.3, 0.0, 0.7), 0.61, 0.01, true)
            .unwrap();
        assert_eq!(g3, 0.61);
    }

    #[test]
    fn a_tag_on_an_antenna_is_a_typed_error() {
        let tag = Point3::new(0.2, 0.1, 0.9);
        let (p, s) = problem(0.57, tag);
        let on = Point3::from(s[3].antenna_position(0.57));
        assert_eq!(p.cost_eq_4_22(&on, 0.57), Err(MvoError::TagAtAntenna));
        assert!(matches!(
            p.lm_step(&Point3::new(f64::NAN, 0.0, 0.0), 0.57, 0.01, false),
            Err(MvoError::Diverged { .. })
        ));
    }
}
