//! `lalo-bench`: the `lalo bench` subcommands as a binary of their own (for this crate's tests, and for
//! running the benchmarks without the rest of the CLI).

use clap::Parser;
use std::process::ExitCode;

/// lalo's benchmarks: compile and render sweeps, peers and figures.
#[derive(Parser)]
#[command(name = "lalo-bench", version, about)]
struct Cli {
    #[command(subcommand)]
    command: lalo_bench::cli::BenchCommand,
}

fn main() -> ExitCode {
    let cli: Cli = match lalo_bench::cli::args::parse_command_line() {
        Ok(cli) => cli,
        Err(code) => return code,
    };
    match lalo_bench::cli::run(&cli.command, &[]) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
