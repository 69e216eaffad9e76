//! Dense-feature correspondence through the ONNX session: keyframe features sampled inside an
//! object find that object in a live frame where it has moved, and the SAM2 prompt point lands
//! on it. The encoder is the committed stand-in (`fixtures/tiny_encoder.onnx`, patch-mean
//! colour features), so the result depends only on the pipeline around the model.

use std::path::PathBuf;

use image::{Rgb, RgbImage};
use perception_sidecar::models::features::{
    correspond, prompt_point, FeatureGrid, FeatureParams, PromptRule, ENCODER_SPEC,
};
use perception_sidecar::models::runtime::{ModelSession, RuntimeConfig, LIBRARY_VARIABLE};

fn encoder() -> ModelSession {
    assert!(
        std::env::var_os(LIBRARY_VARIABLE).is_some(),
        "set {LIBRARY_VARIABLE}: export {LIBRARY_VARIABLE}=\"$(bash scripts/install_onnxruntime.sh)\""
    );
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tiny_encoder.onnx");
    ModelSession::load(&path, &RuntimeConfig::default(), &ENCODER_SPEC).unwrap()
}

/// A 640×480 grey table with a red 100×80 box at (x, y) and a blue one elsewhere.
fn scene(x: u32, y: u32) -> RgbImage {
    RgbImage::from_fn(640, 480, |u, v| {
        if (x..x + 100).contains(&u) && (y..y + 80).contains(&v) {
            Rgb([200, 30, 30])
        } else if (40..140).contains(&u) && (360..440).contains(&v) {
            Rgb([30, 40, 200])
        } else {
            Rgb([128, 128, 128])
        }
    })
}

#[test]
fn keyframe_features_find_the_moved_object_and_prompt_on_it() {
    let mut model = encoder();
    let params = FeatureParams::default();
    let keyframe = FeatureGrid::of(&mut model, &scene(300, 120), &params).unwrap();
    assert_eq!((keyframe.columns, keyframe.rows), (32, 24));
    // Keypoints inside the red box of the keyframe.
    let sources: Vec<Vec<f32>> = (0..20)
        .map(|i| keyframe.sample(f64::from(310 + (i % 5) * 20), f64::from(130 + (i / 5) * 18)))
        .collect();
    let live = FeatureGrid::of(&mut model, &scene(420, 260), &params).unwrap();
    let matches = correspond(&sources, &live).matches;
    assert_eq!(matches.len(), 20);
    assert!(matches.iter().any(|m| m.mutual));
    for rule in [PromptRule::Centroid, PromptRule::Median] {
        let (u, v) = prompt_point(&matches, &live, rule).unwrap();
        assert!(
            (420.0..520.0).contains(&u) && (260.0..340.0).contains(&v),
            "{rule:?}: prompt at ({u:.0}, {v:.0}), the red box is at 420–520 × 260–340"
        );
    }
}
