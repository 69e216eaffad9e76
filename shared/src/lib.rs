//! Types and helpers that both osil processes use: SE(3) conventions on nalgebra,
//! the Panda's Cartesian limits, configuration loading with precise errors, and the
//! on-disk demonstration trajectory format.
//!
//! Conventions (see DESIGN.md): a pose `T_a_b` maps points from frame `b` into frame `a`;
//! Franka's column-major `[f64; 16]` appears only at the libfranka boundary and in IPC
//! payloads; JSON holds 4×4 matrices row-major.

pub mod camera;
pub mod clock;
pub mod config;
pub mod demo;
pub mod demo_dir;
pub mod figure;
pub mod ipc;
pub mod limits;
pub mod plan;
pub mod se3;
