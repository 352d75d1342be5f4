//! The machine code ptxas chose: the cubin disassembled by NVIDIA's `nvdisasm`, its instructions counted by
//! kind (local-memory traffic is `LDL`/`STL`), and the occupancy the registers allow.

use super::ptxas::{cache_dir, find_tool, temp_file, Assembled, PtxasError, PtxasStats};
use std::path::PathBuf;
use std::process::Command;

/// Where `scripts/setup-ptxas` installs nvdisasm.
pub fn nvdisasm_cache_path() -> PathBuf {
    cache_dir().join("cuda-nvdisasm-13.5/nvidia/cu13/bin/nvdisasm")
}

/// The nvdisasm to run: `LALO_NVDISASM`, else `nvdisasm` on `PATH`, else the one `scripts/setup-ptxas`
/// installs.
pub fn find_nvdisasm() -> Result<PathBuf, PtxasError> {
    find_tool("LALO_NVDISASM", "nvdisasm", nvdisasm_cache_path())
        .ok_or(PtxasError::NvdisasmNotFound)
}

/// The SASS of `cubin`, as `nvdisasm -c` prints it.
pub fn disassemble(cubin: &[u8]) -> Result<String, PtxasError> {
    disassemble_with(cubin, false)
}

/// The SASS of `cubin`, as `nvdisasm -c` prints it, with `-g` (`//## File "...", line N` before the
/// instructions of each source line) when `lines` is set and the cubin has line info.
pub fn disassemble_with(cubin: &[u8], lines: bool) -> Result<String, PtxasError> {
    let exe = find_nvdisasm()?;
    let path = temp_file("cubin");
    std::fs::write(&path, cubin)?;
    let mut cmd = Command::new(exe);
    cmd.arg("-c");
    if lines {
        cmd.arg("-g");
    }
    let out = cmd.arg(&path).output();
    let _ = std::fs::remove_file(&path);
    let out = out?;
    if !out.status.success() {
        return Err(PtxasError::Nvdisasm(
            String::from_utf8_lossy(&out.stderr).into_owned(),
        ));
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// What a SASS instruction is, for the breakdown.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SassKind {
    /// `LDL`: a load from local memory (a spill reload or a `.local` array).
    LocalLoad,
    /// `STL`.
    LocalStore,
    /// `LDG`.
    GlobalLoad,
    /// `STG`.
    GlobalStore,
    /// `LD`: a load through a generic address (LLVM's PTX uses these where it cannot prove the state space).
    GenericLoad,
    /// `ST`.
    GenericStore,
    /// Other memory: constant and shared accesses, atomics.
    OtherMemory,
    /// Control flow: branches, exits, reconvergence.
    Branch,
    /// Floating-point arithmetic and comparison.
    Float,
    /// Integer and logic arithmetic and comparison, selects.
    Integer,
    /// Conversions between floats and integers.
    Conversion,
    /// Moves, special-register reads and the rest.
    Other,
}

/// The kind of the SASS opcode `op` (`IMAD.MOV.U32`, `@P0 EXIT` without the guard, ...).
pub fn classify(op: &str) -> SassKind {
    let base = op.split('.').next().unwrap_or(op);
    // The uniform datapath's `U` twins (UIADD3, ULOP3, ...) count with their vector forms.
    let plain = match base {
        "ULDC" | "UMOV" => base,
        b if b.len() > 2 && b.starts_with('U') => &b[1..],
        b => b,
    };
    match plain {
        "LDL" => SassKind::LocalLoad,
        "STL" => SassKind::LocalStore,
        "LDG" => SassKind::GlobalLoad,
        "STG" => SassKind::GlobalStore,
        "LD" => SassKind::GenericLoad,
        "ST" => SassKind::GenericStore,
        "LDS" | "STS" | "LDC" | "ULDC" | "ATOM" | "ATOMG" | "ATOMS" | "RED" | "LDSM" => {
            SassKind::OtherMemory
        }
        "BRA" | "BRX" | "JMP" | "JMX" | "EXIT" | "RET" | "CALL" | "BSSY" | "BSYNC" | "BREAK"
        | "WARPSYNC" | "BMOV" | "BPT" | "KILL" | "YIELD" => SassKind::Branch,
        "F2I" | "I2F" | "F2F" | "FRND" | "I2I" | "F2FP" | "I2FP" => SassKind::Conversion,
        "FADD" | "FMUL" | "FFMA" | "FSETP" | "FSET" | "FSEL" | "FMNMX" | "FCHK" | "MUFU"
        | "FSWZADD" | "DADD" | "DMUL" | "DFMA" | "DSETP" | "HADD2" | "HMUL2" | "HFMA2" => {
            SassKind::Float
        }
        "IMAD" | "IADD3" | "IADD" | "ISETP" | "IMNMX" | "IABS" | "LOP3" | "LOP" | "SHF" | "SHL"
        | "SHR" | "SEL" | "LEA" | "POPC" | "FLO" | "BREV" | "PRMT" | "PLOP3" | "IMUL" | "VIADD"
        | "VIMNMX" | "BMSK" | "SGXT" | "IDP" | "P2R" | "R2P" => SassKind::Integer,
        _ => SassKind::Other,
    }
}

/// The instructions of a SASS listing, by kind. Padding `NOP`s after the last `EXIT` are not counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SassStats {
    /// Every instruction but the `NOP`s.
    pub instructions: u32,
    pub local_loads: u32,
    pub local_stores: u32,
    pub global_loads: u32,
    pub global_stores: u32,
    pub generic_loads: u32,
    pub generic_stores: u32,
    pub other_memory: u32,
    pub branches: u32,
    pub float: u32,
    pub integer: u32,
    pub conversions: u32,
    pub other: u32,
}

