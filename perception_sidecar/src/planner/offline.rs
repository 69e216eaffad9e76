//! The offline planner: one demonstration to a plan with no network, no model and no
//! annotation. The motion gives the subtasks and their phases ([`super::motion`]); the
//! keyframe is the latest view late in each alignment phase that shows the whole target with
//! margin (or, where none does, the latest earlier one on the approach); the target is found in it by projecting the tool-centre point of the interaction
//! ([`super::source_mask`]); its description comes from its colour and size
//! ([`super::describe`]). Every decision goes into `evidence.json`.

use std::path::Path;

use indicatif::ProgressBar;
use nalgebra::{Point3, Vector3};
use osil_shared::demo::Demo;
use osil_shared::frame::RgbdFrame;
use osil_shared::plan::{
    replay, Keyframe, Plan, PlanDraft, PlanSubtask, CONVERGENCE_THRESHOLD, PLAN_VERSION,
};
use osil_shared::se3::isometry_to_rows;
use serde::Serialize;
use serde_json::{json, Value};

use super::describe::{describe, dominant_colour_name, extents};
use super::motion::{Interaction, InteractionKind, MotionParams, MotionReading, Phases};
use super::source_mask::{
    planner_localizer, segment_at, surface_below, Segmentation, SegmentationEvidence,
};
use super::PlanError;
use crate::align::pipeline::KeypointParams;
use crate::cloud::{sample_points, valid_pixels, Cloud};
use crate::localize::geometric::Plane;

/// How far back from the end of the alignment phase keyframes are looked for (s).
const KEYFRAME_WINDOW_S: f64 = 2.0;
/// Keyframe candidates per second (the paper's keyframe prompt sees the phase at 5 fps).
const KEYFRAME_RATE_HZ: f64 = 5.0;
/// A keyframe shows its target at least this far from the image border (pixels; the mask's
/// outermost pixels, which have no valid depth, are not in it, so this is 2 more than the
/// margin the teacher's truth keeps).
const KEYFRAME_MARGIN_PX: u32 = 10;
/// … with at least this many pixels at depths the alignment uses.
const KEYFRAME_MIN_PIXELS: usize = 300;
/// … with at most this share of its outline next to a nearer surface (the held object), or
/// this much more than the least hidden candidate where none is below it.
const KEYFRAME_MAX_OCCLUDED: f64 = 0.05;
/// … and at least this share of the most pixels any acceptable candidate shows (the view
/// nearest the interaction that still shows most of the target).
const KEYFRAME_VISIBLE_SHARE: f64 = 0.7;

/// One keyframe candidate as judged.
#[derive(Debug, Serialize)]
struct CandidateEvidence {
    frame: u64,
    #[serde(skip_serializing_if = "Option::is_none")]
    segmentation: Option<SegmentationEvidence>,
    #[serde(skip_serializing_if = "Option::is_none")]
    rejected: Option<String>,
}

/// One subtask's decisions.
#[derive(Debug, Serialize)]
struct SubtaskEvidence {
    name: String,
    interaction: Interaction,
    phases_frames: Phases,
    keyframe: u64,
    candidates: Vec<CandidateEvidence>,
    description: String,
    extents_m: [f64; 3],
}

/// A judged candidate: its sample, frame and segmentation.
struct Candidate {
    sample: usize,
    frame: RgbdFrame,
    segmentation: Segmentation,
}

