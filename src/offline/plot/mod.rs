//! PNG figures: the shared style (`style`: the embedded font and the
//! palette) and the figures of a run ([`run_figures`]) and of a sweep ([`sweep_figures`]),
//! each drawn with the shared style and neither using the other.

mod canvas;
mod png_file;
pub mod run_figures;
mod style;
pub mod sweep_figures;
