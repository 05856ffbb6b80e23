//! The plane n . X + d = 0 that every stage shares, where a ray meets it, and where two or three
//! planes meet. The tolerances are the module's constants (see `geometry`), not each caller's.

use glam::{DVec2, DVec3};
use serde::{Deserialize, Serialize};

use super::{MIN_DEPTH_M, PARALLEL_EPS, PARALLEL_SIN};
use crate::scene::Camera;

/// A world-space plane n . X + d = 0. In the model |n| = 1 and n faces the side the plane is
/// seen from; the methods here do not assume either unless they say so. Serialized as
/// `{"normal": [x, y, z], "d": d}`, the shape of DESIGN section 4.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Plane {
    pub normal: DVec3,
    pub d: f64,
}

impl Plane {
    pub const fn new(normal: DVec3, d: f64) -> Self {
        Plane { normal, d }
    }

    /// n . p + d: the signed distance when |n| = 1.
    pub fn signed_distance(&self, p: DVec3) -> f64 {
        self.normal.dot(p) + self.d
    }

    pub fn is_finite(&self) -> bool {
        self.normal.is_finite() && self.d.is_finite()
    }

    /// Finite, with |n| within `tol` of 1: what a file's plane must be before a stage uses it.
    pub fn is_unit(&self, tol: f64) -> bool {
        self.is_finite() && (self.normal.length() - 1.0).abs() <= tol
    }

    /// The parameter t at which origin + t dir lies on the plane, on either side of the origin;
    /// None when the ray is parallel (|n . dir| <= `PARALLEL_EPS`) or the plane is not finite.
    pub fn ray_param(&self, origin: DVec3, dir: DVec3) -> Option<f64> {
        let denom = self.normal.dot(dir);
        if denom.is_nan() || denom.abs() <= PARALLEL_EPS {
            return None;
        }
        let t = -self.signed_distance(origin) / denom;
        t.is_finite().then_some(t)
    }

    /// Where the ray through the pixel position `pixel` meets the plane: the world point and its
    /// camera z (D_pi of paper Eq. 3). None when parallel or nearer than `MIN_DEPTH_M` (behind
    /// the camera included). `Camera::ray_world` gives directions with camera z = 1, so the
    /// ray parameter is the depth.
    pub fn pixel_point(&self, camera: &Camera, pixel: DVec2) -> Option<(DVec3, f64)> {
        let (origin, dir) = camera.ray_world(pixel);
        let t = self.ray_param(origin, dir)?;
        (t > MIN_DEPTH_M).then(|| (origin + t * dir, t))
    }

    /// D_pi(p): the camera z at which the ray through `pixel` meets the plane (`pixel_point`).
    pub fn pixel_depth(&self, camera: &Camera, pixel: DVec2) -> Option<f64> {
        self.pixel_point(camera, pixel).map(|(_, z)| z)
    }

    /// The intersection line with another plane, or None when they are parallel
    /// (|n_a x n_b| < `PARALLEL_SIN`).
    pub fn meet(&self, other: &Plane) -> Option<Line3> {
        let dir = self.normal.cross(other.normal);
        let len2 = dir.length_squared();
        if len2 < PARALLEL_SIN * PARALLEL_SIN {
            return None;
        }
        let direction = dir / len2.sqrt();
        // The point on the line nearest the origin solves n_a.x = -d_a, n_b.x = -d_b, dir.x = 0.
        let point = three_plane_point([*self, *other, Plane::new(direction, 0.0)])?;
        Some(Line3 { point, direction })
    }
}

/// The point where three planes meet, or None when they are (nearly) dependent.
pub fn three_plane_point(planes: [Plane; 3]) -> Option<DVec3> {
    let [Plane { normal: n1, d: d1 }, Plane { normal: n2, d: d2 }, Plane { normal: n3, d: d3 }] =
        planes;
    let det = n1.dot(n2.cross(n3));
    if det.is_nan() || det.abs() < PARALLEL_EPS {
        return None;
    }
    Some((-d1 * n2.cross(n3) - d2 * n3.cross(n1) - d3 * n1.cross(n2)) / det)
}

