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

/// What the window starts with.
#[derive(Clone, Debug, Default)]
pub struct WindowOptions {
    /// Start optimizing as soon as the dataset is open.
    pub train: bool,
    /// Iterations of that run (None: `TrainConfig`'s default).
    pub iters: Option<u32>,
    /// Print frame times (and the training speed) to stderr every 5 s.
    pub frame_stats: bool,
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
            let mut app = TopoApp::new(cc, &source);
            if let Some(n) = opts.iters {
                app.apply(super::UiAction::Train(super::TrainAction::SetIterations(n)));
            }
            app.start_when_loaded = opts.train;
            if opts.frame_stats {
                app.frame_log = Some(super::frame_times::FrameLog::new(
                    std::time::Duration::from_secs(5),
                ));
            }
            Ok(Box::new(app))
        }),
    )
    .map_err(|e| e.to_string())
}
