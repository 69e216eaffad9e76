//! What happened in the MuJoCo world, read off its state cycle after cycle: which object the
//! fingers hold (both fingers touch it), whether the button was pushed past its travel, how
//! much of the smudge is gone, and the physical events a failed trial is named by — an object
//! dropped or slipping in the grasp, knocked over, or pushed away.

use nalgebra::{Isometry3, Vector3};
use osil_sim::physics::Facts;
use osil_sim::world::{BodyKind, World};
use serde::Serialize;

use crate::contact::finger_forces;
use crate::model::{SceneData, SceneIndex};

/// How far an object may turn or move in the hand before the grasp counts as slipped.
const SLIP_M: f64 = 0.01;
/// See [`SLIP_M`] (rad).
const SLIP_RAD: f64 = 0.26;
/// How fast the fingers open when they let go of what they hold (m/s): an object lost while
/// they open slower than this was dropped.
const RELEASING_M_S: f64 = 0.005;
/// How far an object not held may move from where it rested before it counts as pushed (m).
const PUSHED_M: f64 = 0.02;
/// Tilt from upright past which an object counts as knocked over (rad).
const TOPPLED_RAD: f64 = 0.8;
/// Cycles an object must lie still after a release before where it lies counts as its rest.
const SETTLE_SNAPSHOTS: u32 = 300;

/// A physical event of a trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum Event {
    /// The fingers closed on this object (both touch it).
    Grasped {
        /// The object.
        body: String,
    },
    /// The held object turned or moved in the hand.
    Slipped {
        /// The object.
        body: String,
    },
    /// The held object left the fingers while they were still closed.
    Dropped {
        /// The object.
        body: String,
    },
    /// An object tipped over.
    Toppled {
        /// The object.
        body: String,
    },
    /// An object that was not held moved away from where it rested.
    Pushed {
        /// The object.
        body: String,
    },
}

impl Event {
    /// The failure this event names, in the report's words (None: not a failure).
    pub fn failure(&self) -> Option<String> {
        let (kind, body) = match self {
            Event::Grasped { .. } => return None,
            Event::Slipped { body } => ("grasp-slipped", body),
            Event::Dropped { body } => ("object-dropped", body),
            Event::Toppled { body } => ("object-toppled", body),
            Event::Pushed { body } => ("object-pushed", body),
        };
        Some(format!("{kind}: {body}"))
    }
}

/// One object as the facts follow it.
#[derive(Debug, Clone)]
struct Tracked {
    /// The world's body index.
    world: usize,
    /// The scene's object index.
    object: usize,
    /// Where it lay last at rest (world frame); None from its release until it settles.
    rest: Option<Isometry3<f64>>,
    /// Cycles it has lain still since it was let go.
    still: u32,
    /// Whether it has been reported pushed or toppled (once each).
    pushed: bool,
    toppled: bool,
}

/// The world's facts so far.
#[derive(Debug, Clone)]
pub struct WorldFacts {
    objects: Vec<Tracked>,
    /// The held object (tracked index) and its pose in the hand when grasped.
    held: Option<(usize, Isometry3<f64>)>,
    slipped: bool,
    pressed: Vec<bool>,
    button: Option<usize>,
    smudge: Option<(usize, usize)>,
    erased: u64,
    events: Vec<Event>,
}

/// How far the button's cap must go down to register a press (m), from the world's button.
fn travel(world: &World, body: usize) -> f64 {
    match world.bodies[body].kind {
        BodyKind::Button { travel_m } => travel_m,
        _ => f64::INFINITY,
    }
}

impl WorldFacts {
    /// Facts of `world` in `index`'s scene, nothing happened yet.
    pub fn new(world: &World, index: &SceneIndex) -> Self {
        let objects = world
            .bodies
            .iter()
            .enumerate()
            .filter_map(|(k, b)| {
                let object = index.objects.iter().position(|o| o.name == b.name)?;
                Some(Tracked {
                    world: k,
                    object,
                    rest: Some(b.pose),
                    still: 0,
                    pushed: false,
                    toppled: false,
                })
            })
            .collect();
        let kind = |f: fn(&BodyKind) -> bool| world.bodies.iter().position(|b| f(&b.kind));
        Self {
            objects,
            held: None,
            slipped: false,
            pressed: vec![false; world.bodies.len()],
            button: kind(|k| matches!(k, BodyKind::Button { .. })),
            smudge: kind(|k| *k == BodyKind::Smudge).map(|k| (k, world.bodies[k].parts.len())),
            erased: 0,
            events: Vec::new(),
        }
    }

    /// The events so far, in order.
    pub fn events(&self) -> &[Event] {
        &self.events
    }

