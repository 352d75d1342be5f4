//! lower-locals: semantics preserved bit for bit (examples and random kernels, every approach), no vector
//! left after expand-tuples and global-stack, the shapes each lowering promises, and its errors.

use lalo_backends::inputs::{random_inputs, Inputs};
use lalo_backends::interp::{run_kernel, InterpOptions};
use lalo_ir::linearity::Linearity;
use lalo_ir::random::{random_module, RandomConfig};
use lalo_ir::text::parse_module;
use lalo_ir::verify::{verify_kernel, Stage, VerifyOptions};
use lalo_ir::{BoundsPolicy, Expr, ExprId, Kernel, Module, PrimOp};
use lalo_passes::lower::{lower_kernel, Approach, Layout, Spill, Variant, LOWER_LOCALS};
use lalo_passes::simplify::{simplify_kernel, SimplifyOptions};
use lalo_passes::{PassError, PassOptions};
use proptest::prelude::*;

const APPROACHES: [Approach; 9] = Approach::ALL;

fn parse(src: &str) -> Module {
    parse_module(src).unwrap_or_else(|e| panic!("test source does not parse: {e:?}"))
}

fn lower(k: &Kernel, a: Approach) -> Result<Kernel, PassError> {
    lower_kernel(k, a, BoundsPolicy::Restrict, &mut Vec::new())
}

/// The lowering followed by the simplifier, which must keep both the invariants and the outputs.
fn simplified(k: &Kernel) -> Kernel {
    simplify_kernel(k.clone(), &SimplifyOptions::default())
        .unwrap_or_else(|e| panic!("simplify failed on `{}`: {e}", k.name))
        .0
}

fn grid(k: &Kernel, seed: u64) -> (u32, u32) {
    match (k.grid.dims, seed % 2) {
        (1, 0) => (13, 1),
        (1, _) => (3, 1),
        (_, 0) => (5, 3),
        _ => (2, 4),
    }
}

/// Checks the lowering's invariants and that it computes exactly what `k` computes on `inputs`.
fn check_same(k: &Kernel, lowered: &Kernel, a: Approach, inputs: &Inputs) {
    let stage = match a {
        Approach::VectorLocals
        | Approach::Hybrid {
            spill: Spill::Local,
            ..
        } => Stage::Source,
        _ => Stage::NoVecs,
    };
    if let Err(errs) = verify_kernel(lowered, &VerifyOptions { stage }) {
        panic!("{a:?} of `{}` does not verify: {errs:?}", k.name);
    }
    if stage == Stage::NoVecs {
        assert_no_vecs(lowered);
    }
    let opts = InterpOptions {
        threads: 1,
        ..InterpOptions::default()
    };
    let before = run_kernel(k, inputs, &opts);
    let after = run_kernel(lowered, inputs, &opts);
    match (before, after) {
        (Ok(b), Ok(l)) => {
            let b: Vec<&[u32]> = b.iter().map(|o| o.as_u32()).collect();
            let l: Vec<&[u32]> = l.iter().map(|o| o.as_u32()).collect();
            assert_eq!(b, l, "{a:?} changed the outputs of `{}`", k.name);
        }
        (Err(_), Err(_)) => {}
        (b, l) => panic!(
            "{a:?} of `{}`: before {:?}, after {:?}",
            k.name,
            b.err(),
            l.err()
        ),
    }
}

/// A direct scan: no vec node reachable, and (through the verifier's types) no vec-typed node.
fn assert_no_vecs(k: &Kernel) {
    let info = verify_kernel(
        k,
        &VerifyOptions {
            stage: Stage::Lowered,
        },
    )
    .expect("lowered kernel verifies");
    for e in k.reachable() {
        assert!(
            !matches!(
                k.expr(e),
                Expr::VecFill { .. } | Expr::VecIndex { .. } | Expr::VecWrite { .. }
            ),
            "a vec node remains in `{}`",
            k.name
        );
        assert!(
            !info.ty(e).contains_vec(),
            "a vec-typed node remains in `{}`",
            k.name
        );
    }
}

fn examples() -> Vec<(String, Module)> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
    let mut out = Vec::new();
    for entry in std::fs::read_dir(&dir).expect("examples folder") {
        let path = entry.expect("examples entry").path();
        if path.extension().is_some_and(|x| x == "lalo") {
            let text = std::fs::read_to_string(&path).expect("example readable");
            out.push((path.display().to_string(), parse(&text)));
        }
    }
    assert!(
        out.len() >= 4,
        "expected the example files, found {}",
        out.len()
    );
    out
}

