//! A MuJoCo scene brought up for one trial or one demonstration: the scene file written, a
//! controller serving an arm whose joints are the scene's Panda (`[arm.sim.mujoco]`), the
//! link to it, and the wrist camera on the sidecar's copy of the scene.

use std::path::Path;

use nalgebra::Isometry3;
use osil_mujoco::library::panda_dir;
use osil_mujoco::{scene, MujocoCamera, PhysicalParams};
use osil_shared::camera::CameraIntrinsics;
use osil_shared::file_error::FileError;
use osil_sim::World;

use crate::controller_process::{set, ControllerProcess};
use crate::eval::error::TrialsError;
use crate::eval::serving::serve;
use crate::link::SidecarLink;

/// The scene file of a stage, in its directory.
pub const SCENE_FILE: &str = "scene.xml";

/// A controller over a MuJoCo scene, the link to it, and the scene's wrist camera.
pub struct Stage {
    /// The controller (stopped when dropped).
    pub controller: ControllerProcess,
    /// The link to it.
    pub link: SidecarLink,
    /// The wrist camera.
    pub camera: MujocoCamera,
}

/// Brings up `world` (with `params`) in `dir`: writes its scene, starts the controller with
/// `base` (a controller config) serving the scene's Panda on its own link instance `instance`,
/// and opens the camera mounted at `t_ee_cam`, its sensor noise from `seed`.
pub fn bring_up(
    base: &toml::Table,
    dir: &Path,
    instance: &str,
    world: &World,
    params: &PhysicalParams,
    seed: u64,
    t_ee_cam: &Isometry3<f64>,
) -> Result<Stage, TrialsError> {
    std::fs::create_dir_all(dir).map_err(|e| FileError::new(dir, e))?;
    let path = dir.join(SCENE_FILE);
    let mujoco = |e: osil_mujoco::MujocoError| TrialsError::Mujoco(e.to_string());
    let xml = scene::mjcf(
        world,
        params,
        &panda_dir().map_err(mujoco)?,
        &CameraIntrinsics::d435_640x480(),
    );
    scene::write(&path, &xml)?;
    let mut table = base.clone();
    set(&mut table, &["link"], "instance", instance.into());
    let scene = path.to_string_lossy().to_string();
    set(&mut table, &["arm", "sim", "mujoco"], "scene", scene.into());
    // The camera first: loading its scene and starting its renderer take about a second,
    // which a connected link would spend without a heartbeat.
    let camera = MujocoCamera::open(&path, world.clone(), instance, seed)
        .map_err(mujoco)?
        .mounted_at(*t_ee_cam);
    let (controller, link) = serve(&table, dir, false)?;
    Ok(Stage {
        controller,
        link,
        camera,
    })
}
