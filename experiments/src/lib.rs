//! The experiments of the paper as a library, so end-to-end tests drive exactly what the
//! `experiments` binary runs.
//!
//! Layers, each importing only the ones above it:
//! [`analysis`] and [`render`] (statistics, hulls, claims; markdown and plotting) →
//! [`config`] (presets, every phase's section, validation) → [`store`] (the results folder,
//! locks, the cell runner) → [`drive`] (the loop that joins simulator, model and controller) →
//! [`phases`] (one folder per experiment) → [`report`] (REPORT.md over every phase) → [`cli`];
//! [`bench`] measures the phases' hot paths.

pub mod analysis;
pub mod bench;
pub mod cli;
pub mod config;
pub mod drive;
pub mod phases;
pub mod render;
pub mod report;
pub mod store;
