//! The view inspector: one input image with its topology overlays: regions coloured by global
//! plane, the 2D adjacency graph (nodes at region centroids, edges coloured by w_ij; accepted
//! solid green, rejected dashed red, auto by weight), and for the selected adjacency its
//! boundary pixels B_ij and the projected intersection line l_ij of the current planes. With
//! "all lines" on, every adjacency's l_ij in the view is drawn too, as the stretch of it that
//! its boundary pixels span (`boundary_segment`), coloured by w_ij with a legend; it reads the
//! current planes each frame, so it moves while training runs. Hovering an edge shows mu,
//! sigma2, w and the views that see it; clicking selects it. With "trained" (once an Assemble
//! after training has re-observed the structure, `observe`) the regions, graph, corners and
//! lines are those of what the trained Gaussians render, with the re-observed planes; a
//! selection is the same plane pair in either. Above the image, "re-observation" lists the
//! merges and what became of initialization's observations in this view that the renders did
//! not make themselves (restored, or dropped and why); "Restore" on a dropped one accepts its
//! pair and assembles again, and the next re-observation keeps it (`FuseParams::keep`).

use egui::{Color32, ColorImage, Pos2, Rect, Sense, Shape, Stroke, TextureHandle, TextureOptions};
use glam::DVec2;

use super::document::{pair, Command, Decision, Document};
use super::topology::{edge_stats, projected_line};
use super::{plane_colour, UiAction, ViewState};
use crate::model::geometry::{pixel_centre_of, LineImage, Plane};
use crate::scene::Camera;

/// Image textures of the shown view, made once per view selection.
pub struct InspectorTextures {
    pub view: usize,
    /// Whether the regions are the re-observed structure's.
    pub trained: bool,
    pub image: TextureHandle,
    /// The image with the regions blended over it: one textured rectangle instead of two,
    /// which on a CPU adapter is a few milliseconds a frame.
    pub with_regions: TextureHandle,
    /// The graph's edges as the last frame drew them (adjacency id, ends in screen points):
    /// where a pointer finds an edge, for the UI tests that hover and click one.
    pub edges: Vec<(usize, Pos2, Pos2)>,
}

fn textures(ctx: &egui::Context, doc: &Document, view: usize, trained: bool) -> InspectorTextures {
    let v = &doc.dataset.views[view];
    let (w, h) = (v.image.width() as usize, v.image.height() as usize);
    let image = ColorImage::from_rgb([w, h], v.image.as_raw());
    let vi = &doc.structure(trained).views[view];
    let mut with_regions = image.clone();
    for (i, &r) in vi.labels.iter().enumerate() {
        if r >= 0 {
            if let (Some(p), Some(px)) =
                (vi.regions[r as usize].plane, with_regions.pixels.get_mut(i))
            {
                // The overlay egui drew before: the plane's colour at alpha 110/255, over.
                let c = plane_colour(p);
                let mix = |over: u8, under: u8| {
                    ((over as u32 * 110 + under as u32 * 145 + 127) / 255) as u8
                };
                *px = Color32::from_rgb(mix(c.r(), px.r()), mix(c.g(), px.g()), mix(c.b(), px.b()));
            }
        }
    }
    InspectorTextures {
        view,
        trained,
        image: ctx.load_texture(format!("view-{view}"), image, TextureOptions::NEAREST),
        with_regions: ctx.load_texture(
            format!("regions-{view}"),
            with_regions,
            TextureOptions::NEAREST,
        ),
        edges: Vec::new(),
    }
}

/// Colour for an edge of weight w in [0, 1]: red (poor fit) to green (good fit).
fn weight_colour(w: f64) -> Color32 {
    let t = w.clamp(0.0, 1.0) as f32;
    Color32::from_rgb(
        (230.0 * (1.0 - t) + 40.0 * t) as u8,
        (60.0 * (1.0 - t) + 210.0 * t) as u8,
        70,
    )
}

/// The part of the image line of planes `a` and `b` that the boundary pixels span: each
/// pixel centre's foot on the line, from the first to the last along it (pixel coordinates).
/// None for parallel planes, a line through the camera centre, or no pixels.
pub fn boundary_segment(
    cam: &Camera,
    a: &Plane,
    b: &Plane,
    boundary: &[[u32; 2]],
) -> Option<(DVec2, DVec2)> {
    let li = LineImage::of_planes(cam, a, b)?;
    let dir = li.direction();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for &q in boundary {
        let t = dir.dot(pixel_centre_of(q));
        lo = lo.min(t);
        hi = hi.max(t);
    }
    // The foot of the origin on the line, then along it.
    let origin = li.foot(DVec2::ZERO);
    let at = |t: f64| origin + dir * t;
    (lo <= hi).then(|| (at(lo), at(hi)))
}

