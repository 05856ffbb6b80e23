//! The 3D viewport panel: the orbit camera (`orbit`), the splat image from `splat_view` (less
//! the planes facing away in the dollhouse view, `dollhouse`), and overlays drawn with egui's
//! painter on top: camera frusta, the intersection lines of adjacencies (the selected one
//! highlighted) and the assembled model's edges and vertices (those that gap closing inferred
//! dashed and hollow, in blue). The mouse help sits on a strip of its own under the image, so
//! that no overlay line crosses it.

use std::sync::Arc;

use egui::{Color32, Pos2, Rect, Sense, Stroke};
use glam::{DVec2, DVec3};

use super::document::Document;
pub use super::orbit::{world_up, OrbitCamera};
use super::splat_view::{SplatCallback, SplatScene};
use super::ViewState;

/// Renders are capped at this many pixels (`ViewState::max_render_pixels`) unless the app
/// sets another cap; the blit scales to the rect. The window's threaded CPU path renders up
/// to `WINDOW_RENDER_PIXELS` and drops below it by itself while the view moves
/// (`viewport_render`); headless renders stay small for the tests' sake.
pub const MAX_RENDER_PIXELS: f32 = 480.0 * 360.0;
pub const WINDOW_RENDER_PIXELS: f32 = 1280.0 * 800.0;

/// Which overlays the toolbar has switched on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Overlays {
    pub frusta: bool,
    pub lines: bool,
    pub model: bool,
}

impl Default for Overlays {
    fn default() -> Self {
        Overlays {
            frusta: true,
            lines: true,
            model: true,
        }
    }
}

pub fn render_size(rect: Rect, pixels_per_point: f32, max_pixels: f32) -> (u32, u32) {
    let (w, h) = (
        rect.width() * pixels_per_point,
        rect.height() * pixels_per_point,
    );
    let s = (max_pixels / (w * h).max(1.0)).sqrt().min(1.0);
    (
        ((w * s).round() as u32).max(16),
        ((h * s).round() as u32).max(16),
    )
}

