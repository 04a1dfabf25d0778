//! `REPORT.md`, `summary.json`, the figures and tables from whatever cells a results folder
//! holds: every phase of [`phases::ALL`] adds its part in order, then the analyses that read
//! several phases — the Units section ([`units`]) and the reasons behind the claims the data
//! do not support ([`diagnose`]).

pub mod diagnose;
pub mod units;

use crate::analysis::claims::Claim;
use crate::analysis::stats::Verdict;
use crate::config::ExperimentConfig;
use crate::phases::deploy::report::{Collected, Deployments};
use crate::phases::explore::report::Explorations;
use crate::phases::phase::Report;
use crate::phases::safe::SafeFound;
use crate::phases::wheeled::DomainSummary;
use crate::phases::yardstick::CellScores;
use crate::phases::{self};
use crate::store::{Store, read_json, write_bytes, write_json};
use anyhow::Result;
use std::fmt::Write as _;

/// Writes the figures, `summary.json`, the phases' tables and `REPORT.md` from what exists;
/// returns the claims.
///
/// # Errors
/// Unreadable cells or unwritable files.
pub fn write(cfg: &ExperimentConfig, store: &Store) -> Result<Vec<Claim>> {
    let mut r = Report::new(cfg, store);
    for p in phases::ALL {
        p.report(&mut r)?;
    }
    let explored = r.get::<Explorations>().map_or(&[][..], |e| &e.cells);
    let safe = r.get::<SafeFound>();
    let mut body = r.sections.concat();
    body += &units::write(cfg, store, explored, safe.and_then(|s| s.mechanism.as_ref()))?;
    let deployed = r.get::<Deployments>();
    let collected = Collected {
        explored,
        trials: deployed.map_or(&[][..], |d| &d.trials),
    };
    body += &diagnose::markdown(
        cfg,
        &collected,
        deployed.map_or(&[][..], |d| &d.per_seed),
        r.get::<Vec<CellScores>>().map_or(&[][..], |y| y),
        &r.claims,
        safe.map_or(&[][..], |s| &s.trials[..]),
        r.get::<Vec<DomainSummary>>().map_or(&[][..], |w| w),
    )?;
    let mut summary = r.summary.clone();
    summary.insert("config_hash".into(), cfg.hash().into());
    summary.insert("claims".into(), serde_json::to_value(&r.claims)?);
    summary.insert("missing".into(), serde_json::to_value(&r.missing)?);
    write_json(
        &store.root.join("summary.json"),
        &serde_json::Value::Object(summary),
    )?;
    let text = markdown(&r, &body);
    write_bytes(&store.root.join("REPORT.md"), text.as_bytes())?;
    Ok(r.claims)
}

/// "2nd", "3rd", "11th", "21st": the English ordinal of `k`.
pub fn ordinal(k: usize) -> String {
    let suffix = match (k % 10, k % 100) {
        (_, 11..=13) => "th",
        (1, _) => "st",
        (2, _) => "nd",
        (3, _) => "rd",
        _ => "th",
    };
    format!("{k}{suffix}")
}

/// The header's seeds: "seed 0" for one; for several, every one, and which phases pool them
/// (the exploration and deployment cells; every other phase runs on the first).
fn seeds_named(seeds: &[u64]) -> String {
    match seeds {
        [one] => format!("seed {one}"),
        [rest @ .., last] => {
            let rest: Vec<String> = rest.iter().map(u64::to_string).collect();
            format!(
                "seeds {} and {last} (exploration and deployment pooled over them; every other phase on seed {})",
                rest.join(", "),
                seeds[0]
            )
        }
        [] => "no seed".to_string(),
    }
}

/// Wall times of the invocations that wrote `timing*.json`.
fn timings(store: &Store) -> Vec<(String, serde_json::Value)> {
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir(&store.root) {
        let mut names: Vec<String> = rd
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with("timing") && n.ends_with(".json"))
            .collect();
        names.sort();
        for n in names {
            if let Ok(Some(v)) = read_json::<serde_json::Value>(&store.root.join(&n)) {
                out.push((n, v));
            }
        }
    }
    out
}

fn verdict(v: Verdict) -> String {
    match v {
        Verdict::NotEvaluated => v.label().to_string(),
        _ => format!("**{}**", v.label()),
    }
}

