//! The sequencer: Algorithm 1 of the paper over a plan directory. For each subtask, ALIGN
//! (capture → target keypoints → `ΔT_cam` → `ΔT_ee = X·ΔT_cam·X⁻¹` → correction, until
//! `‖ΔT_cam − I‖_F` falls below the plan's threshold or the iterations run out), then EXECUTE
//! (the demo's relative motions and gripper widths from the aligned pose), then the next.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use nalgebra::{Isometry3, Translation3, Vector2, Vector3};
use osil_shared::camera::CameraIntrinsics;
use osil_shared::demo::DemoSample;
use osil_shared::ipc::{Phase, Reason, RobotState};
use osil_shared::plan::{Plan, PlanSubtask, ReplaySample};
use osil_shared::se3::{delta_ee_from_delta_cam, isometry_from_rows};
use serde::{Deserialize, Serialize};

use super::rig::{await_command, await_rest, CommandFailure, Rig, STEP_NS};
use crate::align::cloud::{valid_depth, DepthFilter};
use crate::align::frame::{load_mask, Mask, RgbdFrame};
use crate::align::localize::{KeyframeObject, TargetLocalizer};
use crate::align::pipeline::{align_live, AlignConfig, LiveTarget, PreparedKeyframe, StageTimings};
use crate::link::SidecarLink;

/// How a correction moves the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Update {
    /// Stream corrections while the arm moves; each is relative to the pose at its image's
    /// exposure, so latency does not bias it (the controller's tracking gain applies).
    Incremental,
    /// The paper's update: move by the full ΔT, wait until the arm rests, look again.
    FullStep,
}

/// Settings of the sequencer.
#[derive(Debug, Clone, PartialEq)]
pub struct SequencerConfig {
    /// ΔT estimates per subtask before it fails with "no convergence".
    pub max_iterations: usize,
    /// Frames in a row in which the target cannot be found before the arm looks from the next
    /// search pose, and after the last one, before "target lost".
    pub lost_frames: usize,
    /// The first place the arm looks from for a target it cannot see is the demo's keyframe
    /// pose, raised by this much (m): where the demonstrator saw it from, with a wider view;
    /// where the held object fills part of the view, the next is a step of this much from
    /// there toward that side, so that what it hides comes into view.
    pub search_lift_m: f64,
    /// Then an overview pose (`O_T_EE`) with the whole workspace in view, if there is one.
    pub overview_pose: Option<Isometry3<f64>>,
    /// How corrections move the arm.
    pub update: Update,
    /// The alignment pipeline's settings.
    pub align: AlignConfig,
    /// Longest correction step sent (m): a larger ΔT is followed part of the way, then looked
    /// at again (the controller refuses steps beyond its own `tracking.max_step_m`).
    pub max_step_m: f64,
    /// Largest correction rotation sent (degrees).
    pub max_step_deg: f64,
    /// Keep every live frame here as `<subtask>_<n>.color.png|.depth.png` (for audit).
    pub save_frames: Option<PathBuf>,
}

impl Default for SequencerConfig {
    fn default() -> Self {
        Self {
            max_iterations: 12,
            lost_frames: 3,
            search_lift_m: 0.08,
            overview_pose: None,
            update: Update::Incremental,
            align: AlignConfig::default(),
            max_step_m: 0.14,
            max_step_deg: 40.0,
            save_frames: None,
        }
    }
}

/// Why a subtask failed.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "reason", content = "detail", rename_all = "kebab-case")]
pub enum Failure {
    /// The target could not be found in the live view.
    TargetLost(String),
    /// `‖ΔT − I‖_F` stayed above the threshold for all iterations.
    NoConvergence(f64),
    /// The arm stopped with a reflex.
    Reflex(String),
    /// The gripper closed to less than the object could be: nothing was grasped.
    GraspFailed(String),
    /// The controller refused or failed a command, or did not finish it in time.
    Controller(String),
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Failure::TargetLost(d) => write!(f, "target lost: {d}"),
            Failure::NoConvergence(e) => write!(f, "no convergence: ‖ΔT − I‖_F still {e:.4}"),
            Failure::Reflex(d) => write!(f, "reflex: {d}"),
            Failure::GraspFailed(d) => write!(f, "grasp failed: {d}"),
            Failure::Controller(d) => write!(f, "controller: {d}"),
        }
    }
}

