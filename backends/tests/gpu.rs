//! The GPU runtime on a real Vulkan adapter (lavapipe on a machine without a GPU), against the interpreter.
//!
//! These tests fail when no adapter is found, saying how to install lavapipe; set `LALO_SKIP_GPU_TESTS=1`
//! to skip them on a machine that cannot have one.

use lalo_backends::gpu::{
    Gpu, GpuError, GpuRun, GpuRunOptions, ShaderInput, Tile, TimingSource, FUEL_OUTPUT,
    INSTALL_HINT,
};
use lalo_backends::inputs::{random_inputs, BufferData, Inputs};
use lalo_backends::interp::{run_kernel, InterpOptions};
use lalo_backends::{spirv, wgsl};
use lalo_ir::random::{random_kernel, RandomConfig};
use lalo_ir::text::parse_module;
use lalo_ir::{Kernel, Module, ScratchLayout};
use lalo_passes::lower::Approach;
use lalo_passes::manager::{parse_pipeline, run_pipeline, RunOptions};
use std::sync::{LazyLock, Mutex};

mod examples;
mod in_memory;
mod ulp;

use ulp::ulp_distance;

/// lavapipe uses every core: one GPU test at a time keeps the machine usable.
static GPU_LOCK: Mutex<()> = Mutex::new(());

/// Opens the default adapter, or returns `None` when the user opted out of GPU tests.
fn gpu() -> Option<Gpu> {
    match Gpu::new(None) {
        Ok(g) => Some(g),
        Err(e) if std::env::var("LALO_SKIP_GPU_TESTS").as_deref() == Ok("1") => {
            eprintln!("skipping GPU test (LALO_SKIP_GPU_TESTS=1): {e}");
            None
        }
        Err(e) => panic!(
            "no usable Vulkan adapter: {e}\n{INSTALL_HINT}\n(set LALO_SKIP_GPU_TESTS=1 to skip the GPU tests)"
        ),
    }
}

/// Runs `body` with the GPU lock held and a device open (or not at all when skipping).
fn with_gpu(body: impl FnOnce(&Gpu)) {
    let _guard = GPU_LOCK.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(g) = gpu() {
        body(&g);
    }
}

fn kernel(src: &str) -> Kernel {
    let m = parse_module(src).unwrap_or_else(|e| panic!("{}", e.render("test", src)));
    m.kernels.into_iter().next().expect("one kernel")
}

/// Whether a GPU float matches the interpreter's within `ulps`. Any NaN matches any NaN: Vulkan defines
/// neither NaN payloads nor whether a signalling NaN is quieted.
fn float_matches(got: u32, want: u32, ulps: u32) -> bool {
    let nan = |w: u32| f32::from_bits(w).is_nan();
    got == want
        || (nan(got) && nan(want))
        || (!nan(got) && !nan(want) && ulp_distance(got, want) <= u64::from(ulps))
}

/// Panics with the first differing element if `got` does not match `want`: bit for bit (NaN for NaN)
/// with `ulps == 0`; else f32 outputs within `ulps`, and integer outputs exact except those whose value may
/// come from an inexact f32 operation ([`from_inexact`]: e.g. a flag set by comparing a quotient), which
/// may differ wherever that operation rounds differently. An integer output computed without one must
/// match even in an invocation whose float outputs are inexact.
fn assert_same(what: &str, k: &Kernel, got: &[BufferData], want: &[BufferData], ulps: u32) {
    assert_eq!(got.len(), want.len(), "{what}: number of outputs");
    let n = want.first().map_or(0, BufferData::len);
    let excused = from_inexact(k);
    for (((g, w), o), &excused) in got.iter().zip(want).zip(&k.outputs).zip(&excused) {
        assert_eq!(g.elem, w.elem, "{what}: type of output `{}`", o.name);
        assert_eq!(g.len(), n, "{what}: length of output `{}`", o.name);
        let ok = |i: usize| match w.elem {
            lalo_ir::Scalar::F32 => float_matches(g.words[i], w.words[i], ulps),
            _ => g.words[i] == w.words[i] || (ulps > 0 && excused),
        };
        if let Some(i) = (0..n).find(|&i| !ok(i)) {
            panic!(
                "{what}: output `{}` differs at element {i}: GPU {:#010x} ({:?}), interpreter {:#010x} ({:?})",
                o.name,
                g.words[i],
                g.get(i),
                w.words[i],
                w.get(i)
            );
        }
    }
}

/// Whether a value may depend on an inexact f32 operation, by component of a tuple (a vector is one).
#[derive(Clone, Debug, PartialEq)]
enum Taint {
    Leaf(bool),
    Tuple(Vec<Taint>),
}

impl Taint {
    fn any(&self) -> bool {
        match self {
            Taint::Leaf(b) => *b,
            Taint::Tuple(v) => v.iter().any(Taint::any),
        }
    }

    /// Every component also tainted by `b` (a value chosen under a tainted condition).
    fn or(self, b: bool) -> Taint {
        match self {
            Taint::Leaf(x) => Taint::Leaf(x || b),
            Taint::Tuple(v) => Taint::Tuple(v.into_iter().map(|t| t.or(b)).collect()),
        }
    }

    fn join(&self, o: &Taint) -> Taint {
        match (self, o) {
            (Taint::Tuple(a), Taint::Tuple(b)) if a.len() == b.len() => {
                Taint::Tuple(a.iter().zip(b).map(|(x, y)| x.join(y)).collect())
            }
            _ => Taint::Leaf(self.any() || o.any()),
        }
    }
}

