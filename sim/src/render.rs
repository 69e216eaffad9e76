//! The wrist camera's renderer: ray casting of the world (one ray per pixel, primary hits
//! culled by each part's screen rectangle, shadow rays culled by bounding spheres), Lambert
//! shading under a directional light with hard shadows, and RealSense-D435-like depth.

use image::RgbImage;
use nalgebra::{Isometry3, Matrix3, Point3, Vector3};
use osil_shared::camera::CameraIntrinsics;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rayon::prelude::*;

use super::world::{Surface, World};
use osil_shared::frame::{DepthImage, Mask, RgbdFrame};

/// How the simulated sensor spoils depth, after the D435 at short range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthModel {
    /// Standard deviation at 1 m (m); it grows with z² (stereo depth error).
    pub sigma_at_1m: f64,
    /// A pixel whose neighbour is nearer by more than this (m) lies in the occlusion band of
    /// a depth discontinuity and reads nothing with probability `edge_hole_probability`.
    pub edge_jump_m: f64,
    /// See `edge_jump_m`.
    pub edge_hole_probability: f64,
    /// Probability that any pixel reads nothing.
    pub dropout_probability: f64,
    /// Nearest depth the sensor reads (m); nearer surfaces read nothing.
    pub min_depth_m: f64,
}

impl Default for DepthModel {
    fn default() -> Self {
        Self {
            sigma_at_1m: 0.004,
            edge_jump_m: 0.02,
            edge_hole_probability: 0.6,
            dropout_probability: 0.005,
            min_depth_m: 0.1,
        }
    }
}

impl DepthModel {
    /// Exact depth: no noise, no holes (for tests that need the geometry alone).
    pub fn exact() -> Self {
        Self {
            sigma_at_1m: 0.0,
            edge_jump_m: f64::INFINITY,
            edge_hole_probability: 0.0,
            dropout_probability: 0.0,
            min_depth_m: 0.0,
        }
    }
}

/// One rendered view: the RGB-D frame and, per pixel, which body it shows.
#[derive(Debug, Clone)]
pub struct View {
    /// Colour and (spoilt) depth.
    pub frame: RgbdFrame,
    /// Row-major: 0 = table or nothing, k + 1 = body k.
    pub labels: Vec<u16>,
}

impl View {
    /// The pixels showing body `index`.
    pub fn mask(&self, index: usize) -> Mask {
        let (w, h) = self.frame.color.dimensions();
        mask_of(&self.labels, w, h, index)
    }
}

/// The pixels of a `width`×`height` label image (see [`View::labels`]) showing body `index`.
pub fn mask_of(labels: &[u16], width: u32, height: u32, index: usize) -> Mask {
    let label = index as u16 + 1;
    Mask {
        width,
        height,
        pixels: labels.iter().map(|&l| l == label).collect(),
    }
}

/// A part prepared for one frame.
struct FramePart {
    body: u16,
    shape: super::shape::Shape,
    surface: Surface,
    /// World → part.
    world_to_part: Isometry3<f64>,
    /// Camera ray direction → part-frame direction.
    cam_dir_to_part: Matrix3<f64>,
    /// Camera origin in the part frame.
    origin_in_part: Vector3<f64>,
    /// Part → world rotation (normals).
    part_to_world: Matrix3<f64>,
    /// Bounding sphere (world frame).
    center: Vector3<f64>,
    radius: f64,
    /// Screen rectangle the part can cover (inclusive pixel bounds).
    rect: [i64; 4],
}

/// Renders views of worlds through one camera model.
pub struct Renderer {
    camera: CameraIntrinsics,
}

/// What a primary ray hit.
struct Hit {
    z: f64,
    normal: Vector3<f64>,
    color: [u8; 3],
    label: u16,
}

impl Renderer {
    /// A renderer for `camera`'s image size and intrinsics.
    pub fn new(camera: &CameraIntrinsics) -> Self {
        Self { camera: *camera }
    }

