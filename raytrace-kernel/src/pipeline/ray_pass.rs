//! The timed pass over a ray set ([`RaySet`]): the kernel built for the `rays` input and its query, run on
//! a target, or the f64 reference tracing the same rays; and the per-ray comparison of the two.

use anyhow::{bail, Result};
use lalo_backends::target::Target;
use rayon::prelude::*;
use serde::Serialize;
use std::time::Instant;

use super::lower::{check_scratch, lower_kernel};
use super::run::{instrument, run_on};
use super::{ms_since, stats, Compiled, CountersReport, RenderConfig, SimtReport};
use crate::bvh::Bvh;
use crate::camera::Camera;
use crate::kernel::{self, KernelConfig, PixelCounters, RaySource};
use crate::rays::RaySet;
use crate::reference::{self, TraceStats, MISS};
use crate::scene::Scene;

/// What a pass over a ray set gave, per ray in ray order.
pub(super) struct RayPass {
    /// Scene triangle id of the hit ([`MISS`] for none; for an any-hit query, some hit's).
    pub(super) ids: Vec<u32>,
    /// Its distance, +inf for none.
    pub(super) t: Vec<f64>,
    /// Whether the ray's walk overflowed the stack.
    pub(super) overflow: Vec<bool>,
    /// The instrumented kernel's counters per ray, in ray order (`None` for the reference and without
    /// counters).
    pub(super) counters: Option<PixelCounters>,
    /// The instrumented kernel beside the timed one.
    pub(super) instrumented: Option<CountersReport>,
    /// The deepest stack each ray's walk reached (the reference only).
    pub(super) depth: Option<Vec<u32>>,
    /// Median, min and max time in milliseconds.
    pub(super) times_ms: (f64, f64, f64),
    /// The target's emit or compile time.
    pub(super) emit_ms: Option<f64>,
    /// The adapter, as the report names it.
    pub(super) adapter: String,
    /// The SIMT model's report of the pass.
    pub(super) simt: Option<SimtReport>,
    /// The kernel after the pass pipeline (`None` for the reference).
    pub(super) compiled: Option<Compiled>,
}

/// Traces `set` with the kernel of `kcfg` (its rays from the `rays` input, the set's query) on `target`.
#[allow(clippy::too_many_arguments)]
pub(super) fn kernel_pass(
    target: &dyn Target,
    cfg: &RenderConfig,
    kcfg: &KernelConfig,
    bvh: &Bvh,
    scene: &Scene,
    camera: &Camera,
    set: &RaySet,
    progress: &mut dyn FnMut(&str),
) -> Result<RayPass> {
    let kcfg = KernelConfig {
        rays: RaySource::Buffer,
        query: set.kind.query(),
        ..*kcfg
    };
    progress(&format!(
        "tracing {} {} rays ({})",
        set.len(),
        set.kind.name(),
        set.order.name()
    ));
    let sample = || {
        let base = kernel::view_inputs(&kcfg, bvh, scene, camera, cfg.width, cfg.height)?;
        Ok(set.warp_sample(super::SAMPLE_RAYS).inputs(base, cfg.width))
    };
    let compiled = lower_kernel(cfg, &kcfg, &sample, progress)?;
    let (w, h) = set.grid(cfg.width);
    check_scratch(&compiled.kernel, &kcfg, w, h)?;
    let base = kernel::view_inputs(&kcfg, bvh, scene, camera, cfg.width, cfg.height)?;
    let inputs = set.inputs(base, cfg.width);
    let mut ran = run_on(
        target,
        cfg,
        &compiled.kernel,
        &inputs,
        set.len() as f64,
        progress,
    )?;
    if cfg.counters {
        let rays = set.len() as f64;
        instrument(
            target, cfg, &kcfg, &compiled, &inputs, rays, &mut ran, progress,
        )?;
    }
    let ids = set.unpermute(&ran.ids)?;
    // A miss reports the ray's tmax as its distance: +inf here, as for camera rays.
    let t = set
        .unpermute(&ran.depth)?
        .into_iter()
        .zip(&ids)
        .map(|(t, &id)| if id == MISS { f64::INFINITY } else { t })
        .collect();
    let counters = match &ran.counters {
        Some(c) => Some(c.gather(|v| set.unpermute(v))?),
        None => None,
    };
    Ok(RayPass {
        overflow: set.unpermute(&ran.overflow)?,
        ids,
        t,
        counters,
        instrumented: ran.instrumented,
        depth: None,
        times_ms: ran.times_ms,
        emit_ms: ran.emit_ms,
        adapter: ran.adapter,
        simt: ran.simt,
        compiled: Some(compiled),
    })
}