impl SassStats {
    /// Adds `o`'s counts to these.
    pub fn add(&mut self, o: &SassStats) {
        self.instructions += o.instructions;
        self.local_loads += o.local_loads;
        self.local_stores += o.local_stores;
        self.global_loads += o.global_loads;
        self.global_stores += o.global_stores;
        self.generic_loads += o.generic_loads;
        self.generic_stores += o.generic_stores;
        self.other_memory += o.other_memory;
        self.branches += o.branches;
        self.float += o.float;
        self.integer += o.integer;
        self.conversions += o.conversions;
        self.other += o.other;
    }
}

/// The opcodes of a listing of `nvdisasm -c`, in order (guards dropped).
pub fn opcodes(sass: &str) -> Vec<&str> {
    sass.lines()
        .filter_map(|line| {
            let (_, rest) = line.trim_start().strip_prefix("/*")?.split_once("*/")?;
            let mut words = rest.split_whitespace();
            let mut op = words.next()?;
            if op.starts_with('@') {
                op = words.next()?;
            }
            // `NOP;` has no space before its semicolon.
            Some(op.trim_end_matches(';'))
        })
        .collect()
}

/// Counts the instructions of a listing of `nvdisasm -c` by kind.
pub fn sass_stats(sass: &str) -> SassStats {
    let mut s = SassStats::default();
    for op in opcodes(sass) {
        if op == "NOP" {
            continue;
        }
        s.instructions += 1;
        let n = match classify(op) {
            SassKind::LocalLoad => &mut s.local_loads,
            SassKind::LocalStore => &mut s.local_stores,
            SassKind::GlobalLoad => &mut s.global_loads,
            SassKind::GlobalStore => &mut s.global_stores,
            SassKind::GenericLoad => &mut s.generic_loads,
            SassKind::GenericStore => &mut s.generic_stores,
            SassKind::OtherMemory => &mut s.other_memory,
            SassKind::Branch => &mut s.branches,
            SassKind::Float => &mut s.float,
            SassKind::Integer => &mut s.integer,
            SassKind::Conversion => &mut s.conversions,
            SassKind::Other => &mut s.other,
        };
        *n += 1;
    }
    s
}

/// The instructions of a listing of `nvdisasm -c -g` by kind per source line (the line of the last
/// `//## File ..., line N` comment before them); instructions before any such comment are under line 0.
pub fn sass_by_line(sass: &str) -> std::collections::BTreeMap<u32, SassStats> {
    let mut out = std::collections::BTreeMap::new();
    let mut line = 0u32;
    let mut chunk = String::new();
    let mut flush = |line: u32, chunk: &mut String| {
        if !chunk.is_empty() {
            let s = sass_stats(chunk);
            let e: &mut SassStats = out.entry(line).or_default();
            e.add(&s);
            chunk.clear();
        }
    };
    for l in sass.lines() {
        if let Some(rest) = l.trim_start().strip_prefix("//##") {
            let n = rest.rsplit_once("line ").and_then(|(_, n)| {
                n.trim()
                    .trim_end_matches(|c: char| !c.is_ascii_digit())
                    .parse()
                    .ok()
            });
            if let Some(n) = n {
                flush(line, &mut chunk);
                line = n;
            }
            continue;
        }
        chunk.push_str(l);
        chunk.push('\n');
    }
    flush(line, &mut chunk);
    out
}

