//! expand-tuples: every `vec<T, N>` becomes a tuple of `N` scalars.
//!
//! The tuple replaces the vector in place (also inside tuples and loop states), so projections keep their
//! indices and only the three vec nodes change. Indexing compares the index with constants. Under `restrict`
//! (and `unchecked`, where any result will do) the last position catches every index `>= N - 1`: the clamp
//! `min(i, N - 1)` without a `min`. Under `read-zero-skip-write` the last position is compared like the others
//! and an index `>= N` reads the element type's zero and leaves every position of a write unchanged.

use super::build::{Atom, Lets, Out};
use super::Variant;
use lalo_ir::verify::KernelInfo;
use lalo_ir::{BoundsPolicy, Expr, ExprId, Kernel, Literal, PrimOp, Scalar, Span, Type};

/// Lowers every vector of `k` (verified as `info`) to a tuple of scalars, out-of-range accesses as `bounds`
/// says.
pub(crate) fn expand_kernel(
    k: &Kernel,
    info: &KernelInfo,
    variant: Variant,
    bounds: BoundsPolicy,
) -> Kernel {
    expand_up_to(k, info, variant, bounds, u32::MAX)
}

/// As [`expand_kernel`] for the vectors of at most `longest` elements; longer ones are left as they are.
pub(crate) fn expand_up_to(
    k: &Kernel,
    info: &KernelInfo,
    variant: Variant,
    bounds: BoundsPolicy,
    longest: u32,
) -> Kernel {
    let mut x = Expander {
        src: k,
        info,
        variant,
        longest,
        zero_outside: bounds == BoundsPolicy::ReadZeroSkipWrite,
        out: Out::new(k),
        memo: vec![None; k.exprs.len()],
    };
    let body = x.rw(k.body);
    let mut out = x.out.k;
    out.body = body;
    out
}

struct Expander<'a> {
    src: &'a Kernel,
    info: &'a KernelInfo,
    variant: Variant,
    /// Vectors longer than this stay vectors.
    longest: u32,
    /// `read-zero-skip-write`: an index `>= N` reads zero and writes nothing.
    zero_outside: bool,
    out: Out,
    memo: Vec<Option<ExprId>>,
}

