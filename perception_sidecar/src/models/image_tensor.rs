//! A colour frame as a model's input tensor: resized bilinearly straight into a normalised
//! [1, 3, H, W] `f32` array, with no intermediate image (the SAM2 input alone is 3.1 M values
//! per frame, so this is most of the pre-processing time).

use image::RgbImage;
use ndarray::{Array4, ArrayD};

/// Per-channel normalisation after scaling to [0, 1]: `(x − mean) / std`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Normalisation {
    /// Channel means.
    pub mean: [f32; 3],
    /// Channel standard deviations.
    pub std: [f32; 3],
}

/// ImageNet statistics, which DINOv2 and SAM2 are both trained with.
pub const IMAGENET: Normalisation = Normalisation {
    mean: [0.485, 0.456, 0.406],
    std: [0.229, 0.224, 0.225],
};

/// Source index pairs and weights of a bilinear resize along one axis (pixel centres
/// aligned, as `align_corners = false`).
pub(super) fn taps(from: usize, to: usize) -> Vec<(usize, usize, f32)> {
    let scale = from as f64 / to.max(1) as f64;
    let last = from.saturating_sub(1);
    (0..to)
        .map(|i| {
            let x = ((i as f64 + 0.5) * scale - 0.5).clamp(0.0, last as f64);
            let x0 = x.floor() as usize;
            (x0, (x0 + 1).min(last), (x - x0 as f64) as f32)
        })
        .collect()
}

/// `frame` resized to `width` × `height` and normalised: a [1, 3, height, width] tensor.
/// Separable: the source rows are resized across and normalised once (the normalisation is
/// affine, so it commutes with interpolation), then output rows are blends of two of them.
pub fn image_tensor(
    frame: &RgbImage,
    width: u32,
    height: u32,
    norm: &Normalisation,
) -> ArrayD<f32> {
    let (fw, fh) = (frame.width() as usize, frame.height() as usize);
    let (w, h) = (width as usize, height as usize);
    let across = taps(fw, w);
    let down = taps(fh, h);
    let raw = frame.as_raw();
    let scale: [f32; 3] = std::array::from_fn(|c| 1.0 / (255.0 * norm.std[c]));
    let offset: [f32; 3] = std::array::from_fn(|c| norm.mean[c] / norm.std[c]);
    let mut needed = vec![false; fh];
    for &(y0, y1, _) in &down {
        needed[y0] = true;
        needed[y1] = true;
    }
    // Resized source rows, channel-planar: [c][source row][x].
    let mut rows = vec![0f32; 3 * fh * w];
    for (sy, _) in needed.iter().enumerate().filter(|(_, &n)| n) {
        let row = &raw[sy * fw * 3..][..fw * 3];
        for c in 0..3 {
            let out = &mut rows[(c * fh + sy) * w..][..w];
            for (o, &(x0, x1, fx)) in out.iter_mut().zip(&across) {
                let (a, b) = (f32::from(row[x0 * 3 + c]), f32::from(row[x1 * 3 + c]));
                *o = (a + (b - a) * fx) * scale[c] - offset[c];
            }
        }
    }
    let mut out = Array4::<f32>::zeros((1, 3, h, w));
    let data = out.as_slice_mut().expect("a new array is contiguous");
    for c in 0..3 {
        for (y, &(y0, y1, fy)) in down.iter().enumerate() {
            let top = &rows[(c * fh + y0) * w..][..w];
            let bottom = &rows[(c * fh + y1) * w..][..w];
            let dst = &mut data[(c * h + y) * w..][..w];
            for ((d, &t), &b) in dst.iter_mut().zip(top).zip(bottom) {
                *d = t + (b - t) * fy;
            }
        }
    }
    out.into_dyn()
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;

    #[test]
    fn a_resized_frame_keeps_its_colours_and_normalises_them() {
        // Left half red, right half blue, 8×4 → 4×2.
        let frame = RgbImage::from_fn(8, 4, |u, _| {
            if u < 4 {
                Rgb([255, 0, 0])
            } else {
                Rgb([0, 0, 255])
            }
        });
        let unit = Normalisation {
            mean: [0.0; 3],
            std: [1.0; 3],
        };
        let t = image_tensor(&frame, 4, 2, &unit);
        assert_eq!(t.shape(), &[1, 3, 2, 4]);
        assert_eq!(t[[0, 0, 1, 0]], 1.0);
        assert_eq!(t[[0, 2, 0, 3]], 1.0);
        assert_eq!(t[[0, 0, 0, 3]], 0.0);
        let n = image_tensor(&frame, 4, 2, &IMAGENET);
        assert!((n[[0, 0, 0, 0]] - (1.0 - 0.485) / 0.229).abs() < 1e-5);
        assert!((n[[0, 1, 0, 0]] - (-0.456 / 0.224)).abs() < 1e-5);
    }
}
