//! The gripper: a blocking device driven from its own thread, linked to the real-time cycle
//! by a wait-free request queue and atomics.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use crossbeam::queue::ArrayQueue;

use super::ArmError;

/// Grasping force the controller asks for when the demo closed the gripper (N).
pub const GRASP_FORCE_N: f64 = 20.0;
/// Finger speed used for replayed gripper motions (m/s of width).
pub const GRIPPER_SPEED_M_S: f64 = 0.05;

/// A gripper that moves its fingers; every call blocks until the motion ends.
pub trait Gripper: Send {
    /// Moves to `width_m` at `speed_m_s`.
    fn move_to(&mut self, width_m: f64, speed_m_s: f64) -> Result<(), ArmError>;
    /// Closes towards `width_m` with `force_n`; returns whether an object is held.
    fn grasp(&mut self, width_m: f64, speed_m_s: f64, force_n: f64) -> Result<bool, ArmError>;
    /// The current opening (m).
    fn width(&mut self) -> Result<f64, ArmError>;
}

/// A request from the real-time cycle to the gripper thread.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripperRequest {
    /// Target opening (m).
    pub width_m: f64,
    /// Grasp (close with force) rather than move.
    pub grasp: bool,
}

/// Wait-free link between the real-time cycle and the gripper thread.
#[derive(Debug)]
pub struct GripperLink {
    requests: ArrayQueue<GripperRequest>,
    busy: AtomicBool,
    width_bits: AtomicU64,
    failures: AtomicU64,
}

impl GripperLink {
    /// A link whose gripper starts at `width_m`.
    pub fn new(width_m: f64) -> Arc<Self> {
        Arc::new(Self {
            requests: ArrayQueue::new(16),
            busy: AtomicBool::new(false),
            width_bits: AtomicU64::new(width_m.to_bits()),
            failures: AtomicU64::new(0),
        })
    }

    /// Real-time side: asks for a gripper motion (wait-free); false if the queue is full.
    pub fn request(&self, request: GripperRequest) -> bool {
        self.busy.store(true, Ordering::Release);
        self.requests.push(request).is_ok()
    }

    /// Whether a requested motion is still running.
    pub fn is_busy(&self) -> bool {
        self.busy.load(Ordering::Acquire)
    }

    /// The last width the gripper thread read (m).
    pub fn width_m(&self) -> f64 {
        f64::from_bits(self.width_bits.load(Ordering::Relaxed))
    }

    /// How many gripper calls failed.
    pub fn failures(&self) -> u64 {
        self.failures.load(Ordering::Relaxed)
    }

    /// Gripper-thread side: serves requests until `stop` is set.
    pub fn serve(&self, gripper: &mut dyn Gripper, stop: &AtomicBool) {
        while !stop.load(Ordering::Acquire) {
            let Some(request) = self.requests.pop() else {
                if let Ok(w) = gripper.width() {
                    self.width_bits.store(w.to_bits(), Ordering::Relaxed);
                }
                std::thread::sleep(Duration::from_millis(2));
                continue;
            };
            let result = if request.grasp {
                gripper
                    .grasp(request.width_m, GRIPPER_SPEED_M_S, GRASP_FORCE_N)
                    .map(|_| ())
            } else {
                gripper.move_to(request.width_m, GRIPPER_SPEED_M_S)
            };
            if let Err(e) = result {
                self.failures.fetch_add(1, Ordering::Relaxed);
                tracing::warn!("gripper: {e}");
            }
            if let Ok(w) = gripper.width() {
                self.width_bits.store(w.to_bits(), Ordering::Relaxed);
            }
            if self.requests.is_empty() {
                self.busy.store(false, Ordering::Release);
            }
        }
    }

    /// Serves requests without a gripper: each completes at once (e.g. the fake Franka).
    pub fn serve_without_gripper(&self, stop: &AtomicBool) {
        while !stop.load(Ordering::Acquire) {
            if let Some(r) = self.requests.pop() {
                self.width_bits
                    .store(r.width_m.to_bits(), Ordering::Relaxed);
                if self.requests.is_empty() {
                    self.busy.store(false, Ordering::Release);
                }
            } else {
                std::thread::sleep(Duration::from_millis(2));
            }
        }
    }

    /// Serves requests from the arm simulation's own cycle (wait-free): starts the next
    /// request on `hand`, reports the width, and is idle once the fingers reach their target.
    pub fn serve_in_cycle(&self, hand: &SimGripper) {
        if let Some(request) = self.requests.pop() {
            hand.command(request.width_m, GRIPPER_SPEED_M_S);
        }
        self.width_bits
            .store(hand.width_m().to_bits(), Ordering::Relaxed);
        if hand.is_idle() && self.requests.is_empty() {
            self.busy.store(false, Ordering::Release);
        }
    }
}

