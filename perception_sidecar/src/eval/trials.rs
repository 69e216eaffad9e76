//! Simulated trials: the teacher demonstrates a task once, a planner makes the plan, then for
//! each trial the objects are moved (±10 cm, ±30°) and the real two processes run the plan —
//! `rt_controller serve` as a child process, this process as the sidecar with the simulated
//! wrist camera — and the task's own check judges the world it leaves behind.

use std::path::{Path, PathBuf};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::Isometry3;
use osil_shared::config::{load_toml, ControllerConfig};
use osil_shared::demo::{read_trajectory, DemoSample, TrajectoryError};
use osil_shared::file_error::FileError;
use osil_shared::ipc::{Phase, Reason};
use osil_shared::se3::isometry_from_rows;
use osil_sim::camera::robot_base;
use osil_sim::ground_truth::{plan_from_ground_truth, read_truth};
use osil_sim::score::{AlignmentTruth, TrialScorer};
use osil_sim::teacher::demonstrate_mounted;
use osil_sim::{trial_scene, SimCamera};
use rand::rngs::SmallRng;
use rand::SeedableRng;

pub use super::error::TrialsError;
use super::judged::{Judged, SimWorld, TraceSample};
use super::lagged_camera::LaggedCamera;
use super::options::{
    ArmChoice, ClockChoice, PlannerChoice, RigChoice, TrialsOptions, WorldChoice,
};
use super::report::{
    assemble, read_correction_to_command, subtask_report, write_figures, Collected, RefusedDemo,
    Report, TrialReport,
};
use super::serving::serve;
use super::sim_rig::SimRig;
use crate::controller_process::{read_table, set};
use crate::link::SidecarLink;
use crate::localize::TargetLocalizer;
use crate::plan_dir::{LoadedPlan, PlanDirError};
use crate::planner::offline::plan_offline;
use crate::run::latency::latency_json;
use crate::run::live_rig::LiveRig;
use crate::run::rig::{await_command, move_to, CommandFailure, Rig, RigError};
use crate::run::{run_plan, Iteration, SequencerConfig, SubtaskOutcome, Update};
use crate::runlog::{LogSink, LoggedRun};

/// How long the controller may take to open the gripper or move home before a trial (ns).
const HOME_TIMEOUT_NS: u64 = 30_000_000_000;

/// Teaches the task with `seed` into its demo directory and plans it into its plan directory
/// (`out/demo`, `out/plan` for a single demonstration, else under `out/demos/<seed>/`),
/// replacing what an earlier run of this command left there, but never another recording.
/// In the MuJoCo world the teacher performs through a controller of its own, started from
/// `table`.
fn prepare(
    options: &TrialsOptions,
    seed: u64,
    table: &toml::Table,
) -> Result<(PathBuf, PathBuf), TrialsError> {
    let base = if options.demos == 1 {
        options.out.clone()
    } else {
        options.out.join("demos").join(seed.to_string())
    };
    let (demo, plan) = (base.join("demo"), base.join("plan"));
    for dir in [&demo, &plan] {
        if dir.exists() {
            let ours = dir.join("ground_truth.json").exists() || dir.join("evidence.json").exists();
            if !ours {
                return Err(TrialsError::NotOurs(dir.clone()));
            }
            std::fs::remove_dir_all(dir).map_err(|e| FileError::new(dir, e))?;
        }
    }
    teach(options, seed, table, &demo)?;
    let draft = match options.planner {
        PlannerChoice::GroundTruth => plan_from_ground_truth(&demo)?,
        PlannerChoice::Offline => plan_offline(&demo, &ProgressBar::hidden())?,
    };
    crate::plan_dir::write(&plan, &draft)?;
    // A plan that leaves the workspace or the hand's opening is refused here, not at every
    // trial.
    let config: ControllerConfig = load_toml(&options.controller_config)?;
    draft
        .plan
        .check_rig(&config)
        .map_err(|why| TrialsError::Unworkable {
            plan: plan.clone(),
            why,
        })?;
    Ok((demo, plan))
}

