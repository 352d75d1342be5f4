//! lalo's typed expression IR: types, the expression arena, kernels and modules, the builder API, the text
//! format (printer and parser), the verifier, the linearity analysis, structural equality, random well-typed
//! modules and the SplitMix64 they draw from, and stack room for deep recursive walks.

pub mod abi;
pub mod arena;
pub mod builder;
pub mod eq;
pub mod eval;
pub mod expr;
pub mod linearity;
pub mod module;
pub mod random;
pub mod range;
pub mod span;
pub mod stack;
pub mod text;
pub mod types;
pub mod verify;

pub use arena::{Arena, Handle};
pub use expr::{Axis, Expr, ExprId, Literal, PrimOp, Var, VarId};
pub use module::{
    Grid, Input, Kernel, Module, Output, Param, Scratch, ScratchLayout, WORKGROUP_INVOCATIONS,
};
pub use span::Span;
pub use types::{Scalar, Type, MAX_VEC_LEN};

/// How out-of-range `vec_index` / `vec_write` behave (naga's policy names).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub enum BoundsPolicy {
    /// Clamp the index to `N - 1`.
    #[default]
    Restrict,
    /// Out-of-range reads give zero; out-of-range writes are skipped.
    ReadZeroSkipWrite,
    /// No check: an out-of-range access is undefined on a GPU and an error in the interpreter.
    Unchecked,
}

impl BoundsPolicy {
    /// All policies, in a fixed order.
    pub const ALL: [BoundsPolicy; 3] = [
        BoundsPolicy::Restrict,
        BoundsPolicy::ReadZeroSkipWrite,
        BoundsPolicy::Unchecked,
    ];

    /// The policy's name on the command line.
    pub const fn name(self) -> &'static str {
        match self {
            BoundsPolicy::Restrict => "restrict",
            BoundsPolicy::ReadZeroSkipWrite => "read-zero-skip-write",
            BoundsPolicy::Unchecked => "unchecked",
        }
    }

    /// Parses a policy name.
    pub fn from_name(s: &str) -> Option<BoundsPolicy> {
        BoundsPolicy::ALL.into_iter().find(|p| p.name() == s)
    }
}
