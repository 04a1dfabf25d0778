//! Presentation: markdown tables and SVG figures.

pub mod markdown;
pub mod plot;
