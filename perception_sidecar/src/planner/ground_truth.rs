//! The plan the simulated teacher's ground truth implies: its subtask boundaries, the latest
//! keyframe candidate of each alignment phase that still shows most of the target, the
//! target's true mask there, and the replay from that keyframe to the subtask's end.

use std::path::Path;

use anyhow::Context;
use osil_shared::camera::CameraIntrinsics;
use osil_shared::demo::read_trajectory;
use osil_shared::plan::{Plan, PlanSubtask, PLAN_VERSION};
use osil_shared::se3::isometry_to_rows;
use serde_json::json;

use super::plan_dir::{replay, write_plan_dir, Keyframe, CONVERGENCE_THRESHOLD};
use crate::align::frame::{load_mask, Mask, RgbdFrame};
use crate::sim::teacher::{GroundTruth, TRUTH_MASKS_DIR};

/// A keyframe shows at least this share of the most target pixels any candidate shows.
const VISIBLE_SHARE: f64 = 0.7;

/// Builds the plan of `demo` (a teacher's recording) from its `ground_truth.json` into `out`.
pub fn plan_from_ground_truth(demo: &Path, out: &Path) -> anyhow::Result<Plan> {
    let truth_path = demo.join("ground_truth.json");
    let truth: GroundTruth =
        serde_json::from_str(&std::fs::read_to_string(&truth_path).with_context(|| {
            format!(
                "{}: cannot read (is this a teacher's demo?)",
                truth_path.display()
            )
        })?)
        .with_context(|| format!("{}", truth_path.display()))?;
    let camera = CameraIntrinsics::load(&demo.join("camera.json"))?;
    let csv = demo.join("trajectory.csv");
    let samples = read_trajectory(&csv)?.samples;
    let mut subtasks = Vec::new();
    let mut frames = Vec::new();
    let mut masks = Vec::new();
    for (k, s) in truth.subtasks.iter().enumerate() {
        let mask_of = |frame: u64| {
            load_mask(
                &demo.join(TRUTH_MASKS_DIR).join(format!("{frame}.mask.png")),
                camera.width,
                camera.height,
            )
        };
        // The latest candidate (nearest the interaction) that still shows most of the target:
        // a held object hides part of a placing target as the hand comes close.
        let masks_of: Vec<(u64, Mask)> = s
            .keyframe_candidates
            .iter()
            .map(|&frame| Ok((frame, mask_of(frame)?)))
            .collect::<anyhow::Result<_>>()?;
        let most = masks_of.iter().map(|(_, m)| m.count()).max().unwrap_or(0);
        let best = masks_of
            .into_iter()
            .rfind(|(_, m)| m.count() as f64 >= VISIBLE_SHARE * most as f64);
        let (keyframe, mask) = best.with_context(|| {
            format!(
                "{}: subtask {k} ({}) has no keyframe candidate",
                truth_path.display(),
                s.name
            )
        })?;
        let at = |i: u64| {
            samples.get(i as usize).with_context(|| {
                format!(
                    "{}: frame {i} (subtask {k}) is not in the trajectory",
                    csv.display()
                )
            })
        };
        let key_pose = at(keyframe)?.pose;
        at(s.end_frame)?;
        let replay = replay(
            &samples[keyframe as usize..=s.end_frame as usize],
            &key_pose,
        );
        subtasks.push(PlanSubtask {
            name: s.name.clone(),
            target_description: format!("the {}", s.target.replace('_', " ")),
            align_frames: [s.start_frame, s.execute_frame.saturating_sub(1)],
            execute_frames: [s.execute_frame, s.end_frame],
            keyframe,
            convergence_threshold: CONVERGENCE_THRESHOLD,
            keyframe_pose: Some(isometry_to_rows(&key_pose)),
            replay,
        });
        frames.push(RgbdFrame::load(
            &demo.join("frames").join(keyframe.to_string()),
        )?);
        masks.push(mask);
    }
    let plan = Plan {
        version: PLAN_VERSION,
        task: truth.task.clone(),
        demo: demo.display().to_string(),
        planner: "ground-truth".into(),
        subtasks,
    };
    let keyframes: Vec<Keyframe> = frames.into_iter().zip(masks).collect();
    let evidence = json!({
        "planner": "ground-truth",
        "source": truth_path.display().to_string(),
        "rule": "subtask boundaries and targets from the teacher; keyframe = the latest candidate (late in the alignment phase, target clear of the image border) showing at least 70 % of the most target pixels any candidate shows; source mask = the renderer's label of the target",
        "ground_truth": truth,
    });
    write_plan_dir(out, &plan, &camera, &keyframes, &evidence)?;
    Ok(plan)
}
