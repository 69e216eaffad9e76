//! RGB-D frames and masks on disk: `<stem>.color.png` (8-bit RGB), `<stem>.depth.png`
//! (16-bit, aligned to colour, 0 = no reading), `<stem>.mask.png` (8-bit, non-zero = object).

use std::path::{Path, PathBuf};

use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, GrayImage, ImageBuffer, ImageEncoder, Luma, RgbImage};

use crate::file_error::FileError;

/// 16-bit depth image in sensor units.
pub type DepthImage = ImageBuffer<Luma<u16>, Vec<u16>>;

/// A colour image with the depth image aligned to it.
#[derive(Debug, Clone)]
pub struct RgbdFrame {
    /// 8-bit RGB.
    pub color: RgbImage,
    /// Depth in sensor units (× `depth_scale` = metres), 0 = no reading.
    pub depth: DepthImage,
}

/// An object mask whose pixels come this close to the image border (pixels) is cut off by it.
pub const CUT_OFF_MARGIN_PX: u32 = 2;

/// A binary object mask.
#[derive(Debug, Clone, PartialEq)]
pub struct Mask {
    /// Width (pixels).
    pub width: u32,
    /// Height (pixels).
    pub height: u32,
    /// Row-major, true = object.
    pub pixels: Vec<bool>,
}

impl Mask {
    /// An all-false mask.
    pub fn empty(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            pixels: vec![false; (width * height) as usize],
        }
    }

    /// Whether pixel (u, v) is object.
    pub fn get(&self, u: u32, v: u32) -> bool {
        self.pixels[(v * self.width + u) as usize]
    }

    /// Whether the image border cuts the object off: an object pixel lies within
    /// [`CUT_OFF_MARGIN_PX`] of it.
    pub fn is_cut_off(&self) -> bool {
        self.touches_border(CUT_OFF_MARGIN_PX)
    }

    /// Whether an object pixel lies within `margin` pixels of the image border.
    pub fn touches_border(&self, margin: u32) -> bool {
        let (w, h) = (self.width, self.height);
        (0..h).any(|v| {
            let edge_row = v < margin || v + margin >= h;
            (0..w)
                .filter(|&u| edge_row || u < margin || u + margin >= w)
                .any(|u| self.get(u, v))
        })
    }

    /// Number of object pixels.
    pub fn count(&self) -> usize {
        self.pixels.iter().filter(|&&p| p).count()
    }

    /// Intersection over union with `other` (of the same size); 0 when both are empty.
    pub fn iou(&self, other: &Mask) -> f64 {
        let (mut both, mut either) = (0usize, 0usize);
        for (&a, &b) in self.pixels.iter().zip(&other.pixels) {
            both += usize::from(a && b);
            either += usize::from(a || b);
        }
        both as f64 / either.max(1) as f64
    }

    /// Writes the mask as an 8-bit PNG (255 = object).
    pub fn save(&self, path: &Path) -> Result<(), FileError> {
        let img = GrayImage::from_fn(self.width, self.height, |u, v| {
            Luma([if self.get(u, v) { 255 } else { 0 }])
        });
        img.save(path)
            .map_err(|e| FileError::new(path, format!("cannot write: {e}")))
    }
}

/// Writes `bytes` (samples in native byte order, as `image` takes them) as a PNG of `size`
/// with fast compression and one fixed filter (the encoder's adaptive filtering costs more
/// than the compression itself and saves little on camera images).
fn write_png(
    path: &Path,
    bytes: &[u8],
    (width, height): (u32, u32),
    color: ExtendedColorType,
) -> Result<(), FileError> {
    let cannot = |e: &dyn std::fmt::Display| FileError::new(path, format!("cannot write: {e}"));
    let file = std::fs::File::create(path).map_err(|e| cannot(&e))?;
    let encoder = PngEncoder::new_with_quality(
        std::io::BufWriter::new(file),
        CompressionType::Fast,
        FilterType::Paeth,
    );
    encoder
        .write_image(bytes, width, height, color)
        .map_err(|e| cannot(&e))
}

