//! The `franka` backend: a real Franka (or the fake Franka) through libfranka-rs 0.9.
//!
//! libfranka-rs runs the 1 kHz loop itself and calls our closure with each state; we run the
//! same [`CycleHandler`] inside it. libfranka-rs panics on some failures (NaN poses, socket
//! errors, no state within 1 s): every call into it is wrapped in `catch_unwind`, and after a
//! panic the robot handle is dropped — closing the connection, so the arm stops on the lost
//! commands — and the panic becomes an [`ArmError::Panic`] the user can read.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::time::Duration;

use franka::exception::FrankaException;
use franka::{CartesianPose, ControllerMode, MotionFinished, RealtimeConfig, Robot, RobotState};
use nalgebra::Isometry3;
use osil_shared::config::{FrankaConfig, RealtimePolicy};
use osil_shared::se3::{isometry_from_franka, isometry_to_franka};

use super::gripper::Gripper;
use super::{Arm, ArmError, ArmState, CycleHandler, CycleOutput, Reflex};
use crate::profile::{CycleRecorder, CycleSample};
use crate::rt::now_ns;

/// A Franka arm reached through libfranka-rs.
pub struct FrankaArm {
    robot: Option<Robot>,
    address: String,
    config: FrankaConfig,
    name: &'static str,
}

fn panic_message(payload: Box<dyn std::any::Any + Send>) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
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

fn state_from(robot_state: &RobotState, fallback: &ArmState, gripper_width_m: f64) -> ArmState {
    ArmState {
        pose: isometry_from_franka(&robot_state.O_T_EE).unwrap_or(fallback.pose),
        commanded: isometry_from_franka(&robot_state.O_T_EE_c).unwrap_or(fallback.commanded),
        gripper_width_m,
        time_s: robot_state.time.as_secs_f64(),
    }
}

/// How long connecting to the robot may take.
const CONNECT_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(5);

