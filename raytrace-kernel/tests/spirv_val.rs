//! The traversal kernel under every lowering passes `spirv-val --target-env vulkan1.1` (run for real), at
//! N = 1, 4, the exact stack bound of a BVH and 64, with bounds checks on (`restrict`, the default) and off
//! (`unchecked`, what `lalo render` compiles at `--stack auto`).

use lalo_backends::spirv::{emit, SpirvOptions};
use lalo_ir::{BoundsPolicy, Module};
use lalo_passes::lower::Approach;
use lalo_passes::manager::{run_pipeline, RunOptions};
use lalo_raytrace::builtin;
use lalo_raytrace::bvh::{self, Builder};
use lalo_raytrace::kernel::{traversal_kernel, KernelConfig};
use std::process::Command;

fn spirv_val(words: &[u32], what: &str) {
    let path = std::env::temp_dir().join(format!(
        "lalo-traversal-{}-{}.spv",
        std::process::id(),
        what.replace(|c: char| !c.is_ascii_alphanumeric(), "_")
    ));
    let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
    std::fs::write(&path, bytes).unwrap();
    let out = Command::new("spirv-val")
        .args(["--target-env", "vulkan1.1"])
        .arg(&path)
        .output();
    let _ = std::fs::remove_file(&path);
    let out = out.unwrap_or_else(|e| {
        panic!("spirv-val could not be run ({e}): install SPIRV-Tools (Debian package spirv-tools)")
    });
    assert!(
        out.status.success(),
        "spirv-val rejects the traversal kernel, {what}:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_traversal_kernel_passes_spirv_val_under_every_lowering_and_size() {
    let scene = builtin::scene("small").unwrap().0;
    let bvh = bvh::build(&scene, &Builder::Median { leaf_size: 30 }).unwrap();
    let bound = bvh.stack_bound();
    assert!(
        bound > 4 && bound < 64,
        "the bound of builtin:small is {bound}"
    );
    let mut modules = 0;
    for n in [1, 4, bound, 64] {
        let kernel = traversal_kernel(&KernelConfig::new(n)).unwrap();
        for a in Approach::ALL {
            let m = Module {
                kernels: vec![kernel.clone()],
            };
            let (m, _) = run_pipeline(
                &a.pipeline(BoundsPolicy::Restrict),
                m,
                &RunOptions::default(),
                &mut |_| {},
            )
            .unwrap_or_else(|e| panic!("N = {n}, {a}: {e}"));
            for bounds in [BoundsPolicy::Restrict, BoundsPolicy::Unchecked] {
                let opts = SpirvOptions {
                    bounds,
                    ..SpirvOptions::default()
                };
                let what = format!("N = {n}, {a}, {}", bounds.name());
                let words = emit(&m.kernels[0], &opts).unwrap_or_else(|e| panic!("{what}: {e}"));
                spirv_val(&words, &what);
                modules += 1;
            }
        }
    }
    assert_eq!(modules, 4 * Approach::ALL.len() * 2);
}
