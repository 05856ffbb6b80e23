//! The synthetic room as solid geometry: the room's inward faces and each box's outward faces,
//! each a planar outline in its own plane frame, with a material. Owns ray casting against the
//! full faces (what a camera sees); the ground-truth model is derived from these faces in
//! `truth`.

use glam::{DVec2, DVec3};

use super::spec::{box_corners, SceneSpec};
use super::texture::Material;
use crate::model::geometry::PlaneFrame;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Surface {
    Floor,
    Ceiling,
    /// Wall i runs from footprint point i to point i+1.
    Wall(usize),
    /// A box's faces: side k runs from corner k to corner k+1.
    BoxSide(usize, usize),
    BoxTop(usize),
    BoxBottom(usize),
}

#[derive(Clone, Debug)]
pub struct Face {
    pub surface: Surface,
    /// None for the room, Some(box index) for a box: faces of one solid never touch each other.
    pub solid: Option<usize>,
    pub frame: PlaneFrame,
    /// The face's outline in its plane frame (a simple ring).
    pub outline: Vec<DVec2>,
    pub material: Material,
}

#[derive(Clone, Debug)]
pub struct World {
    pub faces: Vec<Face>,
    pub footprint: Vec<DVec2>,
    pub height: f64,
    pub boxes: Vec<(Vec<DVec2>, f64, f64)>,
}

#[derive(Clone, Copy, Debug)]
pub struct Hit {
    pub face: usize,
    pub t: f64,
    pub point: DVec3,
}

fn face_from_world(
    surface: Surface,
    solid: Option<usize>,
    pts: &[DVec3],
    normal: DVec3,
    material: Material,
) -> Face {
    let d = -normal.dot(pts[0]);
    let frame = PlaneFrame::new(normal, d);
    Face {
        surface,
        solid,
        frame,
        outline: pts.iter().map(|p| frame.to_2d(*p)).collect(),
        material,
    }
}

impl World {
    pub fn build(spec: &SceneSpec) -> World {
        let mut fp = spec.footprint();
        // Counter-clockwise footprints make "left of each edge" the inside of the room.
        if super::spec::signed_area(&fp) < 0.0 {
            fp.reverse();
        }
        let h = spec.room.height;
        let m = &spec.materials;
        let mut faces = Vec::new();
        let lift = |p: DVec2, z: f64| DVec3::new(p.x, p.y, z);
        faces.push(face_from_world(
            Surface::Floor,
            None,
            &fp.iter().map(|p| lift(*p, 0.0)).collect::<Vec<_>>(),
            DVec3::Z,
            Material::parse(&m.floor, spec.seed, 0),
        ));
        faces.push(face_from_world(
            Surface::Ceiling,
            None,
            &fp.iter().map(|p| lift(*p, h)).collect::<Vec<_>>(),
            -DVec3::Z,
            Material::parse(&m.ceiling, spec.seed, 1),
        ));
        // Wall numbering follows the spec's own point order, whichever way it winds.
        let reversed = super::spec::signed_area(&spec.footprint()) < 0.0;
        let n = fp.len();
        for i in 0..n {
            let (a, b) = (fp[i], fp[(i + 1) % n]);
            let e = (b - a).normalize();
            let inward = DVec3::new(-e.y, e.x, 0.0);
            let spec_index = if reversed { (2 * n - 2 - i) % n } else { i };
            let name = if m.plain_walls.contains(&spec_index) {
                "plain"
            } else {
                &m.walls
            };
            faces.push(face_from_world(
                Surface::Wall(spec_index),
                None,
                &[lift(a, 0.0), lift(b, 0.0), lift(b, h), lift(a, h)],
                inward,
                Material::parse(name, spec.seed, 10 + spec_index as u64),
            ));
        }
        let mut boxes = Vec::new();
        for (bi, b) in spec.boxes.iter().enumerate() {
            let c = box_corners(b);
            let (z0, z1) = (b.z, b.z + b.size[2]);
            let mat = Material::parse(
                b.material.as_deref().unwrap_or(&m.boxes),
                spec.seed,
                100 + bi as u64,
            );
            for k in 0..4 {
                let (p, q) = (c[k], c[(k + 1) % 4]);
                let e = (q - p).normalize();
                let outward = DVec3::new(e.y, -e.x, 0.0);
                faces.push(face_from_world(
                    Surface::BoxSide(bi, k),
                    Some(bi),
                    &[lift(p, z0), lift(q, z0), lift(q, z1), lift(p, z1)],
                    outward,
                    mat,
                ));
            }
            faces.push(face_from_world(
                Surface::BoxTop(bi),
                Some(bi),
                &c.iter().map(|p| lift(*p, z1)).collect::<Vec<_>>(),
                DVec3::Z,
                mat,
            ));
            faces.push(face_from_world(
                Surface::BoxBottom(bi),
                Some(bi),
                &c.iter().map(|p| lift(*p, z0)).collect::<Vec<_>>(),
                -DVec3::Z,
                mat,
            ));
            boxes.push((c, z0, z1));
        }
        World {
            faces,
            footprint: fp,
            height: h,
            boxes,
        }
    }

