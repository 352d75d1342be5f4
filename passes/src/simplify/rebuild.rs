//! One simplifier round: a single rebuild of a kernel into a fresh arena, applying every rule on the way.
//!
//! The rebuild is memoised per input node, which is sound because binders are unique (see `scope`): a
//! variable has one meaning for the whole round. Every node is built through [`Round::mk`], which types it,
//! records what it contains and hash-conses it, so common subexpressions are merged as they appear. Rules
//! look only at the operands just built, so a round costs O(nodes) hash-map operations.
//!
//! What no rule does, to keep the meaning of every program exact:
//! - merge or share a node whose type holds a vector or a token, or a `vec_index` / `scratch_load`: the
//!   linearity that in-place vectors and the global stack rely on counts uses, and sharing would hide one;
//! - drop, duplicate or move a `while` (it may exhaust its fuel: removing it would remove that error), a
//!   `scratch_store` or a `scratch_load` (the scratch buffer is real memory, shared by the invocations of a
//!   sequential run; a load out of range is an error);
//! - move a vector or scratch operation, which could put a read after the write that consumes its vector.

use super::analysis::Analysis;
use super::fold::{fold_bitcast, fold_cast, fold_prim};
use super::types::{TyId, Types};
use super::{empty_like, RuleCounts};
use lalo_ir::{Expr, ExprId, Kernel, Literal, PrimOp, Scalar, Span, VarId};
use std::collections::HashMap;
use std::hash::{Hash, Hasher};
use std::rc::Rc;

/// The node contains a `while`.
const HAS_WHILE: u8 = 1;
/// The node contains a `scratch_load` or `scratch_store`.
const HAS_MEMORY: u8 = 2;
/// The node contains a `vec_fill`, `vec_index` or `vec_write`.
const HAS_VEC_OP: u8 = 4;

/// What a variable of the input stands for in the output.
#[derive(Clone, Debug)]
enum Meaning {
    /// Not bound yet (only in ill-scoped input): kept as is.
    Unbound,
    /// A variable of the output; each use gets its own `Var` node unless the type may be shared.
    Var(VarId),
    /// This node, inlined.
    Node(ExprId),
    /// A tuple whose components stand for these (a `let` of a tuple, split).
    Tuple(Rc<[Meaning]>),
}

/// The body of a `let` being rebuilt: an input node, or a projection of one pushed into the `let`.
#[derive(Clone, Copy, Debug)]
enum Body {
    Node(ExprId),
    Proj(ExprId, u32),
}

/// A loop being rebuilt: where lets floated out of its condition and body go.
struct Frame {
    /// Value of `Round::arms` when the loop was entered; a let under a deeper `if` stays put.
    arms: u32,
    /// Floated `let`s, outermost first.
    floats: Vec<(VarId, ExprId)>,
}

/// Hash-consing key: an expression compared and hashed structurally (its operands are already unique).
struct NodeKey(Expr);

impl PartialEq for NodeKey {
    fn eq(&self, other: &Self) -> bool {
        self.0 == other.0
    }
}

impl Eq for NodeKey {}

impl Hash for NodeKey {
    fn hash<H: Hasher>(&self, h: &mut H) {
        std::mem::discriminant(&self.0).hash(h);
        match &self.0 {
            Expr::Const(l) => l.hash(h),
            Expr::Var(v) | Expr::Let { var: v, .. } | Expr::While { state: v, .. } => v.hash(h),
            Expr::Proj { index, .. } => index.hash(h),
            Expr::Prim { op, .. } => op.hash(h),
            Expr::Cast { to, .. }
            | Expr::Bitcast { to, .. }
            | Expr::ScratchLoad { elem: to, .. } => to.hash(h),
            Expr::Load { buffer, .. } => buffer.hash(h),
            Expr::Param(i) => i.hash(h),
            Expr::GlobalId(a) | Expr::GridSize(a) => a.hash(h),
            Expr::Len(b) => b.hash(h),
            Expr::VecFill { len, .. } => len.hash(h),
            _ => {}
        }
        self.0.for_each_child(|c| c.hash(h));
    }
}

