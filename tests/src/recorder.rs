//! Records every robot state the controller publishes, on a thread of its own (iceoryx2
//! ports stay on the thread that made them).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use osil_shared::ipc::{self, Link, RobotState};

/// A running recorder.
pub struct StateRecorder {
    states: Arc<Mutex<Vec<RobotState>>>,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

impl StateRecorder {
    /// Starts recording `instance`'s robot states (polled every 2 ms; the topic buffers 16).
    pub fn start(instance: &str) -> Self {
        let states = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (out, flag, instance) = (states.clone(), stop.clone(), instance.to_string());
        let handle = std::thread::spawn(move || {
            let link = Link::open(&instance, "test-recorder").unwrap();
            let sub = link.subscriber(&ipc::ROBOT_STATE).unwrap();
            while !flag.load(Ordering::Acquire) {
                while let Ok(Some(s)) = sub.receive() {
                    out.lock().unwrap().push(*s);
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        });
        Self {
            states,
            stop,
            handle: Some(handle),
        }
    }

    /// The states so far.
    pub fn snapshot(&self) -> Vec<RobotState> {
        self.states.lock().unwrap().clone()
    }

    /// Waits for a recorded state (from the `from`-th on) that satisfies `pred`.
    pub fn wait_for(
        &self,
        from: usize,
        timeout: Duration,
        mut pred: impl FnMut(&RobotState) -> bool,
    ) -> Option<(usize, RobotState)> {
        let deadline = std::time::Instant::now() + timeout;
        let mut next = from;
        while std::time::Instant::now() < deadline {
            let states = self.states.lock().unwrap();
            for (i, s) in states.iter().enumerate().skip(next) {
                if pred(s) {
                    return Some((i, *s));
                }
            }
            next = next.max(states.len());
            drop(states);
            std::thread::sleep(Duration::from_millis(1));
        }
        None
    }

    /// Stops and returns every state recorded.
    pub fn finish(mut self) -> Vec<RobotState> {
        self.stop.store(true, Ordering::Release);
        if let Some(h) = self.handle.take() {
            h.join().unwrap();
        }
        self.snapshot()
    }
}

impl Drop for StateRecorder {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
