//! The plan directory, the offline step's output and the run's input (ARCHITECTURE.md
//! "Data on disk"): `plan.json` (its schema is [`osil_shared::plan`]), `camera.json`,
//! `hand_eye.json` (the demo's, as it was recorded with),
//! `keyframes/<k>.color.png|.depth.png|.mask.png`, `keypoints/<k>.ply` (the source keypoints
//! in the keyframe camera frame), the planner's `evidence.json` and the contact sheet.
//!
//! One module for the format: [`write()`] a planner's draft, [`LoadedPlan::load`] it to run,
//! [`check`] it after a hand edit.

pub mod contact_sheet;

use std::io::Write;
use std::path::{Path, PathBuf};

use nalgebra::Isometry3;
use osil_shared::camera::CameraIntrinsics;
use osil_shared::config::ConfigError;
use osil_shared::demo::{read_trajectory, write_json, HandEyeFile};
use osil_shared::file_error::FileError;
use osil_shared::frame::{load_mask, RgbdFrame};
use osil_shared::plan::{Keyframe, Plan, PlanDraft};

use crate::align::pipeline::{check_keyframe, AlignConfig, KeypointParams};
use crate::align::AlignError;
use crate::cloud::{sample_points, valid_pixels, Cloud};
use contact_sheet::write_contact_sheet;

/// The demo's hand-eye calibration, in the plan directory.
pub const HAND_EYE: &str = "hand_eye.json";

/// The plan at a glance, in the plan directory.
pub const CONTACT_SHEET: &str = "contact_sheet.png";

