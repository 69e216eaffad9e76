//! The 1 kHz cycle allocates nothing: a counting global allocator, armed only on the
//! control thread, over more than 10 000 cycles of trajectory generation, replay with
//! gripper events, target changes and braking (on the Panda with joints: the joint-rate
//! governor and its inverse kinematics), and the mock arm's limit checks.

mod common;
mod counting;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use nalgebra::{Isometry3, Vector3};
use osil_fake_robot::panda::SimPanda;
use osil_fake_robot::scripted_demo::pick_and_place;
use rt_controller::arm::gripper::GripperLink;
use rt_controller::arm::mock::MockArm;
use rt_controller::arm::{Arm, ArmState, CycleHandler, CycleOutput};
use rt_controller::control::{Controller, Job};
use rt_controller::motion::replay::ReplayPlan;
use rt_controller::profile::sample_ring;
use rt_controller::rt::Clock;

use counting::{count_on_this_thread, counted};

/// Runs `controller` on a mock arm on a fresh thread, counting that thread's
/// allocations during the whole control session; returns (allocations, cycles).
fn run_counted<H: CycleHandler + Send + 'static>(
    config: &osil_shared::config::ControllerConfig,
    controller: H,
    cycles_of: fn(&H) -> u64,
    gripper: Arc<GripperLink>,
    mut arm: MockArm,
) -> (u64, u64) {
    let stop = Arc::new(AtomicBool::new(false));
    let gripper_thread = (!arm.serve_gripper_in_cycle(&gripper)).then(|| {
        let (link, stop) = (gripper.clone(), stop.clone());
        let mut g = arm.take_gripper().unwrap();
        std::thread::spawn(move || link.serve(g.as_mut(), &stop))
    });
    let (mut recorder, _source) = sample_ring(config.profile.ring_capacity);
    let (allocations, cycles) = std::thread::spawn(move || {
        let mut controller = controller;
        let (result, n) = count_on_this_thread(|| arm.control(&mut controller, &mut recorder));
        result.unwrap();
        (n, cycles_of(&controller))
    })
    .join()
    .unwrap();
    stop.store(true, Ordering::Release);
    if let Some(thread) = gripper_thread {
        thread.join().unwrap();
    }
    (allocations, cycles)
}

fn controller_cycles(c: &Controller) -> u64 {
    c.stats().cycles
}

#[test]
fn counting_allocator_sees_allocations_when_armed() {
    let (_v, n) = count_on_this_thread(|| vec![1u8; 16]);
    assert!(
        n >= 1,
        "the allocator must count, or the zero below proves nothing"
    );
}

/// A controller replaying a pick-and-place with two gripper events, and its gripper link.
fn pick_and_place_replay(
    config: &osil_shared::config::ControllerConfig,
) -> (Controller, Arc<GripperLink>) {
    let samples = pick_and_place(&common::start_pose(config), 3);
    let plan = ReplayPlan::from_samples(&samples, &config.limits).unwrap();
    assert!(plan.gripper_events().len() >= 2);
    let gripper = GripperLink::new(0.08);
    let controller = Controller::new(
        Job::Replay { plan },
        &config.limits,
        &config.workspace,
        gripper.clone(),
        common::never(),
    );
    (controller, gripper)
}

#[test]
fn replay_with_gripper_events_allocates_nothing_per_cycle() {
    let config = common::fast_mock();
    let (controller, gripper) = pick_and_place_replay(&config);
    let (allocations, cycles) = run_counted(
        &config,
        controller,
        controller_cycles,
        gripper,
        MockArm::new(&config.arm.sim),
    );
    assert!(cycles >= 10_000, "only {cycles} cycles");
    assert_eq!(
        allocations, 0,
        "{allocations} allocations in {cycles} cycles"
    );
}

#[test]
fn replay_on_the_virtual_clock_with_the_gripper_served_in_cycle_allocates_nothing() {
    use rt_controller::rt::VirtualClock;

    let config = common::fast_mock();
    let (controller, gripper) = pick_and_place_replay(&config);
    let clock = VirtualClock::new(common::never());
    let done = Arc::new(AtomicBool::new(false));
    // The sidecar's part: grants of 10 ms, each once the arm has used the previous one.
    let granter = {
        let (clock, done) = (clock.clone(), done.clone());
        std::thread::spawn(move || {
            let mut grants = 0u64;
            while !done.load(Ordering::Acquire) {
                if clock.now_ns() > clock.granted_ns() {
                    clock.grant(clock.granted_ns() + 10_000_000);
                    grants += 1;
                }
                std::thread::sleep(std::time::Duration::from_micros(50));
            }
            grants
        })
    };
    let (allocations, cycles) = run_counted(
        &config,
        controller,
        controller_cycles,
        gripper,
        MockArm::on_virtual_clock(&config.arm.sim, clock.clone()),
    );
    done.store(true, Ordering::Release);
    let grants = granter.join().unwrap();
    assert!(cycles >= 10_000, "only {cycles} cycles");
    assert!(
        grants as f64 >= cycles as f64 / 10.0 - 1.0,
        "{grants} grants for {cycles} cycles: the arm did not wait for them"
    );
    assert_eq!(
        allocations, 0,
        "{allocations} allocations in {cycles} cycles"
    );
}

