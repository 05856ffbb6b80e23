//! `topogs bench [SCENES...] [--iters N] [--ablate]`: synthesize each scene, initialize,
//! reconstruct, assemble and evaluate, and print the paper's Table 1 and Table 2 with seconds
//! per stage, each table twice: against the observed truth (what the views see) and against
//! all of it. Rows per scene: "init" (the initial planes assembled), "ours" (trained with
//! every loss) and with `--ablate` "w/o Topo" and "w/o Geom", all from the same seed; with
//! `--gap-closing-rows` and `--fuse-rows`, each training also assembled another way.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;

use crate::assemble::{self, Decisions};
use crate::eval::{self, report, EvalParams, Metrics, Truth};
use crate::init::{self, InitParams};
use crate::model::geometry::Plane;
use crate::scene::synthetic::{self, SceneSpec};
use crate::train::TrainConfig;

/// Benchmark the pipeline on synthetic scenes against their exact ground truth: synthesize,
/// initialize, reconstruct (--iters), assemble, evaluate; print Table 1 (geometry, planar, segmentation) and Table 2
/// (topology F-scores) of the paper, against the observed truth (what the views see) and
/// against all of it, and the seconds each stage took.
///
/// Examples:
///   topogs bench                                  (demo_room, l_room, cluttered, mono_room; 6000 iterations)
///   topogs bench demo_room --iters 1500 --ablate  (adds the "w/o Topo" and "w/o Geom" rows)
///   topogs bench assets/scenes/l_room.json --iters 0   (initial planes only, seconds)
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct BenchArgs {
    /// Scene specs (.json) or built-in names (demo_room, l_room, cluttered, sensor_room,
    /// tracked_room, mono_room); default: demo_room, l_room, cluttered, mono_room.
    pub scenes: Vec<String>,
    /// Write every scene's metrics here as JSON: {scene: {row: {"observed": metrics, "all":
    /// metrics}}}.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Training iterations per reconstruction (the paper: 6000); 0 evaluates the initial
    /// planes only.
    #[arg(long, default_value_t = 6000)]
    pub iters: u32,
    /// Also train without L_topo and without L_geo (the paper's ablation rows).
    #[arg(long)]
    pub ablate: bool,
    /// Also train without L_topo only (the "w/o Topo" row without "w/o Geom"): the
    /// comparison the paper's order is about, at two thirds of --ablate's time.
    #[arg(long, conflicts_with = "ablate")]
    pub ablate_topo: bool,
    /// The training seed (the view order and the densification draws).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Train every row once per seed, --seed, --seed + 1, ... (rows "ours s0", "ours s1",
    /// ...), and print each score's mean and range over the seeds and "ours" against every
    /// other row seed by seed: one training's scores move with its seed by as much as the
    /// ablation rows differ, so a single run cannot rank them.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=50))]
    pub seeds: u32,
    /// Also score every row's planes assembled without gap closing (rows "... no gc"), to
    /// see what closing the unobserved corners changes.
    #[arg(long)]
    pub gap_closing_rows: bool,
    /// Also score every trained row re-observed with a part of the rule that keeps
    /// initialization's evidence left out, from the same training: rows "... no restore"
    /// (a plane the renders lost keeps no region of initialization's pixels), "... no
    /// prefer" (the renders' boundary pixels kept where initialization saw the pair too),
    /// "... neither", and "... render only" (no evidence kept: the renders' structure alone).
    #[arg(long)]
    pub fuse_rows: bool,
    /// The structure the trained rows are assembled from (as `reconstruct --observe`): what
    /// the trained Gaussians render, or initialization's labels.
    #[arg(long, value_enum, default_value_t = crate::observe::Observe::Trained)]
    pub observe: crate::observe::Observe,
    /// The boundaries L_topo fits the planes' lines to in stage 2 (as `reconstruct
    /// --topo-observe`).
    #[arg(long, value_enum, default_value_t = super::reconstruct::TOPO_OBSERVE_DEFAULT)]
    pub topo_observe: crate::observe::Observe,
    #[command(flatten)]
    pub merge: super::reconstruct::MergeArgs,
    /// JSON file with TrainConfig fields for every trained row (as `reconstruct
    /// --train-params`); each row still sets its own losses, and --iters, --seed and
    /// --device win over the file.
    #[arg(long)]
    pub train_params: Option<PathBuf>,
    /// Where training runs (as `reconstruct --device`); with `--speed`, `auto` measures both
    /// backends and `cpu` or `gpu` only that one.
    #[arg(long, value_enum, default_value_t = super::reconstruct::DeviceArg::Auto)]
    pub device: super::reconstruct::DeviceArg,
    #[command(flatten)]
    pub speed: super::bench_speed::SpeedArgs,
}

