//! acc-bvh's nested-tuple stack (`Pile` in app/Structures.hs), built as lalo nodes, for the seed's own
//! stack code: the `lower-pile` pass and the traversal kernel that stacks node records.
//!
//! A pile of `n` elements is `((((), e[n-1]), ...), e[1]), e[0])`: element `d` is the second component at
//! depth `d`. A push at `len` is a right-leaning chain of conditionals `len == d`, each level returning the
//! whole `(len, pile)` pair: the taken level `(len + 1, (rest, x))`, the others `(r.0, (r.1, e[d]))` with
//! `r` the next level's result, used twice. A pop is a chain of conditionals returning one element. The
//! nodes are built as a DAG without `let`s, the way Accelerate's front end sees a Haskell program: every
//! value used twice is one shared node, and sharing recovery decides what becomes a `let`.
//!
//! The last level is taken unconditionally (where acc-bvh has `undef` one level further), so an index at
//! or past the end uses the last element: lalo's `restrict` bounds policy.

use lalo_ir::{Expr, ExprId, Literal, PrimOp, Type};

/// The type of a pile of `n` elements of type `elem`.
pub fn pile_type(n: u32, elem: &Type) -> Type {
    (0..n).fold(Type::Tuple(Vec::new()), |p, _| {
        Type::Tuple(vec![p, elem.clone()])
    })
}

/// A pile of `n` copies of `x`.
pub fn pile_fill(add: &mut dyn FnMut(Expr) -> ExprId, n: u32, x: ExprId) -> ExprId {
    let mut p = add(Expr::Tuple(Vec::new()));
    for _ in 0..n {
        p = add(Expr::Tuple(vec![p, x]));
    }
    p
}

/// The pile `pile` (of `n >= 1` elements) with element `len` replaced by `x`, as the pair `(len + 1, pile')`.
pub fn pile_push(
    add: &mut dyn FnMut(Expr) -> ExprId,
    n: u32,
    len: ExprId,
    pile: ExprId,
    x: ExprId,
) -> ExprId {
    let one = add(Expr::Const(Literal::U32(1)));
    let next = add(Expr::Prim {
        op: PrimOp::Add,
        args: vec![len, one],
    });
    push_at(add, n, 0, len, next, pile, x)
}

fn push_at(
    add: &mut dyn FnMut(Expr) -> ExprId,
    n: u32,
    d: u32,
    len: ExprId,
    next: ExprId,
    prep: ExprId,
    x: ExprId,
) -> ExprId {
    let rest = add(Expr::Proj {
        tuple: prep,
        index: 0,
    });
    let inner = add(Expr::Tuple(vec![rest, x]));
    let taken = add(Expr::Tuple(vec![next, inner]));
    if d + 1 == n {
        return taken;
    }
    let y = add(Expr::Proj {
        tuple: prep,
        index: 1,
    });
    let r = push_at(add, n, d + 1, len, next, rest, x);
    let len2 = add(Expr::Proj { tuple: r, index: 0 });
    let pile2 = add(Expr::Proj { tuple: r, index: 1 });
    let inner = add(Expr::Tuple(vec![pile2, y]));
    let passed = add(Expr::Tuple(vec![len2, inner]));
    let k = add(Expr::Const(Literal::U32(d)));
    let cond = add(Expr::Prim {
        op: PrimOp::Eq,
        args: vec![len, k],
    });
    add(Expr::Cond {
        cond,
        then: taken,
        els: passed,
    })
}

/// Element `index` of the pile `pile` (of `n >= 1` elements).
pub fn pile_pop(
    add: &mut dyn FnMut(Expr) -> ExprId,
    n: u32,
    index: ExprId,
    pile: ExprId,
) -> ExprId {
    pop_at(add, n, 0, index, pile)
}

fn pop_at(
    add: &mut dyn FnMut(Expr) -> ExprId,
    n: u32,
    d: u32,
    index: ExprId,
    prep: ExprId,
) -> ExprId {
    let y = add(Expr::Proj {
        tuple: prep,
        index: 1,
    });
    if d + 1 == n {
        return y;
    }
    let rest = add(Expr::Proj {
        tuple: prep,
        index: 0,
    });
    let deeper = pop_at(add, n, d + 1, index, rest);
    let k = add(Expr::Const(Literal::U32(d)));
    let cond = add(Expr::Prim {
        op: PrimOp::Eq,
        args: vec![index, k],
    });
    add(Expr::Cond {
        cond,
        then: y,
        els: deeper,
    })
}

/// Lowers every `vec<T, N>` of `k` (verified as `info`) to a pile of `N` scalars: a write becomes a push
/// at its index, an index a pop, a fill a pile of copies. Shared nodes stay shared.
pub fn lower_kernel(k: &lalo_ir::Kernel, info: &lalo_ir::verify::KernelInfo) -> lalo_ir::Kernel {
    let mut out = k.declarations_only();
    let mut map = vec![ExprId::default(); k.exprs.len()];
    let len = |v: ExprId| match info.ty(v) {
        Type::Vec { len, .. } => *len,
        other => unreachable!("a verified vec operand has a vec type, not {other}"),
    };
    for e in super::convert::post_order(k) {
        let m = |c: ExprId| map[c.index()];
        let mut add = |x: Expr| out.add(x);
        map[e.index()] = match k.expr(e) {
            Expr::VecFill { len, value } => pile_fill(&mut add, *len, m(*value)),
            Expr::VecIndex { vec, index } => pile_pop(&mut add, len(*vec), m(*index), m(*vec)),
            Expr::VecWrite { vec, index, value } => {
                let pushed = pile_push(&mut add, len(*vec), m(*index), m(*vec), m(*value));
                add(Expr::Proj {
                    tuple: pushed,
                    index: 1,
                })
            }
            other => add(other.map_children(m)),
        };
    }
    out.body = map[k.body.index()];
    out
}