/// For each output of `k`, whether its value may depend on an f32 `div`, `sqrt` or `fma` (the operations
/// of [`allowed_ulps`]): data flow through every operand, tuple components kept apart, control flow through
/// `if` and `while` conditions (everything they choose or iterate), and scratch memory through the tokens
/// and, once any store is tainted, through every load.
fn from_inexact(k: &Kernel) -> Vec<bool> {
    let info = lalo_ir::verify::verify_kernel(
        k,
        &lalo_ir::verify::VerifyOptions {
            stage: lalo_ir::verify::Stage::Lowered,
        },
    )
    .expect("lowered kernel verifies");
    struct Walk<'a> {
        k: &'a Kernel,
        info: &'a lalo_ir::verify::KernelInfo,
        vars: std::collections::HashMap<lalo_ir::VarId, Taint>,
        /// Whether a tainted value, or one at a tainted offset, was stored.
        memory: bool,
        /// What the loads of this walk assume of memory.
        loads: bool,
    }
    impl Walk<'_> {
        fn eval(&mut self, e: lalo_ir::ExprId) -> Taint {
            lalo_ir::stack::with_room(|| self.step(e))
        }

        fn step(&mut self, e: lalo_ir::ExprId) -> Taint {
            use lalo_ir::Expr as E;
            let leaf = |b| Taint::Leaf(b);
            match self.k.expr(e) {
                E::Const(_)
                | E::Param(_)
                | E::GlobalId(_)
                | E::GridSize(_)
                | E::Len(_)
                | E::TokenStart => leaf(false),
                E::Var(v) => self.vars.get(v).cloned().unwrap_or(Taint::Leaf(false)),
                E::Let { var, value, body } => {
                    let t = self.eval(*value);
                    let before = self.vars.insert(*var, t);
                    let r = self.eval(*body);
                    self.restore(*var, before);
                    r
                }
                E::Tuple(xs) => Taint::Tuple(xs.iter().map(|&x| self.eval(x)).collect()),
                E::Proj { tuple, index } => match self.eval(*tuple) {
                    Taint::Tuple(mut v) if (*index as usize) < v.len() => {
                        v.swap_remove(*index as usize)
                    }
                    t => leaf(t.any()),
                },
                E::Prim { op, args } => {
                    let inexact = matches!(
                        op,
                        lalo_ir::PrimOp::Div | lalo_ir::PrimOp::Sqrt | lalo_ir::PrimOp::Fma
                    ) && self.info.get(e) == Some(&lalo_ir::Type::F32);
                    // Every operand is walked: one may hold a store.
                    let mut from_args = false;
                    for &a in args {
                        from_args |= self.eval(a).any();
                    }
                    leaf(inexact || from_args)
                }
                E::Cast { arg, .. } | E::Bitcast { arg, .. } => leaf(self.eval(*arg).any()),
                E::Cond { cond, then, els } => {
                    let c = self.eval(*cond).any();
                    let t = self.eval(*then);
                    t.join(&self.eval(*els)).or(c)
                }
                E::While {
                    state,
                    init,
                    cond,
                    body,
                } => {
                    let mut s = self.eval(*init);
                    let before = self.vars.get(state).cloned();
                    // Taints only grow, so this reaches a fixed point.
                    loop {
                        self.vars.insert(*state, s.clone());
                        let c = self.eval(*cond).any();
                        let next = s.join(&self.eval(*body)).or(c);
                        if next == s {
                            break;
                        }
                        s = next;
                    }
                    self.restore(*state, before);
                    s
                }
                E::Load { index, .. } => leaf(self.eval(*index).any()),
                E::VecFill { value, .. } => leaf(self.eval(*value).any()),
                E::VecIndex { vec, index } => {
                    let v = self.eval(*vec).any();
                    leaf(self.eval(*index).any() || v)
                }
                E::VecWrite { vec, index, value } => {
                    let v = self.eval(*vec).any();
                    let i = self.eval(*index).any();
                    leaf(self.eval(*value).any() || v || i)
                }
                E::ScratchLoad { token, offset, .. } => {
                    let t = self.eval(*token).any();
                    leaf(self.eval(*offset).any() || t || self.loads)
                }
                E::ScratchStore {
                    token,
                    offset,
                    value,
                } => {
                    let t = self.eval(*token).any();
                    let at = self.eval(*offset).any();
                    let stored = self.eval(*value).any() || at;
                    self.memory |= stored;
                    leaf(t || stored)
                }
            }
        }

        fn restore(&mut self, v: lalo_ir::VarId, before: Option<Taint>) {
            match before {
                Some(t) => self.vars.insert(v, t),
                None => self.vars.remove(&v),
            };
        }
    }
    let mut walk = Walk {
        k,
        info: &info,
        vars: Default::default(),
        memory: false,
        loads: false,
    };
    let mut body = walk.eval(k.body);
    if walk.memory {
        // A tainted store may be read by any load, even one evaluated before it (in a loop).
        walk.loads = true;
        body = walk.eval(k.body);
    }
    match (body, k.outputs.len()) {
        (Taint::Tuple(v), n) if n != 1 && v.len() == n => v.iter().map(Taint::any).collect(),
        (t, n) => vec![t.any(); n],
    }
}

/// The examples' kernels whose outputs are computed with and without an inexact f32 operation, source and
/// every lowering: `image`'s `bright` compares the quotient it filters with, `tuples`' `code` and `score`
/// never see `ratio`'s division.
#[test]
fn only_outputs_computed_from_an_inexact_float_are_excused() {
    for (src, kernel, want) in [
        (
            include_str!("../../examples/image.lalo"),
            "filter",
            vec![true, true],
        ),
        (
            include_str!("../../examples/tuples.lalo"),
            "classify",
            vec![false, false, true],
        ),
        (
            include_str!("../../examples/tuples.lalo"),
            "swaps",
            vec![false],
        ),
        (
            include_str!("../../examples/knn.lalo"),
            "knn",
            vec![false, false, false],
        ),
        // A quotient kept in a vector (scratch memory under global-stack) and compared later.
        (THROUGH_A_VECTOR, "kept", vec![true, false]),
    ] {
        let m = parse_module(src).unwrap();
        let mut lowered = vec![m.clone()];
        lowered.extend(PIPELINES.iter().map(|p| lower(&m, p).unwrap()));
        for (i, m) in lowered.iter().enumerate() {
            let k = m.kernels.iter().find(|k| k.name == kernel).unwrap();
            assert_eq!(from_inexact(k), want, "{kernel}, lowering {i}");
        }
        let scratch = lowered
            .iter()
            .flat_map(|m| &m.kernels)
            .any(|k| k.scratch.is_some());
        assert_eq!(scratch, kernel == "kept" || kernel == "knn", "{kernel}");
    }
}

