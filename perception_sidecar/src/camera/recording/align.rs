//! Depth aligned to colour: each depth pixel's footprint projected into the colour camera
//! through the recording's own intrinsics and extrinsic, the nearest surface kept, in the
//! colour camera's z (librealsense's `rs2::align` keeps the depth camera's z instead, millimetres
//! off under a tilted extrinsic). Lens distortion is not modelled: D400 depth has none and its
//! colour stream's is close to zero.

use image::{ImageBuffer, Luma};
use nalgebra::{Isometry3, Point3};
use osil_shared::camera::CameraIntrinsics;
use osil_shared::frame::DepthImage;

/// The depth image re-projected into the colour camera: each depth pixel's footprint
/// (its corners at ±½ pixel, bounded) covers the colour pixels whose centres it lands on; the nearest
/// reading wins, and colour pixels no depth pixel reaches (behind a nearer edge) read nothing.
/// `depth` is `depth_camera`'s size.
pub fn align_to_colour(
    depth: &DepthImage,
    depth_camera: &CameraIntrinsics,
    camera: &CameraIntrinsics,
    depth_to_colour: &Isometry3<f64>,
) -> DepthImage {
    let mut out: DepthImage = ImageBuffer::from_pixel(camera.width, camera.height, Luma([0u16]));
    for (u, v, px) in depth.enumerate_pixels() {
        let raw = px[0];
        if raw == 0 {
            continue;
        }
        let z = f64::from(raw) * depth_camera.depth_scale;
        let corner = |du: f64, dv: f64| -> Option<(f64, f64, f64)> {
            let p = depth_camera.back_project(f64::from(u) + du, f64::from(v) + dv, z);
            let q: Point3<f64> = depth_to_colour * p;
            camera.project(&q).map(|(x, y)| (x, y, q.z))
        };
        let corners =
            [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)].map(|(du, dv)| corner(du, dv));
        let Some(corners) = corners.into_iter().collect::<Option<Vec<_>>>() else {
            continue;
        };
        let z_mean = corners.iter().map(|c| c.2).sum::<f64>() / 4.0;
        let reading = (z_mean / camera.depth_scale).round().clamp(1.0, 65535.0) as u16;
        // The colour pixels whose centres (at integer coordinates) the footprint's bounds
        // cover: its four corners', so that a footprint turned by the extrinsic leaves no
        // gap to its neighbours.
        let bounds = |pick: fn(&(f64, f64, f64)) -> f64| {
            let values = corners.iter().map(pick);
            let lo = values.clone().fold(f64::INFINITY, f64::min);
            (lo, values.fold(f64::NEG_INFINITY, f64::max))
        };
        let ((xa, xb), (ya, yb)) = (bounds(|c| c.0), bounds(|c| c.1));
        let (x0, x1) = (xa.ceil().max(0.0), xb.ceil());
        let (y0, y1) = (ya.ceil().max(0.0), yb.ceil());
        let mut y = y0;
        while y < y1 && y < f64::from(camera.height) {
            let mut x = x0;
            while x < x1 && x < f64::from(camera.width) {
                let px = out.get_pixel_mut(x as u32, y as u32);
                if px[0] == 0 || reading < px[0] {
                    px[0] = reading;
                }
                x += 1.0;
            }
            y += 1.0;
        }
    }
    out
}
