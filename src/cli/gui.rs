//! `topogs gui [PATH]` (also `topogs` alone) opens the desktop app; `topogs screenshot`
//! renders the same app headless and writes a PNG.

use std::path::PathBuf;

use anyhow::Context;

/// Open the desktop app on a dataset folder (any layout), a saved project, a scene spec or the
/// demo room.
///
/// Examples:
///   topogs                          (the demo room)
///   topogs gui data/l_room
///   topogs gui data/sun3d_studyroom  (3DMatch / 7-Scenes: frame-*.color/.depth/.pose)
///   topogs gui demo --train --iters 600 --frame-stats --orbit
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct GuiArgs {
    /// Dataset folder of any layout (nerfstudio, COLMAP, 3DMatch / 7-Scenes), a saved project
    /// folder, a scene spec .json, a built-in scene (`demo`, the default), or `random:SEED`.
    pub path: Option<String>,
    /// Start optimizing as soon as the dataset is open (as if Start were pressed).
    #[arg(long)]
    pub train: bool,
    /// Iterations of the optimization (default 6000; every schedule count follows it).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub iters: Option<u32>,
    /// Print the frame times of the window (mean, p95, max) and the training speed to stderr
    /// every 5 s.
    #[arg(long)]
    pub frame_stats: bool,
    /// Turn the viewport a little every frame, as if a user dragged it, so that every frame
    /// renders the splats (with --frame-stats: the frame times a user interacting sees).
    #[arg(long)]
    pub orbit: bool,
    /// GPU time per chunk of the trainer's tile passes, in ms, so that frames do not wait
    /// behind a whole pass on the shared device (0: whole passes, fastest training).
    #[arg(long, value_name = "MS", default_value_t = 25)]
    pub gpu_slice_ms: u64,
    /// Share of the time training takes while the view moves (0.1-1; 1: it never yields to
    /// the viewport). Also in the Optimize panel's settings.
    #[arg(long, value_name = "SHARE", default_value_t = crate::app::training::DEFAULT_TRAIN_SHARE)]
    pub train_share: f32,
    /// Time a viewport render may take, in ms, before its resolution drops while the view
    /// moves or training runs (the CPU rasterizer; the image sharpens once the view settles).
    #[arg(long, value_name = "MS", default_value_t = 22)]
    pub render_budget_ms: u64,
    /// Where the optimization runs: `auto` (the native CPU rasterizer where the only adapter
    /// is a CPU one such as lavapipe, else the GPU), `cpu` or `gpu`. The viewport always
    /// draws with wgpu.
    #[arg(long, value_enum, default_value_t = super::reconstruct::DeviceArg::Auto)]
    pub device: super::reconstruct::DeviceArg,
}

impl Default for GuiArgs {
    /// What `topogs` alone means: the demo room, with the flags' defaults.
    fn default() -> Self {
        use clap::Parser;
        #[derive(clap::Parser)]
        struct Only {
            #[command(flatten)]
            gui: GuiArgs,
        }
        Only::parse_from(["topogs"]).gui
    }
}

impl GuiArgs {
    /// What the window opens and with which options: `run` passes them to the window, and
    /// the UI tests to `app::build_app`, so both start the app the same way.
    pub fn window(&self) -> (String, crate::app::WindowOptions) {
        let opts = crate::app::WindowOptions {
            train: self.train,
            iters: self.iters,
            frame_stats: self.frame_stats,
            orbit: self.orbit,
            time_slice: Some(std::time::Duration::from_millis(self.gpu_slice_ms)),
            train_share: self.train_share,
            render_budget: std::time::Duration::from_millis(self.render_budget_ms),
            device: self.device.into(),
        };
        (self.path.clone().unwrap_or_else(|| "demo".into()), opts)
    }
}

pub fn run(args: GuiArgs) -> anyhow::Result<()> {
    let (source, opts) = args.window();
    crate::app::run_window(source, opts).map_err(anyhow::Error::msg)
}

