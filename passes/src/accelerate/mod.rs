//! A model of Accelerate 1.3's scalar simplification pipeline (Trafo/Sharing.hs, Trafo/Simplify.hs,
//! Trafo/Shrink.hs, Trafo/Substitution.hs at v1.3.0.0), as lalo passes: faithful in algorithm, not in
//! Haskell, so that the seed study's compile time can be measured and taken apart inside lalo.
//!
//! The model works on its own term ([`term`]): a tree with de Bruijn indices over scalar binders, every
//! binder a pattern of its value's type and every use of a tuple variable the tuple of its scalar
//! variables, as Accelerate's `OpenExp` has it. Its passes:
//!
//! | pass | models | does |
//! |---|---|---|
//! | `lower-pile` | acc-bvh's `Pile` (app/Structures.hs) | every local vector a nested-tuple pile, pushed and popped as the seed did ([`pile`]) |
//! | `share(mode=accelerate)` | `Sharing.convertFun` (sharing recovery, on by default for scalar code) | every node with several parents becomes a `let` of its type where its uses meet, even a tuple of variables; no CSE (`mode=cse` merges equal nodes first) |
//! | `expand-sharing` | `-fno-exp-sharing` | the DAG unfolded into a tree: every use its own copy |
//! | `split-tuple-lets` | `Simplify.cvtLet` | a `let` of a tuple term becomes one `let` per scalar |
//! | `shrink(mode=accelerate)` | `Shrink.shrinkE` with `Substitution.inline` | inlines variable and single-use `let`s, one whole-body rebuild each |
//! | `accelerate-simplify` | `Simplify.simplifyFun` | sharing, one simplify, then shrink and simplify alternately until either reports no change, at most 25 rounds |
//!
//! Each pass but `lower-pile` and `expand-sharing` reads its input with sharing recovered (`share(mode=accelerate)`),
//! and writes a tree. Every rule is exact, so the model is a correct simplifier, only a slow one: what it
//! costs is counted in [`Work`] (`inlines`, and `rebuilds`, the nodes built by substitution and
//! re-indexing).

mod convert;
pub mod pile;
mod rules;
mod shrink;
mod term;
#[cfg(test)]
mod tests;

pub use convert::Sharing;
pub use shrink::{Substitution, Uses};

use crate::{OptionInfo, Pass, PassError, PassInfo, PassOptions, PassStats};
use lalo_ir::verify::{verify_kernel, Stage, VerifyOptions};
use lalo_ir::{Kernel, Module};
use std::fmt;
use term::Term;

/// The iteration limit of Accelerate's simplifier (`lIMIT` in Simplify.hs).
pub const MAX_ITERATIONS: u32 = 25;

/// Largest term the model builds before giving up (the no-sharing mode grows exponentially).
pub const DEFAULT_NODE_LIMIT: u64 = 50_000_000;

/// When the simplify-and-shrink loop stops.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stop {
    /// As soon as either pass reports no change (Simplify.hs, `iterate` and NOTE [Simplifier iterations]).
    Either,
    /// Only after a round of simplify and shrink in which neither changed anything: a fixpoint (the ablation
    /// of Accelerate's rule).
    Neither,
}

/// The model's configuration: Accelerate's, or Accelerate's with one ingredient changed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ModelOptions {
    /// How shared nodes are read.
    pub sharing: Sharing,
    /// Whether tuple `let`s are split per scalar.
    pub split: bool,
    /// How inlined values are substituted.
    pub substitution: Substitution,
    /// How uses are counted.
    pub uses: Uses,
    /// When the simplify-and-shrink loop stops.
    pub stop: Stop,
    /// Most simplify-and-shrink rounds.
    pub max_iterations: u32,
    /// Largest term built.
    pub node_limit: u64,
}

impl ModelOptions {
    /// Accelerate 1.3's pipeline.
    pub const ACCELERATE: ModelOptions = ModelOptions {
        sharing: Sharing::Physical,
        split: true,
        substitution: Substitution::PerLet,
        uses: Uses::Recount,
        stop: Stop::Either,
        max_iterations: MAX_ITERATIONS,
        node_limit: DEFAULT_NODE_LIMIT,
    };
}

impl Default for ModelOptions {
    fn default() -> Self {
        ModelOptions::ACCELERATE
    }
}

