//! Generalized-ICP (Segal et al. 2009) for object-sized clouds, in the small_gicp recipe:
//! plane-regularised covariances from k neighbours (eigenvalues replaced by 1e-3, 1, 1), the
//! cost `Σ rᵀ (C_t + R C_s Rᵀ)⁻¹ r`, Levenberg–Marquardt on SE(3) with `T ← T·exp(δ)`,
//! correspondences re-searched every iteration and rejected beyond a distance, convergence on
//! the update's size.
//!
//! A [`PreparedCloud`] holds a cloud's kd-tree (kiddo) and covariances; the keyframe side is
//! prepared once per subtask and reused for every live frame.

use kiddo::{KdTree, SquaredEuclidean};
use std::ops::{AddAssign, SubAssign};

use nalgebra::{Isometry3, Matrix3, Matrix6, Point3, UnitQuaternion, Vector3, Vector6};
use osil_shared::se3::skew;

use super::neighbours::knn_all;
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
    tree: KdTree<f64, 3>,
    covariances: Vec<Matrix3<f64>>,
    /// Each point's k nearest neighbours (flattened, `k` per point): the graph that warm-started
    /// correspondence searches walk.
    graph: Vec<u32>,
    k: usize,
}

/// Most steps a warm-started correspondence search walks.
const MAX_GRAPH_STEPS: usize = 16;
/// After an update larger than this (m, rad), correspondences are searched in the tree again.
const LARGE_STEP: (f64, f64) = (0.01, 0.1);

/// A step lowering the cost by less than this fraction …
const CREEP_GAIN: f64 = 1e-4;
/// … while under this many times the stop thresholds ends the run as converged.
const CREEP_STEPS: f64 = 10.0;

/// The smallest cloud GICP accepts (covariances need neighbours).
pub const MIN_POINTS: usize = 30;