/// The w legend under the image when all lines are drawn: the colour ramp from 0 to 1.
fn weight_legend(ui: &mut egui::Ui) {
    ui.horizontal(|ui| {
        ui.label("l_ij by w: 0");
        let (rect, _) = ui.allocate_exact_size(egui::vec2(120.0, 10.0), Sense::hover());
        let steps = 24;
        for k in 0..steps {
            let x0 = rect.min.x + rect.width() * k as f32 / steps as f32;
            let x1 = rect.min.x + rect.width() * (k + 1) as f32 / steps as f32;
            let cell = Rect::from_min_max(egui::pos2(x0, rect.min.y), egui::pos2(x1, rect.max.y));
            let w = (k as f64 + 0.5) / steps as f64;
            ui.painter().rect_filled(cell, 0.0, weight_colour(w));
        }
        ui.label("1");
    });
}

fn dashed(a: Pos2, b: Pos2, stroke: Stroke) -> Vec<Shape> {
    Shape::dashed_line(&[a, b], stroke, 6.0, 4.0)
}

pub fn show(ui: &mut egui::Ui, doc: &Document, view: &mut ViewState, actions: &mut Vec<UiAction>) {
    if doc.dataset.views.is_empty() {
        ui.label("No views.");
        return;
    }
    ui.horizontal(|ui| {
        let mut v = view.view;
        let names = |i: usize| format!("{} ({i})", doc.dataset.views[i].name);
        egui::ComboBox::from_label("View")
            .selected_text(names(v))
            .show_ui(ui, |ui| {
                for i in 0..doc.dataset.views.len() {
                    ui.selectable_value(&mut v, i, names(i));
                }
            });
        if ui.button("<").clicked() && v > 0 {
            v -= 1;
        }
        if ui.button(">").clicked() && v + 1 < doc.dataset.views.len() {
            v += 1;
        }
        if v != view.view {
            actions.push(UiAction::SelectView(v));
        }
        if ui
            .button("Snap viewport")
            .on_hover_text("Put the 3D viewport at this camera")
            .clicked()
        {
            actions.push(UiAction::SnapToView(view.view));
        }
        ui.checkbox(&mut view.show_regions, "regions");
        ui.checkbox(&mut view.all_lines, "all lines")
            .on_hover_text("Every adjacency's projected line l_ij, where its B_ij lies, by w");
        let can = doc.observed.is_some() && doc.trained.is_some();
        ui.add_enabled(
            can,
            egui::Checkbox::new(&mut view.trained_structure, "trained"),
        )
        .on_hover_text(
            "The structure re-observed from what the trained Gaussians render (made by \
                 Assemble after training), instead of initialization's",
        );
    });
    let trained = view.trained_structure && doc.observed.is_some() && doc.trained.is_some();
    if view
        .inspector
        .as_ref()
        .is_none_or(|t| t.view != view.view || t.trained != trained)
    {
        view.inspector = Some(textures(ui.ctx(), doc, view.view, trained));
    }
    let tex = view.inspector.as_ref().expect("made above");
    let structure = doc.structure(trained);
    let plane_of = |p: usize| match (&doc.observed, trained) {
        (Some(r), true) => r.planes.get(p).copied().unwrap_or_else(|| doc.plane(p)),
        _ => doc.plane(p),
    };
    // Selections are initialization's adjacency ids; the re-observed structure numbers its
    // own, so the two are matched by plane pair.
    let selected_pair = view
        .selected
        .and_then(|s| doc.init.adjacencies.get(s))
        .map(|a| a.planes);
    let is_selected = |planes: [usize; 2]| {
        selected_pair == Some([planes[0].min(planes[1]), planes[0].max(planes[1])])
    };
    if trained {
        reobservation(ui, doc, view.view, actions);
    }
    let vi = &structure.views[view.view];
    let cam = doc.dataset.views[view.view].camera;
    let (w, h) = (cam.intrinsics.width as f32, cam.intrinsics.height as f32);
    let avail = ui.available_size();
    let legend = if view.all_lines {
        ui.spacing().interact_size.y + ui.spacing().item_spacing.y
    } else {
        0.0
    };
    let scale = (avail.x / w)
        .min((avail.y - 4.0 - legend).max(50.0) / h)
        .max(0.2);
    let (response, painter) = ui.allocate_painter(egui::vec2(w * scale, h * scale), Sense::click());
    let rect = response.rect;
    let uv = Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0));
    let shown = if view.show_regions {
        &tex.with_regions
    } else {
        &tex.image
    };
    painter.image(shown.id(), rect, uv, Color32::WHITE);
    let to_screen = |p: DVec2| rect.min + egui::vec2(p.x as f32 * scale, p.y as f32 * scale);
    let centroid = |r: usize| to_screen(DVec2::from(vi.regions[r].centroid));
    // Graph edges first, nodes on top.
    let hover = response.hover_pos();
    let mut hovered: Option<(usize, f32)> = None;
    let mut drawn = Vec::with_capacity(vi.observations.len());
    for obs in &vi.observations {
        let (a, b) = (centroid(obs.regions[0]), centroid(obs.regions[1]));
        drawn.push((obs.adjacency, a, b));
        let planes = (plane_of(obs.planes[0]), plane_of(obs.planes[1]));
        let stats = edge_stats(&cam, &planes.0, &planes.1, obs).unwrap_or_default();
        let decision = doc.decision(pair(obs.planes[0], obs.planes[1]));
        let selected = is_selected(obs.planes);
        let width = if selected { 4.0 } else { 2.0 };
        match decision {
            Decision::Accept => {
                painter.line_segment(
                    [a, b],
                    Stroke::new(width + 1.0, Color32::from_rgb(60, 220, 90)),
                );
            }
            Decision::Reject => painter.extend(dashed(
                a,
                b,
                Stroke::new(width, Color32::from_rgb(240, 60, 60)),
            )),
            Decision::Auto => {
                painter.line_segment([a, b], Stroke::new(width, weight_colour(stats.w)));
            }
        }
        if let Some(hp) = hover {
            let d = egui::emath::Rect::from_two_pos(a, b)
                .expand(6.0)
                .contains(hp)
                .then(|| {
                    let ab = b - a;
                    let t = ((hp - a).dot(ab) / ab.length_sq().max(1e-6)).clamp(0.0, 1.0);
                    (a + ab * t - hp).length()
                });
            if let Some(d) = d.filter(|d| *d < 6.0) {
                if hovered.is_none_or(|(_, best)| d < best) {
                    hovered = Some((obs.adjacency, d));
                }
            }
        }
    }
    for r in vi.regions.iter().filter(|r| r.plane.is_some()) {
        let c = plane_colour(r.plane.unwrap_or(0));
        painter.circle(
            to_screen(DVec2::from(r.centroid)),
            4.0,
            c,
            Stroke::new(1.0, Color32::BLACK),
        );
    }
    for c in &vi.corners {
        painter.circle_stroke(
            to_screen(DVec2::from(c.position)),
            5.0,
            Stroke::new(1.5, Color32::YELLOW),
        );
    }
    if view.all_lines {
        let clipped = painter.with_clip_rect(rect);
        for obs in &vi.observations {
            let planes = (plane_of(obs.planes[0]), plane_of(obs.planes[1]));
            let Some((a, b)) = boundary_segment(&cam, &planes.0, &planes.1, &obs.boundary) else {
                continue;
            };
            let stats = edge_stats(&cam, &planes.0, &planes.1, obs).unwrap_or_default();
            clipped.line_segment(
                [to_screen(a), to_screen(b)],
                Stroke::new(2.5, weight_colour(stats.w)),
            );
        }
    }
    if view.selected.is_some() {
        for obs in vi.observations.iter().filter(|o| is_selected(o.planes)) {
            for q in &obs.boundary {
                let p = to_screen(pixel_centre_of(*q));
                painter.circle_filled(p, (scale * 0.5).max(1.0), Color32::from_rgb(255, 240, 80));
            }
            let planes = (plane_of(obs.planes[0]), plane_of(obs.planes[1]));
            if let Some((p, d)) = projected_line(&cam, &planes.0, &planes.1) {
                let far = (w + h) as f64 * 2.0;
                let (a, b) = (to_screen(p - d * far), to_screen(p + d * far));
                painter
                    .with_clip_rect(rect)
                    .line_segment([a, b], Stroke::new(2.0, Color32::from_rgb(255, 80, 200)));
            }
        }
    }
    if let Some(t) = &mut view.inspector {
        t.edges = drawn;
    }
    if view.all_lines {
        weight_legend(ui);
    }
    if let Some((adj, _)) = hovered {
        let a = &structure.adjacencies[adj];
        let lines: Vec<String> = a
            .observations
            .iter()
            .filter(|r| r.view == view.view)
            .map(|r| {
                let obs = structure.observation(*r);
                let s = edge_stats(&cam, &plane_of(a.planes[0]), &plane_of(a.planes[1]), obs)
                    .unwrap_or_default();
                format!("mu {:.2} px   sigma2 {:.2}   w {:.3}", s.mu, s.sigma2, s.w)
            })
            .collect();
        let views: Vec<String> = a.observations.iter().map(|r| r.view.to_string()).collect();
        response.clone().on_hover_ui_at_pointer(|ui| {
            ui.label(format!("planes {} - {}", a.planes[0], a.planes[1]));
            for l in &lines {
                ui.label(l);
            }
            ui.label(format!("seen in views {}", views.join(", ")));
        });
        if response.clicked() {
            let id = if trained {
                doc.init
                    .adjacencies
                    .iter()
                    .find(|x| x.planes == a.planes)
                    .map(|x| x.id)
            } else {
                Some(adj)
            };
            actions.push(UiAction::Select(id));
        }
    } else if response.clicked() {
        actions.push(UiAction::Select(None));
    }
}

