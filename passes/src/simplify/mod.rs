//! `simplify`: exact constant folding, CSE, dead-let elimination, inlining, known projections and branches,
//! and let floating out of loops, run to a fixpoint under an iteration limit.
//!
//! Each iteration is one rebuild of the kernel into a fresh arena (see `rebuild`), so an iteration costs
//! O(nodes) and the pass is near-linear in the size of the IR: whatever growth a lowering shows is the
//! lowering's. The rules never change a result bit, for any input:
//! - folding uses exactly the semantics of docs/ir.md (integer `x / 0 = x`, saturating casts, ordered float
//!   comparisons, `min`/`max` as compare and select, NaN payloads as the interpreter computes them);
//! - float identities are limited to sign-bit operations (`neg(neg(x))`, `abs(abs(x))`); `x + 0.0`,
//!   `x * 1.0`, `x * 0.0`, `x - x` and reassociation are not folded, and neither is `x + -0.0`: it is exact
//!   on values but quiets a signalling NaN, which the interpreter keeps;
//! - a `while` is never removed, duplicated or moved (unless its condition is the constant `false`): it
//!   may exhaust its fuel, and that error is part of the program's meaning. The same holds for
//!   `scratch_load` and `scratch_store`, whose effects on the real scratch memory of a run are observable;
//! - nothing of vector or token type is shared, so the linearity of lowered code survives.

mod analysis;
pub mod fold;
mod rebuild;
mod scope;
mod types;

use crate::{OptionInfo, Pass, PassError, PassInfo, PassOptions, PassStats};
use lalo_ir::{ExprId, Kernel, Module};
use std::fmt;

/// The iteration limit used when `max-iterations` is not given (Accelerate's simplifier uses 25 too).
pub const DEFAULT_MAX_ITERATIONS: u32 = 25;

/// The registry entry of `simplify`.
pub static SIMPLIFY: PassInfo = PassInfo {
    name: "simplify",
    description: "exact constant folding, CSE, dead lets, inlining, known tuples and branches, \
                  loop-invariant lets, to a fixpoint",
    options: &[OptionInfo {
        name: "max-iterations",
        values: &[],
        default: Some("25"),
        description: "stop after this many rebuilds even without a fixpoint (a positive integer)",
    }],
    create: create_simplify,
};

fn create_simplify(opts: &PassOptions) -> Result<Box<dyn Pass>, PassError> {
    let max_iterations = match opts.get("max-iterations") {
        None => DEFAULT_MAX_ITERATIONS,
        Some(v) => match v.parse::<u32>() {
            Ok(n) if n > 0 => n,
            _ => {
                return Err(PassError {
                    pass: SIMPLIFY.name.into(),
                    kernel: None,
                    message: format!("max-iterations must be a positive integer, not `{v}`"),
                    span: Default::default(),
                })
            }
        },
    };
    Ok(Box::new(Simplify(SimplifyOptions { max_iterations })))
}

/// Options of the simplifier.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SimplifyOptions {
    /// Most rebuilds per kernel; the last one that changes nothing ends the run early.
    pub max_iterations: u32,
}

impl Default for SimplifyOptions {
    fn default() -> Self {
        SimplifyOptions {
            max_iterations: DEFAULT_MAX_ITERATIONS,
        }
    }
}

/// How often each rule fired.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RuleCounts {
    /// Operations on literals replaced by their value.
    pub fold: u64,
    /// Algebraic identities (`x + 0`, `x & x`, `neg(neg(x))`, `cast<T>` of a `T`, ...).
    pub identity: u64,
    /// Nodes found already built (hash-consing).
    pub cse: u64,
    /// Unused `let`s removed.
    pub dead_let: u64,
    /// `let`s inlined: trivial values, single uses, `let x = e; x`.
    pub inline: u64,
    /// `let`s of tuples split into one `let` per component.
    pub split: u64,
    /// Projections of known tuples.
    pub projection: u64,
    /// `if` / `select` with a constant condition or equal arms.
    pub branch: u64,
    /// Loop-invariant `let`s floated out of a `while`.
    pub float: u64,
    /// Loops whose condition is the constant `false`, replaced by their initial state.
    pub dead_loop: u64,
    /// Kernels whose shared binders had to be given distinct variables first.
    pub renamed: u64,
}

impl RuleCounts {
    fn rewrites(&self) -> u64 {
        self.fold
            + self.identity
            + self.cse
            + self.dead_let
            + self.inline
            + self.split
            + self.projection
            + self.branch
            + self.float
            + self.dead_loop
            + self.renamed
    }

    fn add(&mut self, o: &RuleCounts) {
        self.fold += o.fold;
        self.identity += o.identity;
        self.cse += o.cse;
        self.dead_let += o.dead_let;
        self.inline += o.inline;
        self.split += o.split;
        self.projection += o.projection;
        self.branch += o.branch;
        self.float += o.float;
        self.dead_loop += o.dead_loop;
        self.renamed += o.renamed;
    }
}

