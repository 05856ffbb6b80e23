//! Export: model.glb reads back with the `gltf` crate with the model's plane, edge and vertex
//! counts and parameters; the OBJ loads in `tobj` with the same counts; model.json round
//! trips; an export into a folder that cannot be written fails with an error naming the file
//! and leaves no file behind. (The Khronos validator runs on model.glb in `.ci/run`, through
//! `tests/gltf_validate.cjs`.)

use std::path::Path;

use topogs::export::{export_all, glb, plane_triangles};
use topogs::model::StructuredModel;
use topogs::scene::synthetic::{generate, SceneSpec};

/// The ground-truth model of a built-in room (planes with holes, edges, vertices).
fn model(name: &str) -> StructuredModel {
    let mut spec = SceneSpec::builtin(name).unwrap();
    spec.cameras.count = 1;
    spec.cameras.width = 16;
    spec.cameras.height = 12;
    generate(&spec).unwrap().gt.unwrap().model
}

fn extras(node: &gltf::Node) -> serde_json::Value {
    serde_json::from_str(node.extras().as_ref().expect("node extras").get()).unwrap()
}

#[test]
fn glb_reads_back_with_the_same_planes_edges_and_vertices() {
    let m = model("cluttered");
    let bytes = glb::to_glb(&m);
    let doc = gltf::Gltf::from_slice(&bytes).expect("valid glb");
    let blob = doc.blob.as_ref().expect("binary chunk");
    let mut planes = 0;
    let (mut edges, mut vertices, mut triangles) = (0, 0, 0);
    for node in doc.nodes() {
        let x = extras(&node);
        match x["kind"].as_str().unwrap() {
            "plane" => {
                let id = x["plane_id"].as_u64().unwrap() as usize;
                assert_eq!(x["d"].as_f64().unwrap(), m.planes[id].plane.d);
                planes += 1;
                if let Some(mesh) = node.mesh() {
                    for p in mesh.primitives() {
                        assert_eq!(p.mode(), gltf::mesh::Mode::Triangles);
                        triangles += p.indices().unwrap().count() / 3;
                        assert!(p.material().index().is_some());
                    }
                }
            }
            "edges" => {
                let p = node.mesh().unwrap().primitives().next().unwrap();
                assert_eq!(p.mode(), gltf::mesh::Mode::Lines);
                edges = p.indices().unwrap().count() / 2;
                assert_eq!(x["edges"].as_array().unwrap().len(), m.edges.len());
                let e0 = &x["edges"][0]["planes"];
                assert_eq!(e0[0].as_u64().unwrap() as usize, m.edges[0].planes[0]);
            }
            "vertices" => {
                let p = node.mesh().unwrap().primitives().next().unwrap();
                assert_eq!(p.mode(), gltf::mesh::Mode::Points);
                vertices = p.indices().unwrap().count();
                let reader = p.reader(|_| Some(&blob[..]));
                let first = reader.read_positions().unwrap().next().unwrap();
                let want = m.vertices[0].position;
                for (got, want) in first.iter().zip(want) {
                    assert!((*got as f64 - want).abs() < 1e-5);
                }
            }
            other => panic!("unexpected node kind {other}"),
        }
    }
    let want_tris: usize = (0..m.planes.len())
        .map(|i| plane_triangles(&m, i).len())
        .sum();
    assert_eq!(
        (planes, edges, vertices, triangles),
        (m.planes.len(), m.edges.len(), m.vertices.len(), want_tris)
    );
    assert_eq!(doc.materials().count(), m.planes.len() + 1);
}

