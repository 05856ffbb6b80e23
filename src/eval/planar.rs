//! Planar quality on the largest ground-truth planes (AirPlanes' `compute_planar_metrics`):
//! the K ground-truth planes with the most sampled points are each matched, not one-to-one, to
//! the predicted plane whose points are closest on average (fidelity = that mean GT-to-pred
//! distance), accuracy is the matched plane's mean pred-to-GT distance, and all three numbers
//! are averaged with the GT plane's point count as weight. Works on the clouds `sampling` drew,
//! with the searches of `nearest`; whole-scene distances belong to `geometry`.

use glam::DVec3;
use rayon::prelude::*;

use super::geometry::mean;
use super::nearest::{nearest_all, plane_groups, PlaneGroup, PlaneTable};
use super::sampling::SampledCloud;

/// The planar scores in metres, with the per-plane matches that produced them.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanarScores {
    pub fidelity: f64,
    pub accuracy: f64,
    pub chamfer: f64,
    pub matches: Vec<PlaneMatch>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct PlaneMatch {
    pub gt_plane: u32,
    /// None when the prediction has no plane large enough to take part.
    pub pred_plane: Option<u32>,
    pub gt_points: usize,
    pub fidelity: f64,
    pub accuracy: f64,
}

pub struct PlanarParams {
    /// How many of the largest GT planes are scored (AirPlanes: 20).
    pub top_planes: usize,
    /// Predicted planes with fewer sampled points are left out (AirPlanes drops counts <= 20).
    pub min_pred_points: usize,
    pub max_dist: f64,
}

/// `pred_planes` and `gt_planes` give each plane id's (normal, d); they only make the search
/// faster (bounds to skip planes that cannot win, planar nearest-neighbour searches), the
/// result is the same without them.
pub fn planar_scores(
    pred: &SampledCloud,
    gt: &SampledCloud,
    pred_planes: &PlaneTable,
    gt_planes: &PlaneTable,
    params: &PlanarParams,
) -> PlanarScores {
    let preds: Vec<PlaneGroup> = plane_groups(pred, pred_planes)
        .into_iter()
        .map(|(g, _)| g)
        .filter(|g| g.points.len() >= params.min_pred_points)
        .collect();
    let mut gts: Vec<PlaneGroup> = plane_groups(gt, gt_planes)
        .into_iter()
        .map(|(g, _)| g)
        .collect();
    // Largest first; ties by id so that the choice of the K planes is deterministic.
    gts.sort_by(|a, b| b.points.len().cmp(&a.points.len()).then(a.id.cmp(&b.id)));
    gts.truncate(params.top_planes);

    let matches: Vec<PlaneMatch> = gts
        .iter()
        .map(|g| match_plane(g, &preds, params.max_dist))
        .collect();
    let total: usize = matches.iter().map(|m| m.gt_points).sum();
    let weighted = |f: fn(&PlaneMatch) -> f64| {
        if total == 0 {
            return params.max_dist;
        }
        matches
            .iter()
            .map(|m| f(m) * m.gt_points as f64)
            .sum::<f64>()
            / total as f64
    };
    let fidelity = weighted(|m| m.fidelity);
    let accuracy = weighted(|m| m.accuracy);
    PlanarScores {
        fidelity,
        accuracy,
        chamfer: 0.5 * (fidelity + accuracy),
        matches,
    }
}

/// GT points per block of the exact search: big enough to use both cores, small enough that
/// a losing candidate is dropped after a fraction of its points.
const BLOCK: usize = 4096;

