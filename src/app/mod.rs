//! The desktop app (eframe with the wgpu renderer): a live splatting viewport (with a dollhouse
//! view that hides the planes facing away, `dollhouse`), the per-view topology inspector, the
//! adjacency table with accept / reject / auto and undo / redo, and the live optimization
//! (Start / Pause / Step / Reset in `optimize`, loss curves in `loss_plot`). The document
//! (`document`) is kept apart from the view state (`ViewState`); panels, one file each, read
//! both and return `UiAction`s, which `TopoApp::apply` carries out in one place. Loading,
//! initializing, assembling, saving and exporting run on worker threads (`jobs`) and the
//! optimizer on its own (`training`), so frames never wait on them.

pub mod adjacency_table;
pub mod document;
pub mod dollhouse;
pub mod frame_times;
pub mod gaps_panel;
mod jobs;
mod lines3d;
pub mod loss_plot;
pub mod measure;
mod menu;
pub mod optimize;
pub mod optimize_settings;
pub mod orbit;
pub mod path_entry;
pub mod screenshot;
pub mod splat_view;
pub mod topology;
pub mod training;
pub mod view_inspector;
pub mod viewport;
mod viewport_render;
mod window;

use std::sync::Arc;
use std::time::Instant;

use egui::Color32;

use crate::gpu::GpuContext;
use document::{Command, Document};
use frame_times::FrameTimes;
pub use optimize::{OptimizeAction, RunState, TrainingRun};
use splat_view::{RenderMode, SplatScene, ViewportGpu};
use viewport::{OrbitCamera, Overlays};
pub use window::{build_app, render_viewport_on_thread, run_window, wgpu_setup, WindowOptions};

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
    Optimize(OptimizeAction),
    /// Put the orbit's pivot at the middle of what the views see and frame it.
    FitView,
    /// Open or close the Optimize settings window.
    ShowOptimizeSettings(bool),
    /// Turn the measure tool on or off (off forgets a half-made distance).
    MeasureTool(bool),
    /// A click of the measure tool landed on this point of the model.
    MeasurePick(crate::model::measure::Pick),
    /// The time a viewport render may take before its resolution drops.
    SetRenderBudget(std::time::Duration),
}

/// The state of the view, not of the document: selection, camera, panels.
pub struct ViewState {
    pub view: usize,
    pub selected: Option<usize>,
    pub orbit: OrbitCamera,
    pub mode: RenderMode,
    pub overlays: Overlays,
    pub show_regions: bool,
    /// Every adjacency's projected line in the inspector, not only the selected one's.
    pub all_lines: bool,
    /// The inspector shows the structure re-observed from the trained model (after an
    /// Assemble that followed training), not initialization's.
    pub trained_structure: bool,
    pub table: adjacency_table::TableState,
    pub inspector: Option<view_inspector::InspectorTextures>,
    /// Frame time and iterations/s in the bars (off for snapshots that must not change).
    pub show_timings: bool,
    /// Leave out the splats of planes whose back faces the orbit camera (`dollhouse`).
    pub dollhouse: bool,
    pub dollhouse_cache: Option<dollhouse::DollhouseCache>,
    /// Where the last frame drew the splats (the viewport less its help strip), for the UI
    /// tests.
    pub viewport_rect: Option<egui::Rect>,
    /// The most pixels a viewport render has (`viewport::MAX_RENDER_PIXELS` headless).
    pub max_render_pixels: f32,
    /// Time a threaded CPU render may take before its resolution drops.
    pub render_budget: std::time::Duration,
    /// The Optimize settings window is open.
    pub optimize_settings: bool,
    pub measure: measure::MeasureTool,
    /// The world's up (for wall lengths and the room summary).
    pub up: glam::DVec3,
    /// When the user last moved the view, shared with the trainer thread, which yields to
    /// the viewport for a while after it (`SharingPolicy::train_share`).
    pub interaction: training::Interaction,
}

impl ViewState {
    /// The user moved the view this frame.
    pub fn interacted(&self) {
        self.interaction.mark();
    }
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
            all_lines: false,
            trained_structure: false,
            table: Default::default(),
            inspector: None,
            show_timings: true,
            dollhouse: false,
            dollhouse_cache: None,
            viewport_rect: None,
            max_render_pixels: viewport::MAX_RENDER_PIXELS,
            render_budget: viewport_render::DEFAULT_RENDER_BUDGET,
            optimize_settings: false,
            measure: Default::default(),
            up: glam::DVec3::Z,
            interaction: Default::default(),
        }
    }
}

