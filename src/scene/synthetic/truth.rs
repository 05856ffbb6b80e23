//! Exact ground truth from the synthetic solids: which parts of each face can be seen (a face
//! lying on the floor, against a wall or on another box is hidden where it touches), the
//! planes (connected visible regions of one oriented plane), the edges (where the boundaries of
//! two planes' regions coincide along their intersection line) and the vertices (edge end points,
//! placed at the exact intersection of the planes through them).

use geo::{BooleanOps, Coord, LineString, MultiPolygon, Polygon};
use glam::{DMat3, DVec2, DVec3};

use super::world::{point_in_ring, ring_distance, Surface, World};
use crate::model::geometry::{Line3, PlaneFrame};
use crate::model::{ModelEdge, ModelPlane, ModelVertex, StructuredModel};

/// Coordinates agree to this (metres) when deciding coincidence; the geometry is exact up to
/// rounding, so any slack far above 1e-12 and far below a millimetre works.
const EPS: f64 = 1e-7;

pub struct Truth {
    pub model: StructuredModel,
    /// For each world face, the model planes its visible part became (usually one).
    pub planes_from_face: Vec<Vec<usize>>,
    /// What each model plane is (masks merge walls and split boxes by it).
    pub plane_kind: Vec<PlaneKind>,
}

/// What a model plane belongs to, for the segmenter-like mask errors of the priors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlaneKind {
    Wall,
    Box,
    Other,
}

fn to_geo(ring: &[DVec2]) -> Polygon<f64> {
    Polygon::new(
        LineString::from(
            ring.iter()
                .map(|p| Coord { x: p.x, y: p.y })
                .collect::<Vec<_>>(),
        ),
        vec![],
    )
}

fn same_plane(a: &PlaneFrame, b: &PlaneFrame) -> bool {
    a.normal.dot(b.normal) > 1.0 - 1e-12 && (a.d - b.d).abs() < EPS
}

fn opposite_plane(a: &PlaneFrame, b: &PlaneFrame) -> bool {
    a.normal.dot(b.normal) < -1.0 + 1e-12 && (a.d + b.d).abs() < EPS
}

/// The part of each face not in contact with another solid's face.
fn visible_regions(world: &World) -> Vec<MultiPolygon<f64>> {
    world
        .faces
        .iter()
        .map(|f| {
            let mut region = MultiPolygon::new(vec![to_geo(&f.outline)]);
            for g in &world.faces {
                if g.solid != f.solid && opposite_plane(&f.frame, &g.frame) {
                    let ring: Vec<DVec2> = g
                        .outline
                        .iter()
                        .map(|q| f.frame.to_2d(g.frame.to_3d(*q)))
                        .collect();
                    region = region.difference(&to_geo(&ring));
                }
            }
            region
        })
        .collect()
}

pub fn build(world: &World) -> Truth {
    let visible = visible_regions(world);
    let mut planes: Vec<ModelPlane> = Vec::new();
    let mut plane_kind = Vec::new();
    let mut planes_from_face = vec![Vec::new(); world.faces.len()];
    let mut grouped = vec![false; world.faces.len()];
    for i in 0..world.faces.len() {
        if grouped[i] {
            continue;
        }
        let frame = world.faces[i].frame;
        let members: Vec<usize> = (i..world.faces.len())
            .filter(|&j| !grouped[j] && same_plane(&frame, &world.faces[j].frame))
            .collect();
        let mut union = MultiPolygon::new(vec![]);
        for &j in &members {
            grouped[j] = true;
            let f = &world.faces[j];
            // Re-express member regions in the group's frame (frames of equal planes coincide,
            // but go through 3D so that this stays true if PlaneFrame changes).
            let moved: Vec<Polygon<f64>> = visible[j]
                .0
                .iter()
                .map(|p| frame.to_geo(&f.frame.from_geo(p)))
                .collect();
            union = union.union(&MultiPolygon::new(moved));
        }
        for poly in union
            .0
            .iter()
            .filter(|p| geo::Area::unsigned_area(*p) > 1e-8)
        {
            let id = planes.len();
            planes.push(ModelPlane {
                id,
                plane: frame.plane(),
                polygons: vec![frame.from_geo(poly)],
            });
            plane_kind.push(match world.faces[i].surface {
                Surface::Wall(_) => PlaneKind::Wall,
                Surface::BoxSide(..) | Surface::BoxTop(_) | Surface::BoxBottom(_) => PlaneKind::Box,
                _ => PlaneKind::Other,
            });
            for &j in &members {
                planes_from_face[j].push(id);
            }
        }
    }
    let (edges, vertices) = edges_and_vertices(&planes);
    Truth {
        model: StructuredModel {
            planes,
            edges,
            vertices,
        },
        planes_from_face,
        plane_kind,
    }
}

