//! The native backend against the interpreter, bit for bit: every example under every lowering and bounds
//! policy, random kernels, and the f32 operations that the GPU backends may round differently.

mod common;

use common::{example_module, example_modules, in_range, label, lower, parse, same_as_interpreter};
use lalo_backends::inputs::{random_inputs, BufferData, Inputs};
use lalo_ir::random::{random_kernel, RandomConfig};
use lalo_ir::{BoundsPolicy, Kernel, Literal, Module};
use lalo_native::{NativeError, NativeKernel, NativeOptions, NativeRunOptions};
use lalo_passes::lower::Approach;

#[test]
fn every_example_under_every_lowering_and_policy_matches_the_interpreter() {
    let mut ran = 0;
    for (stem, m) in example_modules() {
        for a in Approach::ALL {
            for bounds in BoundsPolicy::ALL {
                let lowered =
                    lower(&m, a, bounds).unwrap_or_else(|e| panic!("{stem} under {a}: {e}"));
                for (k, source) in lowered.kernels.iter().zip(&m.kernels) {
                    let grid = k.grid.default.unwrap_or((64, 1));
                    for seed in 0..2 {
                        let inputs = random_inputs(k, seed, grid);
                        if bounds == BoundsPolicy::Unchecked && !in_range(source, &inputs) {
                            continue;
                        }
                        let what = format!(
                            "examples/{stem}.lalo `{}` under {}, {}, seed {seed}",
                            k.name,
                            label(a),
                            bounds.name()
                        );
                        ran += usize::from(same_as_interpreter(&what, k, &inputs, bounds));
                    }
                }
            }
        }
    }
    assert!(ran >= 4 * 6 * 2 * 2, "only {ran} runs");
}

#[test]
fn the_source_examples_run_unlowered_too() {
    for (stem, m) in example_modules() {
        for k in &m.kernels {
            let grid = k.grid.default.unwrap_or((64, 1));
            let inputs = random_inputs(k, 9, grid);
            let what = format!("examples/{stem}.lalo `{}` unlowered", k.name);
            same_as_interpreter(&what, k, &inputs, BoundsPolicy::ReadZeroSkipWrite);
        }
    }
}

/// Random kernels, each under one lowering in turn and one bounds policy in turn; at least 1,000 run.
#[test]
fn a_thousand_random_kernels_match_the_interpreter() {
    let cfg = RandomConfig {
        kernels: 1,
        ..RandomConfig::default()
    };
    let (mut ran, mut rejected, mut refused) = (0, 0, 0);
    let mut seed = 0u64;
    while ran < 1000 {
        assert!(seed < 2000, "only {ran} of {seed} random kernels ran");
        let k = random_kernel(seed, &cfg);
        let a = Approach::ALL[seed as usize % Approach::ALL.len()];
        let bounds = BoundsPolicy::ALL[(seed / 7) as usize % BoundsPolicy::ALL.len()];
        seed += 1;
        // global-stack needs a linear program; the others take every kernel.
        let source = k.clone();
        let m = match lower(&Module { kernels: vec![k] }, a, bounds) {
            Ok(m) => m,
            Err(e) => {
                assert!(a.needs_linear(), "seed {} {a}: {e}", seed - 1);
                rejected += 1;
                continue;
            }
        };
        let k = &m.kernels[0];
        let grid = if k.grid.dims == 2 { (7, 5) } else { (33, 1) };
        let inputs = random_inputs(k, seed, grid);
        if bounds == BoundsPolicy::Unchecked && !in_range(&source, &inputs) {
            refused += 1;
            continue;
        }
        let what = format!(
            "random seed {} under {}, {}",
            seed - 1,
            label(a),
            bounds.name()
        );
        if same_as_interpreter(&what, k, &inputs, bounds) {
            ran += 1;
        } else {
            refused += 1;
        }
    }
    eprintln!(
        "{ran} random kernels bit-identical; {rejected} not linear (global-stack), {refused} refused by the \
         interpreter (out of range under unchecked)"
    );
}

/// Why a random lowered-stage kernel did not run: the structured builder's or the interpreter's refusal.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Skip {
    /// A store consumed the token a later access is ordered by (tokens are linear).
    TokenConsumed,
    /// A loop body consumes a token made outside the loop.
    TokenFromOutsideLoop,
    /// A scratch access at an offset outside the scratch buffer (the kernel's promise, broken).
    ScratchOutOfRange,
}

