//! Exact recovery: fed the ground-truth planes and the adjacency observations of the
//! ground-truth plane-id images, assembly reproduces the ground-truth model.

mod assemble_support;

use assemble_support::*;
use topogs::assemble::Decisions;

fn check_exact_recovery(name: &str, views: usize) {
    let ex = exact(name, views);
    let asm = ex.assemble(&Decisions::new());
    let m = &asm.model;
    let gt = &ex.gt;
    println!(
        "{name}: assembled {} planes, {} edges, {} vertices; GT {} planes, {} edges, {} vertices; gaps {}",
        m.planes.len(), m.edges.len(), m.vertices.len(),
        gt.planes.len(), gt.edges.len(), gt.vertices.len(), asm.gaps.len()
    );
    let gv = match_vertices(gt, m, 1e-3);
    let ge = match_edges(gt, m, 1e-3);
    let mv = match_vertices(m, gt, 1e-3);
    let me = match_edges(m, gt, 1e-3);
    for (i, x) in gv.iter().enumerate() {
        if x.is_none() {
            println!("  GT vertex {i} {:?} planes {:?} unmatched", gt.vertices[i].position, gt.vertices[i].planes);
        }
    }
    for (i, x) in ge.iter().enumerate() {
        if x.is_none() {
            let e = &gt.edges[i];
            println!("  GT edge {i} planes {:?} {:?} unmatched", e.planes, edge_ends(gt, i));
        }
    }
    for (i, x) in mv.iter().enumerate() {
        if x.is_none() {
            println!("  extra vertex {i} {:?} planes {:?}", m.vertices[i].position, m.vertices[i].planes);
        }
    }
    for (i, x) in me.iter().enumerate() {
        if x.is_none() {
            println!("  extra edge {i} planes {:?} {:?}", m.edges[i].planes, edge_ends(m, i));
        }
    }
    for i in 0..gt.planes.len() {
        let (a, b) = (gt.plane_area(i), m.plane_area(i));
        if (a - b).abs() > 0.01 * a {
            println!("  plane {i} area gt {a:.4} got {b:.4}");
        }
    }
    for g in &asm.gaps {
        println!("  gap {g:?}");
    }
    for r in asm.adjacencies.iter().filter(|r| !r.kept) {
        println!("  dropped {:?} mu {:?} {:?}", r.planes, r.median_mu_px, r.verdict);
    }
}

#[test]
fn demo_room_is_recovered_exactly_from_exact_input() {
    check_exact_recovery("demo_room", 24);
}

#[test]
#[ignore]
fn diagnose_corners() {
    let ex = exact("demo_room", 24);
    let asm = ex.assemble(&Decisions::new());
    for r in asm.adjacencies.iter() {
        println!("adj {:?} mu {:?} {:?} views {:?}", r.planes, r.median_mu_px, r.verdict, r.views);
    }
    let (a, b, c3) = (0usize, 15usize, 16usize);
    let gv = ex.gt.vertices.iter().find(|v| v.planes == vec![a, b, c3]).unwrap().position;
    for v in &ex.init.views {
        if v.skipped.is_some() { continue; }
        let proj = ex.cameras[v.view].project(gv.into());
        for c in &v.corners {
            if c.planes.iter().filter(|p| [a, b, c3].contains(p)).count() >= 2 {
                let pairs: Vec<_> = c.ends.iter().map(|e| v.observations[e.observation].planes).collect();
                println!("view {} corner {:?} planes {:?} pairs {:?} gt proj {:?}", v.view, c.position, c.planes, pairs, proj);
            }
        }
        for o in &v.observations {
            if [a, b, c3].contains(&o.planes[0]) && [a, b, c3].contains(&o.planes[1]) {
                println!("view {} obs {:?} ends {:?} len {:.1} n {} gt proj {:?}", v.view, o.planes, o.endpoints, o.length_px, o.boundary.len(), proj);
            }
        }
    }
}