const THROUGH_A_VECTOR: &str = "kernel kept dims(1) grid(8) {
  input a: [f32; 8];
  output big: u32;
  output id: u32;
  let x = global_id.x;
  let v = vec_write(vec_fill<4>(0.0), rem(x, 4u), div(a[x], 3.0));
  (select(gt(vec_index(v, rem(add(x, 4u), 4u)), 0.5), 1u, 0u), mul(x, 3u))
}";

/// `tuples`' `classify` with `ratio` one ULP off, as the GPU may round its division, and `code` off too.
fn classify_with_an_inexact_ratio() -> (Kernel, Vec<BufferData>, Vec<BufferData>) {
    let m = lower(
        &parse_module(include_str!("../../examples/tuples.lalo")).unwrap(),
        &PIPELINES[0],
    )
    .unwrap();
    let k = m
        .kernels
        .into_iter()
        .find(|k| k.name == "classify")
        .unwrap();
    let want = run_kernel(
        &k,
        &random_inputs(&k, 3, (64, 1)),
        &InterpOptions::default(),
    )
    .unwrap();
    assert_eq!(
        k.outputs
            .iter()
            .map(|o| o.name.as_str())
            .collect::<Vec<_>>(),
        ["code", "score", "ratio"]
    );
    let mut got = want.clone();
    got[2].words[5] += 1;
    (k, got, want)
}

#[test]
fn an_inexact_float_output_within_its_ulps_matches() {
    let (k, got, want) = classify_with_an_inexact_ratio();
    assert_same("classify", &k, &got, &want, INEXACT_ULPS);
}

#[test]
#[should_panic(expected = "output `code` differs at element 5")]
fn an_integer_output_not_computed_from_the_inexact_float_must_match() {
    let (k, mut got, want) = classify_with_an_inexact_ratio();
    got[0].words[5] ^= 1;
    assert_same("classify", &k, &got, &want, INEXACT_ULPS);
}

#[test]
fn an_integer_output_computed_from_an_inexact_float_may_differ() {
    let m = parse_module(include_str!("../../examples/image.lalo")).unwrap();
    let k = &m.kernels[0];
    let inputs = random_inputs(k, 3, (8, 2));
    let want = run_kernel(k, &inputs, &InterpOptions::default()).unwrap();
    let mut got = want.clone();
    // `bright` compares the filtered value with 0.5: one ULP there can flip it.
    got[0].words[3] += 1;
    got[1].words[3] ^= 1;
    assert_same("filter", k, &got, &want, INEXACT_ULPS);
}

/// ULPs allowed for a kernel: 0, or `INEXACT_ULPS` if it uses an f32 `div`, `sqrt` or `fma`, which Vulkan
/// does not require to be correctly rounded (OpFDiv: 2.5 ULP; sqrt: inherited from inversesqrt; Fma may be
/// a multiply and an add, rounded twice).
fn allowed_ulps(k: &Kernel) -> u32 {
    let info = lalo_ir::verify::verify_kernel(
        k,
        &lalo_ir::verify::VerifyOptions {
            stage: lalo_ir::verify::Stage::Lowered,
        },
    )
    .expect("lowered kernel verifies");
    let inexact = k.exprs.iter().any(|(id, e)| match e {
        lalo_ir::Expr::Prim { op, .. } => {
            matches!(
                op,
                lalo_ir::PrimOp::Div | lalo_ir::PrimOp::Sqrt | lalo_ir::PrimOp::Fma
            ) && info.get(id) == Some(&lalo_ir::Type::F32)
        }
        _ => false,
    });
    if inexact {
        INEXACT_ULPS
    } else {
        0
    }
}

/// The bound of docs/ir.md for f32 outputs of kernels with an inexact operation.
const INEXACT_ULPS: u32 = 4;

fn run(g: &Gpu, k: &Kernel, shader: &ShaderInput, inputs: &Inputs) -> Result<GpuRun, GpuError> {
    g.run(k, shader, inputs, &GpuRunOptions::default())
}

/// Emits `k` (lowered) as WGSL and as SPIR-V, runs both and compares them with the interpreter.
fn differential(g: &Gpu, what: &str, k: &Kernel, inputs: &Inputs) {
    let want = run_kernel(k, inputs, &InterpOptions::default())
        .unwrap_or_else(|e| panic!("{what}: interpreter: {e}"));
    let ulps = allowed_ulps(k);
    let text = wgsl::emit(k, &wgsl::WgslOptions::default())
        .unwrap_or_else(|e| panic!("{what}: WGSL backend: {e}"));
    let got = run(g, k, &ShaderInput::Wgsl(text.clone()), inputs)
        .unwrap_or_else(|e| panic!("{what}: wgsl run: {e}\n{text}"));
    assert_same(&format!("{what} (wgsl)"), k, &got.outputs, &want, ulps);
    let words = spirv::emit(k, &spirv::SpirvOptions::default())
        .unwrap_or_else(|e| panic!("{what}: SPIR-V backend: {e}"));
    let got = run(g, k, &ShaderInput::Spirv(words), inputs)
        .unwrap_or_else(|e| panic!("{what}: spv run: {e}"));
    assert_same(&format!("{what} (spv)"), k, &got.outputs, &want, ulps);
}