/// A 3D line: a point and a unit direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Line3 {
    pub point: DVec3,
    pub direction: DVec3,
}

impl Line3 {
    pub fn at(&self, t: f64) -> DVec3 {
        self.point + t * self.direction
    }

    pub fn param(&self, x: DVec3) -> f64 {
        (x - self.point).dot(self.direction)
    }

    pub fn distance(&self, x: DVec3) -> f64 {
        (x - self.at(self.param(x))).length()
    }

    /// The parameter of the point of this line nearest the ray (origin, dir): where a pixel
    /// "back-projects" onto the line. None when the ray is parallel to the line.
    pub fn param_nearest_ray(&self, origin: DVec3, dir: DVec3) -> Option<f64> {
        let (u, v) = (self.direction, dir.normalize());
        let w = self.point - origin;
        let b = u.dot(v);
        let denom = 1.0 - b * b;
        if denom < 1e-12 {
            return None;
        }
        Some((b * v.dot(w) - u.dot(w)) / denom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::geometry::pixel_centre;
    use crate::scene::Intrinsics;

    #[test]
    fn three_planes_meet_at_the_box_corner() {
        let p = three_plane_point([
            Plane::new(DVec3::X, -1.0),
            Plane::new(DVec3::Y, -2.0),
            Plane::new(DVec3::Z, -3.0),
        ])
        .unwrap();
        assert!((p - DVec3::new(1.0, 2.0, 3.0)).length() < 1e-12);
        let parallel = [
            Plane::new(DVec3::X, 0.0),
            Plane::new(DVec3::X, 1.0),
            Plane::new(DVec3::Z, 0.0),
        ];
        assert!(three_plane_point(parallel).is_none());
    }

    #[test]
    fn two_planes_meet_on_a_line_that_lies_on_both() {
        let a = Plane::new(DVec3::new(1.0, 0.2, 0.0).normalize(), -1.0);
        let b = Plane::new(DVec3::new(0.0, 0.3, 1.0).normalize(), 0.5);
        let line = a.meet(&b).unwrap();
        for t in [-3.0, 0.0, 2.5] {
            let x = line.at(t);
            assert!(a.signed_distance(x).abs() < 1e-12 && b.signed_distance(x).abs() < 1e-12);
        }
        assert!(a.meet(&Plane::new(a.normal, 4.0)).is_none());
    }

    #[test]
    fn a_pixel_ray_meets_the_plane_at_its_camera_depth() {
        let k = Intrinsics::from_fov(64, 48, 60.0);
        let cam = Camera::look_at(k, DVec3::new(0.0, -2.0, 1.0), DVec3::ZERO, DVec3::Z);
        let floor = Plane::new(DVec3::Z, 0.0);
        let (x, z) = floor.pixel_point(&cam, pixel_centre(40, 40)).unwrap();
        assert!(floor.signed_distance(x).abs() < 1e-12);
        assert!((cam.to_camera(x).z - z).abs() < 1e-12);
        let (q, _) = cam.project(x).unwrap();
        assert!((q - pixel_centre(40, 40)).length() < 1e-9);
        // The ceiling above a camera looking down is behind it for the lower pixels.
        let behind = Plane::new(DVec3::Z, -3.0);
        assert!(behind.pixel_depth(&cam, pixel_centre(32, 47)).is_none());
    }

    #[test]
    fn a_pixel_ray_back_projects_to_the_line_point_it_sees() {
        let k = Intrinsics::from_fov(320, 240, 70.0);
        let cam = Camera::look_at(k, DVec3::new(0.0, -3.0, 1.0), DVec3::Z, DVec3::Z);
        let line = Line3 {
            point: DVec3::ZERO,
            direction: DVec3::X,
        };
        let (p, _) = cam.project(line.at(0.8)).unwrap();
        let (o, d) = cam.ray_world(p);
        let t = line.param_nearest_ray(o, d).unwrap();
        assert!((t - 0.8).abs() < 1e-9, "t = {t}");
    }
}