/// Plans `demo_dir`, reporting progress (one step per subtask) on `progress`.
pub fn plan_offline(demo_dir: &Path, progress: &ProgressBar) -> Result<PlanDraft, PlanError> {
    let demo = Demo::open(demo_dir)?;
    let params = MotionParams::default();
    let reading = MotionReading::new(&demo.samples, params.clone());
    let interactions = reading.interactions();
    if interactions.is_empty() {
        return Err(PlanError::NoInteraction {
            file: demo.dir.join("trajectory.csv"),
        });
    }
    let phases = reading.phases(&interactions);
    progress.set_length(interactions.len() as u64);
    let table = table_plane(&demo)?;
    // The colours of the objects picked so far: a later target standing on one is cut to it.
    let mut moved: Vec<[u8; 3]> = Vec::new();
    let (mut subtasks, mut keyframes, mut evidence) = (Vec::new(), Vec::new(), Vec::new());
    for (k, (it, ph)) in interactions.iter().zip(&phases).enumerate() {
        progress.set_message(format!("subtask {k}: {}", it.kind.verb()));
        let (best, candidates) =
            keyframe(&demo, it, ph, table.as_ref(), &moved).map_err(|why| PlanError::Subtask {
                subtask: k,
                what: it.kind.verb().into(),
                why,
            })?;
        if it.kind == InteractionKind::Pick {
            moved.push(best.segmentation.colour);
        }
        let (subtask, subtask_evidence) = plan_subtask(&demo, it, ph, &best, candidates);
        subtasks.push(subtask);
        evidence.push(subtask_evidence);
        keyframes.push(Keyframe {
            frame: best.frame,
            mask: best.segmentation.mask,
        });
        progress.inc(1);
    }
    let plan = Plan {
        version: PLAN_VERSION,
        task: demo.task(),
        demo: demo.dir.display().to_string(),
        planner: "offline".into(),
        subtasks,
    };
    let evidence = json!({
        "planner": "offline",
        "demo": demo.dir.display().to_string(),
        "warnings": demo.truncated_tail.iter().collect::<Vec<_>>(),
        "rules": rules(),
        "motion_params": params,
        "subtasks": evidence,
    });
    Ok(PlanDraft {
        plan,
        camera: demo.camera,
        hand_eye: demo.t_ee_cam,
        keyframes,
        evidence,
    })
}

/// The plan's subtask for interaction `it` with phases `ph`, keyframe `best`: its name and
/// description from the target's colour and size, and the replay from the keyframe; with the
/// evidence of how it was decided.
fn plan_subtask(
    demo: &Demo,
    it: &Interaction,
    ph: &Phases,
    best: &Candidate,
    candidates: Vec<CandidateEvidence>,
) -> (PlanSubtask, SubtaskEvidence) {
    let cloud = target_points(demo, &best.frame, &best.segmentation);
    let size = extents(&cloud.points);
    let description = describe(&dominant_colour_name(cloud.colors.iter().copied()), size);
    let name = format!(
        "{} {}",
        it.kind.verb(),
        description
            .trim_start_matches("the ")
            .split(',')
            .next()
            .unwrap_or("")
    );
    let index = |i: usize| demo.samples[i].index;
    let key_pose = demo.samples[best.sample].pose;
    let subtask = PlanSubtask {
        name: name.clone(),
        target_description: description.clone(),
        align_frames: [index(ph.start), index(ph.execute - 1)],
        execute_frames: [index(ph.execute), index(ph.end)],
        keyframe: index(best.sample),
        convergence_threshold: CONVERGENCE_THRESHOLD,
        keyframe_pose: Some(isometry_to_rows(&key_pose)),
        replay: replay(&demo.samples[best.sample..=ph.end], &key_pose),
    };
    let evidence = SubtaskEvidence {
        name,
        interaction: it.clone(),
        phases_frames: Phases {
            start: index(ph.start) as usize,
            execute: index(ph.execute) as usize,
            end: index(ph.end) as usize,
        },
        keyframe: index(best.sample),
        candidates,
        description,
        extents_m: size,
    };
    (subtask, evidence)
}

/// The planner's rules, in words, for `evidence.json`.
fn rules() -> Value {
    json!({
        "subtasks": "a gripper closing on something (ending wider than empty_width_m) is a pick, an opening of what it holds a place; a dip of the hand at least contact_rise_m deep on both sides without a gripper event is a press, or a wipe where it slides more than press_slide_m; pauses are not events",
        "execute": "the final approach begins after the longest rest (speed below rest_speed_m_s) at least hover_above_m above the interaction, on the path that stays within the interaction's footprint (widened by footprint_margin_m) up to it, a rest the phase begins with left out",
        "end": "the subtask ends where the retreat from the interaction first comes to rest at least hover_above_m above it (or leaves its footprint); the next alignment starts on the next frame",
        "keyframe": format!("latest of the frames at {KEYFRAME_RATE_HZ} fps in the last {KEYFRAME_WINDOW_S} s of the alignment phase whose target mask keeps {KEYFRAME_MARGIN_PX} px from the border, has {KEYFRAME_MIN_PIXELS}+ pixels and at most {:.0} % of its outline next to a nearer surface (or that much more than the least hidden candidate), and shows at least {:.0} % of the most pixels such a frame shows; where none does, the latest earlier frame of the alignment phase (at {KEYFRAME_RATE_HZ} fps) that keeps the margin and the pixels", KEYFRAME_MAX_OCCLUDED * 100.0, KEYFRAME_VISIBLE_SHARE * 100.0),
        "source_mask": "the tool-centre point at the interaction projected into the keyframe; the object standing on the support plane there (or, on the plane, the region of its colour); cut to the seed's colour where that is the colour of an object picked earlier",
    })
}