/// Pushes a new go-to target every 200 cycles, then brakes.
struct Retargeting {
    inner: Controller,
    start: Isometry3<f64>,
    cycle: u64,
    stop: Arc<AtomicBool>,
}

impl CycleHandler for Retargeting {
    fn on_start(&mut self, state: &ArmState) {
        self.inner.on_start(state);
    }
    fn on_cycle(&mut self, state: &ArmState, elapsed: u32) -> CycleOutput {
        self.cycle += 1;
        if self.cycle.is_multiple_of(200) && self.cycle < 10_500 {
            let k = (self.cycle / 200) as f64;
            let offset = Vector3::new(
                0.05 * (k * 0.7).sin(),
                0.05 * (k * 1.3).cos(),
                0.03 * (k * 0.9).sin(),
            );
            let target = Isometry3::from_parts(
                (self.start.translation.vector + offset).into(),
                nalgebra::UnitQuaternion::from_scaled_axis(Vector3::z() * 0.2 * k.sin())
                    * self.start.rotation,
            );
            let _ = self.inner.handles().targets.push(target);
        }
        if self.cycle == 10_600 {
            self.stop.store(true, Ordering::Relaxed);
        }
        self.inner.on_cycle(state, elapsed)
    }
}

#[test]
fn target_changes_mid_motion_and_braking_allocate_nothing() {
    // On the Panda with joints: each new target's joints are solved and every move's limits
    // kept where the joints keep theirs, inside the counted cycles.
    let config = common::fast_mock();
    let stop = Arc::new(AtomicBool::new(false));
    let gripper = GripperLink::new(0.08);
    let inner = common::holding_controller(&config, gripper.clone(), stop.clone());
    let mut arm = MockArm::around(
        SimPanda::with_joints(&config.arm.sim),
        &config.arm.sim,
        &Clock::Monotonic,
    );
    let (mut recorder, _source) = sample_ring(config.profile.ring_capacity);
    let start = common::start_pose(&config);
    let (allocations, handler) = std::thread::spawn(move || {
        let mut handler = Retargeting {
            inner,
            start,
            cycle: 0,
            stop,
        };
        let (result, n) = count_on_this_thread(|| arm.control(&mut handler, &mut recorder));
        result.unwrap();
        (n, handler)
    })
    .join()
    .unwrap();
    drop(gripper);
    assert!(handler.cycle > 10_600);
    assert!(handler.inner.stats().targets_accepted >= 50);
    assert_eq!(
        allocations, 0,
        "{allocations} allocations in {} cycles",
        handler.cycle
    );
}

/// Counts the allocations made inside the wrapped handler on the control thread.
struct CountedHandler {
    inner: Controller,
    inside: u64,
}

impl CycleHandler for CountedHandler {
    fn on_start(&mut self, state: &ArmState) {
        self.inner.on_start(state);
    }
    fn on_cycle(&mut self, state: &ArmState, elapsed: u32) -> CycleOutput {
        let before = counted();
        let out = self.inner.on_cycle(state, elapsed);
        self.inside += counted() - before;
        out
    }
}

