//! Synthetic views of primitive objects with known poses, for tests and benchmarks of the
//! alignment: surface clouds seen from one viewpoint, and ray-cast RGB-D frames of a table
//! with objects on it (the full simulated world arrives with the simulation work).

use image::{Luma, Rgb, RgbImage};
use nalgebra::{Isometry3, Point3, Vector3};
use osil_shared::camera::CameraIntrinsics;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};

use super::cloud::Cloud;
use super::frame::{DepthImage, Mask, RgbdFrame};

/// A primitive in its own frame (cylinder axis along z, both centred at the origin).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// A box with these half-sides (m).
    Cuboid {
        /// Half-sides.
        half: Vector3<f64>,
    },
    /// An upright cylinder.
    Cylinder {
        /// Radius (m).
        radius: f64,
        /// Half the height (m).
        half_height: f64,
    },
}

/// A coloured primitive placed in the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Object {
    /// The primitive.
    pub shape: Shape,
    /// Its pose in the world.
    pub pose: Isometry3<f64>,
    /// Its colour.
    pub color: [u8; 3],
}

impl Shape {
    /// A random surface point and its outward normal, uniform over the area.
    fn sample_surface(&self, rng: &mut SmallRng) -> (Point3<f64>, Vector3<f64>) {
        match *self {
            Shape::Cuboid { half } => {
                let areas = [half.y * half.z, half.x * half.z, half.x * half.y];
                let total: f64 = areas.iter().sum();
                let mut pick = rng.random::<f64>() * total;
                let mut axis = 0;
                while axis < 2 && pick > areas[axis] {
                    pick -= areas[axis];
                    axis += 1;
                }
                let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
                let mut p = Vector3::new(
                    rng.random_range(-half.x..half.x),
                    rng.random_range(-half.y..half.y),
                    rng.random_range(-half.z..half.z),
                );
                p[axis] = sign * half[axis];
                let mut n = Vector3::zeros();
                n[axis] = sign;
                (Point3::from(p), n)
            }
            Shape::Cylinder {
                radius,
                half_height,
            } => {
                let side = 2.0 * radius * half_height * 2.0;
                let caps = radius * radius;
                if rng.random::<f64>() * (side + caps) < side {
                    let a = rng.random::<f64>() * std::f64::consts::TAU;
                    let n = Vector3::new(a.cos(), a.sin(), 0.0);
                    (
                        Point3::from(
                            n * radius + Vector3::z() * rng.random_range(-half_height..half_height),
                        ),
                        n,
                    )
                } else {
                    let (r, a) = (
                        radius * rng.random::<f64>().sqrt(),
                        rng.random::<f64>() * std::f64::consts::TAU,
                    );
                    let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
                    (
                        Point3::new(r * a.cos(), r * a.sin(), sign * half_height),
                        Vector3::z() * sign,
                    )
                }
            }
        }
    }

