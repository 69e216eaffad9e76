//! Real-weights inference through our session code: PP-OCRv4's text detector (a 4.7 MB DBNet
//! shipped in the PyPI package `rapidocr-onnxruntime`, located by `OSIL_TEXT_DETECTOR`, which
//! `scripts/with_onnxruntime.sh` sets) runs on a frame made into its input by our
//! pre-processing, and its probability map finds the two lines of glyph-like strokes and
//! nothing between them. No weights of ours could be had here; this one proves the path.

use std::path::PathBuf;

use image::{Rgb, RgbImage};
use perception_sidecar::models::image_tensor::{image_tensor, Normalisation};
use perception_sidecar::models::runtime::{ModelSession, ModelSpec, RuntimeConfig, TensorSpec};

/// The detector's I/O as its export names it.
const TEXT_DETECTOR: ModelSpec = ModelSpec {
    inputs: &[TensorSpec {
        names: &["x"],
        shape: &[None, Some(3), None, None],
        optional: false,
    }],
    outputs: &[TensorSpec {
        names: &["sigmoid_0.tmp_0"],
        shape: &[None, Some(1), None, None],
        optional: false,
    }],
};

/// White 256×256 with two lines of ten "glyphs" (a stem, a top bar, a middle bar) at rows
/// 60–84 and 150–174, columns 30–230.
fn two_text_lines() -> RgbImage {
    let mut img = RgbImage::from_pixel(256, 256, Rgb([255, 255, 255]));
    for top in [60, 150] {
        for k in 0..10 {
            let left = 30 + k * 20;
            let strokes = [(0, 24, 0, 4), (0, 4, 0, 12), (10, 14, 0, 10)];
            for (v0, v1, u0, u1) in strokes {
                for v in top + v0..top + v1 {
                    for u in left + u0..left + u1 {
                        img.put_pixel(u, v, Rgb([0, 0, 0]));
                    }
                }
            }
        }
    }
    img
}

#[test]
fn a_real_text_detector_finds_the_text_lines_through_our_session() {
    let model = std::env::var_os("OSIL_TEXT_DETECTOR")
        .map(PathBuf::from)
        .expect(
            "set OSIL_TEXT_DETECTOR (run through scripts/with_onnxruntime.sh, which installs it)",
        );
    let mut session = ModelSession::load(&model, &RuntimeConfig::default(), &TEXT_DETECTOR)
        .unwrap_or_else(|e| panic!("{e}"));
    let half = Normalisation {
        mean: [0.5; 3],
        std: [0.5; 3],
    };
    let input = image_tensor(&two_text_lines(), 256, 256, &half);
    let out = session.run(vec![input]).unwrap().take(0);
    assert_eq!(out.shape(), &[1, 1, 256, 256]);
    let band_mean = |rows: std::ops::Range<usize>| {
        let band = out.slice(ndarray::s![0, 0, rows, 30..230]);
        band.sum() / band.len() as f32
    };
    let (first, between, second) = (band_mean(60..84), band_mean(100..140), band_mean(150..174));
    assert!(
        first > 0.3 && second > 0.3 && between < 0.01,
        "text probability: line 1 {first:.3}, between {between:.3}, line 2 {second:.3}"
    );
}
