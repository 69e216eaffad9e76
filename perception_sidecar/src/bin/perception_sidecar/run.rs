//! `perception_sidecar run PLAN_DIR`: a plan on the rig, against a serving controller — the
//! live rig on the wall clock with the RealSense, a recording or the simulated camera behind
//! it (the deployment path), or the simulated rig when the mock arm runs on the virtual clock.
//! Before anything moves it checks the controller, the camera and the hand-eye calibration
//! against the plan; it asks the operator before each motion phase with `--confirm`; a
//! Ctrl-C or SIGTERM brakes the arm to rest; and whatever happens it leaves its evidence in
//! `--out` (`run::evidence`).

use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Args;
use osil_shared::config::{load_toml, Backend, ControllerConfig, Pacing};
use osil_shared::demo::HandEyeFile;
use osil_shared::ipc::Phase;
use perception_sidecar::align::pipeline::AlignConfig;
#[cfg(feature = "sim")]
use perception_sidecar::eval::sim_rig::LatencyModel;
use perception_sidecar::link::SidecarLink;
use perception_sidecar::plan_dir::LoadedPlan;
use perception_sidecar::run::evidence::{RunReport, RunSettings, FRAMES_DIR, LOG_FILE};
use perception_sidecar::run::latency::latency_json;
use perception_sidecar::run::live_rig::{LiveRig, SkippedFrames};
use perception_sidecar::run::operator::TerminalOperator;
use perception_sidecar::run::preflight::{check_camera, check_hand_eye, check_serving};
use perception_sidecar::run::rig::await_command;
use perception_sidecar::run::{
    run_plan_into, Rig, SequencerConfig, SequencerError, SubtaskOutcome, Update,
};
use perception_sidecar::runlog::LoggedRun;

use crate::camera_arg::CameraArgs;
#[cfg(feature = "sim")]
use crate::camera_arg::CameraChoice;

/// `--update`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum UpdateArg {
    /// Stream corrections while the arm moves; each is relative to the pose at its image's
    /// exposure, so latency does not bias it (the controller's tracking gain applies).
    Incremental,
    /// The paper's update: move by the full ΔT, wait until the arm rests, look again.
    FullStep,
}

impl From<UpdateArg> for Update {
    fn from(u: UpdateArg) -> Self {
        match u {
            UpdateArg::Incremental => Update::Incremental,
            UpdateArg::FullStep => Update::FullStep,
        }
    }
}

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
    /// The simulated camera's exposure → frame latency (ms; modelled on the virtual clock,
    /// the frame's age on hand-over on the live rig).
    #[cfg(feature = "sim")]
    #[arg(long, default_value_t = LatencyModel::default().camera_ms)]
    camera_ms: f64,
    /// Modelled perception time on the virtual clock (ms).
    #[cfg(feature = "sim")]
    #[arg(long, default_value_t = LatencyModel::default().perception_ms)]
    perception_ms: f64,
    /// Keep every live frame in this directory (`<subtask>_<n>.color.png|.depth.png`; `run`
    /// keeps them in OUT/frames unless told otherwise).
    #[arg(long)]
    save_frames: Option<PathBuf>,
    #[command(flatten)]
    pub log: LogArgs,
}

/// The MCAP log's options (`run`, `trials`, `record`).
#[derive(Args)]
pub struct LogArgs {
    /// Keep one robot state per N controller cycles in the MCAP log (1: every one, 1 kHz).
    #[arg(long, default_value_t = 10, value_name = "N")]
    log_state_every: u64,
    /// Write no MCAP log.
    #[arg(long)]
    no_log: bool,
}

impl LogArgs {
    /// One robot state per how many cycles the log keeps (`None`: no log).
    pub fn log_state_every(&self) -> Option<u64> {
        (!self.no_log).then_some(self.log_state_every.max(1))
    }
}

