//! Tilts the target's surface cannot show, and the update kept out of them (degeneracy-aware
//! solution remapping, Zhang, Kaess & Singh, ICRA 2016, restricted to what the table knows).
//!
//! A lying cylinder (a screwdriver, a pen) maps onto itself when turned about its own axis,
//! a ball under any turn. GICP's normal equations are then near-singular there and the update
//! follows the noise: the camera swung 10–20° about a screwdriver's axis while the fit stayed
//! perfect. Where the table is known (the vertical in the source frame), such a turn is a
//! *tilt* — a turn about a horizontal axis — and a target resting on the table cannot have
//! tilted since the keyframe, so the start (tilted by the robust stage to bring the two
//! verticals together) is right there and is kept. A direction is blind when the surface,
//! with every other direction free to compensate, hardly moves along its normals: the Schur
//! complement of the point-to-plane curvature `Σ (nᵢ·mᵢ(δ))²` on the two tilts, in
//! coordinates where every direction moves the points comparably (the twist about the
//! cloud's centre, its rotation scaled by the cloud's radius), below a fraction of the
//! curvature's strongest eigenvalue. Only tilts are ever pinned: a turn about the vertical or
//! a shift along the table is what a target does move by, and the robust stage's coarse
//! starts need GICP free there. (GICP's own Hessian is no judge of blindness: its
//! plane-regularised information is 1000× stronger along normals than across, so a box seen
//! from above looks as weak in-plane as a cylinder about its axis.)

use nalgebra::{
    Matrix2, Matrix3, Matrix4, Matrix6, Matrix6xX, SMatrix, SymmetricEigen, Vector3, Vector6,
};
use osil_shared::se3::skew;

/// The point-to-plane curvature in conditioned coordinates `(ω̃, u)`: a turn `ω̃/radius`
/// about the points' centre `c` and a translation `u` of it, under which a point's motion
/// along its normal is `nᵀ·(ω̃ × (s − c) / radius + u)`.
struct Conditioned {
    centre: Vector3<f64>,
    radius: f64,
    curvature: Matrix6<f64>,
}

impl Conditioned {
    /// For `points` with unit `normals`; `None` when they have no extent.
    fn new(points: &[Vector3<f64>], normals: &[Vector3<f64>]) -> Option<Self> {
        let n = points.len() as f64;
        let centre = points.iter().sum::<Vector3<f64>>() / n;
        let spread = points
            .iter()
            .map(|p| (p - centre).norm_squared())
            .sum::<f64>();
        let radius = (spread / n).sqrt();
        if radius.is_nan() || radius <= 1e-9 {
            return None;
        }
        let mut curvature = Matrix6::zeros();
        for (s, normal) in points.iter().zip(normals) {
            let turn = (s - centre).cross(normal) / radius;
            let row = Vector6::new(turn.x, turn.y, turn.z, normal.x, normal.y, normal.z);
            curvature += row * row.transpose();
        }
        Some(Self {
            centre,
            radius,
            curvature,
        })
    }
}

