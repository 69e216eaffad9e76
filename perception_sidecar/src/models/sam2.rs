//! SAM2 (sam2.1_hiera_*), or a SAM1-family model such as MobileSAM (no high-resolution
//! features), through ONNX Runtime: the image encoder once per live frame, the
//! mask decoder on a point prompt, the mask with the highest predicted IoU, brought to the
//! frame's size and reduced to the connected region under the prompt. The exporters' names
//! differ (samexporter-style `image_embed`/`high_res_feats_*`/`mask_input`; ONNX Runtime's
//! own `image_embeddings`/`image_features_*`/`input_masks` with int32 labels and full-size
//! bool masks): each is resolved from the session.

use std::path::PathBuf;

use image::RgbImage;
use ndarray::{ArrayD, IxDyn};
use serde::{Deserialize, Serialize};

use super::image_tensor::{image_tensor, taps, IMAGENET};
use super::runtime::{ModelError, ModelSession, ModelSpec, RuntimeConfig, SessionTime, TensorSpec};
use crate::cloud::components::{grid_components, Connectivity};
use osil_shared::frame::Mask;

/// The side of SAM's square input.
pub const INPUT_SIDE: u32 = 1024;
/// The side of its low-resolution masks and mask input.
const LOW_RES_SIDE: i64 = 256;

const IMAGE_EMBED: TensorSpec = TensorSpec {
    names: &["image_embed", "image_embeddings"],
    shape: &[Some(1), Some(256), Some(64), Some(64)],
    optional: false,
};
/// SAM2's high-resolution features: SAM1-family models (MobileSAM) have none.
const HIGH_RES_0: TensorSpec = TensorSpec {
    names: &["high_res_feats_0", "image_features_0"],
    shape: &[Some(1), Some(32), Some(256), Some(256)],
    optional: true,
};
const HIGH_RES_1: TensorSpec = TensorSpec {
    names: &["high_res_feats_1", "image_features_1"],
    shape: &[Some(1), Some(64), Some(128), Some(128)],
    optional: true,
};

/// The image encoder's I/O: `image` [1, 3, 1024, 1024] → embedding and, for SAM2, the
/// high-res features.
pub const ENCODER_SPEC: ModelSpec = ModelSpec {
    inputs: &[TensorSpec {
        names: &["image", "input_image"],
        shape: &[Some(1), Some(3), Some(1024), Some(1024)],
        optional: false,
    }],
    outputs: &[IMAGE_EMBED, HIGH_RES_0, HIGH_RES_1],
};

/// The mask decoder's I/O (point prompts; the original size only where the export has it).
pub const DECODER_SPEC: ModelSpec = ModelSpec {
    inputs: &[
        IMAGE_EMBED,
        HIGH_RES_0,
        HIGH_RES_1,
        TensorSpec {
            names: &["point_coords"],
            shape: &[None, None, Some(2)],
            optional: false,
        },
        TensorSpec {
            names: &["point_labels"],
            shape: &[None, None],
            optional: false,
        },
        TensorSpec {
            names: &["mask_input", "input_masks"],
            shape: &[None, Some(1), Some(LOW_RES_SIDE), Some(LOW_RES_SIDE)],
            optional: false,
        },
        TensorSpec {
            names: &["has_mask_input", "has_input_masks"],
            shape: &[None],
            optional: false,
        },
        TensorSpec {
            names: &["orig_im_size", "original_image_size"],
            shape: &[Some(2)],
            optional: true,
        },
    ],
    outputs: &[
        TensorSpec {
            names: &["masks"],
            shape: &[None, None, None, None],
            optional: false,
        },
        TensorSpec {
            names: &["iou_predictions"],
            shape: &[None, None],
            optional: false,
        },
    ],
};

/// `[localizer.neural.sam2]` settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sam2Config {
    /// The image encoder export.
    pub encoder: PathBuf,
    /// The mask decoder export.
    pub decoder: PathBuf,
    /// Append the (0, 0) point labelled −1 to the prompt, as the official SAM and samexporter
    /// decoders expect; false for an export that pads inside its graph (ONNX Runtime's).
    #[serde(default = "yes")]
    pub pad_prompt: bool,
    /// How the frame is brought to the 1024² input.
    #[serde(default)]
    pub resize: Resize,
}

