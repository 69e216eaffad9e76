//! The sidecar's heartbeat: its own node on its own thread (iceoryx2 ports stay on the thread
//! that made them), publishing at 40 Hz — twice the contract's 20 Hz, so one late beat never
//! trips the controller's watchdog.
//!
//! A thread of its own keeps beating while the sequencer computes (a GICP step may take
//! longer than the watchdog's 100 ms), but it must not hide a hung sequencer: it beats only
//! while the client shows progress — any call on the link — within [`HANG_NS`]. A sidecar
//! whose logic hangs therefore stops the arm, like one that crashed.
//!
//! The thread asks for SCHED_FIFO at a low priority ([`PRIORITY`]): beside a busy core's
//! ordinary work it would otherwise wait longer than the watchdog allows, and the controller
//! would brake a sidecar that is alive. Where the machine refuses, it beats as an ordinary
//! thread and [`HeartbeatThread::warning`] says so.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;
use std::time::Duration;

use osil_shared::clock::now_ns;
use osil_shared::ipc::{self, publish, Heartbeat, Link, LinkError};
use osil_shared::sched::set_fifo;

const PERIOD: Duration = Duration::from_millis(25);

/// The heartbeat thread's SCHED_FIFO priority: above every ordinary thread, below the
/// controller's (its cycle and link thread run at `[rt] priority` and one less, 80 and 79 by
/// default) and the kernel's interrupt threads (50 on PREEMPT_RT). Each beat is a few
/// microseconds of work every 25 ms.
pub const PRIORITY: i32 = 10;

/// No call on the link for this long (ns) counts as a hang: the heartbeat stops.
pub const HANG_NS: u64 = 2_000_000_000;

/// A running heartbeat; stops when dropped.
pub struct HeartbeatThread {
    stop: Arc<AtomicBool>,
    progress_ns: Arc<AtomicU64>,
    handle: Option<JoinHandle<()>>,
    warning: Option<String>,
}

impl HeartbeatThread {
    /// Starts beating on `instance`, each beat carrying `session` (the token the client's
    /// commands carry).
    pub fn start(instance: &str, session: u32) -> Result<Self, LinkError> {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let progress_ns = Arc::new(AtomicU64::new(now_ns()));
        let progress = progress_ns.clone();
        let instance = instance.to_string();
        let (ready_tx, ready_rx) = mpsc::channel();
        let handle = std::thread::Builder::new()
            .name("sidecar-heartbeat".into())
            .spawn(move || {
                let warning = set_fifo(PRIORITY).err();
                let opened = Link::open(&instance, "osil-sidecar-heartbeat")
                    .and_then(|link| Ok((link.publisher(&ipc::SIDECAR_HEARTBEAT)?, link)));
                let (publisher, _link) = match opened {
                    Ok(p) => {
                        let _ = ready_tx.send(Ok(warning));
                        p
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                };
                let mut seq = 0;
                while !flag.load(Ordering::Acquire) {
                    let now = now_ns();
                    if now.saturating_sub(progress.load(Ordering::Relaxed)) < HANG_NS {
                        seq += 1;
                        let beat = Heartbeat {
                            seq,
                            time_ns: now,
                            pid: std::process::id(),
                            session,
                        };
                        let _ = publish(&publisher, beat);
                    }
                    std::thread::sleep(PERIOD);
                }
            })
            .expect("spawning the heartbeat thread");
        let warning = ready_rx
            .recv()
            .expect("the heartbeat thread reports whether it opened its port")?;
        Ok(Self {
            stop,
            progress_ns,
            handle: Some(handle),
            warning,
        })
    }

    /// Why the thread beats without real-time priority, if it does (a one-line warning).
    pub fn warning(&self) -> Option<&str> {
        self.warning.as_deref()
    }

    /// Notes that the client is making progress (keeps the heartbeat going).
    pub fn progress(&self) {
        self.progress_ns.fetch_max(now_ns(), Ordering::Relaxed);
    }
}

impl Drop for HeartbeatThread {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
