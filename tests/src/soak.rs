//! The soak: the served controller's cycle for a million cycles on the simulated Panda at
//! fast pacing (virtual time advanced per cycle, no sleeping), under a random stream of what
//! a sidecar can send — commands valid and broken, corrections valid, stale, from the future,
//! non-finite, non-rigid, huge, for another subtask, out of order — from a sidecar that is
//! killed and restarted at random.
//!
//! The commands go through the link thread's own decoder and the cycle's own queues; what the
//! link thread adds (iceoryx2, the session token) has tests of its own. Every pose the cycle
//! commands is checked twice: by finite differences against the configured limits, and by
//! the simulated robot's reflexes (the Panda's limits, as the real robot checks them).

use std::collections::BTreeMap;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use osil_fake_robot::limit_check::FiniteDifferenceMonitor;
use osil_fake_robot::panda::SimPanda;
use osil_shared::config::{ControllerConfig, Pacing};
use osil_shared::ipc::{Command, CommandKind, Correction, Phase, Reason, Waypoint};
use osil_shared::se3::isometry_to_franka;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rt_controller::arm::gripper::GripperLink;
use rt_controller::arm::{ArmState, CycleHandler, CycleOutput};
use rt_controller::control::{Controller, Job, RtBridge, ServedController};
use rt_controller::ipc::decode::CommandDecoder;
use rt_controller::rt::{Clock, VirtualClock};

const CYCLE_NS: u64 = 1_000_000;
/// The sidecar's heartbeat period (40 Hz, as the real one).
const HEARTBEAT_CYCLES: u64 = 25;
/// Corrections come at about 30 Hz while aligning.
const CORRECTION_CYCLES: u64 = 33;

/// What the soak runs.
#[derive(Debug, Clone, Copy)]
pub struct SoakOptions {
    /// Control cycles.
    pub cycles: u64,
    /// Seed of everything random.
    pub seed: u64,
}

/// What the soak saw.
#[derive(Debug, Clone, Default)]
pub struct SoakReport {
    /// Cycles run.
    pub cycles: u64,
    /// Commands sent, by kind (broken replays counted as `replay-broken`).
    pub commands_by_kind: BTreeMap<&'static str, u64>,
    /// Commands the decoder refused.
    pub commands_refused: u64,
    /// Corrections sent, by class.
    pub corrections_by_class: BTreeMap<&'static str, u64>,
    /// Corrections the cycle applied.
    pub corrections_accepted: u64,
    /// Corrections the cycle refused, by reason.
    pub corrections_refused_by: BTreeMap<&'static str, u64>,
    /// Times the sidecar was killed (and later restarted).
    pub sidecar_kills: u64,
    /// Times the watchdog braked the arm.
    pub watchdog_trips: u64,
    /// Commanded poses beyond the configured limits by finite differences.
    pub violations: u64,
    /// The first such violation, in words.
    pub first_violation: Option<String>,
    /// Commanded poses outside the workspace.
    pub outside_workspace: u64,
    /// Reflexes the simulated robot raised.
    pub reflexes: u64,
    /// Resident memory after warm-up (KiB).
    pub rss_start_kib: u64,
    /// Resident memory at the end (KiB).
    pub rss_end_kib: u64,
}

/// Resident set size of this process (KiB), from `/proc/self/statm`.
pub fn rss_kib() -> u64 {
    let statm = std::fs::read_to_string("/proc/self/statm").unwrap_or_default();
    let pages: u64 = statm
        .split_whitespace()
        .nth(1)
        .and_then(|p| p.parse().ok())
        .unwrap_or(0);
    // SAFETY: sysconf with a valid name.
    let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) }.max(1) as u64;
    pages * page / 1024
}

/// The random sidecar.
struct Sidecar {
    rng: SmallRng,
    alive: bool,
    /// Virtual time at which a killed sidecar comes back.
    back_at_ns: u64,
    seq: u64,
    subtask: u32,
    aligning: bool,
    last_capture_ns: u64,
}

impl Sidecar {
    fn command(&mut self, kind: CommandKind) -> Command {
        self.seq += 1;
        Command::new(self.seq, self.subtask, kind)
    }

