//! `lower-locals`: the ways to lower lalo's local vectors (`vec<T, N>`), selected by `approach`.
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
//! - **workgroup-stack** ([`stack`]): as global-stack, in each workgroup's own memory, lane-interleaved.
//! - **hybrid** ([`hybrid`]): a vector longer than `k` (option `k`, 4 by default) keeps a window of `k`
//!   entries in registers (as expand-tuples/binary) and the rest in memory: native local arrays
//!   (`spill=local`, the default, as vector-locals) or the global scratch buffer (`spill=global`, as
//!   global-stack/thread-major, which needs linear vectors). A write outside the window slides it, spilling
//!   and refilling a block of `k`. A vector of at most `k` elements lives in registers whole.
//!
//! Every lowering keeps whatever is not a vector untouched and builds its result in a fresh arena (a rewrite
//! with a memo table, so a shared node stays shared), giving each new node the span of the node it came from.
//! Out-of-range indices follow the bounds policy of option `bounds` (the interpreter's, `restrict` by
//! default): expand-tuples and global-stack compile it into the code they write, since no vector is left for
//! a backend to check; vector-locals leaves vectors to the backend, whose own policy decides. Under
//! `unchecked` an out-of-range access is undefined: expand-tuples still lands on the last element (its
//! selection has no cheaper form), global-stack drops the clamp.

mod build;
mod expand;
mod hybrid;
mod stack;

use crate::{OptionInfo, Pass, PassError, PassInfo, PassOptions, PassStats, Pipeline};
use lalo_ir::linearity::Linearity;
use lalo_ir::verify::{verify_kernel, KernelInfo, Stage, VerifyOptions};
use lalo_ir::{BoundsPolicy, Expr, Kernel, Module, Span, Type};
use std::collections::BTreeSet;
use std::fmt;
use std::str::FromStr;

/// The registry entry of `lower-locals`.
pub static LOWER_LOCALS: PassInfo = PassInfo {
    name: "lower-locals",
    description: "lower local vectors: to tuples of scalars, a global or workgroup scratch stack, native local arrays, or a register window over memory",
    options: &[
        OptionInfo {
            name: "approach",
            values: &APPROACH_VALUES,
            default: None,
            description: "how vectors are represented after lowering",
        },
        OptionInfo {
            name: "variant",
            values: &VARIANT_VALUES,
            default: default_choice("variant"),
            description: "expand-tuples only: how a dynamic index selects a scalar",
        },
        OptionInfo {
            name: "layout",
            values: &LAYOUT_VALUES,
            default: default_choice("layout"),
            description: "global-stack only: how the invocations' slabs are laid out in the scratch buffer",
        },
        OptionInfo {
            name: "spill",
            values: &SPILL_VALUES,
            default: default_choice("spill"),
            description: "hybrid only: where the entries outside the register window live",
        },
        OptionInfo {
            name: HYBRID_K_OPTION,
            values: &HYBRID_K_VALUES,
            default: Some(HYBRID_K_VALUES[DEFAULT_HYBRID_K as usize - 1]),
            description: "hybrid only: how many entries of a vector stay in registers",
        },
        OptionInfo {
            name: "bounds",
            values: &BOUNDS_VALUES,
            default: Some("restrict"),
            description: "every approach but vector-locals: the bounds policy compiled into the lowered accesses",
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
    /// A slab of each workgroup's own memory (workgroup memory on a GPU), lane-interleaved, threaded by a
    /// memory token as global-stack is.
    WorkgroupStack,
    /// A window of `k` entries in registers, the rest spilled to memory in blocks.
    Hybrid {
        /// Where the entries outside the window live.
        spill: Spill,
        /// The window's length, `1..=MAX_HYBRID_K`.
        k: u8,
    },
}

/// Where hybrid keeps the entries outside its register window.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Spill {
    /// A native local array (local memory on a GPU), as vector-locals.
    Local,
    /// The global scratch buffer, thread-major, as global-stack.
    Global,
}

/// hybrid's window length when option `k` is not given.
pub const DEFAULT_HYBRID_K: u8 = 4;

/// The longest register window hybrid accepts.
pub const MAX_HYBRID_K: u8 = 16;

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

/// A lowering's entry in [`LOWERINGS`]: the value and the `lower-locals` options that select it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LoweringInfo {
    /// The lowering.
    pub approach: Approach,
    /// The value of option `approach`, e.g. `expand-tuples`.
    pub family: &'static str,
    /// The option that picks it among its family's lowerings, with its value, e.g. `("variant", "linear")`.
    pub choice: Option<(&'static str, &'static str)>,
    /// Whether it is the one picked when that option is not given.
    pub default: bool,
}

