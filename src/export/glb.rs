//! `model.glb`: glTF 2.0 binary. The document is a typed `gltf::json::Root` and the container
//! is written by `gltf::binary::Glb`, so the crate the tests read it back with also owns the
//! format's field names, enum codes and chunk layout; this module owns only what goes in it.
//! One node and mesh per plane (triangles with a NORMAL, a material colour per plane, `extras`
//! with the plane's id, normal, d and area), one node `edges` with a LINES primitive over the
//! model vertices (`extras`: each edge's vertices, plane pair and whether gap closing inferred
//! it), one node `vertices` with a POINTS primitive (`extras`: each vertex's planes). A plane
//! without polygons keeps its node, without a mesh, so that the node count per plane is the
//! model's. Positions are float32 (glTF has no doubles).

use std::borrow::Cow;
use std::collections::BTreeMap;

use gltf::binary::{Glb, Header};
use gltf::json::accessor::{Accessor, ComponentType, GenericComponentType, Type};
use gltf::json::buffer::{Buffer, Target, View};
use gltf::json::material::{Material, PbrBaseColorFactor, PbrMetallicRoughness, StrengthFactor};
use gltf::json::mesh::{Mesh, Mode, Primitive, Semantic};
use gltf::json::scene::{Node, Scene};
use gltf::json::validation::Checked::Valid;
use gltf::json::{Asset, Extras, Index, Root};
use serde_json::{json, Value};

use super::{plane_colour, plane_triangles};
use crate::model::StructuredModel;

/// The document and binary chunk under construction.
#[derive(Default)]
struct Builder {
    root: Root,
    bin: Vec<u8>,
}

/// glTF requires every view and the BIN chunk to start on a 4-byte boundary.
fn pad4(bin: &mut Vec<u8>) {
    bin.resize(bin.len().next_multiple_of(4), 0);
}

impl Builder {
    /// Appends a tightly packed view and returns its index.
    fn view(&mut self, bytes: &[u8], target: Target) -> Index<View> {
        pad4(&mut self.bin);
        let offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        self.root.push(View {
            buffer: Index::new(0),
            byte_length: bytes.len().into(),
            byte_offset: Some(offset.into()),
            byte_stride: None,
            name: None,
            target: Some(Valid(target)),
            extensions: None,
            extras: None,
        })
    }

    fn accessor(
        &mut self,
        view: Index<View>,
        count: usize,
        component: ComponentType,
        type_: Type,
        bounds: Option<(Value, Value)>,
    ) -> Index<Accessor> {
        let (min, max) = bounds.unzip();
        self.root.push(Accessor {
            buffer_view: Some(view),
            byte_offset: None,
            count: count.into(),
            component_type: Valid(GenericComponentType(component)),
            extensions: None,
            extras: None,
            type_: Valid(type_),
            min,
            max,
            name: None,
            normalized: false,
            sparse: None,
        })
    }

    /// A VEC3 float accessor with the min/max that glTF requires on POSITION.
    fn vec3(&mut self, data: &[[f32; 3]]) -> Index<Accessor> {
        let bytes: Vec<u8> = data
            .iter()
            .flatten()
            .flat_map(|c| c.to_le_bytes())
            .collect();
        let view = self.view(&bytes, Target::ArrayBuffer);
        let mut min = [f32::INFINITY; 3];
        let mut max = [f32::NEG_INFINITY; 3];
        for p in data {
            for ((lo, hi), c) in min.iter_mut().zip(max.iter_mut()).zip(p) {
                *lo = lo.min(*c);
                *hi = hi.max(*c);
            }
        }
        let bounds = Some((json!(min), json!(max)));
        self.accessor(view, data.len(), ComponentType::F32, Type::Vec3, bounds)
    }

    fn indices(&mut self, data: &[u32]) -> Index<Accessor> {
        let bytes: Vec<u8> = data.iter().flat_map(|c| c.to_le_bytes()).collect();
        let view = self.view(&bytes, Target::ElementArrayBuffer);
        self.accessor(view, data.len(), ComponentType::U32, Type::Scalar, None)
    }

