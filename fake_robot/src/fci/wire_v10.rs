//! Byte-level mirrors of FCI protocol 10 (libfranka 0.18–0.21, the Franka Research 3 on system
//! ≥ 5.9; libfranka-common `research_interface/robot/{service_types,rbk_types}.h` at d96c221),
//! where it differs from protocol 5 ([`super::wire`]): the commands renumbered (and
//! `GetRobotModel` new, `GetCartesianLimit`/`SetFilters`/`LoadModelLibrary` gone), the move
//! statuses shifted, a longer Move request, the state's floating-point fields in f32 (1377
//! bytes, with two accelerometer arrays), a torque-finished flag at the end of the command.
//! The header, Connect, the setters' payloads and the error numbering are protocol 5's.

#![allow(non_snake_case)]

use serde::{Deserialize, Serialize};

use super::wire::{ErrorFlags, MotionCommandWire, RobotCommandWire, RobotStateWire};

/// The protocol version libfranka 0.18–0.21 speaks.
pub const PROTOCOL_VERSION: u16 = 10;
/// Size of [`RobotStateV10`] on the wire.
pub const STATE_SIZE: usize = 1377;

/// `Command` values of protocol 10.
pub mod command {
    /// Connect request.
    pub const CONNECT: u32 = 0;
    /// Start a motion.
    pub const MOVE: u32 = 1;
    /// Stop the motion.
    pub const STOP_MOVE: u32 = 2;
    /// Automatic error recovery.
    pub const AUTOMATIC_ERROR_RECOVERY: u32 = 10;
    /// The robot's URDF.
    pub const GET_ROBOT_MODEL: u32 = 11;
    /// The setters (collision behaviour, impedances, guiding mode, frames, load) are 3–9.
    pub const SETTERS: std::ops::RangeInclusive<u32> = 3..=9;
}

/// `Move::Status` values of protocol 10 (safety statuses inserted at 3 and 4).
pub mod move_status {
    /// The motion finished.
    pub const SUCCESS: u8 = 0;
    /// The motion started.
    pub const MOTION_STARTED: u8 = 1;
    /// Preempted by another command.
    pub const PREEMPTED: u8 = 2;
    /// Not possible in the current mode.
    pub const COMMAND_NOT_POSSIBLE_REJECTED: u8 = 5;
    /// A field of the request is out of range.
    pub const INVALID_ARGUMENT_REJECTED: u8 = 7;
    /// Aborted by a reflex.
    pub const REFLEX_ABORTED: u8 = 8;
}

/// `MotionGeneratorMode::None` in a protocol-10 Move request: torque control alone.
pub const MOTION_GENERATOR_NONE: u32 = 4;

/// Body of a protocol-10 Move request (113 bytes): protocol 5's, then the asynchronous motion
/// generator's switch and joint velocity bounds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MoveRequestV10 {
    /// `MoveControllerMode` (0 joint impedance, 1 Cartesian impedance, 2 external).
    pub controller_mode: u32,
    /// `MoveMotionGeneratorMode` (0 joint position … 3 Cartesian velocity, 4 none).
    pub motion_generator_mode: u32,
    /// Maximum path deviation (translation, rotation, elbow).
    pub maximum_path_deviation: [f64; 3],
    /// Maximum goal deviation (translation, rotation, elbow).
    pub maximum_goal_deviation: [f64; 3],
    /// Whether the robot's asynchronous joint motion generator runs.
    pub use_async_motion_generator: bool,
    /// Its joint velocity bounds (rad/s).
    pub maximum_velocity: [f64; 7],
}

/// The command a protocol-10 client answers every state with (371 bytes).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobotCommandV10 {
    /// The `message_id` of the state it answers.
    pub message_id: u64,
    /// Motion generator command (as in protocol 5).
    pub motion: MotionCommandWire,
    /// Torque command.
    pub tau_J_d: [f64; 7],
    /// Whether a torque-only motion ends with this command.
    pub torque_command_finished: bool,
}

impl From<RobotCommandV10> for RobotCommandWire {
    fn from(c: RobotCommandV10) -> Self {
        Self {
            message_id: c.message_id,
            motion: c.motion,
            tau_J_d: c.tau_J_d,
        }
    }
}

