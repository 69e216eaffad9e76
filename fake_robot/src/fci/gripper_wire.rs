//! Byte-level mirrors of the Franka Hand's protocol as libfranka 0.9 speaks it (libfranka-rs
//! `src/gripper/types.rs`, libfranka `gripper_types.h`): TCP port 1338, version 3, packed
//! little-endian structs; the command and status enums travel as u16.

use serde::{Deserialize, Serialize};

/// The Hand protocol version libfranka 0.9 speaks.
pub const VERSION: u16 = 3;
/// The Hand's TCP port.
pub const COMMAND_PORT: u16 = 1338;
/// Size of [`CommandHeader`] on the wire.
pub const HEADER_SIZE: usize = 10;

/// `Command` values.
pub mod command {
    /// Connect request.
    pub const CONNECT: u16 = 0;
    /// Homing: the fingers open fully (and so measure the maximum width).
    pub const HOMING: u16 = 1;
    /// Grasp an object.
    pub const GRASP: u16 = 2;
    /// Move the fingers to a width.
    pub const MOVE: u16 = 3;
    /// Stop the running move or grasp.
    pub const STOP: u16 = 4;
}

/// `Status` values.
pub mod status {
    /// Done as asked.
    pub const SUCCESS: u16 = 0;
    /// Refused or failed (libfranka: "Command failed!").
    pub const FAIL: u16 = 1;
    /// Ran, but not to success (a grasp that holds nothing within its tolerances).
    pub const UNSUCCESSFUL: u16 = 2;
    /// Interrupted by a stop or a later command (libfranka: "Command aborted!").
    pub const ABORTED: u16 = 3;
}

/// Every TCP message starts with this header; `size` counts the whole message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CommandHeader {
    /// The [`command`] value.
    pub command: u16,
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
    /// [`status::SUCCESS`], or [`status::FAIL`] for another version.
    pub status: u16,
    /// The Hand's protocol version.
    pub version: u16,
}

/// The response to Homing, Grasp, Move and Stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct StatusResponse {
    /// Header.
    pub header: CommandHeader,
    /// The [`status`] value.
    pub status: u16,
}

/// Body of a Move request.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MoveRequest {
    /// Target opening (m).
    pub width: f64,
    /// Speed (m/s).
    pub speed: f64,
}

/// Body of a Grasp request.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GraspRequest {
    /// The object's expected width (m).
    pub width: f64,
    /// How much narrower the grasp may end (m).
    pub epsilon_inner: f64,
    /// How much wider the grasp may end (m).
    pub epsilon_outer: f64,
    /// Closing speed (m/s).
    pub speed: f64,
    /// Grasping force (N).
    pub force: f64,
}

/// The Hand's state, streamed over UDP (`GripperStateIntern`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GripperStateWire {
    /// Milliseconds since the Hand started (libfranka's `GripperState::time`).
    pub message_id: u32,
    /// Opening (m).
    pub width: f64,
    /// Widest opening, as measured by homing (m).
    pub max_width: f64,
    /// Whether an object is held.
    pub is_grasped: bool,
    /// Temperature (°C).
    pub temperature: u16,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fci::wire::encode;

    #[test]
    fn encoded_sizes_match_libfranka_packed_structs() {
        let header = CommandHeader {
            command: 0,
            command_id: 0,
            size: 0,
        };
        assert_eq!(encode(&header).len(), HEADER_SIZE);
        let connect = ConnectResponse {
            header,
            status: 0,
            version: 3,
        };
        assert_eq!(encode(&connect).len(), 14);
        let state = GripperStateWire {
            message_id: 0,
            width: 0.0,
            max_width: 0.0,
            is_grasped: false,
            temperature: 0,
        };
        assert_eq!(encode(&state).len(), 4 + 8 + 8 + 1 + 2);
        let grasp = GraspRequest {
            width: 0.0,
            epsilon_inner: 0.0,
            epsilon_outer: 0.0,
            speed: 0.0,
            force: 0.0,
        };
        assert_eq!(encode(&grasp).len(), 40);
    }
}
