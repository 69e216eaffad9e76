//! The demonstration directory, the method's one input (DESIGN.md "Data on disk"):
//! `camera.json`, `hand_eye.json` (`T_ee_cam`), `meta.json`, `frames/<index>.color.png|.depth.png`
//! and `trajectory.csv` (per frame: index, time, `O_T_EE`, gripper width).
//!
//! - [`trajectory`]: `trajectory.csv`, row by row (the controller replays it too);
//! - [`files`]: the small JSON files;
//! - [`ros_hand_eye`]: hand-eye calibrations made by ROS tools (easy_handeye's YAML,
//!   a `TransformStamped`), read as `T_ee_cam`;
//! - [`writer`]: recording by appending, fsync'ed frame by frame, and [`DemoSink`], what a
//!   demonstrator (the recorder, the simulated teacher) writes into;
//! - [`reader`]: opening a recording with every file checked, as the planners read it.

pub mod files;
pub mod reader;
pub mod ros_hand_eye;
pub mod trajectory;
pub mod writer;

pub use files::{write_json, DemoMeta, HandEyeFile, DEMO_VERSION};
pub use reader::{Demo, DemoError};
pub use trajectory::{read_trajectory, DemoSample, Trajectory, TrajectoryError, TrajectoryWriter};
pub use writer::{DemoSink, DemoWriter};