/// Every lowering of the registry followed by `simplify`, as pipeline text.
static PIPELINES: LazyLock<Vec<String>> = LazyLock::new(|| {
    Approach::ALL
        .iter()
        .map(|a| a.pipeline(lalo_ir::BoundsPolicy::Restrict).to_string())
        .collect()
});

fn lower(m: &Module, pipeline: &str) -> Result<Module, String> {
    let p = parse_pipeline(pipeline).map_err(|e| e.render(pipeline))?;
    run_pipeline(&p, m.clone(), &RunOptions::default(), &mut |_| {})
        .map(|(m, _)| m)
        .map_err(|e| e.to_string())
}

// ---- hand-written shaders that follow layout.rs -------------------------------------------------

/// The kernel the hand-written shaders implement.
const HAND_KERNEL: &str = "kernel hand dims(2) {
  input a: [f32];
  param s: f32;
  param m: u32;
  output f: f32;
  output u: u32;
  let i = add(mul(global_id.y, grid_size.x), global_id.x);
  (mul(a[add(i, 5u)], $s), xor(mul(i, $m), global_id.y))
}";

/// `HAND_KERNEL` in WGSL, with the binding layout of layout.rs and workgroup size `wg`.
fn hand_wgsl(wg: (u32, u32)) -> String {
    format!(
        "struct Params {{ width: u32, height: u32, off_x: u32, off_y: u32, scratch_base: u32, s: f32, m: u32 }}
@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read_write> f: array<f32>;
@group(0) @binding(3) var<storage, read_write> u: array<u32>;
@compute @workgroup_size({}, {}, 1)
fn main(@builtin(global_invocation_id) g: vec3<u32>) {{
  let x = params.off_x + g.x;
  let y = params.off_y + g.y;
  if (x >= params.width || y >= params.height) {{ return; }}
  let i = y * params.width + x;
  let j = i + 5u;
  var v = 0.0;
  if (j < arrayLength(&a)) {{ v = a[j]; }}
  f[i] = v * params.s;
  u[i] = (i * params.m) ^ y;
}}",
        wg.0, wg.1
    )
}

fn hand_inputs(k: &Kernel, grid: (u32, u32)) -> Inputs {
    let mut inputs = random_inputs(k, 7, grid);
    // Normal floats and an exact scale keep the product exact-or-rounded the same way everywhere; the
    // random buffer's NaNs, infinities and signed zeros stay in.
    inputs.params[0] = lalo_ir::Literal::f32(-1.5);
    inputs
}

#[test]
fn hand_written_wgsl_matches_the_interpreter() {
    with_gpu(|g| {
        let k = kernel(HAND_KERNEL);
        let inputs = hand_inputs(&k, (37, 19));
        let want = run_kernel(&k, &inputs, &InterpOptions::default()).expect("interpreter");
        let got = run(g, &k, &ShaderInput::Wgsl(hand_wgsl((8, 8))), &inputs).expect("wgsl run");
        assert_same("hand wgsl", &k, &got.outputs, &want, 0);
        assert_eq!(got.tiles.len(), 1);
    });
}

#[test]
fn a_grid_beyond_the_workgroup_limit_is_split_into_tiles() {
    with_gpu(|g| {
        let k = kernel(HAND_KERNEL);
        let max = g.adapter().max_compute_workgroups_per_dimension;
        // Workgroups of one invocation: a grid one wider than the limit needs two tiles along x.
        let grid = (max + 1, 2);
        let inputs = hand_inputs(&k, grid);
        let want = run_kernel(&k, &inputs, &InterpOptions::default()).expect("interpreter");
        let o = GpuRunOptions {
            workgroup: (1, 1, 1),
            ..GpuRunOptions::default()
        };
        let got = g
            .run(&k, &ShaderInput::Wgsl(hand_wgsl((1, 1))), &inputs, &o)
            .expect("tiled run");
        assert_eq!(
            got.tiles.iter().map(|t| t.offset).collect::<Vec<_>>(),
            vec![(0, 0), (max, 0)]
        );
        assert_same("tiled wgsl", &k, &got.outputs, &want, 0);
    });
}

#[test]
fn timing_is_reported_with_its_source() {
    with_gpu(|g| {
        let k = kernel(HAND_KERNEL);
        let inputs = hand_inputs(&k, (16, 16));
        let o = GpuRunOptions {
            warmup: 1,
            repeats: 3,
            ..GpuRunOptions::default()
        };
        let r = g
            .run(&k, &ShaderInput::Wgsl(hand_wgsl((8, 8))), &inputs, &o)
            .expect("run");
        let t = r.timing;
        let want = if g.has_timestamps() {
            TimingSource::Timestamp
        } else {
            TimingSource::Host
        };
        assert_eq!(t.source, want);
        let d = t.dispatch_ms;
        assert!(d.min <= d.median && d.median <= d.max, "{d:?}");
        assert!(d.min >= 0.0 && d.max.is_finite(), "{d:?}");
        assert!(t.upload_ms >= 0.0 && t.readback_ms >= 0.0, "{t:?}");
    });
}

#[test]
fn adapter_is_described() {
    with_gpu(|g| {
        let a = g.adapter();
        assert!(!a.name.is_empty());
        assert_eq!(a.backend, "vulkan");
        assert!(a.max_compute_workgroups_per_dimension >= 65535, "{a:?}");
        let all = lalo_backends::gpu::list_adapters();
        assert!(all.iter().any(|d| d.name == a.name), "{all:?}");
        // Only a lone adapter must be the one chosen; with several, the best type comes first.
        assert_eq!(all[0].device_type, a.device_type);
    });
}

// ---- errors ---------------------------------------------------------------------------------------

