//! hybrid: a vector longer than `k` keeps a window of `k` entries in registers and the rest in memory.
//!
//! This file is the first of three steps. It rewrites every `vec<T, N>` with `N > k` into the triple
//! `(window: vec<T, k>, base: u32, memory: vec<T, N>)`, under the invariant that element `i` is
//! `window[i - base]` when `base <= i < base + k` and `memory[i]` otherwise, with `0 <= base <= N - k`.
//! The second step expands every vector of at most `k` elements (windows, and source vectors short enough to
//! live in registers whole) to a tuple of scalars, as expand-tuples does; the third leaves the memory vectors
//! to the backends as native local arrays (`spill=local`) or puts them in global scratch (`spill=global`).
//!
//! - A read inside the window selects a register; a read outside it reads memory and leaves the window
//!   where it is (a read yields a value, not a new vector, so it cannot move anything).
//! - A write inside the window replaces a register. A write outside it slides the window: the whole window
//!   is spilled to memory, the new base is `clamp(i - k/2, 0, N - k)` (the written entry with `k/2` below it
//!   and the rest of the window above it, where a stack's next pushes go), and the new window is refilled
//!   from memory in one block before the write lands in it.
//!
//! The bounds policy is compiled here, for the long vectors: an index is clamped to `N - 1` under `restrict`
//! and `unchecked` (the clamp keeps memory accesses inside the vector), and under `read-zero-skip-write` an
//! index `>= N` reads zero and a write there leaves the vector unchanged. Every access the later steps see is
//! then in range.

use super::build::{Atom, Lets, Out};
use lalo_ir::verify::KernelInfo;
use lalo_ir::{BoundsPolicy, Expr, ExprId, Kernel, Literal, PrimOp, Scalar, Span, Type};

/// Splits every vector of `k` (verified as `info`) longer than `regs` into a window of `regs` entries, its
/// base and the whole vector in memory, out-of-range accesses as `bounds` says.
pub(crate) fn split_kernel(
    k: &Kernel,
    info: &KernelInfo,
    regs: u32,
    bounds: BoundsPolicy,
) -> Kernel {
    let mut s = Splitter {
        src: k,
        info,
        regs,
        zero_outside: bounds == BoundsPolicy::ReadZeroSkipWrite,
        out: Out::new(k),
        memo: vec![None; k.exprs.len()],
    };
    let body = s.rw(k.body);
    let mut out = s.out.k;
    out.body = body;
    out
}

/// The positions of a split vector's triple.
const WINDOW: u32 = 0;
const BASE: u32 = 1;
const MEMORY: u32 = 2;

struct Splitter<'a> {
    src: &'a Kernel,
    info: &'a KernelInfo,
    /// `k`: the window's length.
    regs: u32,
    /// `read-zero-skip-write`: an index `>= N` reads zero and writes nothing.
    zero_outside: bool,
    out: Out,
    memo: Vec<Option<ExprId>>,
}

/// One access to a split vector, its operands bound ([`Splitter::locate`]).
struct Access {
    /// The triple.
    v: Atom,
    /// The index as the source gives it.
    raw: Atom,
    /// The index clamped to the vector.
    i: Atom,
    /// `i - base`.
    d: Atom,
    /// `lt(d, k)`.
    inside: ExprId,
}

