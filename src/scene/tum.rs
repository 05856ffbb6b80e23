//! The TUM RGB-D layout: `rgb.txt` and `depth.txt` (`timestamp path`), `groundtruth.txt`
//! (`timestamp tx ty tz qx qy qz qw`, camera-to-world with OpenCV camera axes), `#` comments.
//! This module owns associating colour with depth and pose by timestamp, as TUM's
//! `associate.py` does (within 0.02 s), and turning the result into an import `Source`.
//! Depth PNGs hold 5000 units per metre. The intrinsics are not in the data: the caller gives
//! them, or the ROS default is used and said so.

#![cfg_attr(not(test), warn(clippy::unwrap_used, clippy::indexing_slicing))]

use std::path::{Path, PathBuf};

use glam::{DMat4, DQuat, DVec3};

use super::import::{frame_name, Selection, Source, SourceFrame};
use super::pose::{self, Corrections};
use super::{invalid, Intrinsics, SceneError};
use crate::io::{self, IoError};

/// associate.py's default `--max_difference`.
pub const MAX_DIFFERENCE_S: f64 = 0.02;

/// The ground truth runs at 100 Hz or more; a bracketing pair further apart than this spans a
/// tracking gap, across which interpolating would invent motion, so the nearest sample is used.
const MAX_INTERPOLATION_GAP_S: f64 = 2.0 * MAX_DIFFERENCE_S;

/// TUM's depth PNGs: 5000 units per metre.
pub const DEPTH_SCALE: f64 = 1.0 / 5000.0;

/// The ROS default for the Kinect (fx, fy, cx, cy), which TUM recommends when the sequence's own
/// calibration (fr1, fr2, fr3 differ) is not at hand.
pub const ROS_DEFAULT: [f64; 4] = [525.0, 525.0, 319.5, 239.5];

#[derive(Clone, Debug, Default)]
pub struct TumOptions {
    /// fx, fy, cx, cy in pixels; None: `ROS_DEFAULT`, with a note.
    pub intrinsics: Option<[f64; 4]>,
    pub selection: Selection,
}

/// Lines of a TUM list: (timestamp, the other fields), comments and blank lines dropped,
/// sorted by timestamp.
fn read_list(path: &Path, fields: usize) -> Result<Vec<(f64, Vec<String>)>, SceneError> {
    let text = std::fs::read_to_string(path).map_err(|e| IoError::Os {
        path: io::show(path),
        source: e,
    })?;
    let mut out = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = line.split_whitespace().collect();
        let t = f.first().and_then(|s| s.parse::<f64>().ok());
        match t {
            Some(t) if t.is_finite() && f.len() == fields + 1 => {
                out.push((t, f.iter().skip(1).map(|s| s.to_string()).collect()))
            }
            _ => {
                return Err(invalid(
                    path,
                    format!(
                        "line {}: expected a timestamp and {fields} field{}, found '{line}'",
                        ln + 1,
                        if fields == 1 { "" } else { "s" }
                    ),
                ))
            }
        }
    }
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    Ok(out)
}

/// The entry nearest to `t` in a list sorted by time, if within `MAX_DIFFERENCE_S`.
fn nearest<T>(list: &[(f64, T)], t: f64) -> Option<&(f64, T)> {
    let i = list.partition_point(|e| e.0 < t);
    [i.checked_sub(1).and_then(|j| list.get(j)), list.get(i)]
        .into_iter()
        .flatten()
        .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
        .filter(|e| (e.0 - t).abs() <= MAX_DIFFERENCE_S)
}

/// A ground-truth sample: centre, unit rotation (camera-to-world) and how far the file's
/// quaternion was from unit length.
type Sample = (f64, (DVec3, DQuat, f64));

fn read_groundtruth(path: &Path) -> Result<Vec<Sample>, SceneError> {
    read_list(path, 7)?
        .into_iter()
        .map(|(t, f)| {
            let bad = || {
                invalid(
                    path,
                    format!("timestamp {t}: '{}' is not a number", f.join(" ")),
                )
            };
            let v: Vec<f64> = f
                .iter()
                .map(|s| s.parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|_| bad())?;
            let [x, y, z, qx, qy, qz, qw] = v[..] else {
                return Err(bad());
            };
            let q = DQuat::from_xyzw(qx, qy, qz, qw);
            let (_, deviation) = pose::rotation_from_quat(q)
                .map_err(|p| invalid(path, format!("timestamp {t}: {p}")))?;
            let centre = DVec3::new(x, y, z);
            if !centre.is_finite() {
                return Err(invalid(
                    path,
                    format!("timestamp {t}: pose has a NaN or infinite entry"),
                ));
            }
            Ok((t, (centre, q.normalize(), deviation)))
        })
        .collect()
}

