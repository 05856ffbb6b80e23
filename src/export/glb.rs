//! `model.glb`: glTF 2.0 binary, written by hand (the format is small and a hand-written
//! writer keeps the layout under our control for the validator). One node and mesh per plane
//! (triangles with a NORMAL, a material colour per plane, `extras` with the plane's id, normal,
//! d and area), one node `edges` with a LINES primitive over the model vertices (`extras`: each
//! edge's vertices, plane pair and whether gap closing inferred it), one node `vertices` with a POINTS primitive (`extras`: each
//! vertex's planes). A plane without polygons keeps its node, without a mesh, so that the node
//! count per plane is the model's. Positions are float32 (glTF has no doubles).

use serde_json::{json, Value};

use super::{plane_colour, plane_triangles};
use crate::model::StructuredModel;

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_INT: u32 = 5125;
const MODE_POINTS: u32 = 0;
const MODE_LINES: u32 = 1;
const MODE_TRIANGLES: u32 = 4;

/// The binary chunk under construction and the JSON arrays that describe it.
#[derive(Default)]
struct Builder {
    bin: Vec<u8>,
    buffer_views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Builder {
    /// Appends a tightly packed view (4-byte aligned) and returns its index.
    fn view(&mut self, bytes: &[u8], target: u32) -> usize {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        self.buffer_views.push(json!({
            "buffer": 0, "byteOffset": offset, "byteLength": bytes.len(), "target": target
        }));
        self.buffer_views.len() - 1
    }

    fn vec3(&mut self, data: &[[f32; 3]]) -> usize {
        let bytes: Vec<u8> = data
            .iter()
            .flatten()
            .flat_map(|c| c.to_le_bytes())
            .collect();
        let view = self.view(&bytes, ARRAY_BUFFER);
        let mut min = [f32::INFINITY; 3];
        let mut max = [f32::NEG_INFINITY; 3];
        for p in data {
            for ((lo, hi), c) in min.iter_mut().zip(max.iter_mut()).zip(p) {
                *lo = lo.min(*c);
                *hi = hi.max(*c);
            }
        }
        self.accessors.push(json!({
            "bufferView": view, "componentType": FLOAT, "count": data.len(), "type": "VEC3",
            "min": min, "max": max
        }));
        self.accessors.len() - 1
    }

    fn indices(&mut self, data: &[u32]) -> usize {
        let bytes: Vec<u8> = data.iter().flat_map(|c| c.to_le_bytes()).collect();
        let view = self.view(&bytes, ELEMENT_ARRAY_BUFFER);
        self.accessors.push(json!({
            "bufferView": view, "componentType": UNSIGNED_INT, "count": data.len(),
            "type": "SCALAR"
        }));
        self.accessors.len() - 1
    }
}

fn f32x3(p: glam::DVec3) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

/// The glTF document and binary buffer of a model.
pub fn to_gltf(model: &StructuredModel) -> (Value, Vec<u8>) {
    let mut b = Builder::default();
    let mut meshes = Vec::new();
    let mut materials = Vec::new();
    let mut nodes = Vec::new();
    for (i, plane) in model.planes.iter().enumerate() {
        let tris = plane_triangles(model, i);
        let mut node = json!({
            "name": format!("plane {}", plane.id),
            "extras": {
                "kind": "plane", "plane_id": plane.id, "normal": plane.plane.normal, "d": plane.plane.d,
                "area_m2": model.plane_area(i), "polygons": plane.polygons.len()
            }
        });
        if !tris.is_empty() {
            let positions: Vec<[f32; 3]> = tris.iter().flatten().map(|p| f32x3(*p)).collect();
            let n = plane.plane.normal.normalize();
            let normals = vec![f32x3(n); positions.len()];
            let indices: Vec<u32> = (0..positions.len() as u32).collect();
            let pos = b.vec3(&positions);
            let nor = b.vec3(&normals);
            let idx = b.indices(&indices);
            let [r, g, bl] = plane_colour(plane.id);
            materials.push(json!({
                "name": format!("plane {}", plane.id),
                "pbrMetallicRoughness": {
                    "baseColorFactor": [r, g, bl, 1.0], "metallicFactor": 0.0,
                    "roughnessFactor": 0.9
                },
                "doubleSided": true
            }));
            meshes.push(json!({
                "name": format!("plane {}", plane.id),
                "primitives": [{
                    "attributes": { "POSITION": pos, "NORMAL": nor }, "indices": idx,
                    "material": materials.len() - 1, "mode": MODE_TRIANGLES
                }]
            }));
            node["mesh"] = json!(meshes.len() - 1);
        }
        nodes.push(node);
    }
    if !model.vertices.is_empty() {
        let positions: Vec<[f32; 3]> = model
            .vertices
            .iter()
            .map(|v| f32x3(v.position.into()))
            .collect();
        let pos = b.vec3(&positions);
        materials.push(json!({
            "name": "structure",
            "pbrMetallicRoughness": {
                "baseColorFactor": [0.05, 0.05, 0.05, 1.0], "metallicFactor": 0.0,
                "roughnessFactor": 1.0
            }
        }));
        let structure = materials.len() - 1;
        let vertex_index = |id: usize| model.vertex_index(id).unwrap_or(0) as u32;
        if !model.edges.is_empty() {
            let lines: Vec<u32> = model
                .edges
                .iter()
                .flat_map(|e| e.vertices.map(vertex_index))
                .collect();
            let idx = b.indices(&lines);
            meshes.push(json!({
                "name": "edges",
                "primitives": [{
                    "attributes": { "POSITION": pos }, "indices": idx,
                    "material": structure, "mode": MODE_LINES
                }]
            }));
            nodes.push(json!({
                "name": "edges", "mesh": meshes.len() - 1,
                "extras": { "kind": "edges", "edges": model.edges.iter().map(|e| json!({
                    "id": e.id, "vertices": e.vertices, "planes": e.planes, "inferred": e.inferred
                })).collect::<Vec<_>>() }
            }));
        }
        let points: Vec<u32> = (0..model.vertices.len() as u32).collect();
        let idx = b.indices(&points);
        meshes.push(json!({
            "name": "vertices",
            "primitives": [{
                "attributes": { "POSITION": pos }, "indices": idx,
                "material": structure, "mode": MODE_POINTS
            }]
        }));
        nodes.push(json!({
            "name": "vertices", "mesh": meshes.len() - 1,
            "extras": { "kind": "vertices", "vertices": model.vertices.iter().map(|v| json!({
                "id": v.id, "planes": v.planes, "inferred": v.inferred
            })).collect::<Vec<_>>() }
        }));
    }
    while !b.bin.len().is_multiple_of(4) {
        b.bin.push(0);
    }
    let mut doc = json!({
        "asset": { "version": "2.0", "generator": "TopoGS Studio" },
        "scene": 0,
        "scenes": [{ "name": "model", "nodes": (0..nodes.len()).collect::<Vec<_>>() }],
        "nodes": nodes,
    });
    if !meshes.is_empty() {
        doc["meshes"] = json!(meshes);
        doc["materials"] = json!(materials);
        doc["accessors"] = json!(b.accessors);
        doc["bufferViews"] = json!(b.buffer_views);
        doc["buffers"] = json!([{ "byteLength": b.bin.len() }]);
    }
    (doc, b.bin)
}

/// The `.glb` bytes: 12-byte header, JSON chunk (space padded), BIN chunk (zero padded).
pub fn to_glb(model: &StructuredModel) -> Vec<u8> {
    let (doc, bin) = to_gltf(model);
    let mut json_bytes = serde_json::to_vec(&doc).expect("plain JSON");
    while !json_bytes.len().is_multiple_of(4) {
        json_bytes.push(b' ');
    }
    let mut total = 12 + 8 + json_bytes.len();
    if !bin.is_empty() {
        total += 8 + bin.len();
    }
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(json_bytes.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&json_bytes);
    if !bin.is_empty() {
        out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
        out.extend_from_slice(b"BIN\0");
        out.extend_from_slice(&bin);
    }
    out
}
