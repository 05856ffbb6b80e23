//! Records what the synthetic views observe of the exact ground truth (`scene::observed`'s
//! file): per view, the pixels of each GT plane (from the exact plane-id image), whether each
//! vertex is seen, and which stretches of each edge are seen. A point of an edge, or a vertex,
//! is seen in a view when it projects inside the image, nothing lies between it and the camera
//! (a ray cast against the world's faces) and each of its planes shows in the few pixels around
//! it (so a plane facing away, or hidden right beside the point, does not count). An edge
//! stretch counts when it is seen without a break over a minimum length in the image. The part
//! of an observed plane that the views see is computed exactly in `observed_region`.

use std::collections::BTreeMap;

use glam::{DVec2, DVec3};
use rayon::prelude::*;

use super::observed_region::observed_region;
use super::world::World;
use crate::model::StructuredModel;
use crate::scene::observed::{
    EdgeObservation, EdgeViewObservation, Observed, ObservedParams, PlaneObservation,
    VertexObservation, ViewPixels, OBSERVED_VERSION,
};
use crate::scene::Camera;

/// A surface this close in front of the tested point (metres) is the point's own surface met
/// at rounding distance, not an occluder.
const OCCLUSION_SLACK_M: f64 = 1e-4;

/// One view as the recorder needs it: the camera and the exact GT plane id of each pixel.
pub struct ViewTruth<'a> {
    pub name: String,
    pub camera: Camera,
    pub plane_ids: &'a [i32],
}

/// Whether nothing in the world lies between the camera and `x`.
fn unoccluded(world: &World, camera: &Camera, x: DVec3) -> bool {
    let c = camera.center();
    let dir = x - c;
    let len = dir.length();
    if len < 1e-9 {
        return false;
    }
    // The direction has length |x - c|, so t = 1 at x.
    world
        .intersect(c, dir)
        .is_none_or(|h| h.t >= 1.0 - OCCLUSION_SLACK_M / len)
}

/// The pixel position of `x` when it lies inside the image in front of the camera.
fn in_image(camera: &Camera, x: DVec3) -> Option<DVec2> {
    let (p, _) = camera.project(x)?;
    let k = camera.intrinsics;
    (p.x >= 0.0 && p.y >= 0.0 && p.x < k.width as f64 && p.y < k.height as f64).then_some(p)
}

/// Pixels of each listed plane id in the (2r + 1)^2 window around `p`.
fn window_counts(view: &ViewTruth, p: DVec2, r: u32, planes: &[usize]) -> Vec<usize> {
    let k = view.camera.intrinsics;
    let (w, h) = (k.width as i64, k.height as i64);
    let (cx, cy, r) = (p.x.floor() as i64, p.y.floor() as i64, r as i64);
    let mut counts = vec![0usize; planes.len()];
    for y in (cy - r).max(0)..=(cy + r).min(h - 1) {
        for x in (cx - r).max(0)..=(cx + r).min(w - 1) {
            let id = view.plane_ids[(y * w + x) as usize];
            if let Some(slot) = planes.iter().position(|&q| id >= 0 && q == id as usize) {
                counts[slot] += 1;
            }
        }
    }
    counts
}

/// Seen in this view: inside the image, every plane in the window, and unoccluded; returns
/// the pixel position and the window's pixels on the planes.
fn seen(
    world: &World,
    view: &ViewTruth,
    x: DVec3,
    planes: &[usize],
    r: u32,
) -> Option<(DVec2, usize)> {
    let p = in_image(&view.camera, x)?;
    let counts = window_counts(view, p, r, planes);
    if planes.is_empty() || counts.contains(&0) || !unoccluded(world, &view.camera, x) {
        return None;
    }
    Some((p, counts.iter().sum()))
}

/// Sorted, merged intervals; intervals closer than `gap` join.
fn merge(mut v: Vec<[f64; 2]>, gap: f64) -> Vec<[f64; 2]> {
    v.sort_by(|a, b| a[0].total_cmp(&b[0]));
    let mut out: Vec<[f64; 2]> = Vec::new();
    for s in v {
        match out.last_mut() {
            Some(last) if s[0] <= last[1] + gap => last[1] = last[1].max(s[1]),
            _ => out.push(s),
        }
    }
    out
}

