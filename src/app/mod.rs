//! The desktop app (eframe with the wgpu renderer): a live splatting viewport, the per-view
//! topology inspector, the adjacency table with accept / reject / auto and undo / redo. The
//! document (`document`) is kept apart from the view state (`ViewState`); panels, one file
//! each, read both and return `UiAction`s, which `TopoApp::apply` carries out in one place.
//! Loading a dataset and initializing it run on a worker thread so frames never wait on them.

pub mod adjacency_table;
pub mod document;
mod lines3d;
pub mod screenshot;
pub mod splat_view;
pub mod topology;
pub mod view_inspector;
pub mod viewport;

use std::sync::mpsc::{self, Receiver};
use std::sync::Arc;

use egui::Color32;

use crate::gpu::{GpuContext, GpuOptions};
use crate::init::{self, InitParams};
use crate::scene::Dataset;
use crate::splat::{HostGaussians, SH_C0};
use document::{Command, Document};
use splat_view::{RenderMode, SplatScene, ViewportGpu};
use viewport::{OrbitCamera, Overlays};

/// What panels ask for; applied in `TopoApp::apply`, the only place that changes state.
#[derive(Clone, Debug, PartialEq)]
pub enum UiAction {
    Doc(Command),
    Undo,
    Redo,
    Select(Option<usize>),
    SelectView(usize),
    SnapToView(usize),
    Open(String),
    /// Assemble the model with the current planes and decisions (runs on a worker thread).
    Assemble,
    SaveProject(std::path::PathBuf),
    /// Write model.json, model.glb and model.obj (+ .mtl) into a folder.
    ExportModel(std::path::PathBuf),
    /// Write the Gaussians as a standard 3DGS PLY with a `plane_id` property.
    ExportPly(std::path::PathBuf),
}

/// The state of the view, not of the document: selection, camera, panels.
pub struct ViewState {
    pub view: usize,
    pub selected: Option<usize>,
    pub orbit: OrbitCamera,
    pub mode: RenderMode,
    pub overlays: Overlays,
    pub show_regions: bool,
    pub table: adjacency_table::TableState,
    pub inspector: Option<view_inspector::InspectorTextures>,
}

impl Default for ViewState {
    fn default() -> Self {
        ViewState {
            view: 0,
            selected: None,
            orbit: OrbitCamera::framing(glam::DVec3::ZERO, glam::DVec3::ONE),
            mode: RenderMode::Colour,
            overlays: Overlays::default(),
            show_regions: true,
            table: Default::default(),
            inspector: None,
        }
    }
}

/// A distinct, stable colour per plane id.
pub fn plane_colour(id: usize) -> Color32 {
    let h = (id as f32 * 0.618_034).fract();
    let c = egui::ecolor::Hsva::new(h, 0.65, 0.95, 1.0);
    c.into()
}

struct Loaded {
    doc: Document,
    scene: SplatScene,
}

enum JobResult {
    Loaded(Result<Box<Loaded>, String>),
    Assembled(Result<Box<crate::assemble::Assembly>, String>),
}

/// Work that takes longer than a frame, running on its own thread.
struct Job {
    what: String,
    rx: Receiver<JobResult>,
    started: std::time::Instant,
}

pub struct TopoApp {
    doc: Option<Document>,
    view: ViewState,
    scene: Option<Arc<SplatScene>>,
    loading: Option<Job>,
    error: Option<String>,
    /// What the last assembly reported beyond the model (gaps, warnings), for the status bar.
    assembly_note: Option<String>,
    generation: u64,
}

/// The Gaussians the viewport shows for a document: one flat splat per pixel-grid sample of
/// every planar region, and the same coloured by plane.
fn scene_for(doc: &Document, generation: u64) -> SplatScene {
    let anchored = crate::train::anchored_gaussians(&doc.dataset, &doc.init, &Default::default());
    let gaussians = anchored.gaussians;
    let mut by_plane: HostGaussians = gaussians.clone();
    let k = by_plane.coeffs() * 3;
    for (g, &p) in anchored.plane_ids.iter().enumerate() {
        let c = if p >= 0 {
            plane_colour(p as usize)
        } else {
            Color32::GRAY
        };
        let sh = &mut by_plane.sh[g * k..(g + 1) * k];
        sh.fill(0.0);
        for ch in 0..3 {
            sh[ch] = (c[ch] as f32 / 255.0 - 0.5) / SH_C0;
        }
    }
    let plane_ids = anchored.plane_ids.iter().map(|&p| p as f32).collect();
    SplatScene {
        generation,
        gaussians,
        by_plane,
        plane_ids,
    }
}

