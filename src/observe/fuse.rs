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
//! training found an occluder in front of what the priors took for an edge. Pixels the render
//! leaves to no plane (free Gaussians, nothing) neither confirm nor contradict.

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
            "view {} planes {}-{}: {what} (mu {mu} px, limit {:.2} px, {} B_ij px)",
            self.view, self.planes[0], self.planes[1], self.limit_px, self.boundary_px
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
    /// Pairs of initialization's plane ids (ascending) the user accepted: their observations
    /// are kept even where the trained planes or the renders refuse them.
    pub keep: Vec<[usize; 2]>,
}

impl Default for FuseParams {
    fn default() -> Self {
        let a = crate::assemble::AssembleParams::default();
        FuseParams {
            enabled: true,
            max_mu_frac: a.max_mu_frac,
            max_mu_rms: a.max_mu_rms,
            max_contradicted: 0.5,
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
/// plane (where the render shows no other plane) when the render gave it none.
fn region_for(
    view: &mut ViewInit,
    init_view: &ViewInit,
    rendered: &[i32],
    plane: usize,
    plane_map: &[usize],
    planes: &[Plane],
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
        let free = rendered
            .get(i)
            .is_none_or(|&l| l < 0 || l as usize == plane);
        if here && free && view.labels.get(i) == Some(&-1) {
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
        let outcome = if !mu.is_some_and(|m| m <= limit) {
            Outcome::Unexplained
        } else if contradicted_share(&o.boundary, rendered, w, a as i32, b as i32)
            > params.max_contradicted
        {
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
            let ra = region_for(view, init_view, rendered, a, plane_map, planes);
            let rb = region_for(view, init_view, rendered, b, plane_map, planes);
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
                    view.observations[i] = kept;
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
                outcome,
            });
        }
    }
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
