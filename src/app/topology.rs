//! What the app shows about each adjacency: the projected intersection line l_ij of the current
//! planes in a view, and the statistics of its boundary pixels B_ij against it (mu_ij, the mean
//! distance in pixels; sigma2_ij, its variance; w_ij = exp(-(mu + sigma2) / tau), paper Eq. 6).

use glam::{DVec2, DVec3};

use crate::init::{AdjacencyObservation, GlobalPlane};
use crate::model::geometry::two_plane_line;
use crate::scene::Camera;

/// The paper's temperature for w_ij.
pub const TAU: f64 = 50.0;

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EdgeStats {
    pub mu: f64,
    pub sigma2: f64,
    pub w: f64,
}

/// The image line of the 3D intersection of two planes, as a point and unit direction, or None
/// when the planes are parallel or the line is behind the camera.
pub fn projected_line(camera: &Camera, a: &GlobalPlane, b: &GlobalPlane) -> Option<(DVec2, DVec2)> {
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

pub fn boundary_stats(obs: &AdjacencyObservation, line: (DVec2, DVec2)) -> EdgeStats {
    let (p, d) = line;
    let n = DVec2::new(-d.y, d.x);
    let dist: Vec<f64> = obs
        .boundary
        .iter()
        .map(|q| {
            (DVec2::new(q[0] as f64 + 0.5, q[1] as f64 + 0.5) - p)
                .dot(n)
                .abs()
        })
        .collect();
    if dist.is_empty() {
        return EdgeStats::default();
    }
    let mu = dist.iter().sum::<f64>() / dist.len() as f64;
    let sigma2 = dist.iter().map(|x| (x - mu) * (x - mu)).sum::<f64>() / dist.len() as f64;
    EdgeStats {
        mu,
        sigma2,
        w: (-(mu + sigma2) / TAU).exp(),
    }
}
