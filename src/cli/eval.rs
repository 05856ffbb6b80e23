//! `topogs eval PRED_MODEL.json GT_DIR [--out metrics.json]`: score a predicted model against a
//! dataset's ground truth, print the table and the time taken, write `metrics.json`. The
//! metrics themselves are `topogs::eval`'s.

use std::path::PathBuf;

use anyhow::Context;

use crate::eval::{self, report, EvalParams};
use crate::io;
use crate::model::StructuredModel;

/// Score a predicted model.json against ground truth (AirPlanes protocol: Chamfer and F-score,
/// planar top-20, VOI/RI/SC, topology F-scores at 0.05/0.1/0.2/0.5 m; see docs/METRICS.md).
#[derive(clap::Args, Debug)]
pub struct EvalArgs {
    /// Predicted model (model.json, a StructuredModel).
    pub pred: PathBuf,
    /// Dataset folder holding gt/ (model.json + mesh.ply), or the gt/ folder itself.
    pub gt: PathBuf,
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
    let (metrics, timings) = eval::evaluate_timed(&pred, &gt.model, &gt.mesh, &params)
        .with_context(|| {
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
