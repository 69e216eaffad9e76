//! The teacher: performs a task's solution like a person guiding the arm — in a manner of its
//! own each time ([`Manner::person`]: hover heights and offsets, wrist turns, grasp points,
//! side approaches, pace), with curved approaches, pauses, changing speed and a little hand
//! tremor — records it at camera rate in the demo format through the simulated wrist camera,
//! and writes the ground truth beside it (`ground_truth.json`: subtask boundaries, keyframe
//! candidates, target bodies) for judging planners.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Vector3};
use osil_shared::camera::CameraIntrinsics;
use osil_shared::demo::{write_json, DemoError, DemoMeta, DemoSink, DemoWriter, DEMO_VERSION};
use osil_shared::file_error::FileError;
use osil_shared::frame::{Mask, RgbdFrame};
use osil_shared::se3::isometry_to_rows;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::camera::{robot_base, wrist_camera};
use crate::manner::Manner;
use crate::physics::Physics;
use crate::render::{DepthModel, Renderer, View};
use crate::script::{solution, tcp_pose, HandModel, KeyPose, Target, OPEN_WIDTH_M};
use crate::tasks::{Task, Verdict};
use crate::world::World;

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
pub struct Sample {
    /// Time since the performance began (s).
    pub t_s: f64,
    /// The hand there.
    pub pose: KeyPose,
}

/// A task performed like a person, before anything is recorded: the hand's samples at the
/// camera's rate and each subtask's target.
#[derive(Debug, Clone)]
pub struct Performance {
    /// The hand's motion, one sample per frame period.
    pub samples: Vec<Sample>,
    /// Per subtask, the body it interacts with.
    pub targets: Vec<Target>,
}

/// The start of every performance (and of the trials): the overview pose, the hand open.
pub fn start_pose() -> KeyPose {
    KeyPose {
        tip: OVERVIEW_TIP,
        yaw: OVERVIEW_YAW,
        width_m: OPEN_WIDTH_M,
        subtask: 0,
        execute: false,
        hold_s: 0.0,
    }
}

/// The amplitude of a person's tremor at the TCP, per sinusoid (m; nine of them, 5–9 Hz, three
/// per axis): osil-sim's teacher moves the hand itself.
pub const TREMOR_M: f64 = 0.0004;

/// `task` in `world` performed like a person with a hand of `hand` and a tremor of
/// `tremor_m` (see [`TREMOR_M`]), with randomness from `seed` (the manner, the pace, the
/// tremor's phases): the ground truth's solution humanised.
pub fn performance(
    task: Task,
    world: &World,
    seed: u64,
    hand: HandModel,
    tremor_m: f64,
) -> Performance {
    let mut manner = Manner::person(seed);
    let plan = solution(task, world, &start_pose(), &mut manner, hand);
    let mut rng = SmallRng::seed_from_u64(seed);
    // A hand whose fingertips reach below the TCP keeps them TABLE_CLEARANCE_M above the table.
    let lowest = MIN_TIP_HEIGHT_M.max(hand.fingertips_below_tcp_m + TABLE_CLEARANCE_M);
    Performance {
        samples: humanise(&plan.poses, manner.tempo(), lowest, tremor_m, &mut rng),
        targets: plan.targets,
    }
}

/// The lowest a demonstrating hand takes the fingertips above the table (m).
pub const MIN_TIP_HEIGHT_M: f64 = 0.008;

/// How far above the table a physical hand's fingertips stay (m): a replay lands a millimetre
/// or so off the demonstration (the alignment's error, the arm's lag on the way down), and
/// fingertips driven into the table raise the robot's reflex. With 1.5 mm, four of 25 MuJoCo
/// tea trials pressed the fingers into the table under the flat tea bag.
pub const TABLE_CLEARANCE_M: f64 = 0.004;

/// Performs the key poses like a person: minimum-jerk segments at a speed drawn per segment
/// (at the person's `tempo`), sideways bulges on alignment moves, the key poses' holds and
/// pauses of its own, and tremor (`tremor_m` per sinusoid); the fingertips never go below
/// `lowest` (m).
///
/// Long because it is one pass over the key poses that adds every imperfection of a person's motion
/// in turn (pauses, speed per segment, bulges, tremor); split up, the shared sample state would
/// have to be threaded through each piece.
fn humanise(
    poses: &[KeyPose],
    tempo: f64,
    lowest: f64,
    tremor_m: f64,
    rng: &mut SmallRng,
) -> Vec<Sample> {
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
            v[axis] += tremor_m * (std::f64::consts::TAU * f * t + phase).sin();
        }
        v
    };
    let mut samples = Vec::new();
    let mut t = 0.0;
    for pair in poses.windows(2) {
        let (a, b) = (pair[0], pair[1]);
        let distance = (b.tip - a.tip).norm();
        let speed = rng.random_range(0.10..0.22) * tempo;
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
            let mut tip = tip + shake(t);
            // The fingers meet the table: a person's grip stops above it (a thin object is
            // taken a little above its middle), and so never leaves a workspace whose floor
            // lies at or below that height.
            tip.z = tip.z.max(lowest);
            samples.push(Sample {
                t_s: t,
                pose: KeyPose {
                    tip,
                    yaw: a.yaw + (b.yaw - a.yaw) * s,
                    width_m: a.width_m + (b.width_m - a.width_m) * s,
                    subtask: b.subtask,
                    execute: b.execute,
                    hold_s: 0.0,
                },
            });
        }
        let pause = if rng.random::<f64>() < 0.25 {
            rng.random_range(0.2..0.7)
        } else {
            0.0
        } + b.hold_s;
        if pause > 0.0 {
            let rest = *samples.last().map(|s| &s.pose).unwrap_or(&b);
            for _ in 0..(pause / dt) as usize {
                t += dt;
                samples.push(Sample {
                    t_s: t,
                    pose: KeyPose {
                        tip: {
                            let mut tip = rest.tip - shake(t - dt) + shake(t);
                            tip.z = tip.z.max(lowest);
                            tip
                        },
                        ..rest
                    },
                });
            }
        }
    }
    samples
}