/// The simulated hand: width moves toward its target at a bounded speed as the arm's
/// simulation advances (all state in atomics, so the real-time cycle can step it).
#[derive(Debug)]
pub struct SimGripper {
    width_bits: AtomicU64,
    target_bits: AtomicU64,
    speed_bits: AtomicU64,
    max_width_m: f64,
    max_speed_m_s: f64,
}

impl SimGripper {
    /// A hand at `width_m`, opening at most `max_width_m`, moving at most `max_speed_m_s`.
    pub fn new(width_m: f64, max_width_m: f64, max_speed_m_s: f64) -> Arc<Self> {
        let w = width_m.clamp(0.0, max_width_m);
        Arc::new(Self {
            width_bits: AtomicU64::new(w.to_bits()),
            target_bits: AtomicU64::new(w.to_bits()),
            speed_bits: AtomicU64::new(max_speed_m_s.to_bits()),
            max_width_m,
            max_speed_m_s,
        })
    }

    /// The current width (m).
    pub fn width_m(&self) -> f64 {
        f64::from_bits(self.width_bits.load(Ordering::Relaxed))
    }

    fn target_m(&self) -> f64 {
        f64::from_bits(self.target_bits.load(Ordering::Relaxed))
    }

    /// Starts a motion to `width_m` (clamped to the hand's range) at `speed_m_s` (clamped).
    pub fn command(&self, width_m: f64, speed_m_s: f64) {
        let speed = speed_m_s.clamp(1e-4, self.max_speed_m_s);
        self.speed_bits.store(speed.to_bits(), Ordering::Relaxed);
        self.target_bits.store(
            width_m.clamp(0.0, self.max_width_m).to_bits(),
            Ordering::Relaxed,
        );
    }

    /// Advances the fingers by `dt` seconds (called from the arm simulation's cycle).
    pub fn step(&self, dt: f64) {
        let (w, target) = (self.width_m(), self.target_m());
        let max_step = f64::from_bits(self.speed_bits.load(Ordering::Relaxed)) * dt;
        let next = w + (target - w).clamp(-max_step, max_step);
        self.width_bits.store(next.to_bits(), Ordering::Relaxed);
    }

    /// Whether the fingers reached their target.
    pub fn is_idle(&self) -> bool {
        (self.width_m() - self.target_m()).abs() < 1e-9
    }
}

/// The [`Gripper`] of the mock arm: commands the [`SimGripper`] and waits for it.
pub struct MockGripper {
    hand: Arc<SimGripper>,
    timeout: Duration,
}

impl MockGripper {
    /// A gripper driving `hand`; a motion that takes longer than `timeout` fails.
    pub fn new(hand: Arc<SimGripper>, timeout: Duration) -> Self {
        Self { hand, timeout }
    }

    fn wait(&self) -> Result<(), ArmError> {
        let start = std::time::Instant::now();
        while !self.hand.is_idle() {
            if start.elapsed() > self.timeout {
                return Err(ArmError::Other("gripper motion timed out".into()));
            }
            std::thread::sleep(Duration::from_micros(500));
        }
        Ok(())
    }
}

impl Gripper for MockGripper {
    fn move_to(&mut self, width_m: f64, speed_m_s: f64) -> Result<(), ArmError> {
        self.hand.command(width_m, speed_m_s);
        self.wait()
    }

    fn grasp(&mut self, width_m: f64, speed_m_s: f64, _force_n: f64) -> Result<bool, ArmError> {
        // No objects in the bare mock: the fingers close to the requested width.
        self.move_to(width_m, speed_m_s)?;
        Ok(true)
    }

    fn width(&mut self) -> Result<f64, ArmError> {
        Ok(self.hand.width_m())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_gripper_moves_at_bounded_speed_within_range() {
        let hand = SimGripper::new(0.08, 0.08, 0.1);
        hand.command(0.2, 1.0);
        assert!(hand.is_idle(), "already at the clamped maximum");
        hand.command(0.0, 0.05);
        for _ in 0..100 {
            hand.step(0.001);
        }
        assert!((hand.width_m() - 0.075).abs() < 1e-12);
        for _ in 0..2000 {
            hand.step(0.001);
        }
        assert!(hand.is_idle() && hand.width_m() == 0.0);
    }
}
