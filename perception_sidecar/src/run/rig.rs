//! The rig the sequencer works on: a camera on the arm and the passage of time. The
//! simulated rig renders the world from the arm's reported pose and lets the world follow the
//! arm; on the virtual clock it grants the controller time step by step and models the
//! camera's and perception's latency, on the wall clock it just waits.

use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use nalgebra::Isometry3;
use osil_shared::camera::CameraIntrinsics;
use osil_shared::ipc::{Phase, Reason, RobotState, Status};
use serde::{Deserialize, Serialize};

use super::report::TraceSample;
use super::score::TrialScorer;
use crate::align::frame::RgbdFrame;
use crate::link::client::command_answer;
use crate::link::SidecarLink;
use crate::sim::SimCamera;

/// Time the world advances per step: physics follows the arm at this rate, and virtual time
/// is granted in such steps (well inside the controller's watchdog).
pub const STEP_NS: u64 = 10_000_000;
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

/// What the sequencer needs from a rig.
pub trait Rig {
    /// The camera's intrinsics.
    fn intrinsics(&self) -> &CameraIntrinsics;
    /// The hand-eye calibration `T_ee_cam`.
    fn hand_eye(&self) -> Isometry3<f64>;
    /// The rig's time now (ns, the clock the controller stamps states with).
    fn now_ns(&self) -> u64;
    /// Lets about `dt_ns` pass with the arm under the controller; returns the newest state.
    fn advance(&mut self, link: &mut SidecarLink, dt_ns: u64) -> anyhow::Result<RobotState>;
    /// Takes a frame now: the image and the robot state at its exposure.
    fn capture(&mut self, link: &mut SidecarLink) -> anyhow::Result<(RgbdFrame, RobotState)>;
    /// Called when the frame exposed at `capture_ns` has been processed: on the virtual clock
    /// the modelled latency passes, on the wall clock it already has.
    fn processed(&mut self, link: &mut SidecarLink, capture_ns: u64) -> anyhow::Result<()>;
    /// Called with each ΔT estimate and the state at its frame's exposure (a simulated rig
    /// scores it against its ground truth; nothing flows back).
    fn estimated(&mut self, _subtask: usize, _at: &RobotState, _delta_cam: &Isometry3<f64>) {}
    /// Called once the arm rests aligned for `subtask` (a simulated rig scores it).
    fn aligned(&mut self, _subtask: usize, _state: &RobotState) {}
}

/// Time on the simulated rig.
enum SimTime {
    /// Granted to the controller step by step.
    Virtual { now_ns: u64, latency: LatencyModel },
    /// The wall clock (`CLOCK_MONOTONIC`, as the controller stamps it).
    Wall,
}

/// The simulated camera on the arm, on the virtual or the wall clock.
pub struct SimRig {
    camera: SimCamera,
    time: SimTime,
    latest: RobotState,
    /// Scores against the ground truth, when judged.
    scorer: Option<TrialScorer>,
    /// The TCP path, when traced.
    trace: Option<Vec<TraceSample>>,
}

impl SimRig {
    /// A rig around `camera` whose controller serves on the virtual clock (its states carry
    /// virtual time); `latest` is the controller's newest state.
    pub fn on_virtual_clock(camera: SimCamera, latest: RobotState, latency: LatencyModel) -> Self {
        Self {
            camera,
            time: SimTime::Virtual {
                now_ns: latest.time_ns,
                latency,
            },
            latest,
            scorer: None,
            trace: None,
        }
    }

    /// A rig around `camera` on the wall clock.
    pub fn on_wall_clock(camera: SimCamera, latest: RobotState) -> Self {
        Self {
            camera,
            time: SimTime::Wall,
            latest,
            scorer: None,
            trace: None,
        }
    }

    /// Scores every estimate and alignment with `scorer` from now on.
    pub fn judge_with(&mut self, scorer: TrialScorer) {
        self.scorer = Some(scorer);
    }

    /// The scores so far (None when not judged).
    pub fn scores(&self) -> Option<&TrialScorer> {
        self.scorer.as_ref()
    }

    fn tcp_in_world(&self, state: &RobotState) -> Option<Isometry3<f64>> {
        let t_o_ee = osil_shared::se3::isometry_from_franka(&state.o_t_ee).ok()?;
        Some(self.camera.robot_base() * t_o_ee)
    }

    /// The simulated camera and its world.
    pub fn camera(&self) -> &SimCamera {
        &self.camera
    }

    /// Records the TCP path from now on (into `buffer`).
    pub fn trace_into(&mut self, buffer: Vec<TraceSample>) {
        self.trace = Some(buffer);
    }

    /// The TCP path recorded so far (empty when not traced).
    pub fn take_trace(&mut self) -> Vec<TraceSample> {
        self.trace.take().unwrap_or_default()
    }

    fn follow(&mut self, state: RobotState) {
        self.camera.follow(&state);
        if let Some(trace) = &mut self.trace {
            let p = &state.o_t_ee;
            trace.push(TraceSample {
                t_s: state.time_ns as f64 / 1e9,
                position: [p[12], p[13], p[14]],
                mode: state.mode,
            });
        }
        self.latest = state;
    }
}

impl Rig for SimRig {
    fn intrinsics(&self) -> &CameraIntrinsics {
        self.camera.intrinsics()
    }