fn frame_of(p: &ModelPlane) -> PlaneFrame {
    PlaneFrame::of(&p.plane)
}

fn rings(p: &ModelPlane) -> impl Iterator<Item = &Vec<[f64; 3]>> {
    p.polygons
        .iter()
        .flat_map(|poly| std::iter::once(&poly.outer).chain(poly.holes.iter()))
}

/// Whether a point lies on a plane's polygon, boundary included.
fn on_plane_region(p: &ModelPlane, x: DVec3) -> bool {
    let f = frame_of(p);
    if f.distance(x).abs() > EPS {
        return false;
    }
    let q = f.to_2d(x);
    p.polygons.iter().any(|poly| {
        let outer = f.ring_to_2d(&poly.outer);
        let on_boundary = |r: &[DVec2]| ring_distance(q, r) < EPS;
        if on_boundary(&outer) || poly.holes.iter().any(|h| on_boundary(&f.ring_to_2d(h))) {
            return true;
        }
        point_in_ring(q, &outer)
            && !poly
                .holes
                .iter()
                .any(|h| point_in_ring(q, &f.ring_to_2d(h)))
    })
}

/// Parameter intervals along the line (point, dir) covered by a plane's boundary segments that
/// lie on the other plane.
fn boundary_on_line(
    p: &ModelPlane,
    other: &PlaneFrame,
    origin: DVec3,
    dir: DVec3,
) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    for ring in rings(p) {
        for k in 0..ring.len() {
            let (a, b) = (
                DVec3::from(ring[k]),
                DVec3::from(ring[(k + 1) % ring.len()]),
            );
            if other.distance(a).abs() < EPS && other.distance(b).abs() < EPS {
                let (ta, tb) = ((a - origin).dot(dir), (b - origin).dot(dir));
                out.push((ta.min(tb), ta.max(tb)));
            }
        }
    }
    merge_intervals(out)
}

fn merge_intervals(mut v: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out: Vec<(f64, f64)> = Vec::new();
    for (a, b) in v {
        match out.last_mut() {
            Some(last) if a <= last.1 + EPS => last.1 = last.1.max(b),
            _ => out.push((a, b)),
        }
    }
    out
}

fn intersect_intervals(a: &[(f64, f64)], b: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    for &(a0, a1) in a {
        for &(b0, b1) in b {
            let (lo, hi) = (a0.max(b0), a1.min(b1));
            if hi - lo > 1e-6 {
                out.push((lo, hi));
            }
        }
    }
    out
}

/// The least-squares point of several planes through a vertex (exact for three independent ones).
fn planes_point(planes: &[ModelPlane], ids: &[usize], guess: DVec3) -> DVec3 {
    let (mut a, mut b) = (DMat3::ZERO, DVec3::ZERO);
    for &i in ids {
        let n = planes[i].plane.normal;
        a += DMat3::from_cols(n * n.x, n * n.y, n * n.z);
        b += -planes[i].plane.d * n;
    }
    if a.determinant().abs() < 1e-9 {
        return guess;
    }
    a.inverse() * b
}

type Segment = (usize, usize, f64, f64, DVec3, DVec3);