/// One ΔT estimate of an ALIGN loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Iteration {
    /// `‖ΔT_cam − I‖_F`.
    pub frobenius: f64,
    /// Wall time rendering or grabbing the frame took (ms).
    pub capture_ms: f64,
    /// Wall time per perception stage (ms).
    pub stages: StageTimings,
    /// Exposure → the first cycle commanding toward the correction, on the rig's clock (ms);
    /// None if the controller refused it or it was not seen applied.
    pub photon_to_motion_ms: Option<f64>,
    /// Why the controller refused the correction, if it did.
    pub refused: Option<&'static str>,
    /// Whether the target was cut off by the image border (the step only centred it).
    pub cut_off: bool,
}

/// How one subtask went.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SubtaskOutcome {
    /// The plan's name for it.
    pub name: String,
    /// ΔT estimates made.
    pub iterations: Vec<Iteration>,
    /// Whether the ALIGN loop converged.
    pub converged: bool,
    /// Rig time spent aligning (s).
    pub align_s: f64,
    /// Rig time spent executing (s).
    pub execute_s: f64,
    /// Why it failed, if it did.
    pub failure: Option<Failure>,
}

/// A plan directory, loaded and checked.
pub struct LoadedPlan {
    /// `plan.json`.
    pub plan: Plan,
    /// `camera.json`.
    pub camera: CameraIntrinsics,
    /// Per subtask: the keyframe image and the target's mask in it.
    pub keyframes: Vec<(RgbdFrame, Mask)>,
    /// Where it was loaded from.
    pub dir: PathBuf,
}

