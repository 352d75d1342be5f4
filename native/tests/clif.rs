//! Snapshots of the CLIF the native backend prints: every example that uses a vec (but the four workloads)
//! under every lowering, and
//! a register vector (N <= 4), whose dynamic accesses are select chains.

mod common;

use common::{example_module, example_modules, label, lower, parse};
use lalo_ir::BoundsPolicy;
use lalo_passes::lower::Approach;

/// The examples that are workloads of their own, left out of the snapshots.
const WORKLOADS: [&str; 4] = ["knn", "median", "histogram", "rpn"];

/// `native__KERNEL__LOWERING`: the CLIF of each example kernel with a vec, under each lowering.
#[test]
fn snapshots_of_the_examples_with_a_vec() {
    let mut taken = 0;
    for (stem, m) in example_modules() {
        let src = std::fs::read_to_string(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join(format!("../examples/{stem}.lalo")),
        )
        .expect("example");
        // stack_dfs shows each lowering's shape; the workloads' CLIF (knn, median, histogram, rpn) is long
        // and is covered by the differential tests instead.
        if !src.contains("vec_") || WORKLOADS.contains(&stem.as_str()) {
            continue;
        }
        for a in Approach::ALL {
            let lowered = lower(&m, a, BoundsPolicy::Restrict)
                .unwrap_or_else(|e| panic!("{stem} under {a}: {e}"));
            for k in &lowered.kernels {
                let clif = lalo_native::emit_clif(k, BoundsPolicy::Restrict)
                    .unwrap_or_else(|e| panic!("{stem} under {a}: {e}"));
                insta::assert_snapshot!(format!("native__{}__{}", k.name, label(a)), clif);
                taken += 1;
            }
        }
    }
    assert!(taken >= 6, "only {taken} snapshots");
}

/// A `vec<u32, 3>` under vector-locals: one value per element, a dynamic index a chain of selects.
#[test]
fn snapshot_of_a_register_vector() {
    let m = parse(
        "kernel lanes dims(1) {
           param i: u32;
           output o: u32;
           let v = vec_write(vec_fill<3>(global_id.x), $i, 7u);
           add(vec_index(v, 2u), vec_index(v, global_id.x))
         }",
    );
    let a = Approach::VectorLocals;
    let k = &lower(&m, a, BoundsPolicy::Restrict)
        .expect("lowered")
        .kernels[0];
    let clif = lalo_native::emit_clif(k, BoundsPolicy::Restrict).expect("clif");
    assert!(clif.contains("select"), "{clif}");
    insta::assert_snapshot!("native__lanes__vector-locals", clif);
}

/// The machine-code listing comes from Cranelift itself, with no disassembler.
#[test]
fn asm_lists_the_machine_code() {
    let m = example_module("collatz");
    let asm = lalo_native::emit_asm(&m.kernels[0], BoundsPolicy::Restrict).expect("asm");
    assert!(asm.lines().count() > 10, "{asm}");
    if cfg!(target_arch = "x86_64") {
        assert!(asm.contains("ret"), "{asm}");
    }
}
