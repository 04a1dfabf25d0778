//! The experiments of the paper as a library, so end-to-end tests drive exactly what the
//! `experiments` binary runs: Q1 active exploration ([`explore`]), Q2 direct deployment
//! ([`deploy`]), their presets ([`config`]), the results folder ([`store`]), the 5-D hull of
//! Fig. volume ([`hull`]), the figures and REPORT.md ([`figures`], [`report`]) and `bench`.

pub mod ablate;
pub mod bench;
pub mod cli;
pub mod config;
pub mod deploy;
pub mod diagnose;
pub mod driver;
pub mod explore;
pub mod figures;
pub mod hull;
pub mod identify;
pub mod lock;
pub mod markdown;
pub mod report;
pub mod roofline;
pub mod safe;
pub mod scripted;
pub mod speed;
pub mod stats;
pub mod store;
pub mod units;
pub mod wheeled;
pub mod yardstick;
