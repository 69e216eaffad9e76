//! The simulated cell is laid out for the arm: every pick and approach the trials randomise
//! lies where a Panda with the Franka Hand — its elbow held, as the robot's Cartesian motion
//! generator holds it — stays well away from its wrist singularity (joint 6 at π, the forearm
//! vertical) and is well conditioned, reached along a straight path from the ready pose.
//! Prints the worst figures beside those of a base level with the table:
//!
//! `cargo test -p osil-sim --test cell_kinematics -- --nocapture`

use nalgebra::{Isometry3, Matrix6, Translation3, UnitQuaternion, Vector3};
use osil_shared::kinematics::{self, flange_to_hand_tcp, Joints, READY};
use osil_sim::tasks::{Task, ROBOT_BASE, TRIAL_SHIFT_M, TRIAL_YAW_DEG};

/// TCP heights above the table the tasks grasp and approach at (m).
const HEIGHTS_M: [f64; 2] = [0.02, 0.10];
/// Steps of the straight path from the ready pose.
const PATH_STEPS: usize = 60;

/// The TCP pointing down at `p` (base frame), turned `yaw` about the vertical.
fn pointing_down(p: Vector3<f64>, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(p),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
    )
}

/// The joints at `goal`, walked to in straight steps from the ready pose (position and yaw
/// interpolated), each solved from the last as the robot's generator does; `None` if a step
/// has no solution.
fn walk(p: Vector3<f64>, yaw: f64) -> Option<Joints> {
    let tcp = flange_to_hand_tcp();
    let start = kinematics::forward(&READY, &tcp).translation.vector;
    let mut q = READY;
    for k in 1..=PATH_STEPS {
        let s = k as f64 / PATH_STEPS as f64;
        let goal = pointing_down(start + (p - start) * s, yaw * s);
        q = kinematics::inverse(&goal, READY[2], &q, &tcp).ok()?;
    }
    Some(q)
}

/// The condition number of the Jacobian of the six joints other than the elbow.
fn condition(q: &Joints) -> f64 {
    let full = kinematics::jacobian(q, &flange_to_hand_tcp());
    let mut j = Matrix6::zeros();
    for (col, joint) in [0, 1, 3, 4, 5, 6].into_iter().enumerate() {
        j.set_column(col, &full.column(joint));
    }
    let s = j.singular_values();
    s.max() / s.min()
}

/// The worst over every task's bodies, moved by the trials' shift to the corners of their
/// squares and turned by their yaw, at both heights, with the base at `base` in the world:
/// (largest joint 6, largest condition number, poses out of reach).
fn worst_over_the_trials(base: Vector3<f64>) -> (f64, f64, usize) {
    let (mut q6, mut cond, mut unreachable) = (0.0_f64, 0.0_f64, 0);
    let yaw = TRIAL_YAW_DEG.to_radians();
    for task in Task::ALL {
        for body in task.scene().bodies {
            let centre = body.pose.translation.vector;
            for (dx, dy) in [
                (0.0, 0.0),
                (-1.0, -1.0),
                (-1.0, 1.0),
                (1.0, -1.0),
                (1.0, 1.0),
            ] {
                for height in HEIGHTS_M {
                    for turn in [-yaw, 0.0, yaw] {
                        let world = Vector3::new(
                            centre.x + dx * TRIAL_SHIFT_M,
                            centre.y + dy * TRIAL_SHIFT_M,
                            height,
                        );
                        match walk(world - base, turn) {
                            Some(q) => {
                                q6 = q6.max(q[5]);
                                cond = cond.max(condition(&q));
                            }
                            None => unreachable += 1,
                        }
                    }
                }
            }
        }
    }
    (q6, cond, unreachable)
}

#[test]
fn every_pick_the_trials_randomise_lies_where_the_panda_is_well_conditioned() {
    let (q6, cond, unreachable) = worst_over_the_trials(ROBOT_BASE);
    let level = Vector3::new(ROBOT_BASE.x, ROBOT_BASE.y, 0.0);
    let (q6_level, cond_level, unreachable_level) = worst_over_the_trials(level);
    eprintln!(
        "base at ({}, {}, {}) m: joint 6 ≤ {q6:.2} rad, condition ≤ {cond:.1}, {unreachable} out of reach; \
         level with the table: joint 6 ≤ {q6_level:.2} rad, condition ≤ {cond_level:.1}, {unreachable_level} out of reach",
        ROBOT_BASE.x, ROBOT_BASE.y, ROBOT_BASE.z
    );
    assert_eq!(unreachable, 0);
    assert!(q6 < std::f64::consts::PI - 0.3, "joint 6 at {q6:.3} rad");
    assert!(cond < 25.0, "condition number {cond:.1}");
}
