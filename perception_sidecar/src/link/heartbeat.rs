//! The sidecar's heartbeat: its own node on its own thread (iceoryx2 ports stay on the thread
//! that made them), publishing at 40 Hz — twice the contract's 20 Hz, so one late beat never
//! trips the controller's watchdog.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;
use std::time::Duration;

use osil_shared::clock::now_ns;
use osil_shared::ipc::{self, publish, Heartbeat, Link, LinkError};

const PERIOD: Duration = Duration::from_millis(25);

/// A running heartbeat; stops when dropped.
pub struct HeartbeatThread {
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

impl HeartbeatThread {
    /// Starts beating on `instance`.
    pub fn start(instance: &str) -> Result<Self, LinkError> {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let instance = instance.to_string();
        let (ready_tx, ready_rx) = mpsc::channel();
        let handle = std::thread::Builder::new()
            .name("sidecar-heartbeat".into())
            .spawn(move || {
                let opened = Link::open(&instance, "osil-sidecar-heartbeat")
                    .and_then(|link| Ok((link.publisher(&ipc::SIDECAR_HEARTBEAT)?, link)));
                let (publisher, _link) = match opened {
                    Ok(p) => {
                        let _ = ready_tx.send(Ok(()));
                        p
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                };
                let mut seq = 0;
                while !flag.load(Ordering::Acquire) {
                    seq += 1;
                    let beat = Heartbeat {
                        seq,
                        time_ns: now_ns(),
                        pid: std::process::id(),
                        reserved: 0,
                    };
                    let _ = publish(&publisher, beat);
                    std::thread::sleep(PERIOD);
                }
            })
            .expect("spawning the heartbeat thread");
        ready_rx
            .recv()
            .expect("the heartbeat thread reports whether it opened its port")?;
        Ok(Self {
            stop,
            handle: Some(handle),
        })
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
