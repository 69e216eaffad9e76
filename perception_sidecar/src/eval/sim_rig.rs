//! The simulated rig: a simulated wrist camera on the arm (osil-sim's, which renders its
//! world from the arm's reported pose and lets the world follow the arm, or the MuJoCo
//! world's, which renders the physics' own state), on the virtual clock — it grants the
//! controller time step by step and models the camera's and perception's latency — or on the
//! wall clock, where it just waits.

use std::time::{Duration, Instant};

use nalgebra::Isometry3;
use osil_shared::frame::RgbdFrame;
use osil_shared::frame_source::FrameSource;
use osil_shared::ipc::RobotState;
use osil_sim::{SimCamera, SimulatedCamera};
use serde::{Deserialize, Serialize};

use super::judged::SimWorld;
use crate::link::SidecarLink;
use crate::run::rig::{Rig, RigError, STEP_NS};

/// The controller's cycle on the virtual clock (ns).
const CYCLE_NS: u64 = 1_000_000;
/// How long to wait on the wall clock for a controller answer before giving up.
const CONTROLLER_TIMEOUT: Duration = Duration::from_secs(10);

/// Latencies modelled on the virtual clock (on the wall clock they are what they are).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LatencyModel {
    /// Exposure to frame in memory (ms): a D435 colour frame at 30 Hz arrives about one frame
    /// period after its exposure.
    pub camera_ms: f64,
    /// Frame in memory to correction sent (ms): localisation, keypoints and registration.
    pub perception_ms: f64,
}

impl Default for LatencyModel {
    fn default() -> Self {
        Self {
            camera_ms: 33.0,
            perception_ms: 40.0,
        }
    }
}

/// Time on the simulated rig.
enum SimTime {
    /// Granted to the controller step by step.
    Virtual { now_ns: u64, latency: LatencyModel },
    /// The wall clock (`CLOCK_MONOTONIC`, as the controller stamps it).
    Wall,
}

/// A simulated camera on the arm, on the virtual or the wall clock.
pub struct SimRig<C = SimCamera> {
    camera: C,
    time: SimTime,
    latest: RobotState,
    /// The calibration the run uses (the camera's true mount unless told otherwise).
    hand_eye: Isometry3<f64>,
}

impl<C: SimulatedCamera> SimRig<C> {
    /// A rig around `camera` whose controller serves on the virtual clock (its states carry
    /// virtual time); `latest` is the controller's newest state.
    pub fn on_virtual_clock(camera: C, latest: RobotState, latency: LatencyModel) -> Self {
        Self {
            hand_eye: camera.hand_eye(),
            camera,
            time: SimTime::Virtual {
                now_ns: latest.time_ns,
                latency,
            },
            latest,
        }
    }

    /// A rig around `camera` on the wall clock.
    pub fn on_wall_clock(camera: C, latest: RobotState) -> Self {
        Self {
            hand_eye: camera.hand_eye(),
            camera,
            time: SimTime::Wall,
            latest,
        }
    }

    /// The rig with `t_ee_cam`, a calibration that may differ from the camera's true mount,
    /// as the one the run maps `ΔT_cam` through.
    pub fn calibrated(mut self, t_ee_cam: Isometry3<f64>) -> Self {
        self.hand_eye = t_ee_cam;
        self
    }

    /// The simulated camera (its world, for judging).
    pub fn sim(&self) -> &C {
        &self.camera
    }

    fn follow(&mut self, state: RobotState) {
        self.camera.follow(&state);
        self.latest = state;
    }
}

impl<C: SimulatedCamera> Rig for SimRig<C> {
    fn camera(&self) -> &dyn FrameSource {
        &self.camera
    }

    fn hand_eye(&self) -> Isometry3<f64> {
        self.hand_eye
    }

    fn now_ns(&self) -> u64 {
        match self.time {
            SimTime::Virtual { now_ns, .. } => now_ns,
            SimTime::Wall => osil_shared::clock::now_ns(),
        }
    }

    fn advance(&mut self, link: &mut SidecarLink, dt_ns: u64) -> Result<RobotState, RigError> {
        if let SimTime::Virtual { now_ns, .. } = self.time {
            // The controller runs whole cycles: time passes to the end of the cycle `dt_ns`
            // ends in.
            let end = (now_ns + dt_ns).div_ceil(CYCLE_NS) * CYCLE_NS;
            let mut now = now_ns;
            while now < end {
                let until = (now + STEP_NS).min(end);
                link.grant(until)?;
                let state = link
                    .wait_for_state(CONTROLLER_TIMEOUT, "the controller's granted cycles", |s| {
                        s.time_ns >= until
                    })
                    .map_err(RigError::ControllerStopped)?;
                now = until;
                if let SimTime::Virtual { now_ns, .. } = &mut self.time {
                    *now_ns = now;
                }
                self.follow(state);
            }
        } else {
            let end = Instant::now() + Duration::from_nanos(dt_ns);
            loop {
                let now = Instant::now();
                if now >= end {
                    break;
                }
                std::thread::sleep((end - now).min(Duration::from_nanos(STEP_NS)));
                let state = link.latest_state().ok_or(RigError::NoState)?;
                self.follow(state);
            }
        }
        Ok(self.latest)
    }

    fn capture(&mut self, link: &mut SidecarLink) -> Result<(RgbdFrame, RobotState), RigError> {
        let state = match self.time {
            SimTime::Virtual { .. } => self.latest,
            SimTime::Wall => {
                let state = link.latest_state().ok_or(RigError::NoState)?;
                self.follow(state);
                state
            }
        };
        let timed = self
            .camera
            .capture(&state)?
            .expect("the simulated camera renders a frame for every rigid pose");
        Ok((timed.frame, state))
    }

    fn processed(&mut self, link: &mut SidecarLink, capture_ns: u64) -> Result<(), RigError> {
        if let SimTime::Virtual { now_ns, latency } = self.time {
            let ready = capture_ns + ((latency.camera_ms + latency.perception_ms) * 1e6) as u64;
            if ready > now_ns {
                self.advance(link, ready - now_ns)?;
            }
        }
        Ok(())
    }
}

impl<C: SimulatedCamera> SimWorld for SimRig<C> {
    fn sim_camera(&self) -> &dyn SimulatedCamera {
        &self.camera
    }
}
