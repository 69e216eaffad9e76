//! Generalized-ICP (Segal et al. 2009) for object-sized clouds, in the small_gicp recipe:
//! plane-regularised covariances from k neighbours (eigenvalues replaced by 1e-3, 1, 1), the
//! cost `Σ rᵀ (C_t + R C_s Rᵀ)⁻¹ r`, Levenberg–Marquardt on SE(3) with `T ← T·exp(δ)`,
//! correspondences re-searched every iteration and rejected beyond a distance, convergence on
//! the update's size.
//!
//! A [`PreparedCloud`] holds a cloud's kd-tree (kiddo) and covariances; the keyframe side is
//! prepared once per subtask and reused for every live frame.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{
    Isometry3, Matrix3, Matrix6, Point3, SymmetricEigen, UnitQuaternion, Vector3, Vector6,
};
use osil_shared::se3::skew;
use serde::{Deserialize, Serialize};

/// GICP settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GicpParams {
    /// Neighbours per covariance (small_gicp: 20 beats 10 on objects).
    pub neighbours: usize,
    /// Correspondences farther apart than this are ignored (m).
    pub max_correspondence_m: f64,
    /// Iteration cap.
    pub max_iterations: usize,
    /// Converged when the update moves less than this (m) …
    pub translation_eps_m: f64,
    /// … and turns less than this (rad). 0.01° — small_gicp's 0.1° quits early on small objects.
    pub rotation_eps_rad: f64,
    /// A point within this distance of its correspondence is an inlier (fitness, RMSE).
    pub inlier_m: f64,
}

impl Default for GicpParams {
    fn default() -> Self {
        Self {
            neighbours: 20,
            max_correspondence_m: 0.02,
            max_iterations: 40,
            translation_eps_m: 1e-4,
            rotation_eps_rad: 0.01f64.to_radians(),
            inlier_m: 0.003,
        }
    }
}

/// A cloud ready to be searched: kd-tree plus per-point covariances.
pub struct PreparedCloud {
    points: Vec<[f64; 3]>,
    tree: ImmutableKdTree<f64, 3>,
    covariances: Vec<Matrix3<f64>>,
}

/// The smallest cloud GICP accepts (covariances need neighbours).
pub const MIN_POINTS: usize = 30;