    fn mesh(
        &mut self,
        name: String,
        attributes: BTreeMap<Semantic, Index<Accessor>>,
        indices: Index<Accessor>,
        material: Index<Material>,
        mode: Mode,
    ) -> Index<Mesh> {
        self.root.push(Mesh {
            extensions: None,
            extras: None,
            name: Some(name),
            primitives: vec![Primitive {
                attributes: attributes.into_iter().map(|(s, a)| (Valid(s), a)).collect(),
                extensions: None,
                extras: None,
                indices: Some(indices),
                material: Some(material),
                mode: Valid(mode),
                targets: None,
            }],
            weights: None,
        })
    }
}

/// `extras` as glTF stores them: a raw JSON value carried through untouched.
fn extras(value: Value) -> Extras {
    Some(serde_json::value::to_raw_value(&value).expect("a JSON value always serializes"))
}

fn f32x3(p: glam::DVec3) -> [f32; 3] {
    [p.x as f32, p.y as f32, p.z as f32]
}

fn material(name: &str, rgb: [f32; 3], roughness: f32, double_sided: bool) -> Material {
    let [r, g, b] = rgb;
    Material {
        name: Some(name.to_owned()),
        pbr_metallic_roughness: PbrMetallicRoughness {
            base_color_factor: PbrBaseColorFactor([r, g, b, 1.0]),
            metallic_factor: StrengthFactor(0.0),
            roughness_factor: StrengthFactor(roughness),
            ..Default::default()
        },
        double_sided,
        ..Default::default()
    }
}

/// The glTF document of a model and its binary buffer (already padded to 4 bytes).
pub fn to_gltf(model: &StructuredModel) -> (Root, Vec<u8>) {
    let mut b = Builder::default();
    for (i, plane) in model.planes.iter().enumerate() {
        let name = format!("plane {}", plane.id);
        let tris = plane_triangles(model, i);
        let mut node = Node {
            name: Some(name.clone()),
            extras: extras(json!({
                "kind": "plane", "plane_id": plane.id, "normal": plane.plane.normal,
                "d": plane.plane.d, "area_m2": model.plane_area(i),
                "polygons": plane.polygons.len()
            })),
            ..Default::default()
        };
        if !tris.is_empty() {
            let positions: Vec<[f32; 3]> = tris.iter().flatten().map(|p| f32x3(*p)).collect();
            let n = plane.plane.normal.normalize();
            let normals = vec![f32x3(n); positions.len()];
            let indices: Vec<u32> = (0..positions.len() as u32).collect();
            let pos = b.vec3(&positions);
            let nor = b.vec3(&normals);
            let idx = b.indices(&indices);
            let mat = b
                .root
                .push(material(&name, plane_colour(plane.id), 0.9, true));
            let attributes = BTreeMap::from([(Semantic::Positions, pos), (Semantic::Normals, nor)]);
            node.mesh = Some(b.mesh(name, attributes, idx, mat, Mode::Triangles));
        }
        b.root.push(node);
    }
    if !model.vertices.is_empty() {
        let positions: Vec<[f32; 3]> = model
            .vertices
            .iter()
            .map(|v| f32x3(v.position.into()))
            .collect();
        let pos = b.vec3(&positions);
        let structure = b.root.push(material("structure", [0.05; 3], 1.0, false));
        let attributes = || BTreeMap::from([(Semantic::Positions, pos)]);
        let vertex_index = |id: usize| model.vertex_index(id).unwrap_or(0) as u32;
        if !model.edges.is_empty() {
            let lines: Vec<u32> = model
                .edges
                .iter()
                .flat_map(|e| e.vertices.map(vertex_index))
                .collect();
            let idx = b.indices(&lines);
            let mesh = b.mesh("edges".into(), attributes(), idx, structure, Mode::Lines);
            let edges: Vec<Value> = model
                .edges
                .iter()
                .map(|e| {
                    json!({
                        "id": e.id, "vertices": e.vertices, "planes": e.planes,
                        "inferred": e.inferred
                    })
                })
                .collect();
            b.root.push(Node {
                name: Some("edges".into()),
                mesh: Some(mesh),
                extras: extras(json!({ "kind": "edges", "edges": edges })),
                ..Default::default()
            });
        }
        let points: Vec<u32> = (0..model.vertices.len() as u32).collect();
        let idx = b.indices(&points);
        let mesh = b.mesh(
            "vertices".into(),
            attributes(),
            idx,
            structure,
            Mode::Points,
        );
        let vertices: Vec<Value> = model
            .vertices
            .iter()
            .map(|v| json!({ "id": v.id, "planes": v.planes, "inferred": v.inferred }))
            .collect();
        b.root.push(Node {
            name: Some("vertices".into()),
            mesh: Some(mesh),
            extras: extras(json!({ "kind": "vertices", "vertices": vertices })),
            ..Default::default()
        });
    }
    pad4(&mut b.bin);
    if !b.bin.is_empty() {
        let byte_length = b.bin.len().into();
        b.root.push(Buffer {
            byte_length,
            name: None,
            uri: None,
            extensions: None,
            extras: None,
        });
    }
    // glTF forbids an empty `nodes` list, gltf-json therefore leaves it out, and its reader
    // rejects a scene without one: a model with no planes gets no scene at all.
    if !b.root.nodes.is_empty() {
        let nodes = (0..b.root.nodes.len() as u32).map(Index::new).collect();
        let scene = b.root.push(Scene {
            extensions: None,
            extras: None,
            name: Some("model".into()),
            nodes,
        });
        b.root.scene = Some(scene);
    }
    b.root.asset = Asset {
        generator: Some("TopoGS Studio".into()),
        ..Default::default()
    };
    (b.root, b.bin)
}

