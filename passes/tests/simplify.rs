//! The simplifier: one positive and one negative test per rule, exactness on random modules against the
//! interpreter, idempotence, and deep inputs.

mod common;

use common::{observe, run};
use lalo_backends::inputs::random_inputs;
use lalo_ir::builder::KernelBuilder;
use lalo_ir::eq::modules_equal;
use lalo_ir::random::{random_module, RandomConfig};
use lalo_ir::text::{parse_module, print_module};
use lalo_ir::verify::{verify_module, Stage, VerifyOptions};
use lalo_ir::{Expr, Kernel, Literal, Module};
use lalo_passes::manager::input_stage;
use lalo_passes::simplify::{simplify_kernel, simplify_module, SimplifyOptions};

/// A kernel with a parameter of each type (`$x: i32`, `$f: f32`, `$u: u32`, `$pb: bool`), body `body`.
fn kernel(out: &str, body: &str) -> String {
    format!(
        "kernel t dims(1) grid(8) {{
  param x: i32;
  param f: f32;
  param u: u32;
  param pb: bool;
  output o: {out};
  {body}
}}"
    )
}

fn parse(src: &str) -> Module {
    let m = parse_module(src).unwrap_or_else(|e| panic!("{}", e.render("test", src)));
    verify_module(&m, &VerifyOptions::default())
        .unwrap_or_else(|e| panic!("test input does not verify: {e:?}"));
    m
}

fn simplify(m: Module) -> Module {
    let stage = input_stage(&m);
    let (out, reports) = simplify_module(m, &SimplifyOptions::default()).expect("simplify");
    for r in &reports {
        assert!(r.fixpoint, "no fixpoint: {r}");
    }
    if let Err(e) = verify_module(&out, &VerifyOptions { stage }) {
        panic!(
            "simplified module does not verify: {e:?}\n{}",
            print_module(&out)
        );
    }
    out
}

/// Simplifying `body` gives `expected` (up to names and node order).
#[track_caller]
fn assert_simplifies(out: &str, body: &str, expected: &str) {
    let got = simplify(parse(&kernel(out, body)));
    let want = parse(&kernel(out, expected));
    assert!(
        modules_equal(&got, &want),
        "simplifying\n{body}\ngave\n{}\nexpected\n{}",
        print_module(&got),
        print_module(&want)
    );
}

/// Simplifying `body` leaves it as it is.
#[track_caller]
fn assert_unchanged(out: &str, body: &str) {
    assert_simplifies(out, body, body);
}

fn f32_text(v: f32) -> String {
    Literal::f32(v).to_string()
}

fn f32_bits_text(bits: u32) -> String {
    Literal::F32(bits).to_string()
}

// ---- constant folding ----

#[test]
fn integer_operations_on_literals_fold() {
    assert_simplifies("i32", "add($x, add(2i, 3i))", "add($x, 5i)");
    assert_simplifies("i32", "div(7i, 0i)", "7i");
    assert_simplifies("i32", "div(-2147483648i, -1i)", "-2147483648i");
    assert_simplifies("i32", "rem(-7i, 2i)", "-1i");
    assert_simplifies("i32", "shr(-8i, 33u)", "-4i");
    assert_simplifies("u32", "mul(4294967295u, 2u)", "4294967294u");
    assert_simplifies("u32", "select(lt(3i, -3i), 1u, 2u)", "2u");
}

#[test]
fn operations_on_non_literals_do_not_fold() {
    assert_unchanged("i32", "add($x, 5i)");
    assert_unchanged("u32", "shr($u, 3u)");
}

#[test]
fn float_operations_on_literals_fold_to_the_ieee_result() {
    let sum = f32_text(0.1f32 + 0.2f32);
    assert_simplifies("f32", "add($f, add(0.1, 0.2))", &format!("add($f, {sum})"));
    let q = f32_text(1.0f32 / 3.0f32);
    assert_simplifies("f32", "div(1.0, 3.0)", &q);
    // sqrt(-1) is the machine's default NaN, whatever its sign and payload: computed here, not assumed.
    let nan = f32_bits_text((-1.0f32).sqrt().to_bits());
    assert_simplifies("f32", "sqrt(-1.0)", &nan);
    let fma = f32_text(0.1f32.mul_add(10.0, -1.0));
    assert_simplifies("f32", "fma(0.1, 10.0, -1.0)", &fma);
    assert_ne!(
        fma,
        f32_text(0.1f32 * 10.0 - 1.0),
        "the test needs a case where fusing matters"
    );
    assert_simplifies("f32", "min(nan, 1.0)", "1.0");
    assert_simplifies("f32", "max(0.0, -0.0)", "-0.0");
    assert_simplifies("u32", "select(lt(nan, 1.0), 1u, 2u)", "2u");
    assert_simplifies("f32", "neg(0.0)", "-0.0");
}

