//! Running the compiled kernel on a target, or the f64 reference renderer, into the reference's form.

use anyhow::{anyhow, Result};
use lalo_backends::inputs::Inputs;
use lalo_backends::target::{PrepareOptions, RunOptions as TargetRunOptions, Target};
use lalo_ir::Kernel;
use std::time::Instant;

use super::{ms_since, stats, Ran, RenderConfig, SimtReport};
use crate::camera::Camera;
use crate::kernel::{self};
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
        counters: Some((f.visits, f.restarts)),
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
    let name = target.info().name;
    progress(&format!("preparing the kernel for {name}"));
    let prepared = target
        .prepare(k, &prepare_options(cfg))
        .map_err(|e| anyhow!("{name}: {e}"))?;
    let warmup = u32::from(!target.info().interpreted);
    progress(&format!(
        "rendering on {name}: {warmup} warm-up and {} timed run{}",
        cfg.repeat,
        if cfg.repeat == 1 { "" } else { "s" }
    ));
    let opts = TargetRunOptions {
        warmup,
        repeats: cfg.repeat,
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
    if let Some(simt) = &run.simt {
        ran.simt = Some(SimtReport::new(simt, k, rays));
    }
    Ok(ran)
}
