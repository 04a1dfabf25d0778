//! The binary's error output: one line, no backtrace, exit status 1 — even with
//! `RUST_BACKTRACE=1` in the environment.

use std::process::Command;

#[test]
fn an_ordinary_error_prints_one_line_without_a_backtrace() {
    let out = std::env::temp_dir().join(format!("experiments-cli-{}", std::process::id()));
    let run = Command::new(env!("CARGO_BIN_EXE_experiments"))
        .args(["explore", "--preset", "huge", "--quiet", "--out"])
        .arg(&out)
        .env("RUST_BACKTRACE", "1")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(1), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.starts_with("error: ") && stderr.contains("huge"),
        "{stderr}"
    );
    assert!(!out.exists(), "nothing is written for a bad preset");
}

/// Two processes into one results folder: the second is refused with a message naming the
/// folder and the first process; after the first is killed (`kill -9`), the lock is free again.
#[test]
fn a_second_writer_is_refused_and_a_killed_writer_leaves_no_lock() {
    let dir = std::env::temp_dir().join(format!("experiments-cli-lock-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("long.json");
    // Long enough that the first process is still exploring when the second starts.
    std::fs::write(
        &cfg,
        r#"{"explore": {"iterations": 500, "samples": 32, "episode_seconds": 5,
                        "coverage_iterations": [1],
                        "field": {"size": 16.0, "mu": 0.7, "map_cell": 0.5, "margin": 1.0, "ramp": 0.0}},
            "train": {"epochs": 1}}"#,
    )
    .unwrap();
    let out = dir.join("results");
    // `explore` of Ours into `out` with `seed` and `extra` arguments, stderr captured.
    let start = |seed: &str, extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_experiments"))
            .args(["explore", "--quiet", "--methods", "Ours", "--seed", seed])
            .args(extra)
            .arg("--config")
            .arg(&cfg)
            .arg("--out")
            .arg(&out)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let mut first = start("1", &[]);
    let lock = out.join(".writer-0-of-1.lock");
    let t0 = std::time::Instant::now();
    while std::fs::read_to_string(&lock).map_or(true, |s| s.is_empty()) {
        assert!(t0.elapsed().as_secs() < 60, "the first run never took its lock");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    for seed in ["1", "2"] {
        let second = start(seed, &[]).wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&second.stderr);
        assert_eq!(second.status.code(), Some(1), "{stderr}");
        assert!(
            stderr.contains("another process") && stderr.contains(&format!("pid {}", first.id())),
            "{stderr}"
        );
        assert!(stderr.contains(out.to_str().unwrap()), "{stderr}");
    }
    first.kill().unwrap();
    first.wait().unwrap();
    // Released on the crash: a resumed run takes it.
    let again = start("1", &["--resume", "--budget", "1"])
        .wait_with_output()
        .unwrap();
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
}

/// A folder whose only file is the `config.json` of another configuration (a run refused or
/// stopped before its first result) takes the corrected configuration; once it holds a result,
/// another configuration is refused.
#[test]
fn a_folder_with_only_a_config_takes_a_corrected_one() {
    let out = std::env::temp_dir().join(format!("experiments-cli-config-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let run = |seed: &str| {
        Command::new(env!("CARGO_BIN_EXE_experiments"))
            .args([
                "explore",
                "--quiet",
                "--budget",
                "0",
                "--methods",
                "Ours",
                "--seed",
                seed,
                "--out",
            ])
            .arg(&out)
            .output()
            .unwrap()
    };
    let hash = || {
        let v: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("config.json")).unwrap()).unwrap();
        v["seeds"].clone()
    };
    // A run that left only its config.json (as one aborted after writing it does).
    assert!(run("1").status.success());
    assert_eq!(hash(), serde_json::json!([1]));
    for e in std::fs::read_dir(&out).unwrap().flatten() {
        if e.file_name() != "config.json" {
            std::fs::remove_file(e.path()).unwrap();
        }
    }
    let second = run("2");
    assert!(
        second.status.success(),
        "{}",
        String::from_utf8_lossy(&second.stderr)
    );
    assert_eq!(
        hash(),
        serde_json::json!([2]),
        "the corrected configuration replaced the first"
    );
    // A result in the folder: another configuration is refused, and config.json stays.
    std::fs::write(out.join("REPORT.md"), "a result").unwrap();
    let third = run("3");
    let stderr = String::from_utf8_lossy(&third.stderr);
    assert_eq!(third.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("another configuration"), "{stderr}");
    assert_eq!(hash(), serde_json::json!([2]));
    std::fs::remove_dir_all(&out).unwrap();
}

/// `--resume` rebuilds a deleted or damaged model of a finished iteration from its episodes:
/// the same bytes as the original.
#[test]
fn resume_rebuilds_a_missing_middle_model_bit_for_bit() {
    let dir = std::env::temp_dir().join(format!("experiments-cli-repair-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("tiny.json");
    std::fs::write(
        &cfg,
        r#"{"explore": {"iterations": 3, "samples": 32, "episode_seconds": 5,
                        "coverage_iterations": [1],
                        "field": {"size": 16.0, "mu": 0.7, "map_cell": 0.5, "margin": 1.0, "ramp": 0.0}},
            "train": {"epochs": 2}}"#,
    )
    .unwrap();
    let out = dir.join("results");
    let explore = |extra: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_experiments"))
            .args(["explore", "--quiet", "--methods", "Ours"])
            .args(extra)
            .arg("--config")
            .arg(&cfg)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    explore(&[]);
    let models = out.join("explore/seed_0/Ours/models");
    let original: Vec<Vec<u8>> = (1..=3)
        .map(|i| std::fs::read(models.join(format!("iter_{i:04}.json"))).unwrap())
        .collect();
    // Delete the middle model and damage the first: both come back, byte for byte.
    std::fs::remove_file(models.join("iter_0002.json")).unwrap();
    std::fs::write(models.join("iter_0001.json"), b"{\"format\": \"penn-model\"").unwrap();
    explore(&["--resume"]);
    for (i, bytes) in original.iter().enumerate() {
        let now = std::fs::read(models.join(format!("iter_{:04}.json", i + 1))).unwrap();
        assert!(now == *bytes, "model {} differs after the repair", i + 1);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