/// Every lowering, in the order of tables, sweeps and tests: the one list a new lowering is added to.
pub const LOWERINGS: &[LoweringInfo] = &[
    LoweringInfo {
        approach: Approach::ExpandTuples(Variant::Linear),
        family: "expand-tuples",
        choice: Some(("variant", "linear")),
        default: false,
    },
    LoweringInfo {
        approach: Approach::ExpandTuples(Variant::Binary),
        family: "expand-tuples",
        choice: Some(("variant", "binary")),
        default: true,
    },
    LoweringInfo {
        approach: Approach::ExpandTuples(Variant::CondTree),
        family: "expand-tuples",
        choice: Some(("variant", "cond-tree")),
        default: false,
    },
    LoweringInfo {
        approach: Approach::GlobalStack(Layout::ThreadMajor),
        family: "global-stack",
        choice: Some(("layout", "thread-major")),
        default: true,
    },
    LoweringInfo {
        approach: Approach::GlobalStack(Layout::Interleaved),
        family: "global-stack",
        choice: Some(("layout", "interleaved")),
        default: false,
    },
    LoweringInfo {
        approach: Approach::VectorLocals,
        family: "vector-locals",
        choice: None,
        default: true,
    },
    LoweringInfo {
        approach: Approach::WorkgroupStack,
        family: "workgroup-stack",
        choice: None,
        default: true,
    },
    LoweringInfo {
        approach: Approach::Hybrid {
            spill: Spill::Local,
            k: DEFAULT_HYBRID_K,
        },
        family: "hybrid",
        choice: Some(("spill", "local")),
        default: true,
    },
    LoweringInfo {
        approach: Approach::Hybrid {
            spill: Spill::Global,
            k: DEFAULT_HYBRID_K,
        },
        family: "hybrid",
        choice: Some(("spill", "global")),
        default: false,
    },
];

// The option values of `lower-locals`, computed from [`LOWERINGS`] so that they cannot disagree with it.
const APPROACH_VALUES: [&str; count_families()] = families();
const VARIANT_VALUES: [&str; count_choices("variant")] = choices("variant");
const LAYOUT_VALUES: [&str; count_choices("layout")] = choices("layout");
const SPILL_VALUES: [&str; count_choices("spill")] = choices("spill");
/// The option of `lower-locals` that sets hybrid's window length.
const HYBRID_K_OPTION: &str = "k";
const HYBRID_K_VALUES: [&str; MAX_HYBRID_K as usize] = [
    "1", "2", "3", "4", "5", "6", "7", "8", "9", "10", "11", "12", "13", "14", "15", "16",
];
const BOUNDS_VALUES: [&str; BoundsPolicy::ALL.len()] = {
    let mut out = [""; BoundsPolicy::ALL.len()];
    let mut i = 0;
    while i < out.len() {
        out[i] = BoundsPolicy::ALL[i].name();
        i += 1;
    }
    out
};

/// The option of `lower-locals` that applies to every approach.
const BOUNDS_OPTION: &str = "bounds";

const fn same(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

/// Whether `LOWERINGS[i]` is the first entry of its family.
const fn first_of_family(i: usize) -> bool {
    let mut j = 0;
    while j < i {
        if same(LOWERINGS[j].family, LOWERINGS[i].family) {
            return false;
        }
        j += 1;
    }
    true
}

const fn count_families() -> usize {
    let (mut i, mut n) = (0, 0);
    while i < LOWERINGS.len() {
        if first_of_family(i) {
            n += 1;
        }
        i += 1;
    }
    n
}

const fn families<const N: usize>() -> [&'static str; N] {
    let mut out = [""; N];
    let (mut i, mut n) = (0, 0);
    while i < LOWERINGS.len() {
        if first_of_family(i) {
            out[n] = LOWERINGS[i].family;
            n += 1;
        }
        i += 1;
    }
    out
}

const fn count_choices(key: &str) -> usize {
    let (mut i, mut n) = (0, 0);
    while i < LOWERINGS.len() {
        if let Some((k, _)) = LOWERINGS[i].choice {
            if same(k, key) {
                n += 1;
            }
        }
        i += 1;
    }
    n
}

const fn choices<const N: usize>(key: &str) -> [&'static str; N] {
    let mut out = [""; N];
    let (mut i, mut n) = (0, 0);
    while i < LOWERINGS.len() {
        if let Some((k, v)) = LOWERINGS[i].choice {
            if same(k, key) {
                out[n] = v;
                n += 1;
            }
        }
        i += 1;
    }
    out
}

const fn default_choice(key: &str) -> Option<&'static str> {
    let mut i = 0;
    while i < LOWERINGS.len() {
        if let (Some((k, v)), true) = (LOWERINGS[i].choice, LOWERINGS[i].default) {
            if same(k, key) {
                return Some(v);
            }
        }
        i += 1;
    }
    None
}

