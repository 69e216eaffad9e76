//! `perception_sidecar`: the perception process's command line.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::{Parser, Subcommand};

mod link_commands;
mod record_commands;
mod run_commands;
use osil_shared::camera::CameraIntrinsics;
use osil_shared::config::load_toml;
use osil_shared::se3::{isometry_to_rows, rotation_distance};
use perception_sidecar::align::frame::{load_mask, stem_paths, RgbdFrame};
use perception_sidecar::align::localize::{GeometricLocalizer, KeyframeObject};
use perception_sidecar::align::localizer_choice::build_localizer;
use perception_sidecar::align::pipeline::{align_live, AlignConfig, LiveTarget, PreparedKeyframe};
use perception_sidecar::align::AlignError;
use perception_sidecar::planner::gemini::client::{ApiKey, ClientConfig, GeminiClient};
use perception_sidecar::planner::gemini::plan_gemini;
use perception_sidecar::planner::ground_truth::plan_from_ground_truth;
use perception_sidecar::planner::offline::plan_offline;
use perception_sidecar::planner::plan_dir::check_plan_dir;
use perception_sidecar::sim::teacher::demonstrate;
use perception_sidecar::sim::Task;
use serde_json::json;

/// The osil perception sidecar.
#[derive(Parser)]
#[command(version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Estimate the camera motion ΔT_cam from a keyframe view (--source) to a live view
    /// (--target) of the target object: T_O_cam(keyframe) = T_O_cam(live)·ΔT_cam.
    /// A STEM names STEM.color.png (8-bit RGB) and STEM.depth.png (16-bit, aligned).
    /// Without --source-mask the keyframe's object is the one nearest the image centre;
    /// without --target-mask the live object is found by colour and size.
    Align {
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
    },
    /// Record the simulated teacher performing TASK (stack_blocks, sort_fruits, tea, wipe,
    /// press_button, pick_screwdriver) in the demo format, with ground_truth.json beside it.
    Teach {
        /// The task.
        #[arg(long)]
        task: String,
        /// The demo directory to create (must not hold a recording yet).
        #[arg(long)]
        out: PathBuf,
        /// Seed of the teacher's imperfections and the sensor noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Record a demonstration (the DESIGN.md demo format, appended and fsync'ed frame by
    /// frame): camera frames at the camera's rate with the arm's state from a controller in
    /// record mode (`rt_controller --config FILE record`, the arm guided by hand).
    Record(record_commands::RecordArgs),
    /// Make a plan directory from a demonstration (`plan DEMO_DIR --out PLAN_DIR`), or check a
    /// plan directory after editing it by hand (`plan --check PLAN_DIR`).
    Plan {
        /// The demo directory.
        #[arg(required_unless_present = "check")]
        demo: Option<PathBuf>,
        /// The plan directory to write.
        #[arg(long, required_unless_present = "check")]
        out: Option<PathBuf>,
        /// Which planner.
        #[arg(long, value_enum, default_value_t = PlannerKind::Offline)]
        planner: PlannerKind,
        /// The Gemini API's base URL (a proxy, or a test server).
        #[arg(long, default_value = perception_sidecar::planner::gemini::client::DEFAULT_ENDPOINT)]
        gemini_endpoint: String,
        /// Limit on one Gemini request (s).
        #[arg(long, default_value_t = 180.0)]
        gemini_timeout_s: f64,
        /// Check this plan directory instead.
        #[arg(long, value_name = "PLAN_DIR", conflicts_with_all = ["demo", "out"])]
        check: Option<PathBuf>,
    },
    /// Run a plan directory (the paper's Algorithm 1) against a serving controller, with the
    /// simulated wrist camera looking at the plan's task scene.
    Run(run_commands::RunArgs),
    /// Teach TASK once, plan it, then run randomised trials end to end (rt_controller serve as
    /// a child process, this process as the sidecar with the simulated camera); writes
    /// OUT/report.json, success.png, iterations.png, trajectory.png.
    Trials(run_commands::TrialsArgs),
    /// Drive a controller that serves the link (`rt_controller --config FILE serve`).
    Link {
        /// The controller's configuration (its [link] instance names the services).
        #[arg(long)]
        config: PathBuf,
        #[command(subcommand)]
        action: link_commands::LinkAction,
    },
    /// Measure the link: start `rt_controller serve --echo` with FILE, then time (a) the
    /// iceoryx2 transport against its busy-polling echo port and (b) correction → command.
    BenchLink {
        /// The controller's configuration (mock arm).
        #[arg(long)]
        config: PathBuf,
        /// Transport probes to time.
        #[arg(long, default_value_t = 100_000)]
        messages: usize,
        /// Corrections to time (50 per second).
        #[arg(long, default_value_t = 500)]
        corrections: usize,
        /// The rt_controller binary (default: the one beside this binary).
        #[arg(long)]
        controller: Option<PathBuf>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
}

struct AlignArgs<'a> {
    camera: &'a Path,
    source: &'a Path,
    target: &'a Path,
    source_mask: Option<&'a Path>,
    target_mask: Option<&'a Path>,
    config: Option<&'a Path>,
}

