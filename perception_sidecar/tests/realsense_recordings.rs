//! RealSense recordings that librealsense itself wrote (`fixtures/realsense/`, made by
//! `make_recordings.sh` with the pyrealsense2 2.56.5 and 2.59.1 wheels: ROS 1 `.bag` and
//! ROS 2 `.db3`, compressed and raw, depth units 1 mm and 0.1 mm) read in pure Rust to their
//! truth; recordings without depth, colour or units, or cut short, are refused naming the
//! file and what is missing.

mod recording_truth;

use perception_sidecar::camera::recording::Recording;
use recording_truth::{check_camera, check_frame, fixture, truth, READABLE, TILTED};

#[test]
fn every_recording_reads_to_its_truth() {
    for name in READABLE.into_iter().chain([TILTED]) {
        let recording = Recording::open(&fixture(name)).unwrap_or_else(|e| panic!("{e}"));
        check_camera(name, &recording.camera);
        let t = truth(name);
        let frames = t["frames"].as_array().unwrap().len();
        assert_eq!(recording.frames.len(), frames, "{name}: every frame");
        for (k, f) in recording.frames.iter().enumerate() {
            // In time order, each colour frame with its own depth frame (the box moves).
            assert_eq!(check_frame(name, &recording.camera, &f.time, &f.frame), k);
        }
        let e = &t["depth_to_colour"];
        let (r, tr) = (
            e["rotation_rows"].as_array().unwrap(),
            e["translation_m"].as_array().unwrap(),
        );
        let ours = recording.depth_to_colour.to_homogeneous();
        for i in 0..3 {
            assert!(
                (ours[(i, 3)] - tr[i].as_f64().unwrap()).abs() < 1e-6,
                "{name}: {ours}"
            );
            for j in 0..3 {
                assert!(
                    (ours[(i, j)] - r[i][j].as_f64().unwrap()).abs() < 1e-6,
                    "{name}: {ours}"
                );
            }
        }
    }
}

#[test]
fn the_tenth_of_a_millimetre_recordings_put_the_wall_at_0_6_m() {
    for name in ["d405_100um_raw.bag", "d405_100um.db3"] {
        let recording = Recording::open(&fixture(name)).unwrap();
        assert_eq!(recording.camera.depth_scale, 0.0001, "{name}");
        let frame = &recording.frames[0].frame;
        let (w, h) = frame.depth.dimensions();
        // A wall pixel beside the box, in metres.
        let wall = frame.depth.get_pixel(w - 8, h - 8)[0];
        let metres = f64::from(wall) * recording.camera.depth_scale;
        assert!((metres - 0.600).abs() < 1e-9, "{name}: {metres} m");
    }
}

#[test]
fn what_a_recording_lacks_is_named() {
    for (name, says) in [
        ("no_depth.bag", "no depth images"),
        ("no_depth.db3", "no depth images"),
        ("no_colour.bag", "no colour images"),
        ("no_colour.db3", "no colour images"),
        ("no_units.bag", "no depth units"),
        ("no_units.db3", "no depth units"),
    ] {
        let e = Recording::open(&fixture(name)).unwrap_err().to_string();
        assert!(e.contains(name) && e.contains(says), "{name}: {e}");
    }
}

#[test]
fn a_recording_cut_short_or_not_a_recording_is_named() {
    let dir = std::env::temp_dir().join(format!("osil-recordings-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for name in READABLE {
        let bytes = std::fs::read(fixture(name)).unwrap();
        let cut = dir.join(format!("cut-{name}"));
        std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
        let e = Recording::open(&cut).unwrap_err().to_string();
        assert!(e.contains("cut-") && e.contains("cut short"), "{name}: {e}");
    }
    let other = dir.join("notes.txt");
    std::fs::write(&other, b"#ROSBAG? no, a text file").unwrap();
    let e = Recording::open(&other).unwrap_err().to_string();
    assert!(
        e.contains("notes.txt") && e.contains("not a RealSense recording"),
        "{e}"
    );
}
