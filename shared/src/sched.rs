//! Thread scheduling both processes use: the threads that keep the link alive must not starve
//! behind ordinary work on a busy core.

/// Makes the calling thread SCHED_FIFO at `priority`; the error is a one-line warning.
pub fn set_fifo(priority: i32) -> Result<(), String> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is a valid sched_param; 0 means the calling thread.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
        Ok(())
    } else {
        Err(format!(
            "SCHED_FIFO priority {priority} refused: {} (needs CAP_SYS_NICE or rtprio in limits.conf)",
            std::io::Error::last_os_error()
        ))
    }
}
