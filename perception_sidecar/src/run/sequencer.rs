//! The sequencer: Algorithm 1 of the paper over a plan directory. For each subtask, ALIGN
//! (capture → target keypoints → `ΔT_cam` → `ΔT_ee = X·ΔT_cam·X⁻¹` → correction, until
//! `‖ΔT_cam − I‖_F` falls below the plan's threshold or the iterations run out; see
//! [`super::align_loop`]), then EXECUTE (the demo's relative motions and gripper widths from
//! the aligned pose), then the next.

use osil_shared::demo::DemoSample;
use osil_shared::file_error::FileError;
use osil_shared::ipc::Phase;
use osil_shared::plan::ReplaySample;

use super::align_loop::AlignLoop;
use super::config::SequencerConfig;
use super::operator::Motion;
use super::outcome::{controller_failure, Failure, SubtaskOutcome};
use super::rig::{await_command, Rig, RigError, STEP_NS};
use super::SequencerError;
use crate::link::SidecarLink;
use crate::localize::TargetLocalizer;
use crate::plan_dir::LoadedPlan;
use crate::runlog::{Entry, Event, LogSink, Moment};

/// How long a replay may take beyond three times its demonstrated duration (s).
const REPLAY_SLACK_S: f64 = 10.0;

/// Runs `plan` on `rig` through `link`, subtask by subtask, stopping at the first failure,
/// finding each target with `localizer` (built once from `config.align`, see
/// [`crate::align::pipeline::AlignConfig::build_localizer`]) and logging what it sees and
/// decides into `log`; returns every subtask attempted. Link or rig trouble is an `Err`.
pub fn run_plan(
    plan: &LoadedPlan,
    rig: &mut dyn Rig,
    link: &mut SidecarLink,
    config: &SequencerConfig,
    localizer: &dyn TargetLocalizer,
    log: Option<&LogSink>,
) -> Result<Vec<SubtaskOutcome>, SequencerError> {
    let mut outcomes = Vec::new();
    run_plan_into(plan, rig, link, config, localizer, log, &mut outcomes)?;
    Ok(outcomes)
}

/// [`run_plan`], each subtask's outcome pushed onto `outcomes` as it starts and filled in as
/// it goes: when link or rig trouble ends the run, what happened up to then is still there.
pub fn run_plan_into(
    plan: &LoadedPlan,
    rig: &mut dyn Rig,
    link: &mut SidecarLink,
    config: &SequencerConfig,
    localizer: &dyn TargetLocalizer,
    log: Option<&LogSink>,
    outcomes: &mut Vec<SubtaskOutcome>,
) -> Result<(), SequencerError> {
    if let Some(dir) = &config.save_frames {
        std::fs::create_dir_all(dir).map_err(|e| FileError::new(dir, e))?;
    }
    for k in 0..plan.plan.subtasks.len() {
        outcomes.push(SubtaskOutcome {
            name: plan.plan.subtasks[k].name.clone(),
            iterations: Vec::new(),
            converged: false,
            align_s: 0.0,
            execute_s: 0.0,
            failure: None,
        });
        let outcome = outcomes.last_mut().expect("just pushed");
        let context = Subtask {
            plan,
            k,
            config,
            localizer,
            log,
        };
        run_subtask(&context, rig, link, outcome)?;
        if outcome.failure.is_some() {
            break;
        }
    }
    Ok(())
}

/// What one subtask is run with.
struct Subtask<'a> {
    plan: &'a LoadedPlan,
    k: usize,
    config: &'a SequencerConfig,
    localizer: &'a dyn TargetLocalizer,
    log: Option<&'a LogSink>,
}

impl Subtask<'_> {
    /// Logs `what` happened to the subtask now (with `detail`).
    fn event(&self, rig: &dyn Rig, what: &'static str, detail: Option<String>) {
        if let Some(log) = self.log {
            let at = Moment {
                t_ns: rig.now_ns(),
                subtask: self.k,
                look: 0,
            };
            let name = self.plan.plan.subtasks[self.k].name.clone();
            log.log(Entry::Event(at, Event { name, what, detail }));
        }
    }
}

