//! `topogs reconstruct DATASET --out DIR`: initialization, joint optimization, structural
//! assembly of the trained planes and export: gaussians.ply, checkpoint.bin, init.json,
//! report.json, model.json/.glb/.obj, assembly.json, init_full.json (for `topogs assemble`) and,
//! where the dataset has ground truth, scores.json.
//! The sequence itself is the library's `pipeline`; this file is its flags and its printing
//! (`bench` shares the progress bar of `train`).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use serde_json::json;

use crate::init::{InitParams, InitResult};
use crate::io;
use crate::observe::{MergeParams, Observe};
use crate::pipeline::{self, Structure, TrainRun};
use crate::scene::Dataset;
use crate::train::memory::{self, mib};
use crate::train::{metrics, ply_out, Device, TrainConfig, Trainer};

/// Reconstruct a dataset: planar initialization, then plane-anchored Gaussians optimized with
/// L_rgb, L_scale, L_geo and (stage 2) L_topo.
///
/// Examples:
///   topogs reconstruct demo --out out/demo
///   topogs reconstruct data/l_room --out out/l_room --iters 3000 --no-topo
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct ReconstructArgs {
    /// Dataset folder (transforms.json, sparse/0 or 3DMatch / 7-Scenes, with depth priors),
    /// `demo` or another built-in scene, or `random:SEED` (a generated room).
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
    /// The structure the trained planes are assembled from: `trained` re-observes the
    /// adjacencies, corners and extents from what the trained Gaussians render (duplicate
    /// planes merged first, each merge printed); `init` keeps initialization's.
    #[arg(long, value_enum, default_value_t = Observe::Trained)]
    pub observe: Observe,
    /// The boundaries L_topo fits the planes' lines to in stage 2: `trained` re-observes the
    /// adjacencies from what the model renders when stage 2 starts (as `--observe trained`
    /// does for assembly), `init` keeps initialization's B_ij.
    #[arg(long, value_enum, default_value_t = TOPO_OBSERVE_DEFAULT)]
    pub topo_observe: Observe,
    #[command(flatten)]
    pub merge: MergeArgs,
    #[command(flatten)]
    pub keyframes: super::keyframe_args::KeyframeArgs,
    /// Hold every K-th view out of training for evaluation (0: train on all).
    #[arg(long, default_value_t = 8)]
    pub holdout: usize,
    /// Depth that L_geo and the metrics use: `centre` (each splat's centre depth, gsplat's
    /// expected depth) or `plane` (where the pixel's ray meets each splat's plane, PGSR's
    /// unbiased depth).
    #[arg(long, value_enum, default_value_t = DepthArg::Plane)]
    pub depth: DepthArg,
    /// Grid stride (pixels) of free Gaussians, which start from the depth prior on pixels no
    /// plane holds and belong to no plane; 0: none. Without it: 4 px when the planes cover
    /// less than 95% of the pixels with depth (real rooms' clutter), else none.
    #[arg(long)]
    pub free_stride: Option<u32>,
    /// L_rgb only on the pixels the initialization labelled with a plane.
    #[arg(long)]
    pub rgb_planes_only: bool,
    /// Wait between the stages of each step and print where the time went (ms per step per
    /// stage, and GPU timestamps of the rasterizer's stages where the adapter has them).
    /// Slower: off, a step waits only where it needs data back.
    #[arg(long)]
    pub profile: bool,
    /// Where training runs: `cpu` (the native CPU rasterizer and losses), `gpu` (wgpu compute
    /// kernels on whatever adapter opens) or `auto` (the GPU on a real GPU, the CPU where the
    /// only adapter is a CPU one such as lavapipe, or where none opens).
    #[arg(long, value_enum, default_value_t = DeviceArg::Auto)]
    pub device: DeviceArg,
    /// Also learn a 6-DoF correction of each training view's pose from the photometric
    /// gradient, from half way through the run (after initialization's planar refinement;
    /// CPU backend). The corrected cameras are what assembly, the metrics and
    /// `init_full.json` use; the dataset's files keep the originals. Where `gt/cameras.json`
    /// exists the pose error before and after is printed. Off by default: on the test rooms
    /// and SUN3D it moved the poses by millimetres and the held-out PSNR by 0.0-0.3 dB.
    #[arg(long)]
    pub pose_refine: bool,
    /// JSON file with TrainConfig fields to override after the flags above (rates, weights,
    /// schedule; `report.json`'s "settings" lists them all). Unknown fields are an error.
    #[arg(long)]
    pub train_params: Option<PathBuf>,
}

