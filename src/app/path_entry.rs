//! Choosing a folder or file for Open, Save project and the exports: the system's dialog (rfd)
//! where one opens, else a small in-app window with a path field. On Linux, rfd goes through
//! the desktop portal and then zenity; on a machine with neither (a bare X server, a container)
//! or with no display at all, it returns nothing at once, exactly as if the user had cancelled,
//! so a quick "nothing" is read as "no dialog" and the app says so and offers the path field.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use egui::{Key, TextEdit};

use super::UiAction;

/// What the chosen path is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PathPurpose {
    Open,
    SaveProject,
    ExportModel,
    ExportPly,
}

/// The supported dataset layouts, as the File menu and the path entry name them.
pub const OPEN_WHAT: &str = "a dataset folder (nerfstudio transforms.json, COLMAP sparse/0, \
     3DMatch / 7-Scenes frame-*.color/.depth/.pose), a saved project, or a built-in scene's \
     name (demo_room, l_room, cluttered, sensor_room, ...)";

impl PathPurpose {
    fn title(self) -> &'static str {
        match self {
            PathPurpose::Open => "Open path",
            PathPurpose::SaveProject => "Save project into folder",
            PathPurpose::ExportModel => "Export the model into folder",
            PathPurpose::ExportPly => "Export Gaussians to file",
        }
    }

    fn hint(self) -> &'static str {
        match self {
            PathPurpose::Open => OPEN_WHAT,
            PathPurpose::SaveProject => "a folder (created if missing) for project.json",
            PathPurpose::ExportModel => "a folder for model.json, model.glb, model.obj",
            PathPurpose::ExportPly => "a .ply file",
        }
    }

    /// The path field's placeholder.
    fn placeholder(self) -> &'static str {
        match self {
            PathPurpose::Open => "/path/to/folder, or demo_room",
            PathPurpose::ExportPly => "/path/to/gaussians.ply",
            PathPurpose::SaveProject | PathPurpose::ExportModel => "/path/to/folder",
        }
    }

    fn verb(self) -> &'static str {
        match self {
            PathPurpose::Open => "Open",
            PathPurpose::SaveProject => "Save",
            PathPurpose::ExportModel | PathPurpose::ExportPly => "Export",
        }
    }

    pub fn action(self, path: &str) -> UiAction {
        let p = PathBuf::from(path);
        match self {
            PathPurpose::Open => UiAction::Open(path.to_string()),
            PathPurpose::SaveProject => UiAction::SaveProject(p),
            PathPurpose::ExportModel => UiAction::ExportModel(p),
            PathPurpose::ExportPly => UiAction::ExportPly(p),
        }
    }

    /// The system's dialog (blocks until it closes).
    fn dialog(self) -> Option<PathBuf> {
        let d = rfd::FileDialog::new();
        match self {
            PathPurpose::Open => d
                .set_title("Open a dataset or project folder")
                .pick_folder(),
            PathPurpose::SaveProject => d.set_title("Save project into folder").pick_folder(),
            PathPurpose::ExportModel => d.set_title("Export the model into folder").pick_folder(),
            PathPurpose::ExportPly => d.set_file_name("gaussians.ply").save_file(),
        }
    }
}

/// A dialog that came back empty sooner than this never showed: nobody cancels that fast.
const NO_DIALOG_WITHIN: Duration = Duration::from_millis(400);

/// How the system dialog ended.
#[derive(Debug, PartialEq)]
pub enum Native {
    Picked(PathBuf),
    Cancelled,
    /// No dialog could open (no display, no portal, no zenity).
    Unavailable,
}

fn has_display() -> bool {
    if !cfg!(target_os = "linux") {
        return true;
    }
    ["DISPLAY", "WAYLAND_DISPLAY"]
        .iter()
        .any(|v| std::env::var_os(v).is_some_and(|s| !s.is_empty()))
}

/// Runs the system dialog for `purpose`.
pub fn native(purpose: PathPurpose) -> Native {
    if !has_display() {
        return Native::Unavailable;
    }
    let started = Instant::now();
    match purpose.dialog() {
        Some(p) => Native::Picked(p),
        None if started.elapsed() < NO_DIALOG_WITHIN => Native::Unavailable,
        None => Native::Cancelled,
    }
}

/// The in-app path window's state.
#[derive(Clone, Debug)]
pub struct PathEntry {
    pub purpose: PathPurpose,
    pub text: String,
    /// Whether the field has had its first-frame focus (so typing goes there at once).
    focused: bool,
}

impl PathEntry {
    pub fn new(purpose: PathPurpose) -> Self {
        PathEntry {
            purpose,
            text: String::new(),
            focused: false,
        }
    }
}

/// Shows the path window while `entry` is Some; Open (or Enter) pushes the purpose's action
/// and closes it, Cancel (or Escape) closes it.
pub fn show(ctx: &egui::Context, entry: &mut Option<PathEntry>, actions: &mut Vec<UiAction>) {
    let Some(e) = entry else { return };
    let mut close = false;
    egui::Window::new(e.purpose.title())
        .collapsible(false)
        .resizable(false)
        .anchor(egui::Align2::CENTER_CENTER, [0.0, 0.0])
        .show(ctx, |ui| {
            ui.add(egui::Label::new(e.purpose.hint()).wrap());
            let field = ui
                .horizontal(|ui| {
                    let label = ui.label("Path");
                    ui.add(
                        TextEdit::singleline(&mut e.text)
                            .hint_text(e.purpose.placeholder())
                            .desired_width(340.0),
                    )
                    .labelled_by(label.id)
                })
                .inner;
            if !e.focused {
                field.request_focus();
                e.focused = true;
            }
            let path = e.text.trim();
            let enter = field.lost_focus() && ui.input(|i| i.key_pressed(Key::Enter));
            ui.horizontal(|ui| {
                let go = ui
                    .add_enabled(!path.is_empty(), egui::Button::new(e.purpose.verb()))
                    .clicked();
                if (go || enter) && !path.is_empty() {
                    actions.push(e.purpose.action(path));
                    close = true;
                }
                if ui.button("Cancel").clicked() || ui.input(|i| i.key_pressed(Key::Escape)) {
                    close = true;
                }
            });
        });
    if close {
        *entry = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_purpose_maps_the_typed_path_to_its_action() {
        assert_eq!(
            PathPurpose::Open.action("/d/x"),
            UiAction::Open("/d/x".into())
        );
        assert_eq!(
            PathPurpose::ExportPly.action("g.ply"),
            UiAction::ExportPly("g.ply".into())
        );
        assert_eq!(
            PathPurpose::SaveProject.action("p"),
            UiAction::SaveProject("p".into())
        );
    }
}
