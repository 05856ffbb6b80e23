//! The app, rendered headless through kittest's wgpu renderer: clicks, panels, views, the
//! real capture, snapshots in tests/snapshots/.

mod clicks;
mod gaps;
mod measure;
mod real_capture;
mod settings;
mod ui;
mod views;

use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;
use topogs::app::TopoApp;

/// Clicks Assemble and waits for the model, which must come without an error.
fn press_assemble(h: &mut Harness<'static, TopoApp>) {
    h.get_by_label("Assemble").click();
    h.run_steps(2);
    topogs::app::screenshot::wait_idle(h).expect("the app settles");
    assert!(h.state().error().is_none(), "{:?}", h.state().error());
}

/// A point on a graph edge of the inspector's view (an adjacency `keep` accepts) that no
/// other edge comes within 8 points of, so that hovering or clicking it reaches that edge.
fn point_on_a_lone_edge(
    h: &mut Harness<'static, TopoApp>,
    keep: impl Fn(usize) -> bool,
) -> Option<(usize, egui::Pos2)> {
    let edges = h.state_mut().view_state().inspector.as_ref()?.edges.clone();
    let dist = |p: egui::Pos2, a: egui::Pos2, b: egui::Pos2| {
        let ab = b - a;
        let t = ((p - a).dot(ab) / ab.length_sq().max(1e-6)).clamp(0.0, 1.0);
        (a + ab * t - p).length()
    };
    edges
        .iter()
        .filter(|e| keep(e.0))
        .flat_map(|&(adj, a, b)| [0.3, 0.5, 0.7].map(|t| (adj, a + (b - a) * t)))
        .find(|&(adj, p)| {
            edges
                .iter()
                .filter(|e| e.0 != adj)
                .all(|&(_, a, b)| dist(p, a, b) > 8.0)
        })
}
