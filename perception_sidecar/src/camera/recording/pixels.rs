//! A recorded image's pixels, as either format stores them: raw rows (`sensor_msgs/Image`,
//! with its encoding and row stride) or PNG (a ROS 2 `sensor_msgs/CompressedImage`:
//! `"rgb8; png compressed bgr8"` for colour, `"16UC1; compressedDepth png"` for depth, whose
//! PNG follows a 12-byte header). Colour comes out RGB, depth as the recorded Z16 counts.

use image::{ImageBuffer, ImageFormat, RgbImage};
use osil_shared::frame::DepthImage;

use super::Parsed;

/// A `sensor_msgs/Image`'s fields.
pub struct RawImage<'a> {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// `rgb8`, `bgr8`, `mono16`, …
    pub encoding: String,
    /// Whether 16-bit values are big endian.
    pub big_endian: bool,
    /// Bytes per row.
    pub step: usize,
    /// The rows.
    pub pixels: &'a [u8],
}

impl RawImage<'_> {
    /// Each row's first `bpp × width` bytes, checked against the stride and the data's size.
    fn rows(&self, bpp: usize) -> Parsed<impl Iterator<Item = &[u8]>> {
        let row = self.width as usize * bpp;
        if self.step < row || self.pixels.len() < self.step * self.height as usize {
            return Err(format!(
                "{}×{} {} image with step {} holds only {} bytes",
                self.width,
                self.height,
                self.encoding,
                self.step,
                self.pixels.len()
            ));
        }
        Ok(self
            .pixels
            .chunks(self.step.max(1))
            .take(self.height as usize)
            .map(move |r| &r[..row]))
    }
}

/// A raw colour image as RGB (`rgb8`, `bgr8`, `rgba8`, `bgra8`).
pub fn colour_from_raw(raw: &RawImage<'_>) -> Parsed<RgbImage> {
    let (bpp, bgr) = match raw.encoding.as_str() {
        "rgb8" => (3, false),
        "bgr8" => (3, true),
        "rgba8" => (4, false),
        "bgra8" => (4, true),
        other => {
            return Err(format!(
                "colour encoding {other:?} is not read (rgb8, bgr8, rgba8, bgra8)"
            ))
        }
    };
    let mut out = Vec::with_capacity(raw.width as usize * raw.height as usize * 3);
    for row in raw.rows(bpp)? {
        for p in row.chunks_exact(bpp) {
            out.extend_from_slice(&if bgr {
                [p[2], p[1], p[0]]
            } else {
                [p[0], p[1], p[2]]
            });
        }
    }
    Ok(RgbImage::from_raw(raw.width, raw.height, out).expect("sized above"))
}

/// A raw depth image (`mono16`, `16UC1`, `z16`) as its counts.
pub fn depth_from_raw(raw: &RawImage<'_>) -> Parsed<DepthImage> {
    if !matches!(raw.encoding.as_str(), "mono16" | "16UC1" | "z16") {
        return Err(format!(
            "depth encoding {:?} is not read (mono16, 16UC1, z16)",
            raw.encoding
        ));
    }
    let mut out = Vec::with_capacity(raw.width as usize * raw.height as usize);
    for row in raw.rows(2)? {
        out.extend(row.chunks_exact(2).map(|b| {
            if raw.big_endian {
                u16::from_be_bytes([b[0], b[1]])
            } else {
                u16::from_le_bytes([b[0], b[1]])
            }
        }));
    }
    Ok(ImageBuffer::from_raw(raw.width, raw.height, out).expect("sized above"))
}

/// The PNG in a compressed image of `format`, the 12-byte depth header skipped.
fn png<'a>(format: &str, data: &'a [u8]) -> Parsed<&'a [u8]> {
    const MAGIC: &[u8] = b"\x89PNG";
    if !format.contains("png") {
        return Err(format!(
            "compressed image format {format:?} is not read (PNG only)"
        ));
    }
    [data, data.get(12..).unwrap_or_default()]
        .into_iter()
        .find(|d| d.starts_with(MAGIC))
        .ok_or_else(|| format!("its {format:?} data holds no PNG"))
}

/// A compressed colour image of `format` as RGB.
pub fn colour_from_png(format: &str, data: &[u8]) -> Parsed<RgbImage> {
    let decoded = image::load_from_memory_with_format(png(format, data)?, ImageFormat::Png)
        .map_err(|e| format!("its PNG does not decode: {e}"))?;
    Ok(decoded.to_rgb8())
}

/// A compressed depth image of `format` as its counts (a 16-bit greyscale PNG).
pub fn depth_from_png(format: &str, data: &[u8]) -> Parsed<DepthImage> {
    let decoded = image::load_from_memory_with_format(png(format, data)?, ImageFormat::Png)
        .map_err(|e| format!("its PNG does not decode: {e}"))?;
    match decoded {
        image::DynamicImage::ImageLuma16(depth) => Ok(depth),
        other => Err(format!(
            "its depth PNG is {:?}, not 16-bit greyscale",
            other.color()
        )),
    }
}
