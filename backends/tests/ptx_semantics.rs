//! What the printed PTX computes, checked without a GPU: every module runs on the test-only PTX interpreter
//! (written from NVIDIA's PTX ISA manual, reading the text only) and must give the reference interpreter's
//! bits, NaN for NaN: every example under every lowering and bounds policy as lalo's PTX (array locals as
//! `.local` arrays and as registers) and as LLVM's (lalo's LLVM IR through `opt-16` and `llc-16`), and 500
//! random kernels as lalo's PTX and as LLVM's.

mod examples;
mod ptx_run;

use examples::example_modules;
use lalo_backends::inputs::{random_inputs, BufferData, Inputs};
use lalo_backends::interp::{self, InterpOptions};
use lalo_backends::ptx::ArrayStorage;
use lalo_ir::random::{random_kernel, RandomConfig};
use lalo_ir::{BoundsPolicy, Kernel, Module};
use lalo_passes::lower::Approach;
use lalo_passes::manager::{run_pipeline, RunOptions};
use ptx_run::{assert_same_bits, same_bits, PtxKernel};

fn lower(m: &Module, a: Approach, bounds: BoundsPolicy) -> Result<Module, String> {
    run_pipeline(
        &a.pipeline(bounds),
        m.clone(),
        &RunOptions::default(),
        &mut |_| {},
    )
    .map(|(m, _)| m)
    .map_err(|e| format!("{e:?}"))
}

fn interp_opts(bounds: BoundsPolicy) -> InterpOptions {
    InterpOptions {
        bounds,
        threads: 1,
        ..InterpOptions::default()
    }
}

/// Whether the unlowered `source` keeps every vector access in range on `inputs`: an `unchecked` access
/// means something only then (the interpreter refuses one that is not).
fn in_range(source: &Kernel, inputs: &Inputs) -> bool {
    interp::run_kernel(source, inputs, &interp_opts(BoundsPolicy::Unchecked)).is_ok()
}

/// `k`'s PTX: lalo's with array locals stored as `arrays` says, or LLVM's for `None`; `None` where the
/// structured form refuses an `unchecked` constant index out of range (a broken promise the interpreter may
/// never reach).
fn produce(
    what: &str,
    k: &Kernel,
    bounds: BoundsPolicy,
    arrays: Option<ArrayStorage>,
) -> Option<PtxKernel> {
    let ptx = match arrays {
        None => PtxKernel::from_llvm(k, bounds),
        Some(arrays) => PtxKernel::with_arrays(k, bounds, arrays),
    };
    match ptx {
        Ok(p) => Some(p),
        Err(e) if bounds == BoundsPolicy::Unchecked && e.contains("out of range") => None,
        Err(e) => panic!("{what}: {e}"),
    }
}

/// Runs `k`'s PTX (lalo's with array locals stored as `arrays` says, or LLVM's for `None`) and the
/// interpreter on `inputs` and fails unless they agree. Returns the PTX interpreter's instruction count, or
/// `None` where [`produce`] gives no PTX.
fn same_with_arrays(
    what: &str,
    k: &Kernel,
    inputs: &Inputs,
    bounds: BoundsPolicy,
    arrays: Option<ArrayStorage>,
) -> Option<u64> {
    let want = reference(what, k, inputs, bounds);
    produce(what, k, bounds, arrays).map(|ptx| same(what, &ptx, inputs, &want))
}

/// The reference interpreter's outputs of `k` on `inputs`.
fn reference(what: &str, k: &Kernel, inputs: &Inputs, bounds: BoundsPolicy) -> Vec<BufferData> {
    interp::run_kernel(k, inputs, &interp_opts(bounds))
        .unwrap_or_else(|e| panic!("{what}: the interpreter failed: {e}"))
}

/// Runs `ptx` on `inputs` and fails unless it gives the reference outputs `want`; the PTX interpreter's
/// instruction count.
fn same(what: &str, ptx: &PtxKernel, inputs: &Inputs, want: &[BufferData]) -> u64 {
    let k = &ptx.kernel;
    let (got, stats) = ptx
        .run(inputs)
        .unwrap_or_else(|e| panic!("{what}: the PTX interpreter: {e}\n{}", ptx.text));
    assert_same_bits(what, k, &got, want, &ptx.text);
    assert_eq!(stats.threads % 64, 0, "{what}: whole blocks run");
    stats.instructions
}

