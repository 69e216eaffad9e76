//! Motion generation: jerk-limited online trajectories in SE(3), the limits a move may use
//! where the arm's joints stand, and demo replay.

pub mod generator;
pub mod joint_rates;
pub mod replay;
pub mod rotation;

/// Limits the motion unit tests plan with (a typical configuration).
#[cfg(test)]
pub(crate) fn test_limits() -> osil_shared::limits::CartesianLimits {
    use osil_shared::limits::{CartesianLimits, KinematicBounds};
    CartesianLimits {
        translation: KinematicBounds {
            velocity: 0.25,
            acceleration: 2.0,
            jerk: 200.0,
        },
        rotation: KinematicBounds {
            velocity: 0.5,
            acceleration: 4.0,
            jerk: 400.0,
        },
    }
}