#[test]
fn an_adapter_filter_that_matches_nothing_lists_the_adapters() {
    with_gpu(|g| {
        let e = Gpu::new(Some("no-such-adapter-3f9a")).expect_err("nothing matches");
        let msg = e.to_string();
        assert!(matches!(e, GpuError::NoMatchingAdapter { .. }), "{msg}");
        assert!(msg.contains("no-such-adapter-3f9a"), "{msg}");
        assert!(msg.contains(&g.adapter().name), "{msg}");
    });
}

#[test]
fn an_interleaved_scratch_buffer_over_the_binding_limit_is_refused_by_name() {
    with_gpu(|g| {
        let k = kernel(
            "kernel big dims(2) { scratch: [u32; 1024] interleaved; output r: u32; \
             let t = scratch_store(token_start, 0u, 1u); scratch_load<u32>(t, 0u) }",
        );
        let limit = g.adapter().max_storage_buffer_binding_size;
        // Enough invocations that 1024 words each exceed the limit.
        let side = ((limit / 4096) as f64).sqrt() as u32 + 1;
        let inputs = random_inputs(&k, 0, (side, side));
        let e = run(g, &k, &ShaderInput::Wgsl(String::new()), &inputs).expect_err("too large");
        let msg = e.to_string();
        match e {
            GpuError::BufferTooLarge {
                buffer,
                size,
                limit: l,
                ..
            } => {
                assert_eq!(buffer, "scratch");
                assert_eq!(size, u64::from(side) * u64::from(side) * 1024 * 4);
                assert_eq!(l, limit);
                assert!(
                    msg.contains(&size.to_string()) && msg.contains(&limit.to_string()),
                    "{msg}"
                );
                assert!(
                    msg.contains("interleaved layout")
                        && msg.contains("whole scratch buffer in one binding")
                        && msg.contains("thread-major"),
                    "{msg}"
                );
            }
            other => panic!("expected BufferTooLarge, got {other}"),
        }
    });
}

// ---- thread-major scratch split into tiles -------------------------------------------------------

/// examples/stack_dfs.lalo lowered to global-stack with `layout`: as written (1D), or, with `dims2`, a 2D
/// kernel whose pruning key mixes both coordinates.
fn stack_dfs(layout: &str, dims2: bool) -> Kernel {
    let mut src = include_str!("../../examples/stack_dfs.lalo").to_string();
    if dims2 {
        for (from, to) in [
            ("dims(1) grid(256)", "dims(2)"),
            (
                "let x = global_id.x;",
                "let x = add(mul(global_id.y, 7u), global_id.x);",
            ),
        ] {
            assert!(src.contains(from), "stack_dfs.lalo changed: no `{from}`");
            src = src.replace(from, to);
        }
    }
    let m = parse_module(&src).unwrap_or_else(|e| panic!("{}", e.render("stack_dfs", &src)));
    let pipeline = format!("lower-locals(approach=global-stack,layout={layout}),simplify");
    let lowered = lower(&m, &pipeline).unwrap_or_else(|e| panic!("{pipeline}: {e}"));
    lowered.kernels.into_iter().next().expect("one kernel")
}

/// The slab size of a lowered kernel, in u32 words.
fn slab_words(k: &Kernel) -> u32 {
    k.scratch.expect("a global-stack kernel").per_invocation
}

/// Runs `k` with options `o` on both backends, checks both bit for bit against the interpreter, and
/// returns the dispatches (the same for both).
fn tiled_differential(
    g: &Gpu,
    what: &str,
    k: &Kernel,
    inputs: &Inputs,
    o: &GpuRunOptions,
) -> Vec<Tile> {
    let want = run_kernel(k, inputs, &InterpOptions::default())
        .unwrap_or_else(|e| panic!("{what}: interpreter: {e}"));
    let wg = o.workgroup_for(k);
    let wgsl_opts = wgsl::WgslOptions {
        workgroup: wg,
        ..Default::default()
    };
    let spirv_opts = spirv::SpirvOptions {
        workgroup: wg,
        ..Default::default()
    };
    let shaders = [
        ShaderInput::Wgsl(wgsl::emit(k, &wgsl_opts).expect("WGSL")),
        ShaderInput::Spirv(spirv::emit(k, &spirv_opts).expect("SPIR-V")),
    ];
    let mut tiles = Vec::new();
    for shader in &shaders {
        let got = g
            .run(k, shader, inputs, o)
            .unwrap_or_else(|e| panic!("{what} ({}): {e}", shader.kind()));
        assert_same(
            &format!("{what} ({})", shader.kind()),
            k,
            &got.outputs,
            &want,
            0,
        );
        if !tiles.is_empty() {
            assert_eq!(got.tiles, tiles, "{what}: both backends dispatch alike");
        }
        tiles = got.tiles;
    }
    tiles
}

#[test]
fn thread_major_scratch_over_the_limit_runs_in_bands_of_rows() {
    with_gpu(|g| {
        let k = stack_dfs("thread-major", true);
        assert_eq!(
            k.scratch.map(|s| s.layout),
            Some(ScratchLayout::ThreadMajor)
        );
        let p = u64::from(slab_words(&k));
        let grid = (37u32, 29u32);
        // Room for 16 rows and 5 invocations: two bands of whole 8-row workgroup rows, 16 rows and 13.
        let o = GpuRunOptions {
            max_scratch_binding_bytes: Some((16 * 37 + 5) * p * 4),
            ..GpuRunOptions::default()
        };
        let inputs = random_inputs(&k, 11, grid);
        let tiles = tiled_differential(g, "stack_dfs 2D in bands", &k, &inputs, &o);
        let band = |y0: u32, rows: u32| Tile {
            offset: (0, y0),
            groups: (37u32.div_ceil(8), rows.div_ceil(8)),
            scratch_base: (u64::from(y0) * 37 * p) as u32,
        };
        assert_eq!(tiles, vec![band(0, 16), band(16, 13)]);
    });
}

