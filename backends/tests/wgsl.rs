//! The WGSL backend over every lowering of the examples and of random modules: every output re-parses
//! through naga's WGSL front end and validates; shape assertions per lowering; in-place updates; errors;
//! snapshots of the text per example and lowering.

mod in_memory;
mod lowered;

use lalo_backends::structured::BuildError;
use lalo_backends::wgsl::{emit, emit_module, WgslError, WgslOptions, MAX_FUNCTION_SPACE_BYTES};
use lalo_ir::random::{random_kernel, RandomConfig};
use lalo_ir::text::parse_module;
use lalo_ir::{BoundsPolicy, Expr, Kernel, Module};
use naga::valid::{Capabilities, ValidationFlags, Validator};
use std::path::Path;

fn opts(bounds: BoundsPolicy) -> WgslOptions {
    WgslOptions {
        bounds,
        ..WgslOptions::default()
    }
}

/// Emits `k` and checks that the text parses back through naga and validates; returns the text.
fn check(k: &Kernel, o: &WgslOptions) -> String {
    let text = emit(k, o).unwrap_or_else(|e| panic!("kernel `{}`: {e}", k.name));
    let module = naga::front::wgsl::parse_str(&text)
        .unwrap_or_else(|e| panic!("kernel `{}`: {}\n{text}", k.name, e.emit_to_string(&text)));
    Validator::new(ValidationFlags::all(), Capabilities::default())
        .validate(&module)
        .unwrap_or_else(|e| panic!("kernel `{}`: {}\n{text}", k.name, e.emit_to_string(&text)));
    text
}

fn kernels(src: &str) -> Vec<Kernel> {
    parse_module(src).expect("test source parses").kernels
}

fn one(src: &str) -> Kernel {
    kernels(src).remove(0)
}

/// Every `Store` statement in `block` and the blocks inside it, as `(pointer, value, inside a loop)`.
fn stores(
    block: &naga::Block,
    in_loop: bool,
    out: &mut Vec<(
        naga::Handle<naga::Expression>,
        naga::Handle<naga::Expression>,
        bool,
    )>,
) {
    for st in block.iter() {
        match st {
            naga::Statement::Store { pointer, value } => out.push((*pointer, *value, in_loop)),
            naga::Statement::Block(b) => stores(b, in_loop, out),
            naga::Statement::If { accept, reject, .. } => {
                stores(accept, in_loop, out);
                stores(reject, in_loop, out);
            }
            naga::Statement::Loop {
                body, continuing, ..
            } => {
                stores(body, true, out);
                stores(continuing, true, out);
            }
            naga::Statement::Switch { cases, .. } => {
                cases.iter().for_each(|c| stores(&c.body, in_loop, out))
            }
            _ => {}
        }
    }
}

/// Assignments of a whole array from another variable (`a = b;`), each a copy of a vector: `(in all, inside
/// a loop)`.
fn array_copies(m: &naga::Module) -> (usize, usize) {
    let f = &m.entry_points[0].function;
    let mut all = Vec::new();
    stores(&f.body, false, &mut all);
    let copies: Vec<bool> = all
        .into_iter()
        .filter(|&(_, value, _)| match f.expressions[value] {
            naga::Expression::Load { pointer } => match f.expressions[pointer] {
                naga::Expression::LocalVariable(v) => matches!(
                    m.types[f.local_variables[v].ty].inner,
                    naga::TypeInner::Array { .. }
                ),
                _ => false,
            },
            _ => false,
        })
        .map(|(_, _, in_loop)| in_loop)
        .collect();
    (copies.len(), copies.iter().filter(|&&l| l).count())
}

/// The stores into, and loads from, the global variable called `name`.
fn global_accesses(m: &naga::Module, name: &str) -> (usize, usize) {
    let f = &m.entry_points[0].function;
    let on_global = |p: naga::Handle<naga::Expression>| match f.expressions[p] {
        naga::Expression::Access { base, .. } => matches!(
            f.expressions[base],
            naga::Expression::GlobalVariable(g) if m.global_variables[g].name.as_deref() == Some(name)
        ),
        _ => false,
    };
    let mut all = Vec::new();
    stores(&f.body, false, &mut all);
    let n_stores = all.iter().filter(|s| on_global(s.0)).count();
    let n_loads = f
        .expressions
        .iter()
        .filter(|(_, e)| matches!(e, naga::Expression::Load { pointer } if on_global(*pointer)))
        .count();
    (n_stores, n_loads)
}

