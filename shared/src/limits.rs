//! Cartesian velocity, acceleration and jerk limits: the Panda's documented maxima and the
//! configured (smaller) limits the controller plans with.

use serde::{Deserialize, Serialize};

use crate::field::FieldError;

/// The Franka's control period (s): it expects one command every millisecond.
pub const CYCLE_S: f64 = 0.001;

/// Velocity, acceleration and jerk bounds on the norm of one motion component.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KinematicBounds {
    /// Maximum speed (m/s or rad/s).
    pub velocity: f64,
    /// Maximum acceleration (m/s² or rad/s²).
    pub acceleration: f64,
    /// Maximum jerk (m/s³ or rad/s³).
    pub jerk: f64,
}

impl KinematicBounds {
    /// The bounds multiplied by `factor` (used for planning margins).
    pub fn scaled(&self, factor: f64) -> Self {
        Self {
            velocity: self.velocity * factor,
            acceleration: self.acceleration * factor,
            jerk: self.jerk * factor,
        }
    }

    /// Names and values of the three bounds, for validation messages.
    pub fn named(&self) -> [(&'static str, f64); 3] {
        [
            ("velocity", self.velocity),
            ("acceleration", self.acceleration),
            ("jerk", self.jerk),
        ]
    }
}

/// Limits of the end effector's Cartesian motion: translation of the TCP and rotation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CartesianLimits {
    /// Bounds on the TCP's linear velocity, acceleration and jerk norms.
    pub translation: KinematicBounds,
    /// Bounds on the angular velocity, acceleration and jerk norms.
    pub rotation: KinematicBounds,
}

/// The Panda's documented Cartesian limits (Franka documentation, DESIGN.md).
pub const PANDA_LIMITS: CartesianLimits = CartesianLimits {
    translation: KinematicBounds {
        velocity: 1.7,
        acceleration: 13.0,
        jerk: 6500.0,
    },
    rotation: KinematicBounds {
        velocity: 2.5,
        acceleration: 25.0,
        jerk: 12500.0,
    },
};

/// The smallest share of the Panda's limit a configured limit may be: below it the
/// jerk-limited planner fails to plan (a jerk of 1e-300 m/s³, a speed of 1 µm/s).
pub const MIN_LIMIT_FRACTION: f64 = 0.01;

impl CartesianLimits {
    /// Every velocity, acceleration and jerk bound multiplied by `factor` (a session's
    /// speed scale).
    pub fn scaled(&self, factor: f64) -> Self {
        Self {
            translation: self.translation.scaled(factor),
            rotation: self.rotation.scaled(factor),
        }
    }

    /// Checks every bound is finite, at least [`MIN_LIMIT_FRACTION`] of the Panda's and at
    /// most the Panda's; on failure names the dotted field (e.g. `translation.velocity`) and
    /// the reason.
    pub fn check_within(&self, maxima: &CartesianLimits) -> Result<(), FieldError> {
        let parts = [
            ("translation", &self.translation, &maxima.translation),
            ("rotation", &self.rotation, &maxima.rotation),
        ];
        for (part, bounds, max) in parts {
            for ((name, value), (_, limit)) in bounds.named().into_iter().zip(max.named()) {
                let field = format!("{part}.{name}");
                if !value.is_finite() || value <= 0.0 {
                    let problem = format!("must be a positive number, got {value}");
                    return Err(FieldError::new(field, problem));
                }
                if value > limit {
                    let problem = format!("{value} exceeds the Panda's documented limit {limit}");
                    return Err(FieldError::new(field, problem));
                }
                let floor = limit * MIN_LIMIT_FRACTION;
                if value < floor {
                    let problem = format!(
                        "{value} is below {floor}, 1 % of the Panda's limit {limit}: the motion planner cannot plan with it (the arm would never move)"
                    );
                    return Err(FieldError::new(field, problem));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_above_the_panda_are_named() {
        let mut limits = PANDA_LIMITS.scaled(0.5);
        limits.rotation.jerk = 20000.0;
        let e = limits.check_within(&PANDA_LIMITS).unwrap_err();
        assert_eq!(e.field, "rotation.jerk");
        assert!(e.problem.contains("12500"), "{e}");
        assert!(PANDA_LIMITS.check_within(&PANDA_LIMITS).is_ok());
    }

    #[test]
    fn non_positive_limits_are_rejected() {
        let mut limits = PANDA_LIMITS.scaled(0.5);
        limits.translation.velocity = 0.0;
        assert_eq!(
            limits.check_within(&PANDA_LIMITS).unwrap_err().field,
            "translation.velocity"
        );
    }

    #[test]
    fn limits_too_small_to_plan_with_are_rejected() {
        for (velocity, jerk, field) in [
            (1e-6, 250.0, "translation.velocity"),
            (0.25, 1e-300, "translation.jerk"),
        ] {
            let mut limits = PANDA_LIMITS.scaled(0.5);
            limits.translation.velocity = velocity;
            limits.translation.jerk = jerk;
            let e = limits.check_within(&PANDA_LIMITS).unwrap_err();
            assert_eq!(e.field, field);
            assert!(e.problem.contains("1 %"), "{e}");
        }
    }
}
