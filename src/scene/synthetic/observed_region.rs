//! The part of a GT plane that one view sees, as exact polygons in the plane's frame: the
//! plane's polygons inside the view's frustum, less the shadows that the faces between the
//! camera and the plane cast on it from the camera centre. The union over views is the
//! plane's observed region, which the observed truth keeps in place of the whole polygon (as a
//! scan holds only what the scanner saw).

use geo::orient::{Direction, Orient};
use geo::{Area, BooleanOps, Coord, LineString, MultiPolygon, Polygon};
use glam::{DVec2, DVec3};

use super::world::World;
use crate::model::geometry::PlaneFrame;
use crate::model::{ModelPlane, Polygon3};
use crate::scene::Camera;

/// Shadow points are cut where their projection would land farther than this many times the
/// camera's height above the plane: such rays graze the plane, and unbounded coordinates would
/// cost the boolean operations their precision.
const MAX_PROJECTION: f64 = 100.0;

/// Pieces of an observed region smaller than this (square metres) are rounding, not surface.
const MIN_PIECE_M2: f64 = 1e-6;

/// Keeps the part of a ring where `f(x) >= 0`, for an affine `f` (Sutherland-Hodgman against
/// one half-space); works for 2D and 3D points alike.
fn clip<P>(ring: &[P], f: impl Fn(P) -> f64) -> Vec<P>
where
    P: Copy
        + std::ops::Sub<Output = P>
        + std::ops::Add<Output = P>
        + std::ops::Mul<f64, Output = P>,
{
    let mut out = Vec::with_capacity(ring.len() + 2);
    for k in 0..ring.len() {
        let (a, b) = (ring[k], ring[(k + 1) % ring.len()]);
        let (fa, fb) = (f(a), f(b));
        if fa >= 0.0 {
            out.push(a);
        }
        if (fa >= 0.0) != (fb >= 0.0) {
            out.push(a + (b - a) * (fa / (fa - fb)));
        }
    }
    out
}

fn geo_polygon(ring: &[DVec2]) -> Option<Polygon<f64>> {
    if ring.len() < 3 {
        return None;
    }
    let p = Polygon::new(
        LineString::from(
            ring.iter()
                .map(|q| Coord { x: q.x, y: q.y })
                .collect::<Vec<_>>(),
        ),
        vec![],
    );
    (p.unsigned_area() > 1e-12).then(|| p.orient(Direction::Default))
}

/// The frustum of `camera` (image sides and a near plane) as affine functions of the plane's 2D
/// coordinates, each >= 0 inside.
fn frustum_on_plane(camera: &Camera, frame: &PlaneFrame) -> Vec<(DVec2, f64)> {
    let k = camera.intrinsics;
    let (w, h) = (k.width as f64, k.height as f64);
    let c = camera.center();
    let ray = |x: f64, y: f64| camera.ray_world(DVec2::new(x, y)).1;
    let axis = ray(k.cx, k.cy);
    let corners = [ray(0.0, 0.0), ray(w, 0.0), ray(w, h), ray(0.0, h)];
    let mut normals: Vec<(DVec3, f64)> = (0..4)
        .map(|i| {
            let m = corners[i].cross(corners[(i + 1) % 4]);
            (if m.dot(axis) < 0.0 { -m } else { m }, 0.0)
        })
        .collect();
    normals.push((axis, 1e-3 * axis.length()));
    // m . (x(q) - c) - offset is affine in q: read its coefficients at three points.
    normals
        .into_iter()
        .map(|(m, offset)| {
            let f = |q: DVec2| m.dot(frame.to_3d(q) - c) - offset;
            let f0 = f(DVec2::ZERO);
            (DVec2::new(f(DVec2::X) - f0, f(DVec2::Y) - f0), f0)
        })
        .collect()
}

