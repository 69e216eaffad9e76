//! The simulated camera of `run --camera sim` and `calibrate --camera sim`: a task's scene
//! (as demonstrated, or randomised from a seed), the camera mounted at a true `T_ee_cam`
//! that may differ from the calibration the command is given.

use std::path::Path;

use nalgebra::Isometry3;
use osil_shared::demo::HandEyeFile;
use osil_shared::ipc::RobotState;
use osil_sim::camera::wrist_camera;
use osil_sim::{trial_scene, SimCamera, Task};
use rand::rngs::SmallRng;
use rand::SeedableRng;

/// The calibration in `path`, or the simulated camera's nominal wrist mount.
pub fn hand_eye_or_nominal(path: Option<&Path>) -> anyhow::Result<Isometry3<f64>> {
    Ok(match path {
        Some(p) => HandEyeFile::load(p)?,
        None => wrist_camera(),
    })
}

/// The camera looking at `task`'s scene (randomised from `seed`; 0: as demonstrated) with
/// the arm in `state`, mounted at the transform in `truth` (the nominal mount when None).
pub fn mounted_camera(
    task: Task,
    seed: u64,
    state: &RobotState,
    truth: Option<&Path>,
) -> anyhow::Result<SimCamera> {
    let world = if seed == 0 {
        task.scene()
    } else {
        trial_scene(task, &mut SmallRng::seed_from_u64(seed))
    };
    Ok(SimCamera::new(world, state, seed).mounted_at(hand_eye_or_nominal(truth)?))
}
