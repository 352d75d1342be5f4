//! The traversal kernel's printed PTX renders what the interpreter renders: every traversal under every
//! lowering, on `builtin:study` at a small size, run by the test-only PTX interpreter (written from NVIDIA's
//! PTX ISA manual; it reads the text only) as a target of the render pipeline.

#[path = "../../backends/tests/ptx_run/mod.rs"]
mod ptx_run;

use lalo_backends::inputs::Inputs;
use lalo_backends::target::{
    Device, PrepareOptions, Prepared, RunOptions, Target, TargetError, TargetInfo, TargetRun,
};
use lalo_ir::Kernel;
use lalo_passes::lower::Approach;
use lalo_raytrace::bvh::{self, Builder};
use lalo_raytrace::kernel::Traversal;
use lalo_raytrace::pipeline::{self, Backend, RenderConfig, Shared};
use lalo_raytrace::Scene;
use ptx_run::PtxKernel;

/// A few hundred rays: the PTX interpreter runs one thread at a time.
const SIZE: (u32, u32) = (24, 16);

static INFO: TargetInfo = TargetInfo {
    name: "ptx-interp",
    description: "the printed PTX on the test-only PTX interpreter",
    device: Device::Cpu,
    fused_fma: true,
    interpreted: true,
    vulkan: false,
};

struct PtxInterp;

static PTX_INTERP: PtxInterp = PtxInterp;

struct PreparedPtx(PtxKernel);

impl Target for PtxInterp {
    fn info(&self) -> &'static TargetInfo {
        &INFO
    }

    fn prepare(&self, k: &Kernel, o: &PrepareOptions) -> Result<Box<dyn Prepared>, TargetError> {
        Ok(Box::new(PreparedPtx(PtxKernel::new(k, o.bounds)?)))
    }
}

impl Prepared for PreparedPtx {
    fn compile_ms(&self) -> f64 {
        0.0
    }

    fn run(&self, inputs: &Inputs, _o: &RunOptions) -> Result<TargetRun, TargetError> {
        let (outputs, stats) = self.0.run(inputs)?;
        Ok(TargetRun {
            outputs,
            time_ms: lalo_backends::gpu::Stats::of(&[0.0]),
            runs: 1,
            timing: "wall",
            device: format!("cpu (PTX interpreter, {} instructions)", stats.instructions),
            phases_ms: Vec::new(),
            simt: None,
        })
    }
}

#[test]
fn every_traversal_under_every_lowering_renders_the_interpreters_image_from_its_ptx() {
    let (scene, _) = Scene::load("builtin:study").expect("builtin:study");
    let bvh = bvh::build(&scene, &Builder::Median { leaf_size: 30 }).expect("BVH");
    let shared = Shared {
        bvh: Some(&bvh),
        reference: None,
    };
    let mut hits = Vec::new();
    for traversal in Traversal::ALL {
        for a in Approach::ALL {
            let render = |backend: Backend| {
                let cfg = RenderConfig {
                    lowering: Some(a),
                    traversal,
                    ..RenderConfig::new("builtin:study", backend, SIZE.0, SIZE.1)
                };
                pipeline::render_shared(&cfg, &scene, shared, &mut |_| {})
                    .unwrap_or_else(|e| panic!("{traversal:?}, {a} on {backend:?}: {e:#}"))
            };
            let ptx = render(Backend::Kernel(&PTX_INTERP));
            let interp = render(Backend::Kernel(&lalo_targets::INTERP));
            let what = format!("{traversal:?} under {a}");
            assert_eq!(
                ptx.ids, interp.ids,
                "{what}: triangle ids, PTX vs interpreter"
            );
            assert_eq!(
                ptx.report.hit_checksum, interp.report.hit_checksum,
                "{what}"
            );
            assert_eq!(ptx.rgba, interp.rgba, "{what}: colours, PTX vs interpreter");
            assert!(
                ptx.report.adapter.contains("PTX interpreter"),
                "{}",
                ptx.report.adapter
            );
            hits.push(
                ptx.ids
                    .iter()
                    .filter(|&&id| id != lalo_raytrace::reference::MISS)
                    .count(),
            );
        }
    }
    // The framing camera leaves most of the image as background; 44 of the 384 rays hit the field (a render
    // that hit nothing would agree trivially).
    assert!(hits.iter().all(|&h| h >= 40), "{hits:?}");
}