/// The robot state of protocol 10: protocol 5's fields in f32, two accelerometer arrays before
/// the modes, the success rate in f32.
// The fields are libfranka's own, in its order and with its names (the wire layout is
// the order); their meaning is libfranka's `RobotState` documentation.
#[allow(missing_docs)]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobotStateV10 {
    pub message_id: u64,
    pub O_T_EE: [f32; 16],
    pub O_T_EE_d: [f32; 16],
    pub F_T_EE: [f32; 16],
    pub EE_T_K: [f32; 16],
    pub F_T_NE: [f32; 16],
    pub NE_T_EE: [f32; 16],
    pub m_ee: f32,
    pub I_ee: [f32; 9],
    pub F_x_Cee: [f32; 3],
    pub m_load: f32,
    pub I_load: [f32; 9],
    pub F_x_Cload: [f32; 3],
    pub elbow: [f32; 2],
    pub elbow_d: [f32; 2],
    pub tau_J: [f32; 7],
    pub tau_J_d: [f32; 7],
    pub dtau_J: [f32; 7],
    pub q: [f32; 7],
    pub q_d: [f32; 7],
    pub dq: [f32; 7],
    pub dq_d: [f32; 7],
    pub ddq_d: [f32; 7],
    pub joint_contact: [f32; 7],
    pub cartesian_contact: [f32; 6],
    pub joint_collision: [f32; 7],
    pub cartesian_collision: [f32; 6],
    pub tau_ext_hat_filtered: [f32; 7],
    pub O_F_ext_hat_K: [f32; 6],
    pub K_F_ext_hat_K: [f32; 6],
    pub O_dP_EE_d: [f32; 6],
    pub O_ddP_O: [f32; 3],
    pub elbow_c: [f32; 2],
    pub delbow_c: [f32; 2],
    pub ddelbow_c: [f32; 2],
    pub O_T_EE_c: [f32; 16],
    pub O_dP_EE_c: [f32; 6],
    pub O_ddP_EE_c: [f32; 6],
    pub theta: [f32; 7],
    pub dtheta: [f32; 7],
    /// The accelerometers in joints 2–7 (x, y, z each); not simulated (zero).
    pub accelerometer_top: [[f32; 3]; 6],
    /// The second set of accelerometers; not simulated (zero).
    pub accelerometer_bottom: [[f32; 3]; 6],
    pub motion_generator_mode: u8,
    pub controller_mode: u8,
    pub errors: ErrorFlags,
    pub robot_mode: u8,
    pub control_command_success_rate: f32,
}

fn f32s<const N: usize>(values: &[f64; N]) -> [f32; N] {
    values.map(|v| v as f32)
}

impl From<&RobotStateWire> for RobotStateV10 {
    fn from(s: &RobotStateWire) -> Self {
        Self {
            message_id: s.message_id,
            O_T_EE: f32s(&s.O_T_EE),
            O_T_EE_d: f32s(&s.O_T_EE_d),
            F_T_EE: f32s(&s.F_T_EE),
            EE_T_K: f32s(&s.EE_T_K),
            F_T_NE: f32s(&s.F_T_NE),
            NE_T_EE: f32s(&s.NE_T_EE),
            m_ee: s.m_ee as f32,
            I_ee: f32s(&s.I_ee),
            F_x_Cee: f32s(&s.F_x_Cee),
            m_load: s.m_load as f32,
            I_load: f32s(&s.I_load),
            F_x_Cload: f32s(&s.F_x_Cload),
            elbow: f32s(&s.elbow),
            elbow_d: f32s(&s.elbow_d),
            tau_J: f32s(&s.tau_J),
            tau_J_d: f32s(&s.tau_J_d),
            dtau_J: f32s(&s.dtau_J),
            q: f32s(&s.q),
            q_d: f32s(&s.q_d),
            dq: f32s(&s.dq),
            dq_d: f32s(&s.dq_d),
            ddq_d: f32s(&s.ddq_d),
            joint_contact: f32s(&s.joint_contact),
            cartesian_contact: f32s(&s.cartesian_contact),
            joint_collision: f32s(&s.joint_collision),
            cartesian_collision: f32s(&s.cartesian_collision),
            tau_ext_hat_filtered: f32s(&s.tau_ext_hat_filtered),
            O_F_ext_hat_K: f32s(&s.O_F_ext_hat_K),
            K_F_ext_hat_K: f32s(&s.K_F_ext_hat_K),
            O_dP_EE_d: f32s(&s.O_dP_EE_d),
            O_ddP_O: f32s(&s.O_ddP_O),
            elbow_c: f32s(&s.elbow_c),
            delbow_c: f32s(&s.delbow_c),
            ddelbow_c: f32s(&s.ddelbow_c),
            O_T_EE_c: f32s(&s.O_T_EE_c),
            O_dP_EE_c: f32s(&s.O_dP_EE_c),
            O_ddP_EE_c: f32s(&s.O_ddP_EE_c),
            theta: f32s(&s.theta),
            dtheta: f32s(&s.dtheta),
            accelerometer_top: [[0.0; 3]; 6],
            accelerometer_bottom: [[0.0; 3]; 6],
            motion_generator_mode: s.motion_generator_mode,
            controller_mode: s.controller_mode,
            errors: s.errors,
            robot_mode: s.robot_mode,
            control_command_success_rate: s.control_command_success_rate as f32,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fci::wire::encode;

    #[test]
    fn encoded_sizes_match_libfranka_0_21() {
        let state = RobotStateWire::idle_at([0.0; 16], [0.0; 16]);
        assert_eq!(encode(&RobotStateV10::from(&state)).len(), STATE_SIZE);
        let command = RobotCommandV10 {
            message_id: 0,
            motion: MotionCommandWire {
                q_c: [0.0; 7],
                dq_c: [0.0; 7],
                O_T_EE_c: [0.0; 16],
                O_dP_EE_c: [0.0; 6],
                elbow_c: [0.0; 2],
                valid_elbow: false,
                motion_generation_finished: true,
            },
            tau_J_d: [0.0; 7],
            torque_command_finished: false,
        };
        let bytes = encode(&command);
        assert_eq!(bytes.len(), 371);
        assert_eq!(bytes[313], 1, "motion_generation_finished at offset 313");
        let request = MoveRequestV10 {
            controller_mode: 0,
            motion_generator_mode: 2,
            maximum_path_deviation: [0.0; 3],
            maximum_goal_deviation: [0.0; 3],
            use_async_motion_generator: false,
            maximum_velocity: [0.0; 7],
        };
        assert_eq!(encode(&request).len(), 113);
    }
}
