//! Nearest-neighbour searches over sampled points, exact and fast also when the nearest sample
//! is far away (a missing wall, a prediction 50 cm off), which is where a plain 3D k-d tree
//! slows down: it visits every sample within the query distance, thousands of them. Samples
//! drawn on planes are searched per plane instead, in plane coordinates, and planes are tried
//! in order of a cheap lower bound. The metrics built on these distances live in `geometry`,
//! `planar` and `mod.rs`.

use std::collections::BTreeMap;

use glam::DVec3;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use super::sampling::SampledCloud;
use crate::model::geometry::PlaneFrame;

/// Plane equations (normal, d) by plane id, of the planes a cloud was drawn on.
pub type PlaneTable = BTreeMap<u32, (DVec3, f64)>;

/// Anything that answers "which indexed point is nearest to this query, and how far is it".
pub trait NearestSearch: Sync {
    /// (distance, index of the nearest point).
    fn nearest(&self, query: &[f64; 3]) -> (f64, usize);
}

/// A k-d tree over a fixed point set (kiddo's immutable tree: the fastest for build-once,
/// query-many, which is all evaluation does).
pub struct PointIndex {
    kind: IndexKind,
}

enum IndexKind {
    Solid(ImmutableKdTree<f64, 3>),
    /// Points that all lie on one plane. For them the nearest point in 3D is the nearest point
    /// to the query's projection in plane coordinates (the height above the plane is the same
    /// for all), and that 2D search stays cheap however far the query is from the plane.
    Flat {
        frame: PlaneFrame,
        tree: ImmutableKdTree<f64, 2>,
        points: Vec<[f64; 3]>,
    },
}

/// Points farther than this from the plane they were drawn on make a set count as not flat.
const FLAT_TOLERANCE: f64 = 1e-6;

impl PointIndex {
    /// None for an empty point set, which has no nearest neighbour to offer.
    pub fn new(points: &[[f64; 3]]) -> Option<Self> {
        if points.is_empty() {
            return None;
        }
        // Construction fails only for an empty input or more than u32::MAX points.
        let tree = ImmutableKdTree::new_from_slice(points).ok()?;
        Some(PointIndex {
            kind: IndexKind::Solid(tree),
        })
    }

    /// An index for points drawn on the plane n . x + d = 0: the planar search when they do
    /// lie on it, the general one otherwise. Results are the same either way.
    pub fn on_plane(points: &[[f64; 3]], plane: Option<(DVec3, f64)>) -> Option<Self> {
        let Some((normal, d)) = plane else {
            return Self::new(points);
        };
        let frame = PlaneFrame::new(normal, d);
        let flat = points
            .iter()
            .all(|p| frame.distance(DVec3::from(*p)).abs() <= FLAT_TOLERANCE);
        if !flat || points.is_empty() {
            return Self::new(points);
        }
        let projected: Vec<[f64; 2]> = points
            .iter()
            .map(|p| frame.to_2d(DVec3::from(*p)).to_array())
            .collect();
        let tree = ImmutableKdTree::new_from_slice(&projected).ok()?;
        Some(PointIndex {
            kind: IndexKind::Flat {
                frame,
                tree,
                points: points.to_vec(),
            },
        })
    }
}

impl NearestSearch for PointIndex {
    fn nearest(&self, query: &[f64; 3]) -> (f64, usize) {
        match &self.kind {
            IndexKind::Solid(tree) => {
                let hit = tree
                    .query(query)
                    .nearest_one::<SquaredEuclidean<f64>>()
                    .execute();
                (hit.distance.sqrt(), hit.item as usize)
            }
            IndexKind::Flat {
                frame,
                tree,
                points,
            } => {
                let q = DVec3::from(*query);
                let hit = tree
                    .query(&frame.to_2d(q).to_array())
                    .nearest_one::<SquaredEuclidean<f64>>()
                    .execute();
                let k = hit.item as usize;
                // The distance is measured in 3D so that a point's own copy reads exactly 0.
                (q.distance(DVec3::from(points[k])), k)
            }
        }
    }
}

/// The samples of one plane id, indexed, with what bounds distances to them from below.
pub struct PlaneGroup {
    pub id: u32,
    pub points: Vec<[f64; 3]>,
    pub index: PointIndex,
    lo: DVec3,
    hi: DVec3,
    plane: Option<(DVec3, f64)>,
}