impl SequencerArgs {
    /// The sequencer's settings these arguments ask for.
    pub fn config(&self) -> anyhow::Result<SequencerConfig> {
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

    /// The latencies modelled on the virtual clock.
    #[cfg(feature = "sim")]
    pub fn latency(&self) -> LatencyModel {
        LatencyModel {
            camera_ms: self.camera_ms,
            perception_ms: self.perception_ms,
        }
    }
}

/// How long `run` waits for the controller's first state.
const CONTROLLER_PATIENCE: Duration = Duration::from_secs(5);
/// How long the arm may take to brake to rest after a stop.
const STOP_PATIENCE: Duration = Duration::from_secs(5);
/// How long the controller may take to take the speed scale (rig time, ns).
const SETTING_TIMEOUT_NS: u64 = 2_000_000_000;

/// `run`.
#[derive(Args)]
pub struct RunArgs {
    /// The plan directory.
    plan: PathBuf,
    /// The serving controller's config (its [link] instance; a mock arm with
    /// pacing = "virtual" means the virtual clock and the simulated rig).
    #[arg(long)]
    config: PathBuf,
    #[command(flatten)]
    source: CameraArgs,
    /// Where the evidence goes: report.json, convergence.png, frames/ (default
    /// runs/<unix time>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Before each motion phase (search, align, execute) say what will move and how far, and
    /// move only when the operator answers yes on stdin.
    #[arg(long)]
    confirm: bool,
    /// Align every subtask (each from where the last left the arm) and never execute.
    #[arg(long)]
    align_only: bool,
    /// The controller's velocity, acceleration and jerk limits times this for the run
    /// (0 < F ≤ 1; the controller checks it and never goes above its config).
    #[arg(long, default_value_t = 1.0)]
    speed_scale: f64,
    #[command(flatten)]
    sequencer: SequencerArgs,
}

/// What the run works with, fixed before it starts.
struct Session {
    plan: LoadedPlan,
    sequencer: SequencerConfig,
    settings: RunSettings,
    out: PathBuf,
    /// Keep OUT/run.mcap with one robot state per this many cycles.
    log_state_every: Option<u64>,
    stop: Arc<AtomicBool>,
    started: Instant,
}

impl Session {
    /// The session `args` ask for, on `plan`, ended by `stop`.
    fn new(args: &RunArgs, plan: LoadedPlan, stop: Arc<AtomicBool>) -> anyhow::Result<Self> {
        let out = args.out.clone().unwrap_or_else(default_out);
        let mut sequencer = args.sequencer.config()?;
        sequencer.execute = !args.align_only;
        sequencer.save_frames = Some(
            args.sequencer
                .save_frames
                .clone()
                .unwrap_or_else(|| out.join(FRAMES_DIR)),
        );
        Ok(Self {
            settings: RunSettings {
                plan: args.plan.display().to_string(),
                camera: String::new(),
                hand_eye: args
                    .source
                    .hand_eye
                    .as_ref()
                    .map(|p| p.display().to_string()),
                hand_eye_checked: false,
                update: sequencer.update,
                align_only: args.align_only,
                confirm: args.confirm,
                speed_scale: args.speed_scale,
            },
            plan,
            sequencer,
            out,
            log_state_every: args.sequencer.log.log_state_every(),
            stop,
            started: Instant::now(),
        })
    }
}

/// Runs a plan against a serving controller; true when every subtask finished (and, with the
/// simulated camera, the task's check passed).
pub fn run(args: &RunArgs) -> anyhow::Result<bool> {
    let scale = args.speed_scale;
    if !(scale > 0.0 && scale <= 1.0) {
        anyhow::bail!("--speed-scale {scale}: must lie in (0, 1]");
    }
    let controller: ControllerConfig = load_toml(&args.config)?;
    let plan = LoadedPlan::load(&args.plan)?;
    let stop = stop_on_signal()?;
    let mut link = SidecarLink::open(&controller.link)?;
    crate::warn_unless_realtime(&link);
    let state = link
        .wait_for_controller(CONTROLLER_PATIENCE)
        .with_context(|| {
            format!(
            "{}: no controller serves link instance {:?}: start `rt_controller --config {} serve`",
            args.config.display(),
            controller.link.instance,
            args.config.display()
        )
        })?;
    check_serving(&state, &args.config)?;
    let session = Session::new(args, plan, stop)?;
    let virtual_clock =
        controller.arm.backend == Backend::Mock && controller.arm.sim.pacing == Pacing::Virtual;
    #[cfg(feature = "sim")]
    if args.source.camera == CameraChoice::Sim {
        return sim::run(args, session, &controller, link, state, virtual_clock);
    }
    if virtual_clock {
        anyhow::bail!(
            "{}: arm.sim.pacing = \"virtual\": a camera that is not simulated needs the controller on the wall clock (pacing = \"wall\")",
            args.config.display()
        );
    }
    let (camera, _) = args.source.open()?;
    let mut rig = LiveRig::new(
        camera,
        link.history()?,
        state,
        controller.tracking.max_age_ms,
    );
    if let Some(path) = &args.source.hand_eye {
        rig = rig.calibrated(HandEyeFile::load(path)?);
    }
    let mut rig = attend(rig, args.confirm, &session.stop);
    let (outcomes, ended) = drive(&mut rig, &mut link, &session, true)?;
    let skipped = rig.skipped();
    finish(&session, &rig, outcomes, skipped, ended, None)
}

/// The rig, with the operator asked before each motion if `confirm`, ending on `stop`.
fn attend<C: osil_shared::frame_source::FrameSource>(
    rig: LiveRig<C>,
    confirm: bool,
    stop: &Arc<AtomicBool>,
) -> LiveRig<C> {
    let rig = rig.stoppable(stop.clone());
    if !confirm {
        return rig;
    }
    let operator = TerminalOperator::new(
        BufReader::new(std::io::stdin()),
        std::io::stderr(),
        stop.clone(),
    );
    rig.attended(Box::new(operator))
}

/// A flag that Ctrl-C or SIGTERM sets (the run then brakes the arm and writes its evidence);
/// a second one ends the process at once (the controller's watchdog then brakes the arm).
fn stop_on_signal() -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || {
        if flag.swap(true, Ordering::AcqRel) {
            std::process::exit(130);
        }
    })
    .context("installing the Ctrl-C / SIGTERM handler")?;
    Ok(stop)
}

