//! The 2D adjacency graph A_2D (paper 3.1, "Adjacency Construction"): per view, the shared
//! boundary pixels B_ij of every pair of touching planar regions, a total-least-squares line
//! through them, and the filters that drop curved or noisy boundaries (RMS residual), short
//! contacts (length) and occlusion boundaries (the two planes far apart in depth there). Each
//! kept segment's end points; end points of different segments close together are 2D
//! corners. Observations are then grouped per pair of global planes.

use std::collections::BTreeMap;

use glam::DVec2;

use crate::init::params::{DepthNoise, InitParams};
use crate::init::result::{
    Adjacency, AdjacencyObservation, Corner, CornerEnd, Line2, ObservationRef, ViewInit,
};
use crate::init::unionfind::UnionFind;
use crate::model::geometry::{pixel_centre_at, Plane};
use crate::scene::Camera;

/// B_ij for every touching pair (i < j): pixels of either region that have a pixel of the
/// other within `gap` steps along an axis with only unlabelled pixels between. Pixel indices
/// are row-major, ascending, without repeats.
pub fn boundary_pixels(
    labels: &[i32],
    width: usize,
    height: usize,
    gap: usize,
) -> BTreeMap<(usize, usize), Vec<u32>> {
    let mut pairs: BTreeMap<(usize, usize), Vec<u32>> = BTreeMap::new();
    for y in 0..height {
        for x in 0..width {
            let p = y * width + x;
            let i = labels[p];
            if i < 0 {
                continue;
            }
            for (dx, dy) in [(1usize, 0usize), (0, 1)] {
                for k in 1..=gap.max(1) {
                    let (qx, qy) = (x + dx * k, y + dy * k);
                    if qx >= width || qy >= height {
                        break;
                    }
                    let q = qy * width + qx;
                    let j = labels[q];
                    if j == i {
                        break;
                    }
                    if j >= 0 {
                        let key = if i < j {
                            (i as usize, j as usize)
                        } else {
                            (j as usize, i as usize)
                        };
                        let e = pairs.entry(key).or_default();
                        e.push(p as u32);
                        e.push(q as u32);
                        break;
                    }
                }
            }
        }
    }
    for v in pairs.values_mut() {
        v.sort_unstable();
        v.dedup();
    }
    pairs
}

/// A total-least-squares line through points: the principal axis of their scatter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LineFit {
    pub point: DVec2,
    /// Unit direction.
    pub direction: DVec2,
    /// RMS perpendicular distance of the points to the line.
    pub rms: f64,
    /// Extent of the points' projections on the line, relative to `point`.
    pub t_min: f64,
    pub t_max: f64,
}

impl LineFit {
    pub fn length(&self) -> f64 {
        self.t_max - self.t_min
    }

    pub fn endpoints(&self) -> [DVec2; 2] {
        [
            self.point + self.direction * self.t_min,
            self.point + self.direction * self.t_max,
        ]
    }
}

pub fn fit_line(points: &[DVec2]) -> Option<LineFit> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let mean = points.iter().copied().sum::<DVec2>() / n;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points {
        let r = *p - mean;
        sxx += r.x * r.x;
        sxy += r.x * r.y;
        syy += r.y * r.y;
    }
    let (sxx, sxy, syy) = (sxx / n, sxy / n, syy / n);
    // Closed-form eigen-decomposition of the 2x2 scatter matrix.
    let half_trace = 0.5 * (sxx + syy);
    let disc = (0.25 * (sxx - syy).powi(2) + sxy * sxy).sqrt();
    let small = half_trace - disc;
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let direction = DVec2::new(angle.cos(), angle.sin());
    let (mut t_min, mut t_max) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in points {
        let t = (*p - mean).dot(direction);
        t_min = t_min.min(t);
        t_max = t_max.max(t);
    }
    Some(LineFit {
        point: mean,
        direction,
        rms: small.max(0.0).sqrt(),
        t_min,
        t_max,
    })
}

