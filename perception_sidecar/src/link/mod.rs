//! The sidecar's end of the iceoryx2 link: the client API the sequencer uses
//! ([`client::SidecarLink`]: send corrections and commands, await status, read the latest
//! robot state, with a heartbeat running beside it), the arm's recent past for pairing frames
//! with the pose at their exposure ([`state_history`]) and the link benchmark ([`mod@bench`]).

pub mod bench;
pub mod client;
pub mod heartbeat;
pub mod state_history;

pub use client::{LinkClientError, SidecarLink};
