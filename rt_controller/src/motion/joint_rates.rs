//! The Cartesian limits a move may use where the arm stands, so that its joints keep theirs.
//!
//! The Franka turns a Cartesian command into joints (its inverse kinematics, the elbow held)
//! and checks them against the joints' own velocity, acceleration and jerk limits: with the arm
//! stretched or the wrist near its singularity, a move well inside the Cartesian limits breaks
//! them (the `cartesian_motion_generator_joint_*` reflexes). Along a straight move of direction
//! `d` (the generator's phase-synchronised path) the six joints other than the elbow turn at
//! `M·d` per unit of path, `M` the inverse of the geometric Jacobian's other six columns at the
//! commanded joints; at the highest path rate `λ` that the generator's per-axis limits allow,
//! joint `i` turns at `λ·|M_i·d|`. `M` is taken where the arm stands and where the move ends
//! (the target's joints, solved once per target from the commanded ones): a move into a
//! stretched arm is slowed from its start, not once it is there. Each derivative's limits are
//! scaled by the largest factor (at most 1) that keeps every joint within [`JOINT_SHARE`] of
//! its limit at both, in steps of [`STEP`], so that the generator replans only when the scale
//! changes a step. The shares leave room for what the straight-line model leaves out (`J̇·q̇`,
//! a path that is not straight after a correction mid-move).

use nalgebra::{Isometry3, Matrix6, UnitQuaternion, Vector3, Vector6};
use osil_shared::kinematics::{
    elbow_held_jacobian, flange_to_hand_tcp, inverse, Joints, DDDQ_MAX, DDQ_MAX, DQ_MAX, ELBOW,
};
use osil_shared::limits::{CartesianLimits, KinematicBounds};

use super::generator::{per_axis, RemainingMove};

/// Share of each joint's velocity, acceleration and jerk limit a move is planned to use.
pub const JOINT_SHARE: [f64; 3] = [0.85, 0.7, 0.5];
/// Factor between two scale steps.
pub const STEP: f64 = 0.85;
/// Most steps down (0.85²⁰ ≈ 4 % of the limits, near a singularity).
const MAX_LEVEL: u8 = 20;
/// Below this a component of the move counts as zero.
const EPSILON: f64 = 1e-12;

/// Keeps the scale of a move's limits (velocity, acceleration, jerk) in steps.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct JointRateGovernor {
    /// Steps down per derivative (0: the limits as given).
    levels: [u8; 3],
    /// The last target and its joints (`None`: no joint solution from where the arm was).
    end: Option<(Isometry3<f64>, Option<Joints>)>,
}

impl JointRateGovernor {
    /// A governor at full limits.
    pub fn new() -> Self {
        Self::default()
    }

    /// The limits to plan the generator's remaining move `to` with from the commanded joints
    /// `q_d`, given `limits`; `None` when they are those of the last call. Allocation-free;
    /// a new target costs one bounded inverse-kinematics solve.
    pub fn update(
        &mut self,
        q_d: &Joints,
        to: &RemainingMove,
        limits: &CartesianLimits,
    ) -> Option<CartesianLimits> {
        if self.end.is_none_or(|(target, _)| target != to.target) {
            let q_end = inverse(&to.target, q_d[ELBOW], q_d, &flange_to_hand_tcp()).ok();
            self.end = Some((to.target, q_end));
        }
        let mut scales = joint_scales(q_d, &to.left, &to.reference, limits);
        if let Some((_, Some(q_end))) = &self.end {
            let at_end = joint_scales(q_end, &to.left, &to.reference, limits);
            for (scale, end) in scales.iter_mut().zip(at_end) {
                *scale = scale.min(end);
            }
        }
        let wanted = scales.map(level_of);
        let mut changed = false;
        for (level, wanted) in self.levels.iter_mut().zip(wanted) {
            // Slower at once; faster only once two steps are free (no chatter at a boundary).
            let next = if wanted > *level {
                wanted
            } else if wanted + 1 < *level {
                wanted + 1
            } else {
                *level
            };
            changed |= next != *level;
            *level = next;
        }
        changed.then(|| self.applied(limits))
    }

    /// Back to the full `limits` (no move to a pose under way); `None` when already there.
    pub fn release(&mut self, limits: &CartesianLimits) -> Option<CartesianLimits> {
        let changed = self.levels != [0; 3];
        self.levels = [0; 3];
        changed.then(|| self.applied(limits))
    }

    /// `limits` scaled by the present steps.
    pub fn applied(&self, limits: &CartesianLimits) -> CartesianLimits {
        let [v, a, j] = self.levels.map(|l| STEP.powi(i32::from(l)));
        let scaled = |b: &KinematicBounds| KinematicBounds {
            velocity: b.velocity * v,
            acceleration: b.acceleration * a,
            jerk: b.jerk * j,
        };
        CartesianLimits {
            translation: scaled(&limits.translation),
            rotation: scaled(&limits.rotation),
        }
    }

    /// The present scale of the velocity, acceleration and jerk limits.
    pub fn scales(&self) -> [f64; 3] {
        self.levels.map(|l| STEP.powi(i32::from(l)))
    }
}

/// The step of a scale: the fewest steps down that reach it.
fn level_of(scale: f64) -> u8 {
    let mut level = 0;
    let mut at = 1.0;
    while at > scale && level < MAX_LEVEL {
        at *= STEP;
        level += 1;
    }
    level
}

