//! The teacher: performs a task's solution like a person guiding the arm — curved approaches,
//! pauses, changing speed, a little hand tremor — records it at camera rate in the demo format
//! through the simulated wrist camera, and writes the ground truth beside it
//! (`ground_truth.json`: subtask boundaries, keyframe candidates, target bodies) for judging
//! planners.

use std::path::Path;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use osil_shared::camera::CameraIntrinsics;
use osil_shared::demo_dir::{write_json, DemoFileError, DemoMeta, DEMO_VERSION};
use osil_shared::se3::isometry_to_rows;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use super::physics::Physics;
use super::render::{DepthModel, Renderer};
use super::script::{solution, tcp_pose, KeyPose, OPEN_WIDTH_M};
use super::tasks::{Task, Verdict, ROBOT_BASE};
use super::world::World;
use crate::recording::DemoWriter;

/// Frames per second of the recording (the D435's colour rate).
pub const FRAME_RATE_HZ: f64 = 30.0;
/// Where the teacher writes the target's mask (`<frame>.mask.png`) of every frame that shows
/// it from [`TRUTH_MASK_WINDOW_S`] before the end of an alignment phase to
/// [`TRUTH_MASK_AFTER_S`] after it, inside the demo directory: the keyframe candidates' and
/// those a planner may choose instead (its boundary may be off by a little).
pub const TRUTH_MASKS_DIR: &str = "truth_masks";
/// See [`TRUTH_MASKS_DIR`] (s).
pub const TRUTH_MASK_WINDOW_S: f64 = 2.0;
/// See [`TRUTH_MASKS_DIR`] (s).
pub const TRUTH_MASK_AFTER_S: f64 = 0.5;
/// Seconds before the end of an alignment phase in which keyframe candidates are sought.
const KEYFRAME_WINDOW_S: f64 = 1.0;
/// A keyframe shows its target this far from the image border at least (pixels).
const KEYFRAME_MARGIN_PX: u32 = 8;
/// … and with at least this many pixels.
const KEYFRAME_MIN_PIXELS: usize = 300;

/// Where the teacher starts (and trials start): the fingertips 0.42 m above the table, the
/// hand turned a quarter so the image's long side spans the table's width, the camera's
/// optical axis through the scene's centre — every object of every task in view.
pub const OVERVIEW_TIP: Vector3<f64> = Vector3::new(0.0, 0.087, 0.42);
/// The hand's turn about the vertical at the overview pose (rad).
pub const OVERVIEW_YAW: f64 = std::f64::consts::FRAC_PI_2;

/// The wrist camera's pose in the end-effector (TCP) frame: 9 cm back along the approach
/// axis, 6 cm to the side, tilted 16° toward the fingertips.
pub fn wrist_camera() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.06, 0.0, -0.09),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -16f64.to_radians()),
    )
}

/// The robot base in the world (`T_world_O`).
pub fn robot_base() -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(ROBOT_BASE), UnitQuaternion::identity())
}

/// One subtask as the teacher performed it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SubtaskTruth {
    /// "pick green_block", "place on red_block", …
    pub name: String,
    /// The body it interacts with.
    pub target: String,
    /// First frame of the subtask.
    pub start_frame: u64,
    /// First frame of its execution phase (the final approach to the interaction).
    pub execute_frame: u64,
    /// Last frame of the subtask.
    pub end_frame: u64,
    /// Frames late in the alignment phase that show the whole target (their masks are in
    /// [`TRUTH_MASKS_DIR`]).
    pub keyframe_candidates: Vec<u64>,
    /// The target's pose in the world during the alignment phase's last frame, row-major
    /// (for scoring alignments: the hand should stand to the target as it did then).
    pub target_pose: [[f64; 4]; 4],
}

/// `ground_truth.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundTruth {
    /// Schema version.
    pub version: u32,
    /// The task.
    pub task: String,
    /// Its subtasks in order.
    pub subtasks: Vec<SubtaskTruth>,
}

/// One sample of the performed motion.
#[derive(Debug, Clone, Copy)]
struct Sample {
    t_s: f64,
    pose: KeyPose,
}

