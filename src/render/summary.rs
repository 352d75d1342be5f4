//! What `lalo render` prints about a finished render: [`Summary`] for standard output, its
//! [`Summary::warnings`] for standard error.

use lalo_raytrace::pipeline::{RenderOutcome, Report};
use lalo_raytrace::reference::MISS;
use std::fmt::{self, Display, Formatter};
use std::path::Path;

/// The summary of a render: one line, then the comparison with the f64 reference, the SIMT model's
/// counters and the robustness features where the report has them.
pub struct Summary<'a> {
    report: &'a Report,
    hits: usize,
    repeat: u32,
    robust: &'a str,
    png: &'a Path,
}

/// The warnings about a render (dropped triangles, overflowed pixels), one a line.
pub struct Warnings<'a>(&'a Report);

impl<'a> Summary<'a> {
    /// The summary of `out`, rendered `repeat` times under `--robust robust` and written to `png`.
    pub fn new(out: &'a RenderOutcome, repeat: u32, robust: &'a str, png: &'a Path) -> Summary<'a> {
        Summary {
            report: &out.report,
            hits: out.ids.iter().filter(|&&i| i != MISS).count(),
            repeat,
            robust,
            png,
        }
    }

    /// Its warnings, for standard error.
    pub fn warnings(&self) -> Warnings<'a> {
        Warnings(self.report)
    }

    /// The first line: scene, BVH, lowering, backend, time, hits, overflow, checksum and the PNG.
    fn headline(&self, f: &mut Formatter) -> fmt::Result {
        let r = self.report;
        let bvh = match (r.bvh_builder, r.bvh_nodes, r.bvh_depth) {
            (Some(b), Some(n), Some(d)) => format!("{b} BVH of {n} nodes, depth {d}"),
            _ => "brute force".to_string(),
        };
        let lowering = match (&r.approach, &r.variant) {
            (Some(a), Some(v)) => format!("{a} ({v}), "),
            (Some(a), None) => format!("{a}, "),
            _ => String::new(),
        };
        writeln!(
            f,
            "{}: {}x{}, {} triangles, {bvh}; {lowering}{} on {}: {:.2} ms median of {} ({:.2} Mrays/s), \
             {} pixels hit, {} overflowed, checksum {:#010x}; wrote {}",
            r.scene,
            r.width,
            r.height,
            r.triangles,
            r.backend,
            r.adapter,
            r.render_ms_median,
            self.repeat,
            r.mrays_per_s,
            self.hits,
            r.overflow_pixels,
            r.hit_checksum,
            self.png.display()
        )
    }

    /// The SIMT model's line: per-ray work, efficiency, memory sectors, registers, occupancy, modelled times.
    fn simt(&self, f: &mut Formatter) -> fmt::Result {
        let Some(s) = &self.report.simt else {
            return Ok(());
        };
        let modelled: Vec<String> = s
            .modelled
            .iter()
            .map(|m| format!("{} {:.3} ms", m.profile, m.ms))
            .collect();
        let sectors = &s.sectors_per_ray;
        writeln!(
            f,
            "simt: {:.0} warp instructions per ray, efficiency {:.3}, {:.1} sectors per ray (nodes {:.1}, \
             triangles {:.1}, scratch {:.1}, local {:.1}), {} live registers, occupancy {:.3}; modelled {}",
            s.instructions_per_ray,
            s.efficiency,
            sectors.total,
            sectors.nodes,
            sectors.triangles,
            sectors.scratch,
            sectors.local,
            s.registers,
            s.occupancy,
            modelled.join(", ")
        )
    }

