//! A task's solution as hand key poses, planned from the world's ground truth: the teacher's
//! skeleton (the teacher adds a human's imperfection and records it), and the proof that each
//! task's scene, physics and check fit together.
//!
//! Grasps come from above with the fingers closing across the body's own y axis; places
//! release the held body 1 cm above the support, its centre over the target's; a press goes a
//! little past the button's travel; a wipe sweeps the held eraser over the smudge in
//! overlapping strokes. Where the hand hovers, where it takes an object and how it turns on the
//! way are the [`Manner`]'s choices: nominal for the skeleton, a person's for the teacher.

use nalgebra::{
    Isometry3, Matrix3, Rotation2, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3,
};

use osil_shared::kinematics::Q_MAX;

use crate::manner::Manner;
use crate::physics::{bounds, grasp_width, Hand};
use crate::tasks::{Task, ROBOT_BASE};
use crate::world::{BodyKind, World};

/// The Franka hand's full opening (m).
pub const OPEN_WIDTH_M: f64 = 0.08;
/// How much tighter than the object the fingers are commanded (m): the grasp squeezes.
const SQUEEZE_M: f64 = 0.004;
/// Drop height above the support at release (m).
const DROP_M: f64 = 0.01;
/// A side approach comes in this much higher than the hover and settles onto it (m).
const SIDE_APPROACH_RISE_M: f64 = 0.01;

/// The hand's yaws (world, unwrapped as the hand turns) the Panda's wrist reaches over the
/// whole scene, `margin` inside its limits (joint 7, ±2.8973 rad): a grasp is carried to
/// other bodies, so its yaw must be reachable from each of them. Pointing down with the elbow
/// held at 0, joint 7 ≈ π/4 + joint 1 − yaw (exact where joint 5 is 0, which it nearly is over
/// the table), and joint 1 heads for the hand.
fn wrist_reaches(world: &World, margin: f64) -> std::ops::RangeInclusive<f64> {
    let headings = world.bodies.iter().map(|b| {
        let from_base = b.pose.translation.vector - ROBOT_BASE;
        from_base.y.atan2(from_base.x)
    });
    let (low, high) = headings.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), h| {
        (lo.min(h), hi.max(h))
    });
    let half = Q_MAX[6] - margin;
    let quarter = std::f64::consts::FRAC_PI_4;
    (quarter + high - half)..=(quarter + low + half)
}

/// The hand the teacher's script plans for, as the world it acts in sees it: how far the
/// fingers reach past the tool-centre point (the point between the fingertips the poses put)
/// — where the hand meets a button's cap or the table —, how much room each finger needs
/// beside an object it closes on, and how deep a held tool is pressed into what it wipes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandModel {
    /// How far below the TCP the fingertips end, pointing down (m).
    pub fingertips_below_tcp_m: f64,
    /// Room each open finger needs beside an object to come down around it (m): a body
    /// wider than the open hand less twice this is taken by its rim instead, and a release
    /// over a rim keeps the fingers this far above it.
    pub finger_clearance_m: f64,
    /// How far below the surface it wipes a held tool's bottom is driven (m): a soft tool
    /// pressed on, not skimming it.
    pub wipe_press_m: f64,
    /// How far apart the wiping strokes lie, in the tool's narrower half-widths (below 2 they
    /// overlap).
    pub stroke_spacing: f64,
    /// Slack the demonstration keeps from either end of the Panda's wrist travel (rad). Only
    /// the demonstration is kept in range: a trial that turns an object past what the wrist
    /// reaches meets the robot's joint-limit reflex, as it would on the arm.
    pub wrist_margin_rad: f64,
}

impl HandModel {
    /// osil-sim's hand: the fingertips end at the TCP, nothing they pass is in their way, and
    /// a tool wipes what it touches.
    pub const OSIL_SIM: HandModel = HandModel {
        fingertips_below_tcp_m: 0.0,
        finger_clearance_m: 0.0,
        wipe_press_m: 0.0,
        stroke_spacing: 1.2,
        wrist_margin_rad: 0.2,
    };
}