    fn hand_eye(&self) -> Isometry3<f64> {
        self.camera.hand_eye()
    }

    fn now_ns(&self) -> u64 {
        match self.time {
            SimTime::Virtual { now_ns, .. } => now_ns,
            SimTime::Wall => osil_shared::clock::now_ns(),
        }
    }

    fn advance(&mut self, link: &mut SidecarLink, dt_ns: u64) -> anyhow::Result<RobotState> {
        if let SimTime::Virtual { now_ns, .. } = self.time {
            let end = now_ns + dt_ns;
            let mut now = now_ns;
            while now < end {
                let until = (now + STEP_NS).min(end);
                link.grant(until)?;
                let state = link
                    .wait_for_state(CONTROLLER_TIMEOUT, "the controller's granted cycles", |s| {
                        s.time_ns >= until
                    })
                    .context("the controller stopped answering on the virtual clock")?;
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
                let state = link
                    .latest_state()
                    .context("no robot state from the controller")?;
                self.follow(state);
            }
        }
        Ok(self.latest)
    }

    fn capture(&mut self, link: &mut SidecarLink) -> anyhow::Result<(RgbdFrame, RobotState)> {
        let state = match self.time {
            SimTime::Virtual { .. } => self.latest,
            SimTime::Wall => {
                let state = link
                    .latest_state()
                    .context("no robot state from the controller")?;
                self.follow(state);
                state
            }
        };
        let frame = self
            .camera
            .capture(&state)
            .context("the controller reported a non-rigid pose")?;
        Ok((frame, state))
    }

    fn processed(&mut self, link: &mut SidecarLink, capture_ns: u64) -> anyhow::Result<()> {
        if let SimTime::Virtual { now_ns, latency } = self.time {
            let ready = capture_ns + ((latency.camera_ms + latency.perception_ms) * 1e6) as u64;
            if ready > now_ns {
                self.advance(link, ready - now_ns)?;
            }
        }
        Ok(())
    }

    fn estimated(&mut self, subtask: usize, at: &RobotState, delta_cam: &Isometry3<f64>) {
        let tcp = self.tcp_in_world(at);
        if let (Some(scorer), Some(tcp)) = (&mut self.scorer, tcp) {
            let x = self.camera.hand_eye();
            scorer.estimate(subtask, self.camera.world(), &(tcp * x), &x, delta_cam);
        }
    }

    fn aligned(&mut self, subtask: usize, state: &RobotState) {
        let tcp = self.tcp_in_world(state);
        if let (Some(scorer), Some(tcp)) = (&mut self.scorer, tcp) {
            scorer.aligned(subtask, self.camera.world(), &tcp);
        }
    }
}

/// Why a command did not reach the phase waited for.
#[derive(Debug, Clone, PartialEq)]
pub enum CommandFailure {
    /// The controller faulted or refused it, for this reason.
    Fault(Reason, String),
    /// It did not get there within the rig time allowed.
    Timeout,
}

/// Lets rig time pass until the controller reports command `seq` in one of `phases`, a fault
/// about it, or `timeout_ns` of rig time went by. Link trouble is an `Err`.
pub fn await_command(
    rig: &mut dyn Rig,
    link: &mut SidecarLink,
    seq: u64,
    phases: &[Phase],
    timeout_ns: u64,
) -> anyhow::Result<Result<Status, CommandFailure>> {
    let deadline = rig.now_ns() + timeout_ns;
    loop {
        match command_answer(link.statuses(), seq, phases) {
            Some(Ok(s)) => return Ok(Ok(s)),
            Some(Err(s)) => {
                let reason = Reason::from_code(s.reason).unwrap_or(Reason::ArmFailed);
                return Ok(Err(CommandFailure::Fault(reason, s.detail_text())));
            }
            None => {}
        }
        if rig.now_ns() > deadline {
            return Ok(Err(CommandFailure::Timeout));
        }
        rig.advance(link, STEP_NS)?;
    }
}

/// Lets rig time pass until the arm rests: the commanded pose has not moved over the last
/// step and the measured pose is within 0.5 mm of it; fails after `timeout_ns`.
pub fn await_rest(
    rig: &mut dyn Rig,
    link: &mut SidecarLink,
    timeout_ns: u64,
) -> anyhow::Result<RobotState> {
    use osil_shared::se3::{isometry_from_franka, rotation_distance, translation_distance};
    let deadline = rig.now_ns() + timeout_ns;
    let mut previous = rig.advance(link, STEP_NS)?;
    loop {
        let state = rig.advance(link, STEP_NS)?;
        let pose =
            |m: &[f64; 16]| isometry_from_franka(m).unwrap_or_else(|_| Isometry3::identity());
        let (c0, c1, m1) = (
            pose(&previous.o_t_ee_c),
            pose(&state.o_t_ee_c),
            pose(&state.o_t_ee),
        );
        if translation_distance(&c0, &c1) < 1e-5
            && rotation_distance(&c0, &c1) < 1e-4
            && translation_distance(&c1, &m1) < 5e-4
        {
            return Ok(state);
        }
        if rig.now_ns() > deadline {
            bail!(
                "the arm did not come to rest within {} s",
                timeout_ns as f64 / 1e9
            );
        }
        previous = state;
    }
}
