//! The ALIGN loop of one subtask, as a small state machine:
//!
//! - **aligning**: capture a frame, find the target, estimate `ΔT_cam`, send
//!   `ΔT_ee = X·ΔT_cam·X⁻¹` (shortened to a step the controller accepts) and, with the full
//!   step, wait for the arm to rest; converged when `‖ΔT_cam − I‖_F` is below the plan's
//!   threshold (a target the image border cuts off is only centred, never converged);
//! - **searching**: the target was not found in [`SequencerConfig::lost_frames`] frames in a
//!   row; move to the next search pose and open the alignment again;
//! - **settling**: converged; wait for the controller to finish the last correction.
//!
//! It ends in success, or in a named [`Failure`]: target lost (no search pose left), no
//! convergence (iterations used up), or the controller's.

use std::path::PathBuf;
use std::time::Instant;

use nalgebra::{Isometry3, Translation3, Vector2, Vector3};
use osil_shared::camera::CameraIntrinsics;
use osil_shared::frame::RgbdFrame;
use osil_shared::ipc::{Phase, Reason, RobotState};
use osil_shared::plan::PlanSubtask;
use osil_shared::se3::{
    delta_ee_from_delta_cam, isometry_from_franka, isometry_from_rows, isometry_to_franka,
};

use super::config::{SequencerConfig, Update};
use super::operator::{Approval, Extent, Motion};
use super::outcome::{controller_failure, Failure, Iteration, SubtaskOutcome};
use super::rig::{await_command, await_rest, await_taken, move_to, Rig, RigError, STEP_NS};
use super::SequencerError;
use crate::align::pipeline::{
    align_live_into, Alignment, LiveTarget, PreparedKeyframe, Prior, Seen,
};
use crate::align::AlignError;
use crate::cloud::{valid_depth, DepthFilter};
use crate::link::SidecarLink;
use crate::localize::{KeyframeObject, PreparedTarget, TargetLocalizer};
use crate::plan_dir::LoadedPlan;
use crate::runlog::{CloudKind, Entry, Estimate, LogSink, Moment};

/// How far farther back than centring alone (a fraction of the keyframe target's depth) each
/// further look in a row at a cut-off target takes the camera. Centring alone can stall: a
/// long target turned across the image stays cut off at both ends however it is centred, and
/// its turn is never taken; from farther back it comes whole into view, and is registered.
const CUT_OFF_BACK_OFF: f64 = 0.2;

/// How long the controller may take to open an alignment (ns).
const OPEN_TIMEOUT_NS: u64 = 1_000_000_000;
/// How long the arm may take to come to rest after a full step (ns).
const REST_TIMEOUT_NS: u64 = 10_000_000_000;
/// How long a correction may take to reach the controller's cycles (ns).
const TAKEN_TIMEOUT_NS: u64 = 1_000_000_000;
/// How long the controller may take to finish the converged correction (ns).
const SETTLE_TIMEOUT_NS: u64 = 10_000_000_000;
/// How long the move to a search pose may take (ns).
const SEARCH_MOVE_TIMEOUT_NS: u64 = 20_000_000_000;

/// Where an ALIGN loop stands.
enum State {
    /// Looking at the target from where the arm is.
    Aligning,
    /// The target is out of view: look from this pose next.
    Searching(Isometry3<f64>),
    /// Converged: waiting for the last correction to finish.
    Settling,
}

/// What one look at the target gave.
enum Look {
    /// The target was not found in this frame (why, and the frame).
    Missed(AlignError, RgbdFrame),
    /// A correction was sent; whether it was the converged one.
    Corrected { converged: bool },
    /// The operator approved the alignment from this estimate: look again with a fresh frame
    /// (this one aged while they answered) and correct from that.
    Approved,
    /// The alignment cannot go on: the operator did not approve it, or the arm did not come
    /// to rest after a correction (a reflex, a contact holding it off the commanded pose).
    Failed(Failure),
}

/// How long a look took before its correction (ms).
#[derive(Debug, Clone, Copy)]
struct Timing {
    /// Grabbing (or rendering) the frame, wall time.
    capture_ms: f64,
    /// Its exposure → the estimate, on the rig's clock.
    exposure_to_estimate_ms: f64,
}

/// Where `subtask`'s keyframe camera was in the base frame, from the demonstration's pose
/// there and the hand-eye transform `hand_eye`.
fn keyframe_camera(subtask: &PlanSubtask, hand_eye: &Isometry3<f64>) -> Option<Isometry3<f64>> {
    let t_o_ee = isometry_from_rows(&subtask.keyframe_pose?).ok()?;
    Some(t_o_ee * hand_eye)
}

