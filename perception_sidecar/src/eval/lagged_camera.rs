//! The simulated camera as a real one behaves on the live rig: it sees the world the arm's
//! states moved it to, and hands over a frame of the arm where it was `lag` ago — a D435's
//! frame arrives about a frame period after its exposure — stamped with that moment. The
//! live rig must pair it with the pose at that stamp, not with the newest one.

use std::collections::VecDeque;

use nalgebra::Isometry3;
use osil_shared::camera::CameraIntrinsics;
use osil_shared::frame_source::{CaptureError, FrameSource, TimedFrame};
use osil_shared::ipc::RobotState;
use osil_sim::SimCamera;

use super::judged::SimWorld;
use crate::run::live_rig::LiveRig;

/// States remembered to expose frames in the past (ns).
const MEMORY_NS: u64 = 1_000_000_000;

/// A simulated camera whose frames arrive `lag_ns` after their exposure.
pub struct LaggedCamera {
    camera: SimCamera,
    followed: VecDeque<RobotState>,
    lag_ns: u64,
}

impl LaggedCamera {
    /// `camera`, its frames exposed `lag_ms` before they are taken.
    pub fn new(camera: SimCamera, lag_ms: f64) -> Self {
        Self {
            camera,
            followed: VecDeque::new(),
            lag_ns: (lag_ms.max(0.0) * 1e6) as u64,
        }
    }

    /// The state the frame taken with the arm at `newest` was exposed at: the last one
    /// followed at least the lag before it (the oldest one while there is none so old).
    fn exposed_at(&self, newest: &RobotState) -> RobotState {
        let moment = newest.time_ns.saturating_sub(self.lag_ns);
        self.followed
            .iter()
            .rev()
            .find(|s| s.time_ns <= moment)
            .or(self.followed.front())
            .copied()
            .unwrap_or(*newest)
    }
}

impl FrameSource for LaggedCamera {
    fn describe(&self) -> String {
        self.camera.describe()
    }

    fn intrinsics(&self) -> CameraIntrinsics {
        self.camera.intrinsics()
    }

    fn hand_eye(&self) -> Isometry3<f64> {
        self.camera.hand_eye()
    }

    fn follow(&mut self, state: &RobotState) {
        self.camera.follow(state);
        self.followed.push_back(*state);
        while self
            .followed
            .front()
            .is_some_and(|s| s.time_ns + MEMORY_NS < state.time_ns)
        {
            self.followed.pop_front();
        }
    }

    fn capture(&mut self, newest: &RobotState) -> Result<Option<TimedFrame>, CaptureError> {
        let exposed = self.exposed_at(newest);
        self.camera.capture(&exposed)
    }
}

impl SimWorld for LiveRig<LaggedCamera> {
    fn sim_camera(&self) -> &SimCamera {
        &self.source().camera
    }
}