/// How far below its rim a body too wide for the hand is gripped (the TCP's depth, m).
const RIM_GRIP_DEPTH_M: f64 = 0.012;

/// One key pose of the hand.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeyPose {
    /// Fingertip position (world, m).
    pub tip: Vector3<f64>,
    /// Rotation of the hand about the vertical (rad); the hand points down.
    pub yaw: f64,
    /// Finger opening (m).
    pub width_m: f64,
    /// The subtask it belongs to (0-based).
    pub subtask: usize,
    /// Whether it belongs to the subtask's execution phase (the final approach to the
    /// interaction and what follows), not its alignment phase.
    pub execute: bool,
    /// How long the hand stays here before it moves on (s).
    pub hold_s: f64,
}

/// A task's solution: key poses, and each subtask's target body.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// The key poses, from the start pose on.
    pub poses: Vec<KeyPose>,
    /// Per subtask, the body it interacts with (picked, placed on, pressed, wiped).
    pub targets: Vec<Target>,
}

/// A subtask's target as the script planned around it.
#[derive(Debug, Clone, PartialEq)]
pub struct Target {
    /// The body's name.
    pub name: String,
    /// Where the script took its centre to be (world xy, its bounding box's middle): where it
    /// lay, or where an earlier subtask released it. A world whose bodies land elsewhere than
    /// released (physics) finds the subtask's poses this far off.
    pub centre: Vector2<f64>,
}

impl KeyPose {
    /// The hand this key pose describes.
    pub fn hand(&self) -> Hand {
        Hand {
            tcp: tcp_pose(&self.tip, self.yaw),
            width_m: self.width_m,
        }
    }
}

/// The TCP pose pointing down with its tip at `tip`, turned by `yaw` about the vertical.
pub fn tcp_pose(tip: &Vector3<f64>, yaw: f64) -> Isometry3<f64> {
    let down =
        Rotation3::from_matrix_unchecked(Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0)));
    Isometry3::from_parts(
        Translation3::from(*tip),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
            * UnitQuaternion::from_rotation_matrix(&down),
    )
}

/// Key poses that solve `task` in `world` (ground truth) with a hand of `hand`, starting
/// from `start`, performed in `manner`.
pub fn solution(
    task: Task,
    world: &World,
    start: &KeyPose,
    manner: &mut Manner,
    hand: HandModel,
) -> Solution {
    let mut plan = Planner {
        world,
        manner,
        hand,
        poses: vec![*start],
        targets: Vec::new(),
        released: vec![None; world.bodies.len()],
        held: Grip::default(),
    };
    let idx = |name: &str| {
        world
            .body_index(name)
            .expect("the task's scene has its bodies")
    };
    match task {
        Task::StackBlocks => {
            plan.pick(0, idx("green_block"));
            plan.place_on(1, idx("red_block"), 0.0);
            // The green block sits on the red one now: 5 cm higher than it was.
            plan.pick(2, idx("blue_block"));
            plan.place_on(3, idx("red_block"), 0.05);
            plan.retarget(3, idx("green_block"));
        }
        Task::SortFruits => {
            plan.pick(0, idx("red_strawberry"));
            plan.place_into(1, idx("red_bucket"));
            plan.pick(2, idx("yellow_strawberry"));
            plan.place_into(3, idx("yellow_bucket"));
        }
        Task::Tea => {
            plan.pick(0, idx("cup"));
            plan.place_on(1, idx("coaster"), 0.0);
            plan.pick(2, idx("tea_bag"));
            plan.place_into_moved(3, idx("cup"), idx("coaster"));
        }
        Task::Wipe => {
            plan.pick(0, idx("eraser"));
            plan.wipe(1, idx("smudge"));
        }
        Task::PressButton => plan.press(0, idx("button")),
        Task::PickScrewdriver => plan.pick(0, idx("screwdriver")),
    }
    Solution {
        poses: plan.poses,
        targets: plan.targets,
    }
}

struct Planner<'w, 'm> {
    world: &'w World,
    manner: &'m mut Manner,
    hand: HandModel,
    poses: Vec<KeyPose>,
    targets: Vec<Target>,
    held: Grip,
    /// Per body, where the plan released it (its centre, world xy).
    released: Vec<Option<Vector2<f64>>>,
}

