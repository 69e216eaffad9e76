//! The plan the simulated teacher's ground truth implies: its subtask boundaries, the latest
//! keyframe candidate of each alignment phase that still shows most of the target, the
//! target's true mask there, and the replay from that keyframe to the subtask's end. It is
//! the reference the annotation-free planners are judged against.

use std::path::{Path, PathBuf};

use osil_shared::camera::CameraIntrinsics;
use osil_shared::demo::{read_trajectory, DemoSample, HandEyeFile, TrajectoryError};
use osil_shared::file_error::FileError;
use osil_shared::frame::{load_mask, Mask, RgbdFrame};
use osil_shared::plan::{
    replay, Keyframe, Plan, PlanDraft, PlanSubtask, CONVERGENCE_THRESHOLD, PLAN_VERSION,
};
use osil_shared::se3::isometry_to_rows;
use serde_json::json;

use crate::teacher::{GroundTruth, SubtaskTruth, TRUTH_MASKS_DIR};

/// A keyframe shows at least this share of the most target pixels any candidate shows.
const VISIBLE_SHARE: f64 = 0.7;

/// Why a demo's ground truth gives no plan; every variant names its file.
#[derive(Debug, thiserror::Error)]
pub enum GroundTruthError {
    /// `ground_truth.json` is missing or unreadable (not a teacher's demo?).
    #[error("{}: {problem} (is this a teacher's demo?)", file.display())]
    Truth {
        /// `ground_truth.json`.
        file: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// A file of the demo: `camera.json`, `hand_eye.json`, a keyframe or a truth mask.
    #[error(transparent)]
    File(#[from] FileError),
    /// `trajectory.csv`, or a frame the truth names that it lacks.
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
}

/// Reads `demo/ground_truth.json`.
pub fn read_truth(demo: &Path) -> Result<GroundTruth, GroundTruthError> {
    let file = demo.join("ground_truth.json");
    let problem = |problem: String| GroundTruthError::Truth {
        file: file.clone(),
        problem,
    };
    let text = std::fs::read_to_string(&file).map_err(|e| problem(format!("cannot read: {e}")))?;
    serde_json::from_str(&text).map_err(|e| problem(e.to_string()))
}

/// The plan of `demo` (a teacher's recording) from its `ground_truth.json`.
pub fn plan_from_ground_truth(demo: &Path) -> Result<PlanDraft, GroundTruthError> {
    let truth = read_truth(demo)?;
    let camera = CameraIntrinsics::load(&demo.join("camera.json"))?;
    let hand_eye = HandEyeFile::load(&demo.join("hand_eye.json"))?;
    let csv = demo.join("trajectory.csv");
    let samples = read_trajectory(&csv)?.samples;
    let mut subtasks = Vec::new();
    let mut keyframes = Vec::new();
    for (k, s) in truth.subtasks.iter().enumerate() {
        let (keyframe, mask) = keyframe_of(demo, &camera, k, s)?;
        subtasks.push(subtask(&samples, &csv, k, s, keyframe)?);
        let frame = RgbdFrame::load(&demo.join("frames").join(keyframe.to_string()))?;
        keyframes.push(Keyframe { frame, mask });
    }
    let plan = Plan {
        version: PLAN_VERSION,
        task: truth.task.clone(),
        demo: demo.display().to_string(),
        planner: "ground-truth".into(),
        subtasks,
    };
    let evidence = json!({
        "planner": "ground-truth",
        "source": demo.join("ground_truth.json").display().to_string(),
        "rule": "subtask boundaries and targets from the teacher; keyframe = the latest candidate (late in the alignment phase, target clear of the image border) showing at least 70 % of the most target pixels any candidate shows; source mask = the renderer's label of the target",
        "ground_truth": truth,
    });
    Ok(PlanDraft {
        plan,
        camera,
        hand_eye,
        keyframes,
        evidence,
    })
}

/// Subtask `k`'s keyframe: the latest candidate (nearest the interaction) that still shows
/// most of the target — a held object hides part of a placing target as the hand comes
/// close — and the target's true mask there.
fn keyframe_of(
    demo: &Path,
    camera: &CameraIntrinsics,
    k: usize,
    s: &SubtaskTruth,
) -> Result<(u64, Mask), GroundTruthError> {
    let masks: Vec<(u64, Mask)> = s
        .keyframe_candidates
        .iter()
        .map(|&frame| {
            let path = demo.join(TRUTH_MASKS_DIR).join(format!("{frame}.mask.png"));
            Ok((frame, load_mask(&path, camera.width, camera.height)?))
        })
        .collect::<Result<_, FileError>>()?;
    let most = masks.iter().map(|(_, m)| m.count()).max().unwrap_or(0);
    masks
        .into_iter()
        .rfind(|(_, m)| m.count() as f64 >= VISIBLE_SHARE * most as f64)
        .ok_or_else(|| GroundTruthError::Truth {
            file: demo.join("ground_truth.json"),
            problem: format!("subtask {k} ({}) has no keyframe candidate", s.name),
        })
}

/// The plan's subtask `k`: the truth's phases, the keyframe, and the replay from it.
fn subtask(
    samples: &[DemoSample],
    csv: &Path,
    k: usize,
    s: &SubtaskTruth,
    keyframe: u64,
) -> Result<PlanSubtask, GroundTruthError> {
    let missing = |frame: u64| TrajectoryError::Row {
        file: csv.to_path_buf(),
        line: frame as usize + 2,
        column: "index".into(),
        message: format!("frame {frame} (subtask {k}) is not in the trajectory"),
    };
    let key_pose = samples
        .get(keyframe as usize)
        .ok_or_else(|| missing(keyframe))?
        .pose;
    samples
        .get(s.end_frame as usize)
        .ok_or_else(|| missing(s.end_frame))?;
    Ok(PlanSubtask {
        name: s.name.clone(),
        target_description: format!("the {}", s.target.replace('_', " ")),
        align_frames: [s.start_frame, s.execute_frame.saturating_sub(1)],
        execute_frames: [s.execute_frame, s.end_frame],
        keyframe,
        convergence_threshold: CONVERGENCE_THRESHOLD,
        keyframe_pose: Some(isometry_to_rows(&key_pose)),
        replay: replay(
            &samples[keyframe as usize..=s.end_frame as usize],
            &key_pose,
        ),
    })
}
