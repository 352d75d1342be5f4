//! Tests of the linearity analysis.

use super::*;
use crate::text::parse_module;
use crate::verify::{verify_kernel, VerifyOptions};

/// The violations of a one-kernel program whose body is `body`, as `(value, use line:col, write line:col)`.
fn violations(body: &str) -> Vec<(String, String, String)> {
    let src = format!("kernel k dims(1) grid(4) {{\n  output o: u32;\n{body}\n}}\n");
    let m = parse_module(&src).unwrap_or_else(|e| panic!("{e:?}"));
    let k = &m.kernels[0];
    let info = verify_kernel(k, &VerifyOptions::default()).unwrap_or_else(|e| panic!("{e:?}"));
    let lin = Linearity::analyze(k, &info);
    for v in &lin.violations {
        assert!(!lin.is_in_place(v.write));
    }
    lin.violations
        .iter()
        .map(|v| {
            (
                v.value.clone(),
                v.span.to_string(),
                v.written_at.to_string(),
            )
        })
        .collect()
}

fn linear(body: &str) {
    assert_eq!(violations(body), vec![], "expected linear:\n{body}");
}

fn one(body: &str, value: &str, used: &str, written: &str) {
    let expect = vec![(value.to_string(), used.to_string(), written.to_string())];
    assert_eq!(violations(body), expect, "\n{body}");
}

#[test]
fn reads_before_the_write_are_linear() {
    linear(
        "let v = vec_fill<4>(1u);\nlet a = vec_index(v, 0u);\nvec_index(vec_write(v, 1u, a), 1u)",
    );
    // The write's own operands are evaluated before it consumes `v`.
    linear(
        "let v = vec_fill<4>(1u);\nvec_index(vec_write(v, vec_index(v, 0u), vec_index(v, 1u)), 0u)",
    );
    // A chain of writes, each consuming the last.
    linear("vec_index(vec_write(vec_write(vec_fill<2>(0u), 0u, 1u), 1u, 2u), 1u)");
}

#[test]
fn a_read_after_the_write_is_not() {
    one(
        "let v = vec_fill<4>(0u);\nlet w = vec_write(v, 0u, 1u);\nadd(vec_index(w, 0u), vec_index(v, 1u))",
        "v",
        "5:23",
        "4:9",
    );
    // Operands are evaluated left to right: the write comes first here.
    one(
        "let v = vec_fill<4>(0u);\nadd(vec_index(vec_write(v, 0u, 1u), 0u), vec_index(v, 1u))",
        "v",
        "4:42",
        "4:15",
    );
}

#[test]
fn two_writes_of_one_value_are_not() {
    one(
        "let v = vec_fill<4>(0u);\nadd(vec_index(vec_write(v, 0u, 1u), 0u), vec_index(vec_write(v, 1u, 2u), 1u))",
        "v",
        "4:52",
        "4:15",
    );
}

#[test]
fn aliases_share_their_value() {
    // `w` is `v`: writing `w` consumes `v`.
    one(
        "let v = vec_fill<4>(0u);\nlet w = v;\nlet x = vec_write(w, 0u, 1u);\nvec_index(v, 0u)",
        "v",
        "6:1",
        "5:9",
    );
    // Through a tuple and a projection.
    one(
        "let v = vec_fill<4>(0u);\nlet t = (v, 1u);\nlet x = vec_write(t.0, 0u, 1u);\nvec_index(v, 0u)",
        "v",
        "6:1",
        "5:9",
    );
}

#[test]
fn arms_of_an_if_are_separate_paths() {
    // Written in one arm, passed on in the other: the stack example's push-or-keep.
    linear(
        "let v = vec_fill<4>(0u);\nlet r = if eq(global_id.x, 0u) { vec_write(v, 0u, 1u) } else { v };\nvec_index(vec_write(r, 1u, 2u), 1u)",
    );
    // Read after the if, when one arm consumed it.
    one(
        "let v = vec_fill<4>(0u);\nlet r = if eq(global_id.x, 0u) { vec_write(v, 0u, 1u) } else { v };\nvec_index(v, 1u)",
        "v",
        "5:1",
        "4:34",
    );
}

