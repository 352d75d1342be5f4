//! The verifier's diagnostics: ill-formed and ill-typed kernels with the message and position each must
//! produce, well-formed kernels that must verify, per-stage rules, and robustness on malformed arenas.
//!
//! Expected positions are computed from the source text (the first occurrence of a marker string), not
//! copied from the verifier's output.

use lalo_ir::builder::{Ex, KernelBuilder};
use lalo_ir::text::parse_module;
use lalo_ir::verify::{
    verify_kernel, verify_module, Stage, VerifyError, VerifyOptions, MAX_TYPE_DEPTH,
};
use lalo_ir::{
    Expr, ExprId, Grid, Kernel, Literal, Module, Output, PrimOp, Scalar, Scratch, Span, Type, VarId,
};

// ---- helpers ----

fn parse(src: &str) -> Module {
    parse_module(src).unwrap_or_else(|e| panic!("{}", e.render("test.lalo", src)))
}

fn opts(stage: Stage) -> VerifyOptions {
    VerifyOptions { stage }
}

fn errors_at(src: &str, stage: Stage) -> Vec<VerifyError> {
    match verify_module(&parse(src), &opts(stage)) {
        Ok(_) => panic!("expected verification to fail:\n{src}"),
        Err(es) => es,
    }
}

/// 1-based line and column of the first occurrence of `marker` in `src`.
fn pos(src: &str, marker: &str) -> (u32, u32) {
    let at = src
        .find(marker)
        .unwrap_or_else(|| panic!("`{marker}` not in source"));
    let before = &src[..at];
    let line = before.matches('\n').count() + 1;
    let col = before[before.rfind('\n').map_or(0, |i| i + 1)..]
        .chars()
        .count()
        + 1;
    (line as u32, col as u32)
}

/// Verification at `stage` fails with exactly one error, at `marker`, whose message contains `needle`.
fn expect_one(src: &str, stage: Stage, marker: &str, needle: &str) {
    let es = errors_at(src, stage);
    let (line, col) = pos(src, marker);
    assert_eq!(es.len(), 1, "expected one error, got {es:#?}\nin\n{src}");
    let e = &es[0];
    assert!(
        e.message.contains(needle),
        "message `{}` lacks `{needle}`",
        e.message
    );
    assert_eq!(
        (e.span.line, e.span.col),
        (line, col),
        "wrong position for `{}`",
        e.message
    );
}

/// A one-kernel source whose body is `body`, with the given declarations.
fn kernel_src(decls: &str, body: &str) -> String {
    format!("kernel k dims(1) grid(8) {{\n  {decls}\n  {body}\n}}\n")
}

fn verifies(src: &str, stage: Stage) {
    let m = parse(src);
    if let Err(es) = verify_module(&m, &opts(stage)) {
        let msgs: Vec<String> = es.iter().map(|e| e.render("test.lalo", src)).collect();
        panic!(
            "expected to verify at {stage:?}:\n{src}\n{}",
            msgs.join("\n")
        );
    }
}

fn sp(line: u32, col: u32) -> Span {
    Span {
        start: 0,
        end: 1,
        line,
        col,
    }
}

/// A kernel with one `u32` output and no body yet.
fn raw_kernel(name: &str) -> Kernel {
    let mut k = Kernel::new(
        name,
        Grid {
            dims: 1,
            default: None,
        },
    );
    k.outputs.push(Output {
        name: "o".into(),
        elem: Scalar::U32,
    });
    k
}

fn u32c(k: &mut Kernel, v: u32) -> ExprId {
    k.add(Expr::Const(Literal::U32(v)))
}

// ---- ill-typed programs, one error each, at the offending node ----

#[test]
fn add_of_mixed_types() {
    let src = kernel_src("output o: u32;", "let a = 1u;\n  add(a, 2.5)");
    expect_one(
        &src,
        Stage::Source,
        "add(",
        "`add` expects operands of the same numeric type, found `u32` and `f32`",
    );
}

#[test]
fn add_of_bools() {
    let src = kernel_src("output o: u32;", "select(add(true, false), 1u, 0u)");
    expect_one(
        &src,
        Stage::Source,
        "add(",
        "`add` expects operands of the same numeric type, found `bool` and `bool`",
    );
}

#[test]
fn rem_of_floats() {
    let src = kernel_src("output o: f32;", "rem(1.0, 2.0)");
    expect_one(
        &src,
        Stage::Source,
        "rem(",
        "`rem` expects operands of the same integer type, found `f32` and `f32`",
    );
}

#[test]
fn shift_amount_not_u32() {
    let src = kernel_src("output o: i32;", "shl(1i, 2i)");
    expect_one(
        &src,
        Stage::Source,
        "shl(",
        "`shl` expects an integer and a `u32` shift amount, found `i32` and `i32`",
    );
    let src = kernel_src("output o: f32;", "shr(1.0, 2u)");
    expect_one(&src, Stage::Source, "shr(", "found `f32` and `u32`");
}

#[test]
fn select_of_tuples() {
    let src = kernel_src("output o: u32;", "select(true, (1u, 2u), (3u, 4u)).0");
    expect_one(
        &src,
        Stage::Source,
        "select(",
        "`select` expects a `bool` and two operands of the same scalar type, \
         found `bool`, `(u32, u32)` and `(u32, u32)`",
    );
}

