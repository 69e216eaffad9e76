//! The six tasks of the trials: their demonstration scenes, how a scene is randomised for a
//! trial, and each task's own check of success (judged on the world, never seen by perception).
//!
//! Layouts are in the world frame: the table top is z = 0, the robot base stands at
//! `ROBOT_BASE` (x toward the objects, 12 cm below the table top); objects lie around 0.5 m
//! in front of it.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::rngs::SmallRng;
use rand::Rng;

use crate::physics::Facts;
use crate::shape::Shape;
use crate::world::{Body, BodyKind, Part, Surface, World};

/// Where the robot base (`O`) stands in the world: 0.5 m behind the layouts' centre and
/// 0.12 m below the table top, as a Panda on its own stand beside the table. Level with the
/// table, the low picks nearest the base (0.32 m out, 2 cm up) fold the arm until its forearm
/// is vertical: joint 6 within 0.03 rad of π, the wrist singularity (with the elbow held, as
/// the robot's Cartesian generator holds it), where joint 5 passes its 15 rad/s² at a TCP
/// acceleration of 1.2 m/s². From 0.12 m below, every pick the trials randomise lies where
/// joint 6 stays below 2.7 rad and the position Jacobian's condition below 20.
pub const ROBOT_BASE: Vector3<f64> = Vector3::new(-0.5, 0.0, -0.12);

/// Blocks count as stacked within this horizontal offset (m).
pub const STACK_TOLERANCE_M: f64 = 0.01;
/// A smudge counts as wiped when this fraction of it is erased.
pub const WIPED_FRACTION: f64 = 0.9;

/// A task of the trials.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Task {
    /// Stack three blocks: green on red, blue on green (4 subtasks).
    StackBlocks,
    /// Sort a red and a yellow strawberry into the buckets of their colours (4).
    SortFruits,
    /// Put the cup on the coaster, then the tea bag into the cup (4).
    Tea,
    /// Pick the eraser and wipe the smudge off the board (2).
    Wipe,
    /// Press the button (1).
    PressButton,
    /// Pick up the screwdriver (1).
    PickScrewdriver,
}

/// A trial's verdict.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// Whether the task's check passed.
    pub success: bool,
    /// What the check measured, in words.
    pub detail: String,
}

impl Task {
    /// Every task.
    pub const ALL: [Task; 6] = [
        Task::StackBlocks,
        Task::SortFruits,
        Task::Tea,
        Task::Wipe,
        Task::PressButton,
        Task::PickScrewdriver,
    ];