/// How a frame becomes SAM's square input.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Resize {
    /// Stretched to 1024², its aspect not kept (as SAM2's predictor feeds its encoder).
    #[default]
    Stretch,
    /// Its longest side to 1024, the aspect kept, padded below and to the right (as SAM1 and
    /// MobileSAM were trained). For exports with low-resolution masks (samexporter's names).
    LongestSide,
}

impl Resize {
    /// The size (width, height) a `frame`-sized frame takes inside the 1024² input.
    pub fn inside(self, frame: (u32, u32)) -> (u32, u32) {
        match self {
            Self::Stretch => (INPUT_SIDE, INPUT_SIDE),
            Self::LongestSide => {
                let scale = f64::from(INPUT_SIDE) / f64::from(frame.0.max(frame.1).max(1));
                let side = |n: u32| ((f64::from(n) * scale).round() as u32).clamp(1, INPUT_SIDE);
                (side(frame.0), side(frame.1))
            }
        }
    }

    /// `frame` as the encoder's [1, 3, 1024, 1024] input, normalised (padding is 0: the
    /// normalised mean colour, as SAM pads).
    pub fn input(self, frame: &RgbImage) -> ArrayD<f32> {
        let (w, h) = self.inside(frame.dimensions());
        let resized = image_tensor(frame, w, h, &IMAGENET);
        if (w, h) == (INPUT_SIDE, INPUT_SIDE) {
            return resized;
        }
        let side = INPUT_SIDE as usize;
        let mut padded = ArrayD::zeros(IxDyn(&[1, 3, side, side]));
        padded
            .slice_mut(ndarray::s![.., .., ..h as usize, ..w as usize])
            .assign(&resized);
        padded
    }
}

fn yes() -> bool {
    true
}

/// The encoder's outputs for one frame.
#[derive(Debug, Clone)]
pub struct ImageEmbedding {
    /// [1, 256, 64, 64].
    embed: ArrayD<f32>,
    /// SAM2's [1, 32, 256, 256] and [1, 64, 128, 128]; none from a SAM1-family model.
    high_res: Option<[ArrayD<f32>; 2]>,
    /// The frame's width and height.
    size: (u32, u32),
    /// The size it took inside the 1024² input ([`Resize::inside`]).
    inside: (u32, u32),
}

impl ImageEmbedding {
    /// The encoder's outputs for a frame of `size` (width, height) that took `inside` of the
    /// input ([`Resize::inside`]), checked against [`ENCODER_SPEC`]'s shapes.
    pub fn new(
        embed: ArrayD<f32>,
        high_res: Option<[ArrayD<f32>; 2]>,
        size: (u32, u32),
        inside: (u32, u32),
    ) -> Result<Self, String> {
        let mut checked = vec![(&embed, IMAGE_EMBED)];
        if let Some([h0, h1]) = &high_res {
            checked.extend([(h0, HIGH_RES_0), (h1, HIGH_RES_1)]);
        }
        for (array, spec) in checked {
            let want: Vec<usize> = spec.shape.iter().map(|d| d.unwrap_or(0) as usize).collect();
            if array.shape() != want.as_slice() {
                return Err(format!(
                    "{} is {:?}, expected {want:?}",
                    spec.names[0],
                    array.shape()
                ));
            }
        }
        Ok(Self {
            embed,
            high_res,
            size,
            inside,
        })
    }
}

/// One of the decoder's masks for a prompt.
#[derive(Debug, Clone)]
pub struct Segmentation {
    /// The object region at the frame's size.
    pub mask: Mask,
    /// Its predicted IoU.
    pub iou: f32,
}

/// The SAM2 encoder and decoder sessions.
pub struct Sam2 {
    encoder: ModelSession,
    decoder: ModelSession,
    pad_prompt: bool,
    resize: Resize,
}

