//! The 3DMatch / 7-Scenes layout: `frame-XXXXXX.color.png` (or `.jpg`), `.depth.png` (16-bit
//! millimetres, 0 or 65535 = no depth) and `.pose.txt` (4x4 camera-to-world, OpenCV axes) side
//! by side, with `camera-intrinsics.txt` (3x3 K), in one folder or in `seq-NN/` subfolders that
//! are concatenated in name order. This module owns finding those files and turning them into
//! frames; images and depth are read by `Dataset::load` like any other layout's.

#![cfg_attr(not(test), warn(clippy::unwrap_used, clippy::indexing_slicing))]

use std::path::{Path, PathBuf};

use super::dataset::{FrameRef, Frames};
use super::pose::{self, Corrections};
use super::priors::{PriorPaths, DEFAULT_DEPTH_SCALE};
use super::{invalid, Intrinsics, SceneError};
use crate::io::{self, IoError};

const COLOUR_SUFFIXES: [&str; 2] = [".color.png", ".color.jpg"];
const INTRINSICS_FILE: &str = "camera-intrinsics.txt";

/// 7-Scenes ships no intrinsics file; its page gives the Kinect's as fx = fy = 585 and the
/// principal point at the image centre, for 640x480 only.
const SEVEN_SCENES_DEFAULT: Intrinsics = Intrinsics {
    width: 640,
    height: 480,
    fx: 585.0,
    fy: 585.0,
    cx: 320.0,
    cy: 240.0,
};

/// One folder of frames and the prefix its views' names get (empty for a single folder).
struct Sequence {
    dir: PathBuf,
    prefix: String,
    /// (frame stem, colour image), sorted by stem.
    colour: Vec<(String, PathBuf)>,
}

/// Whether `root` holds this layout, directly or in `seq-*` subfolders.
pub fn is_layout(root: &Path) -> bool {
    sequences(root).is_ok_and(|s| !s.is_empty())
}

fn colour_frames(dir: &Path) -> Result<Vec<(String, PathBuf)>, IoError> {
    let entries = std::fs::read_dir(dir).map_err(|e| IoError::Os {
        path: io::show(dir),
        source: e,
    })?;
    let mut out: Vec<(String, PathBuf)> = entries
        .filter_map(Result::ok)
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let stem = COLOUR_SUFFIXES
                .iter()
                .find_map(|s| name.strip_suffix(s))?
                .to_string();
            Some((stem, e.path()))
        })
        .filter(|(_, p)| p.is_file())
        .collect();
    out.sort();
    // A frame stored both as .png and .jpg is one frame; the PNG (lossless) is kept.
    out.dedup_by(|b, a| a.0 == b.0);
    Ok(out)
}

fn sequences(root: &Path) -> Result<Vec<Sequence>, IoError> {
    let own = colour_frames(root)?;
    if !own.is_empty() {
        return Ok(vec![Sequence {
            dir: root.to_path_buf(),
            prefix: String::new(),
            colour: own,
        }]);
    }
    let mut dirs: Vec<(String, PathBuf)> = std::fs::read_dir(root)
        .map_err(|e| IoError::Os {
            path: io::show(root),
            source: e,
        })?
        .filter_map(Result::ok)
        .map(|e| (e.file_name().to_string_lossy().into_owned(), e.path()))
        .filter(|(n, p)| n.starts_with("seq") && p.is_dir())
        .collect();
    dirs.sort();
    let mut out = Vec::new();
    for (name, dir) in dirs {
        let colour = colour_frames(&dir)?;
        if !colour.is_empty() {
            out.push(Sequence {
                dir,
                prefix: safe_name(&name),
                colour,
            });
        }
    }
    Ok(out)
}