#[test]
fn thread_major_scratch_splits_a_row_when_one_workgroup_row_is_too_big() {
    with_gpu(|g| {
        // 1D: the grid is one row of 1000, workgroups of 64, room for 200 slabs: pieces of 3 workgroups.
        let k = stack_dfs("thread-major", false);
        let p = u64::from(slab_words(&k));
        let o = GpuRunOptions {
            max_scratch_binding_bytes: Some(200 * p * 4),
            ..GpuRunOptions::default()
        };
        let inputs = random_inputs(&k, 12, (1000, 1));
        let tiles = tiled_differential(g, "stack_dfs 1D in pieces", &k, &inputs, &o);
        let want: Vec<Tile> = (0..6)
            .map(|i| Tile {
                offset: (192 * i, 0),
                groups: (if i < 5 { 3 } else { 1 }, 1),
                scratch_base: (u64::from(192 * i) * p) as u32,
            })
            .collect();
        assert_eq!(tiles, want);

        // 2D with 8x8 workgroups on a grid 37 wide: a piece of c columns spans 7 * 37 + c slabs, so room for
        // 7 * 37 + 16 gives pieces of 16 columns; the last workgroup row (5 grid rows) fits whole.
        let k = stack_dfs("thread-major", true);
        let p = u64::from(slab_words(&k));
        let o = GpuRunOptions {
            max_scratch_binding_bytes: Some((7 * 37 + 16) * p * 4),
            ..GpuRunOptions::default()
        };
        let inputs = random_inputs(&k, 13, (37, 29));
        let tiles = tiled_differential(g, "stack_dfs 2D in pieces", &k, &inputs, &o);
        let mut want = Vec::new();
        for y0 in [0u32, 8, 16] {
            for (x0, groups) in [(0u32, 2u32), (16, 2), (32, 1)] {
                want.push(Tile {
                    offset: (x0, y0),
                    groups: (groups, 1),
                    scratch_base: ((u64::from(y0) * 37 + u64::from(x0)) * p) as u32,
                });
            }
        }
        want.push(Tile {
            offset: (0, 24),
            groups: (5, 1),
            scratch_base: (24 * 37 * p) as u32,
        });
        assert_eq!(tiles, want);
    });
}

#[test]
fn scratch_that_no_tiling_can_fit_is_refused_with_the_reason() {
    with_gpu(|g| {
        // One workgroup of 64 slabs does not fit a binding of 63.
        let k = stack_dfs("thread-major", false);
        let slab = u64::from(slab_words(&k)) * 4;
        let o = GpuRunOptions {
            max_scratch_binding_bytes: Some(63 * slab),
            ..GpuRunOptions::default()
        };
        let inputs = random_inputs(&k, 14, (1000, 1));
        let shader = ShaderInput::Wgsl(wgsl::emit(&k, &Default::default()).expect("WGSL"));
        let e = g.run(&k, &shader, &inputs, &o).expect_err("cannot fit");
        let msg = e.to_string();
        match e {
            GpuError::BufferTooLarge {
                size,
                limit,
                limit_name,
                ..
            } => {
                assert_eq!((size, limit), (1000 * slab, 63 * slab));
                assert!(limit_name.contains("max_scratch_binding_bytes"), "{msg}");
                assert!(msg.contains("one workgroup of 64x1"), "{msg}");
                assert!(msg.contains(&format!("{} bytes", 64 * slab)), "{msg}");
            }
            other => panic!("expected BufferTooLarge, got {other}"),
        }

        // The interleaved layout over the same limit names the layout instead.
        let k = stack_dfs("interleaved", false);
        assert_eq!(
            k.scratch.map(|s| s.layout),
            Some(ScratchLayout::Interleaved)
        );
        let shader = ShaderInput::Wgsl(wgsl::emit(&k, &Default::default()).expect("WGSL"));
        let msg = g
            .run(&k, &shader, &inputs, &o)
            .expect_err("interleaved cannot be tiled")
            .to_string();
        assert!(msg.contains("interleaved layout"), "{msg}");
    });
}

#[test]
fn invalid_shaders_are_errors_not_panics() {
    with_gpu(|g| {
        let k = kernel(HAND_KERNEL);
        let inputs = hand_inputs(&k, (4, 4));
        let shader_stage = |s: ShaderInput| match run(g, &k, &s, &inputs) {
            Err(GpuError::Shader { stage, message, .. }) => (stage, message),
            Err(other) => panic!("expected a shader error, got {other}"),
            Ok(_) => panic!("an invalid shader ran"),
        };
        let (stage, msg) = shader_stage(ShaderInput::Wgsl("fn main( {".into()));
        assert_eq!(stage, "wgsl", "{msg}");
        // Valid WGSL with a binding the layout does not have: the explicit pipeline layout catches it.
        let wrong = hand_wgsl((8, 8))
            .replace(
                "@compute",
                "@group(0) @binding(9) var<storage, read> extra: array<u32>;\n@compute",
            )
            .replace("u[i] = (i * params.m) ^ y;", "u[i] = extra[i];");
        let (stage, msg) = shader_stage(ShaderInput::Wgsl(wrong));
        assert_eq!(stage, "pipeline", "{msg}");
        let (stage, msg) = shader_stage(ShaderInput::Spirv(vec![1, 2, 3]));
        assert_eq!(stage, "spir-v header", "{msg}");
        let (stage, msg) = shader_stage(ShaderInput::Spirv(vec![
            0x0723_0203,
            0x0001_0300,
            0,
            10,
            0,
            99,
        ]));
        assert_eq!(stage, "spir-v (naga)", "{msg}");
    });
}

