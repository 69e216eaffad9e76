//! Running a plan: the rig (camera and time, [`rig`]), the sequencer that carries out the
//! paper's Algorithm 1 over it ([`sequencer`]), and the simulated trials that measure it
//! ([`trials`], scored by [`score`], reported by [`report`]) with the controller as a child
//! process ([`controller_process`]).

pub mod controller_process;
pub mod report;
pub mod rig;
pub mod score;
pub mod sequencer;
pub mod trials;

pub use rig::{LatencyModel, Rig, SimRig};
pub use sequencer::{run_plan, Failure, LoadedPlan, SequencerConfig, SubtaskOutcome, Update};
pub use trials::{run_trials, ArmChoice, ClockChoice, PlannerChoice, Report, TrialsOptions};
