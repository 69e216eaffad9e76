//! The teacher in the MuJoCo world: the same person's performance as osil-sim's teacher
//! (`osil_sim::teacher::performance`: its manner, pace and tremor), carried out through the
//! controller on the MuJoCo Panda — each phase of each subtask sent as a replay of the
//! performed motion — and recorded at the camera's rate from the MuJoCo wrist camera, with the
//! arm's measured pose and the fingers' measured opening. The grasps are the physics' own: a
//! demonstration whose task's check fails is refused. Like a person, the teacher looks where
//! each subtask's target is before it goes there: a cup the physics set down 15 mm off where
//! the script released it is where the tea bag goes ([`Offset`]). Its ground truth (subtask
//! boundaries, keyframe candidates, the targets' masks and poses) comes from the recorded
//! frames themselves.

use std::collections::VecDeque;
use std::path::Path;

use nalgebra::{Isometry3, Vector2};
use osil_mujoco::camera::ViewTruth;
use osil_mujoco::model::MENAGERIE_HAND;
use osil_mujoco::{MujocoCamera, PhysicalParams};
use osil_shared::demo::{write_json, DemoError, DemoSample, DemoSink, DEMO_VERSION};
use osil_shared::ipc::Phase;
use osil_shared::se3::{isometry_from_franka, isometry_to_rows};
use osil_sim::camera::robot_base;
use osil_sim::physics::bounds;
use osil_sim::render::mask_of;
use osil_sim::script::Target;
use osil_sim::teacher::{
    fully_visible, performance, subtask_name, teacher_camera, GroundTruth, Mount, Sample,
    SubtaskTruth, TeacherDir, TeacherSink, FRAME_RATE_HZ, TRUTH_MASK_AFTER_S, TRUTH_MASK_WINDOW_S,
};
use osil_sim::{SimulatedCamera, Task, Verdict, World};

use super::stage::bring_up;
use crate::controller_process::set;
use crate::eval::error::TrialsError;
use crate::eval::sim_rig::{LatencyModel, SimRig};
use crate::link::client::command_answer;
use crate::run::rig::Rig;

/// Seconds before the end of an alignment phase in which keyframe candidates are sought (as
/// osil-sim's teacher).
const KEYFRAME_WINDOW_S: f64 = 1.0;
/// Rig time a phase may take beyond its performed duration before the teacher gives up (s):
/// the replay slows what the arm's limits cannot follow, and waits for the Hand.
const PHASE_SLACK_S: f64 = 20.0;
/// The tremor that reaches the TCP of an arm a person guides (m; see
/// `osil_sim::teacher::TREMOR_M`, a quarter of the hand's own): the arm's mass and its
/// gravity-compensated damping filter the hand's 5–9 Hz shake, and a stiff replay of the
/// hand's full shake while the fingers squeeze a cup on the table pushes it with 20 N.
const GUIDED_TREMOR_M: f64 = 0.0001;
/// Physics time the world settles after the performance before the task is checked (s).
const SETTLE_S: f64 = 1.0;

/// One phase of the performance: a subtask's alignment or execution.
struct PhaseSamples<'a> {
    subtask: usize,
    execute: bool,
    samples: &'a [Sample],
}

/// The performance cut into phases, in order.
fn phases(samples: &[Sample]) -> Vec<PhaseSamples<'_>> {
    let mut out: Vec<PhaseSamples<'_>> = Vec::new();
    let mut start = 0;
    for i in 1..=samples.len() {
        let boundary = i == samples.len()
            || samples[i].pose.subtask != samples[start].pose.subtask
            || samples[i].pose.execute != samples[start].pose.execute;
        if boundary {
            out.push(PhaseSamples {
                subtask: samples[start].pose.subtask,
                execute: samples[start].pose.execute,
                samples: &samples[start..i],
            });
            start = i;
        }
    }
    out
}

/// How far the hand's path is moved (world xy) to where the targets are: from the previous
/// subtask's offset at the start of an alignment phase to its own target's by the keyframe
/// window, held through the execution.
#[derive(Debug, Clone, Copy, Default)]
struct Offset {
    from: Vector2<f64>,
    to: Vector2<f64>,
}

impl Offset {
    /// The next subtask's: from this one's to how far `target` lies in `world` from where the
    /// script took it to be.
    fn towards(self, target: &Target, world: &World) -> Self {
        let lies = world
            .body_index(&target.name)
            .map_or(target.centre, |b| bounds(world, b).0.xy());
        Self {
            from: self.to,
            to: lies - target.centre,
        }
    }

