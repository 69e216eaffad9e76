//! Motion generation: jerk-limited online trajectories in SE(3), demo replay, and the
//! finite-difference limit check the arm applies to every command.

pub mod generator;
pub mod limit_check;
pub mod replay;
pub mod rotation;

/// The control period of the Franka (s).
pub const CYCLE_S: f64 = 0.001;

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
