//! GICP's optimiser: Levenberg–Marquardt on the normal equations, the damping adapted per
//! step (÷10 after a step that lowers the cost, ×10 after one that does not).

use nalgebra::{DMatrix, Isometry3, Matrix6, Matrix6xX, UnitQuaternion, Vector6};

use super::factor::Linearisation;

/// Damped solves tried per iteration before it gives up on lowering the cost.
const ATTEMPTS: usize = 6;

/// An accepted step.
pub(super) struct Step {
    /// The transform after it.
    pub next: Isometry3<f64>,
    /// Its rotation (rad).
    pub rotation_rad: f64,
    /// Its translation (m).
    pub translation_m: f64,
    /// The fraction of the cost it removed.
    pub gain: f64,
}

/// Levenberg–Marquardt's state across iterations: the damping.
pub(super) struct LevenbergMarquardt {
    lambda: f64,
}

impl LevenbergMarquardt {
    /// Starts with small damping (close to Gauss–Newton).
    pub fn new() -> Self {
        Self { lambda: 1e-4 }
    }

    /// The step from `t` that lowers `lin`'s cost, if a damping within [`ATTEMPTS`] finds
    /// one (none: `t` is a minimum for these correspondences); solved within the span of
    /// `allowed`'s columns when given (the directions the target can show, see
    /// `degeneracy.rs`).
    pub fn step(
        &mut self,
        lin: &Linearisation,
        t: &Isometry3<f64>,
        allowed: Option<&Matrix6xX<f64>>,
    ) -> Option<Step> {
        for _ in 0..ATTEMPTS {
            let Some(delta) = self.solve(lin, allowed) else {
                self.lambda *= 10.0;
                continue;
            };
            let (w, v) = (
                delta.fixed_rows::<3>(0).into_owned(),
                delta.fixed_rows::<3>(3).into_owned(),
            );
            let candidate =
                t * Isometry3::from_parts(v.into(), UnitQuaternion::from_scaled_axis(w));
            let next_cost = lin.cost_at(&candidate);
            if next_cost <= lin.cost {
                self.lambda = (self.lambda / 10.0).max(1e-9);
                return Some(Step {
                    next: candidate,
                    rotation_rad: w.norm(),
                    translation_m: v.norm(),
                    gain: (lin.cost - next_cost) / lin.cost.max(1e-300),
                });
            }
            self.lambda *= 10.0;
        }
        None
    }

    /// The damped Gauss–Newton update, within the span of `allowed` when given.
    fn solve(&self, lin: &Linearisation, allowed: Option<&Matrix6xX<f64>>) -> Option<Vector6<f64>> {
        match allowed {
            None => {
                let damped = lin.h + Matrix6::identity() * (self.lambda * lin.h.diagonal().max());
                damped.cholesky().map(|c| c.solve(&(-lin.b)))
            }
            Some(basis) => {
                let h = basis.transpose() * lin.h * basis;
                let scale = self.lambda * h.diagonal().max();
                let damped = &h + DMatrix::identity(h.nrows(), h.ncols()) * scale;
                let y = damped.cholesky()?.solve(&(-(basis.transpose() * lin.b)));
                Some(basis * y)
            }
        }
    }
}
