//! The deployment code path end to end without a robot: our controller through
//! libfranka-rs 0.9 against the wire-level fake Franka. Each test binds its own loopback
//! address, so they run in parallel.

mod common;

use franka::MotionFinished;
use nalgebra::Isometry3;
use osil_fake_robot::fci::wire::robot_mode;
use osil_fake_robot::fci::FakeFranka;
use osil_shared::config::{
    Backend, ControllerConfig, FrankaClient, FrankaConfig, RealtimePolicy, ReflexPolicy,
};
use osil_shared::se3::{rotation_distance, translation_distance};
use rt_controller::arm::{ArmError, Reflex};
use rt_controller::control::Job;
use rt_controller::session::{run_job, RunOptions, RunOutcome, SessionError};

/// These tests run 1 kHz loops over loopback without real-time priority: one at a time, so
/// that on a 2-core machine they do not starve each other into communication reflexes.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|p| p.into_inner())
}

fn franka_config_for(address: &str) -> ControllerConfig {
    let mut c = common::config("mock.toml");
    c.arm.backend = Backend::Franka;
    c.arm.franka = Some(FrankaConfig {
        address: address.into(),
        realtime: RealtimePolicy::Ignore,
        gripper: false,
        cutoff_frequency_hz: 1000.0,
    });
    c
}

/// A fake Franka on `address` in lock-step: the tests share a busy machine, where a
/// descheduled client slows the simulated robot down instead of tripping its 1 kHz reflexes
/// (a command that never comes still counts lost, see `FakeFrankaStats::lockstep_timeouts`).
fn fake_at(address: &str, config: &ControllerConfig, protocol: u16) -> FakeFranka {
    let fake = osil_shared::config::FakeFrankaConfig {
        bind: address.into(),
        server_version: protocol,
        lockstep: true,
    };
    FakeFranka::start_with(&fake, &config.arm.sim).unwrap()
}

/// The FCI clients and the protocol each speaks to the fake: libfranka-rs (5), franka-rs to a
/// Panda (5, its fallback) and to an FR3 (10).
const CLIENTS: [(FrankaClient, u16); 3] = [
    (FrankaClient::LibfrankaRs, 5),
    (FrankaClient::FrankaRs, 5),
    (FrankaClient::FrankaRs, 10),
];

/// Runs `test` once per client of [`CLIENTS`], with a config for it on its own loopback address
/// `127.0.K.last` and the protocol its fake should speak.
fn for_each_client(last: u8, test: impl Fn(&str, ControllerConfig, u16)) {
    for (k, (client, protocol)) in CLIENTS.into_iter().enumerate() {
        let address = format!("127.0.{}.{last}", k + 1);
        let mut config = franka_config_for(&address);
        config.arm.client = client;
        eprintln!("{} on protocol {protocol}", client.name());
        test(&address, config, protocol);
    }
}

fn go_by(dx: f64, dz: f64) -> impl FnOnce(&rt_controller::arm::ArmState) -> Job {
    move |s| Job::GoTo {
        pose: Isometry3::translation(dx, 0.0, dz) * s.commanded,
    }
}

fn run(config: &ControllerConfig, dx: f64, dz: f64) -> Result<RunOutcome, SessionError> {
    run_job(config, go_by(dx, dz), &RunOptions::default())
}

fn wait_for_settled_pose(fake: &FakeFranka) -> Isometry3<f64> {
    std::thread::sleep(std::time::Duration::from_millis(100));
    fake.pose()
}

#[test]
fn each_client_runs_a_cartesian_motion_to_completion_on_the_fake() {
    let _serial = serial();
    for_each_client(11, |address, config, protocol| {
        cartesian_motion_to_completion(address, &config, protocol)
    });
}

fn cartesian_motion_to_completion(address: &str, config: &ControllerConfig, protocol: u16) {
    let config = config.clone();
    let fake = fake_at(address, &config, protocol);
    let outcome = run(&config, 0.06, -0.04).unwrap();
    assert!(outcome.error.is_none(), "{:?}", outcome.error);
    let target = Isometry3::translation(0.06, 0.0, -0.04) * common::start_pose(&config);
    let pose = wait_for_settled_pose(&fake);
    assert!(
        translation_distance(&pose, &target) < 1e-5,
        "fake ended at {pose}"
    );
    assert!(rotation_distance(&pose, &target) < 1e-6);
    let stats = fake.stats();
    assert_eq!((stats.motions, stats.reflexes), (1, 0));
    assert_eq!(fake.robot_mode(), robot_mode::IDLE);
    let round_trips = fake.drain_round_trips();
    // How long they take is the benchmark's business (`--bench fci_clients`), not a test's.
    assert!(
        round_trips.len() as u64 >= outcome.stats.cycles / 2,
        "the fake times the round trips"
    );
}

