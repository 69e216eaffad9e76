//! `rt_controller`: the 1 kHz Franka controller's command line.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::Ordering;

use anyhow::Context;
use clap::{Parser, Subcommand};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use osil_shared::config::{load_toml, ControllerConfig};
use osil_shared::demo::read_trajectory;
use osil_shared::tunnel::TunnelProcess;
use rt_controller::control::Job;
use rt_controller::motion::replay::ReplayPlan;
use rt_controller::session::{run_job, serve, RunOptions, RunOutcome};

/// The osil real-time controller: drives a Franka (or the mock arm, or libfranka-rs against
/// the fake Franka) at 1 kHz with jerk-limited Cartesian motion, and reports its latency.
#[derive(Parser)]
#[command(version)]
struct Cli {
    /// Controller configuration (e.g. config/mock.toml).
    #[arg(long)]
    config: PathBuf,
    /// Also write latency.json and latency.png into this directory at the end of the run.
    #[arg(long, value_name = "DIR")]
    profile: Option<PathBuf>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Replay a demonstration (a demo directory's trajectory.csv, or a CSV file) as relative
    /// motions from the arm's current pose, with its gripper widths and timing.
    Replay {
        /// Demo directory or trajectory.csv.
        path: PathBuf,
    },
    /// Move the TCP to X Y Z (m, base frame), keeping the orientation unless --rotate-deg is
    /// given; with --relative, X Y Z is an offset from the current position.
    Goto {
        /// Position or offset (m).
        #[arg(num_args = 3, allow_negative_numbers = true, value_names = ["X", "Y", "Z"])]
        xyz: Vec<f64>,
        /// Treat X Y Z as an offset from the current position.
        #[arg(long)]
        relative: bool,
        /// Also rotate by these angles about the base x, y, z axes (degrees).
        #[arg(long, num_args = 3, allow_negative_numbers = true, value_names = ["RX", "RY", "RZ"])]
        rotate_deg: Option<Vec<f64>>,
    },
    /// Hold the current pose (Ctrl-C to end early).
    Hold {
        /// How long (s).
        #[arg(long, default_value_t = 5.0)]
        seconds: f64,
    },
    /// Track a 2 cm circle for N seconds and write DIR/latency.json and DIR/latency.png.
    Profile {
        /// How long (s).
        #[arg(long)]
        seconds: f64,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
    },
    /// Serve the perception sidecar over the iceoryx2 link (services osil/<link.instance>/…)
    /// until Ctrl-C: hold the arm, carry out its commands, track its ΔT corrections, publish
    /// the robot state every cycle, brake and hold when its heartbeat stops.
    Serve {
        /// Also run the busy-polling echo port that `perception_sidecar bench-link` measures.
        #[arg(long)]
        echo: bool,
    },
    /// Record mode, until Ctrl-C: only read the arm (guide it by hand) and publish its state
    /// and the gripper width on the link for `perception_sidecar record`; no command the link
    /// carries can move it.
    Record,
    /// Serve the wire-level fake Franka (the arm on TCP 1337, the Hand on 1338) until Ctrl-C.
    #[cfg(feature = "sim")]
    FakeFranka {
        /// Loopback address to bind.
        #[arg(long, default_value = "127.0.0.1")]
        bind: String,
        /// FCI protocol: 5 (Panda, libfranka 0.9) or 10 (FR3 on system ≥ 5.9, libfranka
        /// 0.18–0.21); default `[arm.fake_franka] protocol` of the config.
        #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(["5", "10"]))]
        protocol: Option<String>,
    },
    /// Validate the configuration and print it.
    CheckConfig,
}

/// Builds the run's job once the arm's start state is known.
type JobBuilder = Box<dyn FnOnce(&rt_controller::arm::ArmState) -> Job>;

fn replay_job(path: &Path, config: &ControllerConfig) -> anyhow::Result<Job> {
    let csv = if path.is_dir() {
        path.join("trajectory.csv")
    } else {
        path.to_path_buf()
    };
    let trajectory = read_trajectory(&csv)?;
    if trajectory.truncated_tail {
        tracing::warn!(
            "{}: the last line was cut off mid-write and is skipped",
            csv.display()
        );
    }
    let plan = ReplayPlan::from_samples(&trajectory.samples, &config.limits)
        .with_context(|| format!("{}", csv.display()))?;
    println!(
        "replay: {} waypoints, demo {:.2} s, executed in {:.2} s, {} gripper events",
        plan.len(),
        plan.demo_duration_s(),
        plan.duration_s(),
        plan.gripper_events().len()
    );
    Ok(Job::Replay { plan })
}

fn goto_pose(
    start: &Isometry3<f64>,
    xyz: &[f64],
    relative: bool,
    rotate_deg: Option<&[f64]>,
) -> Isometry3<f64> {
    let v = Vector3::new(xyz[0], xyz[1], xyz[2]);
    let position = if relative {
        start.translation.vector + v
    } else {
        v
    };
    let rotation = rotate_deg.map_or(UnitQuaternion::identity(), |r| {
        UnitQuaternion::from_euler_angles(r[0].to_radians(), r[1].to_radians(), r[2].to_radians())
    }) * start.rotation;
    Isometry3::from_parts(Translation3::from(position), rotation)
}

fn print_outcome(outcome: &RunOutcome) {
    for w in &outcome.rt.warnings {
        eprintln!("warning: {w}");
    }
    let p = outcome.end.pose.translation.vector;
    println!(
        "{}: {} cycles; final TCP [{:.4}, {:.4}, {:.4}] m; targets accepted {} rejected {}; gripper requests {}",
        outcome.backend,
        outcome.stats.cycles,
        p.x,
        p.y,
        p.z,
        outcome.stats.targets_accepted,
        outcome.stats.targets_rejected,
        outcome.stats.gripper_requests
    );
    if outcome.gripper_failures > 0 {
        eprintln!(
            "warning: {} gripper motions failed",
            outcome.gripper_failures
        );
    }
    println!("{}", outcome.report);
    if let Some(e) = &outcome.error {
        eprintln!(
            "error: {e}{}",
            if outcome.recovered {
                " (automatic error recovery done; holding)"
            } else {
                ""
            }
        );
    }
}

/// Exits with the job's truth: prints why it failed (if the arm's error was not already
/// printed) and returns whether it was done.
fn judge(outcome: &RunOutcome, stop_ends_job: bool) -> bool {
    match outcome.failure(stop_ends_job) {
        None => true,
        Some(why) => {
            if outcome.error.is_none() {
                eprintln!("error: {why}");
            }
            false
        }
    }
}

#[cfg(feature = "sim")]
fn serve_fake(config: &ControllerConfig, bind: &str, protocol: Option<u16>) -> anyhow::Result<()> {
    use osil_fake_robot::fci::FakeFranka;
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.store(true, Ordering::Release))
        .context("installing the Ctrl-C handler")?;
    let fake_config = osil_shared::config::FakeFrankaConfig {
        bind: bind.into(),
        server_version: protocol.unwrap_or(config.arm.fake_franka.server_version),
        ..config.arm.fake_franka.clone()
    };
    let sim = rt_controller::arm::simulated_panda(config, true)?;
    let fake = FakeFranka::serving(&fake_config, sim)
        .with_context(|| format!("binding {bind}:1337 and :1338"))?;
    println!(
        "fake Franka (protocol {}{}) on {}:1337, its Hand on :1338; Ctrl-C to stop",
        fake_config.server_version,
        if fake_config.lockstep {
            ", lock-step"
        } else {
            ""
        },
        fake.address()
    );
    while !stop.load(Ordering::Acquire) {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    println!("{:?}", fake.stats());
    Ok(())
}

/// `serve`: until Ctrl-C; false when the arm failed.
fn serve_link(config: &ControllerConfig, options: &RunOptions, echo: bool) -> anyhow::Result<bool> {
    stop_on_ctrl_c(options)?;
    println!(
        "serving osil/{} on the {:?} arm; Ctrl-C to stop",
        config.link.instance, config.arm.backend
    );
    let _tunnel = start_tunnel(config)?;
    let outcome = serve(config, options, echo)?;
    print_outcome(&outcome);
    Ok(outcome.error.is_none())
}

/// With `[link] remote`: this host's tunnel to the sidecar's (stopped when dropped), started
/// before any real-time thread, so it never inherits their scheduling.
fn start_tunnel(config: &ControllerConfig) -> anyhow::Result<Option<TunnelProcess>> {
    let tunnel = TunnelProcess::start(&config.link)?;
    if let (Some(tunnel), Some(remote)) = (&tunnel, &config.link.remote) {
        println!(
            "tunnel (pid {}) listening on {}, to the sidecar's at {remote}",
            tunnel.id(),
            config.link.listen
        );
    }
    Ok(tunnel)
}

/// `record`: the arm's state published until Ctrl-C.
fn record(config: &ControllerConfig, options: &RunOptions) -> anyhow::Result<bool> {
    stop_on_ctrl_c(options)?;
    println!(
        "recording: publishing the {:?} arm's state on osil/{} (read only); Ctrl-C to stop",
        config.arm.backend, config.link.instance
    );
    let _tunnel = start_tunnel(config)?;
    let summary = rt_controller::guided::record(config, &options.stop)?;
    println!(
        "published {} robot states ({} failed gripper readings)",
        summary.states, summary.gripper_failures
    );
    Ok(true)
}

fn run(cli: Cli) -> anyhow::Result<bool> {
    let config: ControllerConfig = load_toml(&cli.config)?;
    let mut options = RunOptions {
        profile_dir: cli.profile.clone(),
        ..Default::default()
    };
    // A hold is ended early by Ctrl-C by design; every other job is then interrupted.
    let stop_ends_job = matches!(cli.command, Command::Hold { .. });
    let job_for: JobBuilder = match cli.command {
        Command::CheckConfig => {
            println!("{}: ok\n{config:#?}", cli.config.display());
            return Ok(true);
        }
        #[cfg(feature = "sim")]
        Command::FakeFranka { bind, protocol } => {
            let protocol = protocol.map(|p| p.parse().expect("clap allows only 5 and 10"));
            serve_fake(&config, &bind, protocol)?;
            return Ok(true);
        }
        Command::Serve { echo } => return serve_link(&config, &options, echo),
        Command::Record => return record(&config, &options),
        Command::Replay { path } => {
            let job = replay_job(&path, &config)?;
            Box::new(move |_| job)
        }
        Command::Goto {
            xyz,
            relative,
            rotate_deg,
        } => Box::new(move |s| Job::GoTo {
            pose: goto_pose(&s.commanded, &xyz, relative, rotate_deg.as_deref()),
        }),
        Command::Hold { seconds } => Box::new(move |_| Job::Hold { seconds }),
        Command::Profile { seconds, out } => {
            options.profile_dir = Some(out);
            let plan = ReplayPlan::circle(0.02, 2.0, seconds, &config.limits)?;
            Box::new(move |_| Job::Replay { plan })
        }
    };
    stop_on_ctrl_c(&options)?;
    let outcome = run_job(&config, job_for, &options)?;
    print_outcome(&outcome);
    if let Some(dir) = &options.profile_dir {
        println!("wrote {}/latency.json and latency.png", dir.display());
    }
    Ok(judge(&outcome, stop_ends_job))
}

/// Ctrl-C sets `options.stop`: the run brakes and ends.
fn stop_on_ctrl_c(options: &RunOptions) -> anyhow::Result<()> {
    let flag = options.stop.clone();
    ctrlc::set_handler(move || flag.store(true, Ordering::Release))
        .context("installing the Ctrl-C handler")
}

fn main() -> ExitCode {
    osil_shared::cli::restore_sigpipe();
    tracing_subscriber::fmt()
        // Warnings (a reflex recovered, a Hand that does not answer) show unless RUST_LOG says
        // otherwise.
        .with_env_filter(
            tracing_subscriber::EnvFilter::builder()
                .with_default_directive(tracing::level_filters::LevelFilter::WARN.into())
                .from_env_lossy(),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    match run(cli) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
