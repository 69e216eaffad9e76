//! Where a recording's frames come from: the simulated wrist camera looking at a task's scene
//! from the arm's reported pose, the frames of a demo directory or of a RealSense `.bag`
//! replayed in order (to test the recorder and the link without a camera). A live camera
//! implements the same trait.

use std::path::Path;

use nalgebra::Isometry3;
use osil_shared::camera::CameraIntrinsics;
use osil_shared::ipc::RobotState;

use super::bag::BagRecording;
use crate::align::frame::RgbdFrame;
use crate::planner::demo::Demo;
use crate::sim::{SimCamera, Task};

/// A camera for the recorder.
pub trait FrameSource {
    /// What it is, for `meta.json` ("sim-d435", "replay of DIR").
    fn describe(&self) -> String;
    /// Its intrinsics.
    fn intrinsics(&self) -> CameraIntrinsics;
    /// `T_ee_cam`, its pose on the hand.
    fn hand_eye(&self) -> Isometry3<f64>;
    /// The frame exposed now, with the arm at `state`; `None` when the source has no more.
    fn capture(&mut self, state: &RobotState) -> anyhow::Result<Option<RgbdFrame>>;
}

/// The simulated wrist camera in a task's demonstration scene.
pub struct SimSource {
    camera: SimCamera,
}

impl SimSource {
    /// The camera in `task`'s scene, the hand starting as `state` says; noise from `seed`.
    pub fn new(task: Task, state: &RobotState, seed: u64) -> Self {
        Self {
            camera: SimCamera::new(task.scene(), state, seed),
        }
    }
}

impl FrameSource for SimSource {
    fn describe(&self) -> String {
        "sim-d435".into()
    }

    fn intrinsics(&self) -> CameraIntrinsics {
        *self.camera.intrinsics()
    }

    fn hand_eye(&self) -> Isometry3<f64> {
        self.camera.hand_eye()
    }

    fn capture(&mut self, state: &RobotState) -> anyhow::Result<Option<RgbdFrame>> {
        self.camera.follow(state);
        self.camera
            .capture(state)
            .map(Some)
            .ok_or_else(|| anyhow::anyhow!("the robot state holds no rigid O_T_EE"))
    }
}

/// The frames of a demo directory, in order.
pub struct ReplaySource {
    demo: Demo,
    next: usize,
}

impl ReplaySource {
    /// Opens `dir` (checked as a planner checks it).
    pub fn open(dir: &Path) -> anyhow::Result<Self> {
        Ok(Self {
            demo: Demo::open(dir)?,
            next: 0,
        })
    }
}

impl FrameSource for ReplaySource {
    fn describe(&self) -> String {
        format!("replay of {}", self.demo.dir.display())
    }

    fn intrinsics(&self) -> CameraIntrinsics {
        self.demo.camera
    }

    fn hand_eye(&self) -> Isometry3<f64> {
        self.demo.t_ee_cam
    }

    fn capture(&mut self, _state: &RobotState) -> anyhow::Result<Option<RgbdFrame>> {
        if self.next >= self.demo.samples.len() {
            return Ok(None);
        }
        self.next += 1;
        self.demo.frame(self.next - 1).map(Some)
    }
}

/// The frames of a RealSense `.bag`, in order, on a hand-eye calibration given beside it.
pub struct BagSource {
    path: std::path::PathBuf,
    recording: BagRecording,
    t_ee_cam: Isometry3<f64>,
    next: usize,
}

impl BagSource {
    /// Reads `path` (the whole recording); the camera sits at `t_ee_cam` on the hand.
    pub fn open(path: &Path, t_ee_cam: Isometry3<f64>) -> anyhow::Result<Self> {
        Ok(Self {
            path: path.to_path_buf(),
            recording: BagRecording::open(path)?,
            t_ee_cam,
            next: 0,
        })
    }
}

impl FrameSource for BagSource {
    fn describe(&self) -> String {
        format!("realsense bag {}", self.path.display())
    }

    fn intrinsics(&self) -> CameraIntrinsics {
        self.recording.camera
    }

    fn hand_eye(&self) -> Isometry3<f64> {
        self.t_ee_cam
    }

    fn capture(&mut self, _state: &RobotState) -> anyhow::Result<Option<RgbdFrame>> {
        let frame = self.recording.frames.get(self.next).map(|(_, f)| f.clone());
        self.next += 1;
        Ok(frame)
    }
}
