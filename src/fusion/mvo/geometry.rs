//! When the antenna positions of an array group leave the tag undetermined (ours; the thesis
//! does not discuss it). Distances to points on one line are the same from every point of a
//! circle around that line, and distances to points in one plane the same from a point and
//! its mirror image: one antenna on a straight path (or two side by side along it) fixes the
//! tag only up to a circle, and antennas moving in one plane (a cart on a level floor with
//! both antennas at one height) up to a mirror pair. Eq. 4.22 is then flat along the family and
//! the optimiser stops anywhere on it; the estimate is moved to the family member in front of
//! the antennas (along the boresight) and the family is reported.

use nalgebra::{Matrix3, Point3, Unit, Vector3};

/// How far the antenna positions of a group determine the tag.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Geometry {
    /// The positions span three dimensions: one position fits best.
    Determined,
    /// The positions lie in a plane: the estimate and its mirror image fit equally.
    Mirror {
        /// A point of the plane, metres (the positions' centroid).
        plane_point_m: Point3<f64>,
        /// The plane's normal.
        normal: Unit<Vector3<f64>>,
    },
    /// The positions lie on a line: every point of a circle around it fits equally.
    Circle {
        /// A point of the axis, metres (the positions' centroid projected: the circle's
        /// centre).
        axis_point_m: Point3<f64>,
        /// The axis.
        axis: Unit<Vector3<f64>>,
        /// The circle's radius, metres.
        radius_m: f64,
    },
}

impl Geometry {
    /// The same family with its points moved by `shift` (local frame to global).
    pub fn shifted(self, shift: &Vector3<f64>) -> Self {
        match self {
            Self::Determined => Self::Determined,
            Self::Mirror {
                plane_point_m,
                normal,
            } => Self::Mirror {
                plane_point_m: plane_point_m + shift,
                normal,
            },
            Self::Circle {
                axis_point_m,
                axis,
                radius_m,
            } => Self::Circle {
                axis_point_m: axis_point_m + shift,
                axis,
                radius_m,
            },
        }
    }

    /// A name for counters and output: `determined`, `mirror` or `circle`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Determined => "determined",
            Self::Mirror { .. } => "mirror",
            Self::Circle { .. } => "circle",
        }
    }
}

/// The centroid of `points` and the unit normal of their least-squares plane (the direction
/// of least spread); `None` for no points.
pub fn fit_plane(points: &[Point3<f64>]) -> Option<(Point3<f64>, Unit<Vector3<f64>>)> {
    if points.is_empty() {
        return None;
    }
    let n = points.len() as f64;
    let centroid = points.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p.coords - centroid;
        cov += d * d.transpose();
    }
    let eig = cov.symmetric_eigen();
    let k = eig.eigenvalues.imin();
    Some((
        Point3::from(centroid),
        Unit::new_normalize(eig.eigenvectors.column(k).into_owned()),
    ))
}

/// Whether `tag` lies in front of the antennas: on the boresight side of their centroid.
pub fn in_front(
    antennas: &[Point3<f64>],
    tag: &Point3<f64>,
    boresight: &Unit<Vector3<f64>>,
) -> bool {
    let Some(first) = antennas.first() else {
        return true;
    };
    let n = antennas.len() as f64;
    let centroid = antennas
        .iter()
        .fold(Vector3::zeros(), |s, p| s + (p - first))
        / n
        + first.coords;
    (tag.coords - centroid).dot(boresight) > 0.0
}

