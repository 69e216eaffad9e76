//! The small JSON files of a demo directory (DESIGN.md "Data on disk"): `hand_eye.json` (the
//! camera pose in the end-effector frame) and `meta.json` (where the recording came from).

use std::path::Path;

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use crate::file_error::FileError;
use crate::se3::{isometry_from_rows, isometry_to_rows};

/// Schema version of the demo directory's JSON files.
pub const DEMO_VERSION: u32 = 1;

/// `hand_eye.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandEyeFile {
    /// Must be [`DEMO_VERSION`].
    pub version: u32,
    /// `T_ee_cam`, row-major.
    #[serde(rename = "T_ee_cam")]
    pub t_ee_cam: [[f64; 4]; 4],
}

impl HandEyeFile {
    /// The file for a calibration.
    pub fn new(t_ee_cam: &Isometry3<f64>) -> Self {
        Self {
            version: DEMO_VERSION,
            t_ee_cam: isometry_to_rows(t_ee_cam),
        }
    }

    /// Reads `T_ee_cam` from `path` — this format, a bare row-major 4×4 matrix as other
    /// calibration tools write it, or (`.yaml`, `.yml`) a ROS tool's calibration
    /// ([`super::ros_hand_eye`]) — rejecting other versions and non-rigid matrices.
    pub fn load(path: &Path) -> Result<Isometry3<f64>, FileError> {
        let text = crate::bounded::read_text(path, crate::bounded::MAX_SMALL_FILE_BYTES)
            .map_err(|e| FileError::new(path, e))?;
        if super::ros_hand_eye::is_yaml(path) {
            return super::ros_hand_eye::parse(&text).map_err(|e| FileError::new(path, e));
        }
        if let Ok(rows) = serde_json::from_str::<[[f64; 4]; 4]>(&text) {
            return isometry_from_rows(&rows)
                .map_err(|e| FileError::new(path, format!("the 4×4 T_ee_cam: {e}")));
        }
        let file: HandEyeFile = serde_json::from_str(&text).map_err(|e| FileError::new(path, e))?;
        if file.version != DEMO_VERSION {
            return Err(FileError::new(
                path,
                format!(
                    "unknown version {}; this build reads {DEMO_VERSION}",
                    file.version
                ),
            ));
        }
        isometry_from_rows(&file.t_ee_cam)
            .map_err(|e| FileError::new(path, format!("T_ee_cam: {e}")))
    }
}

/// `meta.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DemoMeta {
    /// Must be [`DEMO_VERSION`].
    pub version: u32,
    /// The robot ("franka-panda", "sim").
    pub robot: String,
    /// The camera (model and serial, or "sim-d435").
    pub camera: String,
    /// Frames per second recorded.
    pub frame_rate_hz: f64,
    /// The software that wrote it (name and version).
    pub software: String,
    /// What was recorded (a task name, a description).
    pub source: String,
}

impl DemoMeta {
    /// Reads `meta.json`, rejecting other versions.
    pub fn load(path: &Path) -> Result<Self, FileError> {
        let text = crate::bounded::read_text(path, crate::bounded::MAX_SMALL_FILE_BYTES)
            .map_err(|e| FileError::new(path, e))?;
        // The version first: a newer file may not parse as this build's schema.
        let version = serde_json::from_str::<serde_json::Value>(&text)
            .map_err(|e| FileError::new(path, e))?
            .get("version")
            .and_then(serde_json::Value::as_u64);
        if version != Some(u64::from(DEMO_VERSION)) {
            return Err(FileError::new(
                path,
                format!(
                    "unknown version {}; this build reads {DEMO_VERSION}",
                    version.map_or("(none)".into(), |v| v.to_string())
                ),
            ));
        }
        serde_json::from_str(&text).map_err(|e| FileError::new(path, e))
    }
}

/// Writes `value` as pretty JSON to `path`.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), FileError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| FileError::new(path, e))?;
    std::fs::write(path, text).map_err(|e| FileError::new(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn hand_eye_round_trips_and_bad_files_are_named() {
        let dir = std::env::temp_dir().join(format!("osil-handeye-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("hand_eye.json");
        let pose = Isometry3::new(Vector3::new(0.05, 0.0, -0.09), Vector3::new(0.0, -0.2, 0.0));
        write_json(&path, &HandEyeFile::new(&pose)).unwrap();
        let back = HandEyeFile::load(&path).unwrap();
        assert!((back.to_homogeneous() - pose.to_homogeneous()).abs().max() < 1e-12);
        std::fs::write(
            &path,
            r#"{"version": 2, "T_ee_cam": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}"#,
        )
        .unwrap();
        let e = HandEyeFile::load(&path).unwrap_err().to_string();
        assert!(
            e.contains("hand_eye.json") && e.contains("version 2"),
            "{e}"
        );
        std::fs::write(
            &path,
            r#"{"version": 1, "T_ee_cam": [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}"#,
        )
        .unwrap();
        let e = HandEyeFile::load(&path).unwrap_err().to_string();
        assert!(e.contains("T_ee_cam"), "{e}");
        // A bare 4×4 from another tool: read, and checked the same way.
        let rows = crate::se3::isometry_to_rows(&pose);
        std::fs::write(&path, serde_json::to_string(&rows).unwrap()).unwrap();
        let bare = HandEyeFile::load(&path).unwrap();
        assert!((bare.to_homogeneous() - pose.to_homogeneous()).abs().max() < 1e-12);
        std::fs::write(&path, "[[1,0,0,0],[0,1,0.5,0],[0,0,1,0],[0,0,0,1]]").unwrap();
        let e = HandEyeFile::load(&path).unwrap_err().to_string();
        assert!(
            e.contains("hand_eye.json") && e.contains("4×4 T_ee_cam"),
            "{e}"
        );
    }
}
