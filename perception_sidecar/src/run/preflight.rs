//! What a run on a real arm checks before anything moves: the controller serves the link
//! (not recording, not faulted), the live camera is the one the plan was made with (its size
//! and intrinsics), and the hand-eye calibration is the one the demonstration was recorded
//! with. Each refusal names the file and the field.

use std::path::{Path, PathBuf};

use nalgebra::Isometry3;
use osil_shared::camera::CameraIntrinsics;
use osil_shared::ipc::{ControllerMode, RobotState};

use crate::plan_dir::{LoadedPlan, HAND_EYE};

/// How far the live camera's focal lengths may differ from the plan's (a fraction): another
/// unit of the same model differs by about 1–2 %, the same unit not at all.
pub const FOCAL_TOLERANCE: f64 = 0.01;
/// How far its principal point may differ (a fraction of the image width).
pub const PRINCIPAL_TOLERANCE: f64 = 0.01;
/// How far the run's hand-eye calibration may put the camera from the plan's (m): a
/// recalibration of the same mount agrees to about a millimetre, a remount does not.
pub const HAND_EYE_TOLERANCE_M: f64 = 0.005;
/// … and turned (degrees).
pub const HAND_EYE_TOLERANCE_DEG: f64 = 1.0;

/// Why a run does not start.
#[derive(Debug, thiserror::Error)]
pub enum PreflightError {
    /// The live camera is not the plan's.
    #[error("{file}: {field} is {planned} but the live camera ({camera}) has {live}: the plan was made with another camera or resolution; record and plan the demonstration with this camera")]
    CameraMismatch {
        /// The plan's `camera.json`.
        file: PathBuf,
        /// The field that differs.
        field: &'static str,
        /// The plan's value.
        planned: String,
        /// The live camera's.
        live: String,
        /// The live camera, as it describes itself.
        camera: String,
    },
    /// The run's hand-eye calibration is not the demonstration's.
    #[error("{hand_eye}: T_ee_cam puts the camera {mm:.1} mm and {deg:.2}° from where the plan's {plan_file} has it (at most {HAND_EYE_TOLERANCE_M} m / {HAND_EYE_TOLERANCE_DEG}°): the plan was recorded with the camera mounted otherwise; record and plan again with this mount, or run with the calibration the demonstration was recorded with")]
    HandEyeMismatch {
        /// The run's hand-eye file.
        hand_eye: PathBuf,
        /// The plan's `hand_eye.json`.
        plan_file: PathBuf,
        /// Translation between them (mm).
        mm: f64,
        /// Rotation between them (degrees).
        deg: f64,
    },
    /// The controller is not serving the link.
    #[error("{config}: the controller of this config is in {mode} mode, not serving commands: stop it and start `rt_controller --config {config} serve`")]
    NotServing {
        /// The controller's config.
        config: PathBuf,
        /// The mode it reports.
        mode: &'static str,
    },
}

/// The live camera `live` (described as `camera`) against the plan's `camera.json`.
pub fn check_camera(
    plan: &LoadedPlan,
    live: &CameraIntrinsics,
    camera: &str,
) -> Result<(), PreflightError> {
    let planned = &plan.camera;
    let mismatch = |field: &'static str, planned: String, live: String| {
        Err(PreflightError::CameraMismatch {
            file: plan.dir.join("camera.json"),
            field,
            planned,
            live,
            camera: camera.to_string(),
        })
    };
    if (planned.width, planned.height) != (live.width, live.height) {
        return mismatch(
            "width × height",
            format!("{}×{}", planned.width, planned.height),
            format!("{}×{}", live.width, live.height),
        );
    }
    let focal = [("fx", planned.fx, live.fx), ("fy", planned.fy, live.fy)];
    for (field, a, b) in focal {
        if !within(a, b, FOCAL_TOLERANCE * a.abs()) {
            return mismatch(field, format!("{a:.2} px"), format!("{b:.2} px"));
        }
    }
    let principal = [("cx", planned.cx, live.cx), ("cy", planned.cy, live.cy)];
    for (field, a, b) in principal {
        if !within(a, b, PRINCIPAL_TOLERANCE * f64::from(planned.width)) {
            return mismatch(field, format!("{a:.2} px"), format!("{b:.2} px"));
        }
    }
    Ok(())
}

