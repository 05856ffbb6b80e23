//! Planar quality on the largest ground-truth planes (AirPlanes' `compute_planar_metrics`):
//! the K ground-truth planes with the most sampled points are each matched, not one-to-one, to
//! the predicted plane whose points are closest on average (fidelity = that mean GT-to-pred
//! distance), accuracy is the matched plane's mean pred-to-GT distance, and all three numbers
//! are averaged with the GT plane's point count as weight. Works on the clouds `sampling` drew;
//! whole-scene distances belong to `geometry`.

use std::collections::BTreeMap;

use glam::DVec3;
use rayon::prelude::*;

use super::geometry::{mean, nearest_all, PointIndex};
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

/// One predicted plane's points, its k-d tree, and what bounds distances to it from below.
struct PredPlane {
    id: u32,
    points: Vec<[f64; 3]>,
    index: PointIndex,
    lo: DVec3,
    hi: DVec3,
    /// n . x + d of the model plane the points were drawn on, when known.
    plane: Option<(DVec3, f64)>,
}

impl PredPlane {
    /// A lower bound of the distance from x to any of the plane's points: they all lie in the
    /// bounding box and on the plane, so neither distance can exceed the true one.
    fn lower_bound(&self, x: DVec3) -> f64 {
        let outside = (self.lo - x).max(x - self.hi).max(DVec3::ZERO).length();
        let off_plane = self.plane.map_or(0.0, |(n, d)| (n.dot(x) + d).abs());
        outside.max(off_plane)
    }
}

/// Plane equations (normal, d) by plane id, of the planes the clouds were drawn on.
pub type PlaneTable = BTreeMap<u32, (DVec3, f64)>;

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
    let pred_groups: Vec<PredPlane> = group(pred)
        .into_iter()
        .filter(|(_, pts)| pts.len() >= params.min_pred_points)
        .filter_map(|(id, points)| {
            let index = PointIndex::new(&points)?;
            let (lo, hi) = bounds(&points);
            Some(PredPlane {
                id,
                index,
                lo,
                hi,
                plane: pred_planes.get(&id).copied(),
                points,
            })
        })
        .collect();

    let mut gt_groups: Vec<(u32, Vec<[f64; 3]>)> = group(gt).into_iter().collect();
    // Largest first; ties by id so that the choice of the K planes is deterministic.
    gt_groups.sort_by(|a, b| b.1.len().cmp(&a.1.len()).then(a.0.cmp(&b.0)));
    gt_groups.truncate(params.top_planes);

    let matches: Vec<PlaneMatch> = gt_groups
        .iter()
        .map(|(id, pts)| {
            match_plane(
                *id,
                pts,
                gt_planes.get(id).copied(),
                &pred_groups,
                params.max_dist,
            )
        })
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

fn match_plane(
    gt_id: u32,
    gt_points: &[[f64; 3]],
    gt_plane: Option<(DVec3, f64)>,
    preds: &[PredPlane],
    max_dist: f64,
) -> PlaneMatch {
    let no_match = PlaneMatch {
        gt_plane: gt_id,
        pred_plane: None,
        gt_points: gt_points.len(),
        fidelity: max_dist,
        accuracy: max_dist,
    };
    // Mean lower bounds first (cheap, parallel over candidates), then exact distances in
    // increasing order of bound until no remaining candidate can beat the best: the argmin is
    // the same as trying every plane, which is what AirPlanes does on a GPU.
    let mut order: Vec<(f64, usize)> = preds
        .par_iter()
        .enumerate()
        .map(|(k, p)| {
            let lb: f64 = gt_points
                .iter()
                .map(|x| p.lower_bound(DVec3::from(*x)).min(max_dist))
                .sum();
            (lb / gt_points.len() as f64, k)
        })
        .collect();
    order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut best: Option<(f64, usize)> = None;
    for (lb, k) in order {
        // The small slack keeps rounding in the bound from skipping an exact tie.
        if best.is_some_and(|(c, _)| lb - 1e-9 > c) {
            break;
        }
        let completion = mean(&nearest_all(Some(&preds[k].index), gt_points, max_dist).distances);
        // Ties go to the lower index, as a plain loop with a strict `<` would choose.
        if best.is_none_or(|(c, j)| completion < c || (completion == c && k < j)) {
            best = Some((completion, k));
        }
    }
    let Some((fidelity, k)) = best else {
        return no_match;
    };
    let gt_index = index_for(gt_points, gt_plane);
    let accuracy = mean(&nearest_all(gt_index.as_ref(), &preds[k].points, max_dist).distances);
    PlaneMatch {
        pred_plane: Some(preds[k].id),
        fidelity,
        accuracy,
        ..no_match
    }
}

fn index_for(points: &[[f64; 3]], plane: Option<(DVec3, f64)>) -> Option<PointIndex> {
    match plane {
        Some((n, d)) => PointIndex::on_plane(points, n, d),
        None => PointIndex::new(points),
    }
}

fn group(cloud: &SampledCloud) -> BTreeMap<u32, Vec<[f64; 3]>> {
    let mut groups: BTreeMap<u32, Vec<[f64; 3]>> = BTreeMap::new();
    for (p, id) in cloud.points.iter().zip(&cloud.plane_ids) {
        groups.entry(*id).or_default().push(*p);
    }
    groups
}

fn bounds(points: &[[f64; 3]]) -> (DVec3, DVec3) {
    points
        .iter()
        .fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(DVec3::from(*p)), hi.max(DVec3::from(*p)))
        })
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
        let s = planar_scores(&pred, &gt, &BTreeMap::new(), &BTreeMap::new(), &PARAMS);
        assert_eq!(s.matches[0].pred_plane, Some(5));
        assert!((s.fidelity - 0.02).abs() < 1e-12 && (s.accuracy - 0.02).abs() < 1e-12);
    }

    #[test]
    fn plane_bounds_do_not_change_the_match() {
        let gt = join(patch(0, 1.0, 0.0, 11), patch(1, 0.5, 0.6, 11));
        let pred = join(patch(5, 1.0, 0.02, 11), patch(6, 1.0, 0.55, 11));
        let planes = BTreeMap::from([(5, (DVec3::Z, -0.02)), (6, (DVec3::Z, -0.55))]);
        let gt_planes = BTreeMap::from([(0, (DVec3::Z, 0.0)), (1, (DVec3::Z, -0.6))]);
        let with = planar_scores(&pred, &gt, &planes, &gt_planes, &PARAMS);
        let without = planar_scores(&pred, &gt, &BTreeMap::new(), &BTreeMap::new(), &PARAMS);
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
            &BTreeMap::new(),
            &BTreeMap::new(),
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
            &BTreeMap::new(),
            &BTreeMap::new(),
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
            &BTreeMap::new(),
            &BTreeMap::new(),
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
        let s = planar_scores(&pred, &gt, &BTreeMap::new(), &BTreeMap::new(), &PARAMS);
        assert_eq!(s.matches[0].pred_plane, Some(6));
    }
}
