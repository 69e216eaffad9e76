//! The clock the served controller lives on: `CLOCK_MONOTONIC` (the default, and always for a
//! real arm), or virtual time that the sidecar grants over the link so that a simulated
//! session runs faster than real time and gives the same result for the same seed.
//!
//! On the virtual clock the mock arm runs its cycles back to back until the granted time,
//! then waits for the next grant; everything the controller stamps (robot states, statuses,
//! correction ages, the watchdog) reads the same virtual time, so the cycle code is the one
//! that runs on the wall clock.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Virtual time at which a session starts (ns): far enough from 0 that "never" (0) and
/// "just started" differ.
pub const VIRTUAL_EPOCH_NS: u64 = 1_000_000_000;

/// How long the mock arm sleeps between looks at the grant while it waits.
const GRANT_POLL: Duration = Duration::from_micros(20);

/// Virtual time: where the arm is, and how far the sidecar lets it go.
#[derive(Debug)]
pub struct VirtualClock {
    now_ns: AtomicU64,
    granted_ns: AtomicU64,
    release: Arc<AtomicBool>,
}

impl VirtualClock {
    /// A clock at [`VIRTUAL_EPOCH_NS`] with the first cycle granted; once `release` is set
    /// (the process is stopping) time runs freely so the arm can brake and the loop end.
    pub fn new(release: Arc<AtomicBool>) -> Arc<Self> {
        Arc::new(Self {
            now_ns: AtomicU64::new(VIRTUAL_EPOCH_NS),
            granted_ns: AtomicU64::new(VIRTUAL_EPOCH_NS),
            release,
        })
    }

    /// The current virtual time (ns).
    pub fn now_ns(&self) -> u64 {
        self.now_ns.load(Ordering::Acquire)
    }

    /// How far the arm may run (ns).
    pub fn granted_ns(&self) -> u64 {
        self.granted_ns.load(Ordering::Acquire)
    }

    /// Link side: lets the arm run cycles up to `until_ns` (grants never go back).
    pub fn grant(&self, until_ns: u64) {
        self.granted_ns.fetch_max(until_ns, Ordering::AcqRel);
    }

    /// Arm side, before a cycle: waits until the cycle at the current time is granted (or the
    /// clock is released). This is the virtual clock's `sleep_until`.
    pub fn wait_for_grant(&self) {
        while self.now_ns() > self.granted_ns() && !self.release.load(Ordering::Acquire) {
            std::thread::sleep(GRANT_POLL);
        }
    }

    /// Arm side, after a cycle: advances time by one period.
    pub fn tick(&self, period_ns: u64) {
        self.now_ns.fetch_add(period_ns, Ordering::AcqRel);
    }
}

/// The controller's clock.
#[derive(Debug, Clone, Default)]
pub enum Clock {
    /// `CLOCK_MONOTONIC`.
    #[default]
    Monotonic,
    /// Virtual time granted by the sidecar.
    Virtual(Arc<VirtualClock>),
}

impl Clock {
    /// Now, in nanoseconds on this clock.
    pub fn now_ns(&self) -> u64 {
        match self {
            Clock::Monotonic => super::now_ns(),
            Clock::Virtual(v) => v.now_ns(),
        }
    }

    /// Whether this is virtual time.
    pub fn is_virtual(&self) -> bool {
        matches!(self, Clock::Virtual(_))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_arm_waits_for_each_grant_and_runs_freely_once_released() {
        let release = Arc::new(AtomicBool::new(false));
        let clock = VirtualClock::new(release.clone());
        clock.wait_for_grant();
        clock.tick(1_000_000);
        let (c, r) = (clock.clone(), release.clone());
        let arm = std::thread::spawn(move || {
            for _ in 0..5 {
                c.wait_for_grant();
                c.tick(1_000_000);
            }
        });
        std::thread::sleep(Duration::from_millis(20));
        assert_eq!(
            clock.now_ns(),
            VIRTUAL_EPOCH_NS + 1_000_000,
            "no grant, no time"
        );
        clock.grant(VIRTUAL_EPOCH_NS + 3_000_000);
        std::thread::sleep(Duration::from_millis(20));
        assert_eq!(
            clock.now_ns(),
            VIRTUAL_EPOCH_NS + 4_000_000,
            "cycles at 1, 2, 3 ms ran"
        );
        clock.grant(VIRTUAL_EPOCH_NS + 2_000_000);
        assert_eq!(
            clock.granted_ns(),
            VIRTUAL_EPOCH_NS + 3_000_000,
            "grants never go back"
        );
        r.store(true, Ordering::Release);
        arm.join().unwrap();
        assert_eq!(clock.now_ns(), VIRTUAL_EPOCH_NS + 6_000_000);
    }
}