    /// `phase`'s samples moved: an alignment phase eases from `from` to `to` (smoothstep)
    /// until [`KEYFRAME_WINDOW_S`] before its end; an execution is moved by `to`.
    fn apply(&self, phase: &PhaseSamples<'_>) -> Vec<Sample> {
        let (Some(first), Some(last)) = (phase.samples.first(), phase.samples.last()) else {
            return Vec::new();
        };
        let ease_s = (last.t_s - first.t_s - KEYFRAME_WINDOW_S).max(f64::EPSILON);
        phase
            .samples
            .iter()
            .map(|s| {
                let w = if phase.execute {
                    1.0
                } else {
                    let x = ((s.t_s - first.t_s) / ease_s).clamp(0.0, 1.0);
                    x * x * (3.0 - 2.0 * x)
                };
                let by = self.from + (self.to - self.from) * w;
                let mut moved = *s;
                moved.pose.tip.x += by.x;
                moved.pose.tip.y += by.y;
                moved
            })
            .collect()
    }
}

/// A performed sample as a replay's waypoint: the hand in the robot base frame.
fn waypoint(sample: &Sample, t_o_world: &Isometry3<f64>) -> DemoSample {
    DemoSample {
        index: 0,
        t_s: sample.t_s,
        pose: t_o_world * sample.pose.hand().tcp,
        gripper_width_m: sample.pose.width_m,
    }
}

/// The frames of an alignment phase still to be judged once its end is known: their index,
/// what they showed (for the target's labels) and the target's pose.
struct Pending {
    index: u64,
    view: ViewTruth,
    target_pose: Isometry3<f64>,
}

/// The ground truth of one subtask, filled in frame by frame.
struct TruthRecorder {
    truth: SubtaskTruth,
    target: Option<usize>,
    /// The last alignment frames, judged when the execution starts.
    pending: VecDeque<Pending>,
}

impl TruthRecorder {
    fn new(task: Task, k: usize, target: &str, world: &World, start_frame: u64) -> Self {
        Self {
            truth: SubtaskTruth {
                name: subtask_name(task, k, target),
                target: target.to_string(),
                start_frame,
                execute_frame: start_frame,
                end_frame: start_frame,
                keyframe_candidates: Vec::new(),
                target_pose: isometry_to_rows(&Isometry3::identity()),
            },
            target: world.body_index(target),
            pending: VecDeque::new(),
        }
    }

    /// Frame `index` of the alignment phase, as `camera` took it.
    fn aligning(&mut self, index: u64, camera: &MujocoCamera) {
        let (Some(target), Some(view)) = (self.target, camera.view_truth()) else {
            return;
        };
        let window = (TRUTH_MASK_WINDOW_S * FRAME_RATE_HZ) as usize;
        if self.pending.len() == window {
            self.pending.pop_front();
        }
        self.pending.push_back(Pending {
            index,
            view,
            target_pose: camera.world().bodies[target].pose,
        });
        self.truth.end_frame = index;
        self.truth.execute_frame = index + 1;
    }

    /// The execution starts at frame `index`: the alignment's last frames are judged — the
    /// target's pose at the last, masks near the end, keyframe candidates in its last second.
    fn executing_from(&mut self, index: u64, sink: &mut dyn TeacherSink) -> Result<(), DemoError> {
        self.truth.execute_frame = index;
        let Some(target) = self.target else {
            return Ok(());
        };
        let camera = teacher_camera();
        if let Some(last) = self.pending.back() {
            self.truth.target_pose = isometry_to_rows(&last.target_pose);
        }
        let keyframes = (KEYFRAME_WINDOW_S * FRAME_RATE_HZ) as u64;
        for p in self.pending.drain(..) {
            let labels = p.view.labels(&camera);
            let mask = mask_of(&labels, camera.width, camera.height, target);
            if mask.count() > 0 {
                sink.truth_mask(p.index, &mask)?;
            }
            if p.index + keyframes >= index && fully_visible(&labels, target, &camera) {
                self.truth.keyframe_candidates.push(p.index);
            }
        }
        Ok(())
    }

    /// Frame `index` of the execution phase: its target's mask early in it.
    fn executing(
        &mut self,
        index: u64,
        camera: &MujocoCamera,
        sink: &mut dyn TeacherSink,
    ) -> Result<(), DemoError> {
        self.truth.end_frame = index;
        let after = (TRUTH_MASK_AFTER_S * FRAME_RATE_HZ) as u64;
        if let (Some(target), Some(view)) = (self.target, camera.view_truth()) {
            if index < self.truth.execute_frame + after {
                let cam = teacher_camera();
                let mask = mask_of(&view.labels(&cam), cam.width, cam.height, target);
                if mask.count() > 0 {
                    sink.truth_mask(index, &mask)?;
                }
            }
        }
        Ok(())
    }
}