/// ALIGN then EXECUTE subtask `s.k`, into `outcome`.
fn run_subtask(
    s: &Subtask,
    rig: &mut dyn Rig,
    link: &mut SidecarLink,
    outcome: &mut SubtaskOutcome,
) -> Result<(), SequencerError> {
    let (plan, k, config) = (s.plan, s.k, s.config);
    let started = rig.now_ns();
    s.event(rig, "align", None);
    let mut align = AlignLoop::new(plan, k, rig, config, s.localizer, s.log.cloned())?;
    outcome.failure = align.run(rig, link, outcome)?;
    outcome.align_s = (rig.now_ns() - started) as f64 / 1e9;
    if outcome.failure.is_none() && config.execute {
        s.event(rig, "execute", None);
        let started = rig.now_ns();
        outcome.failure = execute(plan, k, rig, link)?;
        outcome.execute_s = (rig.now_ns() - started) as f64 / 1e9;
    }
    match &outcome.failure {
        Some(f) => s.event(rig, "failed", Some(f.to_string())),
        None => s.event(rig, "done", None),
    }
    Ok(())
}

/// EXECUTE: the replay from the aligned pose; returns why it failed, if it did.
fn execute(
    plan: &LoadedPlan,
    k: usize,
    rig: &mut dyn Rig,
    link: &mut SidecarLink,
) -> Result<Option<Failure>, RigError> {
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
    let motion = execute_motion(k, &plan.plan.subtasks[k].name, replay, duration_s);
    if !rig.approve(&motion)?.goes() {
        return Ok(Some(Failure::Declined(motion.to_string())));
    }
    if let Some(f) = hand_as_at_keyframe(k, replay, rig, link)? {
        return Ok(Some(f));
    }
    let seq = link.replay(k as u32, &samples)?;
    let timeout_ns = ((3.0 * duration_s + REPLAY_SLACK_S) * 1e9) as u64;
    if let Err(f) = await_command(rig, link, seq, &[Phase::Done], timeout_ns)? {
        return Ok(Some(controller_failure("replay", f)));
    }
    let state = rig.advance(link, STEP_NS)?;
    Ok(grasp_failure(replay, state.gripper_width_m).map(Failure::GraspFailed))
}

/// How far the hand's opening may lie from the demo's at the keyframe before the hand is
/// set to it for the execution (m): holding the same object a little wider is the same grip.
const KEYFRAME_OPENING_M: f64 = 0.01;

/// Sets the hand to the opening the demo's hand had at the keyframe — the replay moves the
/// fingers only where the demo's moved — when it differs (a person closed the fingers to
/// press a button while aligning; the arm aligned with them open); returns why that failed.
fn hand_as_at_keyframe(
    k: usize,
    replay: &[ReplaySample],
    rig: &mut dyn Rig,
    link: &mut SidecarLink,
) -> Result<Option<Failure>, RigError> {
    let (Some(first), Some(state)) = (replay.first(), link.latest_state()) else {
        return Ok(None);
    };
    let width = first.gripper_width_m;
    if (state.gripper_width_m - width).abs() <= KEYFRAME_OPENING_M {
        return Ok(None);
    }
    let seq = link.gripper(k as u32, width, false)?;
    let timeout_ns = (REPLAY_SLACK_S * 1e9) as u64;
    Ok(await_command(rig, link, seq, &[Phase::Done], timeout_ns)?
        .err()
        .map(|f| controller_failure("the hand's opening at the keyframe", f)))
}

/// What executing subtask `k` (`name`, its `replay` taking `duration_s`) moves.
fn execute_motion(k: usize, name: &str, replay: &[ReplaySample], duration_s: f64) -> Motion {
    let positions: Vec<_> = replay.iter().map(|s| s.pose().translation.vector).collect();
    let path_m = positions.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    let reach_m = positions.iter().map(|p| p.norm()).fold(0.0, f64::max);
    let width = |s: Option<&ReplaySample>| s.map_or(0.0, |s| s.gripper_width_m);
    Motion::Execute {
        subtask: k,
        name: name.to_string(),
        duration_s,
        path_m,
        reach_m,
        gripper_m: [width(replay.first()), width(replay.last())],
    }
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
    use nalgebra::Isometry3;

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
}
