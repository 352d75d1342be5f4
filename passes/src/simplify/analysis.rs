//! What one simplifier round needs to know about its input before rebuilding it.
//!
//! Counts are over *paths* from the body, not over arena nodes: a node shared by two parents is two uses,
//! because that is what it means to the program (the tree the DAG stands for). Counts saturate at 2, so the
//! analysis is linear however much the DAG shares.

use lalo_ir::{Expr, ExprId, Kernel};

/// Why a kernel cannot be simplified: a node refers to a node the arena does not hold.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(crate) struct DanglingNode {
    /// The missing node's index.
    pub index: usize,
}

/// The nodes reachable from `k.body`, children before parents (a DFS post-order).
pub(crate) fn post_order(k: &Kernel) -> Result<Vec<ExprId>, DanglingNode> {
    let n = k.exprs.len();
    let check = |e: ExprId| {
        if e.index() < n {
            Ok(e)
        } else {
            Err(DanglingNode { index: e.index() })
        }
    };
    let mut seen = vec![false; n];
    let mut order = Vec::new();
    // (node, children pushed): a node is emitted when popped the second time.
    let mut stack = vec![(check(k.body)?, false)];
    while let Some((e, expanded)) = stack.pop() {
        if expanded {
            order.push(e);
            continue;
        }
        if std::mem::replace(&mut seen[e.index()], true) {
            continue;
        }
        stack.push((e, true));
        let mut bad = None;
        k.exprs[e].for_each_child(|c| match check(c) {
            Ok(c) if !seen[c.index()] => stack.push((c, false)),
            Ok(_) => {}
            Err(d) => bad = Some(d),
        });
        if let Some(d) = bad {
            return Err(d);
        }
    }
    Ok(order)
}

/// Path counts and loop depths of a kernel's nodes and variables.
pub(crate) struct Analysis {
    /// Paths from the body to each node, saturating at 2 (0: unreachable).
    pub mult: Vec<u8>,
    /// Number of enclosing `while` conditions and bodies, for nodes with exactly one path.
    pub depth: Vec<u32>,
    /// Occurrences of each variable along all paths, saturating at 2.
    pub uses: Vec<u8>,
    /// For a variable used once, the loop depth of that use.
    pub use_depth: Vec<u32>,
    /// Number of reachable nodes.
    pub reachable: usize,
}

/// Analyses `k`, given its reachable nodes in post-order.
pub(crate) fn analyze(k: &Kernel, order: &[ExprId]) -> Analysis {
    let n = k.exprs.len();
    let mut mult = vec![0u8; n];
    let mut depth = vec![0u32; n];
    let mut uses = vec![0u8; k.vars.len()];
    let mut use_depth = vec![0u32; k.vars.len()];
    mult[k.body.index()] = 1;
    // Reverse post-order visits parents before children.
    for &e in order.iter().rev() {
        let (m, d) = (mult[e.index()], depth[e.index()]);
        let mut edge = |c: ExprId, into_loop: bool| {
            let mc = &mut mult[c.index()];
            *mc = (*mc + m).min(2);
            if m == 1 {
                // Meaningful only if `c` ends with one path, which is then this one.
                depth[c.index()] = d + u32::from(into_loop);
            }
        };
        match &k.exprs[e] {
            Expr::While {
                init, cond, body, ..
            } => {
                edge(*init, false);
                edge(*cond, true);
                edge(*body, true);
            }
            Expr::Var(v) => {
                if let Some(u) = uses.get_mut(v.index()) {
                    *u = (*u + m).min(2);
                    use_depth[v.index()] = d;
                }
            }
            other => other.for_each_child(|c| edge(c, false)),
        }
    }
    Analysis {
        mult,
        depth,
        uses,
        use_depth,
        reachable: order.len(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lalo_ir::{Grid, Literal};

    #[test]
    fn shared_nodes_count_once_per_path() {
        let mut k = Kernel::new("t", Grid::default());
        let v = k.add_var("x");
        let one = k.add(Expr::Const(Literal::U32(1)));
        let use_x = k.add(Expr::Var(v));
        let sum = k.add(Expr::Prim {
            op: lalo_ir::PrimOp::Add,
            args: vec![use_x, use_x],
        });
        k.body = k.add(Expr::Let {
            var: v,
            value: one,
            body: sum,
        });
        let order = post_order(&k).unwrap();
        assert_eq!(order.len(), 4);
        assert_eq!(*order.last().unwrap(), k.body);
        let a = analyze(&k, &order);
        assert_eq!(a.mult[use_x.index()], 2);
        assert_eq!(a.uses[v.index()], 2);
        assert_eq!(a.mult[one.index()], 1);
    }

    #[test]
    fn a_dangling_child_is_reported() {
        let mut k = Kernel::new("t", Grid::default());
        k.body = k.add(Expr::Proj {
            tuple: ExprId::from_index(7),
            index: 0,
        });
        assert_eq!(post_order(&k), Err(DanglingNode { index: 7 }));
    }
}