    /// A random command near `at` (`O_T_EE_c`), and the name of its kind.
    fn random_command(&mut self, at: &Isometry3<f64>) -> (Command, &'static str) {
        let roll = self.rng.random_range(0..100);
        let offset = |rng: &mut SmallRng, reach: f64| {
            Vector3::new(
                rng.random_range(-reach..reach),
                rng.random_range(-reach..reach),
                rng.random_range(-reach..reach),
            )
        };
        match roll {
            0..30 => {
                self.subtask = self.subtask.wrapping_add(1);
                self.aligning = true;
                (self.command(CommandKind::Align), "align")
            }
            30..55 => {
                self.aligning = false;
                let mut c = self.command(CommandKind::GoTo);
                // Mostly reachable; one in five far outside the workspace.
                let reach = if self.rng.random_bool(0.2) { 3.0 } else { 0.1 };
                let target = Translation3::from(offset(&mut self.rng, reach)) * at;
                c.pose = isometry_to_franka(&target);
                (c, "goto")
            }
            55..70 => {
                self.aligning = false;
                (self.replay(at), "replay")
            }
            70..78 => {
                self.aligning = false;
                let mut c = self.command(CommandKind::ReplayChunk);
                // Chunk 1 of 2 first: out of order.
                c.chunk_index = 1;
                c.chunk_count = 2;
                c.waypoint_count = 3;
                (c, "replay-broken")
            }
            78..86 => {
                let mut c = self.command(CommandKind::Gripper);
                c.gripper_width_m = self.rng.random_range(-0.02..0.12);
                (c, "gripper")
            }
            86..93 => {
                self.aligning = false;
                (self.command(CommandKind::Stop), "stop")
            }
            93..97 => {
                self.aligning = false;
                (self.command(CommandKind::Hold), "hold")
            }
            _ => {
                let mut c = self.command(CommandKind::GoTo);
                c.kind = 99;
                (c, "unknown-kind")
            }
        }
    }

    /// A replay of a smooth random wander of up to 3 cm over 1–3 s from `at`.
    fn replay(&mut self, at: &Isometry3<f64>) -> Command {
        let mut c = self.command(CommandKind::ReplayChunk);
        let n = self.rng.random_range(10..40usize);
        let end = Vector3::new(
            self.rng.random_range(-0.03..0.03),
            self.rng.random_range(-0.03..0.03),
            self.rng.random_range(-0.03..0.03),
        );
        let turn = self.rng.random_range(-0.2..0.2);
        c.chunk_count = 1;
        c.waypoint_count = n as u32;
        for (i, w) in c.waypoints.iter_mut().take(n).enumerate() {
            let s = i as f64 / (n - 1) as f64;
            let smooth = s * s * (3.0 - 2.0 * s);
            let pose = Translation3::from(end * smooth)
                * at
                * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), turn * smooth);
            *w = Waypoint {
                t_s: i as f64 * 0.08,
                o_t_ee: isometry_to_franka(&pose),
                gripper_width_m: 0.08,
            };
        }
        c
    }

    /// A random correction for an image captured before `now`, and its class.
    fn random_correction(&mut self, now: u64) -> (Correction, &'static str) {
        self.seq += 1;
        let small = Isometry3::from_parts(
            Translation3::new(
                self.rng.random_range(-0.02..0.02),
                self.rng.random_range(-0.02..0.02),
                self.rng.random_range(-0.02..0.02),
            ),
            UnitQuaternion::from_euler_angles(0.0, 0.0, self.rng.random_range(-0.1..0.1)),
        );
        let mut delta = isometry_to_franka(&small);
        let mut capture = now.saturating_sub(self.rng.random_range(5..60) * CYCLE_NS);
        let mut subtask = self.subtask;
        let class = match self.rng.random_range(0..100) {
            0..55 => "valid",
            55..63 => {
                capture = now.saturating_sub(2_000 * CYCLE_NS);
                "stale"
            }
            63..68 => {
                capture = now + 1_000 * CYCLE_NS;
                "future"
            }
            68..74 => {
                delta[self.rng.random_range(0..16)] = f64::NAN;
                "non-finite"
            }
            74..80 => {
                for v in delta.iter_mut().take(11) {
                    *v *= 1.1;
                }
                "non-rigid"
            }
            80..86 => {
                delta[12] = 10.0;
                "huge"
            }
            86..92 => {
                subtask = subtask.wrapping_add(7);
                "other-subtask"
            }
            _ => {
                capture = self.last_capture_ns.saturating_sub(40 * CYCLE_NS);
                "out-of-order"
            }
        };
        self.last_capture_ns = self.last_capture_ns.max(capture);
        let correction = Correction {
            seq: self.seq,
            capture_time_ns: capture,
            sent_ns: now,
            subtask,
            converged: u32::from(self.rng.random_bool(0.1)),
            delta_ee: delta,
        };
        (correction, class)
    }
}

