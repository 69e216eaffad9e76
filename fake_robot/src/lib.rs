//! The robot osil's controller is tested against when there is none.
//!
//! - [`panda`]: the simulated Panda — at Cartesian level for the mock arm, with its seven joints
//!   for the fake Franka; the measured pose follows the commanded one with a first-order lag,
//!   every command is checked as the robot checks it ([`limit_check`]) and raises the robot's
//!   reflexes, faults are injected from a seed; [`hand`] is its gripper; a [`plant`] (a physics
//!   engine) may stand under its joints and fingers instead of the lag.
//! - [`fci`]: the wire-level fake Franka, a loopback server speaking the Franka Control
//!   Interface protocol of libfranka-rs 0.9 (the arm, and the Hand) over the simulated Panda, so the controller's
//!   deployment path (libfranka-rs) runs on a machine without a robot.
//! - [`scripted_demo`]: a human-like pick-and-place demonstration for the controller's tests
//!   and its main job.
//!
//! `rt_controller` uses this crate through its default `sim` feature (the `mock` and
//! `fake-franka` backends, `rt_controller fake-franka`); a deployment build without it carries
//! none of this.

pub mod fci;
pub mod hand;
pub mod limit_check;
pub mod panda;
pub mod plant;
pub mod scripted_demo;