/// `a, b or c`.
fn or_list(items: &[&str]) -> String {
    match items {
        [] => String::new(),
        [one] => one.to_string(),
        [init @ .., last] => format!("{} or {last}", init.join(", ")),
    }
}

/// Why a lowering's name, or an approach and variant, name no lowering.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ApproachError {
    /// Not the name of any lowering.
    #[error("unknown lowering `{0}`; known: {known}", known = Approach::ALL.map(|a| a.to_string()).join(", "))]
    UnknownLowering(String),
    /// Not an approach.
    #[error("unknown approach `{0}`: {known}", known = or_list(&APPROACH_VALUES))]
    UnknownApproach(String),
    /// A variant given for an approach that has none.
    #[error("{approach} has no variants (got `{variant}`)")]
    NoVariants {
        /// The approach.
        approach: &'static str,
        /// The variant given.
        variant: String,
    },
    /// A window length hybrid does not accept.
    #[error("hybrid's k must be 1 to {MAX_HYBRID_K} (got `{0}`)")]
    HybridK(String),
    /// A variant the approach does not have.
    #[error("{approach} has no variant `{variant}`: {known}", known = or_list(&Approach::variants_of(.approach)))]
    UnknownVariant {
        /// The approach.
        approach: &'static str,
        /// The variant given.
        variant: String,
    },
}

impl Approach {
    /// Every lowering, in the order of [`LOWERINGS`].
    pub const ALL: [Approach; LOWERINGS.len()] = {
        let mut out = [Approach::VectorLocals; LOWERINGS.len()];
        let mut i = 0;
        while i < LOWERINGS.len() {
            out[i] = LOWERINGS[i].approach;
            i += 1;
        }
        out
    };

