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
pub mod export;
pub mod phases;
pub mod render;
pub mod report;
pub mod store;

/// The layering above, kept true: every `crate::` path outside tests names a module of the
/// same folder or of a lower layer.
#[cfg(test)]
mod layers {
    use std::path::Path;

    /// The layer of a top-level module (its folder, or `cli.rs`).
    fn layer(top: &str) -> Option<usize> {
        Some(match top {
            "analysis" | "store" => 0,
            "render" | "config" => 1,
            "drive" => 2,
            "phases" => 3,
            "report" | "bench" | "export" => 4,
            "cli" => 5,
            _ => return None,
        })
    }

    fn files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                files(&p, out);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }

    #[test]
    fn every_module_imports_only_its_own_folder_and_the_layers_below() {
        let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
        let mut all = Vec::new();
        files(&src, &mut all);
        let mut broken = Vec::new();
        let mut checked = 0;
        for f in all {
            let rel = f.strip_prefix(&src).unwrap().to_string_lossy().replace('\\', "/");
            let top = rel.split(['/', '.']).next().unwrap().to_string();
            let Some(own) = layer(&top) else { continue };
            let text = std::fs::read_to_string(&f).unwrap();
            let code = text.split("#[cfg(test)]").next().unwrap();
            for line in code.lines().filter(|l| !l.trim_start().starts_with("//")) {
                for (at, _) in line.match_indices("crate::") {
                    let used: String = line[at + 7..]
                        .chars()
                        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                        .collect();
                    checked += 1;
                    match layer(&used) {
                        Some(l) if used == top || l < own => {}
                        _ => broken.push(format!("{rel}: crate::{used}")),
                    }
                }
            }
        }
        assert!(
            checked > 100,
            "only {checked} paths found: is the source where it was?"
        );
        assert!(broken.is_empty(), "imports against the layering: {broken:#?}");
    }
}
