//! What a render reports: compile times, the comparison with the reference, the SIMT model's counts,
//! and the finished outcome.

use anyhow::Result;
use lalo_backends::simt::{self, model};
use lalo_ir::Kernel;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

use super::ray_pass::{RaysReference, StackDepth};
use crate::metrics::Pixels;
use crate::reference::{self};

/// Compile times in milliseconds; a step that did not run is `None`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct CompileMs {
    /// The `lower-locals` passes.
    pub lower: Option<f64>,
    /// The `simplify` passes.
    pub simplify: Option<f64>,
    /// Emitting WGSL or SPIR-V.
    pub emit: Option<f64>,
}

/// The comparison with the f64 reference, as reported.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ReferenceReport {
    /// Pixels whose triangle id differs from the reference's.
    pub mismatch_pixels: usize,
    /// Their fraction of all pixels.
    pub mismatch_fraction: f64,
    /// Pixels the reference hits and this render misses.
    pub holes: usize,
    /// RMS depth difference over pixels both hit (`null` if none).
    pub depth_rmse: Option<f64>,
    /// PSNR of the shaded image in dB (`null` when the images are identical: the PSNR is infinite).
    pub psnr_db: Option<f64>,
}

/// The rays a render traced and timed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RaysReport {
    /// The kind in `--rays` syntax, defaults filled in.
    pub kind: String,
    /// `coherent` or `shuffled`.
    pub order: &'static str,
    /// Rays in the timed pass.
    pub count: usize,
    /// Pixels whose camera ray hit.
    pub primary_hits: usize,
    /// Primary hits that made no ray (a shadow ray to a light behind the surface).
    pub skipped: usize,
    /// Rays of the timed pass that hit (for an any-hit query: that are occluded).
    pub hits: usize,
    /// The camera pass's time (one run) when a ray set was timed; `null` otherwise.
    pub primary_ms: Option<f64>,
    /// FNV-1a of the timed rays' hit ids, in ray order.
    pub hit_checksum: u32,
}

/// The report of one render, with the keys (and key order) README.md documents.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Report {
    /// The scene's name.
    pub scene: String,
    /// Its triangles.
    pub triangles: usize,
    /// Triangles dropped at load as degenerate in f64.
    pub dropped_triangles: usize,
    /// `median` or `sah`; `null` for brute force.
    pub bvh_builder: Option<&'static str>,
    /// Nodes of the BVH.
    pub bvh_nodes: Option<usize>,
    /// Nodes on its longest root-to-leaf path.
    pub bvh_depth: Option<u32>,
    /// The lowering's approach; `null` when the kernel ran as built or on cpu-ref.
    pub approach: Option<String>,
    /// The expand-tuples variant or global-stack layout (defaults filled in); `null` for vector-locals.
    pub variant: Option<String>,
    /// `wgsl`, `spv`, `interp`, `cpu-ref` or `simt`.
    pub backend: &'static str,
    /// The adapter (name, driver, device type) or the CPU and its threads.
    pub adapter: String,
    /// `stack`, `short-stack` or `stackless`; `null` for cpu-ref.
    pub traversal: Option<&'static str>,
    /// What a stack entry holds: `index` or `node` (a whole node record); `null` for cpu-ref.
    pub stack_element: Option<&'static str>,
    /// Children per node of the BVH the kernel walks (2 or 4); `null` for cpu-ref.
    pub bvh_width: Option<u32>,
    /// Stack entries of the kernel (0 for `stackless`; for cpu-ref: the BVH's bound).
    pub stack_size: Option<u32>,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Compile times; `null` for cpu-ref.
    pub compile_ms: Option<CompileMs>,
    /// BVH build time.
    pub build_ms: Option<f64>,
    /// Median render time over the timed runs.
    pub render_ms_median: f64,
    /// Fastest timed run.
    pub render_ms_min: f64,
    /// Slowest timed run.
    pub render_ms_max: f64,
    /// Million primary rays per second at the median.
    pub mrays_per_s: f64,
    /// Pixels whose traversal overflowed the stack.
    pub overflow_pixels: usize,
    /// Mean BVH nodes visited per ray (internal nodes whose children were tested, leaves whose triangles
    /// were), from the instrumented kernel; `null` for cpu-ref and without counters.
    pub nodes_visited_per_ray: Option<f64>,
    /// Mean triangles tested per ray; as `nodes_visited_per_ray`.
    pub triangles_tested_per_ray: Option<f64>,
    /// Mean restarts from the root per ray (`short-stack`; 0 otherwise); as `nodes_visited_per_ray`.
    pub restarts_per_ray: Option<f64>,
    /// The instrumented kernel that counted, beside the timed kernel; `null` without counters.
    pub counters: Option<CountersReport>,
    /// The timed kernel's buffer reads after its passes and how many the inputs' declared `min_len` proves
    /// in range, which are read with no bounds check (docs/ir.md); `null` for cpu-ref.
    pub reads_in_range: Option<ReadsReport>,
    /// FNV-1a of the per-pixel triangle ids ([`hit_checksum`]).
    pub hit_checksum: u32,
    /// The comparison with the f64 reference; `null` unless asked for.
    pub reference: Option<ReferenceReport>,
    /// Per robustness feature (by name), `included` or `left_out` (all `left_out` for cpu-ref).
    pub robust: BTreeMap<&'static str, &'static str>,
    /// Per robustness feature, why it was included or left out.
    pub robust_reason: BTreeMap<&'static str, String>,
    /// The rays traced and timed.
    pub rays: RaysReport,
    /// The timed rays' comparison with the f64 reference, ray by ray (camera rays: pixel by pixel, as
    /// `reference`); `null` without `--reference`.
    pub ray_reference: Option<RaysReference>,
    /// The deepest stack each timed ray's walk reached in the f64 reference (the same push order as the
    /// kernel's full stack over the binary BVH); `null` without `--reference` and for `--bvh-width 4`.
    pub stack_depth: Option<StackDepth>,
    /// The SIMT model's counters and modelled times; only for the `simt` backend (absent otherwise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub simt: Option<SimtReport>,
    /// The heatmap `--shade` drew in place of the image; absent for the normal shade.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shade: Option<ShadeReport>,
}