/// The directions GICP's update `δ = (ω, v)` (applied as `T·exp(δ)`) may take: all but the
/// tilts (turns about axes square to `up`, the vertical in the source frame) in which the
/// surface of `points` (with unit `normals`, both in the source frame) moves less than
/// `ratio` of its strongest direction. Columns of a basis, the update being solved within
/// their span (the best update with those tilts held, not the free one cut down); `None` when
/// no tilt is blind, `ratio` is 0 (off) or the points have no extent.
pub(super) fn allowed(
    points: &[Vector3<f64>],
    normals: &[Vector3<f64>],
    up: &Vector3<f64>,
    ratio: f64,
) -> Option<Matrix6xX<f64>> {
    if ratio <= 0.0 || points.is_empty() || up.norm() < 1e-9 {
        return None;
    }
    let Conditioned {
        centre,
        radius,
        curvature,
    } = Conditioned::new(points, normals)?;
    // The two tilts, and the four directions left free beside them.
    let up = up.normalize();
    let h1 = up
        .cross(&if up.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        })
        .normalize();
    let h2 = up.cross(&h1);
    let rotation = |axis: Vector3<f64>| Vector6::new(axis.x, axis.y, axis.z, 0.0, 0.0, 0.0);
    let translation = |k: usize| {
        let mut v = Vector6::zeros();
        v[3 + k] = 1.0;
        v
    };
    let tilts = SMatrix::<f64, 6, 2>::from_columns(&[rotation(h1), rotation(h2)]);
    let free = [rotation(up), translation(0), translation(1), translation(2)];
    let free_m = SMatrix::<f64, 6, 4>::from_columns(&free);
    let strongest = SymmetricEigen::new(curvature).eigenvalues.max();
    // Damped by a trace of the strongest: the free block may be blind too (a flat target's
    // shifts along its plane), which is not this test's to judge.
    let free_inverse: Matrix4<f64> = (free_m.transpose() * curvature * free_m
        + Matrix4::identity() * (1e-9 * strongest))
        .try_inverse()?;
    let coupling = free_m.transpose() * curvature * tilts;
    let schur: Matrix2<f64> =
        tilts.transpose() * curvature * tilts - coupling.transpose() * free_inverse * coupling;
    let eigen = SymmetricEigen::new(schur);
    let seen: Vec<Vector6<f64>> = (0..2)
        .filter(|&i| eigen.eigenvalues[i] >= ratio * strongest)
        .map(|i| tilts * eigen.eigenvectors.column(i))
        .collect();
    if seen.len() == 2 {
        return None;
    }
    // δ = A·(ω̃, u) with ω = ω̃/radius, v = u + [c]×·ω̃/radius.
    let mut a = Matrix6::identity();
    a.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(Matrix3::identity() / radius));
    a.fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&(skew(&centre) / radius));
    let columns: Vec<Vector6<f64>> = free.iter().chain(&seen).map(|c| a * c).collect();
    Some(Matrix6xX::from_columns(&columns))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// How far `v` lies outside the span of `basis`, relative to its length.
    fn outside(basis: &Matrix6xX<f64>, v: &Vector6<f64>) -> f64 {
        let coefficients = basis
            .clone()
            .svd(true, true)
            .solve(v, 1e-12)
            .expect("a least-squares fit");
        (basis * coefficients - v).norm() / v.norm()
    }

    /// The turn about the line through `p` along `axis`, as a `δ = (ω, v)`.
    fn turn_about(axis: Vector3<f64>, p: Vector3<f64>) -> Vector6<f64> {
        Vector6::from_iterator(
            axis.iter()
                .copied()
                .chain((-axis.cross(&p)).iter().copied()),
        )
    }

    /// Shifts along each axis and a turn about the vertical through `centre`.
    fn table_motions(centre: Vector3<f64>) -> Vec<Vector6<f64>> {
        let mut motions: Vec<_> = (0..3)
            .map(|k| {
                let mut v = Vector6::zeros();
                v[3 + k] = 0.01;
                v
            })
            .collect();
        motions.push(turn_about(Vector3::z(), centre));
        motions
    }

    // The camera looks down its +z onto the table: up is −z in these tests.

    #[test]
    fn a_cylinder_cannot_show_a_turn_about_its_axis_and_the_update_keeps_out_of_it() {
        let axis_at = Vector3::new(0.0, 0.0, 0.3);
        let (points, normals): (Vec<_>, Vec<_>) = (0..400)
            .map(|i| {
                let k = f64::from(i) * 0.7;
                let normal = Vector3::new(0.0, k.cos(), k.sin());
                let x = -0.08 + 0.0004 * f64::from(i);
                (axis_at + Vector3::x() * x + normal * 0.01, normal)
            })
            .unzip();
        let basis =
            allowed(&points, &normals, &-Vector3::z(), 1e-3).expect("a cylinder has a blind tilt");
        assert_eq!(basis.ncols(), 5);
        assert!(outside(&basis, &turn_about(Vector3::x(), axis_at)) > 0.5);
        // Its other tilt (about the horizontal across it) is seen, and so is every motion
        // along the table.
        assert!(outside(&basis, &turn_about(Vector3::y(), axis_at)) < 1e-6);
        for motion in table_motions(axis_at) {
            assert!(outside(&basis, &motion) < 1e-9);
        }
    }

    #[test]
    fn a_box_seen_from_above_keeps_every_direction() {
        // The top face of a 5 cm cube and two of its sides, as a wrist camera sees it.
        let mut points = Vec::new();
        let mut normals = Vec::new();
        for i in 0..20 {
            for j in 0..20 {
                let (a, b) = (f64::from(i) / 19.0 - 0.5, f64::from(j) / 19.0 - 0.5);
                let sides = [
                    (Vector3::new(a, b, -0.5), Vector3::new(0.0, 0.0, -1.0)),
                    (Vector3::new(0.5, a, b), Vector3::x()),
                    (Vector3::new(a, -0.5, b), -Vector3::y()),
                ];
                for (k, (p, n)) in sides.into_iter().enumerate() {
                    if k == 0 || (i + j) % 3 == 0 {
                        points.push(p * 0.05 + Vector3::new(0.0, 0.0, 0.3));
                        normals.push(n);
                    }
                }
            }
        }
        assert!(allowed(&points, &normals, &-Vector3::z(), 1e-3).is_none());
        assert!(allowed(&points, &normals, &-Vector3::z(), 0.0).is_none());
    }

    #[test]
    fn a_flat_target_is_left_free_along_the_table_and_a_ball_keeps_only_table_motions() {
        // A disc on the table: blind to shifts along it and turns about the vertical, which
        // a target does move by: nothing is held.
        let (disc, disc_normals): (Vec<_>, Vec<_>) = (0..400)
            .map(|i| {
                let (r, a) = (0.05 * (f64::from(i) / 400.0).sqrt(), f64::from(i) * 2.4);
                (Vector3::new(r * a.cos(), r * a.sin(), 0.3), -Vector3::z())
            })
            .unzip();
        assert!(allowed(&disc, &disc_normals, &-Vector3::z(), 1e-3).is_none());
        // A ball's visible half: every turn about its centre is blind; both tilts are held,
        // the turn about the vertical and every shift kept.
        let centre = Vector3::new(0.0, 0.0, 0.3);
        let (ball, ball_normals): (Vec<_>, Vec<_>) = (0..600)
            .map(|i| {
                let (z, a) = (-f64::from(i) / 600.0, f64::from(i) * 2.4);
                let r = (1.0 - z * z).sqrt();
                let n = Vector3::new(r * a.cos(), r * a.sin(), z);
                (centre + n * 0.02, n)
            })
            .unzip();
        let basis =
            allowed(&ball, &ball_normals, &-Vector3::z(), 1e-3).expect("a ball's tilts are blind");
        assert_eq!(basis.ncols(), 4);
        for axis in [Vector3::x(), Vector3::y()] {
            assert!(outside(&basis, &turn_about(axis, centre)) > 0.5);
        }
        for motion in table_motions(centre) {
            assert!(outside(&basis, &motion) < 1e-9);
        }
    }
}
