//! The controller as a server: it holds the arm and does what the sidecar's commands say,
//! follows ΔT corrections while aligning, reports every cycle's state and every change of
//! status, and brakes to rest when the sidecar goes silent.
//!
//! Runs on the real-time thread: it trades with the link thread only through
//! [`RtBridge`]'s wait-free queues and never allocates, locks, blocks or logs.

use std::sync::atomic::Ordering;
use std::sync::Arc;

use nalgebra::Isometry3;
use osil_shared::config::ControllerConfig;
use osil_shared::ipc::{
    error_bits, ControllerMode, Correction, Phase, Reason, RobotState, Status, REASON_SLOTS,
    STATUS_DETAIL_LEN,
};
use osil_shared::se3::isometry_to_franka;

use super::bridge::{Action, RtBridge, RtCommand};
use super::controller::{Controller, Job};
use super::tracking::CorrectionTracker;
use crate::arm::gripper::GripperRequest;
use crate::arm::{ArmState, CycleHandler, CycleOutput};
use crate::rt::Clock;

/// Corrections examined per cycle at most (the bridge holds no more).
const CORRECTIONS_PER_CYCLE: usize = 8;

/// What "done" means for the command being carried out.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Activity {
    /// Nothing to finish (holding, stopped, faulted, or already reported done).
    None,
    /// A motion (go-to, replay, hold, stop): done when the arm rests at its end.
    Motion,
    /// Aligning: done once a converged correction has been applied and the arm rests.
    Align { converged: bool },
    /// A gripper motion: done when the gripper thread is idle again.
    Gripper { failures_before: u64 },
}

/// The served controller: a [`Controller`] steered over the link.
pub struct ServedController {
    inner: Controller,
    tracker: CorrectionTracker,
    bridge: Arc<RtBridge>,
    clock: Clock,
    watchdog_ns: u64,
    mode: ControllerMode,
    activity: Activity,
    subtask: u32,
    command_seq: u64,
    state_seq: u64,
    error_bits: u32,
    last_rejection: Reason,
    corrections_accepted: u64,
    rejected_by: [u64; REASON_SLOTS],
    correction_seq: u64,
    correction_applied_ns: u64,
}

impl ServedController {
    /// A served controller around `inner` (built with an endless hold), talking through
    /// `bridge`, stamping and judging time on `clock`.
    pub fn new(
        inner: Controller,
        config: &ControllerConfig,
        bridge: Arc<RtBridge>,
        clock: Clock,
    ) -> Self {
        Self {
            inner,
            tracker: CorrectionTracker::new(&config.tracking, &config.workspace),
            bridge,
            clock,
            watchdog_ns: (config.link.heartbeat_timeout_ms * 1e6) as u64,
            mode: ControllerMode::Idle,
            activity: Activity::None,
            subtask: 0,
            command_seq: 0,
            state_seq: 0,
            error_bits: 0,
            last_rejection: Reason::None,
            corrections_accepted: 0,
            rejected_by: [0; REASON_SLOTS],
            correction_seq: 0,
            correction_applied_ns: 0,
        }
    }

    /// The mode it is in.
    pub fn mode(&self) -> ControllerMode {
        self.mode
    }

    /// The inner controller's counters.
    pub fn stats(&self) -> crate::control::ControllerStats {
        self.inner.stats()
    }

    /// Corrections applied and refused so far.
    pub fn correction_counts(&self) -> (u64, u64) {
        (self.corrections_accepted, self.rejected_by.iter().sum())
    }

    /// Off the real-time thread, after the arm failed: brake state is gone with the motion;
    /// report the fault, drop the job it failed in and wait for a new command (a recovered
    /// arm holds where it stopped).
    pub fn report_arm_fault(&mut self, reason: Reason, detail: &str) {
        self.mode = ControllerMode::Fault;
        self.activity = Activity::None;
        drop(self.inner.abandon_job());
        if reason == Reason::Reflex {
            self.error_bits |= error_bits::REFLEX;
        }
        self.report(Phase::Fault, reason, detail);
    }

    fn report(&mut self, phase: Phase, reason: Reason, detail: &str) {
        self.report_about(self.command_seq, self.subtask, phase, reason, detail);
    }

