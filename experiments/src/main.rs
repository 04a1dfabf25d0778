//! The `experiments` binary: one subcommand per experiment of the paper, plus `bench`.
//!
//! An error (bad configuration, missing or unreadable files, a failed write) prints as one line,
//! its causes joined by ": ", and exits with status 1; only a bug (a panic) carries a backtrace,
//! whatever `RUST_BACKTRACE` says.

fn main() -> std::process::ExitCode {
    match experiments::cli::main() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
