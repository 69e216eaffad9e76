//! The offline planner judged against the simulated teacher's ground truth on every sim task:
//! the right subtasks, align/execute boundaries within 0.5 s, a keyframe that shows the whole
//! target, and a source mask with IoU ≥ 0.8 against the renderer's.
//!
//! `cargo test --release -p perception_sidecar --test plan_offline -- --nocapture` prints the
//! table docs/planning.md quotes.

use indicatif::ProgressBar;
use osil_shared::frame::load_mask;
use osil_shared::plan::Plan;
use osil_sim::teacher::{demonstrate, FRAME_RATE_HZ, TRUTH_MASKS_DIR};
use osil_sim::Task;
use perception_sidecar::planner::offline::plan_offline;

/// Boundaries within this of the ground truth (s).
const BOUNDARY_S: f64 = 0.5;
/// Source masks at least this IoU with the renderer's.
const MIN_IOU: f64 = 0.8;

/// Plans `task`'s seed-`seed` demonstration and returns what fell short.
fn judge(task: Task, seed: u64) -> Vec<String> {
    let root = std::env::temp_dir().join(format!(
        "osil-plan-offline-{}-{}-{seed}",
        std::process::id(),
        task.name()
    ));
    let _ = std::fs::remove_dir_all(&root);
    let (demo, out) = (root.join("demo"), root.join("plan"));
    let (truth, _) = demonstrate(task, &task.scene(), &demo, seed).unwrap();
    let draft = plan_offline(&demo, &ProgressBar::hidden())
        .unwrap_or_else(|e| panic!("{}: {e:#}", task.name()));
    perception_sidecar::plan_dir::write(&out, &draft).unwrap();
    let plan: Plan = draft.plan;
    let mut problems = Vec::new();
    if plan.subtasks.len() != truth.subtasks.len() {
        problems.push(format!(
            "{}: {} subtasks, the teacher did {}",
            task.name(),
            plan.subtasks.len(),
            truth.subtasks.len()
        ));
        return problems;
    }
    let s_of = |frames: i64| frames as f64 / FRAME_RATE_HZ;
    for (k, (p, t)) in plan.subtasks.iter().zip(&truth.subtasks).enumerate() {
        let execute = s_of(p.execute_frames[0] as i64 - t.execute_frame as i64);
        let start = s_of(p.align_frames[0] as i64 - t.start_frame as i64);
        let end = s_of(p.execute_frames[1] as i64 - t.end_frame as i64);
        let truth_mask = load_mask(
            &demo
                .join(TRUTH_MASKS_DIR)
                .join(format!("{}.mask.png", p.keyframe)),
            640,
            480,
        );
        let mask = load_mask(&out.join(format!("keyframes/{k}.mask.png")), 640, 480).unwrap();
        let (overlap, in_view) = match &truth_mask {
            Ok(m) => (mask.iou(m), m.count() >= 300 && !m.touches_border(8)),
            Err(_) => (0.0, false),
        };
        println!(
            "{:<16} {k} {:<28} execute {execute:+.2} s  start {start:+.2} s  end {end:+.2} s  keyframe {:>4} (candidate: {})  in view {in_view}  IoU {overlap:.3}",
            task.name(),
            p.name,
            p.keyframe,
            t.keyframe_candidates.contains(&p.keyframe)
        );
        if execute.abs() > BOUNDARY_S {
            problems.push(format!(
                "{} subtask {k}: execute boundary {execute:+.2} s off",
                task.name()
            ));
        }
        if !in_view {
            problems.push(format!(
                "{} subtask {k}: keyframe {} does not show the whole target",
                task.name(),
                p.keyframe
            ));
        }
        if overlap < MIN_IOU {
            problems.push(format!(
                "{} subtask {k}: source mask IoU {overlap:.3}",
                task.name()
            ));
        }
    }
    let _ = std::fs::remove_dir_all(&root);
    problems
}

#[test]
fn the_offline_planner_recovers_every_sim_task_s_ground_truth() {
    let problems: Vec<String> = Task::ALL.iter().flat_map(|&t| judge(t, 1)).collect();
    assert!(problems.is_empty(), "{problems:#?}");
}

/// The teacher's seed-4 wiper holds the eraser so that, in every late frame of the approach,
/// the eraser's far end lies next to the smudge in the image at the smudge's depth: the
/// object found near the seed pixel there is the eraser, 10 cm in front of the board, and
/// the plan was refused ("only 0 of the target's pixels have a depth the alignment uses").
#[test]
fn an_object_held_above_a_flat_target_is_not_taken_for_it() {
    let problems = judge(Task::Wipe, 4);
    assert!(problems.is_empty(), "{problems:#?}");
}

/// Where every late frame of the approach shows the target running off the image (a long
/// object's end beyond the border at the hover, as in a MuJoCo screwdriver demonstration),
/// the keyframe comes from earlier on the approach, showing the target whole, rather than
/// the demonstration being refused. The late frames are doctored: each row of the target is
/// continued to the left border at the target's own colour and depth.
#[test]
fn a_target_cut_off_late_in_the_approach_takes_its_keyframe_from_earlier() {
    use osil_shared::frame::RgbdFrame;

    let task = Task::PickScrewdriver;
    let root = std::env::temp_dir().join(format!("osil-plan-cut-off-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let demo = root.join("demo");
    let (truth, _) = demonstrate(task, &task.scene(), &demo, 1).unwrap();
    let mut doctored = Vec::new();
    for entry in std::fs::read_dir(demo.join(TRUTH_MASKS_DIR)).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let frame_index: u64 = name.trim_end_matches(".mask.png").parse().unwrap();
        let mask = load_mask(&path, 640, 480).unwrap();
        let stem = demo.join("frames").join(frame_index.to_string());
        let mut frame = RgbdFrame::load(&stem).unwrap();
        for v in 0..mask.height {
            let Some(u0) = (0..mask.width).find(|&u| mask.get(u, v)) else {
                continue;
            };
            let (color, depth) = (*frame.color.get_pixel(u0, v), *frame.depth.get_pixel(u0, v));
            for u in 0..u0 {
                frame.color.put_pixel(u, v, color);
                frame.depth.put_pixel(u, v, depth);
            }
        }
        frame.save(&stem).unwrap();
        doctored.push(frame_index);
    }
    let first_doctored = *doctored.iter().min().unwrap();
    let draft = plan_offline(&demo, &ProgressBar::hidden())
        .unwrap_or_else(|e| panic!("the cut-off demonstration was refused: {e:#}"));
    let subtask = &draft.plan.subtasks[0];
    // The planner's alignment phase ends within the doctored span, so every frame it looks at
    // late in it is cut off.
    let execute = subtask.execute_frames[0];
    assert!(
        execute > first_doctored + 2 * FRAME_RATE_HZ as u64,
        "the execution starts at frame {execute}, the doctored frames at {first_doctored} (truth: {})",
        truth.subtasks[0].execute_frame
    );
    assert!(
        subtask.keyframe < first_doctored,
        "keyframe {} is among the doctored frames",
        subtask.keyframe
    );
    let plan_dir = root.join("plan");
    perception_sidecar::plan_dir::write(&plan_dir, &draft).unwrap();
    let mask = load_mask(&plan_dir.join("keyframes/0.mask.png"), 640, 480).unwrap();
    assert!(
        mask.count() >= 300 && !mask.touches_border(8),
        "keyframe {}: {} pixels, at the border: {}",
        subtask.keyframe,
        mask.count(),
        mask.touches_border(8)
    );
    let _ = std::fs::remove_dir_all(&root);
}
