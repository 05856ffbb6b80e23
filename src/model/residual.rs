//! The residual of one adjacency observation against two planes (paper Eq. 4-5): the image
//! l_ij of the planes' intersection line in a view, and the mean mu_ij and variance sigma2_ij
//! of the distances of the boundary pixels B_ij to it. This is the one definition: L_topo
//! (`train::topo`, which adds the gradient), assembly's verification (`assemble::verify`) and
//! the numbers the app shows (`app::topology`) all call it, so they agree to the bit.
//! The line image itself is `geometry::LineImage`; pixels are sampled at their centres
//! (`geometry::pixel_centre`).

use super::geometry::{LineImage, Plane};
use crate::scene::Camera;

/// mu_ij and sigma2_ij of one observation (pixels).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Residual {
    pub mu: f64,
    pub sigma2: f64,
}

impl Residual {
    /// w_ij = exp(-(mu + sigma2) / tau) (paper Eq. 5).
    pub fn weight(&self, tau: f64) -> f64 {
        (-(self.mu + self.sigma2) / tau).exp()
    }
}

/// The residual of `boundary` against the line image.
pub fn residual_of(line: &LineImage, boundary: &[[u32; 2]]) -> Option<Residual> {
    if boundary.is_empty() {
        return None;
    }
    let (mut sum, mut sq) = (0.0, 0.0);
    for &p in boundary {
        let (s, _) = line.signed_distance(p);
        sum += s.abs();
        sq += s * s;
    }
    let nb = boundary.len() as f64;
    let mu = sum / nb;
    Some(Residual {
        mu,
        sigma2: (sq / nb - mu * mu).max(0.0),
    })
}

/// The residual of an observation's boundary pixels against two world planes.
pub fn residual(cam: &Camera, a: &Plane, b: &Plane, boundary: &[[u32; 2]]) -> Option<Residual> {
    residual_of(&LineImage::of_planes(cam, a, b)?, boundary)
}