/// The state of one round.
pub(crate) struct Round<'a> {
    old: &'a Kernel,
    an: &'a Analysis,
    out: Kernel,
    types: Types,
    /// Per output node: its type, what it contains, and the deepest loop level of the variables it mentions.
    ty: Vec<TyId>,
    flags: Vec<u8>,
    level: Vec<u32>,
    cons: HashMap<NodeKey, ExprId>,
    memo: Vec<Option<ExprId>>,
    /// Per variable (input and output share ids; split lets add variables).
    meaning: Vec<Meaning>,
    var_ty: Vec<Option<TyId>>,
    /// Number of loops around the variable's binder (a loop's state counts its own loop).
    var_level: Vec<u32>,
    loops: Vec<Frame>,
    /// Number of `if` arms around the node being built.
    arms: u32,
    /// Span given to the nodes being built: that of the input node they come from.
    span: Span,
    counts: RuleCounts,
}

impl<'a> Round<'a> {
    /// Rebuilds `old` (whose binders are unique) with every rule applied once.
    pub(crate) fn run(old: &'a Kernel, an: &'a Analysis) -> (Kernel, RuleCounts) {
        let nvars = old.vars.len();
        let mut r = Round {
            old,
            an,
            out: empty_like(old),
            types: Types::new(),
            ty: Vec::with_capacity(an.reachable),
            flags: Vec::with_capacity(an.reachable),
            level: Vec::with_capacity(an.reachable),
            cons: HashMap::with_capacity(an.reachable),
            memo: vec![None; old.exprs.len()],
            meaning: vec![Meaning::Unbound; nvars],
            var_ty: vec![None; nvars],
            var_level: vec![0; nvars],
            loops: Vec::new(),
            arms: 0,
            span: Span::default(),
            counts: RuleCounts::default(),
        };
        r.out.body = r.go(old.body);
        (r.out, r.counts)
    }

    // ---- building nodes ----

    /// Adds `e` to the output (or finds the identical node already there), with its type and flags.
    fn mk(&mut self, e: Expr) -> ExprId {
        let ty = self.type_of(&e);
        let mut flags = match e {
            Expr::While { .. } => HAS_WHILE,
            Expr::ScratchLoad { .. } | Expr::ScratchStore { .. } => HAS_MEMORY,
            Expr::VecFill { .. } | Expr::VecIndex { .. } | Expr::VecWrite { .. } => HAS_VEC_OP,
            _ => 0,
        };
        let mut level = match e {
            Expr::Var(v) => self.var_level.get(v.index()).copied().unwrap_or(0),
            _ => 0,
        };
        e.for_each_child(|c| {
            flags |= self.flags[c.index()];
            level = level.max(self.level[c.index()]);
        });
        let shareable = !self.types.is_linear(ty)
            && !matches!(e, Expr::VecIndex { .. } | Expr::ScratchLoad { .. });
        let key = NodeKey(e);
        if shareable {
            if let Some(&id) = self.cons.get(&key) {
                self.counts.cse += 1;
                return id;
            }
        }
        let id = self.out.add_spanned(key.0.clone(), self.span);
        self.ty.push(ty);
        self.flags.push(flags);
        self.level.push(level);
        if shareable {
            self.cons.insert(key, id);
        }
        id
    }

    fn konst(&mut self, l: Literal) -> ExprId {
        self.mk(Expr::Const(l))
    }

