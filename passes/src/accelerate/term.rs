//! The term the model works on: Accelerate's `OpenExp` in miniature, a tree with de Bruijn indices over
//! scalar binders.
//!
//! As in Accelerate 1.3, a binder is a left-hand side shaped like its value's type, one scalar variable
//! per leaf, and a use of a tuple-typed variable is the tuple of its leaves' variables: that is what makes a
//! projection of a stack variable a tuple of plain variables, as big as the stack.

use lalo_ir::{Expr, Literal};

/// A left-hand side: one scalar binder per leaf, each with an id that survives re-indexing.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Lhs {
    /// One scalar (or opaque) variable.
    One(u32),
    /// A tuple pattern.
    Tup(Vec<Lhs>),
}

impl Lhs {
    /// Number of scalar binders.
    pub fn width(&self) -> u32 {
        match self {
            Lhs::One(_) => 1,
            Lhs::Tup(ls) => ls.iter().map(Lhs::width).sum(),
        }
    }

    /// The ids of the leaves, first leaf first (the last leaf is de Bruijn index 0).
    pub fn ids(&self, out: &mut Vec<u32>) {
        match self {
            Lhs::One(id) => out.push(*id),
            Lhs::Tup(ls) => ls.iter().for_each(|l| l.ids(out)),
        }
    }

    /// The use of the whole pattern from `k` binders further in: a tuple of its variables.
    pub fn vars(&self, k: u32) -> Term {
        let w = self.width();
        let mut next = 0;
        self.vars_at(k, w, &mut next)
    }

    fn vars_at(&self, k: u32, w: u32, next: &mut u32) -> Term {
        match self {
            Lhs::One(_) => {
                let leaf = *next;
                *next += 1;
                Term::V(k + w - 1 - leaf)
            }
            Lhs::Tup(ls) => Term::Tup(ls.iter().map(|l| l.vars_at(k, w, next)).collect()),
        }
    }
}

/// A term. `Op` is any other node of lalo's IR, kept as a template whose children are `Op`'s operands.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Term {
    /// A scalar variable, by de Bruijn index.
    V(u32),
    /// A constant.
    C(Literal),
    /// `let lhs = value in body`.
    Let(Lhs, Box<Term>, Box<Term>),
    /// A tuple.
    Tup(Vec<Term>),
    /// A component of a tuple.
    Proj(Box<Term>, u32),
    /// A conditional.
    Cond(Box<Term>, Box<Term>, Box<Term>),
    /// `while` with its state pattern, bound in the condition and the body: init, cond, body.
    While(Lhs, Box<Term>, Box<Term>, Box<Term>),
    /// Any other node: the lalo node (its operands ignored) and the operands.
    Op(Box<Expr>, Vec<Term>),
}

/// How many nodes re-indexing and substitution built: Accelerate's work in `Substitution.hs`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct Counter {
    /// Nodes rebuilt.
    pub rebuilds: u64,
}

impl Term {
    /// Number of nodes.
    pub fn size(&self) -> u64 {
        let mut n = 0;
        self.walk(&mut |_| n += 1);
        n
    }

    /// Visits every node, parents first.
    pub fn walk(&self, f: &mut impl FnMut(&Term)) {
        f(self);
        match self {
            Term::V(_) | Term::C(_) => {}
            Term::Let(_, a, b) => {
                a.walk(f);
                b.walk(f)
            }
            Term::Tup(xs) | Term::Op(_, xs) => xs.iter().for_each(|x| x.walk(f)),
            Term::Proj(a, _) => a.walk(f),
            Term::Cond(a, b, c) | Term::While(_, a, b, c) => {
                a.walk(f);
                b.walk(f);
                c.walk(f)
            }
        }
    }

    /// Whether removing, moving or duplicating this term could change what a run observes: it holds a
    /// loop (fuel) or a scratch-memory effect.
    pub fn pinned(&self) -> bool {
        let mut p = false;
        self.walk(&mut |t| {
            if let Term::While(..) = t {
                p = true
            }
            if let Term::Op(e, _) = t {
                if matches!(
                    **e,
                    Expr::TokenStart | Expr::ScratchLoad { .. } | Expr::ScratchStore { .. }
                ) {
                    p = true
                }
            }
        });
        p
    }