/// The keyframe of the subtask of `it` with phases `ph`, and the evidence of every candidate.
fn keyframe(
    demo: &Demo,
    it: &Interaction,
    ph: &Phases,
    table: Option<&Plane>,
    moved: &[[u8; 3]],
) -> Result<(Candidate, Vec<CandidateEvidence>), String> {
    let anchor = anchor(demo, it, ph)?;
    let inside = it.kind == InteractionKind::Pick;
    let t_end = demo.samples[ph.execute - 1].t_s;
    let (late, earlier): (Vec<usize>, Vec<usize>) = candidate_samples(demo, ph)
        .into_iter()
        .partition(|&i| t_end - demo.samples[i].t_s <= KEYFRAME_WINDOW_S);
    let mut judged: Vec<Candidate> = Vec::new();
    let mut evidence = Vec::new();
    for i in late {
        let (candidate, judgement) = judge(demo, i, (&anchor, inside), table, moved)?;
        judged.extend(candidate);
        evidence.push(judgement);
    }
    drop_occluded(demo, &mut judged, &mut evidence);
    // None late in the alignment shows the whole target (a long object's end at the border of
    // the hover's view): the latest earlier one that does, on the approach. The replay starts
    // at the keyframe, so the rest of the approach is replayed.
    for &i in &earlier {
        if !judged.is_empty() {
            break;
        }
        let (candidate, judgement) = judge(demo, i, (&anchor, inside), table, moved)?;
        judged.extend(candidate);
        evidence.push(judgement);
    }
    let most = judged.iter().map(|c| c.segmentation.mask.count()).max();
    let Some(most) = most else {
        let last = ph.execute - 1;
        return Err(format!(
            "no frame of the alignment phase (frames {}–{}) shows the whole target: {}",
            demo.samples[ph.start].index,
            demo.samples[last].index,
            evidence
                .iter()
                .filter_map(|c| c
                    .rejected
                    .as_ref()
                    .map(|r| format!("frame {}: {r}", c.frame)))
                .collect::<Vec<_>>()
                .join("; ")
        ));
    };
    // The candidates run latest first, so the first one showing enough is the latest.
    let best = judged
        .into_iter()
        .find(|c| c.segmentation.mask.count() as f64 >= KEYFRAME_VISIBLE_SHARE * most as f64)
        .expect("the candidate with the most pixels qualifies");
    Ok((best, evidence))
}

/// The samples that may become keyframes, latest first: the alignment phase's last frame and
/// others at [`KEYFRAME_RATE_HZ`] back to its start.
fn candidate_samples(demo: &Demo, ph: &Phases) -> Vec<usize> {
    let last = ph.execute - 1;
    let step_s = 1.0 / KEYFRAME_RATE_HZ;
    let mut picks = vec![last];
    for i in (ph.start..last).rev() {
        let t = demo.samples[i].t_s;
        let previous = demo.samples[*picks.last().unwrap_or(&last)].t_s;
        if previous - t >= step_s - 1e-9 {
            picks.push(i);
        }
    }
    picks
}

/// Sample `i` as a keyframe: its target segmented at `anchor` (`.1`: whether the point lies
/// inside the target, where fingers closed, rather than on a surface seen); a candidate if it
/// shows enough of it with depth, clear of the border; and the evidence either way.
fn judge(
    demo: &Demo,
    i: usize,
    (anchor, inside): (&Point3<f64>, bool),
    table: Option<&Plane>,
    moved: &[[u8; 3]],
) -> Result<(Option<Candidate>, CandidateEvidence), String> {
    let frame = demo.frame(i).map_err(|e| e.to_string())?;
    let to_camera = demo.camera_pose(i).inverse();
    let support = table.map(|p| p.transformed(&to_camera));
    let segmented = segment_at(
        &frame,
        &demo.camera,
        &(to_camera * anchor),
        inside,
        support.as_ref(),
        moved,
    );
    let seg = match segmented {
        Ok(seg) => seg,
        Err(why) => {
            let evidence = CandidateEvidence {
                frame: demo.samples[i].index,
                segmentation: None,
                rejected: Some(why),
            };
            return Ok((None, evidence));
        }
    };
    let keypoint_depth = KeypointParams::default().depth;
    let usable = valid_pixels(&frame, &demo.camera, &keypoint_depth, Some(&seg.mask)).len();
    let why = if usable < KEYFRAME_MIN_PIXELS {
        Some(format!(
            "only {usable} of the target's {} pixels have a depth the alignment uses",
            seg.mask.count()
        ))
    } else if seg.mask.touches_border(KEYFRAME_MARGIN_PX) {
        Some("the target reaches the image border".to_string())
    } else {
        None
    };
    let evidence = CandidateEvidence {
        frame: demo.samples[i].index,
        segmentation: Some(seg.evidence()),
        rejected: why.clone(),
    };
    let candidate = why.is_none().then_some(Candidate {
        sample: i,
        frame,
        segmentation: seg,
    });
    Ok((candidate, evidence))
}