#[test]
fn a_loop_state_is_consumed_by_its_body() {
    linear(
        "let r = while s = (0u, vec_fill<4>(0u)) { lt(s.0, 4u) } do {\n  (add(s.0, 1u), vec_write(s.1, s.0, vec_index(s.1, 0u)))\n};\nvec_index(r.1, 2u)",
    );
    // The init value is consumed by the loop.
    one(
        "let v = vec_fill<4>(0u);\nlet r = while s = (0u, v) { lt(s.0, 4u) } do { (add(s.0, 1u), vec_write(s.1, 0u, 1u)) };\nadd(vec_index(r.1, 0u), vec_index(v, 0u))",
        "v",
        "5:25",
        "4:63",
    );
    // The body returns a state it has written.
    one(
        "let r = while s = (0u, vec_fill<4>(0u)) { lt(s.0, 4u) } do {\n  let w = vec_write(s.1, 0u, 1u);\n  (add(s.0, vec_index(w, 0u)), s.1)\n};\nr.0",
        "s.1",
        "4:3",
        "4:11",
    );
}

#[test]
fn a_loop_must_not_consume_what_it_did_not_bind() {
    let got = violations(
        "let v = vec_fill<4>(0u);\nlet r = while s = (0u, 0u) { lt(s.0, 4u) } do {\n  (add(s.0, 1u), vec_index(vec_write(v, 0u, s.0), 0u))\n};\nr.1",
    );
    assert_eq!(
        got,
        vec![("v".to_string(), "5:28".to_string(), "5:28".to_string())]
    );
    // Reading it in the loop is fine.
    linear(
        "let v = vec_fill<4>(0u);\nlet r = while s = (0u, 0u) { lt(s.0, 4u) } do { (add(s.0, 1u), vec_index(v, s.0)) };\nr.1",
    );
}

#[test]
fn a_shared_node_is_one_value() {
    // One `vec_fill` node used twice is one vector: writing one use consumes the other.
    let (mut k, zero, fill) = kernel_with_a_fill();
    let one = k.add(Expr::Const(crate::expr::Literal::U32(1)));
    let w = k.add(Expr::VecWrite {
        vec: fill,
        index: zero,
        value: one,
    });
    let a = k.add(Expr::VecIndex {
        vec: w,
        index: zero,
    });
    let b = k.add(Expr::VecIndex {
        vec: fill,
        index: zero,
    });
    k.body = k.add(Expr::Prim {
        op: crate::expr::PrimOp::Add,
        args: vec![a, b],
    });
    let info = verify_kernel(&k, &VerifyOptions::default()).unwrap();
    let lin = Linearity::analyze(&k, &info);
    assert_eq!(lin.violations.len(), 1);
    assert_eq!(lin.violations[0].node, b);
    assert!(!lin.is_in_place(w));
}

#[test]
fn a_deeply_shared_dag_is_walked_once_per_node() {
    // `x = add(x, x)` sixty times over a read: 2^60 paths as a tree, 60 nodes as a DAG.
    let (mut k, zero, fill) = kernel_with_a_fill();
    let mut x = k.add(Expr::VecIndex {
        vec: fill,
        index: zero,
    });
    for _ in 0..60 {
        x = k.add(Expr::Prim {
            op: crate::expr::PrimOp::Add,
            args: vec![x, x],
        });
    }
    k.body = x;
    let info = verify_kernel(&k, &VerifyOptions::default()).unwrap();
    assert!(Linearity::analyze(&k, &info).is_linear());
}

/// A kernel with one `u32` output, a `0u` node and a `vec_fill<2>(0u)` node over it (its body unset).
fn kernel_with_a_fill() -> (crate::module::Kernel, ExprId, ExprId) {
    let mut k = crate::module::Kernel::new("k", crate::module::Grid::default());
    k.outputs.push(crate::module::Output {
        name: "o".into(),
        elem: crate::types::Scalar::U32,
    });
    let zero = k.add(Expr::Const(crate::expr::Literal::U32(0)));
    let fill = k.add(Expr::VecFill {
        len: 2,
        value: zero,
    });
    (k, zero, fill)
}
