//! Text tables of `Metrics`: the full table `topogs eval` prints, and one-line rows in the
//! layout of the paper's Table 1 (geometry, planar, segmentation) and Table 2 (topology
//! F-scores) for `bench` to stack under their headers. Formatting only; no metric is computed
//! here.

use std::fmt::Write;

use super::{EvalTimings, Metrics};

/// The readable summary `topogs eval` prints.
pub fn summary(m: &Metrics) -> String {
    let mut s = String::new();
    let p = &m.params;
    let _ = writeln!(
        s,
        "points: {} predicted, {} ground truth (seed {}, clipped at {} m)",
        m.pred_points, m.gt_points, p.seed, p.max_dist
    );
    let _ = writeln!(s, "geometry");
    let _ = writeln!(
        s,
        "  chamfer      {:>8.2} cm   (accuracy {:.2}, completeness {:.2})",
        m.chamfer_cm, m.accuracy_cm, m.completeness_cm
    );
    let _ = writeln!(
        s,
        "  f-score      {:>8.2} %    (precision {:.2}, recall {:.2}; at {} cm)",
        m.fscore_pct,
        m.precision_pct,
        m.recall_pct,
        p.fscore_threshold * 100.0
    );
    let _ = writeln!(
        s,
        "planar (top {} GT planes, {} scored)",
        p.top_planes,
        m.planar_matches.len()
    );
    let _ = writeln!(s, "  fidelity     {:>8.2} cm", m.planar_fidelity_cm);
    let _ = writeln!(s, "  accuracy     {:>8.2} cm", m.planar_accuracy_cm);
    let _ = writeln!(s, "  chamfer      {:>8.2} cm", m.planar_chamfer_cm);
    let _ = writeln!(s, "segmentation");
    let _ = writeln!(s, "  VOI          {:>8.3}", m.voi);
    let _ = writeln!(s, "  RI           {:>8.3}", m.ri);
    let _ = writeln!(s, "  SC           {:>8.3}", m.sc);
    let _ = writeln!(s, "topology       vertex F        edge F          plane F");
    for (t, ts) in &m.topology {
        let cell =
            |f: f64, c: &super::MatchCounts| format!("{f:.3} ({}/{}/{})", c.matched, c.pred, c.gt);
        let _ = writeln!(
            s,
            "  {:<5} m      {:<15} {:<15} {}",
            t,
            cell(ts.vertex_f, &ts.vertices),
            cell(ts.edge_f, &ts.edges),
            cell(ts.plane_f, &ts.planes)
        );
    }
    let _ = writeln!(s, "  (matched/predicted/ground truth)");
    s
}

/// One line of seconds per evaluation part.
pub fn timings(t: &EvalTimings) -> String {
    format!(
        "sampling {:.2} s, geometry {:.2} s, planar {:.2} s, segmentation {:.2} s, topology {:.2} s, total {:.2} s",
        t.sampling, t.geometry, t.planar, t.segmentation, t.topology, t.total
    )
}

/// Header of the paper's Table 1.
pub fn table1_header() -> String {
    format!(
        "{:<20} {:>7} {:>8} {:>9} {:>7} {:>7} {:>7} {:>7} {:>7}",
        "Method", "CD", "F-score", "Fidelity", "Acc", "CD", "VOI", "RI", "SC"
    )
}

/// One row of Table 1: geometry CD (cm) and F-score (%), planar fidelity, accuracy and CD
/// (cm), segmentation VOI, RI, SC.
pub fn table1_row(label: &str, m: &Metrics) -> String {
    table1_row_of(label, &table1_values(m))
}

/// Table 1's numbers of one row, in its columns' order.
pub fn table1_values(m: &Metrics) -> Vec<f64> {
    vec![
        m.chamfer_cm,
        m.fscore_pct,
        m.planar_fidelity_cm,
        m.planar_accuracy_cm,
        m.planar_chamfer_cm,
        m.voi,
        m.ri,
        m.sc,
    ]
}

/// A Table 1 row of any eight numbers in its columns' order (a mean over scenes, say).
pub fn table1_row_of(label: &str, v: &[f64]) -> String {
    // Width and decimals of each column, as the header spaces them.
    const FORMAT: [(usize, usize); 8] = [
        (7, 2),
        (8, 2),
        (9, 2),
        (7, 2),
        (7, 2),
        (7, 3),
        (7, 3),
        (7, 3),
    ];
    let mut s = format!("{label:<20}");
    for (x, &(w, d)) in v.iter().zip(&FORMAT) {
        let _ = write!(s, " {x:>w$.d$}");
    }
    s
}

/// Header of Table 3, the ablation's plane errors.
pub fn table3_header() -> String {
    format!(
        "{:<20} {:>7} {:>7} {:>8} {:>10}",
        "Method", "planes", "truth", "angle", "offset"
    )
}

/// One row of Table 3: plane counts of prediction and truth, the matched planes' mean angle
/// (degrees) and offset where the plane is (cm).
pub fn table3_row(label: &str, m: &Metrics) -> String {
    let e = &m.plane_errors;
    format!(
        "{:<20} {:>7} {:>7} {:>8.2} {:>10.2}",
        label, e.pred_planes, e.gt_planes, e.angle_deg, e.offset_cm
    )
}

/// Header of Table 2: vertex, edge and plane F-scores at each threshold.
pub fn table2_header(m: &Metrics) -> String {
    let mut s = format!("{:<20}", "Method");
    for kind in ["V", "E", "P"] {
        for t in m.topology.keys() {
            let _ = write!(s, " {:>8}", format!("{kind}@{t}"));
        }
    }
    s
}

pub fn table2_row(label: &str, m: &Metrics) -> String {
    table2_row_of(label, &table2_values(m))
}

/// A Table 2 row of numbers in its columns' order (a mean over scenes, say).
pub fn table2_row_of(label: &str, v: &[f64]) -> String {
    let mut s = format!("{label:<20}");
    for f in v {
        let _ = write!(s, " {f:>8.3}");
    }
    s
}

/// Table 2's numbers of one row, in its columns' order: vertex, edge and plane F at each
/// threshold.
pub fn table2_values(m: &Metrics) -> Vec<f64> {
    let picks: [fn(&super::TopologyScores) -> f64; 3] =
        [|t| t.vertex_f, |t| t.edge_f, |t| t.plane_f];
    picks
        .iter()
        .flat_map(|pick| m.topology.values().map(pick))
        .collect()
}
