//! The hand-eye equation `A·X = X·B` for `X = T_ee_cam`: `A_i = T_O_ee(0)⁻¹·T_O_ee(i)`, the
//! hand's motion from the first view to view `i` (the arm's poses), and
//! `B_i = T_cam(0)⁻¹·T_cam(i)`, the camera's (registered from the images). Since
//! `T_O_cam = T_O_ee·X`, `B_i = X⁻¹·A_i·X`.
//!
//! A closed form first — Park and Martin's: the rotation that best maps the motions' rotation
//! axes `β_i = log R_B_i` onto `α_i = log R_A_i` (the Procrustes problem, by SVD), then the
//! translation from `(R_A_i − I)·t_X = R_X·t_B_i − t_A_i` by least squares — and then a
//! Gauss–Newton refinement over every pair of views (`A_ij = A_i⁻¹·A_j`), rotation and
//! translation together. The motion set's conditioning says whether `X` is determined at
//! all: rotations about a single axis leave the translation along it free.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Rotation3, UnitQuaternion, Vector3, Vector6};
use serde::Serialize;

/// Metres a radian of rotation residual weighs as in the refinement (1° ≈ 7 mm): about the
/// ratio of a registration's translation noise to its rotation noise (0.7 mm to 0.1°).
const METRES_PER_RADIAN: f64 = 0.4;
/// Gauss–Newton iterations of the refinement (it converges in a few).
const REFINE_ITERATIONS: usize = 20;

/// One view's motion from the first: the hand's `a`, the camera's `b`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    /// `A = T_O_ee(0)⁻¹·T_O_ee(i)`.
    pub a: Isometry3<f64>,
    /// `B = T_cam(0)⁻¹·T_cam(i)`.
    pub b: Isometry3<f64>,
}

/// How far `A·X` and `X·B` disagree for one motion.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Residual {
    /// Translation (mm).
    pub mm: f64,
    /// Rotation (degrees).
    pub deg: f64,
}

/// How well a motion set determines `X`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Conditioning {
    /// The largest rotation of any motion (degrees).
    pub max_rotation_deg: f64,
    /// The spread of the rotation axes: the second-largest over the largest singular value
    /// of the stacked axes `α_i` (0: every motion turns about one axis; 1: two axes turned
    /// about equally).
    pub second_axis: f64,
    /// … and the third: with no turn about a third axis the solution still holds (two
    /// non-parallel axes determine `X`), but with less redundancy.
    pub third_axis: f64,
}

impl Conditioning {
    /// The conditioning of `motions`.
    pub fn of(motions: &[Motion]) -> Self {
        let axes = DMatrix::from_fn(3, motions.len(), |r, c| {
            log_rotation(&motions[c].a.rotation)[r]
        });
        let sv = axes.svd(false, false).singular_values;
        let mut s: Vec<f64> = sv.iter().copied().collect();
        s.sort_by(|a, b| b.total_cmp(a));
        s.resize(3, 0.0);
        let largest = s[0].max(1e-12);
        Self {
            max_rotation_deg: motions
                .iter()
                .map(|m| m.a.rotation.angle().to_degrees())
                .fold(0.0, f64::max),
            second_axis: s[1] / largest,
            third_axis: s[2] / largest,
        }
    }
}

/// Why `X` could not be solved for.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    /// Too few motions.
    #[error("{got} usable views besides the first; at least {need} are needed")]
    TooFewMotions {
        /// Motions given.
        got: usize,
        /// Motions needed.
        need: usize,
    },
    /// The motions turn about one axis only (or hardly turn).
    #[error("the motions do not determine the hand-eye transform: the largest turn is {:.1}° and the second rotation axis carries {:.2} of the first (at least 5° and 0.2 needed): turn about another axis too", .0.max_rotation_deg, .0.second_axis)]
    IllConditioned(Conditioning),
}

/// Motions needed at the least (two non-parallel rotations determine `X`; more average the
/// registration noise down).
pub const MIN_MOTIONS: usize = 3;
/// The least rotation (degrees) and axis spread a motion set needs.
const MIN_ROTATION_DEG: f64 = 5.0;
const MIN_SECOND_AXIS: f64 = 0.2;

/// Park and Martin's closed form for `X`.
pub fn park_martin(motions: &[Motion]) -> Isometry3<f64> {
    let mut h = Matrix3::zeros();
    for m in motions {
        h += log_rotation(&m.b.rotation) * log_rotation(&m.a.rotation).transpose();
    }
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u.expect("u asked for"), svd.v_t.expect("v_t asked for"));
    let v = v_t.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let r = v * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * u.transpose();
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    // (R_A − I)·t = R_X·t_B − t_A, stacked.
    let n = motions.len();
    let mut lhs = DMatrix::zeros(3 * n, 3);
    let mut rhs = DVector::zeros(3 * n);
    for (i, m) in motions.iter().enumerate() {
        let ra = m.a.rotation.to_rotation_matrix().into_inner() - Matrix3::identity();
        lhs.view_mut((3 * i, 0), (3, 3)).copy_from(&ra);
        let b = rotation * m.b.translation.vector - m.a.translation.vector;
        rhs.rows_mut(3 * i, 3).copy_from(&b);
    }
    let t = lhs
        .svd(true, true)
        .solve(&rhs, 1e-12)
        .unwrap_or_else(|_| DVector::zeros(3));
    Isometry3::from_parts(Vector3::new(t[0], t[1], t[2]).into(), rotation)
}