/// The limits of one SM that bound occupancy, per compute capability (CUDA C++ Programming Guide, table
/// "Technical Specifications per Compute Capability": 65,536 registers allocated 256 per warp on all of these).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SmLimits {
    pub max_warps: u32,
    pub max_blocks: u32,
    pub registers: u32,
}

/// The limits of `sm_{sm}`, for the architectures the guide's table lists from 7.0 on.
pub fn sm_limits(sm: u32) -> Option<SmLimits> {
    let (max_warps, max_blocks) = match sm {
        70 | 72 | 80 | 90 => (64, 32),
        75 => (32, 16),
        86 | 87 => (48, 16),
        89 => (48, 24),
        _ => return None,
    };
    Some(SmLimits {
        max_warps,
        max_blocks,
        registers: 65_536,
    })
}

/// Resident warps per SM for blocks of `block_threads` using `registers` each, and the limit that binds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Occupancy {
    pub warps: u32,
    pub max_warps: u32,
    /// `registers`, `blocks` (the SM's block limit) or `warps` (its warp limit).
    pub limit: &'static str,
}

impl Occupancy {
    /// Resident warps over the SM's maximum.
    pub fn fraction(&self) -> f64 {
        f64::from(self.warps) / f64::from(self.max_warps)
    }
}

/// The occupancy of a kernel of `registers` per thread in blocks of `block_threads` on `limits`.
pub fn occupancy(registers: u32, block_threads: u32, limits: &SmLimits) -> Occupancy {
    let warps_per_block = block_threads.div_ceil(32).max(1);
    let regs_per_warp = (registers.max(1) * 32).div_ceil(256) * 256;
    let by_regs = limits.registers / regs_per_warp / warps_per_block;
    let by_warps = limits.max_warps / warps_per_block;
    let (blocks, limit) = [
        (by_regs, "registers"),
        (limits.max_blocks, "blocks"),
        (by_warps, "warps"),
    ]
    .into_iter()
    .min_by_key(|&(b, _)| b)
    .expect("three limits");
    Occupancy {
        warps: blocks * warps_per_block,
        max_warps: limits.max_warps,
        limit,
    }
}

/// Everything NVIDIA's tools say about one module for one architecture.
#[derive(Clone, Debug)]
pub struct PtxReport {
    pub sm: u32,
    pub ptxas: PtxasStats,
    pub sass: SassStats,
    /// For the runtime's blocks of 64 threads; `None` for an architecture without a table here.
    pub occupancy: Option<Occupancy>,
    /// The listing.
    pub listing: String,
}

/// Assembles `ptx` for `sm_{sm}` (with `--maxrregcount` when given), disassembles the cubin and counts it.
pub fn report(ptx: &str, sm: u32, max_registers: Option<u32>) -> Result<PtxReport, PtxasError> {
    let Assembled { stats, cubin } = super::ptxas::assemble(ptx, sm, max_registers)?;
    let listing = disassemble(&cubin)?;
    Ok(PtxReport {
        sm,
        ptxas: stats,
        sass: sass_stats(&listing),
        occupancy: sm_limits(sm).map(|l| occupancy(stats.registers, 64, &l)),
        listing,
    })
}

