//! Just enough physics for the tasks: the hand grasps a movable body that lies between its
//! fingers when it closes on it, carries it, and releases it when it opens, and the body then
//! settles on whatever lies below (the table, a block, a bucket's floor); a button registers a
//! press when the fingertips push its top down far enough; a held body wiped over a smudge
//! erases the smudge's cells under it.
//!
//! Kinematics only: nothing pushes back on the hand (the arm is position-controlled, the
//! objects are light); bodies keep their orientation when they settle.

use nalgebra::{Isometry3, Point3, Vector3};

use crate::world::{BodyKind, World};

/// Extra clearance around a body within which the fingertips still count as on it (m).
const GRASP_SLACK_M: f64 = 0.006;
/// How far off the finger axis a body's centre may be and still be grasped (m).
const GRASP_CENTRING_M: f64 = 0.015;
/// Opening beyond the held body's width that releases it (m).
const RELEASE_SLACK_M: f64 = 0.0015;
/// Height above a smudge at which a held body still wipes it (m).
const WIPE_CONTACT_M: f64 = 0.006;

/// The hand as the world sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hand {
    /// The tool-centre point (between the fingertips) in the world; fingers close along its y
    /// axis, it approaches along its z axis.
    pub tcp: Isometry3<f64>,
    /// Opening between the fingers (m).
    pub width_m: f64,
}

/// Something that happened in a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// The hand closed on this body.
    Grasped(usize),
    /// The hand let go of this body; it came to rest on the body `onto` (None: the table).
    Released {
        /// The body let go of.
        body: usize,
        /// What it rests on.
        onto: Option<usize>,
    },
    /// This button registered a press.
    Pressed(usize),
    /// Cells of this smudge were wiped away.
    Erased {
        /// The smudge.
        body: usize,
        /// Cells removed in this step.
        cells: usize,
    },
}

#[derive(Debug, Clone, Copy)]
struct Held {
    body: usize,
    tcp_to_body: Isometry3<f64>,
    grip_width_m: f64,
}

/// Axis-aligned box in the world: centre and half-sides.
#[derive(Debug, Clone, Copy)]
struct Aabb {
    center: Vector3<f64>,
    half: Vector3<f64>,
}

impl Aabb {
    fn top(&self) -> f64 {
        self.center.z + self.half.z
    }
    fn bottom(&self) -> f64 {
        self.center.z - self.half.z
    }
    fn covers_xy(&self, p: &Vector3<f64>) -> bool {
        (p.x - self.center.x).abs() <= self.half.x && (p.y - self.center.y).abs() <= self.half.y
    }
}

fn part_aabb(world: &World, body: usize, part: usize) -> Aabb {
    let b = &world.bodies[body];
    let p = &b.parts[part];
    let pose = b.pose * p.offset;
    let half = Vector3::from_fn(|i, _| {
        let axis = Vector3::ith(i, 1.0);
        p.shape.half_extent_along(&(pose.rotation.inverse() * axis))
    });
    Aabb {
        center: pose.translation.vector,
        half,
    }
}

/// The world-axis bounding box of body `body`: (centre, half-sides).
pub fn bounds(world: &World, body: usize) -> (Vector3<f64>, Vector3<f64>) {
    let a = body_aabb(world, body);
    (a.center, a.half)
}

/// The width of body `body` across fingers that close along the unit `finger_axis` (world),
/// measured about the body's origin.
pub fn grasp_width(world: &World, body: usize, finger_axis: &Vector3<f64>) -> f64 {
    let b = &world.bodies[body];
    2.0 * b
        .parts
        .iter()
        .map(|p| {
            let pose = b.pose * p.offset;
            let local = pose.rotation.inverse() * finger_axis;
            p.shape.half_extent_along(&local)
                + (pose.translation.vector - b.pose.translation.vector)
                    .dot(finger_axis)
                    .abs()
        })
        .fold(0.0, f64::max)
}