#[test]
fn every_example_under_every_lowering_and_policy_computes_the_interpreters_bits() {
    let mut ran = 0;
    for (stem, m) in example_modules() {
        for a in Approach::ALL {
            for bounds in BoundsPolicy::ALL {
                let lowered =
                    lower(&m, a, bounds).unwrap_or_else(|e| panic!("{stem} under {a}: {e}"));
                for (k, source) in lowered.kernels.iter().zip(&m.kernels) {
                    let grid = k.grid.default.unwrap_or((64, 1));
                    let what = format!(
                        "examples/{stem}.lalo `{}` under {a}, {}",
                        k.name,
                        bounds.name()
                    );
                    // Each producer's PTX once, run on both seeds' inputs.
                    let producers: Vec<_> = [
                        Some(ArrayStorage::Local),
                        Some(ArrayStorage::Registers),
                        None,
                    ]
                    .into_iter()
                    .map(|arrays| (arrays, produce(&what, k, bounds, arrays)))
                    .collect();
                    for seed in 0..2 {
                        let inputs = random_inputs(k, seed, grid);
                        if bounds == BoundsPolicy::Unchecked && !in_range(source, &inputs) {
                            continue;
                        }
                        let want = reference(&what, k, &inputs, bounds);
                        for (arrays, ptx) in &producers {
                            let Some(ptx) = ptx else { continue };
                            let what = format!("{what}, seed {seed}, arrays {arrays:?}");
                            assert!(same(&what, ptx, &inputs, &want) > 0, "{what}");
                            ran += 1;
                        }
                    }
                }
            }
        }
    }
    // Five example files, six lowerings, three policies, two input seeds, three producers; `unchecked` runs
    // only in range.
    assert!(ran >= 5 * 6 * 2 * 2 * 3, "only {ran} runs");
}

