//! What both processes' command lines share.

/// Restores the default action of `SIGPIPE` (Rust ignores it), so that a command whose output
/// goes into a pipe closed early (`rt_controller check-config | head`) ends quietly, as every
/// Unix tool does, instead of panicking on the failed write. Call first thing in `main`.
pub fn restore_sigpipe() {
    // SAFETY: setting a signal's disposition to its default touches no memory of ours.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
