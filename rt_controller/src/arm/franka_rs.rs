//! The `franka` backend through franka-rs 0.4 (`[arm] client = "franka-rs"`): FCI protocol 10
//! (the Franka Research 3 on system ≥ 5.9, as libfranka 0.18–0.21), falling back to protocol 5
//! (the Panda) when the robot answers with it. The same [`Arm`] as libfranka-rs's
//! ([`super::franka`]): franka-rs runs the 1 kHz loop and calls our closure with each state; a
//! panic inside it is caught and drops the connection (the robot stops on the lost commands).

use franka_rs::{CartesianPose, ControllerMode, FrankaError, RealtimeConfig, Robot, RobotState};
use osil_shared::config::{FrankaConfig, RealtimePolicy};

use super::fci::{self, CycleBridge};
use super::gripper::Gripper;
use super::{Arm, ArmError, ArmState, CycleHandler, Reflex};
use crate::profile::CycleRecorder;

/// franka-rs's filter off: we plan within the limits ourselves.
const NO_FILTER_HZ: f64 = 1000.0;

/// Turns a franka-rs error into an error the user reads.
pub fn arm_error_from(e: FrankaError) -> ArmError {
    match e {
        FrankaError::IncompatibleVersion {
            server_version,
            library_version,
        } => ArmError::IncompatibleVersion {
            server: server_version,
            library: library_version,
        },
        FrankaError::Network(message) => ArmError::Connection(message),
        FrankaError::Control(exception) => {
            let reflexes = Reflex::parse_all(&exception.message);
            if reflexes.is_empty() {
                ArmError::Other(exception.message)
            } else {
                ArmError::Reflex {
                    reflexes,
                    detail: exception.message,
                }
            }
        }
        other => ArmError::Other(other.to_string()),
    }
}

/// A Franka reached through franka-rs.
pub struct FrankaRsArm {
    robot: Option<Robot>,
    address: String,
    config: FrankaConfig,
    name: &'static str,
}

impl FrankaRsArm {
    /// Connects to the FCI at `config.address` (protocol 10, else 5; `name` tells reports which
    /// arm this is).
    pub fn connect(config: &FrankaConfig, name: &'static str) -> Result<Self, ArmError> {
        let realtime = match config.realtime {
            RealtimePolicy::Enforce => RealtimeConfig::Enforce,
            RealtimePolicy::Ignore => RealtimeConfig::Ignore,
        };
        let address = config.address.clone();
        let target = address.clone();
        let robot = fci::connect_within(&address, move || {
            Robot::new(&target, realtime).map_err(arm_error_from)
        })?;
        Ok(Self {
            robot: Some(robot),
            address,
            config: config.clone(),
            name,
        })
    }

    /// The FCI protocol version the robot and franka-rs agreed on.
    pub fn server_version(&self) -> Option<u16> {
        self.robot.as_ref().map(|r| r.server_version())
    }

    /// Runs `f` on the robot, turning a panic into an error and dropping the connection.
    fn guarded<T>(
        &mut self,
        f: impl FnOnce(&Robot) -> Result<T, FrankaError>,
    ) -> Result<T, ArmError> {
        let robot = self.robot.as_ref().ok_or_else(|| {
            ArmError::Connection("the connection was dropped after a franka-rs panic".into())
        })?;
        let result = fci::contained(|| f(robot), arm_error_from);
        if matches!(result, Err(ArmError::Panic(_))) {
            self.robot = None;
        }
        result
    }
}

impl Arm for FrankaRsArm {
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
        let cutoff = self.config.cutoff_frequency_hz.min(NO_FILTER_HZ);
        let mut bridge = CycleBridge::new(handler, recorder);
        self.guarded(|robot| {
            robot.control_cartesian_pose(
                |state: &RobotState, period: franka_rs::Duration| -> CartesianPose {
                    let (pose, finished) = bridge.on_state(
                        &state.O_T_EE,
                        &state.O_T_EE_c,
                        &state.q_d,
                        state.time.as_secs_f64(),
                        period.as_millis(),
                    );
                    let mut command = CartesianPose::new(pose);
                    command.motion_finished = finished;
                    command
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
            franka_rs::Gripper::new(&self.address).map_err(arm_error_from)
        })?;
        Some(Box::new(FrankaRsGripper { gripper }))
    }
}

/// The Franka Hand through franka-rs (blocking TCP calls; runs on the gripper thread).
pub struct FrankaRsGripper {
    gripper: franka_rs::Gripper,
}

impl Gripper for FrankaRsGripper {
    fn move_to(&mut self, width_m: f64, speed_m_s: f64) -> Result<(), ArmError> {
        let g = &self.gripper;
        fci::contained(|| g.move_gripper(width_m, speed_m_s), arm_error_from).map(|_| ())
    }

    fn grasp(&mut self, width_m: f64, speed_m_s: f64, force_n: f64) -> Result<bool, ArmError> {
        let (g, outer) = (&self.gripper, fci::GRASP_EPSILON_OUTER_M);
        fci::contained(
            || g.grasp(width_m, speed_m_s, force_n, width_m, outer),
            arm_error_from,
        )
    }

    fn width(&mut self) -> Result<f64, ArmError> {
        let g = &self.gripper;
        fci::contained(|| g.read_once(), arm_error_from).map(|s| s.width)
    }
}
