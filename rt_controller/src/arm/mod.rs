//! Arm backends behind one trait: the controller's cycle does not know which arm it drives.
//!
//! An [`Arm`] owns the 1 kHz loop (the mock's absolute-deadline timer, or libfranka-rs's
//! callback) and calls a [`CycleHandler`] once per cycle with the arm state; the handler
//! returns the next commanded pose. Blocking gripper calls live behind [`gripper::Gripper`]
//! on their own thread. [`build`] makes the configured backend: `franka` always, `mock` and
//! `fake-franka` with the `sim` feature (the simulated Panda of `osil-fake-robot`).

#[cfg(feature = "sim")]
pub mod fake;
pub mod fci;
pub mod franka;
pub mod franka_rs;
pub mod gripper;
#[cfg(feature = "sim")]
pub mod mock;

use nalgebra::Isometry3;
use osil_shared::config::{Backend, ControllerConfig, FrankaClient, FrankaConfig};
use osil_shared::kinematics::Joints;
pub use osil_shared::reflex::Reflex;

use crate::profile::CycleRecorder;
use crate::rt::Clock;

/// What the controller sees of the arm each cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmState {
    /// Measured `O_T_EE`.
    pub pose: Isometry3<f64>,
    /// Last commanded `O_T_EE_c`.
    pub commanded: Isometry3<f64>,
    /// Gripper opening (m).
    pub gripper_width_m: f64,
    /// Arm time since it started (s).
    pub time_s: f64,
    /// The commanded joint positions (`q_d`), where the arm reports its joints (the mock
    /// arm, at Cartesian level, has none).
    pub joints: Option<Joints>,
}

/// The handler's answer for one cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CycleOutput {
    /// Command this pose and keep going.
    Continue(Isometry3<f64>),
    /// Command this pose (the arm must be at rest there) and end the motion.
    Finish(Isometry3<f64>),
}

/// The controller's per-cycle logic, called from the real-time loop.
pub trait CycleHandler {
    /// Called when a motion starts, with the arm's state at that moment.
    fn on_start(&mut self, state: &ArmState);
    /// Called once per cycle; `elapsed_cycles` is 1 normally, more after lost cycles.
    fn on_cycle(&mut self, state: &ArmState, elapsed_cycles: u32) -> CycleOutput;
}

/// Why a control session ended abnormally.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ArmError {
    /// The arm stopped with a reflex.
    #[error("reflex: {}", reflexes.iter().map(|r| r.name()).collect::<Vec<_>>().join(", "))]
    Reflex {
        /// The reasons the arm gave.
        reflexes: Vec<Reflex>,
        /// The arm's own message, if any.
        detail: String,
    },
    /// The connection to the arm failed or was refused.
    #[error("connection: {0}")]
    Connection(String),
    /// The arm software speaks another protocol version.
    #[error(
        "incompatible Franka protocol: the robot speaks version {server}, the client {library} (libfranka-rs speaks 5; franka-rs 10 and 5: `[arm] client`)"
    )]
    IncompatibleVersion {
        /// The robot's version.
        server: u16,
        /// The library's version.
        library: u16,
    },
    /// The controller produced an unusable command (it stopped the motion instead).
    #[error("controller: {0}")]
    Controller(String),
    /// The FCI client panicked; the motion was abandoned (the robot stops on lost commands).
    #[error("the FCI client panicked: {0}")]
    Panic(String),
    /// The configuration asks for an arm this build cannot make.
    #[error("config: {0}")]
    Config(String),
    /// Anything else the arm reported.
    #[error("{0}")]
    Other(String),
}

/// A robot arm the controller can drive at 1 kHz.
pub trait Arm: Send {
    /// A short name for reports ("mock", "franka", "fake-franka").
    fn name(&self) -> &'static str;
    /// Reads the current state outside a motion.
    fn read_state(&mut self) -> Result<ArmState, ArmError>;
    /// Runs one motion: calls `handler` every cycle until it returns [`CycleOutput::Finish`] or the
    /// arm fails; records per-cycle timing into `recorder`. Runs on the calling thread.
    fn control(
        &mut self,
        handler: &mut dyn CycleHandler,
        recorder: &mut CycleRecorder,
    ) -> Result<(), ArmError>;
    /// Franka's automatic error recovery after a reflex.
    fn recover(&mut self) -> Result<(), ArmError>;
    /// The gripper, to be driven from a non-real-time thread (None: no gripper attached).
    fn take_gripper(&mut self) -> Option<Box<dyn gripper::Gripper>>;
    /// Offers to serve `link`'s requests from the cycle itself (wait-free), instead of a
    /// gripper thread; true if the arm does (the mock arm on the virtual clock).
    fn serve_gripper_in_cycle(&mut self, _link: &std::sync::Arc<gripper::GripperLink>) -> bool {
        false
    }
}

