//! Kernels (Accelerate's `generate`) and modules.

use crate::arena::Arena;
use crate::expr::{Expr, ExprId, Var, VarId};
use crate::span::Span;
use crate::types::Scalar;

/// Grid dimensionality and optional default size of a kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Grid {
    /// 1 or 2.
    pub dims: u8,
    /// The size used when the user gives none: `(width, height)`, height 1 in 1D.
    pub default: Option<(u32, u32)>,
}

/// A uniform scalar parameter.
#[derive(Clone, Debug, PartialEq)]
pub struct Param {
    /// Name, unique among the kernel's parameters.
    pub name: String,
    /// Type.
    pub ty: Scalar,
}

/// A read-only global buffer of scalars.
#[derive(Clone, Debug, PartialEq)]
pub struct Input {
    /// Name, unique among the kernel's buffers.
    pub name: String,
    /// Element type (not `bool`).
    pub elem: Scalar,
    /// Element count used for generated inputs when none is given.
    pub default_len: Option<u32>,
    /// The fewest elements a buffer bound to it may have: a fact the kernel may rely on (a read proven in
    /// range by it needs no bounds check), checked when inputs are bound; 0 declares nothing.
    pub min_len: u32,
}

/// An output buffer: one element per invocation, at the invocation's linear index `y * width + x`.
#[derive(Clone, Debug, PartialEq)]
pub struct Output {
    /// Name, unique among the kernel's buffers.
    pub name: String,
    /// Element type (not `bool`).
    pub elem: Scalar,
}

/// Where global-stack lowering put its scratch memory: `per_invocation` elements for each invocation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Scratch {
    /// Element type of the scratch buffer.
    pub elem: Scalar,
    /// Elements reserved for each invocation; the buffer holds `invocations * per_invocation`.
    pub per_invocation: u32,
    /// How the invocations' slabs are arranged in the buffer.
    pub layout: ScratchLayout,
}

/// How global-stack lowering arranges the invocations' slabs in the scratch buffer.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum ScratchLayout {
    /// Element `j` of invocation `tid` is at `tid * per_invocation + j`: each slab is contiguous.
    #[default]
    ThreadMajor,
    /// Element `j` of invocation `tid` is at `j * invocations + tid`: neighbours' elements are adjacent.
    Interleaved,
    /// Each workgroup has memory of its own ([`WORKGROUP_INVOCATIONS`] slabs, workgroup memory on a GPU):
    /// element `j` of the invocation with local index `lid` is at `j * WORKGROUP_INVOCATIONS + lid` of it,
    /// so the lanes of a warp touch consecutive words (different banks).
    Workgroup,
}

/// Invocations of the workgroup a kernel runs in: 8x8 for a 2D grid, 64 for a 1D one
/// ([`Grid::workgroup`]); what a workgroup's memory is sized for.
pub const WORKGROUP_INVOCATIONS: u32 = 64;

impl Grid {
    /// The workgroup the kernel runs in: `(8, 8)` for a 2D grid, `(64, 1)` for a 1D one.
    pub fn workgroup(&self) -> (u32, u32) {
        if self.dims == 2 {
            (8, 8)
        } else {
            (WORKGROUP_INVOCATIONS, 1)
        }
    }
}

impl Scratch {
    /// Exact size in bytes of a global scratch buffer for `invocations` invocations (for the workgroup
    /// layout, of one workgroup's memory: [`Scratch::workgroup_bytes`]).
    pub fn bytes(&self, invocations: u64) -> u64 {
        match self.layout {
            ScratchLayout::Workgroup => self.workgroup_bytes(),
            _ => invocations * u64::from(self.per_invocation) * 4,
        }
    }

    /// Bytes of one workgroup's memory ([`WORKGROUP_INVOCATIONS`] slabs).
    pub fn workgroup_bytes(&self) -> u64 {
        u64::from(WORKGROUP_INVOCATIONS) * u64::from(self.per_invocation) * 4
    }

    /// Words of memory a CPU backend that runs workgroups side by side gives a `grid` of a kernel of `dims`
    /// dimensions: one slab per invocation, for the workgroup layout one workgroup's memory per workgroup.
    pub fn words_for_grid(&self, grid: (u32, u32), dims: u8) -> u64 {
        let per = u64::from(self.per_invocation);
        match self.layout {
            ScratchLayout::Workgroup => {
                let (wx, wy) = Grid {
                    dims,
                    default: None,
                }
                .workgroup();
                let groups = u64::from(grid.0.div_ceil(wx)) * u64::from(grid.1.div_ceil(wy));
                groups * u64::from(WORKGROUP_INVOCATIONS) * per
            }
            _ => u64::from(grid.0) * u64::from(grid.1) * per,
        }
    }
}

/// One kernel: a `generate` over a grid that returns one scalar per output for each invocation.
#[derive(Clone, Debug, Default)]
pub struct Kernel {
    /// Name, unique in the module.
    pub name: String,
    /// Grid shape.
    pub grid: Grid,
    /// Uniform parameters, referenced by [`Expr::Param`] index.
    pub params: Vec<Param>,
    /// Input buffers, referenced by [`Expr::Load`] index.
    pub inputs: Vec<Input>,
    /// Output buffers; the body yields their values as a tuple (a bare scalar when there is one).
    pub outputs: Vec<Output>,
    /// Scratch memory, present only after global-stack lowering.
    pub scratch: Option<Scratch>,
    /// Expression nodes.
    pub exprs: Arena<Expr>,
    /// Source span of each node, parallel to `exprs` (unknown for built nodes).
    pub spans: Vec<Span>,
    /// Variables.
    pub vars: Arena<Var>,
    /// The expression evaluated per invocation.
    pub body: ExprId,
    /// Span of the kernel header, for messages about the kernel as a whole.
    pub span: Span,
}

