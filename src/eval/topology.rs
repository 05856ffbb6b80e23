//! Topology F-scores: how many predicted vertices, edges and planes can be paired one-to-one
//! with ground-truth ones within a distance threshold (the paper's Table 2). Pairing is a
//! maximum matching that, among maximum matchings, has the least total distance, solved by
//! Kuhn-Munkres (pathfinding) on each connected group of candidate pairs. Distances:
//! vertices, Euclidean; edges, the larger end point distance under the better of the two end
//! point orders; planes, normals within an angle and the mean symmetric distance between points
//! sampled on each plane's polygons and the other plane's polygons. Point-cloud metrics live in
//! `geometry` and `planar`.

use std::collections::HashMap;

use geo::{Coord, Distance, Euclidean, Point, Polygon};
use glam::DVec3;
use pathfinding::kuhn_munkres::kuhn_munkres;
use pathfinding::matrix::Matrix;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::sampling::sample_plane;
use crate::model::geometry::PlaneFrame;
use crate::model::StructuredModel;

/// Counts behind one F-score: predicted and GT elements, and how many were paired.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct MatchCounts {
    pub pred: usize,
    pub gt: usize,
    pub matched: usize,
}

impl MatchCounts {
    /// 2PR / (P + R) = 2 matched / (pred + gt); 1 when both sides are empty (nothing to find,
    /// nothing wrong), so that JSON never holds NaN.
    pub fn fscore(&self) -> f64 {
        if self.pred + self.gt == 0 {
            return 1.0;
        }
        2.0 * self.matched as f64 / (self.pred + self.gt) as f64
    }
}

/// The scores at one threshold.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TopologyScores {
    pub vertex_f: f64,
    pub edge_f: f64,
    pub plane_f: f64,
    pub vertices: MatchCounts,
    pub edges: MatchCounts,
    pub planes: MatchCounts,
}

pub struct TopologyParams<'a> {
    pub thresholds: &'a [f64],
    /// Largest angle between two plane normals (unoriented) that may be paired, in degrees.
    pub plane_angle_deg: f64,
    /// Points sampled on each plane for the plane distance.
    pub plane_samples: usize,
    pub seed: u64,
}

/// Planes with a polygon. A plane without one (merged into another, or never bounded) keeps
/// its id in a model but has no surface, so it is no predicted plane: counting it would make
/// every merge of a duplicate a false positive.
fn bounded(m: &StructuredModel) -> usize {
    m.planes.iter().filter(|p| !p.polygons.is_empty()).count()
}

/// One scores entry per threshold, in the order given.
pub fn topology_scores(
    pred: &StructuredModel,
    gt: &StructuredModel,
    params: &TopologyParams,
) -> Vec<TopologyScores> {
    let max_threshold = params.thresholds.iter().copied().fold(0.0, f64::max);
    let vertex_pairs = vertex_pairs(pred, gt, max_threshold);
    let edge_pairs = edge_pairs(pred, gt, max_threshold);
    let plane_pairs = plane_pairs(pred, gt, max_threshold, params);
    // `ids`: the sizes of the index spaces the pairs refer to; `n`: the elements counted.
    // They differ for planes, where an unbounded plane keeps its index but is not counted
    // (it has no samples, so it is in no pair).
    let counts = |pairs: &[Pair], ids: (usize, usize), n: (usize, usize), t: f64| MatchCounts {
        pred: n.0,
        gt: n.1,
        matched: max_matching(ids.0, ids.1, pairs, t),
    };
    params
        .thresholds
        .iter()
        .map(|&t| {
            let nv = (pred.vertices.len(), gt.vertices.len());
            let vertices = counts(&vertex_pairs, nv, nv, t);
            let ne = (pred.edges.len(), gt.edges.len());
            let edges = counts(&edge_pairs, ne, ne, t);
            let planes = counts(
                &plane_pairs,
                (pred.planes.len(), gt.planes.len()),
                (bounded(pred), bounded(gt)),
                t,
            );
            TopologyScores {
                vertex_f: vertices.fscore(),
                edge_f: edges.fscore(),
                plane_f: planes.fscore(),
                vertices,
                edges,
                planes,
            }
        })
        .collect()
}

/// A candidate pair: (predicted index, GT index, distance).
type Pair = (usize, usize, f64);

/// All pairs within `limit` from a distance function, in parallel over the predicted side.
fn pairs_within(
    n_pred: usize,
    n_gt: usize,
    limit: f64,
    dist: impl Fn(usize, usize) -> Option<f64> + Sync,
) -> Vec<Pair> {
    (0..n_pred)
        .into_par_iter()
        .flat_map_iter(|i| {
            let dist = &dist;
            (0..n_gt).filter_map(move |j| dist(i, j).filter(|d| *d <= limit).map(|d| (i, j, d)))
        })
        .collect()
}

fn positions(model: &StructuredModel) -> Vec<DVec3> {
    model
        .vertices
        .iter()
        .map(|v| DVec3::from(v.position))
        .collect()
}

