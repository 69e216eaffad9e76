//! The wrist camera as MuJoCo's renderer draws it: offscreen through EGL, colour and the depth
//! buffer made metric (the distance along the optical axis), from the camera placed at its
//! mount on the hand.

use image::RgbImage;
use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;
use nalgebra::Isometry3;
use osil_shared::camera::CameraIntrinsics;
use osil_sim::render::{DepthModel, Renderer};
use osil_sim::World;

use crate::error::MujocoError;
use crate::model::{mujoco_camera_from_optical, SceneData, SceneIndex};
use crate::scene::SUN;

/// A body's label in a view counts only where its surface lies within this of the depth
/// MuJoCo drew (m): elsewhere the robot's fingers hide it.
const LABEL_DEPTH_M: f64 = 0.004;
/// Depths at or beyond this fraction of the far plane read as nothing there.
const FAR_FRACTION: f32 = 0.99;

/// One exposure: colour and exact metric depth (m, row-major; 0 where nothing is hit).
pub struct Exposure {
    /// Colour.
    pub color: RgbImage,
    /// Depth along the optical axis (m).
    pub z: Vec<f64>,
}

/// The scene's wrist camera, drawn by MuJoCo.
pub struct WristRenderer {
    renderer: MjRenderer,
    camera: CameraIntrinsics,
    far_m: f32,
}

impl WristRenderer {
    /// A renderer of `data`'s scene through the wrist camera of `index` at `camera`'s size.
    /// The world's light is the scene's only one: the Menagerie's own tracking light (`top`)
    /// is switched off in `data`'s model.
    pub fn new(
        data: &mut SceneData,
        index: &SceneIndex,
        camera: &CameraIntrinsics,
    ) -> Result<Self, MujocoError> {
        // SAFETY: switching a light changes no size, index or address of the model.
        unsafe {
            let model = data.model_mut();
            for light in 0..model.light_active().len() {
                if model.id_to_name(MjtObjBase::mjOBJ_LIGHT, light) != Some(SUN) {
                    model.light_active_mut()[light] = false;
                }
            }
        }
        let model = data.model();
        let renderer = MjRenderer::builder()
            .width(camera.width)
            .height(camera.height)
            .rgb(true)
            .depth(true)
            .camera(MjvCamera::new_fixed(index.camera.1))
            .build(model)
            .map_err(|e| MujocoError::Renderer {
                why: format!("{e:?}"),
            })?;
        let far_m = model.vis().map.zfar * model.stat().extent as f32;
        Ok(Self {
            renderer,
            camera: *camera,
            far_m,
        })
    }

    /// Renders `data`'s scene from the optical camera pose `t_o_cam` (scene frame).
    pub fn render(
        &mut self,
        data: &mut SceneData,
        index: &SceneIndex,
        t_o_cam: &Isometry3<f64>,
    ) -> Result<Exposure, MujocoError> {
        let mocap = index.camera.0;
        let q = t_o_cam.rotation * mujoco_camera_from_optical();
        let p = t_o_cam.translation.vector;
        data.mocap_pos_mut()[mocap] = [p.x, p.y, p.z];
        data.mocap_quat_mut()[mocap] = [q.w, q.i, q.j, q.k];
        data.kinematics();
        data.camlight();
        let failed = |e: mujoco_rs::prelude::RendererError| MujocoError::Renderer {
            why: format!("{e:?}"),
        };
        self.renderer.sync_data(data).map_err(failed)?;
        self.renderer.render().map_err(failed)?;
        let (w, h) = (self.camera.width, self.camera.height);
        let rgb = self
            .renderer
            .rgb_flat()
            .ok_or_else(|| MujocoError::Renderer {
                why: "no colour buffer".into(),
            })?;
        let color =
            RgbImage::from_raw(w, h, rgb.to_vec()).ok_or_else(|| MujocoError::Renderer {
                why: "colour buffer of the wrong size".into(),
            })?;
        let far = self.far_m * FAR_FRACTION;
        let z = self
            .renderer
            .depth_flat()
            .ok_or_else(|| MujocoError::Renderer {
                why: "no depth buffer".into(),
            })?
            .iter()
            .map(|&d| if d >= far { 0.0 } else { f64::from(d) })
            .collect();
        Ok(Exposure { color, z })
    }
}

/// Per pixel of a view of `world` from `t_world_cam` (optical, world frame) whose exact
/// depth MuJoCo drew as `z`, which body it shows (0: the table, the robot or nothing; k + 1:
/// body k): osil-sim's ray caster names the bodies of the world's own geometry, kept where
/// their surface lies where MuJoCo drew one (the robot's fingers hide them elsewhere).
pub fn labels(
    world: &World,
    t_world_cam: &Isometry3<f64>,
    camera: &CameraIntrinsics,
    z: &[f64],
) -> Vec<u16> {
    let view = Renderer::new(camera).render(world, t_world_cam, &DepthModel::exact(), 0);
    let scale = camera.depth_scale;
    view.labels
        .iter()
        .zip(view.frame.depth.as_raw())
        .zip(z)
        .map(|((&label, &d), &z)| {
            let agrees = d > 0 && (f64::from(d) * scale - z).abs() <= LABEL_DEPTH_M;
            if agrees {
                label
            } else {
                0
            }
        })
        .collect()
}
