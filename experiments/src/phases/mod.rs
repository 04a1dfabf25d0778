//! The paper's experiments, one folder each.

pub mod ablate;
pub mod deploy;
pub mod explore;
pub mod safe;
pub mod speed;
pub mod wheeled;
pub mod yardstick;
