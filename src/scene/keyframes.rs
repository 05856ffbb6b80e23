//! Keyframe selection for long sequences: a view is kept when what it sees overlaps the last
//! kept view's by less than a share, measured by carrying a grid of its pixels (at their
//! depth where the view has depth, else at the sequence's typical depth) into the other view
//! and counting those that land inside it, in front and, where that view has depth, on its
//! surface. Consecutive RGB-D frames at 30 Hz are nearly the same image: hundreds of them add
//! time and memory and no structure. Either the share is given (`min_overlap`) or the number
//! of views (`count`), which the share is then searched for.

#![cfg_attr(not(test), warn(clippy::unwrap_used, clippy::indexing_slicing))]

use glam::DVec2;
use serde::Serialize;

use super::Camera;

/// Which views to keep.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum KeyframeRule {
    /// Keep a view when its overlap with the last kept one falls under this share (0-1).
    MinOverlap(f64),
    /// Keep (at most) this many views, the share searched for.
    Count(usize),
}

/// A view as selection sees it: its camera and, where it has one, its depth (metres, row
/// major, 0 where unknown).
pub struct KeyframeView<'a> {
    pub camera: Camera,
    pub depth: Option<&'a [f32]>,
}

/// The views kept and why.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct KeyframeSelection {
    /// Indices of the views kept, ascending (`view_from_keyframe`).
    pub view_from_keyframe: Vec<usize>,
    pub views: usize,
    /// The overlap share under which a view was kept.
    pub min_overlap: f64,
    /// The median overlap of consecutive kept views.
    pub median_overlap: f64,
}

impl KeyframeSelection {
    /// Keeps the items at the kept views' indices, in order (views, their ground truth, an
    /// import's frames).
    pub fn retain<T>(&self, items: &mut Vec<T>) {
        let mut n = 0;
        items.retain(|_| {
            n += 1;
            self.view_from_keyframe.binary_search(&(n - 1)).is_ok()
        });
    }

    /// One line for a log: how many of how many, and at what overlap.
    pub fn describe(&self) -> String {
        format!(
            "keyframes: {} of {} views kept (a view is kept when it overlaps the last kept one \
             by under {:.0}%; consecutive keyframes overlap by {:.0}% (median))",
            self.view_from_keyframe.len(),
            self.views,
            100.0 * self.min_overlap,
            100.0 * self.median_overlap
        )
    }
}

/// Pixels sampled per view along each side of the grid.
const GRID: usize = 24;
/// A carried point is on the other view's surface when their depths agree within this share
/// (sensor noise and a few centimetres of pose error at 3 m stay inside).
const DEPTH_AGREE_REL: f64 = 0.1;
/// Depth assumed where no view has any.
const FALLBACK_DEPTH_M: f64 = 2.5;

/// The sampled points of `v` in the world: its grid pixels at their depth, or at `typical`.
fn grid_points(v: &KeyframeView, typical: f64) -> Vec<glam::DVec3> {
    let k = &v.camera.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let mut out = Vec::with_capacity(GRID * GRID);
    for gy in 0..GRID {
        for gx in 0..GRID {
            let x = ((gx as f64 + 0.5) * w as f64 / GRID as f64) as usize;
            let y = ((gy as f64 + 0.5) * h as f64 / GRID as f64) as usize;
            let z = match v.depth {
                Some(d) => match d.get(y * w + x) {
                    Some(&z) if z > 0.0 && z.is_finite() => z as f64,
                    // A pixel without depth says nothing of overlap.
                    _ => continue,
                },
                None => typical,
            };
            let pixel = DVec2::new(x as f64 + 0.5, y as f64 + 0.5);
            let ray = v.camera.ray_camera(pixel) * z;
            out.push(v.camera.camera_to_world().transform_point3(ray));
        }
    }
    out
}