pub fn show(
    ui: &mut egui::Ui,
    doc: &Document,
    scene: Option<&Arc<SplatScene>>,
    view: &mut ViewState,
    actions: &mut Vec<super::UiAction>,
) {
    let full = ui.available_rect_before_wrap();
    let strip_height = ui.text_style_height(&egui::TextStyle::Body) + 6.0;
    let rect = Rect::from_min_max(full.min, egui::pos2(full.max.x, full.max.y - strip_height));
    let strip = Rect::from_min_max(egui::pos2(full.min.x, rect.max.y), full.max);
    view.viewport_rect = Some(rect);
    let response = ui.allocate_rect(rect, Sense::click_and_drag());
    if view.orbit.handle_input(&response, ui) {
        view.interacted();
    }
    let ppp = ui.ctx().pixels_per_point();
    let (w, h) = render_size(rect, ppp, view.max_render_pixels);
    let camera = view.orbit.camera(w, h);
    let painter = ui.painter_at(rect);
    if scene.is_none() {
        // With a scene the blit paints every pixel of the rect (over its own background):
        // a fill under it would be shaded for nothing, which on a CPU adapter costs a frame.
        painter.rect_filled(rect, 0.0, Color32::from_rgb(18, 19, 23));
    }
    if let Some(scene) = scene {
        let scene = if view.dollhouse {
            let hidden = super::dollhouse::hidden_planes(doc, camera.center());
            super::dollhouse::filtered(&mut view.dollhouse_cache, scene, hidden)
        } else {
            scene.clone()
        };
        let (lo, hi) = doc.dataset.bounds();
        let far = (hi - lo).length() as f32 + view.orbit.distance as f32;
        let cb = SplatCallback {
            scene,
            camera,
            mode: view.mode,
            depth_range: (0.2, far.max(1.0)),
            render_budget: view.render_budget,
        };
        painter.add(egui_wgpu::Callback::new_paint_callback(rect, cb));
    }
    let to_screen = |p: DVec3| -> Option<Pos2> {
        let (q, z) = camera.project(p)?;
        (z > 0.05).then(|| {
            Pos2::new(
                rect.min.x + (q.x / w as f64) as f32 * rect.width(),
                rect.min.y + (q.y / h as f64) as f32 * rect.height(),
            )
        })
    };
    let segment = |a: DVec3, b: DVec3, stroke: Stroke| {
        if let (Some(p), Some(q)) = (to_screen(a), to_screen(b)) {
            painter.line_segment([p, q], stroke);
        }
    };
    if view.measure.active && response.clicked() {
        let ray = |p: Pos2| {
            let px = DVec2::new(
                ((p.x - rect.min.x) / rect.width() * w as f32) as f64,
                ((p.y - rect.min.y) / rect.height() * h as f32) as f64,
            );
            camera.ray_world(px)
        };
        if let Some(p) = response.interact_pointer_pos() {
            if let Some(pick) = super::measure::pick_at(doc, p, to_screen, ray) {
                actions.push(super::UiAction::MeasurePick(pick));
            }
        }
    }
    if view.overlays.frusta {
        for (i, v) in doc.dataset.views.iter().enumerate() {
            let c = v.camera;
            let k = c.intrinsics;
            let (o, _) = c.ray_world(DVec2::ZERO);
            let corners = [
                (0.0, 0.0),
                (k.width as f64, 0.0),
                (k.width as f64, k.height as f64),
                (0.0, k.height as f64),
            ]
            .map(|(x, y)| {
                let (_, d) = c.ray_world(DVec2::new(x, y));
                o + d * 0.25
            });
            let colour = if i == view.view {
                Color32::from_rgb(255, 210, 60)
            } else {
                Color32::from_gray(150)
            };
            let stroke = Stroke::new(if i == view.view { 2.0 } else { 1.0 }, colour);
            for k in 0..4 {
                segment(o, corners[k], stroke);
                segment(corners[k], corners[(k + 1) % 4], stroke);
            }
        }
    }
    if view.overlays.lines {
        for adj in &doc.init.adjacencies {
            let selected = view.selected == Some(adj.id);
            if let Some((a, b)) = super::lines3d::adjacency_segment(doc, adj) {
                let stroke = if selected {
                    Stroke::new(3.5, Color32::from_rgb(255, 80, 200))
                } else {
                    Stroke::new(1.2, Color32::from_rgba_unmultiplied(90, 220, 255, 200))
                };
                segment(a, b, stroke);
            }
        }
    }
    if view.overlays.model {
        if let Some(m) = &doc.model {
            for e in &m.edges {
                let p = |id: usize| {
                    m.vertex_index(id)
                        .map(|i| DVec3::from(m.vertices[i].position))
                };
                let (Some(a), Some(b)) = (p(e.vertices[0]), p(e.vertices[1])) else {
                    continue;
                };
                if e.inferred {
                    // Dashed: gap closing extended it past what the views observed.
                    if let (Some(p), Some(q)) = (to_screen(a), to_screen(b)) {
                        let stroke = Stroke::new(2.0, Color32::from_rgb(120, 200, 255));
                        painter.add(egui::Shape::dashed_line(&[p, q], stroke, 7.0, 5.0));
                    }
                } else {
                    segment(a, b, Stroke::new(2.0, Color32::from_rgb(255, 255, 255)));
                }
            }
            for v in &m.vertices {
                if let Some(p) = to_screen(DVec3::from(v.position)) {
                    if v.inferred {
                        let stroke = Stroke::new(2.0, Color32::from_rgb(120, 200, 255));
                        painter.circle_stroke(p, 4.5, stroke);
                    } else {
                        painter.circle_filled(p, 3.5, Color32::from_rgb(255, 140, 0));
                    }
                }
            }
        }
    }
    super::measure::draw(&painter, doc, &view.measure, to_screen);
    ui.painter()
        .rect_filled(strip, 0.0, ui.visuals().panel_fill);
    ui.scope_builder(
        egui::UiBuilder::new().max_rect(strip.shrink2(egui::vec2(8.0, 0.0))),
        |ui| {
            ui.horizontal_centered(|ui| {
                ui.label(
                    egui::RichText::new(if view.measure.active {
                        "click: measure   drag: orbit   right-drag: pan   scroll: zoom"
                    } else {
                        "drag: orbit   right-drag: pan   scroll: zoom"
                    })
                    .small()
                    .color(Color32::from_gray(170)),
                );
            });
        },
    );
}