#[test]
fn obj_loads_in_tobj_with_the_same_counts() {
    let m = model("l_room");
    let dir = tempfile::tempdir().unwrap();
    export_all(&m, dir.path()).unwrap();
    let (models, materials) = tobj::load_obj(
        dir.path().join("model.obj"),
        &tobj::LoadOptions {
            single_index: true,
            triangulate: false,
            ..Default::default()
        },
    )
    .expect("tobj reads model.obj");
    let materials = materials.expect("tobj reads model.mtl");
    let planes: Vec<&tobj::Model> = models
        .iter()
        .filter(|x| x.name.starts_with("plane_"))
        .collect();
    let edges = models
        .iter()
        .find(|x| x.name == "edges")
        .expect("edges object");
    assert_eq!(planes.len(), m.planes.len());
    assert_eq!(materials.len(), m.planes.len() + 1);
    let tris: usize = planes.iter().map(|p| p.mesh.indices.len() / 3).sum();
    let want: usize = (0..m.planes.len())
        .map(|i| plane_triangles(&m, i).len())
        .sum();
    assert_eq!(tris, want);
    // Lines are two-index faces; the edges object holds exactly the model vertices.
    assert_eq!(edges.mesh.indices.len(), 2 * m.edges.len());
    assert_eq!(edges.mesh.positions.len(), 3 * m.vertices.len());
}

#[test]
fn model_json_round_trips() {
    let m = model("demo_room");
    let dir = tempfile::tempdir().unwrap();
    let written = export_all(&m, dir.path()).unwrap();
    assert_eq!(written.files.len(), 4);
    assert_eq!(
        StructuredModel::load(&dir.path().join("model.json")).unwrap(),
        m
    );
}

/// A folder that cannot be written even by root: a path below a regular file.
fn unwritable(dir: &Path) -> std::path::PathBuf {
    let file = dir.join("not_a_folder");
    std::fs::write(&file, b"x").unwrap();
    file.join("out")
}

#[test]
fn export_into_an_unwritable_folder_fails_cleanly() {
    let m = model("demo_room");
    let dir = tempfile::tempdir().unwrap();
    let out = unwritable(dir.path());
    let err = export_all(&m, &out).unwrap_err().to_string();
    assert!(err.contains("model.json"), "{err}");
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("not_a_folder")]);
}

#[test]
#[cfg(unix)]
fn export_into_a_read_only_folder_fails_without_partial_files() {
    use std::os::unix::fs::PermissionsExt;
    let m = model("demo_room");
    let dir = tempfile::tempdir().unwrap();
    let ro = dir.path().join("ro");
    std::fs::create_dir(&ro).unwrap();
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o555)).unwrap();
    // Root (as CI runs) ignores permission bits; /proc refuses new files even to root, so
    // the same assertions run there instead of returning early.
    let probe = ro.join(".probe");
    let target = if std::fs::write(&probe, b"").is_ok() {
        std::fs::remove_file(&probe).unwrap();
        println!("permission bits ignored (root): exporting into /proc instead");
        std::path::PathBuf::from("/proc")
    } else {
        ro.clone()
    };
    let before: Vec<_> = std::fs::read_dir(&target)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    let err = export_all(&m, &target).unwrap_err().to_string();
    assert!(err.contains("model.json"), "{err}");
    let left: Vec<_> = std::fs::read_dir(&target)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .filter(|n| n.to_string_lossy().contains("model") || n.to_string_lossy().ends_with(".tmp"))
        .filter(|n| !before.contains(n))
        .collect();
    assert!(left.is_empty(), "partial files left: {left:?}");
    std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o755)).unwrap();
}

#[test]
fn a_failure_midway_leaves_complete_files_and_no_temporaries() {
    let m = model("demo_room");
    let dir = tempfile::tempdir().unwrap();
    // model.obj cannot be replaced: a folder of that name holds a file.
    std::fs::create_dir(dir.path().join("model.obj")).unwrap();
    std::fs::write(dir.path().join("model.obj").join("keep"), b"x").unwrap();
    let err = export_all(&m, dir.path()).unwrap_err().to_string();
    assert!(err.contains("model.obj"), "{err}");
    let mut names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["model.glb", "model.json", "model.mtl", "model.obj"]);
    assert!(gltf::Gltf::from_slice(&std::fs::read(dir.path().join("model.glb")).unwrap()).is_ok());
}

/// Leaves the cluttered room's model.glb where `.ci/run` hands it to the Khronos validator
/// (`tests/gltf_validate.cjs`): target/tmp/export_sample/model.glb.
#[test]
fn writes_a_sample_glb_for_the_validator() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("export_sample");
    std::fs::create_dir_all(&dir).unwrap();
    export_all(&model("cluttered"), &dir).unwrap();
    assert!(dir.join("model.glb").is_file());
}
