//! The PTX study's figures: what ptxas decided per lowering against the stack size.

use super::{
    both, draw_series, legend, log_range, num, series_by, series_per_lowering, Figure, Series,
};
use crate::csv::Table;
use anyhow::{anyhow, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// A row's value for a figure.
type Column = fn(&Table, &[String]) -> Option<f64>;

/// Whether a row's storage was lalo's decision (data written before the sweep had a `storage_by` column
/// have only lalo's).
fn stored_by(t: &Table, r: &[String], by: &str) -> bool {
    t.column("storage_by").is_err() || t.get(r, "storage_by") == by
}

/// The series of a PTX CSV's rows of `kernel` on `sm_{sm}` (ptxas's own register choice, the storage lalo
/// decided), one per lowering, of `y` against the stack size.
pub fn ptx_series(t: &Table, kernel: &str, sm: u32, y: Column) -> Result<Vec<Series>> {
    for c in [
        "kernel",
        "approach",
        "variant",
        "stack",
        "sm",
        "maxrregcount",
        "status",
    ] {
        t.column(c)?;
    }
    let sm = sm.to_string();
    let keep = |r: &[String]| {
        t.get(r, "kernel") == kernel
            && t.get(r, "sm") == sm
            && t.get(r, "maxrregcount").is_empty()
            && t.get(r, "status") == "ok"
            && stored_by(t, r, "lalo")
    };
    Ok(series_per_lowering(t, keep, "stack", |r| y(t, r)))
}

/// The series of the traversal kernel's vector-locals rows on `sm_{sm}`, one per storage decider
/// (`storage_by`), of `y` against the stack size; empty for data without the column.
pub fn storage_series(t: &Table, sm: u32, y: Column) -> Vec<Series> {
    if t.column("storage_by").is_err() {
        return Vec::new();
    }
    let sm = sm.to_string();
    let keep = |r: &[String]| {
        t.get(r, "kernel") == "raytrace"
            && t.get(r, "approach") == "vector-locals"
            && t.get(r, "sm") == sm
            && t.get(r, "maxrregcount").is_empty()
            && t.get(r, "status") == "ok"
    };
    let label = |r: &[String]| match t.get(r, "storage_by") {
        "lalo" => "lalo: registers up to 4, .local above".to_string(),
        "registers" => "lalo: every element in a register".to_string(),
        "llvm" => "LLVM 16: vector, opt + llc decide".to_string(),
        other => other.to_string(),
    };
    series_by(t, keep, label, "stack", |r| y(t, r))
}

/// The registers and local-memory figures of the traversal kernel for each architecture in the CSV.
pub(super) fn figures(t: &Table, out: &Path) -> Result<Vec<PathBuf>> {
    let mut sms: Vec<u32> = t
        .rows
        .iter()
        .filter_map(|r| t.get(r, "sm").parse().ok())
        .collect();
    sms.sort_unstable();
    sms.dedup();
    let registers: Column = |t, r| num(t.get(r, "registers"));
    let local: Column =
        |t, r| Some(num(t.get(r, "sass_local_loads"))? + num(t.get(r, "sass_local_stores"))?);
    let memory: Column = |t, r| {
        [
            "sass_local_loads",
            "sass_local_stores",
            "sass_generic_loads",
            "sass_generic_stores",
        ]
        .iter()
        .map(|c| num(t.get(r, c)))
        .sum()
    };
    let mut written = Vec::new();
    for &sm in &sms {
        let regs_title = "ptxas: registers per thread";
        let regs_label = "registers per thread";
        // File name, title, y label and lines of each figure of this architecture.
        let figures = [
            (
                format!("ptx_registers_vs_n_sm{sm}"),
                format!("{regs_title}, traversal kernel, sm_{sm}, storage by lalo"),
                regs_label,
                ptx_series(t, "raytrace", sm, registers)?,
            ),
            (
                format!("ptx_local_vs_n_sm{sm}"),
                format!(
                    "ptxas: local-memory instructions in the SASS (LDL + STL), traversal kernel, \
                     sm_{sm}, storage by lalo"
                ),
                "LDL + STL instructions",
                ptx_series(t, "raytrace", sm, local)?,
            ),
            (
                format!("ptx_storage_registers_sm{sm}"),
                format!("{regs_title}, vector-locals, sm_{sm}, by storage"),
                regs_label,
                storage_series(t, sm, registers),
            ),
            (
                format!("ptx_storage_memory_sm{sm}"),
                format!(
                    "ptxas: LDL + STL + LD + ST in the SASS, vector-locals, sm_{sm}, by storage"
                ),
                "memory instructions",
                storage_series(t, sm, memory),
            ),
        ];
        for (name, title, y_label, series) in figures {
            if series.is_empty() {
                continue;
            }
            written.extend(both(
                out,
                &name,
                Figure::CountLines {
                    title: &title,
                    series: &series,
                    y_label,
                },
            )?);
        }
    }
    Ok(written)
}

/// Lines over a logarithmic N axis and a linear y axis from zero.
pub(super) fn draw_count_lines<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    series: &[Series],
    y_label: &str,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow!("drawing: {e:?}");
    root.fill(&WHITE).map_err(err)?;
    let (x0, x1) = log_range(series.iter().flat_map(|s| &s.points).map(|p| p.0), 1.2);
    let y1 = series
        .iter()
        .flat_map(|s| &s.points)
        .map(|p| p.1)
        .fold(1.0f64, f64::max)
        * 1.1;
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(70)
        .build_cartesian_2d((x0..x1).log_scale(), 0.0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("stack size N")
        .y_desc(y_label)
        .label_style(("sans-serif", 14))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .draw()
        .map_err(err)?;
    draw_series(&mut chart, series)?;
    legend(&mut chart, SeriesLabelPosition::UpperLeft, 14)?;
    Ok(())
}
