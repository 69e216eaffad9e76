//! A Cartesian move the controller plans within its Cartesian limits still turns the joints
//! the robot's inverse kinematics makes of it; where the arm is stretched those break the
//! joints' own limits, and the robot stops with a `cartesian_motion_generator_joint_*`
//! reflex. Seeing the commanded joints, the controller slows such a move instead.

mod common;

use nalgebra::{Isometry3, Translation3, Vector3};
use osil_fake_robot::panda::SimPanda;
use osil_shared::kinematics::{flange_to_hand_tcp, forward, Joints};
use osil_shared::se3::isometry_to_rows;
use rt_controller::arm::gripper::GripperLink;
use rt_controller::arm::{ArmState, CycleHandler, CycleOutput, Reflex};
use rt_controller::control::{Controller, Job};

/// A trial's joints reaching far out over a bucket (where a joint-4 reflex was raised).
const STRETCHED: Joints = [-0.365, 0.635, 0.0, -0.854, 0.0, 1.489, 0.359];

/// Moves a Panda with joints from `STRETCHED` by `by` (m, base frame) under the controller,
/// which sees the commanded joints when `sees_joints`; the reflex the Panda raised, if any,
/// and the controller's smallest acceleration scale on the way.
fn move_stretched(by: Vector3<f64>, sees_joints: bool) -> (Option<Reflex>, f64) {
    let mut config = common::fast_mock();
    let start = forward(&STRETCHED, &flange_to_hand_tcp());
    config.arm.sim.initial_pose = isometry_to_rows(&start);
    let mut panda = SimPanda::with_joints(&config.arm.sim);
    panda.begin_motion().expect("a fresh arm has no reflex");
    let target = Translation3::from(by) * panda.commanded();
    let mut controller = Controller::new(
        Job::GoTo { pose: target },
        &config.limits,
        &config.workspace,
        GripperLink::new(0.08),
        common::never(),
    );
    let state = |panda: &SimPanda| ArmState {
        pose: panda.measured(),
        commanded: panda.commanded(),
        gripper_width_m: 0.08,
        time_s: panda.time_s(),
        joints: sees_joints.then(|| panda.joints().q_d),
    };
    controller.on_start(&state(&panda));
    let mut slowest = 1.0f64;
    for _ in 0..20_000 {
        let output = controller.on_cycle(&state(&panda), 1);
        slowest = slowest.min(controller.joint_rate_scales()[1]);
        let (CycleOutput::Continue(pose) | CycleOutput::Finish(pose)) = output;
        if let Err(reflex) = panda.tick(Some(&pose)) {
            return (Some(reflex), slowest);
        }
        if matches!(output, CycleOutput::Finish(_)) {
            let end: Isometry3<f64> = panda.commanded();
            let off = (end.translation.vector - target.translation.vector).norm();
            assert!(off < 1e-6, "ended {:.3} mm off the target", off * 1e3);
            return (None, slowest);
        }
    }
    panic!("the move did not end in 20 s");
}

#[test]
fn a_stretched_arm_reaching_further_is_slowed_instead_of_stopped_by_a_reflex() {
    let by = Vector3::new(0.03, 0.0, -0.03);
    let (blind, _) = move_stretched(by, false);
    assert!(
        matches!(
            blind,
            Some(
                Reflex::CartesianMotionGeneratorJointVelocityDiscontinuity
                    | Reflex::CartesianMotionGeneratorJointAccelerationDiscontinuity
                    | Reflex::CartesianMotionGeneratorJointVelocityLimitsViolation
            )
        ),
        "without the joints the move breaks a joint limit: {blind:?}"
    );
    let (seeing, slowest) = move_stretched(by, true);
    assert_eq!(
        seeing, None,
        "seeing the joints the move ends without a reflex"
    );
    assert!(
        slowest < 1.0,
        "the move was slowed ({slowest:.2} of its acceleration)"
    );
}