#[test]
fn a_flagged_fuel_output_names_the_first_invocation() {
    with_gpu(|g| {
        let k = kernel(&format!(
            "kernel fuel dims(2) {{ output r: u32; output {FUEL_OUTPUT}: u32; \
             (global_id.x, select(eq(global_id.y, 2u), 1u, 0u)) }}"
        ));
        let shader = "struct Params { width: u32, height: u32, off_x: u32, off_y: u32 }
@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read_write> r: array<u32>;
@group(0) @binding(2) var<storage, read_write> fuel: array<u32>;
@compute @workgroup_size(8, 8, 1)
fn main(@builtin(global_invocation_id) g: vec3<u32>) {
  let x = params.off_x + g.x;
  let y = params.off_y + g.y;
  if (x >= params.width || y >= params.height) { return; }
  let i = y * params.width + x;
  r[i] = x;
  fuel[i] = select(0u, 1u, y == 2u);
}";
        let inputs = random_inputs(&k, 0, (5, 4));
        match run(g, &k, &ShaderInput::Wgsl(shader.into()), &inputs) {
            Err(e @ GpuError::LoopFuelExhausted { .. }) => {
                let msg = e.to_string();
                assert!(
                    msg.contains("loop fuel exhausted at invocation (0, 2)"),
                    "{msg}"
                );
                assert!(msg.contains("5 invocations"), "{msg}");
            }
            Err(other) => panic!("expected LoopFuelExhausted, got {other}"),
            Ok(_) => panic!("a flagged invocation was not reported"),
        }
    });
}

// ---- differential: backends x lowerings ----------------------------------------------------------

#[test]
fn every_example_and_lowering_matches_the_interpreter() {
    with_gpu(|g| {
        for (name, m) in examples::example_modules() {
            for pipeline in PIPELINES.iter() {
                let lowered =
                    lower(&m, pipeline).unwrap_or_else(|e| panic!("{name}: {pipeline}: {e}"));
                for k in &lowered.kernels {
                    let grid = k.grid.default.unwrap_or((64, 1));
                    let inputs = random_inputs(k, 3, grid);
                    let what = format!("{name} `{}` {pipeline}", k.name);
                    differential(g, &what, k, &inputs);
                }
            }
        }
    });
}

/// Random kernels under every lowering: both backends against the interpreter, f32 outputs of kernels with
/// an f32 `div`, `sqrt` or `fma` within [`INEXACT_ULPS`], integer outputs always exact, every SPIR-V module
/// through `spirv-val`. A kernel global-stack cannot lower (not linear) is not applicable to it; any other
/// kernel not run counts as skipped, and more than 5% skipped fails the test.
#[test]
fn random_kernels_match_the_interpreter_under_every_lowering() {
    with_gpu(|g| {
        const SEEDS: u64 = 40;
        let cfg = RandomConfig {
            kernels: 1,
            ..RandomConfig::default()
        };
        let (mut ran, mut inexact, mut not_linear) = (0usize, 0usize, 0usize);
        let mut skipped: Vec<String> = Vec::new();
        let mut jobs = Vec::new();
        for seed in 0..SEEDS {
            let source = random_kernel(seed, &cfg);
            for (a, pipeline) in Approach::ALL.iter().zip(PIPELINES.iter()) {
                let what = format!("random seed {seed} {pipeline}");
                let m = match lower(
                    &Module {
                        kernels: vec![source.clone()],
                    },
                    pipeline,
                ) {
                    Ok(m) => m,
                    Err(_) if a.needs_linear() => {
                        not_linear += 1;
                        continue;
                    }
                    Err(e) => {
                        skipped.push(format!("{what}: lowering: {e}"));
                        continue;
                    }
                };
                let k = &m.kernels[0];
                let ulps = allowed_ulps(k);
                let emitted = wgsl::emit(k, &wgsl::WgslOptions::default())
                    .map_err(|e| e.to_string())
                    .and_then(|w| {
                        spirv::emit(k, &spirv::SpirvOptions::default())
                            .map(|s| (w, s))
                            .map_err(|e| e.to_string())
                    });
                let (text, words) = match emitted {
                    Ok(x) => x,
                    Err(e) => {
                        skipped.push(format!("{what}: not emitted: {e}"));
                        continue;
                    }
                };
                let grid = if k.grid.dims == 2 { (7, 5) } else { (33, 1) };
                let inputs = random_inputs(k, seed + 1, grid);
                let want = run_kernel(k, &inputs, &InterpOptions::default())
                    .unwrap_or_else(|e| panic!("{what}: interpreter: {e}"));
                let got = run(g, k, &ShaderInput::Wgsl(text.clone()), &inputs)
                    .unwrap_or_else(|e| panic!("{what}: wgsl run: {e}\n{text}"));
                assert_close(&format!("{what} (wgsl)"), k, &got.outputs, &want, ulps);
                let got = run(g, k, &ShaderInput::Spirv(words.clone()), &inputs)
                    .unwrap_or_else(|e| panic!("{what}: spv run: {e}"));
                assert_close(&format!("{what} (spv)"), k, &got.outputs, &want, ulps);
                jobs.push((what, words));
                ran += 1;
                inexact += usize::from(ulps > 0);
            }
        }
        for (what, words) in &jobs {
            spirv_val(words, what);
        }
        let tried = ran + skipped.len();
        eprintln!(
            "{ran} random kernel x lowering pairs match ({inexact} of them with an inexact f32 operation, \
             within {INEXACT_ULPS} ULP); {not_linear} not linear (global-stack); {} skipped",
            skipped.len()
        );
        assert!(
            skipped.len() * 20 <= tried,
            "{} of {tried} random kernel x lowering pairs skipped (over 5%):\n{}",
            skipped.len(),
            skipped.join("\n")
        );
        assert!(ran >= SEEDS as usize * 4, "only {ran} pairs ran");
    });
}

