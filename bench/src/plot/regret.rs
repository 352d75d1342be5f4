//! The auto study's figures: per measured cost target, each case's time under auto's choice and under the
//! best constant policy over the fastest lowering's, from `regret.csv` (written by paper/auto/table.py).

use super::{both, num, Bar, Figure};
use crate::csv::Table;
use anyhow::Result;
use std::path::{Path, PathBuf};

/// The bars of `t` for `target`: per case (category), each policy's time over the fastest (series).
pub fn regret_bars(t: &Table, target: &str) -> Result<Vec<Bar>> {
    for c in ["target", "case", "policy", "ratio"] {
        t.column(c)?;
    }
    Ok(t.rows
        .iter()
        .filter(|r| t.get(r, "target") == target)
        .filter_map(|r| {
            let ratio = num(t.get(r, "ratio"))?;
            Some(Bar {
                category: t.get(r, "case").to_string(),
                series: t.get(r, "policy").to_string(),
                ms: (ratio, ratio, ratio),
            })
        })
        .collect())
}

/// `regret_TARGET` for each target of `regret.csv` in `data` (when it is there), into `out`.
pub fn figures(data: &Path, out: &Path) -> Result<Vec<PathBuf>> {
    let path = data.join("regret.csv");
    if !path.exists() {
        return Ok(Vec::new());
    }
    let t = Table::read(&path)?;
    t.column("target")?;
    let mut targets: Vec<&str> = Vec::new();
    for r in &t.rows {
        if !targets.contains(&t.get(r, "target")) {
            targets.push(t.get(r, "target"));
        }
    }
    let mut written = Vec::new();
    for target in targets {
        let bars = regret_bars(&t, target)?;
        let title =
            format!("--approach auto on {target}: each case's time over the fastest lowering's");
        written.extend(both(
            out,
            &format!("regret_{target}"),
            Figure::Bars {
                title: &title,
                bars: &bars,
                y_label: "time / fastest lowering's (1 = no regret)",
            },
        )?);
    }
    Ok(written)
}
