//! The image l_ij of two planes' intersection line in a view, the one way every stage computes
//! it (L_topo, assembly's verification and extents, the app's overlays).
//!
//! The line's image needs no 3D points: in camera coordinates a pixel ray q meets plane k at
//! depth -d_k / (n_k . q), so q sees the line when d_i (n_j . q) - d_j (n_i . q) = 0, i.e. the
//! line's back-projected plane has normal m = d_i n_j - d_j n_i and its image is l = K^-T m.
//! This is exact (the paper projects two points; same line) and smooth in the planes, which
//! is what the gradient of `train::topo` needs.

use glam::{DMat3, DVec2, DVec3};

use super::{pixel_centre_of, Plane, MIN_CROSS};
use crate::scene::Camera;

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

impl LineImage {
    /// The line image of two world planes; None when they are nearly parallel
    /// (|n_i x n_j| < `MIN_CROSS`) or the line passes through the camera centre.
    pub fn of_planes(cam: &Camera, a: &Plane, b: &Plane) -> Option<LineImage> {
        if a.normal.cross(b.normal).length() < MIN_CROSS {
            return None;
        }
        let r = cam.rotation;
        let c = cam.center();
        let n_cam = [r * a.normal, r * b.normal];
        let d_cam = [a.signed_distance(c), b.signed_distance(c)];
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

    /// Signed distance (px) of a pixel position to the line.
    pub fn distance_to(&self, q: DVec2) -> f64 {
        (self.l.x * q.x + self.l.y * q.y + self.l.z) / self.norm
    }

    /// Signed distance (px) of pixel p's centre, and the homogeneous centre.
    pub fn signed_distance(&self, p: [u32; 2]) -> (f64, DVec3) {
        let x = pixel_centre_of(p).extend(1.0);
        (self.l.dot(x) / self.norm, x)
    }

    /// Unit direction along the line in the image.
    pub fn direction(&self) -> DVec2 {
        DVec2::new(-self.l.y, self.l.x) / self.norm
    }

    /// The point of the line nearest `q`.
    pub fn foot(&self, q: DVec2) -> DVec2 {
        q - self.distance_to(q) * DVec2::new(self.l.x, self.l.y) / self.norm
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Intrinsics;

    #[test]
    fn the_line_image_passes_through_the_projections_of_the_3d_line() {
        let k = Intrinsics::from_fov(64, 48, 70.0);
        let cam = Camera::look_at(k, DVec3::new(0.3, -2.5, 1.2), DVec3::ZERO, DVec3::Z);
        let a = Plane::new(DVec3::new(1.0, 0.1, 0.0).normalize(), -0.4);
        let b = Plane::new(DVec3::new(0.0, 0.2, 1.0).normalize(), 0.3);
        let img = LineImage::of_planes(&cam, &a, &b).unwrap();
        let line = a.meet(&b).unwrap();
        for t in [-1.0, 0.0, 0.5, 2.0] {
            let (q, _) = cam.project(line.at(t)).unwrap();
            assert!(img.distance_to(q).abs() < 1e-9, "t = {t}");
            assert!(img.distance_to(img.foot(q + DVec2::new(3.0, -1.0))).abs() < 1e-9);
        }
        let (q0, _) = cam.project(line.at(0.0)).unwrap();
        let (q1, _) = cam.project(line.at(1.0)).unwrap();
        assert!(img.direction().perp_dot((q1 - q0).normalize()).abs() < 1e-9);
        assert!(LineImage::of_planes(&cam, &a, &Plane::new(a.normal, 1.0)).is_none());
    }
}