/// Records `task` performed in `world` into the demo directory `out` (randomness from `seed`)
/// through a controller started from `base` on link instance `instance`, the camera at
/// `mount.truth` and the recording carrying `mount.calibration`; returns the ground truth it
/// also writes (`ground_truth.json`) and the task's verdict on the world left behind.
///
/// Long because it is the recording loop itself — each phase replayed, a frame every frame
/// period until the controller is done with it, each frame's truth noted — kept in one body
/// so the order of what happens per frame reads top to bottom.
pub fn demonstrate(
    task: Task,
    world: &World,
    out: &Path,
    seed: u64,
    mount: &Mount,
    base: &toml::Table,
    instance: &str,
) -> Result<(GroundTruth, Verdict), TrialsError> {
    let teach = |source| TrialsError::Teach {
        task: task.name(),
        dir: out.to_path_buf(),
        source,
    };
    let perf = performance(task, world, seed, MENAGERIE_HAND, GUIDED_TREMOR_M);
    let t_o_world = robot_base().inverse();
    let first = perf
        .samples
        .first()
        .ok_or_else(|| TrialsError::Options("the performance is empty"))?;
    let mut table = base.clone();
    let start = isometry_to_rows(&waypoint(first, &t_o_world).pose);
    let rows = toml::Value::try_from(start).expect("a 4×4 matrix is TOML");
    set(&mut table, &["arm", "sim"], "initial_pose", rows);
    set(
        &mut table,
        &["arm", "sim"],
        "gripper_width_m",
        first.pose.width_m.into(),
    );
    let mut dir = TeacherDir::create(out, task, seed, &mount.calibration).map_err(teach)?;
    let params = PhysicalParams::nominal(world);
    let stage = bring_up(
        &table,
        &out.join("mujoco"),
        instance,
        world,
        &params,
        seed,
        &mount.truth,
    )?;
    let (controller, mut link) = (stage.controller, stage.link);
    let state = link
        .latest_state()
        .ok_or(crate::run::rig::RigError::NoState)?;
    let mut rig = SimRig::on_virtual_clock(stage.camera, state, LatencyModel::default());
    let frame_ns = (1e9 / FRAME_RATE_HZ) as u64;
    let t0 = rig.now_ns();
    let mut recorders: Vec<TruthRecorder> = Vec::new();
    let mut frames = 0u64;
    let mut last: Option<DemoSample> = None;
    let mut offset = Offset::default();
    for phase in phases(&perf.samples) {
        if recorders.len() <= phase.subtask {
            let target = &perf.targets[phase.subtask];
            offset = offset.towards(target, rig.sim().world());
            recorders.push(TruthRecorder::new(
                task,
                phase.subtask,
                &target.name,
                world,
                frames,
            ));
        }
        let recorder = &mut recorders[phase.subtask];
        if phase.execute {
            recorder.executing_from(frames, &mut dir).map_err(teach)?;
        }
        let mut replay: Vec<DemoSample> = last.into_iter().collect();
        replay.extend(offset.apply(&phase).iter().map(|s| waypoint(s, &t_o_world)));
        last = replay.last().copied();
        if replay.len() < 2 {
            continue;
        }
        let seq = link.replay(phase.subtask as u32, &replay)?;
        let performed_s = replay[replay.len() - 1].t_s - replay[0].t_s;
        let give_up = rig.now_ns() + ((performed_s + PHASE_SLACK_S) * 1e9) as u64;
        loop {
            rig.advance(&mut link, frame_ns)?;
            let (frame, state) = rig.capture(&mut link)?;
            let pose = isometry_from_franka(&state.o_t_ee).map_err(|_| {
                crate::run::rig::RigError::Camera(osil_shared::frame_source::CaptureError::NotRigid)
            })?;
            let t_s = (rig.now_ns() - t0) as f64 / 1e9;
            let index = dir
                .append(t_s, &pose, state.gripper_width_m, &frame)
                .map_err(teach)?;
            frames = index + 1;
            if phase.execute {
                recorder
                    .executing(index, rig.sim(), &mut dir)
                    .map_err(teach)?;
            } else {
                recorder.aligning(index, rig.sim());
            }
            match command_answer(link.statuses(), seq, &[Phase::Done]) {
                Some(Ok(_)) => break,
                Some(Err(s)) => {
                    return Err(TrialsError::Taught {
                        task: task.name(),
                        why: format!("the controller stopped the demonstration: {}", s.detail_text()),
                    })
                }
                None if rig.now_ns() > give_up => {
                    return Err(TrialsError::Taught {
                        task: task.name(),
                        why: format!("phase {} of subtask {} did not end within {PHASE_SLACK_S} s of its performed {performed_s:.1} s", u8::from(phase.execute), phase.subtask),
                    })
                }
                None => {}
            }
        }
    }
    rig.advance(&mut link, (SETTLE_S * 1e9) as u64)?;
    let camera = rig.sim();
    let verdict = task.check(camera.world(), camera.facts());
    drop(link);
    let _ = controller.stop();
    let truth = GroundTruth {
        version: DEMO_VERSION,
        task: task.name().into(),
        subtasks: recorders.into_iter().map(|r| r.truth).collect(),
    };
    write_json(&out.join("ground_truth.json"), &truth)?;
    Ok((truth, verdict))
}
