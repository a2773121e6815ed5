//! Plot set-up shared by every plot Tandem draws.
use plotters::style::FontStyle;
use std::sync::OnceLock;

/// DejaVu Sans from Debian's `fonts-dejavu-core`.
pub const FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// Registers DejaVu Sans as plotters' "sans-serif" (the ab_glyph backend has
/// no system font lookup). Idempotent: the font is read once per process.
pub fn register_font() -> Result<(), String> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        let bytes = std::fs::read(FONT).map_err(|e| format!("{FONT}: {e} (install fonts-dejavu-core)"))?;
        plotters::style::register_font("sans-serif", FontStyle::Normal, Box::leak(bytes.into_boxed_slice()))
            .map_err(|_| format!("{FONT}: not a usable font"))
    })
    .clone()
}