    /// The name the CLI uses.
    pub fn name(self) -> &'static str {
        match self {
            Task::StackBlocks => "stack_blocks",
            Task::SortFruits => "sort_fruits",
            Task::Tea => "tea",
            Task::Wipe => "wipe",
            Task::PressButton => "press_button",
            Task::PickScrewdriver => "pick_screwdriver",
        }
    }

    /// The task called `name`.
    pub fn from_name(name: &str) -> Option<Task> {
        Task::ALL.into_iter().find(|t| t.name() == name)
    }

    /// How many subtasks its demonstration has.
    pub fn subtasks(self) -> usize {
        match self {
            Task::StackBlocks | Task::SortFruits | Task::Tea => 4,
            Task::Wipe => 2,
            Task::PressButton | Task::PickScrewdriver => 1,
        }
    }

    /// The scene as it was demonstrated.
    pub fn scene(self) -> World {
        let mut world = World::table(Surface::Checker {
            a: [156, 142, 118],
            b: [144, 130, 106],
            size_m: 0.06,
        });
        world.bodies = match self {
            Task::StackBlocks => vec![
                block("red_block", [200, 40, 40], 0.0, -0.1, 0.2),
                block("green_block", [40, 170, 60], 0.05, 0.08, -0.3),
                block("blue_block", [40, 60, 200], -0.08, 0.12, 0.5),
            ],
            Task::SortFruits => vec![
                strawberry("red_strawberry", [210, 30, 40], 0.0, 0.05),
                strawberry("yellow_strawberry", [230, 200, 40], -0.06, -0.05),
                bucket("red_bucket", [170, 40, 40], 0.1, -0.15),
                bucket("yellow_bucket", [200, 180, 40], 0.1, 0.15),
            ],
            Task::Tea => vec![
                cup("cup", 0.0, -0.12),
                coaster("coaster", 0.08, 0.1),
                tea_bag("tea_bag", -0.08, 0.05),
            ],
            Task::Wipe => vec![eraser("eraser", -0.08, -0.12), smudge("smudge", 0.05, 0.05)],
            Task::PressButton => vec![button("button", 0.0, 0.0)],
            Task::PickScrewdriver => vec![screwdriver("screwdriver", 0.0, 0.0, 0.4)],
        };
        world
    }

    /// The task's own check on the world after a trial.
    ///
    /// Long because it is one match over the six tasks, each arm the task's own success rule
    /// written out in full (which body over which, the tolerances).
    pub fn check(self, world: &World, physics: &dyn Facts) -> Verdict {
        let body = |name: &str| {
            world
                .body_index(name)
                .unwrap_or_else(|| panic!("{} scene has no {name}", self.name()))
        };
        let pos = |name: &str| world.bodies[body(name)].pose.translation.vector;
        match self {
            Task::StackBlocks => {
                let (r, g, b) = (pos("red_block"), pos("green_block"), pos("blue_block"));
                let side = 2.0 * BLOCK_HALF_M;
                let on = |upper: &Vector3<f64>, lower: &Vector3<f64>| {
                    (upper.xy() - lower.xy()).norm() <= STACK_TOLERANCE_M
                        && (upper.z - lower.z - side).abs() < 0.005
                };
                verdict(
                    on(&g, &r) && on(&b, &g),
                    format!(
                        "green over red {:.1} mm, blue over green {:.1} mm (≤ {:.0} mm), heights {:.3} / {:.3} / {:.3} m",
                        (g.xy() - r.xy()).norm() * 1e3,
                        (b.xy() - g.xy()).norm() * 1e3,
                        STACK_TOLERANCE_M * 1e3,
                        r.z,
                        g.z,
                        b.z
                    ),
                )
            }
            Task::SortFruits => {
                let inside = |fruit: &str, bucket: &str| {
                    let (f, b) = (pos(fruit), pos(bucket));
                    (f.x - b.x).abs() < BUCKET_INNER_HALF_M
                        && (f.y - b.y).abs() < BUCKET_INNER_HALF_M
                        && f.z < b.z + BUCKET_WALL_HEIGHT_M
                };
                let red = inside("red_strawberry", "red_bucket");
                let yellow = inside("yellow_strawberry", "yellow_bucket");
                verdict(
                    red && yellow,
                    format!("red strawberry in its bucket: {red}; yellow: {yellow}"),
                )
            }
            Task::Tea => {
                let (cup, coaster, bag) = (pos("cup"), pos("coaster"), pos("tea_bag"));
                let on_coaster = (cup.xy() - coaster.xy()).norm()
                    < COASTER_RADIUS_M - CUP_RADIUS_M / 2.0
                    && cup.z < COASTER_HEIGHT_M + 0.005;
                let in_cup = (bag.xy() - cup.xy()).norm() < CUP_RADIUS_M - 0.01
                    && bag.z < cup.z + CUP_HEIGHT_M;
                verdict(
                    on_coaster && in_cup,
                    format!(
                        "cup {:.1} mm from the coaster's centre (on it: {on_coaster}); bag {:.1} mm \
                         from the cup's axis, {:.1} mm below its rim (in the cup: {in_cup})",
                        (cup.xy() - coaster.xy()).norm() * 1e3,
                        (bag.xy() - cup.xy()).norm() * 1e3,
                        (cup.z + CUP_HEIGHT_M - bag.z) * 1e3
                    ),
                )
            }
            Task::Wipe => {
                let erased = physics.erased_fraction(world, body("smudge"));
                verdict(
                    erased >= WIPED_FRACTION,
                    format!(
                        "{:.0} % of the smudge erased (≥ {:.0} %)",
                        erased * 100.0,
                        WIPED_FRACTION * 100.0
                    ),
                )
            }
            Task::PressButton => {
                let pressed = physics.is_pressed(body("button"));
                verdict(pressed, format!("button pressed: {pressed}"))
            }
            Task::PickScrewdriver => {
                let k = body("screwdriver");
                let held = physics.held() == Some(k);
                let height = world.bodies[k].pose.translation.z;
                verdict(
                    held && height > 0.05,
                    format!("held: {held}, {:.0} mm above the table", height * 1e3),
                )
            }
        }
    }
}