/// The teacher demonstrates the task with `seed` into `demo`, in the options' world; a
/// demonstration that fails the task's own check is refused.
fn teach(
    options: &TrialsOptions,
    seed: u64,
    table: &toml::Table,
    demo: &Path,
) -> Result<(), TrialsError> {
    let scene = options.task.scene();
    let (_, verdict) = match options.world {
        WorldChoice::Sim => demonstrate_mounted(options.task, &scene, demo, seed, &options.mount)
            .map_err(|source| TrialsError::Teach {
            task: options.task.name(),
            dir: demo.to_path_buf(),
            source,
        })?,
        #[cfg(feature = "mujoco")]
        WorldChoice::Mujoco => {
            // The demonstration is offline, whatever arm the trials run on: the mock arm on
            // the virtual clock, with the run's controller config.
            let instance = format!("{}-teach{seed}", instance_of(table));
            let arm = ArmChoice::Mock;
            let teacher = serve_table(
                &options.controller_config,
                arm,
                ClockChoice::Virtual,
                &instance,
            )?;
            super::mujoco::teacher::demonstrate(
                options.task,
                &scene,
                demo,
                seed,
                &options.mount,
                &teacher,
                &instance,
            )?
        }
        #[cfg(not(feature = "mujoco"))]
        WorldChoice::Mujoco => {
            let _ = table;
            return Err(no_mujoco());
        }
    };
    if options.world == WorldChoice::Mujoco && !verdict.success {
        return Err(TrialsError::Taught {
            task: options.task.name(),
            why: format!(
                "the teacher's own demonstration failed the task's check: {}",
                verdict.detail
            ),
        });
    }
    Ok(())
}

/// The refusal of `--world mujoco` by a build without the MuJoCo world.
#[cfg(not(feature = "mujoco"))]
pub fn no_mujoco() -> TrialsError {
    TrialsError::Options(
        "--world mujoco needs perception_sidecar and rt_controller built with the `mujoco` feature: bash scripts/with_mujoco.sh cargo build --release --features mujoco",
    )
}

/// The link instance a controller config names.
#[cfg(feature = "mujoco")]
fn instance_of(table: &toml::Table) -> String {
    table
        .get("link")
        .and_then(|l| l.get("instance"))
        .and_then(|i| i.as_str())
        .unwrap_or("default")
        .to_string()
}

/// The controller config at `config` made to serve `arm` on `clock` (the mock paced by the
/// virtual clock or the wall clock) on link instance `instance`.
pub fn serve_table(
    config: &Path,
    arm: ArmChoice,
    clock: ClockChoice,
    instance: &str,
) -> Result<toml::Table, TrialsError> {
    let mut table = read_table(config)?;
    set(&mut table, &["link"], "instance", instance.into());
    let backend = match arm {
        ArmChoice::Mock => "mock",
        ArmChoice::FakeFranka => "fake-franka",
    };
    set(&mut table, &["arm"], "backend", backend.into());
    let pacing = match clock {
        ClockChoice::Virtual => "virtual",
        ClockChoice::Wall => "realtime",
    };
    set(&mut table, &["arm", "sim"], "pacing", pacing.into());
    Ok(table)
}

/// The controller config for this run, and its tracking gain.
fn controller_table(options: &TrialsOptions) -> Result<(toml::Table, f64), TrialsError> {
    let instance = format!("trials-{}-{}", std::process::id(), options.seed);
    let mut table = serve_table(
        &options.controller_config,
        options.arm,
        options.clock,
        &instance,
    )?;
    if options.sequencer.update == Update::FullStep {
        set(&mut table, &["tracking"], "gain", 1.0.into());
    }
    // A reflex fails its trial, not the run: the controller recovers (Franka's automatic error
    // recovery) and holds, so the next trial starts from where the arm stopped.
    let trials = (options.trials * options.demos.max(1)) as i64;
    set(&mut table, &["recovery"], "on_reflex", "recover".into());
    set(&mut table, &["recovery"], "max_recoveries", trials.into());
    let gain = table
        .get("tracking")
        .and_then(|t| t.get("gain"))
        .and_then(|g| g.as_float())
        .unwrap_or(0.5);
    Ok((table, gain))
}

