//! The `experiments` pipeline end to end at a tiny scale: explore + deploy + the speed study
//! write valid files, an interrupted run resumed equals an uninterrupted one, shards merge to
//! the unsharded run, a bad config value is rejected before any work, the deployment holds
//! speed over the fitted bicycle, and Q3's patches, mechanism and cells.

use clap::Parser;
use experiments::cli::{Cli, run};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Three iterations of at most 5 s on a 16 m field (so episodes end at the boundary, mid-period),
/// K = 48, every model deployed on a quarter-size track for at most one lap's time at the
/// target speed; Q3 on a 42 m route of two scenarios, one gate trial each.
const TINY: &str = r##"{
  "explore": {"iterations": 3, "samples": 48, "episode_seconds": 5, "coverage_iterations": [1, 3],
              "field": {"size": 16.0, "mu": 0.7, "map_cell": 0.5, "margin": 1.0, "ramp": 0.0}},
  "deploy": {"samples": 48, "every": 1, "bin_iterations": 2, "last_model_laps": 2, "time_limit_factor": 1.0,
             "track": {"scale": 0.25, "width": 8.0, "margin": 0.9, "map_cell": 0.25}},
  "train": {"epochs": 3},
  "speed": {"scripted": {"minutes": 0.5}, "train_epochs": 2, "trials": 1, "ablation_trials": 0},
  "safe": {"samples": 32, "trials": 1, "train_epochs": 2, "goal_margin": 4.0, "map_noise_alternative": null,
           "gates": {"trials": 1},
           "course": {"grid_cell": 0.1, "roadside": [2, 2, 1], "lead_in": 6.0, "stretch": 10.0,
                      "bend_length": 8.0, "approach": 2.0, "lead_out": 8.0, "scenarios": [
             {"name": "#1 bump", "features": [
               {"bump": {"along": 5.0, "offset": 0.0, "height": 0.6, "radius": 2.0, "stretch": 1.0}}]},
             {"name": "#2 rough by a pillar", "features": [
               {"rough": {"along": 5.0, "offset": -3.0, "length": 6.0, "width": 6.0, "amplitude": 0.2}},
               {"obstacle": {"kind": "Pillar", "along": 5.0, "offset": 5.0, "radius": 0.12, "height": 1.2}}]}]}},
  "wheeled": {"iterations": 2, "showcase_laps": 1, "scale": 0.7},
  "ablate": {"minutes": 0.6, "epochs": 2, "history": [1, 3], "model_history": 2}
}"##;

fn fresh_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("experiments-e2e-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn tiny_config(dir: &Path) -> PathBuf {
    let p = dir.join("tiny.json");
    std::fs::write(&p, TINY).unwrap();
    p
}

fn experiments(args: &[&str]) -> anyhow::Result<()> {
    let mut argv = vec!["experiments"];
    argv.extend_from_slice(args);
    run(Cli::try_parse_from(argv)?)
}

/// `experiments SUB --preset quick --config CFG --out OUT --quiet EXTRA…`.
fn try_exec(sub: &str, out: &Path, cfg: &Path, extra: &[&str]) -> anyhow::Result<()> {
    let (o, c) = (out.to_str().unwrap(), cfg.to_str().unwrap());
    let mut args = vec![sub, "--preset", "quick", "--config", c, "--out", o, "--quiet"];
    args.extend_from_slice(extra);
    experiments(&args)
}

fn exec(sub: &str, out: &Path, cfg: &Path, extra: &[&str]) {
    try_exec(sub, out, cfg, extra).unwrap_or_else(|e| panic!("experiments {sub} {extra:?}: {e:#}"));
}

/// The uninterrupted, unsharded reference run (shared by the tests).
fn reference() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = fresh_dir("reference");
        let out = d.join("results");
        exec("all", &out, &tiny_config(&d), &[]);
        out
    })
}

/// Every data file of a results folder (not the timing, report or figures), relative path →
/// bytes.
fn data_files(root: &Path) -> Vec<(String, Vec<u8>)> {
    fn walk(dir: &Path, root: &Path, out: &mut Vec<(String, Vec<u8>)>) {
        let mut entries: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        entries.sort();
        for p in entries {
            let rel = p.strip_prefix(root).unwrap().to_string_lossy().into_owned();
            if p.is_dir() {
                if rel != "figures" {
                    walk(&p, root, out);
                }
            } else if !rel.starts_with("timing")
                && rel != "REPORT.md"
                && !p.file_name().unwrap().to_string_lossy().starts_with('.')
            {
                out.push((rel, std::fs::read(&p).unwrap()));
            }
        }
    }
    let mut out = Vec::new();
    walk(root, root, &mut out);
    out
}

fn assert_same_results(a: &Path, b: &Path) {
    let (fa, fb) = (data_files(a), data_files(b));
    let names = |f: &[(String, Vec<u8>)]| f.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>();
    assert_eq!(names(&fa), names(&fb), "the two runs wrote different files");
    for ((name, x), (_, y)) in fa.iter().zip(&fb) {
        assert!(
            x == y,
            "{name} differs between {} and {}",
            a.display(),
            b.display()
        );
    }
}

fn csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header = lines
        .next()
        .unwrap()
        .split(',')
        .map(String::from)
        .collect::<Vec<_>>();
    let rows = lines
        .map(|l| l.split(',').map(String::from).collect::<Vec<_>>())
        .collect();
    (header, rows)
}

