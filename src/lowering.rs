//! `--approach A --variant V` on the command line: the lowering it names, its pipeline, and running it.

use crate::choice::{ApproachArg, Choice, VariantArg};
use anyhow::{bail, Result};
use lalo_ir::{BoundsPolicy, Module};
use lalo_passes::lower::Approach;
use lalo_passes::manager::{self, PassTiming, Pipeline, RunOptions};

/// Flags that choose a lowering of local vectors.
#[derive(clap::Args, Clone, Debug)]
pub struct ApproachArgs {
    /// How local vectors are lowered: expand-tuples, global-stack or vector-locals (none: run the source IR).
    #[arg(long, value_parser = Choice::<ApproachArg>::new("approach"))]
    pub approach: Option<ApproachArg>,
    /// expand-tuples: linear, binary or cond-tree; global-stack: thread-major or interleaved.
    #[arg(long, value_parser = Choice::<VariantArg>::new("variant"))]
    pub variant: Option<VariantArg>,
    /// Do not run `simplify` after the lowering.
    #[arg(long)]
    pub no_simplify: bool,
}

impl ApproachArgs {
    /// The lowering the flags name; `None` when no approach is given.
    pub fn lowering(&self) -> Result<Option<Approach>> {
        match (self.approach, self.variant) {
            (None, None) => Ok(None),
            (None, Some(_)) => bail!("--variant needs --approach"),
            (Some(a), v) => Ok(Some(Approach::from_pair(a.0, v.map(|v| v.0))?)),
        }
    }

    /// The pass pipeline of `lowering` under `bounds`: the lowering, then `simplify` unless `--no-simplify`.
    pub fn pipeline_of(&self, lowering: Approach, bounds: BoundsPolicy) -> Pipeline {
        if self.no_simplify {
            lowering.lower_pipeline(bounds)
        } else {
            lowering.pipeline(bounds)
        }
    }

    /// Lowers `module` as the flags say, out-of-range vector accesses as `bounds` says (unchanged when no
    /// approach is given).
    pub fn apply(&self, module: Module, bounds: BoundsPolicy) -> Result<(Module, Vec<PassTiming>)> {
        self.apply_with(module, bounds, &RunOptions::default())
    }

    /// [`ApproachArgs::apply`], running the pipeline with `opts` (e.g. verifying after every pass).
    pub fn apply_with(
        &self,
        module: Module,
        bounds: BoundsPolicy,
        opts: &RunOptions,
    ) -> Result<(Module, Vec<PassTiming>)> {
        match self.lowering()? {
            None => Ok((module, Vec::new())),
            Some(a) => Ok(manager::run_pipeline(
                &self.pipeline_of(a, bounds),
                module,
                opts,
                &mut |_| {},
            )?),
        }
    }
}