#[test]
fn select_condition_not_bool() {
    let src = kernel_src("output o: u32;", "select(1u, 2u, 3u)");
    expect_one(
        &src,
        Stage::Source,
        "select(",
        "found `u32`, `u32` and `u32`",
    );
}

#[test]
fn sqrt_of_int() {
    let src = kernel_src("output o: i32;", "sqrt(4i)");
    expect_one(
        &src,
        Stage::Source,
        "sqrt(",
        "`sqrt` expects an `f32` operand, found `i32`",
    );
}

#[test]
fn fma_with_an_int() {
    let src = kernel_src("output o: f32;", "fma(1.0, 2u, 3.0)");
    expect_one(
        &src,
        Stage::Source,
        "fma(",
        "`fma` expects three `f32` operands, found `f32`, `u32` and `f32`",
    );
}

#[test]
fn compare_across_types() {
    let src = kernel_src("output o: u32;", "select(lt(1u, 1i), 1u, 0u)");
    expect_one(
        &src,
        Stage::Source,
        "lt(",
        "`lt` expects operands of the same scalar type, found `u32` and `i32`",
    );
}

#[test]
fn logic_on_floats() {
    let src = kernel_src("output o: f32;", "xor(1.0, 2.0)");
    expect_one(
        &src,
        Stage::Source,
        "xor(",
        "`xor` expects operands of the same logic type (bool, i32 or u32), found `f32` and `f32`",
    );
    let src = kernel_src("output o: f32;", "not(1.0)");
    expect_one(&src, Stage::Source, "not(", "`not` expects a logic operand");
}

#[test]
fn neg_of_bool() {
    let src = kernel_src("output o: u32;", "select(neg(true), 1u, 0u)");
    expect_one(
        &src,
        Stage::Source,
        "neg(",
        "`neg` expects a numeric operand (i32, u32 or f32), found `bool`",
    );
}

#[test]
fn cast_of_tuple_and_bitcast_of_bool() {
    let src = kernel_src("output o: f32;", "cast<f32>((1u, 2u))");
    expect_one(
        &src,
        Stage::Source,
        "cast<",
        "`cast<f32>` expects a scalar operand, found `(u32, u32)`",
    );
    let src = kernel_src("output o: u32;", "bitcast<u32>(true)");
    expect_one(
        &src,
        Stage::Source,
        "bitcast<",
        "`bitcast<u32>` expects an i32, u32 or f32 operand, found `bool`",
    );
    let src = kernel_src("output o: u32;", "select(bitcast<bool>(1u), 1u, 0u)");
    expect_one(&src, Stage::Source, "bitcast<", "`bitcast<bool>`");
}

#[test]
fn projection_out_of_range() {
    let src = kernel_src("output o: u32;", "let t = (1u, 2.0);\n  t.2");
    expect_one(
        &src,
        Stage::Source,
        "t.2",
        "projection `.2` is out of range: `(u32, f32)` has 2 components",
    );
}

#[test]
fn projection_of_scalar() {
    let src = kernel_src("output o: u32;", "let a = 7u;\n  a.0");
    expect_one(
        &src,
        Stage::Source,
        "a.0",
        "projection `.0` of `u32`, which is not a tuple",
    );
}

#[test]
fn if_condition_not_bool() {
    let src = kernel_src("output o: u32;", "if 1u { 2u } else { 3u }");
    expect_one(
        &src,
        Stage::Source,
        "if",
        "condition of `if` has type `u32`, expected `bool`",
    );
}

#[test]
fn if_arms_differ() {
    let src = kernel_src("output o: u32;", "let c = true;\n  if c { 2u } else { 3i }");
    expect_one(
        &src,
        Stage::Source,
        "if c",
        "arms of `if` have different types: `u32` and `i32`",
    );
}

#[test]
fn while_condition_not_bool() {
    let src = kernel_src(
        "output o: u32;",
        "while s = 0u { add(s, 1u) } do { add(s, 1u) }",
    );
    expect_one(
        &src,
        Stage::Source,
        "while",
        "condition of `while s` has type `u32`, expected `bool`",
    );
}

#[test]
fn while_body_differs_from_state() {
    let src = kernel_src(
        "output o: u32;",
        "let r = while s = (0u, 0u) {\n    lt(s.0, 4u)\n  } do {\n    (add(s.0, 1u), 1.5)\n  };\n  r.0",
    );
    expect_one(
        &src,
        Stage::Source,
        "while",
        "`while s`: body yields `(u32, f32)` but the state is `(u32, u32)`",
    );
}

#[test]
fn buffer_index_not_u32() {
    let src = kernel_src("input b: [f32; 16];\n  output o: f32;", "b[3i]");
    expect_one(
        &src,
        Stage::Source,
        "b[3i]",
        "buffer read `b[..]` expects a `u32` index, found `i32`",
    );
}

#[test]
fn vec_fill_lengths() {
    for (len, ok) in [(0, false), (1, true), (1024, true), (1025, false)] {
        let src = kernel_src(
            "output o: u32;",
            &format!("vec_index(vec_fill<{len}>(5u), 0u)"),
        );
        if ok {
            verifies(&src, Stage::Source);
        } else {
            expect_one(
                &src,
                Stage::Source,
                "vec_fill",
                &format!("`vec_fill<{len}>`: a vector holds 1 to 1024 elements"),
            );
        }
    }
}