    /// The nearest front-facing face along a ray (direction need not be unit; t is in its units).
    pub fn intersect(&self, origin: DVec3, dir: DVec3) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        for (i, f) in self.faces.iter().enumerate() {
            // Back faces are skipped: a camera outside every box never sees one from behind.
            if f.frame.normal.dot(dir) >= 0.0 {
                continue;
            }
            let Some(t) = f.frame.plane().ray_param(origin, dir) else {
                continue;
            };
            if t <= 1e-9 || best.is_some_and(|b| t >= b.t) {
                continue;
            }
            let p = origin + t * dir;
            if point_in_ring(f.frame.to_2d(p), &f.outline) {
                best = Some(Hit {
                    face: i,
                    t,
                    point: p,
                });
            }
        }
        best
    }

    pub fn inside_room(&self, p: DVec2) -> bool {
        point_in_ring(p, &self.footprint)
    }

    /// Distance from a point to the nearest wall (in plan view).
    pub fn wall_distance(&self, p: DVec2) -> f64 {
        ring_distance(p, &self.footprint)
    }

    /// Whether a point is inside any box grown by `margin`.
    pub fn inside_box(&self, p: DVec3, margin: f64) -> bool {
        self.boxes.iter().any(|(c, z0, z1)| {
            p.z > z0 - margin
                && p.z < z1 + margin
                && (point_in_ring(p.truncate(), c) || ring_distance(p.truncate(), c) < margin)
        })
    }

    /// Where a plan-view ray from inside the room first meets a wall.
    pub fn wall_hit(&self, from: DVec2, dir: DVec2) -> Option<f64> {
        let n = self.footprint.len();
        let mut best: Option<f64> = None;
        for i in 0..n {
            let (a, b) = (self.footprint[i], self.footprint[(i + 1) % n]);
            let e = b - a;
            let denom = dir.perp_dot(e);
            if denom.abs() < 1e-12 {
                continue;
            }
            let t = (a - from).perp_dot(e) / denom;
            let s = (a - from).perp_dot(dir) / denom;
            if t > 1e-9 && (-1e-12..=1.0 + 1e-12).contains(&s) && best.is_none_or(|b| t < b) {
                best = Some(t);
            }
        }
        best
    }
}

/// Even-odd test; points exactly on the boundary may go either way.
pub fn point_in_ring(p: DVec2, ring: &[DVec2]) -> bool {
    let mut inside = false;
    let n = ring.len();
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (ring[i], ring[j]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}

pub fn segment_distance(p: DVec2, a: DVec2, b: DVec2) -> f64 {
    let e = b - a;
    let t = ((p - a).dot(e) / e.length_squared().max(1e-300)).clamp(0.0, 1.0);
    (a + t * e - p).length()
}

pub fn ring_distance(p: DVec2, ring: &[DVec2]) -> f64 {
    let n = ring.len();
    (0..n)
        .map(|i| segment_distance(p, ring[i], ring[(i + 1) % n]))
        .fold(f64::INFINITY, f64::min)
}