#[test]
fn examples_keep_their_outputs_under_every_approach() {
    for (file, m) in examples() {
        for k in &m.kernels {
            for a in APPROACHES {
                let lowered = lower(k, a).unwrap_or_else(|e| panic!("{file}: {a:?}: {e}"));
                let both = simplified(&lowered);
                for seed in 0..3 {
                    let inputs = random_inputs(k, seed, grid(k, seed));
                    check_same(k, &lowered, a, &inputs);
                    check_same(k, &both, a, &inputs);
                }
            }
        }
    }
}

/// Lowers every kernel of a random module with every approach and compares; returns (accepted, rejected) by
/// global-stack.
fn check_random(seed: u64) -> (u32, u32) {
    let m = random_module(seed, &RandomConfig::default());
    let (mut accepted, mut rejected) = (0, 0);
    for k in &m.kernels {
        let info = verify_kernel(k, &VerifyOptions::default()).expect("random kernels verify");
        let linear = Linearity::analyze(k, &info).is_linear();
        let inputs = random_inputs(k, seed, grid(k, seed));
        for a in APPROACHES {
            match lower(k, a) {
                Ok(lowered) => {
                    if matches!(a, Approach::GlobalStack(_)) {
                        assert!(
                            linear,
                            "global-stack accepted a non-linear kernel (seed {seed})"
                        );
                        accepted += 1;
                    }
                    check_same(k, &lowered, a, &inputs);
                    check_same(k, &simplified(&lowered), a, &inputs);
                }
                Err(e) => {
                    assert!(
                        a.needs_linear() && !linear,
                        "{a:?} failed on seed {seed}: {e}"
                    );
                    assert!(
                        e.message.contains(&format!("{a} needs each vec used once"))
                            || e.message
                                .contains(&format!("{} needs each vec used once", a.family())),
                        "{e}"
                    );
                    rejected += 1;
                }
            }
        }
    }
    (accepted, rejected)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1000, ..ProptestConfig::default() })]

    #[test]
    fn random_kernels_keep_their_outputs(seed in any::<u64>()) {
        check_random(seed);
    }
}