/// `config` with the fields of the JSON object in `path` put over it.
pub(super) fn override_config(
    config: &TrainConfig,
    path: &std::path::Path,
) -> anyhow::Result<TrainConfig> {
    let over: serde_json::Value = io::read_json(path)?;
    let serde_json::Value::Object(over) = over else {
        anyhow::bail!(
            "{}: expected a JSON object of TrainConfig fields",
            path.display()
        );
    };
    let mut merged = serde_json::to_value(config)?;
    let fields = merged.as_object_mut().expect("TrainConfig is a struct");
    for (k, v) in over {
        anyhow::ensure!(
            fields.contains_key(&k),
            "{}: {k:?} is not a training setting (report.json's \"settings\" lists them)",
            path.display()
        );
        fields.insert(k, v);
    }
    serde_json::from_value(merged)
        .with_context(|| format!("{}: a setting has the wrong type", path.display()))
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum DeviceArg {
    Auto,
    Cpu,
    Gpu,
}

impl From<DeviceArg> for Device {
    fn from(d: DeviceArg) -> Device {
        match d {
            DeviceArg::Auto => Device::Auto,
            DeviceArg::Cpu => Device::Cpu,
            DeviceArg::Gpu => Device::Gpu,
        }
    }
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum DepthArg {
    Centre,
    Plane,
}

/// How the re-observed structure merges duplicates of one surface (`observe::merge`).
#[derive(clap::Args, Debug, Clone)]
pub struct MergeArgs {
    /// Keep every trained plane: merge no duplicates when re-observing the structure.
    #[arg(long)]
    pub no_merge: bool,
    /// Two planes further apart than this (degrees) are never one surface. Under 10 degrees
    /// initialization and assembly do not call a meeting an edge, so no edge is lost.
    #[arg(long, default_value_t = MergeParams::default().max_angle_deg, value_name = "DEG")]
    pub merge_max_angle: f64,
    /// The median depth step where two planes' renders meet, as a share of the depth, must be
    /// under this for them to merge (0.015: 4.5 cm at 3 m, under a box's or a door frame's
    /// step).
    #[arg(long, default_value_t = MergeParams::default().max_gap_rel, value_name = "SHARE")]
    pub merge_max_step: f64,
    /// Shared boundary pixels (over all views) two planes' renders need before the depth
    /// test is believed.
    #[arg(long, default_value_t = MergeParams::default().min_boundary_px, value_name = "PX")]
    pub merge_min_boundary: usize,
    /// Two planes that one view segmented as two regions whose own planes (fitted to that
    /// view's depth) lie further apart than this many times their fit residual, at both
    /// regions' centres, are two surfaces and never merge (a door ajar, a shelf a few degrees
    /// off a table); 0 lets the depth step decide alone.
    #[arg(long, default_value_t = MergeParams::default().seen_apart_rms, value_name = "K")]
    pub merge_seen_apart: f64,
}

impl MergeArgs {
    pub fn params(&self) -> anyhow::Result<MergeParams> {
        anyhow::ensure!(
            self.merge_max_angle.is_finite() && (0.0..=90.0).contains(&self.merge_max_angle),
            "--merge-max-angle {} is not an angle from 0 to 90 degrees",
            self.merge_max_angle
        );
        anyhow::ensure!(
            self.merge_max_step.is_finite() && (0.0..1.0).contains(&self.merge_max_step),
            "--merge-max-step {} is not a share of the depth from 0 to 1 (0.015 is 1.5%)",
            self.merge_max_step
        );
        anyhow::ensure!(
            self.merge_seen_apart.is_finite() && self.merge_seen_apart >= 0.0,
            "--merge-seen-apart {} is not a number of residuals (0 or more)",
            self.merge_seen_apart
        );
        Ok(MergeParams {
            enabled: !self.no_merge,
            max_angle_deg: self.merge_max_angle,
            max_gap_rel: self.merge_max_step,
            min_boundary_px: self.merge_min_boundary,
            seen_apart_rms: self.merge_seen_apart,
        })
    }
}

/// What L_topo fits to in stage 2 unless `--topo-observe` says otherwise.
pub(super) const TOPO_OBSERVE_DEFAULT: Observe = pipeline::TOPO_OBSERVE_DEFAULT;

/// The structure settings of a run: the flags' observation modes and merging, the default
/// fuse rule.
pub(super) fn structure(observe: Observe, topo_observe: Observe, merge: MergeParams) -> Structure {
    Structure {
        observe,
        topo_observe,
        merge,
        ..Default::default()
    }
}

/// Trains `t` to the end of its schedule (`pipeline::train`) with a progress bar (stage,
/// losses, Gaussians, it/s) on a terminal and plain log lines off one.
pub(super) fn train(
    t: Trainer,
    ds: &Dataset,
    init: &InitResult,
    structure: &Structure,
    label: &str,
) -> anyhow::Result<TrainRun> {
    let iters = t.config().iters as u64;
    let progress = crate::progress::bar(iters, label);
    let bar = progress.bar();
    bar.set_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg}")
            .expect("static template")
            .progress_chars("=> "),
    );
    let log = crate::progress::LogLines::detect(iters);
    let mut on_step = |_: &Trainer, p: pipeline::TrainProgress| {
        let s = p.step;
        bar.set_position(s.iteration as u64 + 1);
        bar.set_prefix(format!("{label} stage {}", s.stage));
        bar.set_message(format!(
            "rgb {:.4} geo {:.4} topo {:.2} scale {:.2e} | {} G | {:.1} it/s",
            s.losses.rgb,
            s.losses.geo,
            s.losses.topo,
            s.losses.scale,
            s.gaussians,
            (s.iteration + 1) as f64 / p.elapsed.max(1e-9)
        ));
        // The bar is hidden off a terminal; a log still hears where the run is, with the
        // resident memory (step 500 too: the leak check compares it with the end).
        let done = s.iteration as u64 + 1;
        if log.due(done) || (log.enabled() && done == 500) {
            log.line(&format!(
                "{label}: stage {} rgb {:.4} geo {:.4} topo {:.2} | {} G | {} MiB resident | {}",
                s.stage,
                s.losses.rgb,
                s.losses.geo,
                s.losses.topo,
                s.gaussians,
                mib(memory::process_memory().0),
                log.counts(done, " it/s"),
            ));
        }
    };
    let run = pipeline::train(t, ds, init, structure, &mut on_step);
    bar.finish_and_clear();
    Ok(run?)
}

