//! Generalized-ICP (Segal et al. 2009) for object-sized clouds, in the small_gicp recipe:
//! plane-regularised covariances from k neighbours (`cloud.rs`), the cost
//! `Σ rᵀ (C_t + R C_s Rᵀ)⁻¹ r` linearised on SE(3) with `T ← T·exp(δ)` (`factor.rs`),
//! Levenberg–Marquardt (`optimizer.rs`), correspondences re-searched every iteration and
//! rejected beyond a distance, convergence on the update's size (`termination.rs`), the
//! run's result and score (`result.rs`) — one file each, as small_gicp splits them — and
//! the update kept out of directions the target cannot show (`degeneracy.rs`).
//!
//! A [`PreparedCloud`] holds a cloud's kd-tree (kiddo) and covariances; the keyframe side is
//! prepared once per subtask and reused for every live frame.

mod cloud;
mod degeneracy;
mod factor;
mod optimizer;
mod result;
mod termination;

use nalgebra::{Isometry3, Vector3};
use osil_shared::field::{count_in_range, in_range, FieldError};
use serde::{Deserialize, Serialize};

pub use cloud::{covariance, smallest_eigenvector, PreparedCloud};
use factor::{linearise, Correspondences};
use optimizer::LevenbergMarquardt;
pub use result::{score_near, GicpResult};

/// The default [`GicpParams::degenerate_ratio`]. Over one trial of each task (seed 2, every
/// registration of ≥ 500 points) the weaker tilt measured 3.6e-4 to 6.0e-3 of the strongest
/// curvature on the lying screwdriver (its roll: noise only), and 0.045 to 0.55 on everything
/// else (strawberries lowest, blocks and the button highest).
const DEGENERATE_RATIO: f64 = 0.02;

/// The smallest cloud GICP accepts (covariances need neighbours).
pub const MIN_POINTS: usize = 30;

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
    /// Tilts (with the vertical known) the surface shows with less than this fraction of its
    /// strongest curvature are left as the start had them (a lying cylinder's turn about its
    /// axis); 0 = off.
    pub degenerate_ratio: f64,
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
            degenerate_ratio: DEGENERATE_RATIO,
        }
    }
}

impl GicpParams {
    /// A neighbourhood covariances can be fitted on, positive distances, an iteration.
    pub(crate) fn check(&self) -> Result<(), FieldError> {
        count_in_range("neighbours", self.neighbours, 3, 100)?;
        count_in_range("max_iterations", self.max_iterations, 1, 1000)?;
        in_range(
            "max_correspondence_m",
            self.max_correspondence_m,
            1e-4,
            1.0,
            " m",
        )?;
        in_range("inlier_m", self.inlier_m, 1e-5, 0.1, " m")?;
        in_range("degenerate_ratio", self.degenerate_ratio, 0.0, 0.5, "")?;
        in_range(
            "translation_eps_m",
            self.translation_eps_m,
            1e-9,
            0.01,
            " m",
        )?;
        in_range("rotation_eps_rad", self.rotation_eps_rad, 1e-9, 0.1, " rad")
    }
}

/// The update directions GICP may take on the source points `indices` with the vertical
/// `up` known (`degeneracy.rs`); `None`: all of them.
fn allowed_directions(
    source: &PreparedCloud,
    indices: &[usize],
    up: &Vector3<f64>,
    params: &GicpParams,
) -> Option<nalgebra::Matrix6xX<f64>> {
    if params.degenerate_ratio <= 0.0 {
        return None;
    }
    let (points, normals): (Vec<_>, Vec<_>) = indices
        .iter()
        .map(|&i| (source.point(i), source.normal(i)))
        .unzip();
    degeneracy::allowed(&points, &normals, up, params.degenerate_ratio)
}

/// Aligns `source` onto `target` from `init`, using the source points in `subset` (all if
/// `None`); `warm` gives each of those points' correspondence from a previous run near `init`
/// (else the first iteration searches the tree); `up`, the vertical in the source frame when
/// known, lets tilts the surface cannot show keep `init`'s (`degeneracy.rs`). The result's
/// transform maps source points into the target's frame.
pub fn align(
    source: &PreparedCloud,
    target: &PreparedCloud,
    init: &Isometry3<f64>,
    params: &GicpParams,
    subset: Option<&[usize]>,
    warm: Option<&[usize]>,
    up: Option<&Vector3<f64>>,
) -> GicpResult {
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
    let mut t = *init;
    let mut optimizer = LevenbergMarquardt::new();
    let allowed = up.and_then(|up| allowed_directions(source, indices, up, params));
    let mut pairs = Vec::with_capacity(indices.len());
    let end = |t, iterations, converged, matches| GicpResult {
        t_target_source: t,
        iterations,
        converged,
        matches,
    };
    for iteration in 1..=params.max_iterations {
        // 1. Correspondences and the linearised cost at the current transform.
        let correspondences = Correspondences {
            indices,
            matches: &mut matches,
            search_tree,
            max_d2: params.max_correspondence_m * params.max_correspondence_m,
        };
        let lin = linearise(source, target, &t, correspondences, pairs);
        if lin.pairs.len() < 6 {
            return end(t, iteration, false, matches);
        }
        // 2. A damped step that lowers the cost; none: a minimum for these correspondences.
        let Some(step) = optimizer.step(&lin, &t, allowed.as_ref()) else {
            return end(t, iteration, true, matches);
        };
        // 3. Take it; stop once it is small or creeping.
        t = step.next;
        search_tree = termination::research_after(&step);
        if termination::converged(&step, params) {
            return end(t, iteration, true, matches);
        }
        pairs = lin.pairs;
    }
    end(t, params.max_iterations, false, matches)
}