/// What the adjacency step needs about one region of the view.
#[derive(Clone, Copy, Debug)]
pub struct RegionPlane {
    pub global: usize,
    /// The region's own plane in world space (the view's raw depth scale: what matters here
    /// is whether the two planes meet where this view's prior sees them).
    pub plane: Plane,
}

/// The kept adjacency observations of one view (`adjacency` still unset).
/// `noise` is the view's depth noise: where two planes meet, a pixel within about one sigma
/// of the crease may go to either, so the boundary is ragged by sigma(z) f / z pixels and
/// the line test allows `line_noise_sigmas` of that on top of `line_max_rms_px`.
pub fn view_observations(
    labels: &[i32],
    camera: &Camera,
    planes: &[Option<RegionPlane>],
    noise: &DepthNoise,
    params: &InitParams,
) -> Vec<AdjacencyObservation> {
    let (w, h) = (
        camera.intrinsics.width as usize,
        camera.intrinsics.height as usize,
    );
    let mut out = Vec::new();
    for ((i, j), pixels) in boundary_pixels(labels, w, h, params.adjacency_gap_px) {
        let (Some(pi), Some(pj)) = (planes[i], planes[j]) else {
            continue;
        };
        if pi.global == pj.global
            || pi.plane.normal.dot(pj.plane.normal).abs()
                >= params.adjacency_min_angle_deg.to_radians().cos()
        {
            continue;
        }
        // Keep the part of the shared boundary where the two planes meet: a box face borders
        // the floor both along its foot (contact) and along its sides (occlusion), and only
        // the foot is on their intersection line.
        let pixels: Vec<u32> = pixels
            .into_iter()
            .filter(|&p| {
                let (rel, metres, z) = plane_gap(camera, pixel_centre_at(p as usize, w), pi, pj);
                rel <= params.max_plane_gap_rel
                    && metres <= params.max_plane_gap_sigmas * noise.sigma(z)
            })
            .collect();
        let centres: Vec<DVec2> = pixels
            .iter()
            .map(|&p| pixel_centre_at(p as usize, w))
            .collect();
        let Some(line) = fit_line(&centres) else {
            continue;
        };
        let depths: Vec<f64> = centres
            .iter()
            .filter_map(|&c| pi.plane.pixel_depth(camera, c))
            .collect();
        let z = depths.iter().sum::<f64>() / depths.len().max(1) as f64;
        let focal = camera.intrinsics.fx.max(camera.intrinsics.fy);
        let ragged = if z > 0.0 {
            noise.sigma(z) * focal / z
        } else {
            0.0
        };
        let max_rms = params.line_max_rms_px + params.line_noise_sigmas * ragged;
        if line.rms > max_rms || line.length() < params.min_contact_px {
            continue;
        }
        let ends = line.endpoints();
        out.push(AdjacencyObservation {
            regions: [i, j],
            planes: [pi.global, pj.global],
            boundary: pixels
                .iter()
                .map(|&p| [p % w as u32, p / w as u32])
                .collect(),
            line: Line2 {
                point: line.point.to_array(),
                direction: line.direction.to_array(),
            },
            rms_px: line.rms,
            length_px: line.length(),
            endpoints: [ends[0].to_array(), ends[1].to_array()],
            adjacency: usize::MAX,
        });
    }
    out
}

/// |D_i - D_j| / min(D_i, D_j), |D_i - D_j| and min(D_i, D_j) at one pixel, D the two planes'
/// depths (infinite where a ray misses one of them).
fn plane_gap(camera: &Camera, pixel: DVec2, a: RegionPlane, b: RegionPlane) -> (f64, f64, f64) {
    match (
        a.plane.pixel_depth(camera, pixel),
        b.plane.pixel_depth(camera, pixel),
    ) {
        (Some(za), Some(zb)) => {
            let z = za.min(zb);
            ((za - zb).abs() / z, (za - zb).abs(), z)
        }
        _ => (f64::INFINITY, f64::INFINITY, 0.0),
    }
}

