//! `lalo`: the command-line interface of the lalo toolkit.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

mod render;

/// lalo: lowering local arrays for GPU kernels — compile, run and measure.
#[derive(Parser)]
#[command(name = "lalo", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a scene (CPU f64 reference for now) and write a PNG and a JSON report.
    Render(render::RenderArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Render(args) => render::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
