//! Fuzzing every file a user hands us, on stable Rust with proptest: valid files with bytes
//! flipped, inserted and deleted, and numbers swapped for extremes. Each loader must answer
//! with the file parsed or with a refusal that names the file; never a panic, never a hang.
//! Each target runs a fixed number of cases (seconds in all), the same on every run.

use std::path::{Path, PathBuf};

use osil_shared::camera::CameraIntrinsics;
use osil_shared::config::{parse_toml, ControllerConfig};
use osil_shared::demo::read_trajectory;
use osil_shared::frame::{load_mask, RgbdFrame};
use osil_shared::plan::Plan;
use proptest::prelude::*;

const MOCK_TOML: &str = include_str!("../../config/mock.toml");

fn camera_json() -> String {
    serde_json::to_string(&CameraIntrinsics::d435_640x480()).unwrap()
}

fn trajectory_csv() -> String {
    let text = include_str!("../../config/demo_pick_place/trajectory.csv");
    text.lines().take(12).map(|l| format!("{l}\n")).collect()
}

fn plan_json() -> String {
    let identity = [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    serde_json::json!({
        "version": 1, "task": "stack", "demo": "demo", "planner": "offline",
        "subtasks": [{
            "name": "pick red", "target_description": "a red cube",
            "align_frames": [0, 4], "execute_frames": [5, 9], "keyframe": 4,
            "convergence_threshold": 0.03, "keyframe_pose": identity,
            "replay": [
                {"t_s": 0.0, "relative": identity, "gripper_width_m": 0.08},
                {"t_s": 0.1, "relative": identity, "gripper_width_m": 0.02}
            ]
        }]
    })
    .to_string()
}

/// One edit of a file's bytes.
#[derive(Debug, Clone)]
enum Edit {
    Flip(usize, u8),
    Insert(usize, u8),
    Delete(usize),
    /// Replace the `n`-th number in the text with an extreme.
    Number(usize, &'static str),
}

fn edits() -> impl Strategy<Value = Vec<Edit>> {
    let extreme = prop::sample::select(vec![
        "nan",
        "inf",
        "-inf",
        "1e308",
        "-1e308",
        "1e-300",
        "0",
        "-1",
        "1e12",
        "18446744073709551616",
        "NaN",
        "\"x\"",
    ]);
    let edit = prop_oneof![
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Flip(i, b)),
        (any::<usize>(), any::<u8>()).prop_map(|(i, b)| Edit::Insert(i, b)),
        any::<usize>().prop_map(Edit::Delete),
        (any::<usize>(), extreme).prop_map(|(i, x)| Edit::Number(i, x)),
    ];
    prop::collection::vec(edit, 1..6)
}

fn apply(text: &[u8], edits: &[Edit]) -> Vec<u8> {
    let mut bytes = text.to_vec();
    for edit in edits {
        let len = bytes.len().max(1);
        match *edit {
            Edit::Flip(i, b) if !bytes.is_empty() => bytes[i % len] ^= b | 1,
            Edit::Insert(i, b) => bytes.insert(i % (bytes.len() + 1), b),
            Edit::Delete(i) if !bytes.is_empty() => {
                bytes.remove(i % len);
            }
            Edit::Number(n, x) => {
                let s = String::from_utf8_lossy(&bytes).into_owned();
                let spans = number_spans(&s);
                if let Some(&(a, b)) = spans.get(n % spans.len().max(1)) {
                    bytes = format!("{}{x}{}", &s[..a], &s[b..]).into_bytes();
                }
            }
            _ => {}
        }
    }
    bytes
}

/// Byte spans of the numbers in `s` (a digit, then digits, dots, signs and exponents).
fn number_spans(s: &str) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut start = None;
    for (i, c) in s.char_indices() {
        let continues = c.is_ascii_digit() || matches!(c, '.' | '-' | 'e' | '+');
        match start {
            None if c.is_ascii_digit() => start = Some(i),
            Some(a) if !continues => {
                spans.push((a, i));
                start = None;
            }
            _ => {}
        }
    }
    spans
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("osil-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A refusal must name the file it is about.
fn names(error: &impl std::fmt::Display, file: &Path) -> Result<(), TestCaseError> {
    let text = error.to_string();
    let name = file.file_name().unwrap().to_string_lossy().into_owned();
    prop_assert!(text.contains(&name), "`{}` does not name {}", text, name);
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn controller_configs(edits in edits()) {
        let text = String::from_utf8_lossy(&apply(MOCK_TOML.as_bytes(), &edits)).into_owned();
        let path = Path::new("fuzzed.toml");
        if let Err(e) = parse_toml::<ControllerConfig>(path, &text) {
            names(&e, path)?;
        }
    }

    #[test]
    fn camera_json_files(edits in edits()) {
        let path = scratch("camera.json");
        std::fs::write(&path, apply(camera_json().as_bytes(), &edits)).unwrap();
        match CameraIntrinsics::load(&path) {
            Ok(c) => prop_assert!(c.check().is_ok()),
            Err(e) => names(&e, &path)?,
        }
    }

    #[test]
    fn plan_json_files(edits in edits()) {
        let path = scratch("plan.json");
        std::fs::write(&path, apply(plan_json().as_bytes(), &edits)).unwrap();
        match Plan::load(&path) {
            Ok(plan) => prop_assert!(plan.check().is_ok()),
            Err(e) => names(&e, &path)?,
        }
    }

    #[test]
    fn trajectory_csv_files(edits in edits()) {
        let path = scratch("trajectory.csv");
        std::fs::write(&path, apply(trajectory_csv().as_bytes(), &edits)).unwrap();
        match read_trajectory(&path) {
            Ok(t) => prop_assert!(t.samples.iter().all(|s| s.t_s.is_finite())),
            Err(e) => names(&e, &path)?,
        }
    }

    #[test]
    fn frame_and_mask_pngs(edits in edits(), which in 0..3usize) {
        let stem = scratch(&format!("frame{which}"));
        let frame = RgbdFrame {
            color: image::RgbImage::from_pixel(16, 12, image::Rgb([200, 10, 10])),
            depth: image::ImageBuffer::from_pixel(16, 12, image::Luma([400u16])),
        };
        frame.save(&stem).unwrap();
        let mask_path = stem.with_extension("mask.png");
        image::GrayImage::from_pixel(16, 12, image::Luma([255])).save(&mask_path).unwrap();
        let victim = match which {
            0 => stem.with_extension("color.png"),
            1 => stem.with_extension("depth.png"),
            _ => mask_path.clone(),
        };
        let bytes = std::fs::read(&victim).unwrap();
        std::fs::write(&victim, apply(&bytes, &edits)).unwrap();
        if which < 2 {
            if let Err(e) = RgbdFrame::load(&stem) {
                // Either image of the frame may be the one named (a size mismatch).
                names(&e, &stem)?;
            }
        } else if let Err(e) = load_mask(&mask_path, 16, 12) {
            names(&e, &mask_path)?;
        }
    }
}