#[test]
fn tiny_explore_and_deploy_write_valid_files() {
    let out = reference();
    for m in ["Ours", "US", "JDRX", "RN"] {
        let (header, rows) = csv(&out.join("explore/seed_0").join(m).join("iterations.csv"));
        assert_eq!(
            header,
            [
                "iteration",
                "transitions",
                "steps",
                "ending",
                "mean_speed",
                "max_abs_sideslip",
                "max_abs_yaw_rate",
                "hull_volume",
                "train_loss",
                "test_nll",
                "test_rmse_vx",
                "test_rmse_vy",
                "test_rmse_r",
                "jrd_median",
                "sampling_median"
            ]
        );
        assert_eq!(rows.len(), 3, "{m}: one row per iteration");
        let mut last_volume = 0.0;
        let mut last_transitions = 0;
        for (i, r) in rows.iter().enumerate() {
            assert_eq!(r.len(), header.len());
            assert_eq!(r[0], (i + 1).to_string());
            for (h, v) in header.iter().zip(r) {
                // The training columns are empty only for an untrained iteration.
                if h != "ending" && !(v.is_empty() && (h.starts_with("test_") || h == "train_loss")) {
                    let x: f64 = v.parse().unwrap_or_else(|_| panic!("{m} {h} = {v}"));
                    assert!(x.is_finite(), "{m} iteration {}: {h} = {v}", i + 1);
                    // Both bonuses are measured on every episode; 𝔘 is a variance.
                    assert!(
                        h != "sampling_median" || x > 0.0,
                        "{m} iteration {}: 𝔘 median {v}",
                        i + 1
                    );
                }
            }
            let (t, vol): (usize, f64) = (r[1].parse().unwrap(), r[7].parse().unwrap());
            assert!(t > last_transitions, "{m}: transitions must grow");
            assert!(
                vol >= last_volume * (1.0 - 1e-9),
                "{m}: hull volume fell from {last_volume} to {vol}"
            );
            assert!(vol > 0.0 || i == 0, "{m}: no hull after iteration {}", i + 1);
            (last_volume, last_transitions) = (vol, t);
        }
        for i in 1..=3 {
            // Every recorded transition spans one full control period, even when an event ended
            // the episode mid-period.
            let file = out
                .join("explore/seed_0")
                .join(m)
                .join("runs")
                .join(format!("iter_{i:04}.json"));
            let run: serde_json::Value = serde_json::from_slice(&std::fs::read(file).unwrap()).unwrap();
            let mut times: Vec<f64> = run["samples"]
                .as_array()
                .unwrap()
                .iter()
                .map(|s| s["t"].as_f64().unwrap())
                .collect();
            times.push(run["last"]["t"].as_f64().unwrap());
            for w in times.windows(2) {
                assert!(
                    (w[1] - w[0] - 0.1).abs() < 1e-6,
                    "{m} iteration {i}: a step of {} s",
                    w[1] - w[0]
                );
            }
            let model = out
                .join("explore/seed_0")
                .join(m)
                .join("models")
                .join(format!("iter_{i:04}.json"));
            penn::Penn::load(&model).unwrap_or_else(|e| panic!("{}: {e}", model.display()));
        }
    }
    let (header, rows) = csv(&out.join("deploy").join("trials.csv"));
    assert_eq!(
        header,
        [
            "seed",
            "method",
            "iteration",
            "completed",
            "lap_time",
            "progress",
            "speed_cost",
            "speed_cost_ci95",
            "sideslip_violation",
            "max_abs_sideslip",
            "ending"
        ]
    );
    assert_eq!(rows.len(), 4 * 3, "one trial per method and model");
    for r in &rows {
        assert_eq!(r[0], "0", "the one seed");
        for j in [5, 6, 7, 9] {
            let x: f64 = r[j].parse().unwrap();
            assert!(x.is_finite() && x >= 0.0, "{} = {}", header[j], r[j]);
        }
        assert!(r[3] == "true" || r[3] == "false");
        assert_eq!(
            r[3] == "true",
            !r[4].is_empty(),
            "a lap time exactly when the lap was completed"
        );
    }
    // The deployment-at-speed study: each model with the chosen and the former settings.
    let (header, rows) = csv(&out.join("speed").join("models.csv"));
    assert_eq!(header[..4], ["model", "variant", "lap", "completed"]);
    assert_eq!(rows.len(), 3 * 2, "three models × (chosen, before) × one lap");
    for r in &rows {
        assert_eq!(r.len(), header.len());
        let v: f64 = r[6].parse().unwrap();
        assert!(v.is_finite() && v >= 0.0, "mean speed {v}");
    }
    for f in ["bicycle.json", "pooled.json", "scripted.json", "study.json"] {
        assert!(out.join("speed").join(f).exists(), "speed/{f}");
    }
    for f in [
        "hull_volume",
        "coverage",
        "lap_completions",
        "speed_cost",
        "sideslip_violations",
        "showcase",
        "deploy_speed",
        "history",
        "yardstick",
    ] {
        let svg = std::fs::read_to_string(out.join("figures").join(format!("{f}.svg"))).unwrap();
        assert!(svg.starts_with("<svg") && svg.len() > 1000, "{f}.svg");
    }
    // The last model of each method drove its 2 laps; its trial is the first of them.
    let (header, laps) = csv(&out.join("deploy/laps.csv"));
    assert_eq!(header[..4], ["seed", "method", "requested", "completed"]);
    assert_eq!(laps.len(), 4, "one row per exploration cell");
    for row in &laps {
        assert_eq!(row[2], "2");
        assert!(out.join(format!("deploy/seed_0/{}/laps.json", row[1])).exists());
    }
    let report = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    assert!(report.contains("### The last model's 2 laps"), "{report}");
    assert!(report.contains("| Exp. | Paper's claim | This run | Statistics | Verdict |"));
    // Every claim row ends in one of the five verdicts.
    for row in report
        .lines()
        .filter(|l| l.starts_with("| Q") || l.starts_with("| Appendix |"))
    {
        assert!(
            [
                "**supported** |",
                "**contradicted** |",
                "**inconclusive** |",
                "**not testable** |",
                "not evaluated |"
            ]
            .iter()
            .any(|v| row.ends_with(v)),
            "{row}"
        );
    }
    assert!(report.contains("## What the data show") && report.contains("## Yardstick"));
    assert_eq!(report.matches("| Q1 |").count(), 5);
    assert_eq!(report.matches("| Q2 |").count(), 5);
    assert!(report.contains("## Deployment at speed"));
    assert!(report.contains("## Appendix: ablations of the learned dynamics"));
    assert_eq!(report.matches("| Appendix |").count(), 2);
    let cfg: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("config.json")).unwrap()).unwrap();
    assert_eq!(cfg["explore"]["iterations"], 3);
    assert_eq!(cfg["explore"]["samples"], 48);
    // `report` alone regenerates the same report.
    let before = data_files(out);
    experiments(&["report", "--out", out.to_str().unwrap()]).unwrap();
    assert_eq!(before, data_files(out));
}