    fn screen_rect(&self, center_cam: &Vector3<f64>, radius: f64) -> [i64; 4] {
        let (w, h) = (i64::from(self.camera.width), i64::from(self.camera.height));
        if center_cam.z - radius <= 1e-3 {
            return [0, 0, w - 1, h - 1];
        }
        let (mut u0, mut v0, mut u1, mut v1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for corner in 0..8 {
            let s = |bit: i32| {
                if corner & (1 << bit) != 0 {
                    radius
                } else {
                    -radius
                }
            };
            let p = center_cam + Vector3::new(s(0), s(1), s(2));
            let (u, v) = (
                self.camera.fx * p.x / p.z + self.camera.cx,
                self.camera.fy * p.y / p.z + self.camera.cy,
            );
            (u0, v0, u1, v1) = (u0.min(u), v0.min(v), u1.max(u), v1.max(v));
        }
        [
            (u0.floor() as i64).clamp(0, w),
            (v0.floor() as i64).clamp(0, h),
            (u1.ceil() as i64).clamp(-1, w - 1),
            (v1.ceil() as i64).clamp(-1, h - 1),
        ]
    }

    fn prepare(&self, world: &World, t_world_cam: &Isometry3<f64>) -> Vec<FramePart> {
        let r_wc = t_world_cam.rotation.to_rotation_matrix().into_inner();
        let mut parts = Vec::new();
        for (k, body) in world.bodies.iter().enumerate() {
            for part in &body.parts {
                let t_world_part = body.pose * part.offset;
                let world_to_part = t_world_part.inverse();
                let r_pw = world_to_part.rotation.to_rotation_matrix().into_inner();
                let center = t_world_part.translation.vector;
                let radius = part.shape.bounding_radius();
                let center_cam = t_world_cam
                    .inverse_transform_point(&Point3::from(center))
                    .coords;
                parts.push(FramePart {
                    body: k as u16 + 1,
                    shape: part.shape,
                    surface: part.surface,
                    world_to_part,
                    cam_dir_to_part: r_pw * r_wc,
                    origin_in_part: (world_to_part * Point3::from(t_world_cam.translation.vector))
                        .coords,
                    part_to_world: r_pw.transpose(),
                    center,
                    radius,
                    rect: self.screen_rect(&center_cam, radius),
                });
            }
        }
        parts
    }

    /// Whether the segment from `p` toward the light is blocked by a part.
    fn shadowed(parts: &[FramePart], p: &Vector3<f64>, toward: &Vector3<f64>) -> bool {
        parts.iter().any(|part| {
            let oc = part.center - p;
            let along = oc.dot(toward);
            if along < -part.radius || oc.norm_squared() - along * along > part.radius * part.radius
            {
                return false;
            }
            let o = (part.world_to_part * Point3::from(*p)).coords;
            let d = part.world_to_part.rotation * toward;
            part.shape.intersect(&o, &d).is_some()
        })
    }

    /// Renders `world` seen from a camera at `t_world_cam` (optical frame), with depth
    /// spoilt by `depth` (random draws from `seed`).
    ///
    /// Rows are cast in parallel (rayon, one task per row); every pixel depends only on the
    /// scene, so the image is the same on any number of threads. The depth model's random
    /// draws run after, in one pass in pixel order.
    pub fn render(
        &self,
        world: &World,
        t_world_cam: &Isometry3<f64>,
        depth: &DepthModel,
        seed: u64,
    ) -> View {
        let c = &self.camera;
        let (w, h) = (c.width as usize, c.height as usize);
        let parts = self.prepare(world, t_world_cam);
        let mut color_bytes = vec![0u8; 3 * w * h];
        let mut z_exact = vec![0.0f64; w * h];
        let mut labels = vec![0u16; w * h];
        color_bytes
            .par_chunks_mut(3 * w)
            .zip(z_exact.par_chunks_mut(w))
            .zip(labels.par_chunks_mut(w))
            .enumerate()
            .for_each_init(Vec::new, |active, (v, ((rgb, z), label))| {
                let row = Row { v, rgb, z, label };
                self.cast_row(world, &parts, t_world_cam, active, row);
            });
        let depth_image = depth.spoil(&z_exact, w, h, c.depth_scale, seed);
        let color = RgbImage::from_raw(c.width, c.height, color_bytes)
            .expect("the buffer has 3 bytes per pixel");
        View {
            frame: RgbdFrame {
                color,
                depth: depth_image,
            },
            labels,
        }
    }

    /// Casts one image row: per pixel the primary ray, its nearest hit, Lambert shading with
    /// the shadow ray, the body label and the exact depth (0 where the ray hits nothing).
    /// `active` is scratch space for the parts whose screen rectangle spans the row.
    fn cast_row<'p>(
        &self,
        world: &World,
        parts: &'p [FramePart],
        t_world_cam: &Isometry3<f64>,
        active: &mut Vec<&'p FramePart>,
        row: Row<'_>,
    ) {
        let c = &self.camera;
        let r_wc = t_world_cam.rotation.to_rotation_matrix().into_inner();
        let origin = t_world_cam.translation.vector;
        let light = world.light;
        let v = row.v;
        active.clear();
        active.extend(
            parts
                .iter()
                .filter(|p| (p.rect[1]..=p.rect[3]).contains(&(v as i64))),
        );
        let dy = (v as f64 - c.cy) / c.fy;
        // Ray directions with z = 1 (a hit's parameter t is its depth), stepped along the row.
        let mut d = Vector3::new(-c.cx / c.fx, dy, 1.0);
        let mut d_world = r_wc * d;
        let (du, du_world) = (1.0 / c.fx, r_wc.column(0) / c.fx);
        for u in 0..row.z.len() {
            if u > 0 {
                d.x += du;
                d_world += du_world;
            }
            let Some(hit) = Self::nearest_hit(world, active, u, &origin, &d, &d_world) else {
                continue;
            };
            let p = origin + d_world * hit.z;
            let lambert = hit.normal.dot(&light.toward).max(0.0);
            let lit =
                lambert > 0.0 && !Self::shadowed(parts, &(p + hit.normal * 1e-4), &light.toward);
            let shade = light.ambient + (1.0 - light.ambient) * if lit { lambert } else { 0.0 };
            for (out, x) in row.rgb[3 * u..3 * u + 3].iter_mut().zip(hit.color) {
                *out = (f64::from(x) * shade).min(255.0) as u8;
            }
            row.z[u] = hit.z;
            row.label[u] = hit.label;
        }
    }