/// What every trial of a run shares: the plan, the truth to judge alignments by, the demo's
/// start, the localiser.
struct Setup {
    plan: LoadedPlan,
    truths: Vec<AlignmentTruth>,
    home: DemoSample,
    localizer: Box<dyn TargetLocalizer>,
    /// The controller's correction age limit (ms): the live rig uses no older frame.
    max_age_ms: f64,
}

impl Setup {
    /// Reads the plan and, from the demo's ground truth, where each alignment should end.
    fn new(
        demo: &Path,
        plan_dir: &Path,
        options: &TrialsOptions,
        max_age_ms: f64,
    ) -> Result<Self, TrialsError> {
        let plan = LoadedPlan::load(plan_dir)?;
        let truth = read_truth(demo)?;
        let csv = demo.join("trajectory.csv");
        let trajectory = read_trajectory(&csv)?.samples;
        let home = *trajectory
            .first()
            .ok_or(TrajectoryError::Empty { file: csv })?;
        let base = robot_base();
        let truths = plan
            .plan
            .subtasks
            .iter()
            .zip(&truth.subtasks)
            .map(|(p, t)| {
                let demo_target = isometry_from_rows(&t.target_pose).map_err(|e| {
                    let file = demo.join("ground_truth.json");
                    FileError::new(&file, format!("{}: target_pose: {e}", t.name))
                })?;
                Ok(AlignmentTruth {
                    target: t.target.clone(),
                    demo_target,
                    demo_tcp: base * trajectory[p.keyframe as usize].pose,
                })
            })
            .collect::<Result<_, TrialsError>>()?;
        Ok(Self {
            plan,
            truths,
            home,
            localizer: options.sequencer.align.build_localizer()?,
            max_age_ms,
        })
    }
}

