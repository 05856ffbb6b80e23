//! What the views observe of a ground truth (`gt/observed.json`): for every GT plane, edge and
//! vertex, the views that see it with their pixel counts, the sub-segments of each edge that
//! are seen, and the "observed truth" built from them: the GT `StructuredModel` restricted to
//! what some view observes. A scanned ground truth holds only what the scanner saw, so
//! evaluation scores against this restriction by default. The synthetic generator fills it in
//! (`scene::synthetic::observed`); this module owns the file and the restriction, not the
//! ray casting.

#![cfg_attr(not(test), warn(clippy::unwrap_used, clippy::indexing_slicing))]

use std::collections::BTreeMap;
use std::path::Path;

use glam::DVec3;
use serde::{Deserialize, Serialize};

use super::{invalid, SceneError};
use crate::io;
use crate::model::{ModelEdge, ModelVertex, Polygon3, StructuredModel};

/// The `version` this code writes; files with a higher one are refused (their fields may mean
/// something this code does not know).
pub const OBSERVED_VERSION: u32 = 1;

/// The thresholds an observation was decided with (written into the file, so the numbers in it
/// can be read without the code).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObservedParams {
    /// A view observes a plane when it shows at least this many of its pixels.
    pub min_plane_px: usize,
    /// A view observes a stretch of an edge when the stretch is seen without a break over at
    /// least this many pixels of the image.
    pub min_edge_px: f64,
    /// An edge point or a vertex is seen in a view when it is unoccluded, inside the image, and
    /// each of its planes shows in the (2 r + 1)^2 pixels around it: r = this.
    pub window_px: u32,
    /// Spacing of the points an edge is tested at, in metres.
    pub edge_step_m: f64,
}

impl Default for ObservedParams {
    fn default() -> Self {
        ObservedParams {
            min_plane_px: 20,
            min_edge_px: 10.0,
            window_px: 2,
            edge_step_m: 0.005,
        }
    }
}

/// One view's share of an element: the view's index in the dataset and how many pixels it
/// gives the element (plane: pixels showing it; vertex: pixels of its planes in the window;
/// edge: the image length, in pixels, of its qualifying seen stretches).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ViewPixels {
    pub view: usize,
    pub pixels: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlaneObservation {
    /// The GT plane id.
    pub id: usize,
    pub observed: bool,
    /// Views that show the plane at all (any pixel), with their pixel counts.
    pub views: Vec<ViewPixels>,
    /// The part of the plane's polygons that those views see (world coordinates, like
    /// `model.json`'s); empty when not recorded, and the observed truth then keeps the plane
    /// whole.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub polygons: Vec<Polygon3>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EdgeViewObservation {
    pub view: usize,
    pub pixels: f64,
    /// Stretches this view sees, as fractions [t0, t1] of the way from the edge's first vertex
    /// to its second.
    pub segments: Vec<[f64; 2]>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EdgeObservation {
    /// The GT edge id.
    pub id: usize,
    pub observed: bool,
    /// The union over views of the stretches seen (fractions along the edge, sorted, disjoint).
    pub segments: Vec<[f64; 2]>,
    pub views: Vec<EdgeViewObservation>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VertexObservation {
    /// The GT vertex id.
    pub id: usize,
    pub observed: bool,
    pub views: Vec<ViewPixels>,
}

/// The content of `gt/observed.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Observed {
    pub version: u32,
    pub params: ObservedParams,
    /// View names in dataset order (the `view` indices above point into this).
    pub views: Vec<String>,
    pub planes: Vec<PlaneObservation>,
    pub edges: Vec<EdgeObservation>,
    pub vertices: Vec<VertexObservation>,
}

/// How many GT elements are observed, against how many there are.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ObservedCounts {
    pub planes: usize,
    pub planes_total: usize,
    pub edges: usize,
    pub edges_total: usize,
    pub vertices: usize,
    pub vertices_total: usize,
}

impl std::fmt::Display for ObservedCounts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} of {} planes, {} of {} edges, {} of {} vertices",
            self.planes,
            self.planes_total,
            self.edges,
            self.edges_total,
            self.vertices,
            self.vertices_total
        )
    }
}

/// A fraction this close to an edge's end is the end itself (the end vertex is reused).
const END_SNAP: f64 = 1e-6;

impl Observed {
    pub fn load(path: &Path) -> Result<Self, SceneError> {
        let o: Observed = io::read_json(path)?;
        if o.version > OBSERVED_VERSION {
            return Err(invalid(
                path,
                format!(
                    "version {} is newer than this program reads ({OBSERVED_VERSION})",
                    o.version
                ),
            ));
        }
        for e in &o.edges {
            let ok = e
                .segments
                .iter()
                .all(|s| s[0].is_finite() && s[1].is_finite() && s[0] <= s[1]);
            if !ok {
                return Err(invalid(
                    path,
                    format!("edge {} has a segment that is not [t0 <= t1]", e.id),
                ));
            }
        }
        Ok(o)
    }

    pub fn save(&self, path: &Path) -> Result<(), SceneError> {
        Ok(io::write_json_atomic(path, self)?)
    }

