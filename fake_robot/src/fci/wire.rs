//! Byte-level mirrors of libfranka-rs 0.9's message types (`src/robot/service_types.rs`
//! and `src/robot/types.rs`, crate-private there), encoded with bincode 1.x defaults:
//! little-endian, fixed-width integers, fields in declaration order, no padding.
//! Enums travel as their integer values (u32 for request enums, u8 for status and modes).

#![allow(non_snake_case)]

use serde::{Deserialize, Serialize};

/// The protocol version libfranka-rs 0.9 speaks.
pub const PROTOCOL_VERSION: u16 = 5;
/// The TCP port libfranka-rs connects to.
pub const COMMAND_PORT: u16 = 1337;
/// Size of [`CommandHeader`] on the wire.
pub const HEADER_SIZE: usize = 12;

/// `RobotCommandEnum` values.
pub mod command {
    /// Connect request.
    pub const CONNECT: u32 = 0;
    /// Start a motion.
    pub const MOVE: u32 = 1;
    /// Stop the motion.
    pub const STOP_MOVE: u32 = 2;
    /// Read the Cartesian limits.
    pub const GET_CARTESIAN_LIMIT: u32 = 3;
    /// Automatic error recovery.
    pub const AUTOMATIC_ERROR_RECOVERY: u32 = 12;
    /// Download the model library.
    pub const LOAD_MODEL_LIBRARY: u32 = 13;
}

/// `MoveStatus` values.
pub mod move_status {
    /// The motion finished.
    pub const SUCCESS: u8 = 0;
    /// The motion started.
    pub const MOTION_STARTED: u8 = 1;
    /// Preempted by another command.
    pub const PREEMPTED: u8 = 2;
    /// Not possible in the current mode.
    pub const COMMAND_NOT_POSSIBLE_REJECTED: u8 = 3;
    /// A field of the request is out of range.
    pub const INVALID_ARGUMENT_REJECTED: u8 = 5;
    /// Aborted by a reflex.
    pub const REFLEX_ABORTED: u8 = 6;
}

/// `RobotMode` values.
pub mod robot_mode {
    /// Idle.
    pub const IDLE: u8 = 1;
    /// Moving.
    pub const MOVE: u8 = 2;
    /// Stopped by a reflex.
    pub const REFLEX: u8 = 4;
}

/// `MotionGeneratorMode::Idle` in the state.
pub const MOTION_GENERATOR_IDLE: u8 = 0;
/// `RobotState::controller_mode` of the robot's own joint impedance controller, which runs
/// whenever no motion asked for another (an external controller only during its motion).
pub const CONTROLLER_JOINT_IMPEDANCE: u8 = 0;

/// `MoveControllerMode::ExternalController`: the client's torques drive the arm.
pub const CONTROLLER_EXTERNAL: u32 = 2;

/// Every TCP message starts with this header; `size` counts the whole message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CommandHeader {
    /// The `RobotCommandEnum` value.
    pub command: u32,
    /// Request id, echoed by the response.
    pub command_id: u32,
    /// Size of the whole message in bytes, header included.
    pub size: u32,
}

/// Body of a Connect request.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConnectRequest {
    /// The client's protocol version.
    pub version: u16,
    /// The client's UDP port for the state stream.
    pub udp_port: u16,
}

/// Connect response.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConnectResponse {
    /// Header.
    pub header: CommandHeader,
    /// 0 success, 1 incompatible library version.
    pub status: u8,
    /// The server's protocol version.
    pub version: u16,
}

/// A response carrying only a status byte (Move, StopMove, recovery, setters, model library).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct StatusResponse {
    /// Header.
    pub header: CommandHeader,
    /// The status value.
    pub status: u8,
}

/// Body of a Move request.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MoveRequest {
    /// `MoveControllerMode` (0 joint impedance, 1 Cartesian impedance, 2 external).
    pub controller_mode: u32,
    /// `MoveMotionGeneratorMode` (0 joint position … 2 Cartesian position, 3 Cartesian velocity).
    pub motion_generator_mode: u32,
    /// Maximum path deviation (translation, rotation, elbow).
    pub maximum_path_deviation: [f64; 3],
    /// Maximum goal deviation (translation, rotation, elbow).
    pub maximum_goal_deviation: [f64; 3],
}

