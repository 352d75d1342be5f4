//! One pass of Accelerate 1.3's `Simplify.simplifyOpenExp` (Trafo/Simplify.hs) over the term, bottom up.
//!
//! - `cvtLet`: a `let` of a tuple pattern bound to a tuple term becomes one `let` per component, each
//!   later component weakened past the earlier ones' binders, down to one `let` per scalar
//!   (`split-tuple-lets`; off in the no-splitting ablation);
//! - a projection of a tuple term is its component (Accelerate resolves these while converting
//!   pattern matches);
//! - `Cond` with a constant condition becomes its taken branch, and with equal branches that branch
//!   (known- and redundant-branch elimination);
//! - an operation, cast or bitcast of constants is folded with lalo's exact folding.
//!
//! `localCSE` is commented out in 1.3's Simplify.hs (dead code), so there is nothing of it to model. Not
//! modelled: Accelerate's algebraic identities beyond constant folding; and `cvtLet` dropping a `let` whose
//! pattern shrink made a wildcard (the model's shrink removes a dead `let` itself, see `shrink.rs`).

use super::term::{shift, Counter, Lhs, Term};
use super::Work;
use crate::simplify::fold::{fold_bitcast, fold_cast, fold_prim};
use lalo_ir::{Expr, Literal};

/// One simplify pass over `t`; returns whether a rule fired.
pub(crate) fn simplify_once(t: Term, split: bool, work: &mut Work) -> (bool, Term) {
    let mut r = Rules {
        split,
        fired: false,
        c: Counter::default(),
        work,
    };
    let t = r.simp(t);
    r.work.rebuilds += r.c.rebuilds;
    (r.fired, t)
}

/// Only `split-tuple-lets`: every `let` of a tuple pattern bound to a tuple term split per scalar.
pub(crate) fn split_only(t: Term, work: &mut Work) -> Term {
    let mut c = Counter::default();
    let t = split_all(t, &mut c, work);
    work.rebuilds += c.rebuilds;
    t
}

fn split_all(t: Term, c: &mut Counter, work: &mut Work) -> Term {
    let mut go = |x: Term| split_all(x, c, work);
    match t {
        Term::Let(l, v, b) => {
            let (v, b) = (go(*v), go(*b));
            split_let(l, v, b, c, work)
        }
        Term::V(_) | Term::C(_) => t,
        Term::Tup(xs) => Term::Tup(xs.into_iter().map(go).collect()),
        Term::Op(e, xs) => Term::Op(e, xs.into_iter().map(go).collect()),
        Term::Proj(a, i) => Term::Proj(Box::new(go(*a)), i),
        Term::Cond(a, b, e) => Term::Cond(Box::new(go(*a)), Box::new(go(*b)), Box::new(go(*e))),
        Term::While(l, a, b, e) => {
            Term::While(l, Box::new(go(*a)), Box::new(go(*b)), Box::new(go(*e)))
        }
    }
}

/// `let (l0, l1, ...) = (v0, v1, ...) in body` as `let l0 = v0 in let l1 = v1' in ... body`, recursively.
fn split_let(l: Lhs, v: Term, body: Term, c: &mut Counter, work: &mut Work) -> Term {
    match (l, v) {
        (Lhs::Tup(ls), Term::Tup(vs)) if ls.len() == vs.len() => {
            work.splits += 1;
            let mut offsets = Vec::with_capacity(ls.len());
            let mut off = 0;
            for l in &ls {
                offsets.push(off);
                off += l.width();
            }
            let mut b = body;
            for ((l, v), off) in ls.into_iter().zip(vs).zip(offsets).rev() {
                let v = if off > 0 { shift(&v, off, 0, c) } else { v };
                b = split_let(l, v, b, c, work);
            }
            b
        }
        (l, v) => Term::Let(l, Box::new(v), Box::new(body)),
    }
}

struct Rules<'a> {
    split: bool,
    fired: bool,
    c: Counter,
    work: &'a mut Work,
}

impl Rules<'_> {
    fn simp(&mut self, t: Term) -> Term {
        match t {
            Term::V(_) | Term::C(_) => t,
            Term::Let(l, v, b) => {
                let (v, b) = (self.simp(*v), self.simp(*b));
                if self.split
                    && matches!((&l, &v), (Lhs::Tup(ls), Term::Tup(vs)) if ls.len() == vs.len())
                {
                    self.fired = true;
                    split_let(l, v, b, &mut self.c, self.work)
                } else {
                    Term::Let(l, Box::new(v), Box::new(b))
                }
            }
            Term::Tup(xs) => Term::Tup(xs.into_iter().map(|x| self.simp(x)).collect()),
            Term::Proj(a, i) => match self.simp(*a) {
                Term::Tup(mut xs)
                    if (i as usize) < xs.len()
                        && xs
                            .iter()
                            .enumerate()
                            .all(|(j, x)| j == i as usize || !x.pinned()) =>
                {
                    self.fired = true;
                    xs.swap_remove(i as usize)
                }
                a => Term::Proj(Box::new(a), i),
            },
            Term::Cond(a, b, e) => {
                let a = self.simp(*a);
                if let Term::C(Literal::Bool(k)) = a {
                    self.fired = true;
                    return self.simp(if k { *b } else { *e });
                }
                let (b, e) = (self.simp(*b), self.simp(*e));
                if b == e && !a.pinned() {
                    self.fired = true;
                    return b;
                }
                Term::Cond(Box::new(a), Box::new(b), Box::new(e))
            }
            Term::While(l, a, b, e) => {
                let (a, b, e) = (self.simp(*a), self.simp(*b), self.simp(*e));
                Term::While(l, Box::new(a), Box::new(b), Box::new(e))
            }
            Term::Op(e, xs) => {
                let xs: Vec<Term> = xs.into_iter().map(|x| self.simp(x)).collect();
                let lits: Option<Vec<Literal>> = xs
                    .iter()
                    .map(|x| match x {
                        Term::C(l) => Some(*l),
                        _ => None,
                    })
                    .collect();
                let folded = match (&*e, lits) {
                    (Expr::Prim { op, .. }, Some(ls)) => fold_prim(*op, &ls),
                    (Expr::Cast { to, .. }, Some(ls)) if ls.len() == 1 => {
                        Some(fold_cast(*to, ls[0]))
                    }
                    (Expr::Bitcast { to, .. }, Some(ls)) if ls.len() == 1 => {
                        fold_bitcast(*to, ls[0])
                    }
                    _ => None,
                };
                match folded {
                    Some(l) => {
                        self.fired = true;
                        Term::C(l)
                    }
                    None => Term::Op(e, xs),
                }
            }
        }
    }
}
