//! Intersection geometry (paper 3.3, "Intersection Geometry Extraction"): analytic lines of the
//! kept adjacencies, vertices where two kept lines (three planes) meet at a 2D corner that some
//! view observed, and the finite segments of each line, cut at its
//! vertices or at the observed extent of its boundary. The extent is measured by
//! back-projecting every B_ij pixel onto the 3D line (not from the TLS end points alone), so a
//! boundary that an occluder interrupts in every view keeps its gap.

use std::collections::{BTreeMap, BTreeSet};

use glam::{DMat3, DVec2, DVec3};

use super::extent::{self, covered};
use super::{AssembleParams, Gap};
use crate::init::InitResult;
use crate::model::geometry::{three_plane_point, Line3, Plane};
use crate::scene::Camera;

#[derive(Clone, Debug, PartialEq)]
pub struct Vertex {
    pub position: DVec3,
    /// Planes through it, ascending: three or more at a corner, two at an open edge end.
    pub planes: Vec<usize>,
    /// Made by gap closing (`close`), not observed.
    pub inferred: bool,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Edge {
    pub vertices: [usize; 2],
    pub planes: [usize; 2],
    /// Extended or joined by gap closing (`close`) beyond what the views observed.
    pub inferred: bool,
}

#[derive(Clone, Debug, Default)]
pub struct Skeleton {
    pub vertices: Vec<Vertex>,
    pub edges: Vec<Edge>,
    pub gaps: Vec<Gap>,
}

type Pair = (usize, usize);

fn pair(a: usize, b: usize) -> Pair {
    (a.min(b), a.max(b))
}

/// Corner vertices: for every observed 2D corner, each triple of its planes of which at least
/// two pairs are kept and have segments ending at the corner ("if two segments share a common
/// corner, their 3D lines are deemed adjacent"), and whose three-plane point projects within
/// `corner_tol_px` of the corner. Triples whose points fall
/// within `vertex_merge_m` of each other are one vertex (four planes meeting at a point give
/// four triples).
pub fn corner_vertices(
    planes: &[Plane],
    init: &InitResult,
    cameras: &[Camera],
    kept: &BTreeSet<Pair>,
    params: &AssembleParams,
) -> Vec<Vertex> {
    let mut points: BTreeMap<[usize; 3], DVec3> = BTreeMap::new();
    for view in init.views.iter().filter(|v| v.skipped.is_none()) {
        let camera = &cameras[view.view];
        for corner in &view.corners {
            let at_corner: BTreeSet<Pair> = corner
                .ends
                .iter()
                .map(|e| {
                    let p = view.observations[e.observation].planes;
                    pair(p[0], p[1])
                })
                .collect();
            let ps = &corner.planes;
            for x in 0..ps.len() {
                for y in x + 1..ps.len() {
                    for z in y + 1..ps.len() {
                        let t = [ps[x], ps[y], ps[z]];
                        let pairs = [pair(t[0], t[1]), pair(t[0], t[2]), pair(t[1], t[2])];
                        // Two kept lines that end at one corner meet at the three planes'
                        // point (the paper's rule); the third pair need not be observed.
                        if pairs
                            .iter()
                            .filter(|p| kept.contains(p) && at_corner.contains(p))
                            .count()
                            < 2
                            || points.contains_key(&t)
                        {
                            continue;
                        }
                        let Some(point) = three_plane_point(t.map(|i| planes[i])) else {
                            continue;
                        };
                        let Some((px, _)) = camera.project(point) else {
                            continue;
                        };
                        if px.distance(DVec2::from(corner.position)) <= params.corner_tol_px {
                            points.insert(t, point);
                        }
                    }
                }
            }
        }
    }
    merge_points(planes, points.into_iter().collect(), params.vertex_merge_m)
}

/// Single-linkage clusters of triple points; each cluster's position is the least-squares
/// point of all its planes (exact when they do meet at one point).
fn merge_points(planes: &[Plane], points: Vec<([usize; 3], DVec3)>, radius: f64) -> Vec<Vertex> {
    let n = points.len();
    let mut cluster_of: Vec<usize> = (0..n).collect();
    for a in 0..n {
        for b in a + 1..n {
            if points[a].1.distance(points[b].1) <= radius {
                let (ca, cb) = (cluster_of[a], cluster_of[b]);
                if ca != cb {
                    let (lo, hi) = (ca.min(cb), ca.max(cb));
                    for c in cluster_of.iter_mut().filter(|c| **c == hi) {
                        *c = lo;
                    }
                }
            }
        }
    }
    let mut clusters: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for (i, c) in cluster_of.iter().enumerate() {
        clusters.entry(*c).or_default().push(i);
    }
    clusters
        .into_values()
        .map(|members| {
            let mut ids: Vec<usize> = members.iter().flat_map(|&m| points[m].0).collect();
            ids.sort_unstable();
            ids.dedup();
            let mean = members.iter().map(|&m| points[m].1).sum::<DVec3>() / members.len() as f64;
            Vertex {
                position: least_squares_point(planes, &ids).unwrap_or(mean),
                planes: ids,
                inferred: false,
            }
        })
        .collect()
}

fn least_squares_point(planes: &[Plane], ids: &[usize]) -> Option<DVec3> {
    let (mut a, mut b) = (DMat3::ZERO, DVec3::ZERO);
    for &i in ids {
        let n = planes[i].normal;
        a += DMat3::from_cols(n * n.x, n * n.y, n * n.z);
        b += -planes[i].d * n;
    }
    (a.determinant().abs() > 1e-9).then(|| a.inverse() * b)
}

/// Parameter intervals of `line` observed by the adjacency's boundary pixels, over all views,
/// with outer ends that do not creep with the number of views (`extent`).
pub fn observed_extent(
    line: &Line3,
    planes: [&Plane; 2],
    init: &InitResult,
    cameras: &[Camera],
    adjacency: usize,
    params: &AssembleParams,
) -> Vec<(f64, f64)> {
    let spans = extent::view_spans(line, planes, init, cameras, adjacency, params);
    extent::robust_extent(&spans, params.end_window_m)
}

/// One end of a segment on a line: an existing vertex, or an open end at parameter t.
#[derive(Clone, Copy, Debug)]
enum End {
    Vertex(usize),
    Open(f64),
}

/// Segments of one line between consecutive vertex parameters `cuts` (sorted): a piece between
/// two vertices observed over at least `min_cover` of its length is whole (both corners
/// attest it); otherwise, and beyond the outermost vertices, only its observed parts are kept,
/// each end snapping to a vertex within `snap_m`.
fn line_segments(
    cuts: &[(f64, usize)],
    extent: &[(f64, f64)],
    params: &AssembleParams,
) -> Vec<[End; 2]> {
    let mut out = Vec::new();
    let mut bounds: Vec<(f64, Option<usize>)> = vec![(f64::NEG_INFINITY, None)];
    bounds.extend(cuts.iter().map(|&(t, v)| (t, Some(v))));
    bounds.push((f64::INFINITY, None));
    for w in bounds.windows(2) {
        let ((lo, vlo), (hi, vhi)) = (w[0], w[1]);
        let parts = covered(extent, lo, hi);
        if let (Some(a), Some(b)) = (vlo, vhi) {
            let seen: f64 = parts.iter().map(|(x, y)| y - x).sum();
            if seen >= params.min_cover * (hi - lo) {
                out.push([End::Vertex(a), End::Vertex(b)]);
                continue;
            }
        }
        for (x, y) in parts {
            let snap = |t: f64, bound: f64, v: Option<usize>| match v {
                Some(v) if (t - bound).abs() <= params.snap_m => End::Vertex(v),
                _ => End::Open(t),
            };
            let (ea, eb) = (snap(x, lo, vlo), snap(y, hi, vhi));
            let ta = if matches!(ea, End::Vertex(_)) { lo } else { x };
            let tb = if matches!(eb, End::Vertex(_)) { hi } else { y };
            // Open pieces shorter than the snap distance are a vertex's overshoot or noise.
            let open = matches!(ea, End::Open(_)) || matches!(eb, End::Open(_));
            let min = if open {
                params.snap_m.max(params.min_edge_m)
            } else {
                params.min_edge_m
            };
            if tb - ta >= min {
                out.push([ea, eb]);
            }
        }
    }
    out
}

/// Vertices and segments of all kept adjacencies, in the order of `kept` (ascending pairs),
/// each line's segments in increasing parameter order. Vertices no segment uses are dropped.
pub fn skeleton(
    planes: &[Plane],
    init: &InitResult,
    cameras: &[Camera],
    kept: &BTreeMap<Pair, usize>,
    params: &AssembleParams,
) -> Skeleton {
    let kept_set: BTreeSet<Pair> = kept.keys().copied().collect();
    let mut vertices = corner_vertices(planes, init, cameras, &kept_set, params);
    let corner_count = vertices.len();
    let mut edges = Vec::new();
    let mut gaps = Vec::new();
    for (&(a, b), &adjacency) in kept {
        let Some(line) = planes[a].meet(&planes[b]) else {
            continue;
        };
        let mut cuts: Vec<(f64, usize)> = vertices[..corner_count]
            .iter()
            .enumerate()
            .filter(|(_, v)| v.planes.contains(&a) && v.planes.contains(&b))
            .map(|(k, v)| (line.param(v.position), k))
            .collect();
        cuts.sort_by(|x, y| x.0.total_cmp(&y.0));
        cuts.dedup_by(|x, y| (x.0 - y.0).abs() < 1e-9);
        let pair = [&planes[a], &planes[b]];
        let extent = observed_extent(&line, pair, init, cameras, adjacency, params);
        for ends in line_segments(&cuts, &extent, params) {
            let ids = ends.map(|e| match e {
                End::Vertex(v) => v,
                End::Open(t) => {
                    vertices.push(Vertex {
                        position: line.at(t),
                        planes: vec![a, b],
                        inferred: false,
                    });
                    gaps.push(Gap::OpenEnd {
                        vertex: vertices.len() - 1,
                        planes: [a, b],
                        position: line.at(t).to_array(),
                    });
                    vertices.len() - 1
                }
            });
            if ids[0] != ids[1] {
                edges.push(Edge {
                    vertices: ids,
                    planes: [a, b],
                    inferred: false,
                });
            }
        }
    }
    compact(vertices, edges, gaps)
}

/// Drops unused vertices and renumbers (edges and gaps follow).
pub(super) fn compact(vertices: Vec<Vertex>, mut edges: Vec<Edge>, mut gaps: Vec<Gap>) -> Skeleton {
    let used: BTreeSet<usize> = edges.iter().flat_map(|e| e.vertices).collect();
    let mut new_from_old = vec![usize::MAX; vertices.len()];
    let mut kept = Vec::new();
    for (old, v) in vertices.into_iter().enumerate() {
        if used.contains(&old) {
            new_from_old[old] = kept.len();
            kept.push(v);
        }
    }
    for e in &mut edges {
        e.vertices = e.vertices.map(|v| new_from_old[v]);
    }
    for g in &mut gaps {
        if let Gap::OpenEnd { vertex, .. } = g {
            *vertex = new_from_old[*vertex];
        }
    }
    Skeleton {
        vertices: kept,
        edges,
        gaps,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> AssembleParams {
        AssembleParams::default()
    }

    #[test]
    fn a_piece_between_two_vertices_seen_mostly_is_one_edge() {
        let segs = line_segments(&[(0.0, 0), (2.0, 1)], &[(0.1, 0.9), (1.2, 1.95)], &params());
        assert_eq!(segs.len(), 1);
        assert!(matches!(segs[0], [End::Vertex(0), End::Vertex(1)]));
    }

    #[test]
    fn an_occluded_middle_is_not_bridged_when_it_is_most_of_the_piece() {
        let segs = line_segments(&[(0.0, 0), (4.0, 1)], &[(0.0, 0.8), (3.3, 4.0)], &params());
        assert_eq!(segs.len(), 2);
        assert!(matches!(segs[0], [End::Vertex(0), End::Open(_)]));
        assert!(matches!(segs[1], [End::Open(_), End::Vertex(1)]));
    }

    #[test]
    fn a_line_without_vertices_keeps_its_observed_parts_with_open_ends() {
        let segs = line_segments(&[], &[(0.0, 1.0), (1.5, 1.52), (2.0, 3.0)], &params());
        assert_eq!(segs.len(), 2);
        assert!(segs
            .iter()
            .all(|s| matches!(s, [End::Open(_), End::Open(_)])));
    }

    #[test]
    fn an_overshoot_past_the_last_vertex_is_dropped() {
        let segs = line_segments(&[(0.0, 0), (1.0, 1)], &[(-0.02, 1.03)], &params());
        assert_eq!(segs.len(), 1);
    }
}