fn run_align(a: &AlignArgs, json: bool) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let config: AlignConfig = match a.config {
        Some(p) => load_toml(p)?,
        None => AlignConfig::default(),
    };
    let camera = CameraIntrinsics::load(a.camera)?;
    let source = RgbdFrame::load(a.source)?;
    let target = RgbdFrame::load(a.target)?;
    for (stem, frame) in [(a.source, &source), (a.target, &target)] {
        if frame.dimensions() != (camera.width, camera.height) {
            let (c, _) = stem_paths(stem);
            return Err(AlignError::file(
                &c,
                format!(
                    "size {:?} differs from camera.json's {}×{}",
                    frame.dimensions(),
                    camera.width,
                    camera.height
                ),
            )
            .into());
        }
    }
    // Without a source mask the keyframe's object is the most central one standing on the
    // support plane, whichever localiser finds it in the target frame.
    let scene_finder = GeometricLocalizer {
        params: config.localize,
        depth: config.keypoints.depth,
    };
    let (source_color, _) = stem_paths(a.source);
    let (target_color, _) = stem_paths(a.target);
    let source_mask = match a.source_mask {
        Some(p) => load_mask(p, camera.width, camera.height)?,
        None => {
            let scene = scene_finder
                .scene(&source, &camera)
                .map_err(|e| AlignError {
                    file: Some(source_color.clone()),
                    ..e
                })?;
            let k = scene.most_central().ok_or_else(|| {
                AlignError::file(&source_color, "no object stands on the support plane")
            })?;
            scene.mask(k, &source, &camera, &config.keypoints.depth)
        }
    };
    let target_mask = a
        .target_mask
        .map(|p| load_mask(p, camera.width, camera.height))
        .transpose()?;
    let t_loaded = Instant::now();
    let keyframe = PreparedKeyframe::new(
        &source,
        &camera,
        &source_mask,
        &config,
        a.source_mask.unwrap_or(&source_color),
    )?;
    let localizer = match target_mask {
        Some(_) => None,
        None => Some(build_localizer(&config)?),
    };
    let prepared = localizer
        .as_ref()
        .map(|l| {
            l.prepare(&KeyframeObject {
                frame: &source,
                mask: &source_mask,
                camera: &camera,
                signature: &keyframe.signature,
            })
        })
        .transpose()?;
    let t_keyframe = Instant::now();
    let live = match (&target_mask, &prepared) {
        (Some(m), _) => LiveTarget::Mask(m),
        (None, Some(p)) => LiveTarget::Localize(p.as_ref()),
        (None, None) => unreachable!("a localiser is built when no target mask is given"),
    };
    let result = align_live(
        &keyframe,
        &target,
        &camera,
        live,
        &config,
        a.target_mask.unwrap_or(&target_color),
    )?;
    let d = result.delta_cam;
    let ms = |x: Instant, y: Instant| (y - x).as_secs_f64() * 1e3;
    let translation_m = d.translation.vector.norm();
    let rotation_deg = rotation_distance(&d, &nalgebra::Isometry3::identity()).to_degrees();
    if json {
        let t = result.timing_ms;
        let out = json!({
            "delta_cam": isometry_to_rows(&d),
            "frobenius": result.frobenius(),
            "translation_m": translation_m,
            "rotation_deg": rotation_deg,
            "fitness": result.fitness,
            "rmse_m": result.rmse_m,
            "iterations": result.iterations,
            "source_points": result.source_points,
            "target_points": result.target_points,
            "timing_ms": {
                "load": ms(t0, t_loaded),
                "source_keypoints": ms(t_loaded, t_keyframe),
                "localize": t.localize,
                "target_keypoints": t.keypoints,
                "prepare": t.prepare,
                "register": t.register,
                "total": ms(t0, Instant::now()),
            },
        });
        println!("{out}");
    } else {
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
            result.source_points,
            result.target_points,
            ms(t0, Instant::now())
        );
    }
    Ok(())
}

/// The planners `plan --planner` offers.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum PlannerKind {
    /// From the motion, the gripper and the images alone: no network, no model.
    Offline,
    /// The paper's: Gemini 2.5 Pro and Flash (key in GEMINI_API_KEY).
    Gemini,
    /// The simulated teacher's ground truth (`ground_truth.json` beside the demo).
    GroundTruth,
}

/// Where and how long to wait for Gemini.
struct GeminiArgs<'a> {
    endpoint: &'a str,
    timeout_s: f64,
}

