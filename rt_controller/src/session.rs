//! One controller run from start to report: build the arm, check the job against the
//! workspace, start the gripper and profiling threads, run the 1 kHz loop on a real-time
//! thread, apply the reflex policy, and fold the latency report.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

use anyhow::{bail, Context};
use osil_shared::config::{
    Backend, ControllerConfig, FrankaConfig, Pacing, RealtimePolicy, ReflexPolicy,
};
use osil_shared::ipc::Reason;

use crate::arm::franka::FrankaArm;
use crate::arm::gripper::GripperLink;
use crate::arm::mock::MockArm;
use crate::arm::{Arm, ArmError, ArmState};
use crate::control::{Controller, ControllerStats, Job, ServedController};
use crate::fake_franka::FakeFranka;
use crate::ipc::echo::EchoPort;
use crate::ipc::{LinkThread, RtBridge};
use crate::profile::fold::{FolderThread, IpcLatency, LatencyReport};
use crate::profile::plot::write_latency_png;
use crate::profile::{sample_ring, CycleRecorder};
use crate::rt::{now_ns, setup_current_thread, Clock, RtSetup, VirtualClock};

/// How to run and report.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Write `latency.json` and `latency.png` here.
    pub profile_dir: Option<PathBuf>,
    /// Set to brake and end the run (Ctrl-C).
    pub stop: Arc<AtomicBool>,
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// The backend that ran.
    pub backend: &'static str,
    /// The arm's state before the motion.
    pub start: ArmState,
    /// The arm's state after the motion (and any recovery).
    pub end: ArmState,
    /// Controller counters.
    pub stats: ControllerStats,
    /// The latency report.
    pub report: LatencyReport,
    /// How the motion failed, if it did.
    pub error: Option<ArmError>,
    /// Whether automatic error recovery ran after a reflex.
    pub recovered: bool,
    /// Gripper calls that failed (the gripper thread logs each).
    pub gripper_failures: u64,
    /// What real-time setup achieved.
    pub rt: RtSetup,
}

/// An arm ready to drive, and the fake Franka it talks to when the backend is `fake-franka`.
pub struct BuiltArm {
    /// The arm.
    pub arm: Box<dyn Arm>,
    /// The in-process fake Franka, if any.
    pub fake: Option<FakeFranka>,
}

/// Builds the configured backend (for `fake-franka`, starts the fake and connects to it);
/// a mock arm runs on `clock` when it is virtual.
pub fn build_arm(config: &ControllerConfig, clock: &Clock) -> anyhow::Result<BuiltArm> {
    Ok(match config.arm.backend {
        Backend::Mock => BuiltArm {
            arm: match clock {
                Clock::Virtual(v) => {
                    Box::new(MockArm::on_virtual_clock(&config.arm.sim, v.clone()))
                }
                Clock::Monotonic => Box::new(MockArm::new(&config.arm.sim)),
            },
            fake: None,
        },
        Backend::Franka => {
            let franka = config
                .arm
                .franka
                .as_ref()
                .context("[arm.franka] is required for backend \"franka\"")?;
            BuiltArm {
                arm: Box::new(FrankaArm::connect(franka, "franka")?),
                fake: None,
            }
        }
        Backend::FakeFranka => {
            let fake_cfg = &config.arm.fake_franka;
            let fake = FakeFranka::start(&fake_cfg.bind, fake_cfg.server_version, &config.arm.sim)
                .with_context(|| format!("starting the fake Franka on {}:1337", fake_cfg.bind))?;
            let franka = FrankaConfig {
                address: fake_cfg.bind.clone(),
                realtime: RealtimePolicy::Ignore,
                gripper: false,
                cutoff_frequency_hz: 1000.0,
            };
            let arm = FrankaArm::connect(&franka, "fake-franka")?;
            BuiltArm {
                arm: Box::new(arm),
                fake: Some(fake),
            }
        }
    })
}

fn check_job(job: &Job, start: &ArmState, config: &ControllerConfig) -> anyhow::Result<()> {
    match job {
        Job::GoTo { pose } => {
            let p = pose.translation.vector;
            if !config.workspace.contains(&[p.x, p.y, p.z]) {
                bail!(
                    "target {:?} lies outside the workspace {:?}–{:?}",
                    [p.x, p.y, p.z],
                    config.workspace.min,
                    config.workspace.max
                );
            }
        }
        Job::Replay { plan } => plan.check_workspace(&start.commanded, &config.workspace)?,
        Job::Hold { .. } => {}
    }
    Ok(())
}

/// The threads around the 1 kHz loop: the gripper thread and the profile folder.
struct Support {
    gripper_link: Arc<GripperLink>,
    gripper_stop: Arc<AtomicBool>,
    /// None when the arm serves the gripper from its cycle.
    gripper_thread: Option<JoinHandle<()>>,
    folder: FolderThread,
    heartbeat: Arc<AtomicU64>,
}

