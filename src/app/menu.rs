//! The menu bar (File, Edit, render mode, overlays, Assemble) and the status bar (what is
//! open, the model, frame time, errors).

use egui::Color32;

use super::splat_view::RenderMode;
use super::{TopoApp, UiAction};

impl TopoApp {
    pub(super) fn menu(&mut self, ui: &mut egui::Ui, actions: &mut Vec<UiAction>) {
        egui::MenuBar::new().ui(ui, |ui| {
            ui.menu_button("File", |ui| {
                if ui.button("Open dataset folder...").clicked() {
                    if let Some(p) = rfd::FileDialog::new().pick_folder() {
                        actions.push(UiAction::Open(p.display().to_string()));
                    }
                    ui.close();
                }
                if ui.button("Open demo room").clicked() {
                    actions.push(UiAction::Open("demo".into()));
                    ui.close();
                }
                ui.separator();
                if ui
                    .add_enabled(self.doc.is_some(), egui::Button::new("Save project..."))
                    .clicked()
                {
                    if let Some(p) = rfd::FileDialog::new()
                        .set_title("Save project into folder")
                        .pick_folder()
                    {
                        actions.push(UiAction::SaveProject(p));
                    }
                    ui.close();
                }
                let has_model = self.doc.as_ref().is_some_and(|d| d.model.is_some());
                if ui
                    .add_enabled(
                        has_model,
                        egui::Button::new("Export model (glb, obj, json)..."),
                    )
                    .clicked()
                {
                    if let Some(p) = rfd::FileDialog::new()
                        .set_title("Export the model into folder")
                        .pick_folder()
                    {
                        actions.push(UiAction::ExportModel(p));
                    }
                    ui.close();
                }
                if ui
                    .add_enabled(
                        self.scene.is_some(),
                        egui::Button::new("Export Gaussians (ply)..."),
                    )
                    .clicked()
                {
                    if let Some(p) = rfd::FileDialog::new()
                        .set_file_name("gaussians.ply")
                        .save_file()
                    {
                        actions.push(UiAction::ExportPly(p));
                    }
                    ui.close();
                }
            });
            ui.menu_button("Edit", |ui| {
                let (u, r) = self
                    .doc
                    .as_ref()
                    .map_or((false, false), |d| (d.can_undo(), d.can_redo()));
                if ui
                    .add_enabled(u, egui::Button::new("Undo").shortcut_text("Ctrl+Z"))
                    .clicked()
                {
                    actions.push(UiAction::Undo);
                }
                if ui
                    .add_enabled(r, egui::Button::new("Redo").shortcut_text("Ctrl+Shift+Z"))
                    .clicked()
                {
                    actions.push(UiAction::Redo);
                }
            });
            ui.separator();
            ui.label("Render");
            for m in RenderMode::ALL {
                ui.selectable_value(&mut self.view.mode, m, m.label());
            }
            ui.separator();
            ui.toggle_value(&mut self.view.overlays.frusta, "Cameras");
            ui.toggle_value(&mut self.view.overlays.lines, "Lines");
            ui.toggle_value(&mut self.view.overlays.model, "Model");
            ui.separator();
            let busy = self.loading.is_some() || self.doc.is_none();
            if ui
                .add_enabled(!busy, egui::Button::new("Assemble"))
                .on_hover_text(
                    "Build the connected model from the current planes and your decisions",
                )
                .clicked()
            {
                actions.push(UiAction::Assemble);
            }
        });
    }

    pub(super) fn status(&self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| {
            if let Some(l) = &self.loading {
                ui.spinner();
                ui.label(format!(
                    "{} ({:.0} s)",
                    l.what,
                    l.started.elapsed().as_secs_f64()
                ));
            } else if let Some(d) = &self.doc {
                let init = &d.init;
                ui.label(format!(
                    "{}: {} views, {} planes, {} adjacencies",
                    d.dataset.name,
                    d.dataset.views.len(),
                    init.planes.len(),
                    init.adjacencies.len()
                ));
                if let Some(s) = &self.scene {
                    ui.separator();
                    ui.label(format!("{} Gaussians", s.gaussians.len()));
                }
                if let Some(m) = &d.model {
                    ui.separator();
                    ui.label(format!(
                        "model: {} planes, {} edges, {} vertices{}",
                        m.planes.len(),
                        m.edges.len(),
                        m.vertices.len(),
                        self.assembly_note
                            .as_ref()
                            .map(|n| format!(", {n}"))
                            .unwrap_or_default()
                    ));
                }
            }
            if self.pending_save.is_some() {
                ui.separator();
                ui.spinner();
                ui.label("saving the project (after the trainer's step in flight)");
            }
            if self.view.show_timings {
                let (what, times) = if self.full_frames.max().is_some() {
                    ("frame", &self.full_frames)
                } else {
                    ("UI", &self.frames)
                };
                if let Some(max) = times.max() {
                    ui.separator();
                    ui.label(format!(
                        "{what} {:.0} ms (max over 1 s)",
                        max.as_secs_f64() * 1e3
                    ))
                    .on_hover_text("UI-thread time of the slowest frame of the last second");
                }
            }
            if let Some(e) = &self.error {
                ui.separator();
                ui.colored_label(Color32::from_rgb(255, 110, 110), e);
            }
        });
    }
}