#[test]
fn casts_and_bitcasts_of_literals_fold() {
    assert_simplifies("i32", "cast<i32>(nan)", "0i");
    assert_simplifies("i32", "cast<i32>(-3.9e9)", "-2147483648i");
    assert_simplifies("u32", "cast<u32>(-1i)", "4294967295u");
    assert_simplifies("u32", "bitcast<u32>(-0.0)", "2147483648u");
    let rounded = f32_text(16_777_217u32 as f32);
    assert_simplifies("f32", "cast<f32>(16777217u)", &rounded);
    assert_simplifies("u32", "select(cast<bool>(-0.0), 1u, 2u)", "2u");
}

// ---- algebraic identities ----

#[test]
fn float_identities_that_change_results_are_not_folded() {
    // x * 0.0 is NaN for inf and -0.0 for negative x; x + 0.0 is 0.0 for x = -0.0; x - x is NaN for inf;
    // (x + 1) + 2 is not x + 3 (rounding); x + -0.0 and x * 1.0 quiet a signalling NaN.
    assert_unchanged("f32", "mul($f, 0.0)");
    assert_unchanged("f32", "add($f, 0.0)");
    assert_unchanged("f32", "sub($f, $f)");
    assert_unchanged("f32", "add(add($f, 1.0), 2.0)");
    assert_unchanged("f32", "add($f, -0.0)");
    assert_unchanged("f32", "mul($f, 1.0)");
    assert_unchanged("f32", "div($f, 1.0)");
    assert_unchanged("u32", "select(eq($f, $f), 1u, 2u)");
}

#[test]
fn exact_float_identities_are_folded() {
    assert_simplifies("f32", "neg(neg($f))", "$f");
    assert_simplifies("f32", "abs(neg(abs($f)))", "abs($f)");
    assert_simplifies("f32", "min($f, $f)", "$f");
}

#[test]
fn integer_identities_are_folded() {
    assert_simplifies("i32", "add($x, 0i)", "$x");
    assert_simplifies("i32", "add(0i, $x)", "$x");
    assert_simplifies("i32", "sub($x, $x)", "0i");
    assert_simplifies("i32", "mul($x, 1i)", "$x");
    assert_simplifies("i32", "mul($x, 0i)", "0i");
    assert_simplifies("i32", "div($x, 0i)", "$x");
    assert_simplifies("i32", "rem($x, -1i)", "0i");
    assert_simplifies("u32", "and($u, 0u)", "0u");
    assert_simplifies("u32", "and($u, 4294967295u)", "$u");
    assert_simplifies("u32", "or($u, 0u)", "$u");
    assert_simplifies("u32", "xor($u, $u)", "0u");
    assert_simplifies("u32", "shl($u, 64u)", "$u");
    assert_simplifies("u32", "not(not($u))", "$u");
    assert_simplifies("u32", "select(or($pb, true), 1u, 2u)", "1u");
    assert_simplifies("u32", "select(eq($u, $u), 1u, 2u)", "1u");
    assert_simplifies("i32", "neg(neg($x))", "$x");
    assert_simplifies("i32", "abs(neg($x))", "abs($x)");
    assert_simplifies("u32", "abs(neg($u))", "neg($u)");
}

#[test]
fn near_identities_are_not_folded() {
    assert_unchanged("i32", "add($x, 1i)");
    assert_unchanged("i32", "mul($x, 2i)");
    assert_unchanged("i32", "rem($x, 2i)");
    assert_unchanged("u32", "and($u, 1u)");
    assert_unchanged("u32", "shl($u, 1u)");
    assert_unchanged("i32", "sub($x, cast<i32>($u))");
    // Dropping the loop would drop its fuel use: `mul(loop, 0)` keeps the loop.
    assert_unchanged(
        "i32",
        "mul(cast<i32>(while s = 0u { lt(s, $u) } do { add(s, 1u) }), 0i)",
    );
}

// ---- CSE ----

fn count_nodes(k: &Kernel, pred: impl Fn(&Expr) -> bool) -> usize {
    k.reachable()
        .into_iter()
        .filter(|&e| pred(&k.exprs[e]))
        .count()
}

