//! The render CSV's columns, defined once: [`crate::render::Row::fields`] writes them in this order, and
//! the figures ([`crate::plot`]) and the device study read them by these names.
//!
//! A row is the pipeline's report flattened (`compile_ms.lower` is `compile_ms_lower`), with a few columns
//! of the sweep's own ([`HEAD_EXTRA`]), a pair of columns per robustness feature (sorted by name), the
//! `--robust` choice, the rays traced ([`RAY_COLUMNS`]), the SIMT model's columns ([`SIMT_COUNTERS`], then
//! per profile of [`PROFILES`] the columns of [`simt_profile_columns`]) and `status` and `error`.

use lalo_backends::simt::model::PROFILES;
use lalo_raytrace::pipeline::SimtReport;
use lalo_raytrace::robust::Feature;
use std::sync::LazyLock;

/// The columns before the robustness features': the flattened report with the sweep's own among them.
pub const HEAD: &[&str] = &[
    "scene",
    "triangles",
    "dropped_triangles",
    "bvh_builder",
    "bvh_nodes",
    "bvh_depth",
    "approach",
    "variant",
    "backend",
    "peer",
    "adapter",
    "traversal",
    "stack_element",
    "bvh_width",
    "stack_size",
    "stack_bound",
    "width",
    "height",
    "compile_ms_lower",
    "compile_ms_simplify",
    "compile_ms_emit",
    "build_ms",
    "render_ms_median",
    "render_ms_min",
    "render_ms_max",
    "runs",
    "mrays_per_s",
    "threads",
    "overflow_pixels",
    "nodes_visited_per_ray",
    "triangles_tested_per_ray",
    "restarts_per_ray",
    "counters_compiled_in",
    "counters_timed_checksum",
    "counters_instrumented_checksum",
    "reads_in_range_reads",
    "reads_in_range_proven",
    "reads_in_range_by_buffer",
    "hit_checksum",
    "reference_mismatch_pixels",
    "reference_mismatch_fraction",
    "reference_holes",
    "reference_depth_rmse",
    "reference_psnr_db",
];

/// The columns of [`HEAD`] that are the sweep's, not keys of the report.
pub const HEAD_EXTRA: &[&str] = &["peer", "stack_bound", "runs", "threads"];

/// The columns of the rays traced (the report's `rays`, `ray_reference` and `stack_depth`, flattened),
/// after `robust_choice` and `chosen_by`.
pub const RAY_COLUMNS: &[&str] = &[
    "rays_kind",
    "rays_order",
    "rays_count",
    "rays_primary_hits",
    "rays_skipped",
    "rays_hits",
    "rays_primary_ms",
    "rays_hit_checksum",
    "ray_reference_rays",
    "ray_reference_mismatch_rays",
    "ray_reference_mismatch_fraction",
    "ray_reference_holes",
    "ray_reference_extra_hits",
    "ray_reference_depth_rmse",
    "stack_depth_bound",
    "stack_depth_max",
    "stack_depth_mean",
    "stack_depth_histogram",
];

/// The columns after the SIMT model's.
pub const TAIL: &[&str] = &["status", "error"];

/// One counter column of the SIMT model: its name and its field of the model's report.
pub struct SimtColumn {
    /// The column's name.
    pub name: &'static str,
    /// Its field of a report, as CSV text.
    pub field: fn(&SimtReport) -> String,
}

impl SimtColumn {
    const fn new(name: &'static str, field: fn(&SimtReport) -> String) -> SimtColumn {
        SimtColumn { name, field }
    }
}

fn float(v: f64) -> String {
    crate::csv::float(Some(v))
}

