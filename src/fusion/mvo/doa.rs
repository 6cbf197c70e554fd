//! Directions of arrival: azimuth α_A and elevation β_A as the spectrum searches them
//! (Eq. 4.10-4.12), the direction vector they stand for (Eq. 4.1, 4.18), and the averaging of
//! one element's DOAs over the arrays that contain it (Eq. 4.13-4.14).
//!
//! Eq. 4.1 writes the path difference as ΔX_A · u with `u = (cos α cos β, sin α cos β, sin β)`,
//! so u points from the tag towards the antenna; α, β ∈ [0°, 180°] cover the hemisphere
//! u_z ≥ 0 once. The thesis takes the axes of its Fig. 4.1; here they are a [`SearchFrame`]
//! whose z axis is the antennas' backwards direction (−boresight), so the hemisphere searched
//! is the half-space in front of the antennas, whatever the VO frame's axes are.
//!
//! Eq. 4.13-4.14 average α and β arithmetically. An arithmetic mean of angles breaks where the
//! parametrisation does: at the seam α = 0°/180° and near β = 90°, where α is undefined. We
//! average the unit vectors instead and normalise: for DOAs a few degrees apart this equals the
//! thesis' mean (a test pins it), and it has no seam.

use nalgebra::{Matrix3, Unit, Vector3};

/// An azimuth-elevation pair, degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Doa {
    /// α_A.
    pub azimuth_deg: f64,
    /// β_A; within [0°, 180°] in front of the antennas, outside it behind them.
    pub elevation_deg: f64,
}

/// The axes α and β are measured in (module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchFrame {
    /// Columns: the frame's x, y, z axes in VO coordinates.
    axes: Matrix3<f64>,
}

impl SearchFrame {
    /// z = −boresight; x = the VO axis least aligned with the boresight, made perpendicular;
    /// y = z × x. For the default boresight +z: x = +x, y = −y, z = −z (a half turn about x).
    pub fn from_boresight(boresight: &Unit<Vector3<f64>>) -> Self {
        let z = -boresight.into_inner();
        let seeds = [Vector3::x(), Vector3::y(), Vector3::z()];
        let seed = seeds
            .iter()
            .min_by(|a, b| a.dot(&z).abs().total_cmp(&b.dot(&z).abs()))
            .copied()
            .unwrap_or_else(Vector3::x);
        let x = (seed - z * seed.dot(&z)).normalize();
        let y = z.cross(&x);
        Self {
            axes: Matrix3::from_columns(&[x, y, z]),
        }
    }

    /// The frame's axes as columns (VO coordinates).
    pub fn axes(&self) -> &Matrix3<f64> {
        &self.axes
    }

    /// Eq. 4.18 (and Eq. 4.1's u): `(cos α cos β, sin α cos β, sin β)` in this frame, as a VO
    /// vector.
    pub fn direction(&self, doa: Doa) -> Unit<Vector3<f64>> {
        let (sa, ca) = doa.azimuth_deg.to_radians().sin_cos();
        let (sb, cb) = doa.elevation_deg.to_radians().sin_cos();
        Unit::new_normalize(self.axes * Vector3::new(ca * cb, sa * cb, sb))
    }

    /// The α, β of a direction: α ∈ [0°, 180°], β ∈ (−90°, 270°) (inside [0°, 180°] for the
    /// searched hemisphere).
    pub fn doa(&self, u: &Unit<Vector3<f64>>) -> Doa {
        let l = self.axes.transpose() * u.into_inner();
        let flat = l.x.hypot(l.y);
        let elevation = l.z.atan2(flat).to_degrees();
        if l.y < 0.0 || (l.y == 0.0 && l.x < 0.0) {
            Doa {
                azimuth_deg: (-l.y).atan2(-l.x).to_degrees(),
                elevation_deg: 180.0 - elevation,
            }
        } else {
            Doa {
                azimuth_deg: l.y.atan2(l.x).to_degrees(),
                elevation_deg: elevation,
            }
        }
    }
}

