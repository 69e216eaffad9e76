//! The Panda in MuJoCo's contact physics as the plant under the simulated Panda: the robot's
//! own joint controller (the Menagerie's position servos with the commanded velocity fed
//! forward, gravity and Coriolis compensated from the model, as the Franka's controller does),
//! the Hand's (position or force), one 1 ms physics step per control cycle, contacts beyond the
//! collision thresholds raised as the Franka's reflexes, the smudge rubbed away, and the
//! world's state published for the sidecar after every cycle.

use nalgebra::Point3;
use osil_fake_robot::plant::{FingerDrive, JointTarget, Plant, PlantReading};
use osil_shared::config::MujocoConfig;
use osil_shared::kinematics::Joints;

use crate::contact::{robot_wrench, strongest_on_robot};
use crate::error::MujocoError;
use crate::model::{tcp_pose, SceneModel};
use crate::scene::TIMESTEP_S;
use crate::snapshot;
use crate::wipe::Smudge;

/// The Hand's servo on its tendon (N/m of the tendon, which is half the opening): stiff enough
/// that a few millimetres of squeeze reach the grasp force.
const HAND_KP: f64 = 20_000.0;
/// The Hand's servo damping (N·s/m of the tendon).
const HAND_KD: f64 = 200.0;
/// The most force a finger pushes with in a move (N): the Hand stops where it is blocked.
const MOVE_FORCE_N: f64 = 20.0;
/// How far inside the commanded opening a grasp drives the fingers (m): whatever stops them
/// short feels the full grasp force.
const GRASP_OVERDRIVE_M: f64 = 0.01;
/// Time constant of the external force and torque estimates the collision thresholds judge
/// (s): as the Franka's own (`tau_ext_hat_filtered`, `O_F_ext_hat_K`) they are filtered, so a
/// single step's contact impulse is no collision, a push held for tens of milliseconds is.
const EXTERNAL_FILTER_S: f64 = 0.01;

/// The MuJoCo Panda, stepped by the controller's cycle.
pub struct MujocoPlant {
    scene: SceneModel,
    smudge: Option<Smudge>,
    collision_force_n: f64,
    collision_torque_nm: [f64; 7],
    /// Where the world's state is published (None: nowhere, in tests).
    instance: Option<String>,
    seq: u64,
    /// Whether publishing failed once (said once).
    publish_failed: bool,
    /// The arm servos' damping over stiffness (s): the commanded velocity fed forward.
    lead_s: [f64; 7],
    /// The filtered external wrench on the end effector and external joint torques.
    wrench_ext: [f64; 6],
    tau_ext: Joints,
}

impl MujocoPlant {
    /// The plant of `config.scene`, publishing the world's state on `instance`'s link (None:
    /// not published).
    pub fn load(config: &MujocoConfig, instance: Option<&str>) -> Result<Self, MujocoError> {
        let mut scene = SceneModel::load(&config.scene)?;
        if !snapshot::fits(&scene.data) {
            return Err(MujocoError::Missing {
                path: config.scene.clone(),
                what: format!(
                    "room in a world snapshot ({} positions; at most {})",
                    scene.data.qpos().len(),
                    osil_shared::ipc::WORLD_STATE_LEN
                ),
            });
        }
        let index = scene.index.clone();
        let model = scene.data.model();
        let lead_s = std::array::from_fn(|i| {
            let a = index.arm_actuators[i];
            -model.actuator_biasprm()[a][2] / model.actuator_gainprm()[a][0]
        });
        // The Hand's servo: a stiff position servo on the tendon, in metres of it.
        // SAFETY: gains and biases change no size, index or address of the model.
        unsafe {
            let model = scene.data.model_mut();
            model.actuator_gainprm_mut()[index.hand_actuator][0] = HAND_KP;
            let bias = &mut model.actuator_biasprm_mut()[index.hand_actuator];
            bias[0] = 0.0;
            bias[1] = -HAND_KP;
            bias[2] = -HAND_KD;
        }
        let smudge = Smudge::new(&scene.data, &index);
        Ok(Self {
            scene,
            smudge,
            collision_force_n: config.collision_force_n,
            collision_torque_nm: config.collision_torque_nm,
            instance: instance.map(str::to_string),
            seq: 0,
            publish_failed: false,
            lead_s,
            wrench_ext: [0.0; 6],
            tau_ext: [0.0; 7],
        })
    }

    /// The scene and its state (for tests and benches).
    pub fn scene(&self) -> &SceneModel {
        &self.scene
    }

    /// The cells of the smudge erased so far.
    pub fn erased(&self) -> u64 {
        self.smudge.as_ref().map_or(0, Smudge::erased)
    }

    /// The fingers' drive as the Hand's tendon target (m) and force limit (N, per finger).
    fn finger_servo(fingers: FingerDrive) -> (f64, f64) {
        match fingers {
            FingerDrive::Position(width) => (width / 2.0, MOVE_FORCE_N),
            FingerDrive::Force { force_n, width_m } => {
                (((width_m - GRASP_OVERDRIVE_M) / 2.0).max(0.0), force_n)
            }
        }
    }

