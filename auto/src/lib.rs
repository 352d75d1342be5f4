//! `--approach auto`: the lowering of local vectors chosen per target by a documented cost procedure.
//!
//! - **CPU targets** (`native`, `lavapipe`): the kernel's vector accesses ([`features`]: reads and writes
//!   per length and index pattern, loop bodies weighted by [`features::LOOP_WEIGHT`]) priced by a cost
//!   table measured on probe kernels ([`table`], [`probe`]); the candidate with the smallest predicted
//!   access time wins.
//! - **GPU targets** (`sm_86`, `sm_90`): every candidate lowered and run in lalo's SIMT model on the
//!   kernel's inputs, with ptxas's registers for the profile's architecture where ptxas is installed, and
//!   the cache-aware roofline's modelled time ([`gpu`]); no GPU is needed, and nothing is measured.
//! - **`tune`** ([`plan`]): every candidate measured on the target the kernel runs on, with its inputs,
//!   the fastest median kept in a plan file that later runs reuse.
//!
//! A kernel without local vectors is left as it is, and the decision says so.

pub mod features;
pub mod gpu;
pub mod plan;
pub mod probe;
pub mod table;

use anyhow::{anyhow, bail, Result};
use features::Features;
use lalo_backends::simt::model::{self, Profile};
use lalo_ir::{BoundsPolicy, Kernel, Module};
use lalo_passes::lower::LOWERINGS;
use lalo_passes::manager::{run_pipeline, RunOptions};
use lalo_passes::Approach;
use table::CostTable;

/// What auto chooses for: a CPU whose costs the table holds, or a modelled GPU.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CostTarget {
    /// The native (Cranelift) backend.
    Native,
    /// Vulkan on Mesa's lavapipe (WGSL or SPIR-V).
    Lavapipe,
    /// A GPU profile of the SIMT model, by its architecture.
    Gpu(&'static Profile),
}

impl CostTarget {
    /// Every cost target, in the order of `--help`.
    pub fn all() -> Vec<CostTarget> {
        let mut out = vec![CostTarget::Native, CostTarget::Lavapipe];
        out.extend(model::PROFILES.iter().map(CostTarget::Gpu));
        out
    }

    /// `native`, `lavapipe` or `sm_N`.
    pub fn name(self) -> String {
        match self {
            CostTarget::Native => "native".into(),
            CostTarget::Lavapipe => "lavapipe".into(),
            CostTarget::Gpu(p) => format!("sm_{}", p.sm_arch),
        }
    }

    /// The target called `name`, or an error that lists them.
    pub fn parse(name: &str) -> Result<CostTarget> {
        let name = name.trim();
        CostTarget::all()
            .into_iter()
            .find(|t| t.name() == name)
            .ok_or_else(|| {
                let names: Vec<String> = CostTarget::all().iter().map(|t| t.name()).collect();
                anyhow!(
                    "--target: unknown cost target `{name}`; known: {} (the GPU targets are the SIMT \
                     model's profiles)",
                    names.join(", ")
                )
            })
    }

    /// The cost target a run on backend `backend` implies: native for `native`, lavapipe for `wgsl` and
    /// `spv` (lalo's Vulkan adapter without a GPU), the study's GPU (sm_86) for `simt`; `None` otherwise
    /// (the interpreter, CUDA), where `--target` must say.
    pub fn for_backend(backend: &str) -> Option<CostTarget> {
        match backend {
            "native" => Some(CostTarget::Native),
            "wgsl" | "spv" => Some(CostTarget::Lavapipe),
            "simt" => Some(CostTarget::Gpu(&model::PROFILES[0])),
            _ => None,
        }
    }
}

impl std::fmt::Display for CostTarget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name())
    }
}

/// How a decision was reached.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Basis {
    /// The kernel has no local vectors: nothing to lower.
    Identity,
    /// The cost table's prediction.
    Table,
    /// The SIMT model's modelled time.
    Model,
    /// Measured now (`tune`).
    Measured,
    /// Measured earlier, read from a plan file.
    Plan,
}

impl Basis {
    /// How a report names it.
    pub fn name(self) -> &'static str {
        match self {
            Basis::Identity => "identity",
            Basis::Table => "cost table",
            Basis::Model => "SIMT model",
            Basis::Measured => "measured",
            Basis::Plan => "plan",
        }
    }

    /// What the chosen candidate is lowest in.
    fn criterion(self) -> &'static str {
        match self {
            Basis::Identity => "",
            Basis::Table => "the lowest cost the table predicts",
            Basis::Model => "the lowest time the SIMT model gives",
            Basis::Measured => "the fastest median measured",
            Basis::Plan => "the fastest median measured earlier (plan file)",
        }
    }
}