/// Where the held body sits in the hand.
#[derive(Debug, Clone, Copy, Default)]
struct Grip {
    /// The body.
    body: Option<usize>,
    /// Its centre from the fingertips, horizontally, in the hand's yaw frame (m).
    center_in_hand: Vector2<f64>,
    /// The fingertips' height above its bottom (m).
    drop_m: f64,
    /// Its half-sides along its own x and y axes (m).
    half_xy: Vector2<f64>,
}

impl Grip {
    /// The fingertips' horizontal position that puts the held body's centre at `center`, the
    /// hand at `yaw`.
    fn tip_for(&self, center: Vector2<f64>, yaw: f64) -> Vector2<f64> {
        center - Rotation2::new(yaw) * self.center_in_hand
    }
}

impl Planner<'_, '_> {
    fn last(&self) -> KeyPose {
        *self.poses.last().expect("the plan starts from a pose")
    }

    /// Adds a key pose.
    fn go(&mut self, subtask: usize, tip: Vector3<f64>, yaw: f64, width_m: f64, execute: bool) {
        self.poses.push(KeyPose {
            tip,
            yaw,
            width_m,
            subtask,
            execute,
            hold_s: 0.0,
        });
    }

    /// Ends an alignment phase over `hover` (the manner's hover offset added), turned to `yaw`:
    /// from the side (the manner's choice) or straight in, then held for the manner's dwell.
    fn hover(&mut self, subtask: usize, hover: Vector3<f64>, yaw: f64, width_m: f64) {
        let offset = self.manner.hover_offset();
        let hover = hover + Vector3::new(offset.x, offset.y, 0.0);
        let side = self.manner.side_approach();
        if side != Vector2::zeros() {
            let from = self.last();
            let side = Vector3::new(
                hover.x + side.x,
                hover.y + side.y,
                hover.z + SIDE_APPROACH_RISE_M,
            );
            self.go(subtask, side, (from.yaw + yaw) / 2.0, width_m, false);
        }
        self.go(subtask, hover, yaw, width_m, false);
        let dwell = self.manner.dwell_s();
        if let Some(last) = self.poses.last_mut() {
            last.hold_s = dwell;
        }
    }

    fn target(&mut self, body: usize) {
        let target = self.target_of(body);
        self.targets.push(target);
    }

    /// Names `body` as subtask `subtask`'s target (where the geometry came from another body:
    /// the green block stands on the red one by then).
    fn retarget(&mut self, subtask: usize, body: usize) {
        self.targets[subtask] = self.target_of(body);
    }

    /// `body` as a target now: where it lies, or where the plan released it.
    fn target_of(&self, body: usize) -> Target {
        Target {
            name: self.world.bodies[body].name.clone(),
            centre: self.released[body].unwrap_or_else(|| bounds(self.world, body).0.xy()),
        }
    }

    /// The yaws the wrist reaches over the whole scene, the hand's margin inside its limits.
    fn wrist_reaches(&self) -> std::ops::RangeInclusive<f64> {
        wrist_reaches(self.world, self.hand.wrist_margin_rad)
    }

    /// `yaw` turned by the manner's turn on the way, as far as the wrist reaches with its
    /// margin: a turn never takes the demonstration's wrist nearer its limit than a grasp may.
    fn turned(&mut self, yaw: f64) -> f64 {
        let turn = self.manner.turn();
        let reaches = self.wrist_reaches();
        let (low, high) = (reaches.start().min(yaw), reaches.end().max(yaw));
        (yaw + turn).clamp(low, high)
    }

    fn body_yaw(&self, body: usize) -> f64 {
        let (axis, angle) = self.world.bodies[body]
            .pose
            .rotation
            .axis_angle()
            .map_or((Vector3::z(), 0.0), |(a, t)| (a.into_inner(), t));
        angle * axis.z.signum()
    }