#[test]
fn an_fr3_speaking_protocol_10_is_refused_by_libfranka_rs_with_a_readable_error() {
    let _serial = serial();
    let config = franka_config_for("127.0.0.12");
    let fake = FakeFranka::start("127.0.0.12", 10, &config.arm.sim).unwrap();
    let err = run(&config, 0.05, 0.0).unwrap_err();
    let SessionError::Arm(cause) = &err else {
        panic!("not an arm error: {err}");
    };
    assert_eq!(
        cause,
        &ArmError::IncompatibleVersion {
            server: 10,
            library: 5
        }
    );
    assert!(err.to_string().contains("robot speaks version 10"), "{err}");
    assert_eq!(fake.stats().motions, 0, "nothing moved");
}

fn reflex_run(
    address: &str,
    mut config: ControllerConfig,
    protocol: u16,
    policy: ReflexPolicy,
) -> (RunOutcome, FakeFranka) {
    config.arm.sim.faults.reflex_at_s = Some(0.2);
    config.recovery.on_reflex = policy;
    let fake = fake_at(address, &config, protocol);
    let outcome = run(&config, 0.1, 0.0).unwrap();
    (outcome, fake)
}

#[test]
fn an_injected_reflex_is_reported_by_name_and_the_stop_policy_leaves_the_arm_stopped() {
    let _serial = serial();
    for_each_client(13, |address, config, protocol| {
        let (outcome, fake) = reflex_run(address, config, protocol, ReflexPolicy::Stop);
        match &outcome.error {
            Some(ArmError::Reflex { reflexes, .. }) => {
                assert_eq!(reflexes, &vec![Reflex::CartesianReflex])
            }
            other => panic!("expected the injected reflex, got {other:?}"),
        }
        assert!(!outcome.recovered);
        assert_eq!(fake.robot_mode(), robot_mode::REFLEX);
        assert_eq!(fake.stats().recoveries, 0);
    });
}

#[test]
fn an_injected_reflex_is_recovered_automatically_under_the_recover_policy() {
    let _serial = serial();
    for_each_client(14, |address, config, protocol| {
        let (outcome, fake) = reflex_run(address, config, protocol, ReflexPolicy::Recover);
        assert!(matches!(&outcome.error, Some(ArmError::Reflex { .. })));
        assert!(outcome.recovered);
        assert_eq!(fake.stats().recoveries, 1);
        assert_eq!(fake.robot_mode(), robot_mode::IDLE);
    });
}

#[test]
fn five_percent_lost_state_packets_cause_no_reflex() {
    let _serial = serial();
    for_each_client(15, |address, config, protocol| {
        five_percent_lost(address, config, protocol)
    });
}

fn five_percent_lost(address: &str, mut config: ControllerConfig, protocol: u16) {
    config.arm.sim.faults.lost_cycle_probability = 0.05;
    config.arm.sim.faults.seed = 5;
    let fake = fake_at(address, &config, protocol);
    let outcome = run(&config, 0.08, 0.05).unwrap();
    assert!(outcome.error.is_none(), "{:?}", outcome.error);
    let stats = fake.stats();
    assert!(
        stats.states_dropped * 100 >= stats.states_sent * 3,
        "{stats:?}"
    );
    assert_eq!(stats.reflexes, 0);
    assert!(
        outcome.report.lost_cycles > 0,
        "the controller saw the gaps and caught up"
    );
    let target = Isometry3::translation(0.08, 0.0, 0.05) * common::start_pose(&config);
    assert!(translation_distance(&wait_for_settled_pose(&fake), &target) < 1e-5);
}

#[test]
fn the_fake_franka_backend_reports_wire_level_state_to_command_latency() {
    let _serial = serial();
    let mut config = common::config("fake-franka.toml");
    config.arm.fake_franka.bind = "127.0.0.16".into();
    let outcome = run(&config, 0.03, 0.0).unwrap();
    assert!(outcome.error.is_none(), "{:?}", outcome.error);
    assert_eq!(outcome.backend, "fake-franka");
    let s2c = outcome
        .report
        .state_to_command_us
        .expect("the in-process fake times every round trip");
    assert!(s2c.p50 > 0.0 && s2c.p50 <= s2c.max, "{s2c:?}");
}

