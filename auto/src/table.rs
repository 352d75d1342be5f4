//! The measured cost table of the CPU targets: nanoseconds per vector read and per vector write, for each
//! lowering, vector length and index pattern, as `lalo bench costs` measures them on the probe kernels
//! ([`crate::probe`]). The built-in table is the committed sweep's (`paper/auto/data/costs.csv`).

use crate::features::Pattern;
use anyhow::{anyhow, bail, Context, Result};
use lalo_passes::Approach;
use std::collections::BTreeMap;

/// The committed sweep's table.
pub const BUILTIN_COSTS: &str = include_str!("../../paper/auto/data/costs.csv");

/// Where the built-in table comes from, for reports.
pub const BUILTIN_SOURCE: &str = "the built-in table (paper/auto/data/costs.csv)";

/// The columns a cost table has, in order.
pub const COLUMNS: [&str; 11] = [
    "target", "lowering", "n", "pattern", "read_ns", "write_ns", "base_ns", "fill_ns", "runs",
    "device", "error",
];

/// One measured point: the cost of an access at one length, or why the probe could not run there.
#[derive(Clone, Debug, PartialEq)]
pub struct Point {
    /// Vector length.
    pub n: u32,
    /// Nanoseconds per read and per write; the probe's error where it could not run (e.g. a WGSL limit).
    pub ns: Result<(f64, f64), String>,
}

/// Costs by target, lowering (its name) and pattern, each a list of points by length.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CostTable {
    points: BTreeMap<(String, String, Pattern), Vec<Point>>,
    /// What measured it (the `device` column of its first row).
    pub device: String,
    /// Where it was read from.
    pub source: String,
}

impl CostTable {
    /// The built-in table.
    pub fn builtin() -> CostTable {
        CostTable::parse(BUILTIN_COSTS, BUILTIN_SOURCE).expect("the committed cost table parses")
    }

    /// Reads a table in the CSV form of [`COLUMNS`]; `source` names it in errors (`file:line`).
    pub fn parse(text: &str, source: &str) -> Result<CostTable> {
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty());
        let Some((_, header)) = lines.next() else {
            bail!("{source}: empty cost table");
        };
        let names: Vec<&str> = header.split(',').map(str::trim).collect();
        let col = |name: &str| {
            names.iter().position(|n| *n == name).ok_or_else(|| {
                anyhow!(
                    "{source}:1: no column `{name}` (expected {})",
                    COLUMNS.join(",")
                )
            })
        };
        let [target, lowering, n, pattern, read, write] =
            ["target", "lowering", "n", "pattern", "read_ns", "write_ns"].map(col);
        let (target, lowering, n, pattern, read, write) =
            (target?, lowering?, n?, pattern?, read?, write?);
        let device = col("device").ok();
        let error = col("error").ok();
        let mut table = CostTable {
            source: source.to_string(),
            ..CostTable::default()
        };
        for (i, line) in lines {
            let at = || format!("{source}:{}", i + 1);
            let cells = split_csv(line);
            if cells.len() != names.len() {
                bail!(
                    "{}: {} cells, the header has {}",
                    at(),
                    cells.len(),
                    names.len()
                );
            }
            let number = |c: usize| -> Result<f64> {
                let v: f64 = cells[c].parse().with_context(|| {
                    format!("{}: `{}` is not a number ({})", at(), cells[c], names[c])
                })?;
                // A difference of two medians: below the noise it may be negative.
                if !v.is_finite() {
                    bail!("{}: {} is {v}, not a cost", at(), names[c]);
                }
                Ok(v)
            };
            // Kept by the registry's name, however the row spells it.
            let name = cells[lowering]
                .parse::<Approach>()
                .map_err(|e| anyhow!("{}: lowering `{}`: {e}", at(), cells[lowering]))?
                .to_string();
            let pat = Pattern::from_name(&cells[pattern]).ok_or_else(|| {
                anyhow!(
                    "{}: pattern `{}` is not stack or random",
                    at(),
                    cells[pattern]
                )
            })?;
            let len: u32 = cells[n]
                .parse()
                .ok()
                .filter(|&n| (1..=lalo_ir::MAX_VEC_LEN).contains(&n))
                .ok_or_else(|| anyhow!("{}: n `{}` is not a vector length", at(), cells[n]))?;
            let failed = error.map(|e| cells[e].as_str()).filter(|e| !e.is_empty());
            let p = Point {
                n: len,
                ns: match failed {
                    Some(e) => Err(e.to_string()),
                    None => Ok((number(read)?, number(write)?)),
                },
            };
            if table.device.is_empty() {
                if let Some(d) = device {
                    table.device = cells[d].clone();
                }
            }
            let points = table
                .points
                .entry((cells[target].clone(), name, pat))
                .or_default();
            if points.iter().any(|q| q.n == len) {
                bail!("{}: a second row for n = {len}", at());
            }
            points.push(p);
            points.sort_by_key(|q| q.n);
        }
        if table.points.is_empty() {
            bail!("{source}: the cost table has no rows");
        }
        Ok(table)
    }

    /// The targets the table covers.
    pub fn targets(&self) -> Vec<&str> {
        let mut out: Vec<&str> = self.points.keys().map(|(t, _, _)| t.as_str()).collect();
        out.dedup();
        out
    }

    /// The cost of a read and of a write of `lowering` on `target` at length `n`: linear in log2 n between
    /// the measured lengths, the nearest one's outside them; why not where the table has no row, or where
    /// a length it rests on could not be measured.
    pub fn access_ns(
        &self,
        target: &str,
        lowering: Approach,
        pattern: Pattern,
        n: u32,
    ) -> Result<(f64, f64), String> {
        let points = self
            .points
            .get(&(target.to_string(), lowering.to_string(), pattern))
            .filter(|p| !p.is_empty())
            .ok_or_else(|| {
                format!(
                    "the cost table has no {target} row for {lowering} with {} indices",
                    pattern.name()
                )
            })?;
        let at = |p: &Point| {
            p.ns.clone().map_err(|e| {
                format!(
                    "its probe at n = {} could not run on {target}: {}",
                    p.n,
                    e.lines().next().unwrap_or("")
                )
            })
        };
        let (first, last) = (&points[0], &points[points.len() - 1]);
        if n <= first.n {
            return at(first);
        }
        if n >= last.n {
            return at(last);
        }
        let hi = points
            .iter()
            .position(|p| p.n >= n)
            .expect("n is below the last length");
        let (a, b) = (&points[hi - 1], &points[hi]);
        let ((ar, aw), (br, bw)) = (at(a)?, at(b)?);
        let t = (f64::from(n).log2() - f64::from(a.n).log2())
            / (f64::from(b.n).log2() - f64::from(a.n).log2());
        let lerp = |x: f64, y: f64| x + (y - x) * t;
        Ok((lerp(ar, br), lerp(aw, bw)))
    }
}