fn verdict(success: bool, detail: String) -> Verdict {
    Verdict { success, detail }
}

/// How far a trial moves each body from where the demonstration had it (m, in x and y).
pub const TRIAL_SHIFT_M: f64 = 0.10;
/// How far a trial turns each body about its vertical axis (degrees, either way).
pub const TRIAL_YAW_DEG: f64 = 30.0;

/// A trial's scene for `task`: its demonstration scene randomised by [`TRIAL_SHIFT_M`] and
/// [`TRIAL_YAW_DEG`] ([`randomise`]).
pub fn trial_scene(task: Task, rng: &mut SmallRng) -> World {
    randomise(
        &task.scene(),
        TRIAL_SHIFT_M,
        TRIAL_YAW_DEG.to_radians(),
        rng,
    )
}

/// A trial's scene: every body of `demo` moved by up to `shift_m` in x and y and turned by up
/// to `yaw_rad` about its vertical axis, with no two bodies' footprints overlapping.
pub fn randomise(demo: &World, shift_m: f64, yaw_rad: f64, rng: &mut SmallRng) -> World {
    const ATTEMPTS: usize = 200;
    let mut world = demo.clone();
    for k in 0..world.bodies.len() {
        let original = demo.bodies[k].pose;
        for _ in 0..ATTEMPTS {
            let dx = rng.random_range(-shift_m..=shift_m);
            let dy = rng.random_range(-shift_m..=shift_m);
            let yaw = rng.random_range(-yaw_rad..=yaw_rad);
            world.bodies[k].pose = Isometry3::from_parts(
                Translation3::from(original.translation.vector + Vector3::new(dx, dy, 0.0)),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * original.rotation,
            );
            if (0..k).all(|j| apart(&world.bodies[j], &world.bodies[k])) {
                break;
            }
            world.bodies[k].pose = original;
        }
    }
    world
}

/// Whether two bodies' footprints (bounding circles in xy, with 1 cm clearance) are apart.
fn apart(a: &Body, b: &Body) -> bool {
    let radius = |body: &Body| {
        body.parts
            .iter()
            .map(|p| {
                (body.pose * p.offset)
                    .translation
                    .vector
                    .xy()
                    .metric_distance(&body.pose.translation.vector.xy())
                    + p.shape.bounding_radius()
            })
            .fold(0.0, f64::max)
    };
    let d = (a.pose.translation.vector.xy() - b.pose.translation.vector.xy()).norm();
    d > radius(a) + radius(b) + 0.01
}

const BLOCK_HALF_M: f64 = 0.025;
const BUCKET_INNER_HALF_M: f64 = 0.05;
const BUCKET_WALL_HEIGHT_M: f64 = 0.08;
const CUP_RADIUS_M: f64 = 0.035;
const CUP_HEIGHT_M: f64 = 0.09;
const COASTER_RADIUS_M: f64 = 0.055;
const COASTER_HEIGHT_M: f64 = 0.006;

fn placed(x: f64, y: f64, z: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    )
}

