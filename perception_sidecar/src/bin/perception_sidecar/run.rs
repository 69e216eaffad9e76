//! `perception_sidecar run PLAN_DIR` (the sequencer against a serving controller, with the
//! simulated wrist camera) and `trials` (teach, plan, and run randomised trials end to end).

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use clap::Args;
use osil_shared::config::{load_toml, Backend, ControllerConfig, Pacing};
use osil_sim::{trial_scene, SimCamera, Task};
use perception_sidecar::align::pipeline::AlignConfig;
use perception_sidecar::eval::judged::SimWorld;
use perception_sidecar::eval::options::{ArmChoice, ClockChoice, RigChoice, TrialsOptions};
use perception_sidecar::eval::report::Report;
use perception_sidecar::eval::sim_rig::{LatencyModel, SimRig};
use perception_sidecar::eval::trials::run_trials;
use perception_sidecar::link::SidecarLink;
use perception_sidecar::plan_dir::LoadedPlan;
use perception_sidecar::run::{run_plan, SequencerConfig, Update};
use rand::rngs::SmallRng;
use rand::SeedableRng;

use crate::args::{task_named, ArmArg, ClockArg, PlannerArg, RigArg, UpdateArg};

/// How the ALIGN loop runs (shared by `run` and `trials`).
#[derive(Args)]
pub struct SequencerArgs {
    /// incremental: stream corrections while the arm moves (the controller's tracking gain
    /// applies); full-step: the paper's move-by-ΔT, wait, look again (gain 1).
    #[arg(long, value_enum, default_value_t = UpdateArg::FullStep)]
    update: UpdateArg,
    /// ΔT estimates per subtask before it fails with "no convergence" (default 12 for the
    /// full step; 100 when streaming, which estimates about every 80 ms while the arm moves).
    #[arg(long)]
    max_iterations: Option<usize>,
    /// Alignment settings (TOML, as for `align --config`; defaults otherwise).
    #[arg(long)]
    align_config: Option<PathBuf>,
    /// Modelled exposure → frame latency on the virtual clock (ms).
    #[arg(long, default_value_t = LatencyModel::default().camera_ms)]
    camera_ms: f64,
    /// Modelled perception time on the virtual clock (ms).
    #[arg(long, default_value_t = LatencyModel::default().perception_ms)]
    perception_ms: f64,
    /// Keep every live frame in this directory (`<subtask>_<n>.color.png|.depth.png`).
    #[arg(long)]
    save_frames: Option<PathBuf>,
}

impl SequencerArgs {
    fn config(&self) -> anyhow::Result<SequencerConfig> {
        let align: AlignConfig = match &self.align_config {
            Some(path) => load_toml(path)?,
            None => AlignConfig::default(),
        };
        let update = Update::from(self.update);
        Ok(SequencerConfig {
            max_iterations: self.max_iterations.unwrap_or(match update {
                Update::FullStep => 12,
                Update::Incremental => 100,
            }),
            update,
            align,
            save_frames: self.save_frames.clone(),
            ..SequencerConfig::default()
        })
    }

    fn latency(&self) -> LatencyModel {
        LatencyModel {
            camera_ms: self.camera_ms,
            perception_ms: self.perception_ms,
        }
    }
}

