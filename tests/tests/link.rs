//! The two processes over the iceoryx2 link: a `rt_controller serve` process (mock arm, and
//! once the fake Franka through libfranka-rs) and a sidecar — this test process through the
//! client API, or the `perception_sidecar` binary where it must be killed.

use std::process::Command;
use std::time::Duration;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use osil_shared::clock::now_ns;
use osil_shared::config::{load_toml, ControllerConfig};
use osil_shared::demo::read_trajectory;
use osil_shared::ipc::{error_bits, ControllerMode, Phase, Reason, RobotState};
use osil_shared::se3::{isometry_to_franka, rotation_distance, translation_distance};
use osil_tests::binary;
use osil_tests::controller::{
    commanded, connect, measured, set, start_controller, ControllerProcess,
};
use osil_tests::motion::{assert_commands_within, assert_holding, peak_speed};
use osil_tests::recorder::StateRecorder;
use perception_sidecar::link::SidecarLink;

const SUBTASK: u32 = 1;
/// The accuracy a correction must reach (issue 4).
const TOLERANCE_M: f64 = 0.5e-3;
const TOLERANCE_DEG: f64 = 0.05;

/// Waits until the arm has rested for a while, then returns its latest state.
fn settled(link: &mut SidecarLink) -> RobotState {
    std::thread::sleep(Duration::from_millis(200));
    link.latest_state().unwrap()
}

fn assert_close(what: &str, got: &Isometry3<f64>, want: &Isometry3<f64>) {
    let dt = translation_distance(got, want);
    let dr = rotation_distance(got, want).to_degrees();
    assert!(
        dt <= TOLERANCE_M && dr <= TOLERANCE_DEG,
        "{what}: {:.3} mm, {:.4}° from the expected pose",
        dt * 1e3,
        dr
    );
}

fn delta() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.02, -0.01, 0.015),
        UnitQuaternion::from_euler_angles(2f64.to_radians(), 0.0, 4f64.to_radians()),
    )
}

/// One full-gain correction moves the arm to `T_O_ee(capture) · ΔT_ee`.
fn one_correction_reaches_its_target(controller: &ControllerProcess) {
    let (mut link, _) = connect(controller);
    let align = link.align(SUBTASK).unwrap();
    link.await_phase(align, &[Phase::Aligning], Duration::from_secs(2))
        .unwrap();
    let at_capture = link.latest_state().unwrap();
    let target = measured(&at_capture) * delta();
    link.send_correction(SUBTASK, &delta(), at_capture.time_ns, true)
        .unwrap();
    link.await_done(align, Duration::from_secs(20)).unwrap();
    let end = settled(&mut link);
    assert_close("measured pose", &measured(&end), &target);
    assert_eq!(end.corrections_accepted, 1);
    assert_eq!(
        ControllerMode::from_code(end.mode),
        Some(ControllerMode::Idle)
    );
}

#[test]
fn a_full_gain_correction_moves_the_mock_arm_to_the_expected_pose() {
    let controller = start_controller(|t| set(t, &["tracking"], "gain", 1.0.into()));
    one_correction_reaches_its_target(&controller);
}

#[test]
fn a_full_gain_correction_moves_the_fake_franka_through_libfranka() {
    let controller = start_controller(|t| {
        set(t, &["tracking"], "gain", 1.0.into());
        set(t, &["arm"], "backend", "fake-franka".into());
        set(t, &["arm", "fake_franka"], "bind", "127.0.0.41".into());
    });
    one_correction_reaches_its_target(&controller);
    let log_path = controller.log.clone();
    let code = controller.stop();
    let log = std::fs::read_to_string(log_path).unwrap_or_default();
    assert_eq!(code, Some(0), "{log}");
    assert!(log.contains("fake-franka"), "{log}");
}

/// The closed loop with the default incremental gain: a "camera" measures the remaining
/// ΔT from the arm's pose, reports it 40 ms after capture (perception latency) while the
/// arm keeps moving, and the controller applies each from the pose at capture time.
#[test]
fn incremental_corrections_converge_without_bias_despite_latency() {
    let controller = start_controller(|_| {});
    let (mut link, start) = connect(&controller);
    let goal = measured(&start)
        * Isometry3::from_parts(
            Translation3::new(0.03, 0.02, -0.02),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 6f64.to_radians()),
        );
    let align = link.align(SUBTASK).unwrap();
    link.await_phase(align, &[Phase::Aligning], Duration::from_secs(2))
        .unwrap();
    let mut iterations = 0;
    loop {
        let capture = link.latest_state().unwrap();
        let remaining = measured(&capture).inverse() * goal;
        let converged = remaining.translation.vector.norm() < 0.1e-3
            && remaining.rotation.angle() < 0.01f64.to_radians();
        std::thread::sleep(Duration::from_millis(40));
        link.send_correction(SUBTASK, &remaining, capture.time_ns, converged)
            .unwrap();
        iterations += 1;
        if converged {
            break;
        }
        assert!(
            iterations < 100,
            "no convergence after {iterations} corrections"
        );
    }
    link.await_done(align, Duration::from_secs(10)).unwrap();
    let end = settled(&mut link);
    assert_close("converged pose", &measured(&end), &goal);
    assert_eq!(end.corrections_rejected, 0);
    println!("converged in {iterations} corrections at gain 0.5");
}