impl fmt::Display for RuleCounts {
    /// The rules that fired, as `fold 3, cse 2`, or `nothing` if none did.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let all = [
            ("fold", self.fold),
            ("identity", self.identity),
            ("cse", self.cse),
            ("dead-let", self.dead_let),
            ("inline", self.inline),
            ("split", self.split),
            ("projection", self.projection),
            ("branch", self.branch),
            ("float", self.float),
            ("dead-loop", self.dead_loop),
            ("renamed", self.renamed),
        ];
        let mut first = true;
        for (name, n) in all.into_iter().filter(|(_, n)| *n > 0) {
            if !first {
                f.write_str(", ")?;
            }
            write!(f, "{name} {n}")?;
            first = false;
        }
        if first {
            f.write_str("nothing")?;
        }
        Ok(())
    }
}

/// What simplifying one kernel did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SimplifyReport {
    /// The kernel's name.
    pub kernel: String,
    /// Rebuilds run (the last one changed nothing if `fixpoint`).
    pub iterations: u32,
    /// Whether a fixpoint was reached within the iteration limit.
    pub fixpoint: bool,
    /// Rule applications summed over all iterations.
    pub counts: RuleCounts,
}

impl fmt::Display for SimplifyReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = if self.iterations == 1 { "" } else { "s" };
        if self.fixpoint {
            write!(
                f,
                "kernel `{}`: fixpoint after {} iteration{s}",
                self.kernel, self.iterations
            )?;
        } else {
            write!(
                f,
                "kernel `{}`: stopped at the limit of {} iteration{s}, no fixpoint",
                self.kernel, self.iterations
            )?;
        }
        write!(f, " ({})", self.counts)
    }
}

/// Simplifies one kernel. Fails only if a node refers to a node the arena does not hold.
pub fn simplify_kernel(
    kernel: Kernel,
    opts: &SimplifyOptions,
) -> Result<(Kernel, SimplifyReport), PassError> {
    let dangling = |k: &Kernel, d: analysis::DanglingNode| PassError {
        pass: SIMPLIFY.name.into(),
        kernel: Some(k.name.clone()),
        message: format!(
            "a node refers to node [{}], which the kernel's arena does not hold",
            d.index
        ),
        span: k.span,
    };
    let mut report = SimplifyReport {
        kernel: kernel.name.clone(),
        iterations: 0,
        fixpoint: false,
        counts: RuleCounts::default(),
    };
    let mut k = kernel;
    let mut garbage = false;
    while report.iterations < opts.max_iterations {
        report.iterations += 1;
        let mut order = analysis::post_order(&k).map_err(|d| dangling(&k, d))?;
        let mut counts = RuleCounts::default();
        if let Some(renamed) = scope::unique_binders(&k, &order) {
            k = renamed;
            order = analysis::post_order(&k).map_err(|d| dangling(&k, d))?;
            counts.renamed += 1;
        }
        let an = analysis::analyze(&k, &order);
        let (next, round) = rebuild::Round::run(&k, &an);
        counts.add(&round);
        // A round that applied no rule and merged nothing rebuilt an isomorphic copy.
        let changed = counts.rewrites() > 0 || next.exprs.len() != an.reachable;
        garbage = next.exprs.len() != next.reachable_nodes();
        report.counts.add(&counts);
        k = next;
        if !changed {
            report.fixpoint = true;
            break;
        }
    }
    if garbage {
        k = compact(&k);
    }
    Ok((k, report))
}

/// Simplifies every kernel of a module.
pub fn simplify_module(
    m: Module,
    opts: &SimplifyOptions,
) -> Result<(Module, Vec<SimplifyReport>), PassError> {
    let mut kernels = Vec::with_capacity(m.kernels.len());
    let mut reports = Vec::with_capacity(m.kernels.len());
    for k in m.kernels {
        let (k, r) = simplify_kernel(k, opts)?;
        kernels.push(k);
        reports.push(r);
    }
    Ok((Module { kernels }, reports))
}

/// A copy of `k` holding only the nodes reachable from its body (sharing kept).
fn compact(k: &Kernel) -> Kernel {
    let Ok(order) = analysis::post_order(k) else {
        return k.clone();
    };
    let mut map = vec![ExprId::default(); k.exprs.len()];
    let mut out = empty_like(k);
    for e in order {
        let node = k.exprs[e].map_children(|c| map[c.index()]);
        map[e.index()] = out.add_spanned(node, k.span(e));
    }
    out.body = map[k.body.index()];
    out
}

/// A kernel with the declarations and variables of `k` and no expressions yet.
fn empty_like(k: &Kernel) -> Kernel {
    Kernel {
        name: k.name.clone(),
        grid: k.grid,
        params: k.params.clone(),
        inputs: k.inputs.clone(),
        outputs: k.outputs.clone(),
        scratch: k.scratch,
        exprs: Default::default(),
        spans: Vec::new(),
        vars: k.vars.clone(),
        body: ExprId::default(),
        span: k.span,
    }
}

/// The `simplify` pass.
struct Simplify(SimplifyOptions);

impl Pass for Simplify {
    fn info(&self) -> &'static PassInfo {
        &SIMPLIFY
    }

    fn run(&self, module: Module) -> Result<(Module, PassStats), PassError> {
        let (m, reports) = simplify_module(module, &self.0)?;
        let stats = PassStats {
            iterations: reports.iter().map(|r| r.iterations).max(),
            notes: reports.iter().map(ToString::to_string).collect(),
        };
        Ok((m, stats))
    }
}
