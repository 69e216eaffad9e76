//! The command line's words for the library's choices (clap stays out of the library).

use osil_sim::Task;
use perception_sidecar::eval::options::{
    ArmChoice, ClockChoice, PlannerChoice, RigChoice, WorldChoice,
};

/// `--task NAME`.
pub fn task_named(name: &str) -> anyhow::Result<Task> {
    Task::from_name(name).ok_or_else(|| {
        let names: Vec<_> = Task::ALL.iter().map(|t| t.name()).collect();
        anyhow::anyhow!("unknown task {name:?}; one of {}", names.join(", "))
    })
}

/// `--arm`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ArmArg {
    /// The in-process simulated Panda (virtual time by default).
    Mock,
    /// libfranka-rs against the wire-level fake Franka (always on the wall clock).
    FakeFranka,
}

impl From<ArmArg> for ArmChoice {
    fn from(a: ArmArg) -> Self {
        match a {
            ArmArg::Mock => ArmChoice::Mock,
            ArmArg::FakeFranka => ArmChoice::FakeFranka,
        }
    }
}

/// `--planner` of `trials`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PlannerArg {
    /// The teacher's ground-truth segmentation (the reference).
    GroundTruth,
    /// The annotation-free offline planner.
    Offline,
}

impl From<PlannerArg> for PlannerChoice {
    fn from(p: PlannerArg) -> Self {
        match p {
            PlannerArg::GroundTruth => PlannerChoice::GroundTruth,
            PlannerArg::Offline => PlannerChoice::Offline,
        }
    }
}

/// `--clock`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ClockArg {
    /// Virtual time granted over the link (mock arm only): fast and deterministic.
    Virtual,
    /// The wall clock: real latencies.
    Wall,
}

impl From<ClockArg> for ClockChoice {
    fn from(c: ClockArg) -> Self {
        match c {
            ClockArg::Virtual => ClockChoice::Virtual,
            ClockArg::Wall => ClockChoice::Wall,
        }
    }
}

/// `--rig`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum RigArg {
    /// The simulated rig: renders the arm's newest state (virtual or wall clock).
    Sim,
    /// The live rig a real arm runs on (wall clock), the simulated camera behind it: frames
    /// with exposure times, paired with the pose at their exposure.
    Live,
}

/// `--world`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum WorldArg {
    /// osil-sim's own world: kinematic, nothing pushes back.
    Sim,
    /// MuJoCo's contact physics with MuJoCo Menagerie's Panda (a build with the `mujoco`
    /// feature).
    Mujoco,
}

impl From<WorldArg> for WorldChoice {
    fn from(w: WorldArg) -> Self {
        match w {
            WorldArg::Sim => WorldChoice::Sim,
            WorldArg::Mujoco => WorldChoice::Mujoco,
        }
    }
}

impl From<RigArg> for RigChoice {
    fn from(r: RigArg) -> Self {
        match r {
            RigArg::Sim => RigChoice::Sim,
            RigArg::Live => RigChoice::Live,
        }
    }
}