#[test]
fn the_robot_vanishing_mid_motion_is_an_error_not_a_crash() {
    let _serial = serial();
    for_each_client(17, |address, config, protocol| {
        let fake = fake_at(address, &config, protocol);
        let killer = std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_millis(300));
            drop(fake);
        });
        let outcome = run(&config, 0.15, 0.0).unwrap();
        killer.join().unwrap();
        match outcome.error {
            Some(ArmError::Panic(_) | ArmError::Connection(_) | ArmError::Other(_)) => {}
            other => panic!("expected a contained failure, got {other:?}"),
        }
    });
}

/// Writes `bytes` to the fake at `address` and leaves the connection open for `hold`.
fn hostile_client(address: &str, bytes: &[u8], hold: std::time::Duration) -> std::net::TcpStream {
    use std::io::Write;
    let mut stream = std::net::TcpStream::connect((address, 1337)).unwrap();
    let _ = stream.write_all(bytes);
    std::thread::sleep(hold);
    stream
}

/// A header: command, id, size (the whole message's), little-endian as libfranka-rs sends it.
fn header(command: u32, id: u32, size: u32) -> Vec<u8> {
    [command, id, size]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect()
}

#[test]
fn hostile_clients_do_not_keep_a_proper_client_from_the_fake() {
    let _serial = serial();
    let address = "127.0.0.19";
    let config = franka_config_for(address);
    let fake = fake_at(address, &config, 5);
    let short = std::time::Duration::from_millis(50);
    // An idle connection that never speaks, kept open through the proper client's motion.
    let _idle = hostile_client(address, &[], short);
    // A header claiming 4 GiB: refused without allocating it.
    let _huge = hostile_client(address, &header(1, 1, u32::MAX), short);
    // A MOVE with a junk body from a client that never connected.
    let mut junk = header(1, 2, 12 + 56);
    junk.extend(std::iter::repeat_n(0xAB, 56));
    let _junk = hostile_client(address, &junk, short);
    // Noise.
    let noise: Vec<u8> = (0..2000u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    drop(hostile_client(address, &noise, short));
    let outcome = run(&config, 0.03, 0.0).unwrap();
    assert!(outcome.error.is_none(), "{:?}", outcome.error);
    let stats = fake.stats();
    assert_eq!((stats.motions, stats.reflexes), (1, 0), "{stats:?}");
    assert_eq!(fake.robot_mode(), robot_mode::IDLE);
}

/// A torque motion (libfranka's `control_torques`: an external controller beside a zero joint
/// velocity generator) ends in a reflex on the fake, which simulates Cartesian motion only;
/// however it ends, the state must stop reporting the external controller, or every later
/// motion is refused: libfranka-rs panicked "Attempted to start multiple motions!" in our own
/// controller's next move.
#[test]
fn a_torque_motion_is_refused_and_leaves_nothing_running_for_the_next_motion() {
    use franka::{Robot, RobotState, Torques};
    let _serial = serial();
    let config = franka_config_for("127.0.0.20");
    let fake = fake_at("127.0.0.20", &config, 5);
    {
        let mut robot = Robot::new("127.0.0.20", franka::RealtimeConfig::Ignore, None).unwrap();
        let zero = |_: &RobotState, _: &std::time::Duration| Torques::new([0.0; 7]);
        let refused = robot.control_torques(zero, None, None).unwrap_err();
        assert!(refused.to_string().contains("rejected"), "{refused}");
        robot.automatic_error_recovery().unwrap();
    }
    let outcome = run(&config, 0.03, 0.0).unwrap();
    assert!(outcome.error.is_none(), "{:?}", outcome.error);
    let target = Isometry3::translation(0.03, 0.0, 0.0) * common::start_pose(&config);
    assert!(translation_distance(&wait_for_settled_pose(&fake), &target) < 1e-5);
}

/// How far `O_T_EE` is from the forward kinematics of `q` (m, rad).
fn kinematic_mismatch(state: &franka::RobotState) -> (f64, f64) {
    use osil_shared::kinematics::forward;
    use osil_shared::se3::isometry_from_franka;
    let flange_to_tcp = isometry_from_franka(&state.F_T_EE).unwrap();
    let fk = forward(&state.q, &flange_to_tcp);
    let pose = isometry_from_franka(&state.O_T_EE).unwrap();
    (
        translation_distance(&fk, &pose),
        rotation_distance(&fk, &pose),
    )
}

#[test]
fn libfrankas_joint_motion_with_its_rate_limiter_ends_where_asked_then_our_controller_moves() {
    use franka::{JointPositions, Robot, RobotState};
    let _serial = serial();
    let config = franka_config_for("127.0.0.22");
    let fake = fake_at("127.0.0.22", &config, 5);
    let mut worst = (0.0f64, 0.0f64);
    let mut goal = [0.0; 7];
    {
        let mut robot = Robot::new("127.0.0.22", franka::RealtimeConfig::Ignore, None).unwrap();
        let state = robot.read_once().unwrap();
        assert_eq!(
            state.O_ddP_O,
            [0.0, 0.0, -9.81],
            "the base at rest under gravity"
        );
        // libfranka's generate_joint_position_motion, its first half: joints 4, 5 and 7 turn
        // by π/4 in 2.5 s from rest to rest, through libfranka's rate limiter (its default).
        let (mut time, mut start) = (0.0, [0.0; 7]);
        let motion = |state: &RobotState, period: &std::time::Duration| {
            time += period.as_secs_f64();
            if time == 0.0 {
                start = state.q_d;
            }
            let (dt, dr) = kinematic_mismatch(state);
            worst = (worst.0.max(dt), worst.1.max(dr));
            let delta = std::f64::consts::PI / 8.0
                * (1.0 - (std::f64::consts::PI / 2.5 * time.min(2.5)).cos());
            let mut q = start;
            for j in [3, 4, 6] {
                q[j] += delta;
            }
            goal = q;
            let command = JointPositions::new(q);
            if time >= 2.5 {
                command.motion_finished()
            } else {
                command
            }
        };
        robot
            .control_joint_positions(motion, None, None, None)
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(100));
        let end = robot.read_once().unwrap();
        for (j, (q, goal)) in end.q.iter().zip(&goal).enumerate() {
            assert!((q - goal).abs() < 1e-5, "joint {j}: {q} vs {goal}");
        }
    }
    // The joints and the pose agree throughout, within 0.1 mm / 0.01° (here far closer).
    assert!(
        worst.0 < 1e-4 && worst.1 < 0.01f64.to_radians(),
        "{worst:?}"
    );
    let outcome = run(&config, 0.0, -0.05).unwrap();
    assert!(outcome.error.is_none(), "{:?}", outcome.error);
    assert_eq!(fake.stats().reflexes, 0);
}

