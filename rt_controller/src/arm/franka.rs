//! The `franka` backend: a real Franka (or the fake Franka) through libfranka-rs 0.9.
//!
//! libfranka-rs runs the 1 kHz loop itself and calls our closure with each state; we run the
//! same [`CycleHandler`] inside it. libfranka-rs panics on some failures (NaN poses, socket
//! errors, no state within 1 s): every call into it is wrapped in `catch_unwind`, and after a
//! panic the robot handle is dropped — closing the connection, so the arm stops on the lost
//! commands — and the panic becomes an [`ArmError::Panic`] the user can read.

use std::time::Duration;

use franka::exception::FrankaException;
use franka::{CartesianPose, ControllerMode, MotionFinished, RealtimeConfig, Robot, RobotState};
use osil_shared::config::{FrankaConfig, RealtimePolicy};

use super::fci::{self, CycleBridge};
use super::gripper::Gripper;
use super::{Arm, ArmError, ArmState, CycleHandler, Reflex};
use crate::profile::CycleRecorder;

/// States libfranka-rs keeps for the message of a motion's exception. One, not its default
/// 50: its log ring (`Logger::flush`) hands the records back rotated, so one reflex in 50 finds
/// the newest record first and the client panics subtracting their times ("overflow when
/// subtracting durations") instead of reporting the reflex. With one record the arithmetic is
/// skipped; the reflex names come from the robot state as before.
const CLIENT_LOG_SIZE: usize = 1;

/// A Franka arm reached through libfranka-rs.
pub struct FrankaArm {
    robot: Option<Robot>,
    address: String,
    config: FrankaConfig,
    name: &'static str,
}

/// Turns a libfranka-rs exception into an error the user reads.
pub fn arm_error_from(e: FrankaException) -> ArmError {
    match e {
        FrankaException::IncompatibleLibraryVersionError {
            server_version,
            library_version,
        } => ArmError::IncompatibleVersion {
            server: server_version,
            library: library_version,
        },
        FrankaException::NetworkException { message } => ArmError::Connection(message),
        FrankaException::ControlException { error, .. } => {
            let reflexes = Reflex::parse_all(&error);
            if reflexes.is_empty() {
                ArmError::Other(error)
            } else {
                ArmError::Reflex {
                    reflexes,
                    detail: error,
                }
            }
        }
        other => ArmError::Other(other.to_string()),
    }
}

impl FrankaArm {
    /// Connects to the FCI at `config.address` (`name` tells reports which arm this is).
    pub fn connect(config: &FrankaConfig, name: &'static str) -> Result<Self, ArmError> {
        let realtime = match config.realtime {
            RealtimePolicy::Enforce => RealtimeConfig::Enforce,
            RealtimePolicy::Ignore => RealtimeConfig::Ignore,
        };
        let address = config.address.clone();
        let target = address.clone();
        let robot = fci::connect_within(&address, move || {
            Robot::new(&target, realtime, Some(CLIENT_LOG_SIZE)).map_err(arm_error_from)
        })?;
        Ok(Self {
            robot: Some(robot),
            address,
            config: config.clone(),
            name,
        })
    }

    fn robot(&mut self) -> Result<&mut Robot, ArmError> {
        self.robot.as_mut().ok_or_else(|| {
            ArmError::Connection("the connection was dropped after a libfranka-rs panic".into())
        })
    }

    /// Runs `f` on the robot, turning a panic into an error and dropping the connection.
    fn guarded<T>(
        &mut self,
        f: impl FnOnce(&mut Robot) -> Result<T, FrankaException>,
    ) -> Result<T, ArmError> {
        let robot = self.robot()?;
        let result = fci::contained(|| f(robot), arm_error_from);
        if matches!(result, Err(ArmError::Panic(_))) {
            self.robot = None;
        }
        result
    }
}

impl Arm for FrankaArm {
    fn name(&self) -> &'static str {
        self.name
    }

    fn read_state(&mut self) -> Result<ArmState, ArmError> {
        let state = self.guarded(|r| r.read_once())?;
        fci::resting_state(&state.O_T_EE, &state.q_d, state.time.as_secs_f64())
    }

    fn control(
        &mut self,
        handler: &mut dyn CycleHandler,
        recorder: &mut CycleRecorder,
    ) -> Result<(), ArmError> {
        let cutoff = self.config.cutoff_frequency_hz;
        let mut bridge = CycleBridge::new(handler, recorder);
        self.guarded(|robot| {
            robot.control_cartesian_pose(
                |state: &RobotState, period: &Duration| -> CartesianPose {
                    let (pose, finished) = bridge.on_state(
                        &state.O_T_EE,
                        &state.O_T_EE_c,
                        &state.q_d,
                        state.time.as_secs_f64(),
                        period.as_millis() as u64,
                    );
                    let command = CartesianPose::new(pose, None);
                    if finished {
                        command.motion_finished()
                    } else {
                        command
                    }
                },
                ControllerMode::JointImpedance,
                false,
                cutoff,
            )
        })
    }

    fn recover(&mut self) -> Result<(), ArmError> {
        self.guarded(|r| r.automatic_error_recovery())
    }

    fn take_gripper(&mut self) -> Option<Box<dyn Gripper>> {
        let gripper = fci::open_gripper(self.config.gripper, &self.address, || {
            franka::Gripper::new(&self.address).map_err(arm_error_from)
        })?;
        Some(Box::new(FrankaGripper { gripper }))
    }
}

/// The Franka Hand through libfranka-rs (blocking TCP calls; runs on the gripper thread).
pub struct FrankaGripper {
    gripper: franka::Gripper,
}

impl Gripper for FrankaGripper {
    fn move_to(&mut self, width_m: f64, speed_m_s: f64) -> Result<(), ArmError> {
        let g = &mut self.gripper;
        fci::contained(|| g.move_gripper(width_m, speed_m_s), arm_error_from).map(|_| ())
    }

    fn grasp(&mut self, width_m: f64, speed_m_s: f64, force_n: f64) -> Result<bool, ArmError> {
        let (g, outer) = (&mut self.gripper, Some(fci::GRASP_EPSILON_OUTER_M));
        fci::contained(
            || g.grasp(width_m, speed_m_s, force_n, Some(width_m), outer),
            arm_error_from,
        )
    }

    fn width(&mut self) -> Result<f64, ArmError> {
        let g = &mut self.gripper;
        fci::contained(|| g.read_once(), arm_error_from).map(|s| s.width)
    }
}
