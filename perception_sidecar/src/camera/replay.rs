//! A demonstration directory played back as a camera: its frames in order (to test the
//! recorder and the link without a camera).

use std::path::Path;

use nalgebra::Isometry3;
use osil_shared::camera::CameraIntrinsics;
use osil_shared::demo::{Demo, DemoError};
use osil_shared::frame_source::{CaptureError, FrameSource, TimedFrame};
use osil_shared::ipc::RobotState;

use super::replayed_time::ReplayedTime;

/// The frames of a demo directory, in order, exposed as far apart as they were recorded.
pub struct ReplaySource {
    demo: Demo,
    next: usize,
    time: ReplayedTime,
}

impl ReplaySource {
    /// Opens `dir` (checked as a planner checks it).
    pub fn open(dir: &Path) -> Result<Self, DemoError> {
        Ok(Self {
            demo: Demo::open(dir)?,
            next: 0,
            time: ReplayedTime::default(),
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

    fn capture(&mut self, state: &RobotState) -> Result<Option<TimedFrame>, CaptureError> {
        let Some(sample) = self.demo.samples.get(self.next) else {
            return Ok(None);
        };
        let exposure_ns = self.time.exposure_ns(sample.t_s, state.time_ns);
        self.next += 1;
        let frame = self
            .demo
            .frame(self.next - 1)
            .map_err(|e| CaptureError::Device {
                source_name: self.describe(),
                problem: e.to_string(),
            })?;
        Ok(Some(TimedFrame {
            frame,
            exposure_ns,
            camera_time: None,
        }))
    }
}
