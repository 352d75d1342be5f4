//! `lalo render`: scenes, BVHs and images.

/// Arguments of `lalo render`.
#[derive(clap::Args)]
pub struct RenderArgs {}

/// Runs `lalo render`.
pub fn run(_args: &RenderArgs) -> anyhow::Result<()> {
    anyhow::bail!("`lalo render` is not built yet")
}
