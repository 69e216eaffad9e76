//! `perception_sidecar calibrate` against `rt_controller serve` (mock arm, virtual clock) with
//! the simulated camera mounted at a truth 11 mm / 3° from the nominal mount: the result lands
//! near the truth and is written as easy_handeye saves one; a motion set that cannot
//! determine the transform is refused naming what to change, and nothing is written.

use std::path::Path;

use nalgebra::{Translation3, UnitQuaternion, Vector3};
use osil_shared::demo::{write_json, HandEyeFile};
use osil_sim::camera::wrist_camera;
use osil_tests::cli::{scratch, serial, sidecar, text};
use osil_tests::controller::{set, start_controller};

fn calibrate(config: &Path, truth: &Path, out: &Path, extra: &[&str]) -> (i32, String) {
    let mut args = vec![
        "calibrate",
        "--config",
        config.to_str().unwrap(),
        "--camera",
        "sim",
        "--task",
        "stack_blocks",
        "--start-at",
        "red_block",
        "--sim-hand-eye",
        truth.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let run = sidecar(&args);
    (run.status.code().unwrap_or(-1), text(&run))
}

#[test]
fn calibration_finds_a_camera_mounted_off_the_nominal_and_refuses_a_poor_motion_set() {
    let _one = serial();
    let dir = scratch("calibrate", "truth");
    std::fs::create_dir_all(&dir).unwrap();
    let truth = wrist_camera()
        * Translation3::new(0.010, -0.004, 0.003)
        * UnitQuaternion::from_scaled_axis(
            Vector3::new(1.0, 1.0, 0.0).normalize() * 3f64.to_radians(),
        );
    let truth_file = dir.join("truth.json");
    write_json(&truth_file, &HandEyeFile::new(&truth)).unwrap();
    let controller = start_controller(|t| set(t, &["arm", "sim"], "pacing", "virtual".into()));

    // Written as easy_handeye saves a calibration, for ROS tools (a `.json` name gets the
    // hand_eye.json format).
    let out = dir.join("hand_eye.yaml");
    let (code, said) = calibrate(&controller.config, &truth_file, &out, &[]);
    assert_eq!(code, 0, "{said}\n{}", controller.log_text());
    assert!(
        said.contains("conditioning") && said.contains("residual"),
        "{said}"
    );
    let yaml = std::fs::read_to_string(&out).unwrap();
    assert!(
        yaml.contains("robot_effector_frame: panda_hand_tcp")
            && yaml.contains("tracking_base_frame: camera_color_optical_frame"),
        "{yaml}"
    );
    let found = HandEyeFile::load(&out).unwrap();
    let off = found.inverse() * truth;
    let (mm, deg) = (
        off.translation.vector.norm() * 1e3,
        off.rotation.angle().to_degrees(),
    );
    // The nominal is 11.2 mm / 3.0° from the truth.
    assert!(
        mm < 1.0 && deg < 0.2,
        "{mm:.2} mm / {deg:.3}° from the truth\n{said}"
    );

    // Turns of 1°: no axis turned about enough; nothing is written.
    let poor = dir.join("poor.json");
    let (code, said) = calibrate(
        &controller.config,
        &truth_file,
        &poor,
        &["--rotation-deg", "1"],
    );
    assert_eq!(code, 2, "{said}");
    assert!(
        said.contains("turn about another axis") || said.contains("at least 5°"),
        "{said}"
    );
    assert!(!poor.exists());
}