/// GetCartesianLimit response.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CartesianLimitResponse {
    /// Header.
    pub header: CommandHeader,
    /// Status.
    pub status: u8,
    /// Size of the limit box.
    pub object_world_size: [f64; 3],
    /// Pose of the limit box.
    pub object_frame: [f64; 16],
    /// Whether the limit is active.
    pub object_activation: bool,
}

/// Error and reflex flags, split as libfranka-rs splits them (serde arrays stop at 32).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct ErrorFlags {
    /// Current errors 0–31.
    pub errors1: [bool; 32],
    /// Current errors 32–40.
    pub errors2: [bool; 9],
    /// Reasons of the last reflex 0–31.
    pub reflex_reason1: [bool; 32],
    /// Reasons of the last reflex 32–40.
    pub reflex_reason2: [bool; 9],
}

impl ErrorFlags {
    /// Sets error and reflex reason `index` (libfranka's `FrankaError` numbering).
    pub fn set(&mut self, index: usize) {
        if index < 32 {
            self.errors1[index] = true;
            self.reflex_reason1[index] = true;
        } else if index < 41 {
            self.errors2[index - 32] = true;
            self.reflex_reason2[index - 32] = true;
        }
    }
}

/// The robot state streamed every millisecond (`RobotStateIntern`).
// The fields are libfranka's own, in its order and with its names (the wire layout is
// the order); their meaning is libfranka's `RobotState` documentation.
#[allow(missing_docs)]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobotStateWire {
    pub message_id: u64,
    pub O_T_EE: [f64; 16],
    pub O_T_EE_d: [f64; 16],
    pub F_T_EE: [f64; 16],
    pub EE_T_K: [f64; 16],
    pub F_T_NE: [f64; 16],
    pub NE_T_EE: [f64; 16],
    pub m_ee: f64,
    pub I_ee: [f64; 9],
    pub F_x_Cee: [f64; 3],
    pub m_load: f64,
    pub I_load: [f64; 9],
    pub F_x_Cload: [f64; 3],
    pub elbow: [f64; 2],
    pub elbow_d: [f64; 2],
    pub tau_J: [f64; 7],
    pub tau_J_d: [f64; 7],
    pub dtau_J: [f64; 7],
    pub q: [f64; 7],
    pub q_d: [f64; 7],
    pub dq: [f64; 7],
    pub dq_d: [f64; 7],
    pub ddq_d: [f64; 7],
    pub joint_contact: [f64; 7],
    pub cartesian_contact: [f64; 6],
    pub joint_collision: [f64; 7],
    pub cartesian_collision: [f64; 6],
    pub tau_ext_hat_filtered: [f64; 7],
    pub O_F_ext_hat_K: [f64; 6],
    pub K_F_ext_hat_K: [f64; 6],
    pub O_dP_EE_d: [f64; 6],
    pub O_ddP_O: [f64; 3],
    pub elbow_c: [f64; 2],
    pub delbow_c: [f64; 2],
    pub ddelbow_c: [f64; 2],
    pub O_T_EE_c: [f64; 16],
    pub O_dP_EE_c: [f64; 6],
    pub O_ddP_EE_c: [f64; 6],
    pub theta: [f64; 7],
    pub dtheta: [f64; 7],
    pub motion_generator_mode: u8,
    pub controller_mode: u8,
    pub errors: ErrorFlags,
    pub robot_mode: u8,
    pub control_command_success_rate: f64,
}

