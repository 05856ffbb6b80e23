//! `topogs assemble STATE --out DIR [--decisions decisions.json]`: structural assembly and
//! export. STATE is a folder with `init_full.json` (see `assemble::state`), or a dataset
//! (`demo`, a folder) on which initialization runs first (`--exact` instead builds the exact
//! input from the dataset's ground truth). Writes model.json, model.glb, model.obj/.mtl,
//! assembly.json (per-adjacency verification, gaps) and init_full.json (to re-run with other
//! decisions without initializing again); prints counts against ground truth when it exists.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};

use crate::assemble::state::{AssembleState, STATE_FILE};
use crate::assemble::{assemble, testing, AssembleParams, Assembly, Decisions};
use crate::init::{self, InitParams};
use crate::model::StructuredModel;
use crate::observe::Observe;
use crate::scene::Dataset;

/// Assemble the connected planar model (vertices, edges, bounded planes) and export it.
///
/// Examples:
///   topogs assemble demo --out out/demo
///   topogs assemble out/demo --out out/demo2 --decisions decisions.json
///
/// decisions.json: {"decisions": [{"planes": [0, 3], "decision": "reject"}],
///                  "corners": [{"planes": [0, 3, 5], "decision": "reject"}]}
/// ("accept" | "reject" | "auto"; planes are global plane ids, see assembly.json;
/// "corners" decide on gap closing at an inferred corner, listed under "closings").
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct AssembleArgs {
    /// A folder with init_full.json, or a dataset (folder, scene spec, `demo`) to initialize.
    pub state: String,
    /// Output folder (created; files of the same name are replaced).
    #[arg(long)]
    pub out: PathBuf,
    /// Accept / reject / auto per plane pair.
    #[arg(long)]
    pub decisions: Option<PathBuf>,
    /// For a dataset with ground truth: assemble from the exact planes and observations.
    #[arg(long)]
    pub exact: bool,
    /// Leave every corner that no view observed open (the paper's behaviour); by default
    /// such corners are inferred where the planes' observed regions all reach them, marked
    /// "inferred" in model.json and listed with their evidence in assembly.json.
    #[arg(long)]
    pub no_gap_closing: bool,
    /// The structure to assemble from: `trained` (the default where the state has one, as
    /// `reconstruct` writes) takes the adjacencies, corners and extents from what the trained
    /// Gaussians render, with duplicate planes merged; `init` from initialization's labels
    /// with the trained planes.
    #[arg(long, value_enum, default_value_t = Observe::Trained)]
    pub observe: Observe,
}

struct Input {
    state: AssembleState,
    gt: Option<StructuredModel>,
}

fn load_input(args: &AssembleArgs) -> anyhow::Result<Input> {
    let folder = Path::new(&args.state);
    if folder.join(STATE_FILE).is_file() {
        if args.exact {
            bail!("--exact needs a dataset with ground truth, not a saved state");
        }
        return Ok(Input {
            state: AssembleState::load(folder)?,
            gt: None,
        });
    }
    let dataset = Dataset::open(&args.state).with_context(|| {
        format!(
            "{}: neither a folder with {STATE_FILE} nor a dataset",
            args.state
        )
    })?;
    let gt = dataset.gt.as_ref().map(|g| g.model.clone());
    let init = if args.exact {
        testing::exact_init(&dataset, &InitParams::default(), |_| true)
            .with_context(|| format!("{}: --exact needs ground truth (gt/)", args.state))?
    } else {
        let bar = crate::progress::spinner(&format!("initializing {}", dataset.name));
        let r = init::run(&dataset, &InitParams::default(), &|_| {})?;
        bar.finish_and_clear();
        r
    };
    let cameras = dataset
        .views
        .iter()
        .enumerate()
        .map(|(i, v)| init.camera(i, &v.camera))
        .collect();
    let planes = args.exact.then(|| testing::planes_of(gt.as_ref().unwrap()));
    Ok(Input {
        state: AssembleState {
            init,
            cameras,
            planes,
            trained: None,
        },
        gt,
    })
}

pub fn run(args: AssembleArgs) -> anyhow::Result<()> {
    let decisions = match &args.decisions {
        Some(p) => Decisions::load(p)?,
        None => Decisions::new(),
    };
    let t0 = Instant::now();
    let input = load_input(&args)?;
    let t_load = t0.elapsed().as_secs_f64();
    let s = &input.state;
    let t1 = Instant::now();
    let (structure, planes) = s.observed(args.observe);
    let from_state = Path::new(&args.state).join(STATE_FILE).is_file();
    if args.observe == Observe::Trained && s.trained.is_none() && from_state {
        println!(
            "{STATE_FILE} holds no trained structure (written before training, or by an older \
             version): assembling from initialization's observations"
        );
    }
    let asm = assemble(
        &planes,
        structure,
        &s.cameras,
        &decisions,
        &AssembleParams {
            gap_closing: !args.no_gap_closing,
            ..Default::default()
        },
    )
    .with_context(|| match &args.decisions {
        Some(p) => format!("assembling with {}", p.display()),
        None => "assembling".to_string(),
    })?;
    let t_asm = t1.elapsed().as_secs_f64();
    crate::io::create_dir_all(&args.out)?;
    s.save(&args.out)?;
    crate::io::write_json_atomic(&args.out.join("assembly.json"), &report(&asm))?;
    crate::export::export_all(&asm.model, &args.out)?;
    print_summary(&asm, input.gt.as_ref());
    println!(
        "loaded/initialized in {t_load:.2} s, assembled in {t_asm:.2} s, written to {}",
        args.out.display()
    );
    Ok(())
}

/// assembly.json: everything but the model (which is model.json).
pub(super) fn report(asm: &Assembly) -> serde_json::Value {
    serde_json::json!({
        "adjacencies": asm.adjacencies,
        "planes": asm.planes,
        "gaps": asm.gaps,
        "closings": asm.closings,
        "warnings": asm.warnings,
    })
}

pub(super) fn print_summary(asm: &Assembly, gt: Option<&StructuredModel>) {
    let m = &asm.model;
    let kept = asm.adjacencies.iter().filter(|a| a.kept).count();
    let bounded = (0..m.planes.len())
        .filter(|&i| m.plane_area(i) > 0.0)
        .count();
    let closed = asm.closings.iter().filter(|c| c.closed()).count();
    let inferred = m.vertices.iter().filter(|v| v.inferred).count();
    println!(
        "adjacencies {} observed, {kept} kept; model {} planes ({bounded} with polygons), {} \
         edges, {} vertices ({inferred} inferred); {} gaps left, {closed} closed of {} \
         candidates",
        asm.adjacencies.len(),
        m.planes.len(),
        m.edges.len(),
        m.vertices.len(),
        asm.gaps.len(),
        asm.closings.len()
    );
    if let Some(gt) = gt {
        println!(
            "ground truth {} planes, {} edges, {} vertices",
            gt.planes.len(),
            gt.edges.len(),
            gt.vertices.len()
        );
    }
    for w in &asm.warnings {
        println!("warning: {w}");
    }
}
