//! The physical parameters of a scene's objects — mass, size, friction, the button's spring —
//! at their nominal values, or drawn per trial within documented ranges (a person's real
//! objects differ from the demonstration's), and the trial's world resized to the draw.

use nalgebra::{Isometry3, Vector3};
use osil_sim::world::{Body, BodyKind, World};
use osil_sim::Shape;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

/// Nominal sliding friction of the objects' surfaces (and so of their grasps: an object's
/// friction is the one its contacts use).
pub const NOMINAL_FRICTION: f64 = 0.9;
/// Range of the drawn sliding friction.
pub const FRICTION_RANGE: (f64, f64) = (0.5, 1.2);
/// Range of the drawn mass, as a factor of the nominal.
pub const MASS_FACTOR_RANGE: (f64, f64) = (0.7, 1.5);
/// Range of the drawn size, as a factor of the nominal (each object uniformly).
pub const SIZE_FACTOR_RANGE: (f64, f64) = (0.95, 1.05);
/// Nominal stiffness of the button's spring (N/m).
pub const NOMINAL_BUTTON_STIFFNESS_N_M: f64 = 300.0;
/// Range of the drawn button stiffness, as a factor of the nominal.
pub const BUTTON_FACTOR_RANGE: (f64, f64) = (0.7, 1.4);

/// One object's physical parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BodyPhysics {
    /// The body's name.
    pub name: String,
    /// Its mass (kg).
    pub mass_kg: f64,
    /// Its size against the demonstration's object (1: the same).
    pub size_factor: f64,
    /// Its surfaces' sliding friction.
    pub friction: f64,
    /// The spring of a soft pad under it (N/m: the eraser's felt); None for a hard body.
    pub pad_stiffness_n_m: Option<f64>,
}

/// A scene's physical parameters, as report.json records them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PhysicalParams {
    /// The seed they were drawn from (None: the nominal values).
    pub seed: Option<u64>,
    /// Per object.
    pub bodies: Vec<BodyPhysics>,
    /// The button's spring (N/m).
    pub button_stiffness_n_m: f64,
}

/// The eraser's felt: a few newtons for millimetres pressed (N/m).
pub const FELT_STIFFNESS_N_M: f64 = 1500.0;

/// The spring of a task body's soft pad (N/m), by what it is.
fn nominal_stiffness_n_m(name: &str) -> Option<f64> {
    name.contains("eraser").then_some(FELT_STIFFNESS_N_M)
}

/// The nominal mass of a task body (kg), by what it is: a 5 cm wooden block, a strawberry, a
/// plastic bucket, a ceramic cup, … (None: an unknown body, weighed by its volume at 700 kg/m³).
fn nominal_mass_kg(name: &str) -> Option<f64> {
    let known = [
        ("_block", 0.075),
        ("strawberry", 0.02),
        ("_bucket", 0.25),
        ("cup", 0.15),
        ("coaster", 0.04),
        ("tea_bag", 0.004),
        ("eraser", 0.03),
        ("screwdriver", 0.06),
    ];
    known
        .iter()
        .find(|(key, _)| name.ends_with(key) || name.starts_with(key))
        .map(|&(_, m)| m)
}

/// The volume of a primitive (m³).
pub fn volume(shape: &Shape) -> f64 {
    use std::f64::consts::PI;
    match *shape {
        Shape::Cuboid { half } => 8.0 * half.x * half.y * half.z,
        Shape::Cylinder {
            radius,
            half_height,
        } => PI * radius * radius * 2.0 * half_height,
        Shape::Ellipsoid { radii } => 4.0 / 3.0 * PI * radii.x * radii.y * radii.z,
        Shape::Capsule {
            radius,
            half_length,
        } => PI * radius * radius * 2.0 * half_length + 4.0 / 3.0 * PI * radius.powi(3),
    }
}

/// Whether a body is one the physics moves (everything but the button and the smudge).
pub fn is_object(body: &Body) -> bool {
    matches!(body.kind, BodyKind::Movable | BodyKind::Fixed)
}

impl PhysicalParams {
    /// The nominal parameters of `world`'s objects.
    pub fn nominal(world: &World) -> Self {
        let bodies = world
            .bodies
            .iter()
            .filter(|b| is_object(b))
            .map(|b| BodyPhysics {
                name: b.name.clone(),
                mass_kg: nominal_mass_kg(&b.name).unwrap_or_else(|| {
                    700.0 * b.parts.iter().map(|p| volume(&p.shape)).sum::<f64>()
                }),
                size_factor: 1.0,
                friction: NOMINAL_FRICTION,
                pad_stiffness_n_m: nominal_stiffness_n_m(&b.name),
            })
            .collect();
        Self {
            seed: None,
            bodies,
            button_stiffness_n_m: NOMINAL_BUTTON_STIFFNESS_N_M,
        }
    }