#[test]
fn equal_scalar_expressions_are_one_node() {
    let src = kernel("i32", "add(mul($x, cast<i32>($u)), mul($x, cast<i32>($u)))");
    let before = parse(&src);
    assert_eq!(
        count_nodes(&before.kernels[0], |e| matches!(e, Expr::Cast { .. })),
        2
    );
    let m = simplify(before);
    let k = &m.kernels[0];
    assert_eq!(count_nodes(k, |e| matches!(e, Expr::Cast { .. })), 1);
    let Expr::Prim { args, .. } = &k.exprs[k.body] else {
        panic!("not an add: {}", print_module(&m))
    };
    assert_eq!(args[0], args[1]);
}

#[test]
fn equal_vector_expressions_stay_apart() {
    let src = kernel(
        "u32",
        "add(vec_index(vec_fill<4>($u), 1u), vec_index(vec_fill<4>($u), 2u))",
    );
    let m = simplify(parse(&src));
    let k = &m.kernels[0];
    assert_eq!(count_nodes(k, |e| matches!(e, Expr::VecFill { .. })), 2);
    // Their scalar operand is shared.
    assert_eq!(count_nodes(k, |e| matches!(e, Expr::Param(_))), 1);
}

// ---- dead lets ----

#[test]
fn unused_lets_are_removed() {
    assert_simplifies("i32", "let y = mul($x, 3i); let z = add(y, 1i); $x", "$x");
}

#[test]
fn unused_loops_are_kept() {
    assert_unchanged(
        "i32",
        "let r = while s = 0u { lt(s, $u) } do { add(s, 1u) }; $x",
    );
}

// ---- inlining ----

#[test]
fn single_use_lets_are_inlined() {
    assert_simplifies(
        "i32",
        "let y = mul($x, 3i); add(y, 1i)",
        "add(mul($x, 3i), 1i)",
    );
    assert_simplifies("i32", "let y = mul($x, 3i); y", "mul($x, 3i)");
    assert_simplifies("i32", "let y = $x; let z = y; add(z, z)", "add($x, $x)");
}

#[test]
fn lets_used_twice_or_in_a_loop_are_not_inlined() {
    assert_unchanged("i32", "let y = mul($x, 3i); add(y, y)");
    assert_unchanged(
        "i32",
        "let y = mul($x, 3i); while s = 0i { lt(s, 100i) } do { add(s, y) }",
    );
    // A vector read is not moved: it could end up after a write that consumes the vector.
    assert_unchanged(
        "u32",
        "let v = vec_fill<4>($u); let a = vec_index(v, 1u); let w = vec_write(v, 1u, 7u); add(a, vec_index(w, 1u))",
    );
}

// ---- projections ----

#[test]
fn projections_of_known_tuples_are_resolved() {
    assert_simplifies("i32", "($x, add($x, 1i)).1", "add($x, 1i)");
    assert_simplifies(
        "i32",
        "let t = ($x, mul($x, 2i)); add(t.0, t.1)",
        "add($x, mul($x, 2i))",
    );
    assert_simplifies(
        "i32",
        "let t = (($x, 1i), mul($x, 2i)); add(t.0.1, t.1)",
        "add(1i, mul($x, 2i))",
    );
}

#[test]
fn projections_that_would_drop_a_loop_are_kept() {
    assert_unchanged(
        "i32",
        "(while s = 0u { lt(s, $u) } do { add(s, 1u) }, $x).1",
    );
    assert_unchanged(
        "i32",
        "let t = if $pb { ($x, 1i) } else { (2i, $x) }; add(t.0, t.1)",
    );
}

// ---- branches ----

#[test]
fn known_and_redundant_branches_are_removed() {
    assert_simplifies("i32", "if true { $x } else { add($x, 1i) }", "$x");
    assert_simplifies(
        "i32",
        "if lt(2u, 1u) { $x } else { add($x, 1i) }",
        "add($x, 1i)",
    );
    assert_simplifies(
        "i32",
        "if $pb { add($x, 1i) } else { add($x, 1i) }",
        "add($x, 1i)",
    );
    assert_simplifies("i32", "select(false, $x, add($x, 1i))", "add($x, 1i)");
    assert_simplifies("i32", "select(lt($f, 1.0), $x, $x)", "$x");
    assert_simplifies(
        "u32",
        "select(if $pb { true } else { false }, 1u, 2u)",
        "select($pb, 1u, 2u)",
    );
    assert_simplifies(
        "u32",
        "select(select($pb, false, true), 1u, 2u)",
        "select(not($pb), 1u, 2u)",
    );
}

