//! How well an `InitResult` matches a dataset's ground truth (issue 4's acceptance numbers,
//! printed by `topogs init` and asserted by the scene tests). Definitions:
//! - a GT plane counts when it covers at least `min_coverage` of some view's pixels;
//! - it is recovered when some global plane is within `max_angle_deg` and `max_offset_m`,
//!   the offset measured at the GT plane (the distance from the mean of its polygon vertices
//!   to the estimated plane), not at the world origin, where a 1 degree tilt of a wall 5 m
//!   away from the origin would already count as 9 cm;
//! - its errors are measured to the global plane that holds most of its pixels (pixel vote
//!   over all views), so a wrong or missing plane shows up in the medians too;
//! - a GT edge is visible when, in some view, its two planes share at least
//!   `min_contact_px` 4-neighbour pixel pairs in the GT plane-id image and each covers at
//!   least `min_edge_plane_coverage` of that view (`recall_any_size` drops that condition);
//! - each global plane stands for the GT plane holding most of its pixels; an adjacency is
//!   true when its two planes stand for the two planes of a GT edge; recall is over visible
//!   GT edges, precision over all adjacencies.

use std::collections::{BTreeMap, BTreeSet};

use glam::DVec3;
use serde::{Deserialize, Serialize};

use crate::init::InitResult;
use crate::scene::GroundTruth;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GtCriteria {
    pub min_coverage: f64,
    pub max_angle_deg: f64,
    pub max_offset_m: f64,
    pub min_contact_px: usize,
    /// In the view where an edge counts as visible, both its planes cover this share of it:
    /// a face of a few dozen pixels cannot be segmented (init drops regions under 0.2%).
    pub min_edge_plane_coverage: f64,
}

impl Default for GtCriteria {
    fn default() -> Self {
        GtCriteria {
            min_coverage: 0.01,
            max_angle_deg: 5.0,
            max_offset_m: 0.05,
            min_contact_px: 15,
            min_edge_plane_coverage: 0.005,
        }
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GtReport {
    pub gt_planes: usize,
    pub recovered: usize,
    pub recovery: f64,
    pub median_normal_error_deg: f64,
    pub median_offset_error_m: f64,
    /// The same as |d_est - d_gt|, i.e. measured at the world origin (for comparison).
    pub median_d_error_m: f64,
    pub gt_edges_visible: usize,
    pub gt_edges_found: usize,
    pub recall: f64,
    /// The same without the size condition on the two planes (tiny faces included).
    pub gt_edges_visible_any_size: usize,
    pub recall_any_size: f64,
    pub adjacencies: usize,
    pub adjacencies_true: usize,
    pub precision: f64,
    /// GT plane ids that count but were not recovered.
    pub missed_planes: Vec<usize>,
    /// Visible GT edges (plane pairs) not found.
    pub missed_edges: Vec<[usize; 2]>,
    /// Adjacencies (as GT plane pairs they stand for, -1 for none) that are no GT edge.
    pub false_adjacencies: Vec<[i64; 2]>,
}

impl std::fmt::Display for GtReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "planes recovered {}/{} ({:.0}%), median normal error {:.2} deg, median offset error {:.1} cm (|d| {:.1} cm); \
             adjacency recall {}/{} ({:.0}%; {:.0}% of all {} contacts), precision {}/{} ({:.0}%)",
            self.recovered,
            self.gt_planes,
            100.0 * self.recovery,
            self.median_normal_error_deg,
            100.0 * self.median_offset_error_m,
            100.0 * self.median_d_error_m,
            self.gt_edges_found,
            self.gt_edges_visible,
            100.0 * self.recall,
            100.0 * self.recall_any_size,
            self.gt_edges_visible_any_size,
            self.adjacencies_true,
            self.adjacencies,
            100.0 * self.precision
        )
    }
}

