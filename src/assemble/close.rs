//! Gap closing (beyond the paper, which leaves unobserved corners open, its limitation (b)):
//! where an edge stops short of a corner that the planes imply, the corner is inferred and the
//! edge extended to it, and fusion then trims the planes' polygons to the closed loop.
//!
//! Two rules, each only on strong evidence and never inventing a plane:
//! - **corner**: an open end of the line of planes a, b, and a third plane c whose point
//!   P = a ∩ b ∩ c lies ahead of the end (at most `close_max_extend_m` beyond it, or behind
//!   it by no more than the snap distance) and within `close_max_dist_m` of the observed
//!   (fused) region of each of a, b and c. All open ends that close at one triple share one
//!   new vertex; an existing vertex that close by is reused.
//! - **bridge**: two open ends of one line facing each other across at most
//!   `bridge_max_m` (an occluder hid a short stretch): the two pieces become one edge.
//!
//! Every element made this way is marked inferred, and every candidate, closed or not, is a
//! `Closing` in the assembly report with its evidence. The user's corner decisions (keyed by
//! the plane triple) override the evidence rule: Reject keeps the gap, Accept closes it
//! whenever the geometry allows.

use std::collections::{BTreeMap, BTreeSet};

use geo::{Contains, Distance, Euclidean, MultiPolygon, Point};
use glam::DVec3;
use serde::{Deserialize, Serialize};

use super::decisions::{Decision, Decisions};
use super::lines::{Edge, Skeleton, Vertex};
use super::{AssembleParams, Gap};
use crate::model::geometry::Plane;
use crate::model::geometry::{three_plane_point, PlaneFrame};

/// Why a candidate closing was or was not made.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClosingVerdict {
    Closed,
    /// Closed because the user accepted the corner, the evidence rule aside.
    Accepted,
    Rejected,
    /// Some plane's observed region is further from the point than `close_max_dist_m`.
    WeakEvidence,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClosingKind {
    Corner,
    Bridge,
}

/// One candidate closing and its evidence.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Closing {
    pub kind: ClosingKind,
    /// The corner's three planes, ascending; for a bridge, the line's two planes.
    pub planes: Vec<usize>,
    pub position: [f64; 3],
    /// The open ends it closes (positions before closing) and how far each moved, metres.
    pub ends: Vec<[f64; 3]>,
    pub moved_m: Vec<f64>,
    /// Distance from the corner to each plane's observed region (same order as `planes`);
    /// for a bridge, the gap's length.
    pub evidence_m: Vec<f64>,
    pub decision: Decision,
    pub verdict: ClosingVerdict,
}

impl Closing {
    pub fn closed(&self) -> bool {
        matches!(
            self.verdict,
            ClosingVerdict::Closed | ClosingVerdict::Accepted
        )
    }
}

/// The observed region of each plane, in its frame, for the evidence rule.
pub struct Regions<'a> {
    pub frames: &'a [PlaneFrame],
    pub fused: &'a [MultiPolygon<f64>],
}

impl Regions<'_> {
    /// Distance from a point on plane `i` to its observed region (0 inside); infinite when
    /// nothing of it was observed.
    fn distance(&self, i: usize, x: DVec3) -> f64 {
        let q = self.frames[i].to_2d(x);
        let p = Point::new(q.x, q.y);
        let region = &self.fused[i];
        if region.0.is_empty() {
            return f64::INFINITY;
        }
        if region.contains(&p) {
            return 0.0;
        }
        Euclidean.distance(&p, region)
    }
}

/// One open end: its vertex, the edge it ends, and the edge's other vertex.
#[derive(Clone, Copy, Debug)]
struct OpenEnd {
    vertex: usize,
    edge: usize,
    other: usize,
    planes: [usize; 2],
}

fn open_ends(sk: &Skeleton) -> Vec<OpenEnd> {
    let mut out = Vec::new();
    for g in &sk.gaps {
        let Gap::OpenEnd { vertex, planes, .. } = g else {
            continue;
        };
        let users: Vec<usize> = (0..sk.edges.len())
            .filter(|&e| sk.edges[e].vertices.contains(vertex))
            .collect();
        // An open end belongs to exactly one edge; anything else was already joined.
        if let [edge] = users[..] {
            let [v0, v1] = sk.edges[edge].vertices;
            out.push(OpenEnd {
                vertex: *vertex,
                edge,
                other: if v0 == *vertex { v1 } else { v0 },
                planes: *planes,
            });
        }
    }
    out
}

