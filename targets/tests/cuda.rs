//! The `cuda` target against the interpreter, bit for bit (NaN for NaN), wherever a CUDA device exists: every
//! example under every lowering and bounds policy, and random kernels. Where there is none, each test says it
//! skipped and checks only that preparing a kernel is refused with a clear error.

#![cfg(feature = "cuda")]

#[path = "../../backends/tests/examples/mod.rs"]
mod examples;

use lalo_backends::inputs::{random_inputs, BufferData, Inputs};
use lalo_backends::interp::{self, InterpOptions};
use lalo_ir::random::{random_kernel, RandomConfig};
use lalo_ir::{BoundsPolicy, Kernel, Module, Scalar};
use lalo_passes::lower::Approach;
use lalo_passes::manager::{run_pipeline, RunOptions};
use lalo_targets::{PrepareOptions, Target, CUDA};

/// Whether this machine has a CUDA device; prints why the test skips when not.
fn device(test: &str) -> bool {
    let k = examples::example_modules().remove(0).1.kernels.remove(0);
    match CUDA.prepare(&k, &PrepareOptions::default()) {
        Ok(_) => true,
        Err(e) => {
            let e = e.to_string();
            assert!(
                e.starts_with("target `cuda`: no CUDA"),
                "an unclear refusal: {e}"
            );
            eprintln!("{test}: skipped, no CUDA device here ({e})");
            false
        }
    }
}

fn lower(m: &Module, a: Approach, bounds: BoundsPolicy) -> Option<Module> {
    run_pipeline(
        &a.pipeline(bounds),
        m.clone(),
        &RunOptions::default(),
        &mut |_| {},
    )
    .map(|(m, _)| m)
    .ok()
}

/// Runs `k` on the device and in the interpreter; fails unless the bits agree. Returns whether it ran (the
/// interpreter refuses an out-of-range access under `unchecked`).
fn same_as_interpreter(what: &str, k: &Kernel, inputs: &Inputs, bounds: BoundsPolicy) -> bool {
    let opts = InterpOptions {
        bounds,
        ..InterpOptions::default()
    };
    let Ok(want) = interp::run_kernel(k, inputs, &opts) else {
        assert_eq!(
            bounds,
            BoundsPolicy::Unchecked,
            "{what}: the interpreter failed"
        );
        return false;
    };
    let prepared = CUDA
        .prepare(
            k,
            &PrepareOptions {
                bounds,
                ..PrepareOptions::default()
            },
        )
        .unwrap_or_else(|e| panic!("{what}: {e}"));
    let got = prepared
        .run(inputs, &Default::default())
        .unwrap_or_else(|e| panic!("{what}: {e}"))
        .outputs;
    let nan = |b: &BufferData, w: u32| b.elem == Scalar::F32 && f32::from_bits(w).is_nan();
    for (o, (g, w)) in k.outputs.iter().zip(got.iter().zip(&want)) {
        assert_eq!(g.words.len(), w.words.len(), "{what}: `{}`", o.name);
        for i in 0..g.words.len() {
            let (a, b) = (g.words[i], w.words[i]);
            assert!(
                a == b || (nan(g, a) && nan(w, b)),
                "{what}: `{}`[{i}]: 0x{a:08x} vs 0x{b:08x}",
                o.name
            );
        }
    }
    true
}

#[test]
fn every_example_under_every_lowering_and_policy_matches_the_interpreter_on_cuda() {
    if !device("examples") {
        return;
    }
    let mut ran = 0;
    for (stem, m) in examples::example_modules() {
        for a in Approach::ALL {
            for bounds in BoundsPolicy::ALL {
                let lowered = lower(&m, a, bounds).unwrap_or_else(|| panic!("{stem} under {a}"));
                for k in &lowered.kernels {
                    let inputs = random_inputs(k, 1, k.grid.default.unwrap_or((64, 1)));
                    let what = format!("{stem} `{}` under {a}, {}", k.name, bounds.name());
                    ran += usize::from(same_as_interpreter(&what, k, &inputs, bounds));
                }
            }
        }
    }
    assert!(ran >= 5 * 6 * 2, "only {ran} ran");
}

#[test]
fn random_kernels_match_the_interpreter_on_cuda() {
    if !device("random kernels") {
        return;
    }
    let cfg = RandomConfig {
        kernels: 1,
        ..RandomConfig::default()
    };
    let mut ran = 0;
    for seed in 0..300u64 {
        let a = Approach::ALL[seed as usize % Approach::ALL.len()];
        let Some(m) = lower(
            &Module {
                kernels: vec![random_kernel(seed, &cfg)],
            },
            a,
            BoundsPolicy::Restrict,
        ) else {
            continue; // global-stack takes linear programs only
        };
        let k = &m.kernels[0];
        let grid = if k.grid.dims == 2 { (7, 5) } else { (33, 1) };
        let inputs = random_inputs(k, seed, grid);
        ran += usize::from(same_as_interpreter(
            &format!("random {seed} under {a}"),
            k,
            &inputs,
            BoundsPolicy::Restrict,
        ));
    }
    assert!(ran >= 200, "only {ran} ran");
}
