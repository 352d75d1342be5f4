//! Linearity of vector values: may each `vec_write` update its vector in place?
//!
//! A `vec` is a value, so `vec_write(v, i, x)` makes a new vector and `v` stays valid. Lowerings that keep one
//! buffer per vector (global-stack's scratch slabs, vector-locals' in-place updates) can only do so when `v`
//! is never used again: the write *consumes* `v`. This analysis checks that, following the interpreter's
//! evaluation order (operands left to right, a `let`'s value before its body, an `if`'s condition and then
//! one arm, a `while`'s init and then condition and body), and treating the kernel as a tree: a node shared
//! by several parents is evaluated once per parent.
//!
//! # Rules
//!
//! - **Places.** A vector value is held by a *place*: one vec component of a `let` binder or of a `while`
//!   state (`s.1`, `x`, `p.0.1`), or a vec-typed node shared by several parents (evaluating it twice would
//!   give two vectors in one buffer, so its parents share one value). Other vec-typed results (`vec_fill`,
//!   `vec_write`, an unbound `if`) are fresh temporaries, used only by their one parent.
//! - **Aliases.** Binding never copies: `let y = x` makes `y` an alias of `x`; an `if` yields an alias of
//!   whichever arm ran; tuples and projections carry their components' aliases.
//! - **Reads and writes.** `vec_index(v, i)` reads `v` and consumes nothing; `vec_write(v, i, x)` consumes
//!   `v` and every place `v` may alias, after `i` and `x` are evaluated (so `vec_write(v, 0, vec_index(v, 1))`
//!   is linear). Reading, writing or carrying on as loop state a value that was consumed is a violation.
//! - **Paths.** The arms of an `if` are separate paths: a value consumed in one arm may be used in the other.
//!   After the `if`, a value is consumed if either arm consumed it.
//! - **Loops.** A `while` body runs any number of times, so it must not consume a place bound outside the
//!   loop: only its state, which is rebound on each iteration. The state is consumed by its body: writing
//!   `s.1` in the body consumes the init value on the first iteration, and the state the body returns must
//!   not have been consumed (it is the next iteration's `s`) nor alias a place bound outside the loop when
//!   the body consumes that state component. The loop's result is the state after the last condition.
//!
//! Every `vec_write` whose consumed value is used again gets a violation naming that value and the use;
//! [`Linearity::is_in_place`] is false for it, and a backend that keeps such a program must copy there.
//! The analysis is conservative: it may reject a program that could run in place (e.g. a consumed value
//! carried on as loop state but never read again, or a copy the lowering would make anyway), never the
//! converse. Shared scalar nodes are walked again only after a write or a join, so a deeply shared DAG
//! costs time linear in its nodes.

use crate::expr::{Expr, ExprId, VarId};
use crate::module::Kernel;
use crate::span::Span;
use crate::types::Type;
use crate::verify::KernelInfo;
use std::collections::{HashMap, HashSet};
use std::fmt;

/// The result of the analysis: every violation, and which writes may update in place.
#[derive(Clone, Debug, Default)]
pub struct Linearity {
    /// Uses of consumed vector values, in the order the analysis met them.
    pub violations: Vec<Violation>,
    /// `vec_write` nodes whose input is used again, so they must copy.
    copying: HashSet<ExprId>,
}

/// How a vector value is used non-linearly.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ViolationKind {
    /// The value is read, written again or carried on after a `vec_write` consumed it.
    UseAfterWrite,
    /// The value is bound outside a loop and consumed inside it, so it is consumed again on every iteration.
    WrittenInLoop,
}

/// One non-linear use of a vector value.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Violation {
    /// What kind of violation.
    pub kind: ViolationKind,
    /// The value used, as written in the source: `s.1`, `x`, or a description of a shared node.
    pub value: String,
    /// The node that uses the value (a `vec_index`, `vec_write`, or a loop body returning it).
    pub node: ExprId,
    /// Where the use is.
    pub span: Span,
    /// The `vec_write` that consumed the value.
    pub write: ExprId,
    /// Where that write is.
    pub written_at: Span,
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.kind {
            ViolationKind::UseAfterWrite => write!(
                f,
                "vec value `{}` is used after it was written at {}",
                self.value, self.written_at
            ),
            ViolationKind::WrittenInLoop => write!(
                f,
                "vec value `{}` is bound outside a loop but written inside it at {}, once per iteration",
                self.value, self.written_at
            ),
        }
    }
}

