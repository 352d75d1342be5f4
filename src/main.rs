//! `lalo`: the command-line interface of the lalo toolkit.

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[cfg(feature = "bench")]
mod bench;
mod compile;
mod opt;
mod render;
mod run;
mod source;
#[cfg(feature = "view")]
mod view;

// The flags and value parsers of the commands live in lalo-cli (`lalo bench render` shares them);
// `compile` names them so.
use lalo_cli as choice;
use lalo_cli as lowering;

/// lalo: lowering local arrays for GPU kernels — compile, run and measure.
#[derive(Parser)]
#[command(name = "lalo", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Parse and verify .lalo files; print every diagnostic and exit 1 if any file fails.
    Check {
        /// Files to check (`-` for standard input).
        #[arg(required = true)]
        files: Vec<String>,
    },
    /// Print a module in canonical text form.
    DumpIr {
        /// The `.lalo` file (`-` for standard input).
        file: String,
    },
    /// Run a kernel (after an optional lowering) and write or summarise its output buffers.
    Run(run::RunArgs),
    /// List the Vulkan adapters with their driver, device type and key limits.
    Adapters,
    /// List the registered passes with their options.
    Passes,
    /// List the targets a kernel runs on (`--backend`), with where each runs.
    Targets,
    /// Run a pass pipeline over a module and print the result.
    Opt(opt::OptArgs),
    /// Lower a kernel and emit SPIR-V, SPIR-V assembly, WGSL or the lowered IR.
    Compile(compile::CompileArgs),
    /// Measure compile time and render time of the approaches side by side (CSV, tables, figures).
    #[cfg(feature = "bench")]
    Bench(bench::BenchArgs),
    /// Measure compile time and render time of the approaches (not in this build: `--features bench`).
    #[cfg(not(feature = "bench"))]
    Bench(LeftOut),
    /// Render a scene with the traversal kernel (or the f64 reference) and write a PNG and a JSON report.
    Render(render::RenderArgs),
    /// Show the traversal kernel live in a window; keys switch lowering, backend, builder and stack size.
    #[cfg(feature = "view")]
    View(view::ViewArgs),
    /// Show the traversal kernel live in a window (not in this build: `--features view`).
    #[cfg(not(feature = "view"))]
    View(LeftOut),
}

/// The arguments of a command this build leaves out: taken as they come, so that the error names the
/// feature that brings the command in.
#[cfg(not(all(feature = "bench", feature = "view")))]
#[derive(clap::Args)]
struct LeftOut {
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    args: Vec<String>,
}

/// The error of a command this build leaves out.
#[cfg(not(all(feature = "bench", feature = "view")))]
fn left_out(command: &str, feature: &str) -> Result<()> {
    anyhow::bail!(
        "`lalo {command}` is not in this build; build lalo with `--features {feature}` (or `--features full`)"
    )
}

fn list_targets() -> Result<()> {
    for t in lalo_targets::TARGETS {
        let info = t.info();
        let device = match info.device {
            lalo_targets::Device::Cpu => "cpu",
            lalo_targets::Device::Gpu => "gpu",
        };
        println!("{:<8} {device}  {}", info.name, info.description);
    }
    Ok(())
}

fn check(files: &[String]) -> Result<()> {
    let mut failed = 0;
    for f in files {
        match source::load(f) {
            Ok(l) => println!(
                "{}: ok ({} kernel{})",
                l.file,
                l.module.kernels.len(),
                plural(l.module.kernels.len())
            ),
            Err(e) => {
                eprintln!("{e:#}");
                failed += 1;
            }
        }
    }
    if failed > 0 {
        anyhow::bail!(
            "{failed} of {} file{} failed the check",
            files.len(),
            plural(files.len())
        );
    }
    Ok(())
}

fn plural(n: usize) -> &'static str {
    if n == 1 {
        ""
    } else {
        "s"
    }
}

fn dump_ir(file: &str) -> Result<()> {
    let loaded = source::load(file)?;
    print!("{}", lalo_ir::text::print_module(&loaded.module));
    Ok(())
}

fn adapters() -> Result<()> {
    let list = lalo_backends::gpu::list_adapters();
    if list.is_empty() {
        anyhow::bail!(
            "no Vulkan adapter found; {}",
            lalo_backends::gpu::INSTALL_HINT
        );
    }
    for (i, a) in list.iter().enumerate() {
        println!("{i}: {} ({})", a.name, a.device_type);
        println!("    driver: {} {}", a.driver, a.driver_info);
        println!(
            "    max storage buffer binding: {} bytes; max workgroups per dimension: {}; max invocations per workgroup: {}",
            a.max_storage_buffer_binding_size,
            a.max_compute_workgroups_per_dimension,
            a.max_compute_invocations_per_workgroup
        );
        println!(
            "    timestamp queries: {}; SPIR-V passthrough: {}",
            if a.timestamp { "yes" } else { "no" },
            if a.passthrough { "yes" } else { "no" }
        );
    }
    Ok(())
}

fn main() -> ExitCode {
    // Mesa's Vulkan loader complains on every device creation when this is unset (as on a headless CI
    // machine); a temporary directory satisfies it. Set before any thread starts.
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    }
    // A reader that closes its end (`lalo render | head -1`) ends the process as it ends other Unix tools,
    // rather than `print!` panicking on the broken pipe (Rust ignores SIGPIPE by default).
    #[cfg(unix)]
    // SAFETY: sets the default disposition of one signal before any thread starts; no handler runs.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli: Cli = match lalo_cli::parse_command_line() {
        Ok(cli) => cli,
        Err(code) => return code,
    };
    let result = match &cli.command {
        Command::Check { files } => check(files),
        Command::DumpIr { file } => dump_ir(file),
        Command::Run(args) => run::run(args),
        Command::Adapters => adapters(),
        Command::Passes => opt::list_passes(),
        Command::Targets => list_targets(),
        Command::Opt(args) => opt::run(args),
        Command::Compile(args) => compile::run(args),
        Command::Render(args) => render::run(args),
        #[cfg(feature = "bench")]
        Command::Bench(args) => bench::run(args),
        #[cfg(not(feature = "bench"))]
        Command::Bench(_) => left_out("bench", "bench"),
        #[cfg(feature = "view")]
        Command::View(args) => view::run(args),
        #[cfg(not(feature = "view"))]
        Command::View(_) => left_out("view", "view"),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Runs where a command is left out: the lean build of the main job (`cargo test -p lalo --bin lalo`).
#[cfg(all(test, not(all(feature = "bench", feature = "view"))))]
mod tests {
    use super::*;

    /// A command this build leaves out still parses, whatever its flags, and its error names the feature.
    #[test]
    fn a_left_out_command_names_its_feature() {
        let mut checked = 0;
        for (command, feature, built) in [
            ("bench", "bench", cfg!(feature = "bench")),
            ("view", "view", cfg!(feature = "view")),
        ] {
            if built {
                continue;
            }
            let cli = Cli::try_parse_from(["lalo", command, "render", "--size", "8x8"])
                .unwrap_or_else(|e| panic!("`lalo {command} ...` parses: {e}"));
            let err = match &cli.command {
                #[cfg(not(feature = "bench"))]
                Command::Bench(_) => left_out("bench", "bench"),
                #[cfg(not(feature = "view"))]
                Command::View(_) => left_out("view", "view"),
                _ => panic!("`lalo {command}` parsed as another command"),
            }
            .expect_err("a left-out command fails");
            let msg = err.to_string();
            assert!(msg.contains(&format!("--features {feature}")), "{msg}");
            checked += 1;
        }
        assert!(checked > 0);
    }
}
