//! `--approach auto` and `--approach tune` in `lalo compile`, `lalo run` and `lalo render`: each kernel's
//! lowering chosen by `lalo-auto`, the decision printed on standard error (every candidate with `--explain`).

use crate::{ApproachArgs, Selection};
use anyhow::{anyhow, bail, Result};
use lalo_auto::plan::{self, Plan};
use lalo_auto::table::CostTable;
use lalo_auto::{Basis, CostTarget, Decision};
use lalo_backends::inputs::Inputs;
use lalo_ir::{BoundsPolicy, Kernel};
use lalo_passes::Approach;
use lalo_targets::{PrepareOptions, RunOptions, Target};

/// Where the kernel will run: the target `auto` defaults to, and what `tune` measures on.
pub struct RunOn<'a> {
    /// The target.
    pub target: &'a dyn Target,
    /// How it prepares the kernel (`None`: the command cannot tune, e.g. `lalo render`).
    pub prepare: Option<&'a PrepareOptions>,
    /// How it runs it.
    pub runs: &'a RunOptions,
}

/// The lowering of `k` the flags ask for: the one named, or the one auto or tune chooses (`None`: none).
/// `inputs` are what the kernel runs on (the SIMT model's for a GPU target; `None` where the command does
/// not have them); `run_on` is the run's target, `None` in `lalo compile`.
pub fn lowering_for(
    args: &ApproachArgs,
    k: &Kernel,
    bounds: BoundsPolicy,
    inputs: Option<&Inputs>,
    run_on: Option<RunOn>,
) -> Result<Option<Approach>> {
    let selection = args.selection()?;
    if matches!(selection, Selection::Auto | Selection::Tune) && args.no_simplify {
        bail!(
            "--no-simplify: --approach auto and tune price and measure the simplified kernel; leave it out"
        );
    }
    let (decision, measured) = match selection {
        Selection::None => return Ok(None),
        Selection::Fixed(a) => return Ok(Some(a)),
        Selection::Auto => (auto(args, k, bounds, inputs, run_on.as_ref())?, None),
        Selection::Tune => {
            // A bad plan file is found before the measurements, not after.
            let plan = args
                .plan
                .as_ref()
                .map(|path| Plan::load(path, true).map(|p| (path, p)))
                .transpose()?;
            let (decision, entry) = tune(args, k, inputs, run_on)?;
            (decision, plan.zip(entry))
        }
    };
    if args.explain {
        eprint!("{}", decision.explain());
    } else {
        eprintln!("{}", decision.summary());
    }
    if let Some(((path, mut plan), entry)) = measured {
        plan.insert(entry);
        plan.save(path)?;
        eprintln!("auto: wrote the measured choice to {}", path.display());
    }
    Ok(decision.chosen)
}

fn auto(
    args: &ApproachArgs,
    k: &Kernel,
    bounds: BoundsPolicy,
    inputs: Option<&Inputs>,
    run_on: Option<&RunOn>,
) -> Result<Decision> {
    let backend = run_on.map(|r| r.target.info().name);
    let given = args.target.as_deref().map(CostTarget::parse).transpose()?;
    if let Some(path) = &args.plan {
        let Some(inputs) = inputs else {
            bail!(
                "--plan: this command does not read plan files yet (lalo compile and lalo run do)"
            );
        };
        let plan = Plan::load(path, false)?;
        // The entry measured on the run's backend, or on a backend of the target given.
        let found = plan.find(k, bounds, inputs.grid, |entry| match (given, backend) {
            (Some(t), _) => CostTarget::for_backend(entry) == Some(t),
            (None, Some(b)) => entry == b,
            (None, None) => false,
        });
        match found {
            Some(entry) => return entry.decision(k, Basis::Plan),
            None => eprintln!(
                "auto: {} holds no measured choice for kernel `{}` on {} over {}x{}; the cost procedure \
                 decides",
                path.display(),
                k.name,
                given.map_or(backend.unwrap_or("this target").to_string(), |t| t.name()),
                inputs.grid.0,
                inputs.grid.1
            ),
        }
    }
    let target = match (given, backend) {
        (Some(t), _) => t,
        (None, Some(b)) => CostTarget::for_backend(b).ok_or_else(|| {
            anyhow!(
                "--approach auto: --backend {b} implies no cost target; say which with --target ({})",
                target_names()
            )
        })?,
        (None, None) => bail!(
            "--approach auto: say which target to choose for with --target ({})",
            target_names()
        ),
    };
    if let CostTarget::Gpu(profile) = target {
        if args.costs.is_some() {
            bail!("--costs: {target} is chosen by the SIMT model, not by a cost table");
        }
        let Some(inputs) = inputs else {
            bail!(
                "--approach auto --target {target}: the SIMT model's choice needs the kernel's inputs, \
                 which this command does not build yet; choose for native or lavapipe, or run the kernel \
                 with `lalo run --backend simt --approach auto`"
            );
        };
        return lalo_auto::gpu::choose(k, profile, inputs, bounds);
    }
    let table = match &args.costs {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| anyhow!("cannot read cost table `{}`: {e}", path.display()))?;
            CostTable::parse(&text, &path.display().to_string())?
        }
        None => CostTable::builtin(),
    };
    lalo_auto::choose_by_table(k, target, &table, bounds)
}

fn tune(
    args: &ApproachArgs,
    k: &Kernel,
    inputs: Option<&Inputs>,
    run_on: Option<RunOn>,
) -> Result<(Decision, Option<plan::Entry>)> {
    let not_here = || {
        anyhow!(
            "--approach tune measures every lowering on a target with the run's inputs: use `lalo run \
             FILE --backend native|wgsl|spv --approach tune` (this command does not tune)"
        )
    };
    let (Some(run_on), Some(inputs)) = (run_on, inputs) else {
        return Err(not_here());
    };
    let Some(prepare) = run_on.prepare else {
        return Err(not_here());
    };
    if args.target.is_some() || args.costs.is_some() {
        bail!(
            "--approach tune measures on --backend; --target and --costs are for --approach auto"
        );
    }
    let runs = RunOptions {
        warmup: run_on.runs.warmup.max(1),
        repeats: run_on.runs.repeats.max(plan::MIN_TUNE_RUNS),
        ..*run_on.runs
    };
    plan::tune(k, run_on.target, prepare, inputs, &runs)
}

fn target_names() -> String {
    CostTarget::all()
        .iter()
        .map(|t| t.name())
        .collect::<Vec<_>>()
        .join(", ")
}
