//! `perception_sidecar trials`: teach a task, plan it, and run randomised trials end to end.

use std::path::{Path, PathBuf};

use clap::Args;
use osil_shared::demo::HandEyeFile;
use osil_sim::teacher::Mount;
use perception_sidecar::eval::options::{
    ArmChoice, ClockChoice, RigChoice, TrialsOptions, WorldChoice,
};
use perception_sidecar::eval::report::Report;
use perception_sidecar::eval::trials::run_trials;

use crate::args::{task_named, ArmArg, ClockArg, PlannerArg, RigArg, WorldArg};
use crate::run::SequencerArgs;
use crate::sim_camera::hand_eye_or_nominal;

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
    /// sim (osil-sim's kinematic world) or mujoco (MuJoCo's contact physics, the Menagerie
    /// Panda driven by the controller's arm: a build with the `mujoco` feature).
    #[arg(long, value_enum, default_value_t = WorldArg::Sim)]
    world: WorldArg,
    /// Draw each trial's physical parameters (friction, masses, object sizes, the button's
    /// spring) from this seed, within the ranges of osil_mujoco::physics (the MuJoCo world;
    /// the nominal ones otherwise).
    #[arg(long, value_name = "S")]
    physics_seed: Option<u64>,
    /// The controller config to start from (default config/mock.toml, config/mujoco.toml in
    /// the MuJoCo world, or config/fake-franka.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Mount the simulated camera on the hand at this true `T_ee_cam` (`hand_eye.json`, or a
    /// bare 4×4 JSON matrix) for the demonstration and the trials (the nominal mount
    /// otherwise).
    #[arg(long, value_name = "FILE")]
    sim_hand_eye: Option<PathBuf>,
    /// The calibration the demonstration records and the trials map `ΔT_cam` through (e.g.
    /// `calibrate`'s result; the true mount, known exactly, otherwise).
    #[arg(long, value_name = "FILE")]
    hand_eye: Option<PathBuf>,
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
    let world = WorldChoice::from(args.world);
    let controller_config = args.config.clone().unwrap_or_else(|| {
        PathBuf::from(match (arm, world) {
            (ArmChoice::Mock, WorldChoice::Sim) => "config/mock.toml",
            (ArmChoice::Mock, WorldChoice::Mujoco) => "config/mujoco.toml",
            (ArmChoice::FakeFranka, _) => "config/fake-franka.toml",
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
        world,
        physics_seed: args.physics_seed,
        seed: args.seed,
        out: args.out.clone(),
        controller_config,
        sequencer: args.sequencer.config()?,
        latency: args.sequencer.latency(),
        mount: mount(args)?,
        progress: true,
        log_state_every: args.sequencer.log.log_state_every(),
    };
    let report = run_trials(&options)?;
    print_report(&report, args.trials, &args.out);
    Ok(report.success_rate >= args.min_success)
}

/// The camera's true mount (`--sim-hand-eye`) and the calibration (`--hand-eye`, the truth
/// when not given).
fn mount(args: &TrialsArgs) -> anyhow::Result<Mount> {
    let truth = hand_eye_or_nominal(args.sim_hand_eye.as_deref())?;
    let calibration = match &args.hand_eye {
        Some(path) => HandEyeFile::load(path)?,
        None => truth,
    };
    Ok(Mount { truth, calibration })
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