/// A corner an open end could close at: its three planes (ascending), the point, and the
/// distance from the point to each plane's observed region.
#[derive(Clone, Copy, Debug)]
struct Candidate {
    triple: [usize; 3],
    point: DVec3,
    dist: [f64; 3],
}

impl Candidate {
    fn worst(&self) -> f64 {
        self.dist.iter().copied().fold(0.0, f64::max)
    }
}

/// The best corner candidate for one open end: the third plane whose point has the strongest
/// evidence (the smallest largest distance to the three planes' observed regions).
fn corner_candidate(
    end: &OpenEnd,
    sk: &Skeleton,
    planes: &[Plane],
    regions: &Regions,
    params: &AssembleParams,
) -> Option<Candidate> {
    let u = sk.vertices[end.vertex].position;
    let w = sk.vertices[end.other].position;
    let length = u.distance(w);
    if length < 1e-9 {
        return None;
    }
    let dir = (u - w) / length;
    let [a, b] = end.planes;
    let min_sin = params.min_angle_deg.to_radians().sin();
    let mut best: Option<Candidate> = None;
    for c in 0..planes.len() {
        if c == a || c == b {
            continue;
        }
        // The line must cross c at a usable angle, or the point is ill-defined.
        if planes[c].normal.dot(dir).abs() < min_sin {
            continue;
        }
        let Some(p) = three_plane_point([a, b, c].map(|i| planes[i])) else {
            continue;
        };
        let s = (p - u).dot(dir);
        if s > params.close_max_extend_m
            || s < -params.snap_m
            || (p - w).dot(dir) < params.min_edge_m
        {
            continue;
        }
        // Another vertex of this line between the end and the point: the end is not the
        // line's last, so the corner would jump over it.
        let jumps = sk.vertices.iter().enumerate().any(|(k, v)| {
            k != end.vertex && v.planes.contains(&a) && v.planes.contains(&b) && {
                let t = (v.position - u).dot(dir);
                t > 1e-9 && t < s - 1e-9
            }
        });
        if jumps {
            continue;
        }
        let mut t = [a, b, c];
        t.sort_unstable();
        let c = Candidate {
            triple: t,
            point: p,
            dist: t.map(|i| regions.distance(i, p)),
        };
        if best.as_ref().is_none_or(|b| c.worst() < b.worst()) {
            best = Some(c);
        }
    }
    best
}

