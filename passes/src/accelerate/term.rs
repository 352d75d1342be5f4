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
    pub fn vars(&self, k: u32) -> T {
        let w = self.width();
        let mut next = 0;
        self.vars_at(k, w, &mut next)
    }

    fn vars_at(&self, k: u32, w: u32, next: &mut u32) -> T {
        match self {
            Lhs::One(_) => {
                let leaf = *next;
                *next += 1;
                T::V(k + w - 1 - leaf)
            }
            Lhs::Tup(ls) => T::Tup(ls.iter().map(|l| l.vars_at(k, w, next)).collect()),
        }
    }
}

/// A term. `Op` is any other node of lalo's IR, kept as a template whose children are `Op`'s operands.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum T {
    /// A scalar variable, by de Bruijn index.
    V(u32),
    /// A constant.
    C(Literal),
    /// `let lhs = value in body`.
    Let(Lhs, Box<T>, Box<T>),
    /// A tuple.
    Tup(Vec<T>),
    /// A component of a tuple.
    Proj(Box<T>, u32),
    /// A conditional.
    Cond(Box<T>, Box<T>, Box<T>),
    /// `while` with its state pattern, bound in the condition and the body: init, cond, body.
    While(Lhs, Box<T>, Box<T>, Box<T>),
    /// Any other node: the lalo node (its operands ignored) and the operands.
    Op(Box<Expr>, Vec<T>),
}

/// How many nodes re-indexing and substitution built: Accelerate's work in `Substitution.hs`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct Counter {
    /// Nodes rebuilt.
    pub rebuilds: u64,
}

impl T {
    /// Number of nodes.
    pub fn size(&self) -> u64 {
        let mut n = 0;
        self.walk(&mut |_| n += 1);
        n
    }