impl Support {
    /// Starts the gripper thread (with the arm's gripper, if any, unless the arm serves it
    /// from its cycle) and the profile folder; returns the recorder the loop writes into.
    fn start(
        arm: &mut dyn Arm,
        start: &ArmState,
        config: &ControllerConfig,
    ) -> anyhow::Result<(Self, CycleRecorder)> {
        let gripper_link = GripperLink::new(start.gripper_width_m);
        let gripper_stop = Arc::new(AtomicBool::new(false));
        let gripper_thread = if arm.serve_gripper_in_cycle(&gripper_link) {
            None
        } else {
            let (link, stop) = (gripper_link.clone(), gripper_stop.clone());
            let gripper = arm.take_gripper();
            Some(std::thread::Builder::new().name("gripper".into()).spawn(
                move || match gripper {
                    Some(mut g) => link.serve(g.as_mut(), &stop),
                    None => link.serve_without_gripper(&stop),
                },
            )?)
        };
        let (recorder, source) = sample_ring(config.profile.ring_capacity);
        let heartbeat = recorder.heartbeat();
        let support = Self {
            gripper_link,
            gripper_stop,
            gripper_thread,
            folder: FolderThread::spawn(source),
            heartbeat,
        };
        Ok((support, recorder))
    }

    /// Stops the threads; returns the latency report (written to `profile_dir` if given)
    /// and the number of failed gripper calls.
    fn finish(
        self,
        backend: &'static str,
        fake: Option<&FakeFranka>,
        ipc: Option<IpcLatency>,
        profile_dir: Option<&Path>,
    ) -> anyhow::Result<(LatencyReport, u64)> {
        self.gripper_stop.store(true, Ordering::Release);
        if let Some(thread) = self.gripper_thread {
            let _ = thread.join();
        }
        let gripper_failures = self.gripper_link.failures();
        let (mut folded, dropped) = self.folder.finish();
        if let Some(fake) = fake {
            for ns in fake.drain_round_trips() {
                folded.add_state_to_command(ns);
            }
        }
        let mut report = folded.report(backend, dropped);
        report.ipc = ipc;
        if let Some(dir) = profile_dir {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            let json = dir.join("latency.json");
            std::fs::write(&json, serde_json::to_string_pretty(&report)?)
                .with_context(|| format!("writing {}", json.display()))?;
            let png = dir.join("latency.png");
            write_latency_png(&png, &folded, backend)
                .map_err(|e| anyhow::anyhow!("writing {}: {e}", png.display()))?;
        }
        Ok((report, gripper_failures))
    }
}

/// Runs the job that `make_job` builds from the arm's start state, on an already built arm.
pub fn run_on(
    built: BuiltArm,
    config: &ControllerConfig,
    make_job: impl FnOnce(&ArmState) -> anyhow::Result<Job>,
    options: &RunOptions,
) -> anyhow::Result<RunOutcome> {
    let BuiltArm { mut arm, fake } = built;
    let backend = arm.name();
    let start = arm.read_state()?;
    let job = make_job(&start)?;
    check_job(&job, &start, config)?;

    let (support, mut recorder) = Support::start(arm.as_mut(), &start, config)?;
    let mut controller = Controller::new(
        job,
        &config.limits,
        &config.workspace,
        support.gripper_link.clone(),
        options.stop.clone(),
    );
    let rt_config = config.rt.clone();
    let rt_thread = std::thread::Builder::new()
        .name("rt-control".into())
        .spawn(move || {
            let setup = setup_current_thread(&rt_config);
            let result = arm.control(&mut controller, &mut recorder);
            (arm, controller.stats(), result, setup)
        })?;
    let (result, stats, end, recovered, rt) =
        match supervise(rt_thread, &support.heartbeat, STALL_NS)? {
            Some((mut arm, stats, result, rt)) => {
                let mut recovered = false;
                if let Err(ArmError::Reflex { .. }) = &result {
                    if config.recovery.on_reflex == ReflexPolicy::Recover
                        && config.recovery.max_recoveries > 0
                    {
                        arm.recover().context("automatic error recovery failed")?;
                        recovered = true;
                    }
                }
                (
                    result,
                    stats,
                    arm.read_state().unwrap_or(start),
                    recovered,
                    rt,
                )
            }
            None => (
                Err(stalled_error()),
                ControllerStats::default(),
                start,
                false,
                RtSetup::default(),
            ),
        };
    let (report, gripper_failures) =
        support.finish(backend, fake.as_ref(), None, options.profile_dir.as_deref())?;
    Ok(RunOutcome {
        backend,
        start,
        end,
        stats,
        report,
        error: result.err(),
        recovered,
        gripper_failures,
        rt,
    })
}

