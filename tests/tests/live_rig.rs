//! The live rig (the one a real arm runs on) against a serving controller on the wall clock:
//! a frame is paired with the arm's pose at its exposure, not with the newest state; frames
//! exposed before the arm came to rest, or older than the correction age limit, are passed
//! over; a camera that stops is a named error; a RealSense recording played as the camera
//! (`run --camera bag`) pairs its frames, exposures and poses as they were recorded. The
//! camera here is mostly a stand-in that stamps its frames a fixed lag before it hands them
//! over, as a real camera's arrive.

use std::path::Path;
use std::time::Duration;

use image::{ImageBuffer, RgbImage};
use nalgebra::{Isometry3, Translation3};
use osil_shared::camera::CameraIntrinsics;
use osil_shared::clock::now_ns;
use osil_shared::frame::RgbdFrame;
use osil_shared::frame_source::{CaptureError, FrameSource, TimedFrame};
use osil_shared::ipc::{Phase, RobotState};
use osil_tests::controller::{connect, measured, start_controller, ControllerProcess};
use osil_tests::recorder::StateRecorder;
use perception_sidecar::camera::recording::{Recording, RecordingSource};
use perception_sidecar::link::SidecarLink;
use perception_sidecar::run::live_rig::LiveRig;
use perception_sidecar::run::rig::{Rig, RigError};

/// A camera whose frames were exposed `lag_ns` before they are taken; it runs dry after
/// `frames` frames.
struct LaggingCamera {
    lag_ns: u64,
    frames: usize,
}

impl FrameSource for LaggingCamera {
    fn describe(&self) -> String {
        "lagging stand-in".into()
    }

    fn intrinsics(&self) -> CameraIntrinsics {
        CameraIntrinsics::d435_640x480()
    }

    fn hand_eye(&self) -> Isometry3<f64> {
        Isometry3::identity()
    }

    fn capture(&mut self, _newest: &RobotState) -> Result<Option<TimedFrame>, CaptureError> {
        if self.frames == 0 {
            return Ok(None);
        }
        self.frames -= 1;
        // A frame period between frames, as a 30 Hz camera delivers them.
        std::thread::sleep(Duration::from_millis(33));
        let frame = RgbdFrame {
            color: RgbImage::new(4, 4),
            depth: ImageBuffer::new(4, 4),
        };
        Ok(Some(TimedFrame {
            frame,
            exposure_ns: now_ns() - self.lag_ns,
            camera_time: None,
        }))
    }
}

fn rig(link: &SidecarLink, lag_ms: u64, frames: usize) -> LiveRig<LaggingCamera> {
    let camera = LaggingCamera {
        lag_ns: lag_ms * 1_000_000,
        frames,
    };
    rig_on(camera, link, lag_ms)
}

/// The live rig on `camera`, once the link's history reaches `lag_ms` (and a little) back.
fn rig_on<C: FrameSource>(camera: C, link: &SidecarLink, lag_ms: u64) -> LiveRig<C> {
    let history = link.history().unwrap();
    // The history must reach back past the camera's lag before the first frame (however
    // slowly a busy machine fills it).
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    while history.at(now_ns() - (lag_ms + 50) * 1_000_000).is_err() {
        assert!(std::time::Instant::now() < deadline, "no robot states kept");
        std::thread::sleep(Duration::from_millis(5));
    }
    let newest = history.newest().unwrap();
    LiveRig::new(camera, history, newest, 500.0)
}

/// The arm moving 25 cm along x (a go-to command), with a recorder running.
fn moving(controller: &ControllerProcess) -> (SidecarLink, StateRecorder) {
    let (mut link, start) = connect(controller);
    let recorder = StateRecorder::start(&controller.instance);
    let goal = measured(&start) * Translation3::new(0.25, 0.0, 0.0);
    let seq = link.goto(0, &goal).unwrap();
    link.await_phase(
        seq,
        &[Phase::Executing, Phase::Done],
        Duration::from_secs(5),
    )
    .unwrap();
    std::thread::sleep(Duration::from_millis(200)); // under way (the move takes about 2 s)
    (link, recorder)
}

/// The measured x of the recorded states around `time_ns`, interpolated.
fn recorded_x_at(states: &[RobotState], time_ns: u64) -> f64 {
    let after = states.partition_point(|s| s.time_ns < time_ns);
    let (a, b) = (&states[after - 1], &states[after]);
    let f = (time_ns - a.time_ns) as f64 / (b.time_ns - a.time_ns).max(1) as f64;
    a.o_t_ee[12] + f * (b.o_t_ee[12] - a.o_t_ee[12])
}

