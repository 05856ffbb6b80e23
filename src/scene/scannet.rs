//! ScanNet's export layout (what its SensReader writes): `color/N.jpg`, `depth/N.png` (16-bit
//! millimetres), `pose/N.txt` (4x4 camera-to-world, OpenCV axes), `intrinsic/intrinsic_depth.txt`
//! and `intrinsic_color.txt` (4x4 K). This module owns turning it into an import `Source`.
//!
//! Colour (1296x968) and depth (640x480) come from two cameras. The export treats them as
//! registered: one pose per frame, and the colour image covers the same view as the depth. We
//! assume the same: the output camera is the depth camera (`intrinsic_depth`), the colour image
//! is resized to the depth's size, and how far the colour intrinsics scaled to that size are
//! from the depth's is reported in a note. Frames whose pose is `-inf` (lost tracking) are
//! skipped and named.

#![cfg_attr(not(test), warn(clippy::unwrap_used, clippy::indexing_slicing))]

use std::path::{Path, PathBuf};

use super::import::{Selection, Source, SourceFrame};
use super::pose::{self, Corrections};
use super::priors::DEFAULT_DEPTH_SCALE;
use super::{invalid, Intrinsics, SceneError};
use crate::io::{self, IoError};

/// fx, fy, cx, cy of a 4x4 (or 3x3 in the top-left) K file.
fn read_k(path: &Path) -> Result<[f64; 4], SceneError> {
    let m: [f64; 16] = pose::read_matrix(path, 4, 4)?;
    let k = [m[0], m[5], m[2], m[6]];
    if !k.iter().all(|v| v.is_finite()) || k[0] <= 0.0 || k[1] <= 0.0 {
        return Err(invalid(
            path,
            "focal lengths must be positive and every entry finite",
        ));
    }
    Ok(k)
}

/// Frame numbers of `color/*.jpg` (or `.png`), in numeric order (0, 1, ..., 10, not 0, 1, 10).
fn frame_numbers(dir: &Path) -> Result<Vec<(u64, PathBuf)>, SceneError> {
    let entries = std::fs::read_dir(dir).map_err(|e| IoError::Os {
        path: io::show(dir),
        source: e,
    })?;
    let mut out: Vec<(u64, PathBuf)> = entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| {
            p.extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("jpg") || e.eq_ignore_ascii_case("png"))
        })
        .filter_map(|p| {
            let n = p.file_stem()?.to_str()?.parse::<u64>().ok()?;
            Some((n, p))
        })
        .collect();
    out.sort();
    out.dedup_by_key(|e| e.0);
    Ok(out)
}

/// The frames of a ScanNet scene export folder.
pub fn read(src: &Path, selection: &Selection) -> Result<Source, SceneError> {
    let colour_dir = src.join("color");
    let all = frame_numbers(&colour_dir)?;
    if all.is_empty() {
        return Err(invalid(&colour_dir, "no N.jpg colour frames"));
    }
    let mut notes = Vec::new();
    let mut skipped = Vec::new();
    let mut valid = Vec::new();
    for (n, colour) in all {
        let pose_path = src.join("pose").join(format!("{n}.txt"));
        let c2w = pose::mat4_from_rows(&pose::read_matrix(&pose_path, 4, 4)?);
        if pose::is_lost_tracking(&c2w) {
            skipped.push(n.to_string());
            continue;
        }
        valid.push((n, colour, pose_path, c2w));
    }
    notes.extend(pose::lost_tracking_note(&skipped));
    let valid = selection.apply(valid);
    let Some(first) = valid.first() else {
        return Err(invalid(
            src,
            "no frame was selected: every pose is invalid (lost tracking) or the selection is empty",
        ));
    };
    let depth_of = |n: u64| src.join("depth").join(format!("{n}.png"));
    let (w, h) = io::image_size(&depth_of(first.0))?;
    let kd = read_k(&src.join("intrinsic").join("intrinsic_depth.txt"))?;
    let k = Intrinsics {
        width: w,
        height: h,
        fx: kd[0],
        fy: kd[1],
        cx: kd[2],
        cy: kd[3],
    };
    let (cw, ch) = io::image_size(&first.1)?;
    if (cw, ch) != (w, h) {
        let colour_k = src.join("intrinsic").join("intrinsic_color.txt");
        let gap = if colour_k.is_file() {
            let kc = read_k(&colour_k)?;
            let (sx, sy) = (w as f64 / cw as f64, h as f64 / ch as f64);
            let scaled = [kc[0] * sx, kc[1] * sy, kc[2] * sx, kc[3] * sy];
            let worst = scaled
                .iter()
                .zip(kd)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            format!("; the colour intrinsics scaled to it differ from the depth's by up to {worst:.1} px")
        } else {
            String::new()
        };
        notes.push(format!(
            "colour {cw}x{ch} resized to the depth's {w}x{h}, assumed registered to depth \
             (camera = intrinsic_depth){gap}"
        ));
    }
    let mut corrections = Corrections::default();
    let frames = valid
        .into_iter()
        .map(|(n, colour, pose_path, c2w)| {
            let (camera, deviation) =
                pose::camera_from_c2w(k, c2w).map_err(|p| invalid(&pose_path, p))?;
            corrections.add(deviation);
            let depth = depth_of(n);
            if !depth.is_file() {
                return Err(invalid(&depth, "depth frame is missing"));
            }
            Ok(SourceFrame {
                name: format!("frame-{n:06}"),
                colour,
                depth,
                depth_scale: DEFAULT_DEPTH_SCALE,
                camera,
            })
        })
        .collect::<Result<_, SceneError>>()?;
    notes.extend(corrections.note());
    Ok(Source { frames, notes })
}