    /// The approaches (values of `--approach`), in the order of [`LOWERINGS`].
    pub const APPROACHES: &'static [&'static str] = &APPROACH_VALUES;

    /// Its entry in [`LOWERINGS`] (for hybrid, the entry of its `spill`, whatever its `k`).
    pub fn info(self) -> &'static LoweringInfo {
        let listed = match self {
            Approach::Hybrid { spill, .. } => Approach::Hybrid {
                spill,
                k: DEFAULT_HYBRID_K,
            },
            other => other,
        };
        LOWERINGS
            .iter()
            .find(|l| l.approach == listed)
            .expect("every lowering has an entry in LOWERINGS")
    }

    /// This lowering with hybrid's window length set to `k` (other lowerings have none: unchanged).
    pub fn with_hybrid_k(self, k: u8) -> Result<Approach, ApproachError> {
        match self {
            Approach::Hybrid { spill, .. } if (1..=MAX_HYBRID_K).contains(&k) => {
                Ok(Approach::Hybrid { spill, k })
            }
            Approach::Hybrid { .. } => Err(ApproachError::HybridK(k.to_string())),
            other => Ok(other),
        }
    }

    /// The approach, e.g. `expand-tuples`.
    pub fn family(self) -> &'static str {
        self.info().family
    }

    /// Whether it refuses a kernel whose vectors are not linear (each value used once after a write): the
    /// scratch stacks, global-stack, workgroup-stack and hybrid/global, which write in place.
    pub fn needs_linear(self) -> bool {
        matches!(
            self,
            Approach::GlobalStack(_)
                | Approach::WorkgroupStack
                | Approach::Hybrid {
                    spill: Spill::Global,
                    ..
                }
        )
    }

    /// The variant or layout within the approach, e.g. `cond-tree`; `None` for an approach without variants.
    pub fn variant(self) -> Option<&'static str> {
        self.info().choice.map(|(_, v)| v)
    }

    /// The variants (or layouts) of `approach`, in order; empty for one without variants.
    pub fn variants_of(approach: &str) -> Vec<&'static str> {
        LOWERINGS
            .iter()
            .filter(|l| l.family == approach)
            .filter_map(|l| l.choice.map(|(_, v)| v))
            .collect()
    }

    /// The lowering chosen by the command line's `--approach A [--variant V]` (no variant: the default one).
    pub fn from_pair(approach: &str, variant: Option<&str>) -> Result<Approach, ApproachError> {
        let mut family = LOWERINGS.iter().filter(|l| l.family == approach).peekable();
        let Some(first) = family.peek().copied() else {
            return Err(ApproachError::UnknownApproach(approach.to_string()));
        };
        let found = match variant {
            None => family.find(|l| l.default),
            Some(v) if first.choice.is_none() => {
                return Err(ApproachError::NoVariants {
                    approach: first.family,
                    variant: v.to_string(),
                })
            }
            Some(v) => family.find(|l| l.choice.is_some_and(|(_, c)| c == v)),
        };
        found
            .map(|l| l.approach)
            .ok_or_else(|| ApproachError::UnknownVariant {
                approach: first.family,
                variant: variant.unwrap_or_default().to_string(),
            })
    }

    /// The options of `lower-locals` that select this lowering, defaults written out.
    pub fn options(self) -> PassOptions {
        let info = self.info();
        let mut opts = PassOptions::default();
        opts.0.insert("approach".into(), info.family.into());
        if let Some((key, value)) = info.choice {
            opts.0.insert(key.into(), value.into());
        }
        if let Approach::Hybrid { k, .. } = self {
            opts.0.insert(HYBRID_K_OPTION.into(), k.to_string());
        }
        opts
    }

    /// The options of `lower-locals` for this lowering under `bounds` (written only when not `restrict`).
    pub fn options_with(self, bounds: BoundsPolicy) -> PassOptions {
        let mut opts = self.options();
        if bounds != BoundsPolicy::default() {
            opts.0.insert(BOUNDS_OPTION.into(), bounds.name().into());
        }
        opts
    }

    /// The pipeline of this lowering alone under `bounds`: `lower-locals` with [`Approach::options_with`].
    pub fn lower_pipeline(self, bounds: BoundsPolicy) -> Pipeline {
        let mut p = Pipeline::new();
        p.push(
            Box::new(LowerLocals {
                approach: self,
                bounds,
            }),
            self.options_with(bounds),
        );
        p
    }

    /// The lowering under `bounds` followed by `simplify` with its defaults, the pipeline every tool runs.
    pub fn pipeline(self, bounds: BoundsPolicy) -> Pipeline {
        let mut p = self.lower_pipeline(bounds);
        let simplify = (crate::SIMPLIFY.create)(&PassOptions::default())
            .expect("simplify's default options are valid");
        p.push(simplify, PassOptions::default());
        p
    }

    /// Reads `approach`, `variant` and `layout`; an option that does not fit the approach is an error.
    pub fn from_options(opts: &PassOptions) -> Result<Approach, String> {
        let options = LOWER_LOCALS.options;
        for key in opts.0.keys() {
            if !options.iter().any(|o| o.name == key) {
                let names: Vec<&str> = options.iter().map(|o| o.name).collect();
                return Err(format!(
                    "unknown option `{key}` (expected {})",
                    or_list(&names)
                ));
            }
        }
        for o in options {
            if let Some(v) = opts.get(o.name) {
                if !o.values.contains(&v) {
                    return Err(format!(
                        "`{}={v}` is not one of {}",
                        o.name,
                        o.values.join(", ")
                    ));
                }
            }
        }
        let approach = opts
            .get("approach")
            .ok_or_else(|| format!("missing option `approach` ({})", or_list(&APPROACH_VALUES)))?;
        // The option that chooses within this approach, if it has one; any other is misplaced.
        let key = LOWERINGS
            .iter()
            .find(|l| l.family == approach)
            .and_then(|l| l.choice.map(|(k, _)| k));
        let hybrid = approach == "hybrid";
        for (k, v) in &opts.0 {
            if k == "approach"
                || k == BOUNDS_OPTION
                || Some(k.as_str()) == key
                || (hybrid && k == HYBRID_K_OPTION)
            {
                continue;
            }
            let wants = LOWERINGS
                .iter()
                .find(|l| l.choice.is_some_and(|(c, _)| c == k))
                .map_or("hybrid", |l| l.family);
            return Err(format!(
                "`{k}={v}` does not apply to approach={approach} (only to approach={wants})"
            ));
        }
        let chosen = Approach::from_pair(approach, key.and_then(|k| opts.get(k)));
        let k = match opts.get(HYBRID_K_OPTION) {
            Some(v) => v
                .parse()
                .map_err(|_| format!("`{HYBRID_K_OPTION}={v}` is not a number"))?,
            None => DEFAULT_HYBRID_K,
        };
        chosen
            .and_then(|a| a.with_hybrid_k(k))
            .map_err(|e| e.to_string())
    }
}