impl std::fmt::Display for PtxReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (p, s) = (&self.ptxas, &self.sass);
        write!(
            f,
            "sm_{}: {} registers, {} bytes stack frame, {} bytes spill stores, {} bytes spill loads; SASS {} \
             instructions: {} local loads, {} local stores, {} global loads, {} global stores, {} generic loads, \
             {} generic stores, {} other memory, \
             {} branches, {} float, {} integer, {} conversions, {} other",
            self.sm,
            p.registers,
            p.stack_frame_bytes,
            p.spill_store_bytes,
            p.spill_load_bytes,
            s.instructions,
            s.local_loads,
            s.local_stores,
            s.global_loads,
            s.global_stores,
            s.generic_loads,
            s.generic_stores,
            s.other_memory,
            s.branches,
            s.float,
            s.integer,
            s.conversions,
            s.other
        )?;
        match self.occupancy {
            Some(o) => write!(
                f,
                "; occupancy {:.0}% ({} of {} warps, bound by {})",
                100.0 * o.fraction(),
                o.warps,
                o.max_warps,
                o.limit
            ),
            None => write!(f, "; occupancy: no table for sm_{}", self.sm),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn listings_are_counted_by_kind_without_padding() {
        let listing = "raytrace:\n\
            \x20       /*0000*/                   IMAD.MOV.U32 R1, RZ, RZ, c[0x0][0x28] ;\n\
            \x20       /*0010*/                   LDG.E R5, [R8.64+0xc] ;\n\
            \x20       /*0020*/               @P0 EXIT ;\n\
            \x20       /*0030*/                   STL [R1+0x4], R2 ;\n\
            \x20       /*0040*/              @!P1 LDL R3, [R1+0x8] ;\n\
            \x20       /*0050*/                   FFMA R3, R3, R4, R5 ;\n\
            \x20       /*0060*/                   F2I.TRUNC.NTZ R6, R3 ;\n\
            \x20       /*0070*/                   UIADD3 UR4, UR4, 0x1, URZ ;\n\
            \x20       /*0080*/                   STG.E [R8.64], R6 ;\n\
            \x20       /*0088*/                   LD.E R7, [R4.64] ;\n\
            \x20       /*0090*/                   BRA 0x90;\n\
            \x20       /*00a0*/                   NOP;\n";
        let s = sass_stats(listing);
        assert_eq!(s.instructions, 11);
        assert_eq!(
            (s.generic_loads, s.generic_stores, s.other_memory),
            (1, 0, 0)
        );
        assert_eq!(
            (
                s.local_loads,
                s.local_stores,
                s.global_loads,
                s.global_stores
            ),
            (1, 1, 1, 1)
        );
        assert_eq!(
            (s.branches, s.float, s.integer, s.conversions, s.other),
            (2, 1, 2, 1, 0)
        );
    }

    #[test]
    fn line_info_attributes_each_instruction_to_the_last_line_named() {
        let listing = "k:\n\
            \x20       /*0000*/                   IMAD.MOV.U32 R1, RZ, RZ, c[0x0][0x28] ;\n\
            \t//## File \"k.structured\", line 3\n\
            \x20       /*0010*/                   LDL R3, [R1+0x8] ;\n\
            \x20       /*0020*/                   FADD R3, R3, R3 ;\n\
            \t//## File \"k.structured\", line 1\n\
            \x20       /*0030*/                   STL [R1+0x4], R2 ;\n\
            \t//## File \"k.structured\", line 3\n\
            \x20       /*0040*/                   EXIT ;\n\
            \x20       /*0050*/                   NOP;\n";
        let by = sass_by_line(listing);
        assert_eq!(by.keys().copied().collect::<Vec<_>>(), [0, 1, 3]);
        assert_eq!((by[&0].instructions, by[&0].integer), (1, 1));
        assert_eq!((by[&1].instructions, by[&1].local_stores), (1, 1));
        assert_eq!(
            (by[&3].instructions, by[&3].local_loads, by[&3].branches),
            (3, 1, 1)
        );
        let total: u32 = by.values().map(|s| s.instructions).sum();
        assert_eq!(total, sass_stats(listing).instructions);
    }

    #[test]
    fn occupancy_follows_the_guides_limits() {
        let ga10x = sm_limits(86).unwrap();
        // 48 registers: 1,536 per warp, 42 warps by registers, 21 blocks of 2 warps; the 16-block limit binds.
        let o = occupancy(48, 64, &ga10x);
        assert_eq!((o.warps, o.limit), (32, "blocks"));
        // 128 registers: 4,096 per warp, 16 warps, 8 blocks.
        assert_eq!(occupancy(128, 64, &ga10x).warps, 16);
        assert_eq!(occupancy(128, 64, &ga10x).limit, "registers");
        let h100 = sm_limits(90).unwrap();
        // 32 registers: 64 warps by registers; the 64-warp limit and the 32-block limit both allow 64.
        assert_eq!(occupancy(32, 64, &h100).warps, 64);
        assert_eq!(occupancy(255, 64, &h100).warps, 8);
        assert!(sm_limits(61).is_none());
    }
}