/// The camera-to-world pose at `t`: interpolated between the samples around it (slerp), or the
/// nearest sample within `MAX_DIFFERENCE_S` across a gap; with the nearest sample's rounding.
fn pose_at(gt: &[Sample], t: f64) -> Option<(DMat4, f64)> {
    let &(_, (cj, qj, deviation)) = nearest(gt, t)?;
    let i = gt.partition_point(|e| e.0 <= t);
    let around = i
        .checked_sub(1)
        .and_then(|h| Some((gt.get(h)?, gt.get(i)?)));
    let (c, q) = match around {
        Some((&(t0, (c0, q0, _)), &(t1, (c1, q1, _)))) if t1 - t0 <= MAX_INTERPOLATION_GAP_S => {
            let s = ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
            (c0.lerp(c1, s), q0.slerp(q1, s).normalize())
        }
        _ => (cj, qj),
    };
    Some((DMat4::from_rotation_translation(q, c), deviation))
}

/// The frames of a TUM RGB-D sequence folder: each colour frame with the nearest depth within
/// 0.02 s and its interpolated pose; frames without either are skipped and counted in a note.
pub fn read(src: &Path, opts: &TumOptions) -> Result<Source, SceneError> {
    let rgb = read_list(&src.join("rgb.txt"), 1)?;
    let depth = read_list(&src.join("depth.txt"), 1)?;
    let gt = read_groundtruth(&src.join("groundtruth.txt"))?;
    let (mut no_depth, mut no_pose) = (0, 0);
    let mut matched: Vec<(PathBuf, PathBuf, (DMat4, f64))> = Vec::new();
    for (t, f) in &rgb {
        let (Some(colour), Some((_, d))) = (f.first(), nearest(&depth, *t)) else {
            no_depth += 1;
            continue;
        };
        let Some(c2w) = pose_at(&gt, *t) else {
            no_pose += 1;
            continue;
        };
        let Some(d) = d.first() else {
            no_depth += 1;
            continue;
        };
        matched.push((src.join(colour), src.join(d), c2w));
    }
    let mut notes = Vec::new();
    if no_depth + no_pose > 0 {
        notes.push(format!(
            "skipped {} of {} colour frames: {no_depth} with no depth and {no_pose} with no \
             ground-truth pose within {MAX_DIFFERENCE_S} s",
            no_depth + no_pose,
            rgb.len()
        ));
    }
    let matched = opts.selection.apply(matched);
    let Some(first) = matched.first() else {
        return Err(invalid(
            &src.join("rgb.txt"),
            "no colour frame has both a depth frame and a ground-truth pose within 0.02 s",
        ));
    };
    let (w, h) = io::image_size(&first.0)?;
    let [fx, fy, cx, cy] = opts.intrinsics.unwrap_or_else(|| {
        notes.push(format!(
            "no --intrinsics: assumed the ROS default fx = fy = {}, cx = {}, cy = {} (TUM's \
             calibrated fr1/fr2/fr3 values differ; pass --intrinsics for them)",
            ROS_DEFAULT[0], ROS_DEFAULT[2], ROS_DEFAULT[3]
        ));
        ROS_DEFAULT
    });
    let k = Intrinsics {
        width: w,
        height: h,
        fx,
        fy,
        cx,
        cy,
    };
    let mut corrections = Corrections::default();
    let frames = matched
        .into_iter()
        .enumerate()
        .map(|(i, (colour, depth, (c2w, deviation)))| {
            let (camera, _) = pose::camera_from_c2w(k, c2w).map_err(|p| invalid(&colour, p))?;
            corrections.add(deviation);
            Ok(SourceFrame {
                name: frame_name(i),
                colour,
                depth,
                depth_scale: DEPTH_SCALE,
                camera,
            })
        })
        .collect::<Result<_, SceneError>>()?;
    notes.extend(corrections.note());
    Ok(Source { frames, notes })
}