fn examples_dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples")
}

/// `examples/stack_dfs.lalo` with `old` replaced by `new` (which must occur once).
fn stack_dfs_with(old: &str, new: &str) -> Module {
    let src = std::fs::read_to_string(examples_dir().join("stack_dfs.lalo")).unwrap();
    assert_eq!(src.matches(old).count(), 1, "the example changed");
    lowered::parse(&src.replace(old, new))
}

fn lower_one(m: &Module, label: &str) -> Kernel {
    lowered::lower(m, &lowered::lowering(label))
        .unwrap_or_else(|e| panic!("{label}: {e:?}"))
        .kernels
        .remove(0)
}

/// A hand-lowered global-stack kernel: a 4-entry thread-major slab, pushed and popped in a loop.
const GLOBAL_STACK: &str = "
kernel gs dims(1) grid(64) {
  scratch: [u32; 4];
  output o: u32;
  let base = mul(global_id.x, 4u);
  let t0 = scratch_store(token_start, base, global_id.x);
  let r = while s = (1u, t0, 0u) { gt(s.0, 0u) } do {
    let top = scratch_load<u32>(s.1, add(base, sub(s.0, 1u)));
    let t = scratch_store(s.1, add(base, min(s.0, 3u)), shr(top, 1u));
    (select(gt(top, 1u), add(s.0, 1u), sub(s.0, 1u)), t, add(s.2, top))
  };
  r.2
}";

/// A kernel in expand-tuples form: a 3-entry stack as a tuple of scalars with select chains.
const EXPAND_TUPLES: &str = "
kernel et dims(1) grid(16) {
  output o: u32;
  let r = while s = (0u, (global_id.x, 0u, 0u)) { lt(s.0, 3u) } do {
    let i = s.0;
    let v = s.1;
    (add(i, 1u), (select(eq(i, 0u), add(v.0, 1u), v.0), select(eq(i, 1u), mul(v.0, 2u), v.1), select(eq(i, 2u), add(v.1, v.0), v.2)))
  };
  add(add(r.1.0, r.1.1), r.1.2)
}";

/// Vectors of each representation: 2..=4 elements (WGSL vectors), 1 and more than 4 (arrays), and bools.
const VECTORS: &str = "
kernel vecs dims(2) grid(8, 8) {
  output a: u32;
  output b: f32;
  output c: u32;
  let i = global_id.x;
  let small = vec_write(vec_fill<4>(0u), i, global_id.y);
  let big = vec_write(vec_write(vec_fill<16>(1.5), i, 2.0), add(i, 1u), -0.0);
  let one = vec_write(vec_fill<1>(true), i, false);
  let bits = vec_write(vec_fill<3>(false), 2u, true);
  (vec_index(small, 1u), vec_index(big, i), select(and(vec_index(one, 0u), vec_index(bits, i)), 1u, 0u))
}";

#[test]
fn every_example_lowering_and_policy_validates() {
    let all = lowered::lowered_examples();
    // 9 kernels in 8 files, 6 lowerings.
    assert_eq!(all.len(), 9 * lowered::LOWERINGS.len());
    for (name, l, k) in all {
        for b in BoundsPolicy::ALL {
            let text = check(&k, &opts(b));
            assert!(text.contains("@compute"), "{name} {}", l.label);
        }
    }
}

#[test]
fn random_modules_under_every_lowering_validate() {
    const SEEDS: u64 = 200;
    let r = lowered::random_lowered(SEEDS, 8);
    assert_eq!(
        r.kernels.len() + r.rejected,
        SEEDS as usize * lowered::LOWERINGS.len()
    );
    // Only global-stack may reject a module (a non-linear one), and most modules are linear.
    assert!(r.rejected * 4 <= 2 * SEEDS as usize, "{}", r.rejected);
    let (mut n, mut broken_promises) = (0, 0);
    for (seed, l, k) in &r.kernels {
        let b = BoundsPolicy::ALL[(*seed % 3) as usize];
        match emit(k, &opts(b)) {
            Ok(_) => {
                check(k, &opts(b));
                n += 1;
            }
            // A constant index out of range breaks the promise of `unchecked`: refused, never emitted.
            Err(WgslError::Build(BuildError::ConstIndexOutOfRange { .. }))
                if b == BoundsPolicy::Unchecked =>
            {
                broken_promises += 1
            }
            Err(e) => panic!("seed {seed} under {} ({}): {e}", l.label, b.name()),
        }
    }
    assert!(broken_promises * 10 <= n, "{broken_promises}");
    assert!(n >= 200 * 5, "only {n} random kernels were emitted");
}