/// Every hybrid window length from 1 to 3 (so that most random vectors are split) on a random module.
fn check_random_hybrid(seed: u64) {
    let m = random_module(seed, &RandomConfig::default());
    for k in &m.kernels {
        let info = verify_kernel(k, &VerifyOptions::default()).expect("random kernels verify");
        let linear = Linearity::analyze(k, &info).is_linear();
        let inputs = random_inputs(k, seed, grid(k, seed));
        for regs in 1..=3 {
            for spill in [Spill::Local, Spill::Global] {
                let a = Approach::Hybrid { spill, k: regs };
                match lower(k, a) {
                    Ok(lowered) => {
                        check_same(k, &lowered, a, &inputs);
                        check_same(k, &simplified(&lowered), a, &inputs);
                    }
                    Err(e) => assert!(spill == Spill::Global && !linear, "{a} on seed {seed}: {e}"),
                }
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn random_kernels_keep_their_outputs_under_short_hybrid_windows(seed in any::<u64>()) {
        check_random_hybrid(seed);
    }
}

/// A stack of `n` entries pushed to depth `n` and popped back, with the depth walking up and down.
fn push_pop_kernel(n: u32) -> Kernel {
    let src = format!(
        "kernel k dims(1) grid(8) {{
  output o: u32;
  let s = while st = (vec_fill<{n}>(0u), 0u, 0u) {{ lt(st.2, {steps}u) }} do {{
    let up = lt(rem(add(st.2, global_id.x), 3u), 2u);
    let sp = st.1;
    if up {{
      (vec_write(st.0, sp, add(mul(st.2, 7u), 1u)), min(add(sp, 1u), {last}u), add(st.2, 1u))
    }} else {{
      let p = sub(max(sp, 1u), 1u);
      (vec_write(st.0, p, add(vec_index(st.0, p), vec_index(st.0, 0u))), p, add(st.2, 1u))
    }}
  }};
  add(add(vec_index(s.0, 0u), vec_index(s.0, {last}u)), vec_index(s.0, rem(global_id.x, {n}u)))
}}",
        steps = 3 * n,
        last = n - 1
    );
    parse(&src).kernels.remove(0)
}

#[test]
fn hybrid_is_exact_at_every_window_length_up_to_the_stack() {
    for n in [1, 2, 5, 8, 13] {
        let k = push_pop_kernel(n);
        for regs in 1..=(n as u8 + 1) {
            for spill in [Spill::Local, Spill::Global] {
                let a = Approach::Hybrid { spill, k: regs };
                let lowered = lower(&k, a).unwrap_or_else(|e| panic!("{a} at n={n}: {e}"));
                for seed in 0..2 {
                    let inputs = random_inputs(&k, seed, (8, 1));
                    check_same(&k, &lowered, a, &inputs);
                    check_same(&k, &simplified(&lowered), a, &inputs);
                }
            }
        }
    }
}

#[test]
fn hybrid_splits_only_the_vectors_longer_than_its_window() {
    let vecs = |k: &Kernel| {
        let info = verify_kernel(k, &VerifyOptions::default()).unwrap();
        let mut lens: Vec<u32> = k
            .reachable()
            .into_iter()
            .filter_map(|e| match info.ty(e) {
                lalo_ir::Type::Vec { len, .. } => Some(*len),
                _ => None,
            })
            .collect();
        lens.sort();
        lens.dedup();
        lens
    };
    let k = access_kernel(8, true);
    let local = |regs| Approach::Hybrid {
        spill: Spill::Local,
        k: regs,
    };
    // k = 3: the window is three scalars and the vector stays whole in memory; k = 8: no vector is left.
    assert_eq!(vecs(&lower(&k, local(3)).unwrap()), vec![8]);
    assert!(vecs(&lower(&k, local(8)).unwrap()).is_empty());
    // The window is a tuple of k scalars beside the base and the memory vector.
    let lowered = lower(&k, local(3)).unwrap();
    let info = verify_kernel(&lowered, &VerifyOptions::default()).unwrap();
    let triple = lowered
        .reachable()
        .into_iter()
        .any(|e| info.ty(e).to_string() == "((f32, f32, f32), u32, vec<f32, 8>)");
    assert!(
        triple,
        "no window triple in {}",
        lalo_ir::text::print_kernel(&lowered)
    );
    // spill=global leaves no vector, and its scratch is one slab of 8 words per invocation.
    let global = lower(
        &k,
        Approach::Hybrid {
            spill: Spill::Global,
            k: 3,
        },
    )
    .unwrap();
    assert_no_vecs(&global);
    assert_eq!(global.scratch.map(|s| s.per_invocation), Some(8));
}

#[test]
fn global_stack_accepts_most_random_kernels() {
    let (mut accepted, mut rejected) = (0, 0);
    for seed in 0..300 {
        let (a, r) = check_random(seed);
        accepted += a;
        rejected += r;
    }
    eprintln!(
        "global-stack accepted {accepted} and rejected {rejected} lowerings of random kernels"
    );
    assert!(
        accepted > 4 * rejected,
        "global-stack accepted {accepted} and rejected {rejected} lowerings"
    );
}

/// A kernel `vec_index(vec_fill<N>(x), i)` or a write followed by a read, over `f32` elements.
fn access_kernel(n: u32, write: bool) -> Kernel {
    let body = if write {
        format!("vec_index(vec_write(vec_fill<{n}>(1.5), global_id.x, -0.0), 0u)")
    } else {
        format!("vec_index(vec_fill<{n}>(1.5), global_id.x)")
    };
    let src = format!("kernel k dims(1) grid(8) {{ output o: f32; {body} }}");
    parse(&src).kernels.remove(0)
}

fn count(k: &Kernel, pred: impl Fn(&Expr) -> bool) -> usize {
    k.reachable()
        .into_iter()
        .filter(|&e| pred(k.expr(e)))
        .count()
}

/// Longest chain of nested selects through their value operands.
fn select_depth(k: &Kernel, e: ExprId) -> u32 {
    match k.expr(e) {
        Expr::Prim {
            op: PrimOp::Select,
            args,
        } => 1 + select_depth(k, args[1]).max(select_depth(k, args[2])),
        other => other
            .children()
            .into_iter()
            .map(|c| select_depth(k, c))
            .max()
            .unwrap_or(0),
    }
}

#[test]
fn binary_ladder_has_logarithmic_depth() {
    for n in 1..=70u32 {
        let lowered = lower(
            &access_kernel(n, false),
            Approach::ExpandTuples(Variant::Binary),
        )
        .unwrap();
        // ceil(log2 n) as the smallest d with 2^d >= n.
        let expected = (0..).find(|d| 1u64 << d >= u64::from(n)).unwrap();
        assert_eq!(select_depth(&lowered, lowered.body), expected, "n = {n}");
        let linear = lower(
            &access_kernel(n, false),
            Approach::ExpandTuples(Variant::Linear),
        )
        .unwrap();
        assert_eq!(select_depth(&linear, linear.body), n - 1, "linear, n = {n}");
    }
}

#[test]
fn selects_and_conditionals_per_access() {
    let selects = |e: &Expr| {
        matches!(
            e,
            Expr::Prim {
                op: PrimOp::Select,
                ..
            }
        )
    };
    let conds = |e: &Expr| matches!(e, Expr::Cond { .. });
    for n in [1u32, 2, 3, 7, 16, 33] {
        let read = access_kernel(n, false);
        let write = access_kernel(n, true);
        let nn = n as usize;
        let lin = lower(&read, Approach::ExpandTuples(Variant::Linear)).unwrap();
        assert_eq!(count(&lin, selects), nn - 1);
        let bin = lower(&read, Approach::ExpandTuples(Variant::Binary)).unwrap();
        assert_eq!(
            count(&bin, selects),
            nn - 1,
            "a ladder over n leaves has n - 1 selects"
        );
        let tree = lower(&read, Approach::ExpandTuples(Variant::CondTree)).unwrap();
        assert_eq!((count(&tree, conds), count(&tree, selects)), (nn - 1, 0));
        // A write is n selects (one per position) then a read.
        let lin = lower(&write, Approach::ExpandTuples(Variant::Linear)).unwrap();
        let per_write = if n == 1 { 0 } else { nn };
        assert_eq!(count(&lin, selects), per_write + nn - 1);
        // cond-tree: n - 1 conditionals, each branch a whole n-tuple, so n * n components in all.
        let tree = lower(&write, Approach::ExpandTuples(Variant::CondTree)).unwrap();
        assert_eq!(count(&tree, conds), 2 * (nn - 1));
        let tuples: Vec<usize> = Kernel::reachable(&tree)
            .into_iter()
            .filter_map(|e| match tree.expr(e) {
                Expr::Tuple(xs) => Some(xs.len()),
                _ => None,
            })
            .collect();
        // n rebuilt tuples and the fill's tuple, each of n components.
        assert_eq!(tuples, vec![nn; nn + 1], "n = {n}");
    }
}

#[test]
fn cond_tree_text_grows_quadratically_with_n() {
    let size = |n| {
        let k = lower(
            &access_kernel(n, true),
            Approach::ExpandTuples(Variant::CondTree),
        )
        .unwrap();
        lalo_ir::text::print_module(&Module { kernels: vec![k] }).len() as f64
    };
    // Doubling n about quadruples a quadratic size; a linear one would only double.
    let ratio = size(64) / size(32);
    assert!(
        ratio > 3.2,
        "cond-tree text grew by {ratio} from n = 32 to 64"
    );
    let lin = |n| {
        let k = lower(
            &access_kernel(n, true),
            Approach::ExpandTuples(Variant::Linear),
        )
        .unwrap();
        lalo_ir::text::print_module(&Module { kernels: vec![k] }).len() as f64
    };
    let ratio = lin(64) / lin(32);
    assert!(ratio < 2.5, "linear text grew by {ratio} from n = 32 to 64");
}

#[test]
fn global_stack_scratch_is_exactly_one_slab_per_invocation() {
    let stack_dfs = examples()
        .into_iter()
        .find(|(f, _)| f.ends_with("stack_dfs.lalo"))
        .expect("stack_dfs example")
        .1;
    let k = &stack_dfs.kernels[0];
    for layout in [Layout::ThreadMajor, Layout::Interleaved] {
        let lowered = lower(k, Approach::GlobalStack(layout)).unwrap();
        let s = lowered.scratch.expect("a scratch buffer");
        assert_eq!(s.elem, lalo_ir::Scalar::U32);
        // One vec<u32, 16> carried through the loop: a single region of 16 words.
        assert_eq!(s.per_invocation, 16);
        assert_eq!(s.bytes(256), 256 * 16 * 4);
    }
    // Two vectors alive at once need two regions; the sum of their lengths.
    let two = parse(
        "kernel k dims(1) grid(4) { output o: i32;
           let a = vec_write(vec_fill<3>(1i), global_id.x, 2i);
           let b = vec_write(vec_fill<5>(7i), 4u, vec_index(a, 2u));
           add(vec_index(a, global_id.x), vec_index(b, 0u)) }",
    );
    let k = &two.kernels[0];
    let lowered = lower(k, Approach::GlobalStack(Layout::Interleaved)).unwrap();
    assert_eq!(lowered.scratch.unwrap().per_invocation, 8);
    // The interpreter fails on any access outside the buffer, so this also checks every offset is inside.
    check_same(
        k,
        &lowered,
        Approach::GlobalStack(Layout::Interleaved),
        &random_inputs(k, 1, (9, 1)),
    );
    // No vector: no scratch.
    let plain = parse("kernel k dims(1) grid(4) { output o: u32; global_id.x }");
    let lowered = lower(
        &plain.kernels[0],
        Approach::GlobalStack(Layout::ThreadMajor),
    )
    .unwrap();
    assert_eq!(lowered.scratch, None);
}

