//! An embedded DSL for writing kernels in Rust.
//!
//! Handles are typed (`Ex<u32>`, `Ex<Vector<u32, 16>>`, `Ex<(f32, u32)>`), so most type errors are Rust
//! compile errors; what Rust's types cannot express (e.g. output types against the body) is left to the
//! verifier. Binders are closures, in the spirit of Accelerate's HOAS `let` and `while`, or, for a `let`
//! whose body is the rest of the code, [`KernelBuilder::bind`], which needs none.
//!
//! # Scopes
//!
//! The kernel body and every closure a binder runs (a `let_` body, a `while_` condition or body, an `if_`
//! arm) is a *scope*. `bind(name, value)` returns the variable at once and records `let name = value`
//! with the scope; when the scope ends (the closure returns, or [`KernelBuilder::finish`]) its recorded
//! lets are wrapped, in the order they were made, around the scope's result. So `let x = b.bind("x", v);
//! rest` builds exactly what `b.let_("x", v, |b, x| rest)` builds, and a later bind nests inside an
//! earlier one. [`KernelBuilder::block`] opens a scope of its own, for an expression whose `let`s are local
//! to it.
//!
//! A handle that uses a variable (bound by `bind` or passed to a closure) is valid only while that
//! variable's scope is open; using it after the scope has ended (say, smuggled out of an `if_` arm
//! through a captured `let mut`) would leave the variable unbound, so the builder panics there rather
//! than produce a kernel the verifier rejects.
//!
//! # Named fields
//!
//! [`fields!`](crate::fields) declares a struct of named handles that stands for a tuple (a loop state,
//! say): [`KernelBuilder::while_fields`] runs a loop over it, [`KernelBuilder::bind_fields`] binds a
//! tuple and names its components, so a body reads `s.node` instead of `b.get::<0, _>(s)`. The IR is the
//! same tuple either way.

mod fields;
mod ops;
mod types;

pub use fields::Fields;
pub use types::{
    Component, DynVector, Ex, Integer, IrType, Logic, Numeric, ScalarType, TupleOf, Vector,
};

use crate::expr::{Expr, ExprId, PrimOp, VarId};
use crate::module::{Grid, Input, Kernel, Output, Param};
use std::marker::PhantomData;

/// The deeper of two dependencies (both on the chain of open scopes).
fn deeper(a: Dep, b: Dep) -> Dep {
    if b.depth > a.depth {
        b
    } else {
        a
    }
}

/// A typed handle to an input buffer.
pub struct Buf<T> {
    index: u32,
    marker: PhantomData<fn() -> T>,
}
impl<T> Clone for Buf<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Buf<T> {}

/// Builds one kernel: declare parameters, inputs and outputs, then [`KernelBuilder::finish`] with a body.
pub struct KernelBuilder {
    kernel: Kernel,
    /// The open scopes, outermost (the kernel body) first.
    scopes: Vec<Scope>,
    /// Per node (by index), the innermost scope whose variables it uses.
    deps: Vec<Dep>,
    /// What each scope ever opened was, by scope id, for messages.
    labels: Vec<ScopeLabel>,
}

/// An open scope: its id and the `let`s [`KernelBuilder::bind`] recorded in it, in order.
struct Scope {
    id: u32,
    lets: Vec<(VarId, ExprId)>,
}

/// A scope by depth (0 the kernel body) and id; a node's dependency is valid while that scope is open.
#[derive(Clone, Copy, PartialEq, Eq)]
struct Dep {
    depth: u32,
    scope: u32,
}

/// The kind of construct that opened a scope, and its binder.
#[derive(Clone, Copy)]
struct ScopeLabel {
    kind: ScopeKind,
    var: Option<VarId>,
}

#[derive(Clone, Copy)]
enum ScopeKind {
    Kernel,
    LetBody,
    WhileCond,
    WhileBody,
    Then,
    Else,
    Block,
}

const ROOT: Dep = Dep { depth: 0, scope: 0 };

