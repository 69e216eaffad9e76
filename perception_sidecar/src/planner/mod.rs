//! Planners turn one demonstration ([`demo`]) into a plan directory ([`plan_dir`], DESIGN.md):
//! subtasks with their keyframes, source masks and keypoints, and replays. [`offline`] needs no
//! network, model or annotation (from [`motion`], [`source_mask`] and [`describe`]); [`gemini`]
//! is the paper's; [`ground_truth`] builds the plan from the simulated teacher's ground truth —
//! the reference the others are judged against.

pub mod contact_sheet;
pub mod demo;
pub mod describe;
pub mod gemini;
pub mod ground_truth;
pub mod motion;
pub mod offline;
pub mod plan_dir;
pub mod source_mask;