fn open(path: &Path) -> Result<image::DynamicImage, FileError> {
    if !path.exists() {
        return Err(FileError::new(path, "no such file"));
    }
    image::open(path).map_err(|e| FileError::new(path, format!("not a readable PNG: {e}")))
}

/// `<stem>.color.png` and `<stem>.depth.png`.
pub fn stem_paths(stem: &Path) -> (PathBuf, PathBuf) {
    let s = stem.as_os_str().to_string_lossy();
    (
        PathBuf::from(format!("{s}.color.png")),
        PathBuf::from(format!("{s}.depth.png")),
    )
}

impl RgbdFrame {
    /// Loads `<stem>.color.png` + `<stem>.depth.png`, checking formats and sizes.
    pub fn load(stem: &Path) -> Result<Self, FileError> {
        let (color_path, depth_path) = stem_paths(stem);
        let color = open(&color_path)?.to_rgb8();
        let depth = match open(&depth_path)? {
            image::DynamicImage::ImageLuma16(d) => d,
            other => {
                return Err(FileError::new(
                    &depth_path,
                    format!(
                        "depth must be 16-bit single-channel, found {:?}",
                        other.color()
                    ),
                ))
            }
        };
        if color.dimensions() != depth.dimensions() {
            return Err(FileError::new(
                &depth_path,
                format!(
                    "size {:?} differs from the colour image's {:?}",
                    depth.dimensions(),
                    color.dimensions()
                ),
            ));
        }
        Ok(Self { color, depth })
    }

    /// Writes the frame as `<stem>.color.png` + `<stem>.depth.png`, with fast compression: a
    /// recorder keeps up with the camera (30 frames a second) on one core.
    pub fn save(&self, stem: &Path) -> Result<(), FileError> {
        let (c, d) = stem_paths(stem);
        write_png(
            &c,
            self.color.as_raw(),
            self.dimensions(),
            ExtendedColorType::Rgb8,
        )?;
        let depth_bytes: &[u8] = bytemuck::cast_slice(self.depth.as_raw());
        write_png(&d, depth_bytes, self.dimensions(), ExtendedColorType::L16)
    }

    /// Image width and height.
    pub fn dimensions(&self) -> (u32, u32) {
        self.color.dimensions()
    }
}

/// Loads an 8-bit mask and checks it matches the frame's size and is not empty.
pub fn load_mask(path: &Path, width: u32, height: u32) -> Result<Mask, FileError> {
    let img = open(path)?.to_luma8();
    if img.dimensions() != (width, height) {
        return Err(FileError::new(
            path,
            format!(
                "mask size {:?} differs from the frame's {:?}",
                img.dimensions(),
                (width, height)
            ),
        ));
    }
    let mask = Mask {
        width,
        height,
        pixels: img.pixels().map(|p| p[0] != 0).collect(),
    };
    if mask.count() == 0 {
        return Err(FileError::new(path, "the mask is empty"));
    }
    Ok(mask)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_counts_the_overlap_over_the_union() {
        let mut a = Mask::empty(4, 1);
        let mut b = Mask::empty(4, 1);
        a.pixels[..3].fill(true);
        b.pixels[1..].fill(true);
        assert_eq!(a.iou(&b), 0.5);
        assert_eq!(Mask::empty(4, 1).iou(&Mask::empty(4, 1)), 0.0);
    }

    #[test]
    fn a_saved_frame_loads_back_pixel_for_pixel() {
        let (w, h) = (37, 23);
        let color = RgbImage::from_fn(w, h, |u, v| image::Rgb([u as u8, v as u8, (u * v) as u8]));
        // Depths across the 16-bit range: both bytes of every sample matter.
        let depth = DepthImage::from_fn(w, h, |u, v| Luma([(u * 1733 + v * 2851) as u16 ^ 0xA5C3]));
        let frame = RgbdFrame { color, depth };
        let dir = std::env::temp_dir().join(format!("osil-frame-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        frame.save(&dir.join("0")).unwrap();
        let back = RgbdFrame::load(&dir.join("0")).unwrap();
        assert_eq!(back.color, frame.color);
        assert_eq!(back.depth, frame.depth);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