impl KernelBuilder {
    /// A builder for a kernel over a grid of `dims` (1 or 2) dimensions.
    pub fn new(name: impl Into<String>, dims: u8) -> KernelBuilder {
        KernelBuilder {
            kernel: Kernel::new(
                name,
                Grid {
                    dims,
                    default: None,
                },
            ),
            scopes: vec![Scope {
                id: ROOT.scope,
                lets: Vec::new(),
            }],
            deps: Vec::new(),
            labels: vec![ScopeLabel {
                kind: ScopeKind::Kernel,
                var: None,
            }],
        }
    }

    /// Sets the grid size used when the user gives none.
    pub fn default_grid(&mut self, width: u32, height: u32) -> &mut Self {
        self.kernel.grid.default = Some((width, height));
        self
    }

    /// Declares a uniform parameter and returns its value.
    pub fn param<T: ScalarType>(&mut self, name: impl Into<String>) -> Ex<T> {
        let index = self.kernel.params.len() as u32;
        self.kernel.params.push(Param {
            name: name.into(),
            ty: T::SCALAR,
        });
        self.node(Expr::Param(index))
    }

    /// Declares a read-only input buffer.
    pub fn input<T: ScalarType>(
        &mut self,
        name: impl Into<String>,
        default_len: Option<u32>,
    ) -> Buf<T> {
        let index = self.kernel.inputs.len() as u32;
        self.kernel.inputs.push(Input {
            name: name.into(),
            elem: T::SCALAR,
            default_len,
            min_len: 0,
        });
        Buf {
            index,
            marker: PhantomData,
        }
    }

    /// Declares that a buffer bound to `buf` has at least `min_len` elements: a fact checked when inputs
    /// are bound, which proves reads in range ([`crate::range`]).
    pub fn require_len<T>(&mut self, buf: Buf<T>, min_len: u32) {
        self.kernel.inputs[buf.index as usize].min_len = min_len;
    }

    /// The number of elements of the buffer bound to `buf`.
    pub fn len<T>(&mut self, buf: Buf<T>) -> Ex<u32> {
        self.node(Expr::Len(buf.index))
    }

    /// Declares the next output buffer.
    pub fn output<T: ScalarType>(&mut self, name: impl Into<String>) -> &mut Self {
        self.kernel.outputs.push(Output {
            name: name.into(),
            elem: T::SCALAR,
        });
        self
    }

    /// Finishes the kernel with `body` as the per-invocation result (not yet verified).
    ///
    /// The kernel body's [`bind`](Self::bind)s are wrapped around `body` here.
    pub fn finish<T>(mut self, body: Ex<T>) -> Kernel {
        assert_eq!(
            self.scopes.len(),
            1,
            "lalo builder: `finish` called inside a binder's closure"
        );
        self.kernel.body = self.close(body.id).0;
        self.kernel
    }

    /// Adds an untyped node, unchecked: the way to build the ill-formed kernels that the verifier and the
    /// backends must reject cleanly (a variable out of its scope, mismatched operands).
    pub fn raw(&mut self, e: Expr) -> ExprId {
        let dep = self.here();
        self.add_with(e, dep)
    }

    /// The kernel built so far (without the `let`s of [`bind`](Self::bind)s whose scope is still open).
    pub fn kernel(&self) -> &Kernel {
        &self.kernel
    }

    fn node<T>(&mut self, e: Expr) -> Ex<T> {
        Ex::from_id(self.add_checked(e))
    }

    /// Adds `e`, whose operands must all be valid here.
    fn add_checked(&mut self, e: Expr) -> ExprId {
        let mut dep = ROOT;
        e.for_each_child(|c| dep = deeper(dep, self.valid(c)));
        self.add_with(e, dep)
    }

    fn add_with(&mut self, e: Expr, dep: Dep) -> ExprId {
        let id = self.kernel.add(e);
        // `Kernel::add` appends, so `deps` stays parallel to the arena.
        debug_assert_eq!(id.index(), self.deps.len());
        self.deps.push(dep);
        id
    }