/// Runs the soak on `config` (its mock arm's settings, limits, workspace, tracking, link
/// watchdog).
///
/// Long because it is the soak's one loop: per cycle the random sidecar speaks (or is
/// killed, or comes back), the cycle runs, and its command is judged three ways; split, the
/// dozen counters would have to travel between the pieces.
pub fn run_soak(config: &ControllerConfig, options: SoakOptions) -> SoakReport {
    let mut config = config.clone();
    config.arm.sim.pacing = Pacing::Virtual;
    let release = Arc::new(AtomicBool::new(false));
    let clock = VirtualClock::new(release.clone());
    clock.grant(u64::MAX);
    let bridge = RtBridge::new();
    let gripper = GripperLink::new(config.arm.sim.gripper_width_m);
    let holding = Controller::new(
        Job::Hold {
            seconds: f64::INFINITY,
        },
        &config.limits,
        &config.workspace,
        gripper.clone(),
        release,
    );
    let mut served = ServedController::new(
        holding,
        &config,
        bridge.clone(),
        Clock::Virtual(clock.clone()),
    );
    let mut decoder = CommandDecoder::new(&config);
    let mut panda = SimPanda::new(&config.arm.sim);
    panda.begin_motion().expect("a fresh arm has no reflex");
    let mut monitor = FiniteDifferenceMonitor::new(&panda.commanded(), config.limits, 1e-6);
    let mut sidecar = Sidecar {
        rng: SmallRng::seed_from_u64(options.seed),
        alive: true,
        back_at_ns: 0,
        seq: 0,
        subtask: 0,
        aligning: false,
        last_capture_ns: 0,
    };
    let mut report = SoakReport::default();
    let state_of = |panda: &SimPanda| ArmState {
        pose: panda.measured(),
        commanded: panda.commanded(),
        gripper_width_m: gripper.width_m(),
        time_s: panda.time_s(),
        joints: panda.reports_joints().then(|| panda.joints().q_d),
    };
    served.on_start(&state_of(&panda));
    for cycle in 0..options.cycles {
        let now = clock.now_ns();
        if cycle == 10_000 {
            report.rss_start_kib = rss_kib();
        }
        // The sidecar: killed at random (about every 20 s), back 0.05–2 s later.
        if sidecar.alive && sidecar.rng.random_bool(1.0 / 20_000.0) {
            sidecar.alive = false;
            sidecar.back_at_ns = now + sidecar.rng.random_range(50..2_000) * CYCLE_NS;
            report.sidecar_kills += 1;
        } else if !sidecar.alive && now >= sidecar.back_at_ns {
            sidecar.alive = true;
            sidecar.aligning = false;
        }
        if sidecar.alive {
            if cycle % HEARTBEAT_CYCLES == 0 {
                bridge.saw_sidecar(now);
            }
            if sidecar.rng.random_bool(1.0 / 400.0) {
                let (command, kind) = sidecar.random_command(&panda.commanded());
                *report.commands_by_kind.entry(kind).or_default() += 1;
                bridge.saw_sidecar(now);
                match decoder.decode(&command, &panda.commanded()) {
                    Ok(Some(checked)) => {
                        let _ = bridge.commands.push(checked);
                    }
                    Ok(None) => {}
                    Err(_) => report.commands_refused += 1,
                }
            }
            if sidecar.aligning && cycle % CORRECTION_CYCLES == 0 {
                let (correction, class) = sidecar.random_correction(now);
                *report.corrections_by_class.entry(class).or_default() += 1;
                bridge.push_correction(correction);
            }
        }
        let output = served.on_cycle(&state_of(&panda), 1);
        let (CycleOutput::Continue(pose) | CycleOutput::Finish(pose)) = output;
        if let Err(v) = monitor.observe(&pose, CYCLE_NS as f64 * 1e-9) {
            report.violations += 1;
            report
                .first_violation
                .get_or_insert_with(|| format!("cycle {cycle}: {v:?}"));
        }
        let p = pose.translation.vector;
        if !config.workspace.contains(&[p.x, p.y, p.z]) {
            report.outside_workspace += 1;
        }
        if panda.tick(Some(&pose)).is_err() {
            report.reflexes += 1;
            panda.recover();
            panda.begin_motion().expect("recovered");
            monitor.reset(&panda.commanded());
        }
        // The gripper, served at once; the link thread's part: take what the cycle handed over.
        while let Some(request) = gripper.next_request() {
            gripper.report_from_cycle(request.width_m, false);
        }
        gripper.report_from_cycle(gripper.width_m(), true);
        while bridge.states.pop().is_some() {}
        while bridge.disposal.pop().is_some() {}
        while let Some(status) = bridge.statuses.pop() {
            let reason = Reason::from_code(status.reason).unwrap_or(Reason::None);
            if reason == Reason::Watchdog {
                report.watchdog_trips += 1;
            } else if status.phase == Phase::Aligning.code() && reason != Reason::None {
                *report
                    .corrections_refused_by
                    .entry(reason.name())
                    .or_default() += 1;
            }
        }
        clock.tick(CYCLE_NS);
        report.cycles += 1;
    }
    report.corrections_accepted = served.correction_counts().0;
    report.rss_end_kib = rss_kib();
    report
}
