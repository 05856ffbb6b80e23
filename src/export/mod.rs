//! Writing a `StructuredModel` for other tools: `model.glb` (glTF 2.0, `glb`), `model.obj` +
//! `model.mtl` (`obj`) and `model.json` (DESIGN section 4, `StructuredModel::save`). Every
//! file goes through `io::write_atomic`, so a failed export leaves each file either as it was
//! or complete, never a part. `gaussians.ply` belongs to the trainer's state and is written
//! there. Nothing here changes the model; triangulation is `PlaneFrame::triangulate`.

pub mod glb;
pub mod obj;

use std::path::{Path, PathBuf};

use glam::DVec3;

use crate::io::IoError;
use crate::model::geometry::PlaneFrame;
use crate::model::StructuredModel;

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error(transparent)]
    Io(#[from] IoError),
}

/// The files `export_all` wrote, in order.
#[derive(Clone, Debug, Default)]
pub struct Written {
    pub files: Vec<PathBuf>,
}

/// Writes model.json, model.glb, model.obj and model.mtl into `dir` (which must exist). Stops at
/// the first file that cannot be written; the files before it are complete.
pub fn export_all(model: &StructuredModel, dir: &Path) -> Result<Written, ExportError> {
    let mut written = Written::default();
    let json = dir.join("model.json");
    model.save(&json)?;
    written.files.push(json);
    let glb_path = dir.join("model.glb");
    crate::io::write_atomic(&glb_path, &glb::to_glb(model))?;
    written.files.push(glb_path);
    let (obj_text, mtl_text) = obj::to_obj(model, "model.mtl");
    // The material library first: an OBJ naming a missing .mtl is worse than no OBJ.
    let mtl_path = dir.join("model.mtl");
    crate::io::write_atomic(&mtl_path, mtl_text.as_bytes())?;
    written.files.push(mtl_path);
    let obj_path = dir.join("model.obj");
    crate::io::write_atomic(&obj_path, obj_text.as_bytes())?;
    written.files.push(obj_path);
    Ok(written)
}

/// A distinct, stable colour per plane id (golden-ratio hues), linear RGB in 0..1.
pub fn plane_colour(id: usize) -> [f32; 3] {
    let h = (id as f64 * 0.618_033_988_75).fract() * 6.0;
    let (s, v) = (0.55, 0.9);
    let c = v * s;
    let x = c * (1.0 - ((h % 2.0) - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [(r + m) as f32, (g + m) as f32, (b + m) as f32]
}

/// Triangles of one plane (all its polygons, holes respected), wound so that their geometric
/// normal is the plane normal; triangles of zero area are dropped.
pub fn plane_triangles(model: &StructuredModel, index: usize) -> Vec<[DVec3; 3]> {
    let plane = &model.planes[index];
    let frame = PlaneFrame::of(&plane.plane);
    plane
        .polygons
        .iter()
        .flat_map(|poly| frame.triangulate(poly))
        .filter_map(|[a, b, c]| {
            let n = (b - a).cross(c - a);
            if n.length() < 1e-12 {
                return None;
            }
            Some(if n.dot(frame.normal) < 0.0 {
                [a, c, b]
            } else {
                [a, b, c]
            })
        })
        .collect()
}
