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
/// Real captures' tracking poses are off by centimetres: each view's pose is refined against
/// the planes it shares with other views (the first view holds the world), and the largest
/// corrections are printed; `--no-pose-refine` keeps the poses as given.
///
/// Examples:
///   topogs init demo --out out/demo_init
///   topogs init data/l_room --out out/l_room_init --no-masks
///   topogs init tracked_room --out out/tracked   # poses 1 deg / 3 cm off, and the truth
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct InitArgs {
    /// Dataset folder (transforms.json, sparse/0 or 3DMatch / 7-Scenes), a scene spec .json,
    /// `demo` or another built-in scene, or `random:SEED` (a generated room).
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
    /// Keep the dataset's poses as they are: no refinement of the views' poses against the
    /// planes they share (see `init.json`'s per-view `pose` for what it corrected).
    #[arg(long)]
    pub no_pose_refine: bool,
    /// Also save a project folder with this initialization, which `topogs gui DIR` opens
    /// without initializing again (an existing project there is replaced, crash-safely).
    #[arg(long)]
    pub project: Option<PathBuf>,
}

pub fn run(args: InitArgs) -> anyhow::Result<()> {
    let mut params: InitParams = match &args.params {
        Some(p) => io::read_json(p)?,
        None => InitParams::default(),
    };
    if args.no_pose_refine {
        params.pose_refine.enabled = false;
    }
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
    let given: Vec<crate::scene::Camera> = dataset.views.iter().map(|v| v.camera).collect();
    // Everything below (overlays, quality, the ground-truth report) looks through the cameras
    // the planes were fused with.
    result.apply_poses(&mut dataset);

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
    print_poses(&result, &dataset);
    let quality = init::report::quality::measure(&result, &dataset);
    println!("{quality}");
    io::write_json_atomic(&args.out.join("quality.json"), &quality)?;
    if let Some(gt) = &dataset.gt {
        let report = evaluate(&result, gt, &GtCriteria::default());
        println!("ground truth: {report}");
        if let Some(truth) = &gt.cameras {
            println!(
                "ground truth: {}",
                init::report::gt_report::pose_errors(&result, &given, truth)
            );
        }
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
            measurements: Vec::new(),
        };
        project
            .save(dir)
            .with_context(|| format!("saving the project into {}", dir.display()))?;
        println!("saved the project");
    }
    Ok(())
}

/// The pose refinement in a few lines: how many views moved, the largest corrections, and
/// every view that was left where its tracker put it, with the reason.
fn print_poses(result: &init::InitResult, dataset: &Dataset) {
    let poses: Vec<(&str, &init::PoseRefinement)> = result
        .views
        .iter()
        .filter_map(|v| Some((v.name.as_str(), v.pose.as_ref()?)))
        .collect();
    if poses.is_empty() {
        return;
    }
    let refined = poses
        .iter()
        .filter(|(_, p)| p.status == init::PoseStatus::Refined)
        .count();
    let (before, after) = poses.iter().fold((0.0f64, 0.0f64), |(b, a), (_, p)| {
        (b.max(p.residual_before_m), a.max(p.residual_after_m))
    });
    if refined > 0 {
        println!(
            "poses refined against the shared planes: {refined} of {} views moved; the worst \
             view's median point-to-plane distance {:.1} cm -> {:.1} cm",
            dataset.views.len(),
            100.0 * before,
            100.0 * after
        );
    } else {
        println!("poses not refined:");
    }
    let largest = result.largest_pose_corrections(3);
    if !largest.is_empty() {
        let list: Vec<String> = largest
            .iter()
            .map(|&(v, deg, m)| {
                format!(
                    "{} {deg:.2} deg / {:.1} cm",
                    result.views[v].name,
                    100.0 * m
                )
            })
            .collect();
        println!("  largest corrections: {}", list.join(", "));
    }
    // One line per reason: a refinement refused for the whole dataset gives every view the
    // same one.
    let mut reasons: Vec<(&str, Vec<&str>)> = Vec::new();
    for (name, p) in &poses {
        if let init::PoseStatus::Kept(why) = &p.status {
            match reasons.iter_mut().find(|(w, _)| w == why) {
                Some((_, names)) => names.push(name),
                None => reasons.push((why, vec![name])),
            }
        }
    }
    for (why, names) in reasons {
        let who = match names.as_slice() {
            [one] => one.to_string(),
            many => format!("{} views", many.len()),
        };
        println!("  {who}: {why}");
    }
}
