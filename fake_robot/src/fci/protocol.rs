//! The two FCI protocol generations the fake serves, behind one vocabulary: protocol 5
//! (libfranka 0.9, the Panda on system ≥ 4.2.1) and protocol 10 (libfranka 0.18–0.21, the
//! Franka Research 3 on system ≥ 5.9). The server speaks in [`Request`]s and [`MoveStatus`]es;
//! this module turns them into each generation's numbers and messages.

use super::wire::{self, MoveRequest, RobotCommandWire, RobotStateWire};
use super::wire_v10::{self as v10, MoveRequestV10, RobotCommandV10, RobotStateV10};

/// An FCI protocol generation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protocol {
    /// Version 5: libfranka 0.9 and libfranka-rs 0.9 (Panda).
    V5,
    /// Version 10: libfranka 0.18–0.21, pylibfranka, franka-rs (FR3).
    V10,
}

/// A request, whatever its number in the generation spoken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    /// Connect.
    Connect,
    /// Start a motion.
    Move,
    /// Stop the motion.
    StopMove,
    /// The Cartesian limit box (protocol 5).
    GetCartesianLimit,
    /// Automatic error recovery.
    AutomaticErrorRecovery,
    /// The model library download (protocol 5).
    LoadModelLibrary,
    /// The robot's URDF (protocol 10).
    GetRobotModel,
    /// A setter (collision behaviour, impedances, guiding mode, frames, load; filters in 5).
    Setter,
    /// A number the generation does not use.
    Unknown,
}

/// How a Move request is answered.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MoveStatus {
    /// The motion finished.
    Success,
    /// The motion started.
    MotionStarted,
    /// Preempted by a stop or the client leaving.
    Preempted,
    /// Not possible now (a reflex active, a motion running, a controller not simulated).
    CommandNotPossible,
    /// A field out of range.
    InvalidArgument,
    /// Aborted by a reflex.
    ReflexAborted,
}

impl Protocol {
    /// The generation whose version number is `version`.
    pub fn from_version(version: u16) -> Option<Self> {
        match version {
            wire::PROTOCOL_VERSION => Some(Self::V5),
            v10::PROTOCOL_VERSION => Some(Self::V10),
            _ => None,
        }
    }

    /// Its version number, as Connect announces it.
    pub fn version(self) -> u16 {
        match self {
            Self::V5 => wire::PROTOCOL_VERSION,
            Self::V10 => v10::PROTOCOL_VERSION,
        }
    }

    /// What the request numbered `command` is.
    pub fn request(self, command: u32) -> Request {
        use wire::command as c5;
        match (self, command) {
            (_, 0) => Request::Connect,
            (_, 1) => Request::Move,
            (_, 2) => Request::StopMove,
            (Self::V5, c5::GET_CARTESIAN_LIMIT) => Request::GetCartesianLimit,
            (Self::V5, c5::AUTOMATIC_ERROR_RECOVERY) => Request::AutomaticErrorRecovery,
            (Self::V5, c5::LOAD_MODEL_LIBRARY) => Request::LoadModelLibrary,
            (Self::V5, 4..=11) => Request::Setter,
            (Self::V10, v10::command::AUTOMATIC_ERROR_RECOVERY) => Request::AutomaticErrorRecovery,
            (Self::V10, v10::command::GET_ROBOT_MODEL) => Request::GetRobotModel,
            (Self::V10, c) if v10::command::SETTERS.contains(&c) => Request::Setter,
            _ => Request::Unknown,
        }
    }

    /// The number of `status` in a Move response.
    pub fn move_status(self, status: MoveStatus) -> u8 {
        use wire::move_status as s5;
        use MoveStatus::*;
        match (self, status) {
            (_, Success) => s5::SUCCESS,
            (_, MotionStarted) => s5::MOTION_STARTED,
            (_, Preempted) => s5::PREEMPTED,
            (Self::V5, CommandNotPossible) => s5::COMMAND_NOT_POSSIBLE_REJECTED,
            (Self::V5, InvalidArgument) => s5::INVALID_ARGUMENT_REJECTED,
            (Self::V5, ReflexAborted) => s5::REFLEX_ABORTED,
            (Self::V10, CommandNotPossible) => v10::move_status::COMMAND_NOT_POSSIBLE_REJECTED,
            (Self::V10, InvalidArgument) => v10::move_status::INVALID_ARGUMENT_REJECTED,
            (Self::V10, ReflexAborted) => v10::move_status::REFLEX_ABORTED,
        }
    }

    /// A Move request's body as its protocol-5 fields, or why it is refused: a body that does
    /// not parse or names a mode the generation lacks is an invalid argument; protocol 10's
    /// asynchronous joint motion generator is not simulated (not possible).
    pub fn decode_move(self, body: &[u8]) -> Result<MoveRequest, MoveStatus> {
        let (request, highest_mode, asynchronous) = match self {
            Self::V5 => {
                let m = wire::decode::<MoveRequest>(body).filter(|_| body.len() == 56);
                (m.ok_or(MoveStatus::InvalidArgument)?, 3, false)
            }
            Self::V10 => {
                let m = wire::decode::<MoveRequestV10>(body).filter(|_| body.len() == 113);
                let m = m.ok_or(MoveStatus::InvalidArgument)?;
                let request = MoveRequest {
                    controller_mode: m.controller_mode,
                    motion_generator_mode: m.motion_generator_mode,
                    maximum_path_deviation: m.maximum_path_deviation,
                    maximum_goal_deviation: m.maximum_goal_deviation,
                };
                (
                    request,
                    v10::MOTION_GENERATOR_NONE,
                    m.use_async_motion_generator,
                )
            }
        };
        let deviations_ok = request
            .maximum_path_deviation
            .iter()
            .chain(&request.maximum_goal_deviation)
            .all(|d| d.is_finite() && *d >= 0.0);
        if request.controller_mode > 2
            || request.motion_generator_mode > highest_mode
            || !deviations_ok
        {
            return Err(MoveStatus::InvalidArgument);
        }
        if asynchronous {
            return Err(MoveStatus::CommandNotPossible);
        }
        Ok(request)
    }

    /// The state as this generation streams it.
    pub fn encode_state(self, state: &RobotStateWire) -> Vec<u8> {
        match self {
            Self::V5 => wire::encode(state),
            Self::V10 => wire::encode(&RobotStateV10::from(state)),
        }
    }

    /// A client's command datagram, if it is one of this generation's.
    pub fn decode_command(self, datagram: &[u8]) -> Option<RobotCommandWire> {
        match self {
            Self::V5 => {
                wire::decode::<RobotCommandWire>(datagram).filter(|_| datagram.len() == 370)
            }
            Self::V10 => wire::decode::<RobotCommandV10>(datagram)
                .filter(|_| datagram.len() == 371)
                .map(RobotCommandWire::from),
        }
    }
}