/// Logs subtask `k`'s keyframe keypoints at `t_ns`.
fn log_keyframe(log: &LogSink, t_ns: u64, k: usize, keyframe: &PreparedKeyframe) {
    let at = Moment {
        t_ns,
        subtask: k,
        look: 0,
    };
    let cloud = &keyframe.cloud;
    let points = cloud
        .points
        .iter()
        .copied()
        .zip(cloud.colors.iter().copied());
    log.log(Entry::Cloud(at, CloudKind::Keyframe, points.collect()));
}

/// One subtask's ALIGN loop: the keyframe prepared once, the localiser primed with its object.
pub struct AlignLoop<'p> {
    subtask: &'p PlanSubtask,
    k: usize,
    keyframe: PreparedKeyframe,
    target: Box<dyn PreparedTarget + 'p>,
    camera: CameraIntrinsics,
    hand_eye: Isometry3<f64>,
    config: &'p SequencerConfig,
    /// How errors name the live frames.
    live_path: PathBuf,
    /// The alignment command's number (a new one after each search move).
    align_seq: u64,
    /// Frames in a row in which the target was not found.
    lost: usize,
    /// Looks in a row at a target the image border cut off.
    cut_off: usize,
    /// Frames captured.
    frames: usize,
    /// Search poses used.
    searched: usize,
    /// The last estimate's `‖ΔT_cam − I‖_F`.
    last_error: f64,
    /// Where the last registered estimate puts the keyframe's camera in the base frame
    /// (`T_O_cam(live)·ΔT_cam`): the target stands still while the arm aligns, so with the
    /// arm's pose at the next exposure it gives that frame's expected `ΔT_cam`, a guess the
    /// registration tries beside its own starts and whose turn it prefers among those a
    /// symmetric target fits equally.
    t_o_cam_keyframe: Option<Isometry3<f64>>,
    /// Where the demonstration's keyframe camera was in the base frame: before the first
    /// estimate, the turn the registration prefers (the target as the demonstration saw it;
    /// of a box's two fitting turns, the one the arm can follow through the subtask as the
    /// demonstration did).
    t_o_cam_demo: Option<Isometry3<f64>>,
    /// Whether the rig approved corrections since the alignment was last opened.
    approved: bool,
    /// The run's log, if it keeps one.
    log: Option<LogSink>,
}

impl<'p> AlignLoop<'p> {
    /// Prepares subtask `k` of `plan`: its keyframe's keypoints and the localiser's target;
    /// [`AlignLoop::run`] logs into `log`.
    pub fn new(
        plan: &'p LoadedPlan,
        k: usize,
        rig: &dyn Rig,
        config: &'p SequencerConfig,
        localizer: &'p dyn TargetLocalizer,
        log: Option<LogSink>,
    ) -> Result<Self, SequencerError> {
        let subtask = &plan.plan.subtasks[k];
        let keyframe_error = |source| SequencerError::Keyframe {
            subtask: k,
            name: subtask.name.clone(),
            source: Box::new(source),
        };
        let key = &plan.keyframes[k];
        let key_path = plan.keyframe_path(k);
        let keyframe = PreparedKeyframe::new(
            &key.frame,
            &plan.camera,
            &key.mask,
            &config.align,
            &key_path,
        )
        .map_err(keyframe_error)?;
        let target = localizer
            .prepare(&KeyframeObject {
                frame: &key.frame,
                mask: &key.mask,
                camera: &plan.camera,
                signature: &keyframe.signature,
            })
            .map_err(|source| {
                keyframe_error(AlignError::Keyframe {
                    file: key_path.clone(),
                    source,
                })
            })?;
        Ok(Self {
            subtask,
            k,
            keyframe,
            target,
            camera: rig.camera().intrinsics(),
            hand_eye: rig.hand_eye(),
            config,
            live_path: PathBuf::from(format!("live view (subtask {k})")),
            align_seq: 0,
            lost: 0,
            cut_off: 0,
            frames: 0,
            searched: 0,
            last_error: f64::INFINITY,
            t_o_cam_keyframe: None,
            t_o_cam_demo: keyframe_camera(subtask, &rig.hand_eye()),
            approved: false,
            log,
        })
    }

