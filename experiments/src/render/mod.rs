//! Presentation: markdown tables and SVG figures.

pub mod figures;
pub mod markdown;
