//! The controller's end of the iceoryx2 link.
//!
//! iceoryx2 0.10 allocates on the heap for every sample it loans and whenever a peer connects
//! (`cargo run --release -p osil-shared --example iceoryx2_allocations`), so no iceoryx2
//! call runs on the real-time thread: a link thread owns every port and trades with the
//! cycle through the wait-free queues of the cycle's inbox, [`crate::control::RtBridge`].
//! [`decode`] turns payloads into
//! checked commands (replays are assembled and planned there, off the real-time thread), and
//! [`echo`] is the busy-polling port the transport benchmark measures. [`instance_lock`]
//! keeps a second controller off an instance that one already serves.

pub mod decode;
pub mod echo;
pub mod instance_lock;
pub mod link_thread;

pub use instance_lock::{InstanceLock, InstanceLockError};
pub use link_thread::{LinkSummary, LinkThread};

use osil_shared::ipc::LinkError;

/// Why a thread of the link (the link thread, the echo port) could not start serving.
#[derive(Debug, thiserror::Error)]
pub enum PortsError {
    /// Its iceoryx2 ports could not be opened.
    #[error("opening the iceoryx2 link osil/{instance}: {source}")]
    Open {
        /// The link instance.
        instance: String,
        /// iceoryx2's refusal.
        source: LinkError,
    },
    /// Another controller serves the instance.
    #[error(transparent)]
    Taken(#[from] InstanceLockError),
    /// The thread could not be started, or ended before opening its ports.
    #[error("the {thread} thread: {problem}")]
    Thread {
        /// Which thread.
        thread: &'static str,
        /// What happened.
        problem: String,
    },
}
