//! `topogs eval PRED_MODEL.json GT_DIR [--out metrics.json] [--all]`: score a predicted model
//! against a dataset's ground truth (the part the views observe, or all of it with `--all`),
//! print which truth, the table and the time taken, write `metrics.json`. The metrics
//! themselves are `topogs::eval`'s.

use std::path::PathBuf;

use anyhow::Context;

use crate::eval::{self, report, EvalParams, Truth};
use crate::io;
use crate::model::StructuredModel;

/// Score a predicted model.json against ground truth (AirPlanes protocol: Chamfer and F-score,
/// planar top-20, VOI/RI/SC, topology F-scores at 0.05/0.1/0.2/0.5 m; see docs/METRICS.md).
#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    /// Predicted model (model.json, a StructuredModel).
    pub pred: PathBuf,
    /// Dataset folder holding gt/ (model.json + mesh.ply, and observed.json: what the views
    /// observe), or the gt/ folder itself.
    pub gt: PathBuf,
    /// Score against all of the ground truth, not only what the views observe (the default;
    /// without gt/observed.json, an older dataset, all of it is used either way).
    #[arg(long)]
    pub all: bool,
    /// Where to write the metrics JSON.
    #[arg(long, default_value = "metrics.json")]
    pub out: PathBuf,
    /// Points sampled on each side.
    #[arg(long, default_value_t = EvalParams::default().samples)]
    pub samples: usize,
    /// Sampling seed (the same for both sides).
    #[arg(long, default_value_t = EvalParams::default().seed)]
    pub seed: u64,
}

pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    let pred = StructuredModel::load(&args.pred)?;
    let gt = eval::load_ground_truth(&args.gt)?;
    let params = EvalParams {
        samples: args.samples,
        seed: args.seed,
        ..EvalParams::default()
    };
    let truth = if args.all {
        Truth::All
    } else {
        Truth::Observed
    };
    let chosen = eval::truth::choose(&gt.model, &gt.mesh, gt.observed.as_ref(), truth);
    println!("{}", chosen.note);
    let (metrics, timings) = eval::evaluate_chosen(&pred, &chosen, &params).with_context(|| {
        format!(
            "evaluating {} against {}",
            io::show(&args.pred),
            io::show(&gt.dir)
        )
    })?;
    print!("{}", report::summary(&metrics));
    println!(
        "evaluated {} x {} points in {:.2} s ({})",
        metrics.pred_points,
        metrics.gt_points,
        timings.total,
        report::timings(&timings)
    );
    io::write_json_atomic(&args.out, &metrics)?;
    println!("wrote {}", io::show(&args.out));
    Ok(())
}