/// Runs the trials and writes `report.json`, the figures and the latency profile into
/// `options.out`.
///
/// Long because it is the trials' driver in four numbered steps (check, start the controller,
/// teach, plan and try each demonstration, report), each a few calls into this module.
pub fn run_trials(options: &TrialsOptions) -> Result<Report, TrialsError> {
    // 1. Check the options.
    if options.arm == ArmChoice::FakeFranka && options.clock == ClockChoice::Virtual {
        return Err(TrialsError::Options(
            "--arm fake-franka runs on the wall clock: add --clock wall",
        ));
    }
    if options.rig == RigChoice::Live && options.clock == ClockChoice::Virtual {
        return Err(TrialsError::Options(
            "--rig live runs on the wall clock: add --clock wall",
        ));
    }
    if options.demos == 0 || options.trials == 0 {
        return Err(TrialsError::Options(
            "--demos and --trials must be at least 1",
        ));
    }
    if options.world == WorldChoice::Mujoco && options.rig == RigChoice::Live {
        return Err(TrialsError::Options(
            "--world mujoco runs on the simulated rig: drop --rig live",
        ));
    }
    #[cfg(not(feature = "mujoco"))]
    if options.world == WorldChoice::Mujoco {
        return Err(no_mujoco());
    }
    if options.physics_seed.is_some() && options.world != WorldChoice::Mujoco {
        return Err(TrialsError::Options(
            "--physics-seed draws the MuJoCo world's physical parameters: add --world mujoco",
        ));
    }
    std::fs::create_dir_all(&options.out).map_err(|e| FileError::new(&options.out, e))?;
    // 2. Start the controller and connect: osil-sim's trials share one; in the MuJoCo world
    //    the physics is the controller's arm, and every trial brings up its own.
    let (table, gain) = controller_table(options)?;
    let max_age_ms = table
        .get("tracking")
        .and_then(|t| t.get("max_age_ms"))
        .and_then(|a| a.as_float().or_else(|| a.as_integer().map(|i| i as f64)))
        .unwrap_or(osil_shared::config::TrackingConfig::default().max_age_ms);
    let mut shared = match options.world {
        WorldChoice::Sim => Some(serve(
            &table,
            &options.out,
            options.clock == ClockChoice::Wall,
        )?),
        WorldChoice::Mujoco => None,
    };
    // 3. Each demonstration taught, planned and tried, one after the other on the same
    //    controller; with several, one the planner refuses is a result, not an error.
    let bar = progress_bar(options);
    let started = Instant::now();
    let mut collected = Collected::default();
    for d in 0..options.demos {
        let seed = options.seed + d as u64;
        let prepared = prepare(options, seed, &table)
            .and_then(|(demo, plan)| Setup::new(&demo, &plan, options, max_age_ms));
        match prepared {
            Ok(setup) => {
                let link = shared.as_mut().map(|(_, link)| link);
                let stage = Stage {
                    link,
                    table: &table,
                };
                run_demo(seed, &setup, stage, options, &bar, &mut collected)?
            }
            Err(
                e @ (TrialsError::Plan(_)
                | TrialsError::Unworkable { .. }
                | TrialsError::PlanDir(PlanDirError::Keyframe { .. })
                | TrialsError::Teach { .. }
                | TrialsError::Taught { .. }
                | TrialsError::Truth(_)),
            ) if options.demos > 1 => {
                bar.inc(options.trials as u64);
                collected.refused.push(RefusedDemo {
                    seed,
                    why: e.to_string(),
                });
            }
            Err(e) => return Err(e),
        }
    }
    bar.finish();
    // 4. Stop the controller; write the report and its figures.
    let correction_to_command_us = shared.and_then(|(controller, link)| {
        drop(link);
        let _ = controller.stop();
        let profile = options.out.join("controller_profile").join("latency.json");
        (options.clock == ClockChoice::Wall)
            .then(|| read_correction_to_command(&profile))
            .flatten()
    });
    let wall_s = started.elapsed().as_secs_f64();
    let report = assemble(options, gain, &collected, correction_to_command_us, wall_s);
    let path = options.out.join("report.json");
    let json = serde_json::to_string_pretty(&report).expect("the report always serialises");
    std::fs::write(&path, json).map_err(|e| FileError::new(&path, e))?;
    write_figures(&options.out, &report, &collected.trace)?;
    Ok(report)
}

/// Where a trial's controller comes from: the run's own (osil-sim's world), or one the
/// trial starts from `table` over its own scene (the MuJoCo world).
struct Stage<'a> {
    link: Option<&'a mut SidecarLink>,
    table: &'a toml::Table,
}

/// The trials on the demonstration taught with `seed` (planned into `setup`).
fn run_demo(
    seed: u64,
    setup: &Setup,
    mut stage: Stage<'_>,
    options: &TrialsOptions,
    bar: &ProgressBar,
    collected: &mut Collected,
) -> Result<(), TrialsError> {
    for index in 0..options.trials {
        let first = collected.trials.is_empty();
        let run = run_trial(index, seed, setup, &mut stage, options, first)?;
        collected.iterations.extend(run.iterations);
        collected
            .camera_clock_error_us
            .extend(run.camera_clock_error_us);
        if first {
            collected.trace = run.trace;
        }
        collected.trials.push(run.report);
        let successes = collected.trials.iter().filter(|t| t.success).count();
        bar.set_message(format!("{successes}/{} succeeded", collected.trials.len()));
        bar.inc(1);
    }
    Ok(())
}