fn match_plane(gt: &PlaneGroup, preds: &[PlaneGroup], max_dist: f64) -> PlaneMatch {
    let no_match = PlaneMatch {
        gt_plane: gt.id,
        pred_plane: None,
        gt_points: gt.points.len(),
        fidelity: max_dist,
        accuracy: max_dist,
    };
    let n = gt.points.len() as f64;
    // Sums of per-point lower bounds first (cheap), then exact distances in increasing order
    // of bound until no remaining candidate can beat the best. A candidate is also dropped
    // part-way once its exact sum so far plus the bounds of its remaining points exceeds the
    // best sum. The argmin is that of trying every plane in full, as AirPlanes does on a GPU.
    let bounds = |p: &PlaneGroup, pts: &[[f64; 3]]| -> f64 {
        pts.iter()
            .map(|x| p.lower_bound(DVec3::from(*x)).min(max_dist))
            .sum()
    };
    let mut order: Vec<(f64, usize)> = preds
        .par_iter()
        .enumerate()
        .map(|(k, p)| (bounds(p, &gt.points), k))
        .collect();
    order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    // The small slack keeps rounding in the bounds from dropping an exact tie.
    let slack = 1e-9 * n;
    let mut best: Option<(f64, usize)> = None;
    for (bound_sum, k) in order {
        if best.is_some_and(|(b, _)| bound_sum - slack > b) {
            break;
        }
        let mut exact = 0.0;
        let mut remaining = bound_sum;
        let mut dropped = false;
        for block in gt.points.chunks(BLOCK) {
            exact += nearest_all(Some(&preds[k].index), block, max_dist)
                .distances
                .iter()
                .sum::<f64>();
            remaining -= bounds(&preds[k], block);
            if best.is_some_and(|(b, _)| exact + remaining - slack > b) {
                dropped = true;
                break;
            }
        }
        // Ties go to the lower index, as a plain loop with a strict `<` would choose.
        if !dropped && best.is_none_or(|(b, j)| exact < b || (exact == b && k < j)) {
            best = Some((exact, k));
        }
    }
    let Some((sum, k)) = best else {
        return no_match;
    };
    let accuracy = mean(&nearest_all(Some(&gt.index), &preds[k].points, max_dist).distances);
    PlaneMatch {
        pred_plane: Some(preds[k].id),
        fidelity: sum / n,
        accuracy,
        ..no_match
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A regular grid of points on z = height over [0, size]^2, all labelled `id`.
    fn patch(id: u32, size: f64, height: f64, n: usize) -> SampledCloud {
        let step = size / (n - 1) as f64;
        let points: Vec<[f64; 3]> = (0..n)
            .flat_map(|i| (0..n).map(move |j| [i as f64 * step, j as f64 * step, height]))
            .collect();
        SampledCloud {
            plane_ids: vec![id; points.len()],
            points,
        }
    }

    fn join(a: SampledCloud, b: SampledCloud) -> SampledCloud {
        SampledCloud {
            points: [a.points, b.points].concat(),
            plane_ids: [a.plane_ids, b.plane_ids].concat(),
        }
    }

    const PARAMS: PlanarParams = PlanarParams {
        top_planes: 20,
        min_pred_points: 21,
        max_dist: 1.0,
    };

    #[test]
    fn each_gt_plane_takes_the_closest_predicted_plane() {
        let gt = patch(0, 1.0, 0.0, 11);
        // Plane 5 lies 2 cm above the GT patch, plane 6 lies 30 cm above.
        let pred = join(patch(5, 1.0, 0.02, 11), patch(6, 1.0, 0.3, 11));
        let s = planar_scores(&pred, &gt, &PlaneTable::new(), &PlaneTable::new(), &PARAMS);
        assert_eq!(s.matches[0].pred_plane, Some(5));
        assert!((s.fidelity - 0.02).abs() < 1e-12 && (s.accuracy - 0.02).abs() < 1e-12);
    }

    #[test]
    fn plane_bounds_do_not_change_the_match() {
        let gt = join(patch(0, 1.0, 0.0, 11), patch(1, 0.5, 0.6, 11));
        let pred = join(patch(5, 1.0, 0.02, 11), patch(6, 1.0, 0.55, 11));
        let planes = PlaneTable::from([(5, (DVec3::Z, -0.02)), (6, (DVec3::Z, -0.55))]);
        let gt_planes = PlaneTable::from([(0, (DVec3::Z, 0.0)), (1, (DVec3::Z, -0.6))]);
        let with = planar_scores(&pred, &gt, &planes, &gt_planes, &PARAMS);
        let without = planar_scores(&pred, &gt, &PlaneTable::new(), &PlaneTable::new(), &PARAMS);
        assert_eq!(with, without);
    }

    #[test]
    fn matching_is_not_one_to_one() {
        // Two GT planes side by side at the same height, one predicted plane covering both.
        let left = patch(0, 1.0, 0.0, 11);
        let mut right = patch(1, 1.0, 0.0, 11);
        right.points.iter_mut().for_each(|p| p[0] += 1.0);
        let mut pred = patch(9, 2.0, 0.0, 21);
        pred.points.iter_mut().for_each(|p| p[2] = 0.01);
        let s = planar_scores(
            &pred,
            &join(left, right),
            &PlaneTable::new(),
            &PlaneTable::new(),
            &PARAMS,
        );
        assert!(s.matches.iter().all(|m| m.pred_plane == Some(9)));
    }

    #[test]
    fn only_the_largest_gt_planes_are_scored_and_weighted_by_size() {
        let big = patch(0, 1.0, 0.0, 21); // 441 points
        let small = patch(1, 1.0, 3.0, 11); // 121 points
        let pred = join(patch(5, 1.0, 0.1, 21), patch(6, 1.0, 3.2, 11));
        let one = planar_scores(
            &pred,
            &join(big.clone(), small.clone()),
            &PlaneTable::new(),
            &PlaneTable::new(),
            &PlanarParams {
                top_planes: 1,
                ..PARAMS
            },
        );
        assert_eq!(one.matches.len(), 1);
        assert_eq!(one.matches[0].gt_plane, 0);
        let both = planar_scores(
            &pred,
            &join(big, small),
            &PlaneTable::new(),
            &PlaneTable::new(),
            &PARAMS,
        );
        let expected = (0.1 * 441.0 + 0.2 * 121.0) / 562.0;
        assert!(
            (both.fidelity - expected).abs() < 1e-9,
            "{} vs {expected}",
            both.fidelity
        );
    }

    #[test]
    fn small_predicted_planes_are_left_out() {
        let gt = patch(0, 1.0, 0.0, 11);
        // A 4x4 = 16-point plane exactly on the GT is too small; the 2 cm plane wins.
        let pred = join(patch(5, 1.0, 0.0, 4), patch(6, 1.0, 0.02, 11));
        let s = planar_scores(&pred, &gt, &PlaneTable::new(), &PlaneTable::new(), &PARAMS);
        assert_eq!(s.matches[0].pred_plane, Some(6));
    }
}