    /// Publishes a status about command `command_seq` of `subtask`.
    fn report_about(
        &mut self,
        command_seq: u64,
        subtask: u32,
        phase: Phase,
        reason: Reason,
        detail: &str,
    ) {
        let mut status = Status {
            seq: 0,
            time_ns: self.clock.now_ns(),
            command_seq,
            subtask,
            phase: phase.code(),
            reason: reason.code(),
            mode: self.mode.code(),
            corrections_accepted: self.corrections_accepted,
            corrections_rejected_by: self.rejected_by,
            detail: [0; STATUS_DETAIL_LEN],
        };
        status.set_detail(detail);
        self.bridge.push_status(status);
    }

    // Long because it is the served controller's dispatch: one short arm per checked command the
    // link thread hands the cycle (hold, go-to, align, execute, gripper, stop, speed scale), each with what it
    // does to the job and the status.
    fn take_command(&mut self, state: &ArmState) {
        // Take a command only when a replaced job can be handed back for disposal.
        if self.bridge.disposal.is_full() {
            return;
        }
        let Some(RtCommand {
            seq,
            subtask,
            action,
        }) = self.bridge.commands.pop()
        else {
            return;
        };
        if let Action::SpeedScale(scale) = action {
            // A setting, not a motion: the command being carried out goes on.
            self.inner.set_speed_scale(scale);
            self.report_about(seq, subtask, Phase::Done, Reason::None, "speed scale set");
            return;
        }
        if self.activity != Activity::None {
            // The command being carried out gets its answer before the new one is taken.
            self.report(
                Phase::Fault,
                Reason::Superseded,
                "replaced by a newer command before it finished",
            );
        }
        self.command_seq = seq;
        self.subtask = subtask;
        self.error_bits &= !error_bits::WATCHDOG;
        let (mode, activity, phase) = match action {
            Action::Hold => {
                self.replace_job(
                    Job::Hold {
                        seconds: f64::INFINITY,
                    },
                    state,
                );
                self.inner.brake();
                (ControllerMode::Idle, Activity::Motion, Phase::Executing)
            }
            Action::Stop => {
                self.inner.brake();
                (ControllerMode::Stopped, Activity::Motion, Phase::Executing)
            }
            Action::GoTo(pose) => {
                self.replace_job(Job::GoTo { pose }, state);
                (ControllerMode::Moving, Activity::Motion, Phase::Executing)
            }
            Action::Align => {
                self.replace_job(
                    Job::Hold {
                        seconds: f64::INFINITY,
                    },
                    state,
                );
                (
                    ControllerMode::Aligning,
                    Activity::Align { converged: false },
                    Phase::Aligning,
                )
            }
            Action::Replay(plan) => {
                self.replace_job(Job::Replay { plan }, state);
                (
                    ControllerMode::Executing,
                    Activity::Motion,
                    Phase::Executing,
                )
            }
            // Taken aside above.
            Action::SpeedScale(_) => return,
            Action::Gripper { width_m, grasp } => {
                let failures_before = self.inner.gripper_failures();
                if !self
                    .inner
                    .request_gripper(GripperRequest { width_m, grasp })
                {
                    self.report(Phase::Fault, Reason::GripperFailed, "gripper queue full");
                    return;
                }
                (
                    self.mode,
                    Activity::Gripper { failures_before },
                    Phase::Executing,
                )
            }
        };
        self.mode = mode;
        self.activity = activity;
        self.report(phase, Reason::None, "");
    }

    fn replace_job(&mut self, job: Job, state: &ArmState) {
        let old = self.inner.begin(job, state);
        // Room was checked before the command was taken; the link thread frees it.
        if let Err(old) = self.bridge.disposal.push(old) {
            // Unreachable by construction; never free on this thread.
            std::mem::forget(old);
        }
    }

