//! The clock the served controller lives on: `CLOCK_MONOTONIC` (the default, and always for a
//! real arm), or virtual time that the sidecar grants over the link so that a simulated
//! session runs faster than real time and gives the same result for the same seed.
//!
//! On the virtual clock the mock arm runs its cycles back to back until the granted time,
//! then blocks (parked, no polling) until the next grant; the link thread, parked meanwhile,
//! is woken the moment the arm has run every granted cycle, so it publishes their states at
//! once. Everything the controller stamps (robot states, statuses,
//! correction ages, the watchdog) reads the same virtual time, so the cycle code is the one
//! that runs on the wall clock.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};
use std::thread::Thread;
use std::time::{Duration, Instant};

/// Virtual time at which a session starts (ns): far enough from 0 that "never" (0) and
/// "just started" differ.
pub const VIRTUAL_EPOCH_NS: u64 = 1_000_000_000;

/// Longest the arm (or the granter) stays parked before it looks at the clock and the
/// release flag again (a grant, or the arm catching up, wakes it at once; this bounds how
/// late it sees the clock released).
const GRANT_LOOK: Duration = Duration::from_millis(5);

/// Virtual time: where the arm is, and how far the sidecar lets it go.
#[derive(Debug)]
pub struct VirtualClock {
    now_ns: AtomicU64,
    granted_ns: AtomicU64,
    release: Arc<AtomicBool>,
    /// The thread that runs the cycles (woken by a grant).
    arm: OnceLock<Thread>,
    /// The thread that grants (woken when the arm has run what was granted).
    granter: OnceLock<Thread>,
}

impl VirtualClock {
    /// A clock at [`VIRTUAL_EPOCH_NS`] with the first cycle granted; once `release` is set
    /// (the process is stopping) time runs freely so the arm can brake and the loop end.
    pub fn new(release: Arc<AtomicBool>) -> Arc<Self> {
        Arc::new(Self {
            now_ns: AtomicU64::new(VIRTUAL_EPOCH_NS),
            granted_ns: AtomicU64::new(VIRTUAL_EPOCH_NS),
            release,
            arm: OnceLock::new(),
            granter: OnceLock::new(),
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

    /// Whether the process is stopping and time runs freely.
    pub fn released(&self) -> bool {
        self.release.load(Ordering::Acquire)
    }

    /// Whether the arm has run every granted cycle and waits for more.
    pub fn caught_up(&self) -> bool {
        self.now_ns() > self.granted_ns()
    }

    /// Link side: lets the arm run cycles up to `until_ns` (grants never go back) and wakes
    /// it.
    pub fn grant(&self, until_ns: u64) {
        self.granted_ns.fetch_max(until_ns, Ordering::AcqRel);
        if let Some(arm) = self.arm.get() {
            arm.unpark();
        }
    }

    /// Link side: blocks until the arm has run every granted cycle, the clock is released,
    /// or `timeout` passes; returns whether the arm caught up. The first thread to wait is the
    /// one the arm wakes; any other looks again every 5 ms.
    pub fn wait_until_caught_up(&self, timeout: Duration) -> bool {
        self.granter.get_or_init(std::thread::current);
        let deadline = Instant::now() + timeout;
        loop {
            if self.caught_up() {
                return true;
            }
            let now = Instant::now();
            if now >= deadline || self.released() {
                return false;
            }
            std::thread::park_timeout((deadline - now).min(GRANT_LOOK));
        }
    }

    /// Arm side, before a cycle: blocks until the cycle at the current time is granted (or
    /// the clock is released), having woken the granter if it just caught up. This is the
    /// virtual clock's `sleep_until`. The first thread to wait is the one a grant wakes.
    pub fn wait_for_grant(&self) {
        if !self.caught_up() || self.released() {
            return;
        }
        if let Some(granter) = self.granter.get() {
            granter.unpark();
        }
        self.arm.get_or_init(std::thread::current);
        while self.caught_up() && !self.released() {
            std::thread::park_timeout(GRANT_LOOK);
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

    /// Long enough for any busy machine: the waits below end when the arm catches up, never
    /// on this timeout unless something is wrong.
    const PATIENCE: Duration = Duration::from_secs(30);

    #[test]
    fn the_arm_runs_each_grant_and_wakes_the_granter_when_it_has_run_it_all() {
        let release = Arc::new(AtomicBool::new(false));
        let clock = VirtualClock::new(release.clone());
        let (c, r) = (clock.clone(), release.clone());
        let arm = std::thread::spawn(move || {
            while !r.load(Ordering::Acquire) || c.now_ns() < VIRTUAL_EPOCH_NS + 8_000_000 {
                c.wait_for_grant();
                c.tick(1_000_000);
            }
        });
        assert!(
            clock.wait_until_caught_up(PATIENCE),
            "the first cycle is granted"
        );
        assert_eq!(clock.now_ns(), VIRTUAL_EPOCH_NS + 1_000_000);
        std::thread::sleep(Duration::from_millis(20));
        assert_eq!(
            clock.now_ns(),
            VIRTUAL_EPOCH_NS + 1_000_000,
            "no grant, no time"
        );

        clock.grant(VIRTUAL_EPOCH_NS + 3_000_000);
        assert!(clock.wait_until_caught_up(PATIENCE));
        assert_eq!(
            clock.now_ns(),
            VIRTUAL_EPOCH_NS + 4_000_000,
            "the cycles at 1, 2 and 3 ms ran, and no more"
        );
        clock.grant(VIRTUAL_EPOCH_NS + 2_000_000);
        assert_eq!(
            clock.granted_ns(),
            VIRTUAL_EPOCH_NS + 3_000_000,
            "grants never go back"
        );
        assert!(clock.caught_up());

        release.store(true, Ordering::Release);
        arm.join().unwrap();
        assert!(
            clock.now_ns() >= VIRTUAL_EPOCH_NS + 8_000_000,
            "released, the arm runs without grants"
        );
    }

    #[test]
    fn a_granter_waiting_on_an_arm_that_never_runs_gives_up_at_its_timeout() {
        let clock = VirtualClock::new(Arc::new(AtomicBool::new(false)));
        assert!(
            !clock.caught_up(),
            "the first cycle is granted and not yet run"
        );
        assert!(!clock.wait_until_caught_up(Duration::from_millis(10)));
        clock.tick(1_000_000);
        assert!(clock.caught_up());
        assert!(clock.wait_until_caught_up(Duration::ZERO));
    }
}
