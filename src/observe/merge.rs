//! Duplicates of one physical plane made one plane, by a multi-view test on the renders: two
//! planes within 10 degrees whose rendered regions touch, with their depths at the shared
//! boundary pixels (the two planes' depths along those rays) within a small share of the
//! depth, render one continuous surface and are one plane. Per-view depth scale error makes
//! initialization find one wall at offsets a few centimetres apart in different views; once
//! training has brought them together their renders meet without a step. A real step (a box
//! face in front of a wall, a recessed door deeper than the tolerance) keeps its two planes.
//!
//! Two surfaces that meet at a shallow crease (a cabinet door ajar from its wall, a table top
//! and a shelf a few degrees apart) have no step at their shared boundary, so the step test
//! alone merges them. What tells them apart is a view that segmented both: there each has its
//! own plane fitted to that view's depth, so the view's depth scale and warp, which make the
//! duplicates, are common to both. Where those two planes, evaluated at each region's centre,
//! are further apart than the planes' own fit residual allows, the view saw two surfaces and
//! the pair is not merged (`MergeParams::seen_apart_rms`).

use std::fmt;

use serde::{Deserialize, Serialize};

use glam::DVec2;

use crate::init::params::DepthNoise;
use crate::init::topology::adjacency::boundary_pixels;
use crate::init::InitResult;
use crate::model::geometry::{pixel_centre_at, Plane};
use crate::scene::Camera;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MergeParams {
    pub enabled: bool,
    /// Planes further apart in angle than this are never one surface (degrees). 10 degrees
    /// is where initialization and assembly stop calling two planes' meeting an edge
    /// (`adjacency_min_angle_deg`, `min_angle_deg`), so no edge is lost by a merge under it;
    /// a monocular normal prior and a depth warp leave duplicates 5-8 degrees apart.
    pub max_angle_deg: f64,
    /// The median of |D_a - D_b| / min(D_a, D_b) over the shared boundary pixels must be
    /// under this: 1.5% is 4.5 cm at 3 m, under the step a box or a door frame makes.
    pub max_gap_rel: f64,
    /// Shared boundary pixels needed over all views before the test is believed.
    pub min_boundary_px: usize,
    /// A view whose two regions' own planes lie further apart, at both regions' centres, than
    /// this many times the larger RMS residual of the two planes' fits (and than one sigma of
    /// the depth noise there) saw two surfaces; 0 turns the test off.
    pub seen_apart_rms: f64,
}

impl Default for MergeParams {
    fn default() -> Self {
        MergeParams {
            enabled: true,
            max_angle_deg: 10.0,
            max_gap_rel: 0.015,
            min_boundary_px: 40,
            seen_apart_rms: 3.0,
        }
    }
}

/// One merge and the evidence for it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Merge {
    pub kept: usize,
    pub absorbed: usize,
    pub angle_deg: f64,
    /// Median relative depth gap at the shared boundary, and the same in metres.
    pub median_gap_rel: f64,
    pub median_gap_m: f64,
    pub boundary_px: usize,
    pub views: Vec<usize>,
}

impl fmt::Display for Merge {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "merged plane {} into plane {}: {:.1} deg apart, their renders meet with a median \
             depth step of {:.2}% ({:.1} cm) over {} boundary pixels in {} views",
            self.absorbed,
            self.kept,
            self.angle_deg,
            100.0 * self.median_gap_rel,
            100.0 * self.median_gap_m,
            self.boundary_px,
            self.views.len()
        )
    }
}