/// `runs/<unix time>`.
fn default_out() -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    PathBuf::from("runs").join(secs.to_string())
}

/// How a run ended early: the error, and whether the operator asked for it.
struct Ended {
    error: anyhow::Error,
    interrupted: bool,
}

/// Checks the camera and the hand-eye against the plan, sets the speed scale, and runs the
/// plan on `rig`; on link, camera or operator trouble brakes the arm to rest (waiting for
/// it on the wall clock when `wall_clock`). Returns the subtasks attempted and how the run
/// ended early, if it did; a check that fails is an `Err` (nothing moved).
fn drive<R: Rig>(
    rig: &mut R,
    link: &mut SidecarLink,
    session: &Session,
    wall_clock: bool,
) -> anyhow::Result<(Vec<SubtaskOutcome>, Option<Ended>)> {
    let camera = rig.camera();
    check_camera(&session.plan, &camera.intrinsics(), &camera.describe())?;
    let hand_eye_file = session
        .settings
        .hand_eye
        .clone()
        .unwrap_or_else(|| format!("{}'s own calibration", camera.describe()));
    if !check_hand_eye(&session.plan, &rig.hand_eye(), Path::new(&hand_eye_file))? {
        eprintln!(
            "warning: {} has no hand_eye.json (made before plans kept it): the run's hand-eye is not checked against the demonstration's",
            session.plan.dir.display()
        );
    }
    let scale = session.settings.speed_scale;
    if scale < 1.0 {
        let seq = link.speed_scale(scale)?;
        if let Err(f) = await_command(rig, link, seq, &[Phase::Done], SETTING_TIMEOUT_NS)? {
            anyhow::bail!("the controller did not take --speed-scale {scale}: {f:?}");
        }
    }
    let mut outcomes = Vec::new();
    let result = run_logged(rig, link, session, &mut outcomes)?;
    let ended = result.err().map(|e| Ended {
        interrupted: session.stop.load(Ordering::Acquire),
        error: e.into(),
    });
    if ended.is_some() {
        brake(link, wall_clock);
    }
    Ok((outcomes, ended))
}

/// The plan run on `rig` into `outcomes`, logged into OUT/run.mcap unless the session keeps
/// no log (the log is closed, whole, however the run ends); the run's own result.
fn run_logged<R: Rig>(
    rig: &mut R,
    link: &mut SidecarLink,
    session: &Session,
    outcomes: &mut Vec<SubtaskOutcome>,
) -> anyhow::Result<Result<(), SequencerError>> {
    let localizer = session.sequencer.align.build_localizer()?;
    let log = match session.log_state_every {
        Some(every) => Some(LoggedRun::start(&session.out.join(LOG_FILE), link, every)?),
        None => None,
    };
    let result = run_plan_into(
        &session.plan,
        rig,
        link,
        &session.sequencer,
        localizer.as_ref(),
        log.as_ref().map(LoggedRun::sink).as_ref(),
        outcomes,
    );
    if let Some(log) = log {
        let iterations: Vec<_> = outcomes.iter().flat_map(|o| o.iterations.clone()).collect();
        // A log that cannot be closed does not keep the arm from being braked.
        match log.finish(rig.now_ns(), latency_json(&iterations)) {
            Ok(stats) => eprintln!(
                "log: {} ({} messages)",
                stats.path.display(),
                stats.messages
            ),
            Err(e) => eprintln!("warning: the run's log: {e}"),
        }
    }
    Ok(result)
}

/// Asks the controller to brake to rest and hold, and on the wall clock waits until it has.
fn brake(link: &mut SidecarLink, wall_clock: bool) {
    let stopped = link.stop(0).and_then(|seq| {
        if wall_clock {
            link.await_done(seq, STOP_PATIENCE).map(|_| ())
        } else {
            Ok(())
        }
    });
    match stopped {
        Ok(()) => eprintln!("the arm is braked to rest and holding"),
        Err(e) => eprintln!(
            "warning: could not brake the arm over the link ({e}); the controller's watchdog brakes it when this process ends"
        ),
    }
}