fn edge_observation(
    world: &World,
    views: &[ViewTruth],
    ends: [DVec3; 2],
    planes: [usize; 2],
    id: usize,
    params: &ObservedParams,
) -> EdgeObservation {
    let len = ends[0].distance(ends[1]);
    let n = ((len / params.edge_step_m.max(1e-4)).ceil() as usize).clamp(8, 100_000);
    let half = 0.5 / n as f64;
    let points: Vec<DVec3> = (0..=n)
        .map(|k| ends[0].lerp(ends[1], k as f64 / n as f64))
        .collect();
    let mut per_view = Vec::new();
    for (v, view) in views.iter().enumerate() {
        let hits: Vec<Option<DVec2>> = points
            .iter()
            .map(|x| seen(world, view, *x, &planes, params.window_px).map(|(p, _)| p))
            .collect();
        let mut segments = Vec::new();
        let mut pixels = 0.0;
        let mut k = 0;
        while k <= n {
            if hits[k].is_none() {
                k += 1;
                continue;
            }
            let start = k;
            let mut length = 0.0;
            while k < n {
                let (Some(p), Some(q)) = (hits[k], hits[k + 1]) else {
                    break;
                };
                length += p.distance(q);
                k += 1;
            }
            if length >= params.min_edge_px {
                // The seen stretch ends somewhere between the last seen sample and the next:
                // take the middle, except at the edge's own ends.
                let t0 = if start == 0 {
                    0.0
                } else {
                    start as f64 / n as f64 - half
                };
                let t1 = if k == n {
                    1.0
                } else {
                    k as f64 / n as f64 + half
                };
                segments.push([t0, t1]);
                pixels += length;
            }
            k += 1;
        }
        if !segments.is_empty() {
            per_view.push(EdgeViewObservation {
                view: v,
                pixels,
                segments,
            });
        }
    }
    let all: Vec<[f64; 2]> = per_view
        .iter()
        .flat_map(|v| v.segments.iter().copied())
        .collect();
    let segments = merge(all, 1.0 / n as f64);
    EdgeObservation {
        id,
        observed: !segments.is_empty(),
        segments,
        views: per_view,
    }
}

/// What `views` observe of `model`, the exact ground truth of `world`. Planes, edges and
/// vertices are listed in the model's order. A plane on which an observed edge or vertex lies
/// is observed too, so the observed truth never names a plane it leaves out.
pub fn record(
    world: &World,
    model: &StructuredModel,
    views: &[ViewTruth],
    params: &ObservedParams,
) -> Observed {
    let index_from_id: BTreeMap<usize, usize> = model
        .planes
        .iter()
        .enumerate()
        .map(|(k, p)| (p.id, k))
        .collect();
    let plane_pixels: Vec<Vec<usize>> = views
        .par_iter()
        .map(|view| {
            let mut counts = vec![0usize; model.planes.len()];
            for &id in view.plane_ids {
                if let Some(&k) = (id >= 0)
                    .then(|| index_from_id.get(&(id as usize)))
                    .flatten()
                {
                    counts[k] += 1;
                }
            }
            counts
        })
        .collect();
    let position = |id: usize| {
        model
            .vertex_index(id)
            .map(|k| DVec3::from(model.vertices[k].position))
    };
    let edges: Vec<EdgeObservation> = model
        .edges
        .par_iter()
        .map(
            |e| match (position(e.vertices[0]), position(e.vertices[1])) {
                (Some(a), Some(b)) => {
                    edge_observation(world, views, [a, b], e.planes, e.id, params)
                }
                _ => EdgeObservation {
                    id: e.id,
                    observed: false,
                    segments: Vec::new(),
                    views: Vec::new(),
                },
            },
        )
        .collect();
    let vertices: Vec<VertexObservation> = model
        .vertices
        .par_iter()
        .map(|vx| {
            let x = DVec3::from(vx.position);
            let views: Vec<ViewPixels> = views
                .iter()
                .enumerate()
                .filter_map(|(v, view)| {
                    seen(world, view, x, &vx.planes, params.window_px).map(|(_, px)| ViewPixels {
                        view: v,
                        pixels: px as f64,
                    })
                })
                .collect();
            VertexObservation {
                id: vx.id,
                observed: !views.is_empty(),
                views,
            }
        })
        .collect();
    let mut on_observed: Vec<usize> = Vec::new();
    for (e, o) in model.edges.iter().zip(&edges) {
        if o.observed {
            on_observed.extend(e.planes);
        }
    }
    for (vx, o) in model.vertices.iter().zip(&vertices) {
        if o.observed {
            on_observed.extend(vx.planes.iter().copied());
        }
    }
    let all_views = views;
    let planes: Vec<PlaneObservation> = model
        .planes
        .par_iter()
        .enumerate()
        .map(|(k, p)| {
            let views: Vec<ViewPixels> = plane_pixels
                .iter()
                .enumerate()
                .filter(|(_, c)| c[k] > 0)
                .map(|(v, c)| ViewPixels {
                    view: v,
                    pixels: c[k] as f64,
                })
                .collect();
            let enough = views.iter().any(|v| v.pixels >= params.min_plane_px as f64);
            let observed = enough || on_observed.contains(&p.id);
            let cameras: Vec<&Camera> = views.iter().map(|v| &all_views[v.view].camera).collect();
            PlaneObservation {
                id: p.id,
                observed,
                polygons: if observed {
                    observed_region(world, p, &cameras)
                } else {
                    Vec::new()
                },
                views,
            }
        })
        .collect();
    Observed {
        version: OBSERVED_VERSION,
        params: params.clone(),
        views: views.iter().map(|v| v.name.clone()).collect(),
        planes,
        edges,
        vertices,
    }
}
