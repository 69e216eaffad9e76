//! The controller's end of the iceoryx2 link.
//!
//! iceoryx2 0.10 allocates on the heap for every sample it loans and whenever a peer connects
//! (`cargo run --release -p osil-shared --example iceoryx2_allocations`), so no iceoryx2
//! call runs on the real-time thread: a link thread owns every port and trades with the
//! cycle through the wait-free queues of [`bridge::RtBridge`]. [`decode`] turns payloads into
//! checked commands (replays are assembled and planned there, off the real-time thread), and
//! [`echo`] is the busy-polling port the transport benchmark measures.

pub mod bridge;
pub mod decode;
pub mod echo;
pub mod link_thread;

pub use bridge::{Action, RtBridge, RtCommand};
pub use link_thread::{LinkSummary, LinkThread};
