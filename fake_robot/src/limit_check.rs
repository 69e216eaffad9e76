//! The checks the Franka applies to every command: for a Cartesian one, velocity,
//! acceleration and jerk by finite differences of consecutive commanded poses, against
//! vector-norm limits ([`FiniteDifferenceMonitor`]); for joints, position, velocity,
//! acceleration and jerk of each joint against its own limits ([`JointMonitor`]).
//!
//! The differences are divided differences over the samples' own times (`k!·f[t₀…t_k]`), so
//! on uneven sampling (a late cycle on a loaded machine: 1, 2, 1 ms) each estimate is still a
//! weighted mean of the true derivative over its samples' span and never exceeds its peak;
//! dividing by the latest spacing instead would read a jerk-limited motion as up to twice its
//! jerk there.
//!
//! The simulated Panda raises reflexes from it; the controller's tests use it to prove the
//! controller never exceeds its configured limits.

use nalgebra::{Isometry3, SVector, Vector3};
use osil_shared::kinematics::{Joints, DDDQ_MAX, DDQ_MAX, DQ_MAX, Q_MAX, Q_MIN};
use osil_shared::limits::{CartesianLimits, KinematicBounds};
use osil_shared::reflex::Reflex;

/// Which derivative broke its limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Derivative {
    /// First derivative.
    Velocity,
    /// Second derivative.
    Acceleration,
    /// Third derivative.
    Jerk,
}

/// Which part of the motion broke its limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotionPart {
    /// The TCP's position.
    Translation,
    /// The orientation.
    Rotation,
}

/// A command that broke a limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LimitViolation {
    /// Translation or rotation.
    pub part: MotionPart,
    /// Velocity, acceleration or jerk.
    pub derivative: Derivative,
    /// The finite-difference value (norm).
    pub value: f64,
    /// The limit it exceeded.
    pub limit: f64,
}

impl LimitViolation {
    /// The reflex the robot raises for it.
    pub fn reflex(&self) -> Reflex {
        match self.derivative {
            Derivative::Velocity => Reflex::CartesianMotionGeneratorVelocityLimitsViolation,
            Derivative::Acceleration => Reflex::CartesianMotionGeneratorVelocityDiscontinuity,
            Derivative::Jerk => Reflex::CartesianMotionGeneratorAccelerationDiscontinuity,
        }
    }
}

/// The newest velocity and acceleration of an `N`-dimensional command stream.
#[derive(Debug, Clone, Copy)]
struct Derivatives<const N: usize> {
    velocity: SVector<f64, N>,
    acceleration: SVector<f64, N>,
}

impl<const N: usize> Default for Derivatives<N> {
    fn default() -> Self {
        Self {
            velocity: SVector::zeros(),
            acceleration: SVector::zeros(),
        }
    }
}

/// The time spans a new sample's acceleration and jerk differences divide by (s).
struct Spacing {
    acceleration: f64,
    jerk: f64,
}

/// The spacings of the samples seen, for the divided differences of the next one.
#[derive(Debug, Clone, Copy)]
struct Timeline {
    /// The two spacings before the newest one (s), newest first.
    last_dts: [f64; 2],
}

impl Timeline {
    fn at_rest() -> Self {
        Self {
            last_dts: [0.001; 2],
        }
    }

    /// 2·f[t₀,t₁,t₂] = Δv / ((t₂ − t₀)/2); 6·f[t₀…t₃] = Δa / ((t₃ − t₀)/3).
    fn next(&mut self, dt: f64) -> Spacing {
        let spacing = Spacing {
            acceleration: (dt + self.last_dts[0]) / 2.0,
            jerk: (dt + self.last_dts[0] + self.last_dts[1]) / 3.0,
        };
        self.last_dts = [dt, self.last_dts[0]];
        spacing
    }
}

impl<const N: usize> Derivatives<N> {
    /// Takes the newest `velocity`; the acceleration and jerk it implies.
    fn advance(
        &mut self,
        velocity: SVector<f64, N>,
        spacing: &Spacing,
    ) -> (SVector<f64, N>, SVector<f64, N>) {
        let acceleration = (velocity - self.velocity) / spacing.acceleration;
        let jerk = (acceleration - self.acceleration) / spacing.jerk;
        self.velocity = velocity;
        self.acceleration = acceleration;
        (acceleration, jerk)
    }
}

