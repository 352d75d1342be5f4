//! `--approach A --variant V` on the command line, turned into a pass pipeline and run.

use anyhow::{anyhow, bail, Result};
use lalo_ir::Module;
use lalo_passes::manager::{self, PassTiming, RunOptions};

/// Flags that choose a lowering of local vectors.
#[derive(clap::Args, Clone, Debug)]
pub struct ApproachArgs {
    /// How local vectors are lowered: expand-tuples, global-stack or vector-locals (none: run the source IR).
    #[arg(long)]
    pub approach: Option<String>,
    /// expand-tuples: linear, binary or cond-tree; global-stack: thread-major or interleaved.
    #[arg(long)]
    pub variant: Option<String>,
    /// Do not run `simplify` after the lowering.
    #[arg(long)]
    pub no_simplify: bool,
}

impl ApproachArgs {
    /// The pipeline text, e.g. `lower-locals(approach=expand-tuples,variant=binary),simplify`.
    pub fn pipeline(&self) -> Result<Option<String>> {
        let Some(approach) = &self.approach else {
            if self.variant.is_some() {
                bail!("--variant needs --approach");
            }
            return Ok(None);
        };
        let option = match (approach.as_str(), &self.variant) {
            (_, None) => String::new(),
            ("expand-tuples", Some(v)) => format!(",variant={v}"),
            ("global-stack", Some(v)) => format!(",layout={v}"),
            ("vector-locals", Some(v)) => bail!("vector-locals has no variants (got `{v}`)"),
            (a, Some(_)) => {
                bail!("unknown approach `{a}`: expand-tuples, global-stack or vector-locals")
            }
        };
        let mut text = format!("lower-locals(approach={approach}{option})");
        if !self.no_simplify {
            text.push_str(",simplify");
        }
        Ok(Some(text))
    }

    /// Lowers `module` as the flags say (unchanged when no approach is given).
    pub fn apply(&self, module: Module) -> Result<(Module, Vec<PassTiming>)> {
        match self.pipeline()? {
            None => Ok((module, Vec::new())),
            Some(text) => run_pipeline_text(&text, module, &RunOptions::default(), &mut |_| {}),
        }
    }
}

/// Parses and runs a pipeline, turning its errors into messages.
pub fn run_pipeline_text(
    text: &str,
    module: Module,
    opts: &RunOptions,
    sink: &mut dyn FnMut(&str),
) -> Result<(Module, Vec<PassTiming>)> {
    let pipeline = manager::parse_pipeline(text).map_err(|e| anyhow!("{e}"))?;
    manager::run_pipeline(&pipeline, module, opts, sink).map_err(|e| anyhow!("{e}"))
}
