//! The command line: argument definitions (clap derive) and one file per subcommand. Commands
//! call the library and turn its errors into one-line messages (`anyhow` lives here, at the
//! edge); no pipeline logic lives in this module.

mod assemble;
mod batch;
mod batch_report;
mod bench;
mod bench_baseline;
mod bench_cpu;
mod bench_population;
mod bench_seeds;
mod bench_speed;
mod eval;
mod gui;
mod import;
mod info;
mod init;
mod keyframe_args;
mod reconstruct;
mod render;
mod synth;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// TopoGS Studio: reconstruct a connected planar model (planes, edges, corners) of an indoor
/// scene from posed photos.
///
/// DATASET arguments take a folder (nerfstudio transforms.json, COLMAP sparse/0, or the 3DMatch /
/// 7-Scenes frame-XXXXXX.color.png/.depth.png/.pose.txt layout, with optional depth/, normals/
/// and masks/ priors), a scene spec .json (generated in memory), or the word `demo` for the
/// built-in demo room. `topogs import` converts TUM RGB-D and ScanNet into such a folder.
///
/// With no command, opens the desktop app on the demo room.
///
/// A first session:
///   topogs synth demo --out data/demo        (a synthetic room with ground truth)
///   topogs reconstruct data/demo --out out   (init, optimization, assembly, export; long)
///   topogs eval out/model.json data/demo/gt  (scores against the ground truth)
///   topogs gui data/demo                     (the app: optimize live, accept / reject, export)
///   topogs batch rooms.txt --out runs        (many scenes, as one shard of a cluster's job)
///
/// Environment (training on the CPU, `--device cpu`):
///   RAYON_NUM_THREADS=N   threads (default: one per core)
///   TOPOGS_LANES=4|8|16   narrows the pixel loops' lanes (default: the widest the CPU runs,
///                         16 with AVX-512, 8 with AVX2 and FMA, else 4); results agree to
///                         rounding
#[derive(Parser, Debug)]
#[command(
    name = "topogs",
    version,
    propagate_version = true,
    // A later flag wins over an earlier one: `batch` puts a manifest line's options after the
    // batch's own.
    args_override_self = true,
    verbatim_doc_comment
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Option<Command>,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    Gui(gui::GuiArgs),
    Screenshot(gui::ScreenshotArgs),
    Synth(synth::SynthArgs),
    Info(info::InfoArgs),
    Import(import::ImportArgs),
    Init(init::InitArgs),
    Reconstruct(reconstruct::ReconstructArgs),
    Assemble(assemble::AssembleArgs),
    Render(render::RenderArgs),
    Eval(eval::EvalArgs),
    Bench(bench::BenchArgs),
    Batch(batch::BatchArgs),
    BatchReport(batch_report::BatchReportArgs),
}

pub fn main() -> ExitCode {
    let cli = Cli::parse();
    quiet_wayland_probe();
    let result = match cli.command {
        None => gui::run(gui::GuiArgs::default()),
        Some(Command::Gui(a)) => gui::run(a),
        Some(Command::Screenshot(a)) => gui::screenshot(a),
        Some(Command::Synth(a)) => synth::run(a),
        Some(Command::Info(a)) => info::run(a),
        Some(Command::Import(a)) => import::run(a),
        Some(Command::Init(a)) => init::run(a),
        Some(Command::Render(a)) => render::run(a),
        Some(Command::Eval(a)) => eval::run(a),
        Some(Command::Bench(a)) => bench::run(a),
        Some(Command::Batch(a)) => batch::run(a),
        Some(Command::BatchReport(a)) => batch_report::run(a),
        Some(Command::Assemble(a)) => assemble::run(a),
        Some(Command::Reconstruct(a)) => reconstruct::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the chain of causes joined, as the user needs to see which file failed.
            eprintln!("error: {}", chain(&e));
            ExitCode::FAILURE
        }
    }
}

/// Mesa's Vulkan drivers probe Wayland when wgpu opens an instance, and libwayland prints
/// `error: XDG_RUNTIME_DIR is invalid or not set in the environment.` (twice) when that
/// variable is missing, as on a headless server, although nothing here needs a Wayland
/// display. Without a Wayland session (no `WAYLAND_DISPLAY`), pointing the variable at the
/// temporary folder only silences that probe; with one, the environment is left alone.
fn quiet_wayland_probe() {
    if std::env::var_os("WAYLAND_DISPLAY").is_some() {
        return;
    }
    let valid =
        std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| std::path::Path::new(&d).is_absolute());
    if !valid {
        // Called first thing in main, before any thread exists that could read the
        // environment concurrently.
        std::env::set_var("XDG_RUNTIME_DIR", std::env::temp_dir());
    }
}

fn chain(e: &anyhow::Error) -> String {
    let mut parts: Vec<String> = Vec::new();
    for cause in e.chain() {
        let s = cause.to_string();
        if !parts.iter().any(|p| p.contains(&s)) {
            parts.push(s);
        }
    }
    parts.join(": ")
}
