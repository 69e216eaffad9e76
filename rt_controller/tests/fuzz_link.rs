//! Fuzzing what a sidecar (or any process on the instance) can put on the link, with
//! proptest: arbitrary command payloads through the link thread's decoder, arbitrary
//! corrections through the cycle's tracker. Never a panic; every refusal has its reason;
//! whatever passes is finite, rigid, inside the workspace and within the step limits.

mod common;

use nalgebra::Isometry3;
use osil_shared::ipc::{Command, Correction, Reason, Waypoint, REPLAY_CHUNK_LEN};
use osil_shared::se3::{isometry_from_franka, isometry_to_franka, translation_distance};
use proptest::prelude::*;
use rt_controller::control::tracking::CorrectionTracker;
use rt_controller::control::Action;
use rt_controller::ipc::decode::CommandDecoder;

/// Any f64: mostly plausible, often extreme or not a number.
fn number() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -1.0..1.0f64,
        1 => any::<u64>().prop_map(f64::from_bits),
        1 => prop::sample::select(vec![f64::NAN, f64::INFINITY, -f64::INFINITY, 1e308, 0.0]),
    ]
}

/// A pose matrix: a real pose near the start, or one with a few entries spoiled.
fn matrix(start: Isometry3<f64>) -> impl Strategy<Value = [f64; 16]> {
    (
        prop::array::uniform3(-0.3..0.3f64),
        prop::collection::vec((0..16usize, number()), 0..3),
    )
        .prop_map(move |(d, spoil)| {
            let mut m = isometry_to_franka(&(Isometry3::translation(d[0], d[1], d[2]) * start));
            for (i, v) in spoil {
                m[i] = v;
            }
            m
        })
}

fn command(start: Isometry3<f64>) -> impl Strategy<Value = Command> {
    (
        (any::<u64>(), 0..8u32, 0..8u32),
        matrix(start),
        (number(), any::<u32>()),
        (0..4u32, 0..4u32, 0..(REPLAY_CHUNK_LEN as u32 + 8)),
        prop::collection::vec((number(), matrix(start), number()), 0..6),
    )
        .prop_map(
            |((seq, subtask, kind), pose, (width, grasp), (index, count, n), wps)| {
                let mut c = Command::new(seq, subtask, osil_shared::ipc::CommandKind::Hold);
                c.kind = kind;
                c.pose = pose;
                c.gripper_width_m = width;
                c.gripper_grasp = grasp;
                c.chunk_index = index;
                c.chunk_count = count;
                c.waypoint_count = n;
                for (slot, (t_s, o_t_ee, w)) in c.waypoints.iter_mut().zip(wps) {
                    *slot = Waypoint {
                        t_s,
                        o_t_ee,
                        gripper_width_m: w,
                    };
                }
                c
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn any_command_sequence_is_decoded_safely_or_refused_with_a_reason(
        commands in prop::collection::vec(command(common::start_pose(&common::config("mock.toml"))), 1..6)
    ) {
        let config = common::config("mock.toml");
        let start = common::start_pose(&config);
        let mut decoder = CommandDecoder::new(&config);
        for c in &commands {
            match decoder.decode(c, &start) {
                Ok(Some(checked)) => {
                    if let Action::GoTo(pose) = checked.action {
                        let p = pose.translation.vector;
                        prop_assert!(config.workspace.contains(&[p.x, p.y, p.z]));
                        prop_assert!(isometry_from_franka(&isometry_to_franka(&pose)).is_ok());
                    }
                    if let Action::Gripper { width_m, .. } = checked.action {
                        prop_assert!((0.0..=config.arm.sim.gripper_max_width_m).contains(&width_m));
                    }
                }
                Ok(None) => {}
                Err(refusal) => {
                    prop_assert!(refusal.reason != Reason::None);
                    prop_assert!(!refusal.detail.is_empty());
                }
            }
        }
    }

    #[test]
    fn any_correction_is_applied_within_the_limits_or_refused(
        delta in matrix(Isometry3::identity()),
        age_ms in prop_oneof![0..600u64, any::<u64>()],
        future in any::<bool>(),
    ) {
        let config = common::config("mock.toml");
        let start = common::start_pose(&config);
        let mut tracker = CorrectionTracker::new(&config.tracking, &config.workspace);
        let now = 10_000_000_000u64;
        for k in 0..=1000u64 {
            tracker.record(now - 1_000_000_000 + k * 1_000_000, &start);
        }
        let age_ns = age_ms.saturating_mul(1_000_000);
        let capture = if future { now.saturating_add(age_ns) } else { now.saturating_sub(age_ns) };
        let correction = Correction {
            seq: 1,
            capture_time_ns: capture,
            sent_ns: now,
            subtask: 1,
            converged: 0,
            delta_ee: delta,
        };
        if let Ok(target) = tracker.target(&correction, now) {
            let p = target.translation.vector;
            prop_assert!(p.iter().all(|x| x.is_finite()));
            prop_assert!(config.workspace.contains(&[p.x, p.y, p.z]));
            prop_assert!(translation_distance(&target, &start) <= config.tracking.max_step_m + 1e-9);
        }
    }
}
