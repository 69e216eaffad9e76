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

/// The whole number after `--name` on this program's command line (a benchmark's
/// `-- --frames 200`), or `default` when it is absent or not a number.
pub fn number_arg(name: &str, default: usize) -> usize {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}