/// The `.glb` bytes: header, JSON chunk (space padded), BIN chunk when there is geometry.
pub fn to_glb(model: &StructuredModel) -> Vec<u8> {
    let (root, bin) = to_gltf(model);
    let glb = Glb {
        // `Glb::to_writer` derives magic, version and total length itself and never reads
        // this header, so its length is not computed here a second time.
        header: Header {
            magic: *b"glTF",
            version: 2,
            length: 0,
        },
        json: Cow::Owned(root.to_vec().expect("a glTF document always serializes")),
        bin: (!bin.is_empty()).then_some(Cow::Owned(bin)),
    };
    glb.to_vec().expect("writing into a Vec cannot fail")
}

#[cfg(test)]
mod tests {
    use glam::DVec3;

    use super::to_glb;
    use crate::model::geometry::Plane;
    use crate::model::{ModelEdge, ModelPlane, ModelVertex, Polygon3, StructuredModel};

    /// The corner of a unit cube (floor z = 0, walls x = 0 and y = 0, one unit square each),
    /// its three edges and four vertices, and a fourth plane with no polygon.
    fn corner() -> StructuredModel {
        let square = |a: [f64; 3], b: [f64; 3], c: [f64; 3]| Polygon3 {
            outer: vec![[0.0; 3], a, b, c],
            holes: vec![],
        };
        let plane = |id, normal: DVec3, polygons| ModelPlane {
            id,
            plane: Plane::new(normal, 0.0),
            polygons,
        };
        let (x, y, z) = ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
        let vertex = |id, position, planes: &[usize]| ModelVertex {
            id,
            position,
            planes: planes.to_vec(),
            inferred: false,
        };
        let edge = |id, v, planes| ModelEdge {
            id,
            vertices: [0, v],
            planes,
            inferred: id == 2,
        };
        StructuredModel {
            planes: vec![
                plane(0, DVec3::Z, vec![square(x, [1.0, 1.0, 0.0], y)]),
                plane(1, DVec3::X, vec![square(y, [0.0, 1.0, 1.0], z)]),
                plane(2, DVec3::Y, vec![square(z, [1.0, 0.0, 1.0], x)]),
                plane(3, DVec3::new(1.0, 1.0, 1.0).normalize(), vec![]),
            ],
            edges: vec![edge(0, 1, [0, 2]), edge(1, 2, [0, 1]), edge(2, 3, [1, 2])],
            vertices: vec![
                vertex(0, [0.0; 3], &[0, 1, 2]),
                vertex(1, x, &[0, 2]),
                vertex(2, y, &[0, 1]),
                vertex(3, z, &[1, 2]),
            ],
        }
    }