/// Finite-difference monitor of a command stream (allocation-free).
#[derive(Debug, Clone)]
pub struct FiniteDifferenceMonitor {
    limits: CartesianLimits,
    relative_tolerance: f64,
    last_pose: Isometry3<f64>,
    timeline: Timeline,
    translation: Derivatives<3>,
    rotation: Derivatives<3>,
}

impl FiniteDifferenceMonitor {
    /// A monitor at rest at `pose`; values above `limit·(1+relative_tolerance)` are violations.
    pub fn new(pose: &Isometry3<f64>, limits: CartesianLimits, relative_tolerance: f64) -> Self {
        Self {
            limits,
            relative_tolerance,
            last_pose: *pose,
            timeline: Timeline::at_rest(),
            translation: Derivatives::default(),
            rotation: Derivatives::default(),
        }
    }

    /// Restarts at rest at `pose` (a new motion).
    pub fn reset(&mut self, pose: &Isometry3<f64>) {
        *self = Self::new(pose, self.limits, self.relative_tolerance);
    }

    /// Feeds the next command, `dt` seconds after the previous one.
    pub fn observe(&mut self, pose: &Isometry3<f64>, dt: f64) -> Result<(), LimitViolation> {
        let spacing = self.timeline.next(dt);
        let linear = (pose.translation.vector - self.last_pose.translation.vector) / dt;
        let angular = (pose.rotation * self.last_pose.rotation.inverse()).scaled_axis() / dt;
        let t = Self::advance(&mut self.translation, linear, &spacing);
        let r = Self::advance(&mut self.rotation, angular, &spacing);
        self.last_pose = *pose;
        self.check(MotionPart::Translation, &t, &self.limits.translation)?;
        self.check(MotionPart::Rotation, &r, &self.limits.rotation)
    }

    /// The command stream's newest twist `[v; ω]` (base frame; m/s, rad/s) and its rate of
    /// change — what the robot reports as `O_dP_EE_c` and `O_ddP_EE_c` — zero at rest.
    pub fn twist(&self) -> ([f64; 6], [f64; 6]) {
        let six = |linear: &Vector3<f64>, angular: &Vector3<f64>| {
            [
                linear.x, linear.y, linear.z, angular.x, angular.y, angular.z,
            ]
        };
        (
            six(&self.translation.velocity, &self.rotation.velocity),
            six(&self.translation.acceleration, &self.rotation.acceleration),
        )
    }

    fn advance(d: &mut Derivatives<3>, velocity: Vector3<f64>, spacing: &Spacing) -> [f64; 3] {
        let (acceleration, jerk) = d.advance(velocity, spacing);
        [velocity.norm(), acceleration.norm(), jerk.norm()]
    }

    fn check(
        &self,
        part: MotionPart,
        values: &[f64; 3],
        bounds: &KinematicBounds,
    ) -> Result<(), LimitViolation> {
        let derivatives = [
            Derivative::Velocity,
            Derivative::Acceleration,
            Derivative::Jerk,
        ];
        for ((&value, (_, limit)), derivative) in values.iter().zip(bounds.named()).zip(derivatives)
        {
            if value.is_nan() || value > limit * (1.0 + self.relative_tolerance) {
                return Err(LimitViolation {
                    part,
                    derivative,
                    value,
                    limit,
                });
            }
        }
        Ok(())
    }
}

/// What a joint command broke.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimitViolation {
    /// The joint (0-based).
    pub joint: usize,
    /// The derivative over its limit; `None`: the position left its range.
    pub derivative: Option<Derivative>,
    /// The value (rad, rad/s, …).
    pub value: f64,
}

/// Which motion generator a joint check serves: the reflexes differ.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointSource {
    /// A joint position or velocity motion.
    JointMotion,
    /// The joints of a Cartesian motion (its inverse kinematics).
    CartesianMotion,
}