#[test]
fn hand_lowered_forms_validate_under_every_bounds_policy() {
    for src in [GLOBAL_STACK, EXPAND_TUPLES, VECTORS] {
        for k in kernels(src) {
            for b in BoundsPolicy::ALL {
                check(&k, &opts(b));
            }
        }
    }
}

#[test]
fn random_kernels_validate() {
    let mut n = 0;
    for (lowered, max_vec_len) in [(false, 8), (false, 3), (true, 6)] {
        let cfg = RandomConfig {
            lowered,
            max_vec_len,
            ..RandomConfig::default()
        };
        for seed in 0..120u64 {
            let k = random_kernel(seed, &cfg);
            let b = BoundsPolicy::ALL[seed as usize % 3];
            match emit(&k, &opts(b)) {
                Ok(_) => {
                    check(&k, &opts(b));
                    n += 1;
                }
                // Random lowered code may fork a token; that is refused with an error, never miscompiled.
                Err(WgslError::Build(BuildError::Unsupported { why, .. }))
                    if lowered && why.contains("token") => {}
                // A constant out-of-range index under `unchecked` is a promise broken statically.
                Err(WgslError::Build(BuildError::ConstIndexOutOfRange { .. }))
                    if b == BoundsPolicy::Unchecked => {}
                Err(e) => panic!("seed {seed}, {cfg:?}: {e}"),
            }
        }
    }
    assert!(n >= 200, "only {n} random kernels were emitted");
}

#[test]
fn small_vectors_are_wgsl_vectors_indexed_dynamically() {
    let k = one(VECTORS);
    let text = check(&k, &opts(BoundsPolicy::Unchecked));
    assert!(text.contains("vec4<u32>"), "{text}");
    assert!(text.contains("vec3<bool>"), "{text}");
    // N > 4 is a function-local array; N == 1 is its element, as in every backend.
    assert!(text.contains("array<f32, 16>"), "{text}");
    assert!(!text.contains("array<bool, 1>"), "{text}");
    // A dynamic index: an access whose index is not a literal.
    let m = emit_module(&k, &opts(BoundsPolicy::Unchecked)).unwrap();
    let f = &m.entry_points[0].function;
    let dynamic_vector_access = f.expressions.iter().any(|(_, e)| match *e {
        naga::Expression::Access { base, index } => {
            !matches!(f.expressions[index], naga::Expression::Literal(_))
                && matches!(
                    f.expressions[base],
                    naga::Expression::Load { .. } | naga::Expression::Splat { .. }
                )
        }
        _ => false,
    });
    assert!(dynamic_vector_access, "{text}");
}

#[test]
fn vector_locals_up_to_four_are_wgsl_vectors() {
    for len in [2, 4] {
        let k = lower_one(
            &stack_dfs_with("vec_fill<16>", &format!("vec_fill<{len}>")),
            "vector-locals",
        );
        let text = check(&k, &WgslOptions::default());
        assert!(text.contains(&format!("vec{len}<u32>")), "{text}");
        assert!(!text.contains("array<u32, "), "{text}");
        let m = emit_module(&k, &WgslOptions::default()).unwrap();
        let f = &m.entry_points[0].function;
        // The stack is read with a dynamic index on a vector value (not through a pointer).
        let dynamic_reads = f
            .expressions
            .iter()
            .filter(|(_, e)| match **e {
                naga::Expression::Access { base, index } => {
                    !matches!(f.expressions[index], naga::Expression::Literal(_))
                        && matches!(f.expressions[base], naga::Expression::Load { .. })
                }
                _ => false,
            })
            .count();
        assert_eq!(dynamic_reads, 1, "N = {len}\n{text}");
        assert_eq!(array_copies(&m), (0, 0), "N = {len}");
    }
}