impl Linearity {
    /// Analyses a kernel that verified with `info`.
    pub fn analyze(kernel: &Kernel, info: &KernelInfo) -> Linearity {
        let mut a = Analyzer::new(kernel, info);
        a.eval(kernel.body);
        Linearity {
            violations: a.violations,
            copying: a.copying,
        }
    }

    /// Whether every vector value is used linearly.
    pub fn is_linear(&self) -> bool {
        self.violations.is_empty()
    }

    /// Whether `write` (a `vec_write` node) may update its vector in place: its input is not used again.
    pub fn is_in_place(&self, write: ExprId) -> bool {
        !self.copying.contains(&write)
    }
}

/// The number of vec components of a type (a vec is one; tuples count their components').
pub fn vec_leaves(ty: &Type) -> usize {
    match ty {
        Type::Vec { .. } => 1,
        Type::Tuple(ts) => ts.iter().map(vec_leaves).sum(),
        _ => 0,
    }
}

/// The projection path of each vec component of a type, in order (`[]` for a bare vec).
pub fn vec_leaf_paths(ty: &Type) -> Vec<Vec<u32>> {
    fn go(ty: &Type, path: &mut Vec<u32>, out: &mut Vec<Vec<u32>>) {
        match ty {
            Type::Vec { .. } => out.push(path.clone()),
            Type::Tuple(ts) => {
                for (i, t) in ts.iter().enumerate() {
                    path.push(i as u32);
                    go(t, path, out);
                    path.pop();
                }
            }
            _ => {}
        }
    }
    let mut out = Vec::new();
    go(ty, &mut Vec::new(), &mut out);
    out
}

type PlaceId = usize;

/// How a place came to alias another.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Edge {
    /// A `let`, a tuple, an `if` arm or a shared node: the same value.
    Same,
    /// The state of the `while` at this loop depth aliases its init (on the first iteration only).
    State { lp: ExprId, depth: u32 },
    /// The result of an `if` whose arms gave different values, made at `time`: what each arm had
    /// consumed by then is already in the result's own state (it is stale only if its own arm consumed it).
    Join { time: u64 },
}

/// Which write consumed a place, and through which loop's state, if any.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Consumer {
    write: ExprId,
    via: Option<ExprId>,
    /// When, in the analysis's walk: a join ignores what happened before it.
    time: u64,
}

#[derive(Clone, Debug)]
struct Place {
    name: String,
    /// Loop nesting depth where the place is bound.
    depth: u32,
    aliases: Vec<(PlaceId, Edge)>,
}

/// Called on each place a walk reaches, with the loop states crossed and the consumer that counts there.
type Visit<'f> = dyn FnMut(PlaceId, &[(ExprId, u32)], Option<Consumer>) + 'f;

/// The places each vec component of a value may be (empty: a fresh temporary).
type Flow = Vec<Vec<PlaceId>>;

struct Analyzer<'a> {
    k: &'a Kernel,
    info: &'a KernelInfo,
    /// Whether a node's value or any operand involves a vector; other subtrees are skipped.
    touches: Vec<bool>,
    /// Vec-typed nodes with several parents, which hold their value in a place.
    shared: HashSet<ExprId>,
    /// Other nodes with several parents, and the time each was last walked: walking one again before any
    /// write or join would find nothing new, so a deeply shared DAG is walked in linear time.
    walked: HashMap<ExprId, u64>,
    multi: Vec<bool>,
    places: Vec<Place>,
    consumed: Vec<Option<Consumer>>,
    /// Undo log of `consumed` and `bound`, for the arms of an `if`.
    log: Vec<(PlaceId, Option<Consumer>, bool)>,
    bound: Vec<bool>,
    var_places: HashMap<VarId, Vec<PlaceId>>,
    node_places: HashMap<ExprId, Vec<PlaceId>>,
    depth: u32,
    time: u64,
    join_places: HashMap<(ExprId, usize), PlaceId>,
    violations: Vec<Violation>,
    seen: HashSet<(ExprId, ExprId, ViolationKind)>,
    copying: HashSet<ExprId>,
}

