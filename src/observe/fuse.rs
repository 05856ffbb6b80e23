//! The views' evidence kept through re-observation: an adjacency observation that
//! initialization made, and that the trained planes still explain and the renders do not
//! contradict, stays in the re-observed structure. The renders of a trained model lose
//! structure that the priors showed (thin or small faces that fewer Gaussians cover than the
//! minimum region size, free Gaussians winning plane pixels, blurred creases), and they place
//! edge ends less precisely than crisp sensor segmentation; they also find what the priors
//! hid (walls a mask merged). So the re-observed views are a refinement of initialization's:
//! per view and plane pair, initialization's observation where the trained planes explain
//! it, the render's where initialization had none or the trained planes refuse it.
//!
//! "Explained": the mean distance mu of its B_ij pixels to the image of the trained planes'
//! intersection line is within the limit that assembly's verification applies (a share of
//! the view's diagonal plus the observation's own line residual). "Contradicted": around most
//! of its B_ij pixels (3x3) the render shows a third plane and not both of the pair, as when
//! training found an occluder in front of what the priors took for an edge; this counts only
//! where the render shows both planes somewhere in the view. Pixels the render leaves to no
//! plane (free Gaussians, nothing) neither confirm nor contradict.
//!
//! A plane the render lost in a view (measured on the five SUN3D frames after 1000
//! iterations: about half the planes with polygons at initialization had no rendered region
//! in some view, their pixels won by a neighbour's Gaussians) is one of two things. Where its
//! pixels render mostly as one plane within the merge's angle and depth step, it is that
//! plane's duplicate and stands for it in this view. Otherwise it is a surface the render
//! lost: its initialization pixels become its region again, taken from whatever covered them,
//! so that assembly bounds it where the views saw it.

use serde::{Deserialize, Serialize};

use crate::init::{AdjacencyObservation, InitParams, Region, ViewInit};
use crate::model::geometry::{pixel_centre_at, Plane};
use crate::model::residual::residual;
use crate::scene::Camera;

/// What became of one initialization observation that the re-observed view did not make
/// itself (or made differently): restored, or dropped and why.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InitEvidence {
    pub view: usize,
    /// The pair in the re-observed structure's plane ids (after merges), ascending.
    pub planes: [usize; 2],
    /// The pair in initialization's plane ids, ascending: what a user accepts to keep it.
    #[serde(default)]
    pub init_planes: [usize; 2],
    /// mu of its B_ij against the trained planes and the limit it was held to (px).
    pub mu_px: Option<f64>,
    pub limit_px: f64,
    pub boundary_px: usize,
    /// Share of its B_ij pixels around which the render shows a third plane (see
    /// `FuseParams::max_contradicted`).
    #[serde(default)]
    pub third_plane_share: f64,
    pub outcome: Outcome,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// The renders had no observation of the pair here; initialization's was put back.
    Restored,
    /// Both had one; initialization's B_ij (from the priors) took the render's place.
    Preferred,
    /// The trained planes do not explain it (mu over the limit, or no line).
    Unexplained,
    /// The renders show a third plane over most of its B_ij.
    Contradicted,
    /// The user accepted the pair (`FuseParams::keep`): kept whatever the renders show.
    Accepted,
}

impl Outcome {
    pub fn kept(self) -> bool {
        matches!(
            self,
            Outcome::Restored | Outcome::Preferred | Outcome::Accepted
        )
    }
}

impl std::fmt::Display for InitEvidence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mu = self.mu_px.map_or("-".into(), |m| format!("{m:.2}"));
        let what = match self.outcome {
            Outcome::Restored => "restored from initialization",
            Outcome::Preferred => "initialization's boundary kept over the render's",
            Outcome::Unexplained => "dropped: the trained planes do not explain it",
            Outcome::Contradicted => "dropped: the renders show another plane there",
            Outcome::Accepted => "kept: accepted by the user",
        };
        write!(
            f,
            "view {} planes {}-{}: {what} (mu {mu} px, limit {:.2} px, {} B_ij px, {:.0}% beside \
             a third plane)",
            self.view,
            self.planes[0],
            self.planes[1],
            self.limit_px,
            self.boundary_px,
            100.0 * self.third_plane_share
        )
    }
}

