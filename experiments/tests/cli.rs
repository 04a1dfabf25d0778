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
