//! The `realsense` feature on the real librealsense (2.56.5 or 2.59.1, from the pyrealsense2
//! wheels: `[OSIL_LIBREALSENSE=2.59] bash scripts/with_librealsense.sh cargo test -p
//! perception_sidecar --features realsense --test realsense_playback`): librealsense plays the committed recordings it wrote, inside
//! our binary, to their truth — the live camera's code path but for the device; `record
//! --camera realsense --from FILE` writes a demo in the recording's depth units; what
//! librealsense cannot play is a named error.
#![cfg(feature = "realsense")]

mod recording_truth;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use nalgebra::Isometry3;
use osil_shared::demo::Demo;
use osil_shared::frame_source::FrameSource;
use osil_shared::ipc::RobotState;
use perception_sidecar::camera::realsense::RealSenseSource;
use perception_sidecar::camera::recording::Recording;
use perception_sidecar::controller_process::{read_table, set, ControllerProcess, Role};
use recording_truth::{check_camera, check_frame, fixture, frame_error, READABLE, TILTED};

/// A state at rest at time `time_ns` (a played camera takes only the time from it).
fn state(time_ns: u64) -> RobotState {
    let identity = Isometry3::<f64>::identity().to_homogeneous();
    let m: [f64; 16] = identity.as_slice().try_into().unwrap();
    RobotState::reading(0, time_ns, 0.0, m, m, 0.08, 0)
}

/// Whether the librealsense this runs on plays ROS 2 `.db3` (2.58 and later;
/// `OSIL_LIBREALSENSE`, set by `scripts/with_librealsense.sh`).
fn plays_db3() -> bool {
    std::env::var("OSIL_LIBREALSENSE").is_ok_and(|v| v.as_str() >= "2.58")
}

/// Each frame `name` plays, checked against its truth, as (recorded frame, its timestamp in
/// ms, its exposure in ns), the reader pausing `pause` before each.
fn play_through(name: &str, pause: Duration) -> Vec<(usize, f64, u64)> {
    let mut source = RealSenseSource::play(&fixture(name), Isometry3::identity())
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    let camera = source.intrinsics();
    check_camera(name, &camera);
    let mut taken = Vec::new();
    let mut now_ns = 5_000_000_000;
    loop {
        std::thread::sleep(pause);
        let Some(timed) = source.capture(&state(now_ns)).unwrap() else {
            return taken;
        };
        let time = timed
            .camera_time
            .expect("a RealSense frame has its timestamp");
        let k = check_frame(name, &camera, &time, &timed.frame);
        taken.push((k, time.timestamp_ms, timed.exposure_ns));
        now_ns += 1_000_000_000;
    }
}

#[test]
fn librealsense_plays_each_recording_it_wrote_to_its_truth() {
    for name in READABLE {
        if name.ends_with(".db3") && !plays_db3() {
            // librealsense before 2.58 reads ROS 1 only: refused, naming the file.
            let e = RealSenseSource::play(&fixture(name), Isometry3::identity())
                .err()
                .unwrap_or_else(|| panic!("{name} played"))
                .to_string();
            assert!(e.contains(name), "{e}");
            continue;
        }
        let taken = play_through(name, Duration::ZERO);
        // librealsense's pipeline may drop a frameset (its syncer waits for a pair); the
        // frames given are distinct, in order, and exposed as far apart as recorded.
        let given: Vec<usize> = taken.iter().map(|t| t.0).collect();
        println!("{name}: librealsense gave recorded frames {given:?}");
        assert!(taken.len() >= 2, "{name}: {taken:?}");
        for w in taken.windows(2) {
            let ((k0, t0, e0), (k1, t1, e1)) = (w[0], w[1]);
            assert!(k1 > k0, "{name}: {taken:?}");
            let apart_ms = (e1 - e0) as f64 / 1e6;
            assert!((apart_ms - (t1 - t0)).abs() < 1e-3, "{name}: {taken:?}");
        }
    }
}

/// A reader slower than the recording (a busy machine: here 1 s before each frame of a
/// 30 fps recording) gets the frames a prompt one does: the playback waits for its reader.
#[test]
fn a_slow_reader_loses_no_frame_of_a_playback() {
    for name in READABLE
        .iter()
        .filter(|n| plays_db3() || !n.ends_with(".db3"))
    {
        let frames = |pause| {
            play_through(name, pause)
                .iter()
                .map(|t| t.0)
                .collect::<Vec<_>>()
        };
        let (prompt, slow) = (frames(Duration::ZERO), frames(Duration::from_secs(1)));
        println!("{name}: prompt reader {prompt:?}, slow reader {slow:?}");
        assert_eq!(slow, prompt, "{name}");
    }
}

