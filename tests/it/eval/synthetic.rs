//! Evaluation on the ground truth of generated scenes (the synthetic generator's exact
//! `StructuredModel` and mesh), so the metrics are checked on the models the pipeline meets,
//! not only on the hand-built test room.

use crate::support;
use crate::support::eval as eval_support;

use topogs::eval::{evaluate_ground_truth, EvalParams, Truth};
use topogs::scene::synthetic::generate;
use topogs::scene::GroundTruth;

fn ground_truth(name: &str) -> GroundTruth {
    // Geometry does not depend on the views; two tiny ones keep generation fast.
    let dataset =
        generate(&support::small_spec(name, 2, 64, 48)).expect("built-in scene generates");
    dataset.gt.expect("synthetic scenes carry ground truth")
}

#[test]
fn a_generated_rooms_ground_truth_scores_perfectly_against_itself() {
    for name in ["demo_room", "l_room"] {
        let gt = ground_truth(name);
        let (m, _) =
            evaluate_ground_truth(&gt.model, &gt, Truth::All, &EvalParams::default()).unwrap();
        assert_eq!((m.chamfer_cm, m.fscore_pct), (0.0, 100.0), "{name}");
        assert_eq!((m.voi, m.ri, m.sc), (0.0, 1.0, 1.0), "{name}");
        assert_eq!(m.planar_fidelity_cm, 0.0, "{name}");
        for (t, s) in &m.topology {
            assert_eq!(
                (s.vertex_f, s.edge_f, s.plane_f),
                (1.0, 1.0, 1.0),
                "{name} at {t} m"
            );
            assert_eq!(s.vertices.gt, gt.model.vertices.len());
        }
    }
}

#[test]
fn removing_a_generated_wall_loses_exactly_its_vertices_and_edges() {
    let gt = ground_truth("l_room");
    // The plane with the most vertices: a wall of the L (or the floor), whichever is largest.
    let on = |id: usize| {
        gt.model
            .vertices
            .iter()
            .filter(|v| v.planes.contains(&id))
            .count()
    };
    let plane = gt
        .model
        .planes
        .iter()
        .map(|p| p.id)
        .max_by_key(|&id| on(id))
        .unwrap();
    let pred = eval_support::remove_plane(&gt.model, plane);
    let lost_vertices = gt.model.vertices.len() - pred.vertices.len();
    let lost_edges = gt.model.edges.len() - pred.edges.len();
    assert!(lost_vertices > 0 && lost_edges > 0);
    let (m, _) = evaluate_ground_truth(&pred, &gt, Truth::All, &EvalParams::default()).unwrap();
    for (t, s) in &m.topology {
        assert_eq!(s.vertices.matched, pred.vertices.len(), "vertices at {t} m");
        assert_eq!(s.edges.matched, pred.edges.len(), "edges at {t} m");
        assert_eq!(s.planes.matched, pred.planes.len(), "planes at {t} m");
        assert_eq!(s.vertices.gt - s.vertices.matched, lost_vertices);
        assert_eq!(s.edges.gt - s.edges.matched, lost_edges);
    }
}

#[test]
fn the_eval_command_reads_a_saved_synthetic_dataset() {
    let dataset = generate(&support::small_spec("demo_room", 2, 64, 48)).unwrap();
    let dir = tempfile::tempdir().unwrap();
    dataset.save(dir.path()).unwrap();
    let out = dir.path().join("metrics.json");
    support::succeeds(
        support::topogs(["eval"])
            .arg(dir.path().join("gt/model.json"))
            .arg(dir.path())
            .arg("--out")
            .arg(&out)
            // The whole GT against the whole GT: two tiny views observe only part of it.
            .arg("--all"),
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(json["truth"], "all");
    assert_eq!(json["fscore_pct"], 100.0);
    assert_eq!(json["pred_points"], 200_000);
}