/// `x` refined by Gauss–Newton over every pair of views (the first view's motion is the
/// identity), a radian of rotation residual weighing as 0.4 m of translation (the
/// registrations' rotation and translation noise in that ratio).
pub fn refine(motions: &[Motion], x: &Isometry3<f64>) -> Isometry3<f64> {
    let mut views = vec![Motion {
        a: Isometry3::identity(),
        b: Isometry3::identity(),
    }];
    views.extend_from_slice(motions);
    let mut pairs = Vec::new();
    for i in 0..views.len() {
        for j in i + 1..views.len() {
            pairs.push(Motion {
                a: views[i].a.inverse() * views[j].a,
                b: views[i].b.inverse() * views[j].b,
            });
        }
    }
    refine_pairs(&pairs, x)
}

/// `x` refined by Gauss–Newton so that every pair's `A·X = X·B` holds as well as it can: the
/// pairs as given, each its own measurement (a view registered against another, or composed
/// from two views' motions).
pub fn refine_pairs(pairs: &[Motion], x: &Isometry3<f64>) -> Isometry3<f64> {
    let mut x = *x;
    for _ in 0..REFINE_ITERATIONS {
        let r = stacked_residual(pairs, &x);
        let mut jacobian = DMatrix::zeros(r.len(), 6);
        let h = 1e-7;
        for k in 0..6 {
            let mut step = Vector6::zeros();
            step[k] = h;
            let moved = stacked_residual(pairs, &(x * exp(&step)));
            jacobian.set_column(k, &((moved - &r) / h));
        }
        let Ok(delta) = jacobian.svd(true, true).solve(&(-&r), 1e-12) else {
            break;
        };
        let delta = Vector6::from_iterator(delta.iter().copied());
        x *= exp(&delta);
        if delta.norm() < 1e-12 {
            break;
        }
    }
    x
}

/// `x` refined over `pairs` measured directly, then again without the pairs whose residual
/// lies beyond three times the median and `floor` (a registration that settled in a wrong
/// minimum); the solution and how many pairs it left out.
pub fn refine_measured(
    pairs: &[Motion],
    x: &Isometry3<f64>,
    floor: Residual,
) -> (Isometry3<f64>, usize) {
    let first = refine_pairs(pairs, x);
    let found = residuals(pairs, &first);
    let median = median_residual(&found);
    let (mm, deg) = (3.0 * median.mm + floor.mm, 3.0 * median.deg + floor.deg);
    let kept: Vec<Motion> = pairs
        .iter()
        .zip(&found)
        .filter(|(_, r)| r.mm <= mm && r.deg <= deg)
        .map(|(p, _)| *p)
        .collect();
    let left_out = pairs.len() - kept.len();
    if left_out == 0 || kept.len() < MIN_MOTIONS {
        return (first, 0);
    }
    (refine_pairs(&kept, &first), left_out)
}

/// The median translation and, on its own, the median rotation of `found` (zero when empty).
pub fn median_residual(found: &[Residual]) -> Residual {
    let median = |f: fn(&Residual) -> f64| {
        let mut v: Vec<f64> = found.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    };
    Residual {
        mm: median(|r| r.mm),
        deg: median(|r| r.deg),
    }
}

/// `A·X` against `X·B` for each motion.
pub fn residuals(motions: &[Motion], x: &Isometry3<f64>) -> Vec<Residual> {
    motions
        .iter()
        .map(|m| {
            let e = (m.a * x).inverse() * (x * m.b);
            Residual {
                mm: e.translation.vector.norm() * 1e3,
                deg: e.rotation.angle().to_degrees(),
            }
        })
        .collect()
}

/// `X` from `motions`: the closed form and its refinement, or why the motions cannot give it.
pub fn solve(motions: &[Motion]) -> Result<(Isometry3<f64>, Isometry3<f64>), SolveError> {
    if motions.len() < MIN_MOTIONS {
        return Err(SolveError::TooFewMotions {
            got: motions.len(),
            need: MIN_MOTIONS,
        });
    }
    let conditioning = Conditioning::of(motions);
    if conditioning.max_rotation_deg < MIN_ROTATION_DEG
        || conditioning.second_axis < MIN_SECOND_AXIS
    {
        return Err(SolveError::IllConditioned(conditioning));
    }
    let closed = park_martin(motions);
    Ok((closed, refine(motions, &closed)))
}

