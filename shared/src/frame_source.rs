//! The one trait every camera implements: the live RealSense, a recording played back (a
//! demo directory, a `.bag`), and the simulated wrist camera. The recorder and the run's rig
//! take frames from it and nothing else. Every frame carries its exposure time on the clock
//! the controller stamps `robot_state` with, so that the arm's pose can be looked up at the
//! moment the image was taken rather than when it arrived.

use nalgebra::Isometry3;

use crate::camera::CameraIntrinsics;
use crate::frame::RgbdFrame;
use crate::ipc::RobotState;

/// Why a source gave no frame.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// The robot state holds no rigid `O_T_EE` (a camera that renders from it cannot).
    #[error("the robot state holds no rigid O_T_EE")]
    NotRigid,
    /// The device, driver or file failed.
    #[error("{source_name}: {problem}")]
    Device {
        /// The source, as [`FrameSource::describe`] names it.
        source_name: String,
        /// What failed.
        problem: String,
    },
}

/// The clock a camera's timestamp is on (librealsense's `rs2_timestamp_domain`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeDomain {
    /// The camera's own clock (librealsense's default when a frame carries no metadata).
    HardwareClock,
    /// The host's system clock at the frame's arrival.
    SystemTime,
    /// The camera's clock mapped onto the host's system clock by librealsense.
    GlobalTime,
}

impl TimeDomain {
    /// The domain librealsense names `name` (`"Hardware Clock"`, `"System Time"`,
    /// `"Global Time"`, as in its recordings), or `None`.
    pub fn parse(name: &str) -> Option<Self> {
        match name.trim() {
            "Hardware Clock" => Some(Self::HardwareClock),
            "System Time" => Some(Self::SystemTime),
            "Global Time" => Some(Self::GlobalTime),
            _ => None,
        }
    }
}

/// A frame's timestamp as its camera gave it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraTime {
    /// The timestamp (ms) on `domain`'s clock.
    pub timestamp_ms: f64,
    /// The clock.
    pub domain: TimeDomain,
}

/// A frame and the moment it was exposed.
#[derive(Debug, Clone)]
pub struct TimedFrame {
    /// The image pair.
    pub frame: RgbdFrame,
    /// Middle of its exposure (ns) on the controller's clock (`CLOCK_MONOTONIC`, or the
    /// virtual clock): a camera's own timestamp mapped onto it, never its arrival time.
    pub exposure_ns: u64,
    /// The camera's own timestamp of it, where the camera has a clock (a RealSense, live or
    /// recorded); `None` for a simulated or demo-replay camera.
    pub camera_time: Option<CameraTime>,
}

/// A camera on the arm's hand.
pub trait FrameSource {
    /// What it is, for `meta.json` and messages ("sim-d435", "replay of DIR").
    fn describe(&self) -> String;
    /// Its intrinsics (depth aligned to colour).
    fn intrinsics(&self) -> CameraIntrinsics;
    /// `T_ee_cam`: its pose in the end-effector frame.
    fn hand_eye(&self) -> Isometry3<f64>;
    /// The newest robot state: a simulated camera's world follows the arm to it; a real
    /// camera has nothing to do.
    fn follow(&mut self, _state: &RobotState) {}
    /// The next frame, `state` being the newest robot state (a simulated camera renders the
    /// arm there and reports that state's time as the exposure; a real camera ignores it and
    /// reports its own exposure time); `None` when the source has no more.
    fn capture(&mut self, state: &RobotState) -> Result<Option<TimedFrame>, CaptureError>;
}

/// A boxed camera is a camera (the one a command line chose at run time).
impl<S: FrameSource + ?Sized> FrameSource for Box<S> {
    fn describe(&self) -> String {
        (**self).describe()
    }

    fn intrinsics(&self) -> CameraIntrinsics {
        (**self).intrinsics()
    }

    fn hand_eye(&self) -> Isometry3<f64> {
        (**self).hand_eye()
    }

    fn follow(&mut self, state: &RobotState) {
        (**self).follow(state);
    }

    fn capture(&mut self, state: &RobotState) -> Result<Option<TimedFrame>, CaptureError> {
        (**self).capture(state)
    }
}
