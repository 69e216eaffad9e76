//! Time per ΔT with the localiser an alignment config selects — the neural one with real
//! exported models on a GPU workstation — on a rendered 640×480 table scene: the keyframe
//! prepared once (its features cached), then per live frame localisation (encoder, SAM2
//! encoder and decoder, all pre- and post-processing), keypoints and robust GICP. Median and
//! p90 over many repeats after warm-up runs, beside the paper's figure for its PE-spatial
//! pipeline (0.351 s per ΔT, 7.22 GB, RTX 4070 SUPER). Peak GPU memory is read outside, by
//! `scripts/gpu_neural_benchmark.sh`.
//!
//! `cargo bench -p perception_sidecar --bench neural_delta_t -- --config config/align_neural.toml [--repeats N]`

use std::path::PathBuf;
use std::time::Instant;

use osil_shared::config::load_toml;
use osil_sim::synthetic::{table_keyframe_pose, table_live_pose, three_object_table};
use osil_sim::{DepthModel, Renderer};
use perception_sidecar::align::pipeline::{
    align_live, AlignConfig, LiveTarget, PreparedKeyframe, Prior,
};
use perception_sidecar::localize::KeyframeObject;

const WARM_UP: usize = 3;

fn arg(args: &[String], name: &str) -> Option<String> {
    let i = args.iter().position(|a| a == name)?;
    args.get(i + 1).cloned()
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let config_path =
        PathBuf::from(arg(&args, "--config").unwrap_or_else(|| "config/align_neural.toml".into()));
    let repeats: usize = arg(&args, "--repeats")
        .and_then(|v| v.parse().ok())
        .unwrap_or(30);
    let config: AlignConfig = load_toml(&config_path)?;
    let camera = osil_shared::camera::CameraIntrinsics::d435_640x480();
    let renderer = Renderer::new(&camera);
    let sensor = DepthModel::default();
    let scene = three_object_table();
    let kf = renderer.render(&scene, &table_keyframe_pose(), &sensor, 1);
    let live = renderer.render(&scene, &table_live_pose(), &sensor, 2);
    let what = std::path::Path::new("live");
    let t = Instant::now();
    let localizer = config.build_localizer()?;
    let load_s = t.elapsed().as_secs_f64();
    let mask = kf.mask(0);
    let t = Instant::now();
    let keyframe = PreparedKeyframe::new(&kf.frame, &camera, &mask, &config, what)?;
    let target = localizer.prepare(&KeyframeObject {
        frame: &kf.frame,
        mask: &mask,
        camera: &camera,
        signature: &keyframe.signature,
    })?;
    let keyframe_ms = t.elapsed().as_secs_f64() * 1e3;
    let mut totals = Vec::new();
    let mut localize = Vec::new();
    for i in 0..WARM_UP + repeats {
        let t = Instant::now();
        let a = align_live(
            &keyframe,
            &live.frame,
            &camera,
            LiveTarget::Localize(target.as_ref()),
            &Prior::default(),
            &config,
            what,
        )?;
        if i >= WARM_UP {
            totals.push(t.elapsed().as_secs_f64() * 1e3);
            localize.push(a.timing_ms.localize);
        }
    }
    totals.sort_by(f64::total_cmp);
    localize.sort_by(f64::total_cmp);
    let at = |v: &[f64], p: usize| v[(v.len() * p / 100).min(v.len() - 1)];
    println!(
        "{} ({:?} localiser): models loaded in {load_s:.2} s, keyframe prepared in {keyframe_ms:.1} ms",
        config_path.display(),
        config.localizer.kind
    );
    println!(
        "per ΔT over {repeats} runs after {WARM_UP} warm-up: median {:.1} ms, p90 {:.1} ms (localisation median {:.1} ms, p90 {:.1} ms)",
        at(&totals, 50),
        at(&totals, 90),
        at(&localize, 50),
        at(&localize, 90)
    );
    println!(
        "paper (PE-spatial + SAM2, RTX 4070 SUPER): 351 ms per ΔT; this run / paper = {:.2}",
        at(&totals, 50) / 351.0
    );
    Ok(())
}
