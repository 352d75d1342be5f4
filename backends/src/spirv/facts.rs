//! How many parents each node has: the value of a shared node comes back from the emitter's cache.

use lalo_ir::{ExprId, Kernel};

/// Operand slots that refer to each node reachable from the body (plus one for the body), indexed by
/// `ExprId::index()`.
pub(crate) struct Facts {
    parents: Vec<u32>,
}

impl Facts {
    /// Counts the parents in `k` in time linear in its size (iteratively: no recursion on deep kernels).
    pub(crate) fn of(k: &Kernel) -> Facts {
        let n = k.exprs.len();
        let mut parents = vec![0u32; n];
        let mut seen = vec![false; n];
        if k.body.index() < n {
            parents[k.body.index()] = 1;
            let mut stack = vec![k.body];
            while let Some(e) = stack.pop() {
                if std::mem::replace(&mut seen[e.index()], true) {
                    continue;
                }
                k.exprs[e].for_each_child(|c| {
                    if c.index() < n {
                        parents[c.index()] += 1;
                        stack.push(c);
                    }
                });
            }
        }
        Facts { parents }
    }

    /// Whether several operand slots refer to `e`, so that its value may be reached again from the cache.
    pub(crate) fn is_shared(&self, e: ExprId) -> bool {
        self.parents.get(e.index()).is_some_and(|&n| n > 1)
    }
}
