//! The fuzz suite (issue 16 item 4): every reader of a file we read back, on seeded, bounded
//! mutations of real files written by our own writers. No case may panic, and every refusal
//! must name the file (or, for a folder reader, a path in the folder). Each test prints its
//! tally: `cargo test --release --test fuzz_readers -- --nocapture`; `TOPOGS_FUZZ_CASES=N`
//! runs N cases per reader instead of the default.

use crate::support;
use crate::support::fuzz as fuzz_support;

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

use fuzz_support::{cases, file_name, fuzz, Kind};
use topogs::assemble::state::AssembleState;
use topogs::assemble::{self, Decision, Decisions};
use topogs::init::{self, InitParams, InitResult};
use topogs::model::StructuredModel;
use topogs::project::Project;
use topogs::scene::{colmap, import, priors, scannet, synthetic, tum, Dataset};
use topogs::splat::HostGaussians;

const CASES: usize = 2000;
/// Imports written to disk per importer (the rest are read only).
const WRITES: usize = 100;

fn small_dataset() -> Dataset {
    synthetic::generate(&support::small_spec("demo_room", 2, 32, 24)).unwrap()
}

/// One initialization shared by the readers of files that hold one.
fn scene() -> &'static (Dataset, InitResult) {
    static S: OnceLock<(Dataset, InitResult)> = OnceLock::new();
    S.get_or_init(|| {
        let ds = synthetic::generate(&support::small_spec("demo_room", 2, 64, 48)).unwrap();
        let init = init::run(&ds, &InitParams::default(), &|_| {}).unwrap();
        assert!(init.planes.len() >= 3 && !init.adjacencies.is_empty());
        (ds, init)
    })
}

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

fn in_folder(root: &Path) -> impl Fn(&Path) -> String + '_ {
    move |_| root.display().to_string()
}

#[test]
fn fuzz_depth_png16_and_rgb_png() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("depth.png");
    let v: Vec<u16> = (0..32 * 24)
        .map(|i| [0, 65535, 800, 2500][i % 4] + (i as u16 % 7))
        .collect();
    topogs::io::write_gray16_png(&d, 32, 24, &v).unwrap();
    fuzz(
        "depth PNG",
        cases(CASES),
        &[(d, Kind::Binary)],
        &file_name,
        &mut read_depth_32x24,
    );
    let c = dir.path().join("rgb.png");
    topogs::io::write_rgb8_png(&c, 32, 24, &vec![77; 32 * 24 * 3]).unwrap();
    fuzz(
        "colour PNG",
        cases(CASES),
        &[(c, Kind::Binary)],
        &file_name,
        &mut |p| topogs::io::read_rgb8(p).map(|_| ()).map_err(err),
    );
}

#[test]
fn fuzz_npy_depth_and_normals() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().join("depth.npy");
    let z: Vec<f32> = (0..24 * 32).map(|i| 1.0 + i as f32 * 1e-3).collect();
    topogs::io::write_npy_f32(&d, &[24, 32], &z).unwrap();
    fuzz(
        "depth npy",
        cases(CASES),
        &[(d, Kind::Binary)],
        &file_name,
        &mut read_depth_32x24,
    );
    let n = dir.path().join("normals.npy");
    let v: Vec<f32> = (0..24 * 32).flat_map(|_| [0.0, 0.6, 0.8]).collect();
    topogs::io::write_npy_f32(&n, &[24, 32, 3], &v).unwrap();
    fuzz(
        "normals npy",
        cases(CASES),
        &[(n, Kind::Binary)],
        &file_name,
        &mut |p| {
            let n = priors::read_normals(p, (32, 24)).map_err(err)?;
            for v in n {
                let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                assert!(
                    l == 0.0 || (l - 1.0).abs() < 1e-4,
                    "normals must be unit or zero"
                );
            }
            Ok(())
        },
    );
}

fn gaussians(n: usize) -> HostGaussians {
    HostGaussians {
        means: (0..n).map(|i| [i as f32 * 0.1, 0.5, 1.0]).collect(),
        quats: vec![[1.0, 0.0, 0.0, 0.0]; n],
        log_scales: vec![[-3.0; 3]; n],
        logit_opacities: vec![0.5; n],
        sh: vec![0.25; n * 3 * 4],
        sh_degree: 1,
    }
}