#[test]
fn global_stack_copies_where_regions_meet() {
    // Arms from different allocations, a state swap, and a state reset from a let: each needs a copy.
    let src = "kernel k dims(1) grid(4) { output o: u32;
        let x = global_id.x;
        let a = vec_fill<2>(x);
        let r = while s = (0u, a, vec_fill<2>(5u)) { lt(s.0, add(x, 2u)) } do {
          let t = if eq(and(s.0, 1u), 0u) { vec_write(s.2, s.0, s.0) } else { vec_fill<2>(9u) };
          (add(s.0, 1u), t, vec_write(s.1, 1u, add(vec_index(s.1, 1u), 1u)))
        };
        add(mul(vec_index(r.1, 0u), 100u), add(mul(vec_index(r.1, 1u), 10u), vec_index(r.2, 1u))) }";
    let k = &parse(src).kernels[0];
    for layout in [Layout::ThreadMajor, Layout::Interleaved] {
        let lowered = lower(k, Approach::GlobalStack(layout)).unwrap();
        for seed in 0..2 {
            check_same(
                k,
                &lowered,
                Approach::GlobalStack(layout),
                &random_inputs(k, seed, (6, 1)),
            );
        }
    }
}

#[test]
fn global_stack_rejects_a_read_after_a_write() {
    let src = "kernel k dims(1) grid(4) {\n  output o: u32;\n  let v = vec_fill<4>(0u);\n  let w = vec_write(v, 0u, 1u);\n  add(vec_index(w, 0u), vec_index(v, 1u))\n}";
    let k = &parse(src).kernels[0];
    let err = lower(k, Approach::GlobalStack(Layout::ThreadMajor)).unwrap_err();
    // The write is on line 4, column 11; the stale read on line 5, column 25.
    assert_eq!(
        err.message,
        "vec value `v` is used after it was written at 4:11; global-stack needs each vec used once"
    );
    assert_eq!((err.span.line, err.span.col), (5, 25));
    assert_eq!(err.kernel.as_deref(), Some("k"));
    // The other approaches accept it, and vector-locals notes the copy.
    let mut notes = Vec::new();
    lower_kernel(
        k,
        Approach::VectorLocals,
        BoundsPolicy::Restrict,
        &mut notes,
    )
    .unwrap();
    assert!(
        notes
            .iter()
            .any(|n| n.contains("`v`") && n.contains("4:11")),
        "{notes:?}"
    );
    assert!(notes.iter().any(|n| n.contains("vec4<u32>")), "{notes:?}");
    for a in &APPROACHES[..3] {
        let lowered = lower(k, *a).unwrap();
        check_same(k, &lowered, *a, &random_inputs(k, 0, (4, 1)));
    }
}

