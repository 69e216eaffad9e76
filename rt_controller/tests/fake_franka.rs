//! The deployment code path end to end without a robot: our controller through
//! libfranka-rs 0.9 against the wire-level fake Franka. Each test binds its own loopback
//! address, so they run in parallel.

mod common;

use nalgebra::Isometry3;
use osil_fake_robot::fci::wire::robot_mode;
use osil_fake_robot::fci::FakeFranka;
use osil_shared::config::{Backend, ControllerConfig, FrankaConfig, RealtimePolicy, ReflexPolicy};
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
fn libfranka_runs_a_cartesian_motion_to_completion_on_the_fake() {
    let _serial = serial();
    let config = franka_config_for("127.0.0.11");
    let fake = FakeFranka::start("127.0.0.11", 5, &config.arm.sim).unwrap();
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
    assert!(
        round_trips.len() as u64 >= outcome.stats.cycles / 2,
        "the fake times the round trips"
    );
    assert!(round_trips.iter().all(|&ns| ns < 20_000_000));
}

#[test]
fn a_server_of_another_protocol_version_is_refused_with_a_readable_error() {
    let _serial = serial();
    let config = franka_config_for("127.0.0.12");
    let fake = FakeFranka::start("127.0.0.12", 4, &config.arm.sim).unwrap();
    let err = run(&config, 0.05, 0.0).unwrap_err();
    let SessionError::Arm(cause) = &err else {
        panic!("not an arm error: {err}");
    };
    assert_eq!(
        cause,
        &ArmError::IncompatibleVersion {
            server: 4,
            library: 5
        }
    );
    assert!(err.to_string().contains("robot speaks version 4"), "{err}");
    assert_eq!(fake.stats().motions, 0, "nothing moved");
}

fn reflex_run(address: &str, policy: ReflexPolicy) -> (RunOutcome, FakeFranka) {
    let mut config = franka_config_for(address);
    config.arm.sim.faults.reflex_at_s = Some(0.2);
    config.recovery.on_reflex = policy;
    let fake = FakeFranka::start(address, 5, &config.arm.sim).unwrap();
    let outcome = run(&config, 0.1, 0.0).unwrap();
    (outcome, fake)
}

#[test]
fn an_injected_reflex_is_reported_and_the_stop_policy_leaves_the_arm_stopped() {
    let _serial = serial();
    let (outcome, fake) = reflex_run("127.0.0.13", ReflexPolicy::Stop);
    match &outcome.error {
        Some(ArmError::Reflex { reflexes, .. }) => {
            assert_eq!(reflexes, &vec![Reflex::CartesianReflex])
        }
        other => panic!("expected the injected reflex, got {other:?}"),
    }
    assert!(!outcome.recovered);
    assert_eq!(fake.robot_mode(), robot_mode::REFLEX);
    assert_eq!(fake.stats().recoveries, 0);
}

#[test]
fn an_injected_reflex_is_recovered_automatically_under_the_recover_policy() {
    let _serial = serial();
    let (outcome, fake) = reflex_run("127.0.0.14", ReflexPolicy::Recover);
    assert!(matches!(&outcome.error, Some(ArmError::Reflex { .. })));
    assert!(outcome.recovered);
    assert_eq!(fake.stats().recoveries, 1);
    assert_eq!(fake.robot_mode(), robot_mode::IDLE);
}

#[test]
fn five_percent_lost_state_packets_cause_no_reflex() {
    let _serial = serial();
    let mut config = franka_config_for("127.0.0.15");
    config.arm.sim.faults.lost_cycle_probability = 0.05;
    config.arm.sim.faults.seed = 5;
    let fake = FakeFranka::start("127.0.0.15", 5, &config.arm.sim).unwrap();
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
    let config = franka_config_for("127.0.0.17");
    let fake = FakeFranka::start("127.0.0.17", 5, &config.arm.sim).unwrap();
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
    let fake = FakeFranka::start(address, 5, &config.arm.sim).unwrap();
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
fn a_torque_motion_leaves_no_controller_running_for_the_next_motion() {
    use franka::{Robot, RobotState, Torques};
    let _serial = serial();
    let config = franka_config_for("127.0.0.20");
    let fake = FakeFranka::start("127.0.0.20", 5, &config.arm.sim).unwrap();
    {
        let mut robot = Robot::new("127.0.0.20", franka::RealtimeConfig::Ignore, None).unwrap();
        let zero = |_: &RobotState, _: &std::time::Duration| Torques::new([0.0; 7]);
        assert!(robot.control_torques(zero, None, None).is_err());
        robot.automatic_error_recovery().unwrap();
    }
    let outcome = run(&config, 0.03, 0.0).unwrap();
    assert!(outcome.error.is_none(), "{:?}", outcome.error);
    let target = Isometry3::translation(0.03, 0.0, 0.0) * common::start_pose(&config);
    assert!(translation_distance(&wait_for_settled_pose(&fake), &target) < 1e-5);
}
