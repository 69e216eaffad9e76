//! A rig judged against the simulation's truth: any rig over the simulated world (the
//! simulated rig, or the live rig whose camera is the simulated one) wrapped so that every ΔT
//! estimate and every alignment is scored, and the TCP's path traced, without the rig itself
//! knowing — the live rig stays the one that runs on a real arm.

use nalgebra::Isometry3;
use osil_shared::frame::RgbdFrame;
use osil_shared::frame_source::FrameSource;
use osil_shared::ipc::RobotState;
use osil_shared::se3::isometry_from_franka;
use osil_sim::score::TrialScorer;
use osil_sim::SimulatedCamera;

use crate::link::SidecarLink;
use crate::run::operator::{Approval, Motion};
use crate::run::rig::{Rig, RigError};

/// A rig whose camera looks at the simulated world.
pub trait SimWorld {
    /// The simulated camera and its world.
    fn sim_camera(&self) -> &dyn SimulatedCamera;
    /// How far each frame's exposure, as the camera's own clock stamped it and the rig's
    /// mapping put it on the controller's clock, lay from the true exposure (|µs|); empty
    /// where frames carry the controller's clock already.
    fn camera_clock_errors_us(&self) -> Vec<f64> {
        Vec::new()
    }
}

/// One point of a traced TCP path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceSample {
    /// Rig time (s).
    pub t_s: f64,
    /// TCP position in the base frame (m).
    pub position: [f64; 3],
    /// The controller's mode code.
    pub mode: u32,
}

/// `rig`, scored by `scorer` and (when asked) traced.
pub struct Judged<R> {
    rig: R,
    scorer: TrialScorer,
    trace: Option<Vec<TraceSample>>,
}

impl<R: Rig + SimWorld> Judged<R> {
    /// Judges `rig` with `scorer`; traces the TCP path if `trace`.
    pub fn new(rig: R, scorer: TrialScorer, trace: bool) -> Self {
        Self {
            rig,
            scorer,
            trace: trace.then(Vec::new),
        }
    }

    /// The judged rig.
    pub fn rig(&self) -> &R {
        &self.rig
    }

    /// The scores so far.
    pub fn scores(&self) -> &TrialScorer {
        &self.scorer
    }

    /// The TCP path traced so far (empty when not traced).
    pub fn take_trace(&mut self) -> Vec<TraceSample> {
        self.trace.take().unwrap_or_default()
    }

    /// The TCP in the world at `state`.
    fn tcp_in_world(&self, state: &RobotState) -> Option<Isometry3<f64>> {
        let t_o_ee = isometry_from_franka(&state.o_t_ee).ok()?;
        Some(self.rig.sim_camera().robot_base() * t_o_ee)
    }
}

impl<R: Rig + SimWorld> Rig for Judged<R> {
    fn camera(&self) -> &dyn FrameSource {
        self.rig.camera()
    }

    fn hand_eye(&self) -> Isometry3<f64> {
        self.rig.hand_eye()
    }

    fn now_ns(&self) -> u64 {
        self.rig.now_ns()
    }

    fn advance(&mut self, link: &mut SidecarLink, dt_ns: u64) -> Result<RobotState, RigError> {
        let state = self.rig.advance(link, dt_ns)?;
        if let Some(trace) = &mut self.trace {
            let p = &state.o_t_ee;
            trace.push(TraceSample {
                t_s: state.time_ns as f64 / 1e9,
                position: [p[12], p[13], p[14]],
                mode: state.mode,
            });
        }
        Ok(state)
    }

    fn capture(&mut self, link: &mut SidecarLink) -> Result<(RgbdFrame, RobotState), RigError> {
        self.rig.capture(link)
    }

    fn processed(&mut self, link: &mut SidecarLink, capture_ns: u64) -> Result<(), RigError> {
        self.rig.processed(link, capture_ns)
    }

    fn estimated(&mut self, subtask: usize, at: &RobotState, delta_cam: &Isometry3<f64>) {
        if let Some(tcp) = self.tcp_in_world(at) {
            let camera = self.rig.sim_camera();
            let x = camera.hand_eye();
            self.scorer
                .estimate(subtask, camera.world(), &(tcp * x), &x, delta_cam);
        }
        self.rig.estimated(subtask, at, delta_cam);
    }

    fn aligned(&mut self, subtask: usize, state: &RobotState) {
        if let Some(tcp) = self.tcp_in_world(state) {
            self.scorer
                .aligned(subtask, self.rig.sim_camera().world(), &tcp);
        }
        self.rig.aligned(subtask, state);
    }

    fn settled(&mut self, state: &RobotState) {
        self.rig.settled(state);
    }

    fn approve(&mut self, motion: &Motion) -> Result<Approval, RigError> {
        self.rig.approve(motion)
    }
}
