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
use lalo_raytrace::kernel::{StackElement, Traversal};
use lalo_raytrace::pipeline::{RenderConfig, StackSize};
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

/// A walk's decision, the cost of its choice, its traversal and stack size.
type PricedWalk = (Decision, f64, Traversal, u32);

/// The short stacks `choose_walk` prices beside the exact stack, where shorter than the BVH's bound: the
/// traversal study's fastest N was 8 or the bound for most lowerings and executors.
pub const SHORT_STACKS: [u32; 2] = [4, 8];

/// `lalo render --approach auto` for a GPU target with `--stack auto` and the stack traversal (index
/// entries, binary BVH): chooses the walk with the lowering. The exact stack at the BVH's bound and a short
/// stack of each of [`SHORT_STACKS`] entries (exact as well: it restarts instead of overflowing) are each
/// priced by the SIMT model with their own best lowering, on a sample of the render's rays; `cfg` is set
/// to the cheapest. On CPU targets the cost table cannot see a short stack's restarts: nothing changes.
pub fn choose_walk(args: &ApproachArgs, cfg: &mut RenderConfig) -> Result<()> {
    let target = match args.target.as_deref() {
        Some(t) => Some(CostTarget::parse(t)?),
        None => CostTarget::for_backend(cfg.backend.name()),
    };
    let (Selection::Auto, Some(CostTarget::Gpu(profile))) = (args.selection()?, target) else {
        return Ok(());
    };
    if cfg.stack != StackSize::Auto
        || cfg.traversal != Traversal::Stack
        || cfg.stack_element != StackElement::Index
        || cfg.bvh_width != 2
        || args.plan.is_some()
    {
        return Ok(());
    }
    let mut candidates = vec![(Traversal::Stack, StackSize::Auto)];
    candidates.extend(
        SHORT_STACKS
            .iter()
            .map(|&n| (Traversal::ShortStack, StackSize::Fixed(n))),
    );
    let built = lalo_raytrace::pipeline::walks(cfg, &candidates)?;
    let bounds = cfg.bounds_policy();
    let mut priced: Vec<(String, Result<PricedWalk>)> = Vec::new();
    let mut bound = None;
    for ((traversal, _), walk) in candidates.iter().zip(built) {
        let walk = match walk {
            Ok(w) => w,
            Err(e) => {
                priced.push((traversal.name().to_string(), Err(e)));
                continue;
            }
        };
        let label = format!("{} N={}", walk.traversal.name(), walk.stack);
        match bound {
            None => bound = Some(walk.stack),
            // A ring as long as the bound never restarts: the exact stack already covers it.
            Some(b) if walk.stack >= b => {
                let why = anyhow!("no shorter than the exact stack's {b} entries");
                priced.push((label, Err(why)));
                continue;
            }
            Some(_) => {}
        }
        let decided =
            lalo_auto::gpu::choose(&walk.kernel, profile, &walk.sample, bounds).and_then(|d| {
                let cost = d
                    .candidates
                    .iter()
                    .find(|c| Some(c.approach) == d.chosen)
                    .and_then(|c| c.cost.as_ref().ok())
                    .map(|c| c.value)
                    .ok_or_else(|| anyhow!("no lowering of it could be priced: {}", d.reason))?;
                Ok((d, cost, walk.traversal, walk.stack))
            });
        priced.push((label, decided));
    }
    // Costs compare only in one unit (with the caches, or all without them).
    let units: Vec<&str> = priced
        .iter()
        .filter_map(|(_, p)| p.as_ref().ok().map(|(d, ..)| d.unit.as_str()))
        .collect();
    let one_unit = units.windows(2).all(|w| w[0] == w[1]);
    let best = priced
        .iter()
        .filter_map(|(_, p)| p.as_ref().ok())
        .filter(|(_, _, t, _)| one_unit || *t == Traversal::Stack)
        .min_by(|a, b| a.1.total_cmp(&b.1));
    let Some((decision, cost, traversal, stack)) = best else {
        bail!(
            "--approach auto --target {}: no walk of the BVH could be priced",
            CostTarget::Gpu(profile)
        );
    };
    for (label, p) in &priced {
        match p {
            Ok((d, c, ..)) => eprintln!(
                "auto: {label}: {} at {c:.4} {}",
                d.chosen.map_or("-".to_string(), |a| a.to_string()),
                d.unit
            ),
            Err(e) => eprintln!("auto: {label}: not priced: {e:#}"),
        }
    }
    if args.explain {
        eprint!("{}", decision.explain());
    }
    eprintln!(
        "auto: {} N={stack} with {} for sm_{}: the lowest time the SIMT model gives over the walks priced \
         ({cost:.4} {}){}",
        traversal.name(),
        decision.chosen.map_or("no lowering".to_string(), |a| a.to_string()),
        profile.sm_arch,
        decision.unit,
        if one_unit { "" } else { "; the walks' costs were in different units, so the exact stack was kept" }
    );
    cfg.traversal = *traversal;
    cfg.stack = if *traversal == Traversal::Stack {
        StackSize::Auto
    } else {
        StackSize::Fixed(*stack)
    };
    cfg.lowering = decision.chosen;
    cfg.choose = None;
    Ok(())
}