/// The instrumented kernel: the counters compiled into it, and the checksums of its outputs and of the
/// timed kernel's, which the render has checked equal. The timed kernel has no counters.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct CountersReport {
    /// The counters compiled into the instrumented kernel ([`crate::kernel::COUNTER_NAMES`]).
    pub compiled_in: Vec<&'static str>,
    /// FNV-1a of the timed kernel's outputs ([`crate::metrics::outputs_checksum`]).
    pub timed_checksum: u32,
    /// The same of the instrumented kernel's outputs.
    pub instrumented_checksum: u32,
}

/// A kernel's buffer reads, and how many are proven in range and read with no bounds check.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct ReadsReport {
    /// Buffer reads in the kernel.
    pub reads: usize,
    /// Of them, proven in range: their bounds checks are dropped.
    pub proven: usize,
    /// Per input, `NAME PROVEN/READS (min_len M)`, the fact each proof rests on; `, `-separated.
    pub by_buffer: String,
}

/// Which counter a heatmap shows and its range over the pixels.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ShadeReport {
    /// The shade's name (`nodes`, `restarts`, `stack`, `mismatch`).
    pub counter: &'static str,
    /// A counter's min, median and max per pixel (not for `mismatch`).
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub stats: Option<crate::heatmap::CounterStats>,
    /// The pixels `mismatch` marked, by kind.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub marked: Option<crate::heatmap::Marked>,
}

/// Sectors of 32 bytes per ray, by kind, as reported.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SectorsReport {
    /// BVH node reads.
    pub nodes: f64,
    /// Triangle reads (vertices and triangle ids).
    pub triangles: f64,
    /// The global-stack scratch buffer, reads and writes.
    pub scratch: f64,
    /// Local arrays in local memory, reads and writes.
    pub local: f64,
    /// The output buffers.
    pub outputs: f64,
    /// All of them.
    pub total: f64,
}

