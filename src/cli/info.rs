//! `topogs info DATASET`: what a dataset holds.

use crate::scene::{Dataset, Layout};

/// Print what a dataset holds: views, resolution, intrinsics, which priors are present,
/// whether ground truth (gt/) exists, and the scene bounds.
///
/// Also the layout it was read as, and the loader's notes: rotations rounded in the file and
/// made exact, frames skipped (lost tracking), default intrinsics assumed.
///
/// Examples:
///   topogs info demo
///   topogs info data/l_room
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct InfoArgs {
    /// Dataset folder (transforms.json, sparse/0 or 3DMatch / 7-Scenes), a scene spec .json, or
    /// `demo`.
    pub dataset: String,
}

pub fn run(args: InfoArgs) -> anyhow::Result<()> {
    let bar = crate::progress::spinner(&format!("loading {}", args.dataset));
    let d = Dataset::open(&args.dataset)?;
    bar.finish_and_clear();
    println!("dataset    {}", d.name);
    if let Some(root) = &d.root {
        println!("folder     {}", root.display());
        if let Some(layout) = Layout::detect(root) {
            println!("layout     {}", layout.describe());
        }
    } else {
        println!("folder     (generated in memory)");
    }
    println!("views      {}", d.views.len());
    let mut sizes: Vec<(u32, u32)> = d
        .views
        .iter()
        .map(|v| (v.camera.intrinsics.width, v.camera.intrinsics.height))
        .collect();
    sizes.sort();
    sizes.dedup();
    let sizes: Vec<String> = sizes.iter().map(|(w, h)| format!("{w}x{h}")).collect();
    println!("resolution {}", sizes.join(", "));
    let k = d.views[0].camera.intrinsics;
    println!(
        "intrinsics fx {:.2} fy {:.2} cx {:.2} cy {:.2} (first view)",
        k.fx, k.fy, k.cx, k.cy
    );
    let count = |f: &dyn Fn(&crate::scene::View) -> bool| d.views.iter().filter(|v| f(v)).count();
    let n = d.views.len();
    println!(
        "priors     depth {}/{n}, normals {}/{n}, masks {}/{n}",
        count(&|v| v.depth.is_some()),
        count(&|v| v.normals.is_some()),
        count(&|v| v.mask.is_some())
    );
    match &d.gt {
        Some(gt) => println!(
            "gt         yes: {} planes, {} edges, {} vertices{}{}",
            gt.model.planes.len(),
            gt.model.edges.len(),
            gt.model.vertices.len(),
            if gt.mesh.is_some() { ", mesh" } else { "" },
            gt.observed.as_ref().map_or(
                "; no observed.json (scored against all of it)".to_string(),
                |o| format!("; the views observe {}", o.counts(&gt.model))
            )
        ),
        None => println!("gt         no"),
    }
    let (lo, hi) = d.bounds();
    println!(
        "bounds     [{:.2}, {:.2}, {:.2}] .. [{:.2}, {:.2}, {:.2}] m",
        lo.x, lo.y, lo.z, hi.x, hi.y, hi.z
    );
    for n in &d.notes {
        println!("note       {n}");
    }
    Ok(())
}