#[test]
fn the_hand_on_the_wire_homes_moves_grasps_as_the_hand_decides_and_stops() {
    let _serial = serial();
    let config = franka_config_for("127.0.0.21");
    let fake = fake_at("127.0.0.21", &config, 5);
    let mut gripper = franka::Gripper::new("127.0.0.21").unwrap();
    let state = gripper.read_once().unwrap();
    assert!((state.width - config.arm.sim.gripper_width_m).abs() < 1e-9);
    assert!((state.max_width - config.arm.sim.gripper_max_width_m).abs() < 1e-9);
    assert!(!state.is_grasped && state.temperature > 0);

    assert!(gripper.homing().unwrap());
    assert!((gripper.read_once().unwrap().width - state.max_width).abs() < 1e-9);
    assert!(gripper.move_gripper(0.04, 0.1).unwrap());
    assert!((gripper.read_once().unwrap().width - 0.04).abs() < 1e-9);
    // Beyond the Hand's range, or pushing harder than it can: refused.
    assert!(gripper.move_gripper(state.max_width + 0.01, 0.1).is_err());
    assert!(gripper
        .grasp(0.03, 0.1, 500.0, Some(0.005), Some(0.005))
        .is_err());

    // A 3 cm object: a grasp expecting 2 cm ± 5 mm closes on it and holds nothing; one
    // expecting 3 cm holds it, and the state says so.
    fake.hand().place_object(Some(0.03));
    assert!(!gripper
        .grasp(0.02, 0.1, 20.0, Some(0.005), Some(0.005))
        .unwrap());
    let state = gripper.read_once().unwrap();
    assert!((state.width - 0.03).abs() < 1e-9 && !state.is_grasped);
    assert!(gripper
        .grasp(0.03, 0.1, 20.0, Some(0.005), Some(0.005))
        .unwrap());
    assert!(gripper.read_once().unwrap().is_grasped);

    // A slow move, stopped from a second connection: the move is aborted where the fingers
    // are, and the stop succeeds.
    fake.hand().place_object(None);
    let slow = std::thread::spawn(move || gripper.move_gripper(0.08, 0.01));
    std::thread::sleep(std::time::Duration::from_millis(300));
    let mut other = franka::Gripper::new("127.0.0.21").unwrap();
    assert!(other.stop().unwrap());
    let moved = slow.join().unwrap();
    assert!(moved.is_err(), "the interrupted move reports the abort");
    // An unstopped move would have ended at 8 cm (5 s at 1 cm/s).
    let width = other.read_once().unwrap().width;
    assert!(width > 0.03 && width < 0.07, "stopped on the way: {width}");
}