/// A distinct, stable colour per plane id.
pub fn plane_colour(id: usize) -> Color32 {
    let h = (id as f32 * 0.618_034).fract();
    let c = egui::ecolor::Hsva::new(h, 0.65, 0.95, 1.0);
    c.into()
}

pub struct TopoApp {
    doc: Option<Document>,
    view: ViewState,
    /// What the viewport shows: the document's anchored Gaussians, or the trainer's snapshot.
    scene: Option<Arc<SplatScene>>,
    /// The document's own Gaussians, shown again after Reset.
    base_scene: Option<Arc<SplatScene>>,
    loading: Option<jobs::Job>,
    error: Option<String>,
    /// What the last assembly reported beyond the model (gaps, warnings), for the status bar.
    assembly_note: Option<String>,
    /// The last assembly's gaps and gap-closing candidates, for the Gaps panel.
    assembly_report: gaps_panel::AssemblyReport,
    generation: u64,
    /// The device eframe opened, shared with the trainer thread.
    gpu: Option<GpuContext>,
    /// Wakes the UI when the trainer sends something.
    repaint: Option<egui::Context>,
    training: TrainingRun,
    /// A project save waiting for the trainer's checkpoint.
    pending_save: Option<std::path::PathBuf>,
    /// An Assemble waiting for the trainer thread's re-observed structure.
    assembly_waits: bool,
    /// A save or export running on its own thread (`jobs::Writing`).
    writing: Option<jobs::Writing>,
    /// Start training once the document is open (`topogs gui --train`).
    start_when_loaded: bool,
    /// `topogs gui --orbit`: the viewport turns every frame (a stand-in for a dragging user).
    orbit_each_frame: bool,
    /// Time spent in `frame` (building the UI), and eframe's whole-frame CPU time.
    frames: FrameTimes,
    full_frames: FrameTimes,
    /// `topogs gui --frame-stats`: frame times printed every few seconds.
    frame_log: Option<frame_times::FrameLog>,
    /// The in-app path window (File > Open path..., or where the system dialog cannot open).
    path_entry: Option<path_entry::PathEntry>,
    /// Whether File menu items try the system's dialog before the path window (off: the
    /// path window at once, as the UI tests need on a machine that has a dialog).
    native_dialogs: bool,
    /// What the last save or export wrote, for the status bar (an error replaces it).
    notice: Option<String>,
    /// The window clears to the panels' colour and the panels paint no fill of their own:
    /// on a CPU adapter (lavapipe) filling the whole window costs about 50 ns a pixel, 60 ms
    /// a frame at 1400x860, where clearing it costs a sixth of that. Off headless, where
    /// kittest clears to transparent.
    clear_is_panel_fill: bool,
}

/// The current planes of a document in assembly's terms: the optimizer's once it ran.
pub fn current_planes(doc: &Document) -> Vec<crate::model::geometry::Plane> {
    doc.planes()
}

impl TopoApp {
    /// Starts loading `source` (a dataset folder, a scene spec or `demo`) in the background.
    pub fn new(cc: &eframe::CreationContext<'_>, source: &str) -> Self {
        let gpu = cc.wgpu_render_state.as_ref().map(|rs| {
            let ctx = GpuContext::from_device(&rs.adapter, rs.device.clone(), rs.queue.clone());
            rs.renderer
                .write()
                .callback_resources
                .insert(ViewportGpu::new(ctx.clone(), rs.target_format));
            ctx
        });
        let mut app = TopoApp {
            doc: None,
            view: ViewState::default(),
            scene: None,
            base_scene: None,
            loading: None,
            error: None,
            assembly_note: None,
            assembly_report: Default::default(),
            generation: 0,
            repaint: Some(cc.egui_ctx.clone()),
            gpu,
            training: TrainingRun::default(),
            pending_save: None,
            assembly_waits: false,
            writing: None,
            start_when_loaded: false,
            orbit_each_frame: false,
            frames: FrameTimes::default(),
            full_frames: FrameTimes::default(),
            frame_log: None,
            path_entry: None,
            native_dialogs: true,
            notice: None,
            clear_is_panel_fill: false,
        };
        // The viewport marks moves where the trainer thread looks for them.
        app.view.interaction = app.training.policy.interaction.clone();
        if app.gpu.is_none() {
            app.error = Some("no wgpu device: the viewport needs the wgpu renderer".into());
        }
        app.open(source.to_string());
        app
    }

    /// Whether loading and saving have finished (successfully or not); the headless tests
    /// wait on it.
    pub fn is_idle(&self) -> bool {
        self.loading.is_none()
            && self.pending_save.is_none()
            && self.writing.is_none()
            && !self.assembly_waits
    }

    pub fn document(&self) -> Option<&Document> {
        self.doc.as_ref()
    }

