//! What the app shows about each adjacency: the projected intersection line l_ij of the current
//! planes (the initial ones, or the optimizer's once it ran; see `Document::plane`) in a view,
//! and mu_ij, sigma2_ij and w_ij of its boundary pixels B_ij, from `model::residual` and
//! `geometry::LineImage`, the definitions that L_topo and assembly's verification use, so the
//! numbers and lines on screen are theirs.

use glam::DVec2;

use crate::init::AdjacencyObservation;
use crate::model::geometry::{LineImage, Plane};
use crate::model::residual::residual;
use crate::scene::Camera;
use crate::train::TrainConfig;

/// The temperature of w_ij that training uses: the app trains with `TrainConfig`'s defaults
/// (only the iteration count is set in the UI), so this is the run's tau, read from there.
pub fn tau() -> f64 {
    TrainConfig::default().topo_tau
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EdgeStats {
    pub mu: f64,
    pub sigma2: f64,
    pub w: f64,
}

/// The image line of the 3D intersection of two planes, as the point nearest the image centre
/// and a unit direction, for drawing; None when the planes are parallel or the line passes
/// through the camera centre.
pub fn projected_line(camera: &Camera, a: &Plane, b: &Plane) -> Option<(DVec2, DVec2)> {
    let l = LineImage::of_planes(camera, a, b)?;
    let k = &camera.intrinsics;
    Some((l.foot(DVec2::new(k.cx, k.cy)), l.direction()))
}

/// mu, sigma2 and w of an observation under two planes; None for parallel planes or no pixels.
pub fn edge_stats(
    camera: &Camera,
    a: &Plane,
    b: &Plane,
    obs: &AdjacencyObservation,
) -> Option<EdgeStats> {
    let r = residual(camera, a, b, &obs.boundary)?;
    Some(EdgeStats {
        mu: r.mu,
        sigma2: r.sigma2,
        w: r.weight(tau()),
    })
}