    /// Observed elements of `model` (elements the file does not list count as unobserved).
    pub fn counts(&self, model: &StructuredModel) -> ObservedCounts {
        let seen = |ids: Vec<usize>, flags: &BTreeMap<usize, bool>| {
            ids.iter()
                .filter(|id| flags.get(id).copied().unwrap_or(false))
                .count()
        };
        let planes: BTreeMap<usize, bool> =
            self.planes.iter().map(|p| (p.id, p.observed)).collect();
        let edges: BTreeMap<usize, bool> = self.edges.iter().map(|e| (e.id, e.observed)).collect();
        let vertices: BTreeMap<usize, bool> =
            self.vertices.iter().map(|v| (v.id, v.observed)).collect();
        ObservedCounts {
            planes: seen(model.planes.iter().map(|p| p.id).collect(), &planes),
            planes_total: model.planes.len(),
            edges: seen(model.edges.iter().map(|e| e.id).collect(), &edges),
            edges_total: model.edges.len(),
            vertices: seen(model.vertices.iter().map(|v| v.id).collect(), &vertices),
            vertices_total: model.vertices.len(),
        }
    }

    /// The observed truth: observed planes cut to the part the views see (whole where the file
    /// records no region; docs/METRICS.md), each observed edge cut to its seen segments, and the vertices that are observed or end a
    /// seen segment. A segment end inside an edge becomes a new vertex on the edge's two planes
    /// (an open end, as assembly makes where the views stop seeing an edge); new vertex ids
    /// follow the largest GT id. Elements naming something the model lacks are left out, so
    /// the result always validates.
    #[expect(
        clippy::indexing_slicing,
        reason = "vertex indices come from the model's own id map, built just above their use"
    )]
    pub fn restrict(&self, model: &StructuredModel) -> StructuredModel {
        let flag = |list: &mut dyn Iterator<Item = (usize, bool)>| -> BTreeMap<usize, bool> {
            list.collect()
        };
        let plane_seen = flag(&mut self.planes.iter().map(|p| (p.id, p.observed)));
        let region: BTreeMap<usize, &Vec<Polygon3>> = self
            .planes
            .iter()
            .filter(|p| !p.polygons.is_empty())
            .map(|p| (p.id, &p.polygons))
            .collect();
        let vertex_seen = flag(&mut self.vertices.iter().map(|v| (v.id, v.observed)));
        let edge_obs: BTreeMap<usize, &EdgeObservation> =
            self.edges.iter().map(|e| (e.id, e)).collect();

        let planes: Vec<_> = model
            .planes
            .iter()
            .filter(|p| plane_seen.get(&p.id).copied().unwrap_or(false))
            .map(|p| {
                let mut p = p.clone();
                if let Some(seen) = region.get(&p.id) {
                    p.polygons = seen.to_vec();
                }
                p
            })
            .collect();
        let has_plane = |id: usize| planes.iter().any(|p| p.id == id);
        let vertex_index_from_id: BTreeMap<usize, usize> = model
            .vertices
            .iter()
            .enumerate()
            .map(|(k, v)| (v.id, k))
            .collect();

        // Kept GT vertices by id, then new open ends.
        let mut kept: BTreeMap<usize, ModelVertex> = BTreeMap::new();
        let keep_gt = |id: usize, kept: &mut BTreeMap<usize, ModelVertex>| {
            let v = &model.vertices[vertex_index_from_id[&id]];
            kept.entry(id).or_insert_with(|| ModelVertex {
                id,
                position: v.position,
                planes: v.planes.iter().copied().filter(|&p| has_plane(p)).collect(),
                inferred: false,
            });
        };
        for v in &model.vertices {
            if vertex_seen.get(&v.id).copied().unwrap_or(false) {
                keep_gt(v.id, &mut kept);
            }
        }
        let mut next_vertex = model.vertices.iter().map(|v| v.id + 1).max().unwrap_or(0);
        let mut open_ends: Vec<ModelVertex> = Vec::new();
        let mut edges = Vec::new();
        for e in &model.edges {
            let Some(obs) = edge_obs.get(&e.id).filter(|o| o.observed) else {
                continue;
            };
            let (Some(&ka), Some(&kb)) = (
                vertex_index_from_id.get(&e.vertices[0]),
                vertex_index_from_id.get(&e.vertices[1]),
            ) else {
                continue;
            };
            if !e.planes.iter().all(|&p| has_plane(p)) {
                continue;
            }
            let (a, b) = (
                DVec3::from(model.vertices[ka].position),
                DVec3::from(model.vertices[kb].position),
            );
            for s in &obs.segments {
                let (t0, t1) = (s[0].clamp(0.0, 1.0), s[1].clamp(0.0, 1.0));
                if t1 - t0 <= END_SNAP {
                    continue;
                }
                let mut end = |t: f64, t_gt: f64, gt_id: usize| -> usize {
                    if (t - t_gt).abs() <= END_SNAP {
                        keep_gt(gt_id, &mut kept);
                        return gt_id;
                    }
                    let id = next_vertex;
                    next_vertex += 1;
                    open_ends.push(ModelVertex {
                        id,
                        position: a.lerp(b, t).to_array(),
                        planes: e.planes.to_vec(),
                        inferred: false,
                    });
                    id
                };
                let va = end(t0, 0.0, e.vertices[0]);
                let vb = end(t1, 1.0, e.vertices[1]);
                edges.push(ModelEdge {
                    id: edges.len(),
                    vertices: [va, vb],
                    planes: e.planes,
                    inferred: false,
                });
            }
        }
        let mut vertices: Vec<ModelVertex> = kept.into_values().collect();
        vertices.extend(open_ends);
        StructuredModel {
            planes,
            edges,
            vertices,
        }
    }
}