    /// Ray (origin, direction, both in the shape's frame) → (distance, outward normal).
    fn intersect(&self, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<(f64, Vector3<f64>)> {
        match *self {
            Shape::Cuboid { half } => {
                let (mut near, mut far, mut axis) = (f64::NEG_INFINITY, f64::INFINITY, 0);
                for i in 0..3 {
                    if d[i].abs() < 1e-12 {
                        if o[i].abs() > half[i] {
                            return None;
                        }
                        continue;
                    }
                    let (a, b) = ((-half[i] - o[i]) / d[i], (half[i] - o[i]) / d[i]);
                    let (a, b) = (a.min(b), a.max(b));
                    if a > near {
                        near = a;
                        axis = i;
                    }
                    far = far.min(b);
                }
                if near > far || near <= 0.0 {
                    return None;
                }
                let mut n = Vector3::zeros();
                n[axis] = -d[axis].signum();
                Some((near, n))
            }
            Shape::Cylinder {
                radius,
                half_height,
            } => {
                let mut best: Option<(f64, Vector3<f64>)> = None;
                let (a, b, c) = (
                    d.x * d.x + d.y * d.y,
                    2.0 * (o.x * d.x + o.y * d.y),
                    o.x * o.x + o.y * o.y - radius * radius,
                );
                if a > 1e-12 && b * b - 4.0 * a * c >= 0.0 {
                    let t = (-b - (b * b - 4.0 * a * c).sqrt()) / (2.0 * a);
                    let p = o + d * t;
                    if t > 0.0 && p.z.abs() <= half_height {
                        best = Some((t, Vector3::new(p.x, p.y, 0.0) / radius));
                    }
                }
                for sign in [1.0, -1.0] {
                    if d.z.abs() > 1e-12 {
                        let t = (sign * half_height - o.z) / d.z;
                        let p = o + d * t;
                        if t > 0.0
                            && p.x * p.x + p.y * p.y <= radius * radius
                            && best.is_none_or(|(bt, _)| t < bt)
                        {
                            best = Some((t, Vector3::z() * sign));
                        }
                    }
                }
                best
            }
        }
    }
}

/// The part of `object` a camera at `t_world_cam` sees: `n` surface samples facing the
/// camera, in the camera frame, with isotropic Gaussian noise of `noise_m`.
pub fn surface_view(
    object: &Object,
    t_world_cam: &Isometry3<f64>,
    n: usize,
    noise_m: f64,
    seed: u64,
) -> Cloud {
    let mut rng = SmallRng::seed_from_u64(seed);
    let normal = Normal::new(0.0, noise_m.max(1e-12)).expect("valid σ");
    let t_cam_obj = t_world_cam.inverse() * object.pose;
    let mut cloud = Cloud::default();
    while cloud.len() < n {
        let (p, nrm) = object.shape.sample_surface(&mut rng);
        let (p, nrm) = (t_cam_obj * p, t_cam_obj.rotation * nrm);
        if nrm.dot(&p.coords) < -1e-6 * p.coords.norm() {
            let jitter = Vector3::from_fn(|_, _| normal.sample(&mut rng));
            cloud.points.push(p + jitter);
            cloud.colors.push(object.color);
        }
    }
    cloud
}

/// A table top (the world's z = 0 plane) with objects on it.
#[derive(Debug, Clone)]
pub struct TableScene {
    /// Table colour.
    pub table_color: [u8; 3],
    /// The objects.
    pub objects: Vec<Object>,
}

/// The nearest surface along a ray: distance, normal, colour, object index (None: table).
type Hit = (f64, Vector3<f64>, [u8; 3], Option<usize>);

/// Renders colour, depth (D435-like noise σ = `noise_at_1m`·z², 1 mm quantisation) and one
/// mask per object, for a camera at `t_world_cam` (optical frame).
pub fn render(
    scene: &TableScene,
    camera: &CameraIntrinsics,
    t_world_cam: &Isometry3<f64>,
    noise_at_1m: f64,
    seed: u64,
) -> (RgbdFrame, Vec<Mask>) {
    let (w, h) = (camera.width, camera.height);
    let mut color = RgbImage::new(w, h);
    let mut depth = DepthImage::new(w, h);
    let mut masks: Vec<Mask> = scene.objects.iter().map(|_| Mask::empty(w, h)).collect();
    let mut rng = SmallRng::seed_from_u64(seed);
    let light = Vector3::new(0.3, -0.2, 1.0).normalize();
    let origin = t_world_cam.translation.vector;
    let locals: Vec<Isometry3<f64>> = scene.objects.iter().map(|o| o.pose.inverse()).collect();
    for v in 0..h {
        for u in 0..w {
            let ray_cam = camera.back_project(f64::from(u), f64::from(v), 1.0).coords;
            let dir = t_world_cam.rotation * ray_cam;
            let mut hit: Option<Hit> = None;
            if dir.z < -1e-9 {
                let t = -origin.z / dir.z;
                hit = Some((t, Vector3::z(), scene.table_color, None));
            }
            for (k, (obj, local)) in scene.objects.iter().zip(&locals).enumerate() {
                let (o, d) = (local * Point3::from(origin), local.rotation * dir);
                if let Some((t, n)) = obj.shape.intersect(&o.coords, &d) {
                    if hit.is_none_or(|(ht, ..)| t < ht) {
                        hit = Some((t, obj.pose.rotation * n, obj.color, Some(k)));
                    }
                }
            }
            let Some((t, n, c, id)) = hit else { continue };
            let z = t * ray_cam.z;
            let shade = 0.35 + 0.65 * n.dot(&light).max(0.0);
            color.put_pixel(
                u,
                v,
                Rgb(c.map(|x| (f64::from(x) * shade).min(255.0) as u8)),
            );
            let noisy = z + noise_at_1m
                * z
                * z
                * Normal::new(0.0, 1.0).expect("unit normal").sample(&mut rng);
            depth.put_pixel(
                u,
                v,
                Luma([(noisy / camera.depth_scale).round().clamp(0.0, 65535.0) as u16]),
            );
            if let Some(k) = id {
                masks[k].pixels[(v * w + u) as usize] = true;
            }
        }
    }
    (RgbdFrame { color, depth }, masks)
}

/// A camera at `eye` looking at `at` (optical frame: z forward, image y down).
pub fn look_at(eye: Vector3<f64>, at: Vector3<f64>) -> Isometry3<f64> {
    Isometry3::face_towards(&Point3::from(eye), &Point3::from(at), &-Vector3::z())
}

/// A 5 cm red cube standing on the table at the origin.
pub fn small_cube() -> Object {
    Object {
        shape: Shape::Cuboid {
            half: Vector3::repeat(0.025),
        },
        pose: Isometry3::translation(0.0, 0.0, 0.025),
        color: [200, 30, 30],
    }
}

/// A cup-sized blue cylinder (radius 4 cm, 10 cm tall) standing on the table at the origin.
pub fn cup() -> Object {
    Object {
        shape: Shape::Cylinder {
            radius: 0.04,
            half_height: 0.05,
        },
        pose: Isometry3::translation(0.0, 0.0, 0.05),
        color: [30, 30, 200],
    }
}

/// A table with the red cube at the origin (turned 0.3 rad), a blue can beside it and a flat
/// green box: the target first, then two distractors.
pub fn three_object_table() -> TableScene {
    let turned = |o: Object, x: f64, y: f64, yaw: f64| Object {
        pose: Isometry3::from_parts(
            nalgebra::Translation3::new(x, y, o.pose.translation.z),
            nalgebra::UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        ),
        ..o
    };
    let can = Object {
        shape: Shape::Cylinder {
            radius: 0.035,
            half_height: 0.05,
        },
        ..cup()
    };
    let flat = Object {
        shape: Shape::Cuboid {
            half: Vector3::new(0.06, 0.03, 0.01),
        },
        pose: Isometry3::translation(0.0, 0.0, 0.01),
        color: [40, 170, 50],
    };
    TableScene {
        table_color: [150, 140, 120],
        objects: vec![
            turned(small_cube(), 0.0, 0.0, 0.3),
            turned(can, 0.11, 0.05, 0.0),
            turned(flat, -0.1, 0.08, -0.4),
        ],
    }
}
