//! Golden PTX of the traversal kernel at N = 8 under each lowering, as `lalo render` compiles it (`unchecked`:
//! every stack access is guarded) for sm_86. At N = 8 each representation shows: expand-tuples' eight
//! registers with select chains (or a branch tree), global-stack's `st.global`/`ld.global` at thread-major or
//! interleaved offsets, vector-locals' `.local` array of eight words. A change to any of them is a reviewed
//! diff (`cargo insta review`, or `INSTA_UPDATE=always` and `git diff`).

use lalo_backends::ptx::{emit, PtxOptions};
use lalo_ir::{BoundsPolicy, Module};
use lalo_passes::lower::Approach;
use lalo_passes::manager::{run_pipeline, RunOptions};
use lalo_raytrace::kernel::{traversal_kernel, KernelConfig};

#[test]
fn the_traversal_kernels_ptx_under_each_lowering_is_the_reviewed_one() {
    let kernel = traversal_kernel(&KernelConfig::new(8)).unwrap();
    for a in Approach::ALL {
        let bounds = BoundsPolicy::Unchecked;
        let (m, _) = run_pipeline(
            &a.pipeline(bounds),
            Module {
                kernels: vec![kernel.clone()],
            },
            &RunOptions::default(),
            &mut |_| {},
        )
        .unwrap_or_else(|e| panic!("{a}: {e}"));
        let text = emit(
            &m.kernels[0],
            &PtxOptions {
                bounds,
                sm: 86,
                ..Default::default()
            },
        )
        .unwrap();
        // What the snapshot must show for each representation.
        let locals = text.matches(".local").count();
        // hybrid keeps the vector behind its window where vector-locals or global-stack keep theirs.
        match (a.family(), a.variant()) {
            ("vector-locals", _) | ("hybrid", Some("local")) => assert!(
                text.contains(".local .align 4 .b32") && text.contains("[8];"),
                "{a}"
            ),
            ("global-stack", _) | ("hybrid", Some("global")) => {
                assert!(locals == 0 && text.contains("p_scratch"), "{a}")
            }
            _ => assert_eq!(locals, 0, "{a}"),
        }
        insta::assert_snapshot!(
            format!("traversal_n8__{}", a.to_string().replace('/', "-")),
            text
        );
    }
}
