//! Writing a plan directory: `plan.json`, `keyframes/<k>.color.png|.depth.png|.mask.png`,
//! `keypoints/<k>.ply` (the source keypoints in the keyframe camera frame), and the planner's
//! evidence for audit.

use std::io::Write;
use std::path::Path;

use anyhow::Context;
use osil_shared::camera::CameraIntrinsics;
use osil_shared::plan::Plan;

use crate::align::cloud::{sample_points, valid_pixels, Cloud};
use crate::align::frame::{Mask, RgbdFrame};
use crate::align::pipeline::KeypointParams;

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

/// One subtask's keyframe material.
pub struct Keyframe<'a> {
    /// The subtask's index.
    pub subtask: usize,
    /// The keyframe image.
    pub frame: &'a RgbdFrame,
    /// The target's mask in it.
    pub mask: &'a Mask,
}

/// Writes the plan directory `out`: the plan, the camera, each keyframe's images, mask and
/// sampled keypoints, and `evidence.json`.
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
    for k in keyframes {
        let stem = out.join("keyframes").join(k.subtask.to_string());
        k.frame.save(&stem)?;
        k.mask.save(&stem.with_extension("mask.png"))?;
        let pixels = valid_pixels(k.frame, camera, &params.depth, Some(k.mask));
        anyhow::ensure!(
            pixels.len() >= 50,
            "subtask {}: the keyframe's target has only {} pixels with depth",
            k.subtask,
            pixels.len()
        );
        let cloud = sample_points(k.frame, camera, &pixels, params.points, params.seed);
        write_ply(
            &out.join("keypoints").join(format!("{}.ply", k.subtask)),
            &cloud,
        )?;
    }
    std::fs::write(
        out.join("evidence.json"),
        serde_json::to_string_pretty(evidence)?,
    )
    .with_context(|| format!("writing {}", out.join("evidence.json").display()))?;
    plan.save(&out.join("plan.json"))
        .with_context(|| format!("writing {}", out.join("plan.json").display()))?;
    osil_shared::demo_dir::write_json(&out.join("camera.json"), camera)?;
    Ok(())
}
