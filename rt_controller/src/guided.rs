//! Record mode (`rt_controller record`): the arm is only read while the user guides it by hand,
//! and its state goes out on the link as `robot_state` (mode `guided`, about 1 kHz) with the
//! controller's heartbeat, for `perception_sidecar record`. No command or correction topic is
//! subscribed to: nothing a sidecar sends can move the arm. The gripper's width is read on its
//! own thread (a Franka gripper answers in milliseconds, not within a cycle).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

use osil_shared::config::ControllerConfig;
use osil_shared::ipc::{
    self, deliver_history, publish, ControllerMode, Heartbeat, Link, RobotState,
};
use osil_shared::se3::isometry_to_franka;

use crate::rt::{now_ns, sleep_until, Clock};
use crate::session::build_arm;

/// Period of the published state (ns): the arm's 1 kHz.
const STATE_PERIOD_NS: u64 = 1_000_000;
/// Period of the heartbeat (ns).
const HEARTBEAT_PERIOD_NS: u64 = 50_000_000;
/// Period of the gripper width readings (ns).
const GRIPPER_PERIOD_NS: u64 = 50_000_000;

/// What a recording session published.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GuidedSummary {
    /// Robot states published.
    pub states: u64,
    /// Gripper readings that failed.
    pub gripper_failures: u64,
}

/// Publishes the state of the configured arm until `stop` is set.
pub fn record(config: &ControllerConfig, stop: &Arc<AtomicBool>) -> anyhow::Result<GuidedSummary> {
    let built = build_arm(config, &Clock::Monotonic)?;
    let mut arm = built.arm;
    let link = Link::open(&config.link.instance, "osil-controller")?;
    let states = link.publisher(&ipc::ROBOT_STATE)?;
    let heartbeat = link.publisher(&ipc::CONTROLLER_HEARTBEAT)?;
    let first = arm.read_state()?;
    // The gripper's width, as f64 bits, kept fresh by its own thread.
    let width = Arc::new(AtomicU64::new(first.gripper_width_m.to_bits()));
    let failures = Arc::new(AtomicU64::new(0));
    let gripper_thread = arm.take_gripper().map(|mut gripper| {
        let (width, failures, stop) = (width.clone(), failures.clone(), stop.clone());
        std::thread::spawn(move || {
            while !stop.load(Ordering::Acquire) {
                match gripper.width() {
                    Ok(w) => width.store(w.to_bits(), Ordering::Release),
                    Err(e) => {
                        failures.fetch_add(1, Ordering::Relaxed);
                        tracing::warn!("gripper width not read: {e}");
                    }
                }
                sleep_until(now_ns() + GRIPPER_PERIOD_NS);
            }
        })
    });
    let has_gripper = gripper_thread.is_some();
    let (mut seq, mut beat_seq, mut last_beat) = (0u64, 0u64, 0u64);
    let mut next = now_ns();
    let result = loop {
        if stop.load(Ordering::Acquire) {
            break Ok(());
        }
        let state = match arm.read_state() {
            Ok(s) => s,
            Err(e) => break Err(anyhow::anyhow!("reading the arm: {e}")),
        };
        seq += 1;
        let now = now_ns();
        let gripper_width_m = if has_gripper {
            f64::from_bits(width.load(Ordering::Acquire))
        } else {
            state.gripper_width_m
        };
        let message = RobotState {
            seq,
            time_ns: now,
            arm_time_s: state.time_s,
            o_t_ee: isometry_to_franka(&state.pose),
            o_t_ee_c: isometry_to_franka(&state.commanded),
            gripper_width_m,
            mode: ControllerMode::Guided.code(),
            subtask: 0,
            error_bits: 0,
            last_rejection: 0,
            command_seq: 0,
            corrections_accepted: 0,
            corrections_rejected: 0,
            correction_seq: 0,
            correction_applied_ns: 0,
        };
        if let Err(e) = publish(&states, message) {
            tracing::warn!("robot state not published: {e}");
        }
        if now.saturating_sub(last_beat) >= HEARTBEAT_PERIOD_NS {
            last_beat = now;
            beat_seq += 1;
            if let Err(e) = deliver_history(&states) {
                tracing::warn!("link: connecting new readers failed: {e}");
            }
            let beat = Heartbeat {
                seq: beat_seq,
                time_ns: now,
                pid: std::process::id(),
                reserved: 0,
            };
            if let Err(e) = publish(&heartbeat, beat) {
                tracing::warn!("controller heartbeat not sent: {e}");
            }
        }
        // A Franka's read blocks until its next state; a mock answers at once and is paced.
        next = (next + STATE_PERIOD_NS).max(now_ns());
        sleep_until(next);
    };
    stop.store(true, Ordering::Release);
    if let Some(thread) = gripper_thread {
        let _ = thread.join();
    }
    result.map(|()| GuidedSummary {
        states: seq,
        gripper_failures: failures.load(Ordering::Relaxed),
    })
}