    /// Accelerate's `cheap` (Shrink.hs): variables, constants and tuples of them are inlined at any count.
    pub fn cheap(&self) -> bool {
        match self {
            Term::V(_) | Term::C(_) => true,
            Term::Tup(xs) => xs.iter().all(Term::cheap),
            _ => false,
        }
    }
}

/// `t` with every index `>= cutoff` raised by `d` (Accelerate's `weakenE`), counting the nodes built.
/// `weakenE` is a `rebuildE` too, so a variable under `j` binders of `t` passes `j` layers of `shiftE`
/// (`i` if it is bound `i < j` binders out), each a node built.
pub(crate) fn shift(t: &Term, d: u32, cutoff: u32, c: &mut Counter) -> Term {
    c.rebuilds += 1;
    match t {
        Term::V(i) => {
            let i = layers(*i, (*i).min(cutoff), c);
            Term::V(if i >= cutoff { i + d } else { i })
        }
        Term::C(l) => Term::C(*l),
        Term::Let(l, a, b) => Term::Let(
            l.clone(),
            Box::new(shift(a, d, cutoff, c)),
            Box::new(shift(b, d, cutoff + l.width(), c)),
        ),
        Term::Tup(xs) => Term::Tup(xs.iter().map(|x| shift(x, d, cutoff, c)).collect()),
        Term::Proj(a, i) => Term::Proj(Box::new(shift(a, d, cutoff, c)), *i),
        Term::Cond(a, b, e) => Term::Cond(
            Box::new(shift(a, d, cutoff, c)),
            Box::new(shift(b, d, cutoff, c)),
            Box::new(shift(e, d, cutoff, c)),
        ),
        Term::While(l, a, b, e) => {
            let w = l.width();
            Term::While(
                l.clone(),
                Box::new(shift(a, d, cutoff, c)),
                Box::new(shift(b, d, cutoff + w, c)),
                Box::new(shift(e, d, cutoff + w, c)),
            )
        }
        Term::Op(e, xs) => Term::Op(
            e.clone(),
            xs.iter().map(|x| shift(x, d, cutoff, c)).collect(),
        ),
    }
}

/// How a substituted value is carried under the binders between its `let` and a use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Carry {
    /// Re-weakened once per scalar binder crossed: `Substitution.inline` (`rebuildE` with `subTop`, each
    /// binder a layer of `shiftE`), which `Shrink.shrinkE` uses for a `let` of one variable bound to a variable.
    PerBinder,
    /// Weakened once where it lands, by all the binders crossed together: `Substitution.inlineVars`
    /// (`weakenE` of the value per occurrence), which `shrinkE` uses for every other inlined `let`.
    Once,
}

/// Removes the `w` binders of a `let` around `body`: leaf `j` (first leaf `0`) becomes `vals[j]`, a term
/// in the `let`'s own scope. A leaf without a value must not occur. The whole body is rebuilt, a variable
/// bound inside it looked up through one layer per binder between, and a value inserted under `k` binders
/// is rebuilt `k` times ([`Carry::PerBinder`]) or once, shifted by `k` ([`Carry::Once`]).
pub(crate) fn substitute(
    body: &Term,
    w: u32,
    vals: &[Option<Term>],
    carry: Carry,
    c: &mut Counter,
) -> Term {
    subst_at(body, 0, w, vals, carry, c)
}

