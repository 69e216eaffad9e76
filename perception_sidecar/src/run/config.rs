//! How the sequencer runs: the update rule, the iteration and search limits, the step limits,
//! the alignment pipeline's settings.

use std::path::PathBuf;

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use crate::align::pipeline::AlignConfig;

/// How a correction moves the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Update {
    /// Stream corrections while the arm moves; each is relative to the pose at its image's
    /// exposure, so latency does not bias it (the controller's tracking gain applies).
    Incremental,
    /// The paper's update: move by the full ΔT, wait until the arm rests, look again.
    FullStep,
}

/// Settings of the sequencer.
#[derive(Debug, Clone, PartialEq)]
pub struct SequencerConfig {
    /// ΔT estimates per subtask before it fails with "no convergence".
    pub max_iterations: usize,
    /// Frames in a row in which the target cannot be found before the arm looks from the next
    /// search pose, and after the last one, before "target lost".
    pub lost_frames: usize,
    /// The first place the arm looks from for a target it cannot see is the demo's keyframe
    /// pose, raised by this much (m): where the demonstrator saw it from, with a wider view;
    /// where the held object fills part of the view, the next is a step of this much from
    /// there toward that side, so that what it hides comes into view.
    pub search_lift_m: f64,
    /// Then an overview pose (`O_T_EE`) with the whole workspace in view, if there is one.
    pub overview_pose: Option<Isometry3<f64>>,
    /// How corrections move the arm.
    pub update: Update,
    /// The alignment pipeline's settings.
    pub align: AlignConfig,
    /// Longest correction step sent (m): a larger ΔT is followed part of the way, then looked
    /// at again (the controller refuses steps beyond its own `tracking.max_step_m`).
    pub max_step_m: f64,
    /// Largest correction rotation sent (degrees).
    pub max_step_deg: f64,
    /// Keep every live frame here as `<subtask>_<n>.color.png|.depth.png` (for audit).
    pub save_frames: Option<PathBuf>,
    /// Execute each aligned subtask (false: `--align-only`, align every subtask from where
    /// the arm is and never replay).
    pub execute: bool,
}

impl Default for SequencerConfig {
    fn default() -> Self {
        Self {
            max_iterations: 12,
            lost_frames: 3,
            search_lift_m: 0.08,
            overview_pose: None,
            update: Update::Incremental,
            align: AlignConfig::default(),
            max_step_m: 0.14,
            max_step_deg: 40.0,
            save_frames: None,
            execute: true,
        }
    }
}
