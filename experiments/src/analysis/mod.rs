//! Computations on results that know no experiment: statistics and verdicts, convex hulls.

pub mod claims;
pub mod hull;
pub mod stats;
