//! The simulated Franka Hand: the fingers' opening moves toward its target at a bounded speed
//! as the arm's simulation advances, and stops on an object placed between them.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// The simulated hand: width moves toward its target at a bounded speed as the arm's
/// simulation advances (all state in atomics, so the real-time cycle can step it).
#[derive(Debug)]
pub struct SimGripper {
    width_bits: AtomicU64,
    target_bits: AtomicU64,
    speed_bits: AtomicU64,
    /// Width of the object between the fingers (NaN: none): closing fingers stop on it.
    object_bits: AtomicU64,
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
            object_bits: AtomicU64::new(f64::NAN.to_bits()),
            max_width_m,
            max_speed_m_s,
        })
    }

    /// The current width (m).
    pub fn width_m(&self) -> f64 {
        f64::from_bits(self.width_bits.load(Ordering::Relaxed))
    }

    /// The width the fingers move toward (m).
    pub fn target_width_m(&self) -> f64 {
        f64::from_bits(self.target_bits.load(Ordering::Relaxed))
    }

    /// The widest opening (m).
    pub fn max_width_m(&self) -> f64 {
        self.max_width_m
    }

    /// The fastest the fingers move (m/s of width).
    pub fn max_speed_m_s(&self) -> f64 {
        self.max_speed_m_s
    }

    /// Puts an object `width_m` wide between the fingers (None: takes it away); closing
    /// fingers stop where they touch it.
    pub fn place_object(&self, width_m: Option<f64>) {
        let bits = width_m.unwrap_or(f64::NAN).to_bits();
        self.object_bits.store(bits, Ordering::Relaxed);
    }

    /// Where closing fingers stop: on the object, if one is between them.
    fn stop_width_m(&self) -> f64 {
        let object = f64::from_bits(self.object_bits.load(Ordering::Relaxed));
        if object.is_nan() || self.width_m() < object - 1e-9 {
            self.target_width_m()
        } else {
            self.target_width_m().max(object)
        }
    }

    /// Stops the fingers where they are.
    pub fn halt(&self) {
        self.target_bits
            .store(self.width_m().to_bits(), Ordering::Relaxed);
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
        let (w, target) = (self.width_m(), self.stop_width_m());
        let max_step = f64::from_bits(self.speed_bits.load(Ordering::Relaxed)) * dt;
        let next = w + (target - w).clamp(-max_step, max_step);
        self.width_bits.store(next.to_bits(), Ordering::Relaxed);
    }

    /// Whether the fingers stopped: at their target, or on the object between them.
    pub fn is_idle(&self) -> bool {
        (self.width_m() - self.stop_width_m()).abs() < 1e-9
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

    #[test]
    fn closing_fingers_stop_on_the_object_between_them_and_open_past_it() {
        let hand = SimGripper::new(0.08, 0.08, 0.1);
        hand.place_object(Some(0.03));
        hand.command(0.01, 0.1);
        for _ in 0..1000 {
            hand.step(0.001);
        }
        assert!(hand.is_idle());
        assert!((hand.width_m() - 0.03).abs() < 1e-12, "{}", hand.width_m());
        hand.command(0.06, 0.1);
        assert!(!hand.is_idle());
        for _ in 0..1000 {
            hand.step(0.001);
        }
        assert!((hand.width_m() - 0.06).abs() < 1e-12);
        // Taken away, the fingers close fully; halted, they stop where they are.
        hand.place_object(None);
        hand.command(0.0, 0.1);
        for _ in 0..100 {
            hand.step(0.001);
        }
        hand.halt();
        assert!(hand.is_idle() && (hand.width_m() - 0.05).abs() < 1e-9);
    }
}
