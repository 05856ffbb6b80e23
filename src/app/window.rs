//! The native window (eframe with the wgpu renderer) and the wgpu device set-up that the
//! window, the headless screenshot and the UI tests share.

use std::sync::Arc;

use super::TopoApp;
use crate::gpu::{GpuContext, GpuOptions};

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

/// Moves the viewport's splat rendering of the app built in `cc` onto its own thread (as the
/// window does): a frame then presents the newest finished image instead of waiting for one.
pub fn render_viewport_on_thread(cc: &eframe::CreationContext<'_>) {
    if let Some(rs) = &cc.wgpu_render_state {
        if let Some(v) = rs
            .renderer
            .write()
            .callback_resources
            .get_mut::<super::splat_view::ViewportGpu>()
        {
            v.render_on_thread(cc.egui_ctx.clone());
        }
    }
}

/// What the window starts with.
#[derive(Clone, Debug)]
pub struct WindowOptions {
    /// Start optimizing as soon as the dataset is open.
    pub train: bool,
    /// Iterations of that run (None: `TrainConfig`'s default).
    pub iters: Option<u32>,
    /// Print frame times (and the training speed) to stderr every 5 s.
    pub frame_stats: bool,
    /// Turn the viewport a little every frame, as a user dragging it would, so that every
    /// frame renders the splats again (for measuring frame times).
    pub orbit: bool,
    /// The trainer's GPU time slice (None: `training::DEFAULT_TIME_SLICE`; zero: off).
    pub time_slice: Option<std::time::Duration>,
    /// Where the trainer runs (`topogs gui --device`).
    pub device: crate::train::Device,
    /// Share of the time training takes while the view moves (`Interaction`).
    pub train_share: f32,
    /// Time a viewport render may take before its resolution drops.
    pub render_budget: std::time::Duration,
}

impl Default for WindowOptions {
    fn default() -> Self {
        WindowOptions {
            train: false,
            iters: None,
            frame_stats: false,
            orbit: false,
            time_slice: None,
            device: Default::default(),
            train_share: super::training::DEFAULT_TRAIN_SHARE,
            render_budget: super::viewport_render::DEFAULT_RENDER_BUDGET,
        }
    }
}

/// Opens the window on `source` (a dataset folder, a scene spec, a project or `demo`).
pub fn run_window(source: String, opts: WindowOptions) -> Result<(), String> {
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
        Box::new(move |cc| {
            let mut app = build_app(cc, &source, &opts);
            app.clear_is_panel_fill = true;
            app.view.max_render_pixels = super::viewport::WINDOW_RENDER_PIXELS;
            Ok(Box::new(app))
        }),
    )
    .map_err(|e| e.to_string())
}

/// The app as the window starts it on `source` (what `topogs gui [PATH]` opens): loading in
/// the background, the viewport rendering on its own thread, and the options applied. The UI
/// tests build it the same way.
pub fn build_app(cc: &eframe::CreationContext<'_>, source: &str, opts: &WindowOptions) -> TopoApp {
    let mut app = TopoApp::new(cc, source);
    // In the window, frames must not wait for the splats: they render on a thread.
    render_viewport_on_thread(cc);
    if let Some(n) = opts.iters {
        app.apply(super::UiAction::Optimize(
            super::OptimizeAction::SetIterations(n),
        ));
    }
    app.start_when_loaded = opts.train;
    app.orbit_each_frame = opts.orbit;
    if let Some(t) = opts.time_slice {
        app.set_time_slice((!t.is_zero()).then_some(t));
    }
    app.set_training_device(opts.device);
    app.training.policy.interaction.set_share(opts.train_share);
    app.view.render_budget = opts.render_budget;
    if opts.frame_stats {
        app.frame_log = Some(super::frame_times::FrameLog::new(
            std::time::Duration::from_secs(5),
        ));
    }
    app
}
