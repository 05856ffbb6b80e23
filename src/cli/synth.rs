//! `topogs synth SPEC.json --out DIR`: generate a synthetic room dataset with ground truth.

use std::path::PathBuf;

/// Generate a synthetic room (images, depth/normal/mask priors, exact ground truth) from a
/// scene spec such as assets/scenes/demo_room.json, written as a dataset folder.
#[derive(clap::Args, Debug)]
pub struct SynthArgs {
    /// Scene spec JSON (see DESIGN section 4), or `demo` for the built-in demo room.
    pub spec: String,
    /// Output dataset folder (created; existing files are overwritten).
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(_args: SynthArgs) -> anyhow::Result<()> {
    anyhow::bail!("not yet")
}