/// Classifies `antennas` by their RMS spread about their best line and plane against
/// `extent_m`, and moves `tag` to the member of its family on the boresight side. Returns the
/// family (the circle's radius and centre from the moved tag) and the moved tag.
pub fn resolve_family(
    antennas: &[Point3<f64>],
    tag: &Point3<f64>,
    boresight: &Unit<Vector3<f64>>,
    extent_m: f64,
) -> (Geometry, Point3<f64>) {
    if antennas.is_empty() {
        return (Geometry::Determined, *tag);
    }
    let n = antennas.len() as f64;
    let centroid = antennas.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
    let mut cov = Matrix3::zeros();
    for p in antennas {
        let d = p.coords - centroid;
        cov += d * d.transpose();
    }
    cov /= n;
    let eig = cov.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|a, b| eig.eigenvalues[*b].total_cmp(&eig.eigenvalues[*a]));
    let spread = |k: usize| eig.eigenvalues[order[k]].max(0.0).sqrt();
    let axis_k = |k: usize| Unit::new_normalize(eig.eigenvectors.column(order[k]).into_owned());
    let b = boresight.into_inner();
    let c = Point3::from(centroid);
    if spread(1) < extent_m {
        let a = axis_k(0);
        let v = tag - c;
        let t = v.dot(&a);
        let radius = (v - a.into_inner() * t).norm();
        let centre = c + a.into_inner() * t;
        let b_perp = b - a.into_inner() * b.dot(&a);
        let moved = if b_perp.norm() > 1e-6 {
            centre + b_perp.normalize() * radius
        } else {
            *tag
        };
        return (
            Geometry::Circle {
                axis_point_m: centre,
                axis: a,
                radius_m: radius,
            },
            moved,
        );
    }
    if spread(2) < extent_m {
        let normal = axis_k(2);
        let s = (tag - c).dot(&normal);
        let bn = b.dot(&normal);
        let moved = if bn.abs() > 1e-3 && s * bn < 0.0 {
            tag - normal.into_inner() * (2.0 * s)
        } else {
            *tag
        };
        return (
            Geometry::Mirror {
                plane_point_m: c,
                normal,
            },
            moved,
        );
    }
    (Geometry::Determined, *tag)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_of_antennas_leaves_a_circle_resolved_along_the_boresight() {
        let line: Vec<_> = (0..20)
            .map(|i| Point3::new(i as f64 * 0.02, 0.0, 0.0))
            .collect();
        // The optimiser stopped below the path; the tag is in front (+z).
        let tag = Point3::new(0.2, 0.6, -0.8);
        let (g, moved) = resolve_family(&line, &tag, &Vector3::z_axis(), 0.01);
        let Geometry::Circle {
            axis,
            radius_m,
            axis_point_m,
        } = g
        else {
            panic!("{g:?}");
        };
        assert!(axis.x.abs() > 1.0 - 1e-9);
        assert!((radius_m - 1.0).abs() < 1e-12);
        assert!((axis_point_m - Point3::new(0.2, 0.0, 0.0)).norm() < 1e-12);
        assert!(
            (moved - Point3::new(0.2, 0.0, 1.0)).norm() < 1e-12,
            "{moved}"
        );
        // Distances to every antenna are unchanged.
        for a in &line {
            assert!(((a - tag).norm() - (a - moved).norm()).abs() < 1e-12);
        }
    }

    #[test]
    fn plane_fit_and_front_side() {
        let pts: Vec<_> = (0..10)
            .flat_map(|i| {
                [
                    Point3::new(i as f64 * 0.1, 0.0, 0.0),
                    Point3::new(i as f64 * 0.1, 0.3, 0.0),
                ]
            })
            .collect();
        let (c, n) = fit_plane(&pts).unwrap();
        assert!((c - Point3::new(0.45, 0.15, 0.0)).norm() < 1e-12);
        assert!(n.z.abs() > 1.0 - 1e-12);
        assert!(in_front(
            &pts,
            &Point3::new(0.5, 0.1, 0.8),
            &Vector3::z_axis()
        ));
        assert!(!in_front(
            &pts,
            &Point3::new(0.5, 0.1, -0.8),
            &Vector3::z_axis()
        ));
        assert!(fit_plane(&[]).is_none());
    }

    #[test]
    fn a_plane_of_antennas_leaves_a_mirror_pair() {
        // Two antenna tracks at different heights along x: the plane y = 0.
        let mut pts: Vec<_> = (0..20)
            .map(|i| Point3::new(i as f64 * 0.02, 0.0, 0.0))
            .collect();
        pts.extend((0..20).map(|i| Point3::new(i as f64 * 0.02, 0.0, 0.3)));
        let tag = Point3::new(0.2, -0.9, 0.1);
        let (g, moved) = resolve_family(&pts, &tag, &Vector3::y_axis(), 0.01);
        assert!(matches!(g, Geometry::Mirror { .. }), "{g:?}");
        assert!(
            (moved - Point3::new(0.2, 0.9, 0.1)).norm() < 1e-12,
            "{moved}"
        );
        // Boresight in the plane: nothing to choose by, the estimate stays.
        let (_, kept) = resolve_family(&pts, &tag, &Vector3::x_axis(), 0.01);
        assert_eq!(kept, tag);
        // Out of the plane by 5 cm: determined.
        pts.push(Point3::new(0.1, 0.1, 0.1));
        pts.push(Point3::new(0.3, -0.1, 0.2));
        let (g, same) = resolve_family(&pts, &tag, &Vector3::y_axis(), 0.01);
        assert_eq!((g, same), (Geometry::Determined, tag));
    }
}