/// `trials`.
#[derive(Args)]
pub struct TrialsArgs {
    /// stack_blocks, sort_fruits, tea, wipe, press_button or pick_screwdriver.
    #[arg(long)]
    task: String,
    /// How many randomised trials (on each demonstration).
    #[arg(long, default_value_t = 20)]
    trials: usize,
    /// How many demonstrations, taught with seeds SEED … SEED+K−1, each planned and tried
    /// (`report.json`'s `demos` has each one's results).
    #[arg(long, default_value_t = 1, value_name = "K")]
    demos: usize,
    /// The controller's arm.
    #[arg(long, value_enum, default_value_t = ArmArg::Mock)]
    arm: ArmArg,
    /// Who makes the plan from the demo (the annotation-free offline planner by default).
    #[arg(long, value_enum, default_value_t = PlannerArg::Offline)]
    planner: PlannerArg,
    /// Seed of the (first) demo, the scenes and the sensor noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output directory (report.json, figures, demo, plan, controller log).
    #[arg(long)]
    out: PathBuf,
    /// virtual (mock arm; the default there) or wall (real latencies; always for fake-franka
    /// and the live rig).
    #[arg(long, value_enum)]
    clock: Option<ClockArg>,
    /// sim (renders the arm's newest state) or live (the rig a real arm runs on, the
    /// simulated camera behind it; wall clock).
    #[arg(long, value_enum, default_value_t = RigArg::Sim)]
    rig: RigArg,
    /// The controller config to start from (default config/mock.toml or
    /// config/fake-franka.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Exit with 1 when fewer trials than this fraction succeed.
    #[arg(long, default_value_t = 0.0)]
    min_success: f64,
    #[command(flatten)]
    sequencer: SequencerArgs,
}

/// Runs `trials` and prints the summary; true if at least `--min-success` of them succeeded.
pub fn trials(args: &TrialsArgs) -> anyhow::Result<bool> {
    let task = task_named(&args.task)?;
    let arm = ArmChoice::from(args.arm);
    let rig = RigChoice::from(args.rig);
    let clock = args.clock.map_or(
        match (arm, rig) {
            (ArmChoice::Mock, RigChoice::Sim) => ClockChoice::Virtual,
            _ => ClockChoice::Wall,
        },
        ClockChoice::from,
    );
    let controller_config = args.config.clone().unwrap_or_else(|| {
        PathBuf::from(match arm {
            ArmChoice::Mock => "config/mock.toml",
            ArmChoice::FakeFranka => "config/fake-franka.toml",
        })
    });
    let options = TrialsOptions {
        task,
        trials: args.trials,
        demos: args.demos,
        arm,
        planner: args.planner.into(),
        clock,
        rig,
        seed: args.seed,
        out: args.out.clone(),
        controller_config,
        sequencer: args.sequencer.config()?,
        latency: args.sequencer.latency(),
        progress: true,
    };
    let report = run_trials(&options)?;
    print_report(&report, args.trials, &args.out);
    Ok(report.success_rate >= args.min_success)
}

/// The trials the success rate is over, in words: a refused demonstration's `per_demo` trials
/// count as failed, so they count here too.
fn counted_trials(report: &Report, per_demo: usize) -> String {
    let refused = report.demos.iter().filter(|d| d.refused.is_some()).count();
    if refused == 0 {
        return format!("{} trials", report.trials.len());
    }
    format!(
        "{} trials ({} on {refused} demonstrations refused at planning, counted failed)",
        report.trials.len() + refused * per_demo,
        refused * per_demo
    )
}

/// One line per trial (its check's words, each subtask's iterations, error and failure)
/// and the summary; `per_demo` trials were asked for on each demonstration.
fn print_report(report: &Report, per_demo: usize, out: &Path) {
    for t in &report.trials {
        let subtasks: Vec<String> = t
            .subtasks
            .iter()
            .map(|s| {
                let error = s
                    .final_error_m
                    .zip(s.final_error_deg)
                    .map_or(String::new(), |(m, d)| {
                        format!(", {:.1} mm {:.2}°", m * 1e3, d)
                    });
                let failure = s
                    .failure
                    .as_ref()
                    .map_or(String::new(), |f| format!(" — {f}"));
                format!("{} ({} it{error}){failure}", s.name, s.iterations)
            })
            .collect();
        let demo = if report.demos.len() > 1 {
            format!(" (demo {})", t.demo_seed)
        } else {
            String::new()
        };
        println!(
            "trial {:2}{demo}: {} — {} [{}]",
            t.index,
            if t.success { "success" } else { "FAILED" },
            t.verdict,
            subtasks.join("; ")
        );
    }
    if report.demos.len() > 1 {
        print_demos(report);
    }
    let counted = counted_trials(report, per_demo);
    println!(
        "{}: {:.0} % success over {counted}; {:.2} iterations per subtask; final error mean {:.2} mm / {:.2}°, max {:.2} mm / {:.2}° ({:?}, gain {}, {:.0} s); report in {}",
        report.task,
        report.success_rate * 100.0,
        report.mean_iterations,
        report.mean_final_error_m * 1e3,
        report.mean_final_error_deg,
        report.max_final_error_m * 1e3,
        report.max_final_error_deg,
        report.update,
        report.gain,
        report.wall_s,
        out.join("report.json").display()
    );
}

