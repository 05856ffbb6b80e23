//! The menu bar (File, Edit, render mode, overlays, the dollhouse toggle, Assemble) and the
//! status bar (what is open, the model, frame time, the last save's or export's path or its
//! error, the loader's notes). Every File menu item that takes a path goes through `choose`:
//! the system's dialog, or the in-app path window where none opens.

use egui::Color32;

use super::path_entry::{self, Native, PathEntry, PathPurpose, OPEN_WHAT};
use super::splat_view::RenderMode;
use super::{TopoApp, UiAction};

impl TopoApp {
    /// Asks the system dialog for a path; where none can open, says so and opens the in-app
    /// path entry instead, so that the command is never silently lost. Every File menu item
    /// that takes a path comes through here.
    fn choose(&mut self, purpose: PathPurpose, actions: &mut Vec<UiAction>) {
        if !self.native_dialogs {
            self.path_entry = Some(PathEntry::new(purpose));
            return;
        }
        match path_entry::native(purpose) {
            Native::Picked(p) => actions.push(purpose.action(&p.display().to_string())),
            Native::Cancelled => {}
            Native::Unavailable => {
                self.error = Some(
                    "the system's file dialog could not open (no desktop portal or zenity): \
                     type the path instead"
                        .into(),
                );
                self.path_entry = Some(PathEntry::new(purpose));
            }
        }
    }

    pub(super) fn menu(&mut self, ui: &mut egui::Ui, actions: &mut Vec<UiAction>) {
        egui::MenuBar::new().ui(ui, |ui| {
            ui.menu_button("File", |ui| {
                if ui
                    .button("Open dataset or project...")
                    .on_hover_text(format!("Open {OPEN_WHAT}"))
                    .clicked()
                {
                    ui.close();
                    self.choose(PathPurpose::Open, actions);
                }
                if ui
                    .button("Open path...")
                    .on_hover_text("Type the path of a dataset or project folder instead")
                    .clicked()
                {
                    ui.close();
                    self.path_entry = Some(PathEntry::new(PathPurpose::Open));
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
                    ui.close();
                    self.choose(PathPurpose::SaveProject, actions);
                }
                let has_model = self.doc.as_ref().is_some_and(|d| d.model.is_some());
                if ui
                    .add_enabled(
                        has_model,
                        egui::Button::new("Export model (glb, obj, json)..."),
                    )
                    .clicked()
                {
                    ui.close();
                    self.choose(PathPurpose::ExportModel, actions);
                }
                if ui
                    .add_enabled(
                        self.scene.is_some(),
                        egui::Button::new("Export Gaussians (ply)..."),
                    )
                    .clicked()
                {
                    ui.close();
                    self.choose(PathPurpose::ExportPly, actions);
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
            ui.toggle_value(&mut self.view.dollhouse, "Dollhouse")
                .on_hover_text(
                    "Hide the planes whose back faces the camera, to see into the room from \
                     outside",
                );
            if ui
                .add_enabled(self.doc.is_some(), egui::Button::new("Fit view"))
                .on_hover_text("Turn about and frame what the views see (F)")
                .clicked()
            {
                actions.push(UiAction::FitView);
            }
            ui.separator();
            let busy = self.loading.is_some() || self.assembly_waits || self.doc.is_none();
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
            if self.assembly_waits {
                ui.spinner();
                ui.label("Re-observing the trained model for Assemble");
            } else if let Some(l) = &self.loading {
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
            if let Some(w) = &self.writing {
                ui.separator();
                ui.spinner();
                ui.label(format!(
                    "{} {:.0} s",
                    w.label(),
                    w.started.elapsed().as_secs_f64()
                ));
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
            } else if let Some(n) = &self.notice {
                ui.separator();
                ui.colored_label(Color32::from_rgb(130, 220, 140), n);
            }
            // Last, as it may be cut to the width that is left; the whole list on hover.
            if let Some(d) = self.doc.as_ref().filter(|_| self.loading.is_none()) {
                notes(ui, &d.dataset.notes, &d.init.warnings);
            }
        });
    }
}

/// What the loader corrected or assumed (rotations made exact, frames skipped, default
/// intrinsics) and the initialization's warnings: the first in the bar, all on hover.
fn notes(ui: &mut egui::Ui, loader: &[String], init: &[String]) {
    let all: Vec<&String> = loader.iter().chain(init).collect();
    let Some(first) = all.first() else { return };
    ui.separator();
    let more = match all.len() {
        1 => String::new(),
        n => format!(" (+{} more)", n - 1),
    };
    let list = all
        .iter()
        .map(|n| format!("- {n}"))
        .collect::<Vec<_>>()
        .join("\n");
    ui.add(egui::Label::new(format!("note: {first}{more}")).truncate())
        .on_hover_text(list);
}
