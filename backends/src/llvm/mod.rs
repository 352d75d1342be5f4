//! The seed study's own path to the GPU: an LLVM IR printer of the structured form ([`crate::structured`]),
//! for LLVM's NVPTX backend to turn into PTX, as accelerate-llvm-ptx does. Vectors and array locals are LLVM
//! vectors read and written with dynamic `extractelement`/`insertelement` (what Accelerate's `VecIndex` and
//! `VecWrite` became); locals are `alloca`s that `opt` promotes to SSA values.
//!
//! The entry's parameters are the PTX printer's ([`crate::ptx`]), in the same order, so that both producers'
//! PTX runs with the same launch. Floats are IEEE without fast-math: no fast-math flags, and the NVPTX backend
//! is told not to contract (`-nvptx-fma-level=0`), so every add, sub and mul is `.rn`; `fdiv` and
//! `llvm.sqrt` are correctly rounded (`div.rn`, `sqrt.rn`) and no denormal is flushed.
//!
//! [`to_ptx`] runs Debian's LLVM 16 (`opt-16 -O3`, then `llc-16 -O3 -march=nvptx64 -mcpu=sm_N`).

mod emit;

use crate::structured::{self, BuildError};
use lalo_ir::Kernel;
use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

/// LLVM IR text for `k`, built under `bounds`.
pub fn emit(k: &Kernel, bounds: lalo_ir::BoundsPolicy) -> Result<String, BuildError> {
    let sf = structured::build(k, bounds)?;
    Ok(emit_structured(k, &sf))
}

/// LLVM IR text for `k` from its structured form `sf`.
pub fn emit_structured(k: &Kernel, sf: &structured::Function) -> String {
    emit::Printer::new(k, sf).print()
}

/// Why LLVM gave no PTX.
#[derive(Debug, thiserror::Error)]
pub enum LlvmError {
    /// A tool was not found.
    #[error(
        "`{0}` not found (looked at {1} and PATH): install Debian's LLVM 16 (`apt-get install llvm-16`, which \
         scripts/setup-debian does)"
    )]
    NotFound(&'static str, &'static str),
    /// A tool could not be started or fed.
    #[error("LLVM could not be run: {0}")]
    Io(#[from] std::io::Error),
    /// A tool rejected its input.
    #[error("`{tool}` rejects the module:\n{message}")]
    Rejected {
        /// `opt` or `llc`.
        tool: &'static str,
        /// Its messages.
        message: String,
    },
}

/// The LLVM tool `name` (`opt` or `llc`): `$LALO_<NAME>`, else `NAME-16` on `PATH`.
fn find(name: &'static str, var: &'static str) -> Result<PathBuf, LlvmError> {
    if let Some(p) = std::env::var_os(var) {
        return Ok(PathBuf::from(p));
    }
    let versioned = format!("{name}-16");
    std::env::var_os("PATH")
        .and_then(|paths| {
            std::env::split_paths(&paths)
                .map(|d| d.join(&versioned))
                .find(|p| p.is_file())
        })
        .ok_or(LlvmError::NotFound(name, var))
}

/// Runs `exe args...` with `input` on its standard input; its standard output.
fn pipe(
    tool: &'static str,
    exe: PathBuf,
    args: &[String],
    input: &[u8],
) -> Result<Vec<u8>, LlvmError> {
    let mut child = Command::new(exe)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()?;
    let mut stdin = child.stdin.take().expect("piped");
    let feed = std::thread::scope(|s| {
        let writer = s.spawn(move || stdin.write_all(input));
        let out = child.wait_with_output();
        (writer.join().expect("the writer does not panic"), out)
    });
    let out = feed.1?;
    if !out.status.success() {
        return Err(LlvmError::Rejected {
            tool,
            message: String::from_utf8_lossy(&out.stderr).into_owned(),
        });
    }
    feed.0?;
    Ok(out.stdout)
}

/// The `opt` and `llc` that [`to_ptx`] runs, or which of them is missing.
pub fn find_tools() -> Result<(PathBuf, PathBuf), LlvmError> {
    Ok((find("opt", "LALO_OPT")?, find("llc", "LALO_LLC")?))
}

/// PTX for `sm_{sm}` from LLVM IR text: `opt-16 -O3`, then `llc-16 -O3` for NVPTX without FMA contraction.
pub fn to_ptx(ll: &str, sm: u32) -> Result<String, LlvmError> {
    let (opt, llc) = find_tools()?;
    let optimised = pipe("opt", opt, &["-O3".into(), "-S".into()], ll.as_bytes())?;
    let args = [
        "-O3".to_string(),
        "-march=nvptx64".into(),
        format!("-mcpu=sm_{sm}"),
        "-nvptx-fma-level=0".into(),
        "-fp-contract=off".into(),
    ];
    let ptx = pipe("llc", llc, &args, &optimised)?;
    Ok(String::from_utf8_lossy(&ptx).into_owned())
}