    /// Parameters drawn from `seed` within the documented ranges: per object a friction, a
    /// mass factor (on the size-scaled nominal mass) and a size factor; the button's spring.
    pub fn drawn(world: &World, seed: u64) -> Self {
        let mut rng = SmallRng::seed_from_u64(seed);
        let mut draw = |(lo, hi): (f64, f64)| rng.random_range(lo..=hi);
        let mut params = Self::nominal(world);
        for b in &mut params.bodies {
            b.friction = draw(FRICTION_RANGE);
            b.size_factor = draw(SIZE_FACTOR_RANGE);
            b.mass_kg *= draw(MASS_FACTOR_RANGE) * b.size_factor.powi(3);
        }
        params.button_stiffness_n_m *= draw(BUTTON_FACTOR_RANGE);
        params.seed = Some(seed);
        params
    }

    /// The parameters of the body called `name`.
    pub fn body(&self, name: &str) -> Option<&BodyPhysics> {
        self.bodies.iter().find(|b| b.name == name)
    }

    /// `world` with every object resized by its size factor about its own origin, standing
    /// where it stood (its lowest point kept at the same height).
    pub fn resize(&self, world: &World) -> World {
        let mut out = world.clone();
        for body in &mut out.bodies {
            if let Some(p) = self.body(&body.name) {
                scale_body(body, p.size_factor);
            }
        }
        out
    }
}

/// The lowest point of `body` in the world (m).
fn bottom(body: &Body) -> f64 {
    body.parts
        .iter()
        .map(|p| {
            let pose = body.pose * p.offset;
            pose.translation.z
                - p.shape
                    .half_extent_along(&(pose.rotation.inverse() * Vector3::z()))
        })
        .fold(f64::INFINITY, f64::min)
}

/// Scales `body`'s parts and their offsets by `factor` about the body's origin, then lifts or
/// lowers it so its lowest point stays where it was.
fn scale_body(body: &mut Body, factor: f64) {
    if (factor - 1.0).abs() < 1e-12 {
        return;
    }
    let before = bottom(body);
    for part in &mut body.parts {
        part.shape = scale_shape(&part.shape, factor);
        part.offset = Isometry3::from_parts(
            (part.offset.translation.vector * factor).into(),
            part.offset.rotation,
        );
    }
    body.pose.translation.z += before - bottom(body);
}

fn scale_shape(shape: &Shape, f: f64) -> Shape {
    match *shape {
        Shape::Cuboid { half } => Shape::Cuboid { half: half * f },
        Shape::Cylinder {
            radius,
            half_height,
        } => Shape::Cylinder {
            radius: radius * f,
            half_height: half_height * f,
        },
        Shape::Ellipsoid { radii } => Shape::Ellipsoid { radii: radii * f },
        Shape::Capsule {
            radius,
            half_length,
        } => Shape::Capsule {
            radius: radius * f,
            half_length: half_length * f,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use osil_sim::Task;

    #[test]
    fn draws_stay_in_their_ranges_and_differ_by_seed() {
        let world = Task::Tea.scene();
        let (a, b) = (
            PhysicalParams::drawn(&world, 1),
            PhysicalParams::drawn(&world, 2),
        );
        assert_ne!(a, b);
        let nominal = PhysicalParams::nominal(&world);
        for (d, n) in a.bodies.iter().zip(&nominal.bodies) {
            assert!((FRICTION_RANGE.0..=FRICTION_RANGE.1).contains(&d.friction));
            assert!((SIZE_FACTOR_RANGE.0..=SIZE_FACTOR_RANGE.1).contains(&d.size_factor));
            let factor = d.mass_kg / (n.mass_kg * d.size_factor.powi(3));
            assert!((MASS_FACTOR_RANGE.0 - 1e-9..=MASS_FACTOR_RANGE.1 + 1e-9).contains(&factor));
        }
        assert_eq!(
            PhysicalParams::drawn(&world, 1),
            a,
            "a draw is reproducible"
        );
    }

    #[test]
    fn a_resized_object_stands_where_it_stood() {
        let world = Task::StackBlocks.scene();
        let mut params = PhysicalParams::nominal(&world);
        params.bodies[0].size_factor = 1.04;
        let resized = params.resize(&world);
        let (before, after) = (&world.bodies[0], &resized.bodies[0]);
        assert!((bottom(before) - bottom(after)).abs() < 1e-12);
        let width = |b: &Body| {
            osil_sim::physics::grasp_width(
                &World {
                    bodies: vec![b.clone()],
                    ..world.clone()
                },
                0,
                &Vector3::x(),
            )
        };
        assert!((width(after) / width(before) - 1.04).abs() < 1e-9);
        assert_eq!(
            resized.bodies[1], world.bodies[1],
            "the others are untouched"
        );
    }
}