fn make_plan(
    demo: &Path,
    out: &Path,
    planner: PlannerKind,
    gemini: &GeminiArgs,
) -> anyhow::Result<()> {
    let progress = indicatif::ProgressBar::new(0).with_style(
        indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} {msg}")
            .expect("a valid progress template"),
    );
    let plan = match planner {
        PlannerKind::Offline => plan_offline(demo, out, &progress),
        PlannerKind::Gemini => {
            anyhow::ensure!(
                gemini.timeout_s.is_finite() && gemini.timeout_s > 0.0,
                "--gemini-timeout-s must be positive"
            );
            let client = GeminiClient::new(
                ApiKey::from_env()?,
                ClientConfig {
                    endpoint: gemini.endpoint.to_string(),
                    timeout: std::time::Duration::from_secs_f64(gemini.timeout_s),
                    ..ClientConfig::default()
                },
            );
            plan_gemini(demo, out, &client, &progress)
        }
        PlannerKind::GroundTruth => plan_from_ground_truth(demo, out),
    };
    progress.finish_and_clear();
    let plan = plan?;
    println!(
        "{}: {} subtasks from {}",
        out.display(),
        plan.subtasks.len(),
        demo.display()
    );
    for s in &plan.subtasks {
        println!(
            "  {:<24} keyframe {:>4}  align {:?}  execute {:?}  replay {} samples",
            s.name,
            s.keyframe,
            s.align_frames,
            s.execute_frames,
            s.replay.len()
        );
    }
    Ok(())
}

fn check_plan(dir: &Path) -> anyhow::Result<bool> {
    let problems = check_plan_dir(dir);
    if problems.is_empty() {
        let plan = osil_shared::plan::Plan::load(&dir.join("plan.json"))?;
        println!("{}: ok, {} subtasks", dir.display(), plan.subtasks.len());
        return Ok(true);
    }
    for p in &problems {
        eprintln!("{p}");
    }
    eprintln!("{}: {} problems", dir.display(), problems.len());
    Ok(false)
}

fn run_teach(task: &str, out: &Path, seed: u64) -> anyhow::Result<()> {
    let Some(task) = Task::from_name(task) else {
        let names: Vec<_> = Task::ALL.iter().map(|t| t.name()).collect();
        anyhow::bail!("unknown task {task:?}; one of {}", names.join(", "));
    };
    let t0 = Instant::now();
    let (truth, verdict) = demonstrate(task, &task.scene(), out, seed)?;
    let frames = truth.subtasks.last().map_or(0, |s| s.end_frame + 1);
    println!(
        "{}: {frames} frames in {} ({:.1} s); task {}: {}",
        task.name(),
        out.display(),
        t0.elapsed().as_secs_f64(),
        if verdict.success { "done" } else { "FAILED" },
        verdict.detail
    );
    for s in &truth.subtasks {
        println!(
            "  {:<24} frames {:>4}–{:<4} execute from {:<4} keyframe candidates {}",
            s.name,
            s.start_frame,
            s.end_frame,
            s.execute_frame,
            s.keyframe_candidates.len()
        );
    }
    if !verdict.success {
        anyhow::bail!("the teacher's demonstration failed the task's check");
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Align {
            camera,
            source,
            target,
            source_mask,
            target_mask,
            config,
            json,
        } => run_align(
            &AlignArgs {
                camera,
                source,
                target,
                source_mask: source_mask.as_deref(),
                target_mask: target_mask.as_deref(),
                config: config.as_deref(),
            },
            *json,
        ),
        Command::Link { config, action } => link_commands::run_link(config, action),
        Command::Run(args) => return exit_code(run_commands::run(args)),
        Command::Record(args) => record_commands::run(args),
        Command::Trials(args) => return exit_code(run_commands::trials(args)),
        Command::Teach { task, out, seed } => run_teach(task, out, *seed),
        Command::Plan {
            demo,
            out,
            planner,
            gemini_endpoint,
            gemini_timeout_s,
            check,
        } => match (check, demo, out) {
            (Some(dir), _, _) => return exit_code(check_plan(dir)),
            (None, Some(demo), Some(out)) => make_plan(
                demo,
                out,
                *planner,
                &GeminiArgs {
                    endpoint: gemini_endpoint,
                    timeout_s: *gemini_timeout_s,
                },
            ),
            _ => unreachable!("clap requires DEMO_DIR and --out without --check"),
        },
        Command::BenchLink {
            config,
            messages,
            corrections,
            controller,
            json,
        } => link_commands::run_bench(
            config,
            controller.as_deref(),
            *messages,
            *corrections,
            *json,
        ),
    };
    exit_code(result.map(|()| true))
}

/// 0 when it went as asked, 1 when it ran but fell short (a failed run, too few successful
/// trials), 2 with the error on stderr when it could not run.
fn exit_code(result: anyhow::Result<bool>) -> ExitCode {
    match result {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
