//! Running the compiled kernel on a target, or the f64 reference renderer, into the reference's form.

use anyhow::{anyhow, ensure, Result};
use lalo_backends::inputs::Inputs;
use lalo_backends::target::{PrepareOptions, RunOptions as TargetRunOptions, Target};
use lalo_ir::Kernel;
use std::time::Instant;

use super::lower::lower_kernel;
use super::{ms_since, stats, Compiled, CountersReport, Ran, RenderConfig, SimtReport};
use crate::camera::Camera;
use crate::kernel::{self, KernelConfig, COUNTER_NAMES};
use crate::metrics::outputs_checksum;
use crate::reference::{self, Accel};
use crate::scene::Scene;

fn from_frame(
    f: kernel::KernelFrame,
    times_ms: (f64, f64, f64),
    emit_ms: Option<f64>,
    adapter: String,
) -> Ran {
    Ran {
        depth: f.depth(),
        ids: f.ids,
        rgba: f.rgba,
        overflow: f.overflow,
        counters: f.counters,
        instrumented: None,
        warp_efficiency: None,
        times_ms,
        emit_ms,
        adapter,
        simt: None,
    }
}

pub(super) fn run_reference(
    cfg: &RenderConfig,
    scene: &Scene,
    accel: Accel,
    camera: &Camera,
    progress: &mut dyn FnMut(&str),
) -> Result<Ran> {
    let mut times = Vec::with_capacity(cfg.repeat as usize);
    let mut frame = None;
    for run in 1..=cfg.repeat {
        progress(&format!(
            "rendering on the f64 reference, run {run} of {}",
            cfg.repeat
        ));
        let t = Instant::now();
        frame = Some(reference::render(
            scene, accel, camera, cfg.width, cfg.height,
        )?);
        times.push(ms_since(t));
    }
    let f = frame.expect("repeat >= 1");
    Ok(Ran {
        overflow: vec![false; f.ids.len()],
        counters: None,
        instrumented: None,
        warp_efficiency: None,
        ids: f.ids,
        depth: f.depth,
        rgba: f.rgba,
        times_ms: stats(&times),
        emit_ms: None,
        simt: None,
        adapter: format!(
            "cpu (f64 reference, {} rayon threads)",
            reference::worker_threads()
        ),
    })
}

/// How the render's kernel is prepared on its target.
pub(super) fn prepare_options(cfg: &RenderConfig) -> PrepareOptions {
    PrepareOptions {
        bounds: cfg.bounds_policy(),
        fuel: None,
        warp_width: cfg.warp_width,
        simt_registers: cfg.simt_registers,
        adapter: cfg.adapter.clone(),
    }
}

/// Prepares the kernel on `target` (its emit or compile time is the report's `compile_ms.emit`) and runs
/// it over `rays` rays: `cfg.repeat` timed runs, after one untimed warm-up where the target compiles (an interpreter's
/// warm-up would measure nothing).
pub(super) fn run_on(
    target: &dyn Target,
    cfg: &RenderConfig,
    k: &Kernel,
    inputs: &Inputs,
    rays: f64,
    progress: &mut dyn FnMut(&str),
) -> Result<Ran> {
    let warmup = u32::from(!target.info().interpreted);
    run_with(target, cfg, k, inputs, rays, (warmup, cfg.repeat), progress)
}

/// As [`run_on`], with `runs` = (warm-ups, timed runs).
fn run_with(
    target: &dyn Target,
    cfg: &RenderConfig,
    k: &Kernel,
    inputs: &Inputs,
    rays: f64,
    (warmup, repeats): (u32, u32),
    progress: &mut dyn FnMut(&str),
) -> Result<Ran> {
    let name = target.info().name;
    progress(&format!("preparing the kernel for {name}"));
    let prepared = target
        .prepare(k, &prepare_options(cfg))
        .map_err(|e| anyhow!("{name}: {e}"))?;
    progress(&format!(
        "rendering on {name}: {warmup} warm-up and {repeats} run{}",
        if repeats == 1 { "" } else { "s" }
    ));
    let opts = TargetRunOptions {
        warmup,
        repeats,
        timeout: cfg.timeout,
    };
    let run = prepared
        .run(inputs, &opts)
        .map_err(|e| anyhow!("{name}: {e}"))?;
    let t = run.time_ms;
    let mut ran = from_frame(
        kernel::decode(&run.outputs)?,
        (t.median, t.min, t.max),
        (!target.info().interpreted).then(|| prepared.compile_ms()),
        run.device,
    );
    if let Some(simt) = run.simt {
        ran.simt = Some(SimtReport::new(&simt, k, rays));
        ran.warp_efficiency = Some(simt.warp_efficiency);
    }
    Ok(ran)
}

/// Runs the instrumented kernel (`kcfg` with the counters compiled in, lowered as the timed kernel
/// `compiled` was) once on `target` over the inputs the timed run `timed` had, checks that its outputs
/// equal the timed kernel's, and puts its counters and both kernels' checksums into `timed`.
#[allow(clippy::too_many_arguments)]
pub(super) fn instrument(
    target: &dyn Target,
    cfg: &RenderConfig,
    kcfg: &KernelConfig,
    compiled: &Compiled,
    inputs: &Inputs,
    rays: f64,
    timed: &mut Ran,
    progress: &mut dyn FnMut(&str),
) -> Result<()> {
    let kcfg = KernelConfig {
        counters: true,
        ..*kcfg
    };
    let cfg = RenderConfig {
        lowering: compiled.lowering,
        choose: None,
        ..cfg.clone()
    };
    progress("counting: the instrumented kernel, once, untimed");
    let k = lower_kernel(&cfg, &kcfg, &|| Ok(inputs.clone()), &mut |_| {})?.kernel;
    let ran = run_with(target, &cfg, &k, inputs, rays, (0, 1), &mut |_| {})?;
    let checksum = |r: &Ran| outputs_checksum(&r.ids, &r.depth, &r.rgba, &r.overflow);
    let report = CountersReport {
        compiled_in: COUNTER_NAMES.to_vec(),
        timed_checksum: checksum(timed),
        instrumented_checksum: checksum(&ran),
    };
    ensure!(
        report.timed_checksum == report.instrumented_checksum,
        "the instrumented kernel's outputs differ from the timed kernel's on {} (checksums {:#010x} and \
         {:#010x}): the counters changed what the kernel computes, a bug in a lowering or backend",
        target.info().name,
        report.instrumented_checksum,
        report.timed_checksum
    );
    let counters = ran
        .counters
        .ok_or_else(|| anyhow!("the instrumented kernel wrote no counters"))?;
    timed.counters = Some(counters);
    timed.instrumented = Some(report);
    Ok(())
}
