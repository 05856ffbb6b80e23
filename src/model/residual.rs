//! The residual of one adjacency observation against two planes (paper Eq. 4-5): the image
//! l_ij of the planes' intersection line in a view, and the mean mu_ij and variance sigma2_ij
//! of the distances of the boundary pixels B_ij to it. This is the one definition: L_topo
//! (`train::topo`, which adds the gradient), assembly's verification (`assemble::verify`) and
//! the numbers the app shows (`app::topology`) all call it, so they agree to the bit.
//!
//! The line's image needs no 3D points: in camera coordinates a pixel ray q meets plane k at
//! depth -d_k / (n_k . q), so q sees the line when d_i (n_j . q) - d_j (n_i . q) = 0, i.e. the
//! line's back-projected plane has normal m = d_i n_j - d_j n_i and its image is l = K^-T m.
//! This is exact (the paper projects two points; same line) and smooth in the planes. Pixel
//! (x, y) is sampled at its centre (x + 0.5, y + 0.5).

use glam::{DMat3, DVec3};

use crate::scene::Camera;

/// Planes closer to parallel than this (|n_i x n_j|) have no usable line.
pub const MIN_CROSS: f64 = 1e-3;

/// The image of two planes' intersection line, with the camera-frame quantities the
/// gradient of `train::topo` needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LineImage {
    /// l = K^-T m, not normalised; the signed pixel distance of x is l . (x, y, 1) / norm.
    pub l: DVec3,
    /// |(l.x, l.y)|.
    pub norm: f64,
    pub k_inv_t: DMat3,
    /// Camera-frame normals and offsets of the two planes.
    pub n_cam: [DVec3; 2],
    pub d_cam: [f64; 2],
}

fn k_matrix(cam: &Camera) -> DMat3 {
    let k = &cam.intrinsics;
    DMat3::from_cols(
        DVec3::new(k.fx, 0.0, 0.0),
        DVec3::new(0.0, k.fy, 0.0),
        DVec3::new(k.cx, k.cy, 1.0),
    )
}

/// The line image of world planes n . X + d = 0; None when they are (nearly) parallel or the
/// line passes through the camera centre.
pub fn line_image(cam: &Camera, a: (DVec3, f64), b: (DVec3, f64)) -> Option<LineImage> {
    if a.0.cross(b.0).length() < MIN_CROSS {
        return None;
    }
    let r = cam.rotation;
    let c = cam.center();
    let n_cam = [r * a.0, r * b.0];
    let d_cam = [a.0.dot(c) + a.1, b.0.dot(c) + b.1];
    let m = d_cam[0] * n_cam[1] - d_cam[1] * n_cam[0];
    let k_inv_t = k_matrix(cam).inverse().transpose();
    let l = k_inv_t * m;
    let norm = (l.x * l.x + l.y * l.y).sqrt();
    if norm.is_nan() || norm <= 1e-12 * l.length().max(1e-300) {
        return None;
    }
    Some(LineImage {
        l,
        norm,
        k_inv_t,
        n_cam,
        d_cam,
    })
}

impl LineImage {
    /// Signed distance (px) of pixel p's centre, and the homogeneous centre.
    pub fn signed_distance(&self, p: [u32; 2]) -> (f64, DVec3) {
        let x = DVec3::new(p[0] as f64 + 0.5, p[1] as f64 + 0.5, 1.0);
        (self.l.dot(x) / self.norm, x)
    }
}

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
pub fn residual(
    cam: &Camera,
    a: (DVec3, f64),
    b: (DVec3, f64),
    boundary: &[[u32; 2]],
) -> Option<Residual> {
    residual_of(&line_image(cam, a, b)?, boundary)
}
