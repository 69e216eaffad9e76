//! The plan directory's `plan.json` (DESIGN.md "Data on disk"): per subtask its name, the
//! visual-target description, the alignment and execution frame ranges, the keyframe, the
//! convergence threshold, and the replay (times, poses relative to the keyframe's, gripper
//! widths). Plans are meant to be read and edited by hand, so loading checks everything and
//! names the file and the field of the first problem.

use std::path::Path;

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use crate::camera::CameraIntrinsics;
use crate::config::{ConfigError, ControllerConfig, WorkspaceBox};
use crate::demo::DemoSample;
use crate::field::FieldError;
use crate::frame::{Mask, RgbdFrame};
use crate::se3::{isometry_from_rows, isometry_to_rows};

/// Schema version of `plan.json`.
pub const PLAN_VERSION: u32 = 1;

/// `‖ΔT_cam − I‖_F` at which the ALIGN loop stops (≈ 5 mm and 0.3° together): what every
/// planner writes as a subtask's `convergence_threshold`.
pub const CONVERGENCE_THRESHOLD: f64 = 0.03;

/// One replay sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReplaySample {
    /// Demo time (s).
    pub t_s: f64,
    /// The pose relative to the keyframe's: `T_keyframe⁻¹ · T_j`, row-major.
    pub relative: [[f64; 4]; 4],
    /// Gripper opening (m).
    pub gripper_width_m: f64,
}

/// One subtask of a plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanSubtask {
    /// What it does ("pick green_block").
    pub name: String,
    /// What the target looks like, in words (for a person, and for localisers that read it).
    pub target_description: String,
    /// Demo frames of the alignment phase, `[first, last]`.
    pub align_frames: [u64; 2],
    /// Demo frames of the execution phase, `[first, last]`.
    pub execute_frames: [u64; 2],
    /// The keyframe (in the alignment phase): the view the ALIGN loop brings the camera back to.
    pub keyframe: u64,
    /// `‖ΔT_cam − I‖_F` below which the alignment has converged.
    pub convergence_threshold: f64,
    /// `O_T_EE` at the keyframe in the demo, row-major: where the demonstrator saw the target
    /// from (the sequencer looks from near there when it cannot find the target).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keyframe_pose: Option<[[f64; 4]; 4]>,
    /// The motion replayed from the aligned pose: from the keyframe to the subtask's end.
    pub replay: Vec<ReplaySample>,
}

/// `plan.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    /// Must be [`PLAN_VERSION`].
    pub version: u32,
    /// The task, as its demo names it.
    pub task: String,
    /// The demo directory it was made from.
    pub demo: String,
    /// Which planner made it ("ground-truth", "offline", "gemini").
    pub planner: String,
    /// The subtasks, in order.
    pub subtasks: Vec<PlanSubtask>,
}

impl Plan {
    /// Reads and checks `path`.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = crate::config::read_text(path, crate::bounded::MAX_PLAN_BYTES)?;
        let mut de = serde_json::Deserializer::from_str(&text);
        let plan: Plan = serde_path_to_error::deserialize(&mut de)
            .map_err(|e| ConfigError::field(path, e.path().to_string(), e.inner().to_string()))?;
        plan.check()
            .map_err(|e| ConfigError::field(path, e.field, e.problem))?;
        Ok(plan)
    }

    /// Writes the plan to `path` as pretty JSON.
    pub fn save(&self, path: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        std::fs::write(path, text)
    }

    /// The first inconsistency, naming its field.
    pub fn check(&self) -> Result<(), FieldError> {
        if self.version != PLAN_VERSION {
            let problem = format!(
                "unknown version {}; this build reads {PLAN_VERSION}",
                self.version
            );
            return Err(FieldError::new("version", problem));
        }
        if self.subtasks.is_empty() {
            return Err(FieldError::new(
                "subtasks",
                "a plan needs at least one subtask",
            ));
        }
        let mut previous_end: Option<u64> = None;
        for (i, s) in self.subtasks.iter().enumerate() {
            s.check(previous_end)
                .map_err(|e| e.within(&format!("subtasks[{i}]")))?;
            previous_end = Some(s.execute_frames[1]);
        }
        Ok(())
    }
}