/// The modelled frame time on one GPU profile.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModelledReport {
    /// The profile's key ([`model::PROFILES`]).
    pub profile: &'static str,
    /// The modelled frame time in milliseconds.
    pub ms: f64,
    /// The issue term.
    pub issue_ms: f64,
    /// The memory term.
    pub memory_ms: f64,
    /// The occupancy on this profile's SM.
    pub occupancy: f64,
    /// Registers per thread the profile is modelled with.
    pub registers: u32,
    /// Where they come from: `ptxas` (lalo's PTX for the profile's architecture) or `estimate`.
    pub registers_source: &'static str,
    /// Why the estimate was used where ptxas was asked for.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub registers_note: Option<String>,
    /// ptxas's SASS on this run (each statement's instructions times the model's count of it), in warp
    /// instructions per ray (`null` without ptxas).
    pub sass_instructions_per_ray: Option<f64>,
    /// Of them, local-memory ones (`LDL` + `STL`) per ray.
    pub sass_local_per_ray: Option<f64>,
    /// The model with this profile's caches (the run's sector trace replayed through its L1s and L2);
    /// `null` where the run has no trace, `cache_note` says why.
    pub cache: Option<CacheReport>,
    /// Why there is no `cache`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cache_note: Option<String>,
}

/// One profile's model with caches ([`model::estimate_cached`]): the time and what each level served.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CacheReport {
    /// The modelled frame time in milliseconds.
    pub ms: f64,
    /// The memory term: the slowest level at its bandwidth, latency hiding included.
    pub memory_ms: f64,
    /// Sectors looked up in the L1s per ray (loads and local stores; global stores bypass them).
    pub l1_sectors_per_ray: f64,
    /// Of them, the fraction that hit.
    pub l1_hit_rate: f64,
    /// Sectors looked up in the L2 per ray (L1 load misses, global stores, L1 write-backs).
    pub l2_sectors_per_ray: f64,
    /// Of them, the fraction that hit.
    pub l2_hit_rate: f64,
    /// Sectors read from and written to DRAM per ray.
    pub dram_sectors_per_ray: f64,
    /// The hit-weighted latency the memory term hides, in cycles.
    pub latency_cycles: f64,
}

/// What the SIMT model counted over one frame ([`lalo_backends::simt`] states the rules).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SimtReport {
    /// Lanes per warp.
    pub warp_width: u32,
    /// Warps launched.
    pub warps: u64,
    /// Warp instructions issued.
    pub instructions: u64,
    /// Warp instructions per ray (pixel).
    pub instructions_per_ray: f64,
    /// Active lanes / warp width over the issued instructions.
    pub efficiency: f64,
    /// Warp memory instructions.
    pub memory_instructions: u64,
    /// Of them, to local memory, per ray.
    pub local_instructions_per_ray: f64,
    /// Sectors per ray by kind.
    pub sectors_per_ray: SectorsReport,
    /// Warp instructions on workgroup memory per ray (workgroup-stack's stack).
    pub shared_instructions_per_ray: f64,
    /// The wavefronts they took per ray (more than the instructions where banks conflict).
    pub shared_wavefronts_per_ray: f64,
    /// Live 32-bit registers per lane (the liveness estimate).
    pub registers: u32,
    /// Words per lane of local arrays in local memory.
    pub local_words: u32,
    /// Occupancy on the study's SM (65,536 registers, 2,048 threads, 8-register granularity).
    pub occupancy: f64,
    /// The modelled time on each profile, in [`model::PROFILES`] order.
    pub modelled: Vec<ModelledReport>,
}