#[test]
fn vector_locals_above_four_are_function_arrays() {
    let k = lowered::lowered_example("stack_dfs", "vector-locals");
    let text = check(&k, &WgslOptions::default());
    assert!(text.contains(": array<u32, 16>"), "{text}");
    assert!(!text.contains("vec4<") && !text.contains("vec2<"), "{text}");
    let m = emit_module(&k, &WgslOptions::default()).unwrap();
    let f = &m.entry_points[0].function;
    let arrays = f
        .local_variables
        .iter()
        .filter(|(_, v)| {
            matches!(m.types[v.ty].inner, naga::TypeInner::Array { size: naga::ArraySize::Constant(n), .. } if n.get() == 16)
        })
        .count();
    // One variable holds the stack, from its fill through the loop.
    assert_eq!(arrays, 1, "{text}");
}

#[test]
fn global_stack_loads_and_stores_the_scratch_buffer() {
    for label in ["global-stack-thread-major", "global-stack-interleaved"] {
        let k = lowered::lowered_example("stack_dfs", label);
        let text = check(&k, &WgslOptions::default());
        assert!(
            text.contains("@group(0) @binding(5) \nvar<storage, read_write> scratch: array<u32>;"),
            "{text}"
        );
        assert!(!text.contains("array<u32, "), "{text}");
        let expect_loads = lowered::count_nodes(&k, |e| matches!(e, Expr::ScratchLoad { .. }));
        let expect_stores = lowered::count_nodes(&k, |e| matches!(e, Expr::ScratchStore { .. }));
        // The fill of 16 entries and the initial push, and the two pushes of the loop.
        assert_eq!((expect_loads, expect_stores), (1, 16 + 1 + 2), "{label}");
        let m = emit_module(&k, &WgslOptions::default()).unwrap();
        assert_eq!(
            global_accesses(&m, "scratch"),
            (expect_stores, expect_loads),
            "{label}\n{text}"
        );
    }
}

#[test]
fn expand_tuples_has_no_arrays_and_no_vector_indexing() {
    for variant in ["linear", "binary", "cond-tree"] {
        let label = format!("expand-tuples-{variant}");
        let k = lowered::lowered_example("stack_dfs", &label);
        let text = check(&k, &WgslOptions::default());
        assert!(!text.contains("array<u32, "), "{label}\n{text}");
        let m = emit_module(&k, &WgslOptions::default()).unwrap();
        let f = &m.entry_points[0].function;
        for (_, v) in f.local_variables.iter() {
            assert!(
                matches!(m.types[v.ty].inner, naga::TypeInner::Scalar(_)),
                "{label}: a local of type {:?}",
                m.types[v.ty].inner
            );
        }
        for (_, e) in f.expressions.iter() {
            if let naga::Expression::Access { base, .. } = *e {
                // Only buffers are indexed dynamically.
                assert!(
                    matches!(f.expressions[base], naga::Expression::GlobalVariable(_)),
                    "{label}\n{text}"
                );
            }
        }
    }
    // The conditional tree branches where the other variants select.
    let ifs = |variant: &str| {
        let k = lowered::lowered_example("stack_dfs", &format!("expand-tuples-{variant}"));
        check(&k, &WgslOptions::default()).matches("if ").count()
    };
    assert!(ifs("cond-tree") > ifs("binary"));
    assert!(ifs("cond-tree") > ifs("linear"));
}

#[test]
fn the_loop_carried_stack_is_updated_in_place() {
    let k = lowered::lowered_example("stack_dfs", "vector-locals");
    for b in BoundsPolicy::ALL {
        check(&k, &opts(b));
        let m = emit_module(&k, &opts(b)).unwrap();
        // No array is assigned from another anywhere: the pushes write the loop state's variable, which
        // also holds the `if`'s result and was filled in place.
        assert_eq!(array_copies(&m), (0, 0), "{}", b.name());
    }
}

#[test]
fn a_stack_read_after_its_push_is_copied() {
    // The body reads the old stack after pushing: the write must not clobber it.
    let m = stack_dfs_with(
        "(add(sp, 2u), pushed, sum, visited, max(s.4, add(sp, 2u)))",
        "(add(sp, 2u), pushed, add(sum, vec_index(s.1, sp)), visited, max(s.4, add(sp, 2u)))",
    );
    let k = lower_one(&m, "vector-locals");
    check(&k, &WgslOptions::default());
    let m = emit_module(&k, &WgslOptions::default()).unwrap();
    let (all, in_loop) = array_copies(&m);
    // The first push copies the stack, and the `if`'s result is a copy of one arm.
    assert!(in_loop >= 2 && all == in_loop, "{all} {in_loop}");
}

