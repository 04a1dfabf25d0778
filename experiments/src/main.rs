//! The `experiments` binary: one subcommand per experiment of the paper, plus `bench`.

fn main() -> anyhow::Result<()> {
    experiments::cli::main()
}
