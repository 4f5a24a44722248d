//! The one font every Shoal figure is drawn with: DejaVu Sans, bundled in
//! `orchestrator/assets/` and registered with plotters' pure-Rust text path (its `ttf` feature,
//! which needs the system's fontconfig and freetype, is off).

use std::sync::OnceLock;

use plotters::prelude::*;
use plotters::style::FontStyle;

/// The family name every figure asks plotters for.
pub const FAMILY: &str = "sans-serif";
const FILE: &str = "DejaVuSans.ttf";
static BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// The bundled font could not be used.
#[derive(Debug, Clone, thiserror::Error)]
#[error("the bundled font {FILE}: {0}")]
pub struct FontError(String);

/// Register the bundled font once, and check that it lays out the symbols the figures use.
pub fn ensure() -> Result<(), FontError> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font(FAMILY, FontStyle::Normal, BYTES)
                .map_err(|_| "not a TrueType/OpenType font".to_string())?;
            FontDesc::new(FontFamily::Name(FAMILY), 16.0, FontStyle::Normal)
                .box_size("λ̂ ‖Ŵ‖ τ_X (m)")
                .map(|_| ())
                .map_err(|e| e.to_string())
        })
        .clone()
        .map_err(FontError)
}