fn ascii_ply(g: &HostGaussians) -> String {
    let mut s = String::from("ply\nformat ascii 1.0\nelement vertex ");
    s += &format!("{}\n", g.means.len());
    let mut names = vec!["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2"];
    let rest: Vec<String> = (0..9).map(|i| format!("f_rest_{i}")).collect();
    names.extend(rest.iter().map(String::as_str));
    names.extend([
        "opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3",
    ]);
    for n in &names {
        s += &format!("property float {n}\n");
    }
    s += "end_header\n";
    for i in 0..g.means.len() {
        let m = g.means[i];
        let vals: Vec<String> = [m[0], m[1], m[2]]
            .into_iter()
            .chain(g.sh[i * 12..i * 12 + 12].iter().copied())
            .chain([g.logit_opacities[i]])
            .chain(g.log_scales[i])
            .chain(g.quats[i])
            .map(|v| v.to_string())
            .collect();
        s += &vals.join(" ");
        s.push('\n');
    }
    s
}

#[test]
fn fuzz_ply_binary_and_ascii() {
    let dir = tempfile::tempdir().unwrap();
    let b = dir.path().join("splats.ply");
    topogs::splat::ply::write_ply(&b, &gaussians(40), &[]).unwrap();
    let a = dir.path().join("ascii.ply");
    fs::write(&a, ascii_ply(&gaussians(40))).unwrap();
    let read = &mut |p: &Path| {
        let g = topogs::splat::ply::read_ply(p).map_err(err)?;
        let h = g.gaussians;
        assert!(
            h.means.iter().flatten().all(|v| v.is_finite()),
            "culled Gaussians are finite"
        );
        Ok(())
    };
    fuzz(
        "PLY binary",
        cases(CASES),
        &[(b, Kind::Binary)],
        &file_name,
        read,
    );
    fuzz(
        "PLY ascii",
        cases(CASES),
        &[(a, Kind::Text)],
        &file_name,
        read,
    );
}

#[test]
fn fuzz_transforms_json_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    small_dataset().save(root).unwrap();
    let targets = [(root.join("transforms.json"), Kind::Json)];
    fuzz(
        "transforms.json",
        cases(CASES),
        &targets,
        &in_folder(root),
        &mut |_| Dataset::load(root).map(|_| ()).map_err(err),
    );
}

#[test]
fn fuzz_colmap_text_and_binary() {
    let ds = small_dataset();
    for binary in [false, true] {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path();
        ds.save(root).unwrap();
        fs::remove_file(root.join("transforms.json")).unwrap();
        let sparse = root.join("sparse/0");
        let (targets, name) = if binary {
            colmap::write_binary(&sparse, &ds).unwrap();
            (
                vec![
                    (sparse.join("cameras.bin"), Kind::Binary),
                    (sparse.join("images.bin"), Kind::Binary),
                ],
                "COLMAP binary",
            )
        } else {
            colmap::write_text(&sparse, &ds).unwrap();
            (
                vec![
                    (sparse.join("cameras.txt"), Kind::Text),
                    (sparse.join("images.txt"), Kind::Text),
                ],
                "COLMAP text",
            )
        };
        // An image line naming a camera that cameras.txt lacks, or an image file that is not
        // there, is reported against the other file: any path in the dataset will do.
        fuzz(name, cases(CASES), &targets, &in_folder(root), &mut |_| {
            Dataset::load(root).map(|_| ()).map_err(err)
        });
    }
}

fn pose_text(x: f64) -> String {
    format!("1 0 0 {x}\n0 1 0 0.5\n0 0 1 1\n0 0 0 1\n")
}

#[test]
fn fuzz_3dmatch_layout() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    fs::write(
        root.join("camera-intrinsics.txt"),
        "10 0 4\n0 10 3\n0 0 1\n",
    )
    .unwrap();
    let mut targets = vec![(root.join("camera-intrinsics.txt"), Kind::Text)];
    for i in 0..2 {
        let stem = format!("frame-{i:06}");
        topogs::io::write_rgb8_png(&root.join(format!("{stem}.color.png")), 8, 6, &[90; 144])
            .unwrap();
        topogs::io::write_gray16_png(&root.join(format!("{stem}.depth.png")), 8, 6, &[1500; 48])
            .unwrap();
        let pose = root.join(format!("{stem}.pose.txt"));
        fs::write(&pose, pose_text(i as f64)).unwrap();
        targets.push((pose, Kind::Text));
    }
    fuzz(
        "3DMatch / 7-Scenes",
        cases(CASES),
        &targets,
        &in_folder(root),
        &mut |_| Dataset::load(root).map(|_| ()).map_err(err),
    );
}