/// The robot end of the wire when it runs in this process (the fake Franka): kept alive as
/// long as the arm that talks to it, and asked for what only it can measure.
pub trait InProcessRobot: Send {
    /// Wire-level round trips from each state sent to its command received (ns), since the
    /// last call.
    fn drain_round_trips_ns(&self) -> Vec<u64>;
}

/// An arm ready to drive, and the robot it talks to when that runs in this process.
pub struct BuiltArm {
    /// The arm.
    pub arm: Box<dyn Arm>,
    /// The in-process robot (`fake-franka`), if any.
    pub robot: Option<Box<dyn InProcessRobot>>,
}

/// The simulated Panda of `[arm.sim]`: in MuJoCo's physics when `[arm.sim.mujoco]` names a
/// scene (its world's state published on the link's instance), else with its own lag — with
/// its joints (`joints`, the fake Franka's) or at Cartesian level (the mock arm's).
#[cfg(feature = "sim")]
pub fn simulated_panda(
    config: &ControllerConfig,
    joints: bool,
) -> Result<osil_fake_robot::panda::SimPanda, ArmError> {
    use osil_fake_robot::panda::SimPanda;
    let sim = &config.arm.sim;
    match &sim.mujoco {
        None if joints => Ok(SimPanda::with_joints(sim)),
        None => Ok(SimPanda::new(sim)),
        #[cfg(feature = "mujoco")]
        Some(mujoco) => {
            let plant = osil_mujoco::MujocoPlant::load(mujoco, Some(&config.link.instance))
                .map_err(|e| ArmError::Config(format!("[arm.sim.mujoco]: {e}")))?;
            Ok(SimPanda::with_plant(sim, Box::new(plant)))
        }
        #[cfg(not(feature = "mujoco"))]
        Some(_) => Err(ArmError::Config(
            "[arm.sim.mujoco] needs rt_controller built with the `mujoco` feature (cargo build --features mujoco, through scripts/with_mujoco.sh)".into(),
        )),
    }
}

/// Connects to a Franka at `config.address` through `client` (`name` for reports).
pub fn connect_franka(
    client: FrankaClient,
    config: &FrankaConfig,
    name: &'static str,
) -> Result<Box<dyn Arm>, ArmError> {
    Ok(match client {
        FrankaClient::LibfrankaRs => Box::new(franka::FrankaArm::connect(config, name)?),
        FrankaClient::FrankaRs => Box::new(franka_rs::FrankaRsArm::connect(config, name)?),
    })
}

/// Builds the configured backend: connects to the robot (`franka`), or starts the simulated
/// Panda on `clock` (`mock`) or the fake Franka and connects to it (`fake-franka`).
pub fn build(config: &ControllerConfig, clock: &Clock) -> Result<BuiltArm, ArmError> {
    match config.arm.backend {
        Backend::Franka => {
            let franka = config.arm.franka.as_ref().ok_or_else(|| {
                ArmError::Config("[arm.franka] is required for backend \"franka\"".into())
            })?;
            Ok(BuiltArm {
                arm: connect_franka(config.arm.client, franka, "franka")?,
                robot: None,
            })
        }
        #[cfg(feature = "sim")]
        Backend::Mock => Ok(BuiltArm {
            arm: Box::new(mock::MockArm::around(
                simulated_panda(config, false)?,
                &config.arm.sim,
                clock,
            )),
            robot: None,
        }),
        #[cfg(feature = "sim")]
        Backend::FakeFranka => fake::connect(config, simulated_panda(config, true)?),
        #[cfg(not(feature = "sim"))]
        backend @ (Backend::Mock | Backend::FakeFranka) => {
            let _ = clock;
            Err(ArmError::Config(format!(
                "backend \"{}\" is simulated, and this rt_controller was built without the `sim` feature (a deployment build): use backend \"franka\"",
                backend.name()
            )))
        }
    }
}