fn vertex_pairs(pred: &StructuredModel, gt: &StructuredModel, limit: f64) -> Vec<Pair> {
    let (p, g) = (positions(pred), positions(gt));
    pairs_within(p.len(), g.len(), limit, |i, j| Some(p[i].distance(g[j])))
}

/// End points of each edge; None for an edge naming a vertex that does not exist (a model
/// that passed `validate` has none).
fn edge_ends(model: &StructuredModel) -> Vec<Option<[DVec3; 2]>> {
    let index_from_id: HashMap<usize, usize> = model
        .vertices
        .iter()
        .enumerate()
        .map(|(k, v)| (v.id, k))
        .collect();
    let at = |id: usize| {
        index_from_id
            .get(&id)
            .map(|&k| DVec3::from(model.vertices[k].position))
    };
    model
        .edges
        .iter()
        .map(|e| Some([at(e.vertices[0])?, at(e.vertices[1])?]))
        .collect()
}

/// Order-invariant: the better of matching a0-b0/a1-b1 and a0-b1/a1-b0, each scored by its
/// worse end.
pub fn edge_distance(a: [DVec3; 2], b: [DVec3; 2]) -> f64 {
    let straight = a[0].distance(b[0]).max(a[1].distance(b[1]));
    let crossed = a[0].distance(b[1]).max(a[1].distance(b[0]));
    straight.min(crossed)
}

fn edge_pairs(pred: &StructuredModel, gt: &StructuredModel, limit: f64) -> Vec<Pair> {
    let (p, g) = (edge_ends(pred), edge_ends(gt));
    pairs_within(p.len(), g.len(), limit, |i, j| {
        Some(edge_distance(p[i]?, g[j]?))
    })
}

/// What the plane distance needs of one plane: its frame and polygons in plane coordinates
/// (for exact point-to-polygon distances), samples on it, and its bounding box (for pruning).
struct PlaneShape {
    frame: PlaneFrame,
    polygons: Vec<Polygon<f64>>,
    samples: Vec<DVec3>,
    lo: DVec3,
    hi: DVec3,
}

impl PlaneShape {
    fn new(model: &StructuredModel, k: usize, samples: usize, seed: u64) -> Self {
        let plane = &model.planes[k];
        let frame = PlaneFrame::of(&plane.plane);
        let polygons = plane.polygons.iter().map(|p| frame.to_geo(p)).collect();
        let corners = plane
            .polygons
            .iter()
            .flat_map(|p| p.outer.iter())
            .map(|c| DVec3::from(*c));
        let (lo, hi) = corners.fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(lo, hi), c| {
            (lo.min(c), hi.max(c))
        });
        // Each plane gets its own stream so that adding a plane does not move another's samples.
        let samples = sample_plane(plane, samples, seed.wrapping_add(k as u64));
        PlaneShape {
            frame,
            polygons,
            samples,
            lo,
            hi,
        }
    }

    /// Exact distance from a point to the plane's polygons: the in-plane distance from its
    /// projection to the nearest polygon (0 inside) combined with the height above the plane.
    fn distance(&self, x: DVec3) -> f64 {
        let q = self.frame.to_2d(x);
        let p = Point(Coord { x: q.x, y: q.y });
        let in_plane = self
            .polygons
            .iter()
            .map(|poly| Euclidean.distance(&p, poly))
            .fold(f64::INFINITY, f64::min);
        in_plane.hypot(self.frame.distance(x))
    }

    /// The gap between bounding boxes: no point of one is closer than this to the other.
    fn box_gap(&self, other: &PlaneShape) -> f64 {
        (self.lo - other.hi)
            .max(other.lo - self.hi)
            .max(DVec3::ZERO)
            .length()
    }
}

/// Mean over A's samples of the distance to B's polygons, and the same from B to A, averaged.
fn plane_distance(a: &PlaneShape, b: &PlaneShape) -> f64 {
    let one_way = |from: &PlaneShape, to: &PlaneShape| {
        from.samples.iter().map(|x| to.distance(*x)).sum::<f64>() / from.samples.len() as f64
    };
    0.5 * (one_way(a, b) + one_way(b, a))
}

fn plane_pairs(
    pred: &StructuredModel,
    gt: &StructuredModel,
    limit: f64,
    params: &TopologyParams,
) -> Vec<Pair> {
    let shapes = |m: &StructuredModel| -> Vec<PlaneShape> {
        (0..m.planes.len())
            .into_par_iter()
            .map(|k| PlaneShape::new(m, k, params.plane_samples, params.seed))
            .collect()
    };
    let (p, g) = (shapes(pred), shapes(gt));
    let cos_limit = params.plane_angle_deg.to_radians().cos();
    pairs_within(p.len(), g.len(), limit, |i, j| {
        let (a, b) = (&p[i], &g[j]);
        // A normal's sign says which side is seen, not where the surface is, so a flipped but
        // coincident plane still pairs.
        let aligned = a.frame.normal.dot(b.frame.normal).abs() >= cos_limit;
        let possible = !a.samples.is_empty() && !b.samples.is_empty() && a.box_gap(b) <= limit;
        (aligned && possible).then(|| plane_distance(a, b))
    })
}