    /// Runs the loop to its end, recording every estimate in `outcome` (and the keyframe's
    /// keypoints, then every look, in the log); returns why it failed, if it did.
    pub fn run(
        &mut self,
        rig: &mut dyn Rig,
        link: &mut SidecarLink,
        outcome: &mut SubtaskOutcome,
    ) -> Result<Option<Failure>, SequencerError> {
        if let Some(log) = &self.log {
            log_keyframe(log, rig.now_ns(), self.k, &self.keyframe);
        }
        if let Err(f) = self.open(rig, link)? {
            return Ok(Some(f));
        }
        let mut state = State::Aligning;
        loop {
            state = match state {
                State::Aligning => {
                    if outcome.iterations.len() >= self.config.max_iterations {
                        return Ok(Some(Failure::NoConvergence(self.last_error)));
                    }
                    match self.look(rig, link, outcome)? {
                        Look::Corrected { converged: true } => {
                            outcome.converged = true;
                            State::Settling
                        }
                        Look::Corrected { converged: false } | Look::Approved => State::Aligning,
                        Look::Failed(failure) => return Ok(Some(failure)),
                        Look::Missed(why, live) => match self.after_miss(why, &live) {
                            Ok(Some(pose)) => State::Searching(pose),
                            Ok(None) => State::Aligning,
                            Err(failure) => return Ok(Some(failure)),
                        },
                    }
                }
                State::Searching(pose) => {
                    if let Some(f) = self.look_from(rig, link, &pose)? {
                        return Ok(Some(f));
                    }
                    if let Err(f) = self.open(rig, link)? {
                        return Ok(Some(f));
                    }
                    State::Aligning
                }
                State::Settling => return Ok(self.settle(rig, link)?),
            }
        }
    }

    /// Opens the alignment on the controller (it accepts corrections for this subtask).
    fn open(
        &mut self,
        rig: &mut dyn Rig,
        link: &mut SidecarLink,
    ) -> Result<Result<(), Failure>, SequencerError> {
        let seq = link.align(self.k as u32)?;
        self.align_seq = seq;
        self.approved = false;
        Ok(
            await_command(rig, link, seq, &[Phase::Aligning], OPEN_TIMEOUT_NS)?
                .map(|_| ())
                .map_err(|f| controller_failure("align", f)),
        )
    }

    /// What the registration of a frame seen from `t_o_cam` knows besides the two views: the
    /// last estimate as a guess, the demonstration's turn, the vertical.
    fn prior(&self, t_o_cam: Option<Isometry3<f64>>) -> Prior {
        let relative = |keyframe: Option<Isometry3<f64>>| {
            t_o_cam
                .zip(keyframe)
                .map(|(live, keyframe)| keyframe.inverse() * live)
        };
        Prior {
            live_to_keyframe: relative(self.t_o_cam_keyframe),
            up: t_o_cam
                .map(|t| up_in(&t))
                .zip(self.t_o_cam_demo.map(|t| up_in(&t))),
            expected_turn: relative(self.t_o_cam_demo).map(|t| t.rotation),
        }
    }

    /// One frame: capture, align, and — when the target was found — correct.
    fn look(
        &mut self,
        rig: &mut dyn Rig,
        link: &mut SidecarLink,
        outcome: &mut SubtaskOutcome,
    ) -> Result<Look, SequencerError> {
        let t0 = Instant::now();
        let (live, at) = rig.capture(link)?;
        let capture_ms = t0.elapsed().as_secs_f64() * 1e3;
        self.frames += 1;
        if let Some(dir) = &self.config.save_frames {
            live.save(&dir.join(format!("{}_{}", self.k, self.frames)))?;
        }
        let t_o_cam = isometry_from_franka(&at.o_t_ee)
            .ok()
            .map(|t_o_ee| t_o_ee * self.hand_eye);
        let prior = self.prior(t_o_cam);
        let mut seen = Seen::default();
        let found = align_live_into(
            &self.keyframe,
            &live,
            &self.camera,
            LiveTarget::Localize(self.target.as_ref()),
            &prior,
            &self.config.align,
            &self.live_path,
            &mut seen,
        );
        let estimated_ns = rig.now_ns();
        self.log_look(&live, &at, seen, &found);
        let alignment = match found {
            Ok(a) => a,
            Err(e) => {
                rig.processed(link, at.time_ns)?;
                return Ok(Look::Missed(e, live));
            }
        };
        self.lost = 0;
        if !alignment.cut_off {
            // A cut-off target's registration is not trusted (only its centring is used).
            self.t_o_cam_keyframe = t_o_cam.map(|t| t * alignment.delta_cam);
        }
        rig.estimated(self.k, &at, &alignment.delta_cam);
        if let Some(answer) = self.ask_first(rig, link, &alignment, &at)? {
            return Ok(answer);
        }
        self.last_error = alignment.frobenius();
        let timing = Timing {
            capture_ms,
            exposure_to_estimate_ms: estimated_ns.saturating_sub(at.time_ns) as f64 / 1e6,
        };
        self.correct(rig, link, &alignment, &at, timing, outcome)
    }

