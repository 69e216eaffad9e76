//! Reflex (error) reasons of the Franka, with the names the robot reports.

/// A reason the arm stopped, as Franka names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reflex {
    /// A contact beyond the collision thresholds during a Cartesian motion.
    CartesianReflex,
    /// An external torque on a joint beyond its collision threshold.
    JointReflex,
    /// Commanded Cartesian velocity above the limit.
    CartesianMotionGeneratorVelocityLimitsViolation,
    /// Commanded Cartesian velocity jumps (acceleration above the limit).
    CartesianMotionGeneratorVelocityDiscontinuity,
    /// Commanded Cartesian acceleration jumps (jerk above the limit).
    CartesianMotionGeneratorAccelerationDiscontinuity,
    /// The commanded pose is not a valid transformation.
    CartesianPositionMotionGeneratorInvalidFrame,
    /// The commanded pose needs joints past their limits (or has no joint solution).
    CartesianMotionGeneratorJointPositionLimitsViolation,
    /// The commanded pose moves a joint faster than its limit.
    CartesianMotionGeneratorJointVelocityLimitsViolation,
    /// The commanded pose changes a joint's velocity faster than its acceleration limit.
    CartesianMotionGeneratorJointVelocityDiscontinuity,
    /// The commanded pose changes a joint's acceleration faster than its jerk limit.
    CartesianMotionGeneratorJointAccelerationDiscontinuity,
    /// A commanded joint position past its limit.
    JointMotionGeneratorPositionLimitsViolation,
    /// A commanded joint velocity above its limit.
    JointMotionGeneratorVelocityLimitsViolation,
    /// Commanded joint velocity jumps (acceleration above the limit).
    JointMotionGeneratorVelocityDiscontinuity,
    /// Commanded joint acceleration jumps (jerk above the limit).
    JointMotionGeneratorAccelerationDiscontinuity,
    /// The commanded torques change faster than the robot allows.
    ControllerTorqueDiscontinuity,
    /// Too many commands lost in a row.
    CommunicationConstraintsViolation,
    /// The TCP left the configured Cartesian box.
    CartesianPositionLimitsViolation,
}

/// Each reflex with its index in libfranka's `Errors` and its libfranka (CamelCase) name.
const ALL: [(Reflex, usize, &str); 17] = [
    (Reflex::CartesianReflex, 7, "CartesianReflex"),
    (Reflex::JointReflex, 6, "JointReflex"),
    (
        Reflex::CartesianMotionGeneratorVelocityLimitsViolation,
        18,
        "CartesianMotionGeneratorVelocityLimitsViolation",
    ),
    (
        Reflex::CartesianMotionGeneratorVelocityDiscontinuity,
        19,
        "CartesianMotionGeneratorVelocityDiscontinuity",
    ),
    (
        Reflex::CartesianMotionGeneratorAccelerationDiscontinuity,
        20,
        "CartesianMotionGeneratorAccelerationDiscontinuity",
    ),
    (
        Reflex::CartesianPositionMotionGeneratorInvalidFrame,
        31,
        "CartesianPositionMotionGeneratorInvalidFrame",
    ),
    (
        Reflex::CartesianMotionGeneratorJointPositionLimitsViolation,
        27,
        "CartesianMotionGeneratorJointPositionLimitsViolation",
    ),
    (
        Reflex::CartesianMotionGeneratorJointVelocityLimitsViolation,
        28,
        "CartesianMotionGeneratorJointVelocityLimitsViolation",
    ),
    (
        Reflex::CartesianMotionGeneratorJointVelocityDiscontinuity,
        29,
        "CartesianMotionGeneratorJointVelocityDiscontinuity",
    ),
    (
        Reflex::CartesianMotionGeneratorJointAccelerationDiscontinuity,
        30,
        "CartesianMotionGeneratorJointAccelerationDiscontinuity",
    ),
    (
        Reflex::JointMotionGeneratorPositionLimitsViolation,
        12,
        "JointMotionGeneratorPositionLimitsViolation",
    ),
    (
        Reflex::JointMotionGeneratorVelocityLimitsViolation,
        13,
        "JointMotionGeneratorVelocityLimitsViolation",
    ),
    (
        Reflex::JointMotionGeneratorVelocityDiscontinuity,
        14,
        "JointMotionGeneratorVelocityDiscontinuity",
    ),
    (
        Reflex::JointMotionGeneratorAccelerationDiscontinuity,
        15,
        "JointMotionGeneratorAccelerationDiscontinuity",
    ),
    (
        Reflex::ControllerTorqueDiscontinuity,
        32,
        "ControllerTorqueDiscontinuity",
    ),
    (
        Reflex::CommunicationConstraintsViolation,
        25,
        "CommunicationConstraintsViolation",
    ),
    (
        Reflex::CartesianPositionLimitsViolation,
        1,
        "CartesianPositionLimitsViolation",
    ),
];

