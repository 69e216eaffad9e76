//! Planners turn one demonstration into a plan directory (DESIGN.md): subtasks with their
//! keyframes, source masks and keypoints, and replays. [`ground_truth`] builds it from the
//! simulated teacher's ground truth — the reference every other planner is judged against.

pub mod ground_truth;
pub mod plan_dir;