impl Plan {
    /// Whether the plan can run on the rig `config` describes: every replay waypoint inside
    /// its workspace ([`Plan::check_workspace`]), every gripper width one its hand opens to
    /// ([`Plan::check_gripper`]). The controller refuses either at run time, on every trial;
    /// this says so at planning.
    pub fn check_rig(&self, config: &ControllerConfig) -> Result<(), FieldError> {
        self.check_workspace(&config.workspace)?;
        self.check_gripper(config.arm.sim.gripper_max_width_m)
    }

    /// The first replay waypoint whose gripper width is beyond the hand's `max_width_m`: the
    /// demonstration was recorded with another hand (or its widths were edited), and the
    /// controller refuses the replay. Named by subtask and waypoint, with what would fix it.
    pub fn check_gripper(&self, max_width_m: f64) -> Result<(), FieldError> {
        for (k, s) in self.subtasks.iter().enumerate() {
            if let Some(j) = s
                .replay
                .iter()
                .position(|r| r.gripper_width_m > max_width_m)
            {
                let width = s.replay[j].gripper_width_m;
                return Err(FieldError::new(
                    format!("subtasks[{k}].replay[{j}].gripper_width_m"),
                    format!(
                        "({}) is {width} m, beyond the hand's opening of {max_width_m} m ([arm.sim] gripper_max_width_m): the grasp was recorded with a wider hand, so this subtask cannot run. Record it again with this hand",
                        s.name
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The first replay waypoint that puts the TCP outside `workspace` when the replay runs
    /// from the demo's keyframe pose — the demonstrator went where the controller never lets
    /// the arm go, so the subtask cannot work — named by subtask and waypoint, with the bound
    /// it crosses, by how much, and what would fix it. Subtasks without a keyframe pose are
    /// not checked.
    pub fn check_workspace(&self, workspace: &WorkspaceBox) -> Result<(), FieldError> {
        for (k, s) in self.subtasks.iter().enumerate() {
            let Some(key) = s
                .keyframe_pose
                .and_then(|rows| isometry_from_rows(&rows).ok())
            else {
                continue;
            };
            for (j, sample) in s.replay.iter().enumerate() {
                let Ok(relative) = isometry_from_rows(&sample.relative) else {
                    continue;
                };
                let p = (key * relative).translation.vector;
                if let Some(why) = outside(workspace, &[p.x, p.y, p.z]) {
                    return Err(FieldError::new(
                        format!("subtasks[{k}].replay[{j}]"),
                        format!(
                            "({}) puts the TCP at [{:.4}, {:.4}, {:.4}] m, {why}: the demonstration left the workspace the controller keeps the arm in, so this subtask cannot run. Record it again inside the workspace, or move that bound if it is safe on this rig",
                            s.name, p.x, p.y, p.z
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// How `p` lies outside `workspace` (which bound, by how much), if it does.
fn outside(workspace: &WorkspaceBox, p: &[f64; 3]) -> Option<String> {
    (0..3).find_map(|i| {
        let (lo, hi) = (workspace.min[i], workspace.max[i]);
        if p[i] < lo {
            Some(format!(
                "{:.1} mm below [workspace] min[{i}] = {lo} m",
                (lo - p[i]) * 1e3
            ))
        } else if p[i] > hi {
            Some(format!(
                "{:.1} mm beyond [workspace] max[{i}] = {hi} m",
                (p[i] - hi) * 1e3
            ))
        } else {
            None
        }
    })
}

/// The replay of `samples` (from the keyframe to the subtask's end) relative to the
/// keyframe's pose `key_pose`: `T_keyframe⁻¹ · T_j` per sample.
pub fn replay(samples: &[DemoSample], key_pose: &Isometry3<f64>) -> Vec<ReplaySample> {
    let inverse = key_pose.inverse();
    samples
        .iter()
        .map(|s| ReplaySample {
            t_s: s.t_s,
            relative: isometry_to_rows(&(inverse * s.pose)),
            gripper_width_m: s.gripper_width_m,
        })
        .collect()
}

/// One subtask's keyframe and its target's mask in it (the source mask).
#[derive(Debug, Clone)]
pub struct Keyframe {
    /// The demo frame.
    pub frame: RgbdFrame,
    /// The target's pixels in it.
    pub mask: Mask,
}

/// What a planner decided, before it is written as a plan directory: `plan.json`, the camera,
/// each subtask's keyframe (in subtask order), and the planner's evidence for audit.
#[derive(Debug, Clone)]
pub struct PlanDraft {
    /// The plan.
    pub plan: Plan,
    /// The demo's camera.
    pub camera: CameraIntrinsics,
    /// The demo's hand-eye calibration `T_ee_cam`: the keyframes' camera poses hang off the
    /// hand through it, so the plan runs only with the camera mounted the same way.
    pub hand_eye: Isometry3<f64>,
    /// Per subtask, its keyframe and source mask.
    pub keyframes: Vec<Keyframe>,
    /// Why the planner decided as it did (its rules and measurements, or the VLM's answers).
    pub evidence: serde_json::Value,
}

impl PlanSubtask {
    /// Its phases ordered and after `previous_end` (the previous subtask's last frame), the
    /// keyframe in its alignment phase, its threshold and poses usable, its replay timed.
    fn check(&self, previous_end: Option<u64>) -> Result<(), FieldError> {
        let [a0, a1] = self.align_frames;
        let [e0, e1] = self.execute_frames;
        if a0 > a1 {
            return Err(FieldError::new(
                "align_frames",
                format!("{a0} comes after {a1}"),
            ));
        }
        if e0 > e1 || e0 <= a1 {
            let problem =
                format!("[{e0}, {e1}] must be ordered and follow align_frames [{a0}, {a1}]");
            return Err(FieldError::new("execute_frames", problem));
        }
        if let Some(end) = previous_end.filter(|&end| a0 <= end) {
            let problem =
                format!("starts at {a0}, inside the previous subtask (which ends at {end})");
            return Err(FieldError::new("align_frames", problem));
        }
        if !(a0..=a1).contains(&self.keyframe) {
            let problem = format!("{} lies outside align_frames [{a0}, {a1}]", self.keyframe);
            return Err(FieldError::new("keyframe", problem));
        }
        if !(self.convergence_threshold.is_finite() && self.convergence_threshold > 0.0) {
            return Err(FieldError::new("convergence_threshold", "must be positive"));
        }
        if let Some(rows) = &self.keyframe_pose {
            isometry_from_rows(rows)
                .map_err(|e| FieldError::new("keyframe_pose", e.to_string()))?;
        }
        if self.replay.len() < 2 {
            return Err(FieldError::new("replay", "needs at least two samples"));
        }
        for (j, r) in self.replay.iter().enumerate() {
            let after = (j > 0).then(|| self.replay[j - 1].t_s);
            r.check(after)
                .map_err(|e| e.within(&format!("replay[{j}]")))?;
        }
        Ok(())
    }
}

impl ReplaySample {
    /// Later than the previous sample's time `after`, a width ≥ 0 and a rigid pose.
    fn check(&self, after: Option<f64>) -> Result<(), FieldError> {
        if after.is_some_and(|t| self.t_s.partial_cmp(&t) != Some(std::cmp::Ordering::Greater)) {
            return Err(FieldError::new("t_s", "times must increase"));
        }
        if !(self.gripper_width_m.is_finite() && self.gripper_width_m >= 0.0) {
            return Err(FieldError::new("gripper_width_m", "must be a width ≥ 0"));
        }
        isometry_from_rows(&self.relative)
            .map(|_| ())
            .map_err(|e| FieldError::new("relative", e.to_string()))
    }

    /// The relative pose (checked rigid when the plan was loaded).
    pub fn pose(&self) -> Isometry3<f64> {
        isometry_from_rows(&self.relative).unwrap_or_else(|_| Isometry3::identity())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan() -> Plan {
        let sample = |t: f64, x: f64| ReplaySample {
            t_s: t,
            relative: isometry_to_rows(&Isometry3::translation(x, 0.0, 0.0)),
            gripper_width_m: 0.08,
        };
        Plan {
            version: PLAN_VERSION,
            task: "press_button".into(),
            demo: "demo".into(),
            planner: "ground-truth".into(),
            subtasks: vec![PlanSubtask {
                name: "press button".into(),
                target_description: "the button".into(),
                align_frames: [0, 35],
                execute_frames: [36, 98],
                keyframe: 30,
                convergence_threshold: 0.01,
                keyframe_pose: None,
                replay: vec![sample(1.0, 0.0), sample(1.1, 0.01)],
            }],
        }
    }

    fn refused(p: &Plan) -> String {
        let dir = std::env::temp_dir().join(format!("osil-plan-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("plan.json");
        p.save(&path).unwrap();
        Plan::load(&path).unwrap_err().to_string()
    }

    #[test]
    fn a_plan_round_trips_and_hand_edits_are_checked() {
        let dir = std::env::temp_dir().join(format!("osil-plan-ok-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        plan().save(&dir.join("plan.json")).unwrap();
        assert_eq!(Plan::load(&dir.join("plan.json")).unwrap(), plan());

        let mut p = plan();
        p.subtasks[0].keyframe = 50;
        let e = refused(&p);
        assert!(
            e.contains("plan.json") && e.contains("subtasks[0].keyframe"),
            "{e}"
        );
        let mut p = plan();
        p.subtasks[0].execute_frames = [20, 98];
        assert!(refused(&p).contains("subtasks[0].execute_frames"));
        let mut p = plan();
        p.subtasks[0].replay[1].t_s = 0.5;
        assert!(refused(&p).contains("subtasks[0].replay[1].t_s"));
        let mut p = plan();
        p.subtasks[0].replay[0].relative[0][0] = 2.0;
        assert!(refused(&p).contains("subtasks[0].replay[0].relative"));
        let mut p = plan();
        p.subtasks.push(p.subtasks[0].clone());
        assert!(refused(&p).contains("subtasks[1].align_frames"));
    }

    #[test]
    fn a_replay_that_leaves_the_workspace_is_named_with_the_bound_and_the_margin() {
        let workspace = WorkspaceBox {
            min: [0.15, -0.6, 0.005],
            max: [0.85, 0.6, 0.9],
        };
        let mut p = plan();
        // Keyframe 4 mm above the floor, the replay going 1 cm along x then 0.9 mm down.
        p.subtasks[0].keyframe_pose =
            Some(isometry_to_rows(&Isometry3::translation(0.4, 0.0, 0.0059)));
        assert!(p.check_workspace(&workspace).is_ok());
        p.subtasks[0].replay[1].relative =
            isometry_to_rows(&Isometry3::translation(0.01, 0.0, -0.0011));
        let e = p.check_workspace(&workspace).unwrap_err();
        assert_eq!(e.field, "subtasks[0].replay[1]");
        assert!(
            e.problem
                .contains("0.2 mm below [workspace] min[2] = 0.005 m")
                && e.problem.contains("press button"),
            "{e}"
        );
        // Without the keyframe pose nothing is known to check.
        p.subtasks[0].keyframe_pose = None;
        assert!(p.check_workspace(&workspace).is_ok());
    }

    #[test]
    fn a_grasp_wider_than_the_hand_opens_is_named_with_the_width_and_the_limit() {
        let mut p = plan();
        let widest = p.subtasks[0]
            .replay
            .iter()
            .map(|r| r.gripper_width_m)
            .fold(0.0, f64::max);
        assert!(p.check_gripper(widest).is_ok());
        p.subtasks[0].replay[1].gripper_width_m = 0.1;
        let e = p.check_gripper(0.08).unwrap_err();
        assert_eq!(e.field, "subtasks[0].replay[1].gripper_width_m");
        assert!(
            e.problem
                .contains("0.1 m, beyond the hand's opening of 0.08 m"),
            "{e}"
        );
    }
}
