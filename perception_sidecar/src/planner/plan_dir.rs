//! Writing a plan directory: `plan.json`, `keyframes/<k>.color.png|.depth.png|.mask.png`,
//! `keypoints/<k>.ply` (the source keypoints in the keyframe camera frame), the planner's
//! evidence for audit, and the contact sheet.

use std::io::Write;
use std::path::Path;

use anyhow::Context;
use nalgebra::Isometry3;
use osil_shared::camera::CameraIntrinsics;
use osil_shared::demo::DemoSample;
use osil_shared::plan::{Plan, ReplaySample};
use osil_shared::se3::isometry_to_rows;

use super::contact_sheet::write_contact_sheet;
use crate::align::cloud::{sample_points, valid_pixels, Cloud};
use crate::align::frame::{load_mask, Mask, RgbdFrame};
use crate::align::pipeline::KeypointParams;

/// The plan at a glance, in the plan directory.
pub const CONTACT_SHEET: &str = "contact_sheet.png";

/// `‖ΔT_cam − I‖_F` at which the ALIGN loop stops (≈ 5 mm and 0.3° together).
pub const CONVERGENCE_THRESHOLD: f64 = 0.03;

/// The replay of `samples` (from the keyframe to the subtask's end) relative to the
/// keyframe's pose `key_pose`.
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

/// Writes `cloud` as an ASCII PLY with colours.
pub fn write_ply(path: &Path, cloud: &Cloud) -> anyhow::Result<()> {
    let mut out = std::io::BufWriter::new(
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?,
    );
    writeln!(
        out,
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header",
        cloud.len()
    )?;
    for (p, c) in cloud.points.iter().zip(&cloud.colors) {
        writeln!(out, "{} {} {} {} {} {}", p.x, p.y, p.z, c[0], c[1], c[2])?;
    }
    out.flush()
        .with_context(|| format!("writing {}", path.display()))
}

/// One subtask's keyframe and its target's mask in it.
pub type Keyframe = (RgbdFrame, Mask);

/// Writes the plan directory `out`: the plan, the camera, each subtask's keyframe (in subtask
/// order) with its images, mask and sampled keypoints, `evidence.json` and the contact sheet.
pub fn write_plan_dir(
    out: &Path,
    plan: &Plan,
    camera: &CameraIntrinsics,
    keyframes: &[Keyframe],
    evidence: &serde_json::Value,
) -> anyhow::Result<()> {
    plan.check()
        .map_err(|(field, why)| anyhow::anyhow!("the planner made a bad plan: {field}: {why}"))?;
    for dir in ["keyframes", "keypoints"] {
        std::fs::create_dir_all(out.join(dir))
            .with_context(|| format!("creating {}", out.join(dir).display()))?;
    }
    let params = KeypointParams::default();
    for (k, (frame, mask)) in keyframes.iter().enumerate() {
        let stem = out.join("keyframes").join(k.to_string());
        frame.save(&stem)?;
        mask.save(&stem.with_extension("mask.png"))?;
        let pixels = valid_pixels(frame, camera, &params.depth, Some(mask));
        anyhow::ensure!(
            pixels.len() >= 50,
            "subtask {k}: the keyframe's target has only {} pixels with depth",
            pixels.len()
        );
        let cloud = sample_points(frame, camera, &pixels, params.points, params.seed);
        write_ply(&out.join("keypoints").join(format!("{k}.ply")), &cloud)?;
    }
    std::fs::write(
        out.join("evidence.json"),
        serde_json::to_string_pretty(evidence)?,
    )
    .with_context(|| format!("writing {}", out.join("evidence.json").display()))?;
    plan.save(&out.join("plan.json"))
        .with_context(|| format!("writing {}", out.join("plan.json").display()))?;
    osil_shared::demo_dir::write_json(&out.join("camera.json"), camera)?;
    write_contact_sheet(&out.join(CONTACT_SHEET), plan, keyframes)
}

/// What is inconsistent in the plan directory `dir` (empty when nothing is): `plan.json`'s
/// own checks, the files each subtask needs, and — where a hand edit moved a keyframe — the
/// keyframe files and the replay against the demo the plan was made from.
pub fn check_plan_dir(dir: &Path) -> Vec<String> {
    let plan = match Plan::load(&dir.join("plan.json")) {
        Ok(plan) => plan,
        Err(e) => return vec![e.to_string()],
    };
    let camera = match CameraIntrinsics::load(&dir.join("camera.json")) {
        Ok(c) => c,
        Err(e) => return vec![e.to_string()],
    };
    let demo = Path::new(&plan.demo);
    let trajectory = osil_shared::demo::read_trajectory(&demo.join("trajectory.csv")).ok();
    let mut problems = Vec::new();
    for (k, s) in plan.subtasks.iter().enumerate() {
        let stem = dir.join("keyframes").join(k.to_string());
        let frame = RgbdFrame::load(&stem)
            .map_err(|e| problems.push(format!("subtask {k}: {e}")))
            .ok();
        if let Err(e) = load_mask(
            &stem.with_extension("mask.png"),
            camera.width,
            camera.height,
        ) {
            problems.push(format!("subtask {k}: {e}"));
        }
        let ply = dir.join("keypoints").join(format!("{k}.ply"));
        if !std::fs::read_to_string(&ply).is_ok_and(|t| t.starts_with("ply\n")) {
            problems.push(format!(
                "subtask {k}: {} is missing or not a PLY",
                ply.display()
            ));
        }
        let first = s.replay[0].pose();
        let (shift, turn) = (first.translation.vector.norm(), first.rotation.angle());
        if shift > 1e-6 || turn > 1e-6 {
            problems.push(format!(
                "plan.json: subtasks[{k}].replay[0] lies {:.1} mm / {:.2}° from the keyframe's pose: the replay must start at the keyframe (was the keyframe edited? plan the demo again)",
                shift * 1e3,
                turn.to_degrees()
            ));
        }
        let Some(trajectory) = &trajectory else {
            continue;
        };
        let Some(sample) = trajectory.samples.iter().find(|d| d.index == s.keyframe) else {
            problems.push(format!(
                "plan.json: subtasks[{k}].keyframe {} is not a frame of the demo {}",
                s.keyframe,
                demo.display()
            ));
            continue;
        };
        if (sample.t_s - s.replay[0].t_s).abs() > 1e-6 {
            problems.push(format!(
                "plan.json: subtasks[{k}].keyframe {} was recorded at {:.3} s but the replay starts at {:.3} s (was the keyframe edited? plan the demo again)",
                s.keyframe, sample.t_s, s.replay[0].t_s
            ));
        }
        let recorded = RgbdFrame::load(&demo.join("frames").join(s.keyframe.to_string()));
        if let (Some(frame), Ok(recorded)) = (&frame, recorded) {
            if frame.color != recorded.color || frame.depth != recorded.depth {
                problems.push(format!(
                    "{}: is not demo frame {} (subtasks[{k}].keyframe): plan the demo again",
                    stem.with_extension("color.png").display(),
                    s.keyframe
                ));
            }
        }
    }
    problems
}