impl PlaneGroup {
    pub fn new(id: u32, points: Vec<[f64; 3]>, plane: Option<(DVec3, f64)>) -> Option<Self> {
        let index = PointIndex::on_plane(&points, plane)?;
        let (lo, hi) = points
            .iter()
            .fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(DVec3::from(*p)), hi.max(DVec3::from(*p)))
            });
        // The plane bound holds only if the points do lie on the plane.
        let plane = plane.filter(|_| matches!(index.kind, IndexKind::Flat { .. }));
        Some(PlaneGroup {
            id,
            points,
            index,
            lo,
            hi,
            plane,
        })
    }

    /// A lower bound of the distance from x to any of the group's points: they all lie in the
    /// bounding box (and on the plane, when flat), so neither distance exceeds the true one.
    pub fn lower_bound(&self, x: DVec3) -> f64 {
        let outside = (self.lo - x).max(x - self.hi).max(DVec3::ZERO).length();
        let off_plane = self.plane.map_or(0.0, |(n, d)| (n.dot(x) + d).abs());
        outside.max(off_plane)
    }
}

/// Splits a cloud by plane id (ascending), indexing each part.
pub fn plane_groups(cloud: &SampledCloud, planes: &PlaneTable) -> Vec<(PlaneGroup, Vec<usize>)> {
    let mut by_id: BTreeMap<u32, (Vec<[f64; 3]>, Vec<usize>)> = BTreeMap::new();
    for (k, (p, id)) in cloud.points.iter().zip(&cloud.plane_ids).enumerate() {
        let entry = by_id.entry(*id).or_default();
        entry.0.push(*p);
        entry.1.push(k);
    }
    by_id
        .into_iter()
        .collect::<Vec<_>>()
        .into_par_iter()
        .filter_map(|(id, (points, cloud_from_group))| {
            let group = PlaneGroup::new(id, points, planes.get(&id).copied())?;
            Some((group, cloud_from_group))
        })
        .collect()
}

/// The whole cloud, searched plane by plane: the group with the smallest lower bound first,
/// then every group whose bound is below the best distance so far. Exact, since a skipped
/// group cannot hold a nearer point.
pub struct SurfaceIndex {
    groups: Vec<PlaneGroup>,
    cloud_from_group: Vec<Vec<usize>>,
}

impl SurfaceIndex {
    /// None for an empty cloud.
    pub fn new(cloud: &SampledCloud, planes: &PlaneTable) -> Option<Self> {
        let (groups, cloud_from_group) = plane_groups(cloud, planes).into_iter().unzip();
        let index = SurfaceIndex {
            groups,
            cloud_from_group,
        };
        (!index.groups.is_empty()).then_some(index)
    }
}

impl NearestSearch for SurfaceIndex {
    fn nearest(&self, query: &[f64; 3]) -> (f64, usize) {
        let x = DVec3::from(*query);
        // Two passes over the bounds rather than a sort: no allocation per query, and after
        // the most promising group almost every other one is skipped by its bound.
        let first = (0..self.groups.len())
            .map(|g| (self.groups[g].lower_bound(x), g))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .map(|(_, g)| g)
            .unwrap_or(0);
        let (mut best, k) = self.groups[first].index.nearest(query);
        let mut best_at = (first, k);
        for (g, group) in self.groups.iter().enumerate() {
            if g == first || group.lower_bound(x) >= best {
                continue;
            }
            let (d, k) = group.index.nearest(query);
            if d < best {
                best = d;
                best_at = (g, k);
            }
        }
        (best, self.cloud_from_group[best_at.0][best_at.1])
    }
}

/// Nearest distances from each query point to an indexed set, clipped at `max_dist` (as
/// AirPlanes does: its search starts at max_dist, so a farther neighbour reads as max_dist),
/// with the index of the nearest point. An absent index (empty set) gives max_dist everywhere
/// and no neighbour.
pub struct Nearest {
    pub distances: Vec<f64>,
    pub indices: Vec<Option<usize>>,
}