fn part(shape: Shape, offset: Isometry3<f64>, color: [u8; 3]) -> Part {
    Part {
        shape,
        offset,
        surface: Surface::Solid(color),
    }
}

fn block(name: &str, color: [u8; 3], x: f64, y: f64, yaw: f64) -> Body {
    Body::single(
        name,
        Shape::Cuboid {
            half: Vector3::repeat(BLOCK_HALF_M),
        },
        Surface::Solid(color),
        placed(x, y, BLOCK_HALF_M, yaw),
    )
}

fn strawberry(name: &str, color: [u8; 3], x: f64, y: f64) -> Body {
    Body {
        name: name.into(),
        kind: BodyKind::Movable,
        pose: placed(x, y, 0.0, 0.0),
        parts: vec![
            part(
                Shape::Ellipsoid {
                    radii: Vector3::new(0.016, 0.016, 0.021),
                },
                Isometry3::translation(0.0, 0.0, 0.021),
                color,
            ),
            part(
                Shape::Cylinder {
                    radius: 0.008,
                    half_height: 0.003,
                },
                Isometry3::translation(0.0, 0.0, 0.043),
                [40, 140, 40],
            ),
        ],
    }
}

/// An open box: a floor and four walls (the physics settles things on the floor).
fn open_box(name: &str, color: [u8; 3], x: f64, y: f64, inner_half: f64, wall_height: f64) -> Body {
    let t = 0.005;
    let wall = |dx: f64, dy: f64, hx: f64, hy: f64| {
        part(
            Shape::Cuboid {
                half: Vector3::new(hx, hy, wall_height / 2.0),
            },
            Isometry3::translation(dx, dy, wall_height / 2.0),
            color,
        )
    };
    let outer = inner_half + t;
    Body {
        name: name.into(),
        kind: BodyKind::Fixed,
        pose: placed(x, y, 0.0, 0.0),
        parts: vec![
            part(
                Shape::Cuboid {
                    half: Vector3::new(outer, outer, t / 2.0),
                },
                Isometry3::translation(0.0, 0.0, t / 2.0),
                color,
            ),
            wall(outer - t / 2.0, 0.0, t / 2.0, outer),
            wall(-outer + t / 2.0, 0.0, t / 2.0, outer),
            wall(0.0, outer - t / 2.0, outer, t / 2.0),
            wall(0.0, -outer + t / 2.0, outer, t / 2.0),
        ],
    }
}

fn bucket(name: &str, color: [u8; 3], x: f64, y: f64) -> Body {
    open_box(name, color, x, y, BUCKET_INNER_HALF_M, BUCKET_WALL_HEIGHT_M)
}

/// A cup: a floor and eight wall staves around it (a cylinder shell from primitives).
fn cup(name: &str, x: f64, y: f64) -> Body {
    let color = [235, 235, 240];
    let mut parts = vec![part(
        Shape::Cylinder {
            radius: CUP_RADIUS_M,
            half_height: 0.003,
        },
        Isometry3::translation(0.0, 0.0, 0.003),
        color,
    )];
    let staves = 8;
    let half_width = CUP_RADIUS_M * (std::f64::consts::PI / staves as f64).tan();
    for i in 0..staves {
        let a = i as f64 * std::f64::consts::TAU / staves as f64;
        parts.push(part(
            Shape::Cuboid {
                half: Vector3::new(0.003, half_width, CUP_HEIGHT_M / 2.0),
            },
            Isometry3::from_parts(
                Translation3::new(
                    CUP_RADIUS_M * a.cos(),
                    CUP_RADIUS_M * a.sin(),
                    CUP_HEIGHT_M / 2.0,
                ),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a),
            ),
            color,
        ));
    }
    Body {
        name: name.into(),
        kind: BodyKind::Movable,
        pose: placed(x, y, 0.0, 0.0),
        parts,
    }
}

