//! The rays study's figures: how far apart the lowerings are (slowest frame over fastest) per ray kind
//! and order, one bar per N and stack entry, for each executor.

use super::{both, num, Bar, Figure};
use crate::csv::Table;
use anyhow::Result;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The ray kinds in the order of the figure.
const KINDS: [&str; 4] = ["primary", "ao", "diffuse", "shadow"];

/// How many lowerings (approach and variant) the table's measured rows name.
fn lowerings_in(t: &Table) -> Result<usize> {
    t.column("approach")?;
    t.column("variant")?;
    let names: std::collections::BTreeSet<(&str, &str)> = t
        .rows
        .iter()
        .filter(|r| t.get(r, "status") == "ok")
        .map(|r| (t.get(r, "approach"), t.get(r, "variant")))
        .collect();
    Ok(names.len())
}

/// The bars of `t` (a render CSV of the rays study) for `scene`, timed by `column`: per ray kind and order
/// (category) and per N and stack entry (series), the slowest lowering's time over the fastest's.
pub fn spread_bars(t: &Table, scene: &str, column: &str) -> Result<Vec<Bar>> {
    for c in [
        "scene",
        "approach",
        "variant",
        "stack_size",
        "stack_bound",
        "stack_element",
        "rays_kind",
        "rays_order",
        "status",
        column,
    ] {
        t.column(c)?;
    }
    // (kind index, order, N, entry) -> times of the lowerings, and whether N is the walk's bound.
    let mut times: BTreeMap<(usize, String, u32, String), Vec<f64>> = BTreeMap::new();
    let mut at_bound = std::collections::BTreeSet::new();
    for r in &t.rows {
        if t.get(r, "scene") != scene || t.get(r, "status") != "ok" {
            continue;
        }
        let kind = t.get(r, "rays_kind").split(':').next().unwrap_or("");
        let (Some(k), Some(ms), Ok(n)) = (
            KINDS.iter().position(|x| *x == kind),
            num(t.get(r, column)),
            t.get(r, "stack_size").parse::<u32>(),
        ) else {
            continue;
        };
        let wide = t.column("bvh_width").is_ok() && t.get(r, "bvh_width") == "4";
        let entry = format!(
            "{}{}",
            t.get(r, "stack_element"),
            if wide { " (BVH4)" } else { "" }
        );
        if t.get(r, "stack_bound") == t.get(r, "stack_size") {
            at_bound.insert((n, entry.clone()));
        }
        let key = (k, t.get(r, "rays_order").to_string(), n, entry);
        times.entry(key).or_default().push(ms);
    }
    let mut bars = Vec::new();
    for ((k, order, n, entry), ms) in times {
        if ms.len() < 2 {
            continue;
        }
        let lo = ms.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = ms.iter().copied().fold(0.0, f64::max);
        let s = hi / lo;
        let label = if at_bound.contains(&(n, entry.clone())) {
            format!("N={n} (bound)")
        } else {
            format!("N={n}")
        };
        bars.push(Bar {
            category: format!("{} {order}", KINDS[k]),
            series: format!("{label}, {entry} entries"),
            ms: (s, s, s),
        });
    }
    Ok(bars)
}

/// The spread figures of `rays_native.csv` and `rays_simt.csv` in `data` (each that exists) for
/// builtin:study, into `out`.
pub fn figures(data: &Path, out: &Path) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    let scene = "builtin:study";
    for (file, column, name, what) in [
        (
            "rays_native.csv",
            "render_ms_median",
            "rays_spread_native",
            "native (Cranelift), measured",
        ),
        (
            "rays_simt.csv",
            "simt_ms_rtx3070_laptop",
            "rays_spread_simt_rtx3070",
            "SIMT model, RTX 3070 Laptop, modelled",
        ),
        (
            "rays_simt.csv",
            "simt_ms_h100_sxm",
            "rays_spread_simt_h100",
            "SIMT model, H100 SXM, modelled",
        ),
    ] {
        let path = data.join(file);
        if !path.exists() {
            continue;
        }
        let table = Table::read(&path)?;
        let lowerings = lowerings_in(&table)?;
        let bars = spread_bars(&table, scene, column)?;
        let title = format!("{scene}: slowest over fastest of the {lowerings} lowerings, {what}");
        written.extend(both(
            out,
            name,
            Figure::Bars {
                title: &title,
                bars: &bars,
                y_label: "slowest lowering's frame time / fastest's",
            },
        )?);
    }
    Ok(written)
}
