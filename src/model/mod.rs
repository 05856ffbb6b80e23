//! The structured planar model: bounded planes, the edges where two planes meet and the vertices
//! where three or more meet. One type shared by the ground truth, assembly, export and
//! evaluation; its JSON shape is DESIGN section 4 and other tools read it, so field names are
//! part of the interface. Geometry helpers that every consumer needs (plane frames, polygon
//! area, triangulation) live in submodules; the pipeline stages that build a model do not.

pub mod geometry;
pub mod measure;
pub mod mesh;
pub mod residual;

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::io::{self, IoError};

/// A bounded planar polygon in world space: an outer ring and holes, each ring unclosed
/// (the last point is not a copy of the first), lying on its plane.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Polygon3 {
    pub outer: Vec<[f64; 3]>,
    #[serde(default)]
    pub holes: Vec<Vec<[f64; 3]>>,
}

/// One plane of the model: n . x + d = 0 with |n| = 1, n facing the side it is seen from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelPlane {
    pub id: usize,
    #[serde(flatten)]
    pub plane: geometry::Plane,
    #[serde(default)]
    pub polygons: Vec<Polygon3>,
}

/// A straight edge between two vertices, on the intersection line of two planes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelEdge {
    pub id: usize,
    pub vertices: [usize; 2],
    pub planes: [usize; 2],
    /// Made longer (or joined) by gap closing than any view observed it.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub inferred: bool,
}

/// A corner: a point where the listed planes (three or more, or two at an open edge end) meet.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelVertex {
    pub id: usize,
    pub position: [f64; 3],
    pub planes: Vec<usize>,
    /// A corner no view observed, inferred by gap closing from its planes.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub inferred: bool,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StructuredModel {
    pub planes: Vec<ModelPlane>,
    pub edges: Vec<ModelEdge>,
    pub vertices: Vec<ModelVertex>,
}

#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error(transparent)]
    Io(#[from] IoError),
    #[error("{path}: {problem}")]
    Invalid { path: String, problem: String },
}

impl StructuredModel {
    /// Reads `model.json` and checks that every index it holds points at something.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let model: StructuredModel = io::read_json(path)?;
        model.validate().map_err(|problem| ModelError::Invalid {
            path: path.display().to_string(),
            problem,
        })?;
        Ok(model)
    }

    pub fn save(&self, path: &Path) -> Result<(), IoError> {
        io::write_json_atomic(path, self)
    }

    /// Index of the plane with this id (ids need not equal positions in a loaded file).
    pub fn plane_index(&self, id: usize) -> Option<usize> {
        self.planes.iter().position(|p| p.id == id)
    }

    pub fn vertex_index(&self, id: usize) -> Option<usize> {
        self.vertices.iter().position(|v| v.id == id)
    }

    /// Checks references and numbers; the message names the first problem found.
    pub fn validate(&self) -> Result<(), String> {
        for p in &self.planes {
            if !p.plane.is_unit(1e-3) {
                return Err(format!(
                    "plane {} has a non-unit or non-finite normal",
                    p.id
                ));
            }
            // Tessellation (export, evaluation) assumes rings it can triangulate: an empty
            // ring sent earcut into a capacity overflow.
            for (k, poly) in p.polygons.iter().enumerate() {
                let rings = std::iter::once(&poly.outer).chain(&poly.holes);
                for (r, ring) in rings.enumerate() {
                    let finite = ring.iter().flatten().all(|c| c.is_finite());
                    if ring.len() < 3 || !finite {
                        return Err(format!(
                            "plane {} polygon {k} ring {r} ({}) has {} points{}: a ring needs \
                             at least 3 finite points",
                            p.id,
                            if r == 0 { "outer" } else { "a hole" },
                            ring.len(),
                            if finite { "" } else { ", some not finite" }
                        ));
                    }
                }
            }
        }
        for e in &self.edges {
            for v in e.vertices {
                if self.vertex_index(v).is_none() {
                    return Err(format!(
                        "edge {} names vertex {v}, which does not exist",
                        e.id
                    ));
                }
            }
            for p in e.planes {
                if self.plane_index(p).is_none() {
                    return Err(format!(
                        "edge {} names plane {p}, which does not exist",
                        e.id
                    ));
                }
            }
        }
        for v in &self.vertices {
            if !glam::DVec3::from(v.position).is_finite() {
                return Err(format!("vertex {} has a non-finite position", v.id));
            }
            for p in &v.planes {
                if self.plane_index(*p).is_none() {
                    return Err(format!(
                        "vertex {} names plane {p}, which does not exist",
                        v.id
                    ));
                }
            }
        }
        Ok(())
    }

    /// Total polygon area of one plane (outer minus holes), in square metres.
    pub fn plane_area(&self, index: usize) -> f64 {
        let p = &self.planes[index];
        let frame = geometry::PlaneFrame::of(&p.plane);
        p.polygons.iter().map(|poly| frame.polygon_area(poly)).sum()
    }
}