/// The largest scale (≤ 1) of each derivative's limits that keeps every joint within its
/// share, for the move `left` from `q_d` (see the module's documentation); the smallest
/// step's scale where the Jacobian cannot be inverted.
fn joint_scales(
    q_d: &Joints,
    left: &Vector6<f64>,
    reference: &UnitQuaternion<f64>,
    limits: &CartesianLimits,
) -> [f64; 3] {
    let Some(m) = elbow_held_inverse(q_d) else {
        return [0.0; 3];
    };
    let rotation = reference * Vector3::new(left[3], left[4], left[5]);
    let twist = Vector6::new(
        left[0], left[1], left[2], rotation.x, rotation.y, rotation.z,
    );
    let per_unit = m * twist;
    let axis = per_axis(limits);
    let bounds = |pick: fn(&KinematicBounds) -> f64| -> [f64; 6] {
        let (t, r) = (pick(&axis.translation), pick(&axis.rotation));
        [t, t, t, r, r, r]
    };
    let per_derivative = [
        (bounds(|b| b.velocity), &DQ_MAX),
        (bounds(|b| b.acceleration), &DDQ_MAX),
        (bounds(|b| b.jerk), &DDDQ_MAX),
    ];
    let mut scales = [1.0; 3];
    for (scale, ((axis_bounds, joint_limits), share)) in scales
        .iter_mut()
        .zip(per_derivative.iter().zip(JOINT_SHARE))
    {
        // The highest path rate the per-axis limits allow along `left`.
        let rate = (0..6)
            .filter(|&k| left[k].abs() > EPSILON)
            .map(|k| axis_bounds[k] / left[k].abs())
            .fold(f64::INFINITY, f64::min);
        if !rate.is_finite() {
            continue;
        }
        for (row, joint) in (0..7).filter(|&j| j != ELBOW).enumerate() {
            let turn = rate * per_unit[row].abs();
            if turn > EPSILON {
                *scale = f64::min(*scale, share * joint_limits[joint] / turn);
            }
        }
    }
    scales
}

/// The six joints' (all but the elbow) rates per unit twist of the TCP at `q`; `None` at a
/// singularity.
fn elbow_held_inverse(q: &Joints) -> Option<Matrix6<f64>> {
    elbow_held_jacobian(q, &flange_to_hand_tcp()).try_inverse()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::test_limits;
    use osil_shared::kinematics::READY;

    /// The move `left` (rotation about the base axes) from the TCP pose at `q`.
    fn move_by(q: &Joints, left: &Vector6<f64>) -> RemainingMove {
        let start = osil_shared::kinematics::forward(q, &flange_to_hand_tcp());
        let turn = UnitQuaternion::from_scaled_axis(Vector3::new(left[3], left[4], left[5]));
        RemainingMove {
            left: *left,
            reference: UnitQuaternion::identity(),
            target: Isometry3::from_parts(
                (start.translation.vector + Vector3::new(left[0], left[1], left[2])).into(),
                turn * start.rotation,
            ),
        }
    }

    fn sideways() -> Vector6<f64> {
        Vector6::new(0.05, 0.03, -0.02, 0.0, 0.0, 0.2)
    }

    #[test]
    fn a_move_near_the_ready_pose_keeps_its_limits() {
        let mut governor = JointRateGovernor::new();
        let changed = governor.update(&READY, &move_by(&READY, &sideways()), &test_limits());
        assert_eq!(changed, None);
        assert_eq!(governor.scales(), [1.0; 3]);
    }

    #[test]
    fn a_stretched_arm_slows_its_moves_and_keeps_every_joint_within_its_share() {
        // Reaching far out over a bucket (a trial's joints at a joint-4 reflex).
        let stretched: Joints = [-0.365, 0.635, 0.0, -0.854, 0.0, 1.489, 0.359];
        let limits = test_limits();
        let mut governor = JointRateGovernor::new();
        let left = Vector6::new(0.04, 0.0, 0.0, 0.0, 0.0, 0.0);
        let slowed = governor
            .update(&stretched, &move_by(&stretched, &left), &limits)
            .expect("the stretched arm needs slower moves");
        assert!(governor.scales()[1] < 1.0, "{:?}", governor.scales());
        // Each joint's rate at the move's highest path rate, within the slowed limits.
        let m = elbow_held_inverse(&stretched).unwrap();
        let axis = per_axis(&slowed);
        let rates = [
            axis.translation.velocity,
            axis.translation.acceleration,
            axis.translation.jerk,
        ];
        let joint_limits = [DQ_MAX, DDQ_MAX, DDDQ_MAX];
        for d in 0..3 {
            let per_unit = m * (left * (rates[d] / left[0]));
            for (row, joint) in (0..7).filter(|&j| j != ELBOW).enumerate() {
                let share = per_unit[row].abs() / joint_limits[d][joint];
                assert!(share <= JOINT_SHARE[d] + 1e-9, "joint {joint}: {share:.3}");
            }
        }
    }

    #[test]
    fn the_scale_steps_back_up_only_when_two_steps_are_free() {
        let mut governor = JointRateGovernor::new();
        governor.levels = [3; 3];
        let limits = test_limits();
        let none = Vector6::zeros();
        // No move: nothing binds, the scale comes back up one step short of where it could.
        let back = governor.update(&READY, &move_by(&READY, &none), &limits);
        assert!(back.is_some());
        assert_eq!(governor.levels, [1; 3]);
        assert_eq!(
            governor.update(&READY, &move_by(&READY, &none), &limits),
            None
        );
        assert_eq!(governor.release(&limits), Some(limits));
        assert_eq!(governor.scales(), [1.0; 3]);
    }
}