/// Opens a saved project (a folder with project.json) or a dataset, which is initialized.
fn load(arg: String, generation: u64) -> Result<Loaded, String> {
    let path = std::path::Path::new(&arg);
    let doc = if crate::project::is_project(path) {
        let p = crate::project::Project::load(path).map_err(|e| e.to_string())?;
        let dataset = Dataset::open(&p.dataset).map_err(|e| e.to_string())?;
        let mut doc = Document::new(dataset, p.init);
        doc.decisions = p.decisions;
        doc.model = p.model;
        doc.source = arg.clone();
        doc
    } else {
        let dataset = Dataset::open(&arg).map_err(|e| e.to_string())?;
        let init =
            init::run(&dataset, &InitParams::default(), &|_| {}).map_err(|e| e.to_string())?;
        let mut doc = Document::new(dataset, init);
        doc.source = if arg == "demo" || !path.exists() {
            arg.clone()
        } else {
            absolute(path)
        };
        doc
    };
    let scene = scene_for(&doc, generation);
    Ok(Loaded { doc, scene })
}

fn absolute(p: &std::path::Path) -> String {
    std::fs::canonicalize(p)
        .unwrap_or_else(|_| p.to_path_buf())
        .display()
        .to_string()
}

/// The current planes of a document in assembly's terms.
pub fn current_planes(doc: &Document) -> Vec<crate::init::PlaneParams> {
    doc.init
        .planes
        .iter()
        .map(|p| crate::init::PlaneParams {
            normal: p.normal,
            d: p.d,
        })
        .collect()
}

/// The wgpu device set-up for the app, the headless screenshot and the UI tests: the same
/// optional features the rasterizer can use, requested only where the adapter has them.
pub fn wgpu_setup() -> egui_wgpu::WgpuSetup {
    let mut setup = egui_wgpu::WgpuSetupCreateNew::without_display_handle();
    // Vulkan, Metal or DX12 only (WGPU_BACKEND still overrides): the GL backend probes EGL and
    // Wayland, which fails noisily on headless machines, and the rasterizer needs compute.
    setup.instance_descriptor.backends =
        wgpu::Backends::from_env().unwrap_or(wgpu::Backends::PRIMARY);
    setup.device_descriptor = Arc::new(|adapter| {
        let (features, limits) = GpuContext::device_request(adapter, GpuOptions::default())
            .unwrap_or((wgpu::Features::empty(), wgpu::Limits::default()));
        wgpu::DeviceDescriptor {
            label: Some("topogs app"),
            required_features: features,
            required_limits: limits,
            ..Default::default()
        }
    });
    egui_wgpu::WgpuSetup::CreateNew(setup)
}

impl TopoApp {
    /// Starts loading `source` (a dataset folder, a scene spec or `demo`) in the background.
    pub fn new(cc: &eframe::CreationContext<'_>, source: &str) -> Self {
        let has_gpu = if let Some(rs) = &cc.wgpu_render_state {
            let ctx = GpuContext::from_device(&rs.adapter, rs.device.clone(), rs.queue.clone());
            rs.renderer
                .write()
                .callback_resources
                .insert(ViewportGpu::new(ctx, rs.target_format));
            true
        } else {
            false
        };
        let mut app = TopoApp {
            doc: None,
            view: ViewState::default(),
            scene: None,
            loading: None,
            error: None,
            assembly_note: None,
            generation: 0,
        };
        if !has_gpu {
            app.error = Some("no wgpu device: the viewport needs the wgpu renderer".into());
        }
        app.open(source.to_string());
        app
    }

    /// Whether loading has finished (successfully or not); the headless tests wait on it.
    pub fn is_idle(&self) -> bool {
        self.loading.is_none()
    }

    pub fn document(&self) -> Option<&Document> {
        self.doc.as_ref()
    }

    pub fn error(&self) -> Option<&str> {
        self.error.as_deref()
    }