impl RobotStateWire {
    /// An idle state at `pose` (column-major `O_T_EE`) with the TCP `F_T_EE` (column-major;
    /// the nominal end effector `F_T_NE`, `NE_T_EE` identity), at rest under gravity (the base
    /// acceleration `O_ddP_O` as measured at rest), everything else neutral.
    pub fn idle_at(pose: [f64; 16], flange_to_tcp: [f64; 16]) -> Self {
        let mut identity = [0.0; 16];
        for i in 0..4 {
            identity[i * 5] = 1.0;
        }
        Self {
            message_id: 0,
            O_T_EE: pose,
            O_T_EE_d: pose,
            F_T_EE: flange_to_tcp,
            EE_T_K: identity,
            F_T_NE: flange_to_tcp,
            NE_T_EE: identity,
            m_ee: 0.73,
            I_ee: [0.0; 9],
            F_x_Cee: [0.0; 3],
            m_load: 0.0,
            I_load: [0.0; 9],
            F_x_Cload: [0.0; 3],
            elbow: [0.0, -1.0],
            elbow_d: [0.0, -1.0],
            tau_J: [0.0; 7],
            tau_J_d: [0.0; 7],
            dtau_J: [0.0; 7],
            q: [0.0; 7],
            q_d: [0.0; 7],
            dq: [0.0; 7],
            dq_d: [0.0; 7],
            ddq_d: [0.0; 7],
            joint_contact: [0.0; 7],
            cartesian_contact: [0.0; 6],
            joint_collision: [0.0; 7],
            cartesian_collision: [0.0; 6],
            tau_ext_hat_filtered: [0.0; 7],
            O_F_ext_hat_K: [0.0; 6],
            K_F_ext_hat_K: [0.0; 6],
            O_dP_EE_d: [0.0; 6],
            O_ddP_O: [0.0, 0.0, -9.81],
            elbow_c: [0.0, -1.0],
            delbow_c: [0.0; 2],
            ddelbow_c: [0.0; 2],
            O_T_EE_c: pose,
            O_dP_EE_c: [0.0; 6],
            O_ddP_EE_c: [0.0; 6],
            theta: [0.0; 7],
            dtheta: [0.0; 7],
            motion_generator_mode: MOTION_GENERATOR_IDLE,
            controller_mode: 0,
            errors: ErrorFlags::default(),
            robot_mode: robot_mode::IDLE,
            control_command_success_rate: 1.0,
        }
    }
}

/// The motion part of a robot command (`MotionGeneratorCommandPacked`).
// The fields are libfranka's own, in its order and with its names (the wire layout is
// the order); their meaning is libfranka's `RobotState` documentation.
#[allow(missing_docs)]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MotionCommandWire {
    pub q_c: [f64; 7],
    pub dq_c: [f64; 7],
    pub O_T_EE_c: [f64; 16],
    pub O_dP_EE_c: [f64; 6],
    pub elbow_c: [f64; 2],
    pub valid_elbow: bool,
    pub motion_generation_finished: bool,
}

/// The command the client answers every state with (`RobotCommand`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RobotCommandWire {
    /// The `message_id` of the state it answers.
    pub message_id: u64,
    /// Motion generator command.
    pub motion: MotionCommandWire,
    /// Torque command (unused for Cartesian pose motions).
    pub tau_J_d: [f64; 7],
}

/// bincode 1.x encoding as libfranka-rs does it.
pub fn encode<T: Serialize>(value: &T) -> Vec<u8> {
    bincode::serialize(value).expect("plain data always encodes")
}

/// bincode 1.x decoding as libfranka-rs does it.
pub fn decode<'a, T: Deserialize<'a>>(bytes: &'a [u8]) -> Option<T> {
    bincode::deserialize(bytes).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encoded_sizes_match_libfranka_rs_packed_structs() {
        // size_of::<T>() of libfranka-rs's #[repr(packed)] structs, which it checks on receipt.
        assert_eq!(
            encode(&CommandHeader {
                command: 0,
                command_id: 0,
                size: 0
            })
            .len(),
            HEADER_SIZE
        );
        // The sum of RobotStateIntern's packed fields: 8 + 6·128 + … + 82 error flags + 1 + 8.
        assert_eq!(
            encode(&RobotStateWire::idle_at([0.0; 16], [0.0; 16])).len(),
            2373
        );
        let cmd = RobotCommandWire {
            message_id: 0,
            motion: MotionCommandWire {
                q_c: [0.0; 7],
                dq_c: [0.0; 7],
                O_T_EE_c: [0.0; 16],
                O_dP_EE_c: [0.0; 6],
                elbow_c: [0.0; 2],
                valid_elbow: false,
                motion_generation_finished: false,
            },
            tau_J_d: [0.0; 7],
        };
        assert_eq!(encode(&cmd).len(), 8 + 56 + 56 + 128 + 48 + 16 + 2 + 56);
    }
}