    /// The counters' line: per ray, from the instrumented kernel, whose outputs equal the timed kernel's.
    fn counters(&self, f: &mut Formatter) -> fmt::Result {
        let r = self.report;
        let (Some(c), Some(nodes), Some(tris), Some(restarts)) = (
            &r.counters,
            r.nodes_visited_per_ray,
            r.triangles_tested_per_ray,
            r.restarts_per_ray,
        ) else {
            return Ok(());
        };
        writeln!(
            f,
            "counters: {nodes:.1} nodes visited, {tris:.1} triangles tested, {restarts:.2} restarts per ray \
             (an instrumented kernel, run once untimed; its outputs equal the timed kernel's, checksum \
             {:#010x})",
            c.instrumented_checksum
        )
    }

    /// The robustness line: which features the kernel included and which it left out.
    fn robust(&self, f: &mut Formatter) -> fmt::Result {
        let robust = &self.report.robust;
        if robust.is_empty() {
            return Ok(());
        }
        let part = |want: &str| {
            let v: Vec<&str> = robust
                .iter()
                .filter(|(_, status)| **status == want)
                .map(|(f, _)| *f)
                .collect();
            if v.is_empty() {
                "none".to_string()
            } else {
                v.join(", ")
            }
        };
        writeln!(
            f,
            "robust ({}): included {}; left out {}",
            self.robust,
            part("included"),
            part("left_out")
        )
    }
}

impl Display for Summary<'_> {
    fn fmt(&self, f: &mut Formatter) -> fmt::Result {
        self.headline(f)?;
        if let Some(c) = &self.report.reference {
            writeln!(
                f,
                "against the f64 reference: {} pixels ({:.4}%) differ in triangle id, {} holes, depth RMSE {}, \
                 PSNR {}",
                c.mismatch_pixels,
                100.0 * c.mismatch_fraction,
                c.holes,
                c.depth_rmse.map_or("-".into(), |d| format!("{d:.3e}")),
                c.psnr_db.map_or("inf".into(), |p| format!("{p:.1} dB")),
            )?;
        }
        self.rays(f)?;
        self.counters(f)?;
        self.simt(f)?;
        self.robust(f)
    }
}

impl Summary<'_> {
    /// The rays line for a timed ray set: kind, order, count, hits, the per-ray comparison and the stack
    /// depths.
    fn rays(&self, f: &mut Formatter) -> fmt::Result {
        let r = self.report;
        let rays = &r.rays;
        if rays.primary_ms.is_none() {
            if let Some(d) = &r.stack_depth {
                writeln!(
                    f,
                    "stack depth (f64 reference): mean {:.2}, max {} of bound {}",
                    d.mean, d.max, d.bound
                )?;
            }
            return Ok(());
        }
        write!(
            f,
            "rays {} ({}): {} traced in the time above ({} skipped), {} hit, checksum {:#010x}; primary pass \
             {:.2} ms",
            rays.kind,
            rays.order,
            rays.count,
            rays.skipped,
            rays.hits,
            rays.hit_checksum,
            rays.primary_ms.unwrap_or(0.0)
        )?;
        if let Some(c) = &r.ray_reference {
            write!(
                f,
                "; against the f64 reference: {} rays ({:.4}%) differ, {} holes, {} extra hits",
                c.mismatch_rays,
                100.0 * c.mismatch_fraction,
                c.holes,
                c.extra_hits
            )?;
        }
        if let Some(d) = &r.stack_depth {
            write!(
                f,
                "; stack depth mean {:.2}, max {} of bound {}",
                d.mean, d.max, d.bound
            )?;
        }
        writeln!(f)
    }
}

impl Display for Warnings<'_> {
    fn fmt(&self, f: &mut Formatter) -> fmt::Result {
        let r = self.0;
        if r.dropped_triangles > 0 {
            writeln!(
                f,
                "warning: {} triangles were dropped at load as degenerate in f64 (see dropped_triangles in \
                 the report)",
                r.dropped_triangles
            )?;
        }
        if r.overflow_pixels > 0 {
            writeln!(
                f,
                "warning: {} pixels overflowed the stack of {} entries and are marked magenta; --stack auto \
                 never overflows",
                r.overflow_pixels,
                r.stack_size.unwrap_or(0)
            )?;
        }
        Ok(())
    }
}