/// What the model did: its work counted, and the term's size.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Work {
    /// `let`s inlined (or removed) by shrink.
    pub inlines: u64,
    /// Nodes built by substitution and re-indexing.
    pub rebuilds: u64,
    /// Tuple `let`s split.
    pub splits: u64,
    /// `let`s that sharing recovery introduced.
    pub shared_lets: u64,
    /// Rounds run: shrink passes (each followed by a simplify pass unless the loop stopped there).
    pub iterations: u32,
    /// Whether the loop stopped because a pass changed nothing, not at the limit.
    pub settled: bool,
    /// Term size after sharing recovery.
    pub size_in: u64,
    /// Term size at the end.
    pub size_out: u64,
}

impl fmt::Display for Work {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} round{}{}, {} inlines, {} nodes rebuilt, {} splits, {} shared lets, size {} -> {}",
            self.iterations,
            if self.iterations == 1 { "" } else { "s" },
            if self.settled {
                " until a pass changed nothing"
            } else {
                ""
            },
            self.inlines,
            self.rebuilds,
            self.splits,
            self.shared_lets,
            self.size_in,
            self.size_out
        )
    }
}

/// Runs `f` on a thread with a stack deep enough for the model's recursion over deep terms.
fn deep<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    std::thread::scope(|s| {
        std::thread::Builder::new()
            .stack_size(1 << 30)
            .spawn_scoped(s, f)
            .expect("a thread for the model")
            .join()
            .unwrap_or_else(|p| std::panic::resume_unwind(p))
    })
}

fn error(pass: &str, k: &Kernel, message: String) -> PassError {
    PassError {
        pass: pass.to_string(),
        kernel: Some(k.name.clone()),
        message,
        span: k.span,
    }
}

/// Reads `k` as a term, with `sharing`.
fn read(pass: &str, k: &Kernel, sharing: Sharing, limit: u64) -> Result<(Term, u64), PassError> {
    let info = verify_kernel(
        k,
        &VerifyOptions {
            stage: Stage::Lowered,
        },
    )
    .map_err(|e| {
        error(
            pass,
            k,
            format!("the kernel does not verify: {}", e[0].message),
        )
    })?;
    convert::to_term(k, &info, sharing, limit).map_err(|e| match e {
        convert::ConvError::TooBig(n) => error(
            pass,
            k,
            format!("the term exceeds the model's limit of {n} nodes"),
        ),
        convert::ConvError::Unbound => error(pass, k, "a variable is used out of scope".into()),
    })
}

/// Simplifies `k` as Accelerate 1.3's `simplifyFun` would, configured by `opts`.
pub fn simplify_kernel(k: &Kernel, opts: &ModelOptions) -> Result<(Kernel, Work), PassError> {
    deep(|| {
        let (t, shared_lets) = read(ACCELERATE_SIMPLIFY.name, k, opts.sharing, opts.node_limit)?;
        let mut w = Work {
            shared_lets,
            size_in: t.size(),
            ..Work::default()
        };
        let t = iterate(t, opts, &mut w);
        w.size_out = t.size();
        Ok((convert::to_kernel(k, &t), w))
    })
}

/// Simplify and shrink `t` as `opts` says, counting into `w` (`Simplify.iterate`).
fn iterate(mut t: Term, opts: &ModelOptions, w: &mut Work) -> Term {
    match opts.stop {
        Stop::Either => {
            // Simplify.hs, `iterate`: one simplify pass, then shrink and simplify alternately, stopping as
            // soon as either reports no change (`fix`: `not shrunk` returns the shrunk term, `not
            // simplified` the simplified one), at most `lIMIT` rounds.
            t = rules::simplify_once(t, opts.split, w).1;
            while w.iterations < opts.max_iterations {
                w.iterations += 1;
                let (shrunk, t1) = shrink::shrink(t, opts.substitution, opts.uses, w);
                t = t1;
                if !shrunk {
                    w.settled = true;
                    break;
                }
                let (simplified, t2) = rules::simplify_once(t, opts.split, w);
                t = t2;
                if !simplified {
                    w.settled = true;
                    break;
                }
            }
        }
        Stop::Neither => {
            while w.iterations < opts.max_iterations {
                w.iterations += 1;
                let (simplified, t1) = rules::simplify_once(t, opts.split, w);
                let (shrunk, t2) = shrink::shrink(t1, opts.substitution, opts.uses, w);
                t = t2;
                if !simplified && !shrunk {
                    w.settled = true;
                    break;
                }
            }
        }
    }
    t
}