#[test]
fn fuzz_tum_and_scannet_importers() {
    let dir = tempfile::tempdir().unwrap();
    let (src, out) = (dir.path().join("tum"), dir.path().join("out"));
    fs::create_dir_all(src.join("rgb")).unwrap();
    fs::create_dir_all(src.join("depth")).unwrap();
    let (mut rgb, mut depth, mut gt) = (String::new(), String::new(), String::new());
    for (i, t) in ["1.005", "1.105", "1.205"].iter().enumerate() {
        topogs::io::write_rgb8_png(&src.join(format!("rgb/{t}.png")), 8, 6, &[120; 144]).unwrap();
        topogs::io::write_gray16_png(&src.join(format!("depth/{t}.png")), 8, 6, &[5000; 48])
            .unwrap();
        rgb += &format!("{t} rgb/{t}.png\n");
        depth += &format!("{t} depth/{t}.png\n");
        gt += &format!("{t} {i}.0 0.5 1.0 0 0 0 1\n");
    }
    for (name, text) in [
        ("rgb.txt", rgb),
        ("depth.txt", depth),
        ("groundtruth.txt", gt),
    ] {
        fs::write(src.join(name), text).unwrap();
    }
    let targets: Vec<(PathBuf, Kind)> = ["rgb.txt", "depth.txt", "groundtruth.txt"]
        .iter()
        .map(|n| (src.join(n), Kind::Text))
        .collect();
    // The lists are what is mutated; writing the dataset (an fsync per file) is tried on the
    // first cases that parse only, so that the suite's time goes to reading.
    let mut written = 0;
    fuzz(
        "TUM import",
        cases(CASES),
        &targets,
        &in_folder(&src),
        &mut |_| {
            let s = tum::read(&src, &tum::TumOptions::default()).map_err(err)?;
            written += 1;
            if written > WRITES {
                return Ok(());
            }
            import::write(&s, &out, &|| {}).map_err(err)
        },
    );

    let src = dir.path().join("scannet");
    for d in ["color", "depth", "pose", "intrinsic"] {
        fs::create_dir_all(src.join(d)).unwrap();
    }
    let k4 = |f: f64, c: f64| format!("{f} 0 {c} 0\n0 {f} {c} 0\n0 0 1 0\n0 0 0 1\n");
    let mut targets = Vec::new();
    for n in 0..2 {
        image::RgbImage::from_pixel(16, 12, image::Rgb([200, 100, 50]))
            .save(src.join(format!("color/{n}.jpg")))
            .unwrap();
        topogs::io::write_gray16_png(&src.join(format!("depth/{n}.png")), 8, 6, &[1234; 48])
            .unwrap();
        let pose = src.join(format!("pose/{n}.txt"));
        fs::write(&pose, pose_text(n as f64)).unwrap();
        targets.push((pose, Kind::Text));
    }
    for (name, f) in [("intrinsic_color.txt", 20.0), ("intrinsic_depth.txt", 10.0)] {
        let p = src.join("intrinsic").join(name);
        fs::write(&p, k4(f, f / 2.5)).unwrap();
        targets.push((p, Kind::Text));
    }
    let out = dir.path().join("out2");
    let mut written = 0;
    fuzz(
        "ScanNet import",
        cases(CASES),
        &targets,
        &in_folder(&src),
        &mut |_| {
            let s = scannet::read(&src, &import::Selection::default()).map_err(err)?;
            written += 1;
            if written > WRITES {
                return Ok(());
            }
            import::write(&s, &out, &|| {}).map_err(err)
        },
    );
}

#[test]
fn fuzz_init_full_json_then_assemble() {
    let (ds, init) = scene();
    let dir = tempfile::tempdir().unwrap();
    let state = AssembleState {
        init: init.clone(),
        cameras: ds.views.iter().map(|v| v.camera).collect(),
        planes: Some(init.plane_params()),
        trained: None,
    };
    state.save(dir.path()).unwrap();
    let path = dir.path().join(assemble::state::STATE_FILE);
    // Assembly on every file that loads: what a loaded file holds must be safe to index by.
    let mut assembled = 0;
    fuzz(
        "init_full.json",
        cases(CASES),
        &[(path, Kind::Json)],
        &file_name,
        &mut |_| {
            let s = AssembleState::load(dir.path()).map_err(err)?;
            if assembled < 150 {
                assembled += 1;
                let planes = s.planes();
                let r = assemble::assemble(
                    &planes,
                    &s.init,
                    &s.cameras,
                    &Decisions::new(),
                    &Default::default(),
                );
                // A refusal here is fine (e.g. a plane no longer unit), a panic is not.
                drop(r);
            }
            Ok(())
        },
    );
}

fn decisions_for(init: &InitResult) -> Decisions {
    let mut d = Decisions::new();
    for (i, a) in init.adjacencies.iter().enumerate() {
        let choice = if i % 2 == 0 {
            Decision::Reject
        } else {
            Decision::Accept
        };
        d.set(a.planes[0], a.planes[1], choice);
    }
    d
}

