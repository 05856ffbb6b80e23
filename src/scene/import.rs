//! Converting RGB-D layouts that `Dataset::load` does not read in place (TUM RGB-D, ScanNet's
//! export) into a transforms.json dataset: `images/<name>.png`, `depth/<name>.png` (16-bit
//! millimetres), `transforms.json` naming both. This module owns the writing and the frame
//! selection (stride, maximum); `tum` and `scannet` own parsing their layouts into a `Source`.
//! Frames stream through one at a time per worker, so a sequence of thousands of frames never
//! sits in memory.

#![cfg_attr(not(test), warn(clippy::unwrap_used, clippy::indexing_slicing))]

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use super::nerfstudio::{self, Entry};
use super::{invalid, priors, Camera, SceneError};
use crate::io;

/// One frame to import, as a source layout describes it.
#[derive(Clone, Debug)]
pub struct SourceFrame {
    /// Output file stem.
    pub name: String,
    pub colour: PathBuf,
    pub depth: PathBuf,
    /// Metres per unit of the source's 16-bit depth PNG (TUM 1/5000, ScanNet 1/1000).
    pub depth_scale: f64,
    /// OpenCV world-to-camera at the output size; a colour image of another size is resized.
    pub camera: Camera,
}

/// What a source layout parser found: the frames to write and what the user should hear.
#[derive(Clone, Debug, Default)]
pub struct Source {
    pub frames: Vec<SourceFrame>,
    pub notes: Vec<String>,
}

/// Which of a source's frames to import: every `stride`-th, then at most `max_frames`.
#[derive(Clone, Copy, Debug)]
pub struct Selection {
    pub stride: usize,
    pub max_frames: Option<usize>,
}

impl Default for Selection {
    fn default() -> Self {
        Selection {
            stride: 1,
            max_frames: None,
        }
    }
}

impl Selection {
    pub fn apply<T>(&self, items: Vec<T>) -> Vec<T> {
        items
            .into_iter()
            .step_by(self.stride.max(1))
            .take(self.max_frames.unwrap_or(usize::MAX))
            .collect()
    }
}

/// Writes `source` as a dataset folder at `out` that `Dataset::load` reads back, calling
/// `on_frame` after each frame (for a progress bar). `transforms.json` is written last, so an
/// import that fails part way leaves a folder that does not load as a dataset, not a short one.
pub fn write(source: &Source, out: &Path, on_frame: &(dyn Fn() + Sync)) -> Result<(), SceneError> {
    if source.frames.is_empty() {
        return Err(invalid(out, "nothing to import: no frame was selected"));
    }
    io::create_dir_all(&out.join("images"))?;
    io::create_dir_all(&out.join("depth"))?;
    source.frames.par_iter().try_for_each(|f| {
        write_frame(f, out)?;
        on_frame();
        Ok::<(), SceneError>(())
    })?;
    let entries: Vec<Entry> = source
        .frames
        .iter()
        .map(|f| Entry {
            name: &f.name,
            camera: f.camera,
            depth: true,
        })
        .collect();
    nerfstudio::write_entries(&out.join("transforms.json"), &entries)
}

fn write_frame(f: &SourceFrame, out: &Path) -> Result<(), SceneError> {
    let k = f.camera.intrinsics;
    let size = (k.width, k.height);
    let mut rgb = io::read_rgb8(&f.colour)?;
    if rgb.dimensions() != size {
        // Triangle widens its support with the scale, so a 2x reduction averages, not aliases.
        rgb = image::imageops::resize(&rgb, k.width, k.height, image::imageops::Triangle);
    }
    io::write_rgb8_png(
        &out.join("images").join(format!("{}.png", f.name)),
        k.width,
        k.height,
        rgb.as_raw(),
    )?;
    let metres = priors::read_depth(&f.depth, size, f.depth_scale)?;
    let mm: Vec<u16> = metres.iter().map(|&z| priors::depth_to_mm(z)).collect();
    io::write_gray16_png(
        &out.join("depth").join(format!("{}.png", f.name)),
        k.width,
        k.height,
        &mm,
    )?;
    Ok(())
}

/// Names in an input list file can be anything; keep the output stems to what file systems
/// and the dataset's stem matching take.
pub fn frame_name(index: usize) -> String {
    format!("frame-{index:06}")
}

#[cfg(test)]
#[path = "import_tests.rs"]
mod tests;