#[test]
fn vector_locals_leaves_the_ir_and_names_the_forms() {
    let (_, m) = examples()
        .into_iter()
        .find(|(f, _)| f.ends_with("stack_dfs.lalo"))
        .unwrap();
    let pass = (LOWER_LOCALS.create)(&options(&[("approach", "vector-locals")])).unwrap();
    let (out, stats) = pass.run(m.clone()).unwrap();
    assert_eq!(
        lalo_ir::text::print_module(&out),
        lalo_ir::text::print_module(&m)
    );
    assert_eq!(
        stats.notes,
        vec!["kernel `stack_dfs`: vec<u32, 16> becomes a local array<u32, 16>".to_string()]
    );
}

fn options(kv: &[(&str, &str)]) -> PassOptions {
    PassOptions(
        kv.iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect(),
    )
}

#[test]
fn options_are_checked() {
    let ok = |kv: &[(&str, &str)]| Approach::from_options(&options(kv));
    assert_eq!(
        ok(&[("approach", "expand-tuples")]),
        Ok(Approach::ExpandTuples(Variant::Binary))
    );
    assert_eq!(
        ok(&[("approach", "expand-tuples"), ("variant", "cond-tree")]),
        Ok(Approach::ExpandTuples(Variant::CondTree))
    );
    assert_eq!(
        ok(&[("approach", "global-stack")]),
        Ok(Approach::GlobalStack(Layout::ThreadMajor))
    );
    assert_eq!(
        ok(&[("approach", "global-stack"), ("layout", "interleaved")]),
        Ok(Approach::GlobalStack(Layout::Interleaved))
    );
    let err = |kv: &[(&str, &str)]| ok(kv).unwrap_err();
    assert!(err(&[]).contains("missing option `approach`"));
    assert!(err(&[("approach", "stack")]).contains("`approach=stack` is not one of"));
    assert!(err(&[("approach", "global-stack"), ("variant", "linear")])
        .contains("`variant=linear` does not apply to approach=global-stack"));
    assert!(
        err(&[("approach", "expand-tuples"), ("layout", "interleaved")])
            .contains("`layout=interleaved` does not apply")
    );
    assert!(err(&[("approach", "vector-locals"), ("variant", "binary")]).contains("does not apply"));
    assert!(
        err(&[("approach", "expand-tuples"), ("depth", "3")]).contains("unknown option `depth`")
    );
    assert!((LOWER_LOCALS.create)(&options(&[("approach", "nope")])).is_err());
    assert_eq!(
        ok(&[("approach", "hybrid"), ("k", "2")]),
        Ok(Approach::Hybrid {
            spill: Spill::Local,
            k: 2
        })
    );
    assert!(err(&[("approach", "hybrid"), ("k", "0")]).contains("`k=0` is not one of"));
    assert!(err(&[("approach", "expand-tuples"), ("k", "2")])
        .contains("`k=2` does not apply to approach=expand-tuples (only to approach=hybrid)"));
    assert!(err(&[("approach", "hybrid"), ("spill", "shared")])
        .contains("`spill=shared` is not one of"));
}

