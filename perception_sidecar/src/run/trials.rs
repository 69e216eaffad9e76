//! Simulated trials: the teacher demonstrates a task once, a planner makes the plan, then for
//! each trial the objects are moved (±10 cm, ±30°) and the real two processes run the plan —
//! `rt_controller serve` as a child process, this process as the sidecar with the simulated
//! wrist camera — and the task's own check judges the world it leaves behind.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use osil_shared::demo::read_trajectory;
use osil_shared::se3::isometry_from_rows;
use rand::rngs::SmallRng;
use rand::SeedableRng;
use serde::Serialize;

use super::controller_process::{controller_binary, set, ControllerProcess};
use super::report::{write_figures, Percentiles};
use super::rig::{await_command, LatencyModel, Rig, SimRig};
use super::score::{AlignmentTruth, TrialScorer};
use super::sequencer::{run_plan, LoadedPlan, SequencerConfig, SubtaskOutcome, Update};
use crate::align::localizer_choice::{build_localizer, LocalizerKind};
use crate::link::SidecarLink;
use crate::planner::ground_truth::plan_from_ground_truth;
use crate::planner::offline::plan_offline;
use crate::sim::teacher::{demonstrate, robot_base, GroundTruth};
use crate::sim::{randomise, SimCamera, Task};
use osil_shared::ipc::Phase;

/// Which arm the controller drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ArmChoice {
    /// The in-process simulated Panda (virtual time by default).
    Mock,
    /// libfranka-rs against the wire-level fake Franka (always on the wall clock).
    FakeFranka,
}

/// Which planner turns the demo into the plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum PlannerChoice {
    /// The teacher's ground-truth segmentation (the reference).
    GroundTruth,
    /// The annotation-free offline planner.
    Offline,
}

/// Which clock the session runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ClockChoice {
    /// Virtual time granted over the link (mock arm only): fast and deterministic.
    Virtual,
    /// The wall clock: real latencies.
    Wall,
}

/// What to run.
#[derive(Debug, Clone)]
pub struct TrialsOptions {
    /// The task.
    pub task: Task,
    /// How many trials.
    pub trials: usize,
    /// The arm.
    pub arm: ArmChoice,
    /// The planner.
    pub planner: PlannerChoice,
    /// The clock.
    pub clock: ClockChoice,
    /// Seed of the demo, the scenes and the sensor noise.
    pub seed: u64,
    /// Output directory.
    pub out: PathBuf,
    /// The controller config the trials start from (its link instance, pacing and, for the
    /// full step, tracking gain are set per run).
    pub controller_config: PathBuf,
    /// The sequencer's settings.
    pub sequencer: SequencerConfig,
    /// Latencies modelled on the virtual clock.
    pub latency: LatencyModel,
    /// Show a progress bar.
    pub progress: bool,
}

/// One subtask of one trial, as `report.json` has it.
#[derive(Debug, Clone, Serialize)]
pub struct SubtaskReport {
    /// The plan's name.
    pub name: String,
    /// ΔT estimates made.
    pub iterations: usize,
    /// Distance of the aligned TCP from where the ground truth puts it (m).
    pub final_error_m: Option<f64>,
    /// Its rotation error (degrees).
    pub final_error_deg: Option<f64>,
    /// Whether the ALIGN loop converged.
    pub converged: bool,
    /// `‖ΔT_cam − I‖_F` per iteration.
    pub frobenius: Vec<f64>,
    /// Corrections the controller refused, by reason.
    pub refused: Vec<&'static str>,
    /// Per estimate, whether the target was cut off by the image border (a centring step).
    pub cut_off: Vec<bool>,
    /// Each ΔT estimate's error against the simulation's truth: [mm, degrees].
    pub estimate_errors: Vec<[f64; 2]>,
    /// Rig time aligning (s).
    pub align_s: f64,
    /// Rig time executing (s).
    pub execute_s: f64,
    /// Why it failed.
    pub failure: Option<String>,
}

/// One trial.
#[derive(Debug, Clone, Serialize)]
pub struct TrialReport {
    /// Its number (0-based).
    pub index: usize,
    /// The task's own check.
    pub success: bool,
    /// What the check measured.
    pub verdict: String,
    /// Subtasks attempted.
    pub subtasks: Vec<SubtaskReport>,
    /// Rig time of the trial (s).
    pub time_s: f64,
    /// Wall time of the trial (s).
    pub wall_s: f64,
}

