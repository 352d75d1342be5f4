//! `--approach tune` and plan files: every candidate measured on the target the kernel runs on, with the
//! user's inputs, and the fastest median kept (as FFTW keeps its wisdom) in a JSON file that `--plan FILE`
//! reads back. An entry is found again by the kernel's fingerprint (its text and bounds policy), the
//! target and the grid; the device it was measured on is kept and reported with the choice.

use crate::features::Features;
use crate::{lower, Basis, Candidate, Cost, Decision};
use anyhow::{anyhow, bail, Context, Result};
use lalo_backends::inputs::{fnv1a, Inputs};
use lalo_backends::interp::{self, InterpOptions};
use lalo_ir::{BoundsPolicy, Kernel};
use lalo_passes::lower::LOWERINGS;
use lalo_passes::Approach;
use lalo_targets::{PrepareOptions, RunOptions, Target};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The `format` every plan file starts with.
pub const FORMAT: &str = "lalo-plan 1";

/// A plan file: measured decisions.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// [`FORMAT`].
    pub format: String,
    /// One per kernel, target and grid.
    pub entries: Vec<Entry>,
}

/// One measured decision.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Entry {
    /// The kernel's name.
    pub kernel: String,
    /// [`fingerprint`] of the kernel as given (before lowering).
    pub fingerprint: String,
    /// The target it was measured on (`native`, `wgsl`, ...).
    pub target: String,
    /// What ran it (the adapter or CPU, as the run reported it).
    pub device: String,
    /// The grid measured.
    pub grid: (u32, u32),
    /// The lowering chosen: the fastest median.
    pub chosen: String,
    /// Timed runs per candidate.
    pub runs: u32,
    /// Every candidate, in registry order.
    pub candidates: Vec<Measured>,
}

/// One candidate's measurement.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Measured {
    /// The lowering's name.
    pub lowering: String,
    /// Median, min and max of the timed runs in ms; `None` where it failed.
    pub ms: Option<(f64, f64, f64)>,
    /// Why it failed.
    pub error: Option<String>,
}

/// The fingerprint of `k` under `bounds`: FNV-1a of its printed text and the policy.
pub fn fingerprint(k: &Kernel, bounds: BoundsPolicy) -> String {
    let text = format!(
        "{}\nbounds {}",
        lalo_ir::text::print_kernel(k),
        bounds.name()
    );
    format!("{:016x}", fnv1a(text.as_bytes()))
}

impl Plan {
    /// Reads the plan at `path`; a missing file is an empty plan when `missing_ok`.
    pub fn load(path: &Path, missing_ok: bool) -> Result<Plan> {
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) if missing_ok && e.kind() == std::io::ErrorKind::NotFound => {
                return Ok(Plan {
                    format: FORMAT.into(),
                    entries: Vec::new(),
                })
            }
            Err(e) => bail!("cannot read plan `{}`: {e}", path.display()),
        };
        let plan: Plan = serde_json::from_str(&text).map_err(|e| {
            anyhow!(
                "{}:{}:{}: not a lalo plan: {e}",
                path.display(),
                e.line(),
                e.column()
            )
        })?;
        if plan.format != FORMAT {
            bail!(
                "{}: format `{}`, expected `{FORMAT}`",
                path.display(),
                plan.format
            );
        }
        for (i, e) in plan.entries.iter().enumerate() {
            e.chosen.parse::<Approach>().map_err(|err| {
                anyhow!(
                    "{}: entry {} (kernel `{}`): lowering `{}`: {err}",
                    path.display(),
                    i + 1,
                    e.kernel,
                    e.chosen
                )
            })?;
        }
        Ok(plan)
    }

    /// Writes the plan to `path` (through a temporary file beside it, so a failed write loses nothing).
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).expect("a plan serialises") + "\n";
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, text).with_context(|| format!("cannot write `{}`", tmp.display()))?;
        std::fs::rename(&tmp, path)
            .with_context(|| format!("cannot replace `{}`", path.display()))?;
        Ok(())
    }

    /// The latest entry for `k` under `bounds` over `grid` whose target `target` accepts.
    pub fn find(
        &self,
        k: &Kernel,
        bounds: BoundsPolicy,
        grid: (u32, u32),
        target: impl Fn(&str) -> bool,
    ) -> Option<&Entry> {
        let fp = fingerprint(k, bounds);
        self.entries
            .iter()
            .rev()
            .find(|e| e.fingerprint == fp && e.grid == grid && target(&e.target))
    }

    /// Adds `entry`, replacing the one for the same kernel, target and grid.
    pub fn insert(&mut self, entry: Entry) {
        self.entries.retain(|e| {
            !(e.fingerprint == entry.fingerprint
                && e.target == entry.target
                && e.grid == entry.grid)
        });
        self.entries.push(entry);
    }
}

