//! Why the trials (and the MuJoCo world's teacher and stages) could not run: a failed trial
//! is a result, not an error.

use std::path::PathBuf;

use osil_shared::demo::{DemoError, TrajectoryError};
use osil_shared::file_error::FileError;
use osil_sim::ground_truth::GroundTruthError;

use crate::controller_process::ProcessError;
use crate::link::LinkClientError;
use crate::models::runtime::ModelError;
use crate::plan_dir::PlanDirError;
use crate::planner::PlanError;
use crate::run::rig::RigError;
use crate::run::SequencerError;
use crate::runlog::LogError;

/// Why the trials could not run (a failed trial is a result, not an error).
#[derive(Debug, thiserror::Error)]
pub enum TrialsError {
    /// The options contradict each other.
    #[error("{0}")]
    Options(&'static str),
    /// The output directory holds something `trials` did not write.
    #[error("{} exists and was not written by `trials`: choose another --out", .0.display())]
    NotOurs(PathBuf),
    /// A file: of the output (made or replaced), the controller config the trials start
    /// from, the demo's ground truth.
    #[error(transparent)]
    File(#[from] FileError),
    /// The MuJoCo world could not be built, loaded or rendered.
    #[cfg(feature = "mujoco")]
    #[error("the MuJoCo world: {0}")]
    Mujoco(String),
    /// The teacher's demonstration went wrong in the world (the controller stopped it, a
    /// phase never ended).
    #[error("teaching {task}: {why}")]
    Taught {
        /// The task.
        task: &'static str,
        /// What happened.
        why: String,
    },
    /// The teacher's demonstration.
    #[error("teaching {task} into {}: {source}", dir.display())]
    Teach {
        /// The task.
        task: &'static str,
        /// The demo directory.
        dir: PathBuf,
        /// Why.
        source: DemoError,
    },
    /// The ground-truth plan or the truth to judge by.
    #[error(transparent)]
    Truth(#[from] GroundTruthError),
    /// The offline plan.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// The plan cannot work on the controller's rig (its workspace, its hand).
    #[error("{}: plan.json: {why}", plan.display())]
    Unworkable {
        /// The plan directory.
        plan: PathBuf,
        /// The waypoint at fault, and why.
        why: osil_shared::field::FieldError,
    },
    /// The controller config the trials start from.
    #[error(transparent)]
    Config(#[from] osil_shared::config::ConfigError),
    /// The plan directory.
    #[error(transparent)]
    PlanDir(#[from] PlanDirError),
    /// The demo's trajectory.
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
    /// The controller could not be started.
    #[error(transparent)]
    Process(#[from] ProcessError),
    /// The controller did not come up.
    #[error(transparent)]
    Serve(#[from] super::serving::ServeError),
    /// The link failed.
    #[error(transparent)]
    Link(#[from] LinkClientError),
    /// The localiser's models.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A trial's log could not be written.
    #[error(transparent)]
    Log(#[from] LogError),
    /// Moving home before a trial failed.
    #[error("{what}: {failure:?}")]
    Home {
        /// Opening the gripper or moving home.
        what: &'static str,
        /// How.
        failure: crate::run::rig::CommandFailure,
    },
    /// The rig.
    #[error(transparent)]
    Rig(#[from] RigError),
    /// The sequencer.
    #[error(transparent)]
    Sequencer(#[from] SequencerError),
}