    /// The failure the events name first (None: nothing went physically wrong).
    pub fn first_failure(&self) -> Option<String> {
        self.events.iter().find_map(Event::failure)
    }

    /// Takes in one state of the scene: `world` already stands as `data` does (its objects'
    /// poses), `hand` is the TCP in the world, `erased` the smudge's wiped cells.
    pub fn observe(
        &mut self,
        data: &SceneData,
        index: &SceneIndex,
        world: &World,
        hand: &Isometry3<f64>,
        erased: u64,
    ) {
        self.erased = erased;
        if let (Some(b), Some(adr)) = (self.button, index.button) {
            if -data.qpos()[adr] >= travel(world, b) {
                self.pressed[b] = true;
            }
        }
        self.observe_grasp(data, index, world, hand);
        self.observe_resting(data, index, world);
    }

    /// Grasps, slips and drops: an object is held while both fingers touch it.
    fn observe_grasp(
        &mut self,
        data: &SceneData,
        index: &SceneIndex,
        world: &World,
        hand: &Isometry3<f64>,
    ) {
        let forces = finger_forces(data, index);
        let touching = |t: &Tracked| forces[t.object].iter().all(|&f| f > 0.0);
        let now = self.objects.iter().position(touching);
        let name = |t: usize| world.bodies[self.objects[t].world].name.clone();
        match (self.held, now) {
            (None, Some(t)) => {
                let in_hand = hand.inverse() * world.bodies[self.objects[t].world].pose;
                self.held = Some((t, in_hand));
                self.slipped = false;
                self.events.push(Event::Grasped { body: name(t) });
            }
            (Some((t, in_hand)), Some(u)) if t == u => {
                let now_in_hand = hand.inverse() * world.bodies[self.objects[t].world].pose;
                let moved = (now_in_hand.translation.vector - in_hand.translation.vector).norm();
                let turned = now_in_hand.rotation.angle_to(&in_hand.rotation);
                if !self.slipped && (moved > SLIP_M || turned > SLIP_RAD) {
                    self.slipped = true;
                    self.events.push(Event::Slipped { body: name(t) });
                }
            }
            (Some((t, _)), _) => {
                // Let go: dropped unless the fingers were opening.
                let opening_m_s: f64 = index.finger_dof.iter().map(|&d| data.qvel()[d]).sum();
                if opening_m_s < RELEASING_M_S {
                    self.events.push(Event::Dropped { body: name(t) });
                }
                self.objects[t].still = 0;
                self.objects[t].rest = None;
                self.held = None;
            }
            (None, None) => {}
        }
    }

    /// Objects at rest, pushed away or knocked over.
    fn observe_resting(&mut self, data: &SceneData, index: &SceneIndex, world: &World) {
        let held = self.held.map(|(t, _)| t);
        for (t, tracked) in self.objects.iter_mut().enumerate() {
            let body = &world.bodies[tracked.world];
            let object = &index.objects[tracked.object];
            let v = &data.qvel()[object.dof..object.dof + 6];
            let still = v.iter().all(|x| x.abs() < 0.01);
            let upright = body.pose.rotation * Vector3::z();
            let was = tracked.rest.map_or(upright, |r| r.rotation * Vector3::z());
            if !tracked.toppled && upright.angle(&was) > TOPPLED_RAD {
                tracked.toppled = true;
                self.events.push(Event::Toppled {
                    body: body.name.clone(),
                });
            }
            if Some(t) == held {
                continue;
            }
            tracked.still = if still { tracked.still + 1 } else { 0 };
            let Some(rest) = tracked.rest else {
                if tracked.still >= SETTLE_SNAPSHOTS {
                    tracked.rest = Some(body.pose);
                }
                continue;
            };
            let moved = (body.pose.translation.vector - rest.translation.vector)
                .xy()
                .norm();
            if !tracked.pushed && moved > PUSHED_M && tracked.still > 0 {
                tracked.pushed = true;
                self.events.push(Event::Pushed {
                    body: body.name.clone(),
                });
            }
        }
    }
}

impl Facts for WorldFacts {
    fn held(&self) -> Option<usize> {
        self.held.map(|(t, _)| self.objects[t].world)
    }

    fn is_pressed(&self, body: usize) -> bool {
        self.pressed.get(body).copied().unwrap_or(false)
    }

    fn erased_fraction(&self, _world: &World, body: usize) -> f64 {
        match self.smudge {
            Some((k, cells)) if k == body && cells > 0 => {
                f64::from(self.erased.count_ones()) / cells as f64
            }
            _ => 0.0,
        }
    }
}