/// Whether `a` and `b` differ by at most `tolerance` (never for a NaN).
fn within(a: f64, b: f64, tolerance: f64) -> bool {
    (a - b).abs() <= tolerance
}

/// The run's calibration `t_ee_cam` (from the file `hand_eye`) against the plan's
/// `hand_eye.json`; a plan made before plans kept it is not checked (`Ok(false)`).
pub fn check_hand_eye(
    plan: &LoadedPlan,
    t_ee_cam: &Isometry3<f64>,
    hand_eye: &Path,
) -> Result<bool, PreflightError> {
    let Some(planned) = &plan.hand_eye else {
        return Ok(false);
    };
    let between = planned.inverse() * t_ee_cam;
    let (m, deg) = (
        between.translation.vector.norm(),
        between.rotation.angle().to_degrees(),
    );
    if m > HAND_EYE_TOLERANCE_M || deg > HAND_EYE_TOLERANCE_DEG {
        return Err(PreflightError::HandEyeMismatch {
            hand_eye: hand_eye.to_path_buf(),
            plan_file: plan.dir.join(HAND_EYE),
            mm: m * 1e3,
            deg,
        });
    }
    Ok(true)
}

/// The controller of `config`, whose newest state is `state`, serves commands (a controller
/// in record mode publishes states but takes none).
pub fn check_serving(state: &RobotState, config: &Path) -> Result<(), PreflightError> {
    if state.mode == ControllerMode::Guided.code() {
        return Err(PreflightError::NotServing {
            config: config.to_path_buf(),
            mode: ControllerMode::Guided.name(),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    fn plan(hand_eye: Option<Isometry3<f64>>) -> LoadedPlan {
        LoadedPlan {
            plan: osil_shared::plan::Plan {
                version: osil_shared::plan::PLAN_VERSION,
                task: "press_button".into(),
                demo: "demo".into(),
                planner: "offline".into(),
                subtasks: Vec::new(),
            },
            camera: CameraIntrinsics::d435_640x480(),
            hand_eye,
            keyframes: Vec::new(),
            dir: PathBuf::from("PLAN"),
        }
    }

    #[test]
    fn another_camera_is_named_by_its_field_and_the_same_one_passes() {
        let plan = plan(None);
        let same = CameraIntrinsics::d435_640x480();
        assert!(check_camera(&plan, &same, "d435").is_ok());
        let mut close = same;
        close.fx *= 1.005;
        close.cx += 3.0;
        assert!(
            check_camera(&plan, &close, "d435").is_ok(),
            "within tolerance"
        );
        for (edit, field) in [
            (
                &(|c: &mut CameraIntrinsics| c.width = 1280) as &dyn Fn(&mut CameraIntrinsics),
                "width × height",
            ),
            (&|c: &mut CameraIntrinsics| c.fy *= 1.05, "fy"),
            (&|c: &mut CameraIntrinsics| c.cy = f64::NAN, "cy"),
        ] {
            let mut live = same;
            edit(&mut live);
            let e = check_camera(&plan, &live, "d435").unwrap_err().to_string();
            assert!(e.contains("PLAN/camera.json") && e.contains(field), "{e}");
        }
    }

    #[test]
    fn a_remounted_camera_is_refused_and_a_recalibration_passes() {
        let mount = Isometry3::from_parts(
            Translation3::new(0.06, 0.0, -0.09),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -0.28),
        );
        let plan = plan(Some(mount));
        let recalibrated = mount * Translation3::new(0.001, 0.0, 0.0);
        assert!(check_hand_eye(&plan, &recalibrated, Path::new("he.json")).unwrap());
        let turned = mount * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 2f64.to_radians());
        let e = check_hand_eye(&plan, &turned, Path::new("he.json"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("he.json") && e.contains("PLAN/hand_eye.json") && e.contains("2.00°"),
            "{e}"
        );
        let old = self::plan(None);
        assert!(
            !check_hand_eye(&old, &turned, Path::new("he.json")).unwrap(),
            "not checked"
        );
    }
}
