//! The PTX backend: every example under every lowering and bounds policy, and random kernels (as lalo's PTX
//! and as LLVM's), assemble with NVIDIA's `ptxas` for sm_86 and sm_90 (as every SPIR-V module passes
//! spirv-val); the printer's IEEE spellings; ptxas's report read.
//!
//! ptxas comes from `scripts/setup-ptxas` (or `LALO_PTXAS`, or `PATH`); these tests fail without it.

#[allow(dead_code)] // shared with the SPIR-V and WGSL tests, which use the rest
mod lowered;

use lalo_backends::ptx::{emit, parse_report, ptxas, ArrayStorage, PtxOptions};
use lalo_ir::random::{random_kernel, RandomConfig};
use lalo_ir::{BoundsPolicy, Kernel};

/// NVIDIA's GA10x (the seed's RTX 3070M) and H100.
const SMS: [u32; 2] = [86, 90];

fn assemble(k: &Kernel, bounds: BoundsPolicy, what: &str) {
    for sm in SMS {
        for arrays in [ArrayStorage::Local, ArrayStorage::Registers] {
            let opts = PtxOptions {
                bounds,
                sm,
                arrays,
                line_info: false,
            };
            let ptx = emit(k, &opts).unwrap_or_else(|e| panic!("{what}: {e}"));
            if let Err(e) = ptxas(&ptx, sm) {
                panic!("{what}, {bounds:?}, arrays {arrays:?}: {e}\n{ptx}");
            }
        }
    }
}

#[test]
fn every_example_under_every_lowering_and_policy_assembles() {
    let mut n = 0;
    for (name, l, k) in lowered::lowered_examples() {
        for bounds in BoundsPolicy::ALL {
            assemble(&k, bounds, &format!("{name} under {}", l.label));
            n += 1;
        }
    }
    assert!(n >= 5 * 6 * 3, "{n} configurations");
}

/// LLVM's PTX of every example under every lowering (lalo's LLVM IR through `opt-16` and `llc-16`) assembles
/// too, and keeps floats IEEE: every f32 add, sub and mul is `.rn` (none that ptxas could fuse).
#[test]
fn llvms_ptx_of_every_example_assembles_and_keeps_floats_ieee() {
    let mut n = 0;
    for (name, l, k) in lowered::lowered_examples() {
        let ll = lalo_backends::llvm::emit(&k, BoundsPolicy::Restrict).unwrap();
        let ptx = lalo_backends::llvm::to_ptx(&ll, 86)
            .unwrap_or_else(|e| panic!("{name} under {}: {e}", l.label));
        for line in ptx.lines().map(str::trim) {
            for op in ["add.f32", "sub.f32", "mul.f32", ".ftz", ".approx"] {
                assert!(!line.contains(op), "{name} under {}: `{line}`", l.label);
            }
        }
        for sm in SMS {
            if let Err(e) = lalo_backends::ptx::ptxas(&ptx, sm) {
                panic!("{name} under {}, LLVM's PTX: {e}\n{ptx}", l.label);
            }
        }
        n += 1;
    }
    assert!(n >= 5 * 6, "{n} modules");
}

#[test]
fn random_kernels_assemble() {
    let cfg = RandomConfig {
        max_vec_len: 12,
        ..RandomConfig::default()
    };
    for seed in 0..60 {
        let k = random_kernel(seed, &cfg);
        assemble(&k, BoundsPolicy::Restrict, &format!("random kernel {seed}"));
    }
    for r in lowered::random_lowered(20, 12).kernels {
        let (seed, l, k) = r;
        assemble(
            &k,
            BoundsPolicy::Restrict,
            &format!("random kernel {seed} under {}", l.label),
        );
    }
    // LLVM's PTX of random kernels under every lowering assembles too.
    for (seed, l, k) in lowered::random_lowered(6, 12).kernels {
        let ll = lalo_backends::llvm::emit(&k, BoundsPolicy::Restrict).unwrap();
        let ptx = lalo_backends::llvm::to_ptx(&ll, 86)
            .unwrap_or_else(|e| panic!("random kernel {seed} under {}: {e}", l.label));
        for sm in SMS {
            if let Err(e) = lalo_backends::ptx::ptxas(&ptx, sm) {
                panic!(
                    "random kernel {seed} under {}, LLVM's PTX: {e}\n{ptx}",
                    l.label
                );
            }
        }
    }
}

#[test]
fn floats_are_ieee_without_fast_math() {
    let m = lowered::parse(
        "kernel f dims(1) {\n  param a: f32;\n  param b: f32;\n  output o: f32;\n  \
         add(mul($a, $b), div(sqrt($a), $b))\n}",
    );
    let ptx = emit(&m.kernels[0], &PtxOptions::default()).unwrap();
    for spelling in ["mul.rn.f32", "add.rn.f32", "div.rn.f32", "sqrt.rn.f32"] {
        assert!(ptx.contains(spelling), "no `{spelling}` in\n{ptx}");
    }
    assert!(!ptx.contains(".ftz") && !ptx.contains(".approx"), "{ptx}");
    // A separate multiply and add must stay two roundings: ptxas would fuse an unrounded pair.
    assert!(!ptx.contains("fma"), "{ptx}");
}

#[test]
fn ptxas_reports_are_read() {
    let report = "ptxas info    : 0 bytes gmem\n\
        ptxas info    : Compiling entry function 'raytrace' for 'sm_86'\n\
        ptxas info    : Function properties for raytrace\n    \
        64 bytes stack frame, 8 bytes spill stores, 12 bytes spill loads\n\
        ptxas info    : Used 40 registers, used 0 barriers, 392 bytes cmem[0]\n";
    let s = parse_report(report).unwrap();
    assert_eq!(
        (
            s.registers,
            s.stack_frame_bytes,
            s.spill_store_bytes,
            s.spill_load_bytes
        ),
        (40, 64, 8, 12)
    );
    assert!(parse_report("ptxas info    : 0 bytes gmem\n").is_err());
}

#[test]
fn a_workgroup_stack_beyond_a_blocks_shared_memory_is_refused_and_one_at_the_limit_assembles() {
    use lalo_passes::lower::Approach;
    let src = |n: u32| {
        format!(
            "kernel k dims(1) grid(64) {{\n  output o: u32;\n  \
             vec_index(vec_write(vec_fill<{n}>(1u), global_id.x, 2u), add(global_id.x, 1u))\n}}"
        )
    };
    let lower = |n: u32| {
        let m = lalo_ir::text::parse_module(&src(n)).unwrap();
        lalo_passes::lower::lower_kernel(
            &m.kernels[0],
            Approach::WorkgroupStack,
            BoundsPolicy::Restrict,
            &mut Vec::new(),
        )
        .unwrap()
    };
    // 64 invocations x 192 words x 4 bytes is exactly 48 KiB.
    assemble(
        &lower(192),
        BoundsPolicy::Restrict,
        "workgroup-stack at N = 192",
    );
    let err = emit(&lower(193), &PtxOptions::default())
        .unwrap_err()
        .to_string();
    assert_eq!(
        err,
        "workgroup-stack needs 49408 bytes of shared memory per block (64 invocations x 193 words), more than \
         the 49152 a CUDA block declares statically; use a smaller stack or another lowering"
    );
}