impl Sam2 {
    /// Loads both exports and checks their I/O, and that they agree on the high-resolution
    /// features: both have them (SAM2) or neither (SAM1-family models).
    pub fn load(config: &Sam2Config, runtime: &RuntimeConfig) -> Result<Self, ModelError> {
        let encoder = ModelSession::load(&config.encoder, runtime, &ENCODER_SPEC)?;
        let decoder = ModelSession::load(&config.decoder, runtime, &DECODER_SPEC)?;
        let gives = [1, 2].map(|i| encoder.has_output(i));
        let takes = [1, 2].map(|i| decoder.has_input(i));
        if gives != takes || gives[0] != gives[1] {
            let say = |has: [bool; 2]| match has {
                [true, true] => "both high-res features",
                [false, false] => "no high-res features",
                _ => "one of the two high-res features",
            };
            return Err(ModelError::WrongModel {
                model: format!(
                    "{} with {}",
                    encoder.path().display(),
                    decoder.path().display()
                ),
                expected: "an encoder and a decoder that agree on the high-res features".into(),
                found: format!(
                    "the encoder gives {}, the decoder takes {}",
                    say(gives),
                    say(takes)
                ),
            });
        }
        Ok(Self {
            encoder,
            decoder,
            pad_prompt: config.pad_prompt,
            resize: config.resize,
        })
    }

    /// The time its two sessions took so far.
    pub fn time(&self) -> SessionTime {
        self.encoder.time() + self.decoder.time()
    }

    /// Runs the image encoder on `frame`.
    pub fn embed(&mut self, frame: &RgbImage) -> Result<ImageEmbedding, ModelError> {
        let input = self.resize.input(frame);
        let mut out = self.encoder.run(vec![input])?;
        let embed = out.take(0);
        let high_res = out
            .take_optional(1)
            .zip(out.take_optional(2))
            .map(<[_; 2]>::from);
        let size = frame.dimensions();
        ImageEmbedding::new(embed, high_res, size, self.resize.inside(size)).map_err(|message| {
            ModelError::Runtime {
                what: "the SAM2 encoder's output".into(),
                message,
            }
        })
    }

    /// The decoder's masks of the object at pixel `point` of the embedded frame, best
    /// predicted IoU first (a multimask decoder offers the part, the object and the group: a
    /// point on a button's cap gives the cap and the button); the embedding moves into the
    /// decoder's inputs: 4 M values not copied.
    pub fn segment(
        &mut self,
        embedding: ImageEmbedding,
        points: &[(f64, f64)],
    ) -> Result<Vec<Segmentation>, ModelError> {
        let (size, inside) = (embedding.size, embedding.inside);
        let point = points[0];
        let inputs = decoder_inputs(embedding, points, self.pad_prompt);
        let mut out = self.decoder.run(inputs)?;
        let (masks, iou) = (out.take(0), out.take(1));
        masks_by_iou(&masks, &iou, size, inside, point).map_err(|message| ModelError::Runtime {
            what: "the SAM2 decoder's output".into(),
            message,
        })
    }
}

/// The decoder's inputs, in [`DECODER_SPEC`] order, for one positive point at a pixel of the
/// embedded frame (scaled as the frame was into the input), padded with a (0, 0) point labelled −1 when
/// `pad`, with no mask input; an empty array stands in for high-res features the models do
/// not have (the session does not feed it).
pub fn decoder_inputs(
    embedding: ImageEmbedding,
    points: &[(f64, f64)],
    pad: bool,
) -> Vec<ArrayD<f32>> {
    let (w, h) = embedding.size;
    let (iw, ih) = embedding.inside;
    // As SAM's predictors scale prompts (its prompt encoder adds the half pixel).
    let mut coords: Vec<f32> = points
        .iter()
        .flat_map(|p| {
            [
                (p.0 * f64::from(iw) / f64::from(w)) as f32,
                (p.1 * f64::from(ih) / f64::from(h)) as f32,
            ]
        })
        .collect();
    let mut labels = vec![1.0; points.len()];
    if pad {
        coords.extend([0.0, 0.0]);
        labels.push(-1.0);
    }
    let n = labels.len();
    let array = |shape: &[usize], v: Vec<f32>| {
        ArrayD::from_shape_vec(IxDyn(shape), v).expect("the shape fits the values")
    };
    let low = LOW_RES_SIDE as usize;
    let [high_res_0, high_res_1] = embedding
        .high_res
        .unwrap_or_else(|| [ArrayD::zeros(IxDyn(&[0])), ArrayD::zeros(IxDyn(&[0]))]);
    vec![
        embedding.embed,
        high_res_0,
        high_res_1,
        array(&[1, n, 2], coords),
        array(&[1, n], labels),
        ArrayD::zeros(IxDyn(&[1, 1, low, low])),
        array(&[1], vec![0.0]),
        array(&[2], vec![h as f32, w as f32]),
    ]
}