#[test]
fn an_interrupted_run_resumed_equals_the_uninterrupted_run() {
    let d = fresh_dir("resume");
    let (out, cfg) = (d.join("results"), tiny_config(&d));
    // Interrupted after one iteration per method (the budget of a time-limited job)…
    exec("explore", &out, &cfg, &["--budget", "1"]);
    let progress: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("explore/seed_0/Ours/progress.json")).unwrap())
            .unwrap();
    assert_eq!(progress["finished"], 1);
    // …and as if killed while writing iteration 2: its model already written, a stray
    // temporary file left behind, the progress still at 1.
    std::fs::copy(
        out.join("explore/seed_0/Ours/models/iter_0001.json"),
        out.join("explore/seed_0/Ours/models/iter_0002.json"),
    )
    .unwrap();
    std::fs::write(
        out.join("explore/seed_0/Ours/runs/.iter_0002.json.999.tmp"),
        b"{ truncated",
    )
    .unwrap();
    exec("all", &out, &cfg, &["--resume"]);
    std::fs::remove_file(out.join("explore/seed_0/Ours/runs/.iter_0002.json.999.tmp")).unwrap();
    assert_same_results(reference(), &out);
    // Resuming a finished run does no work and changes nothing.
    let before = data_files(&out);
    exec("all", &out, &cfg, &["--resume"]);
    assert_eq!(before, data_files(&out));
}

/// A count that would run for ever is refused before anything is written, naming the key the
/// user set and `--force`; the folder then takes a corrected configuration.
#[test]
fn a_run_estimated_beyond_the_work_limit_is_refused_before_its_folder_is_written() {
    let d = fresh_dir("work-limit");
    let out = d.join("results");
    for (patch, key) in [
        // Each value within its range (`experiments ranges`), the run beyond the limit.
        (
            r#"{"explore": {"iterations": 10000, "samples": 100000}}"#,
            "explore.iterations",
        ),
        (
            r#"{"wheeled": {"iterations": 10000}, "train": {"epochs": 1000}}"#,
            "wheeled.iterations",
        ),
    ] {
        let cfg = d.join("huge.json");
        std::fs::write(&cfg, patch).unwrap();
        let e = format!("{:#}", try_exec("explore", &out, &cfg, &[]).unwrap_err());
        assert!(e.contains(key) && e.contains("--force"), "{e}");
        assert!(
            !out.join("config.json").exists(),
            "a refused run wrote its configuration"
        );
    }
    // Nothing was written: the corrected configuration runs there.
    exec("explore", &out, &tiny_config(&d), &["--budget", "1"]);
    assert!(out.join("config.json").exists());
}

#[test]
fn two_shards_merged_equal_one_unsharded_run() {
    let d = fresh_dir("shards");
    let (out, cfg) = (d.join("results"), tiny_config(&d));
    for sub in ["explore", "deploy", "yardstick"] {
        for shard in ["1/2", "0/2"] {
            exec(sub, &out, &cfg, &["--shard", shard]);
        }
    }
    exec("speed", &out, &cfg, &[]);
    for shard in ["1/2", "0/2"] {
        exec("safe", &out, &cfg, &["--shard", shard]);
        exec("wheeled", &out, &cfg, &["--shard", shard]);
        exec("ablate", &out, &cfg, &["--shard", shard]);
    }
    experiments(&["report", "--out", out.to_str().unwrap()]).unwrap();
    assert_same_results(reference(), &out);
    assert!(out.join("timing_shard_0_of_2.json").exists() && out.join("timing_shard_1_of_2.json").exists());
    // Each shard's timing keeps both of its invocations (explore's time survives deploy).
    let timing: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("timing_shard_0_of_2.json")).unwrap()).unwrap();
    assert!(
        timing["explore_s"].is_number() && timing["deploy_s"].is_number(),
        "{timing}"
    );
}

/// `--seeds 0,1`: each seed's cells in their own folders, sharded over (seed, method[, model]);
/// seed 0's exploration equals a one-seed run's, seed 1's differs; `report` merges both (one
/// trial row per seed, method and model; Q1's ratios per seed).
#[test]
fn several_seeds_are_separate_cells_that_report_merges() {
    let d = fresh_dir("seeds");
    let (out, cfg) = (d.join("results"), tiny_config(&d));
    let seeds = ["--seeds", "0,1", "--methods", "Ours,US"];
    for sub in ["explore", "deploy", "yardstick"] {
        for shard in ["2/3", "0/3", "1/3"] {
            let mut args = seeds.to_vec();
            args.extend(["--shard", shard]);
            exec(sub, &out, &cfg, &args);
        }
    }
    experiments(&["report", "--out", out.to_str().unwrap()]).unwrap();
    let rows = |seed: u64, m: &str| {
        std::fs::read(out.join(format!("explore/seed_{seed}/{m}/iterations.csv"))).unwrap()
    };
    for m in ["Ours", "US"] {
        let one_seed = std::fs::read(reference().join(format!("explore/seed_0/{m}/iterations.csv"))).unwrap();
        assert_eq!(rows(0, m), one_seed, "{m}: seed 0 of two equals the one-seed run");
        assert_ne!(rows(1, m), one_seed, "{m}: seed 1 explores differently");
        assert!(out.join(format!("yardstick/seed_1/{m}.json")).exists());
    }
    let (header, trials) = csv(&out.join("deploy/trials.csv"));
    assert_eq!(header[0], "seed");
    assert_eq!(trials.len(), 2 * 2 * 3, "seed × method × model");
    for seed in ["0", "1"] {
        assert_eq!(trials.iter().filter(|r| r[0] == seed).count(), 6);
    }
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["seeds"].as_array().unwrap().len(), 4);
    assert_eq!(summary["methods"][0]["seeds"], 2);
    assert_eq!(summary["methods"][0]["trials"], 6);
    let report = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    assert!(report.contains("Per seed:"), "{report}");
    assert!(
        report.contains(", seeds 0 and 1 ("),
        "the header names both seeds: {report}"
    );
    let claims = summary["claims"].as_array().unwrap();
    let claim = |start: &str| {
        claims
            .iter()
            .find(|c| c["claim"].as_str().unwrap().starts_with(start))
            .unwrap_or_else(|| panic!("no claim starting {start:?}"))
    };
    let q1 = claim("Hull volume: US");
    assert_eq!(q1["verdict"], "not_evaluated", "JDRX was not run: {q1}");
    let ours_rn = claim("Ours completes");
    assert!(
        ours_rn["statistics"].as_str().unwrap().contains("Fisher"),
        "{ours_rn}"
    );
}

