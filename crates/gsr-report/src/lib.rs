//! # gsr-report: what GSR did, in pictures
//!
//! The paper explains GSR through figures: every demo's frames coloured by
//! weight (Fig. 5), the weight distribution as beta changes (Fig. 6), and
//! choosing alpha by looking at the edges it makes. This crate draws those
//! figures as PNGs (plotters, with a font shipped in the repository, so no
//! system font libraries are needed) and assembles a self-contained HTML page
//! (figures embedded, no network access).
//!
//! * [`canvas`]: PNG rendering and the shipped font.
//! * [`colors`]: the blue-white-red weight scale.
//! * [`figures`]: each kind of figure.
//! * [`analysis`]: the numbers behind the graph views (edge lengths,
//!   degrees, suspicious edges, per-group weights).
//! * [`html`]: the page builder.
//! * [`pictures`]: camera frames of suspicious edges and keyframes.
//! * [`gsr_page`]: the report of one GSR run.

pub mod analysis;
pub mod canvas;
pub mod colors;
pub mod figures;
pub mod gsr_page;
pub mod html;
pub mod pictures;
pub mod study_figures;

pub use crate::canvas::{Figure, ReportError};
pub use crate::gsr_page::{GsrPageInput, Rendered, gsr_page};
pub use crate::pictures::{FrameImage, FrameImages};