/// `at`, the state a frame was paired with, is the recorded arm at its exposure (within
/// 0.2 mm along the motion's x).
fn assert_paired_at_exposure(states: &[RobotState], at: &RobotState) {
    let truth = recorded_x_at(states, at.time_ns);
    assert!(
        (at.o_t_ee[12] - truth).abs() < 0.2e-3,
        "paired pose {:.2} mm off the recorded pose at its exposure",
        (at.o_t_ee[12] - truth) * 1e3
    );
}

#[test]
fn a_frame_is_paired_with_the_pose_at_its_exposure_not_the_newest_state() {
    let controller = start_controller(|_| {});
    let (mut link, recorder) = moving(&controller);
    let mut rig = rig(&link, 80, 10);
    let (_, at) = rig.capture(&mut link).unwrap();
    let newest = link.latest_state().unwrap();
    std::thread::sleep(Duration::from_millis(50));
    let states = recorder.finish();
    let age_ms = (newest.time_ns - at.time_ns) as f64 / 1e6;
    // 80 ms, less the few the link's newest state may trail the clock by.
    assert!(
        age_ms >= 70.0,
        "paired {age_ms:.1} ms before the newest state"
    );
    let moved = newest.o_t_ee[12] - at.o_t_ee[12];
    assert!(
        moved.abs() > 2e-3,
        "the arm moves {:.1} mm between exposure and hand-over (else this test proves nothing)",
        moved * 1e3
    );
    assert_paired_at_exposure(&states, &at);
}

#[test]
fn frames_exposed_before_the_arm_came_to_rest_or_too_old_are_passed_over() {
    let controller = start_controller(|_| {});
    let (mut link, _) = connect(&controller);
    let mut rig = rig(&link, 100, 100);
    let rest = link.latest_state().unwrap();
    rig.settled(&rest);
    let (_, at) = rig.capture(&mut link).unwrap();
    assert!(at.time_ns >= rest.time_ns, "a frame from before the rest");
    assert!(rig.skipped().before_rest >= 2, "{:?}", rig.skipped());

    let mut stale = self::rig(&link, 900, 100);
    match stale.capture(&mut link) {
        Err(RigError::NoFreshFrame { age_ms, .. }) => assert!(age_ms >= 900.0),
        other => panic!("frames older than the 500 ms age limit were used: {other:?}"),
    }
    assert!(stale.skipped().too_old > 10, "{:?}", stale.skipped());
}

#[test]
fn a_camera_that_stops_sending_is_a_named_error() {
    let controller = start_controller(|_| {});
    let (mut link, _) = connect(&controller);
    let mut rig = rig(&link, 30, 1);
    assert!(rig.capture(&mut link).is_ok());
    let err = rig.capture(&mut link).unwrap_err();
    assert!(matches!(err, RigError::CameraEnded), "{err}");
}

#[test]
fn a_played_recording_pairs_its_frames_exposures_and_poses_as_recorded() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../perception_sidecar/tests/fixtures/realsense/d405_100um.db3");
    let recorded = Recording::open(&path).unwrap();
    let controller = start_controller(|_| {});
    let (mut link, recorder) = moving(&controller);
    let source = RecordingSource::open(&path, Isometry3::identity()).unwrap();
    let mut rig = rig_on(source, &link, 0);
    let mut taken = Vec::new();
    for _ in &recorded.frames {
        taken.push(rig.capture(&mut link).unwrap());
    }
    assert!(matches!(rig.capture(&mut link), Err(RigError::CameraEnded)));
    std::thread::sleep(Duration::from_millis(50));
    let states = recorder.finish();
    let first_ns = taken[0].1.time_ns;
    let first_ms = recorded.frames[0].time.timestamp_ms;
    for (recorded, (got, at)) in recorded.frames.iter().zip(&taken) {
        // The recorded frame, in the recorded order.
        assert_eq!(got.color, recorded.frame.color);
        assert_eq!(got.depth, recorded.frame.depth);
        let stamp_s = (recorded.time.timestamp_ms - first_ms) / 1e3;
        // Exposed as long after the first frame as recorded, and paired with the arm's pose
        // then (interpolated in the history), not the newest one.
        let after_ms = (at.time_ns - first_ns) as f64 / 1e6;
        assert!(
            (after_ms - stamp_s * 1e3).abs() < 1e-3,
            "exposed {after_ms:.2} ms after the first, recorded {:.2} ms after",
            stamp_s * 1e3
        );
        assert_paired_at_exposure(&states, at);
    }
    let moved = taken.last().unwrap().1.o_t_ee[12] - taken[0].1.o_t_ee[12];
    assert!(
        moved.abs() > 2e-3,
        "the arm moves {:.1} mm over the recording (else the poses prove nothing)",
        moved * 1e3
    );
}
