//! The teacher records a demonstration in the demo format through the simulated camera, with
//! ground truth beside it, and the demonstration does the task.

use osil_shared::camera::CameraIntrinsics;
use osil_shared::demo::read_trajectory;
use osil_shared::demo::HandEyeFile;
use osil_shared::frame::RgbdFrame;
use osil_sim::camera::{robot_base, wrist_camera};
use osil_sim::teacher::{demonstrate, FRAME_RATE_HZ};
use osil_sim::Task;

fn out(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("osil-teacher-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn a_recorded_button_press_is_a_readable_demo_with_its_ground_truth() {
    let dir = out("press");
    let (truth, verdict) =
        demonstrate(Task::PressButton, &Task::PressButton.scene(), &dir, 3).unwrap();
    assert!(verdict.success, "{}", verdict.detail);
    let trajectory = read_trajectory(&dir.join("trajectory.csv")).unwrap();
    let n = trajectory.samples.len() as u64;
    assert!(n > 60, "only {n} frames");
    assert!(!trajectory.truncated_tail);
    for (i, s) in trajectory.samples.iter().enumerate() {
        assert_eq!(s.index, i as u64);
        assert!(
            (s.t_s - (i + 1) as f64 / FRAME_RATE_HZ).abs() < 1e-9,
            "frame {i} at {}",
            s.t_s
        );
    }
    // Every row's frame exists; the camera and hand-eye files read back.
    let camera = CameraIntrinsics::load(&dir.join("camera.json")).unwrap();
    for i in [0, n / 2, n - 1] {
        let frame = RgbdFrame::load(&dir.join("frames").join(i.to_string())).unwrap();
        assert_eq!(frame.dimensions(), (camera.width, camera.height));
    }
    let hand_eye = HandEyeFile::load(&dir.join("hand_eye.json")).unwrap();
    assert!(
        (hand_eye.to_homogeneous() - wrist_camera().to_homogeneous())
            .abs()
            .max()
            < 1e-12
    );
    // One subtask: alignment, then the press; keyframes late in the alignment, target in view.
    assert_eq!(truth.subtasks.len(), 1);
    let s = &truth.subtasks[0];
    assert_eq!((s.start_frame, s.end_frame), (0, n - 1));
    assert!(s.execute_frame > 10 && s.execute_frame < n - 10, "{s:?}");
    assert!(!s.keyframe_candidates.is_empty(), "no keyframe candidates");
    assert!(s
        .keyframe_candidates
        .iter()
        .all(|&k| k < s.execute_frame && k + 31 >= s.execute_frame));
    // At the start of the execution the TCP is over the button (world → base frame), as near
    // its centre as a person hovers (the button's top is 8 cm across).
    let world_pose = robot_base() * trajectory.samples[s.execute_frame as usize].pose;
    let button = Task::PressButton.scene().bodies[0].pose.translation.vector;
    let off = (world_pose.translation.vector.xy() - button.xy()).norm();
    assert!(
        off < 0.04,
        "the hover is {:.1} mm off the button's centre",
        off * 1e3
    );
    assert!(world_pose.translation.z > 0.1);
    let ground_truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("ground_truth.json")).unwrap())
            .unwrap();
    assert_eq!(ground_truth["task"], "press_button");
    assert_eq!(ground_truth["subtasks"][0]["target"], "button");
}

#[test]
fn an_existing_recording_is_never_overwritten() {
    let dir = out("twice");
    demonstrate(Task::PressButton, &Task::PressButton.scene(), &dir, 1).unwrap();
    let before = std::fs::read_to_string(dir.join("trajectory.csv")).unwrap();
    let e = demonstrate(Task::PressButton, &Task::PressButton.scene(), &dir, 2).unwrap_err();
    assert!(e.to_string().contains("trajectory.csv"), "{e}");
    assert_eq!(
        std::fs::read_to_string(dir.join("trajectory.csv")).unwrap(),
        before
    );
}
