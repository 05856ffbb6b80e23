//! nerfstudio `transforms.json`: shared or per-frame pinhole intrinsics and OpenGL
//! camera-to-world matrices (x right, y up, z backward), converted here to OpenCV
//! world-to-camera. Distortion coefficients other than zero are refused, not ignored. Rotations
//! rounded in the file are made exact (`pose`); `depth_unit_scale_factor` (metres per depth PNG
//! unit, default 0.001) is carried to the depth reader.

#![cfg_attr(not(test), warn(clippy::unwrap_used, clippy::indexing_slicing))]

use std::path::Path;

use glam::{DMat4, DVec4};
use serde::{Deserialize, Serialize};

use super::dataset::{FrameRef, Frames};
use super::pose::{self, Corrections};
use super::priors::{PriorPaths, DEFAULT_DEPTH_SCALE};
use super::{invalid, Camera, Dataset, Intrinsics, SceneError};
use crate::io;

#[derive(Debug, Default, Deserialize, Serialize)]
struct Shared {
    fl_x: Option<f64>,
    fl_y: Option<f64>,
    cx: Option<f64>,
    cy: Option<f64>,
    w: Option<f64>,
    h: Option<f64>,
    #[serde(default)]
    camera_model: Option<String>,
    #[serde(default)]
    k1: Option<f64>,
    #[serde(default)]
    k2: Option<f64>,
    #[serde(default)]
    k3: Option<f64>,
    #[serde(default)]
    p1: Option<f64>,
    #[serde(default)]
    p2: Option<f64>,
}

#[derive(Debug, Deserialize, Serialize)]
struct Frame {
    file_path: String,
    transform_matrix: Vec<Vec<f64>>,
    #[serde(flatten)]
    intrinsics: Shared,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    depth_file_path: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    mask_path: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    normal_file_path: Option<String>,
}

#[derive(Debug, Deserialize, Serialize)]
struct Transforms {
    #[serde(flatten)]
    shared: Shared,
    /// Metres per unit of the 16-bit depth PNGs (nerfstudio's name and default, 0.001).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    depth_unit_scale_factor: Option<f64>,
    frames: Vec<Frame>,
}

/// OpenGL camera axes to OpenCV ones: y and z flip.
const GL_FROM_CV: DMat4 = DMat4::from_cols(
    DVec4::new(1.0, 0.0, 0.0, 0.0),
    DVec4::new(0.0, -1.0, 0.0, 0.0),
    DVec4::new(0.0, 0.0, -1.0, 0.0),
    DVec4::new(0.0, 0.0, 0.0, 1.0),
);

fn intrinsics(
    path: &Path,
    frame: &Shared,
    shared: &Shared,
    index: usize,
) -> Result<Intrinsics, SceneError> {
    let get = |name: &str, a: Option<f64>, b: Option<f64>| {
        a.or(b).ok_or_else(|| {
            invalid(
                path,
                format!("frame {index}: no '{name}' (neither per frame nor shared)"),
            )
        })
    };
    let fx = get("fl_x", frame.fl_x, shared.fl_x)?;
    let fy = frame.fl_y.or(shared.fl_y).unwrap_or(fx);
    let (w, h) = (get("w", frame.w, shared.w)?, get("h", frame.h, shared.h)?);
    let cx = frame.cx.or(shared.cx).unwrap_or(0.5 * w);
    let cy = frame.cy.or(shared.cy).unwrap_or(0.5 * h);
    let distortion = [
        frame.k1.or(shared.k1),
        frame.k2.or(shared.k2),
        frame.k3.or(shared.k3),
        frame.p1.or(shared.p1),
        frame.p2.or(shared.p2),
    ];
    if distortion.iter().any(|d| d.is_some_and(|v| v != 0.0)) {
        return Err(invalid(
            path,
            "lens distortion (k1/k2/k3/p1/p2) is not supported yet: undistort the images first",
        ));
    }
    if let Some(m) = frame.camera_model.as_ref().or(shared.camera_model.as_ref()) {
        if !matches!(m.as_str(), "OPENCV" | "PINHOLE" | "SIMPLE_PINHOLE") {
            return Err(invalid(
                path,
                format!("camera_model '{m}' is not supported (use a pinhole model)"),
            ));
        }
    }
    if !(w >= 1.0
        && h >= 1.0
        && w <= 16384.0
        && h <= 16384.0
        && w.fract() == 0.0
        && h.fract() == 0.0)
    {
        return Err(invalid(
            path,
            format!("frame {index}: image size {w}x{h} is not a whole size between 1 and 16384"),
        ));
    }
    Ok(Intrinsics {
        width: w as u32,
        height: h as u32,
        fx,
        fy,
        cx,
        cy,
    })
}

