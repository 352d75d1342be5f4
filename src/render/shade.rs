//! `lalo render --shade`: what the PNG shows instead of the image, a counter's heatmap or the mismatch
//! overlay, and the report's `shade`.

use anyhow::{bail, Context, Result};
use lalo_raytrace::heatmap::{self, Shade};
use lalo_raytrace::pipeline::{self, Backend, RenderConfig};
use std::path::Path;

/// Writes the PNG of `shade` for `out` to `path` and records it in the report.
pub(super) fn write(
    out: &mut pipeline::RenderOutcome,
    shade: Shade,
    cfg: &RenderConfig,
    path: &Path,
) -> Result<()> {
    let (w, h) = (out.report.width, out.report.height);
    let report = match shade {
        Shade::Normal => return out.write_png(path),
        Shade::Mismatch => {
            let reference = reference_pixels(out, shade)?;
            let (scene, _) = lalo_raytrace::Scene::load_with(&cfg.scene, &cfg.load)?;
            let (rgba, marked) =
                heatmap::mismatch_overlay(&scene, &out.rgba, &reference.ids, &out.ids)?;
            lalo_raytrace::reference::write_png(path, w, h, &rgba)?;
            pipeline::ShadeReport {
                counter: shade.name(),
                stats: None,
                marked: Some(marked),
            }
        }
        _ => {
            let map = heatmap_of(out, shade)?;
            lalo_raytrace::reference::write_png(path, map.width, map.height, &map.rgba)?;
            pipeline::ShadeReport {
                counter: shade.name(),
                stats: Some(map.stats),
                marked: None,
            }
        }
    };
    out.report.shade = Some(report);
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

/// The f64 reference's pixels of `out` (the shade asked for them).
fn reference_pixels(
    out: &pipeline::RenderOutcome,
    shade: Shade,
) -> Result<&pipeline::ReferencePixels> {
    out.reference_pixels.as_ref().with_context(|| {
        format!(
            "--shade {}: the render has no f64 reference pixels",
            shade.name()
        )
    })
}

/// The heatmap of `shade`'s counter in `out`, or why the render has none.
fn heatmap_of(out: &pipeline::RenderOutcome, shade: Shade) -> Result<heatmap::Heatmap> {
    let (w, h) = (out.report.width, out.report.height);
    if shade == Shade::Stack {
        let reference = reference_pixels(out, shade)?;
        return heatmap::heatmap(&reference.stack_depth, w, h);
    }
    if shade == Shade::SimtEfficiency {
        let Some(e) = &out.warp_efficiency else {
            bail!("--shade simt-efficiency: the render has no SIMT model run");
        };
        return heatmap::heatmap_over(&heatmap::percent(e), w, h, Some((0, 100)));
    }
    let Some(values) = out.counters.as_ref().and_then(|c| shade.counter_of(c)) else {
        bail!(
            "--shade {}: the render has no per-pixel counters",
            shade.name()
        );
    };
    heatmap::heatmap(values, w, h)
}