    /// The dependency of node `e`, which must still be in scope.
    fn valid(&self, e: ExprId) -> Dep {
        // A node made outside this builder (by `Ex::from_id`) depends on nothing the builder knows of.
        let dep = self.deps.get(e.index()).copied().unwrap_or(ROOT);
        let open = self.scopes.get(dep.depth as usize).map(|s| s.id);
        if open != Some(dep.scope) {
            let label = self.labels[dep.scope as usize];
            let name = |v: Option<VarId>| v.map_or("?", |v| self.kernel.var_name(v));
            let place = match label.kind {
                ScopeKind::Kernel => "the kernel body".to_string(),
                ScopeKind::LetBody => format!("the body of `let {}`", name(label.var)),
                ScopeKind::WhileCond => format!("the condition of `while {}`", name(label.var)),
                ScopeKind::WhileBody => format!("the body of `while {}`", name(label.var)),
                ScopeKind::Then => "the then arm of an `if`".to_string(),
                ScopeKind::Else => "the else arm of an `if`".to_string(),
                ScopeKind::Block => "a `block`".to_string(),
            };
            panic!(
                "lalo builder: an expression uses a variable bound in {place} after that scope ended"
            );
        }
        dep
    }

    /// The current scope, as a dependency.
    fn here(&self) -> Dep {
        let depth = self.scopes.len() - 1;
        Dep {
            depth: depth as u32,
            scope: self.scopes[depth].id,
        }
    }

    /// Opens a scope for a binder's closure.
    fn open(&mut self, kind: ScopeKind, var: Option<VarId>) {
        let id = self.labels.len() as u32;
        self.labels.push(ScopeLabel { kind, var });
        self.scopes.push(Scope {
            id,
            lets: Vec::new(),
        });
    }

    /// A use of `var`, bound in the current scope.
    fn var_here<T>(&mut self, var: VarId) -> Ex<T> {
        let dep = self.here();
        Ex::from_id(self.add_with(Expr::Var(var), dep))
    }

    /// Ends the current scope with `result`: wraps its recorded `let`s around it, innermost last. Returns
    /// the wrapped node and its dependency once the scope's variables are bound (by those `let`s or by the
    /// binder that opened the scope).
    fn close(&mut self, result: ExprId) -> (ExprId, Dep) {
        let here = self.here();
        let mut dep = self.valid(result);
        let scope = self.scopes.pop().expect("a scope is open");
        for &(_, value) in &scope.lets {
            // Valid when bound; its scope encloses this one, so it is still open.
            dep = deeper(dep, self.deps[value.index()]);
        }
        if dep == here {
            // Uses of this scope's variables are bound now; what is left may use anything outside it
            // (for the kernel body, nothing).
            dep = match self.scopes.last() {
                Some(s) => Dep {
                    depth: here.depth - 1,
                    scope: s.id,
                },
                None => ROOT,
            };
        }
        let mut body = result;
        for (var, value) in scope.lets.into_iter().rev() {
            body = self.add_with(Expr::Let { var, value, body }, dep);
        }
        (body, dep)
    }

    /// Runs `f` in a new scope and ends it with its result.
    fn scoped<T>(
        &mut self,
        kind: ScopeKind,
        var: Option<VarId>,
        f: impl FnOnce(&mut Self) -> Ex<T>,
    ) -> (ExprId, Dep) {
        self.open(kind, var);
        let r = f(self);
        self.close(r.id)
    }

    /// Adds a binder node: `outer` its operand in the current scope, `bodies` the dependencies of its
    /// closed closure results.
    fn binder<T>(&mut self, e: Expr, outer: ExprId, bodies: &[Dep]) -> Ex<T> {
        let mut dep = self.valid(outer);
        for &d in bodies {
            dep = deeper(dep, d);
        }
        Ex::from_id(self.add_with(e, dep))
    }

    fn prim<T>(&mut self, op: PrimOp, args: &[ExprId]) -> Ex<T> {
        self.node(Expr::Prim {
            op,
            args: args.to_vec(),
        })
    }

    /// A constant.
    pub fn lit<T: ScalarType>(&mut self, v: T) -> Ex<T> {
        self.node(Expr::Const(v.literal()))
    }

