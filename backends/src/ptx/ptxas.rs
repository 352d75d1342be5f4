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

/// Where `scripts/setup-ptxas` installs ptxas.
pub fn cache_path() -> PathBuf {
    let cache = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
        .unwrap_or_else(|| PathBuf::from(".cache"));
    cache.join("lalo/cuda-nvcc-12.9/nvidia/cuda_nvcc/bin/ptxas")
}

/// The ptxas to run: `LALO_PTXAS`, else `ptxas` on `PATH`, else the one `scripts/setup-ptxas` installs.
pub fn find_ptxas() -> Result<PathBuf, PtxasError> {
    if let Some(p) = std::env::var_os("LALO_PTXAS") {
        return Ok(PathBuf::from(p));
    }
    let on_path = std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|d| d.join("ptxas"))
            .find(|p| p.is_file())
    });
    on_path
        .or_else(|| Some(cache_path()).filter(|p| p.is_file()))
        .ok_or(PtxasError::NotFound)
}

/// Assembles `ptx` for `sm_{sm}` with `ptxas -v` and reads the statistics of its one entry point.
pub fn ptxas(ptx: &str, sm: u32) -> Result<PtxasStats, PtxasError> {
    let exe = find_ptxas()?;
    // Parallel callers: a counter keeps the temporary files apart.
    static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let stem = std::env::temp_dir().join(format!("lalo-ptxas-{}-{n}", std::process::id()));
    let (src, cubin) = (stem.with_extension("ptx"), stem.with_extension("cubin"));
    std::fs::write(&src, ptx)?;
    let out = Command::new(&exe)
        .arg(format!("-arch=sm_{sm}"))
        .arg("-v")
        .arg(&src)
        .arg("-o")
        .arg(&cubin)
        .output();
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
    parse_report(&report)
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
