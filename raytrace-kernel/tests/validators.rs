//! The traversal kernel under every lowering passes `spirv-val --target-env vulkan1.1` and NVIDIA's `ptxas`
//! for sm_86 and sm_90 (both run for real; ptxas from `scripts/setup-ptxas`): the stack, short-stack and
//! stackless walks, each with every set of robustness features that changes the kernel's code, at the exact
//! stack bound of a BVH and (stack, short stack) at N = 1, 4 and 64, with bounds checks on (`restrict`, the
//! default) and off (`unchecked`, what `lalo render` compiles at `--stack auto`).

use lalo_backends::ptx::{self, PtxOptions};
use lalo_backends::spirv::{emit, SpirvOptions};
use lalo_ir::{BoundsPolicy, Module};
use lalo_passes::lower::Approach;
use lalo_passes::manager::{run_pipeline, RunOptions};
use lalo_raytrace::builtin;
use lalo_raytrace::bvh::{self, Builder};
use lalo_raytrace::kernel::{traversal_kernel, KernelConfig, Traversal};
use lalo_raytrace::robust::{Feature, Robustness};

fn spirv_val(words: &[u32], what: &str) {
    if let Err(e) = lalo_backends::spirv::spirv_val(words) {
        panic!("the traversal kernel, {what}: {e}");
    }
}

/// The kernel configurations the tests build: every traversal with each set of robustness features that
/// changes the kernel's code (none, the original three, with exact edges, all with plane distance), at the
/// exact stack bound; and the stack and the short stack at N = 1, 4 and 64 besides.
fn configs(bound: u32) -> Vec<KernelConfig> {
    let features = [
        Robustness::MINIMAL,
        Robustness::default(),
        Robustness::default().with(Feature::ExactEdges, true),
        Robustness::FULL,
    ];
    let mut v = Vec::new();
    for traversal in Traversal::ALL {
        for r in features {
            v.push(r.configure(KernelConfig {
                traversal,
                stack: if traversal == Traversal::Stackless {
                    0
                } else {
                    bound
                },
                ..KernelConfig::new(bound)
            }));
        }
        if traversal != Traversal::Stackless {
            for n in [1, 4, 64] {
                v.push(KernelConfig {
                    traversal,
                    ..KernelConfig::new(n)
                });
            }
        }
    }
    v
}

#[test]
fn the_traversal_kernel_passes_spirv_val_and_ptxas_under_every_lowering_and_size() {
    let scene = builtin::scene("small").unwrap().0;
    let bvh = bvh::build(&scene, &Builder::Median { leaf_size: 30 }).unwrap();
    let bound = bvh.stack_bound();
    assert!(
        bound > 4 && bound < 64,
        "the bound of builtin:small is {bound}"
    );
    let configs = configs(bound);
    let mut modules = 0;
    for cfg in &configs {
        let kernel = traversal_kernel(cfg).unwrap();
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
            .unwrap_or_else(|e| panic!("{cfg:?}, {a}: {e}"));
            for bounds in [BoundsPolicy::Restrict, BoundsPolicy::Unchecked] {
                let opts = SpirvOptions {
                    bounds,
                    ..SpirvOptions::default()
                };
                let what = format!("{cfg:?}, {a}, {}", bounds.name());
                let words = emit(&m.kernels[0], &opts).unwrap_or_else(|e| panic!("{what}: {e}"));
                spirv_val(&words, &what);
                for sm in [86, 90] {
                    let text = ptx::emit(
                        &m.kernels[0],
                        &PtxOptions {
                            bounds,
                            sm,
                            ..Default::default()
                        },
                    )
                    .unwrap_or_else(|e| panic!("{what}: {e}"));
                    if let Err(e) = ptx::ptxas(&text, sm) {
                        panic!("the traversal kernel, {what}: {e}");
                    }
                }
                modules += 1;
            }
        }
    }
    // 3 traversals x 4 feature sets, and 2 x 3 more sizes.
    assert_eq!(configs.len(), 18);
    assert_eq!(modules, configs.len() * Approach::ALL.len() * 2);
}
