//! Assembly on the initial planes of demo_room from the noisy priors (`init::run`): the model
//! is well formed (every edge on the intersection line of its planes, every vertex on its
//! planes), and its counts against ground truth are printed (vertices matched within 5 and 10
//! cm, edges whose both ends match within 10 cm). Accuracy is the evaluation issue's business;
//! these numbers go into the notes.

use glam::DVec3;
use topogs::assemble::{assemble, AssembleParams, Decisions};
use topogs::init::{self, InitParams};
use topogs::model::geometry::Plane;
use topogs::scene::synthetic::{generate, SceneSpec};

#[test]
fn initial_planes_of_demo_room_assemble_into_a_well_formed_model() {
    let spec = SceneSpec::builtin("demo_room").unwrap();
    let ds = generate(&spec).unwrap();
    let gt = ds.gt.as_ref().unwrap().model.clone();
    let r = init::run(&ds, &InitParams::default(), &|_| {}).unwrap();
    let planes: Vec<Plane> = r.plane_params();
    let cameras: Vec<_> = ds.views.iter().map(|v| v.camera).collect();
    let asm = assemble(
        &planes,
        &r,
        &cameras,
        &Decisions::new(),
        &AssembleParams::default(),
    )
    .unwrap();
    let m = &asm.model;
    m.validate().unwrap();
    for e in &m.edges {
        let line = planes[e.planes[0]].meet(&planes[e.planes[1]]).unwrap();
        for v in e.vertices {
            let x = DVec3::from(m.vertices[v].position);
            assert!(
                line.distance(x) < 0.01,
                "edge {} end {v} off its line",
                e.id
            );
        }
    }
    let near = |tol: f64| {
        gt.vertices
            .iter()
            .filter(|g| {
                m.vertices
                    .iter()
                    .any(|v| DVec3::from(v.position).distance(DVec3::from(g.position)) < tol)
            })
            .count()
    };
    let ends = |mm: &topogs::model::StructuredModel, e: usize| {
        mm.edges[e]
            .vertices
            .map(|v| DVec3::from(mm.vertices[v].position))
    };
    let edges_matched = (0..gt.edges.len())
        .filter(|&g| {
            let [a, b] = ends(&gt, g);
            (0..m.edges.len()).any(|k| {
                let [c, d] = ends(m, k);
                (a.distance(c) < 0.1 && b.distance(d) < 0.1)
                    || (a.distance(d) < 0.1 && b.distance(c) < 0.1)
            })
        })
        .count();
    let kept = asm.adjacencies.iter().filter(|a| a.kept).count();
    let mus: Vec<f64> = asm
        .adjacencies
        .iter()
        .filter_map(|a| a.median_mu_px)
        .collect();
    println!(
        "demo_room from init::run (noisy priors): {} planes ({} with polygons), {} edges, {} \
         vertices, {} gaps; GT {} planes, {} edges, {} vertices; GT vertices matched within 5 cm \
         {}, within 10 cm {}; GT edges matched (both ends within 10 cm) {}; adjacencies {} \
         observed, {kept} kept, median mu range {:.2}..{:.2} px",
        m.planes.len(),
        (0..m.planes.len())
            .filter(|&i| m.plane_area(i) > 0.0)
            .count(),
        m.edges.len(),
        m.vertices.len(),
        asm.gaps.len(),
        gt.planes.len(),
        gt.edges.len(),
        gt.vertices.len(),
        near(0.05),
        near(0.10),
        edges_matched,
        asm.adjacencies.len(),
        mus.iter().copied().fold(f64::INFINITY, f64::min),
        mus.iter().copied().fold(0.0, f64::max),
    );
    assert!(!m.edges.is_empty());
}