    /// Logs one look: the frame (exposed at `at`), what the alignment saw in it, and its
    /// estimate or why it gave none.
    fn log_look(
        &self,
        live: &RgbdFrame,
        at: &RobotState,
        seen: Seen,
        found: &Result<Alignment, AlignError>,
    ) {
        let Some(log) = &self.log else {
            return;
        };
        let moment = Moment {
            t_ns: at.time_ns,
            subtask: self.k,
            look: self.frames,
        };
        log.log(Entry::Frame(moment, Box::new(live.clone()), self.hand_eye));
        if let Some(mask) = seen.mask {
            log.log(Entry::Mask(moment, Box::new(mask)));
        }
        if let Some(cloud) = seen.live_cloud {
            let points = cloud.points.into_iter().zip(cloud.colors);
            log.log(Entry::Cloud(moment, CloudKind::Live, points.collect()));
        }
        let estimate = match found {
            Ok(a) => Estimate {
                name: self.subtask.name.clone(),
                delta_cam: Some(isometry_to_franka(&a.delta_cam)),
                frobenius: Some(a.frobenius()),
                fitness: Some(a.fitness),
                rmse_m: Some(a.rmse_m),
                live_points: Some(a.live_points),
                cut_off: a.cut_off,
                timing_ms: Some([
                    a.timing_ms.localize,
                    a.timing_ms.keypoints,
                    a.timing_ms.prepare,
                    a.timing_ms.register,
                    a.timing_ms.total,
                ]),
                missed: None,
            },
            Err(e) => Estimate {
                name: self.subtask.name.clone(),
                delta_cam: None,
                frobenius: None,
                fitness: None,
                rmse_m: None,
                live_points: None,
                cut_off: false,
                timing_ms: None,
                missed: Some(e.to_string()),
            },
        };
        log.log(Entry::Estimate(moment, Box::new(estimate)));
    }

    /// Before the first correction since the alignment opened, asks the rig whether the
    /// alignment `alignment` starts (from the frame exposed at `at`) may go ahead: `None` to
    /// go on with this estimate, else what this look came to.
    fn ask_first(
        &mut self,
        rig: &mut dyn Rig,
        link: &mut SidecarLink,
        alignment: &Alignment,
        at: &RobotState,
    ) -> Result<Option<Look>, SequencerError> {
        if self.approved {
            return Ok(None);
        }
        self.approved = true;
        let motion = self.align_motion(alignment);
        Ok(match rig.approve(&motion)? {
            Approval::Unattended => None,
            Approval::Approved => {
                rig.processed(link, at.time_ns)?;
                Some(Look::Approved)
            }
            Approval::Declined => Some(Look::Failed(Failure::Declined(motion.to_string()))),
        })
    }

    /// The alignment phase about to start, `alignment` its first estimate (the rig approves it
    /// before the first correction).
    fn align_motion(&self, alignment: &Alignment) -> Motion {
        let delta_cam = if alignment.cut_off {
            alignment.centring_delta_cam
        } else {
            alignment.delta_cam
        };
        let step = limit_step(
            &delta_ee_from_delta_cam(&self.hand_eye, &delta_cam),
            self.config.max_step_m,
            self.config.max_step_deg.to_radians(),
        );
        Motion::Align {
            subtask: self.k,
            name: self.subtask.name.clone(),
            first: Extent::of(&step),
            max_step: Extent {
                m: self.config.max_step_m,
                deg: self.config.max_step_deg,
            },
            max_steps: self.config.max_iterations,
        }
    }