#[test]
fn vec_of_tuples() {
    let src = kernel_src("output o: u32;", "vec_index(vec_fill<4>((1u, 2u)), 0u).0");
    expect_one(
        &src,
        Stage::Source,
        "vec_fill",
        "`vec_fill` expects a scalar element, found `(u32, u32)`",
    );
}

#[test]
fn vec_index_errors() {
    let src = kernel_src(
        "output o: u32;",
        "let v = vec_fill<4>(1u);\n  vec_index(v, 1i)",
    );
    expect_one(
        &src,
        Stage::Source,
        "vec_index",
        "`vec_index` expects a `u32` index, found `i32`",
    );
    let src = kernel_src("output o: u32;", "vec_index(3u, 1u)");
    expect_one(
        &src,
        Stage::Source,
        "vec_index",
        "`vec_index` expects a vector, found `u32`",
    );
}

#[test]
fn vec_write_value_mismatch() {
    let src = kernel_src(
        "output o: u32;",
        "let v = vec_write(vec_fill<4>(1u), 0u, 2.0);\n  vec_index(v, 0u)",
    );
    expect_one(
        &src,
        Stage::Source,
        "vec_write",
        "`vec_write` value has type `f32`, but the vector holds `u32`",
    );
}

// ---- the kernel's interface ----

#[test]
fn bool_buffers() {
    let src = "kernel k dims(1) {\n  output o: bool;\n  true\n}\n";
    expect_one(
        src,
        Stage::Source,
        "kernel",
        "output `o` has element type `bool`; buffers hold i32, u32 or f32",
    );
    let src = "kernel k dims(1) {\n  input b: [bool];\n  output o: u32;\n  1u\n}\n";
    expect_one(
        src,
        Stage::Source,
        "kernel",
        "input `b` has element type `bool`; buffers hold i32, u32 or f32",
    );
}

#[test]
fn body_differs_from_outputs() {
    let src =
        "kernel k dims(1) {\n  output a: u32;\n  output b: f32;\n  let x = 1u;\n  (x, x)\n}\n";
    expect_one(
        src,
        Stage::Source,
        "(x, x)",
        "the body yields `(u32, u32)`, but the outputs (`a`, `b`) need `(u32, f32)`",
    );
    // One output: a bare scalar, not a 1-tuple.
    let src = "kernel k dims(1) {\n  output a: u32;\n  (1u,)\n}\n";
    expect_one(src, Stage::Source, "(1u,)", "need `u32`");
}

#[test]
fn no_outputs() {
    let src = "// nothing to write\nkernel k dims(1) {\n  ()\n}\n";
    expect_one(src, Stage::Source, "kernel", "the kernel has no outputs");
}

#[test]
fn grid_shape() {
    let src = "kernel k dims(3) {\n  output o: u32;\n  1u\n}\n";
    expect_one(src, Stage::Source, "kernel", "the grid has 3 dimensions");
    let src = "kernel k dims(1) grid(0) {\n  output o: u32;\n  1u\n}\n";
    expect_one(
        src,
        Stage::Source,
        "kernel",
        "the default grid 0x1 is empty",
    );
    let src = "kernel k dims(1) grid(4, 2) {\n  output o: u32;\n  1u\n}\n";
    expect_one(
        src,
        Stage::Source,
        "kernel",
        "the default grid height is 2, but a 1D grid has height 1",
    );
    // y is fine in 1D: it is 0, and the grid's height 1.
    verifies(
        "kernel k dims(1) grid(4, 1) {\n  output o: u32;\n  add(global_id.y, grid_size.y)\n}\n",
        Stage::Source,
    );
}

#[test]
fn duplicate_names() {
    let mut b = KernelBuilder::new("k", 1);
    let p = b.param::<u32>("n");
    let _ = b.param::<f32>("n");
    let _ = b.input::<u32>("o", None);
    b.output::<u32>("o");
    let k = b.finish(p);
    let es = verify_kernel(&k, &VerifyOptions::default()).unwrap_err();
    let msgs: Vec<&str> = es.iter().map(|e| e.message.as_str()).collect();
    assert_eq!(
        msgs,
        [
            "parameter `n` is declared twice",
            "buffer `o` is declared twice"
        ]
    );

    let mut k2 = raw_kernel("twice");
    k2.body = u32c(&mut k2, 1);
    let m = Module {
        kernels: vec![k2.clone(), k2],
    };
    let es = verify_module(&m, &VerifyOptions::default()).unwrap_err();
    assert_eq!(es.len(), 1);
    assert_eq!(es[0].message, "kernel `twice` is declared twice");
}

#[test]
fn missing_buffer_and_parameter() {
    let mut k = raw_kernel("k");
    let i = u32c(&mut k, 0);
    let load = k.add_spanned(
        Expr::Load {
            buffer: 2,
            index: i,
        },
        sp(3, 7),
    );
    let param = k.add_spanned(Expr::Param(0), sp(4, 2));
    k.body = k.add(Expr::Prim {
        op: PrimOp::Add,
        args: vec![load, param],
    });
    let es = verify_kernel(&k, &VerifyOptions::default()).unwrap_err();
    assert_eq!(es.len(), 2, "{es:#?}");
    assert_eq!(
        es[0].message,
        "buffer read of input #2, but the kernel declares 0 inputs"
    );
    assert_eq!((es[0].span.line, es[0].span.col), (3, 7));
    assert_eq!(es[0].node, Some(load));
    assert_eq!(
        es[1].message,
        "parameter #0 does not exist; the kernel declares 0 parameters"
    );
    assert_eq!((es[1].span.line, es[1].span.col), (4, 2));
}