    fn type_of(&mut self, e: &Expr) -> TyId {
        let t = &mut self.types;
        let ty = &self.ty;
        match e {
            Expr::Const(l) => t.scalar(l.scalar()),
            Expr::Var(v) => match self.var_ty.get(v.index()).copied().flatten() {
                Some(vt) => vt,
                None => t.unknown(),
            },
            Expr::Let { body, .. } => ty[body.index()],
            Expr::Tuple(xs) => {
                let parts = xs.iter().map(|x| ty[x.index()]).collect();
                t.tuple(parts)
            }
            Expr::Proj { tuple, index } => t.component(ty[tuple.index()], *index),
            Expr::Prim { op, args } => match op {
                PrimOp::Eq | PrimOp::Ne | PrimOp::Lt | PrimOp::Le | PrimOp::Gt | PrimOp::Ge => {
                    t.scalar(Scalar::Bool)
                }
                PrimOp::Select => match args.get(1) {
                    Some(a) => ty[a.index()],
                    None => t.unknown(),
                },
                _ => match args.first() {
                    Some(a) => ty[a.index()],
                    None => t.unknown(),
                },
            },
            Expr::Cast { to, .. }
            | Expr::Bitcast { to, .. }
            | Expr::ScratchLoad { elem: to, .. } => t.scalar(*to),
            Expr::Cond { then, .. } => ty[then.index()],
            Expr::While { init, .. } => ty[init.index()],
            Expr::Load { buffer, .. } => match self.old.inputs.get(*buffer as usize) {
                Some(b) => t.scalar(b.elem),
                None => t.unknown(),
            },
            Expr::Param(i) => match self.old.params.get(*i as usize) {
                Some(p) => t.scalar(p.ty),
                None => t.unknown(),
            },
            Expr::GlobalId(_) | Expr::GridSize(_) | Expr::Len(_) => t.scalar(Scalar::U32),
            Expr::VecFill { len, value } => t.vec(ty[value.index()], *len),
            Expr::VecIndex { vec, .. } => t.elem(ty[vec.index()]),
            Expr::VecWrite { vec, .. } => ty[vec.index()],
            Expr::TokenStart | Expr::ScratchStore { .. } => t.token(),
        }
    }

    fn lit(&self, e: ExprId) -> Option<Literal> {
        match self.out.exprs[e] {
            Expr::Const(l) => Some(l),
            _ => None,
        }
    }

    fn scalar(&self, e: ExprId) -> Option<Scalar> {
        self.types.as_scalar(self.ty[e.index()])
    }

    /// Whether evaluating `e` may be skipped: it holds no loop and no scratch access.
    fn droppable(&self, e: ExprId) -> bool {
        self.flags[e.index()] & (HAS_WHILE | HAS_MEMORY) == 0
    }

    /// Whether `e` may be evaluated at another point: droppable, and no vector operation.
    fn movable(&self, e: ExprId) -> bool {
        self.flags[e.index()] & (HAS_WHILE | HAS_MEMORY | HAS_VEC_OP) == 0
    }

    fn new_var(&mut self, name: String) -> VarId {
        let v = self.out.add_var(name);
        self.meaning.push(Meaning::Var(v));
        self.var_ty.push(None);
        self.var_level.push(0);
        v
    }

    fn bind(&mut self, v: VarId, ty: TyId, level: usize, m: Meaning) {
        let i = v.index();
        self.var_ty[i] = Some(ty);
        self.var_level[i] = level as u32;
        self.meaning[i] = m;
    }

    // ---- the walk ----

    fn go(&mut self, e: ExprId) -> ExprId {
        if let Some(r) = self.memo[e.index()] {
            return r;
        }
        let saved = std::mem::replace(&mut self.span, self.old.span(e));
        let r = lalo_ir::stack::with_room(|| self.go_inner(e));
        self.span = saved;
        self.memo[e.index()] = Some(r);
        r
    }

    fn go_inner(&mut self, e: ExprId) -> ExprId {
        let old = self.old;
        match &old.exprs[e] {
            Expr::Var(v) => self.use_var(*v),
            Expr::Let { var, value, body } => self.let_(e, *var, *value, Body::Node(*body)),
            Expr::While {
                state,
                init,
                cond,
                body,
            } => self.while_(*state, *init, *cond, *body),
            Expr::Cond { cond, then, els } => self.cond(*cond, *then, *els),
            Expr::Proj { tuple, index } => self.go_proj(*tuple, *index),
            Expr::Prim { op, args } => {
                let args = args.iter().map(|&a| self.go(a)).collect();
                self.prim(*op, args)
            }
            Expr::Cast { to, arg } => {
                let a = self.go(*arg);
                self.cast(*to, a)
            }
            Expr::Bitcast { to, arg } => {
                let a = self.go(*arg);
                self.bitcast(*to, a)
            }
            other => {
                let node = other.map_children(|c| self.go(c));
                self.mk(node)
            }
        }
    }