fn body_aabb(world: &World, body: usize) -> Aabb {
    let parts: Vec<Aabb> = (0..world.bodies[body].parts.len())
        .map(|k| part_aabb(world, body, k))
        .collect();
    let lo = parts
        .iter()
        .map(|a| a.center - a.half)
        .reduce(|a, b| a.inf(&b))
        .unwrap_or_default();
    let hi = parts
        .iter()
        .map(|a| a.center + a.half)
        .reduce(|a, b| a.sup(&b))
        .unwrap_or_default();
    Aabb {
        center: (lo + hi) / 2.0,
        half: (hi - lo) / 2.0,
    }
}

/// What a world's physics knows beyond its bodies' poses, as the tasks' checks ask it: this
/// kinematic physics, or a physics engine's account of its own world.
pub trait Facts {
    /// The body the hand holds.
    fn held(&self) -> Option<usize>;
    /// Whether button `body` has registered a press.
    fn is_pressed(&self, body: usize) -> bool;
    /// Fraction of smudge `body`'s cells wiped away (0 for other bodies).
    fn erased_fraction(&self, world: &World, body: usize) -> f64;
}

impl Facts for Physics {
    fn held(&self) -> Option<usize> {
        Physics::held(self)
    }

    fn is_pressed(&self, body: usize) -> bool {
        Physics::is_pressed(self, body)
    }

    fn erased_fraction(&self, world: &World, body: usize) -> f64 {
        Physics::erased_fraction(self, world, body)
    }
}

/// The world's dynamic state: what the hand holds, which buttons fired, what is wiped.
#[derive(Debug, Clone)]
pub struct Physics {
    held: Option<Held>,
    last_width_m: f64,
    pressed: Vec<bool>,
    initial_cells: Vec<usize>,
}

impl Physics {
    /// Starts with the hand open at `hand.width_m`, holding nothing.
    pub fn new(world: &World, hand: &Hand) -> Self {
        Self {
            held: None,
            last_width_m: hand.width_m,
            pressed: vec![false; world.bodies.len()],
            initial_cells: world.bodies.iter().map(|b| b.parts.len()).collect(),
        }
    }

    /// The body the hand holds.
    pub fn held(&self) -> Option<usize> {
        self.held.map(|h| h.body)
    }

    /// Whether button `body` has registered a press.
    pub fn is_pressed(&self, body: usize) -> bool {
        self.pressed.get(body).copied().unwrap_or(false)
    }

    /// Fraction of smudge `body`'s cells wiped away (0 for other bodies).
    pub fn erased_fraction(&self, world: &World, body: usize) -> f64 {
        let initial = self.initial_cells.get(body).copied().unwrap_or(0);
        if initial == 0 {
            return 0.0;
        }
        1.0 - world.bodies[body].parts.len() as f64 / initial as f64
    }

    /// Advances the world to the hand's new state.
    pub fn step(&mut self, world: &mut World, hand: &Hand) -> Vec<Event> {
        let mut events = Vec::new();
        let closing = hand.width_m < self.last_width_m - 1e-5;
        if let Some(held) = self.held {
            world.bodies[held.body].pose = hand.tcp * held.tcp_to_body;
            if hand.width_m > held.grip_width_m + RELEASE_SLACK_M {
                self.held = None;
                let onto = settle(world, held.body);
                events.push(Event::Released {
                    body: held.body,
                    onto,
                });
            } else {
                events.extend(self.wipe(world, held.body));
            }
        } else if closing {
            if let Some((body, grip)) = self.graspable(world, hand) {
                self.held = Some(Held {
                    body,
                    tcp_to_body: hand.tcp.inverse() * world.bodies[body].pose,
                    grip_width_m: grip,
                });
                events.push(Event::Grasped(body));
            }
        }
        events.extend(self.press(world, hand));
        self.last_width_m = hand.width_m;
        events
    }