#[test]
fn a_replay_sent_as_a_command_executes_and_reports_done() {
    let controller = start_controller(|_| {});
    let (mut link, start) = connect(&controller);
    let demo = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../config/demo_pick_place/trajectory.csv");
    let samples = read_trajectory(&demo).unwrap().samples;
    let first = samples.first().unwrap();
    let last = samples.last().unwrap();
    let expected = commanded(&start) * (first.pose.inverse() * last.pose);
    let replay = link.replay(SUBTASK, &samples).unwrap();
    link.await_phase(replay, &[Phase::Executing], Duration::from_secs(2))
        .unwrap();
    let done = link.await_done(replay, Duration::from_secs(60)).unwrap();
    assert_eq!(done.subtask, SUBTASK);
    let end = settled(&mut link);
    assert_close("replay end", &measured(&end), &expected);
    assert!(
        (end.gripper_width_m - last.gripper_width_m).abs() < 1e-3,
        "gripper at {} m, the demo ended at {} m",
        end.gripper_width_m,
        last.gripper_width_m
    );
}

#[test]
fn nan_scaled_rotation_jump_and_stale_corrections_are_rejected_and_counted() {
    let controller = start_controller(|_| {});
    let (mut link, _) = connect(&controller);
    let align = link.align(SUBTASK).unwrap();
    link.await_phase(align, &[Phase::Aligning], Duration::from_secs(2))
        .unwrap();
    let before = settled(&mut link);
    let now = before.time_ns;
    let small = isometry_to_franka(&Isometry3::translation(0.0, 0.0, 0.01));
    let mut nan = small;
    nan[13] = f64::NAN;
    let mut scaled = small;
    for i in [0, 5, 10] {
        scaled[i] = 1.05;
    }
    let jump = isometry_to_franka(&Isometry3::translation(1.0, 0.0, 0.0));
    let bad = [
        (nan, now, Reason::NonFinite),
        (scaled, now, Reason::NotRigid),
        (jump, now, Reason::StepTooLarge),
        (small, now - 1_000_000_000, Reason::Stale),
    ];
    for (matrix, capture, _) in bad {
        link.send_correction_matrix(SUBTASK, matrix, capture, false)
            .unwrap();
    }
    let after = link
        .wait_for_state(Duration::from_secs(2), "4 rejections", |s| {
            s.corrections_rejected == 4
        })
        .unwrap();
    assert_eq!(after.corrections_accepted, 0);
    assert_ne!(after.error_bits & error_bits::CORRECTION_REJECTED, 0);
    let status = link.latest_status().unwrap();
    for (_, _, reason) in bad {
        assert_eq!(
            status.corrections_rejected_by[reason.code() as usize],
            1,
            "{} not counted once: {:?}",
            reason.name(),
            status.corrections_rejected_by
        );
    }
    let end = settled(&mut link);
    assert!(
        translation_distance(&commanded(&end), &commanded(&before)) < 1e-9,
        "a rejected correction moved the arm"
    );
}