    /// Builds `tuple.index`, where `tuple` is a node of the input.
    fn go_proj(&mut self, tuple: ExprId, index: u32) -> ExprId {
        let old = self.old;
        match &old.exprs[tuple] {
            // A component of a split tuple: straight to what it stands for.
            Expr::Var(v) => {
                if let Some(Meaning::Tuple(ms)) = self.meaning.get(v.index()) {
                    if let Some(m) = ms.get(index as usize).cloned() {
                        self.counts.projection += 1;
                        return self.resolve(*v, &m);
                    }
                }
            }
            // `(let x = e; t).i` is `let x = e; t.i`. Only for a `let` reached by this path alone: it is
            // rebuilt here instead of once for all its parents.
            Expr::Let { var, value, body } if self.an.mult[tuple.index()] == 1 => {
                self.counts.projection += 1;
                let saved = std::mem::replace(&mut self.span, old.span(tuple));
                let r = lalo_ir::stack::with_room(|| {
                    self.let_(tuple, *var, *value, Body::Proj(*body, index))
                });
                self.span = saved;
                return r;
            }
            _ => {}
        }
        let t = self.go(tuple);
        self.proj(t, index)
    }

    fn go_body(&mut self, b: Body) -> ExprId {
        match b {
            Body::Node(e) => self.go(e),
            Body::Proj(t, i) => self.go_proj(t, i),
        }
    }

    fn use_var(&mut self, v: VarId) -> ExprId {
        let m = self
            .meaning
            .get(v.index())
            .cloned()
            .unwrap_or(Meaning::Unbound);
        self.resolve(v, &m)
    }

    fn resolve(&mut self, v: VarId, m: &Meaning) -> ExprId {
        match m {
            Meaning::Unbound => self.mk(Expr::Var(v)),
            Meaning::Var(w) => self.mk(Expr::Var(*w)),
            Meaning::Node(n) => *n,
            Meaning::Tuple(ms) => {
                let parts = ms.iter().map(|m| self.resolve(v, m)).collect();
                self.mk(Expr::Tuple(parts))
            }
        }
    }

    /// What a variable bound to `e` can stand for without a `let`: constants, uniforms and other variables.
    fn trivial(&self, e: ExprId) -> Option<Meaning> {
        match self.out.exprs[e] {
            Expr::Var(w) => Some(Meaning::Var(w)),
            Expr::Const(_)
            | Expr::Param(_)
            | Expr::GlobalId(_)
            | Expr::GridSize(_)
            | Expr::Len(_) => Some(Meaning::Node(e)),
            _ => None,
        }
    }

    fn let_(&mut self, e: ExprId, var: VarId, value: ExprId, body: Body) -> ExprId {
        let val = self.go(value);
        let vt = self.ty[val.index()];
        let here = self.loops.len();
        let (uses, mult) = (self.an.uses[var.index()], self.an.mult[e.index()]);
        if let Some(m) = self.trivial(val) {
            self.bind(var, vt, here, m);
            self.counts.inline += 1;
            return self.go_body(body);
        }
        if uses == 0 && self.droppable(val) {
            self.bind(var, vt, here, Meaning::Unbound);
            self.counts.dead_let += 1;
            return self.go_body(body);
        }
        if let Expr::Tuple(parts) = &self.out.exprs[val] {
            return self.split(var, vt, parts.clone(), body);
        }
        if mult == 1 && self.movable(val) && !self.types.is_linear(vt) {
            if let Some(j) = self.float_target(val) {
                self.bind(var, vt, j, Meaning::Var(var));
                self.loops[j].floats.push((var, val));
                self.counts.float += 1;
                return self.go_body(body);
            }
        }
        if uses == 1
            && self.an.use_depth[var.index()] == self.an.depth[e.index()]
            && self.movable(val)
        {
            self.bind(var, vt, here, Meaning::Node(val));
            self.counts.inline += 1;
            return self.go_body(body);
        }
        self.bind(var, vt, here, Meaning::Var(var));
        let b = self.go_body(body);
        if self.out.exprs[b] == Expr::Var(var) {
            // `let x = e; x` is `e`, whatever `e` holds: nothing moves.
            self.counts.inline += 1;
            return val;
        }
        self.mk(Expr::Let {
            var,
            value: val,
            body: b,
        })
    }

