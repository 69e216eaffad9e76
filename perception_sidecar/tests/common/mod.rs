//! What the integration tests share: canned answers in the shape Gemini gives them.

use base64::Engine;

/// A segmentation answer in Gemini's shape: one object `label` in `box_2d` (y0, x0, y1, x1 on
/// the 0–1000 scale) with an all-white 8×8 mask as a base64 PNG, fenced as JSON.
pub fn segmentation_answer(box_2d: [u32; 4], label: &str) -> String {
    let img = image::GrayImage::from_pixel(8, 8, image::Luma([255]));
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    let [y0, x0, y1, x1] = box_2d;
    format!(
        "```json\n[{{\"box_2d\": [{y0}, {x0}, {y1}, {x1}], \"mask\": \"data:image/png;base64,{}\", \"label\": \"{label}\"}}]\n```",
        base64::engine::general_purpose::STANDARD.encode(png)
    )
}
