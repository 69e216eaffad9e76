//! Real-time plumbing: the monotonic clock, absolute-deadline sleeps, and thread setup
//! (SCHED_FIFO, `mlockall`, CPU affinity) with a one-line warning for each thing the machine
//! does not permit.

pub mod clock;

use osil_shared::config::RtConfig;

pub use clock::{Clock, VirtualClock};
pub use osil_shared::clock::now_ns;
pub use osil_shared::sched::set_fifo;

/// Sleeps until `deadline_ns` on `CLOCK_MONOTONIC` (`clock_nanosleep` with `TIMER_ABSTIME`),
/// resuming after signals; at most a few retries, so the call is bounded.
pub fn sleep_until(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    for _ in 0..8 {
        // SAFETY: `ts` is a valid timespec; a null remainder is allowed with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// What real-time setup achieved on this machine.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RtSetup {
    /// SCHED_FIFO at the configured priority.
    pub fifo: bool,
    /// All memory locked.
    pub memory_locked: bool,
    /// Pinned to the configured CPU.
    pub pinned: bool,
    /// One line per thing that could not be done.
    pub warnings: Vec<String>,
}

/// Whether the running kernel is PREEMPT_RT (`/sys/kernel/realtime` reads 1).
pub fn has_realtime_kernel() -> bool {
    std::fs::read_to_string("/sys/kernel/realtime")
        .map(|s| s.trim() == "1")
        .unwrap_or(false)
}

/// Makes the calling thread real-time as far as permitted; never fails, warns instead.
/// SCHED_FIFO comes first: the rest (locking every page of the process) then runs at the
/// loop's priority, not in the sliver of CPU a busy core leaves an ordinary thread.
pub fn setup_current_thread(config: &RtConfig) -> RtSetup {
    let mut setup = RtSetup::default();
    match set_fifo(config.priority) {
        Ok(()) => setup.fifo = true,
        Err(why) => setup.warnings.push(why),
    }
    if !has_realtime_kernel() {
        setup
            .warnings
            .push("no PREEMPT_RT kernel (/sys/kernel/realtime): expect millisecond jitter".into());
    }
    if config.lock_memory {
        // SAFETY: plain syscall without pointers.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
            setup.memory_locked = true;
        } else {
            setup.warnings.push(format!(
                "mlockall failed: {} (raise `ulimit -l`)",
                std::io::Error::last_os_error()
            ));
        }
    }
    if let Some(cpu) = config.cpu {
        if core_affinity::set_for_current(core_affinity::CoreId { id: cpu }) {
            setup.pinned = true;
        } else {
            setup
                .warnings
                .push(format!("could not pin the control thread to CPU {cpu}"));
        }
    }
    setup
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absolute_sleep_does_not_return_early() {
        let deadline = now_ns() + 2_000_000;
        sleep_until(deadline);
        assert!(now_ns() >= deadline);
    }
}
