//! Jerk-limited online trajectory generation in SE(3) with rsruckig.
//!
//! Parametrisation (like franky's): the TCP position in the base frame, and a rotation vector
//! `r` relative to a reference orientation, `R = R_ref · exp(r)`. The reference is rebased to the
//! commanded orientation whenever a new target arrives (and when `|r|` grows large), carrying the
//! angular velocity and acceleration across exactly, so targets can change at any cycle.
//!
//! Limits: Ruckig bounds each axis; the Franka bounds vector norms. Each axis therefore gets
//! `limit/√3`, which bounds the norm by `limit` in every direction. The rotation axes get a further
//! [`ROTATION_MARGIN`] because `ω = J_r(r)·ṙ` adds a small curvature term to the angular
//! acceleration and jerk when the rotation path bends.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};
use osil_shared::config::WorkspaceBox;
use osil_shared::limits::CartesianLimits;
use rsruckig::prelude::*;

use super::rotation::{body_rates, exp, log};
use osil_shared::limits::CYCLE_S;

/// Writes the per-axis bounds of `limits` into Ruckig's `input`.
fn set_axis_limits(input: &mut InputParameter<6>, limits: &CartesianLimits) {
    let axis = per_axis(limits);
    for i in 0..3 {
        input.max_velocity[i] = axis.translation.velocity;
        input.max_acceleration[i] = axis.translation.acceleration;
        input.max_jerk[i] = axis.translation.jerk;
        input.max_velocity[3 + i] = axis.rotation.velocity;
        input.max_acceleration[3 + i] = axis.rotation.acceleration;
        input.max_jerk[3 + i] = axis.rotation.jerk;
    }
}

/// Fraction of the rotational limits the generator plans with (room for the `J_r` terms).
pub const ROTATION_MARGIN: f64 = 0.9;
/// The rotation vector's norm beyond which the reference orientation is rebased.
const REBASE_ANGLE: f64 = 1.0;
/// Most cycles one `step` catches up after lost or late cycles (Franka stops after 20 lost).
pub const MAX_CATCH_UP_CYCLES: u32 = 20;
/// Below this every velocity and acceleration component counts as zero.
const REST_EPSILON: f64 = 1e-9;

/// The bounds the generator plans each axis with (see the module's documentation): what a
/// reference must keep to, along any one axis, for the generator to follow it.
pub fn per_axis(limits: &CartesianLimits) -> CartesianLimits {
    let axis = 1.0 / 3f64.sqrt();
    CartesianLimits {
        translation: limits.translation.scaled(axis),
        rotation: limits.rotation.scaled(ROTATION_MARGIN * axis),
    }
}

/// What the generator is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GeneratorMode {
    /// Moving to (or resting at) a fixed pose, ending at rest.
    ToPose,
    /// Following a moving reference (replay).
    Tracking,
    /// Decelerating to rest wherever that happens, then holding there.
    Braking,
}

/// A move to a pose under way, as the generator plans it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RemainingMove {
    /// What is left of it: the translation (m, base frame) and the rotation vector (rad, in
    /// the frame of `reference`).
    pub left: Vector6<f64>,
    /// The orientation the rotation vector is relative to.
    pub reference: UnitQuaternion<f64>,
    /// The pose it ends at.
    pub target: Isometry3<f64>,
}