/// Traces `set` with the f64 reference through `bvh`, `repeat` times (timed).
pub(super) fn reference_pass(
    scene: &Scene,
    bvh: Option<&Bvh>,
    set: &RaySet,
    repeat: u32,
) -> Result<RayPass> {
    let Some(bvh) = bvh else {
        bail!(
            "brute force traces camera rays only; --rays {} needs a BVH (--builder median, sah or obvhs)",
            set.kind
        );
    };
    let mut times = Vec::with_capacity(repeat as usize);
    let mut traced = Vec::new();
    for _ in 0..repeat.max(1) {
        let t = Instant::now();
        traced = trace_reference(scene, bvh, set);
        times.push(ms_since(t));
    }
    Ok(RayPass {
        ids: traced.iter().map(|r| r.0).collect(),
        t: traced.iter().map(|r| r.1).collect(),
        overflow: vec![false; set.len()],
        counters: None,
        instrumented: None,
        depth: Some(traced.iter().map(|r| r.2).collect()),
        times_ms: stats(&times),
        emit_ms: None,
        adapter: format!(
            "cpu (f64 reference, {} rayon threads)",
            reference::worker_threads()
        ),
        simt: None,
        compiled: None,
    })
}

/// Each ray of `set` traced in f64: hit id, distance (+inf for none) and the deepest stack.
fn trace_reference(scene: &Scene, bvh: &Bvh, set: &RaySet) -> Vec<(u32, f64, u32)> {
    (0..set.len())
        .into_par_iter()
        .map(|i| {
            let (ray, q) = set.reference_ray(i);
            let mut s = TraceStats::default();
            let hit = reference::trace_query_f64(scene, bvh, &ray, q, &mut s);
            (
                hit.map_or(MISS, |h| h.triangle),
                hit.map_or(f64::INFINITY, |h| h.t),
                s.max_stack as u32,
            )
        })
        .collect()
}

/// The comparison of a ray set's hits with the f64 reference's, per ray: the same keys for every ray kind.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RaysReference {
    /// Rays compared.
    pub rays: usize,
    /// Rays whose answer differs: the occlusion bit for an any-hit query, the triangle id for a closest one.
    pub mismatch_rays: usize,
    /// Their fraction of all rays.
    pub mismatch_fraction: f64,
    /// Rays the reference hits and this pass misses (light leaking through a surface).
    pub holes: usize,
    /// Rays this pass hits and the reference misses.
    pub extra_hits: usize,
    /// RMS distance difference over rays both hit the same triangle, closest-hit queries only.
    pub depth_rmse: Option<f64>,
}

/// Compares `pass` with the reference's `want` over the rays of `set`.
pub(super) fn compare_rays(set: &RaySet, want: &RayPass, pass: &RayPass) -> RaysReference {
    let any = set.kind.query() == kernel::Query::Any;
    compare_hits(any, (&want.ids, &want.t), (&pass.ids, &pass.t))
}

/// Compares hits `got` (ids and distances per ray) with the reference's `want`, by occlusion bit for an
/// any-hit query (`any`), else by id.
pub(super) fn compare_hits(
    any: bool,
    want: (&[u32], &[f64]),
    got: (&[u32], &[f64]),
) -> RaysReference {
    let (mut mismatch, mut holes, mut extra, mut sq, mut both) = (0, 0, 0, 0.0, 0usize);
    let n = want.0.len().min(got.0.len());
    for i in 0..n {
        let (w, g) = (want.0[i], got.0[i]);
        let (wh, gh) = (w != MISS, g != MISS);
        if any { wh != gh } else { w != g }.then(|| mismatch += 1);
        holes += usize::from(wh && !gh);
        extra += usize::from(gh && !wh);
        if !any && wh && w == g {
            sq += (want.1[i] - got.1[i]).powi(2);
            both += 1;
        }
    }
    RaysReference {
        rays: n,
        mismatch_rays: mismatch,
        mismatch_fraction: mismatch as f64 / n.max(1) as f64,
        holes,
        extra_hits: extra,
        depth_rmse: (!any && both > 0).then(|| (sq / both as f64).sqrt()),
    }
}

/// The deepest stack rays reached: a histogram by depth, with its bound, maximum and mean.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StackDepth {
    /// The BVH's exact bound (`--stack auto`).
    pub bound: u32,
    /// The deepest any ray reached.
    pub max: u32,
    /// The mean over rays.
    pub mean: f64,
    /// Rays by the deepest stack they reached, from depth 0.
    pub histogram: Vec<u64>,
}

impl StackDepth {
    /// The distribution of `depths` for a BVH whose bound is `bound`.
    pub fn of(depths: &[u32], bound: u32) -> StackDepth {
        let max = depths.iter().copied().max().unwrap_or(0);
        let mut histogram = vec![0u64; max as usize + 1];
        for &d in depths {
            histogram[d as usize] += 1;
        }
        StackDepth {
            bound,
            max,
            mean: depths.iter().map(|&d| f64::from(d)).sum::<f64>() / depths.len().max(1) as f64,
            histogram,
        }
    }
}
