//! The osil real-time controller: arm backends (mock, libfranka-rs, and a wire-level fake
//! Franka), jerk-limited SE(3) trajectory generation, demo replay, the 1 kHz loop, and latency
//! profiling. The binary `rt_controller` is a thin CLI over [`session`].

pub mod arm;
pub mod control;
pub mod demo_synth;
pub mod fake_franka;
pub mod guided;
pub mod ipc;
pub mod motion;
pub mod profile;
pub mod rt;
pub mod session;