    /// Body `body`'s half-extents along its own x and y axes, about its origin.
    fn half_xy(&self, body: usize) -> Vector2<f64> {
        let rotation = self.world.bodies[body].pose.rotation;
        let half = |axis: Vector3<f64>| grasp_width(self.world, body, &(rotation * axis)) / 2.0;
        Vector2::new(half(Vector3::x()), half(Vector3::y()))
    }

    fn pick(&mut self, subtask: usize, body: usize) {
        let (center, half) = bounds(self.world, body);
        let body_yaw = self.body_yaw(body);
        let from = self.last();
        let yaw = self
            .manner
            .grasp_yaw(body_yaw, from.yaw, &self.wrist_reaches());
        let finger_axis = tcp_pose(&center, yaw).rotation * Vector3::y();
        let width = grasp_width(self.world, body, &finger_axis);
        let half_xy = self.half_xy(body);
        let contact = self
            .manner
            .contact_offset(&Vector3::new(half_xy.x, half_xy.y, half.z));
        let along = Rotation2::new(body_yaw) * Vector2::x();
        let offset = along * contact.x + finger_axis.xy() * contact.y;
        let (grasp, width) = if width + 2.0 * self.hand.finger_clearance_m > OPEN_WIDTH_M {
            self.rim(body, &finger_axis, contact.y)
        } else {
            (center + Vector3::new(offset.x, offset.y, contact.z), width)
        };
        let clearance = self.manner.clearance(half.xy().norm());
        let above = Vector3::new(grasp.x, grasp.y, center.z + half.z + clearance);
        self.target(body);
        let up = Vector3::new(from.tip.x, from.tip.y, above.z.max(from.tip.z));
        let closed = (width - SQUEEZE_M).max(0.0);
        self.go(subtask, up, from.yaw, OPEN_WIDTH_M, false);
        let late = self.turned(yaw);
        self.hover(subtask, above, late, OPEN_WIDTH_M);
        self.go(subtask, grasp, yaw, OPEN_WIDTH_M, true);
        self.go(subtask, grasp, yaw, closed, true);
        self.go(subtask, above, yaw, closed, true);
        self.held = Grip {
            body: Some(body),
            center_in_hand: Rotation2::new(-yaw) * (center - grasp).xy(),
            drop_m: grasp.z - (center.z - half.z),
            half_xy,
        };
    }

    /// Where to grip `body` — too wide for the open hand — by its rim: the fingers across its
    /// wall on the side toward the robot, the TCP [`RIM_GRIP_DEPTH_M`] below the rim, `across`
    /// off the wall's middle; returns the grip point and the wall's thickness there.
    fn rim(&self, body: usize, finger_axis: &Vector3<f64>, across: f64) -> (Vector3<f64>, f64) {
        let (center, half) = bounds(self.world, body);
        let b = &self.world.bodies[body];
        let toward_base = (ROBOT_BASE - center).xy();
        let side = if finger_axis.xy().dot(&toward_base) >= 0.0 {
            1.0
        } else {
            -1.0
        };
        let axis = finger_axis * side;
        // The wall: the part reaching farthest out on that side.
        let reach = |p: &crate::world::Part| {
            let pose = b.pose * p.offset;
            (pose.translation.vector - center).dot(&axis)
                + p.shape.half_extent_along(&(pose.rotation.inverse() * axis))
        };
        let wall = b
            .parts
            .iter()
            .max_by(|p, q| reach(p).total_cmp(&reach(q)))
            .expect("a body has parts");
        let pose = b.pose * wall.offset;
        let thickness = 2.0
            * wall
                .shape
                .half_extent_along(&(pose.rotation.inverse() * axis));
        let middle = reach(wall) - thickness / 2.0 + across;
        let grip = center + axis * middle;
        (
            Vector3::new(grip.x, grip.y, center.z + half.z - RIM_GRIP_DEPTH_M),
            thickness,
        )
    }

    /// Releases the held body over `target`'s centre, on its top (plus `extra_m` for what
    /// has been stacked on it since).
    fn place_on(&mut self, subtask: usize, target: usize, extra_m: f64) {
        self.target(target);
        let (center, half) = bounds(self.world, target);
        let top = center.z + half.z + extra_m;
        self.release_at(subtask, center.xy(), top, (top, half.xy().norm()));
    }