    /// `let name = value; body(name)`.
    pub fn let_<T, R>(
        &mut self,
        name: &str,
        value: Ex<T>,
        body: impl FnOnce(&mut Self, Ex<T>) -> Ex<R>,
    ) -> Ex<R> {
        self.valid(value.id);
        let var = self.kernel.add_var(name);
        let (body, dep) = self.scoped(ScopeKind::LetBody, Some(var), |b| {
            let x = b.var_here(var);
            body(b, x)
        });
        self.binder(
            Expr::Let {
                var,
                value: value.id,
                body,
            },
            value.id,
            &[dep],
        )
    }

    /// `let name = value` for the rest of the current scope (closure or kernel body); the variable.
    ///
    /// The `let` encloses everything the scope goes on to build, as if the rest of the scope were the body
    /// of [`let_`](Self::let_); see the module documentation.
    pub fn bind<T>(&mut self, name: &str, value: Ex<T>) -> Ex<T> {
        self.valid(value.id);
        let var = self.kernel.add_var(name);
        self.scopes
            .last_mut()
            .expect("a scope is open")
            .lets
            .push((var, value.id));
        self.var_here(var)
    }

    /// The result of `f` in a scope of its own, like a `{ ... }` block: the `let`s of the binds made in `f`
    /// enclose its result only, not the rest of the current scope.
    pub fn block<T>(&mut self, f: impl FnOnce(&mut Self) -> Ex<T>) -> Ex<T> {
        let (e, _) = self.scoped(ScopeKind::Block, None, f);
        Ex::from_id(e)
    }

    /// Binds the tuple `value` as `name` for the rest of the current scope; its components, by name.
    pub fn bind_fields<S: Fields>(&mut self, name: &str, value: Ex<S::Tuple>) -> S {
        let t = self.bind(name, value);
        S::unpack(self, t)
    }

    /// `while s = init { cond(s) } { body(s) }`, evaluating to the final state.
    pub fn while_<S>(
        &mut self,
        name: &str,
        init: Ex<S>,
        cond: impl FnOnce(&mut Self, Ex<S>) -> Ex<bool>,
        body: impl FnOnce(&mut Self, Ex<S>) -> Ex<S>,
    ) -> Ex<S> {
        self.valid(init.id);
        let state = self.kernel.add_var(name);
        let (c, cdep) = self.scoped(ScopeKind::WhileCond, Some(state), |b| {
            let s = b.var_here(state);
            cond(b, s)
        });
        let (body, bdep) = self.scoped(ScopeKind::WhileBody, Some(state), |b| {
            let s = b.var_here(state);
            body(b, s)
        });
        self.binder(
            Expr::While {
                state,
                init: init.id,
                cond: c,
                body,
            },
            init.id,
            &[cdep, bdep],
        )
    }

    /// [`while_`](Self::while_) over a state of named fields, evaluating to the final state as a tuple.
    ///
    /// `cond` and `body` see the state by name; `body` returns the next state as a tuple (a struct's
    /// [`pack`](Fields::pack), or any tuple expression of the type, e.g. an `if_`).
    ///
    /// The result is one node: bind it (e.g. with [`bind_fields`](Self::bind_fields)) before using more
    /// than one field, or the loop runs once per use.
    pub fn while_fields<S: Fields>(
        &mut self,
        name: &str,
        init: S,
        cond: impl FnOnce(&mut Self, S) -> Ex<bool>,
        body: impl FnOnce(&mut Self, S) -> Ex<S::Tuple>,
    ) -> Ex<S::Tuple> {
        let init = init.pack(self);
        self.while_(
            name,
            init,
            |b, s| {
                let s = S::unpack(b, s);
                cond(b, s)
            },
            |b, s| {
                let s = S::unpack(b, s);
                body(b, s)
            },
        )
    }

    /// `if c { then } else { els }`; only the taken arm is evaluated.
    pub fn if_<T>(
        &mut self,
        c: Ex<bool>,
        then: impl FnOnce(&mut Self) -> Ex<T>,
        els: impl FnOnce(&mut Self) -> Ex<T>,
    ) -> Ex<T> {
        self.valid(c.id);
        let (then, tdep) = self.scoped(ScopeKind::Then, None, then);
        let (els, edep) = self.scoped(ScopeKind::Else, None, els);
        self.binder(
            Expr::Cond {
                cond: c.id,
                then,
                els,
            },
            c.id,
            &[tdep, edep],
        )
    }
}