impl Default for Grid {
    fn default() -> Self {
        Grid {
            dims: 1,
            default: None,
        }
    }
}

impl Kernel {
    /// An empty kernel named `name` (its body must be set before use).
    pub fn new(name: impl Into<String>, grid: Grid) -> Kernel {
        Kernel {
            name: name.into(),
            grid,
            ..Kernel::default()
        }
    }

    /// A kernel with this one's declarations and variables (so `VarId`s carry over) and no nodes: where a
    /// pass rebuilds the body.
    pub fn declarations_only(&self) -> Kernel {
        Kernel {
            name: self.name.clone(),
            grid: self.grid,
            params: self.params.clone(),
            inputs: self.inputs.clone(),
            outputs: self.outputs.clone(),
            scratch: self.scratch,
            vars: self.vars.clone(),
            span: self.span,
            ..Kernel::default()
        }
    }

    /// Adds a node without a source span.
    pub fn add(&mut self, e: Expr) -> ExprId {
        self.add_spanned(e, Span::default())
    }

    /// Adds a node with a source span.
    pub fn add_spanned(&mut self, e: Expr, span: Span) -> ExprId {
        self.spans.push(span);
        self.exprs.append(e)
    }

    /// Adds a variable.
    pub fn add_var(&mut self, name: impl Into<String>) -> VarId {
        self.vars.append(Var { name: name.into() })
    }

    /// The node behind `e`.
    pub fn expr(&self, e: ExprId) -> &Expr {
        &self.exprs[e]
    }

    /// The source span of `e` (unknown for built nodes).
    pub fn span(&self, e: ExprId) -> Span {
        self.spans.get(e.index()).copied().unwrap_or_default()
    }

    /// The name of a variable.
    pub fn var_name(&self, v: VarId) -> &str {
        &self.vars[v].name
    }

    /// Index of the parameter called `name`.
    pub fn param_index(&self, name: &str) -> Option<u32> {
        self.params
            .iter()
            .position(|p| p.name == name)
            .map(|i| i as u32)
    }

    /// Index of the input buffer called `name`.
    pub fn input_index(&self, name: &str) -> Option<u32> {
        self.inputs
            .iter()
            .position(|p| p.name == name)
            .map(|i| i as u32)
    }

    /// The nodes reachable from the body, each once, in depth-first pre-order from the body.
    pub fn reachable(&self) -> Vec<ExprId> {
        let mut seen = vec![false; self.exprs.len()];
        let mut stack = vec![self.body];
        let mut out = Vec::new();
        while let Some(e) = stack.pop() {
            if !std::mem::replace(&mut seen[e.index()], true) {
                out.push(e);
                self.exprs[e].for_each_child(|c| stack.push(c));
            }
        }
        out
    }

    /// Number of nodes reachable from the body, counting shared nodes once.
    pub fn reachable_nodes(&self) -> usize {
        self.reachable().len()
    }

    /// For each node, the number of operand slots of nodes reachable from the body that refer to it.
    ///
    /// A node used twice by one parent (`add(x, x)`) counts twice; unreachable nodes and their operands count
    /// nothing. Indexed by [`ExprId::index`].
    pub fn use_counts(&self) -> Vec<u32> {
        let mut counts = vec![0u32; self.exprs.len()];
        let mut seen = vec![false; self.exprs.len()];
        let mut stack = vec![self.body];
        while let Some(e) = stack.pop() {
            if std::mem::replace(&mut seen[e.index()], true) {
                continue;
            }
            self.exprs[e].for_each_child(|c| {
                counts[c.index()] += 1;
                if !seen[c.index()] {
                    stack.push(c);
                }
            });
        }
        counts
    }
}

/// A compilation unit: one or more kernels.
#[derive(Clone, Debug, Default)]
pub struct Module {
    /// Kernels in source order.
    pub kernels: Vec<Kernel>,
}

impl Module {
    /// The kernel called `name`.
    pub fn kernel(&self, name: &str) -> Option<&Kernel> {
        self.kernels.iter().find(|k| k.name == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::expr::{Literal, PrimOp};

    #[test]
    fn use_counts_count_operand_slots_of_reachable_nodes() {
        let mut k = Kernel::new("t", Grid::default());
        let x = k.add(Expr::Const(Literal::U32(1)));
        let dead = k.add(Expr::Prim {
            op: PrimOp::Neg,
            args: vec![x],
        });
        let twice = k.add(Expr::Prim {
            op: PrimOp::Add,
            args: vec![x, x],
        });
        k.body = k.add(Expr::Tuple(vec![twice, twice, x]));
        let counts = k.use_counts();
        assert_eq!(counts[x.index()], 3);
        assert_eq!(counts[dead.index()], 0);
        assert_eq!(counts[twice.index()], 2);
        assert_eq!(counts[k.body.index()], 0);
    }
}
