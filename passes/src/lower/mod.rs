//! `lower-locals`: the three ways to lower lalo's local vectors (`vec<T, N>`), selected by `approach`.
//!
//! - **expand-tuples** ([`expand`]): every vector becomes a tuple of `N` scalars; `vec_index` becomes a
//!   chain of selects (`variant=linear`), a balanced ladder of selects of depth `ceil(log2 N)` (`binary`,
//!   the default, as Mesa's `nir_lower_indirect_derefs`), or acc-bvh's right-leaning tree of `if`s
//!   (`cond-tree`, each branch of a write rebuilding the whole tuple). No vector remains.
//! - **global-stack** ([`stack`]): every vector lives in a slab of one `u32` scratch buffer
//!   (`layout=thread-major`, the default, or `interleaved`), and becomes a memory token threaded through the
//!   program. Needs each vector used linearly ([`lalo_ir::linearity`]); a program that is not is rejected
//!   with an error naming the value and where it was written. No vector remains.
//! - **vector-locals**: vectors stay as they are, and the backends map them to native local arrays: a
//!   vector type for `N <= 4` (dynamic extract/insert), a function-local array above. The IR is left
//!   unchanged; the pass runs the linearity analysis, which the backends rerun to update in place, and
//!   notes in its statistics the form of each vector and each non-linear value, for which the backend keeps
//!   a copy (so every program is accepted, and the copies are visible in `--time-passes`).
//!
//! Every lowering keeps whatever is not a vector untouched and builds its result in a fresh arena (a rewrite
//! with a memo table, so a shared node stays shared), giving each new node the span of the node it came from.
//! Out-of-range indices follow the `restrict` bounds policy (clamp to `N - 1`), the interpreter's default.

mod build;
mod expand;
mod stack;

use crate::{OptionInfo, Pass, PassError, PassInfo, PassOptions, PassStats};
use lalo_ir::linearity::Linearity;
use lalo_ir::verify::{verify_kernel, KernelInfo, Stage, VerifyOptions};
use lalo_ir::{Expr, Kernel, Module, Span, Type};
use std::collections::BTreeSet;

/// The registry entry of `lower-locals`.
pub static LOWER_LOCALS: PassInfo = PassInfo {
    name: "lower-locals",
    description: "lower local vectors: to tuples of scalars, to a global scratch stack, or to native local arrays",
    options: &[
        OptionInfo {
            name: "approach",
            values: &["expand-tuples", "global-stack", "vector-locals"],
            default: None,
            description: "how vectors are represented after lowering",
        },
        OptionInfo {
            name: "variant",
            values: &["linear", "binary", "cond-tree"],
            default: Some("binary"),
            description: "expand-tuples only: how a dynamic index selects a scalar",
        },
        OptionInfo {
            name: "layout",
            values: &["thread-major", "interleaved"],
            default: Some("thread-major"),
            description: "global-stack only: how the invocations' slabs are laid out in the scratch buffer",
        },
    ],
    create,
};

/// How a lowered vector is represented.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Approach {
    /// A tuple of `N` scalars, indexed by selects or conditionals.
    ExpandTuples(Variant),
    /// A slab of a global scratch buffer, threaded by a memory token.
    GlobalStack(Layout),
    /// A native local array (vector for `N <= 4`, array above), left to the backends.
    VectorLocals,
}

/// How expand-tuples selects element `i`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Variant {
    /// A chain of `N - 1` selects comparing `i` with each position.
    Linear,
    /// A balanced ladder of selects on `i < mid`, of depth `ceil(log2 N)`.
    Binary,
    /// A right-leaning tree of `N - 1` conditionals; a write rebuilds the whole tuple in each branch.
    CondTree,
}

/// Where global-stack puts element `i` of a region at `base` for invocation `tid`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Layout {
    /// `tid * per_invocation + base + i`: each invocation's slab is contiguous.
    ThreadMajor,
    /// `(base + i) * threads + tid`: neighbouring invocations touch neighbouring words.
    Interleaved,
}