    /// `let t = (a, b); body` as `let t_0 = a; let t_1 = b; body`, with `t` standing for `(t_0, t_1)`, so
    /// that `t.1` becomes `t_1`. Trivial components are substituted directly.
    fn split(&mut self, var: VarId, vt: TyId, parts: Vec<ExprId>, body: Body) -> ExprId {
        let here = self.loops.len();
        let mut binds = Vec::new();
        let mut ms = Vec::with_capacity(parts.len());
        for (i, &x) in parts.iter().enumerate() {
            match self.trivial(x) {
                Some(m) => ms.push(m),
                None => {
                    let v = self.new_var(format!("{}_{i}", self.old.var_name(var)));
                    self.bind(v, self.ty[x.index()], here, Meaning::Var(v));
                    ms.push(Meaning::Var(v));
                    binds.push((v, x));
                }
            }
        }
        self.bind(var, vt, here, Meaning::Tuple(ms.into()));
        self.counts.split += 1;
        let mut b = self.go_body(body);
        for (v, x) in binds.into_iter().rev() {
            b = self.mk(Expr::Let {
                var: v,
                value: x,
                body: b,
            });
        }
        b
    }

    /// The outermost loop a `let` of `val` may float out of: `val` mentions no variable bound inside it, and
    /// the `let` is not under an `if` inside it (floating never makes a conditional value unconditional).
    fn float_target(&self, val: ExprId) -> Option<usize> {
        let by_arms = self.loops.iter().position(|f| f.arms == self.arms)?;
        let j = (self.level[val.index()] as usize).max(by_arms);
        (j < self.loops.len()).then_some(j)
    }

    fn while_(&mut self, state: VarId, init: ExprId, cond: ExprId, body: ExprId) -> ExprId {
        let i = self.go(init);
        let inside = self.loops.len() + 1;
        self.bind(state, self.ty[i.index()], inside, Meaning::Var(state));
        self.loops.push(Frame {
            arms: self.arms,
            floats: Vec::new(),
        });
        let c = self.go(cond);
        if self.lit(c) == Some(Literal::Bool(false)) {
            // No iteration: no fuel spent, the body is never evaluated.
            self.loops.pop();
            self.counts.dead_loop += 1;
            return i;
        }
        let b = self.go(body);
        let frame = self.loops.pop().expect("pushed above");
        let mut w = self.mk(Expr::While {
            state,
            init: i,
            cond: c,
            body: b,
        });
        for (v, val) in frame.floats.into_iter().rev() {
            w = self.mk(Expr::Let {
                var: v,
                value: val,
                body: w,
            });
        }
        w
    }

    fn cond(&mut self, cond: ExprId, then: ExprId, els: ExprId) -> ExprId {
        let c = self.go(cond);
        if let Some(Literal::Bool(b)) = self.lit(c) {
            self.counts.branch += 1;
            return self.go(if b { then } else { els });
        }
        self.arms += 1;
        let t = self.go(then);
        let f = self.go(els);
        self.arms -= 1;
        if t == f && self.droppable(c) {
            self.counts.branch += 1;
            return t;
        }
        match (self.lit(t), self.lit(f)) {
            (Some(Literal::Bool(true)), Some(Literal::Bool(false))) => {
                self.counts.branch += 1;
                c
            }
            (Some(Literal::Bool(false)), Some(Literal::Bool(true))) => {
                self.counts.branch += 1;
                self.prim(PrimOp::Not, vec![c])
            }
            _ => self.mk(Expr::Cond {
                cond: c,
                then: t,
                els: f,
            }),
        }
    }