/// The loop's latencies.
#[derive(Debug, Clone, Serialize)]
pub struct LatencyProfile {
    /// Which clock; on the virtual clock photon → motion is the modelled latency.
    pub clock: ClockChoice,
    /// The modelled latencies (virtual clock).
    pub modelled: Option<LatencyModel>,
    /// Wall time per perception stage (ms).
    pub stages_ms: StageLatency,
    /// Exposure → first cycle commanding toward the correction (ms).
    pub photon_to_motion_ms: Option<Percentiles>,
    /// Correction sent → first cycle commanding toward it, as the controller measured it
    /// (its `latency.json`, µs; wall clock only).
    pub correction_to_command_us: Option<serde_json::Value>,
}

/// Wall time per perception stage (ms).
#[derive(Debug, Clone, Serialize)]
pub struct StageLatency {
    /// Rendering (or grabbing) the frame.
    pub capture: Percentiles,
    /// Finding the target in it.
    pub localize: Percentiles,
    /// Sampling the live keypoints.
    pub keypoints: Percentiles,
    /// Their kd-tree and covariances.
    pub prepare: Percentiles,
    /// RANSAC hypotheses and GICP.
    pub register: Percentiles,
    /// Localise to registered, together.
    pub perception_total: Percentiles,
}

/// `report.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// The task.
    pub task: String,
    /// Successful trials / trials.
    pub success_rate: f64,
    /// ΔT estimates per subtask, over all subtasks attempted.
    pub mean_iterations: f64,
    /// Mean final alignment error (m) over scored subtasks.
    pub mean_final_error_m: f64,
    /// Mean final alignment error (degrees).
    pub mean_final_error_deg: f64,
    /// Largest final alignment error (m).
    pub max_final_error_m: f64,
    /// Largest final alignment error (degrees).
    pub max_final_error_deg: f64,
    /// The arm.
    pub arm: ArmChoice,
    /// The planner.
    pub planner: PlannerChoice,
    /// Which localiser found the targets in live frames.
    pub localizer: LocalizerKind,
    /// The correction update.
    pub update: Update,
    /// The controller's tracking gain.
    pub gain: f64,
    /// The seed.
    pub seed: u64,
    /// Wall time of all trials (s).
    pub wall_s: f64,
    /// Latencies.
    pub latency: LatencyProfile,
    /// Every trial.
    pub trials: Vec<TrialReport>,
}

/// Teaches the task into `out/demo` and plans it into `out/plan` (replacing what an earlier
/// run of this command left there, but never another recording).
fn prepare(options: &TrialsOptions) -> anyhow::Result<(PathBuf, PathBuf)> {
    let (demo, plan) = (options.out.join("demo"), options.out.join("plan"));
    for dir in [&demo, &plan] {
        if dir.exists() {
            let ours = dir.join("ground_truth.json").exists() || dir.join("evidence.json").exists();
            if !ours {
                bail!(
                    "{} exists and was not written by `trials`: choose another --out",
                    dir.display()
                );
            }
            std::fs::remove_dir_all(dir).with_context(|| format!("removing {}", dir.display()))?;
        }
    }
    demonstrate(options.task, &options.task.scene(), &demo, options.seed)
        .with_context(|| format!("teaching {} into {}", options.task.name(), demo.display()))?;
    match options.planner {
        PlannerChoice::GroundTruth => {
            plan_from_ground_truth(&demo, &plan)?;
        }
        PlannerChoice::Offline => {
            plan_offline(&demo, &plan, &indicatif::ProgressBar::hidden())?;
        }
    }
    Ok((demo, plan))
}

/// The controller config for this run.
fn controller_table(options: &TrialsOptions) -> anyhow::Result<(toml::Table, f64)> {
    let path = &options.controller_config;
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading the controller config {}", path.display()))?;
    let mut table: toml::Table = text
        .parse()
        .with_context(|| format!("{}: not TOML", path.display()))?;
    let instance = format!("trials-{}-{}", std::process::id(), options.seed);
    set(&mut table, &["link"], "instance", instance.into());
    let backend = match options.arm {
        ArmChoice::Mock => "mock",
        ArmChoice::FakeFranka => "fake-franka",
    };
    set(&mut table, &["arm"], "backend", backend.into());
    let pacing = match options.clock {
        ClockChoice::Virtual => "virtual",
        ClockChoice::Wall => "realtime",
    };
    set(&mut table, &["arm", "sim"], "pacing", pacing.into());
    if options.sequencer.update == Update::FullStep {
        set(&mut table, &["tracking"], "gain", 1.0.into());
    }
    let gain = table
        .get("tracking")
        .and_then(|t| t.get("gain"))
        .and_then(|g| g.as_float())
        .unwrap_or(0.5);
    Ok((table, gain))
}

