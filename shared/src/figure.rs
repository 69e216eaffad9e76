//! What every figure both processes draw needs: the font, registered once from the bundled
//! DejaVu Sans (no system fonts are assumed).

use std::sync::Once;

use plotters::style::FontStyle;

static FONT: Once = Once::new();

/// Registers DejaVu Sans as plotters' "sans-serif" (idempotent).
pub fn register_font() {
    FONT.call_once(|| {
        let _ = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        );
    });
}