// ---- several errors, and no cascades ----

#[test]
fn independent_errors_are_all_reported_in_source_order() {
    let src = kernel_src(
        "output o: u32;",
        "let a = add(1u, 1i);\n  let b = sqrt(2u);\n  (a, b).0",
    );
    let es = errors_at(&src, Stage::Source);
    assert_eq!(es.len(), 2, "{es:#?}");
    assert!(es[0].message.starts_with("`add` expects"));
    assert_eq!((es[0].span.line, es[0].span.col), pos(&src, "add("));
    assert!(es[1].message.starts_with("`sqrt` expects"));
    assert_eq!((es[1].span.line, es[1].span.col), pos(&src, "sqrt("));
}

#[test]
fn no_cascade_from_a_failed_operand() {
    // The inner `add` is wrong; the outer `add`, the `let`, the `if` and the output check must stay quiet.
    let src = kernel_src(
        "output o: u32;",
        "let a = add(add(1u, 2.0), 3u);\n  if eq(a, 1u) { a } else { 0u }",
    );
    expect_one(&src, Stage::Source, "add(1u", "found `u32` and `f32`");
}

// ---- scoping (the parser resolves names, so these are built by hand) ----

#[test]
fn variable_used_outside_its_let() {
    let mut k = raw_kernel("k");
    let x = k.add_var("x");
    let one = u32c(&mut k, 1);
    let inside = k.add(Expr::Var(x));
    let l = k.add(Expr::Let {
        var: x,
        value: one,
        body: inside,
    });
    let outside = k.add_spanned(Expr::Var(x), sp(5, 12));
    k.body = k.add(Expr::Prim {
        op: PrimOp::Add,
        args: vec![l, outside],
    });
    let es = verify_kernel(&k, &VerifyOptions::default()).unwrap_err();
    assert_eq!(es.len(), 1, "{es:#?}");
    assert_eq!(es[0].message, "unbound variable `x`");
    assert_eq!((es[0].span.line, es[0].span.col), (5, 12));
    assert_eq!(es[0].node, Some(outside));
}

#[test]
fn shared_variable_node_inside_and_outside_its_scope() {
    // One `Var` node, shared: in scope as the let's body, out of scope as the add's second operand.
    let mut k = raw_kernel("k");
    let x = k.add_var("x");
    let one = u32c(&mut k, 1);
    let use_ = k.add(Expr::Var(x));
    let l = k.add(Expr::Let {
        var: x,
        value: one,
        body: use_,
    });
    k.body = k.add(Expr::Prim {
        op: PrimOp::Add,
        args: vec![l, use_],
    });
    let es = verify_kernel(&k, &VerifyOptions::default()).unwrap_err();
    assert_eq!(es.len(), 1, "{es:#?}");
    assert_eq!(es[0].message, "unbound variable `x`");
    assert_eq!(es[0].node, Some(use_));

    // The same sharing entirely inside the scope is fine.
    let mut k = raw_kernel("k");
    let x = k.add_var("x");
    let one = u32c(&mut k, 1);
    let use_ = k.add(Expr::Var(x));
    let sum = k.add(Expr::Prim {
        op: PrimOp::Add,
        args: vec![use_, use_],
    });
    k.body = k.add(Expr::Let {
        var: x,
        value: one,
        body: sum,
    });
    let info = verify_kernel(&k, &VerifyOptions::default()).unwrap();
    assert_eq!(*info.ty(sum), Type::U32);
}

#[test]
fn binder_not_in_scope_in_its_own_value_or_init() {
    // let x = x; x
    let mut k = raw_kernel("k");
    let x = k.add_var("x");
    let v = k.add_spanned(Expr::Var(x), sp(2, 11));
    let b = k.add(Expr::Var(x));
    k.body = k.add(Expr::Let {
        var: x,
        value: v,
        body: b,
    });
    let es = verify_kernel(&k, &VerifyOptions::default()).unwrap_err();
    assert_eq!(es.len(), 1, "{es:#?}");
    assert_eq!(es[0].message, "unbound variable `x`");
    assert_eq!(es[0].node, Some(v));

    // while s = s { true } do { s }
    let mut k = raw_kernel("k");
    let s = k.add_var("s");
    let init = k.add(Expr::Var(s));
    let cond = k.add(Expr::Const(Literal::Bool(false)));
    let body = k.add(Expr::Var(s));
    k.body = k.add(Expr::While {
        state: s,
        init,
        cond,
        body,
    });
    let es = verify_kernel(&k, &VerifyOptions::default()).unwrap_err();
    assert_eq!(es.len(), 1, "{es:#?}");
    // Built without a span, the use is located by the loop it is in.
    assert_eq!(es[0].message, "in `while s`: unbound variable `s`");
    assert_eq!(es[0].node, Some(init));
}

