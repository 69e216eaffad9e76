//! The rig the sequencer works on: a camera on the arm and the passage of time — the seam
//! between the method and the world it runs in. The simulated rig (`eval::sim_rig`, with the
//! `sim` feature) renders the world from the arm's reported pose; a rig on a real arm
//! ([`LiveRig`](super::live_rig::LiveRig)) takes its frames from a [`FrameSource`] on the
//! wall clock.

use nalgebra::Isometry3;
use osil_shared::frame::RgbdFrame;
use osil_shared::frame_source::{CaptureError, FrameSource};
use osil_shared::ipc::{Phase, Reason, RobotState, Status};

use super::operator::{Approval, Motion};
use crate::link::client::command_answer;
use crate::link::state_history::PoseLookupError;
use crate::link::{LinkClientError, SidecarLink};

/// Time the world advances per step: physics follows the arm at this rate, and virtual time
/// is granted in such steps (well inside the controller's watchdog).
pub const STEP_NS: u64 = 10_000_000;

/// Why the rig cannot go on: the link, the controller or the camera failed.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// The link failed.
    #[error(transparent)]
    Link(#[from] LinkClientError),
    /// The controller stopped answering the granted cycles of the virtual clock.
    #[error("the controller stopped answering on the virtual clock: {0}")]
    ControllerStopped(LinkClientError),
    /// No robot state has arrived.
    #[error("no robot state from the controller")]
    NoState,
    /// The camera failed.
    #[error(transparent)]
    Camera(#[from] CaptureError),
    /// The camera has no more frames (a recording's end).
    #[error("the camera has no more frames")]
    CameraEnded,
    /// No frame the rig may use came: the camera stopped, or sends only frames older than the
    /// correction age limit.
    #[error("no usable frame from the camera for {seconds} s (the last was {age_ms:.0} ms old): is it still streaming?")]
    NoFreshFrame {
        /// How long the rig waited (s).
        seconds: f64,
        /// The last frame's age (ms).
        age_ms: f64,
    },
    /// A frame could not be paired with the arm's pose at its exposure.
    #[error("no arm pose at the frame's exposure: {0}")]
    Pairing(PoseLookupError),
    /// The operator stopped the run (Ctrl-C, SIGTERM).
    #[error("stopped by the operator ({0})")]
    Interrupted(&'static str),
}

/// What the sequencer needs from a rig.
pub trait Rig {
    /// The camera on the arm (its intrinsics).
    fn camera(&self) -> &dyn FrameSource;
    /// The hand-eye calibration `T_ee_cam` the run maps `ΔT_cam` through: the camera's own
    /// unless the rig was given a calibration made elsewhere.
    fn hand_eye(&self) -> Isometry3<f64> {
        self.camera().hand_eye()
    }
    /// The rig's time now (ns, the clock the controller stamps states with).
    fn now_ns(&self) -> u64;
    /// Lets about `dt_ns` pass with the arm under the controller; returns the newest state.
    fn advance(&mut self, link: &mut SidecarLink, dt_ns: u64) -> Result<RobotState, RigError>;
    /// Takes a frame now: the image and the robot state at its exposure.
    fn capture(&mut self, link: &mut SidecarLink) -> Result<(RgbdFrame, RobotState), RigError>;
    /// Called when the frame exposed at `capture_ns` has been processed: on the virtual clock
    /// the modelled latency passes, on the wall clock it already has.
    fn processed(&mut self, link: &mut SidecarLink, capture_ns: u64) -> Result<(), RigError>;
    /// Called with each ΔT estimate and the state at its frame's exposure (a simulated rig
    /// scores it against its ground truth; nothing flows back).
    fn estimated(&mut self, _subtask: usize, _at: &RobotState, _delta_cam: &Isometry3<f64>) {}
    /// Called once the arm rests aligned for `subtask` (a simulated rig scores it).
    fn aligned(&mut self, _subtask: usize, _state: &RobotState) {}
    /// Called when the arm has come to rest at `state` after a motion: a live rig uses no
    /// frame exposed before it.
    fn settled(&mut self, _state: &RobotState) {}
    /// Asked before each motion phase (a search move, an alignment, an execution): whether
    /// it may go ahead. A rig with an operator at it asks them; others go ahead.
    fn approve(&mut self, _motion: &Motion) -> Result<Approval, RigError> {
        Ok(Approval::Unattended)
    }
}

/// Why a command did not reach the phase waited for.
#[derive(Debug, Clone, PartialEq)]
pub enum CommandFailure {
    /// The controller faulted or refused it, for this reason.
    Fault(Reason, String),
    /// It did not get there within the rig time allowed.
    Timeout,
}

/// Lets rig time pass until the controller reports command `seq` in one of `phases`, a fault
/// about it, or `timeout_ns` of rig time went by. Link trouble is an `Err`.
pub fn await_command(
    rig: &mut dyn Rig,
    link: &mut SidecarLink,
    seq: u64,
    phases: &[Phase],
    timeout_ns: u64,
) -> Result<Result<Status, CommandFailure>, RigError> {
    let deadline = rig.now_ns() + timeout_ns;
    loop {
        match command_answer(link.statuses(), seq, phases) {
            Some(Ok(s)) => return Ok(Ok(s)),
            Some(Err(s)) => {
                let reason = Reason::from_code(s.reason).unwrap_or(Reason::ArmFailed);
                return Ok(Err(CommandFailure::Fault(reason, s.detail_text())));
            }
            None => {}
        }
        if rig.now_ns() > deadline {
            return Ok(Err(CommandFailure::Timeout));
        }
        rig.advance(link, STEP_NS)?;
    }
}

/// Sends the arm to `pose` (`O_T_EE`) for `subtask` and lets rig time pass until the
/// controller reports the move done, a fault about it, or `timeout_ns` went by (as
/// [`await_command`]).
pub fn move_to(
    rig: &mut dyn Rig,
    link: &mut SidecarLink,
    subtask: u32,
    pose: &Isometry3<f64>,
    timeout_ns: u64,
) -> Result<Result<Status, CommandFailure>, RigError> {
    let seq = link.goto(subtask, pose)?;
    await_command(rig, link, seq, &[Phase::Done], timeout_ns)
}

/// Lets rig time pass until the arm rests: over at least one step of the arm's own clock
/// the commanded pose has not moved, and the measured pose is within 0.5 mm of it. Arm
/// time, not rig time, spaces the two readings compared: a state stream that stalls (a
/// descheduled controller on a busy host) repeats its last state, which would otherwise read
/// as an arm at rest in mid-motion. A reflex raised meanwhile (an arm pushed against
/// something) is a [`CommandFailure::Fault`], an arm still off its commanded pose after
/// `timeout_ns` (held there by a contact) a [`CommandFailure::Timeout`]; link trouble is an
/// `Err`.
pub fn await_rest(
    rig: &mut dyn Rig,
    link: &mut SidecarLink,
    timeout_ns: u64,
) -> Result<Result<RobotState, CommandFailure>, RigError> {
    use osil_shared::ipc::error_bits::REFLEX;
    use osil_shared::se3::{isometry_from_franka, rotation_distance, translation_distance};
    let step_s = STEP_NS as f64 / 1e9;
    let deadline = rig.now_ns() + timeout_ns;
    let mut previous = rig.advance(link, STEP_NS)?;
    let reflexes_before = previous.error_bits & REFLEX;
    loop {
        let state = rig.advance(link, STEP_NS)?;
        if state.error_bits & REFLEX != reflexes_before {
            let detail = "while the arm came to rest".to_string();
            return Ok(Err(CommandFailure::Fault(Reason::Reflex, detail)));
        }
        if state.arm_time_s - previous.arm_time_s >= step_s {
            let pose =
                |m: &[f64; 16]| isometry_from_franka(m).unwrap_or_else(|_| Isometry3::identity());
            let (c0, c1, m1) = (
                pose(&previous.o_t_ee_c),
                pose(&state.o_t_ee_c),
                pose(&state.o_t_ee),
            );
            if translation_distance(&c0, &c1) < 1e-5
                && rotation_distance(&c0, &c1) < 1e-4
                && translation_distance(&c1, &m1) < 5e-4
            {
                rig.settled(&state);
                return Ok(Ok(state));
            }
            previous = state;
        }
        if rig.now_ns() > deadline {
            return Ok(Err(CommandFailure::Timeout));
        }
    }
}

/// Lets rig time pass until the controller has taken correction `seq`: applied it, or
/// refused one more than the `rejected_before` it had refused. Returns the state that shows
/// it, or `None` when `timeout_ns` of rig time went by first (the correction was lost).
pub fn await_taken(
    rig: &mut dyn Rig,
    link: &mut SidecarLink,
    seq: u64,
    rejected_before: u64,
    timeout_ns: u64,
) -> Result<Option<RobotState>, RigError> {
    let deadline = rig.now_ns() + timeout_ns;
    loop {
        let state = rig.advance(link, STEP_NS)?;
        if state.correction_seq >= seq || state.corrections_rejected > rejected_before {
            return Ok(Some(state));
        }
        if rig.now_ns() > deadline {
            return Ok(None);
        }
    }
}
