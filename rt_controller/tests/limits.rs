//! The controller never commands beyond its configured limits, whatever the targets and
//! whenever they change; a bad command stream makes the mock raise the reflex the Franka
//! would raise.

mod common;

use std::sync::Arc;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use rt_controller::arm::gripper::GripperLink;
use rt_controller::arm::mock::MockArm;
use rt_controller::arm::{Arm, ArmError, ArmState, CycleHandler, CycleOutput, Reflex};
use rt_controller::control::{Controller, Job};
use rt_controller::motion::replay::{ReplayPlan, ReplayStep};
use rt_controller::profile::sample_ring;

fn offset_pose(start: &Isometry3<f64>, dp: [f64; 3], rot: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(start.translation.vector + Vector3::from(dp)),
        UnitQuaternion::from_scaled_axis(Vector3::from(rot)) * start.rotation,
    )
}

/// Runs `controller` on a fast mock, injecting `targets[i].1` before cycle `targets[i].0`.
fn run_checked(
    controller: Controller,
    targets: Vec<(u64, Isometry3<f64>)>,
) -> (
    Result<(), ArmError>,
    common::Checked<Controller, impl FnMut(u64)>,
) {
    let config = common::fast_mock();
    let inbox = controller.handles().targets;
    let mut pending = targets.into_iter().peekable();
    let before = move |cycle: u64| {
        while let Some((_, t)) = pending.next_if(|(at, _)| *at <= cycle) {
            let _ = inbox.push(t);
        }
    };
    let mut handler = common::Checked::new(controller, config.limits, before);
    let mut arm = MockArm::new(&config.arm.sim);
    let (mut recorder, _source) = sample_ring(1024);
    let result = arm.control(&mut handler, &mut recorder);
    (result, handler)
}