impl PreparedCloud {
    /// Builds the tree and the plane-regularised covariances from each point's `neighbours`
    /// nearest points (`points.len() ≥ MIN_POINTS`).
    pub fn new(points: &[Point3<f64>], neighbours: usize) -> Self {
        let points: Vec<[f64; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
        let tree = build_tree(&points);
        let k = neighbours.max(3).min(points.len().max(1));
        let graph = knn_all(&points, &tree, k);
        let covariances = graph
            .chunks(k)
            .map(|nn| {
                regularise(&covariance(
                    nn.iter().map(|&j| Vector3::from(points[j as usize])),
                ))
            })
            .collect();
        Self {
            points,
            tree,
            covariances,
            graph,
            k,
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

    /// Nearest point to `q` found by walking the neighbour graph downhill from point `start`:
    /// exact when `q` moved little since `start` was its nearest point, at a fraction of a
    /// tree query's cost. (index, squared distance).
    pub fn nearest_from(&self, q: &Vector3<f64>, start: usize) -> (usize, f64) {
        let d2 = |i: usize| (Vector3::from(self.points[i]) - q).norm_squared();
        let (mut best, mut best_d2) = (start, d2(start));
        for _ in 0..MAX_GRAPH_STEPS {
            let here = best;
            for &n in &self.graph[here * self.k..(here + 1) * self.k] {
                let d = d2(n as usize);
                if d < best_d2 {
                    (best, best_d2) = (n as usize, d);
                }
            }
            if best == here {
                break;
            }
        }
        (best, best_d2)
    }

    /// Nearest point to `q`: (index, squared distance).
    pub fn nearest(&self, q: &Vector3<f64>) -> (usize, f64) {
        let nn = self.tree.nearest_one::<SquaredEuclidean>(&[q.x, q.y, q.z]);
        (nn.item as usize, nn.distance)
    }
}

/// kiddo's mutable (bucketed) tree answers these queries about twice as fast as its
/// immutable one on object-sized clouds (measured: 0.39 vs 0.77 µs per nearest point).
fn build_tree(points: &[[f64; 3]]) -> KdTree<f64, 3> {
    let mut tree: KdTree<f64, 3> = KdTree::with_capacity(points.len());
    for (i, p) in points.iter().enumerate() {
        tree.add(p, i as u64);
    }
    tree
}

/// Covariance of a set of points.
pub fn covariance(points: impl Iterator<Item = Vector3<f64>> + Clone) -> Matrix3<f64> {
    let (sum, n) = points
        .clone()
        .fold((Vector3::zeros(), 0usize), |(s, n), p| (s + p, n + 1));
    let mean = sum / n.max(1) as f64;
    points.fold(Matrix3::zeros(), |a, p| {
        let d = p - mean;
        a + d * d.transpose()
    }) / n.max(1) as f64
}

/// Replaces the covariance's eigenvalues by (1e-3, 1, 1): a unit-scale plane model,
/// `I − (1 − 1e-3)·n·nᵀ` with `n` the eigenvector of the smallest eigenvalue.
fn regularise(cov: &Matrix3<f64>) -> Matrix3<f64> {
    let n = smallest_eigenvector(cov);
    Matrix3::identity() - (1.0 - 1e-3) * n * n.transpose()
}

/// The unit eigenvector of a symmetric 3×3 matrix's smallest eigenvalue, in closed form
/// (trigonometric eigenvalues, then the null space of `A − λI` by cross products).
pub fn smallest_eigenvector(a: &Matrix3<f64>) -> Vector3<f64> {
    let p1 = a[(0, 1)].powi(2) + a[(0, 2)].powi(2) + a[(1, 2)].powi(2);
    let q = a.trace() / 3.0;
    let p2 = (a[(0, 0)] - q).powi(2) + (a[(1, 1)] - q).powi(2) + (a[(2, 2)] - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    if p < 1e-15 {
        return Vector3::z(); // isotropic: every direction is an eigenvector
    }
    let b = (a - Matrix3::identity() * q) / p;
    let r = (b.determinant() / 2.0).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    let lambda = q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
    let m = a - Matrix3::identity() * lambda;
    let (r0, r1, r2) = (
        m.row(0).transpose(),
        m.row(1).transpose(),
        m.row(2).transpose(),
    );
    let candidates = [r0.cross(&r1), r0.cross(&r2), r1.cross(&r2)];
    let best = candidates
        .iter()
        .max_by(|x, y| x.norm_squared().total_cmp(&y.norm_squared()))
        .expect("three candidates");
    if best.norm_squared() > 1e-30 {
        return best.normalize();
    }
    // Two equal smallest eigenvalues: any vector orthogonal to the remaining row will do.
    let row = [r0, r1, r2]
        .into_iter()
        .max_by(|x, y| x.norm_squared().total_cmp(&y.norm_squared()))
        .expect("three rows");
    let other = if row.x.abs() < 0.9 * row.norm() {
        Vector3::x()
    } else {
        Vector3::y()
    };
    row.cross(&other).normalize()
}

/// The outcome of one GICP run.
#[derive(Debug, Clone, PartialEq)]
pub struct GicpResult {
    /// Maps source points onto the target.
    pub transform: Isometry3<f64>,
    /// Iterations run.
    pub iterations: usize,
    /// Whether the update fell below the thresholds.
    pub converged: bool,
    /// The last correspondence of each source point used (a warm start for the next run).
    pub matches: Vec<usize>,
}

/// How well `transform` maps the source onto the target: (inlier fraction, RMSE of inliers),
/// each point's correspondence walked on the neighbour graph from `matches` (a run's final
/// ones).
pub fn score_near(
    source: &PreparedCloud,
    target: &PreparedCloud,
    transform: &Isometry3<f64>,
    inlier_m: f64,
    matches: &[usize],
) -> (f64, f64) {
    let limit = inlier_m * inlier_m;
    let (mut inliers, mut sum) = (0usize, 0.0);
    for (i, &m) in matches.iter().enumerate().take(source.len()) {
        let (_, d2) = target.nearest_from(&(transform * Point3::from(source.point(i))).coords, m);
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
    /// `(Rᵀ·C_t·R + C_s)⁻¹` at the linearisation point, in the source frame.
    information: Matrix3<f64>,
}

/// The cost of `t` on fixed pairs whose information matrices live in the frame of the
/// source at rotation `frame` (the linearisation point).
fn cost(pairs: &[Pair], t: &Isometry3<f64>, frame: &nalgebra::Rotation3<f64>) -> f64 {
    let rt = frame.matrix().transpose();
    pairs
        .iter()
        .map(|p| {
            let r = rt * (p.target - (t.rotation * p.source + t.translation.vector));
            r.dot(&(p.information * r))
        })
        .sum()
}

/// Aligns `source` onto `target` from `init`, using the source points in `subset` (all if
/// `None`); `warm` gives each of those points' correspondence from a previous run near `init`
/// (else the first iteration searches the tree). Returns the transform mapping source points into the target's frame.
pub fn align(
    source: &PreparedCloud,
    target: &PreparedCloud,
    init: &Isometry3<f64>,
    params: &GicpParams,
    subset: Option<&[usize]>,
    warm: Option<&[usize]>,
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
    // Each source point's last correspondence, from which the next search walks the graph.
    let (mut matches, mut search_tree) = match warm {
        Some(w) if w.len() == indices.len() => (w.to_vec(), false),
        _ => (vec![0usize; indices.len()], true),
    };
    for iteration in 1..=params.max_iterations {
        pairs.clear();
        let r = t.rotation.to_rotation_matrix();
        let (mut h, mut b) = (Matrix6::<f64>::zeros(), Vector6::<f64>::zeros());
        let mut current = 0.0;
        for (slot, &i) in indices.iter().enumerate() {
            let s = source.point(i);
            let q = r * s + t.translation.vector;
            let (j, d2) = if search_tree {
                target.nearest(&q)
            } else {
                target.nearest_from(&q, matches[slot])
            };
            matches[slot] = j;
            if d2 > max_d2 {
                continue;
            }
            // Linearised in the source frame: with r' = Rᵀ·r and M' = (Rᵀ·C_t·R + C_s)⁻¹,
            // r'(δ) = r' + [s]×·ω − v for T·exp(δ), δ = (ω, v), and rᵀ·M·r = r'ᵀ·M'·r'.
            let rt = r.matrix().transpose();
            let combined = rt * target.covariances[j] * r.matrix() + source.covariances[i];
            let Some(information) = combined.try_inverse() else {
                continue;
            };
            let residual = rt * (target.point(j) - q);
            let sk = skew(&s);
            let m_sk = information * sk;
            let m_r = information * residual;
            current += residual.dot(&m_r);
            let mut block = |row: usize, col: usize, m: &Matrix3<f64>| {
                let mut view = h.fixed_view_mut::<3, 3>(row, col);
                view += m;
            };
            block(0, 0, &(-(sk * m_sk)));
            block(0, 3, &(-m_sk.transpose()));
            block(3, 0, &(-m_sk));
            block(3, 3, &information);
            b.fixed_rows_mut::<3>(0).add_assign(&m_r.cross(&s));
            b.fixed_rows_mut::<3>(3).sub_assign(&m_r);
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
                matches,
            };
        }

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
            let next_cost = cost(&pairs, &candidate, &r);
            if next_cost <= current {
                lambda = (lambda / 10.0).max(1e-9);
                accepted = Some((
                    candidate,
                    w.norm(),
                    v.norm(),
                    (current - next_cost) / current.max(1e-300),
                ));
                break;
            }
            lambda *= 10.0;
        }
        let Some((next, dw, dv, gain)) = accepted else {
            // No step lowers the cost: a minimum for these correspondences.
            return GicpResult {
                transform: t,
                iterations: iteration,
                converged: true,
                matches,
            };
        };
        t = next;
        search_tree = dv > LARGE_STEP.0 || dw > LARGE_STEP.1;
        let small = dw < params.rotation_eps_rad && dv < params.translation_eps_m;
        // Creeping along a direction the cost does not see (a cylinder's axis, a plane's
        // extent): steps a few times the thresholds that no longer lower the cost.
        let creeping = gain < CREEP_GAIN
            && dw < CREEP_STEPS * params.rotation_eps_rad
            && dv < CREEP_STEPS * params.translation_eps_m;
        if small || creeping {
            return GicpResult {
                transform: t,
                iterations: iteration,
                converged: true,
                matches,
            };
        }
    }
    GicpResult {
        transform: t,
        iterations: params.max_iterations,
        converged: false,
        matches,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::SymmetricEigen;
    use rand::rngs::SmallRng;
    use rand::{Rng, SeedableRng};

    #[test]
    fn closed_form_smallest_eigenvector_matches_the_iterative_one() {
        let mut rng = SmallRng::seed_from_u64(1);
        let mut next = || rng.random::<f64>() - 0.5;
        for _ in 0..500 {
            let m = Matrix3::from_fn(|_, _| next());
            // Plane-like covariances (one small eigenvalue) as GICP sees them, and general ones.
            let flat = Matrix3::from_diagonal(&Vector3::new(1.0, 0.8, 1e-4 * next().abs()));
            for a in [m * m.transpose(), m * flat * m.transpose()] {
                let eig = SymmetricEigen::new(a);
                let i = eig.eigenvalues.imin();
                let expected = eig.eigenvectors.column(i).into_owned();
                let got = smallest_eigenvector(&a);
                assert!(
                    got.dot(&expected).abs() > 1.0 - 1e-6,
                    "{a}: {got} vs {expected}"
                );
            }
        }
        assert!(
            smallest_eigenvector(&Matrix3::from_diagonal(&Vector3::new(2.0, 1.0, 3.0)))
                .dot(&Vector3::y())
                .abs()
                > 0.999999
        );
    }
}
