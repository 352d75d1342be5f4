//! NVIDIA's assembler on a PTX module: whether it accepts it, and what it decided (registers, stack frame,
//! spills), as `ptxas -v` reports them.

use std::path::PathBuf;
use std::process::Command;

/// What `ptxas -v` reports for one entry point.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PtxasStats {
    /// Registers per thread.
    pub registers: u32,
    /// Bytes of stack frame (local memory) per thread.
    pub stack_frame_bytes: u32,
    /// Bytes stored to local memory by register spills.
    pub spill_store_bytes: u32,
    /// Bytes loaded back from spills.
    pub spill_load_bytes: u32,
}

/// Why ptxas gave no statistics.
#[derive(Debug, thiserror::Error)]
pub enum PtxasError {
    /// No ptxas was found.
    #[error(
        "ptxas not found (looked at LALO_PTXAS, PATH and {cache}): install it with `scripts/setup-ptxas`",
        cache = cache_path().display()
    )]
    NotFound,
    /// No nvdisasm was found.
    #[error(
        "nvdisasm not found (looked at LALO_NVDISASM, PATH and {cache}): install it with `scripts/setup-ptxas`",
        cache = super::sass::nvdisasm_cache_path().display()
    )]
    NvdisasmNotFound,
    /// nvdisasm failed on the cubin.
    #[error("nvdisasm failed: {0}")]
    Nvdisasm(String),
    /// ptxas could not be started or its input written.
    #[error("ptxas could not be run: {0}")]
    Io(#[from] std::io::Error),
    /// ptxas rejected the module.
    #[error("ptxas rejects the module for sm_{sm}:\n{report}")]
    Rejected {
        /// The architecture.
        sm: u32,
        /// Its messages.
        report: String,
    },
    /// Its report had no line this parser knows.
    #[error("cannot read ptxas's report: {0}")]
    Report(String),
}

/// lalo's cache folder: `${XDG_CACHE_HOME:-~/.cache}/lalo`.
pub(super) fn cache_dir() -> PathBuf {
    let cache = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
        .unwrap_or_else(|| PathBuf::from(".cache"));
    cache.join("lalo")
}

/// Where `scripts/setup-ptxas` installs ptxas.
pub fn cache_path() -> PathBuf {
    cache_dir().join("cuda-nvcc-12.9/nvidia/cuda_nvcc/bin/ptxas")
}

/// A tool to run: the path in the environment variable `var`, else `name` on `PATH`, else `cached`.
pub(super) fn find_tool(var: &str, name: &str, cached: PathBuf) -> Option<PathBuf> {
    if let Some(p) = std::env::var_os(var) {
        return Some(PathBuf::from(p));
    }
    let on_path = std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|d| d.join(name))
            .find(|p| p.is_file())
    });
    on_path.or_else(|| Some(cached).filter(|p| p.is_file()))
}

/// The ptxas to run: `LALO_PTXAS`, else `ptxas` on `PATH`, else the one `scripts/setup-ptxas` installs.
pub fn find_ptxas() -> Result<PathBuf, PtxasError> {
    find_tool("LALO_PTXAS", "ptxas", cache_path()).ok_or(PtxasError::NotFound)
}

/// What ptxas made of a module: its report read, and the cubin.
#[derive(Clone, Debug)]
pub struct Assembled {
    /// `ptxas -v`'s statistics.
    pub stats: PtxasStats,
    /// The SASS binary (an ELF cubin), for `nvdisasm`.
    pub cubin: Vec<u8>,
}

/// Assembles `ptx` for `sm_{sm}` with `ptxas -v` and reads the statistics of its one entry point.
pub fn ptxas(ptx: &str, sm: u32) -> Result<PtxasStats, PtxasError> {
    assemble(ptx, sm, None).map(|a| a.stats)
}

/// Whether `ptx` carries line info (`.loc` directives), which ptxas keeps in the cubin with `-lineinfo`.
pub fn has_line_info(ptx: &str) -> bool {
    ptx.lines().any(|l| l.trim_start().starts_with(".loc "))
}

/// Assembles `ptx` for `sm_{sm}` with `ptxas -v` (and `--maxrregcount` when `max_registers` is given, and
/// `-lineinfo` when the PTX has line info): the statistics of its one entry point and the cubin.
pub fn assemble(ptx: &str, sm: u32, max_registers: Option<u32>) -> Result<Assembled, PtxasError> {
    let exe = find_ptxas()?;
    let (src, cubin) = (temp_file("ptx"), temp_file("cubin"));
    std::fs::write(&src, ptx)?;
    let mut cmd = Command::new(&exe);
    cmd.arg(format!("-arch=sm_{sm}")).arg("-v");
    if has_line_info(ptx) {
        cmd.arg("-lineinfo");
    }
    if let Some(n) = max_registers {
        cmd.arg(format!("--maxrregcount={n}"));
    }
    let out = cmd.arg(&src).arg("-o").arg(&cubin).output();
    let binary = std::fs::read(&cubin);
    let _ = std::fs::remove_file(&src);
    let _ = std::fs::remove_file(&cubin);
    let out = out?;
    let report = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    if !out.status.success() {
        return Err(PtxasError::Rejected { sm, report });
    }
    Ok(Assembled {
        stats: parse_report(&report)?,
        cubin: binary?,
    })
}

/// A fresh temporary path with extension `ext`; parallel callers get different ones.
pub(super) fn temp_file(ext: &str) -> PathBuf {
    static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    std::env::temp_dir()
        .join(format!("lalo-ptx-{}-{n}", std::process::id()))
        .with_extension(ext)
}

/// The statistics in a `ptxas -v` report of one entry point.
pub fn parse_report(report: &str) -> Result<PtxasStats, PtxasError> {
    let number_before = |line: &str, unit: &str| -> Option<u32> {
        let at = line.find(unit)?;
        line[..at].split_whitespace().last()?.parse().ok()
    };
    let mut stats = PtxasStats::default();
    let (mut frame, mut regs) = (false, false);
    for line in report.lines() {
        if line.contains("bytes stack frame") {
            stats.stack_frame_bytes = number_before(line, "bytes stack frame")
                .ok_or_else(|| PtxasError::Report(line.to_string()))?;
            stats.spill_store_bytes = number_before(line, "bytes spill stores").unwrap_or(0);
            stats.spill_load_bytes = number_before(line, "bytes spill loads").unwrap_or(0);
            frame = true;
        }
        if line.contains("Used") && line.contains("registers") {
            stats.registers = number_before(line, "registers")
                .ok_or_else(|| PtxasError::Report(line.to_string()))?;
            regs = true;
        }
    }
    if frame && regs {
        Ok(stats)
    } else {
        Err(PtxasError::Report(report.to_string()))
    }
}