#[test]
fn ill_typed_kernels_give_the_verifiers_errors_with_spans() {
    let k = one("kernel bad dims(1) {\n  output o: u32;\n  add(1u, 2.0)\n}");
    let e = emit(&k, &WgslOptions::default()).unwrap_err();
    let WgslError::Build(BuildError::Verify { errors }) = &e else {
        panic!("expected the verifier's error, got {e:?}");
    };
    assert_eq!(errors.len(), 1, "{errors:?}");
    assert_eq!((errors[0].span.line, errors[0].span.col), (3, 3));
    assert!(e.to_string().starts_with("3:3: in kernel `bad`"), "{e}");
    let k =
        one("kernel bad dims(1) {\n  output o: u32;\n  let x = add(1u, 2.0);\n  sub(true, 1i)\n}");
    let e = emit(&k, &WgslOptions::default()).unwrap_err();
    assert!(e.to_string().starts_with("3:11:"), "{e}");
    assert!(e.to_string().contains("more error"), "{e}");
}

#[test]
fn a_loop_must_not_consume_a_token_made_outside_it() {
    let src = lowered::TOKEN_FROM_OUTSIDE_LOOP;
    let e = emit(&one(src), &WgslOptions::default()).unwrap_err();
    assert!(
        matches!(
            e,
            WgslError::Build(BuildError::Unsupported {
                what: "scratch_store",
                ..
            })
        ),
        "{e:?}"
    );
    assert!(e.to_string().starts_with("7:13:"), "{e}");
    let carried = lowered::token_carried_by_loop();
    check(&one(&carried), &WgslOptions::default());
}

#[test]
fn bindings_follow_the_layout() {
    let k = one(
        "kernel b dims(2) { input a: [f32]; input c: [i32]; param p: bool; output o: f32; output q: i32; \
         select($p, a[global_id.x], 1.0), c[global_id.y] }"
            .replace("select($p, a[global_id.x], 1.0), c[global_id.y]", "(select($p, a[global_id.x], 1.0), c[global_id.y])")
            .as_str(),
    );
    let text = check(&k, &WgslOptions::default());
    for want in [
        "@group(0) @binding(0) \nvar<uniform> params: Params;",
        "@group(0) @binding(1) \nvar<storage> a: array<f32>;",
        "@group(0) @binding(2) \nvar<storage> c: array<i32>;",
        "@group(0) @binding(3) \nvar<storage, read_write> o: array<f32>;",
        "@group(0) @binding(4) \nvar<storage, read_write> q: array<i32>;",
        "@compute @workgroup_size(8, 8, 1)",
    ] {
        assert!(text.contains(want), "missing {want:?} in\n{text}");
    }
}

#[test]
fn non_finite_constants_and_risky_constant_folds_are_emitted_at_run_time() {
    // Each of these would be a shader-creation error if WGSL const-evaluated it.
    let k = one(
        "kernel c dims(1) { output a: f32; output b: i32; output c: u32; output d: f32; \
         (add(inf, nan), div(-2147483647i, 0i), add(4294967295u, 1u), mul(3.0e38, 3.0e38)) }",
    );
    let text = check(&k, &WgslOptions::default());
    assert!(!text.contains("inf") && !text.contains("NaN"), "{text}");
    // inf and NaN are built from their bits.
    assert!(
        text.contains("2139095040u") && text.contains("2143289344u"),
        "{text}"
    );
}

#[test]
fn unchecked_constant_out_of_range_index_is_an_error_with_a_span() {
    let k = one("kernel e dims(1) { output o: u32;\n  vec_index(vec_fill<4>(1u), 9u) }");
    let err = emit(&k, &opts(BoundsPolicy::Unchecked)).unwrap_err();
    assert!(
        matches!(
            err,
            WgslError::Build(BuildError::ConstIndexOutOfRange {
                index: 9,
                len: 4,
                ..
            })
        ),
        "{err}"
    );
    assert!(err.to_string().starts_with("2:3:"), "{err}");
    // The other policies define it: restrict reads element 3, read-zero-skip-write reads 0.
    assert!(check(&k, &opts(BoundsPolicy::Restrict)).contains("[3u]"));
}