/// A valid configuration whose iterations cannot train (a 99 % training split leaves no test
/// set) records "not trained" as `null` / empty cells, and the folder stays readable: explore,
/// resume, deploy and report all run on it.
#[test]
fn untrained_iterations_leave_a_readable_folder() {
    let d = fresh_dir("untrained");
    let out = d.join("results");
    let mut cfg: serde_json::Value = serde_json::from_str(TINY).unwrap();
    cfg["train"]["train_fraction"] = 0.99.into();
    let path = d.join("untrained.json");
    std::fs::write(&path, cfg.to_string()).unwrap();
    exec("explore", &out, &path, &["--budget", "1", "--methods", "Ours"]);
    exec("all", &out, &path, &["--resume", "--methods", "Ours"]);
    let progress: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("explore/seed_0/Ours/progress.json")).unwrap())
            .unwrap();
    assert_eq!(progress["finished"], 3);
    assert!(
        progress["rows"][0]["test_nll"].is_null(),
        "{}",
        progress["rows"][0]
    );
    let (header, rows) = csv(&out.join("explore/seed_0").join("Ours").join("iterations.csv"));
    let nll = header.iter().position(|h| h == "test_nll").unwrap();
    assert_eq!(rows[0][nll], "", "an untrained iteration has an empty cell");
    experiments(&["report", "--out", out.to_str().unwrap()]).unwrap();
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let dst = to.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_dir(&p, &dst);
        } else {
            std::fs::copy(&p, &dst).unwrap();
        }
    }
}

fn edit_json(path: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(path, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
}

/// A one-step history (no past pairs) explores, trains and resumes like any other.
#[test]
fn a_history_of_one_step_runs() {
    let d = fresh_dir("history1");
    let mut cfg: serde_json::Value = serde_json::from_str(TINY).unwrap();
    cfg["penn"] = serde_json::json!({"history": 1});
    let path = d.join("h1.json");
    std::fs::write(&path, cfg.to_string()).unwrap();
    let out = d.join("results");
    exec("explore", &out, &path, &["--methods", "Ours", "--budget", "2"]);
    exec("explore", &out, &path, &["--methods", "Ours", "--resume"]);
    let (_, rows) = csv(&out.join("explore/seed_0/Ours/iterations.csv"));
    assert_eq!(rows.len(), 3);
}

/// `progress.json`'s configuration hash, its rows, the trial files and `iterations.csv` are
/// checked, not trusted; a resume does not rewrite an unchanged `config.json`; temporary files
/// of killed saves are swept; a figure that cannot be written is named.
#[test]
fn artefacts_are_checked_not_trusted() {
    let d = fresh_dir("artefacts");
    let cfg = tiny_config(&d);
    let out = d.join("results");
    copy_dir(reference(), &out);
    let o = out.to_str().unwrap();

    // Resume of a finished run: config.json is the same file afterwards (not rewritten), and a
    // temporary file of a dead writer on this host is gone.
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().replace(['/', '.'], "_"))
        .unwrap_or_else(|_| "host".into());
    let stale = out.join("deploy").join(format!(".iter_0001.json.{host}-0.tmp"));
    std::fs::write(&stale, b"half a file").unwrap();
    use std::os::unix::fs::MetadataExt;
    let inode = std::fs::metadata(out.join("config.json")).unwrap().ino();
    exec("deploy", &out, &cfg, &["--resume"]);
    assert_eq!(std::fs::metadata(out.join("config.json")).unwrap().ino(), inode);
    assert!(!stale.exists(), "the stale temporary file is swept at start");

    // A damaged iterations.csv is rebuilt by report.
    let csv_path = out.join("explore/seed_0/Ours/iterations.csv");
    let good = std::fs::read(&csv_path).unwrap();
    std::fs::write(&csv_path, &good[..good.len() / 2]).unwrap();
    experiments(&["report", "--out", o]).unwrap();
    assert_eq!(std::fs::read(&csv_path).unwrap(), good);

    // A figure that cannot be written is named, and no empty SVG is left.
    let fig = out.join("figures/hull_volume.svg");
    std::fs::remove_file(&fig).unwrap();
    std::fs::create_dir_all(fig.join("blocker")).unwrap();
    let e = format!("{:#}", experiments(&["report", "--out", o]).unwrap_err());
    assert!(e.contains("hull_volume.svg"), "{e}");
    std::fs::remove_dir_all(&fig).unwrap();

    // An impossible trial is a typed error.
    let trial = out.join("deploy/seed_0/Ours/iter_0001.json");
    let kept = std::fs::read(&trial).unwrap();
    edit_json(&trial, |v| v["progress"] = 1.5.into());
    let e = format!("{:#}", experiments(&["report", "--out", o]).unwrap_err());
    assert!(
        e.contains("impossible trial") && e.contains("iter_0001.json"),
        "{e}"
    );
    std::fs::write(&trial, kept).unwrap();

    // Rows that disagree with `finished`.
    let progress = out.join("explore/seed_0/US/progress.json");
    let kept = std::fs::read(&progress).unwrap();
    edit_json(&progress, |v| v["finished"] = 2.into());
    let e = format!("{:#}", experiments(&["report", "--out", o]).unwrap_err());
    assert!(e.contains("inconsistent") && e.contains("progress.json"), "{e}");
    std::fs::write(&progress, kept).unwrap();

    // config.json deleted, then deploy under another configuration: refused by the progress
    // files' hash, before any trial is driven.
    std::fs::remove_file(out.join("config.json")).unwrap();
    let e = format!(
        "{:#}",
        try_exec("deploy", Path::new(o), &cfg, &["--methods", "Ours,US"]).unwrap_err()
    );
    assert!(e.contains("another configuration"), "{e}");
    assert!(!out.join("config.json").exists());
    experiments(&["report", "--out", o]).unwrap_err();
}

