//! `topogs info DATASET`: what a dataset holds.

/// Print what a dataset holds: views, resolution, intrinsics, priors, ground truth, bounds.
#[derive(clap::Args, Debug)]
pub struct InfoArgs {
    /// Dataset folder, or `demo`.
    pub dataset: String,
}

pub fn run(_args: InfoArgs) -> anyhow::Result<()> {
    anyhow::bail!("not yet")
}
