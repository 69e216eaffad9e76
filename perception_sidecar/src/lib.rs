//! The osil perception sidecar: camera sources, alignment (keypoints, GICP with RANSAC,
//! target localisation), planning and the subtask sequencer. It grows issue by issue; the
//! controller side it talks to lives in `rt_controller`.

pub mod align;
pub mod link;
pub mod models;
pub mod planner;
pub mod recording;
pub mod run;
pub mod sim;