/// `--speed-scale`: after a speed scale of 0.3 the controller plans every motion within 0.3
/// of its configured limits, and it refuses a scale above 1.
#[test]
fn a_speed_scale_keeps_every_motion_within_its_share_of_the_limits() {
    let controller = start_controller(|_| {});
    let config: ControllerConfig = load_toml(&controller.config).unwrap();
    let recorder = StateRecorder::start(&controller.instance);
    let (mut link, start) = connect(&controller);
    let too_fast = link.speed_scale(1.5).unwrap();
    let refused = link
        .await_done(too_fast, Duration::from_secs(5))
        .unwrap_err();
    assert!(refused.to_string().contains("speed scale"), "{refused}");
    let scale = link.speed_scale(0.3).unwrap();
    link.await_done(scale, Duration::from_secs(5)).unwrap();
    let from = recorder.snapshot().len();
    let mut target = commanded(&start);
    target.translation.vector.y += 0.25;
    let goto = link.goto(SUBTASK, &target).unwrap();
    link.await_done(goto, Duration::from_secs(30)).unwrap();
    let states = recorder.finish();
    let slow = config.limits.scaled(0.3);
    let checked = assert_commands_within(&states[from..], slow);
    assert!(checked > 500, "only {checked} commands checked");
    let peak = peak_speed(&states[from..]);
    let allowed = slow.translation.velocity;
    assert!(
        peak <= allowed * (1.0 + 1e-6) && peak > 0.4 * allowed,
        "peak {peak:.4} m/s against {allowed:.4} m/s allowed at 0.3"
    );
    assert_close(
        "the go-to's end",
        &commanded(states.last().unwrap()),
        &target,
    );
}

/// The sidecar (a `perception_sidecar link goto` process) is killed with SIGKILL while the
/// arm moves at speed: the controller's watchdog brakes within the limits and holds; a new
/// sidecar process then drives the arm again with no cleanup by hand.
#[test]
fn a_killed_sidecar_stops_the_arm_smoothly_and_a_restarted_one_reconnects() {
    let controller = start_controller(|_| {});
    let config: ControllerConfig = load_toml(&controller.config).unwrap();
    // A recorder, not a sidecar: it sends no heartbeat.
    let recorder = StateRecorder::start(&controller.instance);
    let wait = Duration::from_secs(20);
    let (_, start) = recorder
        .wait_for(0, wait, |_| true)
        .unwrap_or_else(|| panic!("no robot state\n{}", controller.log_text()));
    let sidecar = || {
        let mut c = Command::new(binary("perception_sidecar"));
        c.arg("link").arg("--config").arg(&controller.config);
        c
    };
    let mut child = sidecar()
        .args(["goto", "--relative", "0", "0.3", "0"])
        .spawn()
        .unwrap();
    // Wait until the arm moves fast (≥ 0.1 m/s), then kill the sidecar.
    let mut previous = commanded(&start);
    let (at, _) = recorder
        .wait_for(0, wait, |s| {
            let now = commanded(s);
            let step = translation_distance(&now, &previous);
            previous = now;
            step > 0.1e-3 && step < 1e-3
        })
        .unwrap_or_else(|| panic!("the arm never moved fast\n{}", controller.log_text()));
    child.kill().unwrap();
    let killed_ns = now_ns();
    child.wait().unwrap();
    let (_, stopped) = recorder
        .wait_for(at, Duration::from_secs(2), |s| {
            s.error_bits & error_bits::WATCHDOG != 0
        })
        .expect("the watchdog did not trip");
    let reaction_ms = (stopped.time_ns.saturating_sub(killed_ns)) as f64 * 1e-6;
    assert_eq!(
        ControllerMode::from_code(stopped.mode),
        Some(ControllerMode::Stopped)
    );
    std::thread::sleep(Duration::from_millis(1500));
    let states = recorder.finish();

    let checked = assert_commands_within(&states[at..], config.limits);
    assert!(checked > 1000, "only {checked} commands checked");
    // At rest and holding: the last 500 ms of commands do not move.
    assert_holding(&states, 0.5);
    let end = states.last().unwrap();
    assert_eq!(end.error_bits & error_bits::REFLEX, 0, "the arm reflexed");
    let travelled = translation_distance(&commanded(end), &commanded(&start));
    assert!(
        travelled < 0.29,
        "it did not stop: travelled {travelled:.3} m"
    );
    println!(
        "watchdog reaction {reaction_ms:.0} ms after the kill; stopped after {:.3} m",
        travelled
    );

    // A new sidecar process connects over the dead one's leftovers and drives the arm.
    let restarted = sidecar()
        .args(["goto", "--relative", "0", "-0.05", "0"])
        .output()
        .unwrap();
    assert!(
        restarted.status.success(),
        "the restarted sidecar failed: {}\n{}",
        String::from_utf8_lossy(&restarted.stderr),
        controller.log_text()
    );
    let (mut observer, _) = connect(&controller);
    let back = observer.latest_state().unwrap();
    let want = Isometry3::translation(0.0, -0.05, 0.0) * commanded(end);
    assert_close("after the restart", &commanded(&back), &want);
}

