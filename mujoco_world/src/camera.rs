//! The wrist camera in the MuJoCo world, on the sidecar's side: a copy of the scene that
//! stands as the controller's physics stands (the newest world snapshot), drawn by MuJoCo's
//! renderer from the camera's mount on the hand, its depth spoilt by the same D435 model as
//! osil-sim's, and the world's facts followed snapshot by snapshot — a [`FrameSource`] like
//! any camera, whose truth stays in here for judging.

use std::time::{Duration, Instant};

use nalgebra::Isometry3;
use osil_shared::camera::CameraIntrinsics;
use osil_shared::frame::RgbdFrame;
use osil_shared::frame_source::{CaptureError, FrameSource, TimedFrame};
use osil_shared::ipc::{self, Link, RobotState, Subscriber, WorldSnapshot, WORLD_STATE};
use osil_sim::camera::{robot_base, wrist_camera};
use osil_sim::render::DepthModel;
use osil_sim::world::{BodyKind, Part, World};
use osil_sim::{Facts, SimulatedCamera};

use crate::error::MujocoError;
use crate::facts::WorldFacts;
use crate::model::{body_pose, tcp_pose, SceneModel};
use crate::render::{labels, Exposure, WristRenderer};
use crate::snapshot;

/// Physics time a trial's world is left alone before it is judged (s): a released block
/// still falls and may tip, a stack settles or topples.
pub const SETTLE_S: f64 = 1.0;
/// How long a frame waits for the world's state of its robot state (wall clock).
const SNAPSHOT_WAIT: Duration = Duration::from_secs(2);

/// The MuJoCo world's wrist camera.
pub struct MujocoCamera {
    scene: SceneModel,
    renderer: WristRenderer,
    _link: Link,
    subscriber: Subscriber<WorldSnapshot>,
    world: World,
    /// The smudge's body and all its cells (the world keeps only those not erased).
    smudge: Option<(usize, Vec<Part>)>,
    facts: WorldFacts,
    latest: Option<WorldSnapshot>,
    t_world_o: Isometry3<f64>,
    t_ee_cam: Isometry3<f64>,
    camera: CameraIntrinsics,
    sensor: DepthModel,
    seed: u64,
    frames: u64,
    /// What the last exposure showed.
    last: Option<ViewTruth>,
}

/// What one exposure showed, kept to label its pixels later: MuJoCo's exact depth, the
/// camera's pose and the world as it stood (world frame).
#[derive(Debug, Clone)]
pub struct ViewTruth {
    z: Vec<f32>,
    t_world_cam: Isometry3<f64>,
    world: World,
}

impl ViewTruth {
    /// Per pixel, which body it shows (see [`crate::render::labels`]).
    pub fn labels(&self, camera: &CameraIntrinsics) -> Vec<u16> {
        let z: Vec<f64> = self.z.iter().map(|&z| f64::from(z)).collect();
        labels(&self.world, &self.t_world_cam, camera, &z)
    }
}

impl MujocoCamera {
    /// The camera of the scene at `scene_path` (written from `world`), following the world's
    /// state on `instance`'s link; sensor noise from `seed`.
    pub fn open(
        scene_path: &std::path::Path,
        world: World,
        instance: &str,
        seed: u64,
    ) -> Result<Self, MujocoError> {
        let scene = SceneModel::load(scene_path)?;
        let camera = CameraIntrinsics::d435_640x480();
        let mut scene = scene;
        let renderer = WristRenderer::new(&mut scene.data, &scene.index, &camera)?;
        let link = Link::open(instance, "osil-mujoco-camera")
            .map_err(|e| MujocoError::Link(e.to_string()))?;
        let subscriber = link
            .subscriber(&WORLD_STATE)
            .map_err(|e| MujocoError::Link(e.to_string()))?;
        let smudge = world
            .bodies
            .iter()
            .position(|b| b.kind == BodyKind::Smudge)
            .map(|k| (k, world.bodies[k].parts.clone()));
        let facts = WorldFacts::new(&world, &scene.index);
        Ok(Self {
            scene,
            renderer,
            _link: link,
            subscriber,
            world,
            smudge,
            facts,
            latest: None,
            t_world_o: robot_base(),
            t_ee_cam: wrist_camera(),
            camera,
            sensor: DepthModel::default(),
            seed,
            frames: 0,
            last: None,
        })
    }

    /// The camera mounted at `t_ee_cam` on the hand instead of the teacher's wrist mount.
    pub fn mounted_at(mut self, t_ee_cam: Isometry3<f64>) -> Self {
        self.t_ee_cam = t_ee_cam;
        self
    }

    /// What happened in the world (for judging only).
    pub fn world_facts(&self) -> &WorldFacts {
        &self.facts
    }

    /// The newest world state taken in.
    pub fn latest(&self) -> Option<&WorldSnapshot> {
        self.latest.as_ref()
    }