/// The training views' pose error against `truth` before training (the cameras `ds` holds,
/// initialization's refinement applied) and after it, as medians.
fn training_pose_errors(ds: &Dataset, t: &Trainer, truth: &[crate::scene::Camera]) -> String {
    let before: Vec<_> = ds.views.iter().map(|v| v.camera).collect();
    let e = crate::init::report::gt_report::compare_poses(
        &before,
        &t.cameras(),
        truth,
        t.train_views().iter().copied(),
    );
    format!(
        "ground truth: pose error of the {} training views (median): {:.3} deg / {:.1} mm \
         before training, {:.3} deg / {:.1} mm after",
        e.views,
        e.median_rotation_deg_before,
        1000.0 * e.median_translation_m_before,
        e.median_rotation_deg_after,
        1000.0 * e.median_translation_m_after
    )
}

/// The file `write_scores` writes: the model's metrics against the ground truth.
pub(super) const SCORES_FILE: &str = "scores.json";

/// `model` scored against `gt` (the observed part and all of it, as `bench`'s tables) into
/// scores.json, for `batch-report` to gather, and Table 2's row against the observed truth
/// printed.
fn write_scores(
    model: &crate::model::StructuredModel,
    gt: &crate::scene::GroundTruth,
    out: &std::path::Path,
) -> anyhow::Result<()> {
    use crate::eval::{self, report, EvalParams, Truth};
    let mut scores = serde_json::Map::new();
    for truth in [Truth::Observed, Truth::All] {
        let (m, _) = eval::evaluate_ground_truth(model, gt, truth, &EvalParams::default())
            .context("scoring the model against the ground truth")?;
        if truth == Truth::Observed {
            println!(
                "ground truth, observed part:\n{}\n{}",
                report::table2_header(&m),
                report::table2_row("model", &m)
            );
        }
        scores.insert(truth.name().to_string(), serde_json::to_value(&m)?);
    }
    io::write_json_atomic(&out.join(SCORES_FILE), &serde_json::Value::Object(scores))?;
    Ok(())
}

