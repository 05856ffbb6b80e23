//! `topogs init DATASET --out DIR`: run initialization (paper 3.1) and write `init.json`
//! (DESIGN section 4), a per-view overlay PNG and plane-label PNG, the timing, and, when the
//! dataset has ground truth, a short report against it (also `gt_report.json`); with
//! `--project DIR`, a project folder holding the initialization.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;

use crate::init::report::gt_report::{evaluate, GtCriteria};
use crate::init::{self, InitParams, InitStage};
use crate::io;
use crate::scene::Dataset;

/// Find planar regions, world-space planes, cross-view plane identity and the 2D adjacency
/// graph with its corners.
///
/// Writes DIR/init.json, DIR/overlays/<view>.png (regions coloured by global plane, shared
/// boundaries, fitted lines, graph, corners) and DIR/labels/<view>.png (16-bit global plane
/// id + 1 per pixel, 0 = none). Needs a depth prior per view; normals and masks are optional.
///
/// Examples:
///   topogs init demo --out out/demo_init
///   topogs init data/l_room --out out/l_room_init --no-masks
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct InitArgs {
    /// Dataset folder (transforms.json, sparse/0 or 3DMatch / 7-Scenes), a scene spec .json, or
    /// `demo`.
    pub dataset: String,
    /// Output folder (created; existing files are overwritten).
    #[arg(long)]
    pub out: PathBuf,
    /// JSON file with InitParams fields to override (unknown fields are an error).
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Ignore the dataset's masks and use the built-in segmentation.
    #[arg(long)]
    pub no_masks: bool,
    /// Also save a project folder with this initialization, which `topogs gui DIR` opens
    /// without initializing again (an existing project there is replaced, crash-safely).
    #[arg(long)]
    pub project: Option<PathBuf>,
}

pub fn run(args: InitArgs) -> anyhow::Result<()> {
    let params: InitParams = match &args.params {
        Some(p) => io::read_json(p)?,
        None => InitParams::default(),
    };
    let spinner = crate::progress::spinner(&format!("loading {}", args.dataset));
    let mut dataset = Dataset::open(&args.dataset)?;
    spinner.finish_and_clear();
    if args.no_masks {
        for v in &mut dataset.views {
            v.mask = None;
        }
    }

    let bar = crate::progress::bar(2 * dataset.views.len() as u64 + 1, "init");
    let start = Instant::now();
    let result = init::run(&dataset, &params, &|p| {
        let offset = match p.stage {
            InitStage::Views => 0,
            InitStage::Associate => dataset.views.len(),
            InitStage::Adjacency => dataset.views.len() + 1,
        };
        bar.set_position((offset + p.done) as u64);
    })?;
    let seconds = start.elapsed().as_secs_f64();
    bar.finish_and_clear();
    for w in &result.warnings {
        eprintln!("warning: {w}");
    }

    io::create_dir_all(&args.out.join("overlays"))?;
    io::create_dir_all(&args.out.join("labels"))?;
    io::write_json_atomic(&args.out.join("init.json"), &result.summary())?;
    for (vi, view) in result.views.iter().zip(&dataset.views) {
        if vi.skipped.is_some() {
            continue;
        }
        let overlay = init::report::overlay::render(&view.image, vi);
        let path = args.out.join("overlays").join(format!("{}.png", vi.name));
        io::write_rgb8_png(&path, vi.width, vi.height, overlay.as_raw())?;
        let labels: Vec<u16> = vi
            .plane_labels()
            .iter()
            .map(|&p| (p + 1).clamp(0, u16::MAX as i32) as u16)
            .collect();
        io::write_gray16_png(
            &args.out.join("labels").join(format!("{}.png", vi.name)),
            vi.width,
            vi.height,
            &labels,
        )?;
    }

    let used = result.views.iter().filter(|v| v.skipped.is_none()).count();
    let observations: usize = result.views.iter().map(|v| v.observations.len()).sum();
    let corners: usize = result.views.iter().map(|v| v.corners.len()).sum();
    println!(
        "init {}: {used}/{} views, {} planes, {} adjacencies ({observations} observations), {corners} corners in {seconds:.2} s",
        dataset.name,
        dataset.views.len(),
        result.planes.len(),
        result.adjacencies.len(),
    );
    let quality = init::report::quality::measure(&result, &dataset);
    println!("{quality}");
    io::write_json_atomic(&args.out.join("quality.json"), &quality)?;
    if let Some(gt) = &dataset.gt {
        let report = evaluate(&result, gt, &GtCriteria::default());
        println!("ground truth: {report}");
        io::write_json_atomic(&args.out.join("gt_report.json"), &report)
            .with_context(|| format!("writing the report into {}", args.out.display()))?;
    }
    println!("wrote {}", args.out.join("init.json").display());
    if let Some(dir) = &args.project {
        // Printed before the save starts: the kill test times its kills from this line.
        println!("saving the project into {}", dir.display());
        let project = crate::project::Project {
            dataset: args.dataset.clone(),
            init: result,
            decisions: Default::default(),
            model: None,
            trained: None,
            checkpoint: None,
        };
        project
            .save(dir)
            .with_context(|| format!("saving the project into {}", dir.display()))?;
        println!("saved the project");
    }
    Ok(())
}
