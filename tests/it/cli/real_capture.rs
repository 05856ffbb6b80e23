//! The pipeline on a real capture: five SUN3D frames of a study room (640x480 Kinect depth,
//! 3DMatch layout, no masks or normals; kept beside the repository in
//! `../shared/data/sun3d_studyroom`). Initialization must explain most of the room with planes
//! and find where they meet, and a short `topogs reconstruct` must report the init quality, the
//! held-out PSNR on all pixels and on the plane pixels, and assemble a model with edges: at
//! least the adjacencies and edges that initialization's own planes assemble into, as the
//! re-observed structure keeps the evidence the views gave initialization.

use std::path::Path;

use topogs::assemble::{self, Decisions};
use topogs::init::{self, InitParams};
use topogs::scene::Dataset;

const SUN3D: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../shared/data/sun3d_studyroom"
);

fn sun3d() -> Dataset {
    assert!(
        Path::new(SUN3D).join("camera-intrinsics.txt").is_file(),
        "the SUN3D study room is missing: expected its five frames in {SUN3D} (the shared data \
         folder beside the repository)"
    );
    Dataset::open(SUN3D).unwrap()
}

#[test]
fn init_on_the_sun3d_room_covers_most_pixels_with_planes_and_finds_adjacencies() {
    let ds = sun3d();
    assert_eq!(ds.views.len(), 5);
    let r = init::run(&ds, &InitParams::default(), &|_| {}).unwrap();
    let q = init::report::quality::measure(&r, &ds);
    // Measured: 86% (84-89%) with a 3.4 cm median depth residual. The rest is clutter (chairs,
    // a plant, the sofa's back) and depth edges.
    assert!(q.median_coverage >= 0.60, "{q}");
    assert!(q.median_residual_m < 0.06, "{q}");
    assert_eq!(q.views.len(), 5, "every view is used: {q}");
    // Walls, floor, table and sofa meet: many adjacencies, a few seen in more than one view.
    assert!(
        r.adjacencies.len() >= 10,
        "{} adjacencies",
        r.adjacencies.len()
    );
    assert!(
        r.adjacencies.iter().any(|a| a.observations.len() > 1),
        "no adjacency is seen twice"
    );
}

#[test]
fn a_short_reconstruct_of_the_sun3d_room_reports_both_psnrs_and_keeps_the_init_structure() {
    // What initialization's planes assemble into, as `bench`'s init row does.
    let mut ds = sun3d();
    let init = init::run(&ds, &InitParams::default(), &|_| {}).unwrap();
    init.apply_poses(&mut ds);
    let cameras: Vec<_> = ds.views.iter().map(|v| v.camera).collect();
    let at_init = assemble::assemble(
        &init.plane_params(),
        &init,
        &cameras,
        &Decisions::new(),
        &Default::default(),
    )
    .unwrap();
    assert!(
        !at_init.model.edges.is_empty(),
        "initialization's model has no edges"
    );
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    // 20 iterations (70 s on two idle cores with lavapipe, 150 s on loaded ones): the held-out
    // view gains about 0.9 dB over the anchored start (14.9 dB with the free Gaussians).
    let stdout = crate::support::stdout_of(
        crate::support::topogs(["reconstruct", SUN3D, "--out"])
            .arg(&out)
            .args(["--iters", "20"]),
    );
    assert!(
        stdout.contains("planes cover"),
        "no init quality line:\n{stdout}"
    );
    assert!(
        stdout.contains("on plane pixels"),
        "no plane-pixel PSNR:\n{stdout}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let coverage = report["init_quality"]["median_coverage"].as_f64().unwrap();
    assert!(coverage >= 0.60, "coverage {coverage}");
    let all = report["psnr_heldout_db"].as_f64().unwrap();
    let plane = report["psnr_heldout_plane_db"].as_f64().unwrap();
    let start = report["metrics"]["before"]["psnr_heldout_db"]
        .as_f64()
        .unwrap();
    assert!(all.is_finite() && plane.is_finite(), "{all} / {plane}");
    assert!(
        all > start + 0.4,
        "held-out PSNR {all} dB from {start} dB at the start"
    );
    let share = report["heldout_plane_share"].as_f64().unwrap();
    assert!(share > 0.5 && share < 1.0, "plane share {share}");
    let model: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("model.json")).unwrap()).unwrap();
    let edges = model["edges"].as_array().unwrap().len();
    assert_eq!(report["model"]["edges"].as_u64().unwrap() as usize, edges);
    // Initialization's kept adjacencies and edges, read through the merges (two duplicates of
    // one wall made one plane have one edge with the floor, not two), against the trained
    // model's: the trained structure must have at least as many of each.
    let state = topogs::assemble::state::AssembleState::load(&out).unwrap();
    let r = state
        .trained
        .as_ref()
        .expect("reconstruct saves the re-observed structure");
    let into = r.merged_into();
    let through = |pairs: Vec<[usize; 2]>| {
        pairs
            .into_iter()
            .map(|[a, b]| (into[a].min(into[b]), into[a].max(into[b])))
            .filter(|(a, b)| a != b)
            .collect::<std::collections::BTreeSet<_>>()
    };
    let init_kept = through(
        at_init
            .adjacencies
            .iter()
            .filter(|a| a.kept)
            .map(|a| a.planes)
            .collect(),
    );
    let init_edges = through(at_init.model.edges.iter().map(|e| e.planes).collect());
    let asm: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("assembly.json")).unwrap()).unwrap();
    let kept = report["model"]["adjacencies_kept"].as_u64().unwrap() as usize;
    assert_eq!(
        kept,
        asm["adjacencies"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|a| a["kept"] == true)
            .count()
    );
    println!(
        "trained: {kept} kept, {edges} edges; init through {} merges: {} kept, {} edges; {}",
        r.merges.len(),
        init_kept.len(),
        init_edges.len(),
        report["reobserved"]
    );
    assert!(
        kept >= init_kept.len() && edges >= init_edges.len(),
        "trained model: {kept} adjacencies kept, {edges} edges; initialization's, through {} \
         merges: {} kept, {} edges ({})",
        r.merges.len(),
        init_kept.len(),
        init_edges.len(),
        report["reobserved"]
    );
}
