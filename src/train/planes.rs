//! The learnable planes and adaptive plane control (paper section 3.2, "Adaptive Plane
//! Control"): merging planes with close normals and offsets whose Gaussians overlap, pruning
//! planes with little support, and the redirection that relabels pixels, Gaussians and
//! adjacencies without renumbering (a plane keeps its initialization id for its whole life).

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::model::geometry::Plane;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlaneState {
    /// The global plane id from initialization.
    pub id: usize,
    /// Its current parameters (the checkpoint stores them as `normal` and `d` beside `id`).
    #[serde(flatten)]
    pub plane: Plane,
    pub active: bool,
    /// Set when merged: the plane that took it over.
    pub merged_into: Option<usize>,
}

/// The plane an id stands for now: itself, the plane it was merged into, or None if pruned.
pub fn resolve(planes: &[PlaneState], mut p: usize) -> Option<usize> {
    for _ in 0..planes.len() + 1 {
        let s = planes.get(p)?;
        if s.active {
            return Some(p);
        }
        p = s.merged_into?;
    }
    None
}

/// The planes for structural assembly, indexed by initialization id: each plane's current
/// parameters; a merged plane takes those of the plane that absorbed it, so its regions and
/// adjacencies follow it (assembly then sees the two as parallel, never as an edge); a pruned
/// plane keeps its last ones.
pub fn plane_params(planes: &[PlaneState]) -> Vec<Plane> {
    (0..planes.len())
        .map(|i| planes[resolve(planes, i).unwrap_or(i)].plane)
        .collect()
}

/// What a control pass changed.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ControlReport {
    /// (kept, absorbed) pairs.
    pub merged: Vec<[usize; 2]>,
    pub pruned: Vec<usize>,
}

/// Merges and prunes `planes` given the Gaussian means and plane ids (relabelled in place;
/// Gaussians of a pruned plane become free, -1).
pub fn control(
    planes: &mut [PlaneState],
    means: &[[f32; 3]],
    plane_ids: &mut [i32],
    max_angle_deg: f64,
    max_offset: f64,
    min_gaussians: usize,
) -> ControlReport {
    let mut report = ControlReport::default();
    let count = |ids: &[i32], p: usize| ids.iter().filter(|&&q| q == p as i32).count();
    let bbox = |ids: &[i32], p: usize| {
        let mut lo = DVec3::splat(f64::INFINITY);
        let mut hi = DVec3::splat(f64::NEG_INFINITY);
        for (m, &q) in means.iter().zip(ids) {
            if q == p as i32 {
                let v = DVec3::new(m[0] as f64, m[1] as f64, m[2] as f64);
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
        (lo, hi)
    };
    let cos_max = max_angle_deg.to_radians().cos();
    let mut order: Vec<usize> = (0..planes.len()).filter(|&p| planes[p].active).collect();
    order.sort_by_key(|&p| std::cmp::Reverse(count(plane_ids, p)));
    for a_pos in 0..order.len() {
        let a = order[a_pos];
        if !planes[a].active {
            continue;
        }
        for &b in &order[a_pos + 1..] {
            if !planes[b].active {
                continue;
            }
            let (pa, pb) = (planes[a].plane, planes[b].plane);
            if pa.normal.dot(pb.normal) < cos_max || (pa.d - pb.d).abs() > max_offset {
                continue;
            }
            // Overlap: their Gaussians' boxes, grown by the offset tolerance, intersect (two
            // coplanar tables far apart stay two planes).
            let (la, ha) = bbox(plane_ids, a);
            let (lb, hb) = bbox(plane_ids, b);
            let g = DVec3::splat(max_offset);
            let overlap = (la - g).cmple(hb + g).all() && (lb - g).cmple(ha + g).all();
            if !overlap {
                continue;
            }
            let (ca, cb) = (count(plane_ids, a) as f64, count(plane_ids, b) as f64);
            let t = if ca + cb > 0.0 { cb / (ca + cb) } else { 0.5 };
            let n = (pa.normal * (1.0 - t) + pb.normal * t).normalize();
            planes[a].plane = Plane::new(n, pa.d * (1.0 - t) + pb.d * t);
            planes[b].active = false;
            planes[b].merged_into = Some(a);
            for q in plane_ids.iter_mut() {
                if *q == b as i32 {
                    *q = a as i32;
                }
            }
            report.merged.push([a, b]);
        }
    }
    for (p, plane) in planes.iter_mut().enumerate() {
        if plane.active && count(plane_ids, p) < min_gaussians {
            plane.active = false;
            for q in plane_ids.iter_mut() {
                if *q == p as i32 {
                    *q = -1;
                }
            }
            report.pruned.push(p);
        }
    }
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(id: usize, n: [f64; 3], d: f64) -> PlaneState {
        PlaneState {
            id,
            plane: Plane::new(DVec3::from_array(n), d),
            active: true,
            merged_into: None,
        }
    }

    #[test]
    fn close_overlapping_planes_merge_and_weak_ones_are_pruned() {
        let mut planes = vec![
            state(0, [0.0, 0.0, 1.0], 0.0),
            state(1, [0.0, 0.01, 1.0], 0.005),
            state(2, [1.0, 0.0, 0.0], -1.0),
        ];
        planes[1].plane.normal = planes[1].plane.normal.normalize();
        let mut means = Vec::new();
        let mut ids = Vec::new();
        for k in 0..20 {
            means.push([k as f32 * 0.1, 0.0, 0.0]);
            ids.push(if k % 5 < 3 { 0 } else { 1 });
        }
        means.push([1.0, 0.5, 0.5]);
        ids.push(2);
        let r = control(&mut planes, &means, &mut ids, 5.0, 0.02, 3);
        assert_eq!(r.merged, vec![[0, 1]]);
        assert_eq!(r.pruned, vec![2]);
        assert_eq!(resolve(&planes, 1), Some(0));
        assert_eq!(resolve(&planes, 2), None);
        assert!(ids[..20].iter().all(|&q| q == 0) && ids[20] == -1);
    }

    #[test]
    fn distant_coplanar_planes_stay_apart() {
        let mut planes = vec![
            state(0, [0.0, 0.0, 1.0], -0.7),
            state(1, [0.0, 0.0, 1.0], -0.7),
        ];
        let means = vec![
            [0.0, 0.0, 0.7],
            [0.1, 0.0, 0.7],
            [3.0, 3.0, 0.7],
            [3.1, 3.0, 0.7],
        ];
        let mut ids = vec![0, 0, 1, 1];
        let r = control(&mut planes, &means, &mut ids, 5.0, 0.02, 1);
        assert!(r.merged.is_empty() && r.pruned.is_empty());
    }
}
