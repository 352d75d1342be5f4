//! `shrink`: Accelerate 1.3's `Shrink.shrinkExp` (Trafo/Shrink.hs), the rule that inlines `let`s.
//!
//! Two cases, as in `shrinkE`: a `let` of one variable bound to a variable is inlined at once, into the
//! body as it was, and the result shrunk again; any other `let` has its value and body shrunk first, then the
//! uses of each of its variables counted by walking the body (`usesOfExp`), and it is inlined when the value
//! is `cheap` (variables, constants and tuples of them) or no variable is used more than once (`lIMIT = 1`,
//! which also removes unused `let`s), and the result shrunk again. Every inlining rebuilds the whole body;
//! a variable-to-variable `let` goes through `Substitution.inline` (`rebuildE`), which re-weakens the value
//! once per scalar binder it is carried under (`shiftE`), any other through `Substitution.inlineVars`, which
//! weakens the value once per occurrence (`weakenE`).
//!
//! The ablations change one ingredient each: [`Substitution::Batched`] inlines every `let` of a pass in one
//! rebuild, carrying the values in an environment and re-indexing each once where it lands; [`Uses::Cached`]
//! counts every binder's uses in one walk per pass and keeps the counts up to date as `let`s are inlined.
//!
//! Where the model departs from Accelerate: a value holding a loop or a scratch effect is never inlined or
//! removed (a loop's fuel is observable in lalo), and a value that is not `cheap` is not moved into a loop. A
//! dead `let` is removed here, where `shrinkE` gives it a wildcard pattern (`shrinkLhs`, strengthening the
//! body: the same one rebuild) and the next simplify pass drops it. Uses are counted per scalar variable, where
//! `usesOfExp` counts uses of the whole pattern (its tuple of variables) and makes a tuple `let` whose
//! variables are used on their own `Impossible` to inline; so the model inlines a tuple term of cheap or
//! single-use values leaf by leaf, and keeps a tuple-typed `let` of a value that is not a tuple term, which
//! Accelerate inlines whole when it is used once as a whole.

use super::term::{count_uses, match_leaves, shift, substitute, Carry, Counter, Lhs, Term};
use super::Work;

/// How inlined values are substituted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Substitution {
    /// One whole-body rebuild per inlined `let`, the value re-weakened per binder crossed (Accelerate).
    PerLet,
    /// All `let`s of a pass in one rebuild, each value re-indexed once.
    Batched,
}

/// How the uses of a binder are counted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Uses {
    /// A walk of the body per `let` (Accelerate).
    Recount,
    /// One walk per pass, kept up to date.
    Cached,
}

/// One shrink pass over `t`; returns whether anything was inlined.
pub(crate) fn shrink(t: Term, sub: Substitution, uses: Uses, work: &mut Work) -> (bool, Term) {
    let before = work.inlines;
    let mut c = Counter::default();
    let t = match sub {
        Substitution::PerLet => {
            let mut s = PerLet {
                c: &mut c,
                work,
                cache: (uses == Uses::Cached).then(|| UseCache::of(&t)),
                env: Vec::new(),
            };
            s.shrink(t)
        }
        Substitution::Batched => {
            let mut s = Batched {
                c: &mut c,
                work,
                cache: (uses == Uses::Cached).then(|| UseCache::of(&t)),
                env: Vec::new(),
            };
            s.shrink(&t, 0)
        }
    };
    work.rebuilds += c.rebuilds;
    (work.inlines > before, t)
}

/// Uses per binder id, and whether a use lies in a loop inside the binder's scope.
struct UseCache {
    uses: Vec<u32>,
    in_loop: Vec<bool>,
}

impl UseCache {
    fn of(t: &Term) -> UseCache {
        let mut max = 0;
        t.walk(&mut |t| {
            let mut ids = Vec::new();
            if let Term::Let(l, ..) | Term::While(l, ..) = t {
                l.ids(&mut ids)
            }
            max = ids.into_iter().fold(max, |m, i| m.max(i + 1));
        });
        let mut c = UseCache {
            uses: vec![0; max as usize],
            in_loop: vec![false; max as usize],
        };
        c.count(t, &mut Vec::new(), 0);
        c
    }

    /// `env`: per scalar binder in scope, outermost first, its id and the loop depth it was bound at.
    fn count(&mut self, t: &Term, env: &mut Vec<(u32, u32)>, loops: u32) {
        match t {
            Term::V(i) => {
                let (id, at) = env[env.len() - 1 - *i as usize];
                self.uses[id as usize] += 1;
                self.in_loop[id as usize] |= loops > at;
            }
            Term::C(_) => {}
            Term::Let(l, a, b) => {
                self.count(a, env, loops);
                let n = push_ids(env, l, loops);
                self.count(b, env, loops);
                env.truncate(n);
            }
            Term::While(l, a, b, e) => {
                self.count(a, env, loops);
                let n = push_ids(env, l, loops);
                self.count(b, env, loops + 1);
                self.count(e, env, loops + 1);
                env.truncate(n);
            }
            Term::Tup(xs) | Term::Op(_, xs) => xs.iter().for_each(|x| self.count(x, env, loops)),
            Term::Proj(a, _) => self.count(a, env, loops),
            Term::Cond(a, b, e) => {
                self.count(a, env, loops);
                self.count(b, env, loops);
                self.count(e, env, loops)
            }
        }
    }