/// A plan directory that cannot be written or read; every variant names its file.
#[derive(Debug, thiserror::Error)]
pub enum PlanDirError {
    /// The planner's draft does not check out (a bug in the planner).
    #[error("the planner made a bad plan: {0}")]
    BadDraft(String),
    /// A subtask's keyframe is one alignment cannot work on (too few of its target's pixels
    /// with depth, or the target cut off by the image border): the plan is not written.
    #[error("plan refused: subtask {subtask} ({name}): {source}")]
    Keyframe {
        /// The subtask.
        subtask: usize,
        /// Its name.
        name: String,
        /// What the aligner found.
        source: Box<AlignError>,
    },
    /// `plan.json`.
    #[error(transparent)]
    Plan(#[from] ConfigError),
    /// A file of the directory that could not be read or written: `camera.json`, a keyframe,
    /// a mask, the keypoints, the evidence, the contact sheet.
    #[error(transparent)]
    File(#[from] FileError),
}

/// Writes `cloud` as an ASCII PLY with colours.
pub fn write_ply(path: &Path, cloud: &Cloud) -> Result<(), FileError> {
    let failed = |e: std::io::Error| FileError::new(path, e);
    let mut out = std::io::BufWriter::new(std::fs::File::create(path).map_err(failed)?);
    writeln!(
        out,
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header",
        cloud.len()
    )
    .map_err(failed)?;
    for (p, c) in cloud.points.iter().zip(&cloud.colors) {
        writeln!(out, "{} {} {} {} {} {}", p.x, p.y, p.z, c[0], c[1], c[2]).map_err(failed)?;
    }
    out.flush().map_err(failed)
}

/// Writes `draft` as the plan directory `out`: the plan, the camera, each subtask's keyframe
/// (in subtask order) with its images, mask and sampled keypoints, `evidence.json` and the
/// contact sheet.
pub fn write(out: &Path, draft: &PlanDraft) -> Result<(), PlanDirError> {
    draft
        .plan
        .check()
        .map_err(|e| PlanDirError::BadDraft(e.to_string()))?;
    for (k, keyframe) in draft.keyframes.iter().enumerate() {
        let stem = out.join("keyframes").join(k.to_string());
        check_keyframe(
            &keyframe.frame,
            &draft.camera,
            &keyframe.mask,
            &AlignConfig::default(),
            &stem,
        )
        .map_err(|source| PlanDirError::Keyframe {
            subtask: k,
            name: draft.plan.subtasks[k].name.clone(),
            source: Box::new(source),
        })?;
    }
    for dir in ["keyframes", "keypoints"] {
        std::fs::create_dir_all(out.join(dir)).map_err(|e| FileError::new(&out.join(dir), e))?;
    }
    let params = KeypointParams::default();
    for (k, Keyframe { frame, mask }) in draft.keyframes.iter().enumerate() {
        let stem = out.join("keyframes").join(k.to_string());
        frame.save(&stem)?;
        mask.save(&stem.with_extension("mask.png"))?;
        let pixels = valid_pixels(frame, &draft.camera, &params.depth, Some(mask));
        let cloud = sample_points(frame, &draft.camera, &pixels, params.points, params.seed);
        write_ply(&out.join("keypoints").join(format!("{k}.ply")), &cloud)?;
    }
    let evidence = out.join("evidence.json");
    write_json(&evidence, &draft.evidence)?;
    let plan = out.join("plan.json");
    draft
        .plan
        .save(&plan)
        .map_err(|e| FileError::new(&plan, e))?;
    write_json(&out.join("camera.json"), &draft.camera)?;
    write_json(&out.join(HAND_EYE), &HandEyeFile::new(&draft.hand_eye))?;
    write_contact_sheet(&out.join(CONTACT_SHEET), &draft.plan, &draft.keyframes)?;
    Ok(())
}

/// A plan directory, loaded and checked.
pub struct LoadedPlan {
    /// `plan.json`.
    pub plan: Plan,
    /// `camera.json`.
    pub camera: CameraIntrinsics,
    /// `hand_eye.json`: the calibration the demo was recorded with (None in a plan directory
    /// made before plans kept it).
    pub hand_eye: Option<Isometry3<f64>>,
    /// Per subtask: the keyframe image and the target's mask in it.
    pub keyframes: Vec<Keyframe>,
    /// Where it was loaded from.
    pub dir: PathBuf,
}

impl LoadedPlan {
    /// Loads `dir` (`plan.json`, `camera.json`, `keyframes/<k>.*`).
    pub fn load(dir: &Path) -> Result<Self, PlanDirError> {
        let plan = Plan::load(&dir.join("plan.json"))?;
        let camera = CameraIntrinsics::load(&dir.join("camera.json"))?;
        let hand_eye_path = dir.join(HAND_EYE);
        let hand_eye = hand_eye_path
            .exists()
            .then(|| HandEyeFile::load(&hand_eye_path))
            .transpose()?;
        let keyframes = (0..plan.subtasks.len())
            .map(|k| {
                let stem = dir.join("keyframes").join(k.to_string());
                let frame = RgbdFrame::load(&stem)?;
                let mask_path = stem.with_extension("mask.png");
                let mask = load_mask(&mask_path, camera.width, camera.height)?;
                Ok(Keyframe { frame, mask })
            })
            .collect::<Result<Vec<_>, FileError>>()?;
        Ok(Self {
            plan,
            camera,
            hand_eye,
            keyframes,
            dir: dir.to_path_buf(),
        })
    }

    /// Subtask `k`'s keyframe stem, to name it in errors.
    pub fn keyframe_path(&self, k: usize) -> PathBuf {
        self.dir.join("keyframes").join(k.to_string())
    }
}

/// What is inconsistent in the plan directory `dir` (empty when nothing is): `plan.json`'s
/// own checks, the files each subtask needs, each keyframe one alignment can work on, and —
/// where a hand edit moved a keyframe — the keyframe files and the replay against the demo
/// the plan was made from.
pub fn check(dir: &Path) -> Vec<String> {
    let plan = match Plan::load(&dir.join("plan.json")) {
        Ok(plan) => plan,
        Err(e) => return vec![e.to_string()],
    };
    let camera = match CameraIntrinsics::load(&dir.join("camera.json")) {
        Ok(c) => c,
        Err(e) => return vec![e.to_string()],
    };
    let mut problems = Vec::new();
    let demo = find_demo(dir, &plan.demo);
    let trajectory = match &demo {
        Some(demo) => read_trajectory(&demo.join("trajectory.csv"))
            .map_err(|e| problems.push(format!("plan.json: demo: {e}")))
            .ok(),
        None => {
            problems.push(format!(
                "plan.json: demo {:?} not found (as given, nor beside or above {}): the keyframes cannot be checked against it",
                plan.demo,
                dir.display()
            ));
            None
        }
    };
    for k in 0..plan.subtasks.len() {
        let stem = dir.join("keyframes").join(k.to_string());
        let frame = RgbdFrame::load(&stem)
            .map_err(|e| problems.push(format!("subtask {k}: {e}")))
            .ok();
        let mask = load_mask(
            &stem.with_extension("mask.png"),
            camera.width,
            camera.height,
        )
        .map_err(|e| problems.push(format!("subtask {k}: {e}")))
        .ok();
        if let (Some(frame), Some(mask)) = (&frame, &mask) {
            if let Err(e) = check_keyframe(frame, &camera, mask, &AlignConfig::default(), &stem) {
                problems.push(format!("subtask {k} ({}): {e}", plan.subtasks[k].name));
            }
        }
        problems.extend(keypoints_file(dir, k));
        problems.extend(replay_starts_at_keyframe(&plan, k));
        if let (Some(trajectory), Some(demo)) = (&trajectory, &demo) {
            let samples = &trajectory.samples;
            problems.extend(keyframe_in_demo(
                &stem,
                frame.as_ref(),
                &plan,
                k,
                demo,
                samples,
            ));
        }
    }
    problems
}

/// The demo directory `plan.json` names: as given (absolute, or relative to the working
/// directory), else relative to the plan directory `dir` or its parent (a plan and its demo
/// moved together); the first that holds a `trajectory.csv`.
fn find_demo(dir: &Path, demo: &str) -> Option<PathBuf> {
    let given = Path::new(demo);
    let mut candidates = vec![given.to_path_buf(), dir.join(given)];
    if let Some(parent) = dir.parent() {
        candidates.push(parent.join(given));
        if let Some(name) = given.file_name() {
            candidates.push(parent.join(name));
        }
    }
    candidates
        .into_iter()
        .find(|c| c.join("trajectory.csv").is_file())
}

/// Subtask `k`'s keypoints are there and a PLY.
fn keypoints_file(dir: &Path, k: usize) -> Option<String> {
    let ply = dir.join("keypoints").join(format!("{k}.ply"));
    (!std::fs::read_to_string(&ply).is_ok_and(|t| t.starts_with("ply\n")))
        .then(|| format!("subtask {k}: {} is missing or not a PLY", ply.display()))
}

/// Subtask `k`'s replay starts at its keyframe's pose (a hand-moved keyframe breaks that).
fn replay_starts_at_keyframe(plan: &Plan, k: usize) -> Option<String> {
    let first = plan.subtasks[k].replay[0].pose();
    let (shift, turn) = (first.translation.vector.norm(), first.rotation.angle());
    (shift > 1e-6 || turn > 1e-6).then(|| {
        format!(
            "plan.json: subtasks[{k}].replay[0] lies {:.1} mm / {:.2}° from the keyframe's pose: the replay must start at the keyframe (was the keyframe edited? plan the demo again)",
            shift * 1e3,
            turn.to_degrees()
        )
    })
}

/// Subtask `k`'s keyframe is a frame of the demo, recorded when the replay starts, and its
/// images (`frame`, read from `stem`) are that frame's.
fn keyframe_in_demo(
    stem: &Path,
    frame: Option<&RgbdFrame>,
    plan: &Plan,
    k: usize,
    demo: &Path,
    samples: &[osil_shared::demo::DemoSample],
) -> Vec<String> {
    let s = &plan.subtasks[k];
    let Some(sample) = samples.iter().find(|d| d.index == s.keyframe) else {
        return vec![format!(
            "plan.json: subtasks[{k}].keyframe {} is not a frame of the demo {}",
            s.keyframe,
            demo.display()
        )];
    };
    let mut problems = Vec::new();
    if (sample.t_s - s.replay[0].t_s).abs() > 1e-6 {
        problems.push(format!(
            "plan.json: subtasks[{k}].keyframe {} was recorded at {:.3} s but the replay starts at {:.3} s (was the keyframe edited? plan the demo again)",
            s.keyframe, sample.t_s, s.replay[0].t_s
        ));
    }
    let recorded = RgbdFrame::load(&demo.join("frames").join(s.keyframe.to_string()));
    if let (Some(frame), Ok(recorded)) = (frame, recorded) {
        if frame.color != recorded.color || frame.depth != recorded.depth {
            problems.push(format!(
                "{}: is not demo frame {} (subtasks[{k}].keyframe): plan the demo again",
                stem.with_extension("color.png").display(),
                s.keyframe
            ));
        }
    }
    problems
}
