//! Rendering figures to PNG in memory, with the shipped font.

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

/// DejaVu Sans cut down to the characters the figures use (see
/// `crates/gsr-report/assets/README.md`).
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans-subset.ttf");

/// The font family every figure uses.
pub const FAMILY: &str = "sans-serif";

/// Something went wrong while drawing a figure.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// plotters reported an error.
    #[error("drawing {figure}: {reason}")]
    Draw {
        /// The figure's file name.
        figure: String,
        /// What plotters said.
        reason: String,
    },
    /// The input cannot be drawn.
    #[error("{0}")]
    Input(String),
}

/// One rendered figure.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// File name (`*.png`).
    pub name: String,
    /// What it shows, one sentence (the page's caption and the image's alt text).
    pub caption: String,
    /// PNG bytes.
    pub png: Vec<u8>,
}

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        for style in [FontStyle::Normal, FontStyle::Bold] {
            // The bytes are part of the binary and checked by a test.
            plotters::style::register_font(FAMILY, style, FONT)
                .unwrap_or_else(|_| panic!("the shipped font is a valid TTF"));
        }
    });
}

/// Draws a `width x height` figure on a white background with `draw` and
/// encodes it as PNG.
pub fn render(
    name: &str,
    caption: &str,
    (width, height): (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), String>,
) -> Result<Figure, ReportError> {
    register_font();
    let fail = |reason: String| ReportError::Draw {
        figure: name.to_string(),
        reason,
    };
    let mut rgb = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(e.to_string()))?;
        draw(&root).map_err(fail)?;
        root.present().map_err(|e| fail(e.to_string()))?;
    }
    let mut png = Vec::new();
    {
        let mut encoder = png::Encoder::new(&mut png, width, height);
        encoder.set_color(png::ColorType::Rgb);
        encoder.set_depth(png::BitDepth::Eight);
        let mut writer = encoder.write_header().map_err(|e| fail(e.to_string()))?;
        writer
            .write_image_data(&rgb)
            .map_err(|e| fail(e.to_string()))?;
    }
    Ok(Figure {
        name: name.to_string(),
        caption: caption.to_string(),
        png,
    })
}

/// A text style of the shipped font.
pub fn text(size: u32) -> TextStyle<'static> {
    (FAMILY, size).into_font().color(&BLACK)
}

/// Turns any displayable plotters error into the `String` [`render`] expects.
pub fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}
