//! The paper's experiments, one folder each, each a [`Phase`]: what it reads from the
//! configuration, which cells it runs and how, and what it adds to the report. The command line,
//! `all`, `--resume`, `--shard`, the progress bars and `report` go through [`ALL`]; an
//! experiment is its folder plus one line there.

pub mod ablate;
pub mod deploy;
pub mod explore;
pub mod phase;
pub mod safe;
pub mod speed;
pub mod wheeled;
pub mod yardstick;

pub use phase::{Invocation, Phase, PhaseInfo, Ran, Report, require_explored};

/// Every phase, in the order `all` runs them and the report lists them.
pub const ALL: [&dyn Phase; 7] = [
    &explore::Explore,
    &deploy::Deploy,
    &yardstick::Yardstick,
    &speed::Speed,
    &safe::Safe,
    &wheeled::Wheeled,
    &ablate::Ablate,
];

/// The phase named `name` (its subcommand).
pub fn by_name(name: &str) -> Option<&'static dyn Phase> {
    ALL.into_iter().find(|p| p.name() == name)
}
