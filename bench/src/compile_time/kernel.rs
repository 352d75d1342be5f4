//! What a compile cell compiles: the kernel (lalo's traversal kernel or a `.lalo` file sized by
//! substitution), and the lists of lowerings and stack sizes a sweep is given.

use anyhow::{anyhow, bail, Context, Result};
use lalo_ir::Kernel;
use lalo_passes::lower::Approach;
use std::path::PathBuf;

/// Where the kernel of a sweep comes from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum KernelSource {
    /// lalo's BVH traversal kernel.
    Raytrace,
    /// The traversal kernel with a stack of whole node records (`--stack-element node`).
    RaytraceRecords,
    /// The traversal kernel of the 4-wide BVH (`--bvh-width 4`).
    RaytraceWide,
    /// A `.lalo` file whose `vec_fill<L>` lengths become `N`.
    File(PathBuf),
}

impl KernelSource {
    /// `raytrace` or a file path.
    pub fn parse(s: &str) -> KernelSource {
        if s == "raytrace" {
            KernelSource::Raytrace
        } else if s == "raytrace-records" {
            KernelSource::RaytraceRecords
        } else if s == "raytrace-wide" {
            KernelSource::RaytraceWide
        } else {
            KernelSource::File(PathBuf::from(s))
        }
    }

    /// The name written in the CSV: `raytrace` or the file's stem.
    pub fn name(&self) -> String {
        match self {
            KernelSource::Raytrace => "raytrace".into(),
            KernelSource::RaytraceRecords => "raytrace-records".into(),
            KernelSource::RaytraceWide => "raytrace-wide".into(),
            KernelSource::File(p) => p.file_stem().map_or_else(
                || p.display().to_string(),
                |s| s.to_string_lossy().into_owned(),
            ),
        }
    }

    /// The argument that names this kernel on the command line.
    pub fn arg(&self) -> String {
        match self {
            KernelSource::Raytrace => "raytrace".into(),
            KernelSource::RaytraceRecords => "raytrace-records".into(),
            KernelSource::RaytraceWide => "raytrace-wide".into(),
            KernelSource::File(p) => p.display().to_string(),
        }
    }

    /// The kernel with a stack (all vectors) of length `n`, verified.
    pub fn build(&self, n: u32) -> Result<Kernel> {
        match self {
            KernelSource::Raytrace => lalo_raytrace::kernel::traversal_kernel(
                &lalo_raytrace::kernel::KernelConfig::new(n),
            ),
            KernelSource::RaytraceRecords => {
                lalo_raytrace::kernel::traversal_kernel(&lalo_raytrace::kernel::KernelConfig {
                    stack_element: lalo_raytrace::kernel::StackElement::Node,
                    ..lalo_raytrace::kernel::KernelConfig::new(n)
                })
            }
            KernelSource::RaytraceWide => {
                lalo_raytrace::kernel::traversal_kernel(&lalo_raytrace::kernel::KernelConfig {
                    bvh_width: 4,
                    ..lalo_raytrace::kernel::KernelConfig::new(n)
                })
            }
            KernelSource::File(path) => {
                let file = path.display().to_string();
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("cannot read `{file}`"))?;
                let (text, found) = substitute_size(&text, n);
                if found == 0 {
                    bail!("{file}: no `vec_fill<L>` to give the length {n}: the kernel has no vector to lower");
                }
                let module = lalo_ir::text::parse_module(&text).map_err(|e| {
                    anyhow!(
                        "{} (after setting vec_fill lengths to {n})",
                        e.render(&file, &text)
                    )
                })?;
                let errors = lalo_ir::verify::verify_module(&module, &Default::default()).err();
                if let Some(errors) = errors {
                    let rendered: Vec<String> =
                        errors.iter().map(|e| e.render(&file, &text)).collect();
                    bail!(
                        "{}\n(after setting vec_fill lengths to {n})",
                        rendered.join("\n")
                    );
                }
                let mut kernels = module.kernels;
                match kernels.len() {
                    1 => Ok(kernels.remove(0)),
                    k => bail!(
                        "{file}: the benchmark needs a file with one kernel, this one has {k}"
                    ),
                }
            }
        }
    }
}

/// Replaces the length of every `vec_fill<L>` outside `//` comments by `n`; returns the text and how many
/// were replaced.
pub fn substitute_vec_len(text: &str, n: u32) -> (String, usize) {
    const KEY: &str = "vec_fill";
    let mut out = String::with_capacity(text.len());
    let mut count = 0;
    for line in text.split_inclusive('\n') {
        let (code, comment) = match line.find("//") {
            Some(i) => line.split_at(i),
            None => (line, ""),
        };
        let mut rest = code;
        while let Some(i) = rest.find(KEY) {
            let before_ok = rest[..i]
                .chars()
                .next_back()
                .is_none_or(|c| !(c.is_ascii_alphanumeric() || c == '_'));
            out.push_str(&rest[..i + KEY.len()]);
            rest = &rest[i + KEY.len()..];
            if !before_ok {
                continue;
            }
            // `<` INT `>`, with optional blanks around the number.
            let after = rest.trim_start();
            let Some(inner) = after.strip_prefix('<') else {
                continue;
            };
            let Some(close) = inner.find('>') else {
                continue;
            };
            if inner[..close]
                .trim()
                .chars()
                .all(|c| c.is_ascii_alphanumeric())
                && !inner[..close].trim().is_empty()
            {
                out.push_str(&format!("<{n}>"));
                rest = &inner[close + 1..];
                count += 1;
            }
        }
        out.push_str(rest);
        out.push_str(comment);
    }
    (out, count)
}