pub fn run(a: ReconstructArgs) -> anyhow::Result<()> {
    let merge = a.merge.params()?;
    let t0 = Instant::now();
    let mut ds = Dataset::open(&a.dataset)?;
    let keyframes = a.keyframes.apply(&mut ds)?;
    io::create_dir_all(&a.out)?;
    let bar = crate::progress::spinner(&format!("initializing {}", ds.name));
    let init = pipeline::initialize(&mut ds, &InitParams::default(), &|_| {})?;
    bar.finish_and_clear();
    io::write_json_atomic(&a.out.join("init.json"), &init.summary())?;
    let t_init = t0.elapsed().as_secs_f64();
    let quality = crate::init::report::quality::measure(&init, &ds);
    println!(
        "init: {} planes, {} adjacencies; {quality}",
        init.planes.len(),
        init.adjacencies.len()
    );
    let mut config = TrainConfig {
        iters: a.iters,
        seed: a.seed,
        topo: !a.no_topo,
        geo: !a.no_geo,
        holdout: a.holdout,
        plane_depth: a.depth == DepthArg::Plane,
        rgb_plane_pixels_only: a.rgb_planes_only,
        device: a.device.into(),
        pose_refine: a.pose_refine,
        ..Default::default()
    };
    if let Some(stride) = a.free_stride {
        // Asked for: whatever the planes cover.
        config.anchor.free_stride_px = stride;
        config.anchor.free_below_coverage = 2.0;
    }
    if let Some(path) = &a.train_params {
        config = override_config(&config, path)?;
    }
    let structure = structure(a.observe, a.topo_observe, merge);
    let mut t = pipeline::trainer(&ds, &init, config.clone())?;
    println!(
        "training on {} (--device {})",
        t.backend_description(),
        config.device.name()
    );
    t.set_profiling(a.profile);
    let free_start = t.plane_ids().iter().filter(|&&p| p < 0).count();
    let planes_start = t.planes().to_vec();
    let before = metrics::evaluate(&mut t, &ds)?;
    let TrainRun {
        trainer: mut t,
        stage_seconds,
        parts,
        last,
        seconds: t_train,
    } = train(t, &ds, &init, &structure, "training")?;
    let after = metrics::evaluate(&mut t, &ds)?;
    let poses = t.pose_report();
    if let Some(report) = &poses {
        println!("{report}");
        if let Some(truth) = ds.gt.as_ref().and_then(|g| g.cameras.as_ref()) {
            println!("{}", training_pose_errors(&ds, &t, truth));
        }
    }
    // Assembly and the saved state see the cameras training ended with.
    for (view, camera) in ds.views.iter_mut().zip(t.cameras()) {
        view.camera = camera;
    }
    let motion = t.plane_motion(&planes_start);
    let free_end = t.plane_ids().iter().filter(|&&p| p < 0).count();
    ply_out::write_gaussians_ply(&a.out.join("gaussians.ply"), t.gaussians(), t.plane_ids())?;
    t.save(&a.out.join("checkpoint.bin"))
        .context("writing the checkpoint")?;
    let t2 = Instant::now();
    let (asm, state) = pipeline::assemble_trained(&t, &ds, &init, &structure)?;
    if let Some(r) = &state.trained {
        for m in &r.merges {
            println!("{m}");
        }
        println!(
            "re-observed structure: {}",
            crate::observe::fuse::summary(&r.evidence)
        );
    }
    state.save(&a.out)?;
    io::write_json_atomic(&a.out.join("assembly.json"), &super::assemble::report(&asm))?;
    crate::export::export_all(&asm.model, &a.out)?;
    let t_asm = t2.elapsed().as_secs_f64();
    if let Some(gt) = &ds.gt {
        write_scores(&asm.model, gt, &a.out)?;
    }
    let losses = last.map(|s| s.losses).unwrap_or_default();
    let report = json!({
        "dataset": ds.name,
        "keyframes": keyframes,
        "views": ds.views.len(),
        "iterations": a.iters,
        "settings": config,
        "seconds": { "init": t_init, "train": t_train, "stage1": stage_seconds[0],
                     "stage2": stage_seconds[1], "assemble": t_asm, "step_parts": parts },
        "iterations_per_second": a.iters as f64 / t_train.max(1e-9),
        "backend": t.backend_kind(),
        "backend_detail": t.backend_description(),
        "final_losses": { "rgb": losses.rgb, "scale": losses.scale, "geo": losses.geo,
                          "topo": losses.topo },
        "gaussians": t.gaussians().len(),
        "free_gaussians": { "start": free_start, "end": free_end },
        "init_quality": quality,
        "psnr_heldout_db": after.psnr_heldout_db,
        "psnr_heldout_plane_db": after.psnr_heldout_plane_db,
        "heldout_plane_share": after.heldout_plane_share,
        "plane_motion": motion,
        "model": { "planes": asm.model.planes.len(), "edges": asm.model.edges.len(),
                   "vertices": asm.model.vertices.len(),
                   "adjacencies_kept": asm.adjacencies.iter().filter(|r| r.kept).count() },
        "reobserved": state.trained.as_ref().map(|r| json!({
            "merges": r.merges.len(),
            "init_evidence": crate::observe::fuse::counts(&r.evidence),
        })),
        "metrics": { "before": before, "after": after },
        "adjacencies": t.adjacency_stats(),
        "poses": poses,
        "planes": t.planes(),
    });
    io::write_json_atomic(&a.out.join("report.json"), &report)?;
    println!(
        "{}: {} iterations in {:.1} s ({:.2} it/s), {} Gaussians ({free_end} free; {free_start} \
         at the start)",
        ds.name,
        a.iters,
        t_train,
        a.iters as f64 / t_train.max(1e-9),
        t.gaussians().len()
    );
    println!(
        "step time: render {:.1} s, losses {:.1} s, backward {:.1} s, update {:.1} s, structure \
         {:.1} s{}",
        parts.render,
        parts.losses,
        parts.backward,
        parts.update,
        parts.structure,
        if a.profile {
            ""
        } else {
            " (without --profile a stage's GPU work may be counted in a later stage)"
        }
    );
    if a.profile {
        let per = |s: f64| 1e3 * s / a.iters.max(1) as f64;
        println!(
            "profile, ms per step: render {:.1}, losses {:.1}, backward {:.1}, update {:.1}, \
             structure {:.1}",
            per(parts.render),
            per(parts.losses),
            per(parts.backward),
            per(parts.update),
            per(parts.structure)
        );
        let adapter = t.backend_description();
        match t.stage_times()? {
            Some(g) => println!(
                "GPU timestamps of the last step ({adapter}): projection {:.1} ms, sorts {:.1} \
                 ms, compositing {:.1} ms, backward {:.1} ms",
                g.projection, g.sort, g.forward, g.backward
            ),
            None => println!("GPU timestamps: none on {adapter}"),
        }
    }
    let mem = t.memory();
    println!(
        "memory: peak resident {} MiB, resident now {} MiB, GPU buffers {} MiB in {} buffers \
         (0 where the backend does not count)",
        mib(mem.peak_resident),
        mib(mem.resident),
        mem.gpu_buffer_bytes / (1024 * 1024),
        mem.gpu_buffers
    );
    let f = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{x:.4}"));
    let pct = |v: Option<f64>| v.map_or("-".to_string(), |x| format!("{:.0}%", 100.0 * x));
    println!(
        "held-out PSNR {} dB on all pixels, {} dB on plane pixels (start {} / {}); planes \
         cover {} of the held-out pixels",
        f(after.psnr_heldout_db),
        f(after.psnr_heldout_plane_db),
        f(before.psnr_heldout_db),
        f(before.psnr_heldout_plane_db),
        pct(after.heldout_plane_share)
    );
    println!(
        "planes moved: normals {:.2} deg mean ({:.2} max), offsets at their Gaussians {:.2} cm \
         mean ({:.2} max) over {} planes",
        motion.mean_turn_deg,
        motion.max_turn_deg,
        100.0 * motion.mean_shift_m,
        100.0 * motion.max_shift_m,
        motion.planes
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
        "mean mu on {} ground-truth edge adjacencies: {} px (init {} px; the ground-truth \
         planes give {} px on the same boundary pixels)",
        after.gt_edge_adjacencies,
        f(after.topo_mu_gt_edges_px),
        f(before.topo_mu_gt_edges_px),
        f(after.topo_mu_gt_planes_px)
    );
    super::assemble::print_summary(&asm, ds.gt.as_ref().map(|g| &g.model));
    println!(
        "wrote {} (gaussians.ply, checkpoint.bin, report.json, model.json/.glb/.obj; \
         `topogs assemble {0}` re-assembles with decisions)",
        a.out.display()
    );
    Ok(())
}