    fn extras(node: &gltf::Node) -> serde_json::Value {
        serde_json::from_str(node.extras().as_ref().expect("node extras").get()).unwrap()
    }

    #[test]
    fn a_small_model_round_trips_through_the_gltf_reader() {
        let m = corner();
        let bytes = to_glb(&m);
        assert_eq!(bytes.len() % 4, 0);
        let doc = gltf::Gltf::from_slice(&bytes).expect("valid glb");
        let nodes: Vec<gltf::Node> = doc.nodes().collect();
        // Four planes, then edges and vertices; the scene lists them all.
        assert_eq!(nodes.len(), 6);
        assert_eq!(doc.default_scene().unwrap().nodes().count(), 6);

        let x = extras(&nodes[1]);
        assert_eq!(x["kind"], "plane");
        assert_eq!(x["plane_id"], 1);
        assert_eq!(x["normal"], serde_json::json!([1.0, 0.0, 0.0]));
        assert_eq!(x["d"], 0.0);
        assert!((x["area_m2"].as_f64().unwrap() - 1.0).abs() < 1e-12);
        assert_eq!(x["polygons"], 1);
        let p = nodes[1].mesh().unwrap().primitives().next().unwrap();
        assert_eq!(p.mode(), gltf::mesh::Mode::Triangles);
        assert_eq!(p.indices().unwrap().count(), 6);
        assert!(p.get(&gltf::Semantic::Normals).is_some());
        let pos = p.get(&gltf::Semantic::Positions).unwrap();
        assert_eq!(pos.min().unwrap(), serde_json::json!([0.0, 0.0, 0.0]));
        assert_eq!(pos.max().unwrap(), serde_json::json!([0.0, 1.0, 1.0]));

        let empty = &nodes[3];
        assert!(empty.mesh().is_none());
        assert_eq!(extras(empty)["polygons"], 0);

        let edges = &nodes[4];
        let x = extras(edges);
        assert_eq!(x["kind"], "edges");
        assert_eq!(x["edges"].as_array().unwrap().len(), 3);
        assert_eq!(x["edges"][2]["inferred"], true);
        let p = edges.mesh().unwrap().primitives().next().unwrap();
        assert_eq!(p.mode(), gltf::mesh::Mode::Lines);
        assert_eq!(p.indices().unwrap().count(), 2 * 3);

        let vertices = &nodes[5];
        let x = extras(vertices);
        assert_eq!(x["kind"], "vertices");
        assert_eq!(x["vertices"][0]["planes"], serde_json::json!([0, 1, 2]));
        let p = vertices.mesh().unwrap().primitives().next().unwrap();
        assert_eq!(p.mode(), gltf::mesh::Mode::Points);
        assert_eq!(p.indices().unwrap().count(), 4);

        // Three plane materials and the structure material; every view starts 4-byte aligned.
        assert_eq!(doc.materials().count(), 4);
        assert!(doc.views().all(|v| v.offset() % 4 == 0));
        assert_eq!(
            doc.buffers().next().unwrap().length(),
            doc.blob.unwrap().len()
        );
    }

    #[test]
    fn an_empty_model_reads_back_without_a_binary_chunk_or_scene() {
        let bytes = to_glb(&StructuredModel::default());
        let doc = gltf::Gltf::from_slice(&bytes).expect("valid glb");
        assert!(doc.blob.is_none());
        assert_eq!(doc.nodes().count(), 0);
        assert!(doc.default_scene().is_none());
    }
}