/// Ruckig failed to plan (invalid input or a numerical failure).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("trajectory generation failed: {0}")]
pub struct GeneratorError(pub &'static str);

/// Online SE(3) trajectory generator: call a `set_*` method whenever the goal changes, and
/// `step` once per control cycle.
pub struct CartesianGenerator {
    ruckig: Ruckig<6, ThrowErrorHandler>,
    trackig: Trackig<6, IgnoreErrorHandler>,
    input: InputParameter<6>,
    output: OutputParameter<6>,
    track_target: TargetState<6>,
    reference: UnitQuaternion<f64>,
    mode: GeneratorMode,
    settled: bool,
}

impl CartesianGenerator {
    /// A generator at rest at `start`, planning within `limits` and inside `workspace`.
    pub fn new(start: &Isometry3<f64>, limits: &CartesianLimits, workspace: &WorkspaceBox) -> Self {
        let mut input = InputParameter::new(None);
        input.synchronization = Synchronization::Phase;
        set_axis_limits(&mut input, limits);
        let (w_min, w_max) = (workspace.min, workspace.max);
        input.min_position = Some(DataArrayOrVec::Stack([
            w_min[0], w_min[1], w_min[2], -1e6, -1e6, -1e6,
        ]));
        input.max_position = Some(DataArrayOrVec::Stack([
            w_max[0], w_max[1], w_max[2], 1e6, 1e6, 1e6,
        ]));
        let mut generator = Self {
            ruckig: Ruckig::new(None, CYCLE_S),
            trackig: Trackig::new(None, CYCLE_S),
            input,
            output: OutputParameter::new(None),
            track_target: TargetState::new(None),
            reference: start.rotation,
            mode: GeneratorMode::ToPose,
            settled: true,
        };
        generator.reset_at(start);
        generator
    }

    /// Plans from now on within `limits` (a session's speed scale); a motion under way
    /// slows to them within their acceleration and jerk. Writes six bounds in place: real-time
    /// safe.
    pub fn set_limits(&mut self, limits: &CartesianLimits) {
        set_axis_limits(&mut self.input, limits);
    }

    /// Puts the generator at rest at `pose` (e.g. the arm's commanded pose at start).
    pub fn reset_at(&mut self, pose: &Isometry3<f64>) {
        self.reference = pose.rotation;
        for i in 0..6 {
            let p = if i < 3 {
                pose.translation.vector[i]
            } else {
                0.0
            };
            self.input.current_position[i] = p;
            self.input.current_velocity[i] = 0.0;
            self.input.current_acceleration[i] = 0.0;
            self.input.target_position[i] = p;
            self.input.target_velocity[i] = 0.0;
            self.input.target_acceleration[i] = 0.0;
        }
        self.input.control_interface = ControlInterface::Position;
        self.input.synchronization = Synchronization::Phase;
        self.mode = GeneratorMode::ToPose;
        self.settled = true;
        self.trackig.reset();
    }

    /// Moves the rotation reference onto the current orientation, carrying its rates across.
    fn rebase(&mut self) {
        let r = self.vec3(&self.input.current_position, 3);
        let r_dot = self.vec3(&self.input.current_velocity, 3);
        let r_ddot = self.vec3(&self.input.current_acceleration, 3);
        let (omega, omega_dot) = body_rates(&r, &r_dot, &r_ddot);
        self.reference *= exp(&r);
        for i in 0..3 {
            self.input.current_position[3 + i] = 0.0;
            self.input.current_velocity[3 + i] = omega[i];
            self.input.current_acceleration[3 + i] = omega_dot[i];
        }
    }

    fn vec3(&self, v: &DataArrayOrVec<f64, 6>, offset: usize) -> Vector3<f64> {
        Vector3::new(v[offset], v[offset + 1], v[offset + 2])
    }

    /// Rotation vector of `q` relative to the current reference.
    fn relative_rotation(&self, q: &UnitQuaternion<f64>) -> Vector3<f64> {
        log(&(self.reference.inverse() * q))
    }

    /// Plans a jerk-limited motion from the current state to `target` (its position clamped
    /// into the workspace), ending at rest.
    pub fn set_target(&mut self, target: &Isometry3<f64>) {
        self.rebase();
        let r = self.relative_rotation(&target.rotation);
        for i in 0..3 {
            // A target beyond the workspace is planned to its nearest point inside: Ruckig
            // refuses targets outside its position limits.
            let (lo, hi) = self.position_bounds(i);
            self.input.target_position[i] = target.translation.vector[i].clamp(lo, hi);
            self.input.target_position[3 + i] = r[i];
        }
        for i in 0..6 {
            self.input.target_velocity[i] = 0.0;
            self.input.target_acceleration[i] = 0.0;
        }
        self.input.control_interface = ControlInterface::Position;
        self.input.synchronization = Synchronization::Phase;
        self.mode = GeneratorMode::ToPose;
        self.settled = false;
    }

    /// The workspace bounds of translation axis `i`.
    fn position_bounds(&self, i: usize) -> (f64, f64) {
        let lo = self
            .input
            .min_position
            .as_ref()
            .map_or(f64::NEG_INFINITY, |m| m[i]);
        let hi = self
            .input
            .max_position
            .as_ref()
            .map_or(f64::INFINITY, |m| m[i]);
        (lo, hi)
    }

    /// Follows a moving reference: where it is now and where it will be `ahead_s` later.
    pub fn track(&mut self, now: &Isometry3<f64>, ahead: &Isometry3<f64>, ahead_s: f64) {
        if self.mode != GeneratorMode::Tracking
            || self.vec3(&self.input.current_position, 3).norm() > REBASE_ANGLE
        {
            self.rebase();
            self.trackig.reset();
        }
        let r_now = self.relative_rotation(&now.rotation);
        let r_ahead = self.relative_rotation(&ahead.rotation);
        let p_now = now.translation.vector;
        let v = (ahead.translation.vector - p_now) / ahead_s;
        let w = (r_ahead - r_now) / ahead_s;
        for i in 0..3 {
            self.track_target.position[i] = p_now[i];
            self.track_target.position[3 + i] = r_now[i];
            self.track_target.velocity[i] = v[i];
            self.track_target.velocity[3 + i] = w[i];
            self.track_target.acceleration[i] = 0.0;
            self.track_target.acceleration[3 + i] = 0.0;
        }
        self.input.control_interface = ControlInterface::Position;
        // Each axis follows the reference on its own (rsruckig's advice for tracking).
        self.input.synchronization = Synchronization::None;
        self.mode = GeneratorMode::Tracking;
        self.settled = false;
    }

    /// Decelerates to rest within the limits wherever that happens, then holds there.
    pub fn brake(&mut self) {
        if self.mode == GeneratorMode::Braking {
            return;
        }
        self.rebase();
        for i in 0..6 {
            self.input.target_velocity[i] = 0.0;
            self.input.target_acceleration[i] = 0.0;
        }
        self.input.control_interface = ControlInterface::Velocity;
        // Each axis stops on its own: with phase or time synchronisation rsruckig 3.0.1 let an
        // axis that must overshoot zero velocity exceed its jerk limit up to 2.4× (found by
        // the soak; `tests/limits.rs` keeps it so).
        self.input.synchronization = Synchronization::None;
        self.mode = GeneratorMode::Braking;
        self.settled = false;
    }

    /// Advances `cycles` control periods (1 normally; more after lost cycles, capped at
    /// [`MAX_CATCH_UP_CYCLES`]) and returns the new commanded pose.
    pub fn step(&mut self, cycles: u32) -> Result<Isometry3<f64>, GeneratorError> {
        for _ in 0..cycles.clamp(1, MAX_CATCH_UP_CYCLES) {
            let result = match self.mode {
                GeneratorMode::Tracking => {
                    self.trackig
                        .update(&self.track_target, &self.input, &mut self.output)
                }
                GeneratorMode::ToPose | GeneratorMode::Braking => {
                    if self.settled {
                        break;
                    }
                    self.ruckig.update(&self.input, &mut self.output)
                }
            };
            match result {
                Ok(RuckigResult::Working) => self.output.pass_to_input(&mut self.input),
                Ok(RuckigResult::Finished) => {
                    self.output.pass_to_input(&mut self.input);
                    if self.mode == GeneratorMode::Braking {
                        self.settle_here();
                    } else if self.mode == GeneratorMode::ToPose {
                        self.settled = true;
                    }
                }
                Ok(_) => return Err(GeneratorError("ruckig rejected the input")),
                Err(_) => return Err(GeneratorError("ruckig calculation error")),
            }
        }
        Ok(self.pose())
    }

    /// After braking: hold the pose reached.
    fn settle_here(&mut self) {
        for i in 0..6 {
            self.input.target_position[i] = self.input.current_position[i];
            self.input.current_velocity[i] = 0.0;
            self.input.current_acceleration[i] = 0.0;
        }
        self.input.control_interface = ControlInterface::Position;
        self.input.synchronization = Synchronization::Phase;
        self.mode = GeneratorMode::ToPose;
        self.settled = true;
    }

    /// The pose the generator commands now.
    pub fn pose(&self) -> Isometry3<f64> {
        let p = self.vec3(&self.input.current_position, 0);
        let r = self.vec3(&self.input.current_position, 3);
        Isometry3::from_parts(Translation3::from(p), self.reference * exp(&r))
    }

    /// The move to a pose under way; `None` when it is not moving to a pose or is there.
    pub fn remaining_move(&self) -> Option<RemainingMove> {
        if self.mode != GeneratorMode::ToPose || self.settled {
            return None;
        }
        let left =
            Vector6::from_fn(|i, _| self.input.target_position[i] - self.input.current_position[i]);
        let target = Isometry3::from_parts(
            Translation3::from(self.vec3(&self.input.target_position, 0)),
            self.reference * exp(&self.vec3(&self.input.target_position, 3)),
        );
        Some(RemainingMove {
            left,
            reference: self.reference,
            target,
        })
    }

    /// What the generator is doing.
    pub fn mode(&self) -> GeneratorMode {
        self.mode
    }

    /// True when a `ToPose` motion has reached its target (or after braking, at rest).
    pub fn is_settled(&self) -> bool {
        self.settled && self.mode == GeneratorMode::ToPose
    }

    /// True when every velocity and acceleration component is (numerically) zero.
    pub fn is_at_rest(&self) -> bool {
        (0..6).all(|i| {
            self.input.current_velocity[i].abs() < REST_EPSILON
                && self.input.current_acceleration[i].abs() < REST_EPSILON
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::test_limits;

    fn workspace() -> WorkspaceBox {
        WorkspaceBox {
            min: [-1.0; 3],
            max: [1.0; 3],
        }
    }

    #[test]
    fn reaches_a_target_exactly_and_rests() {
        let start = Isometry3::new(Vector3::new(0.3, 0.0, 0.4), Vector3::new(3.0, 0.0, 0.0));
        let target = Isometry3::new(Vector3::new(0.4, 0.1, 0.3), Vector3::new(2.5, 0.4, 0.3));
        let mut g = CartesianGenerator::new(&start, &test_limits(), &workspace());
        g.set_target(&target);
        let mut cycles = 0;
        while !g.is_settled() {
            g.step(1).unwrap();
            cycles += 1;
            assert!(cycles < 10_000);
        }
        let end = g.pose();
        assert!((end.translation.vector - target.translation.vector).norm() < 1e-9);
        assert!(end.rotation.angle_to(&target.rotation) < 1e-9);
        assert!(g.is_at_rest());
    }

    #[test]
    fn braking_stops_without_reaching_the_target() {
        let start = Isometry3::new(Vector3::new(0.0, 0.0, 0.0), Vector3::zeros());
        let target = Isometry3::new(Vector3::new(0.5, 0.0, 0.0), Vector3::zeros());
        let mut g = CartesianGenerator::new(&start, &test_limits(), &workspace());
        g.set_target(&target);
        for _ in 0..300 {
            g.step(1).unwrap();
        }
        g.brake();
        for _ in 0..1000 {
            g.step(1).unwrap();
        }
        assert!(g.is_settled() && g.is_at_rest());
        let x = g.pose().translation.x;
        assert!(x > 0.01 && x < 0.49, "stopped at {x}");
    }
}
