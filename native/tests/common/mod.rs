//! What the native tests share: the examples, the lowerings, and a bit-for-bit comparison with the
//! interpreter.

#![allow(dead_code)]

use lalo_backends::inputs::{BufferData, Inputs};
use lalo_backends::interp::{self, InterpOptions};
use lalo_ir::{BoundsPolicy, Kernel, Module};
use lalo_native::{NativeKernel, NativeOptions, NativeRunOptions};
use lalo_passes::lower::Approach;
use lalo_passes::manager::{run_pipeline, RunOptions};

#[path = "../../../backends/tests/examples/mod.rs"]
mod examples;
pub use examples::{example_module, example_modules, parse};

/// `m` after `a`'s pipeline under `bounds` (the lowering, then simplify).
pub fn lower(m: &Module, a: Approach, bounds: BoundsPolicy) -> Result<Module, String> {
    run_pipeline(
        &a.pipeline(bounds),
        m.clone(),
        &RunOptions::default(),
        &mut |_| {},
    )
    .map(|(m, _)| m)
    .map_err(|e| format!("{e:?}"))
}

/// Whether the unlowered kernel `source` keeps every vector access in range on `inputs` (the interpreter
/// refuses one under `unchecked`): the lowering of an `unchecked` access means something only then.
pub fn in_range(source: &Kernel, inputs: &Inputs) -> bool {
    let opts = InterpOptions {
        bounds: BoundsPolicy::Unchecked,
        threads: 1,
        ..InterpOptions::default()
    };
    interp::run_kernel(source, inputs, &opts).is_ok()
}

/// A label for `a` in test and snapshot names: `expand-tuples-cond-tree`, `vector-locals`, ...
pub fn label(a: Approach) -> String {
    a.to_string().replace('/', "-")
}

/// Runs `k` natively and in the interpreter and fails unless both give the same bits, or both fail.
/// Returns whether the interpreter ran it (it refuses an out-of-range access under `unchecked`).
pub fn same_as_interpreter(what: &str, k: &Kernel, inputs: &Inputs, bounds: BoundsPolicy) -> bool {
    let opts = InterpOptions {
        bounds,
        threads: 1,
        ..InterpOptions::default()
    };
    let want = match interp::run_kernel(k, inputs, &opts) {
        Ok(w) => w,
        Err(e) => {
            assert!(
                bounds == BoundsPolicy::Unchecked,
                "{what}: the interpreter failed: {e}"
            );
            return false;
        }
    };
    let nk = match NativeKernel::compile(
        k,
        &NativeOptions {
            bounds,
            ..NativeOptions::default()
        },
    ) {
        Ok(nk) => nk,
        // `unchecked` promises in-range constant indices; the structured form refuses a broken promise
        // even where the interpreter never reaches it.
        Err(lalo_native::NativeError::Build(
            lalo_backends::structured::BuildError::ConstIndexOutOfRange { .. },
        )) if bounds == BoundsPolicy::Unchecked => return false,
        Err(e) => panic!("{what}: native compile: {e}"),
    };
    let got = nk
        .run(inputs, &NativeRunOptions::default())
        .unwrap_or_else(|e| panic!("{what}: native run: {e}"))
        .outputs;
    assert_bits(what, k, &got, &want);
    true
}

/// Fails with the first differing element unless `got` and `want` hold the same bits.
pub fn assert_bits(what: &str, k: &Kernel, got: &[BufferData], want: &[BufferData]) {
    assert_eq!(got.len(), want.len(), "{what}: output count");
    for (o, (g, w)) in k.outputs.iter().zip(got.iter().zip(want)) {
        assert_eq!(g.len(), w.len(), "{what}: length of `{}`", o.name);
        if let Some(i) = (0..g.len()).find(|&i| g.words[i] != w.words[i]) {
            panic!(
                "{what}: output `{}` element {i}: native {:?} (0x{:08x}), interpreter {:?} (0x{:08x})\n{}",
                o.name,
                g.get(i),
                g.words[i],
                w.get(i),
                w.words[i],
                lalo_backends::structured::build(k, BoundsPolicy::Restrict)
                    .map(|f| f.to_string())
                    .unwrap_or_default()
            );
        }
    }
}