/// 2D corners: clusters of end points from at least two different segments, joined when
/// closer than `radius` (single linkage).
pub fn find_corners(observations: &[AdjacencyObservation], radius: f64) -> Vec<Corner> {
    let ends: Vec<(usize, usize, DVec2)> = observations
        .iter()
        .enumerate()
        .flat_map(|(o, obs)| (0..2).map(move |e| (o, e, DVec2::from(obs.endpoints[e]))))
        .collect();
    let mut uf = UnionFind::new(ends.len());
    for a in 0..ends.len() {
        for b in a + 1..ends.len() {
            if ends[a].0 != ends[b].0 && ends[a].2.distance(ends[b].2) <= radius {
                uf.union(a, b);
            }
        }
    }
    let mut clusters: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
    for a in 0..ends.len() {
        clusters.entry(uf.find(a)).or_default().push(a);
    }
    let mut corners = Vec::new();
    for members in clusters.into_values() {
        let mut segments: Vec<usize> = members.iter().map(|&a| ends[a].0).collect();
        segments.sort_unstable();
        segments.dedup();
        if segments.len() < 2 {
            continue;
        }
        let position = members.iter().map(|&a| ends[a].2).sum::<DVec2>() / members.len() as f64;
        let mut planes: Vec<usize> = segments
            .iter()
            .flat_map(|&o| observations[o].planes)
            .collect();
        planes.sort_unstable();
        planes.dedup();
        corners.push(Corner {
            position: position.to_array(),
            ends: members
                .iter()
                .map(|&a| CornerEnd {
                    observation: ends[a].0,
                    end: ends[a].1,
                })
                .collect(),
            planes,
        });
    }
    corners
}

