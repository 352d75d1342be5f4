//! Which `vec_write`s may update their operand's storage in place, and which nodes contain scratch stores.
//!
//! A conservative, purely structural rule: the old vector must be *fresh*, a value that nothing but this write
//! can ever observe. A node is fresh when it has exactly one parent (so it is evaluated only for that parent, in
//! the same iteration of every enclosing loop) and it makes a new vector (`vec_fill`, `vec_write`, `if`, `while`),
//! or it projects / returns a fresh node out of a single-parent tuple / `let`. Variables are never fresh: a
//! variable may be read again after the write (a later use, or the next iteration of a loop around it). Writes
//! that fail the rule copy the vector first, which is always correct.

use lalo_ir::{Expr, ExprId, Kernel};

/// Per-node facts the emitter needs, indexed by `ExprId::index()`.
pub(crate) struct Facts {
    /// Number of references to the node from reachable nodes (plus one for the body).
    refs: Vec<u32>,
    /// Whether a `scratch_store` is reachable from the node.
    has_store: Vec<bool>,
}

impl Facts {
    /// Computes the facts of `k` in time linear in its size (iteratively: no recursion on deep kernels).
    pub(crate) fn of(k: &Kernel) -> Facts {
        let n = k.exprs.len();
        let mut refs = vec![0u32; n];
        let mut seen = vec![false; n];
        let mut order = Vec::new();
        if k.body.index() < n {
            refs[k.body.index()] = 1;
            // Post-order DFS, so every node comes after its operands.
            let mut stack = vec![(k.body, false)];
            while let Some((e, done)) = stack.pop() {
                if done {
                    order.push(e);
                    continue;
                }
                if std::mem::replace(&mut seen[e.index()], true) {
                    continue;
                }
                stack.push((e, true));
                k.exprs[e].for_each_child(|c| {
                    if c.index() < n {
                        refs[c.index()] += 1;
                        if !seen[c.index()] {
                            stack.push((c, false));
                        }
                    }
                });
            }
        }
        let mut has_store = vec![false; n];
        for e in order {
            let mut any = matches!(k.exprs[e], Expr::ScratchStore { .. });
            k.exprs[e]
                .for_each_child(|c| any |= has_store.get(c.index()).copied().unwrap_or(false));
            has_store[e.index()] = any;
        }
        Facts { refs, has_store }
    }

    /// Whether a `scratch_store` is reachable from `e`.
    pub(crate) fn has_store(&self, e: ExprId) -> bool {
        self.has_store.get(e.index()).copied().unwrap_or(false)
    }

    /// Whether the vector `e` evaluates to is observed only by its single parent (see the module doc).
    pub(crate) fn is_fresh(&self, k: &Kernel, mut e: ExprId) -> bool {
        // Iterative: a chain of projections and lets can be as deep as the kernel.
        loop {
            if self.refs.get(e.index()).copied() != Some(1) {
                return false;
            }
            match &k.exprs[e] {
                Expr::VecFill { .. }
                | Expr::VecWrite { .. }
                | Expr::Cond { .. }
                | Expr::While { .. } => return true,
                Expr::Let { body, .. } => e = *body,
                Expr::Proj { tuple, index } => match &k.exprs[*tuple] {
                    Expr::Tuple(xs) => match xs.get(*index as usize) {
                        Some(&x) if self.refs.get(tuple.index()).copied() == Some(1) => e = x,
                        _ => return false,
                    },
                    // The state slots of a loop (or the result slots of an `if`) are this node's alone when
                    // the loop node has one parent.
                    Expr::While { .. } | Expr::Cond { .. } => e = *tuple,
                    _ => return false,
                },
                _ => return false,
            }
        }
    }
}
