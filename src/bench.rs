//! `lalo bench`: the compile and render benchmarks of lalo-bench, and their figures.

/// Arguments of `lalo bench`.
#[derive(clap::Args)]
pub struct BenchArgs {
    /// What to measure or draw.
    #[command(subcommand)]
    pub command: lalo_bench::cli::BenchCommand,
}

/// Runs `lalo bench`; compile cells run as child processes `lalo bench cell ...`.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    lalo_bench::cli::run(&args.command, &["bench"])
}