/// The frames of a `transforms.json`, in file order.
pub fn read(path: &Path) -> Result<Frames, SceneError> {
    let t: Transforms = io::read_json(path)?;
    let root = path.parent().unwrap_or(Path::new("."));
    if t.frames.is_empty() {
        return Err(invalid(path, "the frame list is empty"));
    }
    let depth_scale = match t.depth_unit_scale_factor {
        None => DEFAULT_DEPTH_SCALE,
        Some(s) if s.is_finite() && s > 0.0 => s,
        Some(s) => {
            return Err(invalid(
                path,
                format!("depth_unit_scale_factor must be a positive number of metres per depth unit, is {s}"),
            ))
        }
    };
    let mut corrections = Corrections::default();
    let frames = t
        .frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let k = intrinsics(path, &f.intrinsics, &t.shared, i)?;
            let m = &f.transform_matrix;
            if m.len() < 3 || m.iter().take(4).any(|r| r.len() != 4) {
                return Err(invalid(
                    path,
                    format!("frame {i}: transform_matrix must be 4x4 (or 3x4)"),
                ));
            }
            let row = |r: usize| m.get(r).map_or(DVec4::W, |row| DVec4::from_slice(row));
            let c2w_gl = DMat4::from_cols(row(0), row(1), row(2), row(3)).transpose();
            let (camera, deviation) = pose::camera_from_c2w(k, c2w_gl * GL_FROM_CV)
                .map_err(|p| invalid(path, format!("frame {i} ({}): {p}", f.file_path)))?;
            corrections.add(deviation);
            let image_path = root.join(&f.file_path);
            let name = image_path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            let explicit = PriorPaths {
                depth: f.depth_file_path.as_ref().map(|p| root.join(p)),
                normals: f.normal_file_path.as_ref().map(|p| root.join(p)),
                mask: f.mask_path.as_ref().map(|p| root.join(p)),
            };
            Ok(FrameRef {
                name,
                image_path,
                camera,
                priors: explicit,
                depth_scale,
            })
        })
        .collect::<Result<_, SceneError>>()?;
    Ok(Frames {
        frames,
        notes: corrections.note().into_iter().collect(),
    })
}

/// One frame of a `transforms.json` to write: its image at `images/<name>.png` and, when
/// `depth`, its depth at `depth/<name>.png` (16-bit millimetres).
pub struct Entry<'a> {
    pub name: &'a str,
    pub camera: Camera,
    pub depth: bool,
}

/// Writes `transforms.json` for a dataset whose images live at `images/<name>.png`.
pub fn write(path: &Path, dataset: &Dataset) -> Result<(), SceneError> {
    let entries: Vec<Entry> = dataset
        .views
        .iter()
        .map(|v| Entry {
            name: &v.name,
            camera: v.camera,
            depth: v.depth.is_some(),
        })
        .collect();
    write_entries(path, &entries)
}

/// Writes `transforms.json` for frames laid out as `Entry` says. Depth is named per frame
/// (`depth_file_path`) with its unit, so that nerfstudio itself reads it too, not only our
/// stem matching.
pub fn write_entries(path: &Path, entries: &[Entry]) -> Result<(), SceneError> {
    let frames = entries
        .iter()
        .map(|e| {
            let k = e.camera.intrinsics;
            let c2w_gl = e.camera.camera_to_world() * GL_FROM_CV;
            let rows = (0..4).map(|r| c2w_gl.row(r).to_array().to_vec()).collect();
            Frame {
                file_path: format!("images/{}.png", e.name),
                transform_matrix: rows,
                intrinsics: Shared {
                    fl_x: Some(k.fx),
                    fl_y: Some(k.fy),
                    cx: Some(k.cx),
                    cy: Some(k.cy),
                    w: Some(k.width as f64),
                    h: Some(k.height as f64),
                    ..Shared::default()
                },
                depth_file_path: e.depth.then(|| format!("depth/{}.png", e.name)),
                mask_path: None,
                normal_file_path: None,
            }
        })
        .collect();
    let t = Transforms {
        shared: Shared {
            camera_model: Some("OPENCV".into()),
            ..Shared::default()
        },
        depth_unit_scale_factor: Some(DEFAULT_DEPTH_SCALE),
        frames,
    };
    let value = serde_json::to_value(&t).expect("plain data");
    io::write_json_atomic(path, &strip_nulls(value))?;
    Ok(())
}

fn strip_nulls(v: serde_json::Value) -> serde_json::Value {
    match v {
        serde_json::Value::Object(m) => serde_json::Value::Object(
            m.into_iter()
                .filter(|(_, v)| !v.is_null())
                .map(|(k, v)| (k, strip_nulls(v)))
                .collect(),
        ),
        serde_json::Value::Array(a) => {
            serde_json::Value::Array(a.into_iter().map(strip_nulls).collect())
        }
        other => other,
    }
}