/// The SIMT model's counters, in order; the modelled ms per profile follow them ([`simt_ms_column`]).
pub const SIMT_COUNTERS: &[SimtColumn] = &[
    SimtColumn::new("simt_warp_width", |s| s.warp_width.to_string()),
    SimtColumn::new("simt_instructions_per_ray", |s| {
        float(s.instructions_per_ray)
    }),
    SimtColumn::new("simt_efficiency", |s| float(s.efficiency)),
    SimtColumn::new("simt_local_instructions_per_ray", |s| {
        float(s.local_instructions_per_ray)
    }),
    SimtColumn::new("simt_shared_instructions_per_ray", |s| {
        float(s.shared_instructions_per_ray)
    }),
    SimtColumn::new("simt_shared_wavefronts_per_ray", |s| {
        float(s.shared_wavefronts_per_ray)
    }),
    SimtColumn::new("simt_sectors_nodes", |s| float(s.sectors_per_ray.nodes)),
    SimtColumn::new("simt_sectors_triangles", |s| {
        float(s.sectors_per_ray.triangles)
    }),
    SimtColumn::new("simt_sectors_scratch", |s| float(s.sectors_per_ray.scratch)),
    SimtColumn::new("simt_sectors_local", |s| float(s.sectors_per_ray.local)),
    SimtColumn::new("simt_sectors_total", |s| float(s.sectors_per_ray.total)),
    SimtColumn::new("simt_registers", |s| s.registers.to_string()),
    SimtColumn::new("simt_occupancy", |s| float(s.occupancy)),
];

/// The column of the modelled ms on the profile with key `key` (`simt_ms_h100_sxm`).
pub fn simt_ms_column(key: &str) -> String {
    format!("simt_ms_{key}")
}

/// A name made once and kept for the program's life (the column lists are built once).
fn name(s: String) -> &'static str {
    Box::leak(s.into_boxed_str())
}

/// The robustness features' names, sorted (the order of their columns).
pub fn robust_features() -> Vec<&'static str> {
    let mut names = Feature::ALL.map(|f| f.name()).to_vec();
    names.sort_unstable();
    names
}

/// The per-profile columns of a profile with key `key`: the modelled ms, the registers per thread it was
/// modelled with and where they came from (`ptxas` or `estimate`), ptxas's SASS on the run per ray
/// (warp instructions and local-memory ones, each statement's SASS times the model's count of it), and the
/// model with the profile's caches: its ms, the L1's and L2's hit rates, and L2 and DRAM sectors per ray.
pub fn simt_profile_columns(key: &str) -> [String; 10] {
    [
        simt_ms_column(key),
        format!("simt_registers_{key}"),
        format!("simt_registers_source_{key}"),
        format!("simt_sass_instructions_per_ray_{key}"),
        format!("simt_sass_local_per_ray_{key}"),
        format!("simt_cache_ms_{key}"),
        format!("simt_l1_hit_rate_{key}"),
        format!("simt_l2_hit_rate_{key}"),
        format!("simt_l2_sectors_per_ray_{key}"),
        format!("simt_dram_sectors_per_ray_{key}"),
    ]
}

/// The SIMT model's columns (backend `simt`; empty otherwise): its counters, then the columns of each
/// profile of [`PROFILES`] ([`simt_profile_columns`]), in order.
pub static SIMT_COLUMNS: LazyLock<Vec<&'static str>> = LazyLock::new(|| {
    SIMT_COUNTERS
        .iter()
        .map(|c| c.name)
        .chain(
            PROFILES
                .iter()
                .flat_map(|p| simt_profile_columns(p.key).map(name)),
        )
        .collect()
});

/// Every column of the render CSV, in order.
pub static COLUMNS: LazyLock<Vec<&'static str>> = LazyLock::new(|| {
    let features = robust_features();
    let mut out = HEAD.to_vec();
    out.extend(features.iter().map(|f| name(format!("robust_{f}"))));
    out.extend(features.iter().map(|f| name(format!("robust_reason_{f}"))));
    out.push("robust_choice");
    out.push("chosen_by");
    out.extend(RAY_COLUMNS);
    out.extend(SIMT_COLUMNS.iter());
    out.extend(TAIL);
    out
});

/// The columns of [`COLUMNS`] that are not keys of the flattened report (the report's `simt` is nested
/// deeper and present only for the `simt` backend).
pub static EXTRA_COLUMNS: LazyLock<Vec<&'static str>> = LazyLock::new(|| {
    let mut out = HEAD_EXTRA.to_vec();
    out.push("robust_choice");
    out.push("chosen_by");
    out.extend(SIMT_COLUMNS.iter());
    out.extend(TAIL);
    out
});
