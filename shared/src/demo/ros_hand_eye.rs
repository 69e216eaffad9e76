//! Hand-eye calibrations made by ROS tools, read as `T_ee_cam`:
//!
//! - easy_handeye (ROS 1): `parameters: {eye_on_hand, robot_effector_frame,
//!   tracking_base_frame, …}` and `transformation: {x, y, z, qx, qy, qz, qw}`, the pose of the
//!   tracking base frame (the camera) in the effector frame;
//! - easy_handeye2 (ROS 2): `parameters: {calibration_type: eye_in_hand, …}` and
//!   `transform: {translation: {x, y, z}, rotation: {x, y, z, w}}`;
//! - a `geometry_msgs/TransformStamped` as ROS 2 prints it (`header.frame_id`,
//!   `child_frame_id`, `transform`), as MoveIt's calibration publishes its result.
//!
//! The frames are checked, not assumed: the camera frame must be an optical frame (x right,
//! y down, z along the view, as `T_ee_cam` is); the effector frame is the Franka's `EE` frame
//! (`*_hand_tcp`, `*_EE`) as is, or the hand or flange frame (`*_hand`, `*_link8`), brought to
//! `EE` through the Franka Hand's default `F_T_EE` (−45° about z, 0.1034 m along it). Any
//! other frame, an eye-on-base calibration or a quaternion that is not a unit one is refused,
//! naming the field.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde_norway::Value;

/// The Franka Hand's flange → `EE` transform (libfranka's default `F_T_EE`): the hand frame
/// is the flange turned −45° about z, the TCP 0.1034 m along its z.
pub fn franka_flange_to_ee() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -std::f64::consts::FRAC_PI_4),
    ) * hand_to_ee()
}

/// The Franka Hand's hand frame → `EE` (the TCP 0.1034 m along z).
fn hand_to_ee() -> Isometry3<f64> {
    Isometry3::translation(0.0, 0.0, 0.1034)
}

/// `t_effector_cam` as easy_handeye saves an eye-on-hand calibration (its `yaml.dump`: keys
/// sorted, block style), the effector and camera frames named: how a calibration made here
/// is handed to ROS tools, and read back by [`parse`].
pub fn easy_handeye_yaml(t_effector_cam: &Isometry3<f64>, effector: &str, camera: &str) -> String {
    let (q, v) = (
        t_effector_cam.rotation.coords,
        t_effector_cam.translation.vector,
    );
    format!(
        "parameters:\n  eye_on_hand: true\n  move_group: panda_arm\n  move_group_namespace: /\n  namespace: /easy_handeye_eye_on_hand/\n  robot_base_frame: panda_link0\n  robot_effector_frame: {effector}\n  tracking_base_frame: {camera}\n  tracking_marker_frame: aruco_marker_frame\ntransformation:\n  qw: {}\n  qx: {}\n  qy: {}\n  qz: {}\n  x: {}\n  y: {}\n  z: {}\n",
        q.w, q.x, q.y, q.z, v.x, v.y, v.z
    )
}

/// Whether `path` names a YAML file (`.yaml`, `.yml`): a ROS tool's calibration.
pub fn is_yaml(path: &std::path::Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("yaml") || e.eq_ignore_ascii_case("yml"))
}

/// How far a quaternion's norm may be from 1 (printed YAML keeps ~6 digits).
const UNIT_TOLERANCE: f64 = 1e-3;

