//! `lalo render --shade`: what the PNG shows instead of the image, a counter's heatmap or the mismatch
//! overlay ([`heatmap::draw`], which `lalo view` shares), and the report's `shade`.

use anyhow::{bail, Result};
use lalo_raytrace::heatmap::{self, Shade, ShadeSource};
use lalo_raytrace::pipeline::{self, Backend, RenderConfig};
use lalo_raytrace::Scene;
use std::path::Path;

/// Writes the PNG of `shade` for `out`, a render of `scene`, to `path` and records it in the report.
pub(super) fn write(
    out: &mut pipeline::RenderOutcome,
    scene: &Scene,
    shade: Shade,
    path: &Path,
) -> Result<()> {
    if shade == Shade::Normal {
        return out.write_png(path);
    }
    let drawn = heatmap::draw(
        shade,
        &ShadeSource {
            scene,
            width: out.report.width,
            height: out.report.height,
            rgba: &out.rgba,
            ids: &out.ids,
            counters: out.counters.as_ref(),
            reference: out.reference_pixels.as_ref(),
            warp_efficiency: out.warp_efficiency.as_deref(),
        },
    )?;
    lalo_raytrace::reference::write_png(path, drawn.width, drawn.height, &drawn.rgba)?;
    out.report.shade = drawn.report;
    Ok(())
}

/// Refuses, before the render, a shade the configuration cannot draw.
pub(super) fn check(shade: Shade, cfg: &RenderConfig) -> Result<()> {
    if shade == Shade::Normal {
        return Ok(());
    }
    if cfg.traces_ray_set() {
        bail!(
            "--shade {}: heatmaps are of the camera's rays; --rays {} traces a ray set (no pixel per ray)",
            shade.name(),
            cfg.rays
        );
    }
    if shade.is_counter() && cfg.backend == Backend::CpuRef {
        bail!(
            "--shade {}: --backend cpu-ref leaves no per-pixel counters; the kernel's backends (interp, \
             native, wgsl, spv, simt) write them",
            shade.name()
        );
    }
    if shade.is_counter() && !cfg.counters {
        bail!(
            "--shade {}: --no-counters leaves out the instrumented kernel that counts",
            shade.name()
        );
    }
    if shade == Shade::SimtEfficiency && cfg.backend.name() != "simt" {
        bail!(
            "--shade simt-efficiency: the active lanes per warp are the SIMT model's; give --backend simt \
             (not {})",
            cfg.backend.name()
        );
    }
    if shade == Shade::Stack && (cfg.builder.is_none() || cfg.bvh_width != 2) {
        bail!(
            "--shade stack: the f64 reference walks the binary BVH; it needs a BVH (no --brute-force) and \
             --bvh-width 2"
        );
    }
    Ok(())
}
