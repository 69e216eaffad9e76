//! The simulated world the closed loop runs in: primitive solids ([`shape`]), bodies made of
//! them on a table under a light ([`world`]), just enough physics to grasp, place, press and
//! wipe ([`physics`]), and the wrist camera's renderer ([`render`]: colour, D435-like depth
//! and per-body labels at the camera's resolution).
//!
//! Perception only ever sees what [`render::Renderer`] draws; the world's poses are for
//! scoring and for the teacher.

pub mod camera;
pub mod physics;
pub mod render;
pub mod script;
pub mod shape;
pub mod tasks;
pub mod teacher;
pub mod world;

pub use camera::SimCamera;
pub use physics::{Event, Hand, Physics};
pub use render::{DepthModel, Renderer, View};
pub use shape::Shape;
pub use tasks::{randomise, Task, Verdict};
pub use world::{Body, BodyKind, Light, Part, Surface, World};