/// One model pass over every kernel of a module: read, `f`, write.
fn map_module(
    pass: &'static PassInfo,
    module: Module,
    sharing: Sharing,
    f: impl Fn(Term, &mut Work) -> Term + Sync,
) -> Result<(Module, PassStats), PassError> {
    let mut stats = PassStats::default();
    let mut kernels = Vec::new();
    for k in module.kernels {
        let (out, w) = deep(|| {
            let (t, shared_lets) = read(pass.name, &k, sharing, DEFAULT_NODE_LIMIT)?;
            let mut w = Work {
                shared_lets,
                size_in: t.size(),
                ..Work::default()
            };
            let t = f(t, &mut w);
            w.size_out = t.size();
            Ok::<_, PassError>((convert::to_kernel(&k, &t), w))
        })?;
        stats.notes.push(format!("kernel `{}`: {w}", k.name));
        kernels.push(out);
    }
    Ok((Module { kernels }, stats))
}

fn bad(pass: &str, message: String) -> PassError {
    PassError {
        pass: pass.to_string(),
        kernel: None,
        message,
        span: Default::default(),
    }
}

fn choice<'a>(
    pass: &PassInfo,
    opts: &'a PassOptions,
    key: &str,
) -> Result<Option<&'a str>, PassError> {
    for k in opts.0.keys() {
        if !pass.options.iter().any(|o| o.name == k) {
            return Err(bad(pass.name, format!("unknown option `{k}`")));
        }
    }
    let info = pass.options.iter().find(|o| o.name == key);
    match (opts.get(key), info) {
        (Some(v), Some(i)) if !i.values.is_empty() && !i.values.contains(&v) => Err(bad(
            pass.name,
            format!("`{key}={v}` is not one of {}", i.values.join(", ")),
        )),
        (v, _) => Ok(v),
    }
}

/// The registry entry of `share`.
pub static SHARE: PassInfo = PassInfo {
    name: "share",
    description:
        "Accelerate's sharing recovery: every shared node a let of its type where its uses meet",
    options: &[OptionInfo {
        name: "mode",
        values: &["accelerate", "cse"],
        default: Some("accelerate"),
        description: "accelerate: nodes with several parents only; cse: equal nodes merged first",
    }],
    create: |opts| {
        let sharing = match choice(&SHARE, opts, "mode")? {
            Some("cse") => Sharing::Cse,
            _ => Sharing::Physical,
        };
        Ok(Box::new(ModelPass {
            info: &SHARE,
            kind: Kind::Share(sharing),
        }))
    },
};

/// The registry entry of `lower-pile`.
pub static LOWER_PILE: PassInfo = PassInfo {
    name: "lower-pile",
    description: "lower local vectors to acc-bvh's nested-tuple Pile (push and pop as chains of conditionals)",
    options: &[],
    create: |_| {
        Ok(Box::new(ModelPass {
            info: &LOWER_PILE,
            kind: Kind::LowerPile,
        }))
    },
};

/// The registry entry of `expand-sharing`.
pub static EXPAND_SHARING: PassInfo = PassInfo {
    name: "expand-sharing",
    description:
        "unfold the DAG into a tree, every use its own copy (Accelerate without sharing recovery)",
    options: &[],
    create: |_| {
        Ok(Box::new(ModelPass {
            info: &EXPAND_SHARING,
            kind: Kind::Share(Sharing::None),
        }))
    },
};

/// The registry entry of `split-tuple-lets`.
pub static SPLIT_TUPLE_LETS: PassInfo = PassInfo {
    name: "split-tuple-lets",
    description: "Accelerate's cvtLet: a let of a tuple term becomes one let per scalar",
    options: &[],
    create: |_| {
        Ok(Box::new(ModelPass {
            info: &SPLIT_TUPLE_LETS,
            kind: Kind::Split,
        }))
    },
};

/// The registry entry of `shrink`.
pub static SHRINK: PassInfo = PassInfo {
    name: "shrink",
    description: "Accelerate's shrinkE: inline variable and single-use lets by substitution",
    options: &[
        OptionInfo {
            name: "mode",
            values: &["accelerate", "batched"],
            default: Some("accelerate"),
            description: "accelerate: one whole-body rebuild per let; batched: one rebuild for all",
        },
        OptionInfo {
            name: "uses",
            values: &["recount", "cached"],
            default: Some("recount"),
            description: "recount: walk the body per let; cached: count once per pass",
        },
    ],
    create: |opts| {
        let sub = match choice(&SHRINK, opts, "mode")? {
            Some("batched") => Substitution::Batched,
            _ => Substitution::PerLet,
        };
        let uses = match choice(&SHRINK, opts, "uses")? {
            Some("cached") => Uses::Cached,
            _ => Uses::Recount,
        };
        Ok(Box::new(ModelPass {
            info: &SHRINK,
            kind: Kind::Shrink(sub, uses),
        }))
    },
};