    fn get(&self, l: &Lhs) -> (Vec<u32>, bool) {
        let mut ids = Vec::new();
        l.ids(&mut ids);
        let uses = ids.iter().map(|&i| self.uses[i as usize]).collect();
        (uses, ids.iter().any(|&i| self.in_loop[i as usize]))
    }

    /// Accounts for `value` (its free variables named by `ids`, innermost last) now occurring `n` times
    /// instead of once, possibly inside a loop.
    fn moved(&mut self, value: &Term, ids: &[u32], n: u32, in_loop: bool) {
        let mut free = Vec::new();
        free_vars(value, 0, &mut free);
        for i in free {
            let id = ids[ids.len() - 1 - i as usize] as usize;
            self.uses[id] = (self.uses[id] + n).saturating_sub(1);
            self.in_loop[id] |= in_loop;
        }
    }
}

fn push_ids(env: &mut Vec<(u32, u32)>, l: &Lhs, loops: u32) -> usize {
    let n = env.len();
    let mut ids = Vec::new();
    l.ids(&mut ids);
    env.extend(ids.into_iter().map(|i| (i, loops)));
    n
}

/// The free variables of `t` (indices relative to `t`'s scope), one entry per occurrence.
fn free_vars(t: &Term, k: u32, out: &mut Vec<u32>) {
    match t {
        Term::V(i) if *i >= k => out.push(i - k),
        Term::V(_) | Term::C(_) => {}
        Term::Let(l, a, b) => {
            free_vars(a, k, out);
            free_vars(b, k + l.width(), out)
        }
        Term::While(l, a, b, e) => {
            free_vars(a, k, out);
            free_vars(b, k + l.width(), out);
            free_vars(e, k + l.width(), out)
        }
        Term::Tup(xs) | Term::Op(_, xs) => xs.iter().for_each(|x| free_vars(x, k, out)),
        Term::Proj(a, _) => free_vars(a, k, out),
        Term::Cond(a, b, e) => {
            free_vars(a, k, out);
            free_vars(b, k, out);
            free_vars(e, k, out)
        }
    }
}

/// Whether `value`, bound by `lhs` and used `uses` times (`in_loop`: some use inside a loop), is inlined,
/// and with which value per leaf.
fn decide(lhs: &Lhs, value: &Term, uses: &[u32], in_loop: bool) -> Option<Vec<Option<Term>>> {
    let dead = uses.iter().all(|&u| u == 0);
    let ok =
        value.cheap() || (uses.iter().all(|&u| u <= 1) && (dead || !in_loop) && !value.pinned());
    if !ok {
        return None;
    }
    let mut vals = Vec::new();
    if match_leaves(lhs, value, &mut vals) {
        Some(vals)
    } else if dead {
        Some(vec![None; lhs.width() as usize])
    } else {
        None
    }
}

struct PerLet<'a> {
    c: &'a mut Counter,
    work: &'a mut Work,
    cache: Option<UseCache>,
    /// Ids of the scalar binders in scope, outermost first (for the cached counts).
    env: Vec<u32>,
}