/// The trials' progress bar (hidden unless asked for).
fn progress_bar(options: &TrialsOptions) -> ProgressBar {
    let bar = if options.progress {
        ProgressBar::new((options.trials * options.demos) as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} trials, {msg} ({elapsed})")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(options.task.name());
    bar
}

/// Trial `index` on the demonstration taught with `demo_seed`: the scene randomised from its
/// own seed, on the options' rig; returns the trial's report, its iterations, and the TCP path
/// (traced when `trace`).
fn run_trial(
    index: usize,
    demo_seed: u64,
    setup: &Setup,
    stage: &mut Stage<'_>,
    options: &TrialsOptions,
    trace: bool,
) -> Result<TrialRun, TrialsError> {
    let trial_seed = demo_seed.wrapping_mul(1_000).wrapping_add(index as u64);
    let mut rng = SmallRng::seed_from_u64(trial_seed);
    let world = trial_scene(options.task, &mut rng);
    let scorer = TrialScorer::new(setup.truths.clone());
    let trial = Trial {
        index,
        demo_seed,
        setup,
        options,
    };
    let Some(link) = stage.link.as_deref_mut() else {
        #[cfg(feature = "mujoco")]
        return trial.in_mujoco(world, trial_seed, stage.table, scorer, trace);
        #[cfg(not(feature = "mujoco"))]
        {
            let _ = (stage.table, scorer);
            return Err(no_mujoco());
        }
    };
    let state = link.latest_state().ok_or(RigError::NoState)?;
    let camera = SimCamera::new(world, &state, trial_seed).mounted_at(options.mount.truth);
    match options.rig {
        RigChoice::Sim => {
            let rig = match options.clock {
                ClockChoice::Virtual => SimRig::on_virtual_clock(camera, state, options.latency),
                ClockChoice::Wall => SimRig::on_wall_clock(camera, state),
            }
            .calibrated(options.mount.calibration);
            trial.run(Judged::new(rig, scorer, trace), link)
        }
        RigChoice::Live => {
            let camera = LaggedCamera::new(camera, options.latency.camera_ms);
            let rig = LiveRig::new(camera, link.history()?, state, setup.max_age_ms)
                .calibrated(options.mount.calibration);
            trial.run(Judged::new(rig, scorer, trace), link)
        }
    }
}

/// One trial, before it runs.
#[derive(Clone, Copy)]
struct Trial<'a> {
    index: usize,
    demo_seed: u64,
    setup: &'a Setup,
    options: &'a TrialsOptions,
}