/// Render the app with no window (the real app through the wgpu renderer) and write a PNG.
///
/// Examples:
///   topogs screenshot --out shot.png
///   topogs screenshot data/l_room --view 3 --select 2,5 --size 1600x900 --out l_room.png
///   topogs screenshot --iters 20 --out trained.png
///   topogs screenshot --measure-frames 20 --out training.png
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct ScreenshotArgs {
    /// Dataset folder of any layout, a saved project folder, a scene spec .json, a built-in
    /// scene (`demo`, the default), or `random:SEED`.
    pub path: Option<String>,
    /// Output PNG.
    #[arg(long)]
    pub out: PathBuf,
    /// View shown in the inspector (and the viewport snapped to it).
    #[arg(long)]
    pub view: Option<usize>,
    /// Select the adjacency of these two planes, e.g. `--select 0,3`.
    #[arg(long, value_parser = parse_pair)]
    pub select: Option<(usize, usize)>,
    /// Window size in points, e.g. 1400x860.
    #[arg(long, default_value = "1400x860", value_parser = parse_size)]
    pub size: (f32, f32),
    /// Optimize for N iterations (the whole schedule: stage 2 from 2N/3) before the picture.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub iters: Option<u32>,
    /// Instead: start training and for this many seconds render frames as fast as the app
    /// does, then print the UI thread's frame times (mean, p95, max) and the training speed.
    /// With --iters, the run's schedule length.
    #[arg(long, value_name = "SECONDS")]
    pub measure_frames: Option<f64>,
    /// Press "Fit view" before the picture (after --view): the viewport frames what the views
    /// see, turning about its middle.
    #[arg(long)]
    pub fit: bool,
    /// Press "Assemble" before the picture (after --iters): the viewport draws the model's
    /// edges and vertices, the Gaps panel lists what assembly left open.
    #[arg(long)]
    pub assemble: bool,
    /// With --assemble: turn the measure tool on, record the room summary (floor area,
    /// ceiling height, wall lengths and areas) and measure the model's longest edge, so that
    /// the picture shows the Measure panel and the distance drawn in the viewport.
    #[arg(long, requires = "assemble")]
    pub measure: bool,
}

fn parse_pair(s: &str) -> Result<(usize, usize), String> {
    let (a, b) = s.split_once(',').ok_or("expected two plane ids as I,J")?;
    Ok((
        a.trim().parse().map_err(|_| "bad plane id")?,
        b.trim().parse().map_err(|_| "bad plane id")?,
    ))
}

fn parse_size(s: &str) -> Result<(f32, f32), String> {
    let (w, h) = s
        .split_once('x')
        .ok_or("expected WIDTHxHEIGHT, e.g. 1400x860")?;
    let (w, h): (f32, f32) = (
        w.parse().map_err(|_| "bad width")?,
        h.parse().map_err(|_| "bad height")?,
    );
    if !(200.0..=8000.0).contains(&w) || !(200.0..=8000.0).contains(&h) {
        return Err("sizes must be between 200 and 8000".into());
    }
    Ok((w, h))
}

pub fn screenshot(args: ScreenshotArgs) -> anyhow::Result<()> {
    let source = args.path.unwrap_or_else(|| "demo".into());
    let opts = crate::app::screenshot::ShotOptions {
        size: args.size,
        view: args.view,
        select: args.select,
        iters: args.iters,
        fit: args.fit,
        assemble: args.assemble,
        measure: args.measure,
    };
    let image = if let Some(secs) = args.measure_frames {
        anyhow::ensure!(
            secs > 0.0 && secs.is_finite(),
            "--measure-frames takes a positive number of seconds"
        );
        let bar = crate::progress::spinner(&format!("measuring frames on {source} for {secs} s"));
        let (r, image) = crate::app::screenshot::measure_frames(&source, &opts, secs)
            .map_err(anyhow::Error::msg)?;
        bar.finish_and_clear();
        let ms = |(mean, p95, max): (f64, f64, f64)| {
            format!("mean {mean:.1} / p95 {p95:.1} / max {max:.1} ms")
        };
        println!("{} Gaussians", r.gaussians);
        println!(
            "before training, whole frames (UI + render + read-back), still camera: {}",
            ms(r.idle_frame_ms)
        );
        println!(
            "before training, whole frames, orbiting camera: {}",
            ms(r.idle_orbit_frame_ms)
        );
        println!(
            "training, frames back to back: {} frames in {:.1} s, {:.2} it/s",
            r.frames, r.seconds, r.iterations_per_second
        );
        println!("  UI thread (building the UI): {}", ms(r.ui_ms));
        println!("  whole frames: {}", ms(r.frame_ms));
        println!(
            "  render + read-back, frames with a new snapshot: {}",
            ms(r.render_new_snapshot_ms)
        );
        println!(
            "  render + read-back, other frames: {}",
            ms(r.render_other_ms)
        );
        println!(
            "training, a frame per trainer event: {} frames, {:.2} it/s",
            r.event_frames, r.iterations_per_second_events
        );
        println!("  whole frames: {}", ms(r.event_frame_ms));
        image
    } else {
        let bar = crate::progress::spinner(&format!("rendering the app on {source}"));
        let image = crate::app::screenshot::render(&source, &opts).map_err(anyhow::Error::msg)?;
        bar.finish_and_clear();
        image
    };
    let (w, h) = image.dimensions();
    crate::io::write_rgba8_png(&args.out, w, h, image.as_raw())
        .with_context(|| format!("writing {}", args.out.display()))?;
    println!("wrote {} ({w}x{h})", args.out.display());
    Ok(())
}
