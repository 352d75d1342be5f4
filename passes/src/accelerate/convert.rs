//! From lalo's DAG to the model's term and back.
//!
//! Reading a kernel is where sharing is decided, as Accelerate decides it in `Sharing.convertFun`: with
//! [`Sharing::Physical`] every node with more than one parent (other than a variable or constant) becomes a
//! `let` whose pattern has the node's type, placed at the node's immediate dominator, the lowest node that
//! every occurrence lies below (Accelerate's sharing recovery floats each shared term to the same place).
//! [`Sharing::Cse`] first merges equal nodes, so equal terms built apart are shared as well;
//! [`Sharing::None`] unfolds the DAG into a tree (`-fno-exp-sharing`).

use super::term::{Lhs, Term};
use lalo_ir::verify::KernelInfo;
use lalo_ir::{Expr, ExprId, Kernel, Type, VarId};
use std::collections::HashMap;

/// How a kernel's shared nodes are read.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Sharing {
    /// Each node with several parents is `let`-bound where all its uses meet (Accelerate's default).
    Physical,
    /// Equal nodes are merged first, then shared as with `Physical`.
    Cse,
    /// No sharing: every use gets its own copy, so the term is a tree of the unfolded DAG.
    None,
}

/// Why a kernel could not be read.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) enum ConvError {
    /// A shared node uses a variable bound below its dominator: it cannot be bound there.
    Unbound,
    /// The unfolded term would exceed the node limit.
    TooBig(u64),
}

/// Reads `k` (verified as `info`) as a term, with at most `cap` nodes; also returns the number of `let`s
/// sharing introduced.
pub(crate) fn to_term(
    k: &Kernel,
    info: &KernelInfo,
    sharing: Sharing,
    cap: u64,
) -> Result<(Term, u64), ConvError> {
    let merged;
    let (k, info) = if sharing == Sharing::Cse {
        merged = hash_cons(k);
        let info = lalo_ir::verify::verify_kernel(
            &merged,
            &lalo_ir::verify::VerifyOptions {
                stage: lalo_ir::verify::Stage::Lowered,
            },
        )
        .expect("merging equal nodes keeps a kernel valid");
        (&merged, std::borrow::Cow::Owned(info))
    } else {
        (k, std::borrow::Cow::Borrowed(info))
    };
    let order = post_order(k);
    let n = k.exprs.len();
    let parents = k.use_counts();
    let mut preds: Vec<Vec<ExprId>> = vec![Vec::new(); n];
    let mut pinned = vec![false; n];
    let mut binders = vec![0u32; k.vars.len()];
    for &e in &order {
        let node = k.expr(e);
        let mut p = matches!(
            node,
            Expr::While { .. }
                | Expr::TokenStart
                | Expr::ScratchLoad { .. }
                | Expr::ScratchStore { .. }
        );
        node.for_each_child(|c| {
            preds[c.index()].push(e);
            p |= pinned[c.index()];
        });
        pinned[e.index()] = p;
        if let Expr::Let { var, .. } | Expr::While { state: var, .. } = node {
            binders[var.index()] += 1;
        }
    }
    // A variable bound by two binders names two values; a shared node using it may mean either.
    let mut ambiguous = vec![false; n];
    if binders.iter().any(|&b| b > 1) {
        for &e in &order {
            let mut a = matches!(k.expr(e), Expr::Var(v) if binders[v.index()] > 1);
            k.expr(e).for_each_child(|c| a |= ambiguous[c.index()]);
            ambiguous[e.index()] = a;
        }
    }
    let mut shareable = vec![false; n];
    let mut at_dom: Vec<Vec<ExprId>> = vec![Vec::new(); n];
    if sharing != Sharing::None {
        let idom = dominators(k, &order, &preds);
        for &e in &order {
            let i = e.index();
            let candidate = parents[i] > 1
                && !pinned[i]
                && !ambiguous[i]
                && !matches!(k.expr(e), Expr::Var(_) | Expr::Const(_));
            if let (true, Some(d)) = (candidate, idom[i]) {
                shareable[i] = true;
                at_dom[d.index()].push(e);
            }
        }
    }
    let mut r = Reader {
        k,
        info: &info,
        shareable,
        at_dom,
        bound: vec![None; n],
        vars: vec![Vec::new(); k.vars.len()],
        log: Vec::new(),
        depth: 0,
        next_id: 0,
        nodes: 0,
        cap,
        shared_lets: 0,
    };
    let t = r.conv(k.body)?;
    Ok((t, r.shared_lets))
}