/// Each of `masks` ([1, M, h, w] logits, at low resolution or the frame's) at the frame's
/// `size`, reduced to the region under `point`, highest predicted IoU first; low-resolution
/// masks are first cut to the part of the input the frame took (`inside`).
pub fn masks_by_iou(
    masks: &ArrayD<f32>,
    iou: &ArrayD<f32>,
    size: (u32, u32),
    inside: (u32, u32),
    point: (f64, f64),
) -> Result<Vec<Segmentation>, String> {
    let shape = masks.shape();
    if shape.len() != 4 || shape[0] != 1 || shape[1] == 0 || iou.len() != shape[1] {
        return Err(format!(
            "masks {shape:?} with iou_predictions {:?}: expected [1, M, h, w] and [1, M]",
            iou.shape()
        ));
    }
    let (lh, lw) = (shape[2], shape[3]);
    let low_res = (lh, lw) == (LOW_RES_SIDE as usize, LOW_RES_SIDE as usize);
    let cut = |n: usize, of: u32| {
        if low_res {
            ((n as f64 * f64::from(of) / f64::from(INPUT_SIDE)).ceil() as usize).clamp(1, n)
        } else {
            n
        }
    };
    let all = masks.index_axis(ndarray::Axis(0), 0);
    let mut order: Vec<(usize, f32)> = iou.iter().copied().enumerate().collect();
    order.sort_by(|a, b| b.1.total_cmp(&a.1));
    Ok(order
        .into_iter()
        .map(|(k, score)| {
            let logits = all.index_axis(ndarray::Axis(0), k);
            let logits = logits.slice(ndarray::s![..cut(lh, inside.1), ..cut(lw, inside.0)]);
            let mask = threshold_resized(&logits.into_dyn(), size);
            Segmentation {
                mask: region_at(&mask, point),
                iou: score,
            }
        })
        .collect())
}

/// `logits` ([h, w]) sampled bilinearly at the centres of a `size` frame's pixels, > 0 kept.
fn threshold_resized(logits: &ndarray::ArrayViewD<f32>, size: (u32, u32)) -> Mask {
    let (lh, lw) = (logits.shape()[0], logits.shape()[1]);
    let logits = logits.as_standard_layout();
    let values = logits.as_slice().expect("standard layout is contiguous");
    let (w, h) = (size.0 as usize, size.1 as usize);
    let (across, down) = (taps(lw, w), taps(lh, h));
    let mut mask = Mask::empty(size.0, size.1);
    let mut row = vec![0f32; lw];
    for (v, &(y0, y1, fy)) in down.iter().enumerate() {
        let (top, bottom) = (&values[y0 * lw..][..lw], &values[y1 * lw..][..lw]);
        for ((r, &t), &b) in row.iter_mut().zip(top).zip(bottom) {
            *r = t + (b - t) * fy;
        }
        let out = &mut mask.pixels[v * w..][..w];
        for (o, &(x0, x1, fx)) in out.iter_mut().zip(&across) {
            *o = row[x0] + (row[x1] - row[x0]) * fx > 0.0;
        }
    }
    mask
}

