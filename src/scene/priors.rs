//! Reading priors that sit next to the images, matched by file stem (DESIGN section 4):
//! `depth/` (16-bit PNG, millimetres unless the dataset gives its unit, 0 or 65535 = unknown;
//! or float32 `.npy` metres, 0 or NaN = unknown; 8-bit PNG refused), `normals/`
//! (float32 HxWx3 `.npy` or 8-bit PNG (n+1)/2, camera frame), `masks/` (16-bit PNG labels).
//! Each prior must match its image's size; a mismatch names the prior's file.

#![cfg_attr(not(test), warn(clippy::unwrap_used, clippy::indexing_slicing))]

use std::path::{Path, PathBuf};

use super::{invalid, SceneError};
use crate::io;

/// Explicit prior paths (nerfstudio's per-frame fields) take precedence over stem matching.
#[derive(Clone, Debug, Default)]
pub struct PriorPaths {
    pub depth: Option<PathBuf>,
    pub normals: Option<PathBuf>,
    pub mask: Option<PathBuf>,
}

fn by_stem(root: &Path, folder: &str, stem: &str, exts: &[&str]) -> Option<PathBuf> {
    exts.iter()
        .map(|e| root.join(folder).join(format!("{stem}.{e}")))
        .find(|p| p.is_file())
}

impl PriorPaths {
    pub fn find(root: &Path, stem: &str, explicit: PriorPaths) -> PriorPaths {
        PriorPaths {
            depth: explicit
                .depth
                .or_else(|| by_stem(root, "depth", stem, &["png", "npy"])),
            normals: explicit
                .normals
                .or_else(|| by_stem(root, "normals", stem, &["npy", "png"])),
            mask: explicit
                .mask
                .or_else(|| by_stem(root, "masks", stem, &["png"])),
        }
    }
}

fn is_npy(p: &Path) -> bool {
    p.extension().is_some_and(|e| e.eq_ignore_ascii_case("npy"))
}

fn check_size(
    path: &Path,
    what: &str,
    got: (usize, usize),
    want: (u32, u32),
) -> Result<(), SceneError> {
    if got != (want.0 as usize, want.1 as usize) {
        return Err(invalid(
            path,
            format!(
                "{what} is {}x{}, its image is {}x{}",
                got.0, got.1, want.0, want.1
            ),
        ));
    }
    Ok(())
}

/// Metres per unit of a 16-bit depth PNG when the dataset does not say: millimetres, the unit
/// of every RGB-D layout we read except TUM's (which the importer converts).
pub const DEFAULT_DEPTH_SCALE: f64 = 1e-3;

/// The 16-bit value that 7-Scenes and other Kinect tools write where the sensor saw nothing;
/// read as 65.535 m it would put a wall of points at the far end of every hole.
pub const DEPTH_NONE_U16: u16 = u16::MAX;

/// Depth in metres, 0 where unknown. `png_scale` is metres per unit of a 16-bit PNG (nerfstudio's
/// `depth_unit_scale_factor`); 0 and 65535 are unknown. `.npy` is metres, non-finite or
/// non-positive values unknown.
pub fn read_depth(path: &Path, size: (u32, u32), png_scale: f64) -> Result<Vec<f32>, SceneError> {
    if is_npy(path) {
        let a = io::read_npy_f32(path)?;
        let (h, w) = match a.shape[..] {
            [h, w] | [h, w, 1] => (h, w),
            _ => {
                return Err(invalid(
                    path,
                    format!("depth .npy must be HxW, has shape {:?}", a.shape),
                ))
            }
        };
        check_size(path, "depth map", (w, h), size)?;
        Ok(a.data
            .into_iter()
            .map(|v| if v.is_finite() && v > 0.0 { v } else { 0.0 })
            .collect())
    } else {
        let g = io::read_gray(path)?;
        if g.bits != 16 {
            return Err(invalid(
                path,
                "depth PNG is 8-bit, which holds 256 levels, not depth: write depth as a 16-bit \
                 grey PNG in millimetres (0 = no depth), e.g. numpy \
                 (depth_m * 1000).astype(np.uint16), or as a float32 .npy in metres",
            ));
        }
        check_size(
            path,
            "depth map",
            (g.width as usize, g.height as usize),
            size,
        )?;
        Ok(g.samples
            .into_iter()
            .map(|v| {
                if v == DEPTH_NONE_U16 {
                    0.0
                } else {
                    (v as f64 * png_scale) as f32
                }
            })
            .collect())
    }
}

/// Metres to the 16-bit millimetre PNG that `read_depth` reads back: unknown stays 0, and a
/// depth too far for 16 bits becomes unknown too, since clamping it would invent a surface.
pub fn depth_to_mm(z: f32) -> u16 {
    let mm = (z * 1000.0).round();
    if mm.is_finite() && mm > 0.0 && mm < DEPTH_NONE_U16 as f32 {
        mm as u16
    } else {
        0
    }
}

/// Unit camera-frame normals, zero where unknown.
pub fn read_normals(path: &Path, size: (u32, u32)) -> Result<Vec<[f32; 3]>, SceneError> {
    let raw: Vec<[f32; 3]> = if is_npy(path) {
        let a = io::read_npy_f32(path)?;
        let [h, w, 3] = a.shape[..] else {
            return Err(invalid(
                path,
                format!("normal .npy must be HxWx3, has shape {:?}", a.shape),
            ));
        };
        check_size(path, "normal map", (w, h), size)?;
        a.data
            .chunks_exact(3)
            .filter_map(|c| c.try_into().ok())
            .collect()
    } else {
        let img = io::read_rgb8(path)?;
        check_size(
            path,
            "normal map",
            (img.width() as usize, img.height() as usize),
            size,
        )?;
        img.pixels()
            .map(|p| {
                let f = |c: u8| c as f32 / 127.5 - 1.0;
                [f(p[0]), f(p[1]), f(p[2])]
            })
            .collect()
    };
    Ok(raw
        .into_iter()
        .map(|n| {
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            if len.is_finite() && len > 0.5 {
                [n[0] / len, n[1] / len, n[2] / len]
            } else {
                [0.0; 3]
            }
        })
        .collect())
}

pub fn read_mask(path: &Path, size: (u32, u32)) -> Result<Vec<u16>, SceneError> {
    let (w, h, v) = io::read_gray16(path)?;
    check_size(path, "mask", (w as usize, h as usize), size)?;
    Ok(v)
}

/// Writes priors in the layout `find` reads back.
pub fn write_view_priors(root: &Path, view: &super::View) -> Result<(), SceneError> {
    let (w, h) = (view.image.width(), view.image.height());
    if let Some(d) = &view.depth {
        io::create_dir_all(&root.join("depth"))?;
        // Millimetres in 16 bits: up to 65 m, which covers any indoor scene.
        let mm: Vec<u16> = d.iter().map(|&z| depth_to_mm(z)).collect();
        io::write_gray16_png(
            &root.join("depth").join(format!("{}.png", view.name)),
            w,
            h,
            &mm,
        )?;
    }
    if let Some(n) = &view.normals {
        io::create_dir_all(&root.join("normals"))?;
        let flat: Vec<f32> = n.iter().flatten().copied().collect();
        io::write_npy_f32(
            &root.join("normals").join(format!("{}.npy", view.name)),
            &[h as usize, w as usize, 3],
            &flat,
        )?;
    }
    if let Some(m) = &view.mask {
        io::create_dir_all(&root.join("masks"))?;
        io::write_gray16_png(
            &root.join("masks").join(format!("{}.png", view.name)),
            w,
            h,
            m,
        )?;
    }
    Ok(())
}