/// The cells of a CSV line; a cell in double quotes may hold commas (`""` is a quote).
fn split_csv(line: &str) -> Vec<String> {
    let mut cells = vec![String::new()];
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '"' if quoted && chars.peek() == Some(&'"') => {
                chars.next();
                cells.last_mut().expect("one cell").push('"');
            }
            '"' => quoted = !quoted,
            ',' if !quoted => cells.push(String::new()),
            c => cells.last_mut().expect("one cell").push(c),
        }
    }
    cells.into_iter().map(|c| c.trim().to_string()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const TABLE: &str =
        "target,lowering,n,pattern,read_ns,write_ns,base_ns,fill_ns,runs,device,error
native,vector-locals,4,stack,1,2,10,0,5,\"cpu, 2 threads\",
native,vector-locals,16,stack,3,6,10,0,5,\"cpu, 2 threads\",
";

    #[test]
    fn costs_interpolate_in_log2_n_and_clamp_outside() {
        let t = CostTable::parse(TABLE, "t.csv").unwrap();
        assert_eq!(t.device, "cpu, 2 threads");
        let at = |n| t.access_ns("native", Approach::VectorLocals, Pattern::Stack, n);
        assert_eq!(at(4), Ok((1.0, 2.0)));
        assert_eq!(at(8), Ok((2.0, 4.0)), "halfway in log2 between 4 and 16");
        assert_eq!(at(1), Ok((1.0, 2.0)));
        assert_eq!(at(64), Ok((3.0, 6.0)));
        assert!(t
            .access_ns("native", Approach::VectorLocals, Pattern::Random, 4)
            .is_err());
        assert!(t
            .access_ns("lavapipe", Approach::VectorLocals, Pattern::Stack, 4)
            .is_err());
        // A length whose probe could not run: the lengths that rest on it have no cost, the others do.
        let refused = format!("{TABLE}native,vector-locals,64,stack,,,10,,5,cpu,WGSL: too big\n");
        let t = CostTable::parse(&refused, "t.csv").unwrap();
        let at = |n| t.access_ns("native", Approach::VectorLocals, Pattern::Stack, n);
        assert_eq!(at(8), Ok((2.0, 4.0)));
        let e = at(32).unwrap_err();
        assert!(
            e.contains("probe at n = 64 could not run on native: WGSL: too big"),
            "{e}"
        );
        assert!(at(64).is_err());
    }

    #[test]
    fn a_bad_row_names_its_line_and_value() {
        let bad = TABLE.replace("16,stack,3", "16,stack,inf");
        let e = CostTable::parse(&bad, "t.csv").unwrap_err().to_string();
        assert!(e.starts_with("t.csv:3: read_ns is inf"), "{e}");
        let bad = TABLE.replace("16,stack,3", "16,stack,x3");
        let e = CostTable::parse(&bad, "t.csv").unwrap_err().to_string();
        assert!(
            e.starts_with("t.csv:3: `x3` is not a number (read_ns)"),
            "{e}"
        );
        let bad = TABLE.replace("vector-locals,16", "vector-local,16");
        let e = CostTable::parse(&bad, "t.csv").unwrap_err().to_string();
        assert!(e.starts_with("t.csv:3: lowering `vector-local`"), "{e}");
        let bad = TABLE.replace(",16,", ",4,");
        let e = CostTable::parse(&bad, "t.csv").unwrap_err().to_string();
        assert!(e.contains("a second row for n = 4"), "{e}");
    }

    #[test]
    fn the_builtin_table_covers_every_lowering_on_both_cpu_targets() {
        let t = CostTable::builtin();
        for target in ["native", "lavapipe"] {
            for l in lalo_passes::lower::LOWERINGS {
                for p in Pattern::ALL {
                    assert!(
                        t.access_ns(target, l.approach, p, 8).is_ok(),
                        "{target} {} {}",
                        l.approach,
                        p.name()
                    );
                }
            }
        }
    }
}