impl Trial<'_> {
    /// The trial in the MuJoCo world: `world` with its physical parameters drawn (or nominal),
    /// brought up with a controller of its own from `table`, run on the simulated rig. A
    /// controller that exits mid-trial (its reflex recoveries spent on an arm pressed against
    /// something) fails this trial, not the run: the next trial has a controller of its own.
    #[cfg(feature = "mujoco")]
    fn in_mujoco(
        self,
        world: osil_sim::World,
        trial_seed: u64,
        table: &toml::Table,
        scorer: TrialScorer,
        trace: bool,
    ) -> Result<TrialRun, TrialsError> {
        use osil_mujoco::PhysicalParams;
        let options = self.options;
        let params = match options.physics_seed {
            Some(seed) => PhysicalParams::drawn(&world, seed.wrapping_mul(1_000_003) ^ trial_seed),
            None => PhysicalParams::nominal(&world),
        };
        let world = params.resize(&world);
        let name = format!("s{}_{}", self.demo_seed, self.index);
        let dir = options.out.join("trials").join(&name);
        let instance = format!("{}-{name}", instance_of(table));
        let stage = super::mujoco::stage::bring_up(
            table,
            &dir,
            &instance,
            &world,
            &params,
            trial_seed,
            &options.mount.truth,
        )?;
        let (mut controller, mut link) = (stage.controller, stage.link);
        let state = link.latest_state().ok_or(RigError::NoState)?;
        let rig = match options.clock {
            ClockChoice::Virtual => SimRig::on_virtual_clock(stage.camera, state, options.latency),
            ClockChoice::Wall => SimRig::on_wall_clock(stage.camera, state),
        }
        .calibrated(options.mount.calibration);
        let wall = Instant::now();
        let ran = self.run(Judged::new(rig, scorer, trace), &mut link);
        let arm_time_s = link.latest_state().map_or(0.0, |s| s.arm_time_s);
        drop(link);
        let exited = (!controller.is_running()).then(|| controller.log_text());
        let _ = controller.stop();
        let mut run = match (ran, exited) {
            (Ok(run), _) => run,
            (Err(_), Some(log)) => self.controller_exited(&log, arm_time_s, wall),
            (Err(e), None) => return Err(e),
        };
        run.report.physics = Some(serde_json::to_value(&params).expect("parameters serialise"));
        Ok(run)
    }

    /// The trial failed by its controller's exit (`log`: what the controller printed), after
    /// `arm_time_s` of the controller's clock and since `wall`; its subtasks' outcomes went
    /// with the sequencer, its MCAP log (if kept) holds them.
    #[cfg(feature = "mujoco")]
    fn controller_exited(self, log: &str, arm_time_s: f64, wall: Instant) -> TrialRun {
        let last_words = log
            .lines()
            .rev()
            .find_map(|line| line.strip_prefix("error: "))
            .unwrap_or("no error printed");
        let path = self.options.out.join(self.log_name());
        TrialRun {
            report: TrialReport {
                index: self.index,
                demo_seed: self.demo_seed,
                failure: Some(format!("controller-exited: {last_words}")),
                success: false,
                verdict: format!("the trial's controller exited: {last_words}"),
                subtasks: Vec::new(),
                time_s: arm_time_s,
                wall_s: wall.elapsed().as_secs_f64(),
                log: path.is_file().then_some(path),
                physics: None,
            },
            iterations: Vec::new(),
            camera_clock_error_us: Vec::new(),
            trace: Vec::new(),
        }
    }

    /// The arm sent home, the plan run on `rig`, the world judged by the task's check and the
    /// alignments by the truth.
    fn run<R: Rig + SimWorld>(
        self,
        mut rig: Judged<R>,
        link: &mut SidecarLink,
    ) -> Result<TrialRun, TrialsError> {
        let setup = self.setup;
        let wall = Instant::now();
        let t0 = rig.now_ns();
        let log = self.start_log(link)?;
        let ran = match go_home(&mut rig, link, &setup.home.pose, setup.home.gripper_width_m)? {
            // The controller recovered from a reflex on the way home: this trial fails, the
            // next one starts from where the arm stopped.
            Some(detail) => Ran {
                outcomes: Vec::new(),
                failure: Some(format!("home: {}", Reason::Reflex.name())),
                success: false,
                verdict: detail,
            },
            None => {
                let sink = log.as_ref().map(LoggedRun::sink);
                self.plan_and_check(&mut rig, link, sink.as_ref())?
            }
        };
        let scores = rig.scores();
        let subtasks = ran
            .outcomes
            .iter()
            .enumerate()
            .map(|(k, o)| subtask_report(o, scores.aligned[k], &scores.estimates[k]))
            .collect::<Vec<_>>();
        let iterations: Vec<Iteration> = ran
            .outcomes
            .iter()
            .flat_map(|o| o.iterations.clone())
            .collect();
        let log = match log {
            Some(log) => Some(log.finish(rig.now_ns(), latency_json(&iterations))?.path),
            None => None,
        };
        let trial = TrialReport {
            index: self.index,
            demo_seed: self.demo_seed,
            failure: ran.failure,
            success: ran.success,
            verdict: ran.verdict,
            subtasks,
            time_s: (rig.now_ns() - t0) as f64 / 1e9,
            wall_s: wall.elapsed().as_secs_f64(),
            log,
            physics: None,
        };
        Ok(TrialRun {
            report: trial,
            iterations,
            camera_clock_error_us: rig.rig().camera_clock_errors_us(),
            trace: rig.take_trace(),
        })
    }

    /// The trial's MCAP log, when the options keep logs.
    fn start_log(&self, link: &SidecarLink) -> Result<Option<LoggedRun>, TrialsError> {
        let Some(every) = self.options.log_state_every else {
            return Ok(None);
        };
        let path = self.options.out.join(self.log_name());
        Ok(Some(LoggedRun::start(&path, link, every)?))
    }

    /// The file name of the trial's MCAP log.
    fn log_name(&self) -> String {
        format!("trial_s{}_{}.mcap", self.demo_seed, self.index)
    }

    /// The plan run from home on `rig` (logged into `log`), and the task's check of the world
    /// after it.
    fn plan_and_check<R: Rig + SimWorld>(
        &self,
        rig: &mut Judged<R>,
        link: &mut SidecarLink,
        log: Option<&LogSink>,
    ) -> Result<Ran, TrialsError> {
        let (setup, options) = (self.setup, self.options);
        let sequencer = trial_sequencer(options, self.index, &setup.home.pose);
        let localizer = setup.localizer.as_ref();
        let outcomes = run_plan(&setup.plan, rig, link, &sequencer, localizer, log)?;
        // The world left alone until what was released comes to rest, then judged.
        let settle_s = rig.rig().sim_camera().settle_s();
        if settle_s > 0.0 {
            rig.advance(link, (settle_s * 1e9) as u64)?;
        }
        let camera = rig.rig().sim_camera();
        let verdict = options.task.check(camera.world(), camera.facts());
        let complete = outcomes.len() == setup.plan.plan.subtasks.len()
            && outcomes.iter().all(|o| o.failure.is_none());
        let physical = camera.physical_failure();
        Ok(Ran {
            failure: trial_failure(&outcomes, verdict.success, physical),
            success: complete && verdict.success,
            verdict: verdict.detail,
            outcomes,
        })
    }
}