/// How far a kept observation may sit from the trained planes' line: the same rule as
/// assembly's verification (`AssembleParams::max_mu_frac`, `max_mu_rms`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FuseParams {
    pub enabled: bool,
    pub max_mu_frac: f64,
    pub max_mu_rms: f64,
    /// Share of B_ij pixels showing only a third plane past which the renders contradict.
    pub max_contradicted: f64,
    /// A plane the render lost in a view (no region), whose initialization pixels render as
    /// one other plane within this angle (degrees) and relative depth step at the region's
    /// centre, is that plane's duplicate there (a merge the renders made by covering it);
    /// otherwise it is a surface the render lost and its pixels are restored.
    pub alias_max_angle_deg: f64,
    pub alias_max_step: f64,
    /// Whether a lost plane that no similar plane covers gets its initialization pixels back
    /// as its region (else only the pixels no other plane renders, as for any kept pair).
    pub restore_lost: bool,
    /// Whether initialization's B_ij replaces the render's where both observed the pair.
    pub prefer_init: bool,
    /// Pairs of initialization's plane ids (ascending) the user accepted: their observations
    /// are kept even where the trained planes or the renders refuse them.
    pub keep: Vec<[usize; 2]>,
}

impl Default for FuseParams {
    fn default() -> Self {
        let a = crate::assemble::AssembleParams::default();
        let m = super::MergeParams::default();
        FuseParams {
            enabled: true,
            max_mu_frac: a.max_mu_frac,
            max_mu_rms: a.max_mu_rms,
            max_contradicted: 0.5,
            alias_max_angle_deg: m.max_angle_deg,
            alias_max_step: m.max_gap_rel,
            restore_lost: true,
            prefer_init: true,
            keep: Vec::new(),
        }
    }
}

/// Share of `boundary`'s pixels whose 3x3 neighbourhood in `rendered` shows a third plane
/// where one of `a` and `b` should be (an empty render, -1, is no evidence either way).
fn contradicted_share(boundary: &[[u32; 2]], rendered: &[i32], w: usize, a: i32, b: i32) -> f64 {
    if boundary.is_empty() || w == 0 {
        return 0.0;
    }
    let h = rendered.len() / w;
    let mut bad = 0usize;
    for &[x, y] in boundary {
        let (x, y) = (x as usize, y as usize);
        let (mut has_a, mut has_b, mut other) = (false, false, false);
        for yy in y.saturating_sub(1)..(y + 2).min(h) {
            for xx in x.saturating_sub(1)..(x + 2).min(w) {
                match rendered[yy * w + xx] {
                    l if l == a => has_a = true,
                    l if l == b => has_b = true,
                    l if l >= 0 => other = true,
                    _ => {}
                }
            }
        }
        if other && !(has_a && has_b) {
            bad += 1;
        }
    }
    bad as f64 / boundary.len() as f64
}

/// The region index of `plane` in `view`, adding one made of initialization's pixels of that
/// plane when the render gave it none: where the render shows no other plane, or, for a plane
/// the render lost in this view (`lost`), all of them (another plane's Gaussians covering
/// them is the loss being undone, not evidence).
#[allow(clippy::too_many_arguments)]
fn region_for(
    view: &mut ViewInit,
    init_view: &ViewInit,
    rendered: &[i32],
    plane: usize,
    plane_map: &[usize],
    planes: &[Plane],
    lost: bool,
    rendered_regions: usize,
) -> usize {
    if let Some(r) = view.regions.iter().position(|r| r.plane == Some(plane)) {
        return r;
    }
    let w = view.width as usize;
    let index = view.regions.len();
    let init_planes = init_view.plane_labels();
    let (mut n, mut sx, mut sy) = (0usize, 0.0, 0.0);
    for (i, &p) in init_planes.iter().enumerate() {
        let here = p >= 0 && plane_map.get(p as usize) == Some(&plane);
        let free = lost
            || rendered
                .get(i)
                .is_none_or(|&l| l < 0 || l as usize == plane);
        // A lost plane takes its pixels from the render's regions, not from another restored one.
        let unclaimed = view
            .labels
            .get(i)
            .is_some_and(|&r| r < 0 || (lost && (r as usize) < rendered_regions));
        if here && free && unclaimed {
            view.labels[i] = index as i32;
            let c = pixel_centre_at(i, w);
            (n, sx, sy) = (n + 1, sx + c.x, sy + c.y);
        }
    }
    let nf = n.max(1) as f64;
    view.regions.push(Region {
        pixels: n,
        centroid: [sx / nf, sy / nf],
        segment: plane as u32,
        plane: Some(plane),
        local_plane: planes.get(plane).copied(),
        inlier_ratio: 1.0,
    });
    index
}