/// `T_ee_cam` from a ROS tool's calibration `text`, or what is wrong with it (naming the
/// field).
pub fn parse(text: &str) -> Result<Isometry3<f64>, String> {
    let root: Value = serde_norway::from_str(text).map_err(|e| format!("not YAML: {e}"))?;
    let (effector, camera, t_effector_cam) = if let Some(t) = root.get("transformation") {
        check_eye_on_hand(&root)?;
        (
            text_at(&root, "parameters.robot_effector_frame")
                .or_else(|_| text_at(&root, "robot_effector_frame"))?,
            text_at(&root, "parameters.tracking_base_frame")
                .or_else(|_| text_at(&root, "tracking_base_frame"))?,
            pose(
                t,
                "transformation",
                ["x", "y", "z"],
                ["qx", "qy", "qz", "qw"],
            )?,
        )
    } else if let Some(t) = root.get("transform") {
        let (effector, camera) = if root.get("parameters").is_some() {
            check_eye_on_hand(&root)?;
            (
                text_at(&root, "parameters.robot_effector_frame")?,
                text_at(&root, "parameters.tracking_base_frame")?,
            )
        } else {
            (
                text_at(&root, "header.frame_id")?,
                text_at(&root, "child_frame_id")?,
            )
        };
        let translation = t
            .get("translation")
            .ok_or("transform.translation is missing")?;
        let rotation = t.get("rotation").ok_or("transform.rotation is missing")?;
        let xyz = vector(translation, "transform.translation", ["x", "y", "z"])?;
        let q = quaternion(rotation, "transform.rotation", ["x", "y", "z", "w"])?;
        (effector, camera, Isometry3::from_parts(xyz.into(), q))
    } else {
        return Err(
            "neither `transformation` (easy_handeye) nor `transform` (easy_handeye2, TransformStamped) is there"
                .into(),
        );
    };
    if !camera.ends_with("optical_frame") {
        return Err(format!(
            "the camera frame is `{camera}`, not an optical frame (x right, y down, z along the view): calibrate to the camera's colour optical frame (e.g. camera_color_optical_frame)"
        ));
    }
    Ok(effector_to_ee(&effector)?.inverse() * t_effector_cam)
}

/// The transform from the effector frame named `frame` to the Franka's `EE` frame.
fn effector_to_ee(frame: &str) -> Result<Isometry3<f64>, String> {
    if frame == "EE" || frame.ends_with("_hand_tcp") || frame.ends_with("_EE") {
        Ok(Isometry3::identity())
    } else if frame.ends_with("_hand") {
        Ok(hand_to_ee())
    } else if frame.ends_with("_link8") {
        Ok(franka_flange_to_ee())
    } else {
        Err(format!(
            "the effector frame is `{frame}`: this reads calibrations to the Franka's EE (*_hand_tcp), hand (*_hand) or flange (*_link8) frame"
        ))
    }
}

/// Refuses an eye-on-base calibration.
fn check_eye_on_hand(root: &Value) -> Result<(), String> {
    let params = root.get("parameters").unwrap_or(root);
    let on_hand = match (params.get("eye_on_hand"), params.get("calibration_type")) {
        (Some(Value::Bool(b)), _) => *b,
        (_, Some(Value::String(kind))) => kind == "eye_in_hand",
        _ => {
            return Err(
                "parameters.eye_on_hand (or calibration_type) is missing: which kind of calibration this is cannot be told"
                    .into(),
            )
        }
    };
    if on_hand {
        Ok(())
    } else {
        Err("parameters: an eye-on-base calibration; this camera is on the hand".into())
    }
}

/// The string at the dotted `path`.
fn text_at(root: &Value, path: &str) -> Result<String, String> {
    let mut at = root;
    for key in path.split('.') {
        at = at.get(key).ok_or_else(|| format!("{path} is missing"))?;
    }
    at.as_str()
        .map(str::to_owned)
        .ok_or_else(|| format!("{path} is not a string"))
}

/// The number `key` of the mapping `at` (called `what`).
fn number(at: &Value, what: &str, key: &str) -> Result<f64, String> {
    let v = at
        .get(key)
        .ok_or_else(|| format!("{what}.{key} is missing"))?
        .as_f64()
        .ok_or_else(|| format!("{what}.{key} is not a number"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("{what}.{key} is not finite"))
    }
}

/// The vector of the three `keys` of `at`.
fn vector(at: &Value, what: &str, keys: [&str; 3]) -> Result<Vector3<f64>, String> {
    Ok(Vector3::new(
        number(at, what, keys[0])?,
        number(at, what, keys[1])?,
        number(at, what, keys[2])?,
    ))
}

