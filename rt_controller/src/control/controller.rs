//! The controller's cycle: take the newest target (wait-free), advance the trajectory
//! generator or the replay, keep a move's limits where the arm's joints keep theirs, hand
//! gripper events to the gripper thread, command one pose. Nothing here allocates, locks,
//! blocks or logs.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use crossbeam::queue::ArrayQueue;
use nalgebra::Isometry3;
use osil_shared::config::WorkspaceBox;
use osil_shared::limits::CartesianLimits;

use crate::arm::gripper::{GripperLink, GripperRequest};
use crate::arm::{ArmState, CycleHandler, CycleOutput};
use crate::motion::generator::CartesianGenerator;
use crate::motion::joint_rates::JointRateGovernor;
use crate::motion::replay::{ReplayCursor, ReplayPlan};
use osil_shared::limits::CYCLE_S;

/// Capacity of the target inbox (newer targets replace older ones each cycle).
const INBOX_CAPACITY: usize = 8;

/// What the controller is asked to do for one motion.
#[derive(Debug, Clone)]
pub enum Job {
    /// Hold the current pose for this many seconds (or until stopped).
    Hold {
        /// Duration (s); `f64::INFINITY` holds until stopped.
        seconds: f64,
    },
    /// Move to a pose and stop there.
    GoTo {
        /// Target `O_T_EE`.
        pose: Isometry3<f64>,
    },
    /// Replay a demonstrated control sequence from the current pose.
    Replay {
        /// The prepared replay.
        plan: ReplayPlan,
    },
}

/// Counters the controller keeps (read after the motion).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ControllerStats {
    /// Cycles run.
    pub cycles: u64,
    /// Targets accepted from the inbox.
    pub targets_accepted: u64,
    /// Targets rejected (outside the workspace or not finite).
    pub targets_rejected: u64,
    /// Gripper requests sent.
    pub gripper_requests: u64,
    /// Cycles in which the trajectory generator failed (the controller then brakes).
    pub generator_failures: u64,
}

/// Ways into a running controller from other threads.
#[derive(Clone)]
pub struct ControllerHandles {
    /// New targets (go-to poses, later ΔT corrections): the newest is taken each cycle.
    pub targets: Arc<ArrayQueue<Isometry3<f64>>>,
    /// Set to brake to rest and end the motion.
    pub stop: Arc<AtomicBool>,
}

enum Phase {
    Holding { cycles_left: u64 },
    Moving,
    Replaying(ReplayCursor),
}

/// The 1 kHz controller.
pub struct Controller {
    generator: CartesianGenerator,
    /// The configured limits (a speed scale multiplies them).
    limits: CartesianLimits,
    /// The configured limits times the speed scale: what a move may use at most.
    speed_limits: CartesianLimits,
    /// Scales a move's limits down where the arm's joints would break theirs.
    governor: JointRateGovernor,
    workspace: WorkspaceBox,
    job: Job,
    phase: Phase,
    handles: ControllerHandles,
    gripper: Arc<GripperLink>,
    stopping: bool,
    generator_failed: bool,
    stats: ControllerStats,
}

impl Controller {
    /// A controller for one job; `gripper` links it to the gripper thread; setting `stop`
    /// makes it brake to rest and end the motion.
    pub fn new(
        job: Job,
        limits: &CartesianLimits,
        workspace: &WorkspaceBox,
        gripper: Arc<GripperLink>,
        stop: Arc<AtomicBool>,
    ) -> Self {
        Self {
            generator: CartesianGenerator::new(&Isometry3::identity(), limits, workspace),
            limits: *limits,
            speed_limits: *limits,
            governor: JointRateGovernor::new(),
            workspace: *workspace,
            job,
            phase: Phase::Moving,
            handles: ControllerHandles {
                targets: Arc::new(ArrayQueue::new(INBOX_CAPACITY)),
                stop,
            },
            gripper,
            stopping: false,
            generator_failed: false,
            stats: ControllerStats::default(),
        }
    }

    /// Handles other threads use to steer the running controller.
    pub fn handles(&self) -> ControllerHandles {
        self.handles.clone()
    }

    /// Counters so far.
    pub fn stats(&self) -> ControllerStats {
        self.stats
    }

    fn in_workspace(&self, pose: &Isometry3<f64>) -> bool {
        let p = pose.translation.vector;
        p.iter().all(|x| x.is_finite()) && self.workspace.contains(&[p.x, p.y, p.z])
    }

    /// Takes the newest target from the inbox (bounded: the inbox holds at most a few).
    fn take_new_target(&mut self) {
        let mut newest = None;
        for _ in 0..INBOX_CAPACITY {
            match self.handles.targets.pop() {
                Some(t) => newest = Some(t),
                None => break,
            }
        }
        let Some(target) = newest else { return };
        if self.stopping || !self.in_workspace(&target) {
            self.stats.targets_rejected += 1;
            return;
        }
        self.stats.targets_accepted += 1;
        self.generator.set_target(&target);
        self.phase = Phase::Moving;
    }

    fn advance_replay(&mut self, elapsed_cycles: u32) {
        let Phase::Replaying(cursor) = &mut self.phase else {
            return;
        };
        let Job::Replay { plan } = &self.job else {
            return;
        };
        if cursor.is_paused() && !self.gripper.is_busy() {
            cursor.set_paused(false);
        }
        let sample = cursor.advance(plan, f64::from(elapsed_cycles) * CYCLE_S);
        if let Some(event) = sample.gripper {
            cursor.set_paused(true);
            self.request_gripper(GripperRequest {
                width_m: event.target_width_m,
                grasp: event.closing,
            });
        }
        if sample.finished {
            // The reference has reached the last waypoint: settle exactly on it.
            self.generator.set_target(&sample.now);
            self.phase = Phase::Moving;
        } else {
            self.generator.track(&sample.now, &sample.ahead, CYCLE_S);
        }
    }