/// Every region's pixel count and centroid from `view.labels`, after restored regions took
/// pixels from the render's.
fn recount(view: &mut ViewInit) {
    let w = view.width as usize;
    let mut sums = vec![(0usize, 0.0, 0.0); view.regions.len()];
    for (i, &r) in view.labels.iter().enumerate() {
        if let Some(s) = usize::try_from(r).ok().and_then(|r| sums.get_mut(r)) {
            let c = pixel_centre_at(i, w);
            *s = (s.0 + 1, s.1 + c.x, s.2 + c.y);
        }
    }
    for (region, (n, sx, sy)) in view.regions.iter_mut().zip(sums) {
        region.pixels = n;
        if n > 0 {
            region.centroid = [sx / n as f64, sy / n as f64];
        }
    }
}

/// Whether planes `p` and `c` are one surface where the ray through `pixel` meets them: within
/// the angle and relative depth step `params` allows.
fn same_surface(
    p: &Plane,
    c: &Plane,
    camera: &Camera,
    pixel: [f64; 2],
    params: &FuseParams,
) -> bool {
    let cos = p
        .normal
        .normalize_or_zero()
        .dot(c.normal.normalize_or_zero());
    if cos < params.alias_max_angle_deg.to_radians().cos() {
        return false;
    }
    let at = glam::DVec2::from(pixel);
    match (p.pixel_depth(camera, at), c.pixel_depth(camera, at)) {
        (Some(a), Some(b)) => (a - b).abs() <= params.alias_max_step * a.min(b),
        _ => false,
    }
}

/// Per initialization plane id, the re-observed plane it stands for in this view: `plane_map`,
/// except that a plane the render lost here whose pixels render mostly as one similar plane is
/// that plane (`same_surface`). Also the planes the render lost that no similar plane covers.
fn view_map(
    init_view: &ViewInit,
    rendered: &[i32],
    plane_map: &[usize],
    camera: &Camera,
    planes: &[Plane],
    params: &FuseParams,
    shown: &[usize],
) -> (Vec<usize>, Vec<usize>) {
    let mut map = plane_map.to_vec();
    let mut lost = Vec::new();
    // Rendered labels over each initialization region's pixels.
    let mut under: Vec<std::collections::BTreeMap<i32, usize>> =
        vec![Default::default(); init_view.regions.len()];
    for (&r, &l) in init_view.labels.iter().zip(rendered) {
        if let (Some(h), true) = (
            usize::try_from(r).ok().and_then(|r| under.get_mut(r)),
            l >= 0,
        ) {
            *h.entry(l).or_default() += 1;
        }
    }
    for (region, h) in init_view.regions.iter().zip(&under) {
        let Some(p_init) = region.plane else { continue };
        let Some(&p) = plane_map.get(p_init) else {
            continue;
        };
        if shown.contains(&p) || p >= planes.len() {
            continue;
        }
        let cover = h
            .iter()
            .filter(|(&l, _)| l as usize != p)
            .max_by_key(|(_, &n)| n)
            .map(|(&l, _)| l as usize);
        match cover {
            Some(c)
                if c < planes.len()
                    && same_surface(&planes[p], &planes[c], camera, region.centroid, params) =>
            {
                if let Some(m) = map.get_mut(p_init) {
                    *m = c;
                }
            }
            _ => {
                if !lost.contains(&p) {
                    lost.push(p);
                }
            }
        }
    }
    (map, lost)
}