/// Writes the evidence and says how the run went; `verdict` is the simulated world's task
/// check. Returns whether it succeeded; an error that ended it is the `Err` (after the
/// evidence is written), an operator's stop a plain failure.
fn finish<R: Rig>(
    session: &Session,
    rig: &R,
    outcomes: Vec<SubtaskOutcome>,
    skipped: SkippedFrames,
    ended: Option<Ended>,
    verdict: Option<(bool, String)>,
) -> anyhow::Result<bool> {
    let mut settings = session.settings.clone();
    settings.camera = rig.camera().describe();
    settings.hand_eye_checked = session.plan.hand_eye.is_some();
    let mut report = RunReport::new(
        &session.plan.plan.task,
        settings,
        &outcomes,
        skipped,
        session.started.elapsed().as_secs_f64(),
    );
    let all = session.plan.plan.subtasks.len();
    report.complete =
        ended.is_none() && outcomes.len() == all && outcomes.iter().all(|o| o.failure.is_none());
    report.stopped = ended.as_ref().map(|e| format!("{:#}", e.error));
    report.verdict = verdict.as_ref().map(|(_, v)| v.clone());
    report.write(&session.out)?;
    for (k, o) in outcomes.iter().enumerate() {
        let unfinished = ended.is_some() && k + 1 == outcomes.len();
        let how = match &o.failure {
            Some(f) => f.to_string(),
            None if unfinished => "not finished".into(),
            None => "done".into(),
        };
        println!(
            "subtask {k} {}: {} iterations, {how}",
            o.name,
            o.iterations.len()
        );
    }
    let success = report.complete && verdict.as_ref().is_none_or(|(ok, _)| *ok);
    let what = if session.sequencer.execute {
        ""
    } else {
        " (aligned only)"
    };
    println!(
        "{}: {}{what}{}; evidence in {}",
        session.plan.plan.task,
        if success { "success" } else { "failed" },
        verdict.map_or(String::new(), |(_, v)| format!(" ({v})")),
        session.out.display()
    );
    match ended {
        Some(e) if e.interrupted => {
            println!("{:#}", e.error);
            Ok(false)
        }
        Some(e) => Err(e.error),
        None => Ok(success),
    }
}

/// `run --camera sim`: the simulated camera looking at the plan's task scene.
#[cfg(feature = "sim")]
mod sim {
    use super::*;
    use osil_shared::ipc::RobotState;
    use osil_sim::Task;
    use perception_sidecar::eval::judged::SimWorld;
    use perception_sidecar::eval::lagged_camera::LaggedCamera;
    use perception_sidecar::eval::sim_rig::SimRig;

    /// Runs the plan with the simulated camera: on the virtual clock through the simulated
    /// rig, on the wall clock through the live rig (which does not know the camera is
    /// simulated); the world's task check is the verdict.
    pub fn run(
        args: &RunArgs,
        session: Session,
        controller: &ControllerConfig,
        mut link: SidecarLink,
        state: RobotState,
        virtual_clock: bool,
    ) -> anyhow::Result<bool> {
        let plan = &session.plan;
        let task = Task::from_name(&plan.plan.task).with_context(|| {
            format!(
                "{}: task {:?} has no simulated scene",
                plan.dir.join("plan.json").display(),
                plan.plan.task
            )
        })?;
        let (camera, calibration) = args.source.sim_camera(task, &state)?;
        if virtual_clock {
            let rig = SimRig::on_virtual_clock(camera, state, args.sequencer.latency());
            let mut rig = rig.calibrated(calibration);
            let (outcomes, ended) = drive(&mut rig, &mut link, &session, false)?;
            let verdict = check(task, &rig, &session);
            return finish(
                &session,
                &rig,
                outcomes,
                SkippedFrames::default(),
                ended,
                verdict,
            );
        }
        let camera = LaggedCamera::new(camera, args.sequencer.latency().camera_ms);
        let rig = LiveRig::new(
            camera,
            link.history()?,
            state,
            controller.tracking.max_age_ms,
        )
        .calibrated(calibration);
        let mut rig = attend(rig, args.confirm, &session.stop);
        let (outcomes, ended) = drive(&mut rig, &mut link, &session, true)?;
        let verdict = check(task, &rig, &session);
        let skipped = rig.skipped();
        finish(&session, &rig, outcomes, skipped, ended, verdict)
    }

    /// The task's check on the simulated world (none when nothing was to be executed).
    fn check(task: Task, rig: &impl SimWorld, session: &Session) -> Option<(bool, String)> {
        if !session.sequencer.execute {
            return None;
        }
        let camera = rig.sim_camera();
        let verdict = task.check(camera.world(), camera.facts());
        Some((verdict.success, verdict.detail))
    }
}
