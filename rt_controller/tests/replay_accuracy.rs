//! A recorded relative trajectory replayed on the mock ends within 0.1 mm / 0.01° of the
//! demonstration's relative end pose, from wherever the arm starts.

mod common;

use nalgebra::{Isometry3, Vector3};
use osil_fake_robot::scripted_demo::pick_and_place;
use osil_shared::se3::{isometry_to_rows, rotation_distance, translation_distance};
use rt_controller::control::Job;
use rt_controller::motion::replay::ReplayPlan;
use rt_controller::session::{run_job, RunOptions};

/// Within 0.1 mm and 0.01° of `expected`.
fn assert_close(what: &str, got: &Isometry3<f64>, expected: &Isometry3<f64>) {
    let dt = translation_distance(got, expected);
    let dr = rotation_distance(got, expected).to_degrees();
    assert!(
        dt <= 1e-4 && dr <= 0.01,
        "{what} end off by {:.4} mm / {:.5}°",
        dt * 1e3,
        dr
    );
}

fn replay_from(start_offset: Isometry3<f64>) {
    let mut config = common::fast_mock();
    let demo_start = common::start_pose(&config);
    let samples = pick_and_place(&demo_start, 11);
    let demo_relative = samples[0].pose.inverse() * samples[samples.len() - 1].pose;
    // The arm starts somewhere else than the demonstration did.
    config.arm.sim.initial_pose = isometry_to_rows(&(start_offset * demo_start));
    let plan = ReplayPlan::from_samples(&samples, &config.limits).unwrap();
    let events = plan.gripper_events().len();
    let outcome = run_job(&config, |_| Job::Replay { plan }, &RunOptions::default()).unwrap();
    assert!(outcome.error.is_none(), "{:?}", outcome.error);
    assert_eq!(outcome.stats.gripper_requests as usize, events);
    let executed = outcome.start.commanded.inverse() * outcome.end.commanded;
    let measured = outcome.start.pose.inverse() * outcome.end.pose;
    assert_close("commanded", &executed, &demo_relative);
    assert_close("measured", &measured, &demo_relative);
    assert!(
        (outcome.end.gripper_width_m - 0.08).abs() < 1e-6,
        "gripper reopened"
    );
}

#[test]
fn replay_from_the_demo_start_ends_on_the_demo_end() {
    replay_from(Isometry3::identity());
}

#[test]
fn replay_from_a_moved_and_turned_start_ends_on_the_relative_end() {
    // Shifted 5 cm and turned 25° about the vertical: the replay is relative to the start.
    let shift = Isometry3::translation(0.05, -0.04, 0.02);
    let turn_about_start = |start: Isometry3<f64>| {
        start * Isometry3::rotation(Vector3::z() * 25f64.to_radians()) * start.inverse()
    };
    let start = common::start_pose(&common::fast_mock());
    replay_from(shift * turn_about_start(start));
}

/// A person's quick tap, as the teacher records one at 30 Hz: `depth_m` down and back up in
/// minimum-jerk strokes of `stroke_s` each.
fn tap(start: &Isometry3<f64>, depth_m: f64, stroke_s: f64) -> Vec<osil_shared::demo::DemoSample> {
    const DT: f64 = 1.0 / 30.0;
    let steps = (stroke_s / DT).round() as usize;
    let depth = |tau: f64| depth_m * tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
    let down = (0..=steps).map(|i| depth(i as f64 / steps as f64));
    let up = (1..=steps).map(|i| depth_m - depth(i as f64 / steps as f64));
    down.chain(up)
        .enumerate()
        .map(|(k, dz)| osil_shared::demo::DemoSample {
            index: k as u64,
            t_s: k as f64 * DT,
            pose: Isometry3::translation(0.0, 0.0, -dz) * start,
            gripper_width_m: 0.0,
        })
        .collect()
}

/// The lowest the arm goes replaying `samples` from `start` (base frame z, m).
fn lowest_point_replayed(
    config: &osil_shared::config::ControllerConfig,
    start: &Isometry3<f64>,
    samples: &[osil_shared::demo::DemoSample],
) -> f64 {
    use rt_controller::motion::generator::CartesianGenerator;
    use rt_controller::motion::replay::ReplayCursor;

    let plan = ReplayPlan::from_samples(samples, &config.limits).unwrap();
    let mut generator = CartesianGenerator::new(start, &config.limits, &config.workspace);
    let mut cursor = ReplayCursor::new(*start);
    let mut lowest = f64::INFINITY;
    for _ in 0..20_000 {
        let sample = cursor.advance(&plan, 1e-3);
        if sample.finished {
            break;
        }
        generator.track(&sample.now, &sample.ahead, 1e-3);
        lowest = lowest.min(generator.step(1).unwrap().translation.z);
    }
    lowest
}

#[test]
fn a_tap_faster_than_the_arm_may_move_is_slowed_until_the_arm_turns_at_its_bottom() {
    let config = common::fast_mock();
    let start = common::start_pose(&config);
    // 12 cm in 0.4 s peaks at 0.56 m/s, beyond the mock's 0.25 m/s (and what the generator
    // allows along one axis, 0.25/√3): a reference that fast left the arm 6.4 mm short.
    // 2 cm in 0.15 s stays within the velocity bound but peaks at 5.1 m/s²: followed at its
    // own pace, the arm overshot the bottom by 2.4 mm.
    for (depth_m, stroke_s) in [(0.12, 0.4), (0.02, 0.15)] {
        let bottom = start.translation.z - depth_m;
        let short =
            lowest_point_replayed(&config, &start, &tap(&start, depth_m, stroke_s)) - bottom;
        assert!(
            short.abs() < 1e-3,
            "a {:.0} mm tap in {stroke_s} s strokes: the arm turned {:.1} mm from its bottom \
             (negative: beyond it)",
            depth_m * 1e3,
            short * 1e3
        );
    }
}