/// Where the teacher's recording goes: the demonstration itself and, for judging planners,
/// the target's true mask in the frames near the end of each alignment phase.
pub trait TeacherSink: DemoSink {
    /// Keeps the target's true mask in frame `index`.
    fn truth_mask(&mut self, index: u64, mask: &Mask) -> Result<(), DemoError>;
}

/// A demo directory with the teacher's truth beside the recording: `truth_masks/` now,
/// `ground_truth.json` at the end ([`demonstrate`]).
pub struct TeacherDir {
    writer: DemoWriter,
    masks: PathBuf,
}

impl TeacherDir {
    /// Starts the recording of `task` (seed `seed`) in `out` with `hand_eye` as its
    /// calibration, refusing one already there.
    pub fn create(
        out: &Path,
        task: Task,
        seed: u64,
        hand_eye: &Isometry3<f64>,
    ) -> Result<Self, DemoError> {
        let meta = DemoMeta {
            version: DEMO_VERSION,
            robot: "sim-panda".into(),
            camera: "sim-d435".into(),
            frame_rate_hz: FRAME_RATE_HZ,
            software: format!("osil {}", env!("CARGO_PKG_VERSION")),
            source: format!("teacher: {} (seed {seed})", task.name()),
        };
        let writer = DemoWriter::create(out, &teacher_camera(), hand_eye, &meta)?;
        let masks = out.join(TRUTH_MASKS_DIR);
        std::fs::create_dir_all(&masks).map_err(|e| FileError::new(&masks, e))?;
        Ok(Self { writer, masks })
    }
}

impl DemoSink for TeacherDir {
    fn append(
        &mut self,
        t_s: f64,
        pose: &Isometry3<f64>,
        gripper_width_m: f64,
        frame: &RgbdFrame,
    ) -> Result<u64, DemoError> {
        self.writer.append(t_s, pose, gripper_width_m, frame)
    }
}

impl TeacherSink for TeacherDir {
    fn truth_mask(&mut self, index: u64, mask: &Mask) -> Result<(), DemoError> {
        Ok(mask.save(&self.masks.join(format!("{index}.mask.png")))?)
    }
}

/// The camera the teacher records with.
pub fn teacher_camera() -> CameraIntrinsics {
    CameraIntrinsics::d435_640x480()
}

/// Records `task` performed in `world` into `out` (a demo directory) with randomness from
/// `seed`; returns the ground truth it also writes to `out/ground_truth.json`, and the task's
/// verdict on the world the demonstration left behind.
pub fn demonstrate(
    task: Task,
    world: &World,
    out: &Path,
    seed: u64,
) -> Result<(GroundTruth, Verdict), DemoError> {
    demonstrate_mounted(task, world, out, seed, &Mount::nominal())
}

/// Where the teacher's camera is on the hand, and what the recording says it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mount {
    /// The camera's true `T_ee_cam`: what the frames are rendered through.
    pub truth: Isometry3<f64>,
    /// The calibration the recording carries (`hand_eye.json`): a user's estimate of the truth.
    pub calibration: Isometry3<f64>,
}

impl Mount {
    /// The nominal wrist mount, known exactly.
    pub fn nominal() -> Self {
        Self {
            truth: wrist_camera(),
            calibration: wrist_camera(),
        }
    }
}

/// [`demonstrate`] with the camera at `mount.truth`, the recording carrying
/// `mount.calibration`.
pub fn demonstrate_mounted(
    task: Task,
    world: &World,
    out: &Path,
    seed: u64,
    mount: &Mount,
) -> Result<(GroundTruth, Verdict), DemoError> {
    let mut dir = TeacherDir::create(out, task, seed, &mount.calibration)?;
    let (truth, verdict) = perform(task, world, seed, &mount.truth, &mut dir)?;
    write_json(&out.join("ground_truth.json"), &truth)?;
    Ok((truth, verdict))
}

