//! `lalo bench costs`: the cost table of `--approach auto` on a CPU target, measured on the probe kernels
//! ([`lalo_auto::probe`]). For each length, index pattern and lowering: the loop carrying a vector it
//! never touches (the fill), the loop with one write and one read, and the loop with one write and three
//! reads; a read costs half the difference of the last two, a write what the second adds to the fill
//! beyond its read. The loop without any vector (the base) is reported beside them. Every probe is lowered
//! and simplified; medians of `repeat` timed runs after a warm-up, each probe's outputs checked against
//! the interpreter's.

use crate::csv::Table;
use anyhow::{anyhow, bail, Context, Result};
use lalo_auto::features::Pattern;
use lalo_auto::probe::{self, Shape, INVOCATIONS, ITERATIONS};
use lalo_auto::table::COLUMNS;
use lalo_backends::inputs::{random_inputs, BufferData, Inputs};
use lalo_backends::interp::{run_kernel, InterpOptions};
use lalo_ir::{BoundsPolicy, Kernel};
use lalo_passes::lower::LOWERINGS;
use lalo_passes::Approach;
use lalo_targets::{PrepareOptions, RunOptions, Target};
use std::path::PathBuf;

/// Arguments of `lalo bench costs`.
#[derive(clap::Args, Clone, Debug)]
pub struct CostsArgs {
    /// The targets measured, comma-separated: `native` (its rows are `native`) and `wgsl` (its rows are
    /// `lavapipe`; the adapter must be Mesa's llvmpipe).
    #[arg(long, default_value = "native,wgsl", value_delimiter = ',')]
    pub backend: Vec<String>,
    /// Vector lengths, comma-separated.
    #[arg(long, default_value = "2,4,8,14,16,32,64", value_delimiter = ',')]
    pub stack: Vec<u32>,
    /// Timed runs per probe after one warm-up.
    #[arg(long, default_value_t = 7)]
    pub repeat: u32,
    /// Write the table here (the form `--costs FILE` and the built-in table have).
    #[arg(long)]
    pub csv: Option<PathBuf>,
}

/// Runs `lalo bench costs`.
pub fn run(a: &CostsArgs) -> Result<()> {
    if let Some(n) = a
        .stack
        .iter()
        .find(|n| !(1..=lalo_ir::MAX_VEC_LEN).contains(*n))
    {
        bail!(
            "--stack: `{n}` is not a vector length (1 to {})",
            lalo_ir::MAX_VEC_LEN
        );
    }
    let mut table = Table::new(&COLUMNS);
    for name in &a.backend {
        let target = lalo_targets::find(name).map_err(|e| anyhow!("--backend: {e}"))?;
        let row_target = match name.as_str() {
            "native" => "native",
            "wgsl" => "lavapipe",
            other => bail!("--backend: `{other}` has no cost table (native or wgsl)"),
        };
        for &n in &a.stack {
            for pattern in Pattern::ALL {
                measure(target, row_target, n, pattern, a.repeat, &mut table)?;
            }
        }
    }
    print!("{}", table.to_csv());
    if let Some(path) = &a.csv {
        table.write(path)?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}

/// The rows of one length and pattern on `target`.
fn measure(
    target: &dyn Target,
    row_target: &str,
    n: u32,
    pattern: Pattern,
    repeat: u32,
    table: &mut Table,
) -> Result<()> {
    let base = probe::kernel(Shape::Base, n, pattern);
    let inputs = random_inputs(&base, 1, (INVOCATIONS, 1));
    let reference = |k: &Kernel| run_kernel(k, &inputs, &InterpOptions::default());
    // Every probe goes through a lowering and `simplify`, as the kernels auto prices do.
    let timed = |k: &Kernel, approach: Approach, r: &[BufferData]| -> Result<(f64, String)> {
        let lowered = lalo_auto::lower(k, approach, BoundsPolicy::Restrict)
            .map_err(|e| anyhow!("{approach} at n = {n}: {e}"))?;
        time(target, &lowered, r, &inputs, repeat)
    };
    let (base_ms, device) = timed(&base, Approach::VectorLocals, &reference(&base)?)
        .with_context(|| format!("the base probe at n = {n}, {} indices", pattern.name()))?;
    if row_target == "lavapipe" && !device.contains("llvmpipe") {
        bail!("wgsl runs on `{device}`, not lavapipe: its rows would be mislabelled");
    }
    let accesses = f64::from(INVOCATIONS) * f64::from(ITERATIONS);
    let shapes = [Shape::Fill, Shape::OneRead, Shape::ThreeReads].map(|shape| {
        let k = probe::kernel(shape, n, pattern);
        let r = reference(&k);
        (shape, k, r)
    });
    for l in LOWERINGS {
        let mut ms = [0.0; 3];
        let mut failed = None;
        for (slot, (shape, k, r)) in shapes.iter().enumerate() {
            let r = r
                .as_ref()
                .map_err(|e| anyhow!("the interpreter on the probe: {e}"))?;
            match timed(k, l.approach, r) {
                Ok((t, _)) => ms[slot] = t,
                // A probe a target refuses (e.g. beyond a WGSL limit) is a row that says so.
                Err(e) => {
                    failed = Some(format!("{shape:?}: {e:#}").replace([',', '\n'], ";"));
                    break;
                }
            }
        }
        if let Some(e) = failed {
            let row = vec![
                row_target.to_string(),
                l.approach.to_string(),
                n.to_string(),
                pattern.name().to_string(),
                String::new(),
                String::new(),
                format!("{:.4}", base_ms * 1e6 / accesses),
                String::new(),
                repeat.to_string(),
                device.clone(),
                e,
            ];
            eprintln!("{}", row.join(","));
            table.push(row);
            continue;
        }
        let [fill, one, three] = ms;
        // Differences of medians: below the noise they may come out negative, and are kept as measured.
        let read_ns = (three - one) / 2.0 * 1e6 / accesses;
        let write_ns = (one - fill) * 1e6 / accesses - read_ns;
        let row = vec![
            row_target.to_string(),
            l.approach.to_string(),
            n.to_string(),
            pattern.name().to_string(),
            format!("{read_ns:.4}"),
            format!("{write_ns:.4}"),
            format!("{:.4}", base_ms * 1e6 / accesses),
            format!("{:.4}", (fill - base_ms) * 1e6 / f64::from(INVOCATIONS)),
            repeat.to_string(),
            device.clone(),
            String::new(),
        ];
        eprintln!("{}", row.join(","));
        table.push(row);
    }
    Ok(())
}

/// The median time in ms of `lowered` on `target` and the device line, its outputs checked against the
/// interpreter's (`reference`).
fn time(
    target: &dyn Target,
    lowered: &Kernel,
    reference: &[BufferData],
    inputs: &Inputs,
    repeat: u32,
) -> Result<(f64, String)> {
    let prepared = target
        .prepare(lowered, &PrepareOptions::default())
        .map_err(|e| anyhow!("{e}"))?;
    let run = prepared
        .run(
            inputs,
            &RunOptions {
                warmup: 1,
                repeats: repeat.max(1),
                ..RunOptions::default()
            },
        )
        .map_err(|e| anyhow!("{e}"))?;
    if run.outputs != reference {
        bail!("its outputs differ from the interpreter's");
    }
    Ok((run.time_ms.median, run.device))
}