/// The bench's two truths, in the order their tables print.
const TRUTHS: [Truth; 2] = [Truth::Observed, Truth::All];

/// A row's name: its variant, and its training seed where the bench trains several.
fn row_name(variant: &str, seed: Option<u64>, seeds: usize) -> String {
    match seed {
        Some(s) if seeds > 1 => format!("{variant} s{s}"),
        _ => variant.to_string(),
    }
}

/// How the tables name a truth.
fn describe(truth: Truth) -> &'static str {
    match truth {
        Truth::Observed => "observed truth: what the views see",
        Truth::All => "all of the truth",
    }
}

/// Table 1 and Table 2 of one truth, a row per scene and variant.
#[derive(Default)]
struct Tables {
    table1: Vec<String>,
    table2: Vec<String>,
    table3: Vec<String>,
}

impl Tables {
    fn push(&mut self, label: &str, m: &Metrics) {
        if self.table1.is_empty() {
            self.table1.push(report::table1_header());
            self.table2.push(report::table2_header(m));
            self.table3.push(report::table3_header());
        }
        self.table1.push(report::table1_row(label, m));
        self.table2.push(report::table2_row(label, m));
        self.table3.push(report::table3_row(label, m));
    }

    fn print(&self, truth: Truth) {
        let which = describe(truth);
        println!(
            "Table 1, {which} (CD, Acc, Comp in cm; F-score at 5 cm in %; planar top-20 in cm)"
        );
        for l in &self.table1 {
            println!("{l}");
        }
        println!("\nTable 2, {which} (topology F-scores)");
        for l in &self.table2 {
            println!("{l}");
        }
        println!(
            "\nTable 3, {which} (plane counts; the matched planes' mean angle in degrees and \
             offset where the plane is, in cm)"
        );
        for l in &self.table3 {
            println!("{l}");
        }
        println!();
    }
}

/// `--fuse-rows`' re-observations of one training: (row suffix, the rule).
fn fuse_variants(
    base: &crate::observe::FuseParams,
) -> Vec<(&'static str, crate::observe::FuseParams)> {
    let with = |restore_lost, prefer_init, enabled| crate::observe::FuseParams {
        restore_lost,
        prefer_init,
        enabled,
        ..base.clone()
    };
    vec![
        ("no restore", with(false, base.prefer_init, true)),
        ("no prefer", with(base.restore_lost, false, true)),
        ("neither", with(false, false, true)),
        (
            "render only",
            with(base.restore_lost, base.prefer_init, false),
        ),
    ]
}

