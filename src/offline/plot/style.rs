//! The style every figure shares: the embedded font and the palette.
//!
//! Nothing enters but an index into the palette; what leaves is the font's
//! family name (registered once per process by [`register_embedded_font`]) and
//! colours, used by [`super::run_figures`] and [`super::sweep_figures`] alike. The axis ranges
//! stay with their figures: a run's and a sweep's pad their data differently.
//!
//! The text font (DejaVu Sans, `assets/fonts/`, Bitstream Vera licence) is
//! embedded, so no system font is needed at run time.

use std::sync::OnceLock;

use plotters::style::{register_font, FontStyle, RGBColor};

/// DejaVu Sans, embedded so that plotting does not depend on system fonts.
pub(crate) const FONT_TTF: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");
/// The family name the charts ask for.
pub(crate) const FONT: &str = "sans-serif";

/// Tableau 10: distinct on screen and in greyscale print.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// The `i`-th colour of the palette, cycling.
pub(crate) fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// Registers the embedded font once per process (also from the study's worker threads).
pub(crate) fn register_embedded_font() -> Result<(), String> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        register_font(FONT, FontStyle::Normal, FONT_TTF)
            .map_err(|_| "the embedded DejaVu Sans font could not be parsed".to_owned())
    })
    .clone()
}