/// Like [`assert_same`], but integer outputs are compared exactly even where computed from an inexact float.
fn assert_close(what: &str, k: &Kernel, got: &[BufferData], want: &[BufferData], ulps: u32) {
    assert_same(what, k, got, want, ulps);
    for ((g, w), o) in got.iter().zip(want).zip(&k.outputs) {
        if w.elem != lalo_ir::Scalar::F32 {
            if let Some(i) = (0..w.len()).find(|&i| g.words[i] != w.words[i]) {
                panic!(
                    "{what}: integer output `{}` differs at element {i}: GPU {:?}, interpreter {:?}",
                    o.name,
                    g.get(i),
                    w.get(i)
                );
            }
        }
    }
}

/// Runs the real `spirv-val --target-env vulkan1.1` on `words`; fails the test if it is missing or rejects
/// the module.
fn spirv_val(words: &[u32], what: &str) {
    if let Err(e) = lalo_backends::spirv::spirv_val(words) {
        panic!("{what}: {e}");
    }
}

#[test]
fn an_endless_loop_with_fuel_terminates_and_is_reported() {
    with_gpu(|g| {
        let k = kernel(
            "kernel forever dims(1) { output r: u32; \
             if lt(global_id.x, 3u) { global_id.x } else { while s = 0u { true } do { add(s, 1u) } } }",
        );
        let k = lalo_passes::fuel::add_loop_fuel(&k, 1000);
        let inputs = random_inputs(&k, 0, (8, 1));
        for shader in [
            ShaderInput::Wgsl(wgsl::emit(&k, &wgsl::WgslOptions::default()).expect("wgsl")),
            ShaderInput::Spirv(spirv::emit(&k, &spirv::SpirvOptions::default()).expect("spv")),
        ] {
            match run(g, &k, &shader, &inputs) {
                Err(e @ GpuError::LoopFuelExhausted { .. }) => {
                    let msg = e.to_string();
                    // Invocations 0..3 take the loop-free arm; 3..8 hit the limit.
                    assert!(msg.contains("at invocation (3, 0)"), "{msg}");
                    assert!(msg.contains("5 invocations"), "{msg}");
                }
                Err(other) => panic!("{}: expected LoopFuelExhausted, got {other}", shader.kind()),
                Ok(_) => panic!("{}: exhausted fuel was not reported", shader.kind()),
            }
        }
    });
}

// ---- kernels as passes leave them in memory ------------------------------------------------------

/// The CLI's GPU path: every example, as written and under every lowering, with loop fuel added to the
/// in-memory kernel, whose variables are bound at several binders and whose nodes are shared between them.
#[test]
fn examples_with_loop_fuel_in_memory_match_the_interpreter() {
    with_gpu(|g| {
        let mut loops = 0;
        for (name, m) in examples::example_modules() {
            let mut forms = vec![("source", m.clone())];
            for pipeline in PIPELINES.iter() {
                let lowered =
                    lower(&m, pipeline).unwrap_or_else(|e| panic!("{name}: {pipeline}: {e}"));
                forms.push((pipeline.as_str(), lowered));
            }
            for (form, lowered) in forms {
                for k in &lowered.kernels {
                    let fuelled =
                        lalo_passes::fuel::add_loop_fuel(k, lalo_passes::fuel::DEFAULT_LIMIT);
                    loops += in_memory::rebound_vars(&fuelled);
                    let grid = k.grid.default.unwrap_or((64, 1));
                    let inputs = random_inputs(&fuelled, 3, grid);
                    let what = format!("{name} `{}` {form} + add-loop-fuel", k.name);
                    differential(g, &what, &fuelled, &inputs);
                    let words = spirv::emit(&fuelled, &spirv::SpirvOptions::default())
                        .unwrap_or_else(|e| panic!("{what}: SPIR-V backend: {e}"));
                    spirv_val(&words, &what);
                }
            }
        }
        // The fuelled loops rebind their state at two binders each.
        assert!(loops > 0);
    });
}

/// One variable bound at sibling binders, with the nodes that read it shared between them, and one bound
/// again inside its own scope: both backends (SPIR-V may refuse the second) against the interpreter and a
/// model in plain Rust.
#[test]
fn variables_bound_at_several_binders_match_the_interpreter() {
    with_gpu(|g| {
        let k = in_memory::rebound();
        assert!(in_memory::rebound_vars(&k) == 2 && in_memory::shared_nodes(&k) >= 3);
        let inputs = random_inputs(&k, 11, (64, 1));
        let w = &inputs.buffers[0].words;
        let want = run_kernel(&k, &inputs, &InterpOptions::default()).expect("interpreter");
        for x in 0..64u32 {
            let (a, b) = in_memory::rebound_model(x, w);
            let i = x as usize;
            assert_eq!(
                (want[0].words[i], want[1].words[i]),
                (a, b),
                "interpreter at {x}"
            );
        }
        differential(g, "rebound", &k, &inputs);

        let k = in_memory::shadowed();
        let inputs = random_inputs(&k, 0, (64, 1));
        let want = run_kernel(&k, &inputs, &InterpOptions::default()).expect("interpreter");
        let model: Vec<u32> = (0..64).map(in_memory::shadowed_model).collect();
        assert_eq!(want[0].words, model, "interpreter");
        let text = wgsl::emit(&k, &wgsl::WgslOptions::default()).expect("WGSL backend");
        let got = run(g, &k, &ShaderInput::Wgsl(text.clone()), &inputs)
            .unwrap_or_else(|e| panic!("wgsl run: {e}\n{text}"));
        assert_same("shadowed (wgsl)", &k, &got.outputs, &want, 0);
        // Both backends print one structured form, which shadows the outer binding as the verifier means.
        let words = spirv::emit(&k, &spirv::SpirvOptions::default()).expect("SPIR-V backend");
        let got = run(g, &k, &ShaderInput::Spirv(words), &inputs).expect("spv run");
        assert_same("shadowed (spv)", &k, &got.outputs, &want, 0);
    });
}
