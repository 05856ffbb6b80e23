//! Multi-view boundary fusion and refinement (paper 3.3): each plane's region contours from
//! all its views, back-projected onto the plane and unioned (the `geo` crate's boolean ops),
//! then rebuilt from the plane's kept edges: the faces that the edges enclose (traced on the
//! planar graph of its edges, nested loops become holes) are kept where the fused contours
//! cover most of them. Their corners are the model's vertices, so two neighbours share an edge
//! exactly: no gap, no overlap. Parts of the fused region outside every enclosed face (an
//! unobserved corner left a loop open) are kept as they are and reported as gaps.

use std::collections::{BTreeMap, BTreeSet};

use geo::{
    Area, BooleanOps, Buffer, Contains, Coord, Euclidean, InteriorPoint, Length, LineString,
    MultiPolygon, Polygon, Rect, Simplify,
};
use glam::{DVec2, DVec3};

use super::lines::Skeleton;
use super::{AssembleParams, Gap};
use crate::init::{InitResult, ViewInit};
use crate::model::geometry::PlaneFrame;
use crate::model::Polygon3;
use crate::scene::Camera;

/// Where a pixel position's ray meets the plane, in front of the camera.
fn back_project(camera: &Camera, frame: &PlaneFrame, q: DVec2) -> Option<DVec3> {
    frame.plane().pixel_point(camera, q).map(|(x, _)| x)
}

/// Each region of a view as polygons in pixel coordinates (pixel (x, y) covers
/// [x, x+1] x [y, y+1]): the union of its row runs.
fn region_polygons(view: &ViewInit) -> BTreeMap<usize, MultiPolygon<f64>> {
    let (w, h) = (view.width as usize, view.height as usize);
    let mut runs: BTreeMap<usize, Vec<Polygon<f64>>> = BTreeMap::new();
    for y in 0..h {
        let row = &view.labels[y * w..(y + 1) * w];
        let mut x = 0;
        while x < w {
            let r = row[x];
            let start = x;
            while x < w && row[x] == r {
                x += 1;
            }
            if r >= 0 {
                let rect = Rect::new(
                    Coord {
                        x: start as f64,
                        y: y as f64,
                    },
                    Coord {
                        x: x as f64,
                        y: (y + 1) as f64,
                    },
                );
                runs.entry(r as usize).or_default().push(rect.to_polygon());
            }
        }
    }
    runs.into_iter()
        .map(|(r, polys)| (r, geo::unary_union(polys.iter())))
        .collect()
}

fn map_ring(
    ring: &LineString<f64>,
    f: &impl Fn(DVec2) -> Option<DVec2>,
) -> Option<LineString<f64>> {
    ring.0
        .iter()
        .map(|c| f(DVec2::new(c.x, c.y)).map(|q| Coord { x: q.x, y: q.y }))
        .collect::<Option<Vec<_>>>()
        .map(LineString::from)
}

/// The union over all views of the plane's regions, in the plane's frame. Each region is
/// inset by `contour_inset_px` first: its pixel-edge contour lies up to half a pixel outside
/// the surface, and a union over views would keep the worst of those overshoots.
pub fn fused_region(
    plane: usize,
    frame: &PlaneFrame,
    init: &InitResult,
    cameras: &[Camera],
    params: &AssembleParams,
    per_view: &[BTreeMap<usize, MultiPolygon<f64>>],
) -> MultiPolygon<f64> {
    let mut pieces: Vec<Polygon<f64>> = Vec::new();
    for (view, polys) in init.views.iter().zip(per_view) {
        let camera = &cameras[view.view];
        let to_plane = |q: DVec2| back_project(camera, frame, q).map(|x| frame.to_2d(x));
        for (r, region) in view.regions.iter().enumerate() {
            if region.plane != Some(plane) {
                continue;
            }
            let Some(mp) = polys.get(&r) else { continue };
            let inset = mp
                .buffer(-params.contour_inset_px)
                .simplify(params.simplify_px);
            for p in inset.0 {
                let Some(outer) = map_ring(p.exterior(), &to_plane) else {
                    continue;
                };
                let holes: Vec<LineString<f64>> = p
                    .interiors()
                    .iter()
                    .filter_map(|h| map_ring(h, &to_plane))
                    .collect();
                pieces.push(Polygon::new(outer, holes));
            }
        }
    }
    robust_union(&pieces)
}

