//! The model's registers from NVIDIA's compiler: where `ptxas` is installed, each profile's occupancy and
//! latency-hiding terms use the registers ptxas gives lalo's PTX of the kernel for the profile's
//! architecture ([`super::model::Profile::sm_arch`]) instead of the liveness estimate ([`super::registers`]),
//! which is reported beside them.
//!
//! ptxas's decision depends only on the PTX text and the architecture, so results are kept for the life of
//! the process: a kernel run many times is assembled once per architecture.

use super::model::{Profile, PROFILES};
use super::Registers;
use crate::ptx::{self, PtxOptions, PtxasStats};
use crate::structured::Function;
use lalo_ir::{BoundsPolicy, Kernel};
use std::collections::HashMap;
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
}

/// The registers per profile ([`PROFILES`] order) for `k` (structured form `f`, built under `bounds`).
pub fn profile_registers(
    k: &Kernel,
    f: &Function,
    bounds: BoundsPolicy,
    estimate: &Registers,
    from: RegistersFrom,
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
            };
            match from {
                RegistersFrom::Estimate => by_estimate(None),
                RegistersFrom::Ptxas => match ptxas_stats(k, f, bounds, p) {
                    Ok(s) => ProfileRegisters {
                        profile: p.key,
                        sm: p.sm_arch,
                        registers: s.registers,
                        source: RegistersFrom::Ptxas,
                        estimate: estimate.live_words,
                        spill_store_bytes: s.spill_store_bytes,
                        note: None,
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

type Cache = Mutex<HashMap<(String, u32), Result<PtxasStats, String>>>;

/// ptxas's statistics of lalo's PTX of `k` for `p`'s architecture, from the process's cache when it was
/// assembled before.
fn ptxas_stats(
    k: &Kernel,
    f: &Function,
    bounds: BoundsPolicy,
    p: &Profile,
) -> Result<PtxasStats, String> {
    static CACHE: OnceLock<Cache> = OnceLock::new();
    let text = ptx::emit_structured(
        k,
        f,
        &PtxOptions {
            bounds,
            sm: p.sm_arch,
            ..Default::default()
        },
    );
    let key = (text, p.sm_arch);
    let cache = CACHE.get_or_init(Default::default);
    if let Some(hit) = cache.lock().expect("the cache is not poisoned").get(&key) {
        return hit.clone();
    }
    let got = ptx::ptxas(&key.0, p.sm_arch).map_err(|e| e.to_string());
    cache
        .lock()
        .expect("the cache is not poisoned")
        .insert(key, got.clone());
    got
}