impl Reflex {
    /// Franka's snake_case name, e.g. `cartesian_motion_generator_velocity_discontinuity`.
    pub fn name(self) -> &'static str {
        static NAMES: std::sync::OnceLock<Vec<(Reflex, String)>> = std::sync::OnceLock::new();
        let names = NAMES.get_or_init(|| {
            ALL.iter()
                .map(|(r, _, camel)| (*r, snake_case(camel)))
                .collect()
        });
        names
            .iter()
            .find(|(r, _)| *r == self)
            .map(|(_, name)| name.as_str())
            .expect("every reflex is listed")
    }

    /// Index of this reason in the robot state's error arrays (libfranka's `FrankaError`).
    pub fn wire_index(self) -> usize {
        ALL.iter()
            .find(|(r, _, _)| *r == self)
            .map(|(_, i, _)| *i)
            .expect("every reflex is listed")
    }

    /// The reflex at a wire index, if it is one the controller knows.
    pub fn from_wire_index(index: usize) -> Option<Reflex> {
        ALL.iter().find(|(_, i, _)| *i == index).map(|(r, _, _)| *r)
    }

    /// Every reflex whose name appears quoted in `text`: libfranka-rs writes libfranka's
    /// CamelCase names, libfranka and franka-rs the snake_case ones.
    pub fn parse_all(text: &str) -> Vec<Reflex> {
        ALL.iter()
            .filter(|(r, _, camel)| {
                text.contains(&format!("\"{camel}\""))
                    || text.contains(&format!("\"{}\"", r.name()))
            })
            .map(|(r, _, _)| *r)
            .collect()
    }
}

/// `CartesianReflex` → `cartesian_reflex`, as libfranka prints its errors.
fn snake_case(camel: &str) -> String {
    let mut out = String::with_capacity(camel.len() + 8);
    for (i, c) in camel.chars().enumerate() {
        if c.is_ascii_uppercase() {
            if i > 0 {
                out.push('_');
            }
            out.push(c.to_ascii_lowercase());
        } else {
            out.push(c);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn snake_case_names_are_libfrankas() {
        assert_eq!(Reflex::CartesianReflex.name(), "cartesian_reflex");
        assert_eq!(
            Reflex::CartesianPositionMotionGeneratorInvalidFrame.name(),
            "cartesian_position_motion_generator_invalid_frame"
        );
        assert_eq!(
            Reflex::CommunicationConstraintsViolation.name(),
            "communication_constraints_violation"
        );
    }

    #[test]
    fn names_round_trip_through_the_wire_index_and_libfranka_text() {
        for (r, _, _) in ALL {
            assert_eq!(Reflex::from_wire_index(r.wire_index()), Some(r));
        }
        let text = r#"motion aborted by reflex! ["CartesianReflex", "CartesianMotionGeneratorVelocityDiscontinuity"]"#;
        let snake = r#"motion aborted by reflex! ["cartesian_reflex"]"#;
        assert_eq!(Reflex::parse_all(snake), vec![Reflex::CartesianReflex]);
        assert_eq!(
            Reflex::parse_all(text),
            vec![
                Reflex::CartesianReflex,
                Reflex::CartesianMotionGeneratorVelocityDiscontinuity
            ]
        );
    }
}
