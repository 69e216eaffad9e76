//! Fuzzing what comes from outside the sidecar: the VLM's answers (decomposition, keyframe,
//! segmentation), mutated from well-formed ones and made of arbitrary text, and RealSense
//! recordings (`.bag`, `.db3`) with bytes flipped, inserted and cut. Never a panic, never a hang; a
//! refusal says what is wrong (and, for a file, which file).

mod common;

use std::path::Path;

use common::segmentation_answer;
use perception_sidecar::camera::recording::Recording;
use perception_sidecar::planner::gemini::answers::{
    parse_decomposition, parse_keyframe, parse_segmentation,
};
use proptest::prelude::*;

const DECOMPOSITION: &str = "**Call 1**\nvisual_target = 'green block'\n\
- align_gripper_to: 00:00-00:03\n- execute_stored_waypoints: 00:03-00:05\n\
- pullback: 00:05-00:06\n\n**Call 2**\nvisual_target: \"red block\"\n\
align_gripper_to phase\n00:06 - 00:09\nexecute_stored_waypoints phase: 00:09–00:11\n\
pullback: 00:11-00:12\n";

/// `text` with up to five characters replaced, inserted or removed, at positions and with
/// characters from `edits`.
fn mutate(text: &str, edits: &[(usize, char, u8)]) -> String {
    let mut chars: Vec<char> = text.chars().collect();
    for &(at, c, op) in edits {
        let i = at % (chars.len() + 1);
        match op % 3 {
            0 if i < chars.len() => chars[i] = c,
            1 => chars.insert(i, c),
            _ if i < chars.len() => {
                chars.remove(i);
            }
            _ => {}
        }
    }
    chars.into_iter().collect()
}

fn edits() -> impl Strategy<Value = Vec<(usize, char, u8)>> {
    let c = prop_oneof![
        prop::char::range('0', '9'),
        prop::sample::select(vec![':', '-', '[', ']', '{', '}', '"', ',', '\n', '.', 'e']),
        any::<char>(),
    ];
    prop::collection::vec((any::<usize>(), c, any::<u8>()), 1..6)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn decomposition_answers(edits in edits(), duration in prop_oneof![0.0..30.0f64, Just(f64::NAN)]) {
        let text = mutate(DECOMPOSITION, &edits);
        match parse_decomposition(&text, duration) {
            Ok(calls) => {
                for call in calls {
                    prop_assert!(call.align[0] <= call.align[1]);
                    prop_assert!(call.execute[0] <= call.execute[1]);
                    // Answers give whole seconds: the last may round up past the end.
                    prop_assert!(call.execute[1] <= duration.ceil());
                }
            }
            Err(why) => prop_assert!(!why.is_empty()),
        }
    }

    #[test]
    fn arbitrary_text_as_any_answer(text in ".{0,400}") {
        if let Err(why) = parse_decomposition(&text, 12.0) {
            prop_assert!(!why.is_empty());
        }
        if let Ok(t) = parse_keyframe(&text) {
            prop_assert!(t.is_finite() && t >= 0.0);
        }
        if let Err(why) = parse_segmentation(&text, 640, 480) {
            prop_assert!(!why.is_empty());
        }
    }

    #[test]
    fn keyframe_answers(edits in edits()) {
        let text = mutate("At 00:01 it is cut off; at 00:02.4 it is whole.\nAnswer: 00:02", &edits);
        if let Ok(t) = parse_keyframe(&text) {
            prop_assert!(t.is_finite() && t >= 0.0);
        }
    }

    #[test]
    fn segmentation_answers(edits in edits(), width in 1..2000u32, height in 1..2000u32) {
        let text = mutate(&segmentation_answer([250, 500, 500, 750], "red block"), &edits);
        match parse_segmentation(&text, width, height) {
            Ok(mask) => prop_assert!(mask.count() > 0),
            Err(why) => prop_assert!(!why.is_empty()),
        }
    }
}

proptest! {
    // Each case reads a whole recording: fewer of them.
    #![proptest_config(ProptestConfig::with_cases(96))]

    #[test]
    fn realsense_bags(edits in prop::collection::vec((any::<usize>(), any::<u8>(), 0..3u8), 1..8)) {
        fuzzed_recording("d400_1mm.bag", &edits)?;
    }

    #[test]
    fn realsense_db3s(edits in prop::collection::vec((any::<usize>(), any::<u8>(), 0..3u8), 1..8)) {
        fuzzed_recording("d405_100um.db3", &edits)?;
    }
}

/// The committed recording `name` with `edits` (flip a byte, cut the file short, insert a
/// byte) reads to a checked camera or is refused naming the file, never a panic.
fn fuzzed_recording(name: &str, edits: &[(usize, u8, u8)]) -> Result<(), TestCaseError> {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/realsense")
        .join(name);
    let mut bytes = std::fs::read(fixture).unwrap();
    for &(at, b, op) in edits {
        let i = at % bytes.len().max(1);
        match op {
            0 => bytes[i] ^= b | 1,
            1 => bytes.truncate(i.max(13)),
            _ => bytes.insert(i, b),
        }
    }
    let dir = std::env::temp_dir().join(format!("osil-fuzz-recording-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("fuzzed-{name}"));
    std::fs::write(&path, &bytes).unwrap();
    match Recording::open(&path) {
        Ok(recording) => prop_assert!(recording.camera.check().is_ok()),
        Err(e) => prop_assert!(e.to_string().contains("fuzzed-"), "{}", e),
    }
    Ok(())
}
