//! Time per ΔT with the localiser an alignment config selects — the neural one with real
//! models (DINOv2-S and MobileSAM on a CPU, `config/align_mobilesam_dinov2s.toml`; exported
//! ones on a GPU workstation) — beside the weight-free localiser in the same run, on a
//! rendered 640×480 table scene: the keyframe prepared once (its features cached), then per
//! live frame localisation (the models' runs and all pre- and post-processing), keypoints,
//! live preparation and robust GICP. Stage by stage, median and p90 over many repeats after
//! warm-up runs, and the process's peak resident memory (VmHWM) after each localiser — the
//! weight-free one runs first, so its figure is its own, the config's is the process's peak.
//! Beside the paper's figure for its PE-spatial pipeline (0.351 s per ΔT, 7.22 GB, RTX 4070
//! SUPER). Peak GPU memory is read outside, by `scripts/gpu_neural_benchmark.sh`.
//!
//! `cargo bench -p perception_sidecar --bench neural_delta_t -- --config CONFIG [--repeats N]`
//! (paths from the repository's root, where it runs)

use std::path::{Path, PathBuf};
use std::time::Instant;

use osil_shared::config::load_toml;
use osil_sim::synthetic::{table_keyframe_pose, table_live_pose, three_object_table};
use osil_sim::{DepthModel, Renderer, View};
use perception_sidecar::align::pipeline::{
    align_live, AlignConfig, LiveTarget, PreparedKeyframe, Prior,
};
use perception_sidecar::localize::KeyframeObject;

const WARM_UP: usize = 3;

/// The paper's time per ΔT (ms) and GPU memory (GB), RTX 4070 SUPER.
const PAPER_MS: f64 = 351.0;
const PAPER_GB: f64 = 7.22;

fn arg(args: &[String], name: &str) -> Option<String> {
    let i = args.iter().position(|a| a == name)?;
    args.get(i + 1).cloned()
}

/// The process's peak resident set so far (MB), from `/proc/self/status`.
fn peak_rss_mb() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// One stage's times (ms) over the repeats.
#[derive(Default)]
struct Stage(Vec<f64>);

impl Stage {
    fn at(&self, p: usize) -> f64 {
        let mut v = self.0.clone();
        v.sort_by(f64::total_cmp);
        v[(v.len() * p / 100).min(v.len() - 1)]
    }
}

const STAGES: [&str; 7] = [
    "total",
    "localise",
    "  models' inference",
    "  the rest",
    "keypoints",
    "live preparation",
    "registration",
];

/// Runs one alignment config on the scene and prints its stages; returns the median per ΔT.
fn measure(
    name: &str,
    config: &AlignConfig,
    (kf, live): (&View, &View),
    repeats: usize,
) -> anyhow::Result<f64> {
    let camera = osil_shared::camera::CameraIntrinsics::d435_640x480();
    let what = Path::new("live");
    let t = Instant::now();
    let localizer = config.build_localizer()?;
    let load_s = t.elapsed().as_secs_f64();
    let mask = kf.mask(0);
    let t = Instant::now();
    let keyframe = PreparedKeyframe::new(&kf.frame, &camera, &mask, config, what)?;
    let target = localizer.prepare(&KeyframeObject {
        frame: &kf.frame,
        mask: &mask,
        camera: &camera,
        signature: &keyframe.signature,
    })?;
    let keyframe_ms = t.elapsed().as_secs_f64() * 1e3;
    let mut stages: Vec<Stage> = STAGES.iter().map(|_| Stage::default()).collect();
    let mut runs = 0;
    for i in 0..WARM_UP + repeats {
        let before = localizer.model_time();
        let t = Instant::now();
        let a = align_live(
            &keyframe,
            &live.frame,
            &camera,
            LiveTarget::Localize(target.as_ref()),
            &Prior::default(),
            config,
            what,
        )?;
        let total = t.elapsed().as_secs_f64() * 1e3;
        let after = localizer.model_time();
        if i >= WARM_UP {
            let inference = (after.inference - before.inference).as_secs_f64() * 1e3;
            runs = after.runs - before.runs;
            let s = a.timing_ms;
            let values = [
                total,
                s.localize,
                inference,
                s.localize - inference,
                s.keypoints,
                s.prepare,
                s.register,
            ];
            for (stage, v) in stages.iter_mut().zip(values) {
                stage.0.push(v);
            }
        }
    }
    println!(
        "{name} ({:?} localiser): loaded in {load_s:.2} s, keyframe prepared in {keyframe_ms:.1} ms, \
         {runs} model runs per ΔT; per ΔT over {repeats} runs after {WARM_UP} warm-up:",
        config.localizer.kind
    );
    for (label, stage) in STAGES.iter().zip(&stages) {
        println!(
            "  {label:<20} median {:>8.1} ms   p90 {:>8.1} ms",
            stage.at(50),
            stage.at(90)
        );
    }
    println!("  peak RSS so far {:.0} MB", peak_rss_mb());
    Ok(stages[0].at(50))
}

fn main() -> anyhow::Result<()> {
    // The configs' model paths are relative to the repository's root.
    std::env::set_current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))?;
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
    let views = (&kf, &live);
    let peer = measure("weight-free", &AlignConfig::default(), views, repeats)?;
    let this = measure(&config_path.display().to_string(), &config, views, repeats)?;
    println!(
        "{} / weight-free per ΔT = {:.1}; / paper ({PAPER_MS} ms, {PAPER_GB} GB GPU, PE-spatial + \
         SAM2 on an RTX 4070 SUPER) = {:.2}",
        config_path.display(),
        this / peer,
        this / PAPER_MS
    );
    Ok(())
}