    /// Releases the held body into an open container (above its floor).
    fn place_into(&mut self, subtask: usize, container: usize) {
        self.target(container);
        let (center, half) = bounds(self.world, container);
        let floor = floor_top(self.world, container);
        let rim = (center.z + half.z, half.xy().norm());
        self.release_at(subtask, center.xy(), floor, rim);
    }

    /// Releases into `container`, which was placed on `support` earlier in the plan.
    fn place_into_moved(&mut self, subtask: usize, container: usize, support: usize) {
        self.target(container);
        let (on, on_half) = bounds(self.world, support);
        let (_, half) = bounds(self.world, container);
        let base = on.z + on_half.z;
        let rim = (base + 2.0 * half.z, half.xy().norm());
        self.release_at(
            subtask,
            on.xy(),
            base + floor_top(self.world, container),
            rim,
        );
    }

    /// Releases the held body with its centre over `center`, its bottom a drop above
    /// `support_top`, hovering first over the target whose top and reach are `target`.
    fn release_at(
        &mut self,
        subtask: usize,
        center: Vector2<f64>,
        support_top: f64,
        (top, radius): (f64, f64),
    ) {
        let from = self.last();
        let yaw = self.turned(from.yaw);
        let tip = self.held.tip_for(center, yaw);
        if let Some(body) = self.held.body {
            self.released[body] = Some(center);
        }
        let release = Vector3::new(
            tip.x,
            tip.y,
            (support_top + DROP_M + self.held.drop_m).max(self.above_rim(top)),
        );
        let hover = release.z.max(top + self.held.drop_m) + self.manner.clearance(radius);
        let above = Vector3::new(tip.x, tip.y, hover);
        self.hover(subtask, above, yaw, from.width_m);
        self.go(subtask, release, yaw, from.width_m, true);
        self.go(subtask, release, yaw, OPEN_WIDTH_M, true);
        self.go(subtask, above, yaw, OPEN_WIDTH_M, true);
    }

    /// The lowest the TCP may release over a target whose top is at `top`: where fingers
    /// that need room stay clear of its rim (a person drops a tea bag into a cup rather than
    /// reaching in with the hand); no bound for osil-sim's hand.
    fn above_rim(&self, top: f64) -> f64 {
        if self.hand.finger_clearance_m > 0.0 {
            top + self.hand.fingertips_below_tcp_m + self.hand.finger_clearance_m
        } else {
            f64::NEG_INFINITY
        }
    }

    fn press(&mut self, subtask: usize, button: usize) {
        let BodyKind::Button { travel_m } = self.world.bodies[button].kind else {
            return;
        };
        self.target(button);
        let (center, half) = bounds(self.world, button);
        let contact = self.manner.contact_offset(&half);
        let top = center.z + half.z;
        let from = self.last();
        let yaw = self.turned(from.yaw);
        let at = Vector2::new(center.x + contact.x, center.y + contact.y);
        let above = Vector3::new(at.x, at.y, top + self.manner.clearance(half.xy().norm()));
        // The fingertips go 3 mm past the button's travel.
        let pushed = Vector3::new(
            at.x,
            at.y,
            top - travel_m - 0.003 + self.hand.fingertips_below_tcp_m,
        );
        self.hover(subtask, above, yaw, 0.0);
        self.go(subtask, pushed, yaw, 0.0, true);
        self.go(subtask, above, yaw, 0.0, true);
    }