#[test]
fn the_registry_names_each_lowering_once_and_parses_its_names_back() {
    let names: Vec<String> = Approach::ALL.iter().map(Approach::to_string).collect();
    assert_eq!(
        names,
        [
            "expand-tuples/linear",
            "expand-tuples/binary",
            "expand-tuples/cond-tree",
            "global-stack/thread-major",
            "global-stack/interleaved",
            "vector-locals",
            "workgroup-stack",
            "hybrid(4)/local",
            "hybrid(4)/global",
        ]
    );
    for a in Approach::ALL {
        assert_eq!(a.to_string().parse::<Approach>(), Ok(a));
        assert_eq!(Approach::from_pair(a.family(), a.variant()), Ok(a));
        assert_eq!(Approach::from_options(&a.options()), Ok(a));
    }
    // The option values `lalo passes` lists come from the registry.
    let values = |name: &str| {
        let o = LOWER_LOCALS
            .options
            .iter()
            .find(|o| o.name == name)
            .unwrap();
        (o.values.to_vec(), o.default)
    };
    assert_eq!(
        values("approach"),
        (
            vec![
                "expand-tuples",
                "global-stack",
                "vector-locals",
                "workgroup-stack",
                "hybrid"
            ],
            None
        )
    );
    assert_eq!(values("spill"), (vec!["local", "global"], Some("local")));
    assert_eq!(values("k").1, Some("4"));
    // Another window length is a lowering of its own, named and parsed back with it.
    let six = Approach::Hybrid {
        spill: Spill::Global,
        k: 6,
    };
    assert_eq!(six.to_string(), "hybrid(6)/global");
    assert_eq!("hybrid(6)/global".parse::<Approach>(), Ok(six));
    assert_eq!(Approach::from_options(&six.options()), Ok(six));
    assert!("hybrid(0)/local".parse::<Approach>().is_err());
    assert!("hybrid(17)/local".parse::<Approach>().is_err());
    assert!("hybrid(4)/shared".parse::<Approach>().is_err());
    assert_eq!(
        values("variant"),
        (vec!["linear", "binary", "cond-tree"], Some("binary"))
    );
    assert_eq!(
        values("layout"),
        (vec!["thread-major", "interleaved"], Some("thread-major"))
    );
}