fn waypoint() -> impl Strategy<Value = ([f64; 3], [f64; 3], u64)> {
    (
        [-0.12..0.12f64, -0.12..0.12f64, -0.12..0.12f64],
        [-0.6..0.6f64, -0.6..0.6f64, -0.6..0.6f64],
        0u64..900,
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn random_targets_changed_mid_motion_stay_within_limits(first in waypoint(), rest in proptest::collection::vec(waypoint(), 1..6)) {
        let config = common::fast_mock();
        let start = common::start_pose(&config);
        let job = Job::GoTo { pose: offset_pose(&start, first.0, first.1) };
        let mut at = 0;
        let targets: Vec<_> = rest.iter().map(|(dp, rot, gap)| { at += gap; (at, offset_pose(&start, *dp, *rot)) }).collect();
        let controller = Controller::new(job, &config.limits, &config.workspace, GripperLink::new(0.08), common::never());
        let (result, handler) = run_checked(controller, targets);
        prop_assert!(result.is_ok(), "mock raised {:?}", result);
        prop_assert!(handler.violation.is_none(), "limit exceeded: {:?}", handler.violation);
        prop_assert_eq!(handler.inner.stats().targets_rejected, 0);
    }

    #[test]
    fn random_replays_stay_within_limits(steps in proptest::collection::vec(([-0.02..0.02f64, -0.02..0.02f64, -0.02..0.02f64], [-0.1..0.1f64, -0.1..0.1f64, -0.1..0.1f64], 0.0..0.1f64), 2..40)) {
        let config = common::fast_mock();
        let steps: Vec<_> = steps.iter().map(|(dp, rot, dt)| ReplayStep {
            dt_s: *dt,
            delta: Isometry3::new(Vector3::from(*dp), Vector3::from(*rot)),
            gripper_width_m: 0.08,
        }).collect();
        let plan = ReplayPlan::new(&steps, 0.08, &config.limits).unwrap();
        let controller = Controller::new(Job::Replay { plan }, &config.limits, &config.workspace, GripperLink::new(0.08), common::never());
        let (result, handler) = run_checked(controller, Vec::new());
        prop_assert!(result.is_ok(), "mock raised {:?}", result);
        prop_assert!(handler.violation.is_none(), "limit exceeded: {:?}", handler.violation);
    }
}

/// Commands the start pose, then jumps by `step` (m along x) once.
struct Stepper {
    start: Isometry3<f64>,
    step: f64,
    cycle: u32,
}

impl CycleHandler for Stepper {
    fn on_start(&mut self, state: &ArmState) {
        self.start = state.commanded;
    }
    fn on_cycle(&mut self, _state: &ArmState, _elapsed: u32) -> CycleOutput {
        self.cycle += 1;
        let x = if self.cycle > 5 { self.step } else { 0.0 };
        CycleOutput::Continue(Isometry3::translation(x, 0.0, 0.0) * self.start)
    }
}

fn reflex_for_step(step: f64) -> Vec<Reflex> {
    let config = common::fast_mock();
    let mut arm = MockArm::new(&config.arm.sim);
    let (mut recorder, _source) = sample_ring(1024);
    let mut handler = Stepper {
        start: Isometry3::identity(),
        step,
        cycle: 0,
    };
    match arm.control(&mut handler, &mut recorder) {
        Err(ArmError::Reflex { reflexes, .. }) => reflexes,
        other => panic!("expected a reflex, got {other:?}"),
    }
}

#[test]
fn a_pose_step_raises_the_matching_reflex() {
    // 1 cm in 1 ms: 10 m/s, beyond the velocity limit.
    assert_eq!(
        reflex_for_step(0.01),
        vec![Reflex::CartesianMotionGeneratorVelocityLimitsViolation]
    );
    // 0.1 mm: 0.1 m/s is fine, but 100 m/s² is a velocity discontinuity.
    assert_eq!(
        reflex_for_step(1e-4),
        vec![Reflex::CartesianMotionGeneratorVelocityDiscontinuity]
    );
    // 10 µm: 10 m/s² is fine, 10⁴ m/s³ is an acceleration discontinuity.
    assert_eq!(
        reflex_for_step(1e-5),
        vec![Reflex::CartesianMotionGeneratorAccelerationDiscontinuity]
    );
}

#[test]
fn a_target_outside_the_workspace_is_rejected_and_never_approached() {
    let config = common::fast_mock();
    let start = common::start_pose(&config);
    let controller = Controller::new(
        Job::Hold { seconds: 0.5 },
        &config.limits,
        &config.workspace,
        GripperLink::new(0.08),
        Arc::default(),
    );
    let outside = offset_pose(&start, [0.0, 0.0, -0.6], [0.0; 3]);
    let (result, handler) = run_checked(controller, vec![(10, outside)]);
    assert!(result.is_ok());
    assert_eq!(handler.inner.stats().targets_rejected, 1);
    assert_eq!(handler.inner.stats().targets_accepted, 0);
}

#[test]
fn a_replay_ending_beyond_the_workspace_stops_on_its_boundary_within_limits() {
    // Found by the property test above: 15.7 cm of replay along −x from x = 0.307 ends 0.4 mm
    // beyond the workspace's x ≥ 0.15; Ruckig refused that final target and the controller
    // used to stop dead (167 m/s²). The target is now clamped into the workspace.
    let config = common::fast_mock();
    let steps: Vec<_> = (0..10)
        .map(|_| ReplayStep {
            dt_s: 0.0,
            delta: Isometry3::translation(-0.01574, 0.0, 0.0),
            gripper_width_m: 0.08,
        })
        .collect();
    let plan = ReplayPlan::new(&steps, 0.08, &config.limits).unwrap();
    let controller = Controller::new(
        Job::Replay { plan },
        &config.limits,
        &config.workspace,
        GripperLink::new(0.08),
        common::never(),
    );
    let (result, handler) = run_checked(controller, Vec::new());
    assert!(result.is_ok(), "mock raised {result:?}");
    assert!(
        handler.violation.is_none(),
        "limit exceeded: {:?}",
        handler.violation
    );
    assert_eq!(handler.inner.stats().generator_failures, 0);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Braking from any motion state — a tracked replay, then a retarget, then the brake, at
    /// any moment — stays within the limits by finite differences. (Found by the soak: a
    /// phase- or time-synchronised brake made rsruckig exceed an axis's jerk up to 2.4× when
    /// that axis had to overshoot; the brake now stops each axis on its own.)
    #[test]
    fn braking_from_any_motion_state_stays_within_the_limits(
        tracked_ms in 20..700usize,
        coast_ms in 1..300usize,
        moved_ms in 1..250usize,
        scale in -2.0..2.0f64,
    ) {
        use osil_fake_robot::limit_check::FiniteDifferenceMonitor;
        use rt_controller::motion::generator::CartesianGenerator;
        let c = common::config("mock.toml");
        let start = common::start_pose(&c);
        let mut generator = CartesianGenerator::new(&start, &c.limits, &c.workspace);
        generator.reset_at(&start);
        let mut monitor = FiniteDifferenceMonitor::new(&start, c.limits, 1e-6);
        let path = |t: f64| {
            Translation3::new(0.03 * scale * (2.0 * t).sin(), 0.02 * t.min(1.0), -0.01 * scale * t)
                * start
                * UnitQuaternion::from_euler_angles(0.02 * scale * t, 0.1 * t, 0.05 * scale * t)
        };
        for i in 0..tracked_ms + coast_ms + moved_ms + 600 {
            let t = i as f64 * 1e-3;
            if i < tracked_ms {
                generator.track(&path(t), &path(t + 1e-3), 1e-3);
            } else if i == tracked_ms + coast_ms {
                let turn = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.1 * scale);
                let target = Translation3::new(0.01 * scale, -0.02, 0.015) * generator.pose() * turn;
                generator.set_target(&target);
            } else if i == tracked_ms + coast_ms + moved_ms {
                generator.brake();
            }
            let pose = generator.step(1).unwrap();
            let checked = monitor.observe(&pose, 1e-3);
            prop_assert!(checked.is_ok(), "cycle {}: {:?}", i, checked);
        }
    }
}
