//! The clouds GICP registers: each point's kd-tree neighbours, its plane-regularised
//! covariance (small_gicp's recipe: eigenvalues replaced by 1e-3, 1, 1), and the neighbour
//! graph that warm-started correspondence searches walk.

use kiddo::{KdTree, SquaredEuclidean};
use nalgebra::{Matrix3, Point3, Vector3};

use crate::register::neighbours::knn_all;

/// A cloud ready to be searched: kd-tree plus per-point covariances.
pub struct PreparedCloud {
    points: Vec<[f64; 3]>,
    tree: KdTree<f64, 3>,
    pub(super) covariances: Vec<Matrix3<f64>>,
    /// Each point's k nearest neighbours (flattened, `k` per point): the graph that warm-started
    /// correspondence searches walk.
    graph: Vec<u32>,
    k: usize,
}

/// Most steps a warm-started correspondence search walks.
const MAX_GRAPH_STEPS: usize = 16;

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

    /// Point `i`'s surface normal (unit; the direction its plane-regularised covariance is
    /// thinnest in, up to sign).
    pub fn normal(&self, i: usize) -> Vector3<f64> {
        smallest_eigenvector(&self.covariances[i])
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