pub fn evaluate(result: &InitResult, gt: &GroundTruth, criteria: &GtCriteria) -> GtReport {
    let index_from_id: BTreeMap<usize, usize> = gt
        .model
        .planes
        .iter()
        .enumerate()
        .map(|(i, p)| (p.id, i))
        .collect();
    let n_gt = gt.model.planes.len();
    // votes[g][k]: pixels of global plane g on GT plane k.
    let mut votes: Vec<BTreeMap<usize, usize>> = vec![BTreeMap::new(); result.planes.len()];
    let mut coverage = vec![0f64; n_gt];
    let mut visible_pairs: BTreeMap<(usize, usize), usize> = BTreeMap::new();
    let mut visible_any: BTreeMap<(usize, usize), usize> = BTreeMap::new();
    for (v, ids) in gt.plane_ids.iter().enumerate() {
        let Some(ids) = ids else { continue };
        let gt_index = |p: usize| -> Option<usize> {
            let id = ids[p];
            (id >= 0)
                .then(|| index_from_id.get(&(id as usize)).copied())
                .flatten()
        };
        let mut counts = vec![0usize; n_gt];
        for p in 0..ids.len() {
            if let Some(k) = gt_index(p) {
                counts[k] += 1;
            }
        }
        for k in 0..n_gt {
            coverage[k] = coverage[k].max(counts[k] as f64 / ids.len() as f64);
        }
        let mut pairs: BTreeMap<(usize, usize), usize> = BTreeMap::new();
        let w = result.views.get(v).map_or(0, |vi| vi.width as usize);
        if w > 0 {
            for p in 0..ids.len() {
                for q in [p + 1, p + w] {
                    if q >= ids.len() || (q == p + 1 && q % w == 0) {
                        continue;
                    }
                    if let (Some(a), Some(b)) = (gt_index(p), gt_index(q)) {
                        if a != b {
                            *pairs.entry((a.min(b), a.max(b))).or_default() += 1;
                        }
                    }
                }
            }
        }
        let big =
            |k: usize| counts[k] as f64 >= criteria.min_edge_plane_coverage * ids.len() as f64;
        for ((a, b), c) in pairs {
            let e = visible_any.entry((a, b)).or_default();
            *e = (*e).max(c);
            if big(a) && big(b) {
                let e = visible_pairs.entry((a, b)).or_default();
                *e = (*e).max(c);
            }
        }
        if let Some(vi) = result.views.get(v).filter(|vi| vi.skipped.is_none()) {
            for (p, &r) in vi.labels.iter().enumerate() {
                if r < 0 {
                    continue;
                }
                if let (Some(g), Some(k)) = (vi.regions[r as usize].plane, gt_index(p)) {
                    *votes[g].entry(k).or_default() += 1;
                }
            }
        }
    }

    let anchor: Vec<DVec3> = gt.model.planes.iter().map(plane_anchor).collect();
    let errors = |k: usize, g: usize| {
        let n = gt.model.planes[k].plane.normal.normalize();
        let (m, e) = (result.planes[g].plane.normal, result.planes[g].plane.d);
        // Both face the cameras, so a flipped normal is a 180 degree error, not a match.
        (
            m.dot(n).clamp(-1.0, 1.0).acos().to_degrees(),
            (m.dot(anchor[k]) + e).abs(),
        )
    };
    let counted: Vec<usize> = (0..n_gt)
        .filter(|&k| coverage[k] >= criteria.min_coverage)
        .collect();
    let mut report = GtReport {
        gt_planes: counted.len(),
        ..Default::default()
    };
    let (mut normal_errors, mut offset_errors, mut d_errors) = (Vec::new(), Vec::new(), Vec::new());
    for &k in &counted {
        let ok = (0..result.planes.len()).any(|g| {
            let (a, o) = errors(k, g);
            a <= criteria.max_angle_deg && o <= criteria.max_offset_m
        });
        if ok {
            report.recovered += 1;
        } else {
            report.missed_planes.push(gt.model.planes[k].id);
        }
        let best = (0..result.planes.len()).max_by_key(|&g| votes[g].get(&k).copied().unwrap_or(0));
        if let Some(g) = best.filter(|&g| votes[g].get(&k).is_some_and(|&c| c > 0)) {
            let (a, o) = errors(k, g);
            normal_errors.push(a);
            offset_errors.push(o);
            d_errors.push((result.planes[g].plane.d - gt.model.planes[k].plane.d).abs());
        } else {
            normal_errors.push(180.0);
            offset_errors.push(f64::INFINITY);
            d_errors.push(f64::INFINITY);
        }
    }
    report.recovery = ratio(report.recovered, report.gt_planes);
    report.median_normal_error_deg = median(&mut normal_errors);
    report.median_offset_error_m = median(&mut offset_errors);
    report.median_d_error_m = median(&mut d_errors);

    let gt_edges: BTreeSet<(usize, usize)> = gt
        .model
        .edges
        .iter()
        .filter_map(|e| {
            let (a, b) = (
                *index_from_id.get(&e.planes[0])?,
                *index_from_id.get(&e.planes[1])?,
            );
            Some((a.min(b), a.max(b)))
        })
        .collect();
    let seen = |map: &BTreeMap<(usize, usize), usize>| -> BTreeSet<(usize, usize)> {
        gt_edges
            .iter()
            .copied()
            .filter(|pair| map.get(pair).is_some_and(|&c| c >= criteria.min_contact_px))
            .collect()
    };
    let visible = seen(&visible_pairs);
    let visible_any = seen(&visible_any);
    let stands_for: Vec<Option<usize>> = votes
        .iter()
        .map(|v| v.iter().max_by_key(|(_, &c)| c).map(|(&k, _)| k))
        .collect();
    let mut found: BTreeSet<(usize, usize)> = BTreeSet::new();
    for a in &result.adjacencies {
        let (x, y) = (stands_for[a.planes[0]], stands_for[a.planes[1]]);
        match (x, y) {
            (Some(x), Some(y)) if x != y && gt_edges.contains(&(x.min(y), x.max(y))) => {
                report.adjacencies_true += 1;
                found.insert((x.min(y), x.max(y)));
            }
            _ => {
                let id = |k: Option<usize>| k.map_or(-1, |k| gt.model.planes[k].id as i64);
                report.false_adjacencies.push([id(x), id(y)]);
            }
        }
    }
    report.adjacencies = result.adjacencies.len();
    report.precision = ratio(report.adjacencies_true, report.adjacencies);
    report.gt_edges_visible = visible.len();
    report.gt_edges_found = visible.intersection(&found).count();
    report.recall = ratio(report.gt_edges_found, report.gt_edges_visible);
    report.gt_edges_visible_any_size = visible_any.len();
    report.recall_any_size = ratio(visible_any.intersection(&found).count(), visible_any.len());
    report.missed_edges = visible
        .difference(&found)
        .map(|&(a, b)| [gt.model.planes[a].id, gt.model.planes[b].id])
        .collect();
    report
}