fn edges_and_vertices(planes: &[ModelPlane]) -> (Vec<ModelEdge>, Vec<ModelVertex>) {
    // Shared boundary intervals of every non-parallel plane pair.
    let mut segments: Vec<Segment> = Vec::new();
    for i in 0..planes.len() {
        for j in i + 1..planes.len() {
            let (fi, fj) = (frame_of(&planes[i]), frame_of(&planes[j]));
            let Some(Line3 {
                point: origin,
                direction: dir,
            }) = fi.plane().meet(&fj.plane())
            else {
                continue;
            };
            let shared = intersect_intervals(
                &boundary_on_line(&planes[i], &fj, origin, dir),
                &boundary_on_line(&planes[j], &fi, origin, dir),
            );
            for (t0, t1) in shared {
                segments.push((i, j, t0, t1, origin, dir));
            }
        }
    }
    // Vertices: distinct segment end points.
    let mut points: Vec<DVec3> = Vec::new();
    let index_of = |x: DVec3, points: &mut Vec<DVec3>| {
        if let Some(k) = points.iter().position(|p| (*p - x).length() < 1e-6) {
            k
        } else {
            points.push(x);
            points.len() - 1
        }
    };
    for s in &segments {
        index_of(s.4 + s.2 * s.5, &mut points);
        index_of(s.4 + s.3 * s.5, &mut points);
    }
    let vertices: Vec<ModelVertex> = points
        .iter()
        .enumerate()
        .map(|(id, x)| {
            let ids: Vec<usize> = (0..planes.len())
                .filter(|&p| on_plane_region(&planes[p], *x))
                .collect();
            ModelVertex {
                id,
                position: planes_point(planes, &ids, *x).to_array(),
                planes: ids,
                inferred: false,
            }
        })
        .collect();
    // Edges: each segment cut at every vertex strictly inside it (T-junctions).
    let mut edges = Vec::new();
    for (i, j, t0, t1, origin, dir) in segments {
        let mut cuts: Vec<(f64, usize)> = points
            .iter()
            .enumerate()
            .filter_map(|(k, p)| {
                let t = (*p - origin).dot(dir);
                let on_line = (origin + t * dir - *p).length() < 1e-6;
                (on_line && t > t0 - 1e-6 && t < t1 + 1e-6).then_some((t, k))
            })
            .collect();
        cuts.sort_by(|a, b| a.0.total_cmp(&b.0));
        for w in cuts.windows(2) {
            if w[1].0 - w[0].0 > 1e-6 {
                edges.push(ModelEdge {
                    id: edges.len(),
                    vertices: [w[0].1, w[1].1],
                    planes: [i, j],
                    inferred: false,
                });
            }
        }
    }
    (edges, vertices)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::synthetic::spec::SceneSpec;

    #[test]
    fn an_empty_box_room_has_six_planes_twelve_edges_eight_corners() {
        let mut spec = SceneSpec::builtin("demo_room").unwrap();
        spec.boxes.clear();
        let t = build(&World::build(&spec));
        assert_eq!(t.model.planes.len(), 6);
        assert_eq!(t.model.edges.len(), 12);
        assert_eq!(t.model.vertices.len(), 8);
        assert!(t.model.vertices.iter().all(|v| v.planes.len() == 3));
    }

    #[test]
    fn a_box_on_the_floor_adds_five_faces_and_hides_its_bottom() {
        let mut spec = SceneSpec::builtin("demo_room").unwrap();
        spec.boxes.truncate(1);
        let t = build(&World::build(&spec));
        // Room 6 + box top and 4 sides; the floor gains a hole.
        assert_eq!(t.model.planes.len(), 11);
        // Room 12 + box: 4 top edges, 4 vertical, 4 on the floor.
        assert_eq!(t.model.edges.len(), 24);
        assert_eq!(t.model.vertices.len(), 16);
        let floor = &t.model.planes[0];
        assert_eq!(floor.polygons[0].holes.len(), 1);
    }
}
