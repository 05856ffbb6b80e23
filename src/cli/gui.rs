//! `topogs gui [PATH]` (also `topogs` alone) opens the desktop app; `topogs screenshot`
//! renders the same app headless and writes a PNG.

use std::path::PathBuf;

use anyhow::Context;

/// Open the desktop app on a dataset folder, a scene spec or the demo room.
///
/// Examples:
///   topogs                   (the demo room)
///   topogs gui data/l_room
#[derive(clap::Args, Debug)]
pub struct GuiArgs {
    /// Dataset folder, scene spec .json, or `demo` (the default).
    pub path: Option<String>,
}

pub fn run(args: GuiArgs) -> anyhow::Result<()> {
    crate::app::run_window(args.path.unwrap_or_else(|| "demo".into())).map_err(anyhow::Error::msg)
}

/// Render the app with no window (the real app through the wgpu renderer) and write a PNG.
///
/// Examples:
///   topogs screenshot --out shot.png
///   topogs screenshot data/l_room --view 3 --select 2,5 --size 1600x900 --out l_room.png
#[derive(clap::Args, Debug)]
pub struct ScreenshotArgs {
    /// Dataset folder, scene spec .json, or `demo` (the default).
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
    };
    let bar = crate::progress::spinner(&format!("rendering the app on {source}"));
    let image = crate::app::screenshot::render(&source, &opts).map_err(anyhow::Error::msg)?;
    bar.finish_and_clear();
    let (w, h) = image.dimensions();
    crate::io::write_rgba8_png(&args.out, w, h, image.as_raw())
        .with_context(|| format!("writing {}", args.out.display()))?;
    println!("wrote {} ({w}x{h})", args.out.display());
    Ok(())
}