impl Entry {
    /// The decision this entry holds, for `k`.
    pub fn decision(&self, k: &Kernel, basis: Basis) -> Result<Decision> {
        let features = Features::of(k)?;
        let candidates = self
            .candidates
            .iter()
            .map(|m| {
                let approach = m
                    .lowering
                    .parse::<Approach>()
                    .map_err(|e| anyhow!("plan entry of `{}`: {e}", self.kernel))?;
                let cost = match (m.ms, &m.error) {
                    (Some((median, lo, hi)), _) => Ok(Cost {
                        value: median,
                        range: Some((lo, hi)),
                        detail: String::new(),
                    }),
                    (None, e) => Err(e.clone().unwrap_or_else(|| "not measured".into())),
                };
                Ok(Candidate { approach, cost })
            })
            .collect::<Result<Vec<_>>>()?;
        let target = format!("{} ({})", self.target, self.device);
        let unit = format!("ms median of {} runs", self.runs);
        Decision::pick(k, &target, basis, &unit, candidates, &features)
    }
}

/// The fewest timed runs `tune` makes of each candidate, after one warm-up, whatever `--repeat` says.
pub const MIN_TUNE_RUNS: u32 = 3;

/// Measures every lowering of `k` on `target` with `inputs` (`runs` timed runs after the warm-up),
/// each checked against the interpreter's outputs of `k` itself; the fastest median is chosen.
pub fn tune(
    k: &Kernel,
    target: &dyn Target,
    prepare: &PrepareOptions,
    inputs: &Inputs,
    runs: &RunOptions,
) -> Result<(Decision, Option<Entry>)> {
    let features = Features::of(k)?;
    if features.groups.is_empty() {
        return Ok((Decision::identity(k, target.info().name, &features), None));
    }
    let reference = interp::run_kernel(
        k,
        inputs,
        &InterpOptions {
            bounds: prepare.bounds,
            fuel: prepare.fuel.unwrap_or(InterpOptions::default().fuel),
            ..InterpOptions::default()
        },
    )
    .map_err(|e| {
        anyhow!(
            "kernel `{}`: the interpreter's run (the reference): {e}",
            k.name
        )
    })?;
    let mut device = None;
    let measured: Vec<Measured> = LOWERINGS
        .iter()
        .map(|l| {
            let result = (|| -> Result<(f64, f64, f64), String> {
                let lowered = lower(k, l.approach, prepare.bounds)?;
                let prepared = target
                    .prepare(&lowered, prepare)
                    .map_err(|e| e.to_string())?;
                let run = prepared.run(inputs, runs).map_err(|e| e.to_string())?;
                if run.outputs != reference {
                    return Err("its outputs differ from the interpreter's".into());
                }
                device.get_or_insert(run.device);
                Ok((run.time_ms.median, run.time_ms.min, run.time_ms.max))
            })();
            Measured {
                lowering: l.approach.to_string(),
                ms: result.as_ref().ok().copied(),
                error: result.err(),
            }
        })
        .collect();
    let Some(device) = device else {
        let why: Vec<String> = measured
            .iter()
            .map(|m| format!("{}: {}", m.lowering, m.error.as_deref().unwrap_or("")))
            .collect();
        bail!(
            "kernel `{}`: no lowering ran on {}:\n  {}",
            k.name,
            target.info().name,
            why.join("\n  ")
        );
    };
    let mut entry = Entry {
        kernel: k.name.clone(),
        fingerprint: fingerprint(k, prepare.bounds),
        target: target.info().name.to_string(),
        device,
        grid: inputs.grid,
        chosen: String::new(),
        runs: runs.repeats.max(1),
        candidates: measured,
    };
    let decision = entry.decision(k, Basis::Measured)?;
    entry.chosen = decision
        .chosen
        .expect("a kernel with vectors gets a lowering")
        .to_string();
    Ok((decision, Some(entry)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use lalo_ir::text::parse_module;

    fn kernel() -> Kernel {
        let src = "kernel k dims(1) grid(64) {
          output o: u32;
          let v = vec_write(vec_fill<6>(0u), rem(global_id.x, 6u), 7u);
          vec_index(v, rem(mul(global_id.x, 5u), 6u))
        }";
        parse_module(src).unwrap().kernels.remove(0)
    }

    #[test]
    fn tune_measures_every_lowering_and_keeps_the_fastest_median() {
        let k = kernel();
        let inputs = lalo_backends::inputs::random_inputs(&k, 1, (64, 1));
        let (d, entry) = tune(
            &k,
            &lalo_targets::INTERP,
            &PrepareOptions::default(),
            &inputs,
            &RunOptions {
                repeats: 3,
                ..RunOptions::default()
            },
        )
        .unwrap();
        let entry = entry.unwrap();
        assert_eq!(entry.candidates.len(), LOWERINGS.len());
        let fastest = entry
            .candidates
            .iter()
            .filter_map(|m| m.ms.map(|t| (m.lowering.clone(), t.0)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        assert_eq!(entry.chosen, fastest.0);
        assert_eq!(d.chosen.unwrap().to_string(), fastest.0);
        assert_eq!(d.basis, Basis::Measured);
    }

    #[test]
    fn a_plan_round_trips_and_is_found_only_for_its_kernel_bounds_target_and_grid() {
        let k = kernel();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("plan.json");
        let mut plan = Plan::load(&path, true).unwrap();
        let entry = Entry {
            kernel: "k".into(),
            fingerprint: fingerprint(&k, BoundsPolicy::Restrict),
            target: "native".into(),
            device: "cpu".into(),
            grid: (64, 1),
            chosen: "vector-locals".into(),
            runs: 3,
            candidates: vec![Measured {
                lowering: "vector-locals".into(),
                ms: Some((1.0, 0.9, 1.2)),
                error: None,
            }],
        };
        plan.insert(entry.clone());
        plan.insert(entry.clone());
        assert_eq!(plan.entries.len(), 1, "the same key replaces");
        plan.save(&path).unwrap();
        let back = Plan::load(&path, false).unwrap();
        assert_eq!(back, plan);
        let native = |t: &str| t == "native";
        let found = back.find(&k, BoundsPolicy::Restrict, (64, 1), native);
        let d = found.unwrap().decision(&k, Basis::Plan).unwrap();
        assert_eq!(d.chosen, Some(Approach::VectorLocals));
        assert!(d.target.contains("native (cpu)"), "{}", d.target);
        assert!(back
            .find(&k, BoundsPolicy::Unchecked, (64, 1), native)
            .is_none());
        assert!(back
            .find(&k, BoundsPolicy::Restrict, (64, 1), |t| t == "wgsl")
            .is_none());
        assert!(back
            .find(&k, BoundsPolicy::Restrict, (128, 1), native)
            .is_none());
        std::fs::write(&path, "{\"format\": \"lalo-plan 1\", \"entries\": [{]}").unwrap();
        let e = Plan::load(&path, false).unwrap_err().to_string();
        assert!(
            e.contains("plan.json:1:") && e.contains("not a lalo plan"),
            "{e}"
        );
        assert!(Plan::load(&dir.path().join("none.json"), false).is_err());
    }
}