    /// Visits every node, parents first.
    pub fn walk(&self, f: &mut impl FnMut(&T)) {
        f(self);
        match self {
            T::V(_) | T::C(_) => {}
            T::Let(_, a, b) => {
                a.walk(f);
                b.walk(f)
            }
            T::Tup(xs) | T::Op(_, xs) => xs.iter().for_each(|x| x.walk(f)),
            T::Proj(a, _) => a.walk(f),
            T::Cond(a, b, c) | T::While(_, a, b, c) => {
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
            if let T::While(..) = t {
                p = true
            }
            if let T::Op(e, _) = t {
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
            T::V(_) | T::C(_) => true,
            T::Tup(xs) => xs.iter().all(T::cheap),
            _ => false,
        }
    }
}

/// `t` with every index `>= cutoff` raised by `d` (Accelerate's `weakenE`), counting the nodes built.
/// `weakenE` is a `rebuildE` too, so a variable under `j` binders of `t` passes `j` layers of `shiftE`
/// (`i` if it is bound `i < j` binders out), each a node built.
pub(crate) fn shift(t: &T, d: u32, cutoff: u32, c: &mut Counter) -> T {
    c.rebuilds += 1;
    match t {
        T::V(i) => {
            let i = layers(*i, (*i).min(cutoff), c);
            T::V(if i >= cutoff { i + d } else { i })
        }
        T::C(l) => T::C(*l),
        T::Let(l, a, b) => T::Let(
            l.clone(),
            Box::new(shift(a, d, cutoff, c)),
            Box::new(shift(b, d, cutoff + l.width(), c)),
        ),
        T::Tup(xs) => T::Tup(xs.iter().map(|x| shift(x, d, cutoff, c)).collect()),
        T::Proj(a, i) => T::Proj(Box::new(shift(a, d, cutoff, c)), *i),
        T::Cond(a, b, e) => T::Cond(
            Box::new(shift(a, d, cutoff, c)),
            Box::new(shift(b, d, cutoff, c)),
            Box::new(shift(e, d, cutoff, c)),
        ),
        T::While(l, a, b, e) => {
            let w = l.width();
            T::While(
                l.clone(),
                Box::new(shift(a, d, cutoff, c)),
                Box::new(shift(b, d, cutoff + w, c)),
                Box::new(shift(e, d, cutoff + w, c)),
            )
        }
        T::Op(e, xs) => T::Op(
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
pub(crate) fn substitute(body: &T, w: u32, vals: &[Option<T>], carry: Carry, c: &mut Counter) -> T {
    subst_at(body, 0, w, vals, carry, c)
}

fn subst_at(t: &T, k: u32, w: u32, vals: &[Option<T>], carry: Carry, c: &mut Counter) -> T {
    c.rebuilds += 1;
    match t {
        T::V(i) => {
            // Under `k` binders a variable is looked up through `k` layers (`shiftE` in `rebuildE`, the
            // strengthening after each binder in `inlineVars`): one bound `i < k` binders out is rebuilt once
            // per layer it passes (`i`), any other is weakened once per layer (`k`); a substituted value is
            // carried as `carry` says.
            let i = *i;
            if i < k {
                T::V(layers(i, i, c))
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
                T::V(layers(i - w - k, k, c) + k)
            }
        }
        T::C(l) => T::C(*l),
        T::Let(l, a, b) => T::Let(
            l.clone(),
            Box::new(subst_at(a, k, w, vals, carry, c)),
            Box::new(subst_at(b, k + l.width(), w, vals, carry, c)),
        ),
        T::Tup(xs) => T::Tup(
            xs.iter()
                .map(|x| subst_at(x, k, w, vals, carry, c))
                .collect(),
        ),
        T::Proj(a, i) => T::Proj(Box::new(subst_at(a, k, w, vals, carry, c)), *i),
        T::Cond(a, b, e) => T::Cond(
            Box::new(subst_at(a, k, w, vals, carry, c)),
            Box::new(subst_at(b, k, w, vals, carry, c)),
            Box::new(subst_at(e, k, w, vals, carry, c)),
        ),
        T::While(l, a, b, e) => {
            let lw = l.width();
            T::While(
                l.clone(),
                Box::new(subst_at(a, k, w, vals, carry, c)),
                Box::new(subst_at(b, k + lw, w, vals, carry, c)),
                Box::new(subst_at(e, k + lw, w, vals, carry, c)),
            )
        }
        T::Op(e, xs) => T::Op(
            e.clone(),
            xs.iter()
                .map(|x| subst_at(x, k, w, vals, carry, c))
                .collect(),
        ),
    }
}

/// `base` after `n` weakenings of a variable, each a node built (allocated, as Haskell allocates it).
fn layers(base: u32, n: u32, c: &mut Counter) -> u32 {
    let mut v = Box::new(T::V(base));
    for _ in 0..n {
        c.rebuilds += 1;
        v = std::hint::black_box(Box::new(*v));
    }
    match *v {
        T::V(x) => x,
        _ => unreachable!("a variable stays a variable"),
    }
}

/// Uses of each leaf of a `w`-wide binder in `body` (first leaf first), and whether any use lies inside a
/// loop of `body` (Accelerate's `usesOfExp`, one walk of the body per `let`).
pub(crate) fn count_uses(body: &T, w: u32) -> (Vec<u32>, bool) {
    let mut uses = vec![0; w as usize];
    let mut in_loop = false;
    count_at(body, 0, w, false, &mut uses, &mut in_loop);
    (uses, in_loop)
}

fn count_at(t: &T, k: u32, w: u32, lp: bool, uses: &mut [u32], in_loop: &mut bool) {
    match t {
        T::V(i) => {
            if *i >= k && *i < k + w {
                uses[(w - 1 - (i - k)) as usize] += 1;
                *in_loop |= lp;
            }
        }
        T::C(_) => {}
        T::Let(l, a, b) => {
            count_at(a, k, w, lp, uses, in_loop);
            count_at(b, k + l.width(), w, lp, uses, in_loop)
        }
        T::Tup(xs) | T::Op(_, xs) => xs.iter().for_each(|x| count_at(x, k, w, lp, uses, in_loop)),
        T::Proj(a, _) => count_at(a, k, w, lp, uses, in_loop),
        T::Cond(a, b, e) => {
            count_at(a, k, w, lp, uses, in_loop);
            count_at(b, k, w, lp, uses, in_loop);
            count_at(e, k, w, lp, uses, in_loop)
        }
        T::While(l, a, b, e) => {
            count_at(a, k, w, lp, uses, in_loop);
            count_at(b, k + l.width(), w, true, uses, in_loop);
            count_at(e, k + l.width(), w, true, uses, in_loop)
        }
    }
}

/// The leaves of `v` matched against the pattern `l`, first leaf first, if `v` is a tuple term of the
/// pattern's shape down to its leaves.
pub(crate) fn match_leaves(l: &Lhs, v: &T, out: &mut Vec<Option<T>>) -> bool {
    match (l, v) {
        (Lhs::One(_), v) => {
            out.push(Some(v.clone()));
            true
        }
        (Lhs::Tup(ls), T::Tup(vs)) if ls.len() == vs.len() => {
            ls.iter().zip(vs).all(|(l, v)| match_leaves(l, v, out))
        }
        _ => false,
    }
}