/// The unit quaternion of the four `keys` (x, y, z, w) of `at`.
fn quaternion(at: &Value, what: &str, keys: [&str; 4]) -> Result<UnitQuaternion<f64>, String> {
    let q = Quaternion::new(
        number(at, what, keys[3])?,
        number(at, what, keys[0])?,
        number(at, what, keys[1])?,
        number(at, what, keys[2])?,
    );
    if (q.norm() - 1.0).abs() > UNIT_TOLERANCE {
        return Err(format!(
            "{what}: the quaternion's norm is {:.4}, not 1: not a rotation",
            q.norm()
        ));
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

/// A pose from the translation `xyz` and quaternion `q` keys of one mapping.
fn pose(at: &Value, what: &str, xyz: [&str; 3], q: [&str; 4]) -> Result<Isometry3<f64>, String> {
    Ok(Isometry3::from_parts(
        vector(at, what, xyz)?.into(),
        quaternion(at, what, q)?,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn apart(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
        (a.to_homogeneous() - b.to_homogeneous()).abs().max()
    }

    fn x() -> Isometry3<f64> {
        Isometry3::new(
            Vector3::new(0.06, 0.0, -0.09),
            Vector3::new(0.0, -0.28, 0.0),
        )
    }

    #[test]
    fn an_easy_handeye_file_to_the_tcp_hand_or_flange_reads_as_t_ee_cam() {
        let optical = "camera_color_optical_frame";
        let tcp = parse(&easy_handeye_yaml(&x(), "panda_hand_tcp", optical)).unwrap();
        assert!(apart(&tcp, &x()) < 1e-9);
        // The same camera calibrated to the flange: T_link8_cam = F_T_EE·T_ee_cam.
        let flange = franka_flange_to_ee() * x();
        let read = parse(&easy_handeye_yaml(&flange, "panda_link8", optical)).unwrap();
        assert!(apart(&read, &x()) < 1e-9, "{read}");
        let hand = hand_to_ee() * x();
        let read = parse(&easy_handeye_yaml(&hand, "fr3_hand", optical)).unwrap();
        assert!(apart(&read, &x()) < 1e-9);
    }

    #[test]
    fn easy_handeye2_and_a_transform_stamped_read_too() {
        let (q, v) = (x().rotation.coords, x().translation.vector);
        let body = format!(
            "transform:\n  translation:\n    x: {}\n    y: {}\n    z: {}\n  rotation:\n    x: {}\n    y: {}\n    z: {}\n    w: {}\n",
            v.x, v.y, v.z, q.x, q.y, q.z, q.w
        );
        let two = format!("parameters:\n  name: eih\n  calibration_type: eye_in_hand\n  robot_base_frame: panda_link0\n  robot_effector_frame: panda_hand_tcp\n  tracking_base_frame: camera_color_optical_frame\n  tracking_marker_frame: marker\n{body}");
        assert!(apart(&parse(&two).unwrap(), &x()) < 1e-9);
        let stamped = format!("header:\n  stamp:\n    sec: 0\n    nanosec: 0\n  frame_id: fr3_hand_tcp\nchild_frame_id: d435_color_optical_frame\n{body}");
        assert!(apart(&parse(&stamped).unwrap(), &x()) < 1e-9);
    }

    #[test]
    fn wrong_frames_eye_on_base_and_bad_quaternions_are_refused_by_field() {
        let optical = "camera_color_optical_frame";
        let e = parse(&easy_handeye_yaml(&x(), "panda_hand_tcp", "camera_link")).unwrap_err();
        assert!(e.contains("camera_link") && e.contains("optical"), "{e}");
        let e = parse(&easy_handeye_yaml(&x(), "tool0", optical)).unwrap_err();
        assert!(e.contains("tool0"), "{e}");
        let base = easy_handeye_yaml(&x(), "panda_hand_tcp", optical)
            .replace("eye_on_hand: true", "eye_on_hand: false");
        assert!(parse(&base).unwrap_err().contains("eye-on-base"));
        let text = easy_handeye_yaml(&x(), "panda_hand_tcp", optical);
        let qw = format!("qw: {}", x().rotation.coords.w);
        let scaled = text.replace(&qw, "qw: 2.0");
        let e = parse(&scaled).unwrap_err();
        assert!(
            e.contains("transformation") && e.contains("not a rotation"),
            "{e}"
        );
        let missing = text.replace("  qx:", "  q_x:");
        assert!(parse(&missing).unwrap_err().contains("transformation.qx"));
        assert!(parse("a: [1, 2").unwrap_err().contains("not YAML"));
    }
}
