//! Helpers for the assembly and export tests: exact inputs from a built-in scene and the
//! matching of an assembled model against ground truth (vertices and edges within a
//! tolerance, plane areas).

#![allow(dead_code)]

use glam::DVec3;
use topogs::assemble::testing::{exact_init, planes_of};
use topogs::assemble::{assemble, AssembleParams, Assembly, Decisions};
use topogs::init::{InitParams, InitResult};
use topogs::model::geometry::Plane;
use topogs::model::StructuredModel;
use topogs::scene::synthetic::{generate, SceneSpec};
use topogs::scene::{Camera, Dataset};

pub struct Exact {
    pub dataset: Dataset,
    pub gt: StructuredModel,
    pub planes: Vec<Plane>,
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

/// Which ground-truth elements the exact input observes. A vertex: some view has a 2D corner
/// within 6 px of its projection where segments of at least two of its plane pairs end (what
/// the paper needs to place a vertex). An edge: its pair has an adjacency observation (a
/// contact long enough for initialization's filter), both its vertices are observed and every
/// sample along it is seen in some view (the labels within 2 px of its projection include
/// both planes). A plane: it has pixels.
pub struct Observed {
    pub vertices: Vec<bool>,
    pub edges: Vec<bool>,
    pub planes: Vec<bool>,
}

fn seen_in(ds: &Dataset, view: usize, x: DVec3, planes: &[usize], r: i64) -> bool {
    let cam = &ds.views[view].camera;
    let Some(ids) = ds.gt.as_ref().unwrap().plane_ids[view].as_ref() else {
        return false;
    };
    let (w, h) = (cam.intrinsics.width as i64, cam.intrinsics.height as i64);
    let Some((p, _)) = cam.project(x) else {
        return false;
    };
    let (cx, cy) = (p.x.floor() as i64, p.y.floor() as i64);
    if cx < 0 || cy < 0 || cx >= w || cy >= h {
        return false;
    }
    planes.iter().all(|&pl| {
        (-r..=r).any(|dy| {
            (-r..=r).any(|dx| {
                let (x, y) = (cx + dx, cy + dy);
                x >= 0 && y >= 0 && x < w && y < h && ids[(y * w + x) as usize] == pl as i32
            })
        })
    })
}

pub fn observed(ds: &Dataset, init: &InitResult) -> Observed {
    let gt = &ds.gt.as_ref().unwrap().model;
    let n = ds.views.len();
    let vertices: Vec<bool> = gt
        .vertices
        .iter()
        .map(|v| {
            init.views.iter().any(|view| {
                let Some((p, _)) = ds.views[view.view].camera.project(v.position.into()) else {
                    return false;
                };
                view.corners.iter().any(|c| {
                    let mut pairs: Vec<[usize; 2]> = c
                        .ends
                        .iter()
                        .map(|e| view.observations[e.observation].planes)
                        .filter(|pr| pr.iter().all(|x| v.planes.contains(x)))
                        .map(|mut pr| {
                            pr.sort_unstable();
                            pr
                        })
                        .collect();
                    pairs.sort_unstable();
                    pairs.dedup();
                    pairs.len() >= 2 && p.distance(glam::DVec2::from(c.position)) <= 6.0
                })
            })
        })
        .collect();
    let edges = (0..gt.edges.len())
        .map(|e| {
            let ends_seen = gt.edges[e].vertices.iter().all(|&v| vertices[v]);
            let mut pair = gt.edges[e].planes;
            pair.sort_unstable();
            let has_observation = init.adjacencies.iter().any(|a| a.planes == pair);
            let [a, b] = edge_ends(gt, e);
            ends_seen
                && has_observation
                && (1..20).all(|s| {
                    let x = a.lerp(b, s as f64 / 20.0);
                    (0..n).any(|k| seen_in(ds, k, x, &gt.edges[e].planes, 2))
                })
        })
        .collect();
    let planes = (0..gt.planes.len())
        .map(|p| {
            ds.gt
                .as_ref()
                .unwrap()
                .plane_ids
                .iter()
                .flatten()
                .any(|ids| ids.contains(&(p as i32)))
        })
        .collect();
    Observed {
        vertices,
        edges,
        planes,
    }
}

/// Whether point x lies on GT edge e (within tol of the segment).
pub fn on_gt_edge(gt: &StructuredModel, e: usize, x: DVec3, tol: f64) -> bool {
    let [a, b] = edge_ends(gt, e);
    let ab = b - a;
    let t = ((x - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
    (a + t * ab).distance(x) <= tol
}

/// Whether x lies within tol of GT edge e's line and at most `overrun` beyond its ends: where
/// an open end (no corner observed) may be, since its position is only as good as the pixels.
pub fn near_gt_edge(gt: &StructuredModel, e: usize, x: DVec3, tol: f64, overrun: f64) -> bool {
    let [a, b] = edge_ends(gt, e);
    let len = a.distance(b);
    let dir = (b - a) / len;
    let t = (x - a).dot(dir);
    (a + t * dir).distance(x) <= tol && t >= -overrun && t <= len + overrun
}

/// Ground-truth vertices that no view observes as a corner but that gap closing should infer:
/// three or more planes, each seen (ground-truth labels, exact depth) within `near` of the
/// vertex in some view, and one of its edges observed as an adjacency.
pub fn inferable_vertices(ds: &Dataset, init: &InitResult, obs: &Observed, near: f64) -> Vec<bool> {
    let gt = &ds.gt.as_ref().unwrap().model;
    let planes = planes_of(gt);
    gt.vertices
        .iter()
        .enumerate()
        .map(|(k, v)| {
            if obs.vertices[k] || v.planes.len() < 3 {
                return false;
            }
            let x = DVec3::from(v.position);
            let edge_seen = gt.edges.iter().any(|e| {
                let mut pair = e.planes;
                pair.sort_unstable();
                e.vertices.contains(&v.id) && init.adjacencies.iter().any(|a| a.planes == pair)
            });
            edge_seen
                && v.planes
                    .iter()
                    .all(|&p| plane_seen_near(ds, &planes[p], p, x, near))
        })
        .collect()
}

fn plane_seen_near(ds: &Dataset, plane: &Plane, p: usize, x: DVec3, near: f64) -> bool {
    let n = plane.normal;
    ds.views.iter().enumerate().any(|(view, v)| {
        let cam = &v.camera;
        let Some(ids) = ds.gt.as_ref().unwrap().plane_ids[view].as_ref() else {
            return false;
        };
        let Some((q, z)) = cam.project(x) else {
            return false;
        };
        let (w, h) = (cam.intrinsics.width as i64, cam.intrinsics.height as i64);
        let r = (cam.intrinsics.fx * near / z).ceil() as i64 + 1;
        let (cx, cy) = (q.x.floor() as i64, q.y.floor() as i64);
        (cy - r..=cy + r).any(|py| {
            (cx - r..=cx + r).any(|px| {
                if px < 0 || py < 0 || px >= w || py >= h || ids[(py * w + px) as usize] != p as i32
                {
                    return false;
                }
                let (o, d) = cam.ray_world(glam::DVec2::new(px as f64 + 0.5, py as f64 + 0.5));
                let s = -(n.dot(o) + plane.d) / n.dot(d);
                (o + s * d).distance(x) <= near
            })
        })
    })
}