impl LoadedPlan {
    /// Loads `dir` (`plan.json`, `camera.json`, `keyframes/<k>.*`).
    pub fn load(dir: &Path) -> anyhow::Result<Self> {
        let plan = Plan::load(&dir.join("plan.json"))?;
        let camera = CameraIntrinsics::load(&dir.join("camera.json"))?;
        let keyframes = (0..plan.subtasks.len())
            .map(|k| {
                let stem = dir.join("keyframes").join(k.to_string());
                let frame = RgbdFrame::load(&stem)?;
                let mask = load_mask(
                    &stem.with_extension("mask.png"),
                    camera.width,
                    camera.height,
                )?;
                Ok((frame, mask))
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        Ok(Self {
            plan,
            camera,
            keyframes,
            dir: dir.to_path_buf(),
        })
    }
}

/// Runs `plan` on `rig` through `link`, subtask by subtask, stopping at the first failure,
/// finding each target with `localizer` (built once from `config.align`, see
/// [`build_localizer`](crate::align::localizer_choice::build_localizer)); returns every
/// subtask attempted. Link trouble is an `Err`.
pub fn run_plan(
    plan: &LoadedPlan,
    rig: &mut dyn Rig,
    link: &mut SidecarLink,
    config: &SequencerConfig,
    localizer: &dyn TargetLocalizer,
) -> anyhow::Result<Vec<SubtaskOutcome>> {
    if let Some(dir) = &config.save_frames {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut outcomes = Vec::new();
    for k in 0..plan.plan.subtasks.len() {
        let outcome = run_subtask(plan, k, rig, link, config, localizer)?;
        let failed = outcome.failure.is_some();
        outcomes.push(outcome);
        if failed {
            break;
        }
    }
    Ok(outcomes)
}

fn controller_failure(what: &str, failure: CommandFailure) -> Failure {
    match failure {
        CommandFailure::Fault(Reason::Reflex, detail) => Failure::Reflex(detail),
        CommandFailure::Fault(reason, detail) => {
            Failure::Controller(format!("{what}: {}: {detail}", reason.name()))
        }
        CommandFailure::Timeout => Failure::Controller(format!("{what}: not finished in time")),
    }
}

fn run_subtask(
    plan: &LoadedPlan,
    k: usize,
    rig: &mut dyn Rig,
    link: &mut SidecarLink,
    config: &SequencerConfig,
    localizer: &dyn TargetLocalizer,
) -> anyhow::Result<SubtaskOutcome> {
    let subtask = &plan.plan.subtasks[k];
    let mut outcome = SubtaskOutcome {
        name: subtask.name.clone(),
        iterations: Vec::new(),
        converged: false,
        align_s: 0.0,
        execute_s: 0.0,
        failure: None,
    };
    let started = rig.now_ns();
    outcome.failure = align(plan, k, rig, link, config, localizer, &mut outcome)?;
    outcome.align_s = (rig.now_ns() - started) as f64 / 1e9;
    if outcome.failure.is_none() {
        let started = rig.now_ns();
        outcome.failure = execute(plan, k, rig, link)?;
        outcome.execute_s = (rig.now_ns() - started) as f64 / 1e9;
    }
    Ok(outcome)
}

/// The ALIGN loop; returns why it failed, if it did.
fn align(
    plan: &LoadedPlan,
    k: usize,
    rig: &mut dyn Rig,
    link: &mut SidecarLink,
    config: &SequencerConfig,
    localizer: &dyn TargetLocalizer,
    outcome: &mut SubtaskOutcome,
) -> anyhow::Result<Option<Failure>> {
    let subtask = &plan.plan.subtasks[k];
    let (frame, mask) = &plan.keyframes[k];
    let key_path = plan.dir.join("keyframes").join(k.to_string());
    let keyframe = PreparedKeyframe::new(frame, &plan.camera, mask, &config.align, &key_path)
        .with_context(|| format!("subtask {k} ({})", subtask.name))?;
    let target = localizer
        .prepare(&KeyframeObject {
            frame,
            mask,
            camera: &plan.camera,
            signature: &keyframe.signature,
        })
        .with_context(|| format!("subtask {k} ({}): the localiser", subtask.name))?;
    let hand_eye = rig.hand_eye();
    let mut align_seq = match begin_alignment(rig, link, k)? {
        Ok(seq) => seq,
        Err(f) => return Ok(Some(f)),
    };
    let live_path = PathBuf::from(format!("live view (subtask {k})"));
    let mut lost = 0;
    let mut frames = 0;
    let mut searched = 0;
    let mut last_error = f64::INFINITY;
    while outcome.iterations.len() < config.max_iterations {
        let t0 = Instant::now();
        let (live, at) = rig.capture(link)?;
        let capture_ms = t0.elapsed().as_secs_f64() * 1e3;
        frames += 1;
        if let Some(dir) = &config.save_frames {
            live.save(&dir.join(format!("{k}_{frames}")))?;
        }
        let found = align_live(
            &keyframe,
            &live,
            rig.intrinsics(),
            LiveTarget::Localize(target.as_ref()),
            &config.align,
            &live_path,
        );
        let alignment = match found {
            Ok(a) => a,
            Err(e) => {
                lost += 1;
                rig.processed(link, at.time_ns)?;
                if lost < config.lost_frames {
                    continue;
                }
                let poses = search_poses(subtask, config, &live, rig.intrinsics(), &hand_eye);
                let Some(&pose) = poses.get(searched) else {
                    return Ok(Some(Failure::TargetLost(e.to_string())));
                };
                searched += 1;
                lost = 0;
                if let Some(f) = look_from(rig, link, k, &pose)? {
                    return Ok(Some(f));
                }
                align_seq = match begin_alignment(rig, link, k)? {
                    Ok(seq) => seq,
                    Err(f) => return Ok(Some(f)),
                };
                continue;
            }
        };
        lost = 0;
        rig.estimated(k, &at, &alignment.delta_cam);
        last_error = alignment.frobenius();
        // A target cut off by the border that its outline could not register is only
        // centred in view.
        let converged = !alignment.cut_off && last_error < subtask.convergence_threshold;
        let delta_cam = if alignment.cut_off {
            alignment.centring_delta_cam
        } else {
            alignment.delta_cam
        };
        let delta_ee = limit_step(
            &delta_ee_from_delta_cam(&hand_eye, &delta_cam),
            config.max_step_m,
            config.max_step_deg.to_radians(),
        );
        rig.processed(link, at.time_ns)?;
        let rejected_before = at.corrections_rejected;
        let seq = link.send_correction(k as u32, &delta_ee, at.time_ns, converged)?;
        let state = match config.update {
            Update::FullStep if !converged => await_rest(rig, link, 10_000_000_000)?,
            _ => rig.advance(link, STEP_NS)?,
        };
        outcome.iterations.push(Iteration {
            frobenius: last_error,
            capture_ms,
            stages: alignment.timing_ms,
            photon_to_motion_ms: applied_after(&state, seq, at.time_ns),
            refused: (state.corrections_rejected > rejected_before)
                .then(|| Reason::from_code(state.last_rejection).map_or("unknown", Reason::name)),
            cut_off: alignment.cut_off,
        });
        if converged {
            outcome.converged = true;
            return match await_command(rig, link, align_seq, &[Phase::Done], 10_000_000_000)? {
                Ok(_) => {
                    let state = rig.advance(link, STEP_NS)?;
                    rig.aligned(k, &state);
                    Ok(None)
                }
                Err(f) => Ok(Some(controller_failure("converged alignment", f))),
            };
        }
    }
    Ok(Some(Failure::NoConvergence(last_error)))
}

/// Opens subtask `k`'s alignment on the controller; returns the command's number.
fn begin_alignment(
    rig: &mut dyn Rig,
    link: &mut SidecarLink,
    k: usize,
) -> anyhow::Result<Result<u64, Failure>> {
    let seq = link.align(k as u32)?;
    Ok(
        await_command(rig, link, seq, &[Phase::Aligning], 1_000_000_000)?
            .map(|_| seq)
            .map_err(|f| controller_failure("align", f)),
    )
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

/// Moves to `pose` (`O_T_EE`) to look for the target from there.
fn look_from(
    rig: &mut dyn Rig,
    link: &mut SidecarLink,
    k: usize,
    pose: &Isometry3<f64>,
) -> anyhow::Result<Option<Failure>> {
    let seq = link.goto(k as u32, pose)?;
    Ok(
        await_command(rig, link, seq, &[Phase::Done], 20_000_000_000)?
            .err()
            .map(|f| controller_failure("looking for the target", f)),
    )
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

/// EXECUTE: the replay from the aligned pose; returns why it failed, if it did.
fn execute(
    plan: &LoadedPlan,
    k: usize,
    rig: &mut dyn Rig,
    link: &mut SidecarLink,
) -> anyhow::Result<Option<Failure>> {
    let replay = &plan.plan.subtasks[k].replay;
    let samples: Vec<DemoSample> = replay
        .iter()
        .enumerate()
        .map(|(i, s)| DemoSample {
            index: i as u64,
            t_s: s.t_s,
            pose: s.pose(),
            gripper_width_m: s.gripper_width_m,
        })
        .collect();
    let duration_s = replay.last().map_or(0.0, |s| s.t_s) - replay.first().map_or(0.0, |s| s.t_s);
    let seq = link.replay(k as u32, &samples)?;
    let timeout_ns = ((3.0 * duration_s + 10.0) * 1e9) as u64;
    if let Err(f) = await_command(rig, link, seq, &[Phase::Done], timeout_ns)? {
        return Ok(Some(controller_failure("replay", f)));
    }
    let state = rig.advance(link, STEP_NS)?;
    Ok(grasp_failure(replay, state.gripper_width_m).map(Failure::GraspFailed))
}

/// How much narrower than the demo's grip the fingers may close before the grasp counts as
/// failed (m): a gripper closing on nothing closes further than the object is wide.
const GRASP_TOLERANCE_M: f64 = 0.005;

/// Why a replay that ends holding something (its gripper closed during it and stays closed)
/// grasped nothing: the fingers stand at `width_m`, narrower than the demo's grip.
fn grasp_failure(replay: &[ReplaySample], width_m: f64) -> Option<String> {
    let (first, last) = (
        replay.first()?.gripper_width_m,
        replay.last()?.gripper_width_m,
    );
    let holds = last < first - 2.0 * GRASP_TOLERANCE_M;
    (holds && width_m < last - GRASP_TOLERANCE_M).then(|| {
        format!(
            "the fingers closed to {:.1} mm, the demo held the object at {:.1} mm",
            width_m * 1e3,
            last * 1e3
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn replay(widths: &[f64]) -> Vec<ReplaySample> {
        widths
            .iter()
            .enumerate()
            .map(|(i, &w)| ReplaySample {
                t_s: i as f64,
                relative: osil_shared::se3::isometry_to_rows(&Isometry3::identity()),
                gripper_width_m: w,
            })
            .collect()
    }

    #[test]
    fn a_grasp_that_closed_past_the_object_fails_and_others_do_not() {
        let pick = replay(&[0.08, 0.08, 0.046, 0.046]);
        assert!(grasp_failure(&pick, 0.046).is_none(), "held as in the demo");
        assert!(
            grasp_failure(&pick, 0.043).is_none(),
            "within the tolerance"
        );
        let why = grasp_failure(&pick, 0.0).expect("closed on nothing");
        assert!(why.contains("0.0 mm") && why.contains("46.0 mm"), "{why}");
        let place = replay(&[0.046, 0.046, 0.08, 0.08]);
        assert!(
            grasp_failure(&place, 0.08).is_none(),
            "a release holds nothing"
        );
        let press = replay(&[0.0, 0.0, 0.0]);
        assert!(grasp_failure(&press, 0.0).is_none(), "no gripper change");
    }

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
