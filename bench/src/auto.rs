//! `lalo bench auto`: what `--approach auto` chooses for each kernel, size N and cost target, with every
//! candidate's predicted (cost table) or modelled (SIMT model) cost, one CSV row per candidate. The
//! measured side of the regret table is `lalo bench run` and `lalo bench render` on the same kernels.

use crate::compile_time::KernelSource;
use crate::csv::Table;
use anyhow::{bail, Context, Result};
use lalo_auto::table::CostTable;
use lalo_auto::CostTarget;
use lalo_ir::BoundsPolicy;
use std::path::PathBuf;

/// The columns of the decisions CSV, in order.
pub const COLUMNS: &[&str] = &[
    "kernel", "stack", "target", "grid_w", "grid_h", "basis", "lowering", "cost", "unit", "chosen",
    "detail", "error",
];

/// Arguments of `lalo bench auto`.
#[derive(clap::Args, Clone, Debug)]
pub struct AutoArgs {
    /// Kernels, comma-separated: `raytrace` (the traversal kernel, compiled `unchecked` as `lalo render`
    /// does; CPU targets only: `lalo bench render --approach auto` chooses for GPU ones on a scene's rays) or
    /// .lalo files sized as for `bench run`.
    #[arg(long, value_delimiter = ',')]
    pub kernel: Vec<String>,
    /// Sizes N, comma-separated.
    #[arg(long, default_value = "4,16,64", value_delimiter = ',')]
    pub stack: Vec<u32>,
    /// Cost targets, comma-separated: native, lavapipe, sm_86, sm_90.
    #[arg(
        long,
        default_value = "native,lavapipe,sm_86,sm_90",
        value_delimiter = ','
    )]
    pub target: Vec<String>,
    /// The grid of the SIMT model's runs (GPU targets), W or WxH; default: the kernel's. The inputs are
    /// `lalo bench run`'s for that grid and `--seed`.
    #[arg(long)]
    pub grid: Option<String>,
    /// Seed of the random inputs.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// A cost table measured by `lalo bench costs` instead of the built-in one.
    #[arg(long)]
    pub costs: Option<PathBuf>,
    /// Write the table as CSV here.
    #[arg(long)]
    pub csv: Option<PathBuf>,
}

/// Runs `lalo bench auto`.
pub fn run(a: &AutoArgs) -> Result<()> {
    if a.kernel.is_empty() {
        bail!("--kernel: give at least one kernel");
    }
    let targets = a
        .target
        .iter()
        .map(|t| CostTarget::parse(t))
        .collect::<Result<Vec<_>>>()?;
    let table = match &a.costs {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read cost table `{}`", p.display()))?;
            CostTable::parse(&text, &p.display().to_string())?
        }
        None => CostTable::builtin(),
    };
    let grid = a.grid.as_deref().map(crate::run::parse_grid).transpose()?;
    let mut out = Table::new(COLUMNS);
    for name in &a.kernel {
        let source = KernelSource::parse(name);
        let raytrace = !matches!(source, KernelSource::File(_));
        let bounds = if raytrace {
            BoundsPolicy::Unchecked
        } else {
            BoundsPolicy::Restrict
        };
        for &n in &a.stack {
            let k = source.build(n)?;
            let g = grid.or(k.grid.default).unwrap_or((64, 1));
            let inputs = crate::run::sweep_inputs(&k, a.seed, g);
            for &t in &targets {
                let decided = match t {
                    CostTarget::Gpu(_) if raytrace => Err(anyhow::anyhow!(
                        "the SIMT model needs the traversal kernel's scene inputs: `lalo bench render \
                         --approach auto --target sm_86,sm_90` chooses on them"
                    )),
                    _ => lalo_auto::choose(&k, t, &table, &inputs, bounds),
                };
                let cells = |lowering: String,
                             cost: String,
                             unit: &str,
                             chosen: bool,
                             detail: &str,
                             error: &str| {
                    vec![
                        source.name(),
                        n.to_string(),
                        t.name(),
                        g.0.to_string(),
                        g.1.to_string(),
                        decided
                            .as_ref()
                            .map_or("".into(), |d| d.basis.name().to_string()),
                        lowering,
                        cost,
                        unit.to_string(),
                        chosen.to_string(),
                        detail.replace([',', '\n'], ";"),
                        error.replace([',', '\n'], ";"),
                    ]
                };
                match &decided {
                    Err(e) => out.push(cells(
                        "-".into(),
                        String::new(),
                        "",
                        false,
                        "",
                        &e.to_string(),
                    )),
                    Ok(d) if d.candidates.is_empty() => {
                        out.push(cells("-".into(), String::new(), "", true, &d.reason, ""))
                    }
                    Ok(d) => {
                        eprintln!("{} N={n} {}: {}", source.name(), t.name(), d.reason);
                        for c in &d.candidates {
                            let chosen = Some(c.approach) == d.chosen;
                            let row = match &c.cost {
                                Ok(cost) => cells(
                                    c.approach.to_string(),
                                    format!("{:.6}", cost.value),
                                    &d.unit,
                                    chosen,
                                    &cost.detail,
                                    "",
                                ),
                                Err(e) => cells(
                                    c.approach.to_string(),
                                    String::new(),
                                    &d.unit,
                                    false,
                                    "",
                                    e,
                                ),
                            };
                            out.push(row);
                        }
                    }
                }
            }
        }
    }
    if let Some(path) = &a.csv {
        out.write(path)?;
        eprintln!("wrote {}", path.display());
    } else {
        print!("{}", out.to_csv());
    }
    Ok(())
}