#[test]
fn under_libfranka_our_cycle_allocates_nothing_and_libfranka_is_measured() {
    use osil_fake_robot::fci::FakeFranka;
    use osil_shared::config::{FrankaConfig, RealtimePolicy};
    use rt_controller::arm::franka::FrankaArm;

    let config = common::config("mock.toml");
    let fake = FakeFranka::start("127.0.0.21", 5, &config.arm.sim).unwrap();
    let franka = FrankaConfig {
        address: "127.0.0.21".into(),
        realtime: RealtimePolicy::Ignore,
        gripper: false,
        cutoff_frequency_hz: 1000.0,
    };
    let mut arm = FrankaArm::connect(&franka, "fake-franka").unwrap();
    let target = Isometry3::translation(0.05, 0.02, -0.03) * common::start_pose(&config);
    let inner = Controller::new(
        Job::GoTo { pose: target },
        &config.limits,
        &config.workspace,
        GripperLink::new(0.08),
        common::never(),
    );
    let (mut recorder, _source) = sample_ring(config.profile.ring_capacity);
    let (total, handler) = std::thread::spawn(move || {
        let mut handler = CountedHandler { inner, inside: 0 };
        let (result, n) = count_on_this_thread(|| arm.control(&mut handler, &mut recorder));
        result.unwrap();
        (n, handler)
    })
    .join()
    .unwrap();
    drop(fake);
    let cycles = handler.inner.stats().cycles;
    assert!(cycles > 300);
    assert_eq!(
        handler.inside, 0,
        "our cycle allocated {} times under libfranka-rs",
        handler.inside
    );
    // libfranka-rs's own per-cycle allocations (REFERENCE.md: 3 per cycle), reported, not hidden.
    eprintln!(
        "libfranka-rs: {total} heap operations in {cycles} cycles = {:.2} per cycle",
        total as f64 / cycles as f64
    );
    assert!(
        total >= cycles,
        "libfranka-rs allocates per cycle; if this changed, update docs/latency_and_benchmarks.md"
    );
}

/// A sidecar on the link, in a thread of this test: heartbeats, an alignment with good and bad
/// corrections, a go-to, a chunked replay with a gripper event, a gripper move, stop and hold.
/// Returns (robot states received, corrections applied, corrections rejected, done reports).
fn scripted_sidecar(instance: &str, stop: Arc<AtomicBool>) -> (u64, u64, u64, u64) {
    use osil_shared::clock::now_ns;
    use osil_shared::ipc::*;
    use osil_shared::se3::{isometry_from_franka, isometry_to_franka};
    use std::time::{Duration, Instant};

    let link = Link::open(instance, "test-sidecar").unwrap();
    let command = link.publisher(&COMMAND).unwrap();
    let correction = link.publisher(&CORRECTION).unwrap();
    let heartbeat = link.publisher(&SIDECAR_HEARTBEAT).unwrap();
    let states = link.subscriber(&ROBOT_STATE).unwrap();
    let statuses = link.subscriber(&STATUS).unwrap();
    let t0 = Instant::now();
    let (mut received, mut done) = (0u64, 0u64);
    let mut latest: Option<RobotState> = None;
    let mut seq = 0u64;
    let mut step = 0u32;
    let mut send = |kind: CommandKind, edit: &dyn Fn(&mut Command)| {
        seq += 1;
        let mut c = Command::new(seq, 1, kind);
        edit(&mut c);
        publish(&command, c).unwrap();
    };
    while t0.elapsed() < Duration::from_millis(7000) {
        std::thread::sleep(Duration::from_millis(5));
        while let Ok(Some(s)) = states.receive() {
            received += 1;
            latest = Some(*s);
        }
        while let Ok(Some(s)) = statuses.receive() {
            if s.phase == Phase::Done.code() {
                done += 1;
            }
        }
        let now = now_ns();
        publish(&heartbeat, Heartbeat::new(step as u64, now, 0)).unwrap();
        let ms = t0.elapsed().as_millis() as u32;
        let Some(state) = latest else { continue };
        let pose = isometry_from_franka(&state.o_t_ee).unwrap();
        match (step, ms) {
            (0, 200..) => {
                send(CommandKind::Align, &|_| {});
                step = 1;
            }
            (1, 300..=2000) => {
                // A correction every 5 ms toward 3 cm along x from the start; every 7th is bad.
                let goal = Isometry3::translation(0.337, 0.0, 0.487) * pose.rotation;
                let mut delta = isometry_to_franka(&(pose.inverse() * goal));
                let mut capture = state.time_ns;
                match ms % 7 {
                    0 => delta[12] = f64::NAN,
                    1 => capture = capture.saturating_sub(1_500_000_000),
                    _ => {}
                }
                let c = Correction {
                    seq: ms as u64,
                    capture_time_ns: capture,
                    sent_ns: now,
                    subtask: 1,
                    converged: 0,
                    delta_ee: delta,
                };
                publish(&correction, c).unwrap();
            }
            (1, 2001..) => {
                let target = isometry_to_franka(&(Isometry3::translation(0.02, 0.0, 0.0) * pose));
                send(CommandKind::GoTo, &|c| c.pose = target);
                step = 2;
            }
            (2, 3000..) => {
                // 150 waypoints over 1.5 s, 4 cm along y, the gripper closing half-way.
                let start = pose;
                let count = 150usize.div_ceil(REPLAY_CHUNK_LEN) as u32;
                for k in 0..count {
                    send(CommandKind::ReplayChunk, &|c| {
                        c.seq = 1000;
                        c.chunk_index = k;
                        c.chunk_count = count;
                        let first = k as usize * REPLAY_CHUNK_LEN;
                        let last = 150.min(first + REPLAY_CHUNK_LEN);
                        c.waypoint_count = (last - first) as u32;
                        for (slot, i) in (first..last).enumerate() {
                            let p =
                                Isometry3::translation(0.0, i as f64 * 0.04 / 150.0, 0.0) * start;
                            c.waypoints[slot] = Waypoint {
                                t_s: i as f64 * 0.01,
                                o_t_ee: isometry_to_franka(&p),
                                gripper_width_m: if i < 75 { 0.08 } else { 0.04 },
                            };
                        }
                    });
                }
                step = 3;
            }
            (3, 5500..) => {
                send(CommandKind::Gripper, &|c| c.gripper_width_m = 0.08);
                step = 4;
            }
            (4, 6200..) => {
                send(CommandKind::Stop, &|_| {});
                step = 5;
            }
            (5, 6400..) => {
                send(CommandKind::Hold, &|_| {});
                step = 6;
            }
            _ => {}
        }
    }
    stop.store(true, Ordering::Release);
    let s = latest.unwrap();
    (
        received,
        s.corrections_accepted,
        s.corrections_rejected,
        done,
    )
}