#[test]
fn function_space_limit_is_checked() {
    // Three live 1024-element f32 vectors: at least 3 * 4096 bytes > 8192.
    let k = one("kernel big dims(1) { output o: f32; \
         let a = vec_write(vec_fill<1024>(1.0), global_id.x, 2.0); \
         let b = vec_write(a, 1u, 3.0); let c = vec_write(a, 2u, 4.0); \
         add(add(vec_index(a, 0u), vec_index(b, 1u)), vec_index(c, 2u)) }");
    let err = emit(&k, &WgslOptions::default()).unwrap_err();
    match &err {
        WgslError::FunctionSpaceLimit { bytes, limit, .. } => {
            assert_eq!(*limit, MAX_FUNCTION_SPACE_BYTES);
            assert!(*bytes >= 3 * 4096, "{err}");
        }
        other => panic!("{other}"),
    }
    assert!(err.to_string().contains("8192"), "{err}");
}

#[test]
fn bad_workgroup_is_an_error() {
    let k = one(EXPAND_TUPLES);
    let o = WgslOptions {
        workgroup: (512, 1, 1),
        ..WgslOptions::default()
    };
    assert!(matches!(emit(&k, &o), Err(WgslError::Workgroup { .. })));
    assert!(check(&k, &WgslOptions::default()).contains("@workgroup_size(64, 1, 1)"));
}

/// The WGSL of every example kernel under every lowering, as `wgsl__KERNEL__LOWERING`.
#[test]
fn snapshots() {
    for (name, l, k) in lowered::lowered_examples() {
        let text = check(&k, &WgslOptions::default());
        insta::assert_snapshot!(format!("{name}__{}", l.label), text);
    }
}

// ---- kernels built in memory: variables bound at several binders, nodes shared between them ----------

/// The WGSL of `k` with the names of variables and expressions left out and naga's expression names
/// (`_e12`, arena indices) renumbered in order of appearance: kernels that differ only in their names, or
/// in how many constants they make and never use, give the same text.
fn nameless_wgsl(k: &Kernel) -> Result<String, WgslError> {
    let mut m = emit_module(k, &WgslOptions::default())?;
    let f = &mut m.entry_points[0].function;
    f.named_expressions.clear();
    for (_, v) in f.local_variables.iter_mut() {
        v.name = None;
    }
    let info = Validator::new(ValidationFlags::all(), Capabilities::default())
        .validate(&m)
        .unwrap_or_else(|e| panic!("kernel `{}`: {e}", k.name));
    let text = naga::back::wgsl::write_string(&m, &info, naga::back::wgsl::WriterFlags::empty())
        .expect("naga writes a validated module");
    let mut numbers = std::collections::HashMap::new();
    let mut out = String::with_capacity(text.len());
    let mut rest = text.as_str();
    while let Some(at) = rest.find("_e") {
        let (before, tail) = rest.split_at(at);
        out.push_str(before);
        let digits = tail[2..].bytes().take_while(u8::is_ascii_digit).count();
        let name = &tail[..2 + digits];
        let whole_word = !before.ends_with(|c: char| c.is_ascii_alphanumeric() || c == '_');
        if digits > 0 && whole_word {
            let next = numbers.len();
            out.push_str(&format!("_e{}", numbers.entry(name).or_insert(next)));
        } else {
            out.push_str(name);
        }
        rest = &tail[2 + digits..];
    }
    out.push_str(rest);
    Ok(out)
}

/// Checks that `k`, as a pass left it in memory, emits the WGSL of its printed text parsed back, which
/// binds a variable of its own at each binder and shares no node. Both get the same canonical sharing
/// first ([`in_memory::canonical_sharing`]), under which the in-memory side still binds one variable at
/// several binders and shares nodes between them. Returns whether `k` emitted at all (a refusal must be
/// the same for both).
fn emits_like_its_text(what: &str, k: &Kernel) -> bool {
    let text = lalo_ir::text::print_kernel(k);
    let parsed = lowered::parse(&text).kernels.remove(0);
    let in_memory = nameless_wgsl(&in_memory::canonical_sharing(k));
    let from_text = nameless_wgsl(&in_memory::canonical_sharing(&parsed));
    match (in_memory, from_text) {
        (Ok(a), Ok(b)) => {
            assert!(
                a == b,
                "{what}: in memory\n{a}\nfrom its text\n{b}\nthe text:\n{text}"
            );
            true
        }
        (Err(a), Err(b)) => {
            assert_eq!(
                std::mem::discriminant(&a),
                std::mem::discriminant(&b),
                "{what}: {a} / {b}"
            );
            false
        }
        (a, b) => panic!(
            "{what}: in memory {:?}, from its text {:?}",
            a.err(),
            b.err()
        ),
    }
}

