//! The lists a sweep's flags take (`--stack auto,8`, `--backend wgsl,spv`, `--robust 'auto;full'`), and
//! every place a render runs.

use anyhow::{bail, Result};
use lalo_raytrace::pipeline::{Backend, RobustChoice, StackSize};
use lalo_raytrace::robust::{Feature, Robustness};

/// Parses `auto,N,...` (sizes from 1 to the IR's longest vector).
pub fn parse_stack_choices(list: &str) -> Result<Vec<StackSize>> {
    let mut out = Vec::new();
    for item in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        out.push(match StackSize::parse(item) {
            Ok(StackSize::Fixed(n)) if !(1..=lalo_ir::MAX_VEC_LEN).contains(&n) => bail!(
                "--stack: `{n}` is neither `auto` nor a size from 1 to {}",
                lalo_ir::MAX_VEC_LEN
            ),
            parsed => parsed?,
        });
    }
    if out.is_empty() {
        bail!("--stack: give `auto` or at least one size");
    }
    Ok(out)
}

/// Every place a render runs, in the order of `--help`: each target of the target list, then the f64
/// reference renderer.
pub fn render_backends() -> Vec<Backend> {
    lalo_targets::TARGETS
        .iter()
        .map(|&t| Backend::Kernel(t))
        .chain([Backend::CpuRef])
        .collect()
}

/// The render backend called `name`: a target's name or `cpu-ref`.
pub fn render_backend(name: &str) -> Option<Backend> {
    render_backends().into_iter().find(|b| b.name() == name)
}

/// Parses a comma-separated list of targets (the kernel backends; the f64 reference is the peer
/// `lalo-ref`).
pub fn parse_backends(list: &str) -> Result<Vec<Backend>> {
    let mut out = Vec::new();
    for item in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let b = match render_backend(item) {
            Some(Backend::CpuRef) => bail!(
                "--backend: `cpu-ref` runs no kernel; the f64 reference is the peer `lalo-ref` (--peers)"
            ),
            Some(b) => b,
            None => bail!(
                "--backend: unknown backend `{item}`; known: {}",
                lalo_targets::names().join(", ")
            ),
        };
        if !out.contains(&b) {
            out.push(b);
        }
    }
    if out.is_empty() {
        bail!("--backend: give at least one backend");
    }
    Ok(out)
}

/// One robustness choice of a sweep: as written (the `robust_choice` column) and what it asks for.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Robust {
    /// The choice as given, trimmed (`auto`, `full`, `minimal`, a feature list or `full-LIST`).
    pub label: String,
    /// What it asks for.
    pub choice: RobustChoice,
}

impl From<RobustChoice> for Robust {
    fn from(choice: RobustChoice) -> Robust {
        Robust {
            label: choice.to_string(),
            choice,
        }
    }
}

/// Parses `--robust`: choices separated by `;`, each `auto`, `full`, `minimal` (or `none`), a
/// comma-separated list of features (exactly those, as `lalo render --robust LIST`), or `full-LIST`: every
/// feature but those of the comma-separated LIST (`full-plane-distance`, `full-ize,rebase`). A feature left
/// out takes the features that refine it along (`watertight`: `exact-edges` and `plane-distance`).
pub fn parse_robust_choices(list: &str) -> Result<Vec<Robust>> {
    let mut out: Vec<Robust> = Vec::new();
    for item in list.split(';').map(str::trim).filter(|s| !s.is_empty()) {
        let choice = match item.strip_prefix("full-") {
            Some(rest) => {
                if rest.split(',').all(|f| f.trim().is_empty()) {
                    bail!("--robust `{item}`: name the features `full-` leaves out");
                }
                let RobustChoice::Set(without) = RobustChoice::parse(rest)? else {
                    bail!("--robust `{item}`: `full-` takes a list of features, not `auto`");
                };
                if rest
                    .split(',')
                    .any(|f| matches!(f.trim(), "full" | "minimal" | "none"))
                {
                    bail!("--robust `{item}`: `full-` takes a list of features");
                }
                let mut r = Robustness::FULL;
                for f in Feature::ALL {
                    if without.has(f) {
                        r = r.with(f, false);
                    }
                }
                RobustChoice::Set(r)
            }
            None => RobustChoice::parse(item)?,
        };
        let r = Robust {
            label: item.split(',').map(str::trim).collect::<Vec<_>>().join(","),
            choice,
        };
        if !out.contains(&r) {
            out.push(r);
        }
    }
    if out.is_empty() {
        bail!("--robust: give at least one choice");
    }
    Ok(out)
}
