//! Recording a demonstration: camera frames at the camera's rate paired with the arm's state
//! from `robot_state` (a controller in record mode, the arm guided by hand), written in the
//! DESIGN.md demo format by appending and fsync-ing ([`writer`]). The frames come from a
//! [`source::FrameSource`]: the simulated wrist camera, a replayed demo directory, a RealSense
//! `.bag` ([`bag`]), and — behind hardware — a live RealSense.

pub mod bag;
#[cfg(feature = "realsense")]
pub mod realsense;
pub mod session;
pub mod source;
pub mod writer;

pub use writer::DemoWriter;