impl PerLet<'_> {
    fn under(&mut self, l: &Lhs, t: Term) -> Term {
        let n = self.env.len();
        l.ids(&mut self.env);
        let t = self.shrink(t);
        self.env.truncate(n);
        t
    }

    fn shrink(&mut self, t: Term) -> Term {
        match t {
            Term::Let(Lhs::One(id), v, body) if matches!(*v, Term::V(_)) => {
                // Shrink.hs, `Let (LeftHandSideSingle _) bnd@Evar{} body`: inline into the unshrunk body.
                self.work.inlines += 1;
                if let (Some(cache), Term::V(j)) = (&mut self.cache, &*v) {
                    let n = cache.uses[id as usize];
                    let lp = cache.in_loop[id as usize];
                    let target = self.env[self.env.len() - 1 - *j as usize] as usize;
                    cache.uses[target] = (cache.uses[target] + n).saturating_sub(1);
                    cache.in_loop[target] |= lp;
                }
                let b = substitute(&body, 1, &[Some(*v)], Carry::PerBinder, self.c);
                drop(body);
                self.shrink(b)
            }
            Term::Let(lhs, v, body) => {
                let v = self.shrink(*v);
                let body = self.under(&lhs, *body);
                let (uses, in_loop) = match &self.cache {
                    None => count_uses(&body, lhs.width()),
                    Some(c) => c.get(&lhs),
                };
                match decide(&lhs, &v, &uses, in_loop) {
                    Some(vals) => {
                        self.work.inlines += 1;
                        if let Some(cache) = &mut self.cache {
                            if vals.iter().all(Option::is_none) {
                                cache.moved(&v, &self.env, 0, false);
                            }
                            for (val, &u) in vals.iter().zip(&uses) {
                                if let Some(val) = val {
                                    cache.moved(val, &self.env, u, in_loop);
                                }
                            }
                        }
                        let b = substitute(&body, lhs.width(), &vals, Carry::Once, self.c);
                        drop(body);
                        self.shrink(b)
                    }
                    None => Term::Let(lhs, Box::new(v), Box::new(body)),
                }
            }
            Term::V(_) | Term::C(_) => t,
            Term::Tup(xs) => Term::Tup(xs.into_iter().map(|x| self.shrink(x)).collect()),
            Term::Op(e, xs) => Term::Op(e, xs.into_iter().map(|x| self.shrink(x)).collect()),
            Term::Proj(a, i) => Term::Proj(Box::new(self.shrink(*a)), i),
            Term::Cond(a, b, e) => Term::Cond(
                Box::new(self.shrink(*a)),
                Box::new(self.shrink(*b)),
                Box::new(self.shrink(*e)),
            ),
            Term::While(l, a, b, e) => {
                let a = self.shrink(*a);
                let b = self.under(&l, *b);
                let e = self.under(&l, *e);
                Term::While(l, Box::new(a), Box::new(b), Box::new(e))
            }
        }
    }
}

/// What a scalar binder of the input becomes in the output.
enum Ent {
    /// Kept, at this output level.
    Keep(u32),
    /// Replaced by a value built at this output depth.
    Sub(Option<Term>, u32),
}

struct Batched<'a> {
    c: &'a mut Counter,
    work: &'a mut Work,
    cache: Option<UseCache>,
    env: Vec<Ent>,
}

impl Batched<'_> {
    fn keep(&mut self, l: &Lhs, depth: u32) -> usize {
        let n = self.env.len();
        for j in 0..l.width() {
            self.env.push(Ent::Keep(depth + j));
        }
        n
    }

    fn pop(&mut self, n: usize) {
        self.env.truncate(n);
    }

    fn shrink(&mut self, t: &Term, depth: u32) -> Term {
        self.c.rebuilds += 1;
        match t {
            Term::V(i) => match &self.env[self.env.len() - 1 - *i as usize] {
                Ent::Keep(level) => Term::V(depth - 1 - level),
                Ent::Sub(v, at) => {
                    let v = v.as_ref().expect("an unused leaf does not occur");
                    if depth > *at {
                        shift(v, depth - at, 0, self.c)
                    } else {
                        v.clone()
                    }
                }
            },
            Term::C(l) => Term::C(*l),
            Term::Let(lhs, a, b) => {
                let v = self.shrink(a, depth);
                let (uses, in_loop) = match &self.cache {
                    None => count_uses(b, lhs.width()),
                    Some(c) => c.get(lhs),
                };
                let vals = match (lhs, &v) {
                    (Lhs::One(_), Term::V(_)) => Some(vec![Some(v.clone())]),
                    _ => decide(lhs, &v, &uses, in_loop),
                };
                match vals {
                    Some(vals) => {
                        self.work.inlines += 1;
                        let n = self.env.len();
                        for val in vals {
                            self.env.push(Ent::Sub(val, depth));
                        }
                        let body = self.shrink(b, depth);
                        self.pop(n);
                        body
                    }
                    None => {
                        let n = self.keep(lhs, depth);
                        let body = self.shrink(b, depth + lhs.width());
                        self.pop(n);
                        Term::Let(lhs.clone(), Box::new(v), Box::new(body))
                    }
                }
            }
            Term::Tup(xs) => Term::Tup(xs.iter().map(|x| self.shrink(x, depth)).collect()),
            Term::Op(e, xs) => Term::Op(
                e.clone(),
                xs.iter().map(|x| self.shrink(x, depth)).collect(),
            ),
            Term::Proj(a, i) => Term::Proj(Box::new(self.shrink(a, depth)), *i),
            Term::Cond(a, b, e) => Term::Cond(
                Box::new(self.shrink(a, depth)),
                Box::new(self.shrink(b, depth)),
                Box::new(self.shrink(e, depth)),
            ),
            Term::While(l, a, b, e) => {
                let a = self.shrink(a, depth);
                let n = self.keep(l, depth);
                let b = self.shrink(b, depth + l.width());
                let e = self.shrink(e, depth + l.width());
                self.pop(n);
                Term::While(l.clone(), Box::new(a), Box::new(b), Box::new(e))
            }
        }
    }
}
