//! `topogs synth SPEC.json --out DIR`: generate a synthetic room dataset with ground truth.

use std::path::PathBuf;
use std::time::Instant;

use crate::scene::synthetic::{self, SceneSpec};
use anyhow::Context;

/// The spec a dataset was generated from, beside its transforms.json.
pub const SPEC_FILE: &str = "scene.json";

/// Generate a synthetic room (images, depth/normal/mask priors, exact ground truth) from a
/// scene spec, written as a dataset folder that every other command reads.
///
/// Examples:
///   topogs synth assets/scenes/l_room.json --out data/l_room
///   topogs synth demo --out data/demo        (the built-in demo room)
///   topogs synth random:7 --out data/r7      (generated room 7 of the population)
///
/// The spec is written beside the dataset as scene.json: `topogs synth DIR/scene.json` draws the
/// same room again, whatever produced it.
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct SynthArgs {
    /// Scene spec JSON (format: DESIGN section 4 / README), or the name of a built-in scene:
    /// demo, demo_room, l_room, cluttered, sensor_room (Kinect-like depth, no normals or masks),
    /// or random:SEED (a generated room: footprint, boxes, camera path, size and priors drawn
    /// from the seed).
    pub spec: String,
    /// Output dataset folder (created; files of the same name are replaced).
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(args: SynthArgs) -> anyhow::Result<()> {
    let spec = SceneSpec::resolve(&args.spec)?;
    let bar = crate::progress::spinner(&format!("rendering {}", spec.name));
    let t0 = Instant::now();
    let dataset = synthetic::generate(&spec)?;
    let t_gen = t0.elapsed().as_secs_f64();
    bar.set_message(format!("writing {}", args.out.display()));
    let t1 = Instant::now();
    dataset
        .save(&args.out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    let spec_path = args.out.join(SPEC_FILE);
    crate::io::write_json_atomic(&spec_path, &spec)
        .with_context(|| format!("writing {}", spec_path.display()))?;
    bar.finish_and_clear();
    if let Some(summary) = synthetic::random_summary(&spec) {
        println!("{}: {summary}", spec.name);
    }
    let gt = dataset
        .gt
        .as_ref()
        .expect("synthetic scenes carry ground truth");
    let k = dataset.views[0].camera.intrinsics;
    println!(
        "{}: {} views at {}x{}, ground truth {} planes, {} edges, {} vertices",
        spec.name,
        dataset.views.len(),
        k.width,
        k.height,
        gt.model.planes.len(),
        gt.model.edges.len(),
        gt.model.vertices.len()
    );
    if let Some(o) = &gt.observed {
        println!(
            "the views observe {} (gt/observed.json)",
            o.counts(&gt.model)
        );
    }
    println!(
        "generated in {t_gen:.2} s (render, priors, ground truth), written in {:.2} s to {}",
        t1.elapsed().as_secs_f64(),
        args.out.display()
    );
    Ok(())
}