#[test]
fn fuzz_decisions_and_model_json() {
    let (ds, init) = scene();
    let dir = tempfile::tempdir().unwrap();
    let dp = dir.path().join("decisions.json");
    decisions_for(init).save(&dp).unwrap();
    let planes = init.plane_params();
    fuzz(
        "decisions.json",
        cases(CASES),
        &[(dp, Kind::Json)],
        &file_name,
        &mut |p| {
            let d = Decisions::load(p).map_err(err)?;
            // Checking against planes indexes by the file's plane ids.
            let _ = d.check(&planes, 10.0);
            Ok(())
        },
    );
    let mp = dir.path().join("model.json");
    let model = &ds.gt.as_ref().expect("synthetic ground truth").model;
    model.save(&mp).unwrap();
    fuzz(
        "model.json",
        cases(CASES),
        &[(mp, Kind::Json)],
        &file_name,
        &mut |p| {
            let m = StructuredModel::load(p).map_err(err)?;
            // Export tessellates every polygon of every plane by the file's numbers.
            let _ = topogs::model::mesh::PlaneMesh::from_model(&m);
            Ok(())
        },
    );
}

fn checkpoint_bytes() -> Vec<u8> {
    let (ds, init) = scene();
    let ctx = topogs::gpu::GpuContext::headless(Default::default())
        .expect("a GPU adapter (lavapipe in CI)");
    let mut config = topogs::train::TrainConfig {
        iters: 1,
        holdout: 0,
        ..Default::default()
    };
    config.anchor.sh_degree = 1;
    let t = topogs::train::Trainer::new(ctx, ds, init, config).unwrap();
    t.checkpoint_bytes().unwrap()
}

#[test]
fn fuzz_checkpoint_and_project() {
    let (_, init) = scene();
    let dir = tempfile::tempdir().unwrap();
    let ck = Arc::new(checkpoint_bytes());
    let cp = dir.path().join("checkpoint.bin");
    fs::write(&cp, ck.as_slice()).unwrap();
    let n = init.planes.len();
    fuzz(
        "checkpoint.bin",
        cases(CASES),
        &[(cp, Kind::Binary)],
        &file_name,
        &mut |p| {
            let b = fs::read(p).map_err(err)?;
            topogs::train::validate_checkpoint(&b, p, n)
                .map(|_| ())
                .map_err(err)
        },
    );

    let project = Project {
        dataset: "demo".into(),
        init: init.clone(),
        decisions: decisions_for(init),
        model: scene().0.gt.as_ref().map(|g| g.model.clone()),
        trained: Some(topogs::project::TrainedPlanes {
            iteration: 5,
            planes: init.plane_params(),
        }),
        checkpoint: Some(ck),
        measurements: vec![topogs::model::measure::Measurement {
            what: "ceiling height".into(),
            value: 2.6,
            unit: "m".into(),
            points: Vec::new(),
        }],
    };
    let pdir = dir.path().join("project");
    project.save(&pdir).unwrap();
    let manifest: serde_json::Value =
        serde_json::from_slice(&fs::read(pdir.join("project.json")).unwrap()).unwrap();
    let generation = pdir.join(manifest["generation"].as_str().unwrap());
    let mut targets = vec![(pdir.join("project.json"), Kind::Json)];
    for f in [
        "init.json",
        "decisions.json",
        "model.json",
        "trained_planes.json",
    ] {
        targets.push((generation.join(f), Kind::Json));
    }
    targets.push((generation.join("checkpoint.bin"), Kind::Binary));
    // Damaged files (the manifest's checksums catch them) and hand-edited ones (the checksum
    // rewritten to match, so each file's own validation must catch them).
    fuzz(
        "project (damaged)",
        cases(CASES),
        &targets,
        &in_folder(&pdir),
        &mut |_| Project::load(&pdir).map(|_| ()).map_err(err),
    );
    let manifest_path = pdir.join("project.json");
    let original_manifest = fs::read(&manifest_path).unwrap();
    fuzz(
        "project (hand-edited)",
        cases(CASES),
        &targets[1..],
        &in_folder(&pdir),
        &mut |p| {
            let bytes = fs::read(p).map_err(err)?;
            let mut m = manifest.clone();
            let name = file_name(p);
            m["files"][&name]["bytes"] = bytes.len().into();
            m["files"][&name]["fnv64"] = format!("{:016x}", topogs::io::checksum(&bytes)).into();
            fs::write(&manifest_path, serde_json::to_vec(&m).unwrap()).unwrap();
            let r = Project::load(&pdir).map(|_| ()).map_err(err);
            fs::write(&manifest_path, &original_manifest).unwrap();
            r
        },
    );
}

/// The depth reader on a 32x24 file: what it returns is finite and not negative.
fn read_depth_32x24(p: &Path) -> Result<(), String> {
    let z = priors::read_depth(p, (32, 24), 1e-3).map_err(err)?;
    assert!(
        z.iter().all(|v| v.is_finite() && *v >= 0.0),
        "depth must be finite and >= 0"
    );
    Ok(())
}