    /// The nearest surface pixel `u`'s primary ray meets: the table plane or one of the
    /// `active` parts. `d` is the ray's direction in the camera frame (z = 1), `d_world` in
    /// the world frame, from the camera's `origin`.
    fn nearest_hit(
        world: &World,
        active: &[&FramePart],
        u: usize,
        origin: &Vector3<f64>,
        d: &Vector3<f64>,
        d_world: &Vector3<f64>,
    ) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        if d_world.z < -1e-12 {
            let z = -origin.z / d_world.z;
            if z > 0.0 {
                // On the plane exactly (rounding would flicker the checker at z = 0).
                let p = origin + d_world * z;
                best = Some(Hit {
                    z,
                    normal: Vector3::z(),
                    color: world.table.color_at(&Vector3::new(p.x, p.y, 0.0)),
                    label: 0,
                });
            }
        }
        for part in active {
            if !(part.rect[0]..=part.rect[2]).contains(&(u as i64)) {
                continue;
            }
            let dl = part.cam_dir_to_part * d;
            if let Some((z, n)) = part.shape.intersect(&part.origin_in_part, &dl) {
                if best.as_ref().is_none_or(|b| z < b.z) {
                    let local = part.origin_in_part + dl * z;
                    best = Some(Hit {
                        z,
                        normal: part.part_to_world * n,
                        color: part.surface.color_at(&local),
                        label: part.body,
                    });
                }
            }
        }
        best
    }
}

/// One image row's outputs, written by [`Renderer::cast_row`].
struct Row<'a> {
    /// The row's index from the top.
    v: usize,
    /// RGB, 3 bytes per pixel.
    rgb: &'a mut [u8],
    /// Exact depth per pixel (m; 0 = nothing hit).
    z: &'a mut [f64],
    /// Body label per pixel (see [`View::labels`]).
    label: &'a mut [u16],
}

impl DepthModel {
    /// Applies the model to a `w`×`h` image of exact depths (m; 0 = no surface) and quantises
    /// them to sensor units of `depth_scale` m, with random draws from `seed`: what any
    /// renderer's exact depth becomes on the simulated D435.
    pub fn spoil(&self, z: &[f64], w: usize, h: usize, depth_scale: f64, seed: u64) -> DepthImage {
        let mut rng = SmallRng::seed_from_u64(seed);
        let mut out = vec![0u16; w * h];
        // Dropouts as gaps between failures (one draw per dropout, not one per pixel).
        let gap = |rng: &mut SmallRng| -> usize {
            if self.dropout_probability <= 0.0 {
                return usize::MAX;
            }
            let x: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
            (x.ln() / (1.0 - self.dropout_probability).ln()) as usize
        };
        let mut next_dropout = gap(&mut rng);
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                let zi = z[i];
                if i == next_dropout {
                    next_dropout = next_dropout.saturating_add(1 + gap(&mut rng));
                    continue;
                }
                if zi <= self.min_depth_m || zi <= 0.0 {
                    continue;
                }
                let nearer_neighbour = [
                    (u > 0, i.wrapping_sub(1)),
                    (u + 1 < w, i + 1),
                    (v > 0, i.wrapping_sub(w)),
                    (v + 1 < h, i + w),
                ]
                .iter()
                .any(|&(ok, j)| ok && z[j] > 0.0 && zi - z[j] > self.edge_jump_m);
                if nearer_neighbour && rng.random::<f64>() < self.edge_hole_probability {
                    continue;
                }
                let noise: f64 = if self.sigma_at_1m > 0.0 {
                    rng.sample::<f64, _>(StandardNormal) * self.sigma_at_1m * zi * zi
                } else {
                    0.0
                };
                out[i] = ((zi + noise) / depth_scale + 0.5).clamp(1.0, 65535.0) as u16;
            }
        }
        DepthImage::from_raw(w as u32, h as u32, out).expect("one value per pixel")
    }
}