/// The share of `points` (seen by another view) that `v` also sees.
fn seen_share(points: &[glam::DVec3], v: &KeyframeView) -> f64 {
    if points.is_empty() {
        return 0.0;
    }
    let k = &v.camera.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let seen = points
        .iter()
        .filter(|&&p| {
            let Some((px, z)) = v.camera.project(p) else {
                return false;
            };
            if px.x < 0.0 || px.y < 0.0 || px.x >= w as f64 || px.y >= h as f64 {
                return false;
            }
            match v.depth {
                None => true,
                Some(d) => match d.get(px.y as usize * w + px.x as usize) {
                    // Behind the surface this view sees: occluded here.
                    Some(&dz) if dz > 0.0 => (z - dz as f64).abs() <= DEPTH_AGREE_REL * dz as f64,
                    // No depth there: count it seen, as the image still shows it.
                    _ => true,
                },
            }
        })
        .count();
    seen as f64 / points.len() as f64
}

/// The median positive depth of the views' grids: the distance assumed for views without
/// depth.
fn typical_depth(views: &[KeyframeView]) -> f64 {
    let mut z: Vec<f64> = views
        .iter()
        .filter_map(|v| v.depth)
        .flat_map(|d| d.iter().step_by(97).copied())
        .filter(|&z| z > 0.0 && z.is_finite())
        .map(f64::from)
        .collect();
    if z.is_empty() {
        return FALLBACK_DEPTH_M;
    }
    z.sort_by(f64::total_cmp);
    z.get(z.len() / 2).copied().unwrap_or(FALLBACK_DEPTH_M)
}

/// Overlap of two views: the smaller of the two ways' shares (a view turned to a new wall
/// overlaps little, whichever way it is measured).
struct Overlaps<'a> {
    views: &'a [KeyframeView<'a>],
    points: Vec<Vec<glam::DVec3>>,
}

impl Overlaps<'_> {
    fn between(&self, a: usize, b: usize) -> f64 {
        let (Some(pa), Some(pb), Some(va), Some(vb)) = (
            self.points.get(a),
            self.points.get(b),
            self.views.get(a),
            self.views.get(b),
        ) else {
            return 0.0;
        };
        seen_share(pa, vb).min(seen_share(pb, va))
    }

    /// The views kept with threshold `min_overlap`, in order, with consecutive overlaps.
    fn greedy(&self, min_overlap: f64) -> (Vec<usize>, Vec<f64>) {
        let mut kept = vec![0];
        let mut overlaps = Vec::new();
        for i in 1..self.views.len() {
            let last = *kept.last().unwrap_or(&0);
            let o = self.between(last, i);
            if o < min_overlap {
                kept.push(i);
                overlaps.push(o);
            }
        }
        (kept, overlaps)
    }
}

