//! What a kernel does with its local vectors, read from the source IR: how many reads and writes at which
//! length, how often (loop bodies weighted), and whether the indices walk like a stack's.

use anyhow::{anyhow, Result};
use lalo_ir::verify::{verify_kernel, KernelInfo, VerifyOptions};
use lalo_ir::{Expr, ExprId, Kernel, PrimOp, Scalar, Type, VarId};
use std::collections::{HashMap, HashSet};

/// How much more often a loop's condition and body run than the code around the loop: a nominal trip
/// count (the source does not say; the choice depends only on the ratio between accesses, and every access
/// of the study's kernels sits in the same loop).
pub const LOOP_WEIGHT: f64 = 8.0;

/// How the indices of a vector's accesses move.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Pattern {
    /// A constant, or a loop-carried value plus or minus a constant: the top of a stack.
    Stack,
    /// Anything else (an index read from memory or computed from data).
    Random,
}

impl Pattern {
    /// Both, in the order of tables.
    pub const ALL: [Pattern; 2] = [Pattern::Stack, Pattern::Random];

    /// `stack` or `random`.
    pub fn name(self) -> &'static str {
        match self {
            Pattern::Stack => "stack",
            Pattern::Random => "random",
        }
    }

    /// The pattern called `name`.
    pub fn from_name(name: &str) -> Option<Pattern> {
        Pattern::ALL.into_iter().find(|p| p.name() == name)
    }
}

/// The accesses to vectors of one length and pattern.
#[derive(Clone, Debug, PartialEq)]
pub struct VecAccesses {
    /// Elements per vector.
    pub len: u32,
    /// The element type (of the first such vector met).
    pub elem: Scalar,
    /// How the indices move.
    pub pattern: Pattern,
    /// `vec_index` nodes, each weighted by [`LOOP_WEIGHT`] per enclosing loop.
    pub reads: f64,
    /// `vec_write` nodes, weighted alike.
    pub writes: f64,
}

/// A kernel's vector accesses, grouped by length and pattern; empty when it has no local vectors.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Features {
    /// Whether any node has a vector type (a kernel may build a vector it never indexes).
    pub has_vectors: bool,
    /// The groups, by length then pattern.
    pub groups: Vec<VecAccesses>,
}

impl Features {
    /// Reads `k` (which must verify).
    pub fn of(k: &Kernel) -> Result<Features> {
        let info = verify_kernel(k, &VerifyOptions::default()).map_err(|errors| {
            anyhow!(
                "kernel `{}` does not verify: {}",
                k.name,
                errors.first().map(|e| e.to_string()).unwrap_or_default()
            )
        })?;
        Ok(Walk::new(k, &info).run())
    }

    /// One line: `vec<u32, 14>: 24 reads, 48 writes (stack)`, per group.
    pub fn describe(&self) -> String {
        if self.groups.is_empty() {
            return if self.has_vectors {
                "local vectors, never indexed".into()
            } else {
                "no local vectors".into()
            };
        }
        self.groups
            .iter()
            .map(|g| {
                format!(
                    "vec<{}, {}>: {} reads, {} writes ({})",
                    g.elem,
                    g.len,
                    g.reads,
                    g.writes,
                    g.pattern.name()
                )
            })
            .collect::<Vec<_>>()
            .join("; ")
    }
}

struct Walk<'k> {
    k: &'k Kernel,
    info: &'k KernelInfo,
    /// The value each `let` binds.
    lets: HashMap<VarId, ExprId>,
    /// Loop-state variables.
    states: HashSet<VarId>,
}

