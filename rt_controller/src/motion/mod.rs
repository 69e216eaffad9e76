//! Motion generation: jerk-limited online trajectories in SE(3), demo replay, and the
//! finite-difference limit check the arm applies to every command.

pub mod generator;
pub mod limit_check;
pub mod replay;
pub mod rotation;

/// The control period of the Franka (s).
pub const CYCLE_S: f64 = 0.001;
