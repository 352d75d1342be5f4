//! The GPU decision: each candidate lowered and run in the SIMT model on the kernel's inputs, its registers
//! from ptxas for the profile's architecture (the model's liveness estimate where ptxas is absent, and the
//! detail says so), its time the cache-aware roofline's ([`lalo_backends::simt::model::estimate_cached`]).
//! The model decides: this is a prediction, and a regret against it is zero by construction.

use crate::features::Features;
use crate::{lower, Basis, Candidate, Cost, Decision};
use anyhow::Result;
use lalo_backends::inputs::Inputs;
use lalo_backends::simt::model::{self, Profile};
use lalo_backends::simt::{self, RegistersFrom, SimtOptions};
use lalo_ir::{BoundsPolicy, Kernel};
use lalo_passes::lower::LOWERINGS;
use lalo_passes::Approach;

/// The GPU decision for `k` on profile `p`, modelled on `inputs`: every candidate with the caches where
/// every one's trace could be replayed, else every one without them (one model for all).
pub fn choose(
    k: &Kernel,
    p: &'static Profile,
    inputs: &Inputs,
    bounds: BoundsPolicy,
) -> Result<Decision> {
    let features = Features::of(k)?;
    let name = format!("sm_{}", p.sm_arch);
    if features.groups.is_empty() {
        return Ok(Decision::identity(k, &name, &features));
    }
    let runs: Vec<(Approach, Result<Modelled, String>)> = LOWERINGS
        .iter()
        .map(|l| (l.approach, modelled(k, l.approach, p, inputs, bounds)))
        .collect();
    let cached = runs
        .iter()
        .all(|(_, m)| m.as_ref().map_or(true, |m| m.cached.is_ok()));
    let candidates = runs
        .into_iter()
        .map(|(approach, m)| Candidate {
            approach,
            cost: m.map(|m| m.cost(cached)),
        })
        .collect();
    let unit = if cached {
        format!("modelled ms on {} with caches", p.key)
    } else {
        format!(
            "modelled ms on {} without caches (a candidate's trace could not be replayed)",
            p.key
        )
    };
    Decision::pick(k, &name, Basis::Model, &unit, candidates, &features)
}

/// One candidate's run in the model: its time with and without the caches, and what else it counted.
pub struct Modelled {
    /// The cache-aware estimate, or why there is none (the trace was not kept).
    pub cached: Result<model::CachedEstimate, String>,
    /// The DRAM-only estimate.
    pub flat: model::Estimate,
    /// Registers, their source and the counters, for the report.
    pub detail: String,
}

impl Modelled {
    /// The cost with (`cached`) or without the caches.
    fn cost(self, cached: bool) -> Cost {
        let (ms, terms) = match (&self.cached, cached) {
            (Ok(e), true) => (
                e.ms,
                format!(
                    "issue time {:.4} ms, memory time {:.4} ms",
                    e.issue_ms, e.memory_ms
                ),
            ),
            (Err(why), _) => (
                self.flat.ms,
                format!(
                    "issue time {:.4} ms, memory time {:.4} ms; no trace ({why})",
                    self.flat.issue_ms, self.flat.memory_ms
                ),
            ),
            (Ok(_), false) => (
                self.flat.ms,
                format!(
                    "issue time {:.4} ms, memory time {:.4} ms",
                    self.flat.issue_ms, self.flat.memory_ms
                ),
            ),
        };
        Cost {
            value: ms,
            range: None,
            detail: format!("{terms}; {}", self.detail),
        }
    }
}

/// `k` lowered by `approach`, run in the model on `inputs` and priced on `p`.
pub fn modelled(
    k: &Kernel,
    approach: Approach,
    p: &'static Profile,
    inputs: &Inputs,
    bounds: BoundsPolicy,
) -> Result<Modelled, String> {
    let lowered = lower(k, approach, bounds)?;
    let opts = SimtOptions {
        bounds,
        registers: RegistersFrom::Ptxas,
        ..SimtOptions::default()
    };
    let run = simt::run_kernel(&lowered, inputs, &opts).map_err(|e| e.to_string())?;
    let i = model::PROFILES
        .iter()
        .position(|q| q.key == p.key)
        .expect("a profile of the list");
    let regs = &run.profiles[i];
    let from = match (regs.source, &regs.note) {
        (RegistersFrom::Ptxas, _) => format!(
            "{} registers from ptxas ({} B spilled)",
            regs.registers, regs.spill_store_bytes
        ),
        (_, Some(note)) => format!(
            "{} registers estimated (ptxas: {})",
            regs.registers,
            note.lines().next().unwrap_or("")
        ),
        (_, None) => format!("{} registers estimated", regs.registers),
    };
    let c = &run.counters;
    Ok(Modelled {
        cached: run.cached().swap_remove(i),
        flat: model::estimate_with(c, regs.registers, p),
        detail: format!(
            "{from}; {:.1} warp instructions and {:.2} local-memory sectors per invocation",
            c.instructions as f64 / c.invocations.max(1) as f64,
            c.sectors.local() as f64 / c.invocations.max(1) as f64
        ),
    })
}