    fn take_corrections(&mut self, now: u64) {
        for _ in 0..CORRECTIONS_PER_CYCLE {
            let Some(correction) = self.bridge.corrections.pop() else {
                break;
            };
            match self.check(&correction, now) {
                Ok(target) => {
                    self.inner.retarget(&target);
                    self.corrections_accepted += 1;
                    self.correction_seq = correction.seq;
                    self.correction_applied_ns = now;
                    self.error_bits &= !error_bits::CORRECTION_REJECTED;
                    if correction.converged != 0 {
                        self.activity = Activity::Align { converged: true };
                    }
                }
                Err(reason) => {
                    self.rejected_by[reason.code() as usize] += 1;
                    self.last_rejection = reason;
                    self.error_bits |= error_bits::CORRECTION_REJECTED;
                    self.report(Phase::Aligning, reason, "correction rejected");
                }
            }
        }
    }

    fn check(&self, correction: &Correction, now: u64) -> Result<Isometry3<f64>, Reason> {
        if self.mode != ControllerMode::Aligning || correction.subtask != self.subtask {
            return Err(Reason::NotAligning);
        }
        self.tracker.target(correction, now)
    }

    fn watch_sidecar(&mut self, now: u64) {
        let moving = matches!(
            self.mode,
            ControllerMode::Moving | ControllerMode::Aligning | ControllerMode::Executing
        );
        let seen = self.bridge.sidecar_seen_ns.load(Ordering::Relaxed);
        if moving && now.saturating_sub(seen) > self.watchdog_ns {
            self.inner.brake();
            self.mode = ControllerMode::Stopped;
            self.activity = Activity::None;
            self.error_bits |= error_bits::WATCHDOG;
            self.report(
                Phase::Fault,
                Reason::Watchdog,
                "no sidecar heartbeat: braking to rest, holding until a new command",
            );
        }
    }

    fn check_done(&mut self) {
        let done = match self.activity {
            Activity::None => return,
            Activity::Motion => self.inner.is_done(),
            Activity::Align { converged } => converged && self.inner.is_done(),
            Activity::Gripper { failures_before } => {
                if self.inner.gripper_busy() {
                    return;
                }
                if self.inner.gripper_failures() > failures_before {
                    self.activity = Activity::None;
                    self.report(Phase::Fault, Reason::GripperFailed, "gripper motion failed");
                    return;
                }
                true
            }
        };
        if done {
            self.activity = Activity::None;
            if matches!(
                self.mode,
                ControllerMode::Moving | ControllerMode::Executing | ControllerMode::Aligning
            ) {
                self.mode = ControllerMode::Idle;
            }
            self.report(Phase::Done, Reason::None, "");
        }
    }

    fn publish_state(&mut self, state: &ArmState, commanded: &Isometry3<f64>, now: u64) {
        self.state_seq += 1;
        self.bridge.push_state(RobotState {
            seq: self.state_seq,
            time_ns: now,
            arm_time_s: state.time_s,
            o_t_ee: isometry_to_franka(&state.pose),
            o_t_ee_c: isometry_to_franka(commanded),
            gripper_width_m: self.inner.gripper_width_m(),
            mode: self.mode.code(),
            subtask: self.subtask,
            error_bits: self.error_bits,
            last_rejection: self.last_rejection.code(),
            command_seq: self.command_seq,
            corrections_accepted: self.corrections_accepted,
            corrections_rejected: self.rejected_by.iter().sum(),
            correction_seq: self.correction_seq,
            correction_applied_ns: self.correction_applied_ns,
        });
    }
}

impl CycleHandler for ServedController {
    fn on_start(&mut self, state: &ArmState) {
        self.inner.on_start(state);
        self.tracker.record(self.clock.now_ns(), &state.pose);
    }

    fn on_cycle(&mut self, state: &ArmState, elapsed_cycles: u32) -> CycleOutput {
        let now = self.clock.now_ns();
        self.tracker.record(now, &state.pose);
        self.take_command(state);
        self.take_corrections(now);
        self.watch_sidecar(now);
        let output = self.inner.on_cycle(state, elapsed_cycles);
        if self.inner.generator_failed_this_cycle() {
            self.error_bits |= error_bits::GENERATOR_FAILED;
        }
        self.check_done();
        let (CycleOutput::Continue(pose) | CycleOutput::Finish(pose)) = output;
        self.publish_state(state, &pose, now);
        // The served loop ends only when the process is told to stop (Ctrl-C / SIGTERM).
        match output {
            CycleOutput::Finish(p) if self.inner.is_stopping() => CycleOutput::Finish(p),
            _ => CycleOutput::Continue(pose),
        }
    }
}
