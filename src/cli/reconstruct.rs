//! `topogs reconstruct DATASET --out DIR`: initialization, joint optimization, and the files
//! of a reconstruction (gaussians.ply, checkpoint.bin, init.json, report.json). Assembly and
//! export are added here when those stages exist.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use serde_json::json;

use crate::gpu::{GpuContext, GpuOptions};
use crate::init::{self, InitParams};
use crate::io;
use crate::scene::Dataset;
use crate::train::{metrics, ply_out, TrainConfig, Trainer};

/// Reconstruct a dataset: planar initialization, then plane-anchored Gaussians optimized with
/// L_rgb, L_scale, L_geo and (stage 2) L_topo.
///
/// Examples:
///   topogs reconstruct demo --out out/demo
///   topogs reconstruct data/l_room --out out/l_room --iters 3000 --no-topo
#[derive(clap::Args, Debug)]
pub struct ReconstructArgs {
    /// Dataset folder (transforms.json or sparse/0 with depth priors), or `demo`.
    pub dataset: String,
    /// Output folder (created).
    #[arg(long)]
    pub out: PathBuf,
    /// Iterations; every schedule count follows it (stage 2 at 2/3, plane control every 1/3).
    #[arg(long, default_value_t = 6000)]
    pub iters: u32,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Leave out the topology loss (ablation "w/o Topo").
    #[arg(long)]
    pub no_topo: bool,
    /// Leave out the geometry loss (ablation "w/o Geom").
    #[arg(long)]
    pub no_geo: bool,
    /// Hold every K-th view out of training for evaluation (0: train on all).
    #[arg(long, default_value_t = 8)]
    pub holdout: usize,
}

pub fn run(a: ReconstructArgs) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let ds = Dataset::open(&a.dataset)?;
    io::create_dir_all(&a.out)?;
    let bar = crate::progress::spinner(&format!("initializing {}", ds.name));
    let init = init::run(&ds, &InitParams::default(), &|_| {})?;
    bar.finish_and_clear();
    io::write_json_atomic(&a.out.join("init.json"), &init.summary())?;
    let t_init = t0.elapsed().as_secs_f64();
    let config = TrainConfig {
        iters: a.iters,
        seed: a.seed,
        topo: !a.no_topo,
        geo: !a.no_geo,
        holdout: a.holdout,
        ..Default::default()
    };
    let ctx = GpuContext::headless(GpuOptions::default())?;
    let mut t = Trainer::new(ctx, &ds, &init, config.clone())?;
    let before = metrics::evaluate(&mut t, &ds)?;
    let t1 = Instant::now();
    let bar = crate::progress::bar(a.iters as u64, "training");
    bar.set_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg}")
            .expect("static template")
            .progress_chars("=> "),
    );
    let mut stage_seconds = [0.0f64; 2];
    let mut last = None;
    let mut parts = crate::train::StepTimings::default();
    while !t.done() {
        let s0 = Instant::now();
        let s = t.step()?;
        stage_seconds[(s.stage - 1) as usize] += s0.elapsed().as_secs_f64();
        parts.render += s.timings.render;
        parts.losses += s.timings.losses;
        parts.backward += s.timings.backward;
        parts.update += s.timings.update;
        parts.structure += s.timings.structure;
        bar.set_position(s.iteration as u64 + 1);
        bar.set_prefix(format!("stage {}", s.stage));
        bar.set_message(format!(
            "rgb {:.4} geo {:.4} topo {:.2} scale {:.2e} | {} G | {:.1} it/s",
            s.losses.rgb,
            s.losses.geo,
            s.losses.topo,
            s.losses.scale,
            s.gaussians,
            (s.iteration + 1) as f64 / t1.elapsed().as_secs_f64()
        ));
        last = Some(s);
    }
    bar.finish_and_clear();
    let t_train = t1.elapsed().as_secs_f64();
    let after = metrics::evaluate(&mut t, &ds)?;
    anyhow::ensure!(
        t.all_finite(),
        "training produced a NaN or infinite parameter"
    );
    ply_out::write_gaussians_ply(&a.out.join("gaussians.ply"), t.gaussians(), t.plane_ids())?;
    t.save(&a.out.join("checkpoint.bin"))
        .context("writing the checkpoint")?;
    let losses = last.map(|s| s.losses).unwrap_or_default();
    let report = json!({
        "dataset": ds.name,
        "iterations": a.iters,
        "settings": config,
        "seconds": { "init": t_init, "train": t_train, "stage1": stage_seconds[0],
                     "stage2": stage_seconds[1], "assemble": 0.0, "step_parts": parts },
        "iterations_per_second": a.iters as f64 / t_train.max(1e-9),
        "final_losses": { "rgb": losses.rgb, "scale": losses.scale, "geo": losses.geo,
                          "topo": losses.topo },
        "gaussians": t.gaussians().len(),
        "psnr_heldout_db": after.psnr_heldout_db,
        "metrics": { "before": before, "after": after },
        "adjacencies": t.adjacency_stats(),
        "planes": t.planes(),
    });
    io::write_json_atomic(&a.out.join("report.json"), &report)?;
    println!(
        "{}: {} iterations in {:.1} s ({:.2} it/s), {} Gaussians",
        ds.name,
        a.iters,
        t_train,
        a.iters as f64 / t_train.max(1e-9),
        t.gaussians().len()
    );
    println!(
        "step time: render {:.1} s, losses {:.1} s, backward {:.1} s, update {:.1} s, structure {:.1} s",
        parts.render, parts.losses, parts.backward, parts.update, parts.structure
    );
    let f = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.4}"));
    println!(
        "held-out PSNR {} dB (start {})",
        f(after.psnr_heldout_db),
        f(before.psnr_heldout_db)
    );
    println!(
        "depth error: render {} m, planes {} m (init planes {} m)",
        f(after.render_depth_error_m),
        f(after.plane_depth_error_m),
        f(before.plane_depth_error_m)
    );
    println!(
        "plane error: {} deg / {} m (init {} deg / {} m)",
        f(after.plane_angle_error_deg),
        f(after.plane_offset_error_m),
        f(before.plane_angle_error_deg),
        f(before.plane_offset_error_m)
    );
    println!(
        "mean mu on {} ground-truth edge adjacencies: {} px (init {} px)",
        after.gt_edge_adjacencies,
        f(after.topo_mu_gt_edges_px),
        f(before.topo_mu_gt_edges_px)
    );
    println!("wrote {}", a.out.display());
    Ok(())
}
