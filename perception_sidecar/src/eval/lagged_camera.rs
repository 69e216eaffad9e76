//! The simulated camera as a real one behaves on the live rig: it sees the world the arm's
//! states moved it to, and hands over a frame of the arm where it was `lag` ago — a D435's
//! frame arrives about a frame period after its exposure — stamped with that moment as
//! librealsense's global time domain stamps it: on the system clock (`CLOCK_REALTIME`, to the
//! microsecond), mapped onto the controller's clock by the same [`SystemToMonotonic`] the
//! RealSense source uses. The live rig must pair it with the pose at that stamp, not with the
//! newest one; how far the mapped stamp lies from the true exposure is kept.

use std::collections::VecDeque;

use nalgebra::Isometry3;
use osil_shared::camera::CameraIntrinsics;
use osil_shared::clock::{paired_reading, SystemToMonotonic};
use osil_shared::frame_source::{CaptureError, FrameSource, TimedFrame};
use osil_shared::ipc::RobotState;
use osil_sim::{SimCamera, SimulatedCamera};

use super::judged::SimWorld;
use crate::run::live_rig::LiveRig;

/// States remembered to expose frames in the past (ns).
const MEMORY_NS: u64 = 1_000_000_000;

/// A simulated camera whose frames arrive `lag_ns` after their exposure.
pub struct LaggedCamera {
    camera: SimCamera,
    followed: VecDeque<RobotState>,
    lag_ns: u64,
    clock: SystemToMonotonic,
    clock_errors_us: Vec<f64>,
}

impl LaggedCamera {
    /// `camera`, its frames exposed `lag_ms` before they are taken.
    pub fn new(camera: SimCamera, lag_ms: f64) -> Self {
        Self {
            camera,
            followed: VecDeque::new(),
            lag_ns: (lag_ms.max(0.0) * 1e6) as u64,
            clock: SystemToMonotonic::new(),
            clock_errors_us: Vec::new(),
        }
    }

    /// How far each frame's mapped exposure lay from its true one (|µs|).
    pub fn clock_errors_us(&self) -> &[f64] {
        &self.clock_errors_us
    }

    /// `exposure_ns` (the controller's clock) as the camera's clock stamps it: the system
    /// clock's reading at that moment, to the microsecond, mapped back.
    fn stamped(&mut self, exposure_ns: u64) -> u64 {
        let (now, real, _) = paired_reading();
        let ago_ns = i128::from(now) - i128::from(exposure_ns);
        let stamp_ns = (real - ago_ns) / 1_000 * 1_000;
        let mapped = self.clock.to_monotonic(stamp_ns);
        self.clock_errors_us
            .push((mapped as f64 - exposure_ns as f64).abs() / 1e3);
        mapped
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
        let Some(mut timed) = self.camera.capture(&exposed)? else {
            return Ok(None);
        };
        timed.exposure_ns = self.stamped(timed.exposure_ns);
        Ok(Some(timed))
    }
}

impl SimWorld for LiveRig<LaggedCamera> {
    fn sim_camera(&self) -> &dyn SimulatedCamera {
        &self.source().camera
    }

    fn camera_clock_errors_us(&self) -> Vec<f64> {
        self.source().clock_errors_us().to_vec()
    }
}
