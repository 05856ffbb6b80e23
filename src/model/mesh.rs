//! A triangle mesh with a plane id per face: the tessellation of a `StructuredModel` that
//! ground truth stores as `gt/mesh.ply` and that evaluation samples. The PLY is binary
//! little-endian: `vertex` (double x, y, z) and `face` (uchar-counted int vertex_indices,
//! int plane_id), which MeshLab and other viewers open.

use std::path::Path;

use glam::DVec3;

use super::geometry::PlaneFrame;
use super::StructuredModel;
use crate::io::{self, format_err, IoError};

#[derive(Clone, Debug, Default, PartialEq)]
pub struct PlaneMesh {
    pub positions: Vec<DVec3>,
    pub triangles: Vec<[u32; 3]>,
    /// The model plane id of each triangle.
    pub plane_ids: Vec<u32>,
}

impl PlaneMesh {
    /// Triangulates every polygon of every plane (holes respected).
    pub fn from_model(model: &StructuredModel) -> Self {
        let mut mesh = PlaneMesh::default();
        for plane in &model.planes {
            let frame = PlaneFrame::of(&plane.plane);
            for poly in &plane.polygons {
                for [a, b, c] in frame.triangulate(poly) {
                    // Faces are wound so that their geometric normal is the plane normal.
                    let (b, c) = if (b - a).cross(c - a).dot(frame.normal) < 0.0 {
                        (c, b)
                    } else {
                        (b, c)
                    };
                    let base = mesh.positions.len() as u32;
                    mesh.positions.extend([a, b, c]);
                    mesh.triangles.push([base, base + 1, base + 2]);
                    mesh.plane_ids.push(plane.id as u32);
                }
            }
        }
        mesh
    }

    pub fn triangle(&self, i: usize) -> [DVec3; 3] {
        self.triangles[i].map(|k| self.positions[k as usize])
    }

    pub fn area(&self, i: usize) -> f64 {
        let [a, b, c] = self.triangle(i);
        0.5 * (b - a).cross(c - a).length()
    }

    pub fn save_ply(&self, path: &Path) -> Result<(), IoError> {
        let mut out = Vec::new();
        out.extend_from_slice(
            format!(
                "ply\nformat binary_little_endian 1.0\ncomment TopoGS plane mesh\n\
                 element vertex {}\nproperty double x\nproperty double y\nproperty double z\n\
                 element face {}\nproperty list uchar int vertex_indices\nproperty int plane_id\n\
                 end_header\n",
                self.positions.len(),
                self.triangles.len()
            )
            .as_bytes(),
        );
        for p in &self.positions {
            for c in p.to_array() {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
        for (t, id) in self.triangles.iter().zip(&self.plane_ids) {
            out.push(3);
            for k in t {
                out.extend_from_slice(&(*k as i32).to_le_bytes());
            }
            out.extend_from_slice(&(*id as i32).to_le_bytes());
        }
        io::write_atomic(path, &out)
    }

    /// Reads the layout `save_ply` writes (and nothing looser: this is our own GT file).
    pub fn load_ply(path: &Path) -> Result<Self, IoError> {
        let bytes = std::fs::read(path).map_err(|source| IoError::Os {
            path: io::show(path),
            source,
        })?;
        let end = b"end_header\n";
        let hend = bytes
            .windows(end.len())
            .position(|w| w == end)
            .ok_or_else(|| format_err(path, "not a PLY file (no end_header)"))?
            + end.len();
        let header = std::str::from_utf8(&bytes[..hend])
            .map_err(|_| format_err(path, "PLY header is not text"))?;
        if !header.starts_with("ply\n") || !header.contains("format binary_little_endian 1.0") {
            return Err(format_err(path, "expected a binary little-endian PLY"));
        }
        let count = |name: &str| -> Result<usize, IoError> {
            header
                .lines()
                .find_map(|l| l.strip_prefix(&format!("element {name} ")))
                .and_then(|n| n.trim().parse().ok())
                .ok_or_else(|| format_err(path, format!("PLY has no element {name}")))
        };
        let (nv, nf) = (count("vertex")?, count("face")?);
        let need = nv
            .checked_mul(24)
            .and_then(|v| nf.checked_mul(17).map(|f| v + f));
        if need != Some(bytes.len() - hend) {
            return Err(format_err(
                path,
                format!(
                    "PLY body has {} bytes, header implies {:?}",
                    bytes.len() - hend,
                    need
                ),
            ));
        }
        let mut at = hend;
        let f64_at = |at: &mut usize| {
            let v = f64::from_le_bytes(bytes[*at..*at + 8].try_into().unwrap());
            *at += 8;
            v
        };
        let mut mesh = PlaneMesh::default();
        for _ in 0..nv {
            mesh.positions.push(DVec3::new(
                f64_at(&mut at),
                f64_at(&mut at),
                f64_at(&mut at),
            ));
        }
        let i32_at = |at: &mut usize| {
            let v = i32::from_le_bytes(bytes[*at..*at + 4].try_into().unwrap());
            *at += 4;
            v
        };
        for _ in 0..nf {
            if bytes[at] != 3 {
                return Err(format_err(path, "only triangles are supported"));
            }
            at += 1;
            let t = [i32_at(&mut at), i32_at(&mut at), i32_at(&mut at)];
            if t.iter().any(|&k| k < 0 || k as usize >= nv) {
                return Err(format_err(path, "face index out of range"));
            }
            mesh.triangles.push(t.map(|k| k as u32));
            mesh.plane_ids.push(i32_at(&mut at).max(0) as u32);
        }
        Ok(mesh)
    }
}
