//! Plane frames (world <-> 2D plane coordinates), polygon area and triangulation of polygons
//! with holes, so that ground truth, assembly, export and evaluation measure and tessellate a
//! plane the same way.

use geo::{Coord, LineString, Polygon, TriangulateEarcut};
use glam::{DVec2, DVec3};

use super::Plane;
use crate::model::Polygon3;

/// An orthonormal frame on the plane n . x + d = 0: origin = the point nearest the world
/// origin, axes u and v with u x v = n, so that 2D polygons keep their orientation.
#[derive(Clone, Copy, Debug)]
pub struct PlaneFrame {
    pub normal: DVec3,
    pub d: f64,
    pub origin: DVec3,
    pub u: DVec3,
    pub v: DVec3,
}

impl PlaneFrame {
    pub fn of(plane: &Plane) -> Self {
        Self::new(plane.normal, plane.d)
    }

    pub fn new(normal: DVec3, d: f64) -> Self {
        let n = normal.normalize();
        // The helper axis is the world axis least aligned with n, so u never degenerates.
        let helper = if n.x.abs() <= n.y.abs() && n.x.abs() <= n.z.abs() {
            DVec3::X
        } else if n.y.abs() <= n.z.abs() {
            DVec3::Y
        } else {
            DVec3::Z
        };
        let u = helper.cross(n).normalize();
        let v = n.cross(u);
        PlaneFrame {
            normal: n,
            d,
            origin: -d * n,
            u,
            v,
        }
    }

    pub fn to_2d(&self, p: DVec3) -> DVec2 {
        let r = p - self.origin;
        DVec2::new(r.dot(self.u), r.dot(self.v))
    }

    /// Lifts plane coordinates back to world space, exactly on the plane.
    pub fn to_3d(&self, q: DVec2) -> DVec3 {
        self.origin + q.x * self.u + q.y * self.v
    }

    pub fn distance(&self, p: DVec3) -> f64 {
        self.plane().signed_distance(p)
    }

    pub fn plane(&self) -> Plane {
        Plane::new(self.normal, self.d)
    }

    pub fn ring_to_2d(&self, ring: &[[f64; 3]]) -> Vec<DVec2> {
        ring.iter().map(|p| self.to_2d(DVec3::from(*p))).collect()
    }

    pub fn to_geo(&self, poly: &Polygon3) -> Polygon<f64> {
        let ring = |r: &[[f64; 3]]| {
            LineString::from(
                self.ring_to_2d(r)
                    .into_iter()
                    .map(|q| Coord { x: q.x, y: q.y })
                    .collect::<Vec<_>>(),
            )
        };
        Polygon::new(
            ring(&poly.outer),
            poly.holes.iter().map(|h| ring(h)).collect(),
        )
    }

    pub fn from_geo(&self, poly: &Polygon<f64>) -> Polygon3 {
        let ring = |r: &LineString<f64>| {
            let mut pts: Vec<[f64; 3]> =
                r.0.iter()
                    .map(|c| self.to_3d(DVec2::new(c.x, c.y)).to_array())
                    .collect();
            // geo closes rings; the model stores them open.
            if pts.len() > 1 && pts.first() == pts.last() {
                pts.pop();
            }
            pts
        };
        Polygon3 {
            outer: ring(poly.exterior()),
            holes: poly.interiors().iter().map(ring).collect(),
        }
    }

    /// Area of a polygon with holes (holes subtracted), whatever the rings' orientation.
    pub fn polygon_area(&self, poly: &Polygon3) -> f64 {
        let outer = shoelace(&self.ring_to_2d(&poly.outer)).abs();
        let holes: f64 = poly
            .holes
            .iter()
            .map(|h| shoelace(&self.ring_to_2d(h)).abs())
            .sum();
        outer - holes
    }

    /// Triangles of a polygon with holes, as world-space corner triples.
    pub fn triangulate(&self, poly: &Polygon3) -> Vec<[DVec3; 3]> {
        let tris = self.to_geo(poly).earcut_triangles();
        tris.into_iter()
            .map(|t| {
                let [a, b, c] = t.to_array();
                let lift = |c: Coord<f64>| self.to_3d(DVec2::new(c.x, c.y));
                [lift(a), lift(b), lift(c)]
            })
            .collect()
    }
}

/// Signed area of a ring (counter-clockwise positive).
pub fn shoelace(ring: &[DVec2]) -> f64 {
    let n = ring.len();
    (0..n)
        .map(|i| ring[i].perp_dot(ring[(i + 1) % n]))
        .sum::<f64>()
        * 0.5
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_round_trips_points_on_the_plane() {
        let f = PlaneFrame::new(DVec3::new(0.3, -0.5, 0.8), 1.7);
        let p = f.to_3d(DVec2::new(0.4, -2.0));
        assert!(f.distance(p).abs() < 1e-12);
        assert!((f.to_2d(p) - DVec2::new(0.4, -2.0)).length() < 1e-12);
        assert!((f.u.cross(f.v) - f.normal).length() < 1e-12);
    }

    #[test]
    fn square_with_hole_has_the_right_area_and_triangles() {
        let f = PlaneFrame::new(DVec3::Z, 0.0);
        let sq = |s: f64, o: f64| {
            vec![
                [o, o, 0.0],
                [o + s, o, 0.0],
                [o + s, o + s, 0.0],
                [o, o + s, 0.0],
            ]
        };
        let poly = Polygon3 {
            outer: sq(2.0, 0.0),
            holes: vec![sq(0.5, 0.5)],
        };
        assert!((f.polygon_area(&poly) - 3.75).abs() < 1e-12);
        let area: f64 = f
            .triangulate(&poly)
            .iter()
            .map(|[a, b, c]| 0.5 * (*b - *a).cross(*c - *a).length())
            .sum();
        assert!((area - 3.75).abs() < 1e-9);
    }
}