/// `view` (re-observed from `rendered`, the plane id per pixel after merges) with
/// initialization's observations of `init_view` put in where the trained `planes` explain
/// them; `plane_map` takes initialization's plane ids to the merged ones. Corners are found
/// again over the resulting observations. Returns what became of each initialization
/// observation the render did not reproduce as it was.
#[allow(clippy::too_many_arguments)]
pub fn fuse_view(
    view: &mut ViewInit,
    init_view: &ViewInit,
    rendered: &[i32],
    plane_map: &[usize],
    camera: &Camera,
    planes: &[Plane],
    init_params: &InitParams,
    params: &FuseParams,
) -> Vec<InitEvidence> {
    let w = view.width as usize;
    if !params.enabled || view.skipped.is_some() || rendered.len() != w * view.height as usize {
        return Vec::new();
    }
    let diag = (camera.intrinsics.width as f64).hypot(camera.intrinsics.height as f64);
    let rendered_regions = view.regions.len();
    let shown: Vec<usize> = view.regions.iter().filter_map(|r| r.plane).collect();
    let (plane_map, mut lost) = view_map(
        init_view, rendered, plane_map, camera, planes, params, &shown,
    );
    if !params.restore_lost {
        lost.clear();
    }
    let plane_map = plane_map.as_slice();
    let mut out = Vec::new();
    let mut from_init = vec![false; view.observations.len()];
    for o in &init_view.observations {
        let mapped = o.planes.map(|p| plane_map.get(p).copied());
        let [Some(a), Some(b)] = mapped else {
            continue;
        };
        if a == b || a >= planes.len() || b >= planes.len() {
            continue;
        }
        let pair = [a.min(b), a.max(b)];
        let init_pair = [o.planes[0].min(o.planes[1]), o.planes[0].max(o.planes[1])];
        let limit = params.max_mu_frac * diag + params.max_mu_rms * o.rms_px;
        let mu = residual(camera, &planes[a], &planes[b], &o.boundary).map(|r| r.mu);
        let existing = view
            .observations
            .iter()
            .position(|q| [q.planes[0].min(q.planes[1]), q.planes[0].max(q.planes[1])] == pair);
        // A third plane over the boundary speaks against it only where the render shows both
        // planes in this view: over a plane it lost, the third plane is the loss itself.
        let third = if shown.contains(&a) && shown.contains(&b) {
            contradicted_share(&o.boundary, rendered, w, a as i32, b as i32)
        } else {
            0.0
        };
        let outcome = if !mu.is_some_and(|m| m <= limit) {
            Outcome::Unexplained
        } else if third > params.max_contradicted {
            Outcome::Contradicted
        } else if existing.is_some() {
            Outcome::Preferred
        } else {
            Outcome::Restored
        };
        let outcome = if !outcome.kept() && params.keep.contains(&init_pair) {
            Outcome::Accepted
        } else {
            outcome
        };
        if outcome.kept() {
            let ra = region_for(
                view,
                init_view,
                rendered,
                a,
                plane_map,
                planes,
                lost.contains(&a),
                rendered_regions,
            );
            let rb = region_for(
                view,
                init_view,
                rendered,
                b,
                plane_map,
                planes,
                lost.contains(&b),
                rendered_regions,
            );
            let ((ra, a), (rb, b)) = if ra <= rb {
                ((ra, a), (rb, b))
            } else {
                ((rb, b), (ra, a))
            };
            let kept = AdjacencyObservation {
                regions: [ra, rb],
                planes: [a, b],
                ..o.clone()
            };
            match existing {
                // Two of initialization's regions that merged into one plane: the longer
                // boundary stands for the pair.
                Some(i) if from_init[i] => {
                    if view.observations[i].boundary.len() < kept.boundary.len() {
                        view.observations[i] = kept;
                    }
                    continue;
                }
                Some(i) => {
                    if params.prefer_init {
                        view.observations[i] = kept;
                    }
                    from_init[i] = true;
                }
                None => {
                    view.observations.push(kept);
                    from_init.push(true);
                }
            }
        }
        // Where the render kept the pair itself, a refused initialization observation
        // loses nothing.
        if existing.is_none() || outcome.kept() {
            out.push(InitEvidence {
                view: view.view,
                planes: pair,
                init_planes: init_pair,
                mu_px: mu,
                limit_px: limit,
                boundary_px: o.boundary.len(),
                third_plane_share: third,
                outcome,
            });
        }
    }
    // The extent of a lost surface comes from where the views saw it, with or without an
    // observation kept.
    for &p in &lost {
        region_for(
            view,
            init_view,
            rendered,
            p,
            plane_map,
            planes,
            true,
            rendered_regions,
        );
    }
    recount(view);
    view.corners = crate::init::topology::adjacency::find_corners(
        &view.observations,
        init_params.corner_radius_px,
    );
    out
}

