//! How a frame is brought to SAM's 1024² input, measured on mask IoU: the SAM stage of an
//! alignment config (MobileSAM in `config/align_mobilesam_dinov2s.toml`) prompted with one
//! point inside each object of rendered 640×480 table scenes (the mask pixel nearest the
//! object's centroid), its mask against the renderer's, with the frame stretched to 1024²
//! (SAM2's pre-processing) and with its longest side to 1024 and padded (SAM1's). Prints the
//! IoU per object and view, and the mean and worst of each.
//!
//! `cargo bench -p perception_sidecar --bench sam_resize_iou --profile dev -- --config
//! config/align_mobilesam_dinov2s.toml` (paths from the repository's root, where it runs).

use std::path::PathBuf;

use nalgebra::Vector3;
use osil_shared::config::load_toml;
use osil_shared::frame::Mask;
use osil_sim::synthetic::{look_at, three_object_table};
use osil_sim::{DepthModel, Renderer};
use perception_sidecar::align::pipeline::AlignConfig;
use perception_sidecar::models::sam2::{Resize, Sam2};

fn arg(args: &[String], name: &str) -> Option<String> {
    let i = args.iter().position(|a| a == name)?;
    args.get(i + 1).cloned()
}

/// The mask pixel nearest the mask's centroid: a prompt inside the object.
fn inside_point(mask: &Mask) -> Option<(f64, f64)> {
    let w = mask.width as usize;
    let on: Vec<(f64, f64)> = (0..mask.pixels.len())
        .filter(|&i| mask.pixels[i])
        .map(|i| ((i % w) as f64, (i / w) as f64))
        .collect();
    let n = on.len() as f64;
    let (cx, cy) = on
        .iter()
        .fold((0.0, 0.0), |a, p| (a.0 + p.0 / n, a.1 + p.1 / n));
    on.into_iter().min_by(|a, b| {
        (a.0 - cx)
            .hypot(a.1 - cy)
            .total_cmp(&(b.0 - cx).hypot(b.1 - cy))
    })
}

fn main() -> anyhow::Result<()> {
    // The configs' model paths are relative to the repository's root.
    std::env::set_current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))?;
    let args: Vec<String> = std::env::args().collect();
    let config_path = PathBuf::from(
        arg(&args, "--config").unwrap_or_else(|| "config/align_mobilesam_dinov2s.toml".into()),
    );
    let config: AlignConfig = load_toml(&config_path)?;
    let Some(neural) = &config.localizer.neural else {
        anyhow::bail!("{}: no [localizer.neural]", config_path.display());
    };
    let camera = osil_shared::camera::CameraIntrinsics::d435_640x480();
    let renderer = Renderer::new(&camera);
    let scene = three_object_table();
    let views = [
        (Vector3::new(0.0, -0.25, 0.33), Vector3::new(0.0, 0.0, 0.02)),
        (Vector3::new(0.12, -0.2, 0.3), Vector3::new(0.02, 0.02, 0.0)),
        (Vector3::new(-0.1, -0.15, 0.4), Vector3::new(0.0, 0.03, 0.0)),
        (Vector3::new(0.05, 0.0, 0.42), Vector3::new(0.0, 0.0, 0.0)),
    ];
    let mut results: Vec<(Resize, Vec<f64>)> = Vec::new();
    for resize in [Resize::Stretch, Resize::LongestSide] {
        let sam_config = perception_sidecar::models::sam2::Sam2Config {
            resize,
            ..neural.sam2.clone()
        };
        let mut sam = Sam2::load(&sam_config, &neural.runtime)?;
        let mut ious = Vec::new();
        for (k, (eye, at)) in views.iter().enumerate() {
            let view = renderer.render(&scene, &look_at(*eye, *at), &DepthModel::exact(), 1);
            let embedding = sam.embed(&view.frame.color)?;
            for object in 0..scene.bodies.len() {
                let truth = view.mask(object);
                let Some(point) = inside_point(&truth) else {
                    continue;
                };
                let mask = sam
                    .segment(embedding.clone(), &[point])?
                    .swap_remove(0)
                    .mask;
                let value = mask.iou(&truth);
                println!("{resize:?}: view {k}, object {object}: IoU {value:.3}");
                ious.push(value);
            }
        }
        results.push((resize, ious));
    }
    for (resize, ious) in &results {
        let mean = ious.iter().sum::<f64>() / ious.len().max(1) as f64;
        let worst = ious.iter().copied().fold(f64::INFINITY, f64::min);
        println!(
            "{resize:?}: mean IoU {mean:.3}, worst {worst:.3} over {} masks",
            ious.len()
        );
    }
    Ok(())
}