/// The union of `pieces`. geo's boolean operations can fail on many small, speckled pieces
/// (a region of a few scattered pixels after the inset) and return less than one of the
/// pieces, even nothing; a union never shrinks, so then the pieces are added one at a time,
/// largest first, leaving out any piece that makes the union shrink.
fn robust_union(pieces: &[Polygon<f64>]) -> MultiPolygon<f64> {
    let all = geo::unary_union(pieces.iter());
    let largest = pieces.iter().map(|p| p.unsigned_area()).fold(0.0, f64::max);
    let area = all.unsigned_area();
    if area >= largest * (1.0 - 1e-9) {
        return all;
    }
    let mut order: Vec<&Polygon<f64>> = pieces.iter().collect();
    order.sort_by(|a, b| b.unsigned_area().total_cmp(&a.unsigned_area()));
    let mut acc = MultiPolygon::new(vec![]);
    let mut acc_area = 0.0;
    for p in order {
        let next = acc.union(p);
        let a = next.unsigned_area();
        if a >= acc_area * (1.0 - 1e-9) {
            (acc, acc_area) = (next, a);
        }
    }
    acc
}

/// Bounded faces of the planar graph of a plane's edges (2D positions per vertex id), each as
/// a counter-clockwise ring of vertex ids. Dangling chains are pruned first: they enclose
/// nothing.
fn enclosed_faces(pos: &BTreeMap<usize, DVec2>, edges: &[[usize; 2]]) -> Vec<Vec<usize>> {
    let mut adj: BTreeMap<usize, BTreeSet<usize>> = BTreeMap::new();
    for &[a, b] in edges {
        if a != b {
            adj.entry(a).or_default().insert(b);
            adj.entry(b).or_default().insert(a);
        }
    }
    loop {
        let leaves: Vec<usize> = adj
            .iter()
            .filter(|(_, n)| n.len() < 2)
            .map(|(v, _)| *v)
            .collect();
        if leaves.is_empty() {
            break;
        }
        for v in leaves {
            if let Some(ns) = adj.remove(&v) {
                for n in ns {
                    if let Some(s) = adj.get_mut(&n) {
                        s.remove(&v);
                    }
                }
            }
        }
    }
    // Neighbours in counter-clockwise order of direction.
    let order: BTreeMap<usize, Vec<usize>> = adj
        .iter()
        .map(|(&v, ns)| {
            let mut ns: Vec<usize> = ns.iter().copied().collect();
            let angle = |n: &usize| {
                let d = pos[n] - pos[&v];
                d.y.atan2(d.x)
            };
            ns.sort_by(|a, b| angle(a).total_cmp(&angle(b)));
            (v, ns)
        })
        .collect();
    let mut visited: BTreeSet<(usize, usize)> = BTreeSet::new();
    let mut faces = Vec::new();
    for (&u0, ns) in &order {
        for &v0 in ns {
            if visited.contains(&(u0, v0)) {
                continue;
            }
            let mut ring = vec![u0];
            let (mut u, mut v) = (u0, v0);
            loop {
                visited.insert((u, v));
                let around = &order[&v];
                let k = around
                    .iter()
                    .position(|&n| n == u)
                    .expect("symmetric graph");
                // The next edge clockwise from the way back keeps the face on the left.
                let w = around[(k + around.len() - 1) % around.len()];
                (u, v) = (v, w);
                if (u, v) == (u0, v0) || ring.len() > edges.len() * 2 + 2 {
                    break;
                }
                ring.push(u);
            }
            let pts: Vec<DVec2> = ring.iter().map(|i| pos[i]).collect();
            if crate::model::geometry::shoelace(&pts) > 1e-9 {
                faces.push(ring);
            }
        }
    }
    faces
}

fn ring_polygon(ring: &[usize], pos: &BTreeMap<usize, DVec2>) -> Polygon<f64> {
    Polygon::new(
        LineString::from(
            ring.iter()
                .map(|i| Coord {
                    x: pos[i].x,
                    y: pos[i].y,
                })
                .collect::<Vec<_>>(),
        ),
        vec![],
    )
}

/// What fusion gives back for one plane.
pub struct PlaneBoundary {
    pub polygons: Vec<Polygon3>,
    pub gaps: Vec<Gap>,
    /// Faces enclosed by its edges, and how many of them the contours covered.
    pub faces: usize,
    pub faces_kept: usize,
}