impl JointLimitViolation {
    /// The reflex the robot raises for it, in a motion of `source`.
    pub fn reflex(&self, source: JointSource) -> Reflex {
        use Derivative::*;
        match (source, self.derivative) {
            (JointSource::JointMotion, None) => Reflex::JointMotionGeneratorPositionLimitsViolation,
            (JointSource::JointMotion, Some(Velocity)) => {
                Reflex::JointMotionGeneratorVelocityLimitsViolation
            }
            (JointSource::JointMotion, Some(Acceleration)) => {
                Reflex::JointMotionGeneratorVelocityDiscontinuity
            }
            (JointSource::JointMotion, Some(Jerk)) => {
                Reflex::JointMotionGeneratorAccelerationDiscontinuity
            }
            (JointSource::CartesianMotion, None) => {
                Reflex::CartesianMotionGeneratorJointPositionLimitsViolation
            }
            (JointSource::CartesianMotion, Some(Velocity)) => {
                Reflex::CartesianMotionGeneratorJointVelocityLimitsViolation
            }
            (JointSource::CartesianMotion, Some(Acceleration)) => {
                Reflex::CartesianMotionGeneratorJointVelocityDiscontinuity
            }
            (JointSource::CartesianMotion, Some(Jerk)) => {
                Reflex::CartesianMotionGeneratorJointAccelerationDiscontinuity
            }
        }
    }
}

/// Per-joint finite-difference monitor of commanded joint positions against the Panda's
/// joint limits (allocation-free), on the same divided differences as the Cartesian one.
#[derive(Debug, Clone)]
pub struct JointMonitor {
    relative_tolerance: f64,
    last_q: SVector<f64, 7>,
    timeline: Timeline,
    joints: Derivatives<7>,
}

impl JointMonitor {
    /// A monitor at rest at `q`; values above `limit·(1+relative_tolerance)` are violations.
    pub fn new(q: &Joints, relative_tolerance: f64) -> Self {
        Self {
            relative_tolerance,
            last_q: SVector::from(*q),
            timeline: Timeline::at_rest(),
            joints: Derivatives::default(),
        }
    }

    /// Feeds the next commanded joints, `dt` seconds after the previous ones.
    pub fn observe(&mut self, q: &Joints, dt: f64) -> Result<(), JointLimitViolation> {
        let spacing = self.timeline.next(dt);
        let q = SVector::from(*q);
        let velocity = (q - self.last_q) / dt;
        let (acceleration, jerk) = self.joints.advance(velocity, &spacing);
        self.last_q = q;
        let over = |value: f64, limit: f64| {
            value.is_nan() || value.abs() > limit * (1.0 + self.relative_tolerance)
        };
        for joint in 0..7 {
            let position = q[joint];
            if position.is_nan() || position < Q_MIN[joint] || position > Q_MAX[joint] {
                return Err(JointLimitViolation {
                    joint,
                    derivative: None,
                    value: position,
                });
            }
            let checks = [
                (Derivative::Velocity, velocity[joint], DQ_MAX[joint]),
                (
                    Derivative::Acceleration,
                    acceleration[joint],
                    DDQ_MAX[joint],
                ),
                (Derivative::Jerk, jerk[joint], DDDQ_MAX[joint]),
            ];
            if let Some((derivative, value, _)) = checks.into_iter().find(|(_, v, l)| over(*v, *l))
            {
                return Err(JointLimitViolation {
                    joint,
                    derivative: Some(derivative),
                    value,
                });
            }
        }
        Ok(())
    }