    /// A movable body between the fingers that the closing hand now touches: (body, its width
    /// across the fingers).
    fn graspable(&self, world: &World, hand: &Hand) -> Option<(usize, f64)> {
        let finger_axis = hand.tcp.rotation * Vector3::y();
        world
            .bodies
            .iter()
            .enumerate()
            .filter(|(_, b)| b.kind == BodyKind::Movable)
            .find_map(|(k, b)| {
                let width = grasp_width(world, k, &finger_axis);
                let c = hand.tcp.inverse() * Point3::from(b.pose.translation.vector);
                let bb = body_aabb(world, k);
                let tip = hand.tcp.translation.vector;
                let reaches = (tip.x - bb.center.x).abs() <= bb.half.x + GRASP_SLACK_M
                    && (tip.y - bb.center.y).abs() <= bb.half.y + GRASP_SLACK_M
                    && (tip.z - bb.center.z).abs() <= bb.half.z + GRASP_SLACK_M;
                let touching = hand.width_m <= width + 1e-3 && self.last_width_m >= width - 1e-3;
                (reaches && c.y.abs() <= GRASP_CENTRING_M && touching).then_some((k, width))
            })
    }

    fn press(&mut self, world: &World, hand: &Hand) -> Vec<Event> {
        let tip = hand.tcp.translation.vector;
        let mut events = Vec::new();
        for (k, b) in world.bodies.iter().enumerate() {
            let BodyKind::Button { travel_m } = b.kind else {
                continue;
            };
            let bb = body_aabb(world, k);
            if !self.pressed[k] && bb.covers_xy(&tip) && tip.z <= bb.top() - travel_m {
                self.pressed[k] = true;
                events.push(Event::Pressed(k));
            }
        }
        events
    }

    fn wipe(&self, world: &mut World, tool: usize) -> Vec<Event> {
        let pad = body_aabb(world, tool);
        let mut events = Vec::new();
        for k in 0..world.bodies.len() {
            if world.bodies[k].kind != BodyKind::Smudge {
                continue;
            }
            let patch = body_aabb(world, k);
            if pad.bottom() > patch.top() + WIPE_CONTACT_M || !overlaps_xy(&pad, &patch) {
                continue;
            }
            let before = world.bodies[k].parts.len();
            let body = &world.bodies[k];
            let keep: Vec<bool> = body
                .parts
                .iter()
                .map(|p| !pad.covers_xy(&(body.pose * p.offset).translation.vector))
                .collect();
            let mut flags = keep.iter();
            world.bodies[k]
                .parts
                .retain(|_| *flags.next().unwrap_or(&true));
            let erased = before - world.bodies[k].parts.len();
            if erased > 0 {
                events.push(Event::Erased {
                    body: k,
                    cells: erased,
                });
            }
        }
        events
    }
}

fn overlaps_xy(a: &Aabb, b: &Aabb) -> bool {
    (a.center.x - b.center.x).abs() <= a.half.x + b.half.x
        && (a.center.y - b.center.y).abs() <= a.half.y + b.half.y
}

/// Drops `body` straight down onto the highest part of another body under its centre (or the
/// table); returns what it rests on.
fn settle(world: &mut World, body: usize) -> Option<usize> {
    let own = body_aabb(world, body);
    let mut support = (0.0, None);
    for k in 0..world.bodies.len() {
        if k == body || world.bodies[k].kind == BodyKind::Smudge {
            continue;
        }
        for part in 0..world.bodies[k].parts.len() {
            let a = part_aabb(world, k, part);
            // Below the falling body (with a little slack for touching parts) and under its centre.
            if a.covers_xy(&own.center) && a.top() <= own.bottom() + 0.01 && a.top() > support.0 {
                support = (a.top(), Some(k));
            }
        }
    }
    world.bodies[body].pose.translation.vector.z += support.0 - own.bottom();
    support.1
}