/// Each pair's `(A·X)⁻¹·X·B` as 6 numbers (translation in m, rotation vector in weighted m).
fn stacked_residual(pairs: &[Motion], x: &Isometry3<f64>) -> DVector<f64> {
    let mut r = DVector::zeros(6 * pairs.len());
    for (i, m) in pairs.iter().enumerate() {
        let e = (m.a * x).inverse() * (x * m.b);
        r.rows_mut(6 * i, 3).copy_from(&e.translation.vector);
        r.rows_mut(6 * i + 3, 3)
            .copy_from(&(log_rotation(&e.rotation) * METRES_PER_RADIAN));
    }
    r
}

/// The rotation vector of `q`.
fn log_rotation(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    q.scaled_axis()
}

/// A small motion: translation `v[0..3]` (m), rotation vector `v[3..6]` (rad).
fn exp(v: &Vector6<f64>) -> Isometry3<f64> {
    Isometry3::new(
        Vector3::new(v[0], v[1], v[2]),
        Vector3::new(v[3], v[4], v[5]),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::rngs::SmallRng;
    use rand::{Rng, SeedableRng};

    fn truth() -> Isometry3<f64> {
        Isometry3::new(
            Vector3::new(0.07, -0.012, -0.08),
            Vector3::new(0.02, -0.3, 0.05),
        )
    }

    /// Hand motions turning about `axes` (15° each way), the camera's seen through `x`,
    /// the camera's disturbed by `noise_m` / `noise_rad`.
    fn motions(
        axes: &[Vector3<f64>],
        x: &Isometry3<f64>,
        noise: (f64, f64),
        seed: u64,
    ) -> Vec<Motion> {
        let mut rng = SmallRng::seed_from_u64(seed);
        let mut out = Vec::new();
        for (k, axis) in axes.iter().enumerate() {
            for sign in [1.0, -1.0] {
                let a = Isometry3::new(
                    Vector3::new(0.02 * sign, 0.01 * k as f64, -0.01),
                    axis.normalize() * 15f64.to_radians() * sign,
                );
                let mut jitter = || {
                    Vector3::new(
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                        rng.random_range(-1.0..1.0),
                    )
                };
                let noise = Isometry3::new(jitter() * noise.0, jitter() * noise.1);
                out.push(Motion {
                    a,
                    b: x.inverse() * a * x * noise,
                });
            }
        }
        out
    }

    fn error(got: &Isometry3<f64>, want: &Isometry3<f64>) -> (f64, f64) {
        let e = got.inverse() * want;
        (
            e.translation.vector.norm() * 1e3,
            e.rotation.angle().to_degrees(),
        )
    }

    #[test]
    fn exact_motions_give_the_transform_back() {
        let axes = [Vector3::x(), Vector3::y(), Vector3::new(1.0, 1.0, 1.0)];
        let m = motions(&axes, &truth(), (0.0, 0.0), 1);
        let (closed, refined) = solve(&m).unwrap();
        for x in [closed, refined] {
            let (mm, deg) = error(&x, &truth());
            assert!(mm < 1e-6 && deg < 1e-6, "{mm} mm {deg}°");
        }
        assert!(residuals(&m, &refined).iter().all(|r| r.mm < 1e-6));
    }

    #[test]
    fn the_refinement_stays_close_under_registration_noise() {
        let axes = [
            Vector3::x(),
            Vector3::y(),
            Vector3::z(),
            Vector3::new(1.0, -1.0, 0.0),
            Vector3::new(0.0, 1.0, 1.0),
            Vector3::new(1.0, 0.0, 1.0),
        ];
        for seed in 1..=10 {
            // Up to 0.5 mm and 0.1° per registration along each axis.
            let m = motions(&axes, &truth(), (0.5e-3, 0.1f64.to_radians()), seed);
            let (_, refined) = solve(&m).unwrap();
            let (mm, deg) = error(&refined, &truth());
            assert!(mm < 1.5 && deg < 0.3, "seed {seed}: {mm:.2} mm {deg:.3}°");
        }
    }

    #[test]
    fn motions_about_one_axis_are_refused_naming_what_to_change() {
        let m = motions(&[Vector3::z(), Vector3::z()], &truth(), (0.0, 0.0), 1);
        let e = solve(&m).unwrap_err();
        assert!(matches!(e, SolveError::IllConditioned(c) if c.second_axis < 0.01));
        assert!(e.to_string().contains("another axis"), "{e}");
        let few = motions(&[Vector3::x()], &truth(), (0.0, 0.0), 1);
        assert!(matches!(
            solve(&few),
            Err(SolveError::TooFewMotions { got: 2, .. })
        ));
    }
}