/// After a reflex mid-move under the recover policy, the controller reports the fault, the
/// arm is recovered and holds where it stopped — it does not resume the move that stopped it
/// (on a robot, a joint-limit reflex would fire again at once) — and the next command runs.
#[test]
fn a_recovered_reflex_holds_where_the_arm_stopped_until_the_next_command() {
    let controller = start_controller(|t| {
        set(t, &["recovery"], "on_reflex", "recover".into());
        set(t, &["arm", "sim", "faults"], "reflex_at_s", 15.0.into());
        // 0.4 m at 2 cm/s: still moving when the reflex fires 15 s into the motion.
        set(t, &["limits", "translation"], "velocity", 0.02.into());
    });
    let (mut link, start) = connect(&controller);
    assert!(
        start.arm_time_s < 12.0,
        "precondition: the move must start before the reflex (connected after {} s)",
        start.arm_time_s
    );
    let far = Isometry3::translation(0.0, 0.4, 0.0) * commanded(&start);
    let goto = link.goto(SUBTASK, &far).unwrap();
    let fault = link.await_done(goto, Duration::from_secs(30)).unwrap_err();
    assert!(fault.to_string().contains("reflex"), "{fault}");
    let recorder = StateRecorder::start(&controller.instance);
    std::thread::sleep(Duration::from_millis(1500));
    let states = recorder.finish();
    assert_holding(&states, 1.0);
    let stopped = commanded(states.last().unwrap());
    assert!(
        translation_distance(&stopped, &far) > 0.05,
        "the arm went on toward the old target: {:.3} m from it",
        translation_distance(&stopped, &far)
    );
    let near = Isometry3::translation(0.0, 0.0, 0.02) * stopped;
    let next = link.goto(SUBTASK, &near).unwrap();
    link.await_done(next, Duration::from_secs(20))
        .unwrap_or_else(|e| panic!("{e}\n{}", controller.log_text()));
    assert_close("the next goto", &measured(&settled(&mut link)), &near);
}

/// A sidecar whose logic hangs (no call on the link for 2 s) loses its heartbeat although
/// its heartbeat thread lives: the arm brakes and holds as if the sidecar had died.
#[test]
fn a_hung_sidecar_stops_the_arm_like_a_dead_one() {
    let controller = start_controller(|_| {});
    let recorder = StateRecorder::start(&controller.instance);
    let (mut link, start) = connect(&controller);
    // Slow enough that the motion outlasts the hang detection.
    let far = Isometry3::translation(0.0, 0.55, 0.0) * commanded(&start);
    let before = std::time::Instant::now();
    link.goto(SUBTASK, &far).unwrap();
    let (_, tripped) = recorder
        .wait_for(0, Duration::from_secs(6), |s| {
            s.error_bits & error_bits::WATCHDOG != 0
        })
        .unwrap_or_else(|| panic!("the watchdog never tripped\n{}", controller.log_text()));
    let hung_for = before.elapsed();
    assert!(
        hung_for >= Duration::from_millis(2000),
        "tripped after {hung_for:?}, before the hang limit"
    );
    assert_eq!(
        ControllerMode::from_code(tripped.mode),
        Some(ControllerMode::Stopped)
    );
    let moved = translation_distance(&commanded(&tripped), &commanded(&start));
    assert!(
        moved < 0.5,
        "the arm reached the goal ({moved:.3} m) before the test could tell"
    );
    drop(link);
}

/// `bench-link --json` keeps its contract: the three figures with p50 ≤ p99 ≤ p99.9 ≤ max,
/// every probe answered, every correction timed.
#[test]
fn bench_link_prints_the_contracted_json() {
    let config = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/mock.toml");
    let out = Command::new(binary("perception_sidecar"))
        .arg("bench-link")
        .arg("--config")
        .arg(&config)
        .args(["--messages", "3000", "--corrections", "20", "--json"])
        .arg("--controller")
        .arg(binary("rt_controller"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    for figure in ["one_way_us", "round_trip_us", "correction_to_command_ms"] {
        let f = &report[figure];
        let q: Vec<f64> = ["p50", "p99", "p99_9", "max"]
            .iter()
            .map(|k| {
                f[k].as_f64()
                    .unwrap_or_else(|| panic!("{figure}.{k} missing: {report}"))
            })
            .collect();
        assert!(
            q[0] > 0.0 && q.windows(2).all(|w| w[0] <= w[1]),
            "{figure}: {q:?}"
        );
    }
    assert_eq!(report["lost"], 0);
    assert_eq!(report["messages"], 3000);
    assert_eq!(report["corrections"], 20);
    // The control path waits for the next 1 kHz cycle: well under a second, above zero.
    assert!(report["correction_to_command_ms"]["p50"].as_f64().unwrap() < 100.0);
}