/// One line per demonstration (its success, iterations and failures, or why it was refused)
/// and the spread.
fn print_demos(report: &Report) {
    for d in &report.demos {
        match &d.refused {
            Some(why) => println!("demo {}: refused at planning: {why}", d.seed),
            None => {
                let failures: Vec<String> = d
                    .failures
                    .iter()
                    .map(|(f, n)| format!("{f} ×{n}"))
                    .collect();
                println!(
                    "demo {}: {:.0} % over {} trials, {:.2} ΔT/subtask{}",
                    d.seed,
                    d.success_rate * 100.0,
                    d.trials,
                    d.mean_iterations,
                    if failures.is_empty() {
                        String::new()
                    } else {
                        format!("; failed: {}", failures.join(", "))
                    }
                );
            }
        }
    }
    let s = &report.demo_spread;
    println!(
        "{} demonstrations: success {:.0}–{:.0} % per demonstration, worst seed {}",
        report.demos.len(),
        s.min_success_rate * 100.0,
        s.max_success_rate * 100.0,
        s.worst_seed
    );
}

/// `run`.
#[derive(Args)]
pub struct RunArgs {
    /// The plan directory.
    plan: PathBuf,
    /// The serving controller's config (its [link] instance; a mock arm with
    /// pacing = "virtual" means the virtual clock).
    #[arg(long)]
    config: PathBuf,
    /// Seed of the simulated scene's randomisation (0: the scene as demonstrated).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    sequencer: SequencerArgs,
}

/// Runs a plan against a serving controller with the simulated camera; true on success.
pub fn run(args: &RunArgs) -> anyhow::Result<bool> {
    let controller: ControllerConfig = load_toml(&args.config)?;
    let plan = LoadedPlan::load(&args.plan)?;
    let task = Task::from_name(&plan.plan.task).with_context(|| {
        format!(
            "{}: task {:?} has no simulated scene",
            args.plan.join("plan.json").display(),
            plan.plan.task
        )
    })?;
    let world = if args.seed == 0 {
        task.scene()
    } else {
        trial_scene(task, &mut SmallRng::seed_from_u64(args.seed))
    };
    let mut link = SidecarLink::connect(&controller.link.instance)?;
    crate::warn_unless_realtime(&link);
    let state = link.wait_for_controller(Duration::from_secs(10))?;
    let camera = SimCamera::new(world, &state, args.seed);
    let virtual_clock =
        controller.arm.backend == Backend::Mock && controller.arm.sim.pacing == Pacing::Virtual;
    let mut rig = if virtual_clock {
        SimRig::on_virtual_clock(camera, state, args.sequencer.latency())
    } else {
        SimRig::on_wall_clock(camera, state)
    };
    let sequencer = args.sequencer.config()?;
    let localizer = sequencer.align.build_localizer()?;
    let outcomes = run_plan(&plan, &mut rig, &mut link, &sequencer, localizer.as_ref())?;
    for (k, o) in outcomes.iter().enumerate() {
        println!(
            "subtask {k} {}: {} iterations, {}",
            o.name,
            o.iterations.len(),
            o.failure
                .as_ref()
                .map_or("done".to_string(), |f| f.to_string())
        );
    }
    let camera = rig.sim_camera();
    let verdict = task.check(camera.world(), camera.physics());
    let complete =
        outcomes.len() == plan.plan.subtasks.len() && outcomes.iter().all(|o| o.failure.is_none());
    println!(
        "{}: {} ({})",
        task.name(),
        if complete && verdict.success {
            "success"
        } else {
            "failed"
        },
        verdict.detail
    );
    Ok(complete && verdict.success)
}