#[test]
fn built_nodes_are_located_by_their_binder() {
    // A type error in the body of a loop built without spans names the kernel, the loop and the op.
    let mut b = KernelBuilder::new("dfs", 1);
    b.output::<u32>("o");
    let zero = b.lit(0u32);
    let r = b.while_(
        "s",
        zero,
        |b, s| {
            let ten = b.lit(10u32);
            b.lt(s, ten)
        },
        |b, s| {
            let half = b.lit(0.5f32);
            Ex::from_id(b.raw(Expr::Prim {
                op: PrimOp::Add,
                args: vec![s.id(), half.id()],
            }))
        },
    );
    let k = b.finish(r);
    let es = verify_kernel(&k, &VerifyOptions::default()).unwrap_err();
    assert_eq!(es.len(), 1, "{es:#?}");
    assert!(es[0].span.is_unknown());
    assert_eq!(
        es[0].render("dfs.rs", ""),
        "dfs.rs: in kernel `dfs`, in `while s`: \
         `add` expects operands of the same numeric type, found `u32` and `f32`"
    );
}

#[test]
fn render_shows_the_line_and_a_caret() {
    let src = "kernel k dims(1) {\n  output o: u32;\n  shl(1u, 2i)\n}\n";
    let es = errors_at(src, Stage::Source);
    assert_eq!(es.len(), 1);
    let text = es[0].render("k.lalo", src);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        lines[0],
        "k.lalo:3:3: in kernel `k`: `shl` expects an integer and a `u32` shift amount, \
         found `u32` and `i32`"
    );
    assert_eq!(lines[2], "3 |   shl(1u, 2i)");
    // The caret sits under `shl` (column 3) and spans the whole call.
    assert_eq!(
        lines[3],
        format!("  |   {}", "^".repeat("shl(1u, 2i)".len()))
    );
}

// ---- stages ----

const LOWERED: &str = "kernel k dims(1) grid(8) {
  scratch: [u32; 4];
  output o: u32;
  let t = scratch_store(token_start, mul(global_id.x, 4u), 5u);
  scratch_load<u32>(t, mul(global_id.x, 4u))
}
";

#[test]
fn source_stage() {
    for f in ["collatz", "image", "stack_dfs", "tuples"] {
        let path = format!("{}/../examples/{f}.lalo", env!("CARGO_MANIFEST_DIR"));
        let src = std::fs::read_to_string(path).unwrap();
        verifies(&src, Stage::Source);
    }
    let src = kernel_src("output o: u32;", "let t = token_start;\n  7u");
    expect_one(
        &src,
        Stage::Source,
        "token_start",
        "lowered-only node `token_start` in source program",
    );
    let es = errors_at(LOWERED, Stage::Source);
    let msgs: Vec<&str> = es.iter().map(|e| e.message.as_str()).collect();
    // The store's operand failed, so the store and the load that follows get no message of their own.
    assert_eq!(
        msgs,
        [
            "lowered-only declaration `scratch` in source program",
            "lowered-only node `token_start` in source program"
        ]
    );
    assert_eq!((es[0].span.line, es[0].span.col), pos(LOWERED, "kernel"));
    assert_eq!(
        (es[1].span.line, es[1].span.col),
        pos(LOWERED, "token_start")
    );
}

#[test]
fn no_vecs_stage() {
    verifies(LOWERED, Stage::NoVecs);
    let src = kernel_src(
        "output o: u32;",
        "let v = vec_fill<16>(0u);\n  vec_index(v, 3u)",
    );
    expect_one(
        &src,
        Stage::NoVecs,
        "vec_fill",
        "vec type `vec<u32, 16>` remains after lowering",
    );
    // Tokens need a scratch declaration...
    let src = kernel_src("output o: u32;", "scratch_load<u32>(token_start, 0u)");
    expect_one(
        &src,
        Stage::NoVecs,
        "token_start",
        "`token_start` needs a `scratch` declaration, and the kernel has none",
    );
    // ...whose element type every load and store agrees with.
    let src = kernel_src(
        "scratch: [u32; 4];\n  output o: f32;",
        "scratch_load<f32>(token_start, 0u)",
    );
    expect_one(
        &src,
        Stage::NoVecs,
        "scratch_load",
        "`scratch_load<f32>` reads `f32`, but the scratch buffer holds `u32`",
    );
    let src = kernel_src(
        "scratch: [u32; 4];\n  output o: u32;",
        "let t = scratch_store(token_start, 0u, 1i);\n  scratch_load<u32>(t, 0u)",
    );
    expect_one(
        &src,
        Stage::NoVecs,
        "scratch_store",
        "`scratch_store` value has type `i32`, but the scratch buffer holds `u32`",
    );
    let src = kernel_src(
        "scratch: [u32; 4];\n  output o: u32;",
        "scratch_load<u32>(0u, 0u)",
    );
    expect_one(
        &src,
        Stage::NoVecs,
        "scratch_load",
        "`scratch_load` expects a `token`, found `u32`",
    );
}

#[test]
fn lowered_stage() {
    // Vectors, tokens and scratch nodes together, without a declaration: allowed.
    let src = kernel_src(
        "output o: u32;",
        "let t = scratch_store(token_start, 0u, 2u);\n  \
         add(vec_index(vec_fill<4>(1u), 0u), scratch_load<u32>(t, 0u))",
    );
    verifies(&src, Stage::Lowered);
    verifies(LOWERED, Stage::Lowered);
    // A token may not reach an output.
    let src = kernel_src("output o: u32;", "let t = token_start;\n  t");
    expect_one(
        &src,
        Stage::Lowered,
        "t\n",
        "the result `token` contains a `token`; tokens may not reach an output",
    );
    // Typing still applies.
    let src = kernel_src("output o: u32;", "scratch_load<u32>(token_start, 1i)");
    expect_one(
        &src,
        Stage::Lowered,
        "scratch_load",
        "`scratch_load` expects a `u32` offset, found `i32`",
    );
}

