//! Known answers of the evaluation protocol (issue 7): a model against itself, planes moved a
//! known distance, a plane removed, vertices moved past a threshold, and segmentation scores
//! of a labeling worked out by hand.

use crate::support::eval as eval_support;

use eval_support::{box_room, remove_plane, shift_planes};
use topogs::eval::segmentation::segmentation_scores;
use topogs::eval::{evaluate, EvalError, EvalParams, Metrics};
use topogs::model::mesh::PlaneMesh;
use topogs::model::StructuredModel;

fn score(pred: &StructuredModel, gt: &StructuredModel) -> Metrics {
    evaluate(pred, gt, &PlaneMesh::from_model(gt), &EvalParams::default()).expect("valid models")
}

#[test]
fn a_model_against_itself_scores_perfectly() {
    let gt = box_room();
    let m = score(&gt, &gt);
    assert_eq!(m.pred_points, 200_000);
    assert_eq!(m.gt_points, 200_000);
    assert_eq!(m.chamfer_cm, 0.0);
    assert_eq!(m.fscore_pct, 100.0);
    assert_eq!((m.planar_fidelity_cm, m.planar_accuracy_cm), (0.0, 0.0));
    assert_eq!(m.voi, 0.0);
    assert_eq!(m.ri, 1.0);
    assert_eq!(m.sc, 1.0);
    assert_eq!(
        m.topology.keys().collect::<Vec<_>>(),
        ["0.05", "0.1", "0.2", "0.5"]
    );
    for (t, s) in &m.topology {
        assert_eq!(
            (s.vertex_f, s.edge_f, s.plane_f),
            (1.0, 1.0, 1.0),
            "at {t} m"
        );
        assert_eq!(
            (s.vertices.matched, s.edges.matched, s.planes.matched),
            (16, 24, 11)
        );
    }
}

#[test]
fn planes_moved_3_cm_along_their_normals_give_a_3_cm_chamfer_and_full_fscore() {
    let gt = box_room();
    let m = score(&shift_planes(&gt, 0.03), &gt);
    assert!(
        (m.chamfer_cm - 3.0).abs() <= 0.2,
        "chamfer {} cm",
        m.chamfer_cm
    );
    assert_eq!(m.fscore_pct, 100.0);
    // Every plane is still the best match of its own GT plane, 3 cm away.
    assert!(
        (m.planar_fidelity_cm - 3.0).abs() <= 0.2,
        "fidelity {} cm",
        m.planar_fidelity_cm
    );
    // The shift moves polygons apart by 3 cm: planes pair at 5 cm and up; the vertices, which
    // did not move, pair everywhere.
    for s in m.topology.values() {
        assert_eq!(s.plane_f, 1.0);
        assert_eq!(s.vertex_f, 1.0);
    }
}

#[test]
fn removing_a_plane_loses_exactly_its_vertices_and_edges_in_the_topology_counts() {
    let gt = box_room();
    // Wall x = 0 (plane 0): its 4 corners go, with the 4 edges on it and the 4 edges along x
    // that ended at those corners (the prediction must not name missing vertices).
    let pred = remove_plane(&gt, 0);
    let lost_vertices = gt.vertices.len() - pred.vertices.len();
    let lost_edges = gt.edges.len() - pred.edges.len();
    assert_eq!((lost_vertices, lost_edges), (4, 8), "the edit itself");
    let m = score(&pred, &gt);
    for (t, s) in &m.topology {
        assert_eq!(
            s.vertices.matched,
            gt.vertices.len() - lost_vertices,
            "vertices at {t} m"
        );
        assert_eq!(
            s.edges.matched,
            gt.edges.len() - lost_edges,
            "edges at {t} m"
        );
        assert_eq!(s.planes.matched, gt.planes.len() - 1, "planes at {t} m");
        assert_eq!(
            (s.vertices.pred, s.vertices.gt),
            (pred.vertices.len(), gt.vertices.len())
        );
        let expected_f = 2.0 * (gt.vertices.len() - lost_vertices) as f64
            / (pred.vertices.len() + gt.vertices.len()) as f64;
        assert!((s.vertex_f - expected_f).abs() < 1e-12);
    }
    // The missing wall costs completeness; what remains is right, up to sampling spacing.
    assert!(
        m.completeness_cm > 5.0 * m.accuracy_cm,
        "{} vs {}",
        m.completeness_cm,
        m.accuracy_cm
    );
}