#[test]
fn unknown_or_effectful_branches_are_kept() {
    assert_unchanged("i32", "if $pb { $x } else { add($x, 1i) }");
    assert_unchanged("i32", "select($pb, $x, add($x, 1i))");
    // The condition runs a loop: it cannot be dropped even though both arms agree.
    assert_unchanged(
        "i32",
        "if lt(while s = 0u { lt(s, $u) } do { add(s, 1u) }, 3u) { $x } else { $x }",
    );
}

#[test]
fn a_loop_that_never_runs_is_its_initial_state() {
    assert_simplifies(
        "u32",
        "while s = ($u, 1u) { and(false, lt(s.0, 3u)) } do { (add(s.0, 1u), s.1) }.1",
        "1u",
    );
    assert_unchanged("u32", "while s = $u { lt(s, 3u) } do { add(s, 1u) }");
}

// ---- let floating ----

#[test]
fn loop_invariant_lets_float_out() {
    assert_simplifies(
        "u32",
        "while s = (0u, 0u) { lt(s.0, 4u) } do {
           let k = mul($u, 3u);
           (add(s.0, 1u), add(s.1, k))
         }.1",
        "let k = mul($u, 3u);
         while s = (0u, 0u) { lt(s.0, 4u) } do { (add(s.0, 1u), add(s.1, k)) }.1",
    );
    // Out of two loops at once, and a chain of invariant lets together (then `a`, used once, is inlined).
    assert_simplifies(
        "u32",
        "while s = 0u { lt(s, 4u) } do {
           while t = s { lt(t, 8u) } do {
             let a = mul($u, 3u);
             let b = add(a, 7u);
             add(t, b)
           }
         }",
        "let b = add(mul($u, 3u), 7u);
         while s = 0u { lt(s, 4u) } do { while t = s { lt(t, 8u) } do { add(t, b) } }",
    );
}

#[test]
fn variant_or_conditional_lets_stay_in_the_loop() {
    // Depends on the state.
    assert_unchanged(
        "u32",
        "while s = 0u { lt(s, 4u) } do { let k = mul(s, 3u); add(k, k) }",
    );
    // Depends on the outer loop's state: floats out of the inner loop only.
    assert_simplifies(
        "u32",
        "while s = 0u { lt(s, 4u) } do { while t = s { lt(t, 8u) } do { let k = mul(s, 3u); add(t, k) } }",
        "while s = 0u { lt(s, 4u) } do { let k = mul(s, 3u); while t = s { lt(t, 8u) } do { add(t, k) } }",
    );
    // Under an `if` in the loop: floating would evaluate it when the arm is not taken.
    assert_unchanged(
        "u32",
        "while s = 0u { lt(s, 4u) } do { if $pb { let k = mul($u, 3u); add(add(s, k), k) } else { add(s, 1u) } }",
    );
}

// ---- exactness on random modules ----

/// Grids for random kernels: 1D and 2D.
fn grid_for(k: &Kernel) -> (u32, u32) {
    if k.grid.dims == 2 {
        (3, 2)
    } else {
        (6, 1)
    }
}

fn check_random(seed: u64, cfg: &RandomConfig) -> usize {
    let m = random_module(seed, cfg);
    let stage = if cfg.lowered {
        Stage::Lowered
    } else {
        Stage::Source
    };
    verify_module(&m, &VerifyOptions { stage }).expect("random modules verify");
    let before = m.clone();
    let (after, _) = simplify_module(m, &SimplifyOptions::default()).expect("simplify");
    if let Err(e) = verify_module(&after, &VerifyOptions { stage }) {
        panic!(
            "seed {seed}: the result does not verify: {e:?}\nbefore:\n{}\nafter:\n{}",
            print_module(&before),
            print_module(&after)
        );
    }
    let mut runs = 0;
    for (k0, k1) in before.kernels.iter().zip(&after.kernels) {
        for input_seed in 0..3 {
            let inputs = random_inputs(k0, seed * 31 + input_seed, grid_for(k0));
            let (r0, r1) = (observe(run(k0, &inputs)), observe(run(k1, &inputs)));
            assert_eq!(
                r0,
                r1,
                "seed {seed}, inputs {input_seed}: results differ\nbefore:\n{}\nafter:\n{}",
                print_module(&before),
                print_module(&after)
            );
            runs += 1;
        }
    }
    runs
}

#[test]
fn random_modules_keep_their_results_bit_for_bit() {
    let cfg = RandomConfig::default();
    let runs: usize = (0..1000).map(|seed| check_random(seed, &cfg)).sum();
    assert_eq!(runs, 1000 * cfg.kernels * 3);
}

#[test]
fn random_lowered_modules_keep_their_results_bit_for_bit() {
    let cfg = RandomConfig {
        lowered: true,
        ..RandomConfig::default()
    };
    for seed in 0..300 {
        check_random(10_000 + seed, &cfg);
    }
}