/// Size of a maximum matching among the pairs within `threshold`, the least total distance
/// among those. Connected groups of candidate pairs are solved apart: no pair joins two groups,
/// so the result is the same as one big assignment, at a fraction of its O(n^3) cost.
fn max_matching(n_pred: usize, n_gt: usize, pairs: &[Pair], threshold: f64) -> usize {
    let within: Vec<Pair> = pairs.iter().copied().filter(|p| p.2 <= threshold).collect();
    // Union-find over predicted nodes 0..n_pred and GT nodes n_pred..n_pred+n_gt.
    let mut parent: Vec<usize> = (0..n_pred + n_gt).collect();
    fn root(parent: &mut [usize], mut x: usize) -> usize {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    }
    for &(i, j, _) in &within {
        let (a, b) = (root(&mut parent, i), root(&mut parent, n_pred + j));
        parent[a] = b;
    }
    let mut groups: HashMap<usize, Vec<Pair>> = HashMap::new();
    for &p in &within {
        let r = root(&mut parent, p.0);
        groups.entry(r).or_default().push(p);
    }
    groups.into_values().map(|g| match_group(&g)).sum()
}

/// Kuhn-Munkres on one group. Weights are integers (the solver needs `Ord`): a large constant
/// per feasible pair minus the distance in micrometres, so any matching with one more pair
/// outweighs every matching with fewer, and among equals the shorter total distance wins.
fn match_group(pairs: &[Pair]) -> usize {
    const PAIR: i64 = 1_000_000_000_000;
    let mut rows: Vec<usize> = pairs.iter().map(|p| p.0).collect();
    let mut cols: Vec<usize> = pairs.iter().map(|p| p.1).collect();
    for v in [&mut rows, &mut cols] {
        v.sort_unstable();
        v.dedup();
    }
    // The solver wants no more rows than columns.
    let transpose = rows.len() > cols.len();
    let (rows, cols) = if transpose {
        (cols, rows)
    } else {
        (rows, cols)
    };
    let row_from_id: HashMap<usize, usize> =
        rows.iter().enumerate().map(|(k, &id)| (id, k)).collect();
    let col_from_id: HashMap<usize, usize> =
        cols.iter().enumerate().map(|(k, &id)| (id, k)).collect();
    let mut weights = Matrix::new(rows.len(), cols.len(), 0i64);
    for &(i, j, d) in pairs {
        let (r, c) = if transpose { (j, i) } else { (i, j) };
        let w = PAIR - (d * 1e6).round() as i64;
        let cell = &mut weights[(row_from_id[&r], col_from_id[&c])];
        *cell = (*cell).max(w);
    }
    let (_, assignment) = kuhn_munkres(&weights);
    assignment
        .iter()
        .enumerate()
        .filter(|&(r, &c)| weights[(r, c)] > 0)
        .count()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edge_distance_ignores_end_point_order_and_takes_the_worse_end() {
        let a = [DVec3::ZERO, DVec3::X];
        let b = [DVec3::X + DVec3::Z * 0.1, DVec3::Z * 0.02];
        assert!((edge_distance(a, b) - 0.1).abs() < 1e-12);
        assert_eq!(edge_distance(a, [a[1], a[0]]), 0.0);
    }

    #[test]
    fn matching_is_one_to_one() {
        // Two predictions near one GT element: only one can pair with it.
        let pairs = [(0, 0, 0.01), (1, 0, 0.02)];
        assert_eq!(max_matching(2, 1, &pairs, 0.05), 1);
    }

    #[test]
    fn matching_prefers_more_pairs_over_shorter_ones() {
        // Greedy by distance would pair p0-g0 (0.01) and leave p1 alone; the maximum pairs
        // p0-g1 and p1-g0.
        let pairs = [(0, 0, 0.01), (0, 1, 0.04), (1, 0, 0.03)];
        assert_eq!(max_matching(2, 2, &pairs, 0.05), 2);
    }

    #[test]
    fn pairs_beyond_the_threshold_do_not_count() {
        let pairs = [(0, 0, 0.06), (1, 1, 0.05)];
        assert_eq!(max_matching(2, 2, &pairs, 0.05), 1);
        assert_eq!(max_matching(2, 2, &pairs, 0.1), 2);
    }

    #[test]
    fn empty_sides_give_an_fscore_of_one_only_when_both_are_empty() {
        assert_eq!(
            MatchCounts {
                pred: 0,
                gt: 0,
                matched: 0
            }
            .fscore(),
            1.0
        );
        assert_eq!(
            MatchCounts {
                pred: 0,
                gt: 3,
                matched: 0
            }
            .fscore(),
            0.0
        );
        assert!(
            (MatchCounts {
                pred: 4,
                gt: 2,
                matched: 2
            }
            .fscore()
                - 2.0 / 3.0)
                .abs()
                < 1e-12
        );
    }
}