    /// The newest commanded joint velocities and accelerations (`dq_d`, `ddq_d`).
    pub fn rates(&self) -> (Joints, Joints) {
        (self.joints.velocity.into(), self.joints.acceleration.into())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use osil_shared::limits::PANDA_LIMITS;

    #[test]
    fn a_pose_step_is_a_velocity_violation() {
        let start = Isometry3::identity();
        let mut m = FiniteDifferenceMonitor::new(&start, PANDA_LIMITS, 1e-6);
        let v = m
            .observe(&Isometry3::translation(0.01, 0.0, 0.0), 0.001)
            .unwrap_err();
        assert_eq!(
            (v.part, v.derivative),
            (MotionPart::Translation, Derivative::Velocity)
        );
        assert!((v.value - 10.0).abs() < 1e-9);
    }

    #[test]
    fn a_small_step_from_rest_is_an_acceleration_or_jerk_violation() {
        let mut m = FiniteDifferenceMonitor::new(&Isometry3::identity(), PANDA_LIMITS, 1e-6);
        // 0.1 mm in one cycle: 0.1 m/s (fine), 100 m/s² (too much).
        let v = m
            .observe(&Isometry3::translation(1e-4, 0.0, 0.0), 0.001)
            .unwrap_err();
        assert_eq!(v.derivative, Derivative::Acceleration);
        let mut m = FiniteDifferenceMonitor::new(&Isometry3::identity(), PANDA_LIMITS, 1e-6);
        // 1 µm in one cycle: 1 mm/s, 1 m/s², 1000 m/s³: within all limits.
        m.observe(&Isometry3::translation(1e-6, 0.0, 0.0), 0.001)
            .unwrap();
        // Then standing still: acceleration -1 m/s², jerk -2000 m/s³, fine.
        m.observe(&Isometry3::translation(1e-6, 0.0, 0.0), 0.001)
            .unwrap();
        let mut m = FiniteDifferenceMonitor::new(&Isometry3::identity(), PANDA_LIMITS, 1e-6);
        // 10 µm: 10 m/s² fine, jerk 10000 m/s³ too much.
        let v = m
            .observe(&Isometry3::translation(1e-5, 0.0, 0.0), 0.001)
            .unwrap_err();
        assert_eq!(v.derivative, Derivative::Jerk);
    }

    #[test]
    fn rotation_steps_are_seen_too() {
        let mut m = FiniteDifferenceMonitor::new(&Isometry3::identity(), PANDA_LIMITS, 1e-6);
        let v = m
            .observe(&Isometry3::rotation(Vector3::z() * 0.01), 0.001)
            .unwrap_err();
        assert_eq!(
            (v.part, v.derivative),
            (MotionPart::Rotation, Derivative::Velocity)
        );
    }

    /// `x(t)` of a motion from rest under constant jerk `j` for `t ≤ t_switch`, then `−j`.
    fn bang_bang(j: f64, t_switch: f64, t: f64) -> f64 {
        let at = |t: f64| j * t.powi(3) / 6.0;
        if t <= t_switch {
            return at(t);
        }
        let d = t - t_switch;
        let (v, a) = (j * t_switch.powi(2) / 2.0, j * t_switch);
        at(t_switch) + v * d + a * d * d / 2.0 - j * d.powi(3) / 6.0
    }

    /// Samples `bang_bang(j, 50 ms, …)` for 0.1 s at the spacings `dts` (ms), repeated, into
    /// a fresh monitor with a translation jerk limit of 100 m/s³.
    fn sample(j: f64, dts: &[f64]) -> Result<(), LimitViolation> {
        let mut limits = PANDA_LIMITS;
        limits.translation.jerk = 100.0;
        let mut m = FiniteDifferenceMonitor::new(&Isometry3::identity(), limits, 1e-6);
        let mut t = 0.0;
        for dt in dts.iter().cycle().map(|ms| ms * 1e-3) {
            t += dt;
            if t > 0.1 {
                return Ok(());
            }
            m.observe(&Isometry3::translation(bang_bang(j, 0.05, t), 0.0, 0.0), dt)?;
        }
        unreachable!("the spacings repeat")
    }

    #[test]
    fn joints_are_held_to_their_own_limits() {
        let ready = osil_shared::kinematics::READY;
        let step = |dq: f64| {
            let mut q = ready;
            q[4] += dq;
            JointMonitor::new(&ready, 1e-6).observe(&q, 0.001)
        };
        // Joint 5: 1 µrad in a cycle is within every limit; 10 µrad is a jerk of 10⁴ rad/s³
        // (its limit 7500); 3 mrad is 3 rad/s (its limit 2.61).
        assert!(step(1e-6).is_ok());
        let v = step(1e-5).unwrap_err();
        assert_eq!((v.joint, v.derivative), (4, Some(Derivative::Jerk)));
        assert_eq!(
            step(3e-3).unwrap_err().derivative,
            Some(Derivative::Velocity)
        );
        let mut past = ready;
        past[3] = 0.0; // joint 4's upper limit is −0.0698
        let v = JointMonitor::new(&past, 1e-6)
            .observe(&past, 0.001)
            .unwrap_err();
        assert_eq!((v.joint, v.derivative), (3, None));
        assert_eq!(
            v.reflex(JointSource::JointMotion),
            Reflex::JointMotionGeneratorPositionLimitsViolation
        );
    }

    #[test]
    fn late_cycles_do_not_make_a_jerk_limited_motion_look_jerkier() {
        // A late cycle (2 or 3 ms between samples), also where the jerk turns from +J to −J.
        for dts in [
            [1.0, 1.0, 1.0],
            [1.0, 2.0, 1.0],
            [1.0, 3.0, 2.0],
            [2.0, 1.0, 1.0],
        ] {
            sample(99.0, &dts).unwrap_or_else(|v| panic!("{dts:?}: {v:?}"));
            let v = sample(110.0, &dts).unwrap_err();
            assert_eq!(v.derivative, Derivative::Jerk, "{dts:?}");
        }
    }
}
