//! A loopback server that speaks the Franka Control Interface protocol of libfranka-rs 0.9
//! (TCP command port 1337 + 1 kHz UDP state stream; the Hand on TCP port 1338), driving the same simulated arm as the
//! `mock` backend, with the same reflex checks and fault injection. It lets the deployment
//! code path — our controller through libfranka-rs — run on a machine with no robot.

pub mod gripper_server;
pub mod gripper_wire;
pub mod protocol;
pub mod server;
pub mod tcp;
pub mod wire;
pub mod wire_v10;

pub use server::{FakeFranka, FakeFrankaStats};
