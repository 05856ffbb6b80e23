//! What the app shows about each adjacency: the projected intersection line l_ij of the current
//! planes (the initial ones, or the optimizer's once it ran; see `Document::plane`) in a view,
//! and mu_ij, sigma2_ij and w_ij of its boundary pixels B_ij, from `model::residual`, the one
//! definition that L_topo and assembly's verification use, so the numbers on screen are theirs.

use glam::{DVec2, DVec3};

use crate::init::{AdjacencyObservation, PlaneParams};
use crate::model::geometry::two_plane_line;
use crate::model::residual::residual;
use crate::scene::Camera;

/// The paper's temperature for w_ij (`TrainConfig::topo_tau`'s default).
pub const TAU: f64 = 50.0;

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EdgeStats {
    pub mu: f64,
    pub sigma2: f64,
    pub w: f64,
}

/// The image line of the 3D intersection of two planes, as a point and unit direction, for
/// drawing; None when the planes are parallel or the line is behind the camera.
pub fn projected_line(camera: &Camera, a: &PlaneParams, b: &PlaneParams) -> Option<(DVec2, DVec2)> {
    let (p, dir) = two_plane_line((DVec3::from(a.normal), a.d), (DVec3::from(b.normal), b.d))?;
    // Two points of the line in front of the camera: start from the point nearest the camera.
    let c = camera.center();
    let base = p + dir * (c - p).dot(dir);
    let (q0, _) = camera.project(base)?;
    let (q1, _) = camera
        .project(base + dir * 0.5)
        .or_else(|| camera.project(base - dir * 0.5))?;
    let d = q1 - q0;
    (d.length() > 1e-9).then(|| (q0, d.normalize()))
}

/// mu, sigma2 and w of an observation under two planes; None for parallel planes or no pixels.
pub fn edge_stats(
    camera: &Camera,
    a: &PlaneParams,
    b: &PlaneParams,
    obs: &AdjacencyObservation,
) -> Option<EdgeStats> {
    let r = residual(camera, a.as_tuple(), b.as_tuple(), &obs.boundary)?;
    Some(EdgeStats {
        mu: r.mu,
        sigma2: r.sigma2,
        w: r.weight(TAU),
    })
}
