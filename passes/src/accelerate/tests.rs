//! The model's counters on terms small enough to count by hand: every figure below is derived in the
//! comment beside it from the rules of `term.rs`, `shrink.rs` and `Simplify.iterate`, not read off a run.

use super::term::{shift, Counter, Lhs, Term};
use super::{iterate, ModelOptions, Stop, Work};
use lalo_ir::{Expr, Literal, PrimOp};

fn op(op: PrimOp, xs: Vec<Term>) -> Term {
    Term::Op(Box::new(Expr::Prim { op, args: vec![] }), xs)
}

fn c(x: u32) -> Term {
    Term::C(Literal::U32(x))
}

fn run(t: Term, stop: Stop) -> (Term, Work) {
    let opts = ModelOptions {
        stop,
        ..ModelOptions::ACCELERATE
    };
    let mut w = Work::default();
    let t = iterate(t, &opts, &mut w);
    (t, w)
}

/// `let x = f in (x, x)`, `f` free (index 0): a variable-to-variable let.
#[test]
fn a_variable_let_is_one_inline_and_a_rebuild_of_its_body() {
    let t = Term::Let(
        Lhs::One(1),
        Box::new(Term::V(0)),
        Box::new(Term::Tup(vec![Term::V(0), Term::V(0)])),
    );
    // Simplify fires nothing. Shrink inlines the let (1 inline) by rebuilding its body: the tuple and its two
    // variables, each the substituted `f` under no binder (3 nodes). Accelerate's loop then stops at the
    // simplify pass that changes nothing: 1 round.
    let (out, w) = run(t.clone(), Stop::Either);
    assert_eq!(out, Term::Tup(vec![Term::V(0), Term::V(0)]));
    assert_eq!((w.inlines, w.rebuilds, w.iterations), (1, 3, 1), "{w}");
    assert!(w.settled);
    // Stopping only when neither pass changes anything takes a second round that changes nothing.
    let (out, w) = run(t, Stop::Neither);
    assert_eq!(out, Term::Tup(vec![Term::V(0), Term::V(0)]));
    assert_eq!((w.inlines, w.rebuilds, w.iterations), (1, 3, 2), "{w}");
}

/// `let a = f * 2 in let c = f + 1 in let d = f + 3 in (a, c, c, d, d)`: `a` is used once, under two
/// binders that stay (`c` and `d` are used twice and are not cheap).
#[test]
fn a_single_use_let_is_weakened_once_where_it_lands() {
    let add = PrimOp::Add;
    let t = Term::Let(
        Lhs::One(1),
        Box::new(op(PrimOp::Mul, vec![Term::V(0), c(2)])),
        Box::new(Term::Let(
            Lhs::One(2),
            Box::new(op(add, vec![Term::V(1), c(1)])),
            Box::new(Term::Let(
                Lhs::One(3),
                Box::new(op(add, vec![Term::V(2), c(3)])),
                Box::new(Term::Tup(vec![
                    Term::V(2),
                    Term::V(1),
                    Term::V(1),
                    Term::V(0),
                    Term::V(0),
                ])),
            )),
        )),
    );
    // `inlineVars` rebuilds the body once:
    //   let c: 1; its value `f + 1` at depth 0: op, f (free, 0 layers), 1: 3;
    //   let d: 1; its value `f + 3` at depth 1: op, f (free, 1 layer: 2), 3: 4;
    //   the tuple at depth 2: 1; `a` (visit 1, then `f * 2` weakened once by 2: op, f, 2: 3): 4;
    //   `c` twice (bound 1 out: visit and 1 layer): 4; `d` twice (bound 0 out): 2.
    //   1 + 3 + 1 + 4 + 1 + 4 + 4 + 2 = 20 (weakening `f * 2` once per binder crossed would be 23).
    let (out, w) = run(t, Stop::Either);
    let expect = Term::Let(
        Lhs::One(2),
        Box::new(op(add, vec![Term::V(0), c(1)])),
        Box::new(Term::Let(
            Lhs::One(3),
            Box::new(op(add, vec![Term::V(1), c(3)])),
            Box::new(Term::Tup(vec![
                op(PrimOp::Mul, vec![Term::V(2), c(2)]),
                Term::V(1),
                Term::V(1),
                Term::V(0),
                Term::V(0),
            ])),
        )),
    );
    assert_eq!(out, expect);
    // Round 1 inlines `a`; simplify then fires nothing and the loop stops.
    assert_eq!((w.inlines, w.rebuilds, w.iterations), (1, 20, 1), "{w}");
}

/// `weakenE` of `let z = f in (z, f, g)` by one (`f`, `g` free): `weakenE` is a `rebuildE`, so a variable
/// under the inner binder passes a layer of `shiftE` unless it is that binder.
#[test]
fn weakening_passes_a_layer_per_binder() {
    let t = Term::Let(
        Lhs::One(1),
        Box::new(Term::V(0)),
        Box::new(Term::Tup(vec![Term::V(0), Term::V(1), Term::V(2)])),
    );
    let mut k = Counter::default();
    let out = shift(&t, 1, 0, &mut k);
    // let 1, its value `f` at cutoff 0 (1, no layer), the tuple 1, `z` (1, bound 0 out), `f` and `g` (1 each
    // and 1 layer each): 1 + 1 + 1 + 1 + 2 + 2 = 8 (6 without the layers).
    assert_eq!(k.rebuilds, 8);
    assert_eq!(
        out,
        Term::Let(
            Lhs::One(1),
            Box::new(Term::V(1)),
            Box::new(Term::Tup(vec![Term::V(0), Term::V(2), Term::V(3)])),
        )
    );
}
