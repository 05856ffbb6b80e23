//! Test scenes for the evaluation tests, built in code: a box-shaped room (floor, ceiling, four
//! walls, normals facing inside) with a box standing on the floor (its four sides and top,
//! normals facing out; its bottom is hidden and cut out of the floor as a hole), with the
//! corners and edges where the planes meet. Plus the edits the known-answer tests apply.

// Each test file uses a different part of this module.
#![allow(dead_code)]
// Axis and side numbers index several arrays at once; iterators would hide that.
#![allow(clippy::needless_range_loop)]

use std::collections::HashSet;

use glam::DVec3;
use topogs::model::geometry::Plane;
use topogs::model::{ModelEdge, ModelPlane, ModelVertex, Polygon3, StructuredModel};

pub const ROOM: [f64; 3] = [5.0, 4.0, 2.6];
pub const BOX_LO: [f64; 3] = [1.0, 1.0, 0.0];
pub const BOX_HI: [f64; 3] = [2.0, 1.6, 0.75];

fn unit(axis: usize, sign: f64) -> [f64; 3] {
    let mut n = [0.0; 3];
    n[axis] = sign;
    n
}

/// The rectangle x_axis = value spanned by the other two axes over [lo, hi].
fn face_rect(axis: usize, value: f64, lo: [f64; 3], hi: [f64; 3]) -> Vec<[f64; 3]> {
    let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
    [
        (lo[b], lo[c]),
        (hi[b], lo[c]),
        (hi[b], hi[c]),
        (lo[b], hi[c]),
    ]
    .iter()
    .map(|&(u, v)| {
        let mut p = [0.0; 3];
        p[axis] = value;
        p[b] = u;
        p[c] = v;
        p
    })
    .collect()
}

/// The room with the box on its floor; plane, edge and vertex ids equal their positions.
pub fn box_room() -> StructuredModel {
    let mut model = StructuredModel::default();
    let zero = [0.0; 3];
    // Room faces, inward: side 0 is x_a = 0 (n = +e_a), side 1 is x_a = size (n = -e_a).
    let mut room_face = [[0usize; 2]; 3];
    for axis in 0..3 {
        for side in 0..2 {
            let id = model.planes.len();
            let (normal, d) = if side == 0 {
                (unit(axis, 1.0), 0.0)
            } else {
                (unit(axis, -1.0), ROOM[axis])
            };
            let value = if side == 0 { 0.0 } else { ROOM[axis] };
            let mut polygon = Polygon3 {
                outer: face_rect(axis, value, zero, ROOM),
                holes: vec![],
            };
            if axis == 2 && side == 0 {
                polygon.holes.push(face_rect(2, 0.0, BOX_LO, BOX_HI));
            }
            model.planes.push(ModelPlane {
                id,
                plane: Plane::new(DVec3::from(normal), d),
                polygons: vec![polygon],
            });
            room_face[axis][side] = id;
        }
    }
    // Box faces, outward; the bottom is the room floor.
    let mut box_face = [[0usize; 2]; 3];
    for axis in 0..3 {
        for side in 0..2 {
            if axis == 2 && side == 0 {
                box_face[2][0] = room_face[2][0];
                continue;
            }
            let id = model.planes.len();
            let (normal, d) = if side == 0 {
                (unit(axis, -1.0), BOX_LO[axis])
            } else {
                (unit(axis, 1.0), -BOX_HI[axis])
            };
            let value = if side == 0 {
                BOX_LO[axis]
            } else {
                BOX_HI[axis]
            };
            let outer = face_rect(axis, value, BOX_LO, BOX_HI);
            model.planes.push(ModelPlane {
                id,
                plane: Plane::new(DVec3::from(normal), d),
                polygons: vec![Polygon3 {
                    outer,
                    holes: vec![],
                }],
            });
            box_face[axis][side] = id;
        }
    }
    add_cuboid_topology(&mut model, zero, ROOM, room_face);
    add_cuboid_topology(&mut model, BOX_LO, BOX_HI, box_face);
    model.validate().expect("the test room is consistent");
    model
}

/// The 8 corners and 12 edges of a cuboid whose face (axis, side) lies on plane face[axis][side].
fn add_cuboid_topology(
    model: &mut StructuredModel,
    lo: [f64; 3],
    hi: [f64; 3],
    face: [[usize; 2]; 3],
) {
    let base = model.vertices.len();
    let corner = |i: usize, j: usize, k: usize| base + i * 4 + j * 2 + k;
    for i in 0..2 {
        for j in 0..2 {
            for k in 0..2 {
                let pick = |s: usize, a: usize| if s == 0 { lo[a] } else { hi[a] };
                model.vertices.push(ModelVertex {
                    id: corner(i, j, k),
                    position: [pick(i, 0), pick(j, 1), pick(k, 2)],
                    planes: vec![face[0][i], face[1][j], face[2][k]],
                    inferred: false,
                });
            }
        }
    }
    for axis in 0..3 {
        let (b, c) = ((axis + 1) % 3, (axis + 2) % 3);
        for sb in 0..2 {
            for sc in 0..2 {
                let mut s = [0usize; 3];
                s[b] = sb;
                s[c] = sc;
                let start = corner(s[0], s[1], s[2]);
                s[axis] = 1;
                let end = corner(s[0], s[1], s[2]);
                let id = model.edges.len();
                model.edges.push(ModelEdge {
                    id,
                    vertices: [start, end],
                    planes: [face[b][sb], face[c][sc]],
                    inferred: false,
                });
            }
        }
    }
}

/// Every plane moved by `delta` along its normal (polygons with it); vertices stay.
pub fn shift_planes(model: &StructuredModel, delta: f64) -> StructuredModel {
    let mut out = model.clone();
    for p in &mut out.planes {
        let n = p.plane.normal;
        let shift = |q: &mut [f64; 3]| (0..3).for_each(|a| q[a] += delta * n[a]);
        for poly in &mut p.polygons {
            poly.outer.iter_mut().for_each(shift);
            poly.holes.iter_mut().flatten().for_each(shift);
        }
        p.plane.d -= delta;
    }
    out
}

/// The model without one plane and without the edges and vertices that lie on it. Ids are
/// kept, so afterwards they no longer equal positions.
pub fn remove_plane(model: &StructuredModel, plane_id: usize) -> StructuredModel {
    let vertices: Vec<ModelVertex> = model
        .vertices
        .iter()
        .filter(|v| !v.planes.contains(&plane_id))
        .cloned()
        .collect();
    let kept: HashSet<usize> = vertices.iter().map(|v| v.id).collect();
    let edges = model
        .edges
        .iter()
        .filter(|e| !e.planes.contains(&plane_id) && e.vertices.iter().all(|v| kept.contains(v)))
        .cloned()
        .collect();
    let planes = model
        .planes
        .iter()
        .filter(|p| p.id != plane_id)
        .cloned()
        .collect();
    StructuredModel {
        planes,
        edges,
        vertices,
    }
}