    /// The open document, for tests that set up a state the UI cannot reach quickly (a
    /// re-observation that dropped an observation). Edits here bypass undo.
    pub fn document_mut(&mut self) -> Option<&mut Document> {
        self.doc.as_mut()
    }

    /// The last assembly's gaps and gap-closing candidates (the Gaps panel's rows).
    pub fn assembly_report(&self) -> &gaps_panel::AssemblyReport {
        &self.assembly_report
    }

    pub fn error(&self) -> Option<&str> {
        self.error.as_deref()
    }

    /// File menu items go to the in-app path window at once (`false`) or try the system's
    /// dialog first (`true`, the default).
    pub fn set_native_dialogs(&mut self, on: bool) {
        self.native_dialogs = on;
    }

    /// What the last save or export reported having written (None after an error).
    pub fn notice(&self) -> Option<&str> {
        self.notice.as_deref()
    }

    /// Whether the in-app path window is open.
    pub fn path_entry_open(&self) -> bool {
        self.path_entry.is_some()
    }

    /// Gaussians in the viewport (0 before anything is loaded).
    pub fn gaussian_count(&self) -> usize {
        self.scene.as_ref().map_or(0, |s| s.gaussians.len())
    }

    pub fn view_state(&mut self) -> &mut ViewState {
        &mut self.view
    }

    /// The optimization run as the Optimize panel shows it.
    pub fn training(&self) -> &TrainingRun {
        &self.training
    }

    /// The GPU time slice of trainer threads started from now on (None: whole passes).
    pub fn set_time_slice(&mut self, slice: Option<std::time::Duration>) {
        self.training.policy.time_slice = slice;
    }

    /// The backend of trainer threads started from now on (`TrainConfig::device`).
    pub fn set_training_device(&mut self, device: crate::train::Device) {
        self.training.device = device;
    }

    /// A panel's frame as the window paints it (see `clear_is_panel_fill`).
    fn panel_frame(&self, frame: egui::Frame) -> egui::Frame {
        if self.clear_is_panel_fill {
            frame.fill(Color32::TRANSPARENT)
        } else {
            frame
        }
    }