/// The kind of a refusal that random generation may cause, or a panic naming any other: a verifier error,
/// an unsupported construct other than token misuse, or an interpreter failure other than a scratch
/// offset out of range would be a bug in the generator, the builder or the interpreter.
fn skip_kind(seed: u64, refusal: &str, e: &dyn std::fmt::Display) -> Skip {
    let text = e.to_string();
    let kind = if text.contains("its token was consumed by a store emitted before it") {
        Some(Skip::TokenConsumed)
    } else if text.contains("consumes a token made outside the enclosing loop") {
        Some(Skip::TokenFromOutsideLoop)
    } else {
        None
    };
    kind.unwrap_or_else(|| panic!("random scratch seed {seed}: unexpected {refusal}: {text}"))
}

/// Random lowered-stage kernels: raw scratch loads and stores and memory tokens. Random tokens are often
/// used non-linearly and random offsets often fall outside the scratch buffer, so many kernels are refused;
/// each refusal must be one of those kinds, and at least the measured share must run.
#[test]
fn random_scratch_kernels_match_the_interpreter() {
    let cfg = RandomConfig {
        kernels: 1,
        lowered: true,
        ..RandomConfig::default()
    };
    const SEEDS: u64 = 200;
    let mut ran = 0;
    let mut skipped = std::collections::BTreeMap::<Skip, u32>::new();
    for seed in 0..SEEDS {
        let k = random_kernel(seed, &cfg);
        if let Err(e) = lalo_backends::structured::build(&k, BoundsPolicy::Restrict) {
            let kind = match &e {
                lalo_backends::structured::BuildError::Unsupported { .. } => {
                    skip_kind(seed, "build error", &e)
                }
                _ => panic!("random scratch seed {seed}: unexpected build error: {e}"),
            };
            *skipped.entry(kind).or_default() += 1;
            continue;
        }
        let grid = if k.grid.dims == 2 { (5, 3) } else { (17, 1) };
        let inputs = random_inputs(&k, seed, grid);
        // The interpreter's scratch checks stand in for the kernel's promise: skip what it refuses.
        let want = lalo_backends::interp::run_kernel(
            &k,
            &inputs,
            &lalo_backends::interp::InterpOptions {
                threads: 1,
                ..Default::default()
            },
        );
        let want = match want {
            Ok(w) => w,
            Err(lalo_backends::interp::InterpError::ScratchOutOfRange { .. }) => {
                *skipped.entry(Skip::ScratchOutOfRange).or_default() += 1;
                continue;
            }
            Err(e) => panic!("random scratch seed {seed}: unexpected interpreter error: {e}"),
        };
        let got = lalo_native::run_kernel(&k, &inputs, BoundsPolicy::Restrict)
            .unwrap_or_else(|e| panic!("random scratch seed {seed}: {e}"));
        common::assert_bits(&format!("random scratch seed {seed}"), &k, &got, &want);
        ran += 1;
    }
    eprintln!("{ran} of {SEEDS} random scratch kernels ran; skipped: {skipped:?}");
    // Measured: 158 of 200 run (3 token consumed, 1 token from outside a loop, 38 scratch out of range).
    // A builder or interpreter that starts refusing what it ran before falls below three quarters.
    assert!(
        ran >= SEEDS * 3 / 4,
        "only {ran} of {SEEDS} random scratch kernels ran; skipped: {skipped:?}"
    );
}

/// f32 division, square root and fma (fused: one rounding) on values that tell them apart from their
/// unfused or approximate forms: subnormals, signed zeros, infinities, NaNs with payloads.
const FLOAT_OPS: &str = "
kernel floats dims(1) {
  input a: [f32; 64];
  input b: [f32; 64];
  input c: [f32; 64];
  output q: f32;
  output r: f32;
  output f: f32;
  output g: f32;
  output h: i32;
  let i = global_id.x;
  (div(a[i], b[i]), sqrt(a[i]), fma(a[i], b[i], c[i]), floor(c[i]), cast<i32>(mul(a[i], b[i])))
}";

fn float_inputs(n: usize, seed: u64) -> Vec<BufferData> {
    let mut rng = lalo_ir::random::SplitMix64::new(seed);
    let special = [
        0.0f32,
        -0.0,
        1.0,
        -1.0,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::MIN_POSITIVE,
        1e-40,
        -3e-39,
        f32::MAX,
        1.0 + f32::EPSILON,
        1.0 - f32::EPSILON / 2.0,
        3.0e9,
        -2.5,
    ];
    (0..3)
        .map(|_| {
            let words = (0..n)
                .map(|_| match rng.below(4) {
                    0 => special[rng.below(special.len())].to_bits(),
                    1 => {
                        0x7fc0_0000
                            | (rng.next_u32() & 0x003f_ffff)
                            | (rng.next_u32() & 0x8000_0000)
                    }
                    _ => rng.next_u32(),
                })
                .collect();
            BufferData {
                elem: lalo_ir::Scalar::F32,
                words,
            }
        })
        .collect()
}