impl PreparedCloud {
    /// Builds the tree and the plane-regularised covariances (`points.len() ≥ MIN_POINTS`).
    pub fn new(points: &[Point3<f64>], neighbours: usize) -> Self {
        let points: Vec<[f64; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
        let tree = ImmutableKdTree::new_from_slice(&points);
        let k = std::num::NonZero::new(neighbours.clamp(3, points.len().max(3))).expect("k ≥ 3");
        let covariances = points
            .iter()
            .map(|q| {
                let nn = tree.nearest_n::<SquaredEuclidean>(q, k);
                let n = nn.len() as f64;
                let mean = nn.iter().fold(Vector3::zeros(), |a, m| {
                    a + Vector3::from(points[m.item as usize])
                }) / n;
                let cov = nn.iter().fold(Matrix3::zeros(), |a, m| {
                    let d = Vector3::from(points[m.item as usize]) - mean;
                    a + d * d.transpose()
                }) / n;
                regularise(&cov)
            })
            .collect();
        Self {
            points,
            tree,
            covariances,
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the cloud is empty.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Point `i`.
    pub fn point(&self, i: usize) -> Vector3<f64> {
        Vector3::from(self.points[i])
    }

    /// Nearest point to `q`: (index, squared distance).
    pub fn nearest(&self, q: &Vector3<f64>) -> (usize, f64) {
        let nn = self.tree.nearest_one::<SquaredEuclidean>(&[q.x, q.y, q.z]);
        (nn.item as usize, nn.distance)
    }
}

/// Replaces the covariance's eigenvalues by (1e-3, 1, 1): a unit-scale plane model.
fn regularise(cov: &Matrix3<f64>) -> Matrix3<f64> {
    let eig = SymmetricEigen::new(*cov);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let mut out = Matrix3::zeros();
    for (rank, &i) in order.iter().enumerate() {
        let v = eig.eigenvectors.column(i);
        let lambda = if rank == 0 { 1e-3 } else { 1.0 };
        out += lambda * v * v.transpose();
    }
    out
}

/// The outcome of one GICP run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GicpResult {
    /// Maps source points onto the target.
    pub transform: Isometry3<f64>,
    /// Iterations run.
    pub iterations: usize,
    /// Whether the update fell below the thresholds.
    pub converged: bool,
}

/// How well `transform` maps the source onto the target: (inlier fraction, RMSE of inliers).
pub fn score(
    source: &PreparedCloud,
    target: &PreparedCloud,
    transform: &Isometry3<f64>,
    inlier_m: f64,
) -> (f64, f64) {
    let limit = inlier_m * inlier_m;
    let (mut inliers, mut sum) = (0usize, 0.0);
    for i in 0..source.len() {
        let (_, d2) = target.nearest(&(transform * Point3::from(source.point(i))).coords);
        if d2 <= limit {
            inliers += 1;
            sum += d2;
        }
    }
    let fitness = inliers as f64 / source.len().max(1) as f64;
    (
        fitness,
        if inliers > 0 {
            (sum / inliers as f64).sqrt()
        } else {
            f64::INFINITY
        },
    )
}

struct Pair {
    source: Vector3<f64>,
    target: Vector3<f64>,
    information: Matrix3<f64>,
}

fn cost(pairs: &[Pair], t: &Isometry3<f64>) -> f64 {
    pairs
        .iter()
        .map(|p| {
            let r = p.target - (t.rotation * p.source + t.translation.vector);
            r.dot(&(p.information * r))
        })
        .sum()
}

/// Aligns `source` onto `target` from `init`, using the source points in `subset` (all if
/// `None`). Returns the transform mapping source points into the target's frame.
pub fn align(
    source: &PreparedCloud,
    target: &PreparedCloud,
    init: &Isometry3<f64>,
    params: &GicpParams,
    subset: Option<&[usize]>,
) -> GicpResult {
    let max_d2 = params.max_correspondence_m * params.max_correspondence_m;
    let mut t = *init;
    let mut lambda = 1e-4;
    let mut pairs: Vec<Pair> = Vec::with_capacity(subset.map_or(source.len(), <[usize]>::len));
    let all: Vec<usize>;
    let indices = match subset {
        Some(s) => s,
        None => {
            all = (0..source.len()).collect();
            &all
        }
    };
    for iteration in 1..=params.max_iterations {
        pairs.clear();
        let r = t.rotation.to_rotation_matrix();
        let (mut h, mut b) = (Matrix6::<f64>::zeros(), Vector6::<f64>::zeros());
        for &i in indices {
            let s = source.point(i);
            let q = r * s + t.translation.vector;
            let (j, d2) = target.nearest(&q);
            if d2 > max_d2 {
                continue;
            }
            let combined =
                target.covariances[j] + r.matrix() * source.covariances[i] * r.matrix().transpose();
            let Some(information) = combined.try_inverse() else {
                continue;
            };
            let residual = target.point(j) - q;
            // r(δ) = r + R[s]×·ω − R·v for T·exp(δ), δ = (ω, v).
            let mut jac = nalgebra::Matrix3x6::<f64>::zeros();
            jac.fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&(r.matrix() * skew(&s)));
            jac.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-r.matrix()));
            let jt_info = jac.transpose() * information;
            h += jt_info * jac;
            b += jt_info * residual;
            pairs.push(Pair {
                source: s,
                target: target.point(j),
                information,
            });
        }
        if pairs.len() < 6 {
            return GicpResult {
                transform: t,
                iterations: iteration,
                converged: false,
            };
        }
        let current = cost(&pairs, &t);
        let mut accepted = None;
        for _ in 0..6 {
            let damped = h + Matrix6::identity() * (lambda * h.diagonal().max());
            let Some(delta) = damped.cholesky().map(|c| c.solve(&(-b))) else {
                lambda *= 10.0;
                continue;
            };
            let (w, v) = (
                delta.fixed_rows::<3>(0).into_owned(),
                delta.fixed_rows::<3>(3).into_owned(),
            );
            let candidate =
                t * Isometry3::from_parts(v.into(), UnitQuaternion::from_scaled_axis(w));
            if cost(&pairs, &candidate) <= current {
                lambda = (lambda / 10.0).max(1e-9);
                accepted = Some((candidate, w.norm(), v.norm()));
                break;
            }
            lambda *= 10.0;
        }
        let Some((next, dw, dv)) = accepted else {
            // No step lowers the cost: a minimum for these correspondences.
            return GicpResult {
                transform: t,
                iterations: iteration,
                converged: true,
            };
        };
        t = next;
        if dw < params.rotation_eps_rad && dv < params.translation_eps_m {
            return GicpResult {
                transform: t,
                iterations: iteration,
                converged: true,
            };
        }
    }
    GicpResult {
        transform: t,
        iterations: params.max_iterations,
        converged: false,
    }
}
