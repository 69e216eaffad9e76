//! What a trials run is asked to do: the task, how many trials, which arm, planner and clock,
//! the seed, the sequencer's settings and the modelled latencies.

use std::path::PathBuf;

use osil_sim::teacher::Mount;
use osil_sim::Task;
use serde::Serialize;

use super::sim_rig::LatencyModel;
use crate::run::SequencerConfig;

/// Which arm the controller drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ArmChoice {
    /// The in-process simulated Panda (virtual time by default).
    Mock,
    /// libfranka-rs against the wire-level fake Franka (always on the wall clock).
    FakeFranka,
}

/// Which planner turns the demo into the plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlannerChoice {
    /// The teacher's ground-truth segmentation (the reference).
    GroundTruth,
    /// The annotation-free offline planner.
    Offline,
}

/// Which clock the session runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ClockChoice {
    /// Virtual time granted over the link (mock arm only): fast and deterministic.
    Virtual,
    /// The wall clock: real latencies.
    Wall,
}

/// Which world the trials run in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum WorldChoice {
    /// osil-sim's own world: kinematic, nothing pushes back (fast, the default).
    Sim,
    /// MuJoCo's contact physics with MuJoCo Menagerie's Panda (the `mujoco` feature): a grasp
    /// is friction, a release falls, the arm feels contact.
    Mujoco,
}

/// Which rig the sequencer runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RigChoice {
    /// The simulated rig: renders the arm's newest state (virtual or wall clock).
    Sim,
    /// The live rig a real arm runs on (wall clock): frames with their exposure times, each
    /// paired with the pose at its exposure; the simulated camera behind it, lagging as a
    /// real one does.
    Live,
}

/// What to run.
#[derive(Debug, Clone)]
pub struct TrialsOptions {
    /// The task.
    pub task: Task,
    /// How many trials (on each demonstration).
    pub trials: usize,
    /// How many demonstrations, taught with seeds `seed … seed + demos − 1`; with one, its
    /// demo and plan are `out/demo` and `out/plan`, with more `out/demos/<seed>/{demo,plan}`.
    pub demos: usize,
    /// The arm.
    pub arm: ArmChoice,
    /// The planner.
    pub planner: PlannerChoice,
    /// The clock.
    pub clock: ClockChoice,
    /// The rig.
    pub rig: RigChoice,
    /// The world.
    pub world: WorldChoice,
    /// The seed each trial's physical parameters are drawn from (the MuJoCo world; None:
    /// the nominal parameters).
    pub physics_seed: Option<u64>,
    /// Seed of the (first) demo, the scenes and the sensor noise.
    pub seed: u64,
    /// Output directory.
    pub out: PathBuf,
    /// The controller config the trials start from (its link instance, pacing and, for the
    /// full step, tracking gain are set per run).
    pub controller_config: PathBuf,
    /// The sequencer's settings.
    pub sequencer: SequencerConfig,
    /// Latencies modelled on the virtual clock.
    pub latency: LatencyModel,
    /// Where the simulated camera truly is on the hand (for teaching and trials), and the
    /// calibration the demonstration records and the runs map `ΔT_cam` through.
    pub mount: Mount,
    /// Show a progress bar.
    pub progress: bool,
    /// Write each trial's MCAP log (`out/trial_s<demo seed>_<index>.mcap`) keeping every
    /// n-th robot state (1: all, 1 kHz); `None`: no logs.
    pub log_state_every: Option<u64>,
}
