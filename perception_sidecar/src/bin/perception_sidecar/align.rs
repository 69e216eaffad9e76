//! `perception_sidecar align`: ΔT_cam between two RGB-D frames on disk, printed as text or
//! JSON.

use std::path::PathBuf;

use osil_shared::se3::{isometry_to_rows, rotation_distance};
use perception_sidecar::align::files::{align_files, AlignFiles, FileAlignment};
use serde_json::json;

/// `align`'s arguments.
#[derive(clap::Args)]
pub struct AlignArgs {
    /// camera.json (intrinsics and depth scale).
    #[arg(long)]
    camera: PathBuf,
    /// Keyframe frame stem.
    #[arg(long)]
    source: PathBuf,
    /// Live frame stem.
    #[arg(long)]
    target: PathBuf,
    /// Keyframe object mask (8-bit PNG, non-zero = object).
    #[arg(long)]
    source_mask: Option<PathBuf>,
    /// Live object mask.
    #[arg(long)]
    target_mask: Option<PathBuf>,
    /// Alignment settings (TOML; defaults otherwise).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    json: bool,
}

/// Aligns and prints ΔT_cam with its figures and stage times.
pub fn run(args: &AlignArgs) -> anyhow::Result<()> {
    let aligned = align_files(&AlignFiles {
        camera: &args.camera,
        keyframe: &args.source,
        live: &args.target,
        keyframe_mask: args.source_mask.as_deref(),
        live_mask: args.target_mask.as_deref(),
        config: args.config.as_deref(),
    })?;
    if args.json {
        println!("{}", as_json(&aligned));
        return Ok(());
    }
    let result = &aligned.alignment;
    let d = result.delta_cam;
    let (translation_m, rotation_deg) = extent(&d);
    println!("ΔT_cam (row-major):");
    for row in isometry_to_rows(&d) {
        println!(
            "  [{:>10.6} {:>10.6} {:>10.6} {:>10.6}]",
            row[0], row[1], row[2], row[3]
        );
    }
    println!(
        "‖ΔT−I‖_F {:.5}; {:.2} mm, {:.3}°; fitness {:.3}, RMSE {:.2} mm, {} iterations; {} source / {} target points; {:.1} ms",
        result.frobenius(),
        translation_m * 1e3,
        rotation_deg,
        result.fitness,
        result.rmse_m * 1e3,
        result.iterations,
        result.keyframe_points,
        result.live_points,
        aligned.total_ms
    );
    Ok(())
}

/// The result as the one JSON object `--json` prints (a contract: keys are only added).
fn as_json(aligned: &FileAlignment) -> serde_json::Value {
    let result = &aligned.alignment;
    let d = result.delta_cam;
    let (translation_m, rotation_deg) = extent(&d);
    let t = result.timing_ms;
    json!({
        "delta_cam": isometry_to_rows(&d),
        "frobenius": result.frobenius(),
        "translation_m": translation_m,
        "rotation_deg": rotation_deg,
        "fitness": result.fitness,
        "rmse_m": result.rmse_m,
        "iterations": result.iterations,
        "source_points": result.keyframe_points,
        "target_points": result.live_points,
        "timing_ms": {
            "load": aligned.load_ms,
            "source_keypoints": aligned.keyframe_ms,
            "localize": t.localize,
            "target_keypoints": t.keypoints,
            "prepare": t.prepare,
            "register": t.register,
            "total": aligned.total_ms,
            // Of the above: the neural localiser's sessions, made and run.
            "model_load": aligned.models.load.as_secs_f64() * 1e3,
            "model_inference": aligned.models.inference.as_secs_f64() * 1e3,
            "model_runs": aligned.models.runs,
        },
    })
}

/// How far `delta` moves the camera: metres and degrees.
fn extent(delta: &nalgebra::Isometry3<f64>) -> (f64, f64) {
    let rotation = rotation_distance(delta, &nalgebra::Isometry3::identity());
    (delta.translation.vector.norm(), rotation.to_degrees())
}
