//! A claim of the paper and what a run says about it: the type every phase produces and the
//! report lists.

use crate::analysis::stats::{Verdict, wilson};
use serde::{Deserialize, Serialize};

/// One set-up check's verdict (a gate: a scripted or oracle run showing that the set-up can
/// show the effect a claim is about; a failed gate makes the claim "not testable").
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GateCheck {
    /// Its name in the report (`a`, `b`, … of Q3; `oracle` of Q4).
    pub gate: String,
    /// What it checks.
    pub what: String,
    /// What was measured.
    pub measured: String,
    /// What it had to reach.
    pub bound: String,
    /// Whether it held (None: not run yet).
    pub passed: Option<bool>,
}

/// A claim of the paper and what this run says about it.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Claim {
    /// Experiment (Q1, Q2, …).
    pub experiment: String,
    /// The paper's claim.
    pub claim: String,
    /// Our numbers.
    pub ours: String,
    /// The test or interval that decides it.
    pub statistics: String,
    /// Supported, contradicted, inconclusive, or not evaluated (cells missing).
    pub verdict: Verdict,
}

impl Claim {
    /// A claim with what this run says about it.
    pub fn new(experiment: &str, claim: &str, ours: String, statistics: String, verdict: Verdict) -> Claim {
        Claim {
            experiment: experiment.into(),
            claim: claim.into(),
            ours,
            statistics,
            verdict,
        }
    }

    /// A claim whose cells are missing.
    pub fn missing(experiment: &str, claim: &str, what: &str) -> Claim {
        Claim {
            experiment: experiment.into(),
            claim: claim.into(),
            ours: what.into(),
            statistics: "–".into(),
            verdict: Verdict::NotEvaluated,
        }
    }
}

/// "k/n (lo–hi)": a rate with its Wilson interval.
pub fn rate(k: usize, n: usize) -> String {
    let (lo, hi) = wilson(k, n);
    format!("{k}/{n} ({lo:.2}–{hi:.2})")
}

/// Several verdicts that must all hold: supported if every one is, contradicted if any is.
pub fn all_of(vs: &[Verdict]) -> Verdict {
    if vs.contains(&Verdict::NotEvaluated) {
        Verdict::NotEvaluated
    } else if vs.contains(&Verdict::NotTestable) {
        Verdict::NotTestable
    } else if vs.contains(&Verdict::Contradicted) {
        Verdict::Contradicted
    } else if vs.iter().all(|v| *v == Verdict::Supported) {
        Verdict::Supported
    } else {
        Verdict::Inconclusive
    }
}
