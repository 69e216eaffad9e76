//! The truth of the committed RealSense recordings (`fixtures/realsense/*.truth.json`, written
//! by `write_recording.py` beside each recording librealsense made) and the check of frames
//! read from them against it: intrinsics exact, depth units exact, colour exact, the aligned
//! depth within one unit wherever the truth is not an edge, timestamps and time domain as
//! written.

use std::path::{Path, PathBuf};

use osil_shared::camera::CameraIntrinsics;
use osil_shared::frame::RgbdFrame;
use osil_shared::frame_source::{CameraTime, TimeDomain};
use serde_json::Value;

/// The recording whose depth-to-colour extrinsic also turns about x (2°): colour-frame
/// depth differs from depth-frame depth by up to 9 mm there.
pub const TILTED: &str = "tilted_1mm.bag";

/// The recordings with a full truth whose extrinsic turns about the optical axis only: both
/// formats, both depth units, compressed and raw.
pub const READABLE: [&str; 4] = [
    "d400_1mm.bag",
    "d405_100um_raw.bag",
    "d405_100um.db3",
    "d400_1mm_raw.db3",
];

/// The committed recording `name`.
pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/realsense")
        .join(name)
}

/// The truth of recording `name`.
pub fn truth(name: &str) -> Value {
    let path = fixture(&format!("{name}.truth.json"));
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
}

/// The truth's time domain.
fn domain(truth: &Value) -> TimeDomain {
    match truth["timestamp_domain"].as_str().unwrap() {
        "hardware_clock" => TimeDomain::HardwareClock,
        "system_time" => TimeDomain::SystemTime,
        "global_time" => TimeDomain::GlobalTime,
        other => panic!("unknown domain {other}"),
    }
}

/// Checks `camera` against `name`'s truth.
pub fn check_camera(name: &str, camera: &CameraIntrinsics) {
    let t = truth(name);
    let c = &t["colour"];
    assert_eq!(
        (camera.width, camera.height),
        (
            c["width"].as_u64().unwrap() as u32,
            c["height"].as_u64().unwrap() as u32
        ),
        "{name}"
    );
    let exact = [
        (camera.fx, "fx"),
        (camera.fy, "fy"),
        (camera.cx, "cx"),
        (camera.cy, "cy"),
    ];
    for (ours, key) in exact {
        assert_eq!(ours, c[key].as_f64().unwrap(), "{name}: {key}");
    }
    assert_eq!(
        camera.depth_scale,
        t["depth_units"].as_f64().unwrap(),
        "{name}: depth units"
    );
}

/// A frame read from recording `name` against its truth: which truth frame it is (found by
/// its timestamp; panics if none), the largest aligned-depth error (units) and over how many
/// pixels. Panics unless the time domain and the colour are as recorded.
pub fn frame_error(name: &str, time: &CameraTime, frame: &RgbdFrame) -> (usize, i64, usize) {
    let t = truth(name);
    assert_eq!(time.domain, domain(&t), "{name}: time domain");
    let frames = t["frames"].as_array().unwrap();
    let (k, truth_frame) = frames
        .iter()
        .enumerate()
        .find(|(_, f)| {
            (f["colour_timestamp_ms"].as_f64().unwrap() - time.timestamp_ms).abs() < 1e-3
        })
        .unwrap_or_else(|| panic!("{name}: no frame at {} ms", time.timestamp_ms));
    let colour = hex(truth_frame["colour_rgb_hex"].as_str().unwrap());
    assert!(
        frame.color.as_raw() == &colour,
        "{name} frame {k}: the colour is not as recorded"
    );
    let (mut checked, mut worst) = (0usize, 0i64);
    for (v, row) in truth_frame["aligned_depth"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
    {
        for (u, want) in row.as_array().unwrap().iter().enumerate() {
            let Some(want) = want.as_i64() else { continue };
            let got = i64::from(frame.depth.get_pixel(u as u32, v as u32)[0]);
            worst = worst.max((got - want).abs());
            checked += 1;
        }
    }
    (k, worst, checked)
}

/// Checks `frame`, timestamped `time`, against the truth frame of `name` it was recorded as:
/// colour exact, aligned depth within one unit, the wall at its depth (`camera`'s units);
/// returns that frame's index.
pub fn check_frame(
    name: &str,
    camera: &CameraIntrinsics,
    time: &CameraTime,
    frame: &RgbdFrame,
) -> usize {
    let (k, worst, checked) = frame_error(name, time, frame);
    assert!(checked > 500, "{name}: only {checked} pixels have a truth");
    assert!(
        worst <= 1,
        "{name} frame {k}: aligned depth {worst} units off the truth"
    );
    let t = truth(name);
    if t["tilt_deg"].as_f64().unwrap_or(0.0) == 0.0 {
        // The wall, square to both cameras, at its depth.
        let wall_m = t["wall_z_m"].as_f64().unwrap();
        let wall = (wall_m / camera.depth_scale).round() as u16;
        assert!(
            frame.depth.pixels().filter(|p| p[0] == wall).count() > 300,
            "{name} frame {k}: no wall at {wall_m} m"
        );
    }
    k
}

fn hex(text: &str) -> Vec<u8> {
    (0..text.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&text[i..i + 2], 16).unwrap())
        .collect()
}
