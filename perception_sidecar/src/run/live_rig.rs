//! The rig on a real arm: frames from any [`FrameSource`] (the RealSense, a recording, or a
//! simulated camera that does not say so), on the wall clock, each paired with the arm's pose
//! at its exposure from the controller's state history — never with the newest state.
//!
//! A frame is used only if it was exposed after the arm last came to rest (a camera queue may
//! still hold one taken while it moved) and is younger than the controller's correction age
//! limit (the correction made from it would be refused). The camera's `follow` gets the arm's
//! states in order, every [`STEP_NS`] of them, as a real camera's world would see them.
//!
//! On a real arm the rig also carries the hand-eye calibration the run uses (made elsewhere,
//! or by `calibrate`), the operator who approves each motion phase (`--confirm`), and the
//! stop request of a Ctrl-C or SIGTERM: every wait of the sequencer passes through the rig,
//! so a stop request ends the run within one step, and the caller brakes the arm.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use nalgebra::Isometry3;
use osil_shared::clock::now_ns;
use osil_shared::frame::RgbdFrame;
use osil_shared::frame_source::FrameSource;
use osil_shared::ipc::RobotState;

use super::operator::{Approval, Motion, Operator};
use super::rig::{Rig, RigError, STEP_NS};
use crate::link::state_history::StateHistory;
use crate::link::SidecarLink;

/// How long a capture waits for a frame it may use before the camera counts as stopped.
pub const FRAME_PATIENCE: Duration = Duration::from_secs(2);
/// How long a frame waits for the states up to its exposure to arrive.
const PAIRING_PATIENCE: Duration = Duration::from_millis(100);

/// Frames a capture passed over, by why.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct SkippedFrames {
    /// Exposed before the arm last came to rest.
    pub before_rest: u64,
    /// Older than the correction age limit when taken.
    pub too_old: u64,
}

/// A camera on the arm, on the wall clock.
pub struct LiveRig<C: FrameSource> {
    camera: C,
    history: StateHistory,
    latest: RobotState,
    /// Frames exposed before this (ns) are not used: the arm last came to rest then.
    rest_ns: u64,
    max_age_ns: u64,
    /// The last state the camera's world followed (ns).
    followed_ns: u64,
    skipped: SkippedFrames,
    hand_eye: Isometry3<f64>,
    operator: Option<Box<dyn Operator>>,
    stop: Option<Arc<AtomicBool>>,
}

impl<C: FrameSource> LiveRig<C> {
    /// A rig around `camera`, pairing frames through `history`; frames older than
    /// `max_age_ms` (the controller's `tracking.max_age_ms`) are not used. `latest` is the
    /// controller's newest state.
    pub fn new(camera: C, history: StateHistory, latest: RobotState, max_age_ms: f64) -> Self {
        Self {
            history,
            latest,
            rest_ns: 0,
            max_age_ns: (max_age_ms * 1e6) as u64,
            followed_ns: latest.time_ns,
            skipped: SkippedFrames::default(),
            hand_eye: camera.hand_eye(),
            camera,
            operator: None,
            stop: None,
        }
    }

    /// The rig with `t_ee_cam`, a calibration made elsewhere, in place of the camera's own.
    pub fn calibrated(mut self, t_ee_cam: Isometry3<f64>) -> Self {
        self.hand_eye = t_ee_cam;
        self
    }

    /// The rig with `operator` approving each motion phase.
    pub fn attended(mut self, operator: Box<dyn Operator>) -> Self {
        self.operator = Some(operator);
        self
    }

    /// The rig ending the run ([`RigError::Interrupted`]) once `stop` is set.
    pub fn stoppable(mut self, stop: Arc<AtomicBool>) -> Self {
        self.stop = Some(stop);
        self
    }

    /// An error if a stop was requested.
    fn check_stop(&self) -> Result<(), RigError> {
        match &self.stop {
            Some(stop) if stop.load(Ordering::Acquire) => {
                Err(RigError::Interrupted("a stop was requested"))
            }
            _ => Ok(()),
        }
    }

    /// The camera.
    pub fn source(&self) -> &C {
        &self.camera
    }

    /// The frames passed over so far.
    pub fn skipped(&self) -> SkippedFrames {
        self.skipped
    }

    /// Lets the camera's world follow the arm up to the newest state, one state per
    /// [`STEP_NS`], in order.
    fn follow_history(&mut self) {
        let Some(newest) = self.history.newest() else {
            return;
        };
        while self.followed_ns + STEP_NS <= newest.time_ns {
            self.followed_ns += STEP_NS;
            if let Ok(state) = self.history.at(self.followed_ns) {
                self.camera.follow(&state);
            }
        }
        if newest.time_ns > self.latest.time_ns {
            self.latest = newest;
        }
    }
}

impl<C: FrameSource> Rig for LiveRig<C> {
    fn camera(&self) -> &dyn FrameSource {
        &self.camera
    }

    fn hand_eye(&self) -> Isometry3<f64> {
        self.hand_eye
    }

    fn now_ns(&self) -> u64 {
        now_ns()
    }

    fn advance(&mut self, link: &mut SidecarLink, dt_ns: u64) -> Result<RobotState, RigError> {
        self.check_stop()?;
        let end = Instant::now() + Duration::from_nanos(dt_ns);
        loop {
            self.follow_history();
            let now = Instant::now();
            if now >= end {
                break;
            }
            std::thread::sleep((end - now).min(Duration::from_nanos(STEP_NS)));
        }
        self.latest = link.latest_state().ok_or(RigError::NoState)?;
        Ok(self.latest)
    }

    fn capture(&mut self, link: &mut SidecarLink) -> Result<(RgbdFrame, RobotState), RigError> {
        let start = Instant::now();
        loop {
            self.check_stop()?;
            self.follow_history();
            if let Some(state) = link.latest_state() {
                self.latest = state;
            }
            let Some(timed) = self.camera.capture(&self.latest)? else {
                return Err(RigError::CameraEnded);
            };
            let age_ns = now_ns().saturating_sub(timed.exposure_ns);
            if timed.exposure_ns < self.rest_ns {
                self.skipped.before_rest += 1;
            } else if age_ns > self.max_age_ns {
                self.skipped.too_old += 1;
            } else {
                let at = self
                    .history
                    .wait_at(timed.exposure_ns, PAIRING_PATIENCE)
                    .map_err(RigError::Pairing)?;
                return Ok((timed.frame, at));
            }
            if start.elapsed() > FRAME_PATIENCE {
                return Err(RigError::NoFreshFrame {
                    seconds: FRAME_PATIENCE.as_secs_f64(),
                    age_ms: age_ns as f64 / 1e6,
                });
            }
        }
    }

    fn processed(&mut self, _link: &mut SidecarLink, _capture_ns: u64) -> Result<(), RigError> {
        Ok(())
    }

    fn settled(&mut self, state: &RobotState) {
        self.rest_ns = self.rest_ns.max(state.time_ns);
    }

    fn approve(&mut self, motion: &Motion) -> Result<Approval, RigError> {
        let approval = match self.operator.as_mut().map(|o| o.approve(motion)) {
            None => Approval::Unattended,
            Some(true) => Approval::Approved,
            Some(false) => Approval::Declined,
        };
        self.check_stop()?;
        Ok(approval)
    }
}