impl Expander<'_> {
    fn rw(&mut self, e: ExprId) -> ExprId {
        if let Some(done) = self.memo[e.index()] {
            return done;
        }
        let new = lalo_ir::stack::with_room(|| self.rw_node(e));
        self.memo[e.index()] = Some(new);
        new
    }

    fn vec_type(&self, v: ExprId) -> (Scalar, u32) {
        match self.info.ty(v) {
            Type::Vec { elem, len } => (*elem, *len),
            other => unreachable!("a verified vec operand has a vec type, not {other}"),
        }
    }

    /// Whether the vector `v` is short enough to expand.
    fn expands(&self, v: ExprId) -> bool {
        matches!(self.info.ty(v), Type::Vec { len, .. } if *len <= self.longest)
    }

    fn rw_node(&mut self, e: ExprId) -> ExprId {
        let span = self.src.span(e);
        match self.src.expr(e) {
            Expr::VecFill { len, value } if self.expands(e) => {
                let value = self.rw(*value);
                let mut lets = Lets::default();
                let x = self.out.atom(value, "fill", span, &mut lets);
                let parts = (0..*len).map(|_| self.out.get(x, span)).collect();
                let t = self.out.add(Expr::Tuple(parts), span);
                self.out.wrap(lets, t)
            }
            Expr::VecIndex { vec, index } if self.expands(*vec) => {
                let (elem, n) = self.vec_type(*vec);
                let (v, i) = (self.rw(*vec), self.rw(*index));
                let mut lets = Lets::default();
                let v = self.out.atom(v, "vec", span, &mut lets);
                let i = self.out.atom(i, "index", span, &mut lets);
                let sel = match self.variant {
                    Variant::Linear => self.index_chain(v, i, n, elem, false, span),
                    Variant::Binary => {
                        let sel = self.index_binary(v, i, 0, n, span);
                        self.zero_unless_inside(sel, i, n, elem, span)
                    }
                    Variant::CondTree => self.index_chain(v, i, n, elem, true, span),
                };
                self.out.wrap(lets, sel)
            }
            Expr::VecWrite { vec, index, value } if self.expands(*vec) => {
                let (_, n) = self.vec_type(*vec);
                let (v, i, x) = (self.rw(*vec), self.rw(*index), self.rw(*value));
                let mut lets = Lets::default();
                let v = self.out.atom(v, "vec", span, &mut lets);
                let i = self.out.atom(i, "index", span, &mut lets);
                let x = self.out.atom(x, "value", span, &mut lets);
                let t = match self.variant {
                    Variant::Linear | Variant::Binary => self.write_selects(v, i, x, n, span),
                    Variant::CondTree => self.write_cond_tree(v, i, x, n, span),
                };
                self.out.wrap(lets, t)
            }
            other => {
                let node = other.map_children(|c| self.rw(c));
                self.out.add(node, span)
            }
        }
    }

    fn elem(&mut self, v: Atom, k: u32, span: Span) -> ExprId {
        let t = self.out.get(v, span);
        self.out.proj(t, k, span)
    }

    /// `op(i, k)` for a constant `k`.
    fn cmp(&mut self, op: PrimOp, i: Atom, k: u32, span: Span) -> ExprId {
        let i = self.out.get(i, span);
        let k = self.out.u32(k, span);
        self.out.prim(op, vec![i, k], span)
    }

    /// The element type's zero.
    fn zero(&mut self, elem: Scalar, span: Span) -> ExprId {
        self.out.lit(Literal::zero(elem), span)
    }

    /// What the last comparison of a chain or tree falls back to: the last element (clamping), or under
    /// `read-zero-skip-write` the last element where `i == n - 1` and zero beyond.
    fn last_or_zero(&mut self, v: Atom, i: Atom, n: u32, elem: Scalar, span: Span) -> ExprId {
        let last = self.elem(v, n - 1, span);
        self.zero_unless_inside(last, i, n, elem, span)
    }

    /// `select(lt(i, n), x, 0)` under `read-zero-skip-write`; `x` otherwise.
    fn zero_unless_inside(
        &mut self,
        x: ExprId,
        i: Atom,
        n: u32,
        elem: Scalar,
        span: Span,
    ) -> ExprId {
        if !self.zero_outside {
            return x;
        }
        let inside = self.cmp(PrimOp::Lt, i, n, span);
        let zero = self.zero(elem, span);
        self.out.prim(PrimOp::Select, vec![inside, x, zero], span)
    }

    /// `select(eq(i, 0), v.0, select(eq(i, 1), v.1, ... v.(n-1)))`, or with `cond_tree` the same chain of
    /// `if eq(i, k) { v.k } else { ... }`: `n - 1` selects or conditionals (the innermost picks zero beyond
    /// the end under `read-zero-skip-write`).
    fn index_chain(
        &mut self,
        v: Atom,
        i: Atom,
        n: u32,
        elem: Scalar,
        cond_tree: bool,
        span: Span,
    ) -> ExprId {
        let mut acc = self.last_or_zero(v, i, n, elem, span);
        for k in (0..n - 1).rev() {
            let cond = self.cmp(PrimOp::Eq, i, k, span);
            let then = self.elem(v, k, span);
            acc = if cond_tree {
                let node = Expr::Cond {
                    cond,
                    then,
                    els: acc,
                };
                self.out.add(node, span)
            } else {
                self.out.prim(PrimOp::Select, vec![cond, then, acc], span)
            };
        }
        acc
    }

    /// Positions `lo..hi` by halves: `select(lt(i, mid), low half, high half)`, depth `ceil(log2(hi - lo))`.
    fn index_binary(&mut self, v: Atom, i: Atom, lo: u32, hi: u32, span: Span) -> ExprId {
        if hi - lo == 1 {
            return self.elem(v, lo, span);
        }
        let mid = lo + (hi - lo).div_ceil(2);
        let c = self.cmp(PrimOp::Lt, i, mid, span);
        let low = self.index_binary(v, i, lo, mid, span);
        let high = self.index_binary(v, i, mid, hi, span);
        self.out.prim(PrimOp::Select, vec![c, low, high], span)
    }

    /// `(select(eq(i, 0), x, v.0), ..., select(ge(i, n-1), x, v.(n-1)))`: one select per position (the last
    /// compared with `eq` under `read-zero-skip-write`, so that an index `>= n` changes nothing).
    fn write_selects(&mut self, v: Atom, i: Atom, x: Atom, n: u32, span: Span) -> ExprId {
        let parts = (0..n)
            .map(|k| {
                let clamps_last = k == n - 1 && !self.zero_outside;
                if n == 1 && clamps_last {
                    return self.out.get(x, span);
                }
                let op = if clamps_last { PrimOp::Ge } else { PrimOp::Eq };
                let c = self.cmp(op, i, k, span);
                let new = self.out.get(x, span);
                let old = self.elem(v, k, span);
                self.out.prim(PrimOp::Select, vec![c, new, old], span)
            })
            .collect();
        self.out.add(Expr::Tuple(parts), span)
    }

    /// The tuple `v` with position `k` replaced by `x`.
    fn with(&mut self, v: Atom, x: Atom, k: u32, n: u32, span: Span) -> ExprId {
        let parts = (0..n)
            .map(|j| {
                if j == k {
                    self.out.get(x, span)
                } else {
                    self.elem(v, j, span)
                }
            })
            .collect();
        self.out.add(Expr::Tuple(parts), span)
    }

    /// acc-bvh's nested-tuple write: `if eq(i, 0) { (x, v.1, ...) } else { if eq(i, 1) { (v.0, x, ...) } ...`,
    /// every branch rebuilding the whole tuple: `n - 1` conditionals, `n` tuples of `n`. Under
    /// `read-zero-skip-write` one conditional more: `if eq(i, n-1) { (..., x) } else { v }`.
    fn write_cond_tree(&mut self, v: Atom, i: Atom, x: Atom, n: u32, span: Span) -> ExprId {
        let mut acc = self.with(v, x, n - 1, n, span);
        if self.zero_outside {
            let cond = self.cmp(PrimOp::Eq, i, n - 1, span);
            let unchanged = self.out.get(v, span);
            acc = self.out.add(
                Expr::Cond {
                    cond,
                    then: acc,
                    els: unchanged,
                },
                span,
            );
        }
        for k in (0..n - 1).rev() {
            let cond = self.cmp(PrimOp::Eq, i, k, span);
            let then = self.with(v, x, k, n, span);
            acc = self.out.add(
                Expr::Cond {
                    cond,
                    then,
                    els: acc,
                },
                span,
            );
        }
        acc
    }
}