/// One candidate's cost, in the unit of its decision.
#[derive(Clone, Debug, PartialEq)]
pub struct Cost {
    /// The cost the choice compares (lower is better).
    pub value: f64,
    /// The range around it, where measured (min, max).
    pub range: Option<(f64, f64)>,
    /// What else a reader wants to see (registers, spills, the terms of the model).
    pub detail: String,
}

/// A lowering considered, with its cost or why it cannot be used.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    /// The lowering.
    pub approach: Approach,
    /// Its cost, or why it was left out.
    pub cost: Result<Cost, String>,
}

/// What auto chose for one kernel and why.
#[derive(Clone, Debug, PartialEq)]
pub struct Decision {
    /// The kernel.
    pub kernel: String,
    /// What it was chosen for.
    pub target: String,
    /// The lowering; `None` leaves the kernel as it is (no local vectors).
    pub chosen: Option<Approach>,
    /// How.
    pub basis: Basis,
    /// The unit of the candidates' costs.
    pub unit: String,
    /// Every lowering considered, in registry order.
    pub candidates: Vec<Candidate>,
    /// The kernel's vector accesses, in a line.
    pub features: String,
    /// One sentence: what was chosen and why.
    pub reason: String,
}

impl Decision {
    /// The decision for a kernel without local vectors.
    pub fn identity(k: &Kernel, target: &str, features: &Features) -> Decision {
        Decision {
            kernel: k.name.clone(),
            target: target.to_string(),
            chosen: None,
            basis: Basis::Identity,
            unit: String::new(),
            candidates: Vec::new(),
            features: features.describe(),
            reason: format!(
                "kernel `{}` has {}: auto leaves it as it is",
                k.name,
                if features.has_vectors {
                    "local vectors but indexes none"
                } else {
                    "no local vectors"
                }
            ),
        }
    }

    /// Picks the cheapest candidate (the first in registry order among equals); an error when none can be
    /// used.
    pub fn pick(
        k: &Kernel,
        target: &str,
        basis: Basis,
        unit: &str,
        candidates: Vec<Candidate>,
        features: &Features,
    ) -> Result<Decision> {
        let best = candidates
            .iter()
            .filter_map(|c| c.cost.as_ref().ok().map(|cost| (c.approach, cost.value)))
            .filter(|(_, v)| v.is_finite())
            .fold(None, |best: Option<(Approach, f64)>, (a, v)| match best {
                Some((_, b)) if b <= v => best,
                _ => Some((a, v)),
            });
        let Some((chosen, value)) = best else {
            let why: Vec<String> = candidates
                .iter()
                .filter_map(|c| {
                    c.cost
                        .as_ref()
                        .err()
                        .map(|e| format!("{}: {e}", c.approach))
                })
                .collect();
            bail!(
                "kernel `{}`: no lowering can be used on {target}:\n  {}",
                k.name,
                why.join("\n  ")
            );
        };
        let runner_up = candidates
            .iter()
            .filter(|c| c.approach != chosen)
            .filter_map(|c| c.cost.as_ref().ok().map(|cost| (c.approach, cost.value)))
            .filter(|(_, v)| v.is_finite())
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let margin = match runner_up {
            Some((a, v)) if value > 0.0 => format!(", {:.2}x ahead of {a}", v / value),
            Some((a, _)) => format!(", ahead of {a}"),
            None => ", the only candidate".into(),
        };
        Ok(Decision {
            kernel: k.name.clone(),
            target: target.to_string(),
            chosen: Some(chosen),
            basis,
            unit: unit.to_string(),
            reason: format!(
                "{chosen} for kernel `{}` on {target}: {} ({} {unit}{margin})",
                k.name,
                basis.criterion(),
                fmt_cost(value)
            ),
            candidates,
            features: features.describe(),
        })
    }

