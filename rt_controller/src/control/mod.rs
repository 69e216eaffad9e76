//! The controller's per-cycle logic ([`controller::Controller`]) and the jobs it runs.

pub mod controller;

pub use controller::{Controller, ControllerHandles, ControllerStats, Job};