impl Splitter<'_> {
    fn rw(&mut self, e: ExprId) -> ExprId {
        if let Some(done) = self.memo[e.index()] {
            return done;
        }
        let new = lalo_ir::stack::with_room(|| self.rw_node(e));
        self.memo[e.index()] = Some(new);
        new
    }

    /// The element type and length of `v`'s vector type, when it is longer than the window.
    fn split_type(&self, v: ExprId) -> Option<(Scalar, u32)> {
        match self.info.ty(v) {
            Type::Vec { elem, len } if *len > self.regs => Some((*elem, *len)),
            _ => None,
        }
    }

    fn rw_node(&mut self, e: ExprId) -> ExprId {
        let span = self.src.span(e);
        match self.src.expr(e) {
            Expr::VecFill { len, value } if self.split_type(e).is_some() => {
                let value = self.rw(*value);
                let mut lets = Lets::default();
                let x = self.out.atom(value, "fill", span, &mut lets);
                let w = self.out.get(x, span);
                let window = self.out.add(
                    Expr::VecFill {
                        len: self.regs,
                        value: w,
                    },
                    span,
                );
                let base = self.out.u32(0, span);
                let m = self.out.get(x, span);
                let memory = self.out.add(
                    Expr::VecFill {
                        len: *len,
                        value: m,
                    },
                    span,
                );
                let t = self.out.add(Expr::Tuple(vec![window, base, memory]), span);
                self.out.wrap(lets, t)
            }
            Expr::VecIndex { vec, index } if self.split_type(*vec).is_some() => {
                let (elem, n) = self.split_type(*vec).expect("checked by the guard");
                let mut lets = Lets::default();
                let (a, _) = self.locate(*vec, *index, None, n, span, &mut lets);
                let window = self.part(a.v, WINDOW, span);
                let d = self.out.get(a.d, span);
                let then = self.out.vec_index(window, d, span);
                let memory = self.part(a.v, MEMORY, span);
                let i = self.out.get(a.i, span);
                let els = self.out.vec_index(memory, i, span);
                let mut x = self.out.cond(a.inside, then, els, span);
                if self.zero_outside {
                    let ok = self.below(a.raw, n, span);
                    let zero = self.out.lit(Literal::zero(elem), span);
                    x = self.out.prim(PrimOp::Select, vec![ok, x, zero], span);
                }
                self.out.wrap(lets, x)
            }
            Expr::VecWrite { vec, index, value } if self.split_type(*vec).is_some() => {
                let (_, n) = self.split_type(*vec).expect("checked by the guard");
                let mut lets = Lets::default();
                let (a, x) = self.locate(*vec, *index, Some(*value), n, span, &mut lets);
                let x = x.expect("a write has a value");
                let then = self.write_inside(a.v, a.d, x, span);
                let els = self.slide_and_write(a.v, a.i, x, n, span);
                let mut t = self.out.cond(a.inside, then, els, span);
                if self.zero_outside {
                    let ok = self.below(a.raw, n, span);
                    let unchanged = self.out.get(a.v, span);
                    t = self.out.cond(ok, t, unchanged, span);
                }
                self.out.wrap(lets, t)
            }
            other => {
                let node = other.map_children(|c| self.rw(c));
                self.out.add(node, span)
            }
        }
    }

    /// Position `p` of the triple `v`.
    fn part(&mut self, v: Atom, p: u32, span: Span) -> ExprId {
        let t = self.out.get(v, span);
        self.out.proj(t, p, span)
    }

    /// Rewrites and binds an access's operands: the triple `v`, the index as given (`raw`), the value of a
    /// write, then `i = min(raw, n - 1)` (the index every memory access uses), `d = i - base` (wrapping: an
    /// index below the window lands far above `k`) and whether `d < k` (the entry is in a register).
    fn locate(
        &mut self,
        vec: ExprId,
        index: ExprId,
        value: Option<ExprId>,
        n: u32,
        span: Span,
        lets: &mut Lets,
    ) -> (Access, Option<Atom>) {
        let (v, raw) = (self.rw(vec), self.rw(index));
        let value = value.map(|x| self.rw(x));
        let v = self.out.atom(v, "hybrid", span, lets);
        let raw = self.out.atom(raw, "index", span, lets);
        let x = value.map(|x| self.out.atom(x, "value", span, lets));
        let at = self.out.get(raw, span);
        let last = self.out.u32(n - 1, span);
        let clamped = self.out.prim(PrimOp::Min, vec![at, last], span);
        let i = self.out.atom(clamped, "at", span, lets);
        let at = self.out.get(i, span);
        let base = self.part(v, BASE, span);
        let offset = self.out.prim(PrimOp::Sub, vec![at, base], span);
        let d = self.out.atom(offset, "in_window", span, lets);
        let inside = self.below(d, self.regs, span);
        (
            Access {
                v,
                raw,
                i,
                d,
                inside,
            },
            x,
        )
    }

    /// `lt(x, n)` for a constant `n`.
    fn below(&mut self, x: Atom, n: u32, span: Span) -> ExprId {
        let x = self.out.get(x, span);
        let n = self.out.u32(n, span);
        self.out.prim(PrimOp::Lt, vec![x, n], span)
    }

    /// `(vec_write(window, d, x), base, memory)`.
    fn write_inside(&mut self, v: Atom, d: Atom, x: Atom, span: Span) -> ExprId {
        let window = self.part(v, WINDOW, span);
        let (d, x) = (self.out.get(d, span), self.out.get(x, span));
        let window = self.out.vec_write(window, d, x, span);
        let base = self.part(v, BASE, span);
        let memory = self.part(v, MEMORY, span);
        self.out.add(Expr::Tuple(vec![window, base, memory]), span)
    }

    /// Spills the window to memory, moves the base to `clamp(i - k/2, 0, n - k)`, refills the window from
    /// memory and writes `x` at `i - base'` in it.
    fn slide_and_write(&mut self, v: Atom, i: Atom, x: Atom, n: u32, span: Span) -> ExprId {
        let k = self.regs;
        let mut lets = Lets::default();
        let old_base = self.part(v, BASE, span);
        let old_base = self.out.atom(old_base, "base", span, &mut lets);
        let mut memory = self.part(v, MEMORY, span);
        for j in 0..k {
            let window = self.part(v, WINDOW, span);
            let jc = self.out.u32(j, span);
            let word = self.out.vec_index(window, jc, span);
            let at = self.plus(old_base, j, span);
            memory = self.out.vec_write(memory, at, word, span);
        }
        let memory = self.out.atom(memory, "spilled", span, &mut lets);
        // clamp(i - k/2, 0, n - k), as min(max(i, k/2) - k/2, n - k) so that nothing wraps.
        let half = k / 2;
        let iv = self.out.get(i, span);
        let h = self.out.u32(half, span);
        let lifted = self.out.prim(PrimOp::Max, vec![iv, h], span);
        let h = self.out.u32(half, span);
        let low = self.out.prim(PrimOp::Sub, vec![lifted, h], span);
        let top = self.out.u32(n - k, span);
        let base = self.out.prim(PrimOp::Min, vec![low, top], span);
        let base = self.out.atom(base, "base", span, &mut lets);
        let mut window = None;
        for j in 0..k {
            let m = self.out.get(memory, span);
            let at = self.plus(base, j, span);
            let word = self.out.vec_index(m, at, span);
            window = Some(match window {
                None => self.out.add(
                    Expr::VecFill {
                        len: k,
                        value: word,
                    },
                    span,
                ),
                Some(w) => {
                    let jc = self.out.u32(j, span);
                    self.out.vec_write(w, jc, word, span)
                }
            });
        }
        let window = window.expect("a window has at least one entry");
        let iv = self.out.get(i, span);
        let b = self.out.get(base, span);
        let d = self.out.prim(PrimOp::Sub, vec![iv, b], span);
        let x = self.out.get(x, span);
        let window = self.out.vec_write(window, d, x, span);
        let b = self.out.get(base, span);
        let m = self.out.get(memory, span);
        let t = self.out.add(Expr::Tuple(vec![window, b, m]), span);
        self.out.wrap(lets, t)
    }

    /// `a + j` for a constant `j` (`a` itself for 0).
    fn plus(&mut self, a: Atom, j: u32, span: Span) -> ExprId {
        let a = self.out.get(a, span);
        if j == 0 {
            return a;
        }
        let j = self.out.u32(j, span);
        self.out.prim(PrimOp::Add, vec![a, j], span)
    }
}