impl SimtReport {
    /// The report of a run of the traversal kernel (inputs `nodes`, `triangles`, `triangle_ids`) over
    /// `rays` pixels.
    pub fn new(run: &simt::SimtRun, k: &Kernel, rays: f64) -> SimtReport {
        let c = &run.counters;
        let input = |name: &str| {
            k.input_index(name)
                .and_then(|i| c.sectors.inputs.get(i as usize))
                .copied()
                .unwrap_or(0) as f64
        };
        let per = |x: f64| x / rays;
        let s = &c.sectors;
        SimtReport {
            warp_width: c.warp_width,
            warps: c.warps,
            instructions: c.instructions,
            instructions_per_ray: per(c.instructions as f64),
            efficiency: c.efficiency(),
            memory_instructions: c.memory_instructions,
            local_instructions_per_ray: per(c.local_instructions as f64),
            shared_instructions_per_ray: per(c.shared_instructions as f64),
            shared_wavefronts_per_ray: per(c.shared_wavefronts as f64),
            sectors_per_ray: SectorsReport {
                nodes: per(input("nodes")),
                triangles: per(input("triangles") + input("triangle_ids")),
                scratch: per(s.scratch() as f64),
                local: per(s.local() as f64),
                outputs: per(s.outputs as f64),
                total: per(s.total() as f64),
            },
            registers: run.registers.live_words,
            local_words: run.registers.local_words,
            occupancy: model::occupancy(&run.registers, &model::STUDY_SM).fraction,
            modelled: run
                .modelled()
                .into_iter()
                .zip(run.cached())
                .map(|((p, r, e), cached)| ModelledReport {
                    profile: p.key,
                    ms: e.ms,
                    issue_ms: e.issue_ms,
                    memory_ms: e.memory_ms,
                    occupancy: e.occupancy.fraction,
                    registers: r.registers,
                    registers_source: r.source.name(),
                    registers_note: r.note.clone(),
                    sass_instructions_per_ray: r.sass.map(|w| per(w.instructions as f64)),
                    sass_local_per_ray: r.sass.map(|w| per(w.local as f64)),
                    cache_note: cached.as_ref().err().cloned(),
                    cache: cached.ok().map(|c| {
                        let h = &c.counts;
                        CacheReport {
                            ms: c.ms,
                            memory_ms: c.memory_ms,
                            l1_sectors_per_ray: per((h.l1.hits + h.l1.misses) as f64),
                            l1_hit_rate: h.l1.hit_rate(),
                            l2_sectors_per_ray: per((h.l2.hits + h.l2.misses) as f64),
                            l2_hit_rate: h.l2.hit_rate(),
                            dram_sectors_per_ray: per((h.dram_read + h.dram_write) as f64),
                            latency_cycles: c.latency_cycles,
                        }
                    }),
                })
                .collect(),
        }
    }
}

impl Report {
    /// The report as pretty-printed JSON with a final newline.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a report always serialises") + "\n"
    }
}

/// A finished render: the report and the per-pixel results.
#[derive(Clone, Debug)]
pub struct RenderOutcome {
    /// The report.
    pub report: Report,
    /// Triangle id per pixel (row-major, top row first), [`reference::MISS`] for a miss.
    pub ids: Vec<u32>,
    /// Hit distance per pixel, +inf for a miss.
    pub depth: Vec<f64>,
    /// RGBA8 per pixel; overflowing pixels are [`OVERFLOW_RGBA`].
    pub rgba: Vec<u8>,
    /// Whether each pixel's traversal overflowed the stack.
    pub overflow: Vec<bool>,
    /// The instrumented kernel's counters per pixel; `None` without counters, where there is no kernel
    /// (`cpu-ref`) or the timed pass traced a ray set rather than the camera's rays.
    pub counters: Option<crate::kernel::PixelCounters>,
    /// The SIMT model's active-lane fraction of each pixel's warp in the timed kernel (backend `simt`,
    /// camera rays); `None` otherwise.
    pub warp_efficiency: Option<Vec<f32>>,
    /// The f64 reference's triangle id and deepest stack per pixel, with `reference` for the camera's rays.
    pub reference_pixels: Option<ReferencePixels>,
}

/// The f64 reference's per-pixel results that the shades draw.
#[derive(Clone, Debug, PartialEq)]
pub struct ReferencePixels {
    /// Triangle id per pixel, [`reference::MISS`] for a miss.
    pub ids: Vec<u32>,
    /// The deepest stack its walk of each pixel's ray reached (the kernel's push order).
    pub stack_depth: Vec<u32>,
}

impl RenderOutcome {
    /// Writes the image as a PNG.
    pub fn write_png(&self, path: &Path) -> Result<()> {
        reference::write_png(path, self.report.width, self.report.height, &self.rgba)
    }

    /// The per-pixel results as [`Pixels`].
    pub fn pixels(&self) -> Pixels<'_> {
        Pixels {
            ids: &self.ids,
            depth: &self.depth,
            rgba: &self.rgba,
        }
    }
}