// ---- every operation at every type ----

const SCALARS: [Scalar; 4] = [Scalar::Bool, Scalar::I32, Scalar::U32, Scalar::F32];

fn lit(s: Scalar) -> &'static str {
    match s {
        Scalar::Bool => "true",
        Scalar::I32 => "-3i",
        Scalar::U32 => "3u",
        Scalar::F32 => "-0.0",
    }
}

/// The operand types each operation accepts (same type for every operand but shifts and `select`),
/// and its result, written down from the table in docs/ir.md.
fn allowed(op: PrimOp, t: Scalar) -> Option<Scalar> {
    use PrimOp::*;
    use Scalar::*;
    let num = t != Bool;
    let int = t == I32 || t == U32;
    let logic = t != F32;
    let ok = match op {
        Add | Sub | Mul | Div | Min | Max | Neg | Abs => num,
        Rem => int,
        Floor | Sqrt | Fma => t == F32,
        Eq | Ne | Lt | Le | Gt | Ge => return Some(Bool),
        And | Or | Xor | Not => logic,
        Shl | Shr => int,
        Select => true,
    };
    ok.then_some(t)
}

/// `op` applied to operands of type `t` (a `u32` shift amount, a `bool` select condition).
fn call(op: PrimOp, t: Scalar) -> String {
    let a = lit(t);
    match op {
        PrimOp::Shl | PrimOp::Shr => format!("{}({a}, 5u)", op.name()),
        PrimOp::Select => format!("select(false, {a}, {a})"),
        _ => {
            let args = vec![a; op.arity()].join(", ");
            format!("{}({args})", op.name())
        }
    }
}

/// A kernel whose body is `e` of result type `r`, turned into a `u32` output.
fn wrap(e: &str, r: Scalar) -> String {
    let out = match r {
        Scalar::Bool => format!("select({e}, 1u, 0u)"),
        _ => format!("cast<u32>({e})"),
    };
    kernel_src("output o: u32;", &out)
}

#[test]
fn every_primitive_at_every_scalar_type() {
    let mut accepted = 0;
    for &op in PrimOp::ALL {
        for t in SCALARS {
            let e = call(op, t);
            let src = wrap(&e, allowed(op, t).unwrap_or(t));
            let m = parse(&src);
            let k = &m.kernels[0];
            let result = verify_kernel(k, &VerifyOptions::default());
            match (allowed(op, t), result) {
                (Some(r), Ok(info)) => {
                    accepted += 1;
                    let (id, _) = k
                        .exprs
                        .iter()
                        .find(|(_, x)| matches!(x, Expr::Prim { op: o, .. } if *o == op))
                        .unwrap();
                    assert_eq!(*info.ty(id), Type::Scalar(r), "{e}");
                }
                (None, Err(es)) => {
                    assert_eq!(es.len(), 1, "{e}: {es:#?}");
                    let want = format!("`{}` expects", op.name());
                    assert!(es[0].message.starts_with(&want), "{e}: {}", es[0].message);
                    assert_eq!((es[0].span.line, es[0].span.col), pos(&src, &e));
                }
                (Some(_), Err(es)) => panic!("`{e}` must verify: {es:#?}"),
                (None, Ok(_)) => panic!("`{e}` must be rejected"),
            }
        }
    }
    // 25 operations; counted by hand from the table: 6 arithmetic x 3 + rem 2 + neg/abs 2 x 3 + floor/sqrt/fma
    // 3 x 1 + comparisons 6 x 4 + and/or/xor/not 4 x 3 + shifts 2 x 2 + select 4.
    assert_eq!(accepted, 18 + 2 + 6 + 3 + 24 + 12 + 4 + 4);
}

#[test]
fn casts_bitcasts_and_vectors_at_every_type() {
    for from in SCALARS {
        for to in SCALARS {
            let e = format!("cast<{to}>({})", lit(from));
            verifies(&wrap(&e, to), Stage::Source);
            let e = format!("bitcast<{to}>({})", lit(from));
            let src = wrap(&e, to);
            let ok = from != Scalar::Bool && to != Scalar::Bool;
            let m = parse(&src);
            assert_eq!(
                verify_module(&m, &VerifyOptions::default()).is_ok(),
                ok,
                "{e}"
            );
        }
        let a = lit(from);
        let e = format!("vec_index(vec_write(vec_fill<8>({a}), 7u, {a}), 2u)");
        verifies(&wrap(&e, from), Stage::Source);
    }
}

#[test]
fn buffers_parameters_and_grid_queries() {
    let src = "kernel k dims(2) grid(4, 4) {
  input a: [i32; 16];
  input b: [u32];
  input c: [f32];
  param p: bool;
  param q: i32;
  param r: u32;
  param s: f32;
  output x: i32;
  output y: u32;
  output z: f32;
  let i = add(mul(global_id.y, grid_size.x), global_id.x);
  let j = select($p, i, grid_size.y);
  (add(a[j], $q), add(b[i], $r), add(c[i], $s))
}
";
    let m = parse(src);
    let info = verify_kernel(&m.kernels[0], &VerifyOptions::default()).unwrap();
    assert_eq!(
        *info.ty(m.kernels[0].body),
        Type::Tuple(vec![Type::I32, Type::U32, Type::F32])
    );
}