/// Folder names become part of output file names (overlays, labels): keep them to characters
/// every file system takes.
fn safe_name(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// A 3x3 K as pinhole intrinsics for images of `size`; skew and a projective last row are
/// refused, since the camera model has neither.
fn read_intrinsics(path: &Path, size: (u32, u32)) -> Result<Intrinsics, SceneError> {
    let k: [f64; 9] = pose::read_matrix(path, 3, 3)?;
    let fx = k[0];
    if k[1].abs() > 1e-9 * fx.abs() {
        return Err(invalid(
            path,
            format!("skew K[0][1] = {} is not supported", k[1]),
        ));
    }
    if [k[3], k[6], k[7]].iter().any(|v| *v != 0.0) || k[8] != 1.0 {
        return Err(invalid(
            path,
            "not a camera matrix: rows 2 and 3 must be 0 fy cy and 0 0 1",
        ));
    }
    let out = Intrinsics {
        width: size.0,
        height: size.1,
        fx,
        fy: k[4],
        cx: k[2],
        cy: k[5],
    };
    if ![out.fx, out.fy, out.cx, out.cy]
        .iter()
        .all(|v| v.is_finite())
        || out.fx <= 0.0
        || out.fy <= 0.0
    {
        return Err(invalid(
            path,
            "focal lengths must be positive and every entry finite",
        ));
    }
    Ok(out)
}

/// The sequence's intrinsics: its own file, else the root's, else the 7-Scenes default (noted).
fn sequence_intrinsics(
    root: &Path,
    seq: &Sequence,
    notes: &mut Vec<String>,
) -> Result<Intrinsics, SceneError> {
    let Some((_, first)) = seq.colour.first() else {
        return Err(invalid(&seq.dir, "the sequence has no colour frames"));
    };
    let size = io::image_size(first)?;
    for dir in [seq.dir.as_path(), root] {
        let p = dir.join(INTRINSICS_FILE);
        if p.is_file() {
            return read_intrinsics(&p, size);
        }
    }
    if size != (SEVEN_SCENES_DEFAULT.width, SEVEN_SCENES_DEFAULT.height) {
        return Err(invalid(
            &seq.dir,
            format!(
                "no {INTRINSICS_FILE} here or in the dataset folder, and the images are {}x{}: \
                 the 7-Scenes default (fx = fy = 585, cx = 320, cy = 240) is for 640x480 only; \
                 write the 3x3 K into {INTRINSICS_FILE}",
                size.0, size.1
            ),
        ));
    }
    let where_ = if seq.prefix.is_empty() {
        String::new()
    } else {
        format!(" for {}", seq.prefix)
    };
    notes.push(format!(
        "no {INTRINSICS_FILE}{where_}: assumed the 7-Scenes default fx = fy = 585, cx = 320, cy = 240"
    ));
    Ok(SEVEN_SCENES_DEFAULT)
}

/// The frames of a 3DMatch / 7-Scenes folder. Frames whose pose says tracking was lost are
/// skipped and named in a note; a pose file that does not parse is an error.
pub fn read(root: &Path) -> Result<Frames, SceneError> {
    let seqs = sequences(root)?;
    if seqs.is_empty() {
        return Err(invalid(
            root,
            "no frame-XXXXXX.color.png or .color.jpg here or in seq-*/ subfolders",
        ));
    }
    let mut notes = Vec::new();
    let mut frames = Vec::new();
    let mut corrections = Corrections::default();
    let mut skipped: Vec<String> = Vec::new();
    for seq in &seqs {
        let k = sequence_intrinsics(root, seq, &mut notes)?;
        for (stem, colour) in &seq.colour {
            let name = if seq.prefix.is_empty() {
                stem.clone()
            } else {
                format!("{}_{stem}", seq.prefix)
            };
            let pose_path = seq.dir.join(format!("{stem}.pose.txt"));
            if !pose_path.is_file() {
                return Err(invalid(
                    &pose_path,
                    format!(
                        "pose file is missing (its colour image {} exists)",
                        io::show(colour)
                    ),
                ));
            }
            let c2w = pose::mat4_from_rows(&pose::read_matrix(&pose_path, 4, 4)?);
            if pose::is_lost_tracking(&c2w) {
                skipped.push(name);
                continue;
            }
            let (camera, deviation) =
                pose::camera_from_c2w(k, c2w).map_err(|p| invalid(&pose_path, p))?;
            corrections.add(deviation);
            let depth = seq.dir.join(format!("{stem}.depth.png"));
            frames.push(FrameRef {
                name,
                image_path: colour.clone(),
                camera,
                priors: PriorPaths {
                    depth: depth.is_file().then_some(depth),
                    ..PriorPaths::default()
                },
                depth_scale: DEFAULT_DEPTH_SCALE,
            });
        }
    }
    if frames.is_empty() {
        return Err(invalid(
            root,
            format!(
                "every one of the {} frames has an invalid pose (lost tracking)",
                skipped.len()
            ),
        ));
    }
    if let Some(n) = pose::lost_tracking_note(&skipped) {
        notes.push(n);
    }
    notes.extend(corrections.note());
    Ok(Frames { frames, notes })
}

#[cfg(test)]
#[path = "threedmatch_tests.rs"]
mod tests;