/// What the sidecar's MCAP log tap (`perception_sidecar::runlog::tap`) holds on the link: a
/// subscriber to each of robot states, statuses, commands and corrections beside the
/// sidecar's own, drained every millisecond until `stop`. Returns the robot states it read.
fn log_tap(instance: &str, stop: Arc<AtomicBool>) -> u64 {
    use osil_shared::ipc::*;
    let link = Link::open(instance, "test-log-tap").unwrap();
    let states = link.subscriber(&ROBOT_STATE).unwrap();
    let statuses = link.subscriber(&STATUS).unwrap();
    let commands = link.subscriber(&COMMAND).unwrap();
    let corrections = link.subscriber(&CORRECTION).unwrap();
    let mut read = 0u64;
    while !stop.load(Ordering::Acquire) {
        read += drain(&states, ROBOT_STATE.buffer + 1, |_| {}) as u64;
        drain(&statuses, STATUS.buffer + 1, |_| {});
        drain(&commands, COMMAND.buffer + 1, |_| {});
        drain(&corrections, CORRECTION.buffer + 1, |_| {});
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    read
}

#[test]
fn the_served_cycle_with_the_link_attached_allocates_nothing() {
    use rt_controller::control::RtBridge;
    use rt_controller::control::ServedController;
    use rt_controller::ipc::LinkThread;

    let mut config = common::config("mock.toml");
    config.link.instance = format!("alloc-test-{}", std::process::id());
    let bridge = RtBridge::new();
    let link = LinkThread::spawn(&config, bridge.clone(), Clock::Monotonic).unwrap();
    let gripper = GripperLink::new(0.08);
    let stop = Arc::new(AtomicBool::new(false));
    let inner = common::holding_controller(&config, gripper.clone(), stop.clone());
    let served = ServedController::new(inner, &config, bridge.clone(), Clock::Monotonic);
    let instance = config.link.instance.clone();
    let sidecar = {
        let (stop, instance) = (stop.clone(), instance.clone());
        std::thread::spawn(move || scripted_sidecar(&instance, stop))
    };
    let tap = {
        let stop = stop.clone();
        std::thread::spawn(move || log_tap(&instance, stop))
    };
    let (allocations, cycles) = run_counted(
        &config,
        served,
        |s: &ServedController| s.stats().cycles,
        gripper,
        MockArm::new(&config.arm.sim),
    );
    let (states, accepted, rejected, done) = sidecar.join().unwrap();
    let tapped = tap.join().unwrap();
    let summary = link.finish();
    println!(
        "{cycles} cycles; sidecar saw {states} states, {accepted} corrections applied, {rejected} rejected, {done} done; the log tap read {tapped} states; link: {} commands, {} corrections",
        summary.commands_received, summary.corrections_received
    );
    // The link really carried traffic both ways, or the zero proves nothing.
    assert!(cycles >= 6000, "only {cycles} cycles");
    assert!(
        states >= 5000 && tapped >= 5000,
        "the sidecar received only {states} robot states, the log tap {tapped}"
    );
    // Both verdicts on corrections: on a loaded machine more of the good ones arrive stale
    // (the link thread is not real-time), so only a floor of each is asked for.
    assert!(
        accepted >= 10 && rejected >= 10,
        "{accepted} applied, {rejected} rejected"
    );
    assert!(done >= 4, "only {done} commands reported done");
    assert_eq!(
        allocations, 0,
        "the served cycle allocated {allocations} times over {cycles} cycles"
    );
}