/// How a trial ended: its subtasks' outcomes, why it failed, whether it succeeded, and the
/// verdict to report.
struct Ran {
    outcomes: Vec<SubtaskOutcome>,
    failure: Option<String>,
    success: bool,
    verdict: String,
}

/// What one trial gave.
struct TrialRun {
    report: TrialReport,
    iterations: Vec<Iteration>,
    camera_clock_error_us: Vec<f64>,
    trace: Vec<TraceSample>,
}

/// The sequencer's settings for trial `index`: the options' own, its frames saved under
/// `trial_<index>` if asked, the demo's start `home` as the overview pose.
fn trial_sequencer(
    options: &TrialsOptions,
    index: usize,
    home: &Isometry3<f64>,
) -> SequencerConfig {
    SequencerConfig {
        save_frames: options
            .sequencer
            .save_frames
            .as_ref()
            .map(|dir| dir.join(format!("trial_{index}"))),
        overview_pose: Some(*home),
        ..options.sequencer.clone()
    }
}

/// Why a trial failed, by name: its first failed subtask and the failure's kind, or — when
/// the subtasks finished but the task's check did not pass — the first thing that went
/// physically wrong (`physical`: `object-dropped: green_block`, …), else `task-check`.
fn trial_failure(
    outcomes: &[SubtaskOutcome],
    checked: bool,
    physical: Option<String>,
) -> Option<String> {
    outcomes
        .iter()
        .find_map(|o| {
            o.failure
                .as_ref()
                .map(|f| format!("{}: {}", o.name, f.name()))
        })
        .or_else(|| (!checked).then(|| physical.unwrap_or_else(|| "task-check".to_string())))
}

/// Opens the gripper and moves to the demo's start pose. A reflex on the way is returned (its
/// detail) for the trial to fail on; any other failure fails the run.
fn go_home(
    rig: &mut dyn Rig,
    link: &mut SidecarLink,
    pose: &Isometry3<f64>,
    width_m: f64,
) -> Result<Option<String>, TrialsError> {
    let seq = link.gripper(0, width_m, false)?;
    let (what, failure) = match await_command(rig, link, seq, &[Phase::Done], HOME_TIMEOUT_NS)? {
        Err(failure) => ("opening the gripper", failure),
        Ok(_) => match move_to(rig, link, 0, pose, HOME_TIMEOUT_NS)? {
            Ok(_) => return Ok(None),
            Err(failure) => ("moving home", failure),
        },
    };
    match failure {
        CommandFailure::Fault(Reason::Reflex, detail) => Ok(Some(format!("{what}: {detail}"))),
        failure => Err(TrialsError::Home { what, failure }),
    }
}