#[test]
fn libfrankas_cartesian_example_with_its_rate_limiter_ends_at_its_target() {
    use franka::{CartesianPose, Robot, RobotState};
    let _serial = serial();
    let mut config = franka_config_for("127.0.0.24");
    // Pointing down, tilted 10° about x: libfranka-rs 0.9's rate limiter reads an exactly 180°
    // rotation as none (its `array_to_isometry` starts nalgebra's iterative fit at identity).
    let tilt = 10f64.to_radians();
    config.arm.sim.initial_pose = [
        [1.0, 0.0, 0.0, 0.307],
        [0.0, -tilt.cos(), tilt.sin(), 0.0],
        [0.0, -tilt.sin(), -tilt.cos(), 0.487],
        [0.0, 0.0, 0.0, 1.0],
    ];
    let fake = fake_at("127.0.0.24", &config, 5);
    let mut robot = Robot::new("127.0.0.24", franka::RealtimeConfig::Ignore, None).unwrap();
    // libfranka's generate_cartesian_pose_motion, out to the far end of its arc (0.3 m along
    // x and down, from rest to rest in 5 s), with libfranka's defaults: rate limiter on,
    // 100 Hz low-pass.
    let (mut time, mut start, mut worst) = (0.0, [0.0; 16], (0.0f64, 0.0f64));
    let motion = |state: &RobotState, period: &std::time::Duration| {
        time += period.as_secs_f64();
        if time == 0.0 {
            start = state.O_T_EE_c;
        }
        let (dt, dr) = kinematic_mismatch(state);
        worst = (worst.0.max(dt), worst.1.max(dr));
        let angle = std::f64::consts::FRAC_PI_4
            * (1.0 - (std::f64::consts::PI / 5.0 * time.min(5.0)).cos());
        let mut pose = start;
        pose[12] += 0.3 * angle.sin();
        pose[14] += 0.3 * (angle.cos() - 1.0);
        let command = CartesianPose::new(pose, None);
        if time >= 5.0 {
            command.motion_finished()
        } else {
            command
        }
    };
    robot
        .control_cartesian_pose(motion, None, None, None)
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(100));
    let end = robot.read_once().unwrap();
    let target = [start[12] + 0.3, start[13], start[14] - 0.3];
    let error = ((end.O_T_EE[12] - target[0]).powi(2)
        + (end.O_T_EE[13] - target[1]).powi(2)
        + (end.O_T_EE[14] - target[2]).powi(2))
    .sqrt();
    eprintln!(
        "libfranka's Cartesian example ended {:.3} mm from its target",
        error * 1e3
    );
    assert!(error < 1e-3, "ended {:.2} mm from its target", error * 1e3);
    assert!(
        worst.0 < 1e-4 && worst.1 < 0.01f64.to_radians(),
        "{worst:?}"
    );
    let stats = fake.stats();
    assert_eq!(
        (stats.reflexes, stats.lockstep_timeouts),
        (0, 0),
        "{stats:?}"
    );
}

#[test]
fn franka_rs_speaks_protocol_10_to_an_fr3_and_falls_back_to_5_for_a_panda() {
    let _serial = serial();
    for (protocol, address) in [(10, "127.0.0.25"), (5, "127.0.0.26")] {
        let config = franka_config_for(address);
        let _fake = fake_at(address, &config, protocol);
        let franka = config.arm.franka.as_ref().unwrap();
        let arm = rt_controller::arm::franka_rs::FrankaRsArm::connect(franka, "franka").unwrap();
        assert_eq!(arm.server_version(), Some(protocol));
    }
}