/// REPORT.md: the header, every claim, the phases' sections and the analyses (`body`), the
/// figures, the missing cells and where the data is.
fn markdown(r: &Report, body: &str) -> String {
    let (cfg, store, claims, missing, figs) = (r.cfg, r.store, &r.claims, &r.missing, &r.figures);
    let mut m = String::new();
    let _ = writeln!(m, "# Reproduction report\n");
    let _ = writeln!(
        m,
        "Preset `{}`, {}, config hash `{}` (the full configuration is in `config.json`). Vehicle `{}`; \
         {} exploration iterations of {} s, K = {} (explore) / {} (deploy); every {} model deployed.\n",
        cfg.preset,
        seeds_named(&cfg.seeds),
        cfg.hash(),
        cfg.vehicle,
        cfg.explore.iterations,
        cfg.explore.episode_seconds,
        cfg.explore.samples,
        cfg.deploy.samples,
        match cfg.deploy.every {
            1 => "".to_string(),
            k => ordinal(k),
        }
    );
    let t = timings(store);
    if !t.is_empty() {
        let _ = writeln!(m, "Wall time of the invocations that wrote this folder:\n");
        for (name, v) in &t {
            let parts: Vec<String> = v
                .as_object()
                .map(|o| {
                    o.iter()
                        .filter_map(|(k, x)| x.as_f64().map(|f| format!("{k} {f:.0} s")))
                        .collect()
                })
                .unwrap_or_default();
            let _ = writeln!(m, "- `{name}`: {}", parts.join(", "));
        }
        let _ = writeln!(m);
    }
    let _ = writeln!(m, "## The paper's claims\n");
    let _ = writeln!(
        m,
        "| Exp. | Paper's claim | This run | Statistics | Verdict |\n|---|---|---|---|---|"
    );
    // A `|` inside a cell (|β|) would end it: escaped.
    let cell = |t: &str| t.replace('|', "\\|");
    for c in claims {
        let _ = writeln!(
            m,
            "| {} | {} | {} | {} | {} |",
            c.experiment,
            cell(&c.claim),
            cell(&c.ours),
            cell(&c.statistics),
            verdict(c.verdict)
        );
    }
    let count = |v: Verdict| claims.iter().filter(|c| c.verdict == v).count();
    let evaluated = claims.len() - count(Verdict::NotEvaluated);
    let _ = writeln!(
        m,
        "\nOf {evaluated} evaluated claims, {} are supported, {} contradicted, {} inconclusive (the data cannot \
         decide them at this scale) and {} not testable (a gate run showed the set-up cannot show the effect). Rates carry Wilson 95 % intervals; \"A more than B\" is decided by one-sided \
         Fisher exact tests at p < 0.05 (supported if A > B is significant, contradicted if B > A is); Q1's \
         orderings by the Student-t 95 % interval of the mean log ratio over seeds (one seed gives no interval).",
        count(Verdict::Supported),
        count(Verdict::Contradicted),
        count(Verdict::Inconclusive),
        count(Verdict::NotTestable)
    );
    if cfg.preset != "paper" {
        let _ = writeln!(
            m,
            "This is the `{}` preset: far fewer iterations and samples than the paper, so the verdicts say what this \
             small run shows, not what the paper's scale would show.",
            cfg.preset
        );
    }
    m.push_str(body);
    if !figs.is_empty() {
        let _ = writeln!(m, "\n## Figures\n");
        for (f, caption) in figs {
            let _ = writeln!(m, "- [{caption}](figures/{f})");
        }
    }
    if !missing.is_empty() {
        let _ = writeln!(
            m,
            "\n## Missing cells\n\nThese cells were not found; claims that need them are not evaluated.\n"
        );
        for x in missing {
            let _ = writeln!(m, "- {x}");
        }
    }
    let _ = writeln!(
        m,
        "\n## Data\n\n`explore/seed_S/<method>/iterations.csv` (per iteration: transitions, episode statistics, hull volume, \
         training losses, the medians of the JRD and of 𝔘 along the episode), `explore/seed_S/<method>/models/` (every iteration's PENN), `deploy/trials.csv` (per trial: seed, lap, \
         speed cost with 95 % CI, sideslip), `speed/models.csv` and `speed/ablation.csv` (per lap of the \
         deployment-at-speed study), `summary.json` (the numbers above)."
    );
    m
}

#[cfg(test)]
mod tests {
    use super::{ordinal, seeds_named};

    #[test]
    fn the_header_names_every_seed() {
        assert_eq!(seeds_named(&[0]), "seed 0");
        assert_eq!(
            seeds_named(&[3, 1]),
            "seeds 3 and 1 (exploration and deployment pooled over them; every other phase on seed 3)"
        );
        assert!(seeds_named(&[0, 1, 2]).starts_with("seeds 0, 1 and 2 ("));
    }

    #[test]
    fn ordinals_read_as_english() {
        let got: Vec<String> = [1, 2, 3, 4, 5, 11, 12, 13, 21, 22, 23, 101, 111]
            .map(ordinal)
            .to_vec();
        assert_eq!(
            got,
            [
                "1st", "2nd", "3rd", "4th", "5th", "11th", "12th", "13th", "21st", "22nd", "23rd", "101st",
                "111th"
            ]
        );
    }
}