    /// Sends the correction `alignment` asks for (only a centring step when the border cuts
    /// the target off, from farther back at each further cut-off look), lets the arm follow
    /// it, and records the estimate; returns whether it was the converged one, or why the arm
    /// did not come to rest after it.
    fn correct(
        &mut self,
        rig: &mut dyn Rig,
        link: &mut SidecarLink,
        alignment: &Alignment,
        at: &RobotState,
        timing: Timing,
        outcome: &mut SubtaskOutcome,
    ) -> Result<Look, SequencerError> {
        let converged = !alignment.cut_off && self.last_error < self.subtask.convergence_threshold;
        self.cut_off = if alignment.cut_off {
            self.cut_off + 1
        } else {
            0
        };
        let delta_cam = if alignment.cut_off {
            let back = CUT_OFF_BACK_OFF * (self.cut_off - 1) as f64 * self.keyframe.depth_m();
            alignment.centring_delta_cam * Translation3::new(0.0, 0.0, -back)
        } else {
            alignment.delta_cam
        };
        let delta_ee = limit_step(
            &delta_ee_from_delta_cam(&self.hand_eye, &delta_cam),
            self.config.max_step_m,
            self.config.max_step_deg.to_radians(),
        );
        rig.processed(link, at.time_ns)?;
        let rejected_before = at.corrections_rejected;
        let seq = link.send_correction(self.k as u32, &delta_ee, at.time_ns, converged)?;
        let (state, unrest) = self.follow(rig, link, seq, rejected_before, converged)?;
        outcome.iterations.push(Iteration {
            frobenius: self.last_error,
            fitness: alignment.fitness,
            capture_ms: timing.capture_ms,
            stages: alignment.timing_ms,
            exposure_to_estimate_ms: timing.exposure_to_estimate_ms,
            photon_to_motion_ms: applied_after(&state, seq, at.time_ns),
            refused: (state.corrections_rejected > rejected_before)
                .then(|| Reason::from_code(state.last_rejection).map_or("unknown", Reason::name)),
            cut_off: alignment.cut_off,
        });
        Ok(match unrest {
            Some(failure) => Look::Failed(failure),
            None => Look::Corrected { converged },
        })
    }

    /// Lets the arm follow correction `seq` (sent when the controller had refused
    /// `rejected_before`): with full steps, until it rests after it — or why it did not —,
    /// else one step on. Returns the state then.
    fn follow(
        &self,
        rig: &mut dyn Rig,
        link: &mut SidecarLink,
        seq: u64,
        rejected_before: u64,
        converged: bool,
    ) -> Result<(RobotState, Option<Failure>), RigError> {
        if self.config.update != Update::FullStep || converged {
            return Ok((rig.advance(link, STEP_NS)?, None));
        }
        // The arm rests before the correction reaches it, too: wait for it first.
        await_taken(rig, link, seq, rejected_before, TAKEN_TIMEOUT_NS)?;
        Ok(match await_rest(rig, link, REST_TIMEOUT_NS)? {
            Ok(state) => (state, None),
            Err(f) => {
                let what = format!("coming to rest after correction {seq}");
                (
                    rig.advance(link, STEP_NS)?,
                    Some(controller_failure(&what, f)),
                )
            }
        })
    }

    /// After a frame without the target (`why`, seen in `live`): keep looking from here for
    /// [`SequencerConfig::lost_frames`] frames, then the next search pose; target lost when
    /// none is left.
    fn after_miss(
        &mut self,
        why: AlignError,
        live: &RgbdFrame,
    ) -> Result<Option<Isometry3<f64>>, Failure> {
        self.lost += 1;
        if self.lost < self.config.lost_frames {
            return Ok(None);
        }
        let poses = search_poses(
            self.subtask,
            self.config,
            live,
            &self.camera,
            &self.hand_eye,
        );
        let Some(&pose) = poses.get(self.searched) else {
            return Err(Failure::TargetLost(why.to_string()));
        };
        self.searched += 1;
        self.lost = 0;
        Ok(Some(pose))
    }

    /// Moves to `pose` (`O_T_EE`) to look for the target from there, once the rig approves.
    fn look_from(
        &self,
        rig: &mut dyn Rig,
        link: &mut SidecarLink,
        pose: &Isometry3<f64>,
    ) -> Result<Option<Failure>, SequencerError> {
        let here = rig.advance(link, STEP_NS)?;
        let from = isometry_from_franka(&here.o_t_ee_c).unwrap_or(*pose);
        let motion = Motion::Search {
            subtask: self.k,
            name: self.subtask.name.clone(),
            extent: Extent::of(&(from.inverse() * pose)),
        };
        if !rig.approve(&motion)?.goes() {
            return Ok(Some(Failure::Declined(motion.to_string())));
        }
        Ok(
            move_to(rig, link, self.k as u32, pose, SEARCH_MOVE_TIMEOUT_NS)?
                .err()
                .map(|f| controller_failure("looking for the target", f)),
        )
    }