/// How many of initialization's observations ended each way, for reports: `{"restored": n,
/// "preferred": n, "unexplained": n, "contradicted": n}`.
pub fn counts(evidence: &[InitEvidence]) -> serde_json::Value {
    let count = |o: Outcome| evidence.iter().filter(|e| e.outcome == o).count();
    serde_json::json!({
        "restored": count(Outcome::Restored),
        "preferred": count(Outcome::Preferred),
        "unexplained": count(Outcome::Unexplained),
        "contradicted": count(Outcome::Contradicted),
        "accepted": count(Outcome::Accepted),
    })
}

/// One line: how many of initialization's observations were restored, preferred and dropped.
pub fn summary(evidence: &[InitEvidence]) -> String {
    let count = |o: Outcome| evidence.iter().filter(|e| e.outcome == o).count();
    format!(
        "of initialization's observations the renders lacked, {} restored, {} dropped ({} \
         unexplained by the trained planes, {} contradicted by the renders); {} preferred over \
         the render's",
        count(Outcome::Restored),
        count(Outcome::Unexplained) + count(Outcome::Contradicted),
        count(Outcome::Unexplained),
        count(Outcome::Contradicted),
        count(Outcome::Preferred)
    ) + &match count(Outcome::Accepted) {
        0 => String::new(),
        n => format!("; {n} kept as the user accepted"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    #[test]
    fn a_plane_covered_by_a_near_copy_is_the_same_surface_and_by_another_is_not() {
        let cam = Camera {
            intrinsics: crate::scene::Intrinsics {
                width: 100,
                height: 100,
                fx: 100.0,
                fy: 100.0,
                cx: 50.0,
                cy: 50.0,
            },
            rotation: glam::DMat3::IDENTITY,
            translation: DVec3::ZERO,
        };
        let p = FuseParams::default();
        // The wall z = 3 and a copy 2 cm nearer and 3 degrees turned: one surface.
        let wall = Plane::new(DVec3::NEG_Z, 3.0);
        let t = 3f64.to_radians();
        let copy = Plane::new(DVec3::new(t.sin(), 0.0, -t.cos()), 2.98);
        assert!(same_surface(&wall, &copy, &cam, [50.0, 50.0], &p));
        // 20 cm in front of it (a cupboard door) is not; nor is a plane 30 degrees off.
        let door = Plane::new(DVec3::NEG_Z, 2.8);
        assert!(!same_surface(&wall, &door, &cam, [50.0, 50.0], &p));
        let t = 30f64.to_radians();
        let turned = Plane::new(DVec3::new(t.sin(), 0.0, -t.cos()), 3.0);
        assert!(!same_surface(&wall, &turned, &cam, [50.0, 50.0], &p));
    }

    #[test]
    fn a_third_plane_over_the_boundary_contradicts_it() {
        let w = 5;
        let mut rendered = vec![-1; 25];
        let boundary = [[2u32, 2u32]];
        // Nothing rendered, or only one of the pair: no contradiction.
        assert_eq!(contradicted_share(&boundary, &rendered, w, 0, 1), 0.0);
        rendered[w + 1] = 1;
        assert_eq!(contradicted_share(&boundary, &rendered, w, 0, 1), 0.0);
        // A third plane where plane 0 should be.
        rendered[2 * w + 2] = 7;
        assert_eq!(contradicted_share(&boundary, &rendered, w, 0, 1), 1.0);
        // Both of the pair meet there after all.
        rendered[3 * w + 3] = 0;
        assert_eq!(contradicted_share(&boundary, &rendered, w, 0, 1), 0.0);
    }
}