    fn job_done(&self) -> bool {
        match self.phase {
            Phase::Holding { cycles_left } => cycles_left == 0,
            Phase::Moving => true,
            Phase::Replaying(_) => false,
        }
    }

    /// Starts the current job from `state` (the generator keeps its motion state).
    fn enter_job(&mut self, state: &ArmState) {
        self.phase = match &self.job {
            Job::Hold { seconds } => {
                let cycles = if seconds.is_finite() {
                    (seconds / CYCLE_S).round() as u64
                } else {
                    u64::MAX
                };
                Phase::Holding {
                    cycles_left: cycles,
                }
            }
            Job::GoTo { pose } => {
                self.generator.set_target(pose);
                Phase::Moving
            }
            Job::Replay { .. } => Phase::Replaying(ReplayCursor::new(state.commanded)),
        };
    }

    /// Replaces the running job with `job`, started from `state` and from the generator's
    /// present motion (so a new job never jumps). Returns the old job: the caller disposes of
    /// it off the real-time thread (dropping a replay frees memory).
    pub fn begin(&mut self, job: Job, state: &ArmState) -> Job {
        let old = std::mem::replace(&mut self.job, job);
        self.enter_job(state);
        old
    }

    /// Drops the job the arm failed in, off the real-time thread once its motion has ended:
    /// the next motion holds where it starts until a new job comes (after a reflex and
    /// automatic recovery, the arm must not resume the move that stopped it). Returns the
    /// dropped job for the caller to dispose of.
    pub fn abandon_job(&mut self) -> Job {
        std::mem::replace(
            &mut self.job,
            Job::Hold {
                seconds: f64::INFINITY,
            },
        )
    }

    /// Plans from now on within the configured limits times `scale` (checked by the caller
    /// to lie in (0, 1]).
    pub fn set_speed_scale(&mut self, scale: f64) {
        self.speed_limits = self.limits.scaled(scale);
        self.generator
            .set_limits(&self.governor.applied(&self.speed_limits));
    }

    /// Keeps the generator's limits where the arm's joints (`state.joints`, when the arm
    /// reports them) keep theirs for the move to a pose under way; full limits otherwise.
    fn govern(&mut self, state: &ArmState) {
        let Some(q_d) = state.joints else { return };
        let limits = match self.generator.remaining_move() {
            Some(to) => self.governor.update(&q_d, &to, &self.speed_limits),
            None => self.governor.release(&self.speed_limits),
        };
        if let Some(limits) = limits {
            self.generator.set_limits(&limits);
        }
    }

    /// The present scale of the velocity, acceleration and jerk limits for the arm's joints.
    pub fn joint_rate_scales(&self) -> [f64; 3] {
        self.governor.scales()
    }

    /// Brakes to rest within the limits and holds there (the job is abandoned).
    pub fn brake(&mut self) {
        self.generator.brake();
        self.phase = Phase::Moving;
    }

    /// Moves toward `target` from the present motion (a tracking correction).
    pub fn retarget(&mut self, target: &Isometry3<f64>) {
        self.generator.set_target(target);
        self.phase = Phase::Moving;
    }

    /// Asks the gripper thread for a motion (wait-free); false if its queue is full.
    pub fn request_gripper(&mut self, request: GripperRequest) -> bool {
        self.stats.gripper_requests += 1;
        self.gripper.request(request)
    }

    /// Whether the gripper is still moving.
    pub fn gripper_busy(&self) -> bool {
        self.gripper.is_busy()
    }

    /// How many gripper motions have failed.
    pub fn gripper_failures(&self) -> u64 {
        self.gripper.failures()
    }

    /// The gripper width the gripper thread last read (m).
    pub fn gripper_width_m(&self) -> f64 {
        self.gripper.width_m()
    }

    /// Whether the job is finished and the arm is at rest at its end.
    pub fn is_done(&self) -> bool {
        self.job_done() && self.generator.is_settled()
    }

    /// Whether the trajectory generator failed in the last cycle (the controller braked).
    pub fn generator_failed_this_cycle(&self) -> bool {
        self.generator_failed
    }

    /// Whether a stop (Ctrl-C) was requested through the handles.
    pub fn is_stopping(&self) -> bool {
        self.stopping
    }
}

impl CycleHandler for Controller {
    fn on_start(&mut self, state: &ArmState) {
        self.generator.reset_at(&state.commanded);
        self.enter_job(state);
    }

    fn on_cycle(&mut self, state: &ArmState, elapsed_cycles: u32) -> CycleOutput {
        self.stats.cycles += 1;
        if self.handles.stop.load(Ordering::Relaxed) && !self.stopping {
            self.stopping = true;
            self.generator.brake();
            self.phase = Phase::Moving;
        }
        self.take_new_target();
        match &mut self.phase {
            Phase::Holding { cycles_left } => {
                *cycles_left = cycles_left.saturating_sub(u64::from(elapsed_cycles))
            }
            Phase::Replaying(_) => self.advance_replay(elapsed_cycles),
            Phase::Moving => {}
        }
        self.govern(state);
        self.generator_failed = false;
        let pose = match self.generator.step(elapsed_cycles) {
            Ok(p) => p,
            Err(_) => {
                // Never stop dead (a velocity jump): brake within the limits from here on.
                self.stats.generator_failures += 1;
                self.generator_failed = true;
                self.generator.brake();
                self.generator
                    .step(elapsed_cycles)
                    .unwrap_or_else(|_| self.generator.pose())
            }
        };
        if self.is_done() {
            CycleOutput::Finish(pose)
        } else {
            CycleOutput::Continue(pose)
        }
    }
}