    /// UI-thread time of the recent frames.
    pub fn frame_times(&self) -> &FrameTimes {
        &self.frames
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
            UiAction::FitView => {
                if let Some((centre, lo, hi)) = self
                    .doc
                    .as_ref()
                    .and_then(|d| orbit::seen_extent(&d.dataset))
                {
                    self.view.orbit.fit(centre, lo, hi);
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
            UiAction::Assemble => self.assemble(),
            UiAction::SaveProject(dir) => self.save_project(&dir),
            UiAction::ExportModel(dir) => self.export_model(dir),
            UiAction::Optimize(a) => self.apply_optimize(a),
            UiAction::ExportPly(path) => self.export_ply(path),
            UiAction::ShowOptimizeSettings(on) => self.view.optimize_settings = on,
            UiAction::MeasureTool(on) => {
                self.view.measure = measure::MeasureTool {
                    active: on,
                    ..Default::default()
                }
            }
            UiAction::MeasurePick(p) => {
                if let (Some(m), Some(d)) = (self.view.measure.pick(p), &mut self.doc) {
                    let mut all = d.measurements.clone();
                    all.push(m);
                    d.apply(Command::SetMeasurements(all));
                }
            }
            UiAction::SetRenderBudget(d) => {
                self.view.render_budget = d.clamp(
                    std::time::Duration::from_millis(1),
                    std::time::Duration::from_secs(1),
                )
            }
        }
    }

    /// Draws one frame; shared by the window and the headless screenshot.
    pub fn frame(&mut self, ui: &mut egui::Ui) {
        let started = Instant::now();
        let ctx = ui.ctx().clone();
        self.poll_loading();
        self.poll_writing();
        self.poll_training();
        // A GPU error outside any scope (validation, out of memory, device loss) would have
        // been wgpu's panic; it is a dialog instead, and the device stays unusable.
        if let Some(e) = self.gpu.as_ref().and_then(|g| g.errors.first()) {
            egui::Window::new("GPU error")
                .collapsible(false)
                .resizable(false)
                .show(&ctx, |ui| {
                    ui.label(e);
                    ui.label("Save the project (File > Save project) and restart the app.");
                });
        }
        let mut actions = Vec::new();
        if self.start_when_loaded && self.doc.is_some() {
            self.start_when_loaded = false;
            actions.push(UiAction::Optimize(OptimizeAction::Start));
        }
        let typing = ctx.egui_wants_keyboard_input();
        ctx.input(|i| {
            if i.modifiers.command && i.key_pressed(egui::Key::Z) {
                actions.push(if i.modifiers.shift {
                    UiAction::Redo
                } else {
                    UiAction::Undo
                });
            }
            if i.key_pressed(egui::Key::F) && i.modifiers.is_none() && !typing {
                actions.push(UiAction::FitView);
            }
            for f in &i.raw.dropped_files {
                actions.push(UiAction::Open(f.path().display().to_string()));
            }
        });
        let style = ctx.global_style();
        let bar = self.panel_frame(egui::Frame::side_top_panel(&style));
        let central = self.panel_frame(egui::Frame::central_panel(&style));
        egui::Panel::top("menu")
            .frame(bar)
            .show(ui, |ui| self.menu(ui, &mut actions));
        egui::Panel::top("optimize").frame(bar).show(ui, |ui| {
            optimize::toolbar(
                ui,
                &self.training,
                self.doc.is_some(),
                &self.view,
                &mut actions,
            )
        });
        egui::Panel::bottom("status")
            .frame(bar)
            .show(ui, |ui| self.status(ui));
        if self.training.has_thread() {
            egui::Panel::bottom("losses")
                .frame(bar)
                .default_size(150.0)
                .resizable(true)
                .show(ui, |ui| loss_plot::show(ui, &self.training));
        }
        if let Some(doc) = &self.doc {
            egui::Panel::right("inspector")
                .frame(bar)
                .default_size(430.0)
                .resizable(true)
                .show(ui, |ui| {
                    ui.heading("View inspector");
                    let h = ui.available_height();
                    ui.allocate_ui(egui::vec2(ui.available_width(), h * 0.5), |ui| {
                        view_inspector::show(ui, doc, &mut self.view, &mut actions)
                    });
                    ui.separator();
                    if doc.model.is_some() {
                        gaps_panel::show(ui, doc, &self.assembly_report, &mut actions);
                    }
                    egui::CollapsingHeader::new("Measure")
                        .default_open(false)
                        .open(self.view.measure.active.then_some(true))
                        .show(ui, |ui| measure::panel(ui, doc, &self.view, &mut actions));
                    ui.heading("Adjacencies");
                    adjacency_table::show(ui, doc, &mut self.view, &mut actions);
                });
            egui::CentralPanel::default().frame(central).show(ui, |ui| {
                viewport::show(ui, doc, self.scene.as_ref(), &mut self.view, &mut actions);
            });
        } else {
            egui::CentralPanel::default().frame(central).show(ui, |ui| {
                ui.centered_and_justified(|ui| {
                    if self.loading.is_some() {
                        ui.spinner();
                    } else {
                        ui.label(format!(
                            "Open {} (File > Open) or drop one here.",
                            path_entry::OPEN_WHAT
                        ));
                    }
                });
            });
        }
        path_entry::show(&ctx, &mut self.path_entry, &mut actions);
        optimize_settings::show(&ctx, &self.training, &self.view, &mut actions);
        for a in actions {
            self.apply(a);
        }
        if self.orbit_each_frame {
            self.view.orbit.yaw += 0.01;
            self.view.interacted();
            ctx.request_repaint();
        }
        if self.loading.is_some()
            || self.training.state.is_building()
            || self.pending_save.is_some()
            || self.writing.is_some()
        {
            ctx.request_repaint_after(std::time::Duration::from_millis(100));
        }
        self.frames.record(Instant::now(), started.elapsed());
    }
}

impl eframe::App for TopoApp {
    fn clear_color(&self, visuals: &egui::Visuals) -> [f32; 4] {
        if self.clear_is_panel_fill {
            visuals.panel_fill.to_normalized_gamma_f32()
        } else {
            // eframe's own default.
            Color32::from_rgba_unmultiplied(12, 12, 12, 180).to_normalized_gamma_f32()
        }
    }

    fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
        // The window's whole previous frame (UI, tessellation, painting), where eframe knows it.
        let whole = frame
            .info()
            .cpu_usage
            .map(std::time::Duration::from_secs_f32);
        if let Some(d) = whole {
            self.full_frames.record(Instant::now(), d);
        }
        self.frame(ui);
        let it = self.training.iteration;
        let ui_time = self.frames.last();
        let Some(log) = self.frame_log.as_mut() else {
            return;
        };
        let images = frame
            .wgpu_render_state()
            .and_then(|rs| {
                rs.renderer
                    .write()
                    .callback_resources
                    .get_mut::<ViewportGpu>()
                    .map(|v| v.take_image_log())
            })
            .unwrap_or_default();
        if let Some(line) = log.push(whole, ui_time, &images, it) {
            eprintln!("{line}");
        }
    }
}