    /// One physics step with the robot's controllers driving: the arm's servos toward
    /// `target` (its velocity fed forward, gravity and Coriolis compensated from the model),
    /// the Hand's toward `fingers`.
    fn drive(&mut self, target: &JointTarget, fingers: FingerDrive) {
        let index = &self.scene.index;
        let data = &mut self.scene.data;
        let (finger_target, finger_force) = Self::finger_servo(fingers);
        for (i, &actuator) in index.arm_actuators.iter().enumerate() {
            data.ctrl_mut()[actuator] = target.q[i] + self.lead_s[i] * target.dq[i];
        }
        data.ctrl_mut()[index.hand_actuator] = finger_target;
        // SAFETY: a force range changes no size, index or address of the model.
        unsafe {
            data.model_mut().actuator_forcerange_mut()[index.hand_actuator] =
                [-2.0 * finger_force, 2.0 * finger_force];
        }
        data.step1();
        for dof in index.arm_dof {
            let bias = data.qfrc_bias()[dof];
            data.qfrc_applied_mut()[dof] = bias;
        }
        data.step2();
    }

    /// The external wrench on the end effector (about the TCP, base frame) and the external
    /// joint torques this step, filtered as the Franka's estimates are.
    fn sense_external(&mut self) -> ([f64; 6], Joints) {
        let (data, index) = (&self.scene.data, &self.scene.index);
        let alpha = TIMESTEP_S / (EXTERNAL_FILTER_S + TIMESTEP_S);
        for (i, f) in self.tau_ext.iter_mut().enumerate() {
            *f += alpha * (data.qfrc_constraint()[index.arm_dof[i]] - *f);
        }
        let tcp = tcp_pose(data, index);
        let wrench = robot_wrench(data, index, &Point3::from(tcp.translation.vector));
        for (f, w) in self.wrench_ext.iter_mut().zip(wrench) {
            *f += alpha * (w - *f);
        }
        (self.wrench_ext, self.tau_ext)
    }

    /// Says why the robot stopped, as its log does (a rare event: the motion ends with it).
    fn log_collision(&self, wrench_ext: &[f64; 6], tau_ext: &Joints) {
        let (data, index) = (&self.scene.data, &self.scene.index);
        let (a, b, f) = strongest_on_robot(data, index).unwrap_or_default();
        let p = tcp_pose(data, index).translation.vector;
        tracing::warn!(
            "MuJoCo: a contact beyond the collision thresholds at TCP [{:.4}, {:.4}, {:.4}] m: \
             force on the hand {:.1?} N, external joint torques {:.1?} N·m; hardest {a} on {b} \
             ({f:.1} N)",
            p.x,
            p.y,
            p.z,
            &wrench_ext[..3],
            tau_ext
        );
    }

    /// Publishes the world's state at the arm's clock `arm_time_s` (when it has a link); says
    /// once if it cannot.
    fn publish(&mut self, arm_time_s: f64) {
        let Some(instance) = &self.instance else {
            return;
        };
        self.seq += 1;
        let erased = self.smudge.as_ref().map_or(0, Smudge::erased);
        let snapshot = snapshot::capture(&self.scene.data, self.seq, arm_time_s, erased);
        if let Err(e) = snapshot::publish(instance, snapshot) {
            if !self.publish_failed {
                tracing::warn!("MuJoCo world: the sidecar will not see it: {e}");
                self.publish_failed = true;
            }
        }
    }

    /// Whether a contact wrench or external joint torques pass the collision thresholds.
    fn collision(&self, wrench: &[f64; 6], tau_ext: &Joints) -> bool {
        wrench[..3].iter().any(|f| f.abs() > self.collision_force_n)
            || tau_ext
                .iter()
                .zip(&self.collision_torque_nm)
                .any(|(t, limit)| t.abs() > *limit)
    }
}

impl Plant for MujocoPlant {
    fn place(&mut self, q: &Joints, gripper_width_m: f64) {
        let index = &self.scene.index;
        let data = &mut self.scene.data;
        for (i, &angle) in q.iter().enumerate() {
            data.qpos_mut()[index.arm_qpos[i]] = angle;
            data.qvel_mut()[index.arm_dof[i]] = 0.0;
            data.ctrl_mut()[index.arm_actuators[i]] = angle;
        }
        let finger = (gripper_width_m / 2.0).clamp(0.0, 0.04);
        for adr in index.finger_qpos {
            data.qpos_mut()[adr] = finger;
        }
        data.ctrl_mut()[index.hand_actuator] = finger;
        data.forward();
    }

    fn step(
        &mut self,
        target: &JointTarget,
        fingers: FingerDrive,
        arm_time_s: f64,
    ) -> PlantReading {
        self.drive(target, fingers);
        let (wrench_ext, tau_ext) = self.sense_external();
        let collision = self.collision(&wrench_ext, &tau_ext);
        if collision {
            self.log_collision(&wrench_ext, &tau_ext);
        }
        let (data, index) = (&self.scene.data, &self.scene.index);
        if let Some(smudge) = &mut self.smudge {
            smudge.rub(data, index);
        }
        self.publish(arm_time_s);
        let (data, index) = (&self.scene.data, &self.scene.index);
        PlantReading {
            q: std::array::from_fn(|i| data.qpos()[index.arm_qpos[i]]),
            dq: std::array::from_fn(|i| data.qvel()[index.arm_dof[i]]),
            tau_j: std::array::from_fn(|i| {
                let dof = index.arm_dof[i];
                data.qfrc_actuator()[dof] + data.qfrc_applied()[dof]
            }),
            tau_ext,
            wrench_ext,
            gripper_width_m: index.finger_qpos.iter().map(|&a| data.qpos()[a]).sum(),
            collision,
        }
    }
}
