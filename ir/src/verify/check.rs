//! The checker's walk: one visit per node, typing it and collecting its free variables.

use super::rules::{count, prim_type, type_depth};
use super::varset::{union, without, VarSet};
use super::{Stage, VerifyError, MAX_TYPE_DEPTH};
use crate::expr::{Expr, ExprId, VarId};
use crate::module::Kernel;
use crate::types::{Scalar, Type, MAX_VEC_LEN};
use std::collections::HashSet;
use std::rc::Rc;

#[derive(Clone, Copy, PartialEq, Eq)]
enum Visit {
    New,
    Active,
    Done,
}

pub(super) struct Checker<'k> {
    k: &'k Kernel,
    stage: Stage,
    /// Type of each node; `None` where it failed (or was never reached).
    pub(super) types: Vec<Option<Type>>,
    visit: Vec<Visit>,
    /// Free variables of each visited node.
    free: Vec<VarSet>,
    /// One shared singleton set per variable, so that unions of equal sets are pointer comparisons.
    singletons: Vec<Option<VarSet>>,
    /// Type of each variable, from its binder; `None` while unbound or when the bound value failed.
    var_types: Vec<Option<Type>>,
    /// The `let` / `while` nodes enclosing the node being checked, innermost last.
    binders: Vec<ExprId>,
    pub(super) errors: Vec<VerifyError>,
    empty: VarSet,
}