#[test]
fn a_bad_config_value_is_rejected_before_any_work() {
    let d = fresh_dir("bad");
    let out = d.join("results");
    let o = out.to_str().unwrap();
    let bad = |json: &str| {
        let p = d.join("bad.json");
        std::fs::write(&p, json).unwrap();
        let e =
            experiments(&["explore", "--config", p.to_str().unwrap(), "--out", o, "--quiet"]).unwrap_err();
        assert!(!out.exists(), "nothing may be written before the config is valid");
        format!("{e:#}")
    };
    let e = bad(r#"{"explore": {"samples": 0}}"#);
    assert!(e.contains("explore.samples"), "{e}");
    let e = bad(r#"{"deploy": {"target_speed": -1.0}}"#);
    assert!(e.contains("deploy.target_speed"), "{e}");
    let e = bad(r#"{"explore": {"episode_secs": 30}}"#);
    assert!(e.contains("episode_secs"), "{e}");
    let e = bad(r#"{"controller": {"table": {"temperature": 0.0}}}"#);
    assert!(e.contains("temperature"), "{e}");
    let e = bad("[1, 2]");
    assert!(e.contains("JSON object"), "{e}");
    let e = experiments(&["explore", "--methods", "Ours,XYZ", "--out", o, "--quiet"]).unwrap_err();
    assert!(format!("{e:#}").contains("XYZ"), "{e:#}");
    let e = experiments(&["explore", "--preset", "huge", "--out", o, "--quiet"]).unwrap_err();
    assert!(format!("{e:#}").contains("huge"), "{e:#}");
    assert!(experiments(&["explore", "--shard", "2/2", "--out", o]).is_err());
    // Deploy without models says which are missing, before driving anything.
    let e = experiments(&["deploy", "--out", o, "--quiet"]).unwrap_err();
    assert!(format!("{e:#}").contains("Ours seed 0 iteration"), "{e:#}");
    let e = experiments(&["yardstick", "--seeds", "0,4", "--out", o, "--quiet"]).unwrap_err();
    assert!(format!("{e:#}").contains("RN seed 4"), "{e:#}");
    let e = experiments(&["explore", "--seeds", "1,1", "--out", o, "--quiet"]).unwrap_err();
    assert!(format!("{e:#}").contains("seeds"), "{e:#}");
    assert!(!out.exists());
}

/// Behaviour, not timing: the deployment controller with the preset's settings, over the
/// dynamic bicycle fitted to the Defender, drives the first 25 s of the race track (the start,
/// the first straight, the first curve) at a mean speed above 8 m/s without leaving it; with the
/// Speed term switched off, or the v_des rate bound back at 5 m/s² (the setting that held the
/// deployment at half the target speed), it does not reach that mean.
#[test]
fn deployment_holds_speed_over_the_fitted_bicycle() {
    use experiments::config::ExperimentConfig;
    use experiments::drive::Ending;
    use std::sync::Arc;
    const THRESHOLD: f64 = 8.0;
    let cfg = ExperimentConfig::quick();
    let id = experiments::drive::identify::identify(
        &cfg.vehicle,
        cfg.deploy.track.mu,
        cfg.controller.table.dt as f64,
        cfg.deploy.target_speed as f64,
    )
    .unwrap();
    let world = Arc::new(cfg.deploy.track.build().unwrap());
    let mean_speed = |patch: serde_json::Value| {
        let c = cfg.with_overrides(&patch).unwrap();
        let bike = mppi::DynamicBicycle::new(id.params.clone());
        let run = experiments::phases::speed::drive_track(&c, bike, world.clone(), 11, 25.0, None).unwrap();
        let n = run.samples.len() as f64;
        let v = run.samples.iter().map(|s| s.speed()).sum::<f64>() / n;
        (v, run.ending)
    };
    let (v, ending) = mean_speed(serde_json::json!({}));
    println!("chosen: {v:.2} m/s, {ending:?}");
    assert_eq!(ending, Ending::TimeUp, "the vehicle must stay on the track");
    assert!(v > THRESHOLD, "mean speed {v:.2} m/s with the preset's settings");
    let (v, _) = mean_speed(serde_json::json!({"deploy": {"speed_weight": 0.0}}));
    println!("no speed term: {v:.2} m/s");
    assert!(v < THRESHOLD, "without the Speed term: {v:.2} m/s");
    let (v, _) = mean_speed(serde_json::json!({"controller": {"speed_rate_limit": 5.0}}));
    println!("v_des rate 5 m/s²: {v:.2} m/s");
    assert!(v < THRESHOLD, "with the v_des rate bound at 5 m/s²: {v:.2} m/s");
}

mod safe {
    use super::*;
    use experiments::config::ExperimentConfig;
    use experiments::phases::safe::{ElevationPatches, terrain_config};
    use mppi::{Dynamics, MemberChoice, PatchSource, PennDynamics, Situated, UncertaintyKind};
    use penn::{Episode, Penn, TrainConfig, TransitionDataset};
    use rand::{RngExt, SeedableRng};
    use std::sync::Arc;
    use vehicle_sim::{Action, Sim, SimConfig, VehicleModel, VehicleParams};

    fn tiny_cfg() -> ExperimentConfig {
        ExperimentConfig::resolve("quick", Some(&serde_json::from_str(TINY).unwrap())).unwrap()
    }

    /// The simulator's elevation sensor, the rollouts' patch source, and the patches the PENN
    /// adapter hands the model at the first rollout step are the same numbers for one pose.
    #[test]
    fn the_patch_sensor_equals_the_rollout_patches() {
        let cfg = tiny_cfg();
        let world = experiments::phases::safe::course(&cfg).unwrap();
        let vehicle = Arc::new(VehicleModel::new(VehicleParams::defender110()).unwrap());
        let mut sim = Sim::new(
            vehicle,
            world.clone(),
            SimConfig::offroad(),
            cfg.explore.noise,
            1,
            4.0,
        );
        for _ in 0..150 {
            sim.step(Action::SteerSpeed {
                steer: 2.0,
                speed: 6.0,
            });
        }
        let cells = cfg.safe.encoder.patch_cells;
        let mut sensed = vec![0.0f32; cells * cells];
        assert!(sim.elevation_patch(cells, cfg.safe.encoder.cell_size as f32, &mut sensed));
        assert!(
            sensed.iter().any(|v| v.abs() > 1e-4),
            "the course is not flat here"
        );
        let s = sim.state();
        let (_, _, yaw) = s.x.orientation.to_euler();
        let pose = [s.x.position.x as f32, s.x.position.y as f32, yaw as f32];
        let source = ElevationPatches::new(world.clone(), &cfg.safe.encoder).unwrap();
        let mut filled = vec![0.0f32; cells * cells];
        source.fill(pose[0], pose[1], pose[2], &mut filled);
        assert_eq!(sensed, filled);
        let model = Penn::new(terrain_config(&cfg), 3).unwrap();
        let mut d = PennDynamics::with_patches(
            &model,
            8,
            UncertaintyKind::Sampling,
            MemberChoice::PerStep,
            Arc::new(source),
        )
        .unwrap();
        d.set_context(&vec![0.0; (cfg.penn.history - 1) * 5], [5.0, 0.0, 0.0], pose);
        d.begin(8, 1);
        let (mut states, mut u) = (vec![0.0; 8 * 6], vec![0.0; 8]);
        d.step(0, &[0.0, 5.0].repeat(8), &mut states, &mut u);
        for k in 0..8 {
            assert_eq!(
                &d.last_patches()[k * cells * cells..][..cells * cells],
                &filled[..]
            );
        }
        // A model with an encoder needs a source, one without refuses it.
        assert!(PennDynamics::new(&model, 8, UncertaintyKind::None, MemberChoice::PerStep).is_err());
    }

    /// After training on noise patches only, the terrain-aware PENN's members disagree more over
    /// the course's bumps than on flat ground: the mechanism Q3 rests on, on transitions whose
    /// dynamics the model learns well (so the members agree where the data are).
    #[test]
    fn training_on_noise_patches_leaves_the_model_uncertain_over_bumps() {
        let cfg = ExperimentConfig::quick();
        let pc = terrain_config(&cfg);
        let patch = cfg.safe.encoder.patch_len();
        // Bicycle-like transitions at 3–12 m/s with random steering.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let mut episodes = Vec::new();
        for _ in 0..12 {
            let mut e = Episode::default();
            let mut x = [rng.random_range(3.0..12.0f32), 0.0, 0.0];
            for _ in 0..250 {
                let u = [rng.random_range(-4.0..4.0f32), rng.random_range(3.0..12.0f32)];
                e.states.extend_from_slice(&x);
                e.actions.extend_from_slice(&u);
                let (turn, v_des) = (u[0] * x[0], u[1]);
                let dx = [0.5 * (v_des - x[0]), 0.05 * turn - x[1], 0.02 * turn - 0.5 * x[2]];
                for (x, dx) in x.iter_mut().zip(dx) {
                    *x += 0.1 * dx + 0.02 * rng.random_range(-1.0..1.0f32);
                }
            }
            e.maps = Some(vec![0.0; 250 * patch]);
            episodes.push(e);
        }
        let data = TransitionDataset::from_episodes(&pc, &episodes).unwrap();
        let mut model = Penn::new(pc, 5).unwrap();
        let train = TrainConfig {
            epochs: 15,
            map_noise_std: Some(0.2),
            ..TrainConfig::default()
        };
        penn::train(&mut model, &data, &train, |_| {}).unwrap();
        let world = experiments::phases::safe::course(&cfg).unwrap();
        let m = experiments::phases::safe::mechanism(&cfg, &model, None, world).unwrap();
        let (flat, large) = (m.class("flat").unwrap(), m.class("large bump").unwrap());
        // Measured: 1.8× (flat ground, the middle of the training noise, is where the members
        // agree best; patches of the noise itself sit at 3×).
        assert!(large.epistemic > 1.5 * flat.epistemic, "{m:?}");
        // Every class of the route was measured, each 𝔘 the sum of its parts.
        for class in ["noise", "flat", "rough", "moderate bump", "large bump"] {
            let t = m.class(class).unwrap_or_else(|| panic!("no {class} patches"));
            assert!(t.patches > 0 && (t.u - t.aleatoric - t.epistemic).abs() < 1e-9);
            assert!(
                t.u_p90 > t.u,
                "{class}: a single draw's 90th percentile lies above the mean"
            );
        }
    }

    /// `safe` cells: shards merged and an interrupted run resumed equal one uninterrupted,
    /// unsharded run.
    #[test]
    fn safe_shards_and_resume_equal_one_run() {
        let reference = super::reference();
        let d = fresh_dir("safe-shards");
        let cfg = tiny_config(&d);
        let out = d.join("results");
        // The exploration from the reference, then the safe cells in two shards.
        copy_dir(&reference.join("explore"), &out.join("explore"));
        std::fs::copy(reference.join("config.json"), out.join("config.json")).unwrap();
        exec("safe", &out, &cfg, &["--shard", "0/2"]);
        exec("safe", &out, &cfg, &["--shard", "1/2"]);
        experiments(&["report", "--out", out.to_str().unwrap()]).unwrap();
        let files = |root: &Path| -> Vec<(String, Vec<u8>)> {
            data_files(root)
                .into_iter()
                .filter(|(n, _)| n.starts_with("safe/"))
                .collect()
        };
        let (a, b) = (files(reference), files(&out));
        assert!(a.len() >= 6, "{:?}", a.iter().map(|f| &f.0).collect::<Vec<_>>());
        assert_eq!(a, b, "sharded safe differs from the reference");
        // Interrupted: one trial lost, resumed.
        std::fs::remove_file(out.join("safe/Hybrid/trial_00.json")).unwrap();
        exec("safe", &out, &cfg, &["--resume"]);
        assert_eq!(files(reference), files(&out));
        let report = std::fs::read_to_string(reference.join("REPORT.md")).unwrap();
        assert!(
            report.contains("## Q3: uncertainty-aware deployment off-road"),
            "{report}"
        );
        assert!(reference.join("figures/safe.svg").exists());
        assert!(reference.join("safe/table.csv").exists());
        // The gates ran before the trials and are reported, each with a verdict.
        let gates: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(reference.join("safe/gates.json")).unwrap())
                .unwrap();
        let checks = gates["checks"].as_array().unwrap();
        assert_eq!(checks.len(), 3);
        assert!(checks.iter().all(|c| c["passed"].is_boolean()), "{gates}");
        assert!(report.contains("### Q3 set-up checks"));
    }

    /// No Ours data, a cached model without the encoder or of another patch size, and a start
    /// inside M: each a typed error naming the thing, before any trial.
    #[test]
    fn bad_q3_input_is_named_before_any_work() {
        let d = fresh_dir("safe-bad");
        let cfg = tiny_config(&d);
        let o = d.join("results");
        let run =
            |out: &Path, extra: &[&str]| try_exec("safe", out, &cfg, extra).map_err(|e| format!("{e:#}"));
        // A folder without Ours data (only US explored).
        let src = d.join("us-only");
        exec("explore", &src, &cfg, &["--methods", "US", "--budget", "1"]);
        let e = run(&o, &["--from", src.to_str().unwrap()]).unwrap_err();
        assert!(e.contains("no exploration data of Ours"), "{e}");
        assert!(!o.join("safe").exists());
        // A cached model without an encoder.
        copy_dir(&super::reference().join("explore"), &o.join("explore"));
        std::fs::copy(super::reference().join("config.json"), o.join("config.json")).unwrap();
        std::fs::create_dir_all(o.join("safe")).unwrap();
        std::fs::copy(
            o.join("explore/seed_0/Ours/models/iter_0001.json"),
            o.join("safe/model.json"),
        )
        .unwrap();
        let e = run(&o, &[]).unwrap_err();
        assert!(e.contains("no map encoder"), "{e}");
        // A cached model of another patch size.
        let mut other = tiny_cfg();
        other.safe.encoder.patch_cells = 16;
        Penn::new(terrain_config(&other), 1)
            .unwrap()
            .save(&o.join("safe/model.json"))
            .unwrap();
        let e = run(&o, &[]).unwrap_err();
        assert!(e.contains("16²"), "{e}");
        // A start inside M.
        let mut v: serde_json::Value = serde_json::from_str(TINY).unwrap();
        v["safe"]["course"]["margin"] = 3.5.into();
        v["safe"]["course"]["trail_width"] = 8.0.into();
        let bad = d.join("inside.json");
        std::fs::write(&bad, v.to_string()).unwrap();
        let from = super::reference();
        let e = try_exec("safe", &d.join("r2"), &bad, &["--from", from.to_str().unwrap()])
            .map_err(|e| format!("{e:#}"))
            .unwrap_err();
        assert!(e.contains("safe.course") && e.contains("start"), "{e}");
    }
}

mod wheeled {
    use super::*;

    /// Both domains of the reference run wrote their exploration, deployment, laps, figures and
    /// REPORT section; an unknown domain, worlds scaled below what they allow, and one domain's
    /// models in the other's folder are typed errors naming the thing.
    #[test]
    fn q4_runs_both_domains_and_refuses_bad_input() {
        let r = super::reference();
        for d in ["coulomb", "mf"] {
            let (_, rows) = csv(&r.join(format!("wheeled/{d}/explore/seed_0/Ours/iterations.csv")));
            assert_eq!(rows.len(), 2);
            assert!(
                r.join(format!("wheeled/{d}/deploy/seed_0/Ours/laps.json"))
                    .exists()
            );
            assert!(r.join(format!("figures/wheeled_{d}.svg")).exists());
            for f in ["bicycle.json", "oracle.json", "gates.json"] {
                assert!(r.join(format!("wheeled/{d}/{f}")).exists(), "{d}/{f}");
            }
            let gate: experiments::phases::wheeled::oracle::OracleGate = serde_json::from_str(
                &std::fs::read_to_string(r.join(format!("wheeled/{d}/gates.json"))).unwrap(),
            )
            .unwrap();
            assert_eq!(gate.requested, 1);
            assert!(gate.check.passed.is_some());
        }
        let report = std::fs::read_to_string(r.join("REPORT.md")).unwrap();
        assert!(report.contains("## Q4: the 1:5 wheeled robot"));
        assert!(report.contains("### Q4 set-up checks"));
        let d = fresh_dir("wheeled-bad");
        let cfg = tiny_config(&d);
        let out = d.join("results");
        let e = try_exec("wheeled", &out, &cfg, &["--domain", "ode"]).unwrap_err();
        assert!(format!("{e:#}").contains("unknown domain `ode`"), "{e:#}");
        let mut v: serde_json::Value = serde_json::from_str(TINY).unwrap();
        v["wheeled"]["scale"] = 0.1.into();
        let small = d.join("small.json");
        std::fs::write(&small, v.to_string()).unwrap();
        let e = try_exec("wheeled", &out, &small, &[]).unwrap_err();
        let e = format!("{e:#}");
        assert!(
            e.contains("scaled by 0.1") && e.contains("explore.field.size"),
            "{e}"
        );
        // The Coulomb domain's folder copied over the MF one: refused, not deployed.
        copy_dir(&r.join("wheeled/coulomb"), &out.join("wheeled/mf"));
        std::fs::remove_file(out.join("wheeled/mf/config.json")).unwrap();
        let e = try_exec("wheeled", &out, &cfg, &["--domain", "mf"]).unwrap_err();
        assert!(format!("{e:#}").contains("another configuration"), "{e:#}");
    }
}

/// The appendix's ablation: the dataset file reads back into what the models trained on, both
/// tables have a row per cell with the paper's values, the recurrent models train, and bad
/// input is named.
#[test]
fn ablate_writes_the_dataset_both_tables_and_refuses_bad_input() {
    let out = reference();
    let episodes = experiments::phases::ablate::read_dataset(&out.join("ablate/dataset.csv")).unwrap();
    let styles: std::collections::BTreeSet<&str> = episodes.iter().map(|e| e.style.as_str()).collect();
    assert_eq!(
        styles.into_iter().collect::<Vec<_>>(),
        ["high_speed", "sliding", "zigzag"]
    );
    let (header, rows) = csv(&out.join("ablate/model.csv"));
    assert_eq!(
        header[..7],
        ["model", "history", "total", "vx", "vy", "r", "true_total"]
    );
    assert_eq!(header[10], "paper_total");
    assert_eq!(header[14], "sample_total");
    assert_eq!(header[18], "physical_vx");
    assert!(
        rows.iter().all(|r| r.len() == header.len()),
        "{header:?} {rows:?}"
    );
    let models: Vec<&str> = rows.iter().map(|r| r[0].as_str()).collect();
    assert_eq!(models, ["MLP", "GRU", "LSTM"]);
    for r in &rows {
        let total: f64 = r[2].parse().unwrap();
        let true_total: f64 = r[6].parse().unwrap();
        assert!(
            total.is_finite() && total > 0.0 && true_total.is_finite() && true_total > 0.0,
            "{r:?}"
        );
        // The paper's values beside ours.
        assert!(!r[10].is_empty(), "{r:?}");
        // The L2 models are deterministic: their sampled score is their mean's. The physical
        // columns are the scaled ones times s = (10, 5, 1).
        assert_eq!(r[14], r[2], "{r:?}");
        let (scaled_vx, physical_vx): (f64, f64) = (r[3].parse().unwrap(), r[18].parse().unwrap());
        assert!(
            (physical_vx - 10.0 * scaled_vx).abs() <= 1e-9 * physical_vx,
            "{r:?}"
        );
    }
    let (header, rows) = csv(&out.join("ablate/history.csv"));
    assert!(
        rows.iter().all(|r| r.len() == header.len()),
        "{header:?} {rows:?}"
    );
    assert_eq!(rows.iter().map(|r| r[0].as_str()).collect::<Vec<_>>(), ["1", "3"]);
    // Every model predicted the same transitions, split once.
    let cells: Vec<serde_json::Value> = ["model_MLP", "model_GRU", "history_01", "history_03"]
        .iter()
        .map(|c| {
            serde_json::from_slice(&std::fs::read(out.join(format!("ablate/cells/{c}.json"))).unwrap())
                .unwrap()
        })
        .collect();
    assert!(cells.iter().all(|c| c["split"] == cells[0]["split"]), "{cells:?}");
    assert_eq!(cells[1]["members"], 1);
    assert_eq!(cells[3]["members"], 5);

    // Bad input: H = 0 and a broken dataset file, named.
    let d = fresh_dir("ablate-bad");
    let mut cfg: serde_json::Value = serde_json::from_str(TINY).unwrap();
    cfg["ablate"]["history"] = serde_json::json!([2, 0]);
    let path = d.join("h0.json");
    std::fs::write(&path, cfg.to_string()).unwrap();
    let o = d.join("results");
    let e = try_exec("ablate", &o, &path, &[]).unwrap_err();
    assert!(format!("{e:#}").contains("ablate.history"), "{e:#}");
    assert!(
        !o.join("config.json").exists(),
        "nothing written before the config is checked"
    );
    let cfg = tiny_config(&d);
    std::fs::create_dir_all(o.join("ablate")).unwrap();
    let mut text = std::fs::read_to_string(out.join("ablate/dataset.csv")).unwrap();
    text = text.replacen("\n0,", "\n0,zigzag,0,0,nan,", 1);
    std::fs::write(o.join("ablate/dataset.csv"), text).unwrap();
    let e = try_exec("ablate", &o, &cfg, &[]).unwrap_err();
    let msg = format!("{e:#}");
    assert!(msg.contains("dataset.csv:2:"), "{msg}");
}

/// The README's multi-machine commands are the files `scripts/cluster-smoke.sh` runs, verbatim.
#[test]
fn the_readme_shows_the_cluster_scripts_verbatim() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let read = |p: &str| std::fs::read_to_string(root.join(p)).unwrap_or_else(|e| panic!("{p}: {e}"));
    let readme = read("README.md");
    for f in ["parallel.sh", "submit.sh", "explore.sbatch"] {
        let snippet = read(&format!("scripts/cluster/{f}"));
        assert!(
            readme.contains(&format!("```sh\n{snippet}```")),
            "README.md does not show scripts/cluster/{f} verbatim"
        );
    }
    assert_eq!(
        read("scripts/cluster/deploy.sbatch"),
        read("scripts/cluster/explore.sbatch").replace("explore", "deploy"),
        "deploy.sbatch is explore.sbatch with `deploy`, as the README says"
    );
}
