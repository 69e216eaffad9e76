//! ONNX Runtime loaded from the PyPI wheel (`ORT_DYLIB_PATH`, printed by
//! `scripts/install_onnxruntime.sh`) runs a model with a DINOv2 export's exact I/O
//! (`fixtures/tiny_encoder.onnx`, made by `fixtures/make_fixtures.sh`): its features are the
//! patch-mean colours, so the numbers can be checked; a model without the I/O a stage needs is
//! refused listing what was expected and what was found.

use std::path::PathBuf;

use ndarray::{ArrayD, IxDyn};
use perception_sidecar::models::runtime::{
    ModelError, ModelSession, ModelSpec, RuntimeConfig, TensorSpec, LIBRARY_VARIABLE,
};
use perception_sidecar::models::sam2;

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn config() -> RuntimeConfig {
    assert!(
        std::env::var_os(LIBRARY_VARIABLE).is_some(),
        "set {LIBRARY_VARIABLE}: export {LIBRARY_VARIABLE}=\"$(bash scripts/install_onnxruntime.sh)\""
    );
    RuntimeConfig::default()
}

const ENCODER: ModelSpec = ModelSpec {
    inputs: &[TensorSpec {
        names: &["pixel_values"],
        shape: &[Some(1), Some(3), None, None],
        optional: false,
    }],
    outputs: &[TensorSpec {
        names: &["last_hidden_state"],
        shape: &[Some(1), None, None],
        optional: false,
    }],
};

#[test]
fn a_model_with_an_encoder_s_io_runs_on_the_wheel_s_runtime() {
    let mut model = ModelSession::load(&fixture("tiny_encoder.onnx"), &config(), &ENCODER).unwrap();
    // A 28 × 42 image: 2 × 3 patches of 14 px; patch (row r, column c) has colour
    // (0.1 r, 0.1 c, 0.5).
    let image = ArrayD::from_shape_fn(IxDyn(&[1, 3, 28, 42]), |i| match i[1] {
        0 => 0.1 * (i[2] / 14) as f32,
        1 => 0.1 * (i[3] / 14) as f32,
        _ => 0.5,
    });
    let tokens = &model.run(vec![image]).unwrap().take(0);
    assert_eq!(tokens.shape(), &[1, 7, 4]);
    // The CLS token first, then the patches row by row.
    assert!(tokens
        .slice(ndarray::s![0, 0, ..])
        .iter()
        .all(|&v| v == 0.0));
    let patch = |r: usize, c: usize| tokens.slice(ndarray::s![0, 1 + 3 * r + c, ..]).to_vec();
    for (r, c) in [(0, 0), (1, 2), (0, 1)] {
        let want = [0.1 * r as f32, 0.1 * c as f32, 0.5, 1.0];
        let got = patch(r, c);
        assert!(
            got.iter().zip(want).all(|(g, w)| (g - w).abs() < 1e-5),
            "patch ({r}, {c}): {got:?}"
        );
    }
}

#[test]
fn a_model_without_the_stage_s_io_is_refused_listing_both() {
    // The dense-feature encoder offered as SAM2's image encoder.
    let e = ModelSession::load(
        &fixture("tiny_encoder.onnx"),
        &config(),
        &sam2::ENCODER_SPEC,
    )
    .err()
    .unwrap();
    assert!(matches!(e, ModelError::WrongModel { .. }), "{e}");
    let text = e.to_string();
    assert!(text.contains("tiny_encoder.onnx"), "{text}");
    assert!(
        text.contains("expected inputs image|input_image [1, 3, 1024, 1024]; outputs image_embed|image_embeddings [1, 256, 64, 64]"),
        "{text}"
    );
    assert!(
        text.contains(
            "found    inputs pixel_values f32 [1, 3, ?, ?]; outputs last_hidden_state f32 [1, ?, 4]"
        ),
        "{text}"
    );

    let e = ModelSession::load(&fixture("no_such_model.onnx"), &config(), &ENCODER)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("no_such_model.onnx: ONNX Runtime"), "{e}");
}