pub fn nearest_all(
    index: Option<&impl NearestSearch>,
    queries: &[[f64; 3]],
    max_dist: f64,
) -> Nearest {
    let Some(index) = index else {
        return Nearest {
            distances: vec![max_dist; queries.len()],
            indices: vec![None; queries.len()],
        };
    };
    // Chunks of a thousand queries keep rayon's overhead negligible next to the searches.
    let pairs: Vec<(f64, usize)> = queries
        .par_iter()
        .with_min_len(1024)
        .map(|q| index.nearest(q))
        .collect();
    Nearest {
        distances: pairs.iter().map(|&(d, _)| d.min(max_dist)).collect(),
        indices: pairs.iter().map(|&(_, i)| Some(i)).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_neighbours_are_exact_on_a_small_grid() {
        let grid: Vec<[f64; 3]> = (0..10)
            .flat_map(|i| (0..10).map(move |j| [i as f64, j as f64, 0.0]))
            .collect();
        let index = PointIndex::new(&grid).unwrap();
        let (d, i) = index.nearest(&[3.2, 4.1, 0.5]);
        assert_eq!(grid[i], [3.0, 4.0, 0.0]);
        assert!((d - (0.04f64 + 0.01 + 0.25).sqrt()).abs() < 1e-12);
    }

    /// 400 points on the tilted plane through (0, 0, 1) with normal (0, 0.6, 0.8).
    fn tilted() -> (Vec<[f64; 3]>, (DVec3, f64)) {
        let n = DVec3::new(0.0, 0.6, 0.8);
        let frame = PlaneFrame::new(n, -0.8);
        let points = (0..400)
            .map(|k| {
                let q = glam::DVec2::new((k % 20) as f64 * 0.1, (k / 20) as f64 * 0.13);
                frame.to_3d(q).to_array()
            })
            .collect();
        (points, (n, -0.8))
    }

    const QUERIES: [[f64; 3]; 4] = [
        [0.3, 0.2, 1.5],
        [-2.0, 4.0, -1.0],
        [0.93, 1.1, 0.2],
        [7.0, -3.0, 2.0],
    ];

    #[test]
    fn the_planar_search_finds_the_same_neighbours_as_the_general_one() {
        let (points, plane) = tilted();
        let flat = PointIndex::on_plane(&points, Some(plane)).unwrap();
        let solid = PointIndex::new(&points).unwrap();
        assert!(matches!(flat.kind, IndexKind::Flat { .. }));
        for q in QUERIES {
            let (a, b) = (flat.nearest(&q), solid.nearest(&q));
            assert!((a.0 - b.0).abs() < 1e-12, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn points_off_the_plane_fall_back_to_the_general_search() {
        let points = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.1]];
        let index = PointIndex::on_plane(&points, Some((DVec3::Z, 0.0))).unwrap();
        assert!(matches!(index.kind, IndexKind::Solid(_)));
        assert_eq!(index.nearest(&[1.0, 0.0, 0.2]).1, 1);
    }

    #[test]
    fn the_surface_search_agrees_with_one_tree_over_all_points() {
        // The tilted patch (plane 3), a floor patch (plane 8) and a few points of unknown
        // plane (id 9), interleaved in the cloud.
        let (tilted, plane) = tilted();
        let floor: Vec<[f64; 3]> = (0..100)
            .map(|k| [(k % 10) as f64 * 0.3 - 1.0, (k / 10) as f64 * 0.3, 0.0])
            .collect();
        let loose = [[2.0, 2.0, 2.0], [0.5, -1.0, 0.7]];
        let mut cloud = SampledCloud::default();
        for k in 0..400 {
            cloud.points.push(tilted[k]);
            cloud.plane_ids.push(3);
            if k < 100 {
                cloud.points.push(floor[k]);
                cloud.plane_ids.push(8);
            }
            if k < 2 {
                cloud.points.push(loose[k]);
                cloud.plane_ids.push(9);
            }
        }
        let planes = PlaneTable::from([(3, plane), (8, (DVec3::Z, 0.0))]);
        let surface = SurfaceIndex::new(&cloud, &planes).unwrap();
        let all = PointIndex::new(&cloud.points).unwrap();
        for q in QUERIES.iter().chain(&[[2.0, 2.0, 1.9], [0.0, 0.5, 0.05]]) {
            let (a, b) = (surface.nearest(q), all.nearest(q));
            assert!((a.0 - b.0).abs() < 1e-12, "{q:?}: {a:?} vs {b:?}");
            assert_eq!(cloud.points[a.1], cloud.points[b.1], "{q:?}");
        }
    }

    #[test]
    fn distances_are_clipped_at_the_maximum() {
        let index = PointIndex::new(&[[0.0, 0.0, 0.0]]).unwrap();
        let near = nearest_all(Some(&index), &[[0.5, 0.0, 0.0], [5.0, 0.0, 0.0]], 1.0);
        assert_eq!(near.distances, vec![0.5, 1.0]);
    }
}