    /// What `--explain` prints: the decision, the kernel's accesses and every candidate's cost.
    pub fn explain(&self) -> String {
        let mut out = format!(
            "auto: {}\nauto: basis: {}; accesses: {}\n",
            self.reason,
            self.basis.name(),
            self.features
        );
        for c in &self.candidates {
            let mark = if Some(c.approach) == self.chosen {
                "*"
            } else {
                " "
            };
            match &c.cost {
                Ok(cost) => {
                    let range = cost
                        .range
                        .map(|(lo, hi)| format!(" ({}-{})", fmt_cost(lo), fmt_cost(hi)))
                        .unwrap_or_default();
                    out.push_str(&format!(
                        "auto: {mark} {:<26} {:>12} {}{range}{}{}\n",
                        c.approach.to_string(),
                        fmt_cost(cost.value),
                        self.unit,
                        if cost.detail.is_empty() { "" } else { "; " },
                        cost.detail
                    ));
                }
                Err(e) => out.push_str(&format!(
                    "auto:   {:<26} left out: {}\n",
                    c.approach.to_string(),
                    e.lines().next().unwrap_or("")
                )),
            }
        }
        out
    }

    /// The one line a report prints without `--explain`.
    pub fn summary(&self) -> String {
        format!("auto: {}", self.reason)
    }
}

/// A cost with four significant digits.
fn fmt_cost(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 1000.0 {
        format!("{v:.0}")
    } else {
        let digits = (3 - v.abs().log10().floor() as i32).clamp(0, 6) as usize;
        format!("{v:.digits$}")
    }
}

/// `k` lowered by `approach` under `bounds`, then simplified, as every tool runs it.
pub fn lower(k: &Kernel, approach: Approach, bounds: BoundsPolicy) -> Result<Kernel, String> {
    let m = Module {
        kernels: vec![k.clone()],
    };
    run_pipeline(
        &approach.pipeline(bounds),
        m,
        &RunOptions::default(),
        &mut |_| {},
    )
    .map(|(m, _)| {
        m.kernels
            .into_iter()
            .next()
            .expect("one kernel in, one out")
    })
    .map_err(|e| e.to_string())
}

/// The CPU decision: every lowering that accepts `k`, priced by `table` on `target` (`native` or
/// `lavapipe`).
pub fn choose_by_table(
    k: &Kernel,
    target: CostTarget,
    table: &CostTable,
    bounds: BoundsPolicy,
) -> Result<Decision> {
    let features = Features::of(k)?;
    let name = target.name();
    if features.groups.is_empty() {
        return Ok(Decision::identity(k, &name, &features));
    }
    if !table.targets().contains(&name.as_str()) {
        bail!(
            "{}: the cost table has no rows for {name} (it has {})",
            table.source,
            table.targets().join(", ")
        );
    }
    let candidates = LOWERINGS
        .iter()
        .map(|l| Candidate {
            approach: l.approach,
            cost: table_cost(k, &features, l.approach, &name, table, bounds),
        })
        .collect();
    Decision::pick(
        k,
        &name,
        Basis::Table,
        "ns of vector access per invocation",
        candidates,
        &features,
    )
}

fn table_cost(
    k: &Kernel,
    features: &Features,
    approach: Approach,
    target: &str,
    table: &CostTable,
    bounds: BoundsPolicy,
) -> Result<Cost, String> {
    // Only whether the lowering accepts the kernel matters here (global-stack needs linear vectors), and
    // on lavapipe whether its WGSL can be written (within WGSL's limits).
    let lowered = lower(k, approach, bounds)?;
    if target == "lavapipe" {
        lalo_backends::wgsl::emit(&lowered, &lalo_backends::wgsl::WgslOptions::default())
            .map_err(|e| format!("WGSL: {e}"))?;
    }
    let mut ns = 0.0;
    let mut parts = Vec::new();
    for g in &features.groups {
        // A measured cost is a difference of two medians; below zero it is noise, and counts as nothing.
        let (read, write) = table.access_ns(target, approach, g.pattern, g.len)?;
        let (read, write) = (read.max(0.0), write.max(0.0));
        ns += g.reads * read + g.writes * write;
        parts.push(format!(
            "n={} {}: read {read:.2}, write {write:.2} ns",
            g.len,
            g.pattern.name()
        ));
    }
    Ok(Cost {
        value: ns,
        range: None,
        detail: parts.join(", "),
    })
}

