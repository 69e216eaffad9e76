//! The cameras the sidecar takes frames from, each a
//! [`FrameSource`](osil_shared::frame_source::FrameSource): the live RealSense (`realsense`,
//! behind the `realsense` feature), a RealSense recording (`.bag` or `.db3`, [`recording`]) and a demo
//! directory
//! ([`replay`]) played back, their stamps on the session clock ([`replayed_time`]). The
//! simulated wrist camera is `osil_sim::SimCamera`.

#[cfg(feature = "realsense")]
pub mod realsense;
pub mod recording;
pub mod replay;
pub mod replayed_time;