impl<'k> Walk<'k> {
    fn new(k: &'k Kernel, info: &'k KernelInfo) -> Walk<'k> {
        let mut lets = HashMap::new();
        let mut states = HashSet::new();
        for e in k.reachable() {
            match k.expr(e) {
                Expr::Let { var, value, .. } => {
                    lets.insert(*var, *value);
                }
                Expr::While { state, .. } => {
                    states.insert(*state);
                }
                _ => {}
            }
        }
        Walk {
            k,
            info,
            lets,
            states,
        }
    }

    fn run(&self) -> Features {
        // The deepest loop nesting each node is reached at (a shared node is evaluated where it is deepest).
        let mut depth: HashMap<ExprId, u32> = HashMap::new();
        let mut todo = vec![(self.k.body, 0u32)];
        while let Some((e, d)) = todo.pop() {
            if depth.get(&e).is_some_and(|&seen| seen >= d) {
                continue;
            }
            depth.insert(e, d);
            match self.k.expr(e) {
                Expr::While {
                    init, cond, body, ..
                } => {
                    todo.push((*init, d));
                    todo.push((*cond, d + 1));
                    todo.push((*body, d + 1));
                }
                other => other.for_each_child(|c| todo.push((c, d))),
            }
        }
        let mut has_vectors = false;
        let mut groups: HashMap<(u32, Pattern), VecAccesses> = HashMap::new();
        let mut nodes: Vec<_> = depth.into_iter().collect();
        nodes.sort_by_key(|(e, _)| e.index());
        for (e, d) in nodes {
            if matches!(self.info.get(e), Some(Type::Vec { .. })) {
                has_vectors = true;
            }
            let (vec, index, write) = match self.k.expr(e) {
                Expr::VecIndex { vec, index } => (*vec, *index, false),
                Expr::VecWrite { vec, index, .. } => (*vec, *index, true),
                _ => continue,
            };
            let Some(&Type::Vec { elem, len }) = self.info.get(vec) else {
                continue;
            };
            let pattern = self.pattern(index);
            let g = groups.entry((len, pattern)).or_insert(VecAccesses {
                len,
                elem,
                pattern,
                reads: 0.0,
                writes: 0.0,
            });
            let w = LOOP_WEIGHT.powi(d as i32);
            if write {
                g.writes += w;
            } else {
                g.reads += w;
            }
        }
        let mut groups: Vec<VecAccesses> = groups.into_values().collect();
        groups.sort_by_key(|g| (g.len, g.pattern));
        Features {
            has_vectors,
            groups,
        }
    }

    /// A constant, or a loop-state component (through `let`s, projections, `+`, `-`, `min` and `max` of
    /// constants, and `select`s whose arms both are), is a stack's index.
    fn pattern(&self, e: ExprId) -> Pattern {
        if self.stack_like(e, 64) {
            Pattern::Stack
        } else {
            Pattern::Random
        }
    }

    fn stack_like(&self, e: ExprId, fuel: u32) -> bool {
        if fuel == 0 {
            return false;
        }
        let next = |e| self.stack_like(e, fuel - 1);
        match self.k.expr(e) {
            Expr::Const(_) => true,
            Expr::Var(v) if self.states.contains(v) => true,
            Expr::Var(v) => self.lets.get(v).is_some_and(|&value| next(value)),
            Expr::Proj { tuple, .. } => next(*tuple),
            Expr::Prim {
                op: PrimOp::Add | PrimOp::Sub | PrimOp::Min | PrimOp::Max,
                args,
            } => match (self.k.expr(args[0]), self.k.expr(args[1])) {
                (_, Expr::Const(_)) => next(args[0]),
                (Expr::Const(_), _) => next(args[1]),
                _ => false,
            },
            Expr::Prim {
                op: PrimOp::Select,
                args,
            } => next(args[1]) && next(args[2]),
            _ => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lalo_ir::text::parse_module;

    fn features(src: &str) -> Features {
        let m = parse_module(src).unwrap();
        Features::of(&m.kernels[0]).unwrap()
    }

    #[test]
    fn a_stack_in_a_loop_is_weighted_and_its_data_index_is_random() {
        let f = features(
            "kernel k dims(1) grid(4) {
               input d: [u32; 8];
               output o: u32;
               let r = while s = (0u, vec_fill<6>(0u)) { lt(s.0, 5u) } do {
                 let top = vec_index(s.1, s.0);
                 (add(s.0, 1u), vec_write(s.1, add(s.0, 1u), add(top, vec_index(s.1, d[top]))))
               };
               vec_index(r.1, 2u)
             }",
        );
        assert!(f.has_vectors);
        assert_eq!(f.groups.len(), 2, "{f:?}");
        let stack = &f.groups[0];
        assert_eq!((stack.len, stack.pattern), (6, Pattern::Stack));
        // one read in the loop (8) and one after it (1); one write in the loop
        assert_eq!((stack.reads, stack.writes), (9.0, 8.0));
        let random = &f.groups[1];
        assert_eq!(random.pattern, Pattern::Random);
        assert_eq!((random.reads, random.writes), (8.0, 0.0));
    }

    #[test]
    fn a_kernel_without_vectors_has_no_groups() {
        let f = features("kernel k dims(1) grid(4) { output o: u32; add(global_id.x, 1u) }");
        assert_eq!(f, Features::default());
        assert_eq!(f.describe(), "no local vectors");
    }
}
