//! The simulated Franka Hand: the fingers' opening moves toward its target at a bounded speed
//! as the arm's simulation advances, and stops on an object placed between them. Under a
//! physical [`Plant`](crate::plant::Plant) the motion profile only drives the fingers, and
//! the opening reported is the one the plant's fingers measure.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

use crate::plant::FingerDrive;

/// How much the measured opening may still change in a cycle for the fingers to count as
/// stopped (m): they came to rest on their target or on what blocks them.
const STALLED_M: f64 = 2e-6;

/// The simulated hand: width moves toward its target at a bounded speed as the arm's
/// simulation advances (all state in atomics, so the real-time cycle can step it).
#[derive(Debug)]
pub struct SimGripper {
    /// The opening reported: the motion profile's, or what a plant's fingers measure.
    width_bits: AtomicU64,
    /// The fingers' motion profile (where the Hand's own controller drives them).
    profile_bits: AtomicU64,
    target_bits: AtomicU64,
    speed_bits: AtomicU64,
    /// The force of the running grasp (N; NaN: a move).
    force_bits: AtomicU64,
    /// Width of the object between the fingers (NaN: none): closing fingers stop on it.
    object_bits: AtomicU64,
    /// Whether a plant measures the opening (set by its first [`SimGripper::measure`]).
    measured: AtomicBool,
    /// How much the measured opening changed in the last cycle (m).
    change_bits: AtomicU64,
    max_width_m: f64,
    max_speed_m_s: f64,
}

impl SimGripper {
    /// A hand at `width_m`, opening at most `max_width_m`, moving at most `max_speed_m_s`.
    pub fn new(width_m: f64, max_width_m: f64, max_speed_m_s: f64) -> Arc<Self> {
        let w = width_m.clamp(0.0, max_width_m);
        Arc::new(Self {
            width_bits: AtomicU64::new(w.to_bits()),
            profile_bits: AtomicU64::new(w.to_bits()),
            target_bits: AtomicU64::new(w.to_bits()),
            speed_bits: AtomicU64::new(max_speed_m_s.to_bits()),
            force_bits: AtomicU64::new(f64::NAN.to_bits()),
            object_bits: AtomicU64::new(f64::NAN.to_bits()),
            measured: AtomicBool::new(false),
            change_bits: AtomicU64::new(0f64.to_bits()),
            max_width_m,
            max_speed_m_s,
        })
    }

    fn load(bits: &AtomicU64) -> f64 {
        f64::from_bits(bits.load(Ordering::Relaxed))
    }

    fn store(bits: &AtomicU64, value: f64) {
        bits.store(value.to_bits(), Ordering::Relaxed);
    }

    /// The current width (m): what the fingers measure.
    pub fn width_m(&self) -> f64 {
        Self::load(&self.width_bits)
    }

    /// The width the fingers move toward (m).
    pub fn target_width_m(&self) -> f64 {
        Self::load(&self.target_bits)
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
    /// fingers stop where they touch it. (Under a plant the plant's own objects stop them.)
    pub fn place_object(&self, width_m: Option<f64>) {
        Self::store(&self.object_bits, width_m.unwrap_or(f64::NAN));
    }

    /// Where the motion profile stops: on the placed object, if one is between the fingers.
    fn stop_width_m(&self) -> f64 {
        let object = Self::load(&self.object_bits);
        if object.is_nan() || self.width_m() < object - 1e-9 {
            self.target_width_m()
        } else {
            self.target_width_m().max(object)
        }
    }

    /// Stops the fingers where they are (a grasp's squeeze ends with it).
    pub fn halt(&self) {
        let here = self.width_m();
        Self::store(&self.profile_bits, here);
        Self::store(&self.target_bits, here);
        Self::store(&self.force_bits, f64::NAN);
    }

    /// Starts a motion to `width_m` (clamped to the hand's range) at `speed_m_s` (clamped).
    pub fn command(&self, width_m: f64, speed_m_s: f64) {
        self.start(width_m, speed_m_s, f64::NAN);
    }

    /// Starts a grasp: the fingers close toward `width_m` at `speed_m_s` and, under a plant,
    /// squeeze what stops them with `force_n`.
    pub fn grasp(&self, width_m: f64, speed_m_s: f64, force_n: f64) {
        self.start(width_m, speed_m_s, force_n);
    }

    fn start(&self, width_m: f64, speed_m_s: f64, force_n: f64) {
        Self::store(&self.speed_bits, speed_m_s.clamp(1e-4, self.max_speed_m_s));
        Self::store(&self.force_bits, force_n);
        // A motion starts from where the fingers are, not from where the last profile ended
        // (the object they rest on stopped it short).
        Self::store(&self.profile_bits, self.width_m());
        Self::store(&self.target_bits, width_m.clamp(0.0, self.max_width_m));
    }

    /// Advances the fingers' motion profile by `dt` seconds (called from the arm
    /// simulation's cycle); without a plant the fingers are where the profile is.
    pub fn step(&self, dt: f64) {
        let (p, target) = (Self::load(&self.profile_bits), self.stop_width_m());
        let max_step = Self::load(&self.speed_bits) * dt;
        let next = p + (target - p).clamp(-max_step, max_step);
        Self::store(&self.profile_bits, next);
        if !self.measured.load(Ordering::Relaxed) {
            Self::store(&self.width_bits, next);
        }
    }

    /// How the plant should drive the fingers this cycle.
    pub fn drive(&self) -> FingerDrive {
        let force = Self::load(&self.force_bits);
        if force.is_nan() {
            FingerDrive::Position(Self::load(&self.profile_bits))
        } else {
            FingerDrive::Force {
                force_n: force,
                width_m: Self::load(&self.profile_bits),
            }
        }
    }

    /// The opening a plant's fingers measured this cycle (from then on the one reported),
    /// within the Hand's range: a physics engine's soft limits and contacts let the fingers
    /// pass them by micrometres, which the Hand never reports.
    pub fn measure(&self, width_m: f64) {
        let width_m = width_m.clamp(0.0, self.max_width_m);
        let before = self.width_m();
        self.measured.store(true, Ordering::Relaxed);
        Self::store(&self.change_bits, (width_m - before).abs());
        Self::store(&self.width_bits, width_m);
    }

    /// Whether the fingers stopped: at their target, or on the object between them (under
    /// a plant: the profile ended and the measured fingers came to rest).
    pub fn is_idle(&self) -> bool {
        let profile_done = (Self::load(&self.profile_bits) - self.stop_width_m()).abs() < 1e-9;
        if self.measured.load(Ordering::Relaxed) {
            profile_done && Self::load(&self.change_bits) < STALLED_M
        } else {
            profile_done && (self.width_m() - self.stop_width_m()).abs() < 1e-9
        }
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