    /// Takes in every world state waiting, oldest first; returns whether one came.
    fn drain(&mut self) -> Result<bool, MujocoError> {
        let mut snapshots = Vec::new();
        ipc::drain(&self.subscriber, WORLD_STATE.buffer, |s| snapshots.push(s));
        for s in &snapshots {
            self.take(s)?;
        }
        Ok(!snapshots.is_empty())
    }

    /// Stands the scene and the world as `s` says and lets the facts observe it.
    fn take(&mut self, s: &WorldSnapshot) -> Result<(), MujocoError> {
        snapshot::apply(s, &mut self.scene.data)?;
        let (data, index) = (&self.scene.data, &self.scene.index);
        for object in &index.objects {
            if let Some(k) = self.world.body_index(&object.name) {
                self.world.bodies[k].pose = self.t_world_o * body_pose(data, object.body);
            }
        }
        if let Some((k, cells)) = &self.smudge {
            self.world.bodies[*k].parts = cells
                .iter()
                .enumerate()
                .filter(|(c, _)| s.erased & (1 << c) == 0)
                .map(|(_, p)| *p)
                .collect();
        }
        let hand = self.t_world_o * tcp_pose(data, index);
        self.facts
            .observe(data, index, &self.world, &hand, s.erased);
        self.latest = Some(*s);
        Ok(())
    }

    /// Waits (on the wall clock, at most 2 s) until the world's state of the
    /// arm's clock `arm_time_s` or a later one has been taken in.
    pub fn catch_up(&mut self, arm_time_s: f64) -> Result<(), MujocoError> {
        let start = Instant::now();
        loop {
            self.drain()?;
            if self
                .latest
                .is_some_and(|s| s.arm_time_s >= arm_time_s - 1e-9)
            {
                return Ok(());
            }
            if start.elapsed() > SNAPSHOT_WAIT {
                return Err(MujocoError::Link(format!(
                    "no world state of arm time {arm_time_s:.3} s within {SNAPSHOT_WAIT:?} (newest: {:?})",
                    self.latest.map(|s| s.arm_time_s)
                )));
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    /// Renders the world as it stands, from the camera on the physical hand.
    fn expose(&mut self) -> Result<(RgbdFrame, Isometry3<f64>), MujocoError> {
        let (data, index) = (&mut self.scene.data, &self.scene.index);
        let t_o_cam = tcp_pose(data, index) * self.t_ee_cam;
        let Exposure { color, z } = self.renderer.render(data, index, &t_o_cam)?;
        self.frames += 1;
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        let noise = self.seed.wrapping_mul(1_000_003).wrapping_add(self.frames);
        let depth = self.sensor.spoil(&z, w, h, self.camera.depth_scale, noise);
        let t_world_cam = self.t_world_o * t_o_cam;
        self.last = Some(ViewTruth {
            z: z.iter().map(|&z| z as f32).collect(),
            t_world_cam,
            world: self.world.clone(),
        });
        Ok((RgbdFrame { color, depth }, t_world_cam))
    }

    /// What the last frame showed (None before the first), to label its pixels.
    pub fn view_truth(&self) -> Option<ViewTruth> {
        self.last.clone()
    }

    fn device_error(&self, e: MujocoError) -> CaptureError {
        CaptureError::Device {
            source_name: self.describe(),
            problem: e.to_string(),
        }
    }
}

impl FrameSource for MujocoCamera {
    fn describe(&self) -> String {
        "mujoco-d435".into()
    }

    fn intrinsics(&self) -> CameraIntrinsics {
        self.camera
    }

    fn hand_eye(&self) -> Isometry3<f64> {
        self.t_ee_cam
    }

    /// Takes in the world's states up to the robot state's.
    fn follow(&mut self, state: &RobotState) {
        if let Err(e) = self.catch_up(state.arm_time_s) {
            tracing::warn!("MuJoCo camera: {e}");
        }
    }

    /// Renders the world in its newest state, exposed at that state's time on the
    /// controller's clock.
    fn capture(&mut self, state: &RobotState) -> Result<Option<TimedFrame>, CaptureError> {
        self.catch_up(state.arm_time_s)
            .map_err(|e| self.device_error(e))?;
        let (frame, _) = self.expose().map_err(|e| self.device_error(e))?;
        let ahead_s = self.latest.map_or(0.0, |s| s.arm_time_s - state.arm_time_s);
        Ok(Some(TimedFrame {
            frame,
            exposure_ns: state.time_ns.saturating_add_signed((ahead_s * 1e9) as i64),
            camera_time: None,
        }))
    }
}

impl SimulatedCamera for MujocoCamera {
    fn world(&self) -> &World {
        &self.world
    }

    fn facts(&self) -> &dyn Facts {
        &self.facts
    }

    fn robot_base(&self) -> Isometry3<f64> {
        self.t_world_o
    }

    fn physical_failure(&self) -> Option<String> {
        self.facts.first_failure()
    }

    fn settle_s(&self) -> f64 {
        SETTLE_S
    }
}