#[test]
fn f32_div_sqrt_fma_floor_and_casts_are_bit_exact() {
    let k = parse(FLOAT_OPS).kernels.remove(0);
    for baseline_isa in [false, true] {
        for seed in 0..8 {
            let n = 4096;
            let inputs = Inputs {
                grid: (n as u32, 1),
                params: vec![],
                buffers: float_inputs(n, seed),
            };
            let want = lalo_backends::interp::run_kernel(&k, &inputs, &Default::default())
                .expect("interp");
            let got = run_once(&k, baseline_isa, &inputs);
            let what = format!("float ops, seed {seed}, baseline isa {baseline_isa}");
            common::assert_bits(&what, &k, &got.outputs, &want);
        }
    }
}

/// A product that rounds away from the exact one: `fma(x, x, -round(x*x))` is the rounding error, not 0.
#[test]
fn fma_is_fused_on_the_host_and_on_the_baseline() {
    let k = parse(
        "kernel fused dims(1) { param x: f32; output e: f32; fma($x, $x, neg(mul($x, $x))) }",
    )
    .kernels
    .remove(0);
    let x = 1.0f32 + f32::EPSILON;
    let inputs = Inputs {
        grid: (1, 1),
        params: vec![Literal::f32(x)],
        buffers: vec![],
    };
    let exact = x.mul_add(x, -(x * x));
    assert_ne!(exact, 0.0);
    for baseline_isa in [false, true] {
        let got = run_once(&k, baseline_isa, &inputs);
        assert_eq!(
            got.outputs[0].words[0],
            exact.to_bits(),
            "baseline isa {baseline_isa}"
        );
    }
}

#[test]
fn an_endless_loop_with_fuel_stops_and_names_the_first_invocation() {
    let k = parse(
        "kernel forever dims(1) { output r: u32; \
         if lt(global_id.x, 3u) { global_id.x } else { while s = 0u { true } do { add(s, 1u) } } }",
    )
    .kernels
    .remove(0);
    let k = lalo_passes::fuel::add_loop_fuel(&k, 1000);
    let inputs = random_inputs(&k, 0, (8, 1));
    let nk = NativeKernel::compile(&k, &NativeOptions::default()).expect("compile");
    match nk.run(&inputs, &NativeRunOptions::default()) {
        Err(e @ NativeError::LoopFuelExhausted { .. }) => {
            let msg = e.to_string();
            assert!(msg.contains("at invocation (3, 0)"), "{msg}");
            assert!(msg.contains("5 invocations"), "{msg}");
        }
        other => panic!("expected LoopFuelExhausted, got {other:?}"),
    }
}

#[test]
fn thread_counts_and_repeats_give_the_same_outputs() {
    let m = example_module("stack_dfs");
    let m = lower(
        &m,
        Approach::ALL[Approach::ALL.len() - 1],
        BoundsPolicy::Restrict,
    )
    .expect("lowered");
    let k = &m.kernels[0];
    let inputs = random_inputs(k, 5, (3001, 1));
    let nk = NativeKernel::compile(k, &NativeOptions::default()).expect("compile");
    let one = nk
        .run(
            &inputs,
            &NativeRunOptions {
                threads: 1,
                ..Default::default()
            },
        )
        .expect("1 thread");
    assert_eq!(one.threads, 1);
    let three = nk
        .run(
            &inputs,
            &NativeRunOptions {
                threads: 3,
                warmup: 1,
                repeats: 2,
            },
        )
        .expect("3 threads");
    assert_eq!((three.threads, three.times_ms.len()), (3, 2));
    assert_eq!(one.outputs, three.outputs);
}

#[test]
fn an_empty_input_reads_zero() {
    let k =
        parse("kernel empty dims(1) { input a: [u32; 0]; output o: u32; add(a[global_id.x], 7u) }")
            .kernels
            .remove(0);
    let inputs = Inputs {
        grid: (4, 1),
        params: vec![],
        buffers: vec![BufferData::from_u32(&[])],
    };
    assert!(same_as_interpreter(
        "empty input",
        &k,
        &inputs,
        BoundsPolicy::Restrict
    ));
}

/// `k` compiled for the host (or the baseline ISA) and run once on `inputs`.
fn run_once(k: &Kernel, baseline_isa: bool, inputs: &Inputs) -> lalo_native::NativeRun {
    let opts = NativeOptions {
        baseline_isa,
        ..Default::default()
    };
    let nk = NativeKernel::compile(k, &opts).expect("compile");
    nk.run(inputs, &NativeRunOptions::default()).expect("run")
}