    /// Sweeps the held body over the smudge in strokes along x, the hand's stroke spacing (in
    /// the tool's narrower half-widths) apart.
    fn wipe(&mut self, subtask: usize, smudge: usize) {
        self.target(smudge);
        let (center, half) = bounds(self.world, smudge);
        let from = self.last();
        let contact = center.z + half.z + self.held.drop_m - self.hand.wipe_press_m;
        let tool_half = self.held.half_xy.min();
        let (x0, x1) = (center.x - half.x, center.x + half.x);
        let step = self.hand.stroke_spacing * tool_half;
        let strokes = ((2.0 * half.y) / step).ceil() as usize + 1;
        let y0 = center.y - half.y + tool_half * 0.5;
        let yaw = self.turned(from.yaw);
        let w = from.width_m;
        let clearance = self.manner.clearance(half.xy().norm());
        let grip = self.held;
        let at = |x: f64, y: f64, z: f64| {
            let tip = grip.tip_for(Vector2::new(x, y), yaw);
            Vector3::new(tip.x, tip.y, z)
        };
        // Align above the smudge's centre (the whole smudge in view), then start at a corner.
        self.hover(subtask, at(center.x, center.y, contact + clearance), yaw, w);
        self.go(subtask, at(x0, y0, contact + clearance), yaw, w, true);
        for k in 0..strokes {
            let y = y0 + k as f64 * step;
            let (a, b) = if k % 2 == 0 { (x0, x1) } else { (x1, x0) };
            self.go(subtask, at(a, y, contact), yaw, w, true);
            self.go(subtask, at(b, y, contact), yaw, w, true);
        }
        let end = self.last().tip;
        let up = Vector3::new(end.x, end.y, contact + clearance);
        self.go(subtask, up, yaw, w, true);
    }
}

/// Height of an open container's floor top above its base (its lowest part's top).
fn floor_top(world: &World, container: usize) -> f64 {
    let b = &world.bodies[container];
    b.parts
        .iter()
        .map(|p| {
            let pose = b.pose * p.offset;
            pose.translation.z
                + p.shape
                    .half_extent_along(&(pose.rotation.inverse() * Vector3::z()))
                - b.pose.translation.z
        })
        .fold(f64::INFINITY, f64::min)
}

/// The hand states along straight lines between key poses, at most `step_m` apart (widths and
/// yaw change linearly).
pub fn interpolate(poses: &[KeyPose], step_m: f64) -> Vec<KeyPose> {
    let mut out = Vec::new();
    for pair in poses.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        let distance = (b.tip - a.tip)
            .norm()
            .max((b.width_m - a.width_m).abs())
            .max((b.yaw - a.yaw).abs() * 0.05);
        let n = (distance / step_m).ceil().max(1.0) as usize;
        for i in 0..n {
            let s = i as f64 / n as f64;
            out.push(KeyPose {
                tip: a.tip + (b.tip - a.tip) * s,
                yaw: a.yaw + (b.yaw - a.yaw) * s,
                width_m: a.width_m + (b.width_m - a.width_m) * s,
                subtask: b.subtask,
                execute: b.execute,
                hold_s: 0.0,
            });
        }
    }
    out.extend(poses.last().copied());
    out
}

#[cfg(test)]
mod tests {
    use rand::rngs::SmallRng;
    use rand::SeedableRng;

    use super::*;
    use crate::tasks::{randomise, TRIAL_SHIFT_M, TRIAL_YAW_DEG};
    use crate::teacher::start_pose;

    /// Every yaw of a demonstration (grasps, the late turn of a hover, what a carried object
    /// is turned by) keeps the hand's margin from the wrist's limits, for many people on
    /// randomised scenes: the margin is what a trial's turned objects may use.
    #[test]
    fn no_key_pose_takes_the_wrist_past_its_margin() {
        let hand = HandModel {
            wrist_margin_rad: 0.75,
            ..HandModel::OSIL_SIM
        };
        let mut rng = SmallRng::seed_from_u64(3);
        for task in Task::ALL {
            for seed in 0..20 {
                let world = randomise(
                    &task.scene(),
                    TRIAL_SHIFT_M,
                    TRIAL_YAW_DEG.to_radians(),
                    &mut rng,
                );
                let reaches = wrist_reaches(&world, hand.wrist_margin_rad);
                let mut manner = Manner::person(seed);
                let plan = solution(task, &world, &start_pose(), &mut manner, hand);
                for pose in &plan.poses[1..] {
                    assert!(
                        reaches.contains(&pose.yaw),
                        "{} (person {seed}): yaw {:.3} outside {reaches:?}",
                        task.name(),
                        pose.yaw
                    );
                }
            }
        }
    }
}
