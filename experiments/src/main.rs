//! The `experiments` binary: one subcommand per experiment of the paper, plus `bench`.

mod bench;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "experiments",
    about = "Reproduce the experiments of the PENN exploration/deployment paper",
    version
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Performance figures: FMA peak, ensemble forward, training epoch (and more as crates land).
    Bench(bench::BenchArgs),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Bench(args) => bench::run(&args),
    }
}