/// Performs the key poses like a person: minimum-jerk segments at a speed drawn per segment,
/// sideways bulges on alignment moves, pauses, and tremor.
fn humanise(poses: &[KeyPose], rng: &mut SmallRng) -> Vec<Sample> {
    let dt = 1.0 / FRAME_RATE_HZ;
    let tremor: Vec<(f64, f64, usize)> = (0..9)
        .map(|k| {
            (
                rng.random_range(5.0..9.0),
                rng.random_range(0.0..std::f64::consts::TAU),
                k % 3,
            )
        })
        .collect();
    let shake = |t: f64| {
        let mut v = Vector3::zeros();
        for &(f, phase, axis) in &tremor {
            v[axis] += 0.0004 * (std::f64::consts::TAU * f * t + phase).sin();
        }
        v
    };
    let mut samples = Vec::new();
    let mut t = 0.0;
    for pair in poses.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        let distance = (b.tip - a.tip).norm();
        let speed = rng.random_range(0.10..0.22);
        let duration = (distance / speed)
            .max((b.width_m - a.width_m).abs() / 0.1 * 1.5)
            .max(0.25);
        let bulge = if !b.execute && distance > 0.05 {
            let side = Vector3::z().cross(&(b.tip - a.tip)).normalize();
            side * rng.random_range(-0.025..0.025)
        } else {
            Vector3::zeros()
        };
        let steps = (duration / dt).ceil() as usize;
        for i in 1..=steps {
            let tau = i as f64 / steps as f64;
            let s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
            let tip = a.tip + (b.tip - a.tip) * s + bulge * (std::f64::consts::PI * tau).sin();
            t += dt;
            samples.push(Sample {
                t_s: t,
                pose: KeyPose {
                    tip: tip + shake(t),
                    yaw: a.yaw + (b.yaw - a.yaw) * s,
                    width_m: a.width_m + (b.width_m - a.width_m) * s,
                    subtask: b.subtask,
                    execute: b.execute,
                },
            });
        }
        if rng.random::<f64>() < 0.25 {
            let pause = rng.random_range(0.2..0.7);
            let rest = *samples.last().map(|s| &s.pose).unwrap_or(&b);
            for _ in 0..(pause / dt) as usize {
                t += dt;
                samples.push(Sample {
                    t_s: t,
                    pose: KeyPose {
                        tip: rest.tip - shake(t - dt) + shake(t),
                        ..rest
                    },
                });
            }
        }
    }
    samples
}

