//! Evaluation in the simulated worlds (the `sim` feature): the simulated rig the sequencer
//! runs on there ([`sim_rig`]), or the live rig with the simulated camera behind it
//! ([`lagged_camera`]), either judged against the truth ([`judged`]), the trials that teach a
//! task once, plan it and run it on randomised scenes against the real controller
//! ([`trials`], asked by [`options`], each controller brought up by [`serving`]), and their
//! report ([`report`]: `report.json` and the figures); in the MuJoCo world (the `mujoco`
//! feature) a controller per scene and the teacher through it (`mujoco`). The worlds, their
//! truth and the scoring are `osil_sim`'s and `osil_mujoco`'s; this module is the glue that
//! drives the product's sequencer through them.

pub mod error;
pub mod judged;
pub mod lagged_camera;
#[cfg(feature = "mujoco")]
pub mod mujoco;
pub mod options;
pub mod report;
pub mod serving;
pub mod sim_rig;
pub mod trials;
