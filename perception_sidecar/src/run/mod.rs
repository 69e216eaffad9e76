//! Running a plan: the rig the sequencer works on (camera and time, [`rig`]; on a real arm
//! [`live_rig`]), the sequencer
//! that carries out the paper's Algorithm 1 over it subtask by subtask ([`sequencer`]), its
//! ALIGN loop ([`align_loop`]), its settings ([`config`]), what it reports ([`outcome`], [`latency`], a run's [`evidence`]), the
//! operator who approves each motion ([`operator`]), the checks before a run on a real arm
//! ([`preflight`]).

pub mod align_loop;
pub mod config;
pub mod evidence;
pub mod latency;
pub mod live_rig;
pub mod operator;
pub mod outcome;
pub mod preflight;
pub mod rig;
pub mod sequencer;

use osil_shared::file_error::FileError;

use crate::align::AlignError;
use crate::link::LinkClientError;
use rig::RigError;

pub use config::{SequencerConfig, Update};
pub use outcome::{Failure, Iteration, SubtaskOutcome};
pub use rig::Rig;
pub use sequencer::{run_plan, run_plan_into};

/// Why a plan could not be run at all (a subtask that fails is an outcome, not an error): the
/// link, the rig, a keyframe that cannot be prepared, or the audit frames' directory.
#[derive(Debug, thiserror::Error)]
pub enum SequencerError {
    /// The link failed.
    #[error(transparent)]
    Link(#[from] LinkClientError),
    /// The rig failed.
    #[error(transparent)]
    Rig(#[from] RigError),
    /// Subtask `subtask`'s keyframe could not be prepared for alignment.
    #[error("subtask {subtask} ({name}): {source}")]
    Keyframe {
        /// The subtask.
        subtask: usize,
        /// Its name.
        name: String,
        /// Why (boxed: an alignment error is large, and this one is rare).
        source: Box<AlignError>,
    },
    /// A live frame, or the directory for them, could not be kept for audit.
    #[error(transparent)]
    SaveFrame(#[from] FileError),
}