#[test]
fn the_command_line_pair_chooses_a_lowering_or_says_why_not() {
    assert_eq!(
        Approach::from_pair("expand-tuples", None),
        Ok(Approach::ExpandTuples(Variant::Binary))
    );
    assert_eq!(
        Approach::from_pair("global-stack", None),
        Ok(Approach::GlobalStack(Layout::ThreadMajor))
    );
    let err = |a: &str, v: Option<&str>| Approach::from_pair(a, v).unwrap_err().to_string();
    assert_eq!(
        err("unroll", None),
        "unknown approach `unroll`: expand-tuples, global-stack, vector-locals, workgroup-stack or hybrid"
    );
    assert_eq!(
        err("vector-locals", Some("x")),
        "vector-locals has no variants (got `x`)"
    );
    assert_eq!(
        err("expand-tuples", Some("interleaved")),
        "expand-tuples has no variant `interleaved`: linear, binary or cond-tree"
    );
    let e = "expand-tuples".parse::<Approach>().unwrap_err().to_string();
    assert!(
        e.starts_with("unknown lowering `expand-tuples`; known: expand-tuples/linear, "),
        "{e}"
    );
}

#[test]
fn the_ready_pipeline_is_the_lowering_then_simplify() {
    let a = Approach::GlobalStack(Layout::Interleaved);
    assert_eq!(
        a.pipeline(BoundsPolicy::Restrict).to_string(),
        "lower-locals(approach=global-stack,layout=interleaved),simplify"
    );
    assert_eq!(
        Approach::VectorLocals
            .lower_pipeline(BoundsPolicy::Restrict)
            .to_string(),
        "lower-locals(approach=vector-locals)"
    );
    for a in Approach::ALL {
        // The text form parses back to the same pipeline.
        let text = a.pipeline(BoundsPolicy::Restrict).to_string();
        let parsed = lalo_passes::parse_pipeline(&text).unwrap();
        assert_eq!(parsed.to_string(), text);
    }
}

#[test]
fn global_stack_twice_is_an_error() {
    let (_, m) = examples()
        .into_iter()
        .find(|(f, _)| f.ends_with("stack_dfs.lalo"))
        .unwrap();
    let k = lower(&m.kernels[0], Approach::GlobalStack(Layout::ThreadMajor)).unwrap();
    let err = lower(&k, Approach::GlobalStack(Layout::ThreadMajor)).unwrap_err();
    assert!(err.message.contains("already lowered"), "{err}");
}

#[test]
fn deep_programs_do_not_overflow_the_stack() {
    // 20,000 nested writes, built directly (the parser has its own nesting limit): every walk must grow its
    // stack rather than overflow.
    use lalo_ir::{Grid, Literal, Output, Scalar};
    let mut k = Kernel::new("deep", Grid::default());
    k.outputs.push(Output {
        name: "o".into(),
        elem: Scalar::U32,
    });
    let one = k.add(Expr::Const(Literal::U32(1)));
    let mut v = k.add(Expr::VecFill { len: 4, value: one });
    for i in 0..20_000u32 {
        let index = k.add(Expr::Const(Literal::U32(i % 5)));
        let value = k.add(Expr::Const(Literal::U32(i)));
        v = k.add(Expr::VecWrite {
            vec: v,
            index,
            value,
        });
    }
    let x = k.add(Expr::GlobalId(lalo_ir::Axis::X));
    k.body = k.add(Expr::VecIndex { vec: v, index: x });
    for a in APPROACHES {
        let lowered = std::thread::Builder::new()
            .stack_size(256 * 1024)
            .spawn({
                let k = k.clone();
                move || lower(&k, a).map(|l| l.reachable_nodes())
            })
            .unwrap()
            .join()
            .expect("lowering a deep kernel on a small stack");
        assert!(lowered.unwrap() > 20_000, "{a:?}");
    }
}