/// Closes the skeleton's gaps where the evidence is strong (see the module note); returns the
/// closed skeleton and every candidate considered.
pub fn close_gaps(
    mut sk: Skeleton,
    planes: &[Plane],
    regions: &Regions,
    decisions: &Decisions,
    params: &AssembleParams,
) -> (Skeleton, Vec<Closing>) {
    let mut closings = Vec::new();
    let mut closed_vertices: BTreeSet<usize> = BTreeSet::new();
    // Corners first: group the open ends by the triple they would close at.
    let mut by_triple: BTreeMap<[usize; 3], Vec<(OpenEnd, Candidate)>> = BTreeMap::new();
    for end in open_ends(&sk) {
        if let Some(c) = corner_candidate(&end, &sk, planes, regions, params) {
            by_triple.entry(c.triple).or_default().push((end, c));
        }
    }
    for (triple, ends) in by_triple {
        let decision = decisions.corner(triple);
        let point = three_plane_point(triple.map(|i| planes[i])).unwrap_or(ends[0].1.point);
        let dist = ends[0].1.dist;
        let strong = dist.iter().all(|&d| d <= params.close_max_dist_m);
        let verdict = match decision {
            Decision::Reject => ClosingVerdict::Rejected,
            Decision::Accept => ClosingVerdict::Accepted,
            Decision::Auto if strong => ClosingVerdict::Closed,
            Decision::Auto => ClosingVerdict::WeakEvidence,
        };
        let closing = Closing {
            kind: ClosingKind::Corner,
            planes: triple.to_vec(),
            position: point.to_array(),
            ends: ends
                .iter()
                .map(|e| sk.vertices[e.0.vertex].position.to_array())
                .collect(),
            moved_m: ends
                .iter()
                .map(|e| sk.vertices[e.0.vertex].position.distance(point))
                .collect(),
            evidence_m: dist.to_vec(),
            decision,
            verdict,
        };
        if closing.closed() {
            let target = existing_vertex(&sk, point, params.vertex_merge_m).unwrap_or_else(|| {
                sk.vertices.push(Vertex {
                    position: point,
                    planes: triple.to_vec(),
                    inferred: true,
                });
                sk.vertices.len() - 1
            });
            let v = &mut sk.vertices[target];
            v.planes.extend(triple);
            v.planes.sort_unstable();
            v.planes.dedup();
            for (end, ..) in &ends {
                let e = &mut sk.edges[end.edge];
                for x in e.vertices.iter_mut().filter(|x| **x == end.vertex) {
                    *x = target;
                }
                e.inferred = true;
                closed_vertices.insert(end.vertex);
            }
        }
        closings.push(closing);
    }
    bridge(&mut sk, &mut closings, &mut closed_vertices, params);
    sk.gaps.retain(|g| match g {
        Gap::OpenEnd { vertex, .. } => !closed_vertices.contains(vertex),
        _ => true,
    });
    // Edges that collapsed onto one vertex (an end closed onto the other end) are dropped.
    sk.edges.retain(|e| e.vertices[0] != e.vertices[1]);
    (
        super::lines::compact(sk.vertices, sk.edges, sk.gaps),
        closings,
    )
}

fn existing_vertex(sk: &Skeleton, x: DVec3, radius: f64) -> Option<usize> {
    sk.vertices
        .iter()
        .enumerate()
        .filter(|(_, v)| v.planes.len() >= 3 && v.position.distance(x) <= radius)
        .min_by(|a, b| {
            a.1.position
                .distance(x)
                .total_cmp(&b.1.position.distance(x))
        })
        .map(|(k, _)| k)
}

/// Joins two pieces of one line whose open ends face each other across a short gap.
fn bridge(
    sk: &mut Skeleton,
    closings: &mut Vec<Closing>,
    closed_vertices: &mut BTreeSet<usize>,
    params: &AssembleParams,
) {
    let ends: Vec<OpenEnd> = open_ends(sk)
        .into_iter()
        .filter(|e| !closed_vertices.contains(&e.vertex))
        .collect();
    let mut used: BTreeSet<usize> = BTreeSet::new();
    for (i, x) in ends.iter().enumerate() {
        for y in &ends[i + 1..] {
            if x.planes != y.planes
                || x.edge == y.edge
                || used.contains(&x.edge)
                || used.contains(&y.edge)
            {
                continue;
            }
            let (ux, wx) = (
                sk.vertices[x.vertex].position,
                sk.vertices[x.other].position,
            );
            let (uy, wy) = (
                sk.vertices[y.vertex].position,
                sk.vertices[y.other].position,
            );
            let gap = ux.distance(uy);
            // Facing: each open end points at the other, and the far ends lie outside.
            let facing = (ux - wx).dot(uy - ux) > 0.0 && (uy - wy).dot(ux - uy) > 0.0;
            if !facing || gap > params.bridge_max_m {
                continue;
            }
            used.insert(x.edge);
            used.insert(y.edge);
            sk.edges[x.edge] = Edge {
                vertices: [x.other, y.other],
                planes: x.planes,
                inferred: true,
            };
            // The other piece collapses and is dropped with the collapsed edges.
            sk.edges[y.edge].vertices = [y.other, y.other];
            closed_vertices.insert(x.vertex);
            closed_vertices.insert(y.vertex);
            closings.push(Closing {
                kind: ClosingKind::Bridge,
                planes: x.planes.to_vec(),
                position: (0.5 * (ux + uy)).to_array(),
                ends: vec![ux.to_array(), uy.to_array()],
                moved_m: vec![gap, gap],
                evidence_m: vec![gap],
                decision: Decision::Auto,
                verdict: ClosingVerdict::Closed,
            });
        }
    }
}
