//! The whole `align` path for one live frame, from PNG bytes in memory to ΔT_cam
//! (640×480, RANSAC on): decode colour and depth, target mask (given, or localised), keypoints,
//! live preparation, registration. The keyframe side is prepared once, as in the alignment
//! loop. Median and p90 over many repeats.
//!
//! `cargo bench -p perception_sidecar --bench align_path [-- --repeats N]`

use std::io::Cursor;
use std::time::Instant;

use image::ImageFormat;
use osil_shared::frame::RgbdFrame;
use osil_sim::synthetic::{table_keyframe_pose, table_live_pose, three_object_table};
use osil_sim::{DepthModel, Renderer};
use perception_sidecar::align::pipeline::{
    align_live, AlignConfig, LiveTarget, PreparedKeyframe, Prior,
};
use perception_sidecar::localize::geometric::GeometricLocalizer;
use perception_sidecar::localize::{KeyframeObject, TargetLocalizer};

fn png(img: image::DynamicImage) -> Vec<u8> {
    let mut out = Cursor::new(Vec::new());
    img.write_to(&mut out, ImageFormat::Png).unwrap();
    out.into_inner()
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let repeats = args
        .iter()
        .position(|a| a == "--repeats")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(40);
    let camera = osil_shared::camera::CameraIntrinsics::d435_640x480();
    let scene = three_object_table();
    let renderer = Renderer::new(&camera);
    let sensor = DepthModel {
        sigma_at_1m: 0.001,
        ..DepthModel::default()
    };
    let kf_view = renderer.render(&scene, &table_keyframe_pose(), &sensor, 1);
    let live_view = renderer.render(&scene, &table_live_pose(), &sensor, 2);
    let (kf, kf_masks) = (kf_view.frame.clone(), vec![kf_view.mask(0)]);
    let (live, live_masks) = (live_view.frame.clone(), vec![live_view.mask(0)]);
    let (color_png, depth_png) = (
        png(live.color.clone().into()),
        png(live.depth.clone().into()),
    );
    let config = AlignConfig::default();
    let what = std::path::Path::new("live");
    let keyframe = PreparedKeyframe::new(&kf, &camera, &kf_masks[0], &config, what).unwrap();
    let localizer = GeometricLocalizer {
        params: config.localize,
        depth: config.keypoints.depth,
    };
    let prepared = localizer
        .prepare(&KeyframeObject {
            frame: &kf,
            mask: &kf_masks[0],
            camera: &camera,
            signature: &keyframe.signature,
        })
        .unwrap();
    println!("whole align path per live frame (640×480, RANSAC on, keyframe prepared once), {repeats} repeats, ms");
    for (name, localise) in [("given target mask", false), ("localised target", true)] {
        let mut times = Vec::new();
        let mut stages = Vec::new();
        for _ in 0..repeats {
            let t = Instant::now();
            let color = image::load_from_memory_with_format(&color_png, ImageFormat::Png)
                .unwrap()
                .to_rgb8();
            let depth = image::load_from_memory_with_format(&depth_png, ImageFormat::Png)
                .unwrap()
                .into_luma16();
            let frame = RgbdFrame { color, depth };
            let decode = t.elapsed().as_secs_f64() * 1e3;
            let target = if localise {
                LiveTarget::Localize(prepared.as_ref())
            } else {
                LiveTarget::Mask(&live_masks[0])
            };
            let a = align_live(
                &keyframe,
                &frame,
                &camera,
                target,
                &Prior::default(),
                &config,
                what,
            )
            .unwrap();
            times.push(t.elapsed().as_secs_f64() * 1e3);
            stages.push((decode, a.timing_ms));
        }
        let mut sorted = times.clone();
        sorted.sort_by(f64::total_cmp);
        let i = times
            .iter()
            .position(|&t| t == sorted[sorted.len() / 2])
            .unwrap();
        let (decode, s) = stages[i];
        println!(
            "{name:<20} median {:6.2}  p90 {:6.2}   (median run: decode {:.2}, localise {:.2}, keypoints {:.2}, prepare {:.2}, register {:.2})",
            sorted[sorted.len() / 2],
            sorted[sorted.len() * 9 / 10],
            decode,
            s.localize,
            s.keypoints,
            s.prepare,
            s.register
        );
    }
}