    /// Waits for the converged correction to finish; the rig scores the aligned arm.
    fn settle(
        &self,
        rig: &mut dyn Rig,
        link: &mut SidecarLink,
    ) -> Result<Option<Failure>, RigError> {
        match await_command(rig, link, self.align_seq, &[Phase::Done], SETTLE_TIMEOUT_NS)? {
            Ok(_) => {
                let state = rig.advance(link, STEP_NS)?;
                rig.aligned(self.k, &state);
                Ok(None)
            }
            Err(f) => Ok(Some(controller_failure("converged alignment", f))),
        }
    }
}

/// Where to look from for a target that is not in view, in order: above the keyframe pose;
/// from there, a step toward the side of the image that the held object (or anything
/// nearer than the depth filter reads) fills in `last`, the latest frame, which brings
/// what it hides into view; the overview pose.
fn search_poses(
    subtask: &PlanSubtask,
    config: &SequencerConfig,
    last: &RgbdFrame,
    camera: &CameraIntrinsics,
    hand_eye: &Isometry3<f64>,
) -> Vec<Isometry3<f64>> {
    let lifted = subtask
        .keyframe_pose
        .and_then(|rows| isometry_from_rows(&rows).ok())
        .map(|mut pose| {
            pose.translation.z += config.search_lift_m;
            pose
        });
    let aside = lifted
        .zip(occluded_side(last, camera, &config.align.keypoints.depth))
        .map(|(pose, side)| {
            let step = hand_eye.rotation * Vector3::new(side.x, side.y, 0.0) * config.search_lift_m;
            pose * Translation3::from(step)
        });
    lifted
        .into_iter()
        .chain(aside)
        .chain(config.overview_pose)
        .collect()
}

/// The direction (camera x-y, unit) from the image centre toward the pixels without a
/// usable reading — the held object, nearer than the depth filter's minimum — when they
/// fill over a tenth of the image.
fn occluded_side(
    frame: &RgbdFrame,
    camera: &CameraIntrinsics,
    filter: &DepthFilter,
) -> Option<Vector2<f64>> {
    const STRIDE: usize = 4;
    let (w, h) = frame.dimensions();
    let (mut sum, mut hidden, mut all) = (Vector2::zeros(), 0usize, 0usize);
    for v in (0..h).step_by(STRIDE) {
        for u in (0..w).step_by(STRIDE) {
            all += 1;
            if valid_depth(frame, camera, filter, u, v).is_none() {
                hidden += 1;
                sum += Vector2::new(f64::from(u) - camera.cx, f64::from(v) - camera.cy);
            }
        }
    }
    (hidden * 10 > all && sum.norm() > 0.0).then(|| sum.normalize())
}

/// The base frame's vertical (up) in the frame of the camera at `t_o_cam`.
fn up_in(t_o_cam: &Isometry3<f64>) -> Vector3<f64> {
    t_o_cam.rotation.inverse() * Vector3::z()
}

/// `delta` shortened along its geodesic to at most `max_m` of translation and `max_rad` of
/// rotation.
fn limit_step(delta: &Isometry3<f64>, max_m: f64, max_rad: f64) -> Isometry3<f64> {
    let (m, rad) = (delta.translation.vector.norm(), delta.rotation.angle());
    let scale = (max_m / m.max(1e-12))
        .min(max_rad / rad.max(1e-12))
        .min(1.0);
    Isometry3::identity().lerp_slerp(delta, scale)
}

/// Exposure → applied, if `state` shows correction `seq` applied.
fn applied_after(state: &RobotState, seq: u64, capture_ns: u64) -> Option<f64> {
    (state.correction_seq == seq)
        .then(|| state.correction_applied_ns.saturating_sub(capture_ns) as f64 / 1e6)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_are_shortened_along_their_geodesic() {
        let delta = Isometry3::new(
            nalgebra::Vector3::new(0.3, 0.0, 0.0),
            nalgebra::Vector3::new(0.0, 0.0, 0.2),
        );
        let short = limit_step(&delta, 0.1, 1.0);
        assert!((short.translation.vector.norm() - 0.1).abs() < 1e-3);
        assert!((short.rotation.angle() - 0.2 / 3.0).abs() < 1e-9);
        let small = Isometry3::translation(0.01, 0.0, 0.0);
        assert_eq!(limit_step(&small, 0.1, 1.0), small);
    }
}
