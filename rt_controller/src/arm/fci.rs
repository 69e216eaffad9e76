//! What the two FCI client backends share (libfranka-rs in [`super::franka`], franka-rs in
//! [`super::franka_rs`]): connecting within a deadline on a thread of its own (neither client
//! times out waiting for the robot's answer), a client's panic turned into an error the user
//! reads, opening the Hand, and the bridge from the client's per-state callback to our
//! [`CycleHandler`].

use std::any::Any;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::time::Duration;

use nalgebra::Isometry3;
use osil_shared::kinematics::Joints;
use osil_shared::se3::{isometry_from_franka, isometry_to_franka};

use super::{ArmError, ArmState, CycleHandler, CycleOutput};
use crate::profile::{CycleRecorder, CycleSample};
use crate::rt::now_ns;

/// How long connecting to the robot may take.
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

/// A panic's message.
pub fn panic_message(payload: Box<dyn Any + Send>) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

/// Runs one call into a client: its error mapped by `to_arm`, a panic inside it turned into
/// [`ArmError::Panic`] (the caller decides whether the connection survives one).
pub fn contained<T, E>(
    call: impl FnOnce() -> Result<T, E>,
    to_arm: impl FnOnce(E) -> ArmError,
) -> Result<T, ArmError> {
    match catch_unwind(AssertUnwindSafe(call)) {
        Ok(result) => result.map_err(to_arm),
        Err(payload) => Err(ArmError::Panic(panic_message(payload))),
    }
}

/// How much wider than the demo's width a grasped object may be (m): the grasp's outer
/// tolerance. The inner one is the demo's width itself, so anything from closed fingers up
/// counts as held.
pub const GRASP_EPSILON_OUTER_M: f64 = 0.01;

/// The Hand at `address`, opened by `open` (the client's `Gripper::new`) when the config
/// `wanted` it. A Hand that does not answer, or a client that panics, leaves the arm running
/// without one (warned): the Hand is a separate device on a separate port.
pub fn open_gripper<G>(
    wanted: bool,
    address: &str,
    open: impl FnOnce() -> Result<G, ArmError>,
) -> Option<G> {
    if !wanted {
        return None;
    }
    match contained(open, |e| e) {
        Ok(gripper) => Some(gripper),
        Err(e) => {
            tracing::warn!("gripper at {address}: {e}; continuing without it");
            None
        }
    }
}

/// Runs `connect` on a thread of its own and waits [`CONNECT_TIMEOUT`] for it: a robot that
/// does not answer in time is an error (the thread is left to end with the connection), a
/// panic in the client is [`ArmError::Panic`].
pub fn connect_within<R: Send + 'static>(
    address: &str,
    connect: impl FnOnce() -> Result<R, ArmError> + Send + 'static,
) -> Result<R, ArmError> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::Builder::new()
        .name("franka-connect".into())
        .spawn(move || {
            let _ = tx.send(std::panic::catch_unwind(std::panic::AssertUnwindSafe(
                connect,
            )));
        })
        .map_err(|e| ArmError::Connection(format!("{address}: starting to connect: {e}")))?;
    let connected = rx.recv_timeout(CONNECT_TIMEOUT).map_err(|_| {
        ArmError::Connection(format!(
            "{address}: no answer within {} s (is FCI enabled in Desk, and no other client connected?)",
            CONNECT_TIMEOUT.as_secs()
        ))
    })?;
    connected
        .map_err(|p| ArmError::Panic(panic_message(p)))?
        .map_err(|e| match e {
            ArmError::Connection(m) => ArmError::Connection(format!("{address}: {m}")),
            other => other,
        })
}

/// An arm state at the origin, before the first state is known.
fn at_origin() -> ArmState {
    ArmState {
        pose: Isometry3::identity(),
        commanded: Isometry3::identity(),
        gripper_width_m: 0.0,
        time_s: 0.0,
        joints: None,
    }
}

/// The arm's state from a client's state (column-major `O_T_EE`, `O_T_EE_c`, `q_d`, robot time),
/// keeping `fallback`'s poses where the robot's are not rigid.
pub fn arm_state(
    o_t_ee: &[f64; 16],
    o_t_ee_c: &[f64; 16],
    q_d: &Joints,
    time_s: f64,
    fallback: &ArmState,
) -> ArmState {
    ArmState {
        pose: isometry_from_franka(o_t_ee).unwrap_or(fallback.pose),
        commanded: isometry_from_franka(o_t_ee_c).unwrap_or(fallback.commanded),
        gripper_width_m: fallback.gripper_width_m,
        time_s,
        joints: finite(q_d).or(fallback.joints),
    }
}

/// `q_d`, unless a joint is not a number.
fn finite(q_d: &Joints) -> Option<Joints> {
    q_d.iter().all(|q| q.is_finite()).then_some(*q_d)
}

/// The state outside a motion: measured and commanded alike, at joints `q_d`.
pub fn resting_state(o_t_ee: &[f64; 16], q_d: &Joints, time_s: f64) -> Result<ArmState, ArmError> {
    let pose = isometry_from_franka(o_t_ee)
        .map_err(|e| ArmError::Other(format!("robot reports a bad O_T_EE: {e}")))?;
    Ok(ArmState {
        pose,
        commanded: pose,
        gripper_width_m: 0.0,
        time_s,
        joints: finite(q_d),
    })
}

/// Our handler inside a client's control loop: one call per robot state.
pub struct CycleBridge<'a> {
    handler: &'a mut dyn CycleHandler,
    recorder: &'a mut CycleRecorder,
    last: Option<ArmState>,
}

impl<'a> CycleBridge<'a> {
    /// A bridge to `handler`, timing each cycle into `recorder`.
    pub fn new(handler: &'a mut dyn CycleHandler, recorder: &'a mut CycleRecorder) -> Self {
        Self {
            handler,
            recorder,
            last: None,
        }
    }

    /// One state: its poses (column-major), its commanded joints, the robot's time, the
    /// milliseconds since the last
    /// state (0 on the client's first call). The pose to command and whether the motion ends
    /// with it; the first call commands exactly where the arm is commanded.
    pub fn on_state(
        &mut self,
        o_t_ee: &[f64; 16],
        o_t_ee_c: &[f64; 16],
        q_d: &Joints,
        time_s: f64,
        elapsed_ms: u64,
    ) -> ([f64; 16], bool) {
        let entered = now_ns();
        let fallback = self.last.unwrap_or_else(at_origin);
        let state = arm_state(o_t_ee, o_t_ee_c, q_d, time_s, &fallback);
        if self.last.is_none() {
            self.handler.on_start(&state);
        }
        self.last = Some(state);
        if elapsed_ms == 0 {
            return (*o_t_ee_c, false);
        }
        let elapsed = elapsed_ms.min(u64::from(u32::MAX)) as u32;
        let output = self.handler.on_cycle(&state, elapsed);
        self.recorder.record(CycleSample {
            start_ns: entered,
            wakeup_lateness_ns: 0,
            compute_ns: now_ns() - entered,
            elapsed_cycles: elapsed,
        });
        match output {
            CycleOutput::Continue(p) => (isometry_to_franka(&p), false),
            CycleOutput::Finish(p) => (isometry_to_franka(&p), true),
        }
    }
}