/// Reachable nodes, children before parents.
pub(crate) fn post_order(k: &Kernel) -> Vec<ExprId> {
    let mut seen = vec![false; k.exprs.len()];
    let mut out = Vec::new();
    let mut stack = vec![(k.body, false)];
    while let Some((e, done)) = stack.pop() {
        if done {
            out.push(e);
            continue;
        }
        if std::mem::replace(&mut seen[e.index()], true) {
            continue;
        }
        stack.push((e, true));
        let mut cs = Vec::new();
        k.expr(e).for_each_child(|c| cs.push(c));
        for c in cs.into_iter().rev() {
            if !seen[c.index()] {
                stack.push((c, false));
            }
        }
    }
    out
}

/// The immediate dominator of every reachable node but the root (Cooper, Harvey and Kennedy on a DAG).
fn dominators(k: &Kernel, post: &[ExprId], preds: &[Vec<ExprId>]) -> Vec<Option<ExprId>> {
    let n = k.exprs.len();
    let mut rpo = vec![u32::MAX; n];
    for (i, e) in post.iter().rev().enumerate() {
        rpo[e.index()] = i as u32;
    }
    let mut idom: Vec<Option<ExprId>> = vec![None; n];
    let root = k.body;
    let intersect = |idom: &[Option<ExprId>], mut a: ExprId, mut b: ExprId| {
        while a != b {
            while rpo[a.index()] > rpo[b.index()] {
                a = idom[a.index()].expect("a processed node has a dominator");
            }
            while rpo[b.index()] > rpo[a.index()] {
                b = idom[b.index()].expect("a processed node has a dominator");
            }
        }
        a
    };
    for &e in post.iter().rev() {
        if e == root {
            continue;
        }
        let mut d: Option<ExprId> = None;
        for &p in &preds[e.index()] {
            // The root is its own dominator for this purpose.
            let p_ok = p == root || idom[p.index()].is_some();
            if !p_ok {
                continue;
            }
            d = Some(match d {
                None => p,
                Some(d) => intersect(&idom, d, p),
            });
        }
        idom[e.index()] = d;
    }
    idom
}

/// A copy of `k` with equal nodes merged (loops and effects excepted), for [`Sharing::Cse`].
fn hash_cons(k: &Kernel) -> Kernel {
    let mut out = k.declarations_only();
    let mut map = vec![ExprId::default(); k.exprs.len()];
    let mut table: HashMap<String, ExprId> = HashMap::new();
    for e in post_order(k) {
        let node = k.expr(e).map_children(|c| map[c.index()]);
        let unique = matches!(
            node,
            Expr::While { .. }
                | Expr::TokenStart
                | Expr::ScratchLoad { .. }
                | Expr::ScratchStore { .. }
        );
        map[e.index()] = if unique {
            out.add(node)
        } else {
            let key = format!("{node:?}");
            *table.entry(key).or_insert_with(|| out.add(node))
        };
    }
    out.body = map[k.body.index()];
    out
}

/// What a binding in scope stands for.
enum Bound {
    Var(VarId),
    Shared(ExprId),
}

struct Reader<'a> {
    k: &'a Kernel,
    info: &'a KernelInfo,
    shareable: Vec<bool>,
    /// The shared nodes to bind around each node, children before parents.
    at_dom: Vec<Vec<ExprId>>,
    /// Where each shared node is bound now: the level of its first leaf, and its pattern.
    bound: Vec<Option<(u32, Lhs)>>,
    /// The bindings of each variable in scope, innermost last.
    vars: Vec<Vec<(u32, Lhs)>>,
    log: Vec<Bound>,
    /// Scalar binders in scope.
    depth: u32,
    next_id: u32,
    nodes: u64,
    cap: u64,
    shared_lets: u64,
}

