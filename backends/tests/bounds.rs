//! The bounds policy survives lowering: each lowering under each policy, run in the interpreter, gives the
//! bits of the unlowered kernel run under that policy, on every example and on random kernels, with and
//! without `simplify`. Under `unchecked` only in-range runs mean anything (the interpreter refuses the
//! others on the unlowered kernel), so those are compared and the rest counted.

mod examples;

use lalo_backends::inputs::{random_inputs, BufferData, Inputs};
use lalo_backends::interp::{run_kernel, InterpError, InterpOptions};
use lalo_ir::random::{random_kernel, RandomConfig};
use lalo_ir::{BoundsPolicy, Kernel, Module};
use lalo_passes::lower::Approach;
use lalo_passes::{run_pipeline, Pipeline, RunOptions};

fn interp(
    k: &Kernel,
    inputs: &Inputs,
    bounds: BoundsPolicy,
) -> Result<Vec<BufferData>, InterpError> {
    let opts = InterpOptions {
        bounds,
        threads: 1,
        ..InterpOptions::default()
    };
    run_kernel(k, inputs, &opts)
}

fn lowered(k: &Kernel, pipeline: &Pipeline) -> Result<Kernel, String> {
    let m = Module {
        kernels: vec![k.clone()],
    };
    run_pipeline(pipeline, m, &RunOptions::default(), &mut |_| {})
        .map(|(m, _)| m.kernels.into_iter().next().expect("one kernel"))
        .map_err(|e| e.to_string())
}

/// What one comparison found.
#[derive(Default)]
struct Tally {
    /// Lowered and unlowered runs compared bit for bit.
    compared: usize,
    /// Of those, runs whose unlowered kernel gives other outputs under `restrict` than under
    /// `read-zero-skip-write`: an out-of-range access that changed the result.
    out_of_range: usize,
    /// `unchecked` runs the interpreter refused on the unlowered kernel.
    refused: usize,
    /// Kernels global-stack cannot lower (not linear).
    not_linear: usize,
}

/// Compares `source` and its lowerings under every policy on `inputs`; fails the test on the first
/// difference.
fn compare(what: &str, source: &Kernel, inputs: &Inputs, tally: &mut Tally) {
    let restrict = interp(source, inputs, BoundsPolicy::Restrict);
    let zero = interp(source, inputs, BoundsPolicy::ReadZeroSkipWrite);
    let changes = matches!((&restrict, &zero), (Ok(a), Ok(b)) if a != b);
    for bounds in BoundsPolicy::ALL {
        let want = match interp(source, inputs, bounds) {
            Ok(w) => w,
            Err(InterpError::VecOutOfRange { .. }) if bounds == BoundsPolicy::Unchecked => {
                tally.refused += Approach::ALL.len();
                continue;
            }
            Err(e) => panic!("{what}: the unlowered kernel under {}: {e}", bounds.name()),
        };
        for a in Approach::ALL {
            for pipeline in [a.lower_pipeline(bounds), a.pipeline(bounds)] {
                let k = match lowered(source, &pipeline) {
                    Ok(k) => k,
                    Err(_) if a.needs_linear() => {
                        tally.not_linear += 1;
                        continue;
                    }
                    Err(e) => panic!("{what}: `{pipeline}`: {e}"),
                };
                let got = interp(&k, inputs, bounds)
                    .unwrap_or_else(|e| panic!("{what}: `{pipeline}` in the interpreter: {e}"));
                for ((o, g), w) in k.outputs.iter().zip(&got).zip(&want) {
                    if let Some(i) = (0..w.len()).find(|&i| g.words[i] != w.words[i]) {
                        panic!(
                            "{what}: `{pipeline}`: output `{}` element {i} is {:?}, unlowered {:?}",
                            o.name,
                            g.get(i),
                            w.get(i)
                        );
                    }
                }
                tally.compared += 1;
                tally.out_of_range += usize::from(changes);
            }
        }
    }
}