/// Drops the candidates the held object hides too much of: it often hides part of a target
/// it is brought over, so the least hidden views qualify, unhidden ones where there are any.
fn drop_occluded(demo: &Demo, judged: &mut Vec<Candidate>, evidence: &mut [CandidateEvidence]) {
    let least_hidden = judged
        .iter()
        .map(|c| c.segmentation.occluded_outline)
        .fold(f64::INFINITY, f64::min);
    let allowed = KEYFRAME_MAX_OCCLUDED.max(least_hidden + KEYFRAME_MAX_OCCLUDED);
    for c in judged.iter() {
        if c.segmentation.occluded_outline > allowed {
            let frame = demo.samples[c.sample].index;
            if let Some(e) = evidence.iter_mut().find(|e| e.frame == frame) {
                e.rejected = Some(format!(
                    "{:.0} % of the target's outline is next to a nearer surface (other views: {:.0} %)",
                    c.segmentation.occluded_outline * 100.0,
                    least_hidden * 100.0
                ));
            }
        }
    }
    judged.retain(|c| c.segmentation.occluded_outline <= allowed);
}

/// The table (robot base frame) as the demo's first frame shows it: the support stays put
/// while the demonstrator works, and a later close view of a box could take the box's floor
/// for it. `None` where the first frame shows no dominant plane (each keyframe's own is used).
fn table_plane(demo: &Demo) -> Result<Option<Plane>, PlanError> {
    let first = demo.frame(0)?;
    let plane = planner_localizer()
        .support_plane(&first, &demo.camera)
        .map_err(|source| PlanError::FirstFrame {
            demo: demo.dir.clone(),
            source,
        })?;
    Ok(plane.map(|p| p.transformed(&demo.camera_pose(0))))
}

/// A point on or in the target (robot base frame): where the fingers closed, for a pick;
/// otherwise the surface below the tool-centre point, as the latest frame of the alignment
/// phase that sees it shows it (the target does not move while the hand approaches it).
fn anchor(demo: &Demo, it: &Interaction, ph: &Phases) -> Result<Point3<f64>, String> {
    let point = Point3::from(it.point);
    if it.kind == InteractionKind::Pick {
        return Ok(point);
    }
    let t_end = demo.samples[ph.execute - 1].t_s;
    let depth = KeypointParams::default().depth;
    for i in (ph.start..ph.execute).rev() {
        if t_end - demo.samples[i].t_s > KEYFRAME_WINDOW_S {
            break;
        }
        let frame = demo.frame(i).map_err(|e| e.to_string())?;
        let to_base = demo.camera_pose(i);
        let to_camera = to_base.inverse();
        let down = to_camera * -Vector3::z();
        if let Some(hit) = surface_below(&frame, &demo.camera, &depth, &(to_camera * point), &down)
        {
            return Ok(to_base * hit);
        }
    }
    Err(format!(
        "no frame late in the alignment phase sees a surface below the interaction point ({:.3}, {:.3}, {:.3}) m",
        point.x, point.y, point.z
    ))
}

/// The target's 3-D points in the keyframe camera frame, with their colours.
fn target_points(demo: &Demo, frame: &RgbdFrame, seg: &Segmentation) -> Cloud {
    let pixels = valid_pixels(
        frame,
        &demo.camera,
        &planner_localizer().depth,
        Some(&seg.mask),
    );
    sample_points(frame, &demo.camera, &pixels, usize::MAX, 0)
}
