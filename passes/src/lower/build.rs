//! Shared plumbing of the lowerings: a fresh output kernel, operand binding and small node constructors.

use lalo_ir::{Expr, ExprId, Kernel, Literal, PrimOp, Span, VarId};

/// The kernel being built: the source's declarations and variables, and a fresh expression arena.
pub(crate) struct Out {
    pub k: Kernel,
}

impl Out {
    /// A kernel with `src`'s declarations and variables (so `VarId`s carry over) and no expressions.
    pub fn new(src: &Kernel) -> Out {
        Out {
            k: src.declarations_only(),
        }
    }

    pub fn add(&mut self, e: Expr, span: Span) -> ExprId {
        self.k.add_spanned(e, span)
    }

    pub fn lit(&mut self, l: Literal, span: Span) -> ExprId {
        self.add(Expr::Const(l), span)
    }

    pub fn u32(&mut self, v: u32, span: Span) -> ExprId {
        self.lit(Literal::U32(v), span)
    }

    pub fn prim(&mut self, op: PrimOp, args: Vec<ExprId>, span: Span) -> ExprId {
        self.add(Expr::Prim { op, args }, span)
    }

    pub fn proj(&mut self, tuple: ExprId, index: u32, span: Span) -> ExprId {
        self.add(Expr::Proj { tuple, index }, span)
    }

    pub fn cond(&mut self, cond: ExprId, then: ExprId, els: ExprId, span: Span) -> ExprId {
        self.add(Expr::Cond { cond, then, els }, span)
    }

    pub fn vec_index(&mut self, vec: ExprId, index: ExprId, span: Span) -> ExprId {
        self.add(Expr::VecIndex { vec, index }, span)
    }

    pub fn vec_write(&mut self, vec: ExprId, index: ExprId, value: ExprId, span: Span) -> ExprId {
        self.add(Expr::VecWrite { vec, index, value }, span)
    }

    /// An operand that several nodes use: a variable or constant is repeated, anything else is bound.
    pub fn atom(&mut self, value: ExprId, name: &str, span: Span, lets: &mut Lets) -> Atom {
        match self.k.expr(value) {
            Expr::Var(v) => Atom::Var(*v),
            Expr::Const(l) => Atom::Const(*l),
            _ => {
                let var = self.k.add_var(name);
                lets.0.push((var, value, span));
                Atom::Var(var)
            }
        }
    }

    /// A fresh use of an atom.
    pub fn get(&mut self, a: Atom, span: Span) -> ExprId {
        match a {
            Atom::Var(v) => self.add(Expr::Var(v), span),
            Atom::Const(l) => self.lit(l, span),
        }
    }

    /// Wraps `body` in `lets`, the first binding outermost (so they are evaluated in order).
    pub fn wrap(&mut self, lets: Lets, mut body: ExprId) -> ExprId {
        for (var, value, span) in lets.0.into_iter().rev() {
            body = self.add(Expr::Let { var, value, body }, span);
        }
        body
    }
}

/// A value bound once and used many times: a variable or a constant.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Atom {
    Var(VarId),
    Const(Literal),
}

/// Bindings to wrap around an expression, in evaluation order.
#[derive(Default)]
pub(crate) struct Lets(pub Vec<(VarId, ExprId, Span)>);
