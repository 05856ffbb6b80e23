//! Helpers for the assembly and export tests: exact inputs from a built-in scene and the
//! matching of an assembled model against ground truth (vertices and edges within a
//! tolerance, plane areas).

#![allow(dead_code)]

use glam::DVec3;
use topogs::assemble::testing::{exact_init, planes_of};
use topogs::assemble::{assemble, AssembleParams, Assembly, Decisions};
use topogs::init::{InitParams, InitResult, PlaneParams};
use topogs::model::StructuredModel;
use topogs::scene::synthetic::{generate, SceneSpec};
use topogs::scene::{Camera, Dataset};

pub struct Exact {
    pub dataset: Dataset,
    pub gt: StructuredModel,
    pub planes: Vec<PlaneParams>,
    pub init: InitResult,
    pub cameras: Vec<Camera>,
}

pub fn exact(name: &str, views: usize) -> Exact {
    let mut spec = SceneSpec::builtin(name).expect("built-in scene");
    spec.cameras.count = views;
    let dataset = generate(&spec).expect("scene generates");
    let gt = dataset.gt.as_ref().unwrap().model.clone();
    let init = exact_init(&dataset, &InitParams::default(), |_| true).unwrap();
    Exact {
        planes: planes_of(&gt),
        cameras: dataset.views.iter().map(|v| v.camera).collect(),
        gt,
        init,
        dataset,
    }
}

impl Exact {
    pub fn assemble(&self, decisions: &Decisions) -> Assembly {
        assemble(
            &self.planes,
            &self.init,
            &self.cameras,
            decisions,
            &AssembleParams::default(),
        )
        .expect("assembly runs")
    }
}

/// For each vertex of `a`, the index of a vertex of `b` within `tol` metres.
pub fn match_vertices(a: &StructuredModel, b: &StructuredModel, tol: f64) -> Vec<Option<usize>> {
    a.vertices
        .iter()
        .map(|v| {
            b.vertices
                .iter()
                .position(|w| DVec3::from(v.position).distance(DVec3::from(w.position)) <= tol)
        })
        .collect()
}

pub fn edge_ends(m: &StructuredModel, e: usize) -> [DVec3; 2] {
    m.edges[e]
        .vertices
        .map(|v| DVec3::from(m.vertices[m.vertex_index(v).unwrap()].position))
}

/// For each edge of `a`, an edge of `b` on the same plane pair with both end points within tol.
pub fn match_edges(a: &StructuredModel, b: &StructuredModel, tol: f64) -> Vec<Option<usize>> {
    (0..a.edges.len())
        .map(|i| {
            let [p, q] = edge_ends(a, i);
            let mut pa = a.edges[i].planes;
            pa.sort_unstable();
            (0..b.edges.len()).find(|&j| {
                let mut pb = b.edges[j].planes;
                pb.sort_unstable();
                let [r, s] = edge_ends(b, j);
                pa == pb
                    && ((p.distance(r) <= tol && q.distance(s) <= tol)
                        || (p.distance(s) <= tol && q.distance(r) <= tol))
            })
        })
        .collect()
}