/// The merges and this view's fate of initialization's observations, with "Restore" on the
/// dropped ones.
fn reobservation(ui: &mut egui::Ui, doc: &Document, view: usize, actions: &mut Vec<UiAction>) {
    let Some(r) = &doc.observed else { return };
    // Dropped ones first: they are what a user may want to restore.
    let mut here: Vec<_> = r.evidence.iter().filter(|e| e.view == view).collect();
    here.sort_by_key(|e| e.outcome.kept());
    let dropped = here.iter().filter(|e| !e.outcome.kept()).count();
    let title = format!(
        "re-observation: {} merge{}, {} of initialization's observations here restored, {dropped} \
         dropped",
        r.merges.len(),
        if r.merges.len() == 1 { "" } else { "s" },
        here.len() - dropped
    );
    egui::CollapsingHeader::new(title)
        .id_salt("reobservation")
        .show(ui, |ui| {
            egui::ScrollArea::vertical()
                .max_height(160.0)
                .show(ui, |ui| {
                    for e in &here {
                        ui.horizontal(|ui| {
                            let p = pair(e.init_planes[0], e.init_planes[1]);
                            if !e.outcome.kept()
                                && ui
                                    .button("Restore")
                                    .on_hover_text(
                                        "Accept this adjacency and assemble again: the \
                                         re-observation keeps it whatever the renders show",
                                    )
                                    .clicked()
                            {
                                actions.push(UiAction::Doc(Command::SetDecisions(vec![(
                                    p,
                                    Decision::Accept,
                                )])));
                                actions.push(UiAction::Assemble);
                            }
                            ui.label(e.to_string());
                        });
                    }
                    for m in &r.merges {
                        ui.label(m.to_string());
                    }
                });
        });
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Intrinsics;
    use glam::DVec3;

    #[test]
    fn the_segment_spans_the_boundary_pixels_feet_on_the_line() {
        // Camera at the origin looking down +z (identity rotation); the planes x = 1 and
        // z = 4 meet in the line x = 1, z = 4, whose image is the column u = cx + fx / 4.
        let cam = Camera {
            intrinsics: Intrinsics {
                width: 200,
                height: 100,
                fx: 100.0,
                fy: 100.0,
                cx: 100.0,
                cy: 50.0,
            },
            rotation: glam::DMat3::IDENTITY,
            translation: DVec3::ZERO,
        };
        let a = Plane::new(DVec3::NEG_X, 1.0);
        let b = Plane::new(DVec3::NEG_Z, 4.0);
        // Pixels near the column u = 125, from row 10 to row 60.
        let boundary = [[124, 10], [125, 30], [126, 60]];
        let (p, q) = boundary_segment(&cam, &a, &b, &boundary).expect("a line");
        let (top, bottom) = if p.y < q.y { (p, q) } else { (q, p) };
        assert!((top.x - 125.0).abs() < 1e-9 && (bottom.x - 125.0).abs() < 1e-9);
        assert!((top.y - 10.5).abs() < 1e-9, "{top}");
        assert!((bottom.y - 60.5).abs() < 1e-9, "{bottom}");
        assert!(boundary_segment(&cam, &a, &b, &[]).is_none());
        assert!(boundary_segment(&cam, &a, &a, &boundary).is_none());
    }
}