impl fmt::Display for Approach {
    /// The lowering's stable name: `approach/variant`, or the approach alone, e.g. `expand-tuples/cond-tree`;
    /// hybrid's with its window length, `hybrid(4)/local`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let info = self.info();
        f.write_str(info.family)?;
        if let Approach::Hybrid { k, .. } = self {
            write!(f, "({k})")?;
        }
        match info.choice {
            Some((_, v)) => write!(f, "/{v}"),
            None => Ok(()),
        }
    }
}

impl FromStr for Approach {
    type Err = ApproachError;

    /// Parses the name [`Display`](fmt::Display) writes.
    fn from_str(s: &str) -> Result<Approach, ApproachError> {
        let unknown = || ApproachError::UnknownLowering(s.to_string());
        if let Some(found) = Approach::ALL.into_iter().find(|a| a.to_string() == s) {
            return Ok(found);
        }
        // `hybrid(K)/spill` with another window length.
        let rest = s.strip_prefix("hybrid(").ok_or_else(unknown)?;
        let (k, spill) = rest.split_once(")/").ok_or_else(unknown)?;
        let k: u8 = k.parse().map_err(|_| unknown())?;
        Approach::from_pair("hybrid", Some(spill))
            .map_err(|_| unknown())?
            .with_hybrid_k(k)
    }
}

/// Reads option `bounds` of `lower-locals` (`restrict` when absent).
pub fn bounds_from_options(opts: &PassOptions) -> Result<BoundsPolicy, String> {
    match opts.get(BOUNDS_OPTION) {
        None => Ok(BoundsPolicy::default()),
        Some(v) => BoundsPolicy::from_name(v).ok_or_else(|| {
            format!(
                "`{BOUNDS_OPTION}={v}` is not one of {}",
                BOUNDS_VALUES.join(", ")
            )
        }),
    }
}

fn create(opts: &PassOptions) -> Result<Box<dyn Pass>, PassError> {
    let chosen = Approach::from_options(opts).and_then(|approach| {
        let bounds = bounds_from_options(opts)?;
        Ok(LowerLocals { approach, bounds })
    });
    let pass = chosen.map_err(|message| PassError {
        pass: LOWER_LOCALS.name.to_string(),
        kernel: None,
        message,
        span: Span::default(),
    })?;
    Ok(Box::new(pass))
}

/// The `lower-locals` pass with its approach and bounds policy chosen.
#[derive(Clone, Copy, Debug)]
pub struct LowerLocals {
    /// What vectors become.
    pub approach: Approach,
    /// What an out-of-range vector access does in the lowered code.
    pub bounds: BoundsPolicy,
}