/// Sets a file's size to `n`: every `vec_fill<L>` becomes `vec_fill<n>` and, when all of them have one `L`,
/// every literal token `Lu` outside comments becomes `nu`; returns the text and the `vec_fill`s replaced.
pub fn substitute_size(text: &str, n: u32) -> (String, usize) {
    let lens = vec_fill_lens(text);
    let (out, count) = substitute_vec_len(text, n);
    match lens.first() {
        Some(&l) if lens.iter().all(|&x| x == l) => (substitute_u32_literal(&out, l, n), count),
        _ => (out, count),
    }
}

/// The lengths of the `vec_fill<L>` outside comments, in order (those that are decimal numbers).
fn vec_fill_lens(text: &str) -> Vec<u32> {
    let mut lens = Vec::new();
    for line in text.lines() {
        let code = line.find("//").map_or(line, |i| &line[..i]);
        for (i, _) in code.match_indices("vec_fill") {
            let rest = code[i + "vec_fill".len()..].trim_start();
            if let Some(inner) = rest.strip_prefix('<') {
                if let Some(Ok(l)) = inner.find('>').map(|c| inner[..c].trim().parse::<u32>()) {
                    lens.push(l);
                }
            }
        }
    }
    lens
}

/// Replaces every literal token `{from}u` outside comments by `{to}u`.
fn substitute_u32_literal(text: &str, from: u32, to: u32) -> String {
    let key = format!("{from}u");
    let word = |c: char| c.is_ascii_alphanumeric() || c == '_' || c == '.';
    let mut out = String::with_capacity(text.len());
    for line in text.split_inclusive('\n') {
        let (code, comment) = line.find("//").map_or((line, ""), |i| line.split_at(i));
        let mut last = 0;
        for (i, _) in code.match_indices(&key) {
            let before = code[..i].chars().next_back();
            let after = code[i + key.len()..].chars().next();
            if before.is_none_or(|c| !word(c) && c != '-') && after.is_none_or(|c| !word(c)) {
                out.push_str(&code[last..i]);
                out.push_str(&format!("{to}u"));
                last = i + key.len();
            }
        }
        out.push_str(&code[last..]);
        out.push_str(comment);
    }
    out
}

/// One lowering of the study: an entry of the lowering registry, named `approach/variant`.
pub type Lowering = Approach;

/// Every lowering of the study, in the order of the tables.
pub const LOWERINGS: &[Lowering] = &Approach::ALL;

/// The lowering named `approach` with `variant` (`-` or empty for none), as a cell is given it.
pub fn find_lowering(approach: &str, variant: &str) -> Result<Lowering> {
    let variant = Some(variant).filter(|v| !v.is_empty() && *v != "-");
    Ok(Approach::from_pair(approach, variant)?)
}

/// Parses `--approach`: a comma-separated list of `APPROACH` (all its variants) or `APPROACH/VARIANT`,
/// or `all`.
pub fn parse_lowerings(list: &str) -> Result<Vec<Lowering>> {
    let mut out: Vec<Lowering> = Vec::new();
    for item in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let chosen: Vec<Lowering> = match item.split_once('/') {
            _ if item == "all" => LOWERINGS.to_vec(),
            Some(_) => vec![item.parse::<Approach>()?],
            None => {
                let all: Vec<Lowering> = LOWERINGS
                    .iter()
                    .copied()
                    .filter(|l| l.family() == item)
                    .collect();
                if all.is_empty() {
                    bail!(
                        "--approach: unknown approach `{item}`; known: all, {} (or APPROACH/VARIANT, e.g. \
                         expand-tuples/binary)",
                        Approach::APPROACHES.join(", ")
                    );
                }
                all
            }
        };
        for l in chosen {
            if !out.contains(&l) {
                out.push(l);
            }
        }
    }
    if out.is_empty() {
        bail!("--approach: give at least one approach");
    }
    Ok(out)
}

/// Parses a comma-separated list of stack sizes (each 1 to 1024), keeping its order.
pub fn parse_stacks(list: &str) -> Result<Vec<u32>> {
    let mut out = Vec::new();
    for item in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        match item.parse::<u32>() {
            Ok(n) if (1..=lalo_ir::types::MAX_VEC_LEN).contains(&n) => out.push(n),
            _ => bail!(
                "--stack: `{item}` is not a stack size from 1 to {}",
                lalo_ir::types::MAX_VEC_LEN
            ),
        }
    }
    if out.is_empty() {
        bail!("--stack: give at least one size");
    }
    Ok(out)
}