#[derive(Default)]
struct PairEvidence {
    gaps_rel: Vec<f64>,
    gaps_m: Vec<f64>,
    views: Vec<usize>,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn angle_deg(a: &Plane, b: &Plane) -> f64 {
    a.normal.dot(b.normal).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Merges the planes that pass the test (largest rendered plane kept), relabels `labels` and
/// gives each merged group the pixel-weighted mean of its planes; returns the merges in the
/// order they were made.
pub fn merge_duplicates(
    planes: &mut [Plane],
    labels: &mut [Vec<i32>],
    cameras: &[Camera],
    params: &MergeParams,
) -> Vec<Merge> {
    merge_duplicates_seen(planes, labels, cameras, None, params)
}

/// [`merge_duplicates`], refusing the pairs that one of `seen`'s views segmented as two
/// surfaces (see the module documentation).
pub fn merge_duplicates_seen(
    planes: &mut [Plane],
    labels: &mut [Vec<i32>],
    cameras: &[Camera],
    seen: Option<(&InitResult, &DepthNoise)>,
    params: &MergeParams,
) -> Vec<Merge> {
    if !params.enabled {
        return Vec::new();
    }
    let n = planes.len();
    let mut rendered = vec![0usize; n];
    for l in labels.iter() {
        for &p in l {
            if p >= 0 && (p as usize) < n {
                rendered[p as usize] += 1;
            }
        }
    }
    let mut evidence: std::collections::BTreeMap<(usize, usize), PairEvidence> = Default::default();
    for (v, (l, cam)) in labels.iter().zip(cameras).enumerate() {
        let (w, h) = (
            cam.intrinsics.width as usize,
            cam.intrinsics.height as usize,
        );
        if l.len() != w * h {
            continue;
        }
        for ((a, b), pixels) in boundary_pixels(l, w, h, 1) {
            if a >= n || b >= n || angle_deg(&planes[a], &planes[b]) > params.max_angle_deg {
                continue;
            }
            let e = evidence.entry((a, b)).or_default();
            for p in pixels {
                let c = pixel_centre_at(p as usize, w);
                if let (Some(za), Some(zb)) =
                    (planes[a].pixel_depth(cam, c), planes[b].pixel_depth(cam, c))
                {
                    e.gaps_rel.push((za - zb).abs() / za.min(zb));
                    e.gaps_m.push((za - zb).abs());
                }
            }
            if e.views.last() != Some(&v) {
                e.views.push(v);
            }
        }
    }
    let mut candidates: Vec<Merge> = evidence
        .into_iter()
        .filter(|(_, e)| e.gaps_rel.len() >= params.min_boundary_px.max(1))
        .filter_map(|((a, b), mut e)| {
            let rel = median(&mut e.gaps_rel);
            let apart = seen.is_some_and(|(init, noise)| {
                seen_apart(init, cameras, noise, a, b, params.seen_apart_rms)
            });
            (rel <= params.max_gap_rel && !apart).then(|| {
                let (kept, absorbed) = if (rendered[b], a) > (rendered[a], b) {
                    (b, a)
                } else {
                    (a, b)
                };
                Merge {
                    kept,
                    absorbed,
                    angle_deg: angle_deg(&planes[a], &planes[b]),
                    median_gap_rel: rel,
                    median_gap_m: median(&mut e.gaps_m),
                    boundary_px: e.gaps_rel.len(),
                    views: e.views,
                }
            })
        })
        .collect();
    // The best-evidenced pairs first, so that a chain of merges grows from its surest link.
    candidates.sort_by(|x, y| {
        y.boundary_px
            .cmp(&x.boundary_px)
            .then((x.kept, x.absorbed).cmp(&(y.kept, y.absorbed)))
    });
    let mut root: Vec<usize> = (0..n).collect();
    let find = |root: &[usize], mut p: usize| {
        while root[p] != p {
            p = root[p];
        }
        p
    };
    let mut merges = Vec::new();
    for mut m in candidates {
        let (ra, rb) = (find(&root, m.kept), find(&root, m.absorbed));
        if ra == rb {
            continue;
        }
        // The group keeps the id of its largest rendered member.
        let (kept, absorbed) = if (rendered[rb], ra) > (rendered[ra], rb) {
            (rb, ra)
        } else {
            (ra, rb)
        };
        // Groups stay within the angle limit of each other, not just through a chain.
        if angle_deg(&planes[kept], &planes[absorbed]) > params.max_angle_deg {
            continue;
        }
        let (wk, wa) = (rendered[kept] as f64, rendered[absorbed] as f64);
        let t = if wk + wa > 0.0 { wa / (wk + wa) } else { 0.5 };
        let (pk, pa) = (planes[kept], planes[absorbed]);
        let normal = (pk.normal * (1.0 - t) + pa.normal * t).normalize();
        planes[kept] = Plane::new(normal, pk.d * (1.0 - t) + pa.d * t);
        rendered[kept] += rendered[absorbed];
        root[absorbed] = kept;
        (m.kept, m.absorbed) = (kept, absorbed);
        merges.push(m);
    }
    for p in 0..n {
        let r = find(&root, p);
        if r != p {
            planes[p] = planes[r];
        }
    }
    for l in labels.iter_mut() {
        for q in l.iter_mut() {
            if *q >= 0 && (*q as usize) < n {
                *q = find(&root, *q as usize) as i32;
            }
        }
    }
    merges
}

/// Whether some view of `init` segmented planes `a` and `b` as two regions whose own planes
/// lie apart, at both regions' centres, by more than `k` times the larger of the two global
/// planes' RMS residuals and more than one sigma of the depth noise there.
fn seen_apart(
    init: &InitResult,
    cameras: &[Camera],
    noise: &DepthNoise,
    a: usize,
    b: usize,
    k: f64,
) -> bool {
    if k <= 0.0 {
        return false;
    }
    let rms = |p: usize| init.planes.get(p).map_or(0.0, |g| g.rms_m);
    let tol_rms = k * rms(a).max(rms(b));
    init.views.iter().any(|v| {
        let Some(cam) = cameras.get(v.view) else {
            return false;
        };
        let of = |p: usize| {
            v.regions
                .iter()
                .filter(|r| r.plane == Some(p))
                .max_by_key(|r| r.pixels)
                .and_then(|r| r.local_plane.map(|l| (l, DVec2::from(r.centroid))))
        };
        let (Some((pa, ca)), Some((pb, cb))) = (of(a), of(b)) else {
            return false;
        };
        let apart_at = |c: DVec2| match (pa.pixel_depth(cam, c), pb.pixel_depth(cam, c)) {
            (Some(za), Some(zb)) => {
                let z = za.min(zb);
                (za - zb).abs() > tol_rms.max(noise.sigma(z))
            }
            _ => false,
        };
        apart_at(ca) && apart_at(cb)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::camera::Intrinsics;
    use glam::DVec3;

    /// A camera 3 m in front of the wall y = 0, looking at it; the left half of the image
    /// labelled plane 0, the right half plane 1.
    fn halves(second: Plane) -> (Vec<Plane>, Vec<Vec<i32>>, Vec<Camera>) {
        let k = Intrinsics::from_fov(64, 48, 60.0);
        let cam = Camera::look_at(
            k,
            DVec3::new(0.0, -3.0, 1.0),
            DVec3::new(0.0, 0.0, 1.0),
            DVec3::Z,
        );
        let labels = (0..64 * 48)
            .map(|i| if i % 64 < 32 { 0 } else { 1 })
            .collect();
        let wall = Plane::new(DVec3::new(0.0, -1.0, 0.0), 0.0);
        (vec![wall, second], vec![labels], vec![cam])
    }

    #[test]
    fn two_renders_of_one_wall_become_one_plane_with_the_evidence() {
        // 1.5 cm further and half a degree turned: what two views' scale errors leave.
        let t = 0.5f64.to_radians();
        let (mut planes, mut labels, cams) =
            halves(Plane::new(DVec3::new(t.sin(), -t.cos(), 0.0), -0.015));
        let merges = merge_duplicates(&mut planes, &mut labels, &cams, &MergeParams::default());
        assert_eq!(merges.len(), 1, "{merges:?}");
        let m = &merges[0];
        assert!(
            m.angle_deg < 0.6 && m.median_gap_m > 0.01 && m.median_gap_m < 0.02,
            "{m}"
        );
        assert_eq!(m.views, vec![0]);
        assert!(labels[0].iter().all(|&p| p == m.kept as i32));
        assert_eq!(planes[0], planes[1]);
        assert!(m.to_string().contains("merged plane"));
    }

    #[test]
    fn a_step_between_parallel_planes_keeps_both() {
        // A face 20 cm in front of the wall: parallel, touching in the image, not one surface.
        let (mut planes, mut labels, cams) = halves(Plane::new(DVec3::new(0.0, -1.0, 0.0), -0.2));
        let before = planes.clone();
        let merges = merge_duplicates(&mut planes, &mut labels, &cams, &MergeParams::default());
        assert!(merges.is_empty(), "{merges:?}");
        assert_eq!(planes, before);
        assert_eq!(labels[0].iter().filter(|&&p| p == 1).count(), 32 * 48);
    }
}