    fn proj(&mut self, t: ExprId, index: u32) -> ExprId {
        if let Expr::Tuple(parts) = &self.out.exprs[t] {
            if let Some(&x) = parts.get(index as usize) {
                let others_droppable = parts
                    .iter()
                    .enumerate()
                    .all(|(i, &p)| i == index as usize || self.droppable(p));
                if others_droppable {
                    self.counts.projection += 1;
                    return x;
                }
            }
        }
        self.mk(Expr::Proj { tuple: t, index })
    }

    fn prim(&mut self, op: PrimOp, args: Vec<ExprId>) -> ExprId {
        let lits: Option<Vec<Literal>> = args.iter().map(|&a| self.lit(a)).collect();
        if let Some(l) = lits.and_then(|ls| fold_prim(op, &ls)) {
            self.counts.fold += 1;
            return self.konst(l);
        }
        if let Some(r) = self.identity(op, &args) {
            self.counts.identity += 1;
            return r;
        }
        self.mk(Expr::Prim { op, args })
    }

    /// Algebraic identities that hold for every input, bit for bit. On floats only the sign-bit operations
    /// qualify: `x + 0.0` is wrong for `-0.0`, `x * 0.0` for infinities and NaN, `x - x` for infinities, and
    /// even `x + -0.0` or `x * 1.0` quiet a signalling NaN, which the interpreter keeps bit for bit.
    fn identity(&mut self, op: PrimOp, args: &[ExprId]) -> Option<ExprId> {
        use PrimOp as P;
        let s = self.scalar(*args.first()?)?;
        let int = s.is_int();
        let logic = int || s == Scalar::Bool;
        let lit = |r: &Self, i: usize| args.get(i).and_then(|&a| r.lit(a));
        let is = |r: &Self, i: usize, k: Kind| lit(r, i).is_some_and(|l| k.matches(l));
        let (a, b) = (args[0], args.get(1).copied().unwrap_or(args[0]));
        let same = args.len() == 2 && a == b && self.droppable(a);
        let zero = Literal::zero(s);
        Some(match op {
            P::Add if int && is(self, 1, Kind::Zero) => a,
            P::Add if int && is(self, 0, Kind::Zero) => b,
            P::Sub if int && is(self, 1, Kind::Zero) => a,
            P::Sub if int && same => self.konst(zero),
            P::Mul if int && is(self, 1, Kind::One) => a,
            P::Mul if int && is(self, 0, Kind::One) => b,
            P::Mul if int && is(self, 1, Kind::Zero) && self.droppable(a) => b,
            P::Mul if int && is(self, 0, Kind::Zero) && self.droppable(b) => a,
            // `x / 0 = x` is the IR's rule, like `x / 1`.
            P::Div if int && (is(self, 1, Kind::One) || is(self, 1, Kind::Zero)) => a,
            // `x % 1`, `x % 0` and `x % -1` are all 0 (`i32::MIN % -1` included).
            P::Rem
                if int
                    && (is(self, 1, Kind::One)
                        || is(self, 1, Kind::Zero)
                        || is(self, 1, Kind::MinusOne))
                    && self.droppable(a) =>
            {
                self.konst(zero)
            }
            P::And | P::Or | P::Min | P::Max if same => a,
            P::And if logic && is(self, 1, Kind::Ones) => a,
            P::And if logic && is(self, 0, Kind::Ones) => b,
            P::And if logic && is(self, 1, Kind::Zero) && self.droppable(a) => b,
            P::And if logic && is(self, 0, Kind::Zero) && self.droppable(b) => a,
            P::Or | P::Xor if logic && is(self, 1, Kind::Zero) => a,
            P::Or | P::Xor if logic && is(self, 0, Kind::Zero) => b,
            P::Or if logic && is(self, 1, Kind::Ones) && self.droppable(a) => b,
            P::Or if logic && is(self, 0, Kind::Ones) && self.droppable(b) => a,
            P::Xor if logic && same => self.konst(zero),
            P::Xor if logic && is(self, 1, Kind::Ones) => self.prim(P::Not, vec![a]),
            P::Xor if logic && is(self, 0, Kind::Ones) => self.prim(P::Not, vec![b]),
            P::Shl | P::Shr
                if int && matches!(lit(self, 1), Some(Literal::U32(n)) if n % 32 == 0) =>
            {
                a
            }
            P::Eq | P::Le | P::Ge if logic && same => self.konst(Literal::Bool(true)),
            P::Ne | P::Lt | P::Gt if logic && same => self.konst(Literal::Bool(false)),
            // `not`, `neg` are involutions on every type (`neg` of a float flips the sign bit).
            P::Not | P::Neg => match &self.out.exprs[a] {
                Expr::Prim { op: inner, args } if *inner == op && args.len() == 1 => args[0],
                _ => return None,
            },
            // `abs` of a `u32` is the value itself.
            P::Abs if s == Scalar::U32 => a,
            P::Abs => match &self.out.exprs[a] {
                Expr::Prim { op: P::Abs, .. } => a,
                // Not for `u32`, where `abs(neg(x))` is `neg(x)`.
                Expr::Prim { op: P::Neg, args } if args.len() == 1 => {
                    let x = args[0];
                    self.prim(P::Abs, vec![x])
                }
                _ => return None,
            },
            P::Select if args.len() == 3 => {
                let (c, x, y) = (args[0], args[1], args[2]);
                match (self.lit(c), self.lit(x), self.lit(y)) {
                    (Some(Literal::Bool(true)), _, _) if self.droppable(y) => x,
                    (Some(Literal::Bool(false)), _, _) if self.droppable(x) => y,
                    _ if x == y && self.droppable(c) => x,
                    (_, Some(Literal::Bool(true)), Some(Literal::Bool(false))) => c,
                    (_, Some(Literal::Bool(false)), Some(Literal::Bool(true))) => {
                        self.prim(P::Not, vec![c])
                    }
                    _ => return None,
                }
            }
            _ => return None,
        })
    }