#[test]
fn every_example_keeps_its_bounds_policy_under_every_lowering() {
    let modules = examples::example_modules();
    const SEEDS: u64 = 2;
    let mut tally = Tally::default();
    for (name, m) in &modules {
        for k in &m.kernels {
            // A few warps' worth of invocations: enough for every path, small enough for a debug build.
            let grid = if k.grid.dims == 2 { (8, 4) } else { (32, 1) };
            for seed in 0..SEEDS {
                let inputs = random_inputs(k, seed, grid);
                let what = format!("{name} `{}` seed {seed}", k.name);
                compare(&what, k, &inputs, &mut tally);
            }
        }
    }
    eprintln!(
        "examples: {} lowered runs compared, {} with an out-of-range access that changes the result, {} \
         refused under unchecked",
        tally.compared, tally.out_of_range, tally.refused
    );
    // Every example x seed x lowering x policy, with and without simplify, bar unchecked's refusals.
    let kernels: usize = modules.iter().map(|(_, m)| m.kernels.len()).sum();
    let expected = kernels * SEEDS as usize * Approach::ALL.len() * 2 * 3;
    assert!(
        tally.compared + tally.refused * 2 >= expected,
        "{} compared + {} refused of {expected}",
        tally.compared,
        tally.refused
    );
    assert_eq!(tally.not_linear, 0, "every example is linear");
}

/// Random kernels with short vectors and indices from the whole `u32` range, so that out-of-range
/// accesses are common: the test fails unless they changed the result of a good share of the runs.
#[test]
fn random_kernels_keep_their_bounds_policy_under_every_lowering() {
    let cfg = RandomConfig {
        kernels: 1,
        max_vec_len: 4,
        ..RandomConfig::default()
    };
    let mut tally = Tally::default();
    for seed in 0..300u64 {
        let k = random_kernel(seed, &cfg);
        let grid = if k.grid.dims == 2 { (5, 3) } else { (17, 1) };
        let inputs = random_inputs(&k, seed + 1, grid);
        compare(&format!("random seed {seed}"), &k, &inputs, &mut tally);
    }
    eprintln!(
        "random kernels: {} lowered runs compared, {} with an out-of-range access that changes the result, \
         {} refused under unchecked, {} not linear",
        tally.compared, tally.out_of_range, tally.refused, tally.not_linear
    );
    assert!(tally.compared >= 3000, "only {} compared", tally.compared);
    assert!(
        tally.out_of_range * 10 >= tally.compared,
        "only {} of {} runs reach an out-of-range access that matters",
        tally.out_of_range,
        tally.compared
    );
}

/// A one-element vector written and read at the invocation's index (as in a k-NN whose index vector has
/// length 1): only invocation 0 is in range. The expected words are derived by hand from the policies.
#[test]
fn a_one_element_vector_out_of_range_follows_each_policy_under_every_lowering() {
    let src = "kernel one dims(1) grid(4) {
        output first: u32;
        output at_i: u32;
        output f: f32;
        let i = global_id.x;
        let v = vec_write(vec_fill<1>(5u), i, 9u);
        let w = vec_write(vec_fill<3>(-1.5), add(i, 2u), 2.5);
        (vec_index(v, 0u), vec_index(v, i), vec_index(w, add(i, 2u)))
      }";
    let m = lalo_ir::text::parse_module(src).expect("parses");
    let k = &m.kernels[0];
    let inputs = random_inputs(k, 0, (4, 1));
    // restrict clamps every index to the last element; read-zero-skip-write skips the writes beyond it and
    // reads +0.0 / 0 there.
    let restrict: [&[u32]; 3] = [&[9; 4], &[9; 4], &[2.5f32.to_bits(); 4]];
    let zero: [&[u32]; 3] = [&[9, 5, 5, 5], &[9, 0, 0, 0], &[2.5f32.to_bits(), 0, 0, 0]];
    for (bounds, want) in [
        (BoundsPolicy::Restrict, restrict),
        (BoundsPolicy::ReadZeroSkipWrite, zero),
    ] {
        let unlowered = interp(k, &inputs, bounds).expect("runs");
        let words: Vec<&[u32]> = unlowered.iter().map(|b| b.words.as_slice()).collect();
        assert_eq!(words, want, "unlowered under {}", bounds.name());
        for a in Approach::ALL {
            let lowered = lowered(k, &a.pipeline(bounds)).expect("lowers");
            let got = interp(&lowered, &inputs, bounds).expect("runs");
            let words: Vec<&[u32]> = got.iter().map(|b| b.words.as_slice()).collect();
            assert_eq!(words, want, "{a} under {}", bounds.name());
        }
    }
}
