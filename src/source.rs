//! Reading `.lalo` files: parse, verify, and render diagnostics with file:line:column.

use anyhow::{anyhow, Context, Result};
use lalo_ir::verify::{verify_module, VerifyOptions};
use lalo_ir::{text, Kernel, Module};
use std::io::Read;

/// A parsed and verified module with the text it came from.
pub struct Loaded {
    /// The file name as given (`-` for standard input).
    pub file: String,
    /// The verified module.
    pub module: Module,
}

/// Reads a file (or standard input for `-`).
pub fn read_source(path: &str) -> Result<String> {
    if path == "-" {
        let mut s = String::new();
        std::io::stdin()
            .read_to_string(&mut s)
            .context("cannot read standard input")?;
        return Ok(s);
    }
    std::fs::read_to_string(path).map_err(|e| anyhow!("cannot read `{path}`: {e}"))
}

/// Parses and verifies `path`; the error holds every diagnostic, rendered with a caret snippet.
pub fn load(path: &str) -> Result<Loaded> {
    let source = read_source(path)?;
    let file = if path == "-" { "<stdin>" } else { path }.to_string();
    let module = text::parse_module(&source).map_err(|e| anyhow!(e.render(&file, &source)))?;
    // Lowered code (the output of `lalo opt`) carries scratch declarations and tokens; verify it as such.
    let opts = VerifyOptions {
        stage: lalo_passes::manager::input_stage(&module),
    };
    if let Err(errors) = verify_module(&module, &opts) {
        let rendered: Vec<String> = errors.iter().map(|e| e.render(&file, &source)).collect();
        let n = errors.len();
        return Err(anyhow!(
            "{}\n{file}: {n} error{} found",
            rendered.join("\n"),
            if n == 1 { "" } else { "s" }
        ));
    }
    Ok(Loaded { file, module })
}

/// The kernel of `module` called `name`, or its only kernel when `name` is `None`.
pub fn pick_kernel<'m>(file: &str, module: &'m Module, name: Option<&str>) -> Result<&'m Kernel> {
    let names = || {
        module
            .kernels
            .iter()
            .map(|k| format!("`{}`", k.name))
            .collect::<Vec<_>>()
            .join(", ")
    };
    match name {
        Some(n) => module
            .kernel(n)
            .ok_or_else(|| anyhow!("{file}: no kernel `{n}`; kernels: {}", names())),
        None => match module.kernels.as_slice() {
            [k] => Ok(k),
            [] => Err(anyhow!("{file}: the module has no kernel")),
            _ => Err(anyhow!(
                "{file}: the module has several kernels ({}); choose one with --kernel NAME",
                names()
            )),
        },
    }
}