impl<'a> Analyzer<'a> {
    fn new(k: &'a Kernel, info: &'a KernelInfo) -> Analyzer<'a> {
        let n = k.exprs.len();
        let order = postorder(k);
        let mut touches = vec![false; n];
        for &e in &order {
            let mut t = info.get(e).is_some_and(Type::contains_vec);
            k.expr(e).for_each_child(|c| t |= touches[c.index()]);
            touches[e.index()] = t;
        }
        let parents = k.use_counts();
        let shared = order
            .iter()
            .copied()
            .filter(|&e| {
                parents[e.index()] > 1
                    && info.get(e).is_some_and(Type::contains_vec)
                    && !is_var_path(k, e)
            })
            .collect();
        let multi = parents.iter().map(|&n| n > 1).collect();
        Analyzer {
            k,
            walked: HashMap::new(),
            multi,
            info,
            touches,
            shared,
            places: Vec::new(),
            consumed: Vec::new(),
            log: Vec::new(),
            bound: Vec::new(),
            var_places: HashMap::new(),
            node_places: HashMap::new(),
            depth: 0,
            time: 0,
            join_places: HashMap::new(),
            violations: Vec::new(),
            seen: HashSet::new(),
            copying: HashSet::new(),
        }
    }

    fn ty(&self, e: ExprId) -> &'a Type {
        self.info.ty(e)
    }

    fn new_places(&mut self, base: &str, ty: &Type) -> Vec<PlaceId> {
        vec_leaf_paths(ty)
            .into_iter()
            .map(|path| {
                let mut name = base.to_string();
                for i in path {
                    name.push_str(&format!(".{i}"));
                }
                self.new_place(name)
            })
            .collect()
    }

    fn new_place(&mut self, name: String) -> PlaceId {
        self.places.push(Place {
            name,
            depth: 0,
            aliases: Vec::new(),
        });
        self.consumed.push(None);
        self.bound.push(false);
        self.places.len() - 1
    }

    fn set_consumed(&mut self, p: PlaceId, c: Option<Consumer>) {
        self.set_state(p, c, self.bound[p]);
    }

    fn set_state(&mut self, p: PlaceId, c: Option<Consumer>, bound: bool) {
        if (self.consumed[p], self.bound[p]) != (c, bound) {
            self.log.push((p, self.consumed[p], self.bound[p]));
            self.consumed[p] = c;
            self.bound[p] = bound;
        }
    }

    /// (Re)binds `places` to `flow` at the current depth: fresh, not consumed.
    fn bind(&mut self, places: &[PlaceId], flow: &Flow, edge: Edge) {
        for (&p, f) in places.iter().zip(flow) {
            self.log.push((p, self.consumed[p], self.bound[p]));
            self.consumed[p] = None;
            self.bound[p] = true;
            self.places[p].depth = self.depth;
            self.places[p].aliases = f.iter().map(|&q| (q, edge)).collect();
        }
    }

    fn undo_to(&mut self, mark: usize) {
        while self.log.len() > mark {
            let (p, c, b) = self.log.pop().expect("log is longer than mark");
            self.consumed[p] = c;
            self.bound[p] = b;
        }
    }

    fn report(&mut self, kind: ViolationKind, value: String, node: ExprId, write: ExprId) {
        self.copying.insert(write);
        if self.seen.insert((node, write, kind)) {
            self.violations.push(Violation {
                kind,
                value,
                node,
                span: self.k.span(node),
                write,
                written_at: self.k.span(write),
            });
        }
    }

    /// Checks that the values `roots` may be are not consumed, for a use at `node`.
    fn check(&mut self, roots: &[PlaceId], node: ExprId) {
        for &root in roots {
            let name = self.places[root].name.clone();
            let mut found = Vec::new();
            self.walk(
                root,
                &mut Vec::new(),
                &mut HashSet::new(),
                &mut |_, _, c| {
                    if let Some(c) = c {
                        found.push(c.write);
                    }
                },
            );
            for w in found {
                self.report(ViolationKind::UseAfterWrite, name.clone(), node, w);
            }
        }
    }

    /// Visits `p` and every place it may alias, with the loops whose state was crossed on the way; places
    /// consumed through a crossed loop's state are exempt (that consumption was of an earlier iteration).
    fn walk(
        &self,
        p: PlaceId,
        crossed: &mut Vec<(ExprId, u32)>,
        visited: &mut HashSet<PlaceId>,
        f: &mut Visit<'_>,
    ) {
        self.walk_from(p, 0, crossed, visited, f)
    }

    fn walk_from(
        &self,
        p: PlaceId,
        since: u64,
        crossed: &mut Vec<(ExprId, u32)>,
        visited: &mut HashSet<PlaceId>,
        f: &mut Visit<'_>,
    ) {
        if !visited.insert(p) {
            return;
        }
        let c = self.consumed[p].filter(|c| {
            c.time >= since && !c.via.is_some_and(|l| crossed.iter().any(|x| x.0 == l))
        });
        f(p, crossed, c);
        for &(q, edge) in &self.places[p].aliases {
            match edge {
                Edge::Same => self.walk_from(q, since, crossed, visited, f),
                Edge::Join { time } => self.walk_from(q, since.max(time), crossed, visited, f),
                Edge::State { lp, depth } => {
                    crossed.push((lp, depth));
                    self.walk_from(q, since, crossed, visited, f);
                    crossed.pop();
                }
            }
        }
    }

    fn tick(&mut self) -> u64 {
        self.time += 1;
        self.time
    }

    /// The first write that consumed a value `roots` may be, if any.
    fn stale(&self, roots: &[PlaceId]) -> Option<Consumer> {
        let mut found = None;
        for &root in roots {
            self.walk(
                root,
                &mut Vec::new(),
                &mut HashSet::new(),
                &mut |_, _, c| {
                    found = found.or(c);
                },
            );
        }
        found
    }

    /// `write` consumes the values `roots` may be.
    fn consume(&mut self, roots: &[PlaceId], write: ExprId) {
        for &root in roots {
            let mut hits = Vec::new();
            let depth = self.depth;
            self.walk(
                root,
                &mut Vec::new(),
                &mut HashSet::new(),
                &mut |q, crossed, c| {
                    // Crossing the state of the loop at depth d means the value is consumed once per entry
                    // of that loop, i.e. at depth d.
                    let eff = crossed.iter().map(|x| x.1).fold(depth, u32::min);
                    let via = crossed.last().map(|x| x.0);
                    hits.push((q, eff, via, c));
                },
            );
            for (q, eff, via, prior) in hits {
                if let Some(prior) = prior {
                    let used = self.places[q].name.clone();
                    self.report(ViolationKind::UseAfterWrite, used, write, prior.write);
                }
                if self.places[q].depth < eff {
                    let outer = self.places[q].name.clone();
                    self.report(ViolationKind::WrittenInLoop, outer, write, write);
                }
                let time = self.tick();
                self.set_consumed(q, Some(Consumer { write, via, time }));
            }
        }
    }

    fn eval(&mut self, e: ExprId) -> Flow {
        crate::stack::with_room(|| self.eval_inner(e))
    }

    fn eval_inner(&mut self, e: ExprId) -> Flow {
        if !self.touches[e.index()] {
            return Vec::new();
        }
        if self.multi[e.index()] && !self.info.get(e).is_some_and(Type::contains_vec) {
            if self.walked.get(&e) == Some(&self.time) {
                return Vec::new();
            }
            self.eval_node(e);
            self.walked.insert(e, self.time);
            return Vec::new();
        }
        if self.shared.contains(&e) {
            if let Some(ps) = self.node_places.get(&e).cloned() {
                if ps.iter().all(|&p| self.bound[p]) {
                    return ps.into_iter().map(|p| vec![p]).collect();
                }
            }
            let flow = self.eval_node(e);
            let ps = match self.node_places.get(&e) {
                Some(ps) => ps.clone(),
                None => {
                    let name = format!("the {} at {}", self.k.expr(e).kind_name(), self.k.span(e));
                    let ps = self.new_places(&name, self.ty(e));
                    self.node_places.insert(e, ps.clone());
                    ps
                }
            };
            self.bind(&ps, &flow, Edge::Same);
            return ps.into_iter().map(|p| vec![p]).collect();
        }
        self.eval_node(e)
    }

    fn eval_node(&mut self, e: ExprId) -> Flow {
        let k = self.k;
        match k.expr(e) {
            Expr::Var(v) => {
                let ps = match self.var_places.get(v) {
                    Some(ps) => ps.clone(),
                    // Unreachable for a verified kernel: every variable is bound before use.
                    None => return vec![Vec::new(); vec_leaves(self.ty(e))],
                };
                ps.into_iter().map(|p| vec![p]).collect()
            }
            Expr::Proj { tuple, index } => {
                let flow = self.eval(*tuple);
                let Type::Tuple(ts) = self.ty(*tuple) else {
                    return Vec::new();
                };
                let start: usize = ts[..*index as usize].iter().map(vec_leaves).sum();
                let len = vec_leaves(&ts[*index as usize]);
                flow.into_iter().skip(start).take(len).collect()
            }
            Expr::Tuple(xs) => xs.iter().flat_map(|&x| self.eval(x)).collect(),
            Expr::Let { var, value, body } => {
                let flow = self.eval(*value);
                if !flow.is_empty() {
                    let ps = self.var_places_for(*var, *value);
                    self.bind(&ps, &flow, Edge::Same);
                }
                self.eval(*body)
            }
            Expr::Cond { cond, then, els } => {
                self.eval(*cond);
                let mark = self.log.len();
                let ft = self.eval(*then);
                let stale_then: Vec<Option<Consumer>> = ft.iter().map(|f| self.stale(f)).collect();
                let mut after_then = HashMap::new();
                for &(p, _, _) in &self.log[mark..] {
                    after_then.insert(p, (self.consumed[p], self.bound[p]));
                }
                self.undo_to(mark);
                let fe = self.eval(*els);
                let stale_else: Vec<Option<Consumer>> = fe.iter().map(|f| self.stale(f)).collect();
                // Join: consumed if consumed on either path, bound if bound on both. The then arm's writes
                // are visible again, so shared nodes must be walked afresh.
                self.tick();
                let mut before = HashMap::new();
                for &(p, c, b) in &self.log[mark..] {
                    before.entry(p).or_insert((c, b));
                }
                // A place the else arm did not change is as the then arm left it, and vice versa.
                let mut then_state: Vec<(PlaceId, (Option<Consumer>, bool))> = before
                    .into_iter()
                    .filter(|(p, _)| !after_then.contains_key(p))
                    .collect();
                then_state.extend(after_then);
                then_state.sort_by_key(|x| x.0);
                for (p, (c, b)) in then_state {
                    let (ec, eb) = (self.consumed[p], self.bound[p]);
                    self.set_state(p, ec.or(c), eb && b);
                }
                let time = self.tick();
                let mut flow = Vec::with_capacity(ft.len());
                for (leaf, (a, b)) in ft.into_iter().zip(fe).enumerate() {
                    if a == b {
                        flow.push(a);
                        continue;
                    }
                    let j = match self.join_places.get(&(e, leaf)) {
                        Some(&j) => j,
                        None => {
                            let name = format!("the if at {}", self.k.span(e));
                            let j = self.new_place(name);
                            self.join_places.insert((e, leaf), j);
                            j
                        }
                    };
                    let mut targets = a;
                    for p in b {
                        if !targets.contains(&p) {
                            targets.push(p);
                        }
                    }
                    self.bind(&[j], &vec![targets], Edge::Join { time });
                    let stale = stale_then[leaf].or(stale_else[leaf]);
                    self.set_consumed(j, stale);
                    flow.push(vec![j]);
                }
                flow
            }
            Expr::While {
                state,
                init,
                cond,
                body,
            } => self.eval_while(e, *state, *init, *cond, *body),
            Expr::VecFill { value, .. } => {
                self.eval(*value);
                vec![Vec::new()]
            }
            Expr::VecIndex { vec, index } => {
                let flow = self.eval(*vec);
                self.eval(*index);
                if let Some(ps) = flow.first() {
                    self.check(&ps.clone(), e);
                }
                Vec::new()
            }
            Expr::VecWrite { vec, index, value } => {
                let flow = self.eval(*vec);
                self.eval(*index);
                self.eval(*value);
                if let Some(ps) = flow.first() {
                    self.consume(&ps.clone(), e);
                }
                vec![Vec::new()]
            }
            other => {
                for c in other.children() {
                    self.eval(c);
                }
                vec![Vec::new(); self.info.get(e).map_or(0, vec_leaves)]
            }
        }
    }

    fn var_places_for(&mut self, var: VarId, value: ExprId) -> Vec<PlaceId> {
        if let Some(ps) = self.var_places.get(&var) {
            return ps.clone();
        }
        let name = self.k.var_name(var).to_string();
        let ps = self.new_places(&name, self.ty(value));
        self.var_places.insert(var, ps.clone());
        ps
    }

    fn eval_while(
        &mut self,
        e: ExprId,
        state: VarId,
        init: ExprId,
        cond: ExprId,
        body: ExprId,
    ) -> Flow {
        let fi = self.eval(init);
        let outer_depth = self.depth;
        let ps = self.var_places_for(state, init);
        self.depth += 1;
        self.bind(
            &ps,
            &fi,
            Edge::State {
                lp: e,
                depth: outer_depth,
            },
        );
        self.eval(cond);
        let after_cond: Vec<Option<Consumer>> = ps.iter().map(|&p| self.consumed[p]).collect();
        let fb = self.eval(body);
        // The body's result is the next iteration's state.
        for (leaf, next) in fb.iter().enumerate() {
            self.check(next, body);
            let Some(c) = self.consumed[ps[leaf]] else {
                continue;
            };
            // The body consumes this state component; if the next state may be a place bound outside the
            // loop, that place is consumed on the next iteration.
            let mut outer = Vec::new();
            for &root in next {
                self.walk(
                    root,
                    &mut Vec::new(),
                    &mut HashSet::new(),
                    &mut |q, crossed, _| {
                        if !crossed.iter().any(|x| x.0 == e) {
                            outer.push(q);
                        }
                    },
                );
            }
            for q in outer {
                if self.places[q].depth <= outer_depth {
                    let name = self.places[q].name.clone();
                    self.report(ViolationKind::WrittenInLoop, name, c.write, c.write);
                }
            }
        }
        self.depth -= 1;
        // After the loop, the state is what the last condition saw.
        for (&p, c) in ps.iter().zip(after_cond) {
            self.set_consumed(p, c);
        }
        self.tick();
        ps.into_iter().map(|p| vec![p]).collect()
    }
}

/// Whether `e` is a variable or a projection chain of one.
fn is_var_path(k: &Kernel, mut e: ExprId) -> bool {
    loop {
        match k.expr(e) {
            Expr::Var(_) => return true,
            Expr::Proj { tuple, .. } => e = *tuple,
            _ => return false,
        }
    }
}

/// The nodes reachable from the body, each after its operands.
pub(crate) fn postorder(k: &Kernel) -> Vec<ExprId> {
    let mut state = vec![0u8; k.exprs.len()];
    let mut out = Vec::new();
    let mut stack = vec![(k.body, false)];
    while let Some((e, done)) = stack.pop() {
        if e.index() >= state.len() {
            continue;
        }
        if done {
            if state[e.index()] == 1 {
                state[e.index()] = 2;
                out.push(e);
            }
            continue;
        }
        if state[e.index()] != 0 {
            continue;
        }
        state[e.index()] = 1;
        stack.push((e, true));
        let mut kids = k.expr(e).children();
        kids.reverse();
        for c in kids {
            if state[c.index()] == 0 {
                stack.push((c, false));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests;
