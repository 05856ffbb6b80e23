//! `model.obj` + `model.mtl`: one object per plane (`o plane_<id>`, its material, triangles as
//! `f`), then one object `edges` with an `l` line per model edge over the model vertices, so
//! that an OBJ reader sees the planes as objects and the edges as two-index faces. OBJ has no
//! place for plane parameters; `model.json` carries them.

use std::fmt::Write;

use super::{plane_colour, plane_triangles};
use crate::model::StructuredModel;

/// The OBJ and MTL texts; `mtl_name` is the file name the OBJ refers to.
pub fn to_obj(model: &StructuredModel, mtl_name: &str) -> (String, String) {
    let mut obj = String::new();
    let mut mtl = String::new();
    let _ = writeln!(
        obj,
        "# TopoGS Studio structured model: {} planes, {} edges, {} vertices",
        model.planes.len(),
        model.edges.len(),
        model.vertices.len()
    );
    let _ = writeln!(obj, "mtllib {mtl_name}");
    let mut next = 1usize;
    for (i, plane) in model.planes.iter().enumerate() {
        let tris = plane_triangles(model, i);
        let [r, g, b] = plane_colour(plane.id);
        let _ = writeln!(
            mtl,
            "newmtl plane_{}\nKd {r:.4} {g:.4} {b:.4}\nd 1.0\n",
            plane.id
        );
        if tris.is_empty() {
            continue;
        }
        let _ = writeln!(obj, "o plane_{}", plane.id);
        let _ = writeln!(obj, "usemtl plane_{}", plane.id);
        for p in tris.iter().flatten() {
            let _ = writeln!(obj, "v {:.9} {:.9} {:.9}", p.x, p.y, p.z);
        }
        for k in 0..tris.len() {
            let a = next + 3 * k;
            let _ = writeln!(obj, "f {} {} {}", a, a + 1, a + 2);
        }
        next += 3 * tris.len();
    }
    if !model.edges.is_empty() {
        let _ = writeln!(mtl, "newmtl edges\nKd 0.05 0.05 0.05\nd 1.0");
        let _ = writeln!(obj, "o edges");
        let _ = writeln!(obj, "usemtl edges");
        for v in &model.vertices {
            let [x, y, z] = v.position;
            let _ = writeln!(obj, "v {x:.9} {y:.9} {z:.9}");
        }
        for e in &model.edges {
            let [a, b] = e
                .vertices
                .map(|v| next + model.vertex_index(v).unwrap_or(0));
            let _ = writeln!(obj, "l {a} {b}");
        }
    }
    (obj, mtl)
}