/// The views to keep of `views` (in sequence order) by `rule`. An empty input keeps none.
pub fn select(views: &[KeyframeView], rule: KeyframeRule) -> KeyframeSelection {
    let typical = typical_depth(views);
    let o = Overlaps {
        views,
        points: views.iter().map(|v| grid_points(v, typical)).collect(),
    };
    let finish = |min_overlap: f64, (kept, overlaps): (Vec<usize>, Vec<f64>)| {
        let mut sorted = overlaps;
        sorted.sort_by(f64::total_cmp);
        KeyframeSelection {
            view_from_keyframe: kept,
            views: views.len(),
            min_overlap,
            median_overlap: sorted.get(sorted.len() / 2).copied().unwrap_or(1.0),
        }
    };
    if views.is_empty() {
        return finish(0.0, (Vec::new(), Vec::new()));
    }
    match rule {
        KeyframeRule::MinOverlap(t) => finish(t, o.greedy(t)),
        KeyframeRule::Count(n) => {
            if n >= views.len() {
                let all = (0..views.len()).collect();
                return finish(1.0, (all, Vec::new()));
            }
            // More views are kept as the share rises; find the highest share that keeps at
            // most n (the count is not strictly monotone in it, so the best seen is kept).
            let (mut lo, mut hi) = (0.0, 1.0);
            let mut best = (0.0, o.greedy(0.0));
            for _ in 0..24 {
                let mid = 0.5 * (lo + hi);
                let r = o.greedy(mid);
                if r.0.len() <= n {
                    if r.0.len() >= best.1 .0.len() {
                        best = (mid, r);
                    }
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            finish(best.0, best.1)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Intrinsics;
    use glam::DVec3;

    /// A camera `x` metres along a wall 2 m away, looking at it.
    fn camera(x: f64, turn_deg: f64) -> Camera {
        let k = Intrinsics::from_fov(64, 48, 60.0);
        let dir = DVec3::new(
            turn_deg.to_radians().sin(),
            0.0,
            turn_deg.to_radians().cos(),
        );
        let eye = DVec3::new(x, 0.0, 0.0);
        Camera::look_at(k, eye, eye + dir, DVec3::new(0.0, -1.0, 0.0))
    }

    fn wall_depth(c: &Camera) -> Vec<f32> {
        let k = &c.intrinsics;
        let mut d = Vec::new();
        for y in 0..k.height {
            for x in 0..k.width {
                let (o, dir) = c.ray_world(DVec2::new(x as f64 + 0.5, y as f64 + 0.5));
                // The wall z = 2; ray depth is camera z, and dir has camera z = 1.
                let t = (2.0 - o.z) / dir.z;
                d.push(if t > 0.0 { t as f32 } else { 0.0 });
            }
        }
        d
    }

    #[test]
    fn a_slow_sweep_keeps_views_as_the_overlap_runs_out() {
        // 2.3 m of wall in view at 2 m (60 degrees); 100 views 2 cm apart sweep 2 m.
        let cams: Vec<Camera> = (0..100).map(|i| camera(0.02 * i as f64, 0.0)).collect();
        let depths: Vec<Vec<f32>> = cams.iter().map(wall_depth).collect();
        let views: Vec<KeyframeView> = cams
            .iter()
            .zip(&depths)
            .map(|(c, d)| KeyframeView {
                camera: *c,
                depth: Some(d),
            })
            .collect();
        let s = select(&views, KeyframeRule::MinOverlap(0.7));
        // Overlap 1 - dx / 2.31 m: under 0.7 after 0.7 m, i.e. every 35 views.
        assert_eq!(s.view_from_keyframe.first(), Some(&0));
        assert!(
            (3..=5).contains(&s.view_from_keyframe.len()),
            "{:?}",
            s.view_from_keyframe
        );
        assert!(s.median_overlap < 0.7 && s.median_overlap > 0.6, "{s:?}");
        let s = select(&views, KeyframeRule::Count(10));
        assert!(
            (8..=10).contains(&s.view_from_keyframe.len()),
            "{:?}",
            s.view_from_keyframe
        );
        let gaps: Vec<usize> = s
            .view_from_keyframe
            .windows(2)
            .map(|w| w[1] - w[0])
            .collect();
        assert!(
            gaps.iter().max().unwrap() - gaps.iter().min().unwrap() <= 2,
            "a steady sweep is kept at a steady spacing: {gaps:?}"
        );
        // Without depth the sequence's typical depth stands in, here none: 2.5 m.
        let blind: Vec<KeyframeView> = cams
            .iter()
            .map(|c| KeyframeView {
                camera: *c,
                depth: None,
            })
            .collect();
        let s = select(&blind, KeyframeRule::MinOverlap(0.7));
        assert!((2..=5).contains(&s.view_from_keyframe.len()), "{s:?}");
    }

    #[test]
    fn a_turn_is_kept_and_a_pause_is_not() {
        // Standing still for 20 frames, then turning 90 degrees in 30.
        let cams: Vec<Camera> = (0..20)
            .map(|_| camera(0.0, 0.0))
            .chain((1..=30).map(|i| camera(0.0, 3.0 * i as f64)))
            .collect();
        let views: Vec<KeyframeView> = cams
            .iter()
            .map(|c| KeyframeView {
                camera: *c,
                depth: None,
            })
            .collect();
        let s = select(&views, KeyframeRule::MinOverlap(0.6));
        assert!(
            s.view_from_keyframe.iter().all(|&i| i == 0 || i >= 20),
            "nothing kept while the camera stands still: {:?}",
            s.view_from_keyframe
        );
        assert!(s.view_from_keyframe.len() >= 3, "{s:?}");
        assert!(
            select(&views, KeyframeRule::Count(100))
                .view_from_keyframe
                .len()
                == 50
        );
        assert!(select(&[], KeyframeRule::Count(3))
            .view_from_keyframe
            .is_empty());
    }
}