impl Approach {
    /// Reads `approach`, `variant` and `layout`; an option that does not fit the approach is an error.
    pub fn from_options(opts: &PassOptions) -> Result<Approach, String> {
        for key in opts.0.keys() {
            if !LOWER_LOCALS.options.iter().any(|o| o.name == key) {
                return Err(format!(
                    "unknown option `{key}` (expected approach, variant or layout)"
                ));
            }
        }
        let choice = |key: &str| -> Result<Option<&str>, String> {
            let info = LOWER_LOCALS.options.iter().find(|o| o.name == key);
            match (opts.get(key), info) {
                (Some(v), Some(info)) if !info.values.contains(&v) => Err(format!(
                    "`{key}={v}` is not one of {}",
                    info.values.join(", ")
                )),
                (v, _) => Ok(v),
            }
        };
        let (variant, layout) = (choice("variant")?, choice("layout")?);
        let approach = choice("approach")?.ok_or_else(|| {
            "missing option `approach` (expand-tuples, global-stack or vector-locals)".to_string()
        })?;
        let misplaced = |key: &str, value: Option<&str>, wants: &str| match value {
            Some(v) => Err(format!(
                "`{key}={v}` does not apply to approach={approach} (only to approach={wants})"
            )),
            None => Ok(()),
        };
        match approach {
            "expand-tuples" => {
                misplaced("layout", layout, "global-stack")?;
                Ok(Approach::ExpandTuples(match variant.unwrap_or("binary") {
                    "linear" => Variant::Linear,
                    "cond-tree" => Variant::CondTree,
                    _ => Variant::Binary,
                }))
            }
            "global-stack" => {
                misplaced("variant", variant, "expand-tuples")?;
                Ok(Approach::GlobalStack(
                    match layout.unwrap_or("thread-major") {
                        "interleaved" => Layout::Interleaved,
                        _ => Layout::ThreadMajor,
                    },
                ))
            }
            _ => {
                misplaced("variant", variant, "expand-tuples")?;
                misplaced("layout", layout, "global-stack")?;
                Ok(Approach::VectorLocals)
            }
        }
    }
}

fn create(opts: &PassOptions) -> Result<Box<dyn Pass>, PassError> {
    let approach = Approach::from_options(opts).map_err(|message| PassError {
        pass: LOWER_LOCALS.name.to_string(),
        kernel: None,
        message,
        span: Span::default(),
    })?;
    Ok(Box::new(LowerLocals { approach }))
}

/// The `lower-locals` pass with its approach chosen.
#[derive(Clone, Copy, Debug)]
pub struct LowerLocals {
    /// What vectors become.
    pub approach: Approach,
}

impl Pass for LowerLocals {
    fn info(&self) -> &'static PassInfo {
        &LOWER_LOCALS
    }

    fn run(&self, module: Module) -> Result<(Module, PassStats), PassError> {
        let mut stats = PassStats::default();
        let mut kernels = Vec::with_capacity(module.kernels.len());
        for k in module.kernels {
            kernels.push(lower_kernel(&k, self.approach, &mut stats.notes)?);
        }
        Ok((Module { kernels }, stats))
    }

    fn stage_after(&self) -> Option<Stage> {
        match self.approach {
            Approach::ExpandTuples(_) | Approach::GlobalStack(_) => Some(Stage::NoVecs),
            Approach::VectorLocals => None,
        }
    }
}

fn error(k: &Kernel, message: String, span: Span) -> PassError {
    PassError {
        pass: LOWER_LOCALS.name.to_string(),
        kernel: Some(k.name.clone()),
        message,
        span,
    }
}

/// Lowers one kernel, appending what the user should know to `notes`.
pub fn lower_kernel(
    k: &Kernel,
    approach: Approach,
    notes: &mut Vec<String>,
) -> Result<Kernel, PassError> {
    if k.scratch.is_some() {
        return Err(error(
            k,
            "the kernel is already lowered to a global stack".to_string(),
            k.span,
        ));
    }
    let info = verify_kernel(
        k,
        &VerifyOptions {
            stage: Stage::Source,
        },
    )
    .map_err(|errs| {
        let first = &errs[0];
        error(
            k,
            format!("the kernel does not verify: {}", first.message),
            first.span,
        )
    })?;
    match approach {
        Approach::ExpandTuples(variant) => Ok(expand::expand_kernel(k, &info, variant)),
        Approach::GlobalStack(layout) => {
            let lin = Linearity::analyze(k, &info);
            if let Some(v) = lin.violations.first() {
                return Err(error(
                    k,
                    format!("{v}; global-stack needs each vec used once"),
                    v.span,
                ));
            }
            let out = stack::stack_kernel(k, &info, layout);
            if let Some(s) = out.scratch {
                notes.push(format!(
                    "kernel `{}`: global stack of {} u32 per invocation",
                    k.name, s.per_invocation
                ));
            }
            Ok(out)
        }
        Approach::VectorLocals => {
            vector_notes(k, &info, notes);
            Ok(k.clone())
        }
    }
}

/// Notes the native form of each vector type and each value the backend must copy.
fn vector_notes(k: &Kernel, info: &KernelInfo, notes: &mut Vec<String>) {
    let mut forms = BTreeSet::new();
    for (e, node) in k.exprs.iter() {
        if let (Expr::VecFill { .. }, Some(Type::Vec { elem, len })) = (node, info.get(e)) {
            forms.insert((*len, *elem));
        }
    }
    for (len, elem) in forms {
        let form = if len <= 4 {
            format!("vec{len}<{elem}>")
        } else {
            format!("array<{elem}, {len}>")
        };
        notes.push(format!(
            "kernel `{}`: vec<{elem}, {len}> becomes a local {form}",
            k.name
        ));
    }
    let lin = Linearity::analyze(k, info);
    for v in &lin.violations {
        notes.push(format!(
            "kernel `{}`: {v}; the write at {} copies its vector (used at {})",
            k.name, v.written_at, v.span
        ));
    }
}
