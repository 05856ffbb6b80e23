//! The 3D viewport panel: an orbit camera (drag to orbit, right- or middle-drag to pan, scroll
//! to zoom, snap to any training camera), the splat image from `splat_view`, and overlays drawn
//! with egui's painter on top: camera frusta, the intersection lines of adjacencies (the
//! selected one highlighted) and the assembled model's edges and vertices.

use std::sync::Arc;

use egui::{Color32, Pos2, Rect, Sense, Stroke};
use glam::{DVec2, DVec3};

use super::document::Document;
use super::splat_view::{RenderMode, SplatCallback, SplatScene};
use super::ViewState;
use crate::scene::{Camera, Intrinsics};

/// Renders are capped at this many pixels so lavapipe keeps up; the blit scales to the rect.
const MAX_RENDER_PIXELS: f32 = 480.0 * 360.0;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrbitCamera {
    pub target: DVec3,
    pub yaw: f64,
    pub pitch: f64,
    pub distance: f64,
    pub fov_y_deg: f64,
}

impl OrbitCamera {
    /// Looks at the middle of a bounding box from outside and above it.
    pub fn framing(lo: DVec3, hi: DVec3) -> Self {
        let size = (hi - lo).length().max(1.0);
        OrbitCamera {
            target: (lo + hi) * 0.5,
            yaw: -2.2,
            pitch: 0.75,
            distance: 0.9 * size,
            fov_y_deg: 55.0,
        }
    }

    pub fn eye(&self) -> DVec3 {
        let dir = DVec3::new(
            self.pitch.cos() * self.yaw.cos(),
            self.pitch.cos() * self.yaw.sin(),
            self.pitch.sin(),
        );
        self.target + dir * self.distance
    }

    pub fn camera(&self, width: u32, height: u32) -> Camera {
        let fy = 0.5 * height as f64 / (0.5 * self.fov_y_deg.to_radians()).tan();
        let k = Intrinsics {
            width,
            height,
            fx: fy,
            fy,
            cx: 0.5 * width as f64,
            cy: 0.5 * height as f64,
        };
        Camera::look_at(k, self.eye(), self.target, DVec3::Z)
    }

    /// Places the orbit at a training camera: same eye, looking the same way.
    pub fn snap_to(&mut self, cam: &Camera) {
        let eye = cam.center();
        let forward = cam.rotation.transpose() * DVec3::Z;
        self.distance = 1.5;
        self.target = eye + forward * self.distance;
        let back = -forward;
        self.pitch = back.z.clamp(-0.999, 0.999).asin();
        self.yaw = back.y.atan2(back.x);
        let k = cam.intrinsics;
        self.fov_y_deg = (2.0 * (0.5 * k.height as f64 / k.fy).atan()).to_degrees();
    }

    fn handle_input(&mut self, response: &egui::Response, ui: &egui::Ui) -> bool {
        let mut changed = false;
        if response.dragged_by(egui::PointerButton::Primary) {
            let d = response.drag_delta();
            self.yaw -= d.x as f64 * 0.01;
            self.pitch = (self.pitch + d.y as f64 * 0.01).clamp(-1.5, 1.5);
            changed = true;
        }
        if response.dragged_by(egui::PointerButton::Secondary)
            || response.dragged_by(egui::PointerButton::Middle)
        {
            let d = response.drag_delta();
            let cam = self.camera(100, 100);
            let right = cam.rotation.transpose() * DVec3::X;
            let down = cam.rotation.transpose() * DVec3::Y;
            let scale = self.distance * 0.002;
            self.target += (-right * d.x as f64 - down * d.y as f64) * scale;
            changed = true;
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y);
            if scroll != 0.0 {
                self.distance = (self.distance * (-scroll as f64 * 0.002).exp()).clamp(0.05, 200.0);
                changed = true;
            }
        }
        changed
    }
}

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

pub fn render_size(rect: Rect, pixels_per_point: f32) -> (u32, u32) {
    let (w, h) = (
        rect.width() * pixels_per_point,
        rect.height() * pixels_per_point,
    );
    let s = (MAX_RENDER_PIXELS / (w * h).max(1.0)).sqrt().min(1.0);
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
) {
    let rect = ui.available_rect_before_wrap();
    let response = ui.allocate_rect(rect, Sense::click_and_drag());
    view.orbit.handle_input(&response, ui);
    let ppp = ui.ctx().pixels_per_point();
    let (w, h) = render_size(rect, ppp);
    let camera = view.orbit.camera(w, h);
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 0.0, Color32::from_rgb(18, 19, 23));
    if let Some(scene) = scene {
        let (lo, hi) = doc.dataset.bounds();
        let far = (hi - lo).length() as f32 + view.orbit.distance as f32;
        let cb = SplatCallback {
            scene: scene.clone(),
            camera,
            mode: view.mode,
            depth_range: (0.2, far.max(1.0)),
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
                if let (Some(a), Some(b)) = (p(e.vertices[0]), p(e.vertices[1])) {
                    segment(a, b, Stroke::new(2.0, Color32::from_rgb(255, 255, 255)));
                }
            }
            for v in &m.vertices {
                if let Some(p) = to_screen(DVec3::from(v.position)) {
                    painter.circle_filled(p, 3.5, Color32::from_rgb(255, 140, 0));
                }
            }
        }
    }
    painter.text(
        rect.left_bottom() + egui::vec2(8.0, -8.0),
        egui::Align2::LEFT_BOTTOM,
        "drag: orbit   right-drag: pan   scroll: zoom",
        egui::FontId::proportional(12.0),
        Color32::from_gray(170),
    );
    let _ = RenderMode::ALL;
}
