//! What running a subtask gives: every ΔT estimate ([`Iteration`]), how the subtask went
//! ([`SubtaskOutcome`]), and why it failed, by name ([`Failure`]).

use osil_shared::ipc::Reason;
use serde::Serialize;

use super::rig::CommandFailure;
use crate::align::pipeline::StageTimings;

/// Why a subtask failed.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "reason", content = "detail", rename_all = "kebab-case")]
pub enum Failure {
    /// The target could not be found in the live view.
    TargetLost(String),
    /// `‖ΔT − I‖_F` stayed above the threshold for all iterations.
    NoConvergence(f64),
    /// The arm stopped with a reflex.
    Reflex(String),
    /// The gripper closed to less than the object could be: nothing was grasped.
    GraspFailed(String),
    /// The controller refused or failed a command, or did not finish it in time.
    Controller(String),
    /// The operator did not approve this motion (`--confirm`): the arm holds where it is.
    Declined(String),
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Failure::TargetLost(d) => write!(f, "target lost: {d}"),
            Failure::NoConvergence(e) => write!(f, "no convergence: ‖ΔT − I‖_F still {e:.4}"),
            Failure::Reflex(d) => write!(f, "reflex: {d}"),
            Failure::GraspFailed(d) => write!(f, "grasp failed: {d}"),
            Failure::Controller(d) => write!(f, "controller: {d}"),
            Failure::Declined(d) => write!(f, "declined by the operator: {d}"),
        }
    }
}

impl Failure {
    /// The failure's kind, as reports count it (`target-lost`, `no-convergence`, …).
    pub fn name(&self) -> &'static str {
        match self {
            Failure::TargetLost(_) => "target-lost",
            Failure::NoConvergence(_) => "no-convergence",
            Failure::Reflex(_) => "reflex",
            Failure::GraspFailed(_) => "grasp-failed",
            Failure::Controller(_) => "controller",
            Failure::Declined(_) => "declined",
        }
    }
}

/// One ΔT estimate of an ALIGN loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Iteration {
    /// `‖ΔT_cam − I‖_F`.
    pub frobenius: f64,
    /// The registration's inlier share of the live keypoints.
    pub fitness: f64,
    /// Wall time rendering or grabbing the frame took (ms).
    pub capture_ms: f64,
    /// Wall time per perception stage (ms).
    pub stages: StageTimings,
    /// Exposure → the estimate made from it, on the rig's clock (ms).
    pub exposure_to_estimate_ms: f64,
    /// Exposure → the first cycle commanding toward the correction, on the rig's clock (ms);
    /// None if the controller refused it or it was not seen applied.
    pub photon_to_motion_ms: Option<f64>,
    /// Why the controller refused the correction, if it did.
    pub refused: Option<&'static str>,
    /// Whether the target was cut off by the image border (the step only centred it).
    pub cut_off: bool,
}

/// How one subtask went.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SubtaskOutcome {
    /// The plan's name for it.
    pub name: String,
    /// ΔT estimates made.
    pub iterations: Vec<Iteration>,
    /// Whether the ALIGN loop converged.
    pub converged: bool,
    /// Rig time spent aligning (s).
    pub align_s: f64,
    /// Rig time spent executing (s).
    pub execute_s: f64,
    /// Why it failed, if it did.
    pub failure: Option<Failure>,
}

/// The failure a controller's answer `failure` to the command doing `what` means.
pub fn controller_failure(what: &str, failure: CommandFailure) -> Failure {
    match failure {
        CommandFailure::Fault(Reason::Reflex, detail) => Failure::Reflex(detail),
        CommandFailure::Fault(reason, detail) => {
            Failure::Controller(format!("{what}: {}: {detail}", reason.name()))
        }
        CommandFailure::Timeout => Failure::Controller(format!("{what}: not finished in time")),
    }
}