/// The 4-connected region of `mask` that holds `point`, or its largest region when the point
/// falls outside it: one prompt means one object, so stray blobs elsewhere are dropped.
fn region_at(mask: &Mask, point: (f64, f64)) -> Mask {
    let (w, h) = (mask.width as usize, mask.height as usize);
    let regions = grid_components(w, h, Connectivity::Four, |i| mask.pixels[i], |_, _| true);
    let (px, py) = (point.0.round(), point.1.round());
    let under = (px >= 0.0 && py >= 0.0 && (px as usize) < w && (py as usize) < h)
        .then(|| py as usize * w + px as usize)
        .and_then(|at| regions.iter().find(|r| r.contains(&at)));
    let mut kept = Mask::empty(mask.width, mask.height);
    if let Some(region) = under.or_else(|| regions.iter().max_by_key(|r| r.len())) {
        for &i in region {
            kept.pixels[i] = true;
        }
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_masks_come_best_predicted_iou_first_at_the_frames_size() {
        // Two 4×4 low-res masks over an 8×8 frame: the first covers the left half, the second
        // the top-right quarter; the second has the higher predicted IoU.
        let masks = ArrayD::from_shape_fn(IxDyn(&[1, 2, 4, 4]), |i| {
            let (m, y, x) = (i[1], i[2], i[3]);
            let on = if m == 0 { x < 2 } else { x >= 2 && y < 2 };
            if on {
                5.0
            } else {
                -5.0
            }
        });
        let iou = ArrayD::from_shape_vec(IxDyn(&[1, 2]), vec![0.4, 0.9]).unwrap();
        let all = masks_by_iou(&masks, &iou, (8, 8), (1024, 1024), (6.0, 1.0)).unwrap();
        assert_eq!(all.iter().map(|s| s.iou).collect::<Vec<_>>(), [0.9, 0.4]);
        let s = &all[0];
        assert_eq!(s.mask.count(), 16);
        assert!(s.mask.get(7, 0) && s.mask.get(4, 3) && !s.mask.get(3, 0) && !s.mask.get(4, 4));
        // The left half, away from the prompt: its largest (only) region.
        assert_eq!(all[1].mask.count(), 32);
        assert!(all[1].mask.get(0, 7) && !all[1].mask.get(4, 0));
        let wrong = ArrayD::<f32>::zeros(IxDyn(&[1, 3, 4, 4]));
        assert!(masks_by_iou(&wrong, &iou, (8, 8), (1024, 1024), (0.0, 0.0)).is_err());
    }

    #[test]
    fn the_longest_side_keeps_the_aspect_and_its_masks_are_cut_to_the_frame() {
        let frame = RgbImage::from_pixel(640, 480, image::Rgb([200, 10, 10]));
        assert_eq!(Resize::Stretch.inside((640, 480)), (1024, 1024));
        assert_eq!(Resize::LongestSide.inside((640, 480)), (1024, 768));
        let input = Resize::LongestSide.input(&frame);
        assert_eq!(input.shape(), &[1, 3, 1024, 1024]);
        assert!(input[[0, 0, 767, 1023]] > 1.0 && input[[0, 0, 768, 0]] == 0.0);
        // A low-res mask on the top 3/4 (the frame's part of the input): the whole frame.
        let masks = ArrayD::from_shape_fn(IxDyn(&[1, 1, 256, 256]), |i| {
            if i[2] < 192 {
                5.0
            } else {
                -5.0
            }
        });
        let iou = ArrayD::from_shape_vec(IxDyn(&[1, 1]), vec![0.9]).unwrap();
        let cut = &masks_by_iou(&masks, &iou, (640, 480), (1024, 768), (320.0, 470.0)).unwrap()[0];
        assert_eq!(cut.mask.count(), 640 * 480);
        // Read as stretched, the same mask covers only the top 3/4 of the frame.
        let stretched =
            &masks_by_iou(&masks, &iou, (640, 480), (1024, 1024), (320.0, 100.0)).unwrap()[0];
        assert_eq!(stretched.mask.count(), 640 * 360);
    }

    #[test]
    fn only_the_region_under_the_prompt_is_kept() {
        let mut mask = Mask::empty(10, 4);
        for u in [0, 1, 6, 7, 8] {
            for v in 0..4 {
                mask.pixels[v * 10 + u] = true;
            }
        }
        let left = region_at(&mask, (1.0, 2.0));
        assert_eq!(left.count(), 8);
        assert!(left.get(0, 0) && !left.get(7, 0));
        // A prompt off the mask keeps the largest region.
        let largest = region_at(&mask, (4.0, 2.0));
        assert_eq!(largest.count(), 12);
        assert!(largest.get(8, 3));
    }
}