/// A point on the GT plane where it is: the mean of its polygons' outer vertices (the point
/// nearest the origin when it has no polygons).
fn plane_anchor(p: &crate::model::ModelPlane) -> DVec3 {
    let pts: Vec<DVec3> = p
        .polygons
        .iter()
        .flat_map(|poly| poly.outer.iter().map(|&v| DVec3::from(v)))
        .collect();
    if pts.is_empty() {
        -p.plane.d * p.plane.normal
    } else {
        pts.iter().copied().sum::<DVec3>() / pts.len() as f64
    }
}

fn ratio(a: usize, b: usize) -> f64 {
    if b == 0 {
        1.0
    } else {
        a as f64 / b as f64
    }
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// How far the views' poses are from the true ones, before and after pose refinement
/// (medians over the views but the first, which holds the world in place).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseErrors {
    pub views: usize,
    pub median_rotation_deg_before: f64,
    pub median_translation_m_before: f64,
    pub median_rotation_deg_after: f64,
    pub median_translation_m_after: f64,
}

impl std::fmt::Display for PoseErrors {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "pose error (median over {} views): {:.3} deg / {:.1} mm as given, {:.3} deg / {:.1} mm refined",
            self.views,
            self.median_rotation_deg_before,
            1000.0 * self.median_translation_m_before,
            self.median_rotation_deg_after,
            1000.0 * self.median_translation_m_after,
        )
    }
}

/// The poses `given` (the dataset's) and the ones `result` refined, against `truth`.
pub fn pose_errors(
    result: &InitResult,
    given: &[crate::scene::Camera],
    truth: &[crate::scene::Camera],
) -> PoseErrors {
    let refined: Vec<_> = (0..given.len())
        .map(|v| result.camera(v, &given[v]))
        .collect();
    compare_poses(given, &refined, truth, 1..given.len().min(truth.len()))
}

/// The medians over `views` of how far `before` and `after` are from `truth`.
pub fn compare_poses(
    before: &[crate::scene::Camera],
    after: &[crate::scene::Camera],
    truth: &[crate::scene::Camera],
    views: impl IntoIterator<Item = usize>,
) -> PoseErrors {
    use crate::init::planes::pose_refine::pose_difference;
    let mut b = (Vec::new(), Vec::new());
    let mut a = (Vec::new(), Vec::new());
    for v in views {
        let (deg, m) = pose_difference(&before[v], &truth[v]);
        b.0.push(deg);
        b.1.push(m);
        let (deg, m) = pose_difference(&after[v], &truth[v]);
        a.0.push(deg);
        a.1.push(m);
    }
    let (mut before, mut after) = (b, a);
    PoseErrors {
        views: before.0.len(),
        median_rotation_deg_before: median(&mut before.0),
        median_translation_m_before: median(&mut before.1),
        median_rotation_deg_after: median(&mut after.0),
        median_translation_m_after: median(&mut after.1),
    }
}