/// The plane's polygons (its frame's 2D coordinates) that `camera` sees.
pub fn visible_in_view(world: &World, plane: &ModelPlane, camera: &Camera) -> MultiPolygon<f64> {
    let frame = PlaneFrame::of(&plane.plane);
    let c = camera.center();
    let hc = frame.distance(c);
    let empty = MultiPolygon::new(vec![]);
    if hc <= 1e-9 {
        return empty;
    }
    let polygons = MultiPolygon::new(plane.polygons.iter().map(|p| frame.to_geo(p)).collect());
    let (lo, hi) = plane
        .polygons
        .iter()
        .flat_map(|p| p.outer.iter())
        .map(|x| frame.to_2d(DVec3::from(*x)))
        .fold((DVec2::INFINITY, DVec2::NEG_INFINITY), |(lo, hi), q| {
            (lo.min(q), hi.max(q))
        });
    if !lo.is_finite() || !hi.is_finite() {
        return empty;
    }
    let (lo, hi) = (lo - DVec2::ONE, hi + DVec2::ONE);
    let mut window = vec![lo, DVec2::new(hi.x, lo.y), hi, DVec2::new(lo.x, hi.y)];
    for (a, b) in frustum_on_plane(camera, &frame) {
        window = clip(&window, |q| a.dot(q) + b);
    }
    let Some(window) = geo_polygon(&window) else {
        return empty;
    };
    let in_frustum = polygons.intersection(&MultiPolygon::new(vec![window.clone()]));
    if in_frustum.unsigned_area() <= 1e-12 {
        return empty;
    }
    let bounds = [lo, hi];
    let shadows: Vec<Polygon<f64>> = world
        .faces
        .iter()
        .filter_map(|f| {
            let hf = f.frame.distance(c);
            let coplanar = f.frame.normal.dot(frame.normal).abs() > 1.0 - 1e-12
                && frame.distance(f.frame.to_3d(DVec2::ZERO)).abs() < 1e-7;
            // Only faces turned to the camera can be the first surface a ray meets.
            if hf <= 1e-9 || coplanar {
                return None;
            }
            let ring: Vec<DVec3> = f.outline.iter().map(|q| f.frame.to_3d(*q)).collect();
            let ring = clip(&ring, |x| frame.distance(x));
            let ring = clip(&ring, |x| {
                (1.0 - 1.0 / MAX_PROJECTION) * hc - frame.distance(x)
            });
            let mut flat: Vec<DVec2> = ring
                .iter()
                .map(|&x| frame.to_2d(c + (x - c) * (hc / (hc - frame.distance(x)))))
                .collect();
            flat = clip(&flat, |q| q.x - bounds[0].x);
            flat = clip(&flat, |q| bounds[1].x - q.x);
            flat = clip(&flat, |q| q.y - bounds[0].y);
            flat = clip(&flat, |q| bounds[1].y - q.y);
            geo_polygon(&flat)
        })
        .collect();
    if shadows.is_empty() {
        return in_frustum;
    }
    in_frustum.difference(&geo::unary_union(&shadows))
}

/// The union of many regions, two at a time in a balanced tree. One overlay of every view's
/// rings at once took minutes at 200 views (each view's region is nearly the same as its
/// neighbours', so the single overlay meets a crowd of almost coincident edges); pairs keep
/// each overlay small and the intermediate unions simple.
fn union_all(mut parts: Vec<MultiPolygon<f64>>) -> MultiPolygon<f64> {
    parts.retain(|p| !p.0.is_empty());
    while parts.len() > 1 {
        let mut next = Vec::with_capacity(parts.len().div_ceil(2));
        let mut it = parts.into_iter();
        while let Some(a) = it.next() {
            next.push(match it.next() {
                Some(b) => a.union(&b),
                None => a,
            });
        }
        parts = next;
    }
    parts.pop().unwrap_or_else(|| MultiPolygon::new(vec![]))
}

/// The union of what `cameras` see of the plane, as world polygons (pieces under a square
/// millimetre dropped).
pub fn observed_region(world: &World, plane: &ModelPlane, cameras: &[&Camera]) -> Vec<Polygon3> {
    let frame = PlaneFrame::of(&plane.plane);
    let seen: Vec<MultiPolygon<f64>> = cameras
        .iter()
        .map(|cam| visible_in_view(world, plane, cam))
        .collect();
    union_all(seen)
        .0
        .iter()
        .filter(|p| p.unsigned_area() > MIN_PIECE_M2)
        .map(|p| frame.from_geo(p))
        .collect()
}
