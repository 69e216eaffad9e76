//! `perception_sidecar teach`: the simulated teacher demonstrates a task once.

use std::path::PathBuf;
use std::time::Instant;

use osil_sim::teacher::demonstrate;
use perception_sidecar::eval::options::WorldChoice;

use crate::args::{task_named, WorldArg};

/// `teach`'s arguments.
#[derive(clap::Args)]
pub struct TeachArgs {
    /// The task.
    #[arg(long)]
    task: String,
    /// The demo directory to create (must not hold a recording yet).
    #[arg(long)]
    out: PathBuf,
    /// Seed of the teacher's imperfections and the sensor noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// sim (osil-sim's kinematic world) or mujoco (MuJoCo's contact physics: the teacher
    /// performs through the controller on the MuJoCo Panda; a build with the `mujoco`
    /// feature).
    #[arg(long, value_enum, default_value_t = WorldArg::Sim)]
    world: WorldArg,
    /// The controller config the MuJoCo world's controller starts from.
    #[arg(long, default_value = "config/mujoco.toml")]
    config: PathBuf,
}

/// Records the demonstration and prints its subtasks; fails if the teacher's own attempt
/// fails the task's check.
pub fn run(args: &TeachArgs) -> anyhow::Result<()> {
    let task = task_named(&args.task)?;
    let t0 = Instant::now();
    let (truth, verdict) = match WorldChoice::from(args.world) {
        WorldChoice::Sim => demonstrate(task, &task.scene(), &args.out, args.seed)?,
        WorldChoice::Mujoco => in_mujoco(task, args)?,
    };
    let frames = truth.subtasks.last().map_or(0, |s| s.end_frame + 1);
    println!(
        "{}: {frames} frames in {} ({:.1} s); task {}: {}",
        task.name(),
        args.out.display(),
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

/// The demonstration in the MuJoCo world, through a controller started from `--config` on the
/// virtual clock.
#[cfg(feature = "mujoco")]
fn in_mujoco(
    task: osil_sim::Task,
    args: &TeachArgs,
) -> anyhow::Result<(osil_sim::teacher::GroundTruth, osil_sim::Verdict)> {
    use perception_sidecar::eval::options::{ArmChoice, ClockChoice};
    let instance = format!("teach-{}", std::process::id());
    let table = perception_sidecar::eval::trials::serve_table(
        &args.config,
        ArmChoice::Mock,
        ClockChoice::Virtual,
        &instance,
    )?;
    let mount = osil_sim::teacher::Mount::nominal();
    Ok(perception_sidecar::eval::mujoco::teacher::demonstrate(
        task,
        &task.scene(),
        &args.out,
        args.seed,
        &mount,
        &table,
        &instance,
    )?)
}

/// Without the MuJoCo world, `--world mujoco` is refused by name.
#[cfg(not(feature = "mujoco"))]
fn in_mujoco(
    _task: osil_sim::Task,
    _args: &TeachArgs,
) -> anyhow::Result<(osil_sim::teacher::GroundTruth, osil_sim::Verdict)> {
    Err(perception_sidecar::eval::trials::no_mujoco().into())
}