/// Groups all views' observations per pair of global planes (ids in order of the pair) and
/// writes each observation's `adjacency`.
pub fn aggregate(views: &mut [ViewInit]) -> Vec<Adjacency> {
    let mut by_pair: BTreeMap<(usize, usize), Vec<ObservationRef>> = BTreeMap::new();
    for v in views.iter() {
        for (index, o) in v.observations.iter().enumerate() {
            let key = (o.planes[0].min(o.planes[1]), o.planes[0].max(o.planes[1]));
            by_pair.entry(key).or_default().push(ObservationRef {
                view: v.view,
                index,
            });
        }
    }
    let adjacencies: Vec<Adjacency> = by_pair
        .into_iter()
        .enumerate()
        .map(|(id, ((a, b), observations))| Adjacency {
            id,
            planes: [a, b],
            observations,
        })
        .collect();
    let view_pos: BTreeMap<usize, usize> =
        views.iter().enumerate().map(|(i, v)| (v.view, i)).collect();
    for adj in &adjacencies {
        for r in &adj.observations {
            views[view_pos[&r.view]].observations[r.index].adjacency = adj.id;
        }
    }
    adjacencies
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tls_line_fit_recovers_a_slanted_line_and_its_extent() {
        let dir = DVec2::new(3.0, 1.0).normalize();
        let normal = dir.perp();
        let points: Vec<DVec2> = (0..101)
            .map(|i| {
                DVec2::new(10.0, 20.0)
                    + dir * i as f64 * 0.5
                    + normal * if i % 2 == 0 { 0.3 } else { -0.3 }
            })
            .collect();
        let fit = fit_line(&points).unwrap();
        assert!(fit.direction.dot(dir).abs() > 0.9999);
        assert!((fit.rms - 0.3).abs() < 0.01, "rms {}", fit.rms);
        assert!(
            (fit.length() - 50.0).abs() < 0.05,
            "length {}",
            fit.length()
        );
        let ends = fit.endpoints();
        let start = DVec2::new(10.0, 20.0);
        assert!(ends.iter().any(|e| e.distance(start) < 0.35));
    }

    #[test]
    fn tls_fits_a_vertical_line_that_ordinary_least_squares_cannot() {
        let points: Vec<DVec2> = (0..50).map(|i| DVec2::new(7.5, i as f64)).collect();
        let fit = fit_line(&points).unwrap();
        assert!(fit.direction.x.abs() < 1e-9 && fit.rms < 1e-9);
    }

    fn labels_from(w: usize, h: usize, f: impl Fn(usize, usize) -> i32) -> Vec<i32> {
        (0..w * h).map(|p| f(p % w, p / w)).collect()
    }

    fn straight_observations(labels: &[i32], w: usize, h: usize) -> Vec<AdjacencyObservation> {
        boundary_pixels(labels, w, h, 2)
            .into_iter()
            .filter_map(|((i, j), px)| {
                let c: Vec<DVec2> = px.iter().map(|&p| pixel_centre_at(p as usize, w)).collect();
                let l = fit_line(&c)?;
                (l.rms < 1.5).then(|| {
                    let e = l.endpoints();
                    AdjacencyObservation {
                        regions: [i, j],
                        planes: [i, j],
                        boundary: Vec::new(),
                        line: Line2 {
                            point: l.point.to_array(),
                            direction: l.direction.to_array(),
                        },
                        rms_px: l.rms,
                        length_px: l.length(),
                        endpoints: [e[0].to_array(), e[1].to_array()],
                        adjacency: 0,
                    }
                })
            })
            .collect()
    }

    #[test]
    fn a_t_junction_gives_one_corner_of_three_segments() {
        // Region 0 on top, regions 1 and 2 below, split at x = 40: a T at (40, 30).
        let (w, h) = (80, 60);
        let labels = labels_from(w, h, |x, y| {
            if y < 30 {
                0
            } else if x < 40 {
                1
            } else {
                2
            }
        });
        let obs = straight_observations(&labels, w, h);
        assert_eq!(obs.len(), 3);
        let corners = find_corners(&obs, 5.0);
        assert_eq!(corners.len(), 1, "{corners:?}");
        let c = DVec2::from(corners[0].position);
        assert!(c.distance(DVec2::new(40.0, 30.0)) < 2.0, "corner at {c}");
        assert_eq!(corners[0].planes, vec![0, 1, 2]);
    }

    #[test]
    fn an_l_junction_gives_one_corner_of_two_segments() {
        // Region 0 is the top-left quadrant, 1 to its right, 2 below it, the rest unlabelled.
        let (w, h) = (80, 60);
        let labels = labels_from(w, h, |x, y| match (x < 40, y < 30) {
            (true, true) => 0,
            (false, true) => 1,
            (true, false) => 2,
            _ => -1,
        });
        let obs = straight_observations(&labels, w, h);
        assert_eq!(obs.len(), 2, "{obs:?}");
        let corners = find_corners(&obs, 5.0);
        assert_eq!(corners.len(), 1);
        assert!(DVec2::from(corners[0].position).distance(DVec2::new(40.0, 30.0)) < 2.5);
        assert_eq!(corners[0].ends.len(), 2);
    }

    #[test]
    fn end_points_further_apart_than_the_radius_make_no_corner() {
        // Region 0 on top; below it region 1 on the left and 2 on the right, 20 px apart.
        let (w, h) = (80, 60);
        let labels = labels_from(w, h, |x, y| match (y < 20, x) {
            (true, _) => 0,
            (false, 0..=29) => 1,
            (false, 50..) => 2,
            _ => -1,
        });
        let obs = straight_observations(&labels, w, h);
        assert_eq!(obs.len(), 2);
        assert!(find_corners(&obs, 5.0).is_empty());
        assert_eq!(find_corners(&obs, 25.0).len(), 1);
    }

    #[test]
    fn boundary_pixels_bridge_a_one_pixel_unlabelled_gap() {
        let (w, h) = (10, 10);
        let labels = labels_from(w, h, |x, _| match x {
            0..=4 => 0,
            5 => -1,
            _ => 1,
        });
        let b = boundary_pixels(&labels, w, h, 2);
        let px = &b[&(0, 1)];
        assert_eq!(px.len(), 20);
        assert!(px.iter().all(|&p| p % 10 == 4 || p % 10 == 6));
    }
}