fn coaster(name: &str, x: f64, y: f64) -> Body {
    let mut b = Body::single(
        name,
        Shape::Cylinder {
            radius: COASTER_RADIUS_M,
            half_height: COASTER_HEIGHT_M / 2.0,
        },
        Surface::Checker {
            a: [120, 70, 40],
            b: [100, 55, 30],
            size_m: 0.015,
        },
        placed(x, y, COASTER_HEIGHT_M / 2.0, 0.0),
    );
    b.kind = BodyKind::Fixed;
    b
}

/// A tea bag, rigid: 42 × 28 × 12 mm, so that it drops into the cup flat at any turn, for
/// every size the MuJoCo world draws (×0.95–1.05 each) and within 3 mm of the cup's axis:
/// its corners' radius 25.2 mm (×1.05: 26.5) against the cup's inner 32 mm (×0.95: 30.4). A
/// 50 × 36 mm bag (30.8 mm) wedged in the cup's mouth wherever the drawn bag was more than
/// 1.039 × the drawn cup's size (MuJoCo tea trials; a real bag would squash in).
fn tea_bag(name: &str, x: f64, y: f64) -> Body {
    Body::single(
        name,
        Shape::Cuboid {
            half: Vector3::new(0.021, 0.014, 0.006),
        },
        Surface::Solid([225, 215, 180]),
        placed(x, y, 0.006, 0.3),
    )
}

fn eraser(name: &str, x: f64, y: f64) -> Body {
    Body::single(
        name,
        Shape::Cuboid {
            half: Vector3::new(0.03, 0.015, 0.015),
        },
        Surface::Solid([60, 90, 200]),
        placed(x, y, 0.015, 0.0),
    )
}

/// A 12 cm square smudge of 8 × 8 cells on the table.
fn smudge(name: &str, x: f64, y: f64) -> Body {
    let (n, cell) = (8, 0.015);
    let parts = (0..n * n)
        .map(|k| {
            let (i, j) = ((k / n) as f64, (k % n) as f64);
            let offset = (n as f64 - 1.0) / 2.0;
            part(
                Shape::Cuboid {
                    half: Vector3::new(cell / 2.0, cell / 2.0, 0.0005),
                },
                Isometry3::translation((i - offset) * cell, (j - offset) * cell, 0.0005),
                [45, 45, 50],
            )
        })
        .collect();
    Body {
        name: name.into(),
        kind: BodyKind::Smudge,
        pose: placed(x, y, 0.0, 0.0),
        parts,
    }
}

fn button(name: &str, x: f64, y: f64) -> Body {
    Body {
        name: name.into(),
        kind: BodyKind::Button { travel_m: 0.006 },
        pose: placed(x, y, 0.0, 0.0),
        parts: vec![
            part(
                Shape::Cuboid {
                    half: Vector3::new(0.04, 0.04, 0.015),
                },
                Isometry3::translation(0.0, 0.0, 0.015),
                [70, 70, 75],
            ),
            part(
                Shape::Cylinder {
                    radius: 0.018,
                    half_height: 0.006,
                },
                Isometry3::translation(0.0, 0.0, 0.036),
                [220, 30, 30],
            ),
        ],
    }
}

fn screwdriver(name: &str, x: f64, y: f64, yaw: f64) -> Body {
    let along_x = |dx: f64| {
        Isometry3::from_parts(
            Translation3::new(dx, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2),
        )
    };
    Body {
        name: name.into(),
        kind: BodyKind::Movable,
        pose: placed(x, y, 0.013, yaw),
        parts: vec![
            part(
                Shape::Capsule {
                    radius: 0.013,
                    half_length: 0.035,
                },
                along_x(0.0),
                [230, 170, 20],
            ),
            part(
                Shape::Cylinder {
                    radius: 0.003,
                    half_height: 0.045,
                },
                along_x(0.09),
                [170, 170, 180],
            ),
        ],
    }
}
