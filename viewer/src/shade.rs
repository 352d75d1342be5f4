//! `lalo view --shade` and the `v` key: the frame drawn as a heatmap or the mismatch overlay, exactly as
//! `lalo render --shade` draws it ([`heatmap::draw`]).
//!
//! Per frame the kernel runs (the instrumented kernel for a counter shade: its time is no timing and the
//! record leaves it out), its outputs are read back, the f64 reference renders the same view where the
//! shade needs it (`stack`, `mismatch`), the SIMT model runs the same kernel on the CPU for
//! `simt-efficiency`, and the composed image is written for the present pass. A heatmap
//! adds its legend below the image, so its kernel renders the window's height less the legend's and the
//! picture with its legend fills the window: the same PNG `lalo render --shade` writes at that size.

use crate::present::{Bound, Presenter, Traffic};
use crate::rays::output_bytes;
use anyhow::{anyhow, bail, Result};
use lalo_backends::gpu::{Gpu, ResidentKernel};
use lalo_backends::inputs::Inputs;
use lalo_backends::simt::{self, SimtOptions};
use lalo_ir::BoundsPolicy;
use lalo_raytrace::bvh::Bvh;
use lalo_raytrace::camera::Camera;
use lalo_raytrace::heatmap::{self, Shade, ShadeSource};
use lalo_raytrace::pipeline::{GpuKernel, ReferencePixels, ShadeReport};
use lalo_raytrace::reference::{self, Accel};
use lalo_raytrace::{kernel, Scene};
use std::time::Duration;

/// The shade after `s`, in the order of [`Shade::ALL`] (the `v` key).
pub fn next(s: Shade) -> Shade {
    let i = Shade::ALL.iter().position(|&c| c == s).unwrap_or(0);
    Shade::ALL[(i + 1) % Shade::ALL.len()]
}

/// The kernel's grid for `shade` in a window of `size`: a heatmap leaves room for its legend.
pub fn grid(shade: Shade, (w, h): (u32, u32)) -> Result<(u32, u32)> {
    if matches!(shade, Shade::Normal | Shade::Mismatch) {
        return Ok((w, h));
    }
    let legend = heatmap::legend_height();
    if h <= legend {
        bail!(
            "--shade {}: the window is {h} pixels high; the heatmap's legend takes {legend}",
            shade.name()
        );
    }
    Ok((w, h - legend))
}

/// A shade other than `normal`, and the host image the present pass draws.
pub struct ShadeStage {
    /// The shade drawn.
    pub shade: Shade,
    bound: Bound,
    /// The SIMT model's options (`simt-efficiency`): the render's warp width and bounds policy.
    simt: SimtOptions,
}

/// What one shaded frame gave.
pub struct Shaded {
    /// The kernel's pass from submit to done on the host; `None` for the instrumented kernel.
    pub kernel_ms: Option<f64>,
    /// Pixels whose traversal overflowed the stack.
    pub overflow_pixels: u32,
    /// What the shade drew, as `lalo render`'s report gives it.
    pub report: ShadeReport,
}

impl ShadeStage {
    /// The stage of `shade` for a window of `size`, with its image binding; the bytes written counted in `t`.
    /// `simt-efficiency` runs the SIMT model with warps of `warp_width` lanes under `bounds`.
    pub fn new(
        gpu: &Gpu,
        presenter: &Presenter,
        (shade, warp_width, bounds): (Shade, u32, BoundsPolicy),
        size: (u32, u32),
        t: &mut Traffic,
    ) -> ShadeStage {
        ShadeStage {
            shade,
            bound: presenter.bind_image(gpu, size, t),
            simt: SimtOptions {
                warp_width,
                bounds,
                // The efficiency needs no cache replay.
                trace: false,
                ..SimtOptions::default()
            },
        }
    }

    /// The binding the present pass draws.
    pub fn bound(&self) -> &Bound {
        &self.bound
    }

    /// One frame: runs `rk`, the resident `gk` (its camera already written), reads its outputs back, draws
    /// the shade of `scene` through `bvh` seen by `camera` and writes it for the present pass.
    #[allow(clippy::too_many_arguments)]
    pub fn frame(
        &self,
        gpu: &Gpu,
        presenter: &Presenter,
        (gk, rk): (&GpuKernel, &ResidentKernel),
        (scene, bvh, camera): (&Scene, &Bvh, &Camera),
        timeout: Duration,
        t: &mut Traffic,
    ) -> Result<Shaded> {
        let (w, h) = rk.grid();
        let ms = presenter.run_waited(gpu, rk, timeout)?;
        let outputs = rk.read_outputs(gpu).map_err(|e| anyhow!("{e}"))?;
        t.down += output_bytes(rk);
        let f = kernel::decode(&outputs)?;
        let reference = match self.shade {
            Shade::Stack | Shade::Mismatch => {
                let r = reference::render(scene, Accel::Bvh(bvh), camera, w, h)?;
                Some(ReferencePixels {
                    ids: r.ids,
                    stack_depth: r.stack_depth,
                })
            }
            _ => None,
        };
        let warp_efficiency = match self.shade {
            Shade::SimtEfficiency => {
                let inputs = Inputs {
                    params: kernel::camera_params_at(camera, w, h, gk.origin),
                    ..gk.inputs.clone()
                };
                let run = simt::run_kernel(&gk.kernel, &inputs, &self.simt)
                    .map_err(|e| anyhow!("the SIMT model: {e}"))?;
                Some(run.warp_efficiency)
            }
            _ => None,
        };
        let drawn = heatmap::draw(
            self.shade,
            &ShadeSource {
                scene,
                width: w,
                height: h,
                rgba: &f.rgba,
                ids: &f.ids,
                counters: f.counters.as_ref(),
                reference: reference.as_ref(),
                warp_efficiency: warp_efficiency.as_deref(),
            },
        )?;
        presenter.show(gpu, &self.bound, &drawn.rgba, t)?;
        Ok(Shaded {
            kernel_ms: f.counters.is_none().then_some(ms),
            overflow_pixels: f.overflow_pixels as u32,
            report: drawn
                .report
                .ok_or_else(|| anyhow!("the normal shade is not drawn on the host"))?,
        })
    }
}
