//! The simulated tabletop world osil is evaluated in, and everything that knows its truth.
//!
//! The world: primitive solids ([`shape`]), bodies made of them on a table under a light
//! ([`world`]), just enough physics to grasp, place, press and wipe ([`physics`]), the six
//! tasks with their scenes and their own success checks ([`tasks`], solved by [`script`] in a
//! [`manner`]), and the wrist camera's renderer ([`render`]: colour, D435-like depth and
//! per-body labels).
//!
//! What looks at it: the simulated wrist camera ([`camera`], a
//! [`FrameSource`](osil_shared::frame_source::FrameSource) like any camera) and the teacher
//! that demonstrates a task once into a demo directory ([`teacher`]).
//!
//! What judges with its truth, never shown to perception: the ground-truth planner
//! ([`ground_truth`], the reference for the annotation-free planners), the scoring of
//! alignments ([`score`]), and synthetic views with known poses for the alignment's tests and
//! benchmarks ([`synthetic`]).
//!
//! The perception sidecar uses this crate through its default `sim` feature (`teach`,
//! `trials`, `run` in simulation, `record --camera sim`); a deployment build carries none of it.

pub mod camera;
pub mod ground_truth;
pub mod manner;
pub mod physics;
pub mod render;
pub mod score;
pub mod script;
pub mod shape;
pub mod synthetic;
pub mod tasks;
pub mod teacher;
pub mod world;

pub use camera::{SimCamera, SimulatedCamera};
pub use physics::{Event, Facts, Hand, Physics};
pub use render::{DepthModel, Renderer, View};
pub use shape::Shape;
pub use tasks::{randomise, trial_scene, Task, Verdict};
pub use world::{Body, BodyKind, Light, Part, Surface, World};
