//! The WGSL backend: every output re-parses through naga's WGSL front end and validates; shape assertions;
//! snapshots of the text.

use lalo_backends::wgsl::{emit, emit_module, WgslError, WgslOptions, MAX_FUNCTION_SPACE_BYTES};
use lalo_ir::random::{random_kernel, RandomConfig};
use lalo_ir::text::parse_module;
use lalo_ir::{BoundsPolicy, Kernel};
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

fn examples() -> Vec<(String, Kernel)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .expect("examples/ exists")
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "lalo"))
        .collect();
    files.sort();
    assert!(files.len() >= 4, "expected the examples, found {files:?}");
    let mut out = Vec::new();
    for f in files {
        let stem = f.file_stem().unwrap().to_string_lossy().to_string();
        let src = std::fs::read_to_string(&f).unwrap();
        for k in kernels(&src) {
            out.push((format!("{stem}_{}", k.name), k));
        }
    }
    out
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
fn examples_validate_under_every_bounds_policy() {
    for (name, k) in examples() {
        for b in BoundsPolicy::ALL {
            let text = check(&k, &opts(b));
            assert!(text.contains("@compute"), "{name}");
        }
    }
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
                Err(WgslError::Unsupported { what, .. })
                    if lowered && what.starts_with("scratch_") => {}
                // A constant out-of-range index under `unchecked` is a promise broken statically.
                Err(WgslError::ConstIndexOutOfRange { .. }) if b == BoundsPolicy::Unchecked => {}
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
    // N > 4 and N == 1 are function-local arrays.
    assert!(text.contains("array<f32, 16>"), "{text}");
    assert!(text.contains("array<bool, 1>"), "{text}");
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
fn large_vectors_are_function_arrays() {
    let src = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/stack_dfs.lalo"),
    )
    .unwrap();
    let k = one(&src);
    let text = check(&k, &WgslOptions::default());
    assert!(
        text.contains("var vec: array<u32, 16>") || text.contains(": array<u32, 16>"),
        "{text}"
    );
    assert!(!text.contains("vec4<"), "{text}");
    let m = emit_module(&k, &WgslOptions::default()).unwrap();
    let f = &m.entry_points[0].function;
    let array_var = f.local_variables.iter().any(|(_, v)| {
        matches!(m.types[v.ty].inner, naga::TypeInner::Array { size: naga::ArraySize::Constant(n), .. } if n.get() == 16)
    });
    assert!(array_var);
}

#[test]
fn global_stack_accesses_scratch() {
    let k = one(GLOBAL_STACK);
    let text = check(&k, &WgslOptions::default());
    assert!(
        text.contains("var<storage, read_write> scratch: array<u32>"),
        "{text}"
    );
    assert!(text.contains("scratch["), "{text}");
    assert!(!text.contains("array<u32, "), "{text}");
}

#[test]
fn expand_tuples_has_no_arrays_and_no_vector_indexing() {
    for src in [EXPAND_TUPLES] {
        let k = one(src);
        let text = check(&k, &WgslOptions::default());
        assert!(
            !text.contains("array<u32, ") && !text.contains("vec4<") && !text.contains("vec2<"),
            "{text}"
        );
        let m = emit_module(&k, &WgslOptions::default()).unwrap();
        let f = &m.entry_points[0].function;
        for (_, e) in f.expressions.iter() {
            if let naga::Expression::Access { base, .. } = *e {
                // Only buffers are indexed.
                assert!(
                    matches!(f.expressions[base], naga::Expression::GlobalVariable(_)),
                    "{text}"
                );
            }
        }
    }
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
            WgslError::ConstIndexOutOfRange {
                index: 9,
                len: 4,
                ..
            }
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

#[test]
fn snapshots() {
    let mut all: Vec<(String, Kernel)> = examples();
    for (tag, src) in [
        ("hand_global_stack", GLOBAL_STACK),
        ("hand_expand_tuples", EXPAND_TUPLES),
        ("hand_vectors", VECTORS),
    ] {
        all.push((tag.to_string(), one(src)));
    }
    for (name, k) in all {
        let text = check(&k, &WgslOptions::default());
        insta::assert_snapshot!(name, text);
    }
}
