//! The trials and the teacher in the MuJoCo world (`--world mujoco`, the `mujoco` feature):
//! the physics is the controller's arm, so each trial — and each demonstration — brings up
//! its own controller over its own scene ([`stage`]); the teacher performs the task through
//! that controller and the MuJoCo wrist camera, and records it in the demo format
//! ([`teacher`]). What is judged comes from the physics' own state, never from osil-sim's.

pub mod stage;
pub mod teacher;