    fn cast(&mut self, to: Scalar, a: ExprId) -> ExprId {
        if let Some(l) = self.lit(a).map(|l| fold_cast(to, l)) {
            self.counts.fold += 1;
            return self.konst(l);
        }
        if self.scalar(a) == Some(to) {
            self.counts.identity += 1;
            return a;
        }
        self.mk(Expr::Cast { to, arg: a })
    }

    fn bitcast(&mut self, to: Scalar, a: ExprId) -> ExprId {
        if let Some(l) = self.lit(a).and_then(|l| fold_bitcast(to, l)) {
            self.counts.fold += 1;
            return self.konst(l);
        }
        if self.scalar(a) == Some(to) {
            self.counts.identity += 1;
            return a;
        }
        if let Expr::Bitcast { arg, .. } = self.out.exprs[a] {
            // Bits through bits: only the last reinterpretation matters.
            self.counts.identity += 1;
            return self.bitcast(to, arg);
        }
        self.mk(Expr::Bitcast { to, arg: a })
    }
}

/// Literal shapes the identities look for.
#[derive(Clone, Copy)]
enum Kind {
    /// `0`, `0u`, `false`
    Zero,
    /// `1`, `1u`
    One,
    /// `-1i`
    MinusOne,
    /// All bits set: `-1i`, `0xffffffffu`, `true`
    Ones,
}

impl Kind {
    fn matches(self, l: Literal) -> bool {
        matches!(
            (self, l),
            (
                Kind::Zero,
                Literal::I32(0) | Literal::U32(0) | Literal::Bool(false)
            ) | (Kind::One, Literal::I32(1) | Literal::U32(1))
                | (Kind::MinusOne, Literal::I32(-1))
                | (
                    Kind::Ones,
                    Literal::I32(-1) | Literal::U32(u32::MAX) | Literal::Bool(true)
                )
        )
    }
}