impl Reader<'_> {
    fn lhs(&mut self, ty: &Type) -> Lhs {
        match ty {
            Type::Tuple(ts) => Lhs::Tup(ts.iter().map(|t| self.lhs(t)).collect()),
            _ => {
                self.next_id += 1;
                Lhs::One(self.next_id - 1)
            }
        }
    }

    fn use_of(&self, level: u32, lhs: &Lhs) -> Term {
        lhs.vars(self.depth - level - lhs.width())
    }

    fn bind(&mut self, b: Bound, lhs: Lhs) {
        let w = lhs.width();
        match b {
            Bound::Var(v) => self.vars[v.index()].push((self.depth, lhs)),
            Bound::Shared(e) => self.bound[e.index()] = Some((self.depth, lhs)),
        }
        self.log.push(b);
        self.depth += w;
    }

    fn unbind_to(&mut self, mark: usize) {
        while self.log.len() > mark {
            let level = match self.log.pop().expect("a binding to undo") {
                Bound::Var(v) => self.vars[v.index()].pop().map(|(l, _)| l),
                Bound::Shared(e) => self.bound[e.index()].take().map(|(l, _)| l),
            };
            self.depth = level.expect("a logged binding is in scope");
        }
    }

    fn conv(&mut self, e: ExprId) -> Result<Term, ConvError> {
        if let Some((level, lhs)) = &self.bound[e.index()] {
            return Ok(self.use_of(*level, lhs));
        }
        if self.at_dom[e.index()].is_empty() {
            return self.node(e);
        }
        let pending = self.at_dom[e.index()].clone();
        let mark = self.log.len();
        let mut lets = Vec::new();
        for n in pending {
            if !self.shareable[n.index()] {
                continue;
            }
            let inner = self.log.len();
            match self.conv(n) {
                Ok(value) => {
                    let lhs = self.lhs(self.info.ty(n));
                    self.bind(Bound::Shared(n), lhs.clone());
                    lets.push((lhs, value));
                    self.shared_lets += 1;
                }
                Err(ConvError::Unbound) => {
                    self.unbind_to(inner);
                    self.shareable[n.index()] = false;
                }
                Err(e) => return Err(e),
            }
        }
        let body = self.node(e);
        self.unbind_to(mark);
        let mut body = body?;
        for (lhs, value) in lets.into_iter().rev() {
            body = Term::Let(lhs, Box::new(value), Box::new(body));
        }
        Ok(body)
    }

    fn node(&mut self, e: ExprId) -> Result<Term, ConvError> {
        self.nodes += 1;
        if self.nodes > self.cap {
            return Err(ConvError::TooBig(self.cap));
        }
        let k = self.k;
        Ok(match k.expr(e) {
            Expr::Const(l) => Term::C(*l),
            Expr::Var(v) => match self.vars[v.index()].last() {
                Some((level, lhs)) => self.use_of(*level, lhs),
                None => return Err(ConvError::Unbound),
            },
            Expr::Let { var, value, body } => {
                let value = self.conv(*value)?;
                let lhs = self.lhs(&self.info.ty(e_value(k, e)).clone());
                let mark = self.log.len();
                self.bind(Bound::Var(*var), lhs.clone());
                let body = self.conv(*body);
                self.unbind_to(mark);
                Term::Let(lhs, Box::new(value), Box::new(body?))
            }
            Expr::While {
                state,
                init,
                cond,
                body,
            } => {
                let init_t = self.conv(*init)?;
                let lhs = self.lhs(&self.info.ty(*init).clone());
                let mark = self.log.len();
                self.bind(Bound::Var(*state), lhs.clone());
                let c = self.conv(*cond);
                let b = c.and_then(|c| Ok((c, self.conv(*body)?)));
                self.unbind_to(mark);
                let (c, b) = b?;
                Term::While(lhs, Box::new(init_t), Box::new(c), Box::new(b))
            }
            Expr::Tuple(xs) => {
                Term::Tup(xs.iter().map(|x| self.conv(*x)).collect::<Result<_, _>>()?)
            }
            // A projection of a tuple of variables (a tuple variable's use) is its component, as
            // Accelerate's conversion of a pattern match on a variable gives the component's variables.
            Expr::Proj { tuple, index } => match self.conv(*tuple)? {
                Term::Tup(mut xs)
                    if (*index as usize) < xs.len()
                        && xs
                            .iter()
                            .enumerate()
                            .all(|(j, x)| j == *index as usize || x.cheap()) =>
                {
                    xs.swap_remove(*index as usize)
                }
                t => Term::Proj(Box::new(t), *index),
            },
            Expr::Cond { cond, then, els } => Term::Cond(
                Box::new(self.conv(*cond)?),
                Box::new(self.conv(*then)?),
                Box::new(self.conv(*els)?),
            ),
            other => {
                let mut xs = Vec::new();
                let mut err = None;
                other.for_each_child(|c| {
                    if err.is_none() {
                        match self.conv(c) {
                            Ok(t) => xs.push(t),
                            Err(e) => err = Some(e),
                        }
                    }
                });
                if let Some(e) = err {
                    return Err(e);
                }
                Term::Op(Box::new(other.clone()), xs)
            }
        })
    }
}