#[test]
fn kernel_info_types_every_reachable_node() {
    let src = &std::fs::read_to_string(format!(
        "{}/../examples/stack_dfs.lalo",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let m = parse(src);
    let k = &m.kernels[0];
    let info = verify_kernel(k, &VerifyOptions::default()).unwrap();
    let stack = Type::Vec {
        elem: Scalar::U32,
        len: 16,
    };
    for (id, e) in k.exprs.iter() {
        let t = info.ty(id);
        match e {
            Expr::VecFill { .. } | Expr::VecWrite { .. } => assert_eq!(*t, stack),
            Expr::VecIndex { .. } | Expr::Load { .. } | Expr::GlobalId(_) => {
                assert_eq!(*t, Type::U32)
            }
            Expr::While { .. } => assert_eq!(
                *t,
                Type::Tuple(vec![
                    Type::U32,
                    stack.clone(),
                    Type::U32,
                    Type::U32,
                    Type::U32
                ])
            ),
            _ => {}
        }
    }
}

// ---- robustness: malformed arenas and deep input ----

#[test]
fn handles_out_of_range_do_not_panic() {
    let opts = VerifyOptions::default();
    // The body itself.
    let mut k = raw_kernel("k");
    u32c(&mut k, 1);
    k.body = ExprId::from_index(7);
    let es = verify_kernel(&k, &opts).unwrap_err();
    assert_eq!(
        es[0].message,
        "the body is node [7], but the kernel has 1 node"
    );

    // An operand.
    let mut k = raw_kernel("k");
    let one = u32c(&mut k, 1);
    k.body = k.add(Expr::Prim {
        op: PrimOp::Add,
        args: vec![one, ExprId::from_index(40)],
    });
    let es = verify_kernel(&k, &opts).unwrap_err();
    assert_eq!(es.len(), 1);
    assert_eq!(
        es[0].message,
        "`add` has operand [40], but the kernel has 2 nodes"
    );

    // A variable, used and bound.
    let mut k = raw_kernel("k");
    let one = u32c(&mut k, 1);
    let v = k.add(Expr::Var(VarId::from_index(3)));
    k.body = k.add(Expr::Let {
        var: VarId::from_index(5),
        value: one,
        body: v,
    });
    let es = verify_kernel(&k, &opts).unwrap_err();
    let msgs: Vec<&str> = es.iter().map(|e| e.message.as_str()).collect();
    assert_eq!(
        msgs,
        [
            "`let` binds variable [5], but the kernel has 0 variables",
            "in `let <variable [5]>`: variable [3] does not exist; the kernel has 0 variables"
        ]
    );

    // Fewer spans than nodes, and a projection index near u32::MAX.
    let mut k = raw_kernel("k");
    let one = u32c(&mut k, 1);
    let t = k.add(Expr::Tuple(vec![one]));
    k.body = k.add(Expr::Proj {
        tuple: t,
        index: u32::MAX,
    });
    k.spans.clear();
    assert!(verify_kernel(&k, &opts).is_err());
}

#[test]
fn cycles_are_reported_not_followed() {
    let mut k = raw_kernel("k");
    let a = u32c(&mut k, 1);
    let b = k.add(Expr::Prim {
        op: PrimOp::Not,
        args: vec![a],
    });
    k.exprs[a] = Expr::Prim {
        op: PrimOp::Not,
        args: vec![b],
    };
    k.body = b;
    let es = verify_kernel(&k, &VerifyOptions::default()).unwrap_err();
    assert_eq!(es.len(), 1, "{es:#?}");
    assert_eq!(
        es[0].message,
        "`not` is its own operand: the expression graph has a cycle"
    );
}

/// A small deterministic generator (xorshift), so the fuzz test is reproducible.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

#[test]
fn random_arenas_never_panic() {
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let stages = [Stage::Source, Stage::NoVecs, Stage::Lowered];
    for round in 0..3000 {
        let mut k = raw_kernel("fuzz");
        if round % 3 == 0 {
            k.scratch = Some(Scratch {
                elem: Scalar::U32,
                per_invocation: 4,
                layout: lalo_ir::ScratchLayout::ThreadMajor,
            });
        }
        for name in ["a", "b", "c"] {
            k.add_var(name);
        }
        k.params.push(lalo_ir::Param {
            name: "p".into(),
            ty: Scalar::F32,
        });
        let n = 1 + rng.below(24);
        for _ in 0..n {
            // Handles up to a little past the end, so some point forward (cycles) or out of range.
            let h = |rng: &mut Rng| ExprId::from_index(rng.below(n + 3) as usize);
            let e = match rng.below(20) {
                0 => Expr::Const(Literal::U32(3)),
                1 => Expr::Const(Literal::Bool(true)),
                2 => Expr::Var(VarId::from_index(rng.below(4) as usize)),
                3 => Expr::Let {
                    var: VarId::from_index(rng.below(4) as usize),
                    value: h(&mut rng),
                    body: h(&mut rng),
                },
                4 => Expr::Tuple(vec![h(&mut rng), h(&mut rng)]),
                5 => Expr::Proj {
                    tuple: h(&mut rng),
                    index: rng.below(3) as u32,
                },
                6 => {
                    let op = PrimOp::ALL[rng.below(PrimOp::ALL.len() as u64) as usize];
                    let arity = rng.below(4) as usize;
                    Expr::Prim {
                        op,
                        args: (0..arity).map(|_| h(&mut rng)).collect(),
                    }
                }
                7 => Expr::Cast {
                    to: SCALARS[rng.below(4) as usize],
                    arg: h(&mut rng),
                },
                8 => Expr::Bitcast {
                    to: SCALARS[rng.below(4) as usize],
                    arg: h(&mut rng),
                },
                9 => Expr::Cond {
                    cond: h(&mut rng),
                    then: h(&mut rng),
                    els: h(&mut rng),
                },
                10 => Expr::While {
                    state: VarId::from_index(rng.below(4) as usize),
                    init: h(&mut rng),
                    cond: h(&mut rng),
                    body: h(&mut rng),
                },
                11 => Expr::Load {
                    buffer: rng.below(2) as u32,
                    index: h(&mut rng),
                },
                12 => Expr::Param(rng.below(2) as u32),
                13 => Expr::GlobalId(lalo_ir::Axis::Y),
                14 => Expr::VecFill {
                    len: rng.below(3) as u32 * 600,
                    value: h(&mut rng),
                },
                15 => Expr::VecIndex {
                    vec: h(&mut rng),
                    index: h(&mut rng),
                },
                16 => Expr::VecWrite {
                    vec: h(&mut rng),
                    index: h(&mut rng),
                    value: h(&mut rng),
                },
                17 => Expr::TokenStart,
                18 => Expr::ScratchLoad {
                    elem: SCALARS[rng.below(4) as usize],
                    token: h(&mut rng),
                    offset: h(&mut rng),
                },
                _ => Expr::ScratchStore {
                    token: h(&mut rng),
                    offset: h(&mut rng),
                    value: h(&mut rng),
                },
            };
            k.add(e);
        }
        k.body = ExprId::from_index(rng.below(n + 1) as usize);
        let stage = stages[round % 3];
        match verify_kernel(&k, &opts(stage)) {
            Ok(info) => assert!(info.get(k.body).is_some()),
            Err(es) => assert!(!es.is_empty()),
        }
    }
}

#[test]
fn deep_input_does_not_overflow_the_stack() {
    const DEPTH: usize = 50_000;
    // A chain of lets, each using the previous variable: let x1 = 1u; let x2 = add(x1, 1u); ...
    let mut src = String::from("kernel deep dims(1) {\n  output o: u32;\n  let x0 = 1u;\n");
    for i in 1..=DEPTH {
        src.push_str(&format!("  let x{i} = add(x{}, 1u);\n", i - 1));
    }
    src.push_str(&format!("  x{DEPTH}\n}}\n"));
    verifies(&src, Stage::Source);

    // Nested operations, built directly (the parser bounds expression nesting).
    let mut k = raw_kernel("k");
    let mut e = u32c(&mut k, 1);
    for _ in 0..DEPTH {
        e = k.add(Expr::Prim {
            op: PrimOp::Not,
            args: vec![e],
        });
    }
    k.body = e;
    let info = verify_kernel(&k, &VerifyOptions::default()).unwrap();
    assert_eq!(*info.ty(e), Type::U32);

    // Nested 1-tuples: rejected past MAX_TYPE_DEPTH, with one error and no deep type built.
    let mut k = raw_kernel("k");
    let mut e = u32c(&mut k, 1);
    for _ in 0..DEPTH {
        e = k.add(Expr::Tuple(vec![e]));
    }
    k.body = e;
    let es = verify_kernel(&k, &VerifyOptions::default()).unwrap_err();
    assert_eq!(es.len(), 1, "{es:#?}");
    assert_eq!(
        es[0].message,
        format!(
            "tuple nests {} levels deep; types nest at most {MAX_TYPE_DEPTH} levels",
            MAX_TYPE_DEPTH + 1
        )
    );
}

#[test]
fn one_variable_bound_by_two_binders() {
    // Copies of a `let` may share its variable (a pass duplicating an arm); the types must then agree.
    let build = |second: Literal| {
        let mut k = raw_kernel("k");
        let x = k.add_var("x");
        let one = u32c(&mut k, 1);
        let use_ = k.add(Expr::Var(x));
        let first = k.add(Expr::Let {
            var: x,
            value: one,
            body: use_,
        });
        let value = k.add(Expr::Const(second));
        let other = k.add(Expr::Var(x));
        let copy = k.add_spanned(
            Expr::Let {
                var: x,
                value,
                body: other,
            },
            sp(6, 3),
        );
        let c = k.add(Expr::Const(Literal::Bool(true)));
        k.body = k.add(Expr::Cond {
            cond: c,
            then: first,
            els: copy,
        });
        k
    };
    assert!(verify_kernel(&build(Literal::U32(2)), &VerifyOptions::default()).is_ok());
    let es = verify_kernel(&build(Literal::f32(2.0)), &VerifyOptions::default()).unwrap_err();
    assert_eq!(es.len(), 1, "{es:#?}");
    assert_eq!(
        es[0].message,
        "`let x` binds a value of type `f32`, but the same variable is bound to type `u32` elsewhere"
    );
    assert_eq!((es[0].span.line, es[0].span.col), (6, 3));
}