/// Eq. 4.13-4.14 (as unit vectors, module doc): the DOA of every element of one antenna's
/// sequence, averaged over the arrays containing it. `per_array[w]` is the DOA of array `w`
/// (elements `w .. w + L − 1`; `None`: no estimate), so element k is averaged over arrays
/// `max(0, k − L + 1) ..= k`, k of them while k < L (Eq. 4.13) and L after (Eq. 4.14); the
/// last L − 1 elements, past the final array, over the arrays that reach them. Returns one
/// entry per element (`per_array.len() + L − 1`), `None` where no array with an estimate
/// covers it.
pub fn average_doas_eq_4_13(
    per_array: &[Option<Unit<Vector3<f64>>>],
    array_len: usize,
) -> Vec<Option<Unit<Vector3<f64>>>> {
    if per_array.is_empty() || array_len == 0 {
        return Vec::new();
    }
    let n = per_array.len() + array_len - 1;
    let mut out = Vec::with_capacity(n);
    let mut sum = Vector3::zeros();
    let mut count = 0usize;
    for k in 0..n {
        // Array k enters (it starts at element k), array k − L leaves.
        if let Some(Some(u)) = per_array.get(k) {
            sum += u.into_inner();
            count += 1;
        }
        if k >= array_len {
            if let Some(Some(u)) = per_array.get(k - array_len) {
                sum -= u.into_inner();
                count -= 1;
            }
        }
        out.push(if count == 0 {
            None
        } else {
            Unit::try_new(sum, 1e-9 * count as f64)
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_frame_is_a_half_turn_about_x() {
        let f = SearchFrame::from_boresight(&Vector3::z_axis());
        let e = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
        assert!((f.axes() - e).norm() < 1e-12);
        // β = 90°: straight back at the antenna from a tag dead ahead.
        let u = f.direction(Doa {
            azimuth_deg: 37.0,
            elevation_deg: 90.0,
        });
        assert!((u.into_inner() + Vector3::z()).norm() < 1e-12);
    }

    #[test]
    fn doa_and_direction_invert_each_other() {
        for b in [
            Vector3::z_axis(),
            Vector3::y_axis(),
            Unit::new_normalize(Vector3::new(0.3, -1.0, 0.2)),
        ] {
            let f = SearchFrame::from_boresight(&b);
            for (a, e) in [
                (10.0, 20.0),
                (170.0, 5.0),
                (90.0, 135.0),
                (45.0, 179.0),
                (0.0, 60.0),
            ] {
                let d = Doa {
                    azimuth_deg: a,
                    elevation_deg: e,
                };
                let u = f.direction(d);
                assert!(
                    u.dot(&b) <= 1e-12,
                    "searched directions point back at the antenna"
                );
                let back = f.doa(&u);
                assert!((0.0..=180.0).contains(&back.azimuth_deg));
                assert!((0.0..=180.0).contains(&back.elevation_deg));
                // (α, β) and (α ± 180°, 180° − β) name one direction; away from the seam the
                // angles themselves come back.
                assert!((f.direction(back).into_inner() - u.into_inner()).norm() < 1e-12);
                if a > 0.0 && a < 180.0 {
                    assert!(
                        (back.azimuth_deg - a).abs() < 1e-9
                            && (back.elevation_deg - e).abs() < 1e-9,
                        "{d:?} -> {back:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn vector_mean_is_eq_4_13_and_4_14_for_nearby_doas() {
        let f = SearchFrame::from_boresight(&Vector3::z_axis());
        let l = 4;
        let doas: Vec<Doa> = (0..7)
            .map(|w| Doa {
                azimuth_deg: 60.0 + 0.7 * w as f64,
                elevation_deg: 30.0 - 0.4 * w as f64,
            })
            .collect();
        let per: Vec<_> = doas.iter().map(|d| Some(f.direction(*d))).collect();
        let avg = average_doas_eq_4_13(&per, l);
        assert_eq!(avg.len(), 7 + l - 1);
        for (k0, got) in avg.iter().enumerate() {
            // Thesis indexing: element k = k0 + 1; arrays l = max(1, k − L + 1) ..= k.
            let k = k0 + 1;
            let first = k.saturating_sub(l) + 1;
            let last = k.min(doas.len());
            let used = &doas[first - 1..last];
            let n = used.len() as f64;
            if k < l {
                assert_eq!(used.len(), k, "Eq. 4.13 averages k arrays");
            } else if k <= doas.len() {
                assert_eq!(used.len(), l, "Eq. 4.14 averages L arrays");
            }
            let a = used.iter().map(|d| d.azimuth_deg).sum::<f64>() / n;
            let e = used.iter().map(|d| d.elevation_deg).sum::<f64>() / n;
            let got = f.doa(&got.unwrap());
            assert!(
                (got.azimuth_deg - a).abs() < 0.01 && (got.elevation_deg - e).abs() < 0.01,
                "k = {k}: {got:?} vs ({a}, {e})"
            );
        }
    }

    #[test]
    fn missing_arrays_are_left_out_and_the_seam_is_harmless() {
        let f = SearchFrame::from_boresight(&Vector3::z_axis());
        // Either side of α = 0°/180° (the same direction up to a hair).
        let a = f.direction(Doa {
            azimuth_deg: 0.5,
            elevation_deg: 40.0,
        });
        let b = f.direction(Doa {
            azimuth_deg: 179.5,
            elevation_deg: 140.0,
        });
        let avg = average_doas_eq_4_13(&[Some(a), None, Some(b)], 3);
        assert_eq!(avg.len(), 5);
        let mid = avg[2].unwrap();
        assert!(mid.dot(&a) > 0.9999 && mid.dot(&b) > 0.9999);
        // Element 1 lies in arrays 0 and 1; array 1 has no DOA.
        assert!(avg[1].unwrap().dot(&a) > 1.0 - 1e-12);
        assert!(average_doas_eq_4_13(&[None, None], 3)
            .iter()
            .all(Option::is_none));
    }
}
