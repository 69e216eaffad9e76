//! The pinhole camera model of `camera.json` and back-projection in the OpenCV optical
//! frame (x right, y down, z forward); pixel (u, v) has its centre at integer coordinates.

use std::path::Path;

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::field::FieldError;
use crate::file_error::FileError;

/// The longest image side `camera.json` may give (pixels).
pub const MAX_IMAGE_SIDE: u32 = 8192;

/// Intrinsics of an RGB-D camera whose depth is aligned to colour (`camera.json`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraIntrinsics {
    /// Image width (pixels).
    pub width: u32,
    /// Image height (pixels).
    pub height: u32,
    /// Focal length along x (pixels).
    pub fx: f64,
    /// Focal length along y (pixels).
    pub fy: f64,
    /// Principal point x (pixels).
    pub cx: f64,
    /// Principal point y (pixels).
    pub cy: f64,
    /// Metres per depth unit (RealSense default 0.001).
    pub depth_scale: f64,
}

impl CameraIntrinsics {
    /// Typical intrinsics of a RealSense D435's colour stream at 640×480, with depth aligned
    /// to it in 1 mm units (the simulated camera's and the tests' default).
    pub fn d435_640x480() -> Self {
        Self {
            width: 640,
            height: 480,
            fx: 615.0,
            fy: 615.0,
            cx: 319.5,
            cy: 239.5,
            depth_scale: 0.001,
        }
    }

    /// Reads and checks `camera.json`.
    pub fn load(path: &Path) -> Result<Self, FileError> {
        let err = |problem: String| FileError::new(path, problem);
        let text = crate::bounded::read_text(path, crate::bounded::MAX_SMALL_FILE_BYTES)
            .map_err(|e| err(format!("cannot read: {e}")))?;
        let camera: Self = serde_json::from_str(&text).map_err(|e| err(e.to_string()))?;
        camera
            .check()
            .map_err(|e| err(format!("field `{}`: {}", e.field, e.problem)))?;
        Ok(camera)
    }

    /// Checks every value is one a real camera can have (an image up to
    /// [`MAX_IMAGE_SIDE`] pixels a side, a field of view between about 0.6° and 170°, the
    /// principal point inside the image, a depth unit between a micrometre and a metre);
    /// returns the first bad field and why. Values outside these ranges are typos or
    /// corruption, and registration on them gives nonsense or fails.
    pub fn check(&self) -> Result<(), FieldError> {
        for (name, side) in [("width", self.width), ("height", self.height)] {
            if !(1..=MAX_IMAGE_SIDE).contains(&side) {
                return Err(FieldError::new(
                    name,
                    format!("must be 1–{MAX_IMAGE_SIDE} pixels, got {side}"),
                ));
            }
        }
        for (name, f, side) in [("fx", self.fx, self.width), ("fy", self.fy, self.height)] {
            let (lo, hi) = (f64::from(side) / 20.0, f64::from(side) * 100.0);
            if !(f.is_finite() && (lo..=hi).contains(&f)) {
                return Err(FieldError::new(
                    name,
                    format!("must be between {lo} and {hi} pixels for a {side}-pixel side (a field of view of 0.6°–170°), got {f}"),
                ));
            }
        }
        for (name, c, side) in [("cx", self.cx, self.width), ("cy", self.cy, self.height)] {
            if !(c.is_finite() && (0.0..=f64::from(side)).contains(&c)) {
                return Err(FieldError::new(
                    name,
                    format!("must lie inside the image (0–{side} pixels), got {c}"),
                ));
            }
        }
        let scale = self.depth_scale;
        if !(scale.is_finite() && (1e-6..=1.0).contains(&scale)) {
            return Err(FieldError::new(
                "depth_scale",
                format!("must be 1e-6–1 metres per depth unit, got {scale}"),
            ));
        }
        Ok(())
    }

    /// The 3-D point (camera frame, metres) seen at pixel (u, v) at depth `z` metres.
    pub fn back_project(&self, u: f64, v: f64, z: f64) -> Point3<f64> {
        Point3::new((u - self.cx) * z / self.fx, (v - self.cy) * z / self.fy, z)
    }

    /// The pixel a camera-frame point projects to, if it lies in front of the camera.
    pub fn project(&self, p: &Point3<f64>) -> Option<(f64, f64)> {
        (p.z > 0.0).then(|| (self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn back_projection_inverts_projection() {
        let c = CameraIntrinsics::d435_640x480();
        let p = c.back_project(100.0, 400.0, 0.42);
        let (u, v) = c.project(&p).unwrap();
        assert!((u - 100.0).abs() < 1e-9 && (v - 400.0).abs() < 1e-9);
        // Principal point looks straight ahead; x right, y down.
        assert_eq!(
            c.back_project(319.5, 239.5, 1.0),
            Point3::new(0.0, 0.0, 1.0)
        );
        assert!(
            c.back_project(400.0, 300.0, 1.0).x > 0.0 && c.back_project(400.0, 300.0, 1.0).y > 0.0
        );
        assert!(c.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn a_bad_camera_json_names_file_and_field() {
        let dir = std::env::temp_dir().join(format!("osil-cam-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("camera.json");
        std::fs::write(&path, r#"{"width":640,"height":480,"fx":-1,"fy":615,"cx":319.5,"cy":239.5,"depth_scale":0.001}"#).unwrap();
        let e = CameraIntrinsics::load(&path).unwrap_err().to_string();
        assert!(e.contains("camera.json") && e.contains("`fx`"), "{e}");
        std::fs::write(&path, r#"{"width":640,"height":480}"#).unwrap();
        let e = CameraIntrinsics::load(&path).unwrap_err().to_string();
        assert!(e.contains("missing field `fx`"), "{e}");
    }

    #[test]
    fn intrinsics_no_camera_has_are_refused_by_field() {
        type Spoil = fn(&mut CameraIntrinsics);
        let bad: [(&str, Spoil); 7] = [
            ("fx", |c| c.fx = 1e-300),
            ("fx", |c| c.fx = 1e300),
            ("fy", |c| c.fy = f64::NAN),
            ("cx", |c| c.cx = -1e308),
            ("cx", |c| c.cx = 1e9),
            ("width", |c| c.width = 1 << 20),
            ("depth_scale", |c| c.depth_scale = 1e-300),
        ];
        for (field, spoil) in bad {
            let mut c = CameraIntrinsics::d435_640x480();
            spoil(&mut c);
            assert_eq!(c.check().unwrap_err().field, field, "{c:?}");
        }
        assert!(CameraIntrinsics::d435_640x480().check().is_ok());
    }
}