#[test]
fn examples_with_loop_fuel_emit_like_their_text() {
    let mut n = 0;
    for (stem, m) in lowered::example_modules() {
        let mut forms = vec![("source".to_string(), m.clone())];
        for l in lowered::LOWERINGS {
            let lowered = lowered::lower(&m, &l).unwrap_or_else(|e| panic!("{stem}: {e:?}"));
            forms.push((l.label.to_string(), lowered));
        }
        for (label, m) in forms {
            for k in &m.kernels {
                // The CLI's GPU runs: lower, then fuel; and the lowering alone.
                let fuelled = lalo_passes::fuel::add_loop_fuel(k, 1 << 24);
                let what = format!("{stem} `{}` {label}", k.name);
                assert!(emits_like_its_text(
                    &format!("{what} + add-loop-fuel"),
                    &fuelled
                ));
                assert!(emits_like_its_text(&what, k));
                n += 1;
            }
        }
    }
    assert_eq!(n, 9 * (1 + lowered::LOWERINGS.len()));
}

#[test]
fn random_kernels_after_passes_emit_like_their_text() {
    let cfg = RandomConfig::default();
    let (mut emitted, mut tried) = (0, 0);
    for seed in 0..80u64 {
        let k = lalo_passes::fuel::add_loop_fuel(&random_kernel(seed, &cfg), 8);
        emitted += usize::from(emits_like_its_text(
            &format!("random seed {seed} + fuel"),
            &k,
        ));
        tried += 1;
    }
    let r = lowered::random_lowered(40, 8);
    for (seed, l, k) in &r.kernels {
        let what = format!("random seed {seed} {}", l.label);
        emitted += usize::from(emits_like_its_text(&what, k));
        let fuelled = lalo_passes::fuel::add_loop_fuel(k, 8);
        emitted += usize::from(emits_like_its_text(&format!("{what} + fuel"), &fuelled));
        tried += 2;
    }
    // Under `restrict` every kernel the passes make is emitted.
    assert_eq!(emitted, tried);
}

#[test]
fn a_variable_bound_at_sibling_binders_and_again_inside_its_scope_emits_like_its_text() {
    // What the kernels mean, in the interpreter, as built in memory and as their text reads.
    use lalo_backends::interp::{run_kernel, InterpOptions};
    let rebound = in_memory::rebound();
    let shadowed = in_memory::shadowed();
    for k in [
        &rebound,
        &lowered::parse(&lalo_ir::text::print_kernel(&rebound)).kernels[0],
    ] {
        let inputs = lalo_backends::inputs::random_inputs(k, 5, (64, 1));
        let out = run_kernel(k, &inputs, &InterpOptions::default()).expect("runs");
        for x in 0..64u32 {
            let i = x as usize;
            let want = in_memory::rebound_model(x, &inputs.buffers[0].words);
            assert_eq!((out[0].words[i], out[1].words[i]), want, "rebound at {x}");
        }
    }
    for k in [
        &shadowed,
        &lowered::parse(&lalo_ir::text::print_kernel(&shadowed)).kernels[0],
    ] {
        let inputs = lalo_backends::inputs::random_inputs(k, 5, (64, 1));
        let out = run_kernel(k, &inputs, &InterpOptions::default()).expect("runs");
        let want: Vec<u32> = (0..64).map(in_memory::shadowed_model).collect();
        assert_eq!(out[0].words, want, "shadowed");
    }
    for (k, shares) in [(in_memory::rebound(), 3), (in_memory::shadowed(), 1)] {
        // The test kernels have what they are meant to have.
        assert!(in_memory::rebound_vars(&k) >= 1, "{}", k.name);
        assert!(in_memory::shared_nodes(&k) >= shares, "{}", k.name);
        check(&k, &WgslOptions::default());
        assert!(emits_like_its_text(&k.name, &k));
    }
}

#[test]
fn long_select_chains_are_cut_into_lets_that_naga_parses_back() {
    // expand-tuples/linear over 256 bins: one chain of 255 selects per read, deeper than naga's parser nests.
    let src = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/histogram.lalo"
    ))
    .expect("the histogram example")
    .replace("vec_fill<16>", "vec_fill<256>")
    .replace("16u", "256u");
    let k = lower_one(&parse_module(&src).unwrap(), "expand-tuples-linear");
    let text = check(&k, &WgslOptions::default());
    assert!(text.contains("let t"), "no chain was cut");
}
