//! What the app shows, checked through the real app (kittest, lavapipe): the adjacency table
//! shows whole rows and scrolls to and highlights a selection made in the inspector, the
//! viewport's help has a strip of its own, the dollhouse view opens the room from the default
//! camera, and the inspector draws every adjacency's projected line. Snapshots in
//! tests/snapshots/ (`UPDATE_SNAPSHOTS=1` rewrites them).

use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;
use glam::DVec3;
use topogs::app::screenshot::harness;
use topogs::app::splat_view::RenderMode;
use topogs::app::{plane_colour, viewport, TopoApp};

const SIZE: (f32, f32) = (960.0, 600.0);

/// Screen rects of the table rows' checkboxes ("#id"), by adjacency id.
fn row_rects(h: &Harness<'static, TopoApp>) -> Vec<(usize, egui::Rect)> {
    let n = h.state().document().unwrap().init.adjacencies.len();
    (0..n)
        .filter_map(|id| Some((id, h.query_by_label(&format!("#{id}"))?.rect())))
        .collect()
}

#[test]
fn the_table_shows_whole_rows_and_scrolls_to_a_selection_made_in_the_inspector() {
    let mut h = harness("demo", SIZE);
    let visible = h
        .state_mut()
        .view_state()
        .table
        .visible
        .expect("the table was drawn");
    let rows = row_rects(&h);
    let shown: Vec<_> = rows
        .iter()
        .filter(|(_, r)| r.top() < visible.bottom())
        .collect();
    assert!(shown.len() >= 3, "{} rows in view", shown.len());
    for (id, r) in &shown {
        assert!(
            r.bottom() <= visible.bottom() + 0.5,
            "row #{id} ({r:?}) is cut at the table's bottom ({visible:?})"
        );
    }
    // An adjacency whose row is out of view, chosen by clicking its edge in the inspector.
    let hidden = |adj: usize| {
        rows.iter()
            .any(|(id, r)| *id == adj && r.top() >= visible.bottom())
    };
    let (adj, p) = super::point_on_a_lone_edge(&mut h, hidden)
        .expect("an edge apart from the others whose row is out of view");
    h.hover_at(p);
    h.run_steps(2);
    h.drag_at(p);
    h.step();
    h.drop_at(p);
    h.run_steps(4);
    assert_eq!(h.state_mut().view_state().selected, Some(adj));
    let r = h.get_by_label(&format!("#{adj}")).rect();
    let visible = h.state_mut().view_state().table.visible.unwrap();
    assert!(
        r.top() >= visible.top() - 0.5 && r.bottom() <= visible.bottom() + 0.5,
        "the selected row #{adj} ({r:?}) was not scrolled into view ({visible:?})"
    );
    // Highlighted: the row's background, right of the checkbox, is not the panel's.
    let img = h.render().expect("wgpu render");
    let ppp = h.ctx.pixels_per_point();
    let x = ((r.right() + 4.0) * ppp) as u32;
    let y = (r.center().y * ppp) as u32;
    let row_px = *img.get_pixel(x, y);
    let panel = h.ctx.global_style().visuals.panel_fill;
    let diff: i32 = (0..3)
        .map(|c| (row_px[c] as i32 - panel[c] as i32).abs())
        .sum();
    assert!(diff > 20, "row colour {row_px:?} is the panel's {panel:?}");
    h.snapshot("table_selected_row");
}

#[test]
fn the_viewport_help_sits_on_its_own_strip_under_the_splats() {
    let mut h = harness("demo", SIZE);
    let splats = h.state_mut().view_state().viewport_rect.expect("drawn");
    let help = h.get_by_label_contains("drag: orbit").rect();
    assert!(
        !help.intersects(splats) && help.top() >= splats.bottom() - 0.5,
        "the help ({help:?}) overlaps the splats and lines ({splats:?})"
    );
}

/// The plane whose colour (in the plane-id mode) is nearest `px`.
fn nearest_plane(px: image::Rgba<u8>, planes: usize) -> usize {
    (0..planes)
        .min_by_key(|&p| {
            let c = plane_colour(p);
            (0..3)
                .map(|k| (px[k] as i32 - c[k] as i32).pow(2))
                .sum::<i32>()
        })
        .unwrap_or(0)
}