/// The decision of `--approach auto` for `target`: by the table on a CPU target, by the SIMT model on
/// `inputs` for a GPU one.
pub fn choose(
    k: &Kernel,
    target: CostTarget,
    table: &CostTable,
    inputs: &lalo_backends::inputs::Inputs,
    bounds: BoundsPolicy,
) -> Result<Decision> {
    match target {
        CostTarget::Native | CostTarget::Lavapipe => choose_by_table(k, target, table, bounds),
        CostTarget::Gpu(p) => gpu::choose(k, p, inputs, bounds),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lalo_ir::text::parse_module;

    const STACK: &str = "kernel k dims(1) grid(64) {
      output o: u32;
      let r = while s = (1u, vec_fill<8>(0u), 0u) { gt(s.0, 0u) } do {
        let sp = sub(s.0, 1u);
        let n = vec_index(s.1, sp);
        if lt(n, 20u) { (add(sp, 2u), vec_write(vec_write(s.1, sp, add(n, 1u)), add(sp, 1u), add(n, 2u)), add(s.2, n)) }
        else { (sp, s.1, add(s.2, n)) }
      };
      r.2
    }";

    fn table_favouring(winner: &str) -> CostTable {
        let mut text = table::COLUMNS.join(",") + "\n";
        for l in LOWERINGS {
            for p in features::Pattern::ALL {
                let name = l.approach.to_string();
                let ns = if name == winner { 1.0 } else { 5.0 };
                text.push_str(&format!(
                    "native,{name},8,{},{ns},{ns},0,0,1,test,\n",
                    p.name()
                ));
            }
        }
        CostTable::parse(&text, "test").unwrap()
    }

    #[test]
    fn the_choice_follows_the_cost_table() {
        let k = &parse_module(STACK).unwrap().kernels[0];
        for winner in [
            "expand-tuples/cond-tree",
            "vector-locals",
            "hybrid(4)/global",
        ] {
            let d = choose_by_table(
                k,
                CostTarget::Native,
                &table_favouring(winner),
                BoundsPolicy::Restrict,
            )
            .unwrap();
            assert_eq!(d.chosen.unwrap().to_string(), winner);
            assert_eq!(d.basis, Basis::Table);
            assert_eq!(d.candidates.len(), LOWERINGS.len());
            assert!(
                d.explain().contains(&format!("* {winner}")),
                "{}",
                d.explain()
            );
        }
    }

    #[test]
    fn a_cost_below_zero_counts_as_nothing() {
        let k = &parse_module(STACK).unwrap().kernels[0];
        let mut text = table::COLUMNS.join(",") + "\n";
        for l in LOWERINGS {
            let name = l.approach.to_string();
            // vector-locals: cheap reads; workgroup-stack: dear reads and a "negative" write (noise).
            let (read, write) = match name.as_str() {
                "vector-locals" => (1.0, 0.0),
                "workgroup-stack" => (2.0, -5.0),
                _ => (9.0, 9.0),
            };
            for p in features::Pattern::ALL {
                text.push_str(&format!(
                    "native,{name},8,{},{read},{write},0,0,1,test,\n",
                    p.name()
                ));
            }
        }
        let t = CostTable::parse(&text, "test").unwrap();
        let d = choose_by_table(k, CostTarget::Native, &t, BoundsPolicy::Restrict).unwrap();
        assert_eq!(d.chosen, Some(Approach::VectorLocals), "{}", d.explain());
    }

    #[test]
    fn a_missing_target_or_vectors_say_so() {
        let k = &parse_module(STACK).unwrap().kernels[0];
        let t = table_favouring("vector-locals");
        let e = choose_by_table(k, CostTarget::Lavapipe, &t, BoundsPolicy::Restrict).unwrap_err();
        assert!(e.to_string().contains("no rows for lavapipe"), "{e}");
        let plain = &parse_module("kernel p dims(1) grid(4) { output o: u32; global_id.x }")
            .unwrap()
            .kernels[0];
        let d = choose_by_table(plain, CostTarget::Native, &t, BoundsPolicy::Restrict).unwrap();
        assert_eq!((d.chosen, d.basis), (None, Basis::Identity));
        assert!(d.reason.contains("no local vectors"), "{}", d.reason);
    }

    #[test]
    fn targets_parse_by_name_and_backends_imply_one() {
        for t in CostTarget::all() {
            assert_eq!(CostTarget::parse(&t.name()).unwrap(), t);
        }
        let e = CostTarget::parse("sm_75").unwrap_err().to_string();
        assert!(e.contains("known: native, lavapipe, sm_86, sm_90"), "{e}");
        assert_eq!(CostTarget::for_backend("wgsl"), Some(CostTarget::Lavapipe));
        assert_eq!(CostTarget::for_backend("interp"), None);
    }
}