/// The registry entry of `accelerate-simplify`.
pub static ACCELERATE_SIMPLIFY: PassInfo = PassInfo {
    name: "accelerate-simplify",
    description:
        "the model of Accelerate 1.3's simplifyFun: sharing, then simplify and shrink until one changes nothing",
    options: &[
        OptionInfo {
            name: "sharing",
            values: &["accelerate", "cse", "none"],
            default: Some("accelerate"),
            description: "how shared nodes are read (none: the DAG unfolded)",
        },
        OptionInfo {
            name: "split",
            values: &["on", "off"],
            default: Some("on"),
            description: "whether tuple lets are split per scalar",
        },
        OptionInfo {
            name: "substitution",
            values: &["per-let", "batched"],
            default: Some("per-let"),
            description: "one whole-body rebuild per inlined let, or one per shrink pass",
        },
        OptionInfo {
            name: "uses",
            values: &["recount", "cached"],
            default: Some("recount"),
            description: "walk the body per let to count uses, or count once per pass",
        },
        OptionInfo {
            name: "stop",
            values: &["either", "neither"],
            default: Some("either"),
            description: "stop when either pass changes nothing (Accelerate), or only when neither does",
        },
        OptionInfo {
            name: "max-iterations",
            values: &[],
            default: Some("25"),
            description: "most simplify-and-shrink rounds (a positive integer)",
        },
    ],
    create: |opts| {
        let p = &ACCELERATE_SIMPLIFY;
        let mut o = ModelOptions::ACCELERATE;
        o.sharing = match choice(p, opts, "sharing")? {
            Some("cse") => Sharing::Cse,
            Some("none") => Sharing::None,
            _ => Sharing::Physical,
        };
        o.split = choice(p, opts, "split")? != Some("off");
        if choice(p, opts, "substitution")? == Some("batched") {
            o.substitution = Substitution::Batched;
        }
        if choice(p, opts, "uses")? == Some("cached") {
            o.uses = Uses::Cached;
        }
        if choice(p, opts, "stop")? == Some("neither") {
            o.stop = Stop::Neither;
        }
        if let Some(v) = choice(p, opts, "max-iterations")? {
            o.max_iterations = match v.parse::<u32>() {
                Ok(n) if n > 0 => n,
                _ => {
                    return Err(bad(
                        p.name,
                        format!("max-iterations must be a positive integer, not `{v}`"),
                    ))
                }
            };
        }
        Ok(Box::new(ModelPass {
            info: p,
            kind: Kind::Full(o),
        }))
    },
};

#[derive(Clone, Copy)]
enum Kind {
    LowerPile,
    Share(Sharing),
    Split,
    Shrink(Substitution, Uses),
    Full(ModelOptions),
}

struct ModelPass {
    info: &'static PassInfo,
    kind: Kind,
}

impl Pass for ModelPass {
    fn info(&self) -> &'static PassInfo {
        self.info
    }

    fn run(&self, module: Module) -> Result<(Module, PassStats), PassError> {
        match self.kind {
            Kind::LowerPile => {
                let mut kernels = Vec::new();
                for k in &module.kernels {
                    let info = verify_kernel(
                        k,
                        &VerifyOptions {
                            stage: Stage::Source,
                        },
                    )
                    .map_err(|e| {
                        error(
                            LOWER_PILE.name,
                            k,
                            format!("the kernel does not verify: {}", e[0].message),
                        )
                    })?;
                    kernels.push(pile::lower_kernel(k, &info));
                }
                Ok((Module { kernels }, PassStats::default()))
            }
            Kind::Share(s) => map_module(self.info, module, s, |t, _| t),
            Kind::Split => map_module(self.info, module, Sharing::Physical, rules::split_only),
            Kind::Shrink(sub, uses) => map_module(self.info, module, Sharing::Physical, |t, w| {
                shrink::shrink(t, sub, uses, w).1
            }),
            Kind::Full(o) => {
                let mut stats = PassStats::default();
                let mut kernels = Vec::new();
                let mut rounds = 0;
                for k in &module.kernels {
                    let (out, w) = simplify_kernel(k, &o)?;
                    stats.notes.push(format!("kernel `{}`: {w}", k.name));
                    rounds = rounds.max(w.iterations);
                    kernels.push(out);
                }
                stats.iterations = Some(rounds);
                Ok((Module { kernels }, stats))
            }
        }
    }

    fn stage_after(&self) -> Option<Stage> {
        match self.kind {
            Kind::LowerPile => Some(Stage::NoVecs),
            _ => None,
        }
    }
}