#[test]
fn the_dollhouse_opens_the_room_from_the_default_camera() {
    let mut h = harness("demo", (800.0, 500.0));
    let (ceiling, floor_centre, planes) = {
        let doc = h.state().document().unwrap();
        // The convention the dollhouse relies on: every view sees its planes from the side
        // their normal faces (n . c + d > 0 at the camera centre).
        for p in &doc.init.planes {
            for &v in &p.views {
                let c = doc.dataset.views[v].camera.center();
                let s = p.plane.signed_distance(c);
                assert!(s > 0.0, "plane {} is behind view {v} ({s})", p.id);
            }
        }
        // The ceiling: the plane whose normal points down the most.
        let ceiling = doc
            .init
            .planes
            .iter()
            .min_by(|a, b| a.plane.normal.z.total_cmp(&b.plane.normal.z))
            .unwrap();
        let (lo, hi) = doc.dataset.bounds();
        let mid = (lo + hi) * 0.5;
        // Under the ceiling's middle, halfway down: seen through the ceiling from above.
        (
            ceiling.id,
            DVec3::new(mid.x, mid.y, mid.z),
            doc.init.planes.len(),
        )
    };
    assert!(
        h.state_mut().view_state().dollhouse,
        "the dollhouse is on when the camera starts outside the room"
    );
    h.state_mut().view_state().mode = RenderMode::PlaneId;
    h.state_mut().view_state().overlays = viewport::Overlays {
        frusta: false,
        lines: false,
        model: false,
    };
    // The pixel where the room's middle projects, classified by plane colour.
    let probe = |h: &mut Harness<'static, TopoApp>| {
        h.run_steps(2);
        let img = h.render().expect("wgpu render");
        let ppp = h.ctx.pixels_per_point();
        let v = h.state_mut().view_state();
        let rect = v.viewport_rect.unwrap();
        let (w, hh) = viewport::render_size(rect, ppp, viewport::MAX_RENDER_PIXELS);
        let (q, _) = v
            .orbit
            .camera(w, hh)
            .project(floor_centre)
            .expect("in view");
        let x = (rect.min.x + (q.x / w as f64) as f32 * rect.width()) * ppp;
        let y = (rect.min.y + (q.y / hh as f64) as f32 * rect.height()) * ppp;
        let px = *img.get_pixel(x as u32, y as u32);
        (nearest_plane(px, planes), img)
    };
    h.state_mut().view_state().dollhouse = false;
    let (off, _) = probe(&mut h);
    assert_eq!(
        off, ceiling,
        "without the dollhouse the ceiling hides the middle"
    );
    h.state_mut().view_state().dollhouse = true;
    let (on, _) = probe(&mut h);
    assert_ne!(on, ceiling, "the dollhouse still shows the ceiling there");
    h.state_mut().view_state().mode = RenderMode::Colour;
    h.state_mut().view_state().overlays = Default::default();
    h.run_steps(2);
    h.snapshot("dollhouse_interior");
}

#[test]
fn the_inspector_draws_every_projected_line_with_a_legend() {
    let mut h = harness("demo", (800.0, 500.0));
    assert!(h.query_by_label_contains("l_ij by w").is_none());
    let before = h.render().expect("wgpu render");
    h.get_by_label("all lines").click();
    h.run_steps(3);
    assert!(h.state_mut().view_state().all_lines);
    assert!(
        h.query_by_label_contains("l_ij by w").is_some(),
        "the legend is shown"
    );
    assert_ne!(h.render().expect("wgpu render"), before);
    h.snapshot("inspector_all_lines");
}

/// The bright blob under the ceiling in the demo's first frame (issue 18) is the ceiling's
/// own lit centre: the synthetic room's point light hangs at 0.9 of its height
/// (`scene::synthetic::generate`), so the ceiling right above it saturates; from the default
/// camera outside and above the room it shows through the ceiling's back. Checked here: the
/// brightest viewport pixels are the ceiling's (plane-id mode), and the dollhouse, on by
/// default out there, takes them away.
#[test]
fn the_first_frames_bright_blob_is_the_lit_ceiling_and_the_dollhouse_removes_it() {
    let mut h = harness("demo", (800.0, 500.0));
    let (ceiling, planes) = {
        let doc = h.state().document().unwrap();
        let c = doc
            .init
            .planes
            .iter()
            .min_by(|a, b| a.plane.normal.z.total_cmp(&b.plane.normal.z))
            .unwrap();
        (c.id, doc.init.planes.len())
    };
    h.state_mut().view_state().overlays = viewport::Overlays {
        frusta: false,
        lines: false,
        model: false,
    };
    let render = |h: &mut Harness<'static, TopoApp>, mode: RenderMode, dollhouse: bool| {
        let v = h.state_mut().view_state();
        v.mode = mode;
        v.dollhouse = dollhouse;
        h.run_steps(2);
        let img = h.render().expect("wgpu render");
        let ppp = h.ctx.pixels_per_point();
        let r = h.state_mut().view_state().viewport_rect.unwrap();
        let (x0, y0) = ((r.min.x * ppp) as u32, (r.min.y * ppp) as u32);
        let (x1, y1) = ((r.max.x * ppp) as u32, (r.max.y * ppp) as u32);
        (img, (x0, y0, x1, y1))
    };
    let luma =
        |p: &image::Rgba<u8>| 0.299 * p[0] as f64 + 0.587 * p[1] as f64 + 0.114 * p[2] as f64;
    let (colour, (x0, y0, x1, y1)) = render(&mut h, RenderMode::Colour, false);
    let mut pixels: Vec<(f64, u32, u32)> = (y0..y1)
        .flat_map(|y| (x0..x1).map(move |x| (x, y)))
        .map(|(x, y)| (luma(colour.get_pixel(x, y)), x, y))
        .collect();
    pixels.sort_by(|a, b| b.0.total_cmp(&a.0));
    let brightest = &pixels[..pixels.len() / 500];
    let (ids, _) = render(&mut h, RenderMode::PlaneId, false);
    let on_ceiling = brightest
        .iter()
        .filter(|&&(_, x, y)| nearest_plane(*ids.get_pixel(x, y), planes) == ceiling)
        .count();
    println!(
        "brightest {} pixels (luma >= {:.0}): {on_ceiling} on the ceiling (plane {ceiling})",
        brightest.len(),
        brightest.last().unwrap().0
    );
    assert!(
        on_ceiling * 10 >= brightest.len() * 9,
        "{on_ceiling} of the {} brightest pixels are the ceiling's",
        brightest.len()
    );
    let (open, _) = render(&mut h, RenderMode::Colour, true);
    let mean = |img: &image::RgbaImage| {
        brightest
            .iter()
            .map(|&(_, x, y)| luma(img.get_pixel(x, y)))
            .sum::<f64>()
            / brightest.len() as f64
    };
    let (before, after) = (mean(&colour), mean(&open));
    println!("their mean luma: {before:.0} without the dollhouse, {after:.0} with it");
    assert!(
        after < before - 30.0,
        "the blob stays with the dollhouse on ({before:.0} -> {after:.0})"
    );
}