/// The reconstructions a bench trains per scene: (row label, L_topo, L_geo).
fn variants(args: &BenchArgs) -> Vec<(&'static str, bool, bool)> {
    let mut v = Vec::new();
    if args.iters > 0 {
        v.push(("ours", true, true));
        if args.ablate || args.ablate_topo {
            v.push(("w/o Topo", false, true));
        }
        if args.ablate {
            v.push(("w/o Geom", true, false));
        }
    }
    v
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    if args.speed.speed {
        return super::bench_speed::run(&args.speed, &args.scenes, args.device.into());
    }
    let names: Vec<String> = if args.scenes.is_empty() {
        SceneSpec::bench_default_names()
            .into_iter()
            .map(String::from)
            .collect()
    } else {
        super::bench_population::expand(&args.scenes)?
    };
    anyhow::ensure!(
        !args.fuse_rows || args.observe == crate::observe::Observe::Trained,
        "--fuse-rows varies how the renders are re-observed: it needs --observe trained"
    );
    let structure =
        super::reconstruct::structure(args.observe, args.topo_observe, args.merge.params()?);
    let base = match &args.train_params {
        Some(path) => super::reconstruct::override_config(&TrainConfig::default(), path)?,
        None => TrainConfig::default(),
    };
    let mut tables: [Tables; 2] = Default::default();
    let mut by_seed: [super::bench_seeds::SeedTable; 2] = Default::default();
    let mut population: [super::bench_population::PopulationTable; 2] = Default::default();
    let seeds: Vec<u64> = (0..args.seeds as u64).map(|k| args.seed + k).collect();
    let mut notes = Vec::new();
    let mut timings = Vec::new();
    let mut merges = Vec::new();
    let mut all = serde_json::Map::new();
    for name in &names {
        let spec = SceneSpec::resolve(name)?;
        if let Some(summary) = synthetic::random_summary(&spec) {
            notes.push(format!("{}: {summary}", spec.name));
        }
        let bar = crate::progress::spinner(&format!("{}: synthesizing", spec.name));
        let t = Instant::now();
        let mut dataset = synthetic::generate(&spec)?;
        let t_synth = t.elapsed().as_secs_f64();
        bar.set_message(format!("{}: initializing", spec.name));
        let t = Instant::now();
        let init = crate::pipeline::initialize(&mut dataset, &InitParams::default(), &|_| {})?;
        let t_init = t.elapsed().as_secs_f64();
        bar.set_message(format!("{}: assembling", spec.name));
        let t = Instant::now();
        let planes: Vec<Plane> = init.plane_params();
        let cameras: Vec<_> = dataset.views.iter().map(|v| v.camera).collect();
        let assembly = assemble::assemble(
            &planes,
            &init,
            &cameras,
            &Decisions::new(),
            &Default::default(),
        )?;
        let t_asm = t.elapsed().as_secs_f64();
        bar.finish_and_clear();
        let gt = dataset
            .gt
            .as_ref()
            .context("synthetic scenes carry ground truth")?;
        notes.push(format!(
            "{}: {}",
            spec.name,
            eval::truth::choose(
                &gt.model,
                gt.mesh
                    .as_ref()
                    .context("synthetic scenes carry a GT mesh")?,
                gt.observed.as_ref(),
                Truth::Observed
            )
            .note
        ));
        let mut rows = serde_json::Map::new();
        let mut add_row = |variant: &str,
                           seed: Option<u64>,
                           model: &crate::model::StructuredModel,
                           clock: String| {
            let row = row_name(variant, seed, seeds.len());
            let label = format!("{} / {row}", spec.name);
            let mut by_truth = serde_json::Map::new();
            let mut eval_seconds = 0.0;
            for (((truth, tables), per_seed), rooms) in TRUTHS
                .iter()
                .zip(tables.iter_mut())
                .zip(by_seed.iter_mut())
                .zip(population.iter_mut())
            {
                let (m, et) =
                    eval::evaluate_ground_truth(model, gt, *truth, &EvalParams::default())?;
                tables.push(&label, &m);
                let header = report::table2_header(&m);
                per_seed.push(&header, &spec.name, variant, report::table2_values(&m));
                rooms.push(&header, &spec.name, &row, report::table2_values(&m));
                eval_seconds += et.total;
                by_truth.insert(
                    truth.name().to_string(),
                    serde_json::to_value(&m).expect("plain data"),
                );
            }
            timings.push(format!(
                "{label:<24} synth {t_synth:>6.2} s   init {t_init:>6.2} s   {clock}   eval {eval_seconds:>6.2} s"
            ));
            rows.insert(row, serde_json::Value::Object(by_truth));
            anyhow::Ok(())
        };
        add_row(
            "init",
            None,
            &assembly.model,
            format!("train        -          assemble {t_asm:>6.2} s"),
        )?;
        let open = |planes: &[Plane], structure: &init::InitResult| {
            let params = assemble::AssembleParams {
                gap_closing: false,
                ..Default::default()
            };
            assemble::assemble(planes, structure, &cameras, &Decisions::new(), &params)
        };
        if args.gap_closing_rows {
            add_row(
                "init no gc",
                None,
                &open(&planes, &init)?.model,
                String::new(),
            )?;
        }
        for (&seed, (row, topo, geo)) in seeds
            .iter()
            .flat_map(|s| variants(&args).into_iter().map(move |v| (s, v)))
        {
            let config = TrainConfig {
                iters: args.iters,
                seed,
                topo,
                geo,
                device: args.device.into(),
                ..base.clone()
            };
            let label = format!("{} / {}", spec.name, row_name(row, Some(seed), seeds.len()));
            let t = crate::pipeline::trainer(&dataset, &init, config)?;
            let run = super::reconstruct::train(t, &dataset, &init, &structure, &label)?;
            let t = Instant::now();
            let (asm, state) =
                crate::pipeline::assemble_trained(&run.trainer, &dataset, &init, &structure)?;
            if let Some(r) = &state.trained {
                merges.push(format!(
                    "{label}: {} planes merged; {}",
                    r.merges.len(),
                    crate::observe::fuse::summary(&r.evidence)
                ));
                merges.extend(r.merges.iter().map(|m| format!("  {m}")));
            }
            let t_asm = t.elapsed().as_secs_f64();
            add_row(
                row,
                Some(seed),
                &asm.model,
                format!(
                    "train {:>7.1} s (stage 1 {:.1} s, stage 2 {:.1} s, {:.2} it/s)   assemble {t_asm:>6.2} s",
                    run.seconds,
                    run.stage_seconds[0],
                    run.stage_seconds[1],
                    args.iters as f64 / run.seconds.max(1e-9)
                ),
            )?;
            if args.gap_closing_rows {
                let variant = format!("{row} no gc");
                let (structure, planes) = state.observed(args.observe);
                add_row(
                    &variant,
                    Some(seed),
                    &open(&planes, structure)?.model,
                    String::new(),
                )?;
            }
            if args.fuse_rows {
                for (suffix, fuse) in fuse_variants(&structure.fuse) {
                    let t = Instant::now();
                    let variant = crate::pipeline::Structure {
                        fuse,
                        ..structure.clone()
                    };
                    let (asm, _) =
                        crate::pipeline::assemble_trained(&run.trainer, &dataset, &init, &variant)?;
                    add_row(
                        &format!("{row} {suffix}"),
                        Some(seed),
                        &asm.model,
                        format!(
                            "re-observe and assemble {:>6.2} s",
                            t.elapsed().as_secs_f64()
                        ),
                    )?;
                }
            }
        }
        all.insert(spec.name.clone(), serde_json::Value::Object(rows));
    }
    for l in &notes {
        println!("{l}");
    }
    println!();
    for (truth, tables) in TRUTHS.iter().zip(&tables) {
        tables.print(*truth);
    }
    if seeds.len() > 1 && args.iters > 0 {
        for (truth, per_seed) in TRUTHS.iter().zip(&by_seed) {
            println!("{}", per_seed.render(describe(*truth), &seeds));
        }
    }
    if names.len() > 1 {
        for (truth, rooms) in TRUTHS.iter().zip(&population) {
            println!("{}", rooms.render(describe(*truth)));
        }
    }
    if !merges.is_empty() {
        println!("Duplicate planes merged after training (the evidence of each merge)");
        for l in &merges {
            println!("{l}");
        }
        println!();
    }
    println!("Seconds per stage (\"init\" rows: the initial planes assembled, no training)");
    for l in &timings {
        println!("{l}");
    }
    if let Some(out) = &args.out {
        crate::io::write_json_atomic(out, &serde_json::Value::Object(all))
            .with_context(|| format!("writing {}", out.display()))?;
    }
    Ok(())
}