fn e_value(k: &Kernel, e: ExprId) -> ExprId {
    match k.expr(e) {
        Expr::Let { value, .. } => *value,
        _ => unreachable!("called on a let"),
    }
}

/// Writes a term back as a kernel with `src`'s declarations: a tree, one variable per binder, a use of a
/// scalar binder as its variable's projection path.
pub(crate) fn to_kernel(src: &Kernel, t: &Term) -> Kernel {
    let mut k = Kernel::new(src.name.clone(), src.grid);
    k.params = src.params.clone();
    k.inputs = src.inputs.clone();
    k.outputs = src.outputs.clone();
    k.scratch = src.scratch;
    k.span = src.span;
    let mut w = Writer { k, env: Vec::new() };
    let body = w.out(t);
    w.k.body = body;
    w.k
}

struct Writer {
    k: Kernel,
    /// Per scalar binder in scope, outermost first: its variable and the projections to its leaf.
    env: Vec<(VarId, Vec<u32>)>,
}

impl Writer {
    fn push(&mut self, var: VarId, l: &Lhs, path: &mut Vec<u32>) {
        match l {
            Lhs::One(_) => self.env.push((var, path.clone())),
            Lhs::Tup(ls) => {
                for (i, l) in ls.iter().enumerate() {
                    path.push(i as u32);
                    self.push(var, l, path);
                    path.pop();
                }
            }
        }
    }

    fn bind(&mut self, l: &Lhs) -> VarId {
        let var = self.k.add_var("a");
        self.push(var, l, &mut Vec::new());
        var
    }

    fn unbind(&mut self, l: &Lhs) {
        let n = self.env.len() - l.width() as usize;
        self.env.truncate(n);
    }

    fn out(&mut self, t: &Term) -> ExprId {
        match t {
            Term::V(i) => {
                let (var, path) = self.env[self.env.len() - 1 - *i as usize].clone();
                let mut e = self.k.add(Expr::Var(var));
                for index in path {
                    e = self.k.add(Expr::Proj { tuple: e, index });
                }
                e
            }
            Term::C(l) => self.k.add(Expr::Const(*l)),
            Term::Let(l, a, b) => {
                let value = self.out(a);
                let var = self.bind(l);
                let body = self.out(b);
                self.unbind(l);
                self.k.add(Expr::Let { var, value, body })
            }
            Term::Tup(xs) => {
                let xs = xs.iter().map(|x| self.out(x)).collect();
                self.k.add(Expr::Tuple(xs))
            }
            Term::Proj(a, index) => {
                let tuple = self.out(a);
                self.k.add(Expr::Proj {
                    tuple,
                    index: *index,
                })
            }
            Term::Cond(a, b, c) => {
                let cond = self.out(a);
                let then = self.out(b);
                let els = self.out(c);
                self.k.add(Expr::Cond { cond, then, els })
            }
            Term::While(l, a, b, c) => {
                let init = self.out(a);
                let state = self.bind(l);
                let cond = self.out(b);
                let body = self.out(c);
                self.unbind(l);
                self.k.add(Expr::While {
                    state,
                    init,
                    cond,
                    body,
                })
            }
            Term::Op(e, xs) => {
                let ids: Vec<ExprId> = xs.iter().map(|x| self.out(x)).collect();
                let mut it = ids.into_iter();
                let node = e.map_children(|_| it.next().expect("one operand per child"));
                self.k.add(node)
            }
        }
    }
}
