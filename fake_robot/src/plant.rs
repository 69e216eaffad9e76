//! The physical robot under the simulated Panda's joint controller: what the joints and
//! fingers really do when the robot's own 1 kHz joint controller drives them toward their
//! commanded values.
//!
//! Without a plant the joints follow their command with a first-order lag and nothing pushes
//! back ([`crate::panda::SimPanda`]'s own model). A [`Plant`] is a physics engine behind the
//! same seam (MuJoCo, in `osil-mujoco`): it steps the arm and the hand one cycle toward the
//! joint targets and the hand's command, and reports what the joints measure, what the
//! fingers measure, and a contact beyond the robot's collision thresholds as the reflex the
//! Franka raises for it.

use osil_shared::kinematics::Joints;

/// What the robot's joint controller tracks this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointTarget {
    /// Desired positions `q_d` (rad).
    pub q: Joints,
    /// Desired velocities `dq_d` (rad/s).
    pub dq: Joints,
}

/// How the Hand's fingers are driven this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FingerDrive {
    /// Toward this opening (m) at the Hand's own pace, with at most the Hand's moving force
    /// (a `move`: the fingers stop where something blocks them).
    Position(f64),
    /// Closing with this force (N) until something stops them (a `grasp`), no closer than
    /// this opening (m).
    Force {
        /// Squeezing force (N).
        force_n: f64,
        /// The opening the fingers close to when nothing is between them (m).
        width_m: f64,
    },
}

/// What the plant measured after a cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantReading {
    /// Measured joint positions `q` (rad).
    pub q: Joints,
    /// Measured joint velocities `dq` (rad/s).
    pub dq: Joints,
    /// The torques the joint controller commanded `tau_J` (N·m).
    pub tau_j: Joints,
    /// External torques on the joints from contacts `tau_ext` (N·m).
    pub tau_ext: Joints,
    /// External wrench on the end effector from contacts, base frame, about the TCP
    /// (`O_F_ext_hat_K`: N, N·m).
    pub wrench_ext: [f64; 6],
    /// The opening the fingers measure (m).
    pub gripper_width_m: f64,
    /// Whether a contact went beyond the collision thresholds this cycle (the robot raises
    /// `cartesian_reflex` for it in a Cartesian motion, `joint_reflex` in a joint motion).
    pub collision: bool,
}

/// A physical arm and hand stepped at the control rate.
pub trait Plant: Send {
    /// Puts the arm at rest at `q` with the fingers `gripper_width_m` apart, before the first
    /// step (the world's bodies settle where the scene placed them).
    fn place(&mut self, q: &Joints, gripper_width_m: f64);
    /// Advances one control cycle (1 ms) with the joint controller tracking `target` and the
    /// fingers driven by `fingers`; `arm_time_s` is the arm's clock at the cycle's end (the
    /// robot state's `time`), which the plant stamps what it publishes with.
    fn step(&mut self, target: &JointTarget, fingers: FingerDrive, arm_time_s: f64)
        -> PlantReading;
}

impl std::fmt::Debug for dyn Plant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Plant")
    }
}
