//! Geometry metrics (AirPlanes' `compute_point_cloud_metrics`): nearest-neighbour distances
//! between the predicted and ground-truth samples, clipped, and from them accuracy,
//! completeness, Chamfer distance, precision, recall and F-score. Also owns the k-d tree wrapper
//! that the planar and segmentation metrics reuse. Sampling lives in `sampling`.

use glam::DVec3;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use crate::model::geometry::PlaneFrame;

/// A k-d tree over a fixed point set (kiddo's immutable tree: the fastest for build-once,
/// query-many, which is all evaluation does).
pub struct PointIndex {
    kind: IndexKind,
}

enum IndexKind {
    Solid(ImmutableKdTree<f64, 3>),
    /// Points that all lie on one plane. For them the nearest point in 3D is the nearest point
    /// to the query's projection in plane coordinates (the height above the plane is the same
    /// for all), and a 2D search stays cheap however far the query is from the plane, where a
    /// 3D search visits every point within that distance: thousands for a missing wall.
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

    /// An index for points drawn on the plane n . x + d = 0: the fast planar search when they
    /// do lie on it, the general one otherwise. Results are the same either way.
    pub fn on_plane(points: &[[f64; 3]], normal: DVec3, d: f64) -> Option<Self> {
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

    /// (distance, index of the nearest indexed point).
    pub fn nearest(&self, query: &[f64; 3]) -> (f64, usize) {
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

/// Nearest distances from each query point to an indexed set, clipped at `max_dist` (as
/// AirPlanes does: its search starts at max_dist, so a farther neighbour reads as max_dist),
/// with the index of the nearest point. An absent index (empty set) gives max_dist everywhere
/// and no neighbour.
pub struct Nearest {
    pub distances: Vec<f64>,
    pub indices: Vec<Option<usize>>,
}

pub fn nearest_all(index: Option<&PointIndex>, queries: &[[f64; 3]], max_dist: f64) -> Nearest {
    let Some(index) = index else {
        return Nearest {
            distances: vec![max_dist; queries.len()],
            indices: vec![None; queries.len()],
        };
    };
    // Chunks of a few thousand queries keep rayon's overhead negligible next to the tree walks.
    let pairs: Vec<(f64, usize)> = queries
        .par_iter()
        .with_min_len(4096)
        .map(|q| index.nearest(q))
        .collect();
    Nearest {
        distances: pairs.iter().map(|&(d, _)| d.min(max_dist)).collect(),
        indices: pairs.iter().map(|&(_, i)| Some(i)).collect(),
    }
}

/// The whole-scene geometry scores, in metres and fractions (the report converts units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GeometryScores {
    pub accuracy: f64,
    pub completeness: f64,
    pub chamfer: f64,
    pub precision: f64,
    pub recall: f64,
    pub fscore: f64,
}

/// Scores from the two directions of clipped nearest distances: `pred_to_gt` for each
/// predicted point, `gt_to_pred` for each ground-truth point. An empty prediction scores
/// max_dist and zero, as in AirPlanes.
pub fn scores(
    pred_to_gt: &[f64],
    gt_to_pred: &[f64],
    threshold: f64,
    max_dist: f64,
) -> GeometryScores {
    if pred_to_gt.is_empty() {
        return GeometryScores {
            accuracy: max_dist,
            completeness: max_dist,
            chamfer: max_dist,
            precision: 0.0,
            recall: 0.0,
            fscore: 0.0,
        };
    }
    let accuracy = mean(pred_to_gt);
    let completeness = mean(gt_to_pred);
    let within =
        |d: &[f64]| d.iter().filter(|&&x| x <= threshold).count() as f64 / d.len().max(1) as f64;
    let (precision, recall) = (within(pred_to_gt), within(gt_to_pred));
    let fscore = if precision + recall > 0.0 {
        2.0 * precision * recall / (precision + recall)
    } else {
        0.0
    };
    GeometryScores {
        accuracy,
        completeness,
        chamfer: 0.5 * (accuracy + completeness),
        precision,
        recall,
        fscore,
    }
}

pub fn mean(values: &[f64]) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.iter().sum::<f64>() / values.len() as f64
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

    #[test]
    fn the_planar_search_finds_the_same_neighbours_as_the_general_one() {
        // Points on the tilted plane through (0, 0, 1) with normal (0, 0.6, 0.8).
        let n = DVec3::new(0.0, 0.6, 0.8);
        let frame = PlaneFrame::new(n, -0.8);
        let points: Vec<[f64; 3]> = (0..400)
            .map(|k| {
                frame
                    .to_3d(glam::DVec2::new(
                        (k % 20) as f64 * 0.1,
                        (k / 20) as f64 * 0.13,
                    ))
                    .to_array()
            })
            .collect();
        let flat = PointIndex::on_plane(&points, n, -0.8).unwrap();
        let solid = PointIndex::new(&points).unwrap();
        assert!(matches!(flat.kind, IndexKind::Flat { .. }));
        for q in [[0.3, 0.2, 1.5], [-2.0, 4.0, -1.0], [0.95, 1.1, 0.2]] {
            let (a, b) = (flat.nearest(&q), solid.nearest(&q));
            assert!((a.0 - b.0).abs() < 1e-12, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn points_off_the_plane_fall_back_to_the_general_search() {
        let index =
            PointIndex::on_plane(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.1]], DVec3::Z, 0.0).unwrap();
        assert!(matches!(index.kind, IndexKind::Solid(_)));
        assert_eq!(index.nearest(&[1.0, 0.0, 0.2]).1, 1);
    }

    #[test]
    fn distances_are_clipped_at_the_maximum() {
        let index = PointIndex::new(&[[0.0, 0.0, 0.0]]).unwrap();
        let near = nearest_all(Some(&index), &[[0.5, 0.0, 0.0], [5.0, 0.0, 0.0]], 1.0);
        assert_eq!(near.distances, vec![0.5, 1.0]);
    }

    #[test]
    fn fscore_is_the_harmonic_mean_of_precision_and_recall() {
        // Precision 1/2 (one of two predicted points within 5 cm), recall 1 (the one GT point).
        let s = scores(&[0.01, 0.2], &[0.01], 0.05, 1.0);
        assert!((s.precision - 0.5).abs() < 1e-12 && (s.recall - 1.0).abs() < 1e-12);
        assert!((s.fscore - 2.0 / 3.0).abs() < 1e-12);
        assert!((s.chamfer - 0.5 * (0.105 + 0.01)).abs() < 1e-12);
    }

    #[test]
    fn an_empty_prediction_scores_the_worst_values() {
        let s = scores(&[], &[1.0, 1.0], 0.05, 1.0);
        assert_eq!((s.chamfer, s.fscore), (1.0, 0.0));
    }
}