#[test]
fn a_vertex_moved_15_cm_pairs_only_at_the_larger_thresholds() {
    let gt = box_room();
    let mut pred = gt.clone();
    pred.vertices[0].position[2] += 0.15;
    let m = score(&pred, &gt);
    let matched = |t: &str| m.topology[t].vertices.matched;
    assert_eq!(
        [
            matched("0.05"),
            matched("0.1"),
            matched("0.2"),
            matched("0.5")
        ],
        [15, 15, 16, 16]
    );
    // Its three edges move by 15 cm at that end and follow the same pattern.
    let edges = |t: &str| m.topology[t].edges.matched;
    assert_eq!([edges("0.05"), edges("0.1"), edges("0.2")], [21, 21, 24]);
}

#[test]
fn labelings_of_a_worked_example_have_the_hand_computed_voi_ri_and_sc() {
    // Six points, A = [0 0 0 1 1 1], B = [0 0 1 1 2 2]. Contingency (rows A, columns B):
    //   A0: 2 1 0      A sizes 3 3, B sizes 2 2 2, N = 6.
    //   A1: 0 1 2
    // H(A) = 1, H(B) = log2 3, H(A,B) = 2 (1/3) log2 3 + 2 (1/6) log2 6 = log2 3 + 1/3.
    // VOI = 2 H(A,B) - H(A) - H(B) = log2 3 - 1/3.
    // RI: 15 pairs; same in A: 6, same in B: 3, same in both: 2 (the two 2-cells).
    //   Agreeing = 2 + (15 - 6 - 3 + 2) = 10, RI = 10 / 15 = 2/3.
    // SC(A -> B) = (3 * 2/3 + 3 * 2/3) / 6 = 2/3 (each A segment's best IoU is 2/3);
    // SC(B -> A) = (2 * 2/3 + 2 * 1/4 + 2 * 2/3) / 6 = 19/36; SC = (2/3 + 19/36) / 2 = 43/72.
    let s = segmentation_scores(&[0, 0, 0, 1, 1, 1], &[0, 0, 1, 1, 2, 2]);
    assert!(
        (s.voi - (3f64.log2() - 1.0 / 3.0)).abs() < 1e-9,
        "voi {}",
        s.voi
    );
    assert!((s.ri - 2.0 / 3.0).abs() < 1e-9, "ri {}", s.ri);
    assert!((s.sc - 43.0 / 72.0).abs() < 1e-9, "sc {}", s.sc);
}

#[test]
fn a_prediction_naming_a_missing_vertex_is_refused() {
    let gt = box_room();
    let mut pred = gt.clone();
    pred.edges[3].vertices[1] = 999;
    let err = evaluate(
        &pred,
        &gt,
        &PlaneMesh::from_model(&gt),
        &EvalParams::default(),
    )
    .unwrap_err();
    assert!(matches!(err, EvalError::InvalidPrediction(_)));
    assert!(err.to_string().contains("edge 3 names vertex 999"), "{err}");
}

#[test]
fn an_empty_prediction_scores_the_clipped_maximum_and_zero_fscores() {
    let gt = box_room();
    let m = score(&StructuredModel::default(), &gt);
    assert_eq!((m.chamfer_cm, m.fscore_pct), (100.0, 0.0));
    assert_eq!(m.planar_fidelity_cm, 100.0);
    assert!(m
        .topology
        .values()
        .all(|s| s.vertex_f == 0.0 && s.edge_f == 0.0 && s.plane_f == 0.0));
    assert!(m.voi > 0.0 && m.sc < 1.0);
}

/// A model whose bounded planes come after many without a polygon (merged duplicates keep
/// their ids) scores as the same model without them: the unbounded ones are no predicted
/// planes, and the bounded ones still pair by their ids. (Evaluating such a model once
/// indexed past the matching's table: 95 planes of which 27 bounded.)
#[test]
fn planes_without_polygons_ahead_of_the_bounded_ones_are_not_counted_and_do_not_break_matching() {
    let gt = box_room();
    let mut pred = gt.clone();
    let ghosts = 3 * gt.planes.len();
    let shift = |id: usize| id + ghosts;
    let mut planes: Vec<_> = (0..ghosts)
        .map(|k| {
            let mut p = gt.planes[k % gt.planes.len()].clone();
            p.id = k;
            p.polygons.clear();
            p
        })
        .collect();
    planes.extend(gt.planes.iter().cloned().map(|mut p| {
        p.id = shift(p.id);
        p
    }));
    pred.planes = planes;
    for e in &mut pred.edges {
        e.planes = e.planes.map(shift);
    }
    for v in &mut pred.vertices {
        for p in &mut v.planes {
            *p = shift(*p);
        }
    }
    let m = score(&pred, &gt);
    for (t, s) in &m.topology {
        assert_eq!(
            (s.planes.matched, s.planes.pred, s.planes.gt),
            (11, 11, 11),
            "at {t} m"
        );
        assert_eq!(
            (s.vertex_f, s.edge_f, s.plane_f),
            (1.0, 1.0, 1.0),
            "at {t} m"
        );
    }
}