/// Runs the trials and writes `report.json`, the figures and the latency profile into
/// `options.out`.
pub fn run_trials(options: &TrialsOptions) -> anyhow::Result<Report> {
    if options.arm == ArmChoice::FakeFranka && options.clock == ClockChoice::Virtual {
        bail!("--arm fake-franka runs on the wall clock: add --clock wall");
    }
    std::fs::create_dir_all(&options.out)
        .with_context(|| format!("creating {}", options.out.display()))?;
    let (demo, plan_dir) = prepare(options)?;
    let plan = LoadedPlan::load(&plan_dir)?;
    let truth: GroundTruth =
        serde_json::from_str(&std::fs::read_to_string(demo.join("ground_truth.json"))?)?;
    let trajectory = read_trajectory(&demo.join("trajectory.csv"))?.samples;
    let home = trajectory.first().context("the demo has no samples")?;
    let base = robot_base();
    let truths: Vec<AlignmentTruth> = plan
        .plan
        .subtasks
        .iter()
        .zip(&truth.subtasks)
        .map(|(p, t)| {
            Ok(AlignmentTruth {
                target: t.target.clone(),
                demo_target: isometry_from_rows(&t.target_pose)?,
                demo_tcp: base * trajectory[p.keyframe as usize].pose,
            })
        })
        .collect::<anyhow::Result<_>>()?;

    let (table, gain) = controller_table(options)?;
    let controller = ControllerProcess::start(
        &controller_binary()?,
        &table,
        &options.out,
        options.clock == ClockChoice::Wall,
    )?;
    let mut link = SidecarLink::connect(&controller.instance)?;
    link.wait_for_controller(std::time::Duration::from_secs(20))
        .with_context(|| {
            format!(
                "the controller did not come up; its log:\n{}",
                controller.log_text()
            )
        })?;

    let bar = if options.progress {
        ProgressBar::new(options.trials as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} trials, {msg} ({elapsed})")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(options.task.name());
    let started = Instant::now();
    let mut trials = Vec::new();
    let mut iterations = Vec::new();
    let mut trace = Vec::new();
    let mut successes = 0;
    let localizer = build_localizer(&options.sequencer.align)?;
    for index in 0..options.trials {
        let trial_seed = options.seed.wrapping_mul(1_000).wrapping_add(index as u64);
        let mut rng = SmallRng::seed_from_u64(trial_seed);
        let world = randomise(&options.task.scene(), 0.10, 30f64.to_radians(), &mut rng);
        let wall = Instant::now();
        let state = link
            .latest_state()
            .context("no robot state from the controller")?;
        let camera = SimCamera::new(world, &state, trial_seed);
        let mut rig = match options.clock {
            ClockChoice::Virtual => SimRig::on_virtual_clock(camera, state, options.latency),
            ClockChoice::Wall => SimRig::on_wall_clock(camera, state),
        };
        if index == 0 {
            rig.trace_into(Vec::new());
        }
        rig.judge_with(TrialScorer::new(truths.clone()));
        let t0 = rig.now_ns();
        go_home(&mut rig, &mut link, &home.pose, home.gripper_width_m)?;
        let sequencer = SequencerConfig {
            save_frames: options
                .sequencer
                .save_frames
                .as_ref()
                .map(|dir| dir.join(format!("trial_{index}"))),
            overview_pose: Some(home.pose),
            ..options.sequencer.clone()
        };
        let outcomes = run_plan(&plan, &mut rig, &mut link, &sequencer, localizer.as_ref())?;
        let verdict = options
            .task
            .check(rig.camera().world(), rig.camera().physics());
        let complete = outcomes.len() == plan.plan.subtasks.len()
            && outcomes.iter().all(|o| o.failure.is_none());
        let success = complete && verdict.success;
        successes += usize::from(success);
        let scores = rig.scores().cloned().expect("judged above");
        let subtasks = outcomes
            .iter()
            .enumerate()
            .map(|(k, o)| subtask_report(o, scores.aligned[k], &scores.estimates[k]))
            .collect::<Vec<_>>();
        iterations.extend(outcomes.iter().flat_map(|o| o.iterations.clone()));
        if index == 0 {
            trace = rig.take_trace();
        }
        trials.push(TrialReport {
            index,
            success,
            verdict: verdict.detail,
            subtasks,
            time_s: (rig.now_ns() - t0) as f64 / 1e9,
            wall_s: wall.elapsed().as_secs_f64(),
        });
        bar.set_message(format!("{successes}/{} succeeded", index + 1));
        bar.inc(1);
    }
    bar.finish();
    drop(link);
    let profile_dir = options.out.join("controller_profile");
    let _ = controller.stop();
    let correction_to_command_us = (options.clock == ClockChoice::Wall)
        .then(|| read_correction_to_command(&profile_dir.join("latency.json")))
        .flatten();
    let report = assemble(
        options,
        gain,
        trials,
        &iterations,
        correction_to_command_us,
        started.elapsed().as_secs_f64(),
    );
    std::fs::write(
        options.out.join("report.json"),
        serde_json::to_string_pretty(&report)?,
    )
    .with_context(|| format!("writing {}", options.out.join("report.json").display()))?;
    write_figures(&options.out, &report, &trace)?;
    Ok(report)
}

/// Opens the gripper and moves to the demo's start pose.
fn go_home(
    rig: &mut SimRig,
    link: &mut SidecarLink,
    pose: &nalgebra::Isometry3<f64>,
    width_m: f64,
) -> anyhow::Result<()> {
    let seq = link.gripper(0, width_m, false)?;
    if let Err(f) = await_command(rig, link, seq, &[Phase::Done], 30_000_000_000)? {
        bail!("opening the gripper: {f:?}");
    }
    let seq = link.goto(0, pose)?;
    if let Err(f) = await_command(rig, link, seq, &[Phase::Done], 30_000_000_000)? {
        bail!("moving home: {f:?}");
    }
    Ok(())
}

fn subtask_report(
    o: &SubtaskOutcome,
    score: Option<(f64, f64)>,
    estimates: &[(f64, f64)],
) -> SubtaskReport {
    SubtaskReport {
        name: o.name.clone(),
        iterations: o.iterations.len(),
        final_error_m: score.map(|s| s.0),
        final_error_deg: score.map(|s| s.1),
        converged: o.converged,
        frobenius: o.iterations.iter().map(|i| i.frobenius).collect(),
        refused: o.iterations.iter().filter_map(|i| i.refused).collect(),
        cut_off: o.iterations.iter().map(|i| i.cut_off).collect(),
        estimate_errors: estimates.iter().map(|&(m, deg)| [m * 1e3, deg]).collect(),
        align_s: o.align_s,
        execute_s: o.execute_s,
        failure: o.failure.as_ref().map(|f| f.to_string()),
    }
}

fn read_correction_to_command(path: &Path) -> Option<serde_json::Value> {
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()?;
    report.get("ipc")?.get("correction_to_command_us").cloned()
}

fn assemble(
    options: &TrialsOptions,
    gain: f64,
    trials: Vec<TrialReport>,
    iterations: &[super::sequencer::Iteration],
    correction_to_command_us: Option<serde_json::Value>,
    wall_s: f64,
) -> Report {
    let subtasks: Vec<&SubtaskReport> = trials.iter().flat_map(|t| &t.subtasks).collect();
    let mean = |v: &[f64]| {
        if v.is_empty() {
            0.0
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let counts: Vec<f64> = subtasks.iter().map(|s| s.iterations as f64).collect();
    let errors_m: Vec<f64> = subtasks.iter().filter_map(|s| s.final_error_m).collect();
    let errors_deg: Vec<f64> = subtasks.iter().filter_map(|s| s.final_error_deg).collect();
    let stage = |f: &dyn Fn(&super::sequencer::Iteration) -> f64| {
        Percentiles::of(&iterations.iter().map(f).collect::<Vec<_>>())
    };
    let photon: Vec<f64> = iterations
        .iter()
        .filter_map(|i| i.photon_to_motion_ms)
        .collect();
    Report {
        task: options.task.name().into(),
        success_rate: trials.iter().filter(|t| t.success).count() as f64
            / trials.len().max(1) as f64,
        mean_iterations: mean(&counts),
        mean_final_error_m: mean(&errors_m),
        mean_final_error_deg: mean(&errors_deg),
        max_final_error_m: errors_m.iter().copied().fold(0.0, f64::max),
        max_final_error_deg: errors_deg.iter().copied().fold(0.0, f64::max),
        arm: options.arm,
        planner: options.planner,
        localizer: options.sequencer.align.localizer.kind,
        update: options.sequencer.update,
        gain: if options.sequencer.update == Update::FullStep {
            1.0
        } else {
            gain
        },
        seed: options.seed,
        wall_s,
        latency: LatencyProfile {
            clock: options.clock,
            modelled: (options.clock == ClockChoice::Virtual).then_some(options.latency),
            stages_ms: StageLatency {
                capture: stage(&|i| i.capture_ms),
                localize: stage(&|i| i.stages.localize),
                keypoints: stage(&|i| i.stages.keypoints),
                prepare: stage(&|i| i.stages.prepare),
                register: stage(&|i| i.stages.register),
                perception_total: stage(&|i| i.stages.total),
            },
            photon_to_motion_ms: (!photon.is_empty()).then(|| Percentiles::of(&photon)),
            correction_to_command_us,
        },
        trials,
    }
}
