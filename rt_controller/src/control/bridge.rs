//! The cycle's inbox and outbox: wait-free queues between the link thread and the real-time
//! cycle.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use crossbeam::queue::ArrayQueue;
use nalgebra::Isometry3;
use osil_shared::ipc::{Correction, RobotState, Status};

use super::controller::Job;
use crate::motion::replay::ReplayPlan;

/// Commands in flight to the cycle (the cycle takes one per cycle).
const COMMAND_CAPACITY: usize = 4;
/// Corrections in flight to the cycle.
const CORRECTION_CAPACITY: usize = 8;
/// Robot states in flight to the link thread (≈ a quarter second at 1 kHz).
pub const STATE_CAPACITY: usize = 256;
/// Status reports in flight to the link thread.
const STATUS_CAPACITY: usize = 64;

/// What a checked command asks the cycle to do.
#[derive(Debug, Clone)]
pub enum Action {
    /// Brake to rest and hold; clears a stop or a fault.
    Hold,
    /// Move to the pose.
    GoTo(Isometry3<f64>),
    /// Accept corrections for the command's subtask.
    Align,
    /// Replay a planned demonstration segment.
    Replay(ReplayPlan),
    /// Move the gripper.
    Gripper {
        /// Target opening (m).
        width_m: f64,
        /// Close with force (grasp) rather than move.
        grasp: bool,
    },
    /// Brake to rest and hold.
    Stop,
    /// Plan the motions that follow within the configured limits times this (in (0, 1]).
    SpeedScale(f64),
}

/// A checked command for the cycle.
#[derive(Debug, Clone)]
pub struct RtCommand {
    /// The sidecar's command number.
    pub seq: u64,
    /// Its subtask.
    pub subtask: u32,
    /// What to do.
    pub action: Action,
}

/// The queues and clocks the link thread and the cycle share.
pub struct RtBridge {
    /// Link → cycle: checked commands.
    pub commands: ArrayQueue<RtCommand>,
    /// Cycle → link: jobs the cycle replaced, freed on the link thread.
    pub disposal: ArrayQueue<Job>,
    /// Link → cycle: corrections, unchecked (the cycle checks them against its pose history).
    pub corrections: ArrayQueue<Correction>,
    /// Cycle → link: one robot state per cycle.
    pub states: ArrayQueue<RobotState>,
    /// Cycle → link: status reports.
    pub statuses: ArrayQueue<Status>,
    /// Last time (CLOCK_MONOTONIC ns) the sidecar showed it is alive: a heartbeat, a command
    /// or a correction. 0 = never.
    pub sidecar_seen_ns: AtomicU64,
    /// Robot states the cycle could not hand over (the link thread fell behind).
    pub states_dropped: AtomicU64,
    /// Status reports the cycle could not hand over.
    pub statuses_dropped: AtomicU64,
}

impl RtBridge {
    /// Empty queues.
    pub fn new() -> Arc<Self> {
        Arc::new(Self {
            commands: ArrayQueue::new(COMMAND_CAPACITY),
            // Every command taken can replace one job: room for all of them.
            disposal: ArrayQueue::new(COMMAND_CAPACITY),
            corrections: ArrayQueue::new(CORRECTION_CAPACITY),
            states: ArrayQueue::new(STATE_CAPACITY),
            statuses: ArrayQueue::new(STATUS_CAPACITY),
            sidecar_seen_ns: AtomicU64::new(0),
            states_dropped: AtomicU64::new(0),
            statuses_dropped: AtomicU64::new(0),
        })
    }

    /// Cycle side: hands over a robot state (wait-free; counted when the queue is full).
    pub fn push_state(&self, state: RobotState) {
        if self.states.push(state).is_err() {
            self.states_dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Cycle side: hands over a status report (wait-free; counted when the queue is full).
    pub fn push_status(&self, status: Status) {
        if self.statuses.push(status).is_err() {
            self.statuses_dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Link side: notes that the sidecar is alive now.
    pub fn saw_sidecar(&self, now_ns: u64) {
        self.sidecar_seen_ns.fetch_max(now_ns, Ordering::Relaxed);
    }

    /// Link side: queues a correction, dropping the oldest queued one when full (only the
    /// newest corrections matter).
    pub fn push_correction(&self, correction: Correction) {
        if let Err(c) = self.corrections.push(correction) {
            let _ = self.corrections.pop();
            let _ = self.corrections.push(c);
        }
    }
}