fn subst_at(
    t: &Term,
    k: u32,
    w: u32,
    vals: &[Option<Term>],
    carry: Carry,
    c: &mut Counter,
) -> Term {
    c.rebuilds += 1;
    match t {
        Term::V(i) => {
            // Under `k` binders a variable is looked up through `k` layers (`shiftE` in `rebuildE`, the
            // strengthening after each binder in `inlineVars`): one bound `i < k` binders out is rebuilt once
            // per layer it passes (`i`), any other is weakened once per layer (`k`); a substituted value is
            // carried as `carry` says.
            let i = *i;
            if i < k {
                Term::V(layers(i, i, c))
            } else if i < k + w {
                let leaf = (w - 1 - (i - k)) as usize;
                let v = vals[leaf]
                    .as_ref()
                    .expect("a substituted let's unused leaf does not occur");
                match carry {
                    Carry::PerBinder => {
                        let mut v = v.clone();
                        for _ in 0..k {
                            v = shift(&v, 1, 0, c);
                        }
                        v
                    }
                    Carry::Once if k > 0 => shift(v, k, 0, c),
                    Carry::Once => v.clone(),
                }
            } else {
                Term::V(layers(i - w - k, k, c) + k)
            }
        }
        Term::C(l) => Term::C(*l),
        Term::Let(l, a, b) => Term::Let(
            l.clone(),
            Box::new(subst_at(a, k, w, vals, carry, c)),
            Box::new(subst_at(b, k + l.width(), w, vals, carry, c)),
        ),
        Term::Tup(xs) => Term::Tup(
            xs.iter()
                .map(|x| subst_at(x, k, w, vals, carry, c))
                .collect(),
        ),
        Term::Proj(a, i) => Term::Proj(Box::new(subst_at(a, k, w, vals, carry, c)), *i),
        Term::Cond(a, b, e) => Term::Cond(
            Box::new(subst_at(a, k, w, vals, carry, c)),
            Box::new(subst_at(b, k, w, vals, carry, c)),
            Box::new(subst_at(e, k, w, vals, carry, c)),
        ),
        Term::While(l, a, b, e) => {
            let lw = l.width();
            Term::While(
                l.clone(),
                Box::new(subst_at(a, k, w, vals, carry, c)),
                Box::new(subst_at(b, k + lw, w, vals, carry, c)),
                Box::new(subst_at(e, k + lw, w, vals, carry, c)),
            )
        }
        Term::Op(e, xs) => Term::Op(
            e.clone(),
            xs.iter()
                .map(|x| subst_at(x, k, w, vals, carry, c))
                .collect(),
        ),
    }
}

/// `base` after `n` weakenings of a variable, each a node built (allocated, as Haskell allocates it).
fn layers(base: u32, n: u32, c: &mut Counter) -> u32 {
    let mut v = Box::new(Term::V(base));
    for _ in 0..n {
        c.rebuilds += 1;
        v = std::hint::black_box(Box::new(*v));
    }
    match *v {
        Term::V(x) => x,
        _ => unreachable!("a variable stays a variable"),
    }
}

/// Uses of each leaf of a `w`-wide binder in `body` (first leaf first), and whether any use lies inside a
/// loop of `body` (Accelerate's `usesOfExp`, one walk of the body per `let`).
pub(crate) fn count_uses(body: &Term, w: u32) -> (Vec<u32>, bool) {
    let mut uses = vec![0; w as usize];
    let mut in_loop = false;
    count_at(body, 0, w, false, &mut uses, &mut in_loop);
    (uses, in_loop)
}

fn count_at(t: &Term, k: u32, w: u32, lp: bool, uses: &mut [u32], in_loop: &mut bool) {
    match t {
        Term::V(i) => {
            if *i >= k && *i < k + w {
                uses[(w - 1 - (i - k)) as usize] += 1;
                *in_loop |= lp;
            }
        }
        Term::C(_) => {}
        Term::Let(l, a, b) => {
            count_at(a, k, w, lp, uses, in_loop);
            count_at(b, k + l.width(), w, lp, uses, in_loop)
        }
        Term::Tup(xs) | Term::Op(_, xs) => {
            xs.iter().for_each(|x| count_at(x, k, w, lp, uses, in_loop))
        }
        Term::Proj(a, _) => count_at(a, k, w, lp, uses, in_loop),
        Term::Cond(a, b, e) => {
            count_at(a, k, w, lp, uses, in_loop);
            count_at(b, k, w, lp, uses, in_loop);
            count_at(e, k, w, lp, uses, in_loop)
        }
        Term::While(l, a, b, e) => {
            count_at(a, k, w, lp, uses, in_loop);
            count_at(b, k + l.width(), w, true, uses, in_loop);
            count_at(e, k + l.width(), w, true, uses, in_loop)
        }
    }
}

/// The leaves of `v` matched against the pattern `l`, first leaf first, if `v` is a tuple term of the
/// pattern's shape down to its leaves.
pub(crate) fn match_leaves(l: &Lhs, v: &Term, out: &mut Vec<Option<Term>>) -> bool {
    match (l, v) {
        (Lhs::One(_), v) => {
            out.push(Some(v.clone()));
            true
        }
        (Lhs::Tup(ls), Term::Tup(vs)) if ls.len() == vs.len() => {
            ls.iter().zip(vs).all(|(l, v)| match_leaves(l, v, out))
        }
        _ => false,
    }
}