/// Records `task` performed in `world` into `out` (a demo directory) with randomness from
/// `seed`; returns the ground truth it also writes to `out/ground_truth.json`, and the task's
/// verdict on the world the demonstration left behind.
pub fn demonstrate(
    task: Task,
    world: &World,
    out: &Path,
    seed: u64,
) -> Result<(GroundTruth, Verdict), DemoFileError> {
    let camera = CameraIntrinsics::d435_640x480();
    let t_ee_cam = wrist_camera();
    let base_inv = robot_base().inverse();
    let meta = DemoMeta {
        version: DEMO_VERSION,
        robot: "sim-panda".into(),
        camera: "sim-d435".into(),
        frame_rate_hz: FRAME_RATE_HZ,
        software: format!("osil {}", env!("CARGO_PKG_VERSION")),
        source: format!("teacher: {} (seed {seed})", task.name()),
    };
    let mut writer = DemoWriter::create(out, &camera, &t_ee_cam, &meta)?;
    let start = KeyPose {
        tip: OVERVIEW_TIP,
        yaw: OVERVIEW_YAW,
        width_m: OPEN_WIDTH_M,
        subtask: 0,
        execute: false,
    };
    let plan = solution(task, world, &start);
    let mut rng = SmallRng::seed_from_u64(seed);
    let samples = humanise(&plan.poses, &mut rng);
    let renderer = Renderer::new(&camera);
    let sensor = DepthModel::default();
    let mut world = world.clone();
    let mut physics = Physics::new(&world, &start.hand());
    // Frame i is sample i: the subtasks' boundaries are known before anything is rendered.
    let mut truth: Vec<SubtaskTruth> = plan
        .targets
        .iter()
        .enumerate()
        .map(|(k, target)| {
            let frames = || {
                samples
                    .iter()
                    .enumerate()
                    .filter(move |(_, s)| s.pose.subtask == k)
            };
            let first = |pred: &dyn Fn(&Sample) -> bool| {
                frames().find(|(_, s)| pred(s)).map_or(0, |(i, _)| i as u64)
            };
            SubtaskTruth {
                name: subtask_name(task, k, target),
                target: target.clone(),
                start_frame: first(&|_| true),
                execute_frame: first(&|s| s.pose.execute),
                end_frame: frames().next_back().map_or(0, |(i, _)| i as u64),
                keyframe_candidates: Vec::new(),
                target_pose: isometry_to_rows(&Isometry3::identity()),
            }
        })
        .collect();
    let masks = out.join(TRUTH_MASKS_DIR);
    std::fs::create_dir_all(&masks).map_err(|e| DemoFileError::new(&masks, e))?;
    let window = (KEYFRAME_WINDOW_S * FRAME_RATE_HZ) as u64;
    let mask_window = (TRUTH_MASK_WINDOW_S * FRAME_RATE_HZ) as u64;
    let mask_after = (TRUTH_MASK_AFTER_S * FRAME_RATE_HZ) as u64;
    for sample in &samples {
        let hand = sample.pose.hand();
        physics.step(&mut world, &hand);
        let t_world_tcp = tcp_pose(&sample.pose.tip, sample.pose.yaw);
        let view = renderer.render(
            &world,
            &(t_world_tcp * t_ee_cam),
            &sensor,
            seed ^ writer.frames(),
        );
        let index = writer.append(
            sample.t_s,
            &(base_inv * t_world_tcp),
            hand.width_m,
            &view.frame,
        )?;
        let s = &mut truth[sample.pose.subtask];
        if index + 1 == s.execute_frame {
            if let Some(body) = world.body_index(&s.target) {
                s.target_pose = isometry_to_rows(&world.bodies[body].pose);
            }
        }
        let aligning = |window: u64| index < s.execute_frame && index + window >= s.execute_frame;
        let near_the_end =
            index + mask_window >= s.execute_frame && index < s.execute_frame + mask_after;
        if let Some(body) = world.body_index(&s.target).filter(|_| near_the_end) {
            let mask = view.mask(body);
            if mask.count() > 0 {
                let path = masks.join(format!("{index}.mask.png"));
                mask.save(&path).map_err(|e| DemoFileError::new(&path, e))?;
            }
            if aligning(window) && fully_visible(&view.labels, body, &camera) {
                s.keyframe_candidates.push(index);
            }
        }
    }
    let truth = GroundTruth {
        version: DEMO_VERSION,
        task: task.name().into(),
        subtasks: truth,
    };
    write_json(&out.join("ground_truth.json"), &truth)?;
    Ok((truth, task.check(&world, &physics)))
}

fn subtask_name(task: Task, k: usize, target: &str) -> String {
    let verb = match (task, k % 2) {
        (Task::PressButton, _) => "press",
        (Task::Wipe, 1) => "wipe",
        (Task::StackBlocks | Task::Tea, 1) => "place on",
        (Task::SortFruits, 1) => "place into",
        _ => "pick",
    };
    let verb = if task == Task::Tea && k == 3 {
        "place into"
    } else {
        verb
    };
    format!("{verb} {target}")
}

/// Whether body `body` shows in the labels with enough pixels, none near the border.
fn fully_visible(labels: &[u16], body: usize, camera: &CameraIntrinsics) -> bool {
    let label = body as u16 + 1;
    let (w, h, m) = (camera.width, camera.height, KEYFRAME_MARGIN_PX);
    let mut count = 0;
    for (i, &l) in labels.iter().enumerate() {
        if l != label {
            continue;
        }
        let (u, v) = (i as u32 % w, i as u32 / w);
        if u < m || v < m || u >= w - m || v >= h - m {
            return false;
        }
        count += 1;
    }
    count >= KEYFRAME_MIN_PIXELS
}