/// Random kernels, each under one lowering, one bounds policy and one array storage in turn; 500 must run.
#[test]
fn five_hundred_random_kernels_compute_the_interpreters_bits() {
    let cfg = RandomConfig {
        kernels: 1,
        ..RandomConfig::default()
    };
    let (mut ran, mut rejected, mut refused) = (0, 0, 0);
    let mut seed = 0u64;
    while ran < 500 {
        assert!(seed < 1500, "only {ran} of {seed} random kernels ran");
        let k = random_kernel(seed, &cfg);
        let a = Approach::ALL[seed as usize % Approach::ALL.len()];
        let bounds = BoundsPolicy::ALL[(seed / 7) as usize % BoundsPolicy::ALL.len()];
        let what = format!("random seed {seed} under {a}, {}", bounds.name());
        seed += 1;
        let source = k.clone();
        let m = match lower(&Module { kernels: vec![k] }, a, bounds) {
            Ok(m) => m,
            Err(e) => {
                // global-stack needs a linear program; the others take every kernel.
                assert!(a.needs_linear(), "{what}: {e}");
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
        // Every other kernel with its array locals as registers.
        let arrays = [ArrayStorage::Local, ArrayStorage::Registers][(seed / 3) as usize % 2];
        match same_with_arrays(
            &format!("{what}, arrays {arrays:?}"),
            k,
            &inputs,
            bounds,
            Some(arrays),
        ) {
            Some(_) => ran += 1,
            None => refused += 1,
        }
    }
    eprintln!("{ran} random kernels bit-identical on PTX; {rejected} not linear (global-stack), {refused} out of range under unchecked");
    // Most kernels are linear and in range: a generator change that made most of them skip would hide bugs.
    assert!(
        ran * 2 > (ran + rejected + refused),
        "{ran} ran, {rejected} rejected, {refused} refused"
    );
}

/// 500 random kernels through LLVM (lalo's LLVM IR, `opt-16`, `llc-16`), each under one lowering and bounds
/// policy in turn, must give the interpreter's bits. Three kinds are counted apart (and do not count towards
/// the 500): a kernel whose outputs differ must have a `max.f32` or `min.f32` in LLVM's PTX (the finding
/// pinned below), or differ only in the payload of NaNs that a bitcast makes an integer output (a payload is
/// undefined, docs/ir.md), and lalo's own PTX of it must be exact; and LLVM's PTX may use instructions
/// outside the interpreter's subset (vector loads and stores of bytes, `st.v2.u8`), which the interpreter
/// refuses by name: at most one kernel in five may be refused so.
#[test]
fn five_hundred_random_kernels_through_llvm_compute_the_interpreters_bits() {
    let cfg = RandomConfig {
        kernels: 1,
        ..RandomConfig::default()
    };
    let (mut exact, mut flipped, mut skipped, mut outside, mut payloads) = (0, 0, 0, 0, 0);
    let mut seed = 10_000u64;
    while exact < 500 {
        assert!(
            seed < 11_500,
            "only {exact} of {} random kernels ran",
            seed - 10_000
        );
        let k = random_kernel(seed, &cfg);
        let a = Approach::ALL[seed as usize % Approach::ALL.len()];
        let bounds = BoundsPolicy::ALL[(seed / 7) as usize % BoundsPolicy::ALL.len()];
        let what = format!(
            "random seed {seed} under {a}, {} through LLVM",
            bounds.name()
        );
        seed += 1;
        let source = k.clone();
        let Ok(m) = lower(&Module { kernels: vec![k] }, a, bounds) else {
            skipped += 1;
            continue;
        };
        let k = &m.kernels[0];
        let grid = if k.grid.dims == 2 { (7, 5) } else { (33, 1) };
        let inputs = random_inputs(k, seed, grid);
        if bounds == BoundsPolicy::Unchecked && !in_range(&source, &inputs) {
            skipped += 1;
            continue;
        }
        let want = interp::run_kernel(k, &inputs, &interp_opts(bounds))
            .unwrap_or_else(|e| panic!("{what}: the interpreter failed: {e}"));
        let llvm = match PtxKernel::from_llvm(k, bounds) {
            Ok(p) => p,
            Err(e) if bounds == BoundsPolicy::Unchecked && e.contains("out of range") => {
                skipped += 1;
                continue;
            }
            Err(e) if e.contains("outside the PTX subset") || e.contains("outside the subset") => {
                outside += 1;
                continue;
            }
            Err(e) => panic!("{what}: {e}"),
        };
        let (got, _) = llvm
            .run(&inputs)
            .unwrap_or_else(|e| panic!("{what}: the PTX interpreter: {e}\n{}", llvm.text));
        if same_bits(&got, &want) {
            exact += 1;
            continue;
        }
        let minmax = llvm.text.contains("max.f32") || llvm.text.contains("min.f32");
        // A NaN's payload is undefined (docs/ir.md); a bitcast to an integer output makes it visible, and
        // LLVM folds operations on NaN constants to the canonical NaN.
        let seen_payload =
            lalo_ir::text::print_kernel(k).contains("bitcast<") && nan_payloads_only(&got, &want);
        if !minmax && !seen_payload {
            assert_same_bits(&what, k, &got, &want, &llvm.text);
        }
        let lalo = PtxKernel::new(k, bounds).unwrap().run(&inputs).unwrap().0;
        assert_same_bits(&format!("{what}, lalo's PTX"), k, &lalo, &want, "");
        if seen_payload && !minmax {
            payloads += 1;
        } else {
            flipped += 1;
        }
    }
    eprintln!(
        "{exact} random kernels bit-identical through LLVM; {flipped} differ where LLVM made max.f32/min.f32; \
         {payloads} only in the payload of a NaN bitcast to an integer; {outside} use instructions outside \
         the interpreter's subset; {skipped} skipped (not linear for a memory stack, out of range under \
         unchecked)"
    );
    assert!(
        payloads * 20 < exact,
        "{payloads} kernels differ in NaN payloads"
    );
    assert!(
        flipped * 20 < exact,
        "{flipped} kernels differ through LLVM"
    );
    assert!(outside * 5 < exact, "{outside} kernels outside the subset");
}

/// What the interpreter found on the random kernels through LLVM, pinned: LLVM 16's NVPTX backend turns
/// `select(fcmp ogt x, -0.0), x, -0.0` (lalo's `max` of floats) into `max.f32` (it does so at `-O0` too),
/// which does not keep the IR's choice between zeros of both signs: for x = +0.0 the IR, and lalo's PTX, give
/// -0.0; `max.f32` of +0.0 and -0.0 gives +0.0 in the interpreter (which orders -0 below +0, as IEEE 754-2019
/// does; where a zero's sign is left open, as IEEE 754-2008's maxNum leaves it, the result is no longer
/// defined at all), so `1 / max(x, -0.0)` is +inf where it should be -inf. Where LLVM stops doing this, this
/// test fails, and the random kernels can run through LLVM too.
#[test]
fn llvm_16_turns_a_select_of_an_ordered_compare_into_max_f32_and_flips_a_signed_zero() {
    let m = lalo_ir::text::parse_module(
        "kernel m dims(1) grid(1) {\n  param a: f32;\n  output o: f32;\n  div(1.0, max($a, -0.0))\n}\n",
    )
    .unwrap();
    let k = &m.kernels[0];
    let inputs = Inputs {
        grid: (1, 1),
        params: vec![lalo_ir::Literal::f32(0.0)],
        buffers: vec![],
    };
    let bounds = BoundsPolicy::Restrict;
    let want = interp::run_kernel(k, &inputs, &interp_opts(bounds)).unwrap();
    assert_eq!(f32::from_bits(want[0].words[0]), f32::NEG_INFINITY);
    let lalo = PtxKernel::new(k, bounds).unwrap().run(&inputs).unwrap().0;
    assert_eq!(
        lalo[0].words, want[0].words,
        "lalo's PTX keeps the IR's -0.0"
    );
    let llvm = PtxKernel::from_llvm(k, bounds).unwrap();
    assert!(llvm.text.contains("max.f32"), "{}", llvm.text);
    let got = llvm.run(&inputs).unwrap().0;
    assert_eq!(
        f32::from_bits(got[0].words[0]),
        f32::INFINITY,
        "{}",
        llvm.text
    );
}

/// Whether every word where `got` and `want` differ is, seen as an f32, a NaN in both.
fn nan_payloads_only(got: &[BufferData], want: &[BufferData]) -> bool {
    let nan = |w: u32| f32::from_bits(w).is_nan();
    got.iter().zip(want).all(|(g, w)| {
        g.words
            .iter()
            .zip(&w.words)
            .all(|(&a, &b)| a == b || (nan(a) && nan(b)))
    })
}