    /// Gaussians in the viewport (0 before anything is loaded).
    pub fn gaussian_count(&self) -> usize {
        self.scene.as_ref().map_or(0, |s| s.gaussians.len())
    }

    pub fn view_state(&mut self) -> &mut ViewState {
        &mut self.view
    }

    fn open(&mut self, arg: String) {
        let (tx, rx) = mpsc::channel();
        self.generation += 1;
        let generation = self.generation;
        let what = arg.clone();
        std::thread::spawn(move || {
            let _ = tx.send(JobResult::Loaded(load(arg, generation).map(Box::new)));
        });
        self.loading = Some(Job {
            what: format!("Loading and initializing {what}"),
            rx,
            started: std::time::Instant::now(),
        });
    }

    fn start_assembly(&mut self) {
        let Some(doc) = &self.doc else { return };
        if self.loading.is_some() {
            return;
        }
        let planes = current_planes(doc);
        let init = doc.init.clone();
        let cameras: Vec<crate::scene::Camera> =
            doc.dataset.views.iter().map(|v| v.camera).collect();
        let decisions = doc.decisions.clone();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let r = crate::assemble::assemble(
                &planes,
                &init,
                &cameras,
                &decisions,
                &Default::default(),
            );
            let _ = tx.send(JobResult::Assembled(
                r.map(Box::new).map_err(|e| e.to_string()),
            ));
        });
        self.loading = Some(Job {
            what: "Assembling".into(),
            rx,
            started: std::time::Instant::now(),
        });
    }

    fn save_project(&mut self, dir: &std::path::Path) {
        let Some(doc) = &self.doc else { return };
        let p = crate::project::Project {
            dataset: doc.source.clone(),
            init: doc.init.clone(),
            decisions: doc.decisions.clone(),
            model: doc.model.clone(),
        };
        match p.save(dir) {
            Ok(()) => self.error = None,
            Err(e) => self.error = Some(format!("could not save the project: {e}")),
        }
    }

    fn poll_loading(&mut self) {
        let Some(l) = &self.loading else { return };
        match l.rx.try_recv() {
            Ok(JobResult::Assembled(Ok(a))) => {
                let gaps = a.gaps.len();
                self.assembly_note = Some(format!("{gaps} gaps reported"));
                if let Some(d) = &mut self.doc {
                    d.apply(Command::SetModel(Some(Box::new(a.model))));
                }
                self.error = None;
                self.loading = None;
            }
            Ok(JobResult::Assembled(Err(e))) => {
                self.error = Some(format!("assembly failed: {e}"));
                self.loading = None;
            }
            Ok(JobResult::Loaded(Ok(loaded))) => {
                let loaded = *loaded;
                let (lo, hi) = loaded.doc.dataset.bounds();
                self.view = ViewState {
                    orbit: OrbitCamera::framing(lo, hi),
                    ..ViewState::default()
                };
                self.doc = Some(loaded.doc);
                self.scene = Some(Arc::new(loaded.scene));
                self.error = None;
                self.loading = None;
            }
            // A failed load keeps the previous scene open and says why.
            Ok(JobResult::Loaded(Err(e))) => {
                self.error = Some(format!(
                    "could not open {}: {e}",
                    l.what.trim_start_matches("Loading and initializing ")
                ));
                self.loading = None;
            }
            Err(mpsc::TryRecvError::Empty) => {}
            Err(mpsc::TryRecvError::Disconnected) => {
                self.error = Some(format!("loading {} stopped unexpectedly", l.what));
                self.loading = None;
            }
        }
    }

    pub fn apply(&mut self, action: UiAction) {
        match action {
            UiAction::Doc(cmd) => {
                if let Some(d) = &mut self.doc {
                    d.apply(cmd);
                }
            }
            UiAction::Undo => {
                if let Some(d) = &mut self.doc {
                    d.undo();
                }
            }
            UiAction::Redo => {
                if let Some(d) = &mut self.doc {
                    d.redo();
                }
            }
            UiAction::Select(s) => self.view.selected = s,
            UiAction::SelectView(v) => self.view.view = v,
            UiAction::SnapToView(v) => {
                if let Some(d) = &self.doc {
                    if let Some(view) = d.dataset.views.get(v) {
                        self.view.orbit.snap_to(&view.camera);
                        self.view.view = v;
                    }
                }
            }
            UiAction::Open(path) => self.open(path),
            UiAction::Assemble => self.start_assembly(),
            UiAction::SaveProject(dir) => self.save_project(&dir),
            UiAction::ExportModel(dir) => {
                if let Some(m) = self.doc.as_ref().and_then(|d| d.model.as_ref()) {
                    let r = crate::io::create_dir_all(&dir)
                        .map_err(|e| e.to_string())
                        .and_then(|_| {
                            crate::export::export_all(m, &dir).map_err(|e| e.to_string())
                        });
                    self.error = r.err().map(|e| format!("could not export: {e}"));
                }
            }
            UiAction::ExportPly(path) => {
                if let Some(s) = &self.scene {
                    let r = crate::splat::ply::write_ply(
                        &path,
                        &s.gaussians,
                        &[("plane_id", &s.plane_ids)],
                    );
                    self.error = r.err().map(|e| format!("could not export: {e}"));
                }
            }
        }
    }

    fn menu(&mut self, ui: &mut egui::Ui, actions: &mut Vec<UiAction>) {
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

    fn status(&self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| {
            if let Some(l) = &self.loading {
                ui.spinner();
                ui.label(format!(
                    "Loading and initializing {} ({:.0} s)",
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
            if let Some(e) = &self.error {
                ui.separator();
                ui.colored_label(Color32::from_rgb(255, 110, 110), e);
            }
        });
    }

    /// Draws one frame; shared by the window and the headless screenshot.
    pub fn frame(&mut self, ui: &mut egui::Ui) {
        let ctx = ui.ctx().clone();
        self.poll_loading();
        let mut actions = Vec::new();
        ctx.input(|i| {
            if i.modifiers.command && i.key_pressed(egui::Key::Z) {
                actions.push(if i.modifiers.shift {
                    UiAction::Redo
                } else {
                    UiAction::Undo
                });
            }
            for f in &i.raw.dropped_files {
                actions.push(UiAction::Open(f.path().display().to_string()));
            }
        });
        egui::Panel::top("menu").show(ui, |ui| self.menu(ui, &mut actions));
        egui::Panel::bottom("status").show(ui, |ui| self.status(ui));
        if let Some(doc) = &self.doc {
            egui::Panel::right("inspector")
                .default_size(430.0)
                .resizable(true)
                .show(ui, |ui| {
                    ui.heading("View inspector");
                    let h = ui.available_height();
                    ui.allocate_ui(egui::vec2(ui.available_width(), h * 0.5), |ui| {
                        view_inspector::show(ui, doc, &mut self.view, &mut actions)
                    });
                    ui.separator();
                    ui.heading("Adjacencies");
                    adjacency_table::show(ui, doc, &mut self.view, &mut actions);
                });
            egui::CentralPanel::default().show(ui, |ui| {
                viewport::show(ui, doc, self.scene.as_ref(), &mut self.view);
            });
        } else {
            egui::CentralPanel::default().show(ui, |ui| {
                ui.centered_and_justified(|ui| {
                    if self.loading.is_some() {
                        ui.spinner();
                    } else {
                        ui.label("Open a dataset folder (File > Open) or drop one here.");
                    }
                });
            });
        }
        for a in actions {
            self.apply(a);
        }
        if self.loading.is_some() {
            ctx.request_repaint_after(std::time::Duration::from_millis(100));
        }
    }
}

impl eframe::App for TopoApp {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        self.frame(ui);
    }
}

/// Opens the window on `source` (a dataset folder, a scene spec, a project or `demo`).
pub fn run_window(source: String) -> Result<(), String> {
    let options = eframe::NativeOptions {
        renderer: eframe::Renderer::Wgpu,
        viewport: egui::ViewportBuilder::default()
            .with_inner_size([1400.0, 860.0])
            .with_title("TopoGS Studio"),
        wgpu_options: egui_wgpu::WgpuConfiguration {
            wgpu_setup: wgpu_setup(),
            ..Default::default()
        },
        ..Default::default()
    };
    eframe::run_native(
        "TopoGS Studio",
        options,
        Box::new(move |cc| Ok(Box::new(TopoApp::new(cc, &source)))),
    )
    .map_err(|e| e.to_string())
}
