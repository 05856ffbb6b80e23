//! `topogs bench [SCENES...]`: synthesize each scene, initialize, assemble and evaluate, and
//! print the paper's Table 1 and Table 2 with seconds per stage. Until the optimizer reaches
//! the paper's quality in reasonable time here, the row is "init": the initial planes assembled.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;

use crate::assemble::{self, Decisions};
use crate::eval::{self, report, EvalParams};
use crate::init::{self, InitParams, PlaneParams};
use crate::scene::synthetic::{self, SceneSpec};

/// Benchmark the pipeline on synthetic scenes against their exact ground truth: synthesize,
/// initialize, assemble, evaluate; print Table 1 (geometry, planar, segmentation) and Table 2
/// (topology F-scores) of the paper, and the seconds each stage took.
///
/// Examples:
///   topogs bench                                  (the three built-in scenes)
///   topogs bench assets/scenes/l_room.json
#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Scene specs (.json) or built-in names (demo_room, l_room, cluttered); default: all three.
    pub scenes: Vec<String>,
    /// Write every scene's metrics here as JSON.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    let names: Vec<String> = if args.scenes.is_empty() {
        SceneSpec::builtin_names()
            .into_iter()
            .map(String::from)
            .collect()
    } else {
        args.scenes.clone()
    };
    let mut table1 = vec![report::table1_header()];
    let mut table2 = Vec::new();
    let mut timings = Vec::new();
    let mut all = serde_json::Map::new();
    for name in &names {
        let spec = match SceneSpec::builtin(name) {
            Some(s) if !std::path::Path::new(name).exists() => s,
            _ => SceneSpec::load(std::path::Path::new(name))?,
        };
        let bar = crate::progress::spinner(&format!("{}: synthesizing", spec.name));
        let t = Instant::now();
        let dataset = synthetic::generate(&spec)?;
        let t_synth = t.elapsed().as_secs_f64();
        bar.set_message(format!("{}: initializing", spec.name));
        let t = Instant::now();
        let init = init::run(&dataset, &InitParams::default(), &|_| {})?;
        let t_init = t.elapsed().as_secs_f64();
        bar.set_message(format!("{}: assembling", spec.name));
        let t = Instant::now();
        let planes: Vec<PlaneParams> = init
            .planes
            .iter()
            .map(|p| PlaneParams {
                normal: p.normal,
                d: p.d,
            })
            .collect();
        let cameras: Vec<_> = dataset.views.iter().map(|v| v.camera).collect();
        let assembly = assemble::assemble(
            &planes,
            &init,
            &cameras,
            &Decisions::new(),
            &Default::default(),
        )?;
        let t_asm = t.elapsed().as_secs_f64();
        bar.set_message(format!("{}: evaluating", spec.name));
        let gt = dataset
            .gt
            .as_ref()
            .context("synthetic scenes carry ground truth")?;
        let (m, et) = eval::evaluate_ground_truth(&assembly.model, gt, &EvalParams::default())?;
        bar.finish_and_clear();
        let label = format!("{} / init", spec.name);
        table1.push(report::table1_row(&label, &m));
        if table2.is_empty() {
            table2.push(report::table2_header(&m));
        }
        table2.push(report::table2_row(&label, &m));
        timings.push(format!(
            "{:<12} synth {t_synth:>6.2} s   init {t_init:>6.2} s   train -   assemble {t_asm:>6.2} s   eval {:>6.2} s",
            spec.name, et.total
        ));
        all.insert(
            spec.name.clone(),
            serde_json::to_value(&m).expect("plain data"),
        );
    }
    println!("Table 1 (CD, Acc, Comp in cm; F-score at 5 cm in %; planar top-20 in cm)");
    for l in &table1 {
        println!("{l}");
    }
    println!("\nTable 2 (topology F-scores)");
    for l in &table2 {
        println!("{l}");
    }
    println!("\nSeconds per stage (\"init\" rows: the initial planes assembled; the optimizer is not run)");
    for l in &timings {
        println!("{l}");
    }
    if let Some(out) = &args.out {
        crate::io::write_json_atomic(out, &serde_json::Value::Object(all))
            .with_context(|| format!("writing {}", out.display()))?;
    }
    Ok(())
}