/// Polygons of one plane from its fused contours and its edges (see the module note).
pub fn plane_boundary(
    plane: usize,
    frame: &PlaneFrame,
    fused: &MultiPolygon<f64>,
    skeleton: &Skeleton,
    params: &AssembleParams,
) -> PlaneBoundary {
    let mut pos: BTreeMap<usize, DVec2> = BTreeMap::new();
    let mut edges = Vec::new();
    for e in skeleton.edges.iter().filter(|e| e.planes.contains(&plane)) {
        for v in e.vertices {
            pos.insert(v, frame.to_2d(skeleton.vertices[v].position));
        }
        edges.push(e.vertices);
    }
    let faces: Vec<Polygon<f64>> = enclosed_faces(&pos, &edges)
        .iter()
        .map(|r| ring_polygon(r, &pos))
        .collect();
    // A face's own area is what is left after cutting out the faces nested inside it.
    let areas: Vec<f64> = faces.iter().map(|f| f.unsigned_area()).collect();
    let atomic: Vec<MultiPolygon<f64>> = faces
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let nested: Vec<&Polygon<f64>> = faces
                .iter()
                .enumerate()
                .filter(|&(j, g)| {
                    j != i
                        && areas[j] < areas[i]
                        && g.interior_point().is_some_and(|p| f.contains(&p))
                })
                .map(|(_, g)| g)
                .collect();
            let mut a = MultiPolygon::new(vec![f.clone()]);
            for g in nested {
                a = a.difference(g);
            }
            a
        })
        .collect();
    let mut kept = MultiPolygon::new(vec![]);
    let mut all = MultiPolygon::new(vec![]);
    let mut faces_kept = 0;
    for a in &atomic {
        let area = a.unsigned_area();
        all = all.union(a);
        if area > 0.0 && a.intersection(fused).unsigned_area() >= params.min_face_cover * area {
            kept = kept.union(a);
            faces_kept += 1;
        }
    }
    let mut gaps = Vec::new();
    for piece in fused.difference(&all).0 {
        let area = piece.unsigned_area();
        let perimeter = Euclidean.length(piece.exterior())
            + piece
                .interiors()
                .iter()
                .map(|h| Euclidean.length(h))
                .sum::<f64>();
        // Thin leftovers along an enclosed face are the contours' disagreement with the edges,
        // not surface that the edges missed.
        if area >= params.min_piece_m2 && 2.0 * area / perimeter.max(1e-12) >= params.sliver_m {
            gaps.push(Gap::UnboundedPart {
                plane,
                area_m2: area,
            });
            kept = kept.union(&piece);
        }
    }
    let snap: Vec<DVec2> = pos.values().copied().collect();
    let polygons = kept
        .0
        .iter()
        .map(|p| frame.from_geo(&snap_polygon(p, &snap, params.snap_eps_m)))
        .collect();
    PlaneBoundary {
        polygons,
        gaps,
        faces: faces.len(),
        faces_kept,
    }
}

/// Moves every ring point within `eps` of a vertex onto it, so that the boolean ops' rounding
/// does not leave neighbours a hair apart.
fn snap_polygon(p: &Polygon<f64>, vertices: &[DVec2], eps: f64) -> Polygon<f64> {
    let ring = |r: &LineString<f64>| {
        LineString::from(
            r.0.iter()
                .map(|c| {
                    let q = DVec2::new(c.x, c.y);
                    let best = vertices
                        .iter()
                        .copied()
                        .min_by(|a, b| a.distance(q).total_cmp(&b.distance(q)));
                    match best {
                        Some(v) if v.distance(q) <= eps => Coord { x: v.x, y: v.y },
                        _ => *c,
                    }
                })
                .collect::<Vec<_>>(),
        )
    };
    Polygon::new(ring(p.exterior()), p.interiors().iter().map(ring).collect())
}

/// Region polygons of every view in pixel coordinates, computed once for all planes.
pub fn view_polygons(init: &InitResult) -> Vec<BTreeMap<usize, MultiPolygon<f64>>> {
    use rayon::prelude::*;
    init.views
        .par_iter()
        .map(|v| {
            if v.skipped.is_some() || v.labels.is_empty() {
                BTreeMap::new()
            } else {
                region_polygons(v)
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_square_with_a_nested_square_gives_two_faces() {
        let mut pos = BTreeMap::new();
        let pts = [
            (0, 0.0, 0.0),
            (1, 4.0, 0.0),
            (2, 4.0, 4.0),
            (3, 0.0, 4.0),
            (4, 1.0, 1.0),
            (5, 2.0, 1.0),
            (6, 2.0, 2.0),
            (7, 1.0, 2.0),
        ];
        for (i, x, y) in pts {
            pos.insert(i, DVec2::new(x, y));
        }
        let edges = [
            [0, 1],
            [1, 2],
            [2, 3],
            [3, 0],
            [4, 5],
            [5, 6],
            [6, 7],
            [7, 4],
            [2, 9],
        ];
        pos.insert(9, DVec2::new(5.0, 5.0));
        let faces = enclosed_faces(&pos, &edges);
        assert_eq!(faces.len(), 2);
    }

    #[test]
    fn two_squares_sharing_an_edge_give_two_faces() {
        let mut pos = BTreeMap::new();
        for (i, x, y) in [
            (0, 0.0, 0.0),
            (1, 1.0, 0.0),
            (2, 2.0, 0.0),
            (3, 2.0, 1.0),
            (4, 1.0, 1.0),
            (5, 0.0, 1.0),
        ] {
            pos.insert(i, DVec2::new(x, y));
        }
        let edges = [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [5, 0], [1, 4]];
        let faces = enclosed_faces(&pos, &edges);
        assert_eq!(faces.len(), 2);
        assert!(faces.iter().all(|f| f.len() == 4));
    }
}