/// Performs `task` in `world` like a person (randomness from `seed`), recording every frame
/// of the camera mounted at `t_ee_cam` into `sink`; returns the ground truth and the task's verdict on the world left behind.
pub fn perform(
    task: Task,
    world: &World,
    seed: u64,
    t_ee_cam: &Isometry3<f64>,
    sink: &mut dyn TeacherSink,
) -> Result<(GroundTruth, Verdict), DemoError> {
    let camera = teacher_camera();
    let Performance { samples, targets } =
        performance(task, world, seed, HandModel::OSIL_SIM, TREMOR_M);
    let mut truth = subtask_boundaries(task, &targets, &samples);
    let mut world = world.clone();
    let mut physics = Physics::new(&world, &start_pose().hand());
    let mut recorder = FrameRecorder {
        renderer: Renderer::new(&camera),
        sensor: DepthModel::default(),
        t_ee_cam: *t_ee_cam,
        t_o_world: robot_base().inverse(),
        seed,
        frames: 0,
    };
    for sample in &samples {
        let hand = sample.pose.hand();
        physics.step(&mut world, &hand);
        let (index, view) = recorder.record(sample, &world, hand.width_m, sink)?;
        record_truth(
            &mut truth[sample.pose.subtask],
            index,
            &view,
            &world,
            &camera,
            sink,
        )?;
    }
    let truth = GroundTruth {
        version: DEMO_VERSION,
        task: task.name().into(),
        subtasks: truth,
    };
    Ok((truth, task.check(&world, &physics)))
}

/// Each subtask's frames (frame i is sample i, so the boundaries are known before anything
/// is rendered); keyframe candidates and target poses are filled in as the frames are.
fn subtask_boundaries(task: Task, targets: &[Target], samples: &[Sample]) -> Vec<SubtaskTruth> {
    targets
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
                name: subtask_name(task, k, &target.name),
                target: target.name.clone(),
                start_frame: first(&|_| true),
                execute_frame: first(&|s| s.pose.execute),
                end_frame: frames().next_back().map_or(0, |(i, _)| i as u64),
                keyframe_candidates: Vec::new(),
                target_pose: isometry_to_rows(&Isometry3::identity()),
            }
        })
        .collect()
}

/// Renders the wrist camera's frames and appends them to the recording.
struct FrameRecorder {
    renderer: Renderer,
    sensor: DepthModel,
    t_ee_cam: Isometry3<f64>,
    t_o_world: Isometry3<f64>,
    seed: u64,
    frames: u64,
}

impl FrameRecorder {
    /// Renders the view at `sample`'s pose and appends it with the pose in the robot base
    /// frame; returns its index and the view (labels included).
    fn record(
        &mut self,
        sample: &Sample,
        world: &World,
        width_m: f64,
        sink: &mut dyn DemoSink,
    ) -> Result<(u64, View), DemoError> {
        let t_world_tcp = tcp_pose(&sample.pose.tip, sample.pose.yaw);
        let noise_seed = self.seed ^ self.frames;
        let view = self.renderer.render(
            world,
            &(t_world_tcp * self.t_ee_cam),
            &self.sensor,
            noise_seed,
        );
        let index = sink.append(
            sample.t_s,
            &(self.t_o_world * t_world_tcp),
            width_m,
            &view.frame,
        )?;
        self.frames += 1;
        Ok((index, view))
    }
}

/// Notes what frame `index` shows of subtask `s`'s target: its pose at the alignment's last
/// frame, its true mask near the alignment's end, and whether the frame is a keyframe
/// candidate (late in the alignment, the whole target in view).
fn record_truth(
    s: &mut SubtaskTruth,
    index: u64,
    view: &View,
    world: &World,
    camera: &CameraIntrinsics,
    sink: &mut dyn TeacherSink,
) -> Result<(), DemoError> {
    let window = (KEYFRAME_WINDOW_S * FRAME_RATE_HZ) as u64;
    let mask_window = (TRUTH_MASK_WINDOW_S * FRAME_RATE_HZ) as u64;
    let mask_after = (TRUTH_MASK_AFTER_S * FRAME_RATE_HZ) as u64;
    if index + 1 == s.execute_frame {
        if let Some(body) = world.body_index(&s.target) {
            s.target_pose = isometry_to_rows(&world.bodies[body].pose);
        }
    }
    let aligning = index < s.execute_frame && index + window >= s.execute_frame;
    let near_the_end =
        index + mask_window >= s.execute_frame && index < s.execute_frame + mask_after;
    let Some(body) = world.body_index(&s.target).filter(|_| near_the_end) else {
        return Ok(());
    };
    let mask = view.mask(body);
    if mask.count() > 0 {
        sink.truth_mask(index, &mask)?;
    }
    if aligning && fully_visible(&view.labels, body, camera) {
        s.keyframe_candidates.push(index);
    }
    Ok(())
}

/// Subtask `k` of `task`'s name: its verb and its target ("pick green_block").
pub fn subtask_name(task: Task, k: usize, target: &str) -> String {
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

/// Whether body `body` shows in the labels with enough pixels, none near the border: a
/// keyframe candidate's target.
pub fn fully_visible(labels: &[u16], body: usize, camera: &CameraIntrinsics) -> bool {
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
