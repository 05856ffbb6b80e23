//! `topogs render --ply G.ply (--camera CAM.json | --dataset D --view K) --out IMG.png`:
//! renders a 3DGS PLY from one camera (a camera file, or a dataset's view) with the GPU
//! rasterizer, optionally saving the float images as .npy.

use std::path::{Path, PathBuf};

use crate::gpu::{GpuContext, GpuOptions};
use crate::io;
use crate::scene::{Camera, Intrinsics};
use crate::splat::{ply, GaussianBuffers, Rasterizer, RenderOptions};
use anyhow::{bail, Context};
use glam::DMat4;

/// Render Gaussians (standard 3DGS PLY) from a camera into a PNG (and float .npy images).
///
/// Examples:
///   topogs render --ply out/gaussians.ply --dataset demo --view 3 --out view3.png
///   topogs render --ply g.ply --camera cam.json --out g.png --depth-npy g_depth.npy
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct RenderArgs {
    /// Gaussians in the standard 3DGS PLY layout (ascii or binary little-endian).
    #[arg(long)]
    pub ply: PathBuf,
    /// Camera JSON: {"width","height","fx","fy","cx","cy","world_to_camera": 4x4 row-major},
    /// OpenCV axes (x right, y down, z forward).
    #[arg(long, required_unless_present = "dataset", conflicts_with = "dataset")]
    pub camera: Option<PathBuf>,
    /// Instead of --camera: render from a view of this dataset (folder, scene spec or `demo`).
    #[arg(long, requires = "view")]
    pub dataset: Option<String>,
    /// The view of --dataset, by index (0-based, as `topogs info` counts).
    #[arg(long, requires = "dataset")]
    pub view: Option<usize>,
    /// Output PNG (RGB, 8-bit).
    #[arg(long)]
    pub out: PathBuf,
    /// Also write the RGB image as float32 HxWx3 .npy.
    #[arg(long)]
    pub rgb_npy: Option<PathBuf>,
    /// Also write the expected depth (camera z) as float32 HxWx1 .npy.
    #[arg(long)]
    pub depth_npy: Option<PathBuf>,
    /// Also write the world normals as float32 HxWx3 .npy.
    #[arg(long)]
    pub normal_npy: Option<PathBuf>,
    /// Also write the alpha as float32 HxWx1 .npy.
    #[arg(long)]
    pub alpha_npy: Option<PathBuf>,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraJson {
    width: u32,
    height: u32,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    world_to_camera: Vec<Vec<f64>>,
}

/// Reads and checks a camera file; every problem names the file.
pub fn read_camera(path: &Path) -> anyhow::Result<Camera> {
    let c: CameraJson = io::read_json(path)?;
    let m = &c.world_to_camera;
    if m.len() != 4 || m.iter().any(|r| r.len() != 4) {
        bail!(
            "{}: world_to_camera must be a 4x4 matrix (4 rows of 4 numbers)",
            path.display()
        );
    }
    if c.width == 0 || c.height == 0 {
        bail!("{}: width and height must be positive", path.display());
    }
    if (m[3][0], m[3][1], m[3][2], m[3][3]) != (0.0, 0.0, 0.0, 1.0) {
        bail!(
            "{}: the last row of world_to_camera must be [0, 0, 0, 1]",
            path.display()
        );
    }
    let rows: [[f64; 4]; 4] = std::array::from_fn(|i| std::array::from_fn(|j| m[i][j]));
    let k = Intrinsics {
        width: c.width,
        height: c.height,
        fx: c.fx,
        fy: c.fy,
        cx: c.cx,
        cy: c.cy,
    };
    let cam = Camera::new(k, DMat4::from_cols_array_2d(&rows).transpose());
    cam.validate()
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Ok(cam)
}

pub fn run(a: RenderArgs) -> anyhow::Result<()> {
    let cam = match (&a.camera, &a.dataset, a.view) {
        (Some(c), _, _) => read_camera(c)?,
        (None, Some(d), Some(v)) => {
            let ds = crate::scene::Dataset::open(d)?;
            match ds.views.get(v) {
                Some(view) => view.camera,
                None => bail!(
                    "{d}: no view {v} (the dataset has {} views, 0 to {})",
                    ds.views.len(),
                    ds.views.len().saturating_sub(1)
                ),
            }
        }
        _ => bail!("give --camera CAM.json, or --dataset D with --view K"),
    };
    let loaded = ply::read_ply(&a.ply)?;
    if loaded.culled > 0 {
        eprintln!(
            "{}: skipped {} NaN or degenerate Gaussians",
            a.ply.display(),
            loaded.culled
        );
    }
    let g = loaded.gaussians;
    let ctx = GpuContext::headless(GpuOptions::default())?;
    // The largest of the Gaussians' buffers (SH, or the quaternions at degree 0) must fit
    // before the upload, which cannot report a buffer the device refuses.
    let per_gaussian = (4 * 3 * crate::splat::sh_coeffs(g.sh_degree)).max(16) as u64;
    ctx.fits(
        &format!("{} Gaussians", g.len()),
        per_gaussian * g.len() as u64,
    )?;
    let mut raster = Rasterizer::new(&ctx);
    let buf = GaussianBuffers::upload(&ctx, &g);
    let opts = RenderOptions {
        sh_degree: g.sh_degree,
        ..Default::default()
    };
    let img = raster.forward(&buf, &cam, &opts)?.read(&ctx)?;
    let (w, h) = (img.width as usize, img.height as usize);
    let rgb8: Vec<u8> = img
        .rgb
        .iter()
        .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
        .collect();
    io::write_rgb8_png(&a.out, img.width, img.height, &rgb8)
        .with_context(|| "writing the image")?;
    for (path, data, c) in [
        (&a.rgb_npy, &img.rgb, 3),
        (&a.depth_npy, &img.depth, 1),
        (&a.normal_npy, &img.normal, 3),
        (&a.alpha_npy, &img.alpha, 1),
    ] {
        if let Some(p) = path {
            io::write_npy_f32(p, &[h, w, c], data)?;
        }
    }
    println!(
        "rendered {} Gaussians at {}x{} on {} -> {}",
        g.len(),
        w,
        h,
        ctx.adapter_info.name,
        a.out.display()
    );
    Ok(())
}
