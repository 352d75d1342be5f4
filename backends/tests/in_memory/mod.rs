//! Kernels as passes leave them in memory, shared by the WGSL and GPU tests: one variable bound at several
//! binders (siblings, or the same variable again inside its own scope) and nodes shared between those
//! binders, which a kernel parsed from text never has.

use lalo_ir::verify::{verify_kernel, KernelInfo, Stage, VerifyOptions};
use lalo_ir::{Expr, ExprId, Kernel, VarId};
use std::collections::HashMap;

/// Sibling binders: `t2` and `t` are siblings, and so are the loop states `s2` and `s`, of one type each.
/// Merged by [`rebound`], the two `let`s and the two loops share one variable and then the nodes
/// `t`, `s.1` and `add(s.1, 1u)`, which mean different values under each binder.
pub const REBOUND: &str = "
kernel rebound dims(1) grid(64) {
  input w: [u32; 64];
  output a: u32;
  output b: u32;
  let x = global_id.x;
  let p = { let t = add(x, 1u); mul(t, 3u) };
  let q = { let t2 = add(x, 2u); xor(t2, w[t2]) };
  let r1 = while s = (x, 0u) { lt(s.1, 4u) } do { (add(mul(s.0, 3u), s.1), add(s.1, 1u)) };
  let r2 = while s2 = (p, 0u) { lt(s2.1, rem(x, 7u)) } do { (xor(s2.0, add(s2.1, q)), add(s2.1, 1u)) };
  (add(r1.0, r2.0), add(r2.1, q))
}";

/// [`REBOUND`] computed in plain Rust for invocation `x` with input buffer `w`: outputs `(a, b)`.
pub fn rebound_model(x: u32, w: &[u32]) -> (u32, u32) {
    let p = (x + 1).wrapping_mul(3);
    let q = (x + 2) ^ w.get(x as usize + 2).copied().unwrap_or(0);
    let mut s = (x, 0u32);
    while s.1 < 4 {
        s = (s.0.wrapping_mul(3).wrapping_add(s.1), s.1 + 1);
    }
    let r1 = s;
    let mut s = (p, 0u32);
    while s.1 < x % 7 {
        s = (s.0 ^ s.1.wrapping_add(q), s.1 + 1);
    }
    (r1.0.wrapping_add(s.0), s.1.wrapping_add(q))
}

/// Shadowing: merged by [`shadowed`], `y2` becomes `y` bound again inside the scope of `y`, and `z2`
/// becomes the very node `z`, which means `y + 1` outside the inner binder and `y2 + 1` inside it.
pub const SHADOWED: &str = "
kernel shadowed dims(1) grid(64) {
  output a: u32;
  let y = mul(global_id.x, 3u);
  let z = add(y, 1u);
  let y2 = add(y, 5u);
  let z2 = add(y2, 1u);
  add(mul(z, 100u), z2)
}";

/// [`SHADOWED`] computed in plain Rust for invocation `x`.
pub fn shadowed_model(x: u32) -> u32 {
    let y = x * 3;
    (y + 1) * 100 + (y + 5 + 1)
}

/// [`REBOUND`] with its sibling binders merged and its equal binder-free nodes shared.
pub fn rebound() -> Kernel {
    canonical_sharing(&merge_vars(
        &parse_one(REBOUND),
        &[("t2", "t"), ("s2", "s")],
    ))
}

/// [`SHADOWED`] with `y2` merged into `y` and its equal binder-free nodes shared.
pub fn shadowed() -> Kernel {
    canonical_sharing(&merge_vars(&parse_one(SHADOWED), &[("y2", "y")]))
}

fn parse_one(src: &str) -> Kernel {
    lalo_ir::text::parse_module(src)
        .unwrap_or_else(|e| panic!("{}", e.render("<test>", src)))
        .kernels
        .remove(0)
}

