//! What the recorded commands of a stop must show: every commanded pose, cycle to cycle,
//! within the Cartesian limits (finite differences on the arm's clock), and the arm holding
//! still at the end.

use osil_fake_robot::limit_check::FiniteDifferenceMonitor;
use osil_shared::ipc::RobotState;
use osil_shared::limits::CartesianLimits;
use osil_shared::se3::translation_distance;

use crate::controller::commanded;

/// Panics at the first commanded pose of `states` that breaks `limits`; returns how many
/// were checked. Over contiguous runs only (the recorder may miss samples); a run's first
/// three differences only prime the velocity, acceleration and jerk estimates.
pub fn assert_commands_within(states: &[RobotState], limits: CartesianLimits) -> usize {
    let mut monitor: Option<(FiniteDifferenceMonitor, u32)> = None;
    let mut last: Option<&RobotState> = None;
    let mut checked = 0;
    for s in states {
        let pose = commanded(s);
        match (last, monitor.as_mut()) {
            (Some(prev), Some((m, primed))) if s.seq == prev.seq + 1 => {
                let result = m.observe(&pose, s.arm_time_s - prev.arm_time_s);
                if *primed >= 3 {
                    result.unwrap_or_else(|v| panic!("seq {}: {v:?}", s.seq));
                    checked += 1;
                }
                *primed += 1;
            }
            _ => monitor = Some((FiniteDifferenceMonitor::new(&pose, limits, 1e-6), 0)),
        }
        last = Some(s);
    }
    checked
}

/// Panics unless the commanded pose stayed put over the last `seconds` of `states`.
pub fn assert_holding(states: &[RobotState], seconds: f64) {
    let end = states.last().expect("no states");
    let from = states
        .iter()
        .find(|s| s.arm_time_s >= end.arm_time_s - seconds)
        .expect("a state in the window");
    let moved = translation_distance(&commanded(end), &commanded(from));
    assert!(
        moved < 1e-9,
        "the arm is not holding: {moved} m over the last {seconds} s"
    );
}

/// The fastest commanded speed between consecutive cycles of `states` (m/s).
pub fn peak_speed(states: &[RobotState]) -> f64 {
    states
        .windows(2)
        .filter(|w| w[1].seq == w[0].seq + 1 && w[1].arm_time_s > w[0].arm_time_s)
        .map(|w| {
            translation_distance(&commanded(&w[1]), &commanded(&w[0]))
                / (w[1].arm_time_s - w[0].arm_time_s)
        })
        .fold(0.0, f64::max)
}