impl Pass for LowerLocals {
    fn info(&self) -> &'static PassInfo {
        &LOWER_LOCALS
    }

    fn run(&self, module: Module) -> Result<(Module, PassStats), PassError> {
        let mut stats = PassStats::default();
        let mut kernels = Vec::with_capacity(module.kernels.len());
        for k in module.kernels {
            kernels.push(lower_kernel(
                &k,
                self.approach,
                self.bounds,
                &mut stats.notes,
            )?);
        }
        Ok((Module { kernels }, stats))
    }

    fn stage_after(&self) -> Option<Stage> {
        match self.approach {
            Approach::ExpandTuples(_)
            | Approach::GlobalStack(_)
            | Approach::WorkgroupStack
            | Approach::Hybrid {
                spill: Spill::Global,
                ..
            } => Some(Stage::NoVecs),
            Approach::VectorLocals
            | Approach::Hybrid {
                spill: Spill::Local,
                ..
            } => None,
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

/// Lowers one kernel under `bounds`, appending what the user should know to `notes`.
pub fn lower_kernel(
    k: &Kernel,
    approach: Approach,
    bounds: BoundsPolicy,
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
        Approach::ExpandTuples(variant) => Ok(expand::expand_kernel(k, &info, variant, bounds)),
        Approach::GlobalStack(_) | Approach::WorkgroupStack => {
            let (slabs, name) = match approach {
                Approach::GlobalStack(layout) => (stack::Slabs::Global(layout), "global"),
                _ => (stack::Slabs::Workgroup, "workgroup"),
            };
            let lin = Linearity::analyze(k, &info);
            if let Some(v) = lin.violations.first() {
                return Err(error(
                    k,
                    format!("{v}; {} needs each vec used once", approach.family()),
                    v.span,
                ));
            }
            let out = stack::stack_kernel(k, &info, slabs, bounds);
            if let Some(s) = out.scratch {
                notes.push(format!(
                    "kernel `{}`: {name} stack of {} u32 per invocation",
                    k.name, s.per_invocation
                ));
            }
            Ok(out)
        }
        Approach::VectorLocals => {
            vector_notes(k, &info, notes);
            Ok(k.clone())
        }
        Approach::Hybrid { spill, k: regs } => lower_hybrid(k, &info, spill, regs, bounds, notes),
    }
}

/// hybrid's three steps: split long vectors into window and memory, expand the windows (and every vector
/// of at most `k` elements), and for `spill=global` put the memory vectors in the scratch buffer.
fn lower_hybrid(
    k: &Kernel,
    info: &KernelInfo,
    spill: Spill,
    regs: u8,
    bounds: BoundsPolicy,
    notes: &mut Vec<String>,
) -> Result<Kernel, PassError> {
    let approach = Approach::Hybrid { spill, k: regs };
    if spill == Spill::Global {
        let lin = Linearity::analyze(k, info);
        if let Some(v) = lin.violations.first() {
            return Err(error(
                k,
                format!("{v}; {approach} needs each vec used once"),
                v.span,
            ));
        }
    }
    let regs = u32::from(regs);
    let mut long = BTreeSet::new();
    for (e, node) in k.exprs.iter() {
        if let (Expr::VecFill { .. }, Some(Type::Vec { elem, len })) = (node, info.get(e)) {
            if *len > regs {
                long.insert((*len, *elem));
            }
        }
    }
    let step = |kernel: &Kernel, what: &str| {
        let opts = VerifyOptions {
            stage: Stage::Source,
        };
        verify_kernel(kernel, &opts).map_err(|errs| {
            error(
                k,
                format!(
                    "internal error: {approach} {what} does not verify: {}",
                    errs[0].message
                ),
                errs[0].span,
            )
        })
    };
    let split = hybrid::split_kernel(k, info, regs, bounds);
    let split_info = step(&split, "after splitting")?;
    let expanded = expand::expand_up_to(&split, &split_info, Variant::Binary, bounds, regs);
    let out = match spill {
        Spill::Local => expanded,
        Spill::Global => {
            let info = step(&expanded, "after expanding its windows")?;
            if let Some(v) = Linearity::analyze(&expanded, &info).violations.first() {
                return Err(error(
                    k,
                    format!("internal error: {approach} made a vec used after its write: {v}"),
                    v.span,
                ));
            }
            // Every index is already in range, so the stack needs no clamp of its own.
            let slabs = stack::Slabs::Global(Layout::ThreadMajor);
            stack::stack_kernel(&expanded, &info, slabs, BoundsPolicy::Unchecked)
        }
    };
    let place = match spill {
        Spill::Local => "a native local array",
        Spill::Global => "the global scratch buffer",
    };
    for (len, elem) in long {
        notes.push(format!(
            "kernel `{}`: vec<{elem}, {len}> keeps {regs} entries in registers, the rest in {place}",
            k.name
        ));
    }
    Ok(out)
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
        notes.push(format!(
            "kernel `{}`: vec<{elem}, {len}> becomes {}",
            k.name,
            lalo_ir::types::VecStorage::describe(elem, len)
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