/// `k` with every binder and use of the variable named `from` turned into the variable named `to`, for
/// each pair. The caller makes sure no use is captured by the other binder.
pub fn merge_vars(k: &Kernel, pairs: &[(&str, &str)]) -> Kernel {
    let by_name = |name: &str| -> VarId {
        k.vars
            .iter()
            .find(|(_, v)| v.name == name)
            .map(|(id, _)| id)
            .unwrap_or_else(|| panic!("no variable `{name}`"))
    };
    let map: HashMap<VarId, VarId> = pairs
        .iter()
        .map(|&(from, to)| (by_name(from), by_name(to)))
        .collect();
    let to = |v: &mut VarId| *v = map.get(v).copied().unwrap_or(*v);
    let mut out = k.clone();
    let ids: Vec<ExprId> = out.exprs.iter().map(|(id, _)| id).collect();
    for id in ids {
        match &mut out.exprs[id] {
            Expr::Var(v) | Expr::Let { var: v, .. } | Expr::While { state: v, .. } => to(v),
            _ => {}
        }
    }
    out
}

/// `k` with the sharing that printing and CSE agree on: binder-free scalar nodes are shared exactly when
/// they are structurally equal (variables included); a node with a binder inside gets one copy per
/// parent, as the printer writes it (binding the same variables in every copy, unlike the printer); and
/// so does a node with a vector or a token in its type: a shared vector is a single place for
/// [`lalo_ir::linearity`] (which changes where writes may update in place), and a shared token forks its
/// chain of effects.
pub fn canonical_sharing(k: &Kernel) -> Kernel {
    let info = verify_kernel(
        k,
        &VerifyOptions {
            stage: Stage::Lowered,
        },
    )
    .unwrap_or_else(|e| panic!("kernel `{}` does not verify: {e:?}", k.name));
    let mut c = Canon {
        k,
        info: &info,
        out: k.clone(),
        binder_inside: HashMap::new(),
        table: HashMap::new(),
    };
    let body = c.rebuild(k.body);
    c.out.body = body;
    c.out
}

struct Canon<'a> {
    k: &'a Kernel,
    info: &'a KernelInfo,
    out: Kernel,
    binder_inside: HashMap<ExprId, bool>,
    /// Binder-free nodes of `out`, by their debug text (`Expr` derives no `Hash`).
    table: HashMap<String, ExprId>,
}

impl Canon<'_> {
    fn has_binder(&mut self, e: ExprId) -> bool {
        if let Some(&b) = self.binder_inside.get(&e) {
            return b;
        }
        let b = lalo_ir::stack::with_room(|| {
            let expr = self.k.expr(e);
            matches!(expr, Expr::Let { .. } | Expr::While { .. })
                || expr.children().into_iter().any(|c| self.has_binder(c))
        });
        self.binder_inside.insert(e, b);
        b
    }

    fn rebuild(&mut self, e: ExprId) -> ExprId {
        lalo_ir::stack::with_room(|| {
            let expr = self.k.expr(e).clone();
            let mut operands = HashMap::new();
            for c in expr.children() {
                let r = self.rebuild(c);
                operands.insert(c, r);
            }
            let rebuilt = expr.map_children(|c| operands[&c]);
            let span = self.k.span(e);
            let ty = self.info.ty(e);
            if self.has_binder(e) || ty.contains_vec() || ty.contains_token() {
                return self.out.add_spanned(rebuilt, span);
            }
            let key = format!("{rebuilt:?}");
            match self.table.get(&key) {
                Some(&id) => id,
                None => {
                    let id = self.out.add_spanned(rebuilt, span);
                    self.table.insert(key, id);
                    id
                }
            }
        })
    }
}

/// How many nodes reachable from the body of `k` have more than one parent.
pub fn shared_nodes(k: &Kernel) -> usize {
    let mut parents: HashMap<ExprId, usize> = HashMap::new();
    for e in k.reachable() {
        for c in k.expr(e).children() {
            *parents.entry(c).or_default() += 1;
        }
    }
    parents.values().filter(|&&n| n > 1).count()
}

/// How many variables of `k` are bound by more than one binder reachable from its body.
pub fn rebound_vars(k: &Kernel) -> usize {
    let mut binders: HashMap<VarId, usize> = HashMap::new();
    for e in k.reachable() {
        if let Expr::Let { var: v, .. } | Expr::While { state: v, .. } = k.expr(e) {
            *binders.entry(*v).or_default() += 1;
        }
    }
    binders.values().filter(|&&n| n > 1).count()
}
