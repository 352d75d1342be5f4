//! The model's registers from NVIDIA's compiler: where `ptxas` is installed, each profile's occupancy and
//! latency-hiding terms use the registers ptxas gives lalo's PTX of the kernel for the profile's
//! architecture ([`super::model::Profile::sm_arch`]) instead of the liveness estimate ([`super::registers`]),
//! which is reported beside them.
//!
//! The model's dynamic counts are set against NVIDIA's code the same way: the PTX carries a `.loc` per
//! statement of the structured form, `nvdisasm -g` attributes each SASS instruction to one, and the SASS of
//! each statement weighted by the warp executions the model counted for it ([`super::Counters::statements`];
//! the entry's code before the first statement once per warp) gives the warp instructions, and the
//! local-memory instructions (`LDL`, `STL`), ptxas's code would issue on the model's run ([`WeightedSass`]).
//!
//! ptxas's decision depends only on the PTX text and the architecture, so results are kept for the life of
//! the process: a kernel run many times is assembled once per architecture.

use super::model::{Profile, PROFILES};
use super::{Counters, Registers};
use crate::ptx::{self, PtxOptions, PtxasStats, SassStats};
use crate::structured::Function;
use lalo_ir::{BoundsPolicy, Kernel};
use std::collections::{BTreeMap, HashMap};
use std::sync::{Mutex, OnceLock};

/// Where the model's registers per thread come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RegistersFrom {
    /// The model's liveness estimate.
    #[default]
    Estimate,
    /// ptxas, where it is installed and accepts the kernel; else the estimate, with the reason.
    Ptxas,
}

impl RegistersFrom {
    /// Both, in the order `--help` lists them.
    pub const ALL: [RegistersFrom; 2] = [RegistersFrom::Ptxas, RegistersFrom::Estimate];

    /// `estimate` or `ptxas`.
    pub fn name(self) -> &'static str {
        match self {
            RegistersFrom::Estimate => "estimate",
            RegistersFrom::Ptxas => "ptxas",
        }
    }
}

/// The registers one profile is modelled with.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ProfileRegisters {
    /// The profile's key.
    pub profile: &'static str,
    /// Its architecture, as N of sm_N.
    pub sm: u32,
    /// Registers per thread the model uses.
    pub registers: u32,
    /// Where they come from: [`RegistersFrom::Ptxas`] or [`RegistersFrom::Estimate`].
    pub source: RegistersFrom,
    /// The model's own estimate (live words), beside ptxas's.
    pub estimate: u32,
    /// ptxas's spill stores in bytes (0 for the estimate).
    pub spill_store_bytes: u32,
    /// Why the estimate is used where ptxas was asked for.
    pub note: Option<String>,
    /// ptxas's SASS weighted by the model's statement counts (where ptxas and nvdisasm ran).
    pub sass: Option<WeightedSass>,
}

/// ptxas's code on the model's run: each statement's SASS times the warp executions the model counted.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct WeightedSass {
    /// Warp instructions (padding `NOP`s left out).
    pub instructions: u64,
    /// Warp local-memory instructions (`LDL`, `STL`: `.local` arrays and spills).
    pub local: u64,
}

/// The weighting of `by_line` (SASS per `.loc` line; line 0 before the first) by the counts of `c`.
pub fn weigh(by_line: &BTreeMap<u32, SassStats>, c: &Counters) -> WeightedSass {
    let mut w = WeightedSass::default();
    for (&line, s) in by_line {
        let runs = match line {
            0 => c.warps,
            n => c.statements.get(n as usize - 1).copied().unwrap_or(0),
        };
        w.instructions += u64::from(s.instructions) * runs;
        w.local += u64::from(s.local_loads + s.local_stores) * runs;
    }
    w
}

/// The registers per profile ([`PROFILES`] order) for `k` (structured form `f`, built under `bounds`), and
/// with ptxas the SASS weighted by the counts `c` of the model's run.
pub fn profile_registers(
    k: &Kernel,
    f: &Function,
    bounds: BoundsPolicy,
    estimate: &Registers,
    from: RegistersFrom,
    c: &Counters,
) -> Vec<ProfileRegisters> {
    PROFILES
        .iter()
        .map(|p| {
            let by_estimate = |note: Option<String>| ProfileRegisters {
                profile: p.key,
                sm: p.sm_arch,
                registers: estimate.live_words,
                source: RegistersFrom::Estimate,
                estimate: estimate.live_words,
                spill_store_bytes: 0,
                note,
                sass: None,
            };
            match from {
                RegistersFrom::Estimate => by_estimate(None),
                RegistersFrom::Ptxas => match ptxas_stats(k, f, bounds, p) {
                    Ok(a) => ProfileRegisters {
                        profile: p.key,
                        sm: p.sm_arch,
                        registers: a.stats.registers,
                        source: RegistersFrom::Ptxas,
                        estimate: estimate.live_words,
                        spill_store_bytes: a.stats.spill_store_bytes,
                        note: None,
                        sass: a.by_line.as_ref().map(|b| weigh(b, c)),
                    },
                    Err(e) => by_estimate(Some(e)),
                },
            }
        })
        .collect()
}

/// Assembles `k`'s PTX for every profile ahead of its runs (so that a timed run does not wait on ptxas);
/// nothing happens for a kernel without a structured form (its run reports why).
pub fn prepare(k: &Kernel, bounds: BoundsPolicy) {
    if let Ok(f) = crate::structured::build(k, bounds) {
        for p in &PROFILES {
            let _ = ptxas_stats(k, &f, bounds, p);
        }
    }
}

/// What ptxas made of a kernel's PTX with line info.
#[derive(Clone, Debug)]
struct Assembled {
    stats: PtxasStats,
    /// The SASS per `.loc` line; `None` where nvdisasm is absent or failed.
    by_line: Option<BTreeMap<u32, SassStats>>,
}

type Cache = Mutex<HashMap<(String, u32), Result<Assembled, String>>>;

/// ptxas's statistics of lalo's PTX of `k` (with line info) for `p`'s architecture and its SASS per
/// statement, from the process's cache when it was assembled before.
fn ptxas_stats(
    k: &Kernel,
    f: &Function,
    bounds: BoundsPolicy,
    p: &Profile,
) -> Result<Assembled, String> {
    static CACHE: OnceLock<Cache> = OnceLock::new();
    let text = ptx::emit_structured(
        k,
        f,
        &PtxOptions {
            bounds,
            sm: p.sm_arch,
            line_info: true,
            ..Default::default()
        },
    );
    let key = (text, p.sm_arch);
    let cache = CACHE.get_or_init(Default::default);
    if let Some(hit) = cache.lock().expect("the cache is not poisoned").get(&key) {
        return hit.clone();
    }
    let got = ptx::assemble(&key.0, p.sm_arch, None)
        .map(|a| Assembled {
            stats: a.stats,
            by_line: ptx::disassemble_with(&a.cubin, true)
                .ok()
                .map(|l| ptx::sass_by_line(&l)),
        })
        .map_err(|e| e.to_string());
    cache
        .lock()
        .expect("the cache is not poisoned")
        .insert(key, got.clone());
    got
}