impl FrankaArm {
    /// Connects to the FCI at `config.address` (`name` tells reports which arm this is).
    pub fn connect(config: &FrankaConfig, name: &'static str) -> Result<Self, ArmError> {
        let realtime = match config.realtime {
            RealtimePolicy::Enforce => RealtimeConfig::Enforce,
            RealtimePolicy::Ignore => RealtimeConfig::Ignore,
        };
        let address = config.address.clone();
        // libfranka-rs waits for the robot's answer without a timeout: it connects on a
        // thread of its own, and a robot that does not answer in time is an error (the
        // thread is left to end with the connection).
        let (tx, rx) = std::sync::mpsc::channel();
        let target = address.clone();
        std::thread::Builder::new()
            .name("franka-connect".into())
            .spawn(move || {
                let _ = tx.send(catch_unwind(|| Robot::new(&target, realtime, None)));
            })
            .map_err(|e| ArmError::Connection(format!("{address}: starting to connect: {e}")))?;
        let connected = rx.recv_timeout(CONNECT_TIMEOUT).map_err(|_| {
            ArmError::Connection(format!(
                "{address}: no answer within {} s (is FCI enabled in Desk, and no other client connected?)",
                CONNECT_TIMEOUT.as_secs()
            ))
        })?;
        let robot = connected
            .map_err(|p| ArmError::Panic(panic_message(p)))?
            .map_err(|e| match arm_error_from(e) {
                ArmError::Connection(m) => ArmError::Connection(format!("{address}: {m}")),
                other => other,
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
        match catch_unwind(AssertUnwindSafe(|| f(robot))) {
            Ok(result) => result.map_err(arm_error_from),
            Err(payload) => {
                self.robot = None;
                Err(ArmError::Panic(panic_message(payload)))
            }
        }
    }
}

impl Arm for FrankaArm {
    fn name(&self) -> &'static str {
        self.name
    }

    fn read_state(&mut self) -> Result<ArmState, ArmError> {
        let state = self.guarded(|r| r.read_once())?;
        let identity = ArmState {
            pose: Isometry3::identity(),
            commanded: Isometry3::identity(),
            gripper_width_m: 0.0,
            time_s: 0.0,
        };
        let pose = isometry_from_franka(&state.O_T_EE)
            .map_err(|e| ArmError::Other(format!("robot reports a bad O_T_EE: {e}")))?;
        Ok(ArmState {
            pose,
            commanded: pose,
            ..state_from(&state, &identity, 0.0)
        })
    }

    fn control(
        &mut self,
        handler: &mut dyn CycleHandler,
        recorder: &mut CycleRecorder,
    ) -> Result<(), ArmError> {
        let cutoff = self.config.cutoff_frequency_hz;
        let mut last: Option<ArmState> = None;
        self.guarded(|robot| {
            robot.control_cartesian_pose(
                |robot_state: &RobotState, period: &Duration| -> CartesianPose {
                    let entered = now_ns();
                    let fallback = last.unwrap_or(ArmState {
                        pose: Isometry3::identity(),
                        commanded: Isometry3::identity(),
                        gripper_width_m: 0.0,
                        time_s: 0.0,
                    });
                    let state = state_from(robot_state, &fallback, fallback.gripper_width_m);
                    if last.is_none() {
                        handler.on_start(&state);
                    }
                    last = Some(state);
                    let elapsed = period.as_millis() as u32;
                    if elapsed == 0 {
                        // libfranka's first call: command exactly where the arm is commanded.
                        return CartesianPose::new(robot_state.O_T_EE_c, None);
                    }
                    let output = handler.on_cycle(&state, elapsed);
                    let compute = now_ns() - entered;
                    recorder.record(CycleSample {
                        start_ns: entered,
                        wakeup_lateness_ns: 0,
                        compute_ns: compute,
                        elapsed_cycles: elapsed,
                    });
                    match output {
                        CycleOutput::Continue(p) => {
                            CartesianPose::new(isometry_to_franka(&p), None)
                        }
                        CycleOutput::Finish(p) => {
                            CartesianPose::new(isometry_to_franka(&p), None).motion_finished()
                        }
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
        if !self.config.gripper {
            return None;
        }
        match catch_unwind(|| franka::Gripper::new(&self.address)) {
            Ok(Ok(g)) => Some(Box::new(FrankaGripper { gripper: g })),
            Ok(Err(e)) => {
                tracing::warn!("gripper at {}: {e}; continuing without it", self.address);
                None
            }
            Err(p) => {
                tracing::warn!(
                    "gripper at {}: libfranka-rs panicked: {}",
                    self.address,
                    panic_message(p)
                );
                None
            }
        }
    }
}

/// The Franka Hand through libfranka-rs (blocking TCP calls; runs on the gripper thread).
pub struct FrankaGripper {
    gripper: franka::Gripper,
}

impl FrankaGripper {
    fn guarded<T>(
        &mut self,
        f: impl FnOnce(&mut franka::Gripper) -> Result<T, FrankaException>,
    ) -> Result<T, ArmError> {
        match catch_unwind(AssertUnwindSafe(|| f(&mut self.gripper))) {
            Ok(r) => r.map_err(arm_error_from),
            Err(p) => Err(ArmError::Panic(panic_message(p))),
        }
    }
}

impl Gripper for FrankaGripper {
    fn move_to(&mut self, width_m: f64, speed_m_s: f64) -> Result<(), ArmError> {
        self.guarded(|g| g.move_gripper(width_m, speed_m_s))
            .map(|_| ())
    }

    fn grasp(&mut self, width_m: f64, speed_m_s: f64, force_n: f64) -> Result<bool, ArmError> {
        // Accept an object anywhere between fully closed and the demo's width + 1 cm.
        self.guarded(|g| g.grasp(width_m, speed_m_s, force_n, Some(width_m), Some(0.01)))
    }

    fn width(&mut self) -> Result<f64, ArmError> {
        self.guarded(|g| g.read_once()).map(|s| s.width)
    }
}