#[test]
fn the_examples_keep_their_results() {
    for name in ["collatz", "image", "stack_dfs", "tuples"] {
        let path = format!("{}/../examples/{name}.lalo", env!("CARGO_MANIFEST_DIR"));
        let src = std::fs::read_to_string(&path).unwrap();
        let before = parse(&src);
        let after = simplify(before.clone());
        for (k0, k1) in before.kernels.iter().zip(&after.kernels) {
            let grid = k0.grid.default.unwrap_or((16, 1));
            let inputs = random_inputs(k0, 7, grid);
            assert_eq!(
                observe(run(k0, &inputs)),
                observe(run(k1, &inputs)),
                "{name}"
            );
        }
    }
}

// ---- idempotence ----

#[test]
fn simplifying_twice_is_simplifying_once() {
    let cfg = RandomConfig::default();
    for seed in 0..300 {
        let once = simplify(random_module(seed, &cfg));
        let twice = simplify(once.clone());
        assert!(
            modules_equal(&once, &twice),
            "seed {seed}\nonce:\n{}\ntwice:\n{}",
            print_module(&once),
            print_module(&twice)
        );
    }
}

#[test]
fn a_second_run_reports_one_iteration_and_no_rewrites() {
    let m = parse(
        &std::fs::read_to_string(format!(
            "{}/../examples/stack_dfs.lalo",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap(),
    );
    let once = simplify(m);
    let (_, reports) = simplify_module(once, &SimplifyOptions::default()).unwrap();
    assert_eq!(reports[0].iterations, 1);
    assert!(reports[0].fixpoint);
    assert_eq!(reports[0].counts.to_string(), "nothing");
}

#[test]
fn the_iteration_limit_is_respected_and_reported() {
    // Each round exposes one more tuple to split: a chain that needs several rounds.
    let src = kernel("i32", "let a = ($x, ($x, ($x, ($x, 1i)))); a.1.1.1.1");
    let m = parse(&src);
    let (_, reports) = simplify_module(m.clone(), &SimplifyOptions { max_iterations: 1 }).unwrap();
    assert_eq!(reports[0].iterations, 1);
    assert!(!reports[0].fixpoint);
    assert!(
        reports[0].to_string().contains("no fixpoint"),
        "{}",
        reports[0]
    );
    let (_, reports) = simplify_module(m, &SimplifyOptions::default()).unwrap();
    assert!(reports[0].fixpoint);
    assert!(reports[0].iterations >= 2);
}

// ---- deep inputs ----

#[test]
fn deep_expressions_do_not_overflow_the_stack() {
    const DEPTH: i32 = 200_000;
    let mut b = KernelBuilder::new("deep", 1);
    b.output::<i32>("o");
    let mut e = b.lit(0i32);
    for _ in 0..DEPTH {
        let one = b.lit(1i32);
        e = b.add(one, e);
    }
    let k = b.finish(e);
    let (k, report) = simplify_kernel(k, &SimplifyOptions::default()).unwrap();
    assert!(report.fixpoint);
    assert_eq!(k.exprs[k.body], Expr::Const(Literal::I32(DEPTH)));
}

#[test]
fn long_let_chains_do_not_overflow_the_stack() {
    const LEN: usize = 100_000;
    let mut b = KernelBuilder::new("chain", 1);
    b.output::<u32>("o");
    let x = b.global_id_x();
    fn chain(
        b: &mut KernelBuilder,
        x: lalo_ir::builder::Ex<u32>,
        n: usize,
    ) -> lalo_ir::builder::Ex<u32> {
        // Iterative construction is not possible with closures; recursion here is the test's, given room
        // on the stack as the passes' walks are.
        lalo_ir::stack::with_room(|| {
            if n == 0 {
                return x;
            }
            let one = b.lit(1u32);
            let v = b.add(x, one);
            b.let_("y", v, |b, y| {
                let two = b.lit(2u32);
                let z = b.mul(y, two);
                let w = b.add(z, y);
                chain(b, w, n - 1)
            })
        })
    }
    let body = chain(&mut b, x, LEN);
    let k = b.finish(body);
    let nodes = k.reachable_nodes();
    let (k, report) = simplify_kernel(k, &SimplifyOptions::default()).unwrap();
    assert!(report.fixpoint, "{report}");
    // Every `y` is used twice, so every let stays; only the constants `1u` and `2u` of each level merge.
    assert_eq!(k.reachable_nodes(), nodes - 2 * LEN + 2);
}
