//! The planes' own errors for the ablation table (Table 3): per scored ground-truth plane, the
//! angle to the predicted plane the planar metrics matched it to, and the offset measured where
//! the plane is (the mean distance of the ground-truth plane's sampled points to the predicted
//! plane), not as the difference of the plane constants, which a degree of tilt seen from the
//! world origin turns into decimetres. Also the plane counts of prediction and truth.

use serde::{Deserialize, Serialize};

use super::nearest::PlaneTable;
use super::planar::PlaneMatch;
use super::sampling::SampledCloud;

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PlaneErrors {
    /// Scored ground-truth planes that found a predicted plane.
    pub matched: usize,
    /// Mean over those of the angle between the normals, degrees.
    pub angle_deg: f64,
    /// Mean over those of the ground-truth plane's points' distance to the predicted plane, cm.
    pub offset_cm: f64,
    /// Planes with polygons of the predicted model and of the truth scored against (a merged
    /// or pruned plane keeps its id in a model, without polygons).
    pub pred_planes: usize,
    pub gt_planes: usize,
}

pub fn plane_errors(
    matches: &[PlaneMatch],
    gt: &SampledCloud,
    pred_planes: &PlaneTable,
    gt_planes: &PlaneTable,
    counts: (usize, usize),
) -> PlaneErrors {
    let (mut angles, mut offsets) = (Vec::new(), Vec::new());
    for m in matches {
        let (Some(p), Some(&(gn, _))) = (m.pred_plane, gt_planes.get(&m.gt_plane)) else {
            continue;
        };
        let Some(&(n, d)) = pred_planes.get(&p) else {
            continue;
        };
        let (sum, count) = gt
            .points
            .iter()
            .zip(&gt.plane_ids)
            .filter(|(_, &id)| id == m.gt_plane)
            .fold((0.0, 0usize), |(s, c), (x, _)| {
                (s + (n.dot(glam::DVec3::from(*x)) + d).abs(), c + 1)
            });
        if count == 0 {
            continue;
        }
        angles.push(n.dot(gn).abs().clamp(0.0, 1.0).acos().to_degrees());
        offsets.push(sum / count as f64);
    }
    let mean = |v: &[f64]| {
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    PlaneErrors {
        matched: angles.len(),
        angle_deg: mean(&angles),
        offset_cm: 100.0 * mean(&offsets),
        pred_planes: counts.0,
        gt_planes: counts.1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    /// A tilted prediction through the middle of a ground-truth patch far from the origin:
    /// its plane constant is off by decimetres, its distance where the patch is by millimetres.
    #[test]
    fn the_offset_is_measured_where_the_plane_is() {
        let gt = SampledCloud {
            points: (0..11)
                .flat_map(|i| {
                    (0..11).map(move |j| [4.9 + 0.02 * i as f64, 4.9 + 0.02 * j as f64, 0.0])
                })
                .collect(),
            plane_ids: vec![0; 121],
        };
        let tilt = 2f64.to_radians();
        let n = DVec3::new(tilt.sin(), 0.0, tilt.cos());
        let d = -n.dot(DVec3::new(5.0, 5.0, 0.0));
        let pred: PlaneTable = [(7, (n, d))].into_iter().collect();
        let truth: PlaneTable = [(0, (DVec3::Z, 0.0))].into_iter().collect();
        let matches = [PlaneMatch {
            gt_plane: 0,
            pred_plane: Some(7),
            gt_points: 121,
            fidelity: 0.0,
            accuracy: 0.0,
        }];
        let e = plane_errors(&matches, &gt, &pred, &truth, (1, 1));
        assert_eq!(e.matched, 1);
        assert!((e.angle_deg - 2.0).abs() < 1e-9);
        assert!(d.abs() > 0.15, "plane constant off by {d}");
        assert!(e.offset_cm < 0.2, "offset {} cm", e.offset_cm);
        assert_eq!((e.pred_planes, e.gt_planes), (1, 1));
    }
}