/// Under an extrinsic that tilts the colour camera (2° about x), the colour-aligned depth of
/// the pure-Rust reader (each depth pixel's footprint projected, its colour-frame z kept) and
/// of librealsense's align block (which keeps the depth frame's z), against the analytic
/// colour-frame depth: printed, the reader's held to one unit.
#[test]
fn under_a_tilted_extrinsic_colour_aligned_depth_is_in_the_colour_cameras_z() {
    let ours = Recording::open(&fixture(TILTED)).unwrap();
    let ours_worst = ours
        .frames
        .iter()
        .map(|f| frame_error(TILTED, &f.time, &f.frame).1)
        .max()
        .unwrap();
    let mut source = RealSenseSource::play(&fixture(TILTED), Isometry3::identity()).unwrap();
    let mut theirs_worst = 0;
    while let Some(timed) = source.capture(&state(0)).unwrap() {
        let (_, worst, _) = frame_error(TILTED, &timed.camera_time.unwrap(), &timed.frame);
        theirs_worst = theirs_worst.max(worst);
    }
    let mm = |units: i64| units as f64 * ours.camera.depth_scale * 1e3;
    println!(
        "colour-aligned depth under a 2° tilt, largest error off the analytic colour-frame depth: \
         pure-Rust reader {:.1} mm, librealsense {} align {:.1} mm",
        mm(ours_worst),
        std::env::var("OSIL_LIBREALSENSE").unwrap_or_default(),
        mm(theirs_worst)
    );
    assert!(ours_worst <= 1, "{ours_worst} units");
}

#[test]
fn what_librealsense_cannot_play_is_named() {
    let dir = std::env::temp_dir().join(format!("osil-playback-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bytes = std::fs::read(fixture("d400_1mm.bag")).unwrap();
    let cut = dir.join("cut.bag");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    for (path, says) in [
        (fixture("no_units.bag"), "no depth units"),
        (fixture("no_depth.bag"), "no colour and depth"),
        (fixture("no_colour.bag"), "no colour and depth"),
        (cut.clone(), "cut.bag"),
    ] {
        let e = RealSenseSource::play(&path, Isometry3::identity())
            .err()
            .unwrap_or_else(|| panic!("{} played", path.display()))
            .to_string();
        assert!(e.contains(says), "{}: {e}", path.display());
    }
}

/// The controller binary built beside the sidecar's (by the workspace's build).
fn controller_binary() -> PathBuf {
    let bin = Path::new(env!("CARGO_BIN_EXE_perception_sidecar")).with_file_name("rt_controller");
    assert!(
        bin.exists(),
        "{} is missing: build the workspace first (`cargo build --workspace`)",
        bin.display()
    );
    bin
}

#[test]
fn record_through_librealsense_writes_a_demo_in_the_recordings_depth_units() {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut table = read_table(&repo.join("config/mock.toml")).unwrap();
    let instance = format!("playback-{}", std::process::id());
    set(&mut table, &["link"], "instance", instance.into());
    let dir = std::env::temp_dir().join(format!("osil-playback-record-{}", std::process::id()));
    let controller =
        ControllerProcess::start(&controller_binary(), &table, &dir, Role::Record).unwrap();
    let hand_eye = repo.join("config/hand_eye_d435.json");
    for (name, units) in [
        ("d400_1mm.bag", 0.001),
        ("d405_100um_raw.bag", 0.0001),
        ("d405_100um.db3", 0.0001),
    ] {
        if name.ends_with(".db3") && !plays_db3() {
            continue;
        }
        let out = dir.join(format!("demo-{name}"));
        let done = Command::new(env!("CARGO_BIN_EXE_perception_sidecar"))
            .arg("record")
            .arg("--config")
            .arg(&controller.config)
            .arg("--out")
            .arg(&out)
            .args(["--camera", "realsense", "--from"])
            .arg(fixture(name))
            .arg("--hand-eye")
            .arg(&hand_eye)
            .output()
            .unwrap();
        let said = format!(
            "{}{}",
            String::from_utf8_lossy(&done.stdout),
            String::from_utf8_lossy(&done.stderr)
        );
        assert!(
            done.status.success(),
            "{name}: {said}\n{}",
            controller.log_text()
        );
        let demo = Demo::open(&out).unwrap();
        assert!(demo.samples.len() >= 2, "{name}: {said}");
        assert_eq!(
            demo.camera.depth_scale, units,
            "{name}: camera.json's depth scale"
        );
        assert!(
            demo.meta.camera.contains("playback"),
            "{name}: {}",
            demo.meta.camera
        );
    }
    controller.stop();
}