/// Serves the sidecar over the link until `options.stop` is set: holds the arm, carries out
/// commands, tracks corrections, publishes the robot state every cycle. With `echo`, also
/// runs the transport benchmark's busy-polling echo port.
pub fn serve(
    config: &ControllerConfig,
    options: &RunOptions,
    echo: bool,
) -> anyhow::Result<RunOutcome> {
    let clock = match (config.arm.backend, config.arm.sim.pacing) {
        (Backend::Mock, Pacing::Fast) => bail!(
            "serving needs arm.sim.pacing = \"realtime\" or \"virtual\": with \"fast\" the arm would outrun the sidecar"
        ),
        (Backend::Mock, Pacing::Virtual) => Clock::Virtual(VirtualClock::new(options.stop.clone())),
        _ => Clock::Monotonic,
    };
    let BuiltArm { mut arm, fake } = build_arm(config, &clock)?;
    let backend = arm.name();
    let start = arm.read_state()?;
    let bridge = RtBridge::new();
    let link = LinkThread::spawn(config, bridge.clone(), clock.clone())?;
    let echo_port = if echo {
        Some(EchoPort::spawn(&config.link.instance)?)
    } else {
        None
    };
    let (support, mut recorder) = Support::start(arm.as_mut(), &start, config)?;
    let inner = Controller::new(
        Job::Hold {
            seconds: f64::INFINITY,
        },
        &config.limits,
        &config.workspace,
        support.gripper_link.clone(),
        options.stop.clone(),
    );
    let mut served = ServedController::new(inner, config, bridge.clone(), clock.clone());
    let rt_config = config.rt.clone();
    let recovery = config.recovery.clone();
    let stop = options.stop.clone();
    let rt_thread = std::thread::Builder::new()
        .name("rt-control".into())
        .spawn(move || {
            let setup = setup_current_thread(&rt_config);
            let mut recoveries = 0;
            let result = loop {
                let error = match arm.control(&mut served, &mut recorder) {
                    Ok(()) => break Ok(()),
                    Err(e) => e,
                };
                let reason = match error {
                    ArmError::Reflex { .. } => Reason::Reflex,
                    _ => Reason::ArmFailed,
                };
                served.report_arm_fault(reason, &error.to_string());
                let may_recover = reason == Reason::Reflex
                    && recovery.on_reflex == ReflexPolicy::Recover
                    && recoveries < recovery.max_recoveries
                    && !stop.load(Ordering::Acquire);
                if !may_recover || arm.recover().is_err() {
                    break Err(error);
                }
                recoveries += 1;
            };
            (arm, served, result, setup)
        })?;
    // On the virtual clock the loop waits for the sidecar's grants as long as it takes; the
    // mock arm cannot hang the way libfranka-rs can.
    let stall_ns = match &clock {
        Clock::Virtual(_) => u64::MAX,
        Clock::Monotonic => STALL_NS,
    };
    let supervised = supervise(rt_thread, &support.heartbeat, stall_ns)?;
    let (result, end, counts, stats, rt) = match supervised {
        Some((mut arm, served, result, rt)) => (
            result,
            arm.read_state().unwrap_or(start),
            served.correction_counts(),
            served.stats(),
            rt,
        ),
        None => (
            Err(stalled_error()),
            start,
            (0, 0),
            ControllerStats::default(),
            RtSetup::default(),
        ),
    };
    if let Some(port) = echo_port {
        port.finish();
    }
    let summary = link.finish();
    let ipc = summary.report(
        counts.0,
        counts.1,
        bridge.states_dropped.load(Ordering::Relaxed),
    );
    let (report, gripper_failures) = support.finish(
        backend,
        fake.as_ref(),
        Some(ipc),
        options.profile_dir.as_deref(),
    )?;
    Ok(RunOutcome {
        backend,
        start,
        end,
        stats,
        report,
        error: result.err(),
        recovered: false,
        gripper_failures,
        rt,
    })
}

/// How long the loop may go without a cycle before the session gives up on it.
const STALL_NS: u64 = 2_000_000_000;

type ControlResult<H> = (Box<dyn Arm>, H, Result<(), ArmError>, RtSetup);

/// Waits for the control thread; `None` if it stopped cycling for `stall_ns` without
/// returning (libfranka-rs can block forever when the robot vanishes mid-motion; the robot
/// itself stops once commands stop arriving). The stuck thread is left behind.
fn supervise<H>(
    handle: JoinHandle<ControlResult<H>>,
    heartbeat: &AtomicU64,
    stall_ns: u64,
) -> anyhow::Result<Option<ControlResult<H>>> {
    let started = now_ns();
    while !handle.is_finished() {
        let last = heartbeat.load(Ordering::Relaxed).max(started);
        if now_ns().saturating_sub(last) > stall_ns {
            return Ok(None);
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    handle
        .join()
        .map(Some)
        .map_err(|_| anyhow::anyhow!("the control thread panicked"))
}

fn stalled_error() -> ArmError {
    ArmError::Connection(format!(
        "the arm stopped answering: no control cycle for {} s (connection lost); the robot stops on its own when commands stop",
        STALL_NS / 1_000_000_000
    ))
}

/// Builds the configured arm and runs the job `make_job` builds from its start state.
pub fn run_job(
    config: &ControllerConfig,
    make_job: impl FnOnce(&ArmState) -> anyhow::Result<Job>,
    options: &RunOptions,
) -> anyhow::Result<RunOutcome> {
    if config.arm.backend == Backend::Mock && config.arm.sim.pacing == Pacing::Virtual {
        bail!("arm.sim.pacing = \"virtual\" needs a sidecar granting time: use `serve`, or pacing \"fast\" for a batch run");
    }
    run_on(
        build_arm(config, &Clock::Monotonic)?,
        config,
        make_job,
        options,
    )
}