impl<'k> Checker<'k> {
    pub(super) fn new(k: &'k Kernel, stage: Stage) -> Checker<'k> {
        let n = k.exprs.len();
        let empty: VarSet = Rc::from(Vec::new());
        Checker {
            k,
            stage,
            types: vec![None; n],
            visit: vec![Visit::New; n],
            free: vec![empty.clone(); n],
            singletons: vec![None; k.vars.len()],
            var_types: vec![None; k.vars.len()],
            binders: Vec::new(),
            errors: Vec::new(),
            empty,
        }
    }

    // ---- reporting ----

    pub(super) fn kernel_error(&mut self, message: String) {
        self.errors.push(VerifyError {
            kernel: self.k.name.clone(),
            message,
            span: self.k.span,
            node: None,
        });
    }

    /// Reports an error at `e`, in the context of the innermost enclosing binder.
    fn error(&mut self, e: ExprId, message: String) {
        self.error_in(e, self.binders.last().copied(), message)
    }

    fn error_in(&mut self, e: ExprId, binder: Option<ExprId>, message: String) {
        let span = self.k.span(e);
        let message = match binder {
            // Without a span the binder is the only clue to where the node is.
            Some(b) if span.is_unknown() => format!("in `{}`: {message}", self.binder_name(b)),
            _ => message,
        };
        self.errors.push(VerifyError {
            kernel: self.k.name.clone(),
            message,
            span,
            node: Some(e),
        });
    }

    fn var_name(&self, v: VarId) -> String {
        match self.k.vars.get(v) {
            Some(var) => var.name.clone(),
            None => format!("<variable [{}]>", v.index()),
        }
    }

    /// `let x` or `while s`, naming a binder node in messages.
    fn binder_name(&self, b: ExprId) -> String {
        match self.k.exprs.get(b) {
            Some(Expr::Let { var, .. }) => format!("let {}", self.var_name(*var)),
            Some(Expr::While { state, .. }) => format!("while {}", self.var_name(*state)),
            Some(other) => other.kind_name().to_string(),
            None => format!("node [{}]", b.index()),
        }
    }

    // ---- the kernel's interface ----

    pub(super) fn check_interface(&mut self) {
        let k = self.k;
        if !(1..=2).contains(&k.grid.dims) {
            self.kernel_error(format!(
                "the grid has {} dimensions; a kernel's grid is 1D or 2D",
                k.grid.dims
            ));
        }
        if let Some((w, h)) = k.grid.default {
            if w == 0 || h == 0 {
                self.kernel_error(format!("the default grid {w}x{h} is empty"));
            } else if k.grid.dims == 1 && h != 1 {
                self.kernel_error(format!(
                    "the default grid height is {h}, but a 1D grid has height 1"
                ));
            }
        }
        let mut seen = HashSet::new();
        for p in &k.params {
            if !seen.insert(p.name.as_str()) {
                self.kernel_error(format!("parameter `{}` is declared twice", p.name));
            }
        }
        let mut seen = HashSet::new();
        let buffers = k.inputs.iter().map(|i| ("input", &i.name, i.elem));
        let buffers = buffers.chain(k.outputs.iter().map(|o| ("output", &o.name, o.elem)));
        for (what, name, elem) in buffers {
            if !seen.insert(name.as_str()) {
                self.kernel_error(format!("buffer `{name}` is declared twice"));
            }
            if elem == Scalar::Bool {
                self.kernel_error(format!(
                    "{what} `{name}` has element type `bool`; buffers hold i32, u32 or f32"
                ));
            }
        }
        if k.outputs.is_empty() {
            self.kernel_error("the kernel has no outputs; it must write at least one".into());
        }
        if let Some(s) = k.scratch {
            if self.stage == Stage::Source {
                self.kernel_error("lowered-only declaration `scratch` in source program".into());
            }
            if s.elem == Scalar::Bool {
                self.kernel_error(
                    "scratch has element type `bool`; buffers hold i32, u32 or f32".into(),
                );
            }
            if s.per_invocation == 0 {
                self.kernel_error("scratch reserves no elements per invocation".into());
            }
        }
    }

    /// Checks the body's type against the outputs.
    pub(super) fn check_result(&mut self) {
        let k = self.k;
        let Some(body) = self.types[k.body.index()].clone() else {
            return;
        };
        if k.outputs.is_empty() {
            return;
        }
        let expected = match k.outputs.as_slice() {
            [o] => Type::Scalar(o.elem),
            os => Type::Tuple(os.iter().map(|o| Type::Scalar(o.elem)).collect()),
        };
        // Point at the value the body yields, past its `let`s (acyclic: the body typed).
        let mut at = k.body;
        while let Expr::Let { body, .. } = &k.exprs[at] {
            at = *body;
        }
        if body.contains_token() {
            self.error(
                at,
                format!("the result `{body}` contains a `token`; tokens may not reach an output"),
            );
        } else if body != expected {
            let names: Vec<String> = k.outputs.iter().map(|o| format!("`{}`", o.name)).collect();
            self.error(
                at,
                format!(
                    "the body yields `{body}`, but the outputs ({}) need `{expected}`",
                    names.join(", ")
                ),
            );
        }
    }

    // ---- the walk ----

    pub(super) fn visit(&mut self, e: ExprId) -> bool {
        crate::stack::with_room(|| self.visit_inner(e))
    }

    fn visit_inner(&mut self, e: ExprId) -> bool {
        let i = e.index();
        match self.visit[i] {
            Visit::Done => return self.types[i].is_some(),
            Visit::Active => {
                let kind = self.k.exprs[e].kind_name();
                self.error(
                    e,
                    format!("`{kind}` is its own operand: the expression graph has a cycle"),
                );
                return false;
            }
            Visit::New => {}
        }
        self.visit[i] = Visit::Active;
        let ty = self.check(e);
        self.free[i] = self.free_vars(e);
        self.visit[i] = Visit::Done;
        let ok = ty.is_some();
        self.types[i] = ty;
        ok
    }

    /// Visits operand `c` of `parent`, reporting a handle outside the arena at the parent.
    fn operand(&mut self, parent: ExprId, c: ExprId) -> bool {
        let n = self.k.exprs.len();
        if c.index() < n {
            return self.visit(c);
        }
        let kind = self.k.exprs[parent].kind_name();
        self.error(
            parent,
            format!(
                "`{kind}` has operand [{}], but the kernel has {}",
                c.index(),
                count(n, "node")
            ),
        );
        false
    }

    /// Visits operand `c` of binder `b` with `b` as the innermost context.
    fn operand_of_binder(&mut self, b: ExprId, c: ExprId) -> bool {
        self.binders.push(b);
        let ok = self.operand(b, c);
        self.binders.pop();
        ok
    }

    /// Gives `var` the type of `value`, the value of binder `b`.
    fn bind(&mut self, b: ExprId, var: VarId, value: ExprId) -> bool {
        let Some(slot) = self.var_types.get(var.index()) else {
            let kind = self.k.exprs[b].kind_name();
            let n = self.k.vars.len();
            self.error(
                b,
                format!(
                    "`{kind}` binds variable [{}], but the kernel has {}",
                    var.index(),
                    count(n, "variable")
                ),
            );
            return false;
        };
        let Some(t) = self.types.get(value.index()).cloned().flatten() else {
            return true;
        };
        match slot {
            None => self.var_types[var.index()] = Some(t),
            Some(prev) if *prev == t => {}
            Some(prev) => {
                let msg = format!(
                    "`{}` binds a value of type `{t}`, but the same variable is bound to type `{prev}` elsewhere",
                    self.binder_name(b)
                );
                self.error(b, msg);
                return false;
            }
        }
        true
    }

    /// Types node `e` after its operands; `None` when it or an operand is in error.
    fn check(&mut self, e: ExprId) -> Option<Type> {
        let k = self.k;
        let expr = &k.exprs[e];
        let operands_ok = match expr {
            Expr::Let { var, value, body } => {
                let v = self.operand_of_binder(e, *value);
                let b = self.bind(e, *var, *value);
                self.operand_of_binder(e, *body) && v && b
            }
            Expr::While {
                state,
                init,
                cond,
                body,
            } => {
                let i = self.operand_of_binder(e, *init);
                let b = self.bind(e, *state, *init);
                let c = self.operand_of_binder(e, *cond);
                self.operand_of_binder(e, *body) && c && i && b
            }
            _ => {
                let mut ok = true;
                expr.for_each_child(|c| ok &= self.operand(e, c));
                ok
            }
        };
        // Checks that do not depend on the operands' types are made even when an operand failed.
        let structure_ok = self.check_structure(e, expr);
        if !(operands_ok && structure_ok) {
            return None;
        }
        let tys: Vec<Type> = expr
            .children()
            .iter()
            .map(|c| self.types[c.index()].clone())
            .collect::<Option<_>>()?;
        if !self.check_stage(e, expr, &tys) {
            return None;
        }
        self.node_type(e, expr, tys)
    }

    /// Checks of a node's own fields: arity, buffer and parameter indices, vector lengths, variables.
    fn check_structure(&mut self, e: ExprId, expr: &Expr) -> bool {
        let k = self.k;
        let msg = match expr {
            Expr::Prim { op, args } if args.len() != op.arity() => format!(
                "`{}` takes {}, found {}",
                op.name(),
                count(op.arity(), "operand"),
                args.len()
            ),
            Expr::Load { buffer, .. } if *buffer as usize >= k.inputs.len() => format!(
                "buffer read of input #{buffer}, but the kernel declares {}",
                count(k.inputs.len(), "input")
            ),
            Expr::Len(buffer) if *buffer as usize >= k.inputs.len() => format!(
                "`len` of input #{buffer}, but the kernel declares {}",
                count(k.inputs.len(), "input")
            ),
            Expr::Param(p) if *p as usize >= k.params.len() => format!(
                "parameter #{p} does not exist; the kernel declares {}",
                count(k.params.len(), "parameter")
            ),
            Expr::VecFill { len, .. } if !(1..=MAX_VEC_LEN).contains(len) => {
                format!("`vec_fill<{len}>`: a vector holds 1 to {MAX_VEC_LEN} elements")
            }
            Expr::Var(v) if v.index() >= k.vars.len() => format!(
                "variable [{}] does not exist; the kernel has {}",
                v.index(),
                count(k.vars.len(), "variable")
            ),
            _ => return true,
        };
        self.error(e, msg);
        false
    }

    /// The stage's rules on node kinds; `tys` are the operand types.
    fn check_stage(&mut self, e: ExprId, expr: &Expr, tys: &[Type]) -> bool {
        let kind = expr.kind_name();
        let lowered_only = matches!(
            expr,
            Expr::TokenStart | Expr::ScratchLoad { .. } | Expr::ScratchStore { .. }
        );
        let msg = match self.stage {
            Stage::Source if lowered_only => {
                format!("lowered-only node `{kind}` in source program")
            }
            Stage::NoVecs if lowered_only && self.k.scratch.is_none() => {
                format!("`{kind}` needs a `scratch` declaration, and the kernel has none")
            }
            Stage::NoVecs => match (expr, tys) {
                (Expr::VecFill { len, .. }, [Type::Scalar(elem)]) => {
                    format!("vec type `vec<{elem}, {len}>` remains after lowering")
                }
                (Expr::VecFill { .. } | Expr::VecIndex { .. } | Expr::VecWrite { .. }, _) => {
                    format!("`{kind}` remains after lowering")
                }
                _ => return true,
            },
            _ => return true,
        };
        self.error(e, msg);
        false
    }

    /// The type of `e` given its operand types, or `None` after reporting why it has none.
    fn node_type(&mut self, e: ExprId, expr: &Expr, tys: Vec<Type>) -> Option<Type> {
        let k = self.k;
        let msg = match (expr, tys.as_slice()) {
            (Expr::Const(l), _) => return Some(Type::Scalar(l.scalar())),
            // `None`: unbound on some path (reported once per variable) or its bound value failed.
            (Expr::Var(v), _) => return self.var_types[v.index()].clone(),
            (Expr::Let { .. }, [_, body]) => return Some(body.clone()),
            (Expr::While { state, .. }, [init, cond, body]) => {
                let name = self.var_name(*state);
                let mut ok = true;
                if *cond != Type::BOOL {
                    let msg =
                        format!("condition of `while {name}` has type `{cond}`, expected `bool`");
                    self.error(e, msg);
                    ok = false;
                }
                if body != init {
                    let msg =
                        format!("`while {name}`: body yields `{body}` but the state is `{init}`");
                    self.error(e, msg);
                    ok = false;
                }
                return ok.then(|| init.clone());
            }
            (Expr::Tuple(_), _) => {
                let depth = 1 + tys.iter().map(type_depth).max().unwrap_or(0);
                if depth <= MAX_TYPE_DEPTH {
                    return Some(Type::Tuple(tys));
                }
                format!(
                    "tuple nests {depth} levels deep; types nest at most {MAX_TYPE_DEPTH} levels"
                )
            }
            (Expr::Proj { index, .. }, [t]) => match t {
                Type::Tuple(ts) => match ts.get(*index as usize) {
                    Some(c) => return Some(c.clone()),
                    None => format!(
                        "projection `.{index}` is out of range: `{t}` has {}",
                        count(ts.len(), "component")
                    ),
                },
                _ => format!("projection `.{index}` of `{t}`, which is not a tuple"),
            },
            (Expr::Prim { op, .. }, _) => match prim_type(*op, &tys) {
                Ok(t) => return Some(t),
                Err(msg) => msg,
            },
            (Expr::Cast { to, .. }, [t]) => match t {
                Type::Scalar(_) => return Some(Type::Scalar(*to)),
                _ => format!("`cast<{to}>` expects a scalar operand, found `{t}`"),
            },
            (Expr::Bitcast { to, .. }, [t]) => {
                if *to == Scalar::Bool {
                    "`bitcast<bool>`: bitcast converts between i32, u32 and f32 only".into()
                } else if t.as_scalar().is_some_and(Scalar::is_numeric) {
                    return Some(Type::Scalar(*to));
                } else {
                    format!("`bitcast<{to}>` expects an i32, u32 or f32 operand, found `{t}`")
                }
            }
            (Expr::Cond { .. }, [cond, then, els]) => {
                let mut ok = true;
                if *cond != Type::BOOL {
                    let msg = format!("condition of `if` has type `{cond}`, expected `bool`");
                    self.error(e, msg);
                    ok = false;
                }
                if then != els {
                    let msg = format!("arms of `if` have different types: `{then}` and `{els}`");
                    self.error(e, msg);
                    ok = false;
                }
                return ok.then(|| then.clone());
            }
            (Expr::Load { buffer, .. }, [index]) => {
                let input = &k.inputs[*buffer as usize];
                if *index == Type::U32 {
                    return Some(Type::Scalar(input.elem));
                }
                format!(
                    "buffer read `{}[..]` expects a `u32` index, found `{index}`",
                    input.name
                )
            }
            (Expr::Param(p), _) => return Some(Type::Scalar(k.params[*p as usize].ty)),
            (Expr::GlobalId(_) | Expr::GridSize(_) | Expr::Len(_), _) => return Some(Type::U32),
            (Expr::VecFill { len, .. }, [t]) => match t {
                Type::Scalar(elem) => {
                    return Some(Type::Vec {
                        elem: *elem,
                        len: *len,
                    })
                }
                _ => format!("`vec_fill` expects a scalar element, found `{t}`"),
            },
            (Expr::VecIndex { .. }, [v, index]) => {
                let elem = self.expect_vec(e, "vec_index", v);
                let index_ok = self.expect_u32(e, "vec_index", "index", index);
                return elem.filter(|_| index_ok).map(Type::Scalar);
            }
            (Expr::VecWrite { .. }, [v, index, value]) => {
                let elem = self.expect_vec(e, "vec_write", v);
                let index_ok = self.expect_u32(e, "vec_write", "index", index);
                let elem = elem?;
                if *value != Type::Scalar(elem) {
                    let msg = format!(
                        "`vec_write` value has type `{value}`, but the vector holds `{elem}`"
                    );
                    self.error(e, msg);
                    return None;
                }
                return index_ok.then(|| v.clone());
            }
            (Expr::TokenStart, _) => return Some(Type::Token),
            (Expr::ScratchLoad { elem, .. }, [token, offset]) => {
                let mut ok = self.expect_token(e, "scratch_load", token);
                ok &= self.expect_u32(e, "scratch_load", "offset", offset);
                if let Some(s) = k.scratch.filter(|s| s.elem != *elem) {
                    let msg = format!(
                        "`scratch_load<{elem}>` reads `{elem}`, but the scratch buffer holds `{}`",
                        s.elem
                    );
                    self.error(e, msg);
                    ok = false;
                }
                return ok.then_some(Type::Scalar(*elem));
            }
            (Expr::ScratchStore { .. }, [token, offset, value]) => {
                let mut ok = self.expect_token(e, "scratch_store", token);
                ok &= self.expect_u32(e, "scratch_store", "offset", offset);
                match (value, k.scratch) {
                    (Type::Scalar(v), Some(s)) if *v != s.elem => {
                        let msg = format!(
                            "`scratch_store` value has type `{v}`, but the scratch buffer holds `{}`",
                            s.elem
                        );
                        self.error(e, msg);
                        ok = false;
                    }
                    (Type::Scalar(_), _) => {}
                    _ => {
                        let msg =
                            format!("`scratch_store` expects a scalar value, found `{value}`");
                        self.error(e, msg);
                        ok = false;
                    }
                }
                return ok.then_some(Type::Token);
            }
            // Unreachable: `tys` has one type per operand, matching the patterns above.
            _ => format!("malformed `{}` node", expr.kind_name()),
        };
        self.error(e, msg);
        None
    }

    fn expect_vec(&mut self, e: ExprId, op: &str, t: &Type) -> Option<Scalar> {
        if let Type::Vec { elem, .. } = t {
            return Some(*elem);
        }
        self.error(e, format!("`{op}` expects a vector, found `{t}`"));
        None
    }

    fn expect_u32(&mut self, e: ExprId, op: &str, what: &str, t: &Type) -> bool {
        if *t == Type::U32 {
            return true;
        }
        self.error(e, format!("`{op}` expects a `u32` {what}, found `{t}`"));
        false
    }

    fn expect_token(&mut self, e: ExprId, op: &str, t: &Type) -> bool {
        if *t == Type::Token {
            return true;
        }
        self.error(e, format!("`{op}` expects a `token`, found `{t}`"));
        false
    }

    // ---- scoping ----

    /// The free variables of visited node `e`, from those of its operands.
    fn free_vars(&mut self, e: ExprId) -> VarSet {
        let k = self.k;
        let of = |c: ExprId| match self.free.get(c.index()) {
            Some(s) => s.clone(),
            None => self.empty.clone(),
        };
        match &k.exprs[e] {
            Expr::Var(v) => match self.singletons.get_mut(v.index()) {
                Some(slot) => slot.get_or_insert_with(|| Rc::from(vec![*v])).clone(),
                None => self.empty.clone(),
            },
            Expr::Let { var, value, body } => union(&of(*value), &without(&of(*body), *var)),
            Expr::While {
                state,
                init,
                cond,
                body,
            } => union(&of(*init), &without(&union(&of(*cond), &of(*body)), *state)),
            other => {
                let mut acc = self.empty.clone();
                other.for_each_child(|c| acc = union(&acc, &of(c)));
                acc
            }
        }
    }

    /// Reports each variable free in the body as unbound, at one of its out-of-scope uses.
    pub(super) fn report_unbound(&mut self, root: ExprId) {
        let free = self.free[root.index()].clone();
        for &v in free.iter() {
            if let Some((use_, binder)) = self.find_free_use(root, v) {
                let msg = format!("unbound variable `{}`", self.var_name(v));
                self.error_in(use_, binder, msg);
            }
        }
    }

    /// A use of `v` reached from `root` without passing a binder of `v`, and the last binder passed.
    fn find_free_use(&self, root: ExprId, v: VarId) -> Option<(ExprId, Option<ExprId>)> {
        let k = self.k;
        let is_free_in = |c: &ExprId| {
            c.index() < k.exprs.len() && self.free[c.index()].binary_search(&v).is_ok()
        };
        let mut seen = HashSet::new();
        let (mut e, mut binder) = (root, None);
        // Each step goes to an operand where `v` is still free; `seen` guards against cycles.
        while seen.insert(e) {
            let next = match &k.exprs[e] {
                Expr::Var(u) if *u == v => return Some((e, binder)),
                Expr::Let { var, value, .. } if *var == v => [*value].into_iter().find(is_free_in),
                Expr::While { state, init, .. } if *state == v => {
                    [*init].into_iter().find(is_free_in)
                }
                other => other.children().into_iter().find(is_free_in),
            };
            if matches!(k.exprs[e], Expr::Let { .. } | Expr::While { .. }) {
                binder = Some(e);
            }
            e = next?;
        }
        None
    }
}
